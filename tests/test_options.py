"""Option and argument checks (issue 9): finite, positive where they must be, integers as
integers (numpy integers too), bools and strings rejected."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import valrod
from valrod.equilibrium.solver import SolverOptions
from valrod.paths.continuation import ContinuationOptions

SRC = str(Path(__file__).resolve().parents[1] / "src")


@pytest.mark.parametrize("bad", [10**400, True, "2", float("nan"), None])
def test_solve_rejects_non_numbers_and_huge_ints(bad: object) -> None:
    with pytest.raises(ValueError):
        valrod.solve(bad)  # type: ignore[arg-type]


def test_numpy_integers_accepted_as_integers() -> None:
    opts = SolverOptions(segments=np.int64(4), max_iter=np.int32(20), max_steps=np.int64(1000))
    assert (opts.segments, opts.max_iter, opts.max_steps) == (4, 20, 1000)
    assert type(opts.segments) is int
    assert ContinuationOptions(max_points=np.int64(7)).max_points == 7
    eq = valrod.solve(np.float64(2.0), np.float32(1.0), np.int64(1))
    assert eq.converged
    assert eq.shape(np.int64(5)).s.shape == (5,)


@pytest.mark.parametrize("kw", [dict(max_steps=0), dict(max_steps=2.5), dict(max_steps=True),
                                dict(segments=True), dict(segments=4.0), dict(max_iter=True),
                                dict(tol=True), dict(tol="1e-10"), dict(freeze_below=float("nan"))])
def test_solver_options_rejects(kw: dict) -> None:
    with pytest.raises(ValueError):
        SolverOptions(**kw)


@pytest.mark.parametrize("mf", [-1.0, 0.0, float("nan"), True])
def test_max_force_must_be_positive(mf: float) -> None:
    with pytest.raises(ValueError, match="max_force"):
        ContinuationOptions(max_force=mf)
    assert ContinuationOptions(max_force=float("inf")).max_force == float("inf")


def test_shape_n_checked() -> None:
    eq = valrod.solve(2.0, 1.0)
    for bad in (True, 1, np.int64(0)):
        with pytest.raises(ValueError):
            eq.shape(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_slacken_max_force_cli(value: str) -> None:
    res = subprocess.run([sys.executable, "-m", "valrod.cli", "slacken", "--phi", "1", "--max-force", value],
                         env={"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "max_force" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
