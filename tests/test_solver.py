"""One equilibrium: the solver against closed forms, conservation laws, symmetry and energy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import Equilibrium, SolverOptions, Status
from valrod.rod import closed_form as cf
from valrod.studies.equilibria import solve  # Newton, then the twist path


def _perturbed_guess(st: float, factor: float = 1.05) -> Equilibrium:
    """A planar solution at another st: Newton must really move to reach st."""
    return solve(st * factor, 0.0)


@pytest.mark.parametrize("st", [1.01, 1.2, 2.0, 3.0, 5.0, 10.0])
def test_planar_axial_force_matches_elliptic_closed_form(st: float) -> None:
    eq = solve(st, 0.0, guess=_perturbed_guess(st))
    assert eq.converged and eq.iterations >= 2
    T = cf.planar_axial_force(st)
    assert abs(eq.T / T - 1) < 1e-8
    assert abs(eq.Q) < 1e-10
    assert abs(eq.unfolding) < 1e-9


@pytest.mark.parametrize("st", [1.2, 2.0, 5.0])
def test_planar_shape_matches_closed_form(st: float) -> None:
    eq = solve(st, 0.0, guess=_perturbed_guess(st, 0.97))
    s = np.linspace(0, 1, 41)
    shape = eq.shape(s)
    exact = cf.planar_state(st, s)
    np.testing.assert_allclose(shape.x, exact[:, 10], atol=1e-8)
    np.testing.assert_allclose(shape.y, exact[:, 11], atol=1e-8)
    np.testing.assert_allclose(shape.z, 0.0, atol=1e-8)


@pytest.mark.parametrize("segments", [1, 2, 5])
def test_single_and_multiple_shooting_agree(segments: int) -> None:
    eq = solve(2.0, 0.0, guess=_perturbed_guess(2.0), options=SolverOptions(segments=segments))
    assert eq.segments == segments and eq.converged
    assert abs(eq.T / cf.planar_axial_force(2.0) - 1) < 1e-8


def test_invariants_constant_along_spatial_solutions(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    for (st, phi), eq in spatial_equilibria.items():
        drift = eq.invariant_drift()
        scale = 1.0 + float(np.linalg.norm(eq.force0)) + float(np.linalg.norm(eq.moment0))
        for name, d in drift.items():
            assert d < 1e-9 * scale, (st, phi, name, d)
        assert abs(eq.unfolding) < 1e-9
        assert eq.residual <= 1e-10


def test_spatial_solutions_are_not_planar(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    eq = spatial_equilibria[(2.0, 2.0)]
    shape = eq.shape(101)
    r_perp = np.hypot(shape.y, shape.z)
    # not contained in any plane through the x axis: the azimuth varies along the rod
    azimuth = np.unwrap(np.arctan2(shape.z, shape.y)[r_perp > 1e-3])
    assert np.ptp(azimuth) > 0.1


def test_mirror_symmetry(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    for st, phi in ((1.2, 2.0), (2.0, 2.0), (5.0, 0.8)):
        eq = spatial_equilibria[(st, phi)]
        mirror = solve(st, -phi, guess=_mirror(eq))
        assert mirror.converged
        assert abs(mirror.Q + eq.Q) < 1e-9 * (1 + abs(eq.Q))
        assert abs(mirror.T - eq.T) < 1e-9 * (1 + abs(eq.T))
        a, b = eq.shape(51), mirror.shape(51)
        np.testing.assert_allclose(a.x, b.x, atol=1e-8)
        np.testing.assert_allclose(np.hypot(a.y, a.z), np.hypot(b.y, b.z), atol=1e-8)


def _mirror(eq: Equilibrium) -> Equilibrium:
    """Reflect an equilibrium in the x-y plane (z -> -z): a guess for -phi.

    Under the reflection, polar vectors' z and axial vectors' x, y change sign; in the
    body frame (e1 in the plane, e2, e3 mapped to e2, -e3) F = (F1, F2, -F3) and
    M = (-M1, -M2, M3); the quaternion (q0, q1, q2, q3) -> (q0, -q1, -q2, q3).
    """
    Y = eq.node_states().copy()
    Y[:, 2] *= -1
    Y[:, 3] *= -1
    Y[:, 4] *= -1
    Y[:, 7] *= -1
    Y[:, 8] *= -1
    Y[:, 12] *= -1
    u = sh.pack(Y)
    return Equilibrium(st=eq.st, phi=-eq.phi, alpha=eq.alpha, Q=-eq.Q, T=eq.T, status=eq.status,
                       message="mirror", residual=eq.residual, unfolding=0.0, iterations=0,
                       segments=eq.segments, unknowns=u, options=eq.options)


def test_mirror_guess_is_already_a_solution(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    """The reflection maps solutions to solutions exactly: Newton needs no correction."""
    eq = spatial_equilibria[(2.0, 1.0)]
    m = _mirror(eq)
    ev = sh.evaluate(m.unknowns, m.st, m.phi, m.alpha, m.segments, eq.options.integration,
                     jacobian=False)
    assert sh.scaled_norm(ev.residual, m.unknowns, m.segments) < 1e-9


def _state(eq: Equilibrium) -> tuple[np.ndarray, sh.Evaluation]:
    ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
    return eq.unknowns, ev


def test_jacobian_matches_finite_differences(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    eq = spatial_equilibria[(2.0, 1.5)]
    u, ev = _state(eq)
    integ = eq.options.integration

    def res(v: np.ndarray, st: float, phi: float) -> np.ndarray:
        return sh.evaluate(v, st, phi, eq.alpha, eq.segments, integ, ev.grids, jacobian=False).residual

    h = 1e-6
    fd = np.column_stack([(res(u + h * e, eq.st, eq.phi) - res(u - h * e, eq.st, eq.phi)) / (2 * h)
                          for e in np.eye(u.size)])
    assert ev.jac_u is not None
    np.testing.assert_allclose(ev.jac_u, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    fd_st = (res(u, eq.st + h, eq.phi) - res(u, eq.st - h, eq.phi)) / (2 * h)
    fd_phi = (res(u, eq.st, eq.phi + h) - res(u, eq.st, eq.phi - h)) / (2 * h)
    np.testing.assert_allclose(ev.column("st"), fd_st, atol=1e-6 * max(1.0, np.abs(fd_st).max()))
    np.testing.assert_allclose(ev.column("phi"), fd_phi, atol=1e-8)


@pytest.mark.parametrize("key", [(1.2, 2.0), (2.0, 1.5), (5.0, 0.8)])
def test_symmetry_is_removed_by_the_bordering(spatial_equilibria, key) -> None:  # type: ignore[no-untyped-def]
    eq = spatial_equilibria[key]
    u, ev = _state(eq)
    assert ev.jac_u is not None
    sv = np.linalg.svd(ev.jac_u, compute_uv=False)
    assert sv[-1] / sv[0] < 1e-9  # the raw shooting Jacobian is singular (the symmetry)
    g = sh.phase_direction(u)
    assert eq.left_null is not None
    A = np.block([[ev.jac_u, eq.left_null[:, None]], [g[None, :], np.zeros((1, 1))]])
    svb = np.linalg.svd(A, compute_uv=False)
    assert svb[-1] / svb[0] > 1e-7  # the bordered one is regular
    # the symmetry generator is the null vector, the reported left null vector is exact
    assert np.linalg.norm(ev.jac_u @ g) < 1e-7 * sv[0]
    assert np.linalg.norm(eq.left_null @ ev.jac_u) < 1e-7 * sv[0]


def _elastic_energy(eq: Equilibrium) -> float:
    """U = st * int_0^1 (alpha M1^2 + M2^2 + M3^2)/2 ds, scaled by EI/L."""
    shape = eq.shape(4001)
    M = shape.moment
    return eq.st * simpson(0.5 * (eq.alpha * M[:, 0] ** 2 + M[:, 1] ** 2 + M[:, 2] ** 2), x=shape.s)


def test_torque_is_the_work_conjugate_of_the_twist(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    """dU/dphi = Q at fixed st: an energy identity independent of the shooting residuals."""
    eq = spatial_equilibria[(2.0, 1.0)]
    h = 1e-4
    up = solve(eq.st, eq.phi + h, guess=eq)
    um = solve(eq.st, eq.phi - h, guess=eq)
    dU = (_elastic_energy(up) - _elastic_energy(um)) / (2 * h)
    assert abs(dU - eq.Q) < 1e-6


def test_sliding_force_is_the_work_conjugate_of_the_arc_length(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    """dU/dst = -(T + W(1)), W the strain energy density at the sleeve (DESIGN.md section 6)."""
    eq = spatial_equilibria[(2.0, 1.0)]
    h = 1e-4
    up = solve(eq.st + h, eq.phi, guess=eq)
    um = solve(eq.st - h, eq.phi, guess=eq)
    dU = (_elastic_energy(up) - _elastic_energy(um)) / (2 * h)
    M1 = eq.shape(np.array([0.0, 1.0])).moment[-1]
    W = 0.5 * (eq.alpha * M1[0] ** 2 + M1[1] ** 2 + M1[2] ** 2)
    assert abs(dU + eq.T + W) < 1e-6


def test_torsional_stiffness_ratio_enters(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    """alpha != 1: conserved invariants, and dU/dphi = Q with U = int (alpha M1^2 + ...)/2."""
    eq1 = spatial_equilibria[(2.0, 1.0)]
    eq = eq1
    for alpha in (1.1, 1.2, 1.3):
        eq = solve(2.0, 1.0, alpha, guess=eq)
        assert eq.converged
    drift = eq.invariant_drift()
    assert max(drift.values()) < 1e-8
    assert abs(eq.T - eq1.T) > 0.1
    h = 1e-4
    dU = (_elastic_energy(solve(2.0, 1.0 + h, 1.3, guess=eq))
          - _elastic_energy(solve(2.0, 1.0 - h, 1.3, guess=eq))) / (2 * h)
    assert abs(dU - eq.Q) < 1e-6


def test_refinement_converges(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    eq = spatial_equilibria[(1.2, 3.0)]
    start = spatial_equilibria[(1.2, 2.5)]
    coarse = solve(eq.st, eq.phi, guess=start, options=SolverOptions(rtol=1e-6, atol=1e-8, tol=1e-6))
    fine = solve(eq.st, eq.phi, guess=start, options=SolverOptions(rtol=1e-12, atol=1e-14))
    assert abs(fine.T - eq.T) < 1e-8 * (1 + abs(eq.T))
    assert abs(fine.Q - eq.Q) < 1e-8
    assert abs(coarse.T - fine.T) > abs(eq.T - fine.T)  # the error really shrinks


def test_newton_work_is_bounded(spatial_equilibria) -> None:  # type: ignore[no-untyped-def]
    eq = spatial_equilibria[(2.0, 1.0)]
    nxt = solve(2.0, 1.5, guess=eq)
    assert nxt.converged and nxt.iterations <= 8
    assert nxt.nfev < 40_000


def test_straight_rod_at_st_one() -> None:
    eq = solve(1.0, 3.0, alpha=1.5)
    assert eq.status is Status.STRAIGHT and eq.success
    assert eq.Q == pytest.approx(3.0 / 1.5)
    assert math.isnan(eq.T)
    assert "not determined" in eq.message
    shape = eq.shape(11)
    np.testing.assert_allclose(shape.x, np.linspace(0, 1, 11))
    assert eq.to_dict()["T"] is None


def test_spurious_root_is_rejected() -> None:
    """From the phi = 0 shape, phi = 2 pi + 0.1 is reached by the rotation 0.1: -q, rejected."""
    eq = solve(2.0, 2 * math.pi + 0.1, fallback=False)
    assert not eq.success
    assert eq.status is Status.SPURIOUS_ROOT
    # with the fallback, the twist path reaches the genuine rotation phi
    eq = solve(2.0, 2 * math.pi + 0.1)
    assert eq.converged and "twist path" in eq.message
    assert not sh.is_spurious_end(eq.node_states()[-1] if eq.segments == 1 else
                                  sh.evaluate(eq.unknowns, eq.st, eq.phi, 1.0, eq.segments,
                                              eq.options.integration, jacobian=False).ends[-1], eq.phi)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"st": 0.5}, "st"),
        ({"st": float("nan")}, "st"),
        ({"st": 2.0, "phi": float("inf")}, "phi"),
        ({"st": 2.0, "alpha": 0.0}, "alpha"),
        ({"st": 2.0, "alpha": -1.0}, "alpha"),
        ({"st": "two"}, "st"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        solve(**kwargs)


@pytest.mark.parametrize("kwargs", [{"tol": 0.0}, {"rtol": float("nan")}, {"segments": 0}, {"max_iter": 0}])
def test_bad_options_raise_value_error(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        SolverOptions(**kwargs)


def test_failure_is_a_status_or_raises_on_request() -> None:
    one = SolverOptions(max_iter=1)  # forced: one Newton iteration cannot converge
    eq = solve(1.2, 9.0, options=one, fallback=False)
    assert not eq.success and eq.status is Status.MAX_ITERATIONS
    assert "residual" in eq.message and "more Newton iterations" in eq.message
    with pytest.raises(RuntimeError):
        solve(1.2, 9.0, options=one, fallback=False, raise_on_failure=True)


# ------------------------------------------------------------------------ tight tolerances (issue 32, item 3)
def _scipy_residual(eq: Equilibrium) -> float:
    """The scaled shooting residual of eq (as eq.residual) re-integrated by scipy's DOP853 at
    its tightest rtol (2.3e-14) on the numpy model, atol 1e-20."""
    from scipy.integrate import solve_ivp

    from valrod.rod import equations as model

    Y, nodes, worst = sh.node_states(eq.unknowns, eq.segments), sh.uniform_nodes(eq.segments), 0.0
    for j in range(eq.segments):
        sol = solve_ivp(lambda s, y: model.rhs(y, eq.st, eq.alpha), (nodes[j], nodes[j + 1]), Y[j],
                        method="DOP853", rtol=2.3e-14, atol=1e-20)
        assert sol.success, sol.message
        end = sol.y[:, -1]
        if j + 1 < eq.segments:
            d = np.abs(end - Y[j + 1])
            d[0:6] /= 1.0 + np.max(np.abs(Y[j + 1][0:6]))
            worst = max(worst, float(np.max(d)))
        else:
            c, s = math.cos(eq.phi / 2), math.sin(eq.phi / 2)
            worst = max(worst, float(np.max(np.abs([end[10] - 1.0, end[11], end[12], end[8], end[9],
                                                     end[7] * c - end[6] * s]))))
    return worst


@pytest.fixture(scope="module")
def long_twisted() -> Equilibrium:
    eq = solve(80.0, 60.0, 7.0)  # a long rod twisted 10 turns, alpha 7: forces ~ 1e-3 .. 1e-5
    assert eq.converged, eq.message
    return eq


def test_atol_follows_rtol() -> None:
    assert SolverOptions().atol == 1e-12  # the default as it was: default results unchanged
    assert SolverOptions(rtol=1e-13).atol == pytest.approx(1e-15, rel=1e-12, abs=0.0)
    assert SolverOptions(rtol=1e-13, atol=1e-12).atol == 1e-12


def test_a_tight_tolerance_is_reached_by_an_independent_integrator(long_twisted) -> None:  # type: ignore[no-untyped-def]
    """At tol = rtol = 1e-12 the state solved (atol was fixed at 1e-12) had a residual of 1e-10
    re-integrated: the tolerance reported is now reached, to scipy's DOP853."""
    from valrod.equilibrium.solver import integration_residual, reach_tolerance

    fixed = SolverOptions(tol=1e-12, rtol=1e-12, atol=1e-12)  # the old atol: the reported residual
    old = solve(long_twisted.st, long_twisted.phi, long_twisted.alpha, guess=long_twisted, options=fixed,
                fallback=False)
    assert old.residual <= 1e-12 and _scipy_residual(old) > 1e-11  # is not the residual
    tight = SolverOptions(tol=1e-12, rtol=1e-12)
    eq = solve(long_twisted.st, long_twisted.phi, long_twisted.alpha, guess=long_twisted, options=tight,
               fallback=False)
    assert eq.converged and eq.residual <= 1e-12
    out = reach_tolerance(eq)
    assert out.converged and out.options.rtol < 1e-12 and "rtol tightened" in out.message
    assert _scipy_residual(out) <= 1e-12
    assert integration_residual(out)[0] == pytest.approx(_scipy_residual(out), rel=0.5, abs=0.0)
    assert abs(out.Q - eq.Q) < 1e-9 and abs(out.T - eq.T) < 1e-9


def test_a_tolerance_beyond_the_integrator_is_refused_in_one_line(long_twisted) -> None:  # type: ignore[no-untyped-def]
    """tol = rtol = 1e-13 at st = 80 is beyond DOP853 in double precision (2e-13 re-integrated
    at the tightest rtol checked): refused with one line that says which tol it can give, and
    that tol is then reached (scipy's residual below it)."""
    import subprocess
    import sys

    from valrod.equilibrium.solver import reach_tolerance

    p = subprocess.run([sys.executable, "-m", "valrod", "solve", "--st", "80", "--phi", "60", "--alpha", "7",
                        "--tol", "1e-13", "--rtol", "1e-13"], capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == "" and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "below what the integrator gives" in p.stderr and "Traceback" not in p.stderr
    given = float(p.stderr.strip().rsplit("use tol >= ", 1)[1])
    assert 1e-13 < given <= 1e-11
    eq = solve(80.0, 60.0, 7.0, guess=long_twisted, options=SolverOptions(tol=given, rtol=1e-13),
               fallback=False)
    out = reach_tolerance(eq)
    assert out.converged and _scipy_residual(out) <= given


def test_a_shape_at_a_node_of_a_state_solved_at_the_integrators_limit() -> None:
    # valrod solve --st 80 --phi 60 --alpha 7 --tol 1e-12 tightens rtol to 4.4e-14: sampling
    # the shape exactly at a node (the thickness does) was an integration over a few ulps,
    # which underflowed its step size: a traceback where the state itself was fine
    from valrod.equilibrium.solver import reach_tolerance
    from valrod.geometry.contact import thickness

    eq = reach_tolerance(solve(80.0, 60.0, 7.0, options=SolverOptions(tol=1e-12)))
    assert eq.converged and eq.options.rtol < 1e-13, eq.message
    nodes = np.linspace(0.0, 1.0, eq.segments + 1)
    states = eq.shape(nodes[:-1]).states
    assert np.array_equal(states, eq.node_states())
    assert 0.0 < thickness(eq).value < math.inf
