"""Factored: numpy's LAPACK for small bordered systems, scipy's LU factors for large ones,
with the same answers."""

from __future__ import annotations

import numpy as np
import pytest

from valrod.equilibrium import solver
from valrod.equilibrium.solver import Factored


def _matrix(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A[:, 0] *= 1e3  # badly scaled columns and rows, as the bordered matrices
    A[-1] *= 1e-4
    return A


@pytest.mark.parametrize("n", [7, 45, 300])
def test_small_and_large_paths_agree(monkeypatch, n):
    A = _matrix(n)
    b = np.random.default_rng(1).normal(size=n)
    monkeypatch.setattr(solver, "LAPACK_FACTOR_SIZE", 10_000)
    small = Factored.of(A)
    monkeypatch.setattr(solver, "LAPACK_FACTOR_SIZE", 0)
    large = Factored.of(A)
    assert small.lu is None and large.lu is not None
    for f in ("solve", "solve_transposed"):
        x_small, x_large = getattr(small, f)(b), getattr(large, f)(b)
        np.testing.assert_allclose(x_small, x_large, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(A @ small.solve(b), b, atol=1e-9)
    np.testing.assert_allclose(A.T @ small.solve_transposed(b), b, atol=1e-9)
    (s1, l1), (s2, l2) = small.det(), large.det()
    ref_sign, ref_log = np.linalg.slogdet(A)
    assert s1 == s2 == ref_sign
    tol = 1e-9 * max(1.0, abs(ref_log))
    assert abs(l1 - ref_log) < tol and abs(l2 - ref_log) < tol


def test_singular_matrix_gives_nan_not_an_exception():
    A = np.ones((4, 4))
    f = Factored.of(A)
    assert np.all(np.isnan(f.solve(np.ones(4)))) or not np.all(np.isfinite(f.solve(np.ones(4))))
    assert f.det()[0] == 0.0


def test_non_finite_matrix_is_refused():
    A = np.eye(3)
    A[1, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        Factored.of(A)


@pytest.mark.parametrize("size", [10_000, 0])
def test_ill_conditioning_is_seen_by_both_paths(monkeypatch, size):
    monkeypatch.setattr(solver, "LAPACK_FACTOR_SIZE", size)
    A = np.random.default_rng(0).normal(size=(40, 40))
    assert not Factored.of(A).ill_conditioned()
    U, S, Vt = np.linalg.svd(A)
    S[-1] = S[0] * 1e-14  # a near-null direction
    assert Factored.of((U * S) @ Vt).ill_conditioned()
