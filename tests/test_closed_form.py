"""Tests of valrod.rod.closed_form against numbers computed independently of it.

Independent means: printed reference values (DESIGN.md), numerical quadrature of the elliptic
integrals, direct integration of the Kirchhoff rod equations with scipy's DOP853, series
expansions, and a brute-force root scan of eq. (34) written here with complex arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from valrod.rod import closed_form as cf

PI = math.pi


# ------------------------------------------------------------------ independent helpers


_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(20)


def _quad(f, a: float, b: float, width: float = 0.2) -> float:
    """Composite 20-point Gauss-Legendre rule (f vectorised, analytic on [a, b])."""
    edges = np.linspace(a, b, max(1, math.ceil(abs(b - a) / width)) + 1)
    half = 0.5 * np.diff(edges)[:, None]
    mid = 0.5 * (edges[1:] + edges[:-1])[:, None]
    return float(np.sum(half * _WEIGHTS * f(mid + half * _NODES)))


def _K_E_by_quadrature(m: float) -> tuple[float, float]:
    K = _quad(lambda t: 1.0 / np.sqrt(1.0 - m * np.sin(t) ** 2), 0.0, PI / 2)
    E = _quad(lambda t: np.sqrt(1.0 - m * np.sin(t) ** 2), 0.0, PI / 2)
    return K, E


def _rod_rhs(s: float, y: np.ndarray, st: float, alpha: float) -> np.ndarray:
    """The rod equations of DESIGN.md section 2, written out independently of valrod."""
    F, M, q = y[0:3], y[3:6], y[6:10]
    omega = np.array([alpha * M[0], M[1], M[2]])
    w, v = q[0], q[1:4]
    dq = 0.5 * np.concatenate(([-v @ omega], w * omega + np.cross(v, omega)))  # q (x) (0, omega)
    tangent = np.array(
        [
            w * w + v[0] ** 2 - v[1] ** 2 - v[2] ** 2,
            2.0 * (v[0] * v[1] + w * v[2]),
            2.0 * (v[0] * v[2] - w * v[1]),
        ]
    )  # R(q) e1, Hamilton convention, body to space
    e1 = np.array([1.0, 0.0, 0.0])
    return st * np.concatenate((np.cross(F, omega), np.cross(M, omega) + np.cross(F, e1), dq, tangent))


def _residual34_complex(m: float, t: float) -> float:
    """Eq. (34), corrected, via complex square roots (independent of the module's continuation)."""
    r = np.lib.scimath.sqrt(m * m - 4.0 * t)
    sin_over = PI if r == 0 else np.sin(PI * r) / r
    return float(np.real(np.cos(PI * r) - np.cos(PI * m) - 2.0 * PI * t * sin_over))


# ------------------------------------------------------------------ planar elastica


@pytest.mark.parametrize("st, expected", [(2.0, -13.318528), (3.0, -6.749395), (10.0, -0.763500)])
def test_planar_axial_force_matches_design_values(st: float, expected: float) -> None:
    assert abs(cf.planar_axial_force(st) - expected) <= 5e-7  # half a unit in the last printed digit


def test_st3_has_E_over_K_two_thirds() -> None:
    m = cf.planar_parameter(3.0)
    assert abs(m - 0.598982465) <= 5e-10  # DESIGN.md, printed digits
    K, E = _K_E_by_quadrature(m)
    assert abs(E / K - 2.0 / 3.0) <= 1e-13
    assert abs(K / (2.0 * E - K) - 3.0) <= 1e-12


@pytest.mark.parametrize("st", [1.05, 1.5, 2.0, 5.0, 10.0, 1e3])
def test_planar_parameter_solves_arc_length_equation_by_quadrature(st: float) -> None:
    m = cf.planar_parameter(st)
    K, E = _K_E_by_quadrature(m)
    assert 0.0 < m < cf.PLANAR_PARAMETER_LIMIT
    assert abs(K / (2.0 * E - K) - st) <= 1e-12 * st * st
    assert math.isclose(cf.planar_axial_force(st), -16.0 * (2.0 * E - K) ** 2, rel_tol=1e-11)
    assert math.isclose(cf.planar_clamp_moment(st), 8.0 * math.sqrt(m) * (2.0 * E - K), rel_tol=1e-11)


def test_parameter_limit_is_where_2E_equals_K() -> None:
    m_star = cf.PLANAR_PARAMETER_LIMIT
    assert abs(m_star - 0.826114765) <= 1e-9  # printed (truncated) digits
    K, E = _K_E_by_quadrature(m_star)
    assert abs(2.0 * E - K) <= 1e-13
    # st -> infinity: m* - m ~ K / (st (K' - 2E')) = 4 m* (1 - m*) / st, T ~ -16 K(m*)^2 / st^2
    st = 1e6
    assert math.isclose(st * (m_star - cf.planar_parameter(st)), 4.0 * m_star * (1.0 - m_star), rel_tol=1e-5)
    assert math.isclose(cf.planar_axial_force(st) * st**2, -16.0 * K * K, rel_tol=1e-5)


def test_near_straight_limit_matches_series() -> None:
    # K = pi/2 (1 + m/4 + ...), E = pi/2 (1 - m/4 + ...) give st = 1 + m + O(m^2) and
    # T = -4 pi^2 (1 - 3 m / 2 + O(m^2)).
    assert cf.planar_parameter(1.0) == 0.0
    assert math.isclose(cf.planar_axial_force(1.0), -4.0 * PI**2, rel_tol=1e-15)
    for h in (1e-4, 1e-6):
        m = cf.planar_parameter(1.0 + h)
        assert abs(m / h - 1.0) < 3.0 * h
        slope = (cf.planar_axial_force(1.0 + h) / (-4.0 * PI**2) - 1.0) / h
        assert abs(slope + 1.5) < 5.0 * h
    shape = cf.planar_shape(1.0, np.linspace(0.0, 1.0, 11))
    np.testing.assert_allclose(shape.x, np.linspace(0.0, 1.0, 11), atol=1e-15)
    assert np.all(shape.y == 0.0) and np.all(shape.theta == 0.0)


@pytest.mark.parametrize("st", [1.01, 1.5, 3.0, 10.0])
def test_planar_state_solves_rod_equations(st: float) -> None:
    """Integrate the rod ODEs from planar_state(st, 0) alone; compare along s and at s = 1."""
    s = np.linspace(0.0, 1.0, 41)
    y0 = cf.planar_state(st, 0.0)
    assert y0.shape == (13,)
    sol = integrate.solve_ivp(
        _rod_rhs, (0.0, 1.0), y0, method="DOP853", t_eval=s, rtol=1e-12, atol=1e-13, args=(st, 1.3)
    )
    assert sol.success
    exact = cf.planar_state(st, s)
    assert exact.shape == (41, 13)
    scale = np.maximum(1.0, np.abs(exact).max(axis=0))
    assert np.max(np.abs(sol.y.T - exact) / scale) < 1e-10
    # boundary conditions of the clamped-clamped rod reached by the integration itself
    end = sol.y[:, -1]
    np.testing.assert_allclose(end[10:13], [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(end[6:10], [1.0, 0.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("st", [1.2, 2.0, 3.0, 10.0, 100.0])
def test_planar_shape_end_conditions_and_symmetry(st: float) -> None:
    s = np.linspace(0.0, 1.0, 101)
    shape = cf.planar_shape(st, s)
    tol = 4e-15 * st
    assert abs(shape.x[-1] - 1.0) <= tol and abs(shape.y[-1]) <= tol and abs(shape.theta[-1]) <= tol
    # first symmetric mode: mirror symmetric about s = 1/2, inflection points at s = 1/4, 3/4
    np.testing.assert_allclose(shape.y, shape.y[::-1], atol=tol)
    np.testing.assert_allclose(shape.theta, -shape.theta[::-1], atol=tol)
    np.testing.assert_allclose(shape.x + shape.x[::-1], 1.0, atol=tol)
    assert np.all(shape.y[1:-1] > 0.0)
    M3_quarter = cf.planar_shape(st, [0.25, 0.75]).M3
    np.testing.assert_allclose(M3_quarter, 0.0, atol=1e-14 * abs(cf.planar_clamp_moment(st)))
    assert math.isclose(shape.M3[0], cf.planar_clamp_moment(st), rel_tol=1e-15)


@pytest.mark.parametrize("st", [1.5, 3.0, 10.0])
def test_planar_position_is_integral_of_tangent(st: float) -> None:
    """x, y (which use E(am u | m)) against Gauss quadrature of st (cos theta, sin theta)."""
    for s_end in (0.1, 0.3, 0.5, 0.62, 0.9, 1.0):
        x_q, _ = integrate.fixed_quad(lambda s: st * np.cos(cf.planar_shape(st, s).theta), 0.0, s_end, n=60)
        y_q, _ = integrate.fixed_quad(lambda s: st * np.sin(cf.planar_shape(st, s).theta), 0.0, s_end, n=60)
        shape = cf.planar_shape(st, s_end)
        assert abs(shape.x - x_q) < 1e-13 * st and abs(shape.y - y_q) < 1e-13 * st


@pytest.mark.parametrize("m", [0.05, 0.6, 0.8261])
def test_jacobi_epsilon_against_quadrature(m: float) -> None:
    """E(am u | m) for am u well beyond pi/2, u computed as F(phi | m) by quadrature."""
    for phi in (-2.5, 0.3, 1.2, PI / 2, 2.0, 3.5, 5.0, 2 * PI, 7.0):
        u = _quad(lambda t: 1.0 / np.sqrt(1.0 - m * np.sin(t) ** 2), 0.0, phi)
        expected = _quad(lambda t: np.sqrt(1.0 - m * np.sin(t) ** 2), 0.0, phi)
        assert abs(cf._jacobi_epsilon(u, m) - expected) < 1e-13 * max(1.0, abs(phi))


@pytest.mark.parametrize("st", [1.3, 3.0, 7.0])
def test_planar_state_layout_and_invariants(st: float) -> None:
    s = np.linspace(0.0, 1.0, 57)
    y = cf.planar_state(st, s)
    shape = cf.planar_shape(st, s)
    T = shape.axial_force
    assert np.all(y[:, [2, 3, 4, 7, 8, 12]] == 0.0)
    np.testing.assert_allclose(y[:, 6], np.cos(shape.theta / 2), atol=1e-15)
    np.testing.assert_allclose(y[:, 9], np.sin(shape.theta / 2), atol=1e-15)
    np.testing.assert_allclose(y[:, 0:2], T * np.c_[np.cos(shape.theta), -np.sin(shape.theta)], atol=1e-13)
    np.testing.assert_allclose(y[:, 5], shape.M3, rtol=0, atol=0)
    np.testing.assert_allclose(y[:, 10:12], np.c_[shape.x, shape.y], rtol=0, atol=0)
    np.testing.assert_allclose(np.linalg.norm(y[:, 6:10], axis=1), 1.0, atol=4e-16)
    np.testing.assert_allclose(np.linalg.norm(y[:, 0:3], axis=1), abs(T), rtol=4e-15)
    H = 0.5 * (y[:, 4] ** 2 + y[:, 5] ** 2) + 0.5 * 1.3 * y[:, 3] ** 2 + y[:, 0]  # DESIGN.md 5
    np.testing.assert_allclose(H, H[0], atol=1e-13 * abs(T))
    # space-frame force is the constant axial force (T, 0, 0)
    c, sn = np.cos(shape.theta), np.sin(shape.theta)
    np.testing.assert_allclose(c * y[:, 0] - sn * y[:, 1], T, rtol=1e-14)
    np.testing.assert_allclose(sn * y[:, 0] + c * y[:, 1], 0.0, atol=1e-14 * abs(T))


@pytest.mark.parametrize("bad", [0.999, 0.0, -2.0, math.nan, math.inf, "3", None, True, [2.0, 3.0]])
def test_planar_functions_reject_bad_st(bad: object) -> None:
    for fun in (cf.planar_parameter, cf.planar_axial_force, cf.planar_clamp_moment):
        with pytest.raises(ValueError, match=r"^st\b"):
            fun(bad)  # type: ignore[arg-type]
    for fun in (cf.planar_shape, cf.planar_state):
        with pytest.raises(ValueError, match=r"^st\b"):
            fun(bad, [0.5])  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [[-0.1, 0.5], [0.5, 1.0 + 1e-12], [math.nan], np.zeros((2, 2)), "a"])
def test_planar_shape_rejects_bad_s(bad: object) -> None:
    for fun in (cf.planar_shape, cf.planar_state):
        with pytest.raises(ValueError, match=r"^s must"):
            fun(2.0, bad)  # type: ignore[arg-type]


# ------------------------------------------------------------------ linear buckling curve


def _first_branch_by_scan(m: float) -> float:
    """Largest t root (t != 0) of eq. (34) / t^2 at given m, by a dense scan + brentq.

    No root has m^2 < 4t (the sinh/cosh side), so the largest root is the first branch.
    """

    def g(t: float) -> float:
        return _residual34_complex(m, t) / (t * t)

    ts = np.linspace(-1.5, m * m / 4.0 + 0.5, 4001) + 1.234567e-5  # never exactly t = 0
    vals = np.array([g(t) for t in ts])
    idx = np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    i = idx[-1]
    return float(optimize.brentq(g, ts[i], ts[i + 1], xtol=1e-15, rtol=1e-15))


@pytest.mark.parametrize("m", [0.02, 0.3, 0.8, 2.0, 3.0, 4.0, 7.0])
def test_buckling_axial_force_matches_brute_force_scan(m: float) -> None:
    t = cf.buckling_axial_force(2.0 * PI * m) / (4.0 * PI**2)
    assert abs(t - _first_branch_by_scan(m)) < 1e-11 * max(1.0, abs(t))


def test_buckling_clamped_euler_limit() -> None:
    # m -> 0: t -> -1 quadratically (the curve is even in m)
    t1 = cf.buckling_axial_force(2.0 * PI * 1e-3) / (4.0 * PI**2)
    t2 = cf.buckling_axial_force(2.0 * PI * 2e-3) / (4.0 * PI**2)
    assert -1.0 < t1 < t2
    assert math.isclose((t2 + 1.0) / (t1 + 1.0), 4.0, rel_tol=1e-4)
    assert cf.buckling_torque(-4.0 * PI**2 * (1.0 - 1e-12)) < 1e-4
    assert cf.buckling_axial_force(0.0) == -4.0 * PI**2


def test_buckling_greenhill_point_is_root_of_tan_x_equals_x() -> None:
    x = optimize.brentq(lambda z: math.tan(z) - z, 4.0, 4.6, xtol=1e-15, rtol=1e-15)
    assert abs(x - 4.4934094579) < 1e-10
    assert abs(cf.buckling_torque(0.0) - 2.0 * x) < 1e-13
    assert abs(cf.CLAMPED_GREENHILL_TORQUE - 8.9868189) < 1e-7
    assert abs(cf.buckling_axial_force(2.0 * x)) < 1e-12
    # no spurious root at t = 0: T is ~linear in Q - Q_G on both sides, down to tiny offsets
    slopes = [cf.buckling_axial_force(2.0 * x + h) / h for h in (1e-2, 1e-4, -1e-4, 1e-6, -1e-7)]
    assert all(sl > 0 for sl in slopes)
    np.testing.assert_allclose(slopes[1:], slopes[1], rtol=1e-3)


def test_buckling_exact_point_m3_t2() -> None:
    Q, T = 6.0 * PI, 8.0 * PI**2  # (m, t) = (3, 2): cos(pi) - cos(3 pi) = 0 = 4 pi sin(pi)
    assert _residual34_complex(3.0, 2.0) == pytest.approx(0.0, abs=1e-14)
    assert math.isclose(cf.buckling_axial_force(Q), T, rel_tol=1e-13)
    assert math.isclose(cf.buckling_torque(T), Q, rel_tol=1e-13)
    # a simple root of the residual across the exact point
    assert cf.buckling_residual(Q, T * (1 - 1e-3)) * cf.buckling_residual(Q, T * (1 + 1e-3)) < 0


def test_buckling_residual_continuation_matches_complex_evaluation() -> None:
    for m, t in [(1.0, 1.0), (0.5, 3.0), (3.0, 2.5), (2.0, 1.0), (3.0, 2.0), (0.7, -0.4), (5.0, 2.0)]:
        expected = _residual34_complex(m, t)
        got = cf.buckling_residual(2.0 * PI * m, 4.0 * PI**2 * t)
        assert abs(got - expected) <= 1e-13 * max(1.0, abs(expected))


def test_buckling_branch_is_monotone_and_invertible() -> None:
    Q = np.linspace(0.0, 60.0, 121)
    T = np.array([cf.buckling_axial_force(q) for q in Q])
    assert np.all(np.diff(T) > 0.0)
    assert T[0] == pytest.approx(-4.0 * PI**2, rel=1e-15) and T[-1] > 0.0
    back = np.array([cf.buckling_torque(t) for t in T[1:]])
    np.testing.assert_allclose(back, Q[1:], rtol=1e-12)
    assert cf.buckling_axial_force(-7.5) == cf.buckling_axial_force(7.5)
    # approaches the long-rod Greenhill relation Q^2 = 4 T + O(1) in tension (x = m^2 - 4t -> 1)
    x_end = (Q[-1] / (2 * PI)) ** 2 - 4 * T[-1] / (4 * PI**2)
    assert 0.9 < x_end < 1.1


@pytest.mark.parametrize("bad", [math.nan, math.inf, "x", None])
def test_buckling_functions_reject_bad_input(bad: object) -> None:
    with pytest.raises(ValueError, match=r"^Q\b"):
        cf.buckling_axial_force(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^T\b"):
        cf.buckling_torque(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^T\b"):
        cf.buckling_residual(1.0, bad)  # type: ignore[arg-type]


def test_buckling_torque_rejects_force_below_euler_load() -> None:
    with pytest.raises(ValueError, match=r"^T must be >= -4 pi"):
        cf.buckling_torque(-4.0 * PI**2 - 1e-9)


# ------------------------------------------------------------------ localized loop


def _homoclinic_end_shortening(T: float, Q: float, alpha: float) -> tuple[float, float, float]:
    """End-shortening of the homoclinic loop by integrating the force/moment equations.

    Start on the unstable manifold of the straight twisted state F = (T, 0, 0), M = (Q, 0, 0)
    (st = 1, s = arc length); z = 1 - t . F/|F| = 1 - F1/|F| (body frame); the orbit is
    reversible about its peak, so D = 2 * integral of z up to the peak.
    """

    def fm(y: np.ndarray) -> np.ndarray:
        F, M = y[0:3], y[3:6]
        omega = np.array([alpha * M[0], M[1], M[2]])
        return np.concatenate((np.cross(F, omega), np.cross(M, omega) + np.cross(F, [1.0, 0.0, 0.0])))

    y_straight = np.array([T, 0.0, 0.0, Q, 0.0, 0.0])
    jac = np.empty((6, 6))
    for j in range(6):  # central differences: exact for the quadratic right-hand side
        e = np.zeros(6)
        e[j] = 1e-3
        jac[:, j] = (fm(y_straight + e) - fm(y_straight - e)) / 2e-3
    lam, vec = np.linalg.eig(jac)
    v = np.real(vec[:, np.argmax(lam.real)])
    y0 = y_straight + 1e-6 * v / np.linalg.norm(v)
    T0 = np.linalg.norm(y0[0:3])
    Q0 = y0[0:3] @ y0[3:6] / T0  # torque about the force axis (conserved)

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate((fm(y[0:6]), [1.0 - y[0] / T0]))

    def peak(s: float, y: np.ndarray) -> float:
        F, M = y[0:3], y[3:6]
        return F[1] * M[2] - F[2] * M[1]  # dF1/ds = (F x omega)_1

    peak.terminal = True  # type: ignore[attr-defined]
    peak.direction = 1.0  # type: ignore[attr-defined]
    sol = integrate.solve_ivp(
        rhs, (0.0, 200.0), np.append(y0, 0.0), method="DOP853", rtol=1e-12, atol=1e-14, events=peak
    )
    assert sol.status == 1, "no peak reached"
    return 2.0 * float(sol.y_events[0][0][6]), T0, Q0


@pytest.mark.parametrize(
    "T, Q, alpha", [(100.0, 0.0, 1.0), (100.0, 10.0, 1.3), (25.0, 9.0, 1.0), (4.0, -1.0, 1.5)]
)
def test_localized_loop_against_homoclinic_integration(T: float, Q: float, alpha: float) -> None:
    D_num, T0, Q0 = _homoclinic_end_shortening(T, Q, alpha)
    assert math.isclose(cf.localized_loop_end_shortening(T0, Q0), D_num, rel_tol=1e-10)


def test_localized_loop_limits() -> None:
    # m = 0: the planar homoclinic loop, theta = 4 atan(exp(sqrt(T) s)), D = int (1 - cos theta)
    T = 9.0
    D0 = _quad(lambda s: 1.0 - np.cos(4.0 * np.arctan(np.exp(3.0 * s))), -20.0, 20.0, width=0.1)
    assert math.isclose(cf.localized_loop_end_shortening(T, 0.0), D0, rel_tol=1e-12)
    assert cf.localized_loop_end_shortening(T, 2.0) == cf.localized_loop_end_shortening(T, -2.0)
    assert cf.localized_loop_end_shortening(T, 6.0 * (1 - 1e-12)) < 1e-5  # -> 0 as m -> 2


@pytest.mark.parametrize(
    "T, Q, match",
    [
        (0.0, 0.0, r"^T must be > 0"),
        (-1.0, 0.0, r"^T must be > 0"),
        (4.0, 4.0, r"^\|Q\| / sqrt\(T\) must be < 2"),
        (4.0, -5.0, r"^\|Q\| / sqrt\(T\) must be < 2"),
        (math.nan, 1.0, r"^T must be finite"),
        (4.0, math.inf, r"^Q must be finite"),
    ],
)
def test_localized_loop_rejects_bad_input(T: float, Q: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        cf.localized_loop_end_shortening(T, Q)


# ------------------------------------------------------------ planar clamped loop


def _loop_by_quadrature(T: float, kappa0: float) -> tuple[float, float, float]:
    """Length, span and y-offset of the planar rod theta'' = T sin theta with theta(0) = 0,
    theta'(0) = kappa0 > 0, integrated in theta over one turn 0 -> 2 pi (no elliptic
    functions): d sigma = d theta / theta', theta'^2 = kappa0^2 + 2 T (1 - cos theta)."""

    def speed(th: float) -> float:
        return math.sqrt(kappa0 * kappa0 + 4.0 * T * math.sin(0.5 * th) ** 2)

    # the integrand peaks (1 / kappa0) in a layer of width kappa0 / sqrt(T) at theta = 0:
    # geometric sub-intervals resolve it
    a = max(kappa0 / math.sqrt(T), 1e-300)
    edges = [0.0] + [e for e in np.geomspace(a, PI, 60) if e < PI] + [PI]
    tot = {"L": 0.0, "x": 0.0, "y": 0.0}
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        for key, f in (("L", lambda t: 1.0 / speed(t)), ("x", lambda t: math.cos(t) / speed(t)),
                       ("y", lambda t: math.sin(t) / speed(t))):
            # the turn 0 -> 2 pi is symmetric about pi: [0, pi] twice (y: odd about pi)
            v, _ = integrate.quad(f, lo, hi, epsabs=1e-14, epsrel=1e-12, limit=200)
            v2, _ = integrate.quad(f, 2.0 * PI - hi, 2.0 * PI - lo, epsabs=1e-14, epsrel=1e-12,
                                   limit=200)
            tot[key] += v + v2
    return tot["L"], tot["x"], tot["y"]


@pytest.mark.parametrize("st", [1.15, 1.2, 1.5, 2.0, 3.0, 10.0, 50.0])
def test_planar_loop_against_quadrature_of_its_shape(st: float) -> None:
    T = cf.planar_loop_axial_force(st)
    m1 = cf.planar_loop_parameter(st)
    k = math.sqrt(1.0 - m1)
    kappa0 = 2.0 * math.sqrt(T) * math.sqrt(m1) / k  # psi' = (2 sqrt(T) / k) dn, dn(-K) = k'
    length, span, y = _loop_by_quadrature(T, kappa0)
    assert math.isclose(length, st, rel_tol=1e-11)
    assert math.isclose(span, 1.0, rel_tol=1e-10)
    assert abs(y) < 1e-11 * st


def test_planar_loop_solves_the_span_condition_by_root_scan() -> None:
    """At st = 2: for the closed-form T, the clamp curvature that makes the turn as long as
    the rod (found by a root finder on the quadrature, no elliptic functions) gives span 1."""
    st = 2.0
    T = cf.planar_loop_axial_force(st)
    kappa = optimize.brentq(lambda c: _loop_by_quadrature(T, c)[0] - st, 1e-3, 50.0, xtol=1e-15)
    assert math.isclose(_loop_by_quadrature(T, kappa)[1], 1.0, rel_tol=1e-9)


def test_planar_loop_limits() -> None:
    # st -> 1: the localized loop, st - 1 = 4 / sqrt(T) (exponentially close)
    for st in (1.01, 1.05, 1.1):
        T = cf.planar_loop_axial_force(st)
        assert math.isclose(T * (st - 1.0) ** 2, 16.0, rel_tol=1e-12)
        assert math.isclose(cf.localized_loop_end_shortening(T, 0.0), st - 1.0, rel_tol=1e-12)
    # st -> infinity: k^2 -> 8 / st, T st^3 -> 8 pi^2, with a correction of order 1/st^2
    prev = None
    for st in (1e2, 1e3, 1e4):
        dev = cf.planar_loop_axial_force(st) * st**3 / (8.0 * PI**2) - 1.0
        assert 0.0 < dev < 2.0 / st**2
        if prev is not None:
            assert math.isclose(dev / prev, 0.01, rel_tol=0.02)
        prev = dev
    # monotone: shorter rods need more tension to pull the loop tight
    sts = np.array([1.02, 1.05, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0, 100.0])
    Ts = [cf.planar_loop_axial_force(s) for s in sts]
    assert all(a > b > 0 for a, b in zip(Ts[:-1], Ts[1:], strict=True))


@pytest.mark.parametrize("st, match", [(1.0, "st must be > 1"), (0.9, "st"), (1.001, "too close to 1"),
                                       (math.inf, "finite")])
def test_planar_loop_rejects_bad_input(st: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        cf.planar_loop_axial_force(st)
