"""The compiled kernels against the plain numpy model, and the model's own consistency."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st_
from scipy.integrate import solve_ivp

from valrod.kernels import integrate as kern
from valrod.rod import equations as model

finite = st_.floats(min_value=-5.0, max_value=5.0, allow_nan=False)


def _random_state(rng: np.random.Generator) -> np.ndarray:
    y = rng.normal(size=13)
    y[6:10] /= np.linalg.norm(y[6:10])
    return y


def test_compiled_rhs_matches_numpy() -> None:
    rng = np.random.default_rng(1)
    out = np.empty(13)
    for _ in range(20):
        y = _random_state(rng)
        st, alpha = rng.uniform(1, 10), rng.uniform(0.3, 3)
        kern.rhs_into(y, st, alpha, out)
        np.testing.assert_allclose(out, model.rhs(y, st, alpha), rtol=1e-14, atol=1e-14)


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(2)
    y = _random_state(rng) * 1.3  # also off the unit sphere
    st, alpha, h = 2.5, 1.7, 1e-6
    J = model.rhs_jacobian(y, st, alpha)
    fd = np.column_stack([
        (model.rhs(y + h * e, st, alpha) - model.rhs(y - h * e, st, alpha)) / (2 * h)
        for e in np.eye(13)
    ])
    np.testing.assert_allclose(J, fd, atol=1e-8)


def test_compiled_variational_rhs_is_jacobian_times_columns() -> None:
    rng = np.random.default_rng(3)
    y = _random_state(rng)
    st, alpha = 3.0, 0.8
    z = np.concatenate((y, rng.normal(size=13 * kern.NCOL)))
    out = np.empty(kern.NZ)
    kern.aug_rhs(z, st, alpha, kern.NCOL, out, kern.NCOL - 1)
    V = z[13:].reshape(kern.NCOL, 13).T
    expected = model.rhs_jacobian(y, st, alpha) @ V
    expected[:, 13] += model.rhs(y, st, alpha) / st  # d/dst column
    np.testing.assert_allclose(out[13:].reshape(kern.NCOL, 13).T, expected, rtol=1e-13, atol=1e-13)


def test_dop853_kernel_agrees_with_scipy() -> None:
    """Independent implementation: scipy's DOP853 at a tighter tolerance."""
    y0 = model.clamp_state(np.array([-10.0, 0.4, -0.2]), np.array([0.6, -1.0, 3.1]))
    st, alpha = 2.0, 1.3
    z0 = np.zeros(13)
    z0[:] = y0
    grid = np.empty(10_001)
    z1, n, nfev, status = kern.integrate(z0, 0.0, 1.0, st, alpha, 0, 1e-11, 1e-13, grid, 0, 10_000)
    assert status == kern.STATUS_OK
    ref = solve_ivp(lambda s, y: model.rhs(y, st, alpha), (0, 1), y0, method="DOP853",
                    rtol=1e-13, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(z1[:13], ref, atol=1e-9)
    assert nfev < 2000  # 8th order: a few dozen steps, not thousands


def test_replayed_sensitivities_are_exact_derivatives_of_the_discrete_flow() -> None:
    y0 = model.clamp_state(np.array([-8.0, 0.3, 0.1]), np.array([0.2, 0.9, 2.5]))
    st, alpha = 2.0, 1.0
    z0 = np.zeros(kern.NZ)
    z0[:13] = y0
    for c in range(13):
        z0[13 + 13 * c + c] = 1.0
    buf = np.empty(10_001)
    z1, n, _, _ = kern.integrate(z0, 0.0, 1.0, st, alpha, kern.NCOL, 1e-10, 1e-12, buf, 0, 10_000,
                                 kern.NCOL - 1)
    grid = buf[:n].copy()
    V = z1[13:].reshape(kern.NCOL, 13).T

    def flow(y: np.ndarray, s_t: float) -> np.ndarray:
        return kern.integrate(y.copy(), 0.0, 1.0, s_t, alpha, 0, 1e-10, 1e-12, grid, n, 10_000)[0][:13]

    h = 1e-6
    for c in (0, 4, 5):
        e = np.zeros(13)
        e[c] = h
        np.testing.assert_allclose(V[:, c], (flow(y0 + e, st) - flow(y0 - e, st)) / (2 * h), atol=2e-7)
    np.testing.assert_allclose(V[:, 13], (flow(y0, st + h) - flow(y0, st - h)) / (2 * h), atol=2e-7)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(F=st_.tuples(finite, finite, finite), M=st_.tuples(finite, finite, finite),
       st=st_.floats(1.0, 4.0), alpha=st_.floats(0.5, 2.0))
def test_invariants_conserved_along_any_trajectory(F, M, st, alpha) -> None:  # type: ignore[no-untyped-def]
    y0 = model.clamp_state(np.array(F), np.array(M))
    s_out = np.linspace(0, 1, 11)
    states, status = kern.sample(y0, s_out, st, alpha, 1e-12, 1e-13, 100_000)
    assert status == kern.STATUS_OK
    inv = model.invariants(states, alpha)
    for name, values in inv.items():
        scale = 1.0 + np.abs(values[0]) + float(np.max(np.abs(states[:, :6])))
        assert np.max(np.abs(values - values[0])) < 1e-9 * scale ** 2, name


def test_rotation_matrix_against_axis_angle() -> None:
    """Independent construction: Rodrigues' formula."""
    rng = np.random.default_rng(4)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = 1.1
    q = np.concatenate(([np.cos(angle / 2)], np.sin(angle / 2) * axis))
    K = model._skew(axis)
    rodrigues = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    np.testing.assert_allclose(model.rotation_matrix(q), rodrigues, atol=1e-15)
    # composition: R(p q) = R(p) R(q)
    p = model.twist_quaternion(0.7)
    np.testing.assert_allclose(model.rotation_matrix(model.quat_mul(p, q)),
                               model.rotation_matrix(p) @ model.rotation_matrix(q), atol=1e-15)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(F=st_.tuples(finite, finite, finite), M=st_.tuples(finite, finite, finite),
       q=st_.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 0.2),
       r=st_.tuples(finite, finite, finite), st=st_.floats(1.0, 5.0), alpha=st_.floats(0.3, 3.0))
def test_frame_sensitivity_is_the_integrated_variational_flow(F, M, q, r, st, alpha) -> None:  # type: ignore[no-untyped-def]
    """d y(1) / d(q(0), r(0)) from the two ends alone equals the seven integrated columns,
    also off the unit sphere (the shooting unknowns' q need not be unit)."""
    y0 = np.concatenate((F, M, q, r))
    z0 = np.zeros(kern.NZ)
    z0[:13] = y0
    for c in range(13):
        z0[13 + 13 * c + c] = 1.0
    z1, _, _, status = kern.integrate(z0, 0.0, 0.5, st, alpha, kern.NCOL, 1e-10, 1e-12,
                                      np.empty(20_001), 0, 20_000, kern.NCOL - 1)
    assert status == kern.STATUS_OK
    V = z1[13:].reshape(kern.NCOL, 13).T
    A = model.frame_sensitivity(y0, z1[:13])
    scale = 1.0 + np.max(np.abs(V[:, 6:13]))
    np.testing.assert_allclose(A, V[:, 6:13], atol=1e-11 * scale)
    assert np.all(A[:6] == 0.0)  # F and M do not depend on the frame or the position


def test_frame_sensitivity_matches_finite_differences_of_scipy_flow() -> None:
    """Against an independent integrator: central differences of scipy's DOP853 flow."""
    y0 = np.concatenate(([-3.0, 0.5, 0.2], [0.4, -1.1, 2.0], [0.9, 0.3, -0.4, 0.2], [0.1, -0.2, 0.3]))
    st, alpha = 2.2, 1.4

    def flow(y: np.ndarray) -> np.ndarray:
        return solve_ivp(lambda s, x: model.rhs(x, st, alpha), (0.0, 0.6), y, method="DOP853",
                         rtol=1e-13, atol=1e-14).y[:, -1]

    y1 = flow(y0)
    h = 1e-6
    fd = np.column_stack([(flow(y0 + h * e) - flow(y0 - h * e)) / (2 * h) for e in np.eye(13)[6:13]])
    np.testing.assert_allclose(model.frame_sensitivity(y0, y1), fd, atol=1e-7)
