"""The rod problem as a value: the fixed-length clamped rod solved by the same shooting and
Newton as the VAL elastica, against the closed form and against the VAL rescaling."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st_

import valrod
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import SolverOptions, Status, planar_guess, solve_problem
from valrod.rod import closed_form
from valrod.rod.problem import FIXED_LENGTH, PROBLEMS, VAL, fixed_length_unknowns, problem_named

TIGHT = SolverOptions(tol=1e-12, rtol=1e-13, atol=1e-14)


def _fixed_guess(d: float, segments: int) -> np.ndarray:
    """The problem's own start: the planar VAL start at st = 1/(1 - d), rescaled."""
    return FIXED_LENGTH.guess({"d": d, "phi": 0.0}, segments, sh.Integration())


@pytest.mark.parametrize("d", [0.01, 0.2, 0.5, 0.8])
def test_fixed_length_planar_force_is_the_elastica_closed_form(d: float) -> None:
    # the clamped-clamped Euler elastica of length l pushed in by d l: T l^2/EI = -16 K(m)^2
    # with d = 2 (1 - E(m)/K(m)) (first symmetric mode), from scipy's elliptic functions
    from scipy import optimize, special

    m = optimize.brentq(lambda m: 2.0 * (1.0 - special.ellipe(m) / special.ellipk(m)) - d, 1e-12, 0.999,
                        xtol=1e-15)
    res = solve_problem(FIXED_LENGTH, {"d": d, "phi": 0.0}, 1.0, _fixed_guess(d, 4) * 1.01, 4, TIGHT)
    assert res.status is Status.CONVERGED, res.message
    # from the problem's own guess, without one given
    plain = solve_problem(FIXED_LENGTH, {"d": d, "phi": 0.0}, segments=4, options=TIGHT)
    assert plain.status is Status.CONVERGED, plain.message
    assert FIXED_LENGTH.output("T", plain.u) == pytest.approx(FIXED_LENGTH.output("T", res.u), rel=1e-10)
    T = FIXED_LENGTH.output("T", res.u)
    assert T == pytest.approx(-16.0 * special.ellipk(m) ** 2, rel=1e-9)
    assert abs(FIXED_LENGTH.output("Q", res.u)) < 1e-10
    # the same force from closed_form's VAL scaling: T_l = T_L st^2
    st = 1.0 / (1.0 - d)
    assert T == pytest.approx(closed_form.planar_axial_force(st) * st**2, rel=1e-9)


@pytest.mark.parametrize(("st", "phi"), [(1.5, 2.0), (2.5, 6.0), (4.0, -3.0)])
def test_fixed_length_spatial_state_is_the_rescaled_val_state(st: float, phi: float) -> None:
    eq = valrod.solve(st, phi, options=TIGHT)
    assert eq.converged
    u0 = fixed_length_unknowns(eq.unknowns, st)
    start = u0 + 1e-3 * np.sin(np.arange(u0.size))  # off the solution, not along the symmetry
    res = solve_problem(FIXED_LENGTH, {"d": 1.0 - 1.0 / st, "phi": phi}, eq.alpha, start, eq.segments, TIGHT)
    assert res.status is Status.CONVERGED, res.message
    assert FIXED_LENGTH.output("Q", res.u) == pytest.approx(eq.Q * st, rel=1e-9, abs=1e-12)
    assert FIXED_LENGTH.output("T", res.u) == pytest.approx(eq.T * st**2, rel=1e-9)
    # the shape and the loads at every node, up to the rotation about x that the phase
    # condition leaves free: x and the distance from the axis, F1 and |F|, M1 and |M|,
    # against the VAL state's own nodes scaled by hand (F st^2, M st, r / st)
    a = sh.node_states(res.u, eq.segments)
    b = sh.node_states(eq.unknowns, eq.segments)
    np.testing.assert_allclose(a[:, 10], b[:, 10] / st, atol=1e-9)
    np.testing.assert_allclose(np.hypot(a[:, 11], a[:, 12]), np.hypot(b[:, 11], b[:, 12]) / st, atol=1e-9)
    for k, scale in ((0, st**2), (3, st)):  # F1, M1
        np.testing.assert_allclose(a[:, k], b[:, k] * scale, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(a[:, k:k + 3], axis=1),
                                   np.linalg.norm(b[:, k:k + 3], axis=1) * scale, rtol=1e-9, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(d=st_.floats(0.02, 0.7), phi=st_.floats(-8.0, 8.0), alpha=st_.floats(0.3, 3.0),
       seed=st_.integers(0, 2**31 - 1))
def test_fixed_length_control_columns_are_the_derivatives(d: float, phi: float, alpha: float,
                                                         seed: int) -> None:
    # d residual / d control by central differences, at an arbitrary (non-equilibrium) state
    rng = np.random.default_rng(seed)
    u = _fixed_guess(d, 3) + 0.05 * rng.standard_normal(sh.n_unknowns(3))
    integ = sh.Integration(rtol=1e-12, atol=1e-13)
    system = sh.Shooting(FIXED_LENGTH, alpha, 3, integ)
    ev = system.evaluate(u, {"d": d, "phi": phi}, None)
    assert ev.ok
    for name, h in (("d", 1e-6), ("phi", 1e-6)):
        p_hi = {"d": d, "phi": phi, name: (d if name == "d" else phi) + h}
        p_lo = {"d": d, "phi": phi, name: (d if name == "d" else phi) - h}
        fd = (system.evaluate(u, p_hi, ev.grids, False).residual
              - system.evaluate(u, p_lo, ev.grids, False).residual) / (2 * h)
        np.testing.assert_allclose(ev.column(name), fd, atol=1e-7 * max(1.0, float(np.abs(fd).max())))


def test_fixed_length_spurious_root_is_the_rotation_by_phi_plus_two_pi() -> None:
    # the straight rod twisted uniformly by phi + 2 pi ends at q(1) = -(sleeve quaternion of phi)
    phi = 1.3
    turn = phi + 2.0 * math.pi
    y1 = np.zeros(13)
    y1[6:8] = math.cos(turn / 2), math.sin(turn / 2)
    y1[10] = 0.9
    params = {"d": 0.1, "phi": phi}
    assert np.max(np.abs(FIXED_LENGTH.end_residual(y1, params))) < 1e-15
    assert FIXED_LENGTH.spurious(y1, params)
    y1[6:8] = math.cos(phi / 2), math.sin(phi / 2)
    assert not FIXED_LENGTH.spurious(y1, params)


def test_problems_name_their_controls_loads_and_bad_values() -> None:
    assert VAL.control_names == ("st", "phi")
    assert FIXED_LENGTH.control_names == ("d", "phi")
    assert (VAL.control("st").load, VAL.control("phi").load) == ("pull", "torque")
    assert list(PROBLEMS.values()) == [VAL, FIXED_LENGTH]
    assert pickle.loads(pickle.dumps(FIXED_LENGTH)) is FIXED_LENGTH  # crosses to workers by its key
    with pytest.raises(ValueError, match="the problems are val, fixed_length"):
        problem_named("ring")
    with pytest.raises(ValueError, match="controls are st, phi"):
        VAL.control("d")
    assert VAL.inadmissible({"st": 0.9, "phi": 0.0}) is not None
    assert VAL.inadmissible({"st": math.nan, "phi": 0.0}) is not None
    assert FIXED_LENGTH.inadmissible({"d": 1.0, "phi": 0.0}) is not None
    assert FIXED_LENGTH.inadmissible({"d": -0.1, "phi": 0.0}) is not None
    assert FIXED_LENGTH.inadmissible({"d": 0.3, "phi": 0.0}) is None
    with pytest.raises(ValueError, match="no value for the control d"):
        solve_problem(FIXED_LENGTH, {"phi": 0.0}, 1.0, _fixed_guess(0.2, 2), 2)
    with pytest.raises(ValueError, match="end shortening d = 1.5"):
        solve_problem(FIXED_LENGTH, {"d": 1.5, "phi": 0.0}, 1.0, _fixed_guess(0.2, 2), 2)
    with pytest.raises(ValueError, match="u0 has 19 unknowns; 3 segments need 32"):
        solve_problem(FIXED_LENGTH, {"d": 0.2, "phi": 0.0}, 1.0, _fixed_guess(0.2, 2), 3)


def test_val_problem_through_the_generic_solver_is_solve() -> None:
    eq = valrod.solve(2.0, 4.0, options=TIGHT)
    res = solve_problem(VAL, {"st": 2.0, "phi": 4.0}, 1.0, eq.unknowns * (1 + 1e-4), eq.segments, TIGHT)
    assert res.status is Status.CONVERGED
    assert VAL.output("Q", res.u) == pytest.approx(eq.Q, rel=1e-10)
    assert VAL.output("T", res.u) == pytest.approx(eq.T, rel=1e-10)


def test_a_control_in_both_the_rate_and_the_end_conditions_has_both_in_its_column() -> None:
    # a made-up problem: the rod's length 2c (rate 2c, d rate/dc = 2) pushed to x = c at the
    # sleeve; its c column must be d/dc of the residual through the flow and the end row
    import dataclasses

    from valrod.rod.problem import Control

    def end(y1, p):
        return np.array([y1[10] - p["c"], y1[11], y1[12], y1[8], y1[9],
                         y1[7] * math.cos(p["phi"] / 2) - y1[6] * math.sin(p["phi"] / 2)])

    def end_jac(y1, p):
        B, d = VAL.end_jacobian(y1, p)
        dc = np.zeros(6)
        dc[0] = -1.0
        return B, {"phi": d["phi"], "c": dc}

    made_up = dataclasses.replace(VAL, key="made_up", controls=(Control("c", "c", "-", "-"), VAL.controls[1]),
                                  rate=lambda p: 2.0 * p["c"], rate_derivative={"c": 2.0},
                                  end_residual=end, end_jacobian=end_jac)
    u = planar_guess(2.4, 3) + 0.02 * np.cos(np.arange(sh.n_unknowns(3)))
    system = sh.Shooting(made_up, 1.3, 3, sh.Integration(rtol=1e-12, atol=1e-13))
    p0 = {"c": 1.2, "phi": 0.7}
    ev = system.evaluate(u, p0, None)
    for name in ("c", "phi"):
        h = 1e-6
        hi = system.evaluate(u, {**p0, name: p0[name] + h}, ev.grids, False).residual
        lo = system.evaluate(u, {**p0, name: p0[name] - h}, ev.grids, False).residual
        fd = (hi - lo) / (2 * h)
        np.testing.assert_allclose(ev.column(name), fd, atol=1e-7 * max(1.0, float(np.abs(fd).max())))
    assert np.any(ev.column("c")[:-6] != 0.0) and ev.column("c")[-6] != 0.0  # both parts there


# ---------------------------------------------------------------- continuation of any problem
def _fixed_start(st: float, options: SolverOptions) -> valrod.Equilibrium:
    """The planar fixed-length state at d = 1 - 1/st, as an Equilibrium of that problem."""
    from valrod.equilibrium.solver import equilibrium_from

    res = solve_problem(FIXED_LENGTH, {"d": 1.0 - 1.0 / st, "phi": 0.0}, 1.0, segments=4, options=options)
    assert res.status is Status.CONVERGED, res.message
    return equilibrium_from(res, 1.0, options, FIXED_LENGTH)


def test_twist_path_of_the_fixed_length_rod_is_the_val_path_rescaled() -> None:
    """The same continuation code traces the fixed-length rod in phi at d = 1/2: its folds
    are at the VAL path's phi (phi is the same angle in both scalings), and on phi = k pi
    Q_l = Q st, T_l = T st^2 (st = 2)."""
    from valrod.paths.continuation import ContinuationOptions, run

    opts = ContinuationOptions(bounds=(0.0, 14.0), milestone_spacing=math.pi, solver=TIGHT)
    val, stop_v = run(valrod.solve(2.0, 0.0, options=TIGHT), "phi", 1, opts)
    fixed, stop_f = run(_fixed_start(2.0, TIGHT), "phi", 1, opts)
    assert stop_v.kind.value == stop_f.kind.value == "bound"
    assert all(p.eq.problem is FIXED_LENGTH and p.eq.converged for p in fixed)
    assert all(math.isnan(p.eq.st) and p.eq.params["d"] == 0.5 for p in fixed)

    def special(pts: list, kind: str) -> list:
        return [p for p in pts if p.special == kind and p.special_status == "converged"]

    folds_v, folds_f = special(val, "fold"), special(fixed, "fold")
    assert len(folds_v) == len(folds_f) >= 1
    for a, b in zip(folds_v, folds_f):
        assert b.lam == pytest.approx(a.lam, rel=1e-8)
        assert b.eq.Q == pytest.approx(a.eq.Q * 2.0, rel=1e-7)
    marks_v, marks_f = special(val, "milestone"), special(fixed, "milestone")
    assert [p.lam for p in marks_f] == [p.lam for p in marks_v] and len(marks_v) >= 8
    for a in marks_v:  # each on the other path, the same state (the phi = k pi met on both)
        b = min((p for p in marks_f if p.lam == a.lam), key=lambda p: abs(p.eq.Q - 2.0 * a.eq.Q))
        assert b.eq.Q == pytest.approx(a.eq.Q * 2.0, rel=1e-9, abs=1e-10)
        assert b.eq.T == pytest.approx(a.eq.T * 4.0, rel=1e-9)


def test_path_in_the_end_shortening_lands_where_the_val_path_in_st_does() -> None:
    """The fixed-length rod continued in its own control d (at phi = 1) meets the VAL
    path in st at st = 1/(1 - d): the same states, rescaled; and it stops at its own bound
    of d, read from the problem."""
    from valrod.paths.continuation import ContinuationOptions, run

    ds = (0.4, 0.5, 0.6)
    sts = tuple(1.0 / (1.0 - d) for d in ds)
    start_v = valrod.solve(1.5, 1.0, options=TIGHT)
    from valrod.equilibrium.solver import equilibrium_from

    u0 = fixed_length_unknowns(start_v.unknowns, 1.5)
    res = solve_problem(FIXED_LENGTH, {"d": 1.0 - 1.0 / 1.5, "phi": 1.0}, 1.0, u0, start_v.segments, TIGHT)
    start_f = equilibrium_from(res, 1.0, TIGHT, FIXED_LENGTH)
    val, _ = run(start_v, "st", 1, ContinuationOptions(bounds=(1.0, 2.6), milestones=sts, solver=TIGHT))
    fixed, stop = run(start_f, "d", 1, ContinuationOptions(bounds=(0.0, 0.62), milestones=ds, solver=TIGHT))
    assert stop.kind.value == "bound" and fixed[-1].lam == 0.62
    for st, d in zip(sts, ds):
        (a,) = [p for p in val if p.special == "milestone" and p.lam == pytest.approx(st, rel=1e-14)]
        (b,) = [p for p in fixed if p.special == "milestone" and p.lam == d]
        assert b.eq.Q == pytest.approx(a.eq.Q * st, rel=1e-9)
        assert b.eq.T == pytest.approx(a.eq.T * st**2, rel=1e-9)
        assert b.eq.params == {"d": d, "phi": 1.0}
        # its shape, integrated at its own rate (1, not st): the VAL shape scaled by the
        # rod's length l = st L, up to the rotation about x that the phase condition fixes
        ra, rb = a.eq.shape(9).position, b.eq.shape(9).position * st
        assert np.allclose(rb[:, 0], ra[:, 0], atol=1e-8)
        assert np.allclose(np.hypot(rb[:, 1], rb[:, 2]), np.hypot(ra[:, 1], ra[:, 2]), atol=1e-8)
    with pytest.raises(ValueError, match="controls of the fixed-length clamped rod"):
        run(start_f, "st", 1)
