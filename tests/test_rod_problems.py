"""Any rod problem (valrod.rod.model, issue 29) against truths that are not our code: closed forms
(Greenhill's heavy column, Euler's loads, Prandtl's lateral-torsional buckling, the circular
arc), energy identities, the VAL elastica's own solver, and scipy's DOP853 on a numpy model of
the rod written here."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import jv

from valrod.equilibrium.rod3d import Shooting, natural_guess, newton
from valrod.equilibrium.rod_state import solve_problem
from valrod.rod.model import Clamp, Free, Pin, Rod, RodProblem, Section, Sleeve
from valrod.studies.rod_study import follow, solve


def greenhill() -> float:
    """q L^3 / B of the heavy column clamped at its base: (9/4) j^2, j the first zero of J_{-1/3}."""
    j = brentq(lambda x: jv(-1.0 / 3.0, x), 1.0, 2.5)
    return 2.25 * j * j


def heavy_column(q: float) -> RodProblem:
    return RodProblem(Rod(bending=(1.0, 1.5), weight=q), Clamp(tangent=(0, 0, 1), normal=(1, 0, 0)), Free())


def test_heavy_column_buckles_at_greenhills_load_and_its_post_buckled_branch_keeps_the_work_identity():
    qc = greenhill()
    path = follow(heavy_column(7.0), "rod.weight", 9.0, switch=True)
    assert path.stop.kind.complete
    branch = [r for r in path.special if r.kind == "branch"]
    assert len(branch) == 1
    assert branch[0].state.parameters["rod.weight"] == pytest.approx(qc, abs=1e-6)
    before = [r for r in path.rows if r.kind is None and r.state.parameters["rod.weight"] < qc - 1e-3]
    assert before and all(r.stability.stable for r in before)
    assert all(r.state.outputs()["end.position"][1] == pytest.approx(0.0, abs=1e-9) for r in before)
    i = path.rows.index(branch[0])
    after = [r for r in path.rows[i + 1:] if r.kind is None]
    # the straight state above qc is unstable; the buckled branch, supercritical, is stable
    assert not heavy_column_straight_stability(8.5)
    assert after and all(r.stability.stable for r in after)
    assert abs(after[-1].state.outputs()["end.position"][1]) > 0.3  # buckled about the weak axis d2 = x
    assert abs(after[-1].state.outputs()["end.position"][0]) < 1e-9
    # d(U + V)/dq = V/q at an equilibrium (V = -q int d . r ds is linear in q), by central
    # differences of states re-solved on the buckled branch at q +- 1e-4
    for row in after[len(after) // 3:: max(1, len(after) // 3)]:
        q = row.state.parameters["rod.weight"]
        total = []
        for dq in (-1e-4, 1e-4):
            st = solve_problem(heavy_column(q + dq), x0=row.state.x, shooting=row.state.shooting)
            assert st.converged
            total.append(st.outputs()["energy"] + st.outputs()["load_potential"])
        slope = (total[1] - total[0]) / 2e-4
        assert slope == pytest.approx(row.state.outputs()["load_potential"] / q, abs=1e-7)


def heavy_column_straight_stability(q: float) -> bool | None:
    state, stab = solve(heavy_column(q))
    assert state.converged
    return stab.stable


@pytest.mark.slow
def test_the_paper_rod_as_a_problem_is_the_val_elastica():
    import valrod
    from valrod.equilibrium.loads import strain_energy

    for stv, phi in ((2.0, 1.0), (1.5, 3.0)):
        problem = RodProblem(Rod(length=stv), Clamp(normal=(0, 1, 0)),
                             Sleeve(position=(1, 0, 0), normal=(0, 1, 0), twist=phi))
        state, _ = solve(problem)
        ref = valrod.solve(stv, phi)
        U = strain_energy(ref)
        out = state.outputs()
        if abs(out["energy"] - U) > 1e-6:  # another state at the same (st, phi): follow from 0
            path = follow(problem.with_value("end.twist", 0.0), "end.twist", phi)
            out = path.rows[-1].state.outputs()
        assert out["energy"] == pytest.approx(U, abs=1e-9)
        assert out["end.moment"][0] == pytest.approx(ref.Q, abs=1e-9)
        assert out["end.force"][0] == pytest.approx(ref.T, abs=1e-9)


@pytest.mark.slow
def test_clamped_clamped_strip_buckles_about_its_weak_axis_at_four_pi_squared():
    problem = RodProblem(Rod(bending=(1.0, 2.0)), Clamp(normal=(0, 1, 0)),
                         Sleeve(position=(1, 0, 0), normal=(0, 1, 0)))
    path = follow(problem, "rod.length", 1.005, switch=True)
    branch = [r for r in path.special if r.kind == "branch"]
    assert branch
    assert branch[0].state.outputs()["end.force"][0] == pytest.approx(-4 * math.pi**2, abs=1e-8)
    mid = path.rows[-1].state.sample(4)[1]
    assert np.max(np.abs(mid[:, 12])) > 1e-3 and np.max(np.abs(mid[:, 11])) < 1e-9  # in z, not y


def test_pinned_pinned_rod_buckles_at_eulers_load():
    problem = RodProblem(Rod(bending=(1.0, 2.0)), Pin(), Pin(position=(1, 0, 0)))
    path = follow(problem, "rod.length", 1.005, switch=True)
    branch = [r for r in path.special if r.kind == "branch"]
    assert branch
    assert branch[0].state.outputs()["end.force"][0] == pytest.approx(-math.pi**2, abs=1e-8)


def test_cantilever_under_a_dead_axial_load_buckles_at_a_quarter_of_eulers():
    problem = RodProblem(Rod(bending=(1.0, 1.3)), Clamp(), Free())
    path = follow(problem, "end.force[0]", -3.5)
    loads = [r.state.parameters["end.force[0]"] for r in path.special if r.kind == "branch"]
    assert loads == pytest.approx([-math.pi**2 / 4, -1.3 * math.pi**2 / 4], abs=1e-10)
    stable = [r.stability.stable for r in path.rows if r.kind is None]
    loads_all = [r.state.parameters["end.force[0]"] for r in path.rows if r.kind is None]
    assert all(s == (f > -math.pi**2 / 4) for s, f in zip(stable, loads_all))


def test_strip_cantilever_buckles_laterally_at_prandtls_load():
    gamma = 2 * brentq(lambda x: jv(-0.25, x), 1.5, 2.5)  # P L^2 / sqrt(B C) = 4.0126
    found = []
    for strong in (1e3, 1e4):
        problem = RodProblem(Rod(bending=(1.0, strong)), Clamp(normal=(0, 1, 0)), Free(force=(0, -3.9, 0)))
        path = follow(problem, "end.force[1]", -4.1)
        found.append(-[r.state.parameters["end.force[1]"] for r in path.special if r.kind == "branch"][0])
    # the strong axis' flexibility raises the load by O(1/B3): extrapolated to B3 -> infinity
    assert found[1] + (found[1] - found[0]) / 9 == pytest.approx(gamma, abs=1e-5)


@pytest.mark.parametrize("k0, M", [(2.0, 0.0), (1.5, 0.7), (0.0, -1.2)])
def test_a_naturally_curved_rod_is_a_circular_arc_and_an_end_moment_adds_m_over_b(k0: float, M: float):
    B = 1.7
    problem = RodProblem(Rod(bending=(B, 3.0), torsion=0.9, curvature=(0.0, k0, 0.0)),
                         Clamp(normal=(0, 1, 0)), Free(moment=(0.0, M, 0.0)))
    state, _ = solve(problem)
    k = k0 + M / B
    x, y, z = state.outputs()["end.position"]
    expect = (math.sin(k) / k, 0.0, -(1 - math.cos(k)) / k) if k else (1.0, 0.0, 0.0)
    assert (x, y, z) == pytest.approx(expect, abs=1e-10)


def test_the_base_torque_is_the_derivative_of_the_energy_along_a_twist_path():
    problem = RodProblem(Rod(torsion=0.7, curvature=(0.0, 3.0, 0.0)), Clamp(normal=(0, 1, 0)),
                         Free(force=(0.0, 0.0, -2.0)))
    path = follow(problem, "start.twist", 2 * math.pi)
    assert path.stop.kind.complete
    rows = [r for r in path.rows if r.kind is None]
    for row in rows[:: max(1, len(rows) // 6)]:
        phi = row.state.parameters["start.twist"]
        total = []
        for d in (-1e-4, 1e-4):
            st = solve_problem(problem.with_value("start.twist", phi + d), x0=row.state.x,
                               shooting=row.state.shooting)
            total.append(st.outputs()["energy"] + st.outputs()["load_potential"])
        torque = float(np.dot(row.state.outputs()["start.moment"], row.state.outputs()["start.tangent"]))
        assert (total[1] - total[0]) / 2e-4 == pytest.approx(torque, abs=1e-6)


# an independent model of the rod (numpy, scipy's DOP853): n space frame, m body frame


def _rot(q: np.ndarray) -> np.ndarray:
    a, b, c, d = q / np.linalg.norm(q)
    return np.array([[a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
                     [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
                     [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d]])


def _model(rod: Rod):
    length = rod.length
    K = np.array([rod.torsion, *rod.bending])
    u0 = np.array(rod.curvature)
    f = rod.weight * np.array(rod.weight_direction) / np.linalg.norm(rod.weight_direction)

    def rhs(_s: float, y: np.ndarray) -> np.ndarray:
        n, m, q = y[0:3], y[3:6], y[6:10]
        u = u0 + m / K
        R = _rot(q)
        nb = R.T @ n
        dq = 0.5 * np.array([-q[1:] @ u, *(q[0] * u + np.cross(q[1:], u))])
        return length * np.concatenate((-f, np.cross(m, u) + np.cross(nb, [1.0, 0, 0]), dq, R[:, 0]))

    return rhs


ROD = st.builds(lambda L, b2, b3, c, k, w, wd: Rod(length=L, bending=(b2, b3), torsion=c, curvature=k,
                                                     weight=w, weight_direction=wd),
                st.floats(0.5, 2.0), st.floats(0.5, 2.0), st.floats(0.5, 2.0), st.floats(0.3, 2.0),
                st.tuples(*[st.floats(-1.5, 1.5)] * 3), st.floats(-3.0, 3.0),
                st.sampled_from([(0, 0, -1.0), (1.0, 0, 0), (0.3, -0.5, 0.8)]))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(rod=ROD, force=st.tuples(*[st.floats(-1.5, 1.5)] * 3), moment=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
       tangent=st.sampled_from([(1.0, 0, 0), (0, 0, 1.0), (0.6, 0.8, 0)]))
def test_any_cantilever_state_is_an_equilibrium_by_scipys_dop853(rod, force, moment, tangent):
    problem = RodProblem(rod, Clamp(tangent=tangent), Free(force=force, moment=moment))
    state, _ = solve(problem)
    assert state.converged
    sc = problem.scales()
    y0 = state.node_states()[0] * np.repeat([sc.force, sc.moment, 1.0, sc.length], [3, 3, 4, 3])
    sol = solve_ivp(_model(rod), (0.0, 1.0), y0, method="DOP853", rtol=1e-13, atol=1e-13)
    y1 = sol.y[:, -1]
    residual = np.concatenate((y1[0:3] - np.array(force), _rot(y1[6:10]) @ y1[3:6] - np.array(moment)))
    assert np.max(np.abs(residual)) < 1e-9 * max(1.0, float(np.max(np.abs(y1[0:6]))))
    t = np.array(tangent) / np.linalg.norm(tangent)
    assert np.allclose(y0[10:13], 0.0) and np.allclose(_rot(y0[6:10])[:, 0], t)


def _orders(residuals: list[float]) -> list[float]:
    r = [x for x in residuals if x > 1e-13]
    return [math.log(r[i + 1]) / math.log(r[i]) for i in range(len(r) - 1) if r[i] < 1e-2]


@pytest.mark.parametrize("symmetric", [False, True])
def test_newton_converges_quadratically_with_and_without_the_symmetry(symmetric: bool):
    if symmetric:  # the VAL elastica: the orbit about the span, fixed by the phase row
        problem = RodProblem(Rod(length=1.5), Clamp(normal=(0, 1, 0)), Sleeve(position=(1, 0, 0), twist=2.0))
    else:
        problem = RodProblem(Rod(bending=(1.0, 1.4), curvature=(0.2, 0.5, 0.0)), Clamp(),
                             Free(force=(0, 0, -2.0)))
    sh = Shooting.of(problem)
    assert bool(sh.symmetry) == symmetric
    v = sh.layout.vector()
    if symmetric:
        state, _ = solve(problem)
        x0 = state.x + 1e-3 * np.sin(np.arange(state.x.size))
    else:
        x0 = natural_guess(sh, v)
    sol = newton(sh, x0, v)
    assert sol.converged
    orders = _orders(sol.residuals)
    assert orders and max(orders) > 1.8  # quadratic: log r_{k+1} / log r_k -> 2


def test_sections_and_their_keys():
    rod = Rod(sections=(Section(0.5, bending=(1.0, 1.0), curvature=(0, 2.0, 0)),
                        Section(0.5, bending=(2.0, 2.0))))
    problem = RodProblem(rod, Clamp(normal=(0, 1, 0)), Free())
    state, _ = solve(problem)
    # the first half an arc of curvature 2, the second straight along its end tangent
    x, _, z = state.outputs()["end.position"]
    a = 2.0 * 0.5
    assert x == pytest.approx(math.sin(a) / 2 + 0.5 * math.cos(a), abs=1e-10)
    assert z == pytest.approx(-(1 - math.cos(a)) / 2 - 0.5 * math.sin(a), abs=1e-10)
    assert "rod.sections[1].bending[0]" in problem.values()
    assert problem.with_value("rod.sections[0].curvature[1]", 1.0).rod.sections[0].curvature[1] == 1.0


def test_an_isotropic_heavy_column_and_euler_column_have_their_double_modes_found():
    qc = greenhill()
    column = RodProblem(Rod(weight=7.0), Clamp(tangent=(0, 0, 1)), Free())
    assert Shooting.of(column).symmetry  # symmetric about its axis: every straight mode is double
    path = follow(column, "rod.weight", 8.5)
    (bp,) = path.special
    assert bp.kind == "branch" and bp.state.parameters["rod.weight"] == pytest.approx(qc, abs=1e-6)
    for q, stable, index in ((7.5, True, 0), (8.5, False, 2)):
        _, stab = solve(column.with_value("rod.weight", q))
        assert stab.stable is stable and stab.index == index
    euler = follow(RodProblem(Rod(), Clamp(), Free()), "end.force[0]", -3.0)
    assert [r.state.parameters["end.force[0]"] for r in euler.special] == pytest.approx([-math.pi**2 / 4],
                                                                                         abs=1e-10)


def _natural_end(rod: Rod) -> tuple[np.ndarray, np.ndarray]:
    """Where the rod's natural shape (no load) from the clamp at the origin along x ends: r, R."""
    y0 = np.zeros(13)
    y0[6] = 1.0
    unloaded = Rod(length=rod.length, bending=rod.bending, torsion=rod.torsion, curvature=rod.curvature)
    y1 = solve_ivp(_model(unloaded), (0.0, 1.0), y0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    return y1[10:13], _rot(y1[6:10])


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True,
          phases=(Phase.explicit, Phase.generate))
@given(rod=ROD, kind=st.sampled_from(["clamp", "pin"]), slack=st.floats(0.03, 0.15),
       shift=st.tuples(*[st.floats(-0.03, 0.03)] * 3), turn=st.floats(-0.2, 0.2))
def test_any_held_rod_is_an_equilibrium_by_scipys_dop853(rod: Rod, kind: str, slack: float, shift: tuple,
                                                         turn: float):
    """The end held near where the natural shape ends, the span shortened (an inextensible rod
    under a load needs slack between two held ends)."""
    r1, R1 = _natural_end(rod)
    target = r1 * (1 - slack) + np.array(shift)
    c, s = math.cos(turn), math.sin(turn)
    frame = R1 @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    end = Clamp(position=tuple(target), tangent=tuple(frame[:, 0]), normal=tuple(frame[:, 1])) \
        if kind == "clamp" else Pin(position=tuple(target))
    problem = RodProblem(rod, Clamp(), end)
    state, _ = solve(problem)
    assert state.converged
    sc = problem.scales()
    y0 = state.node_states()[0] * np.repeat([sc.force, sc.moment, 1.0, sc.length], [3, 3, 4, 3])
    y1 = solve_ivp(_model(rod), (0.0, 1.0), y0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    size = max(1.0, float(np.max(np.abs(y1[0:6]))))
    assert np.max(np.abs(y1[10:13] - target)) < 1e-9 * size
    if kind == "clamp":
        assert np.max(np.abs(_rot(y1[6:10]) - frame)) < 1e-9 * size
    else:
        assert np.max(np.abs(y1[3:6])) < 1e-9 * size


def _changes_only_at_special_points(path) -> None:
    """The fold rule's cross-check: along a path, the stability verdict changes only across a
    fold or a branch point (a row of that kind beside the change)."""
    rows = path.rows
    for i in range(1, len(rows)):
        a, b = rows[i - 1].stability.stable, rows[i].stability.stable
        if a is None or b is None or a == b:
            continue
        near = {r.kind for r in rows[max(0, i - 2): i + 2]}
        assert near & {"fold", "branch"}, (i, rows[i].state.parameters[path.control])


def test_stability_changes_only_at_folds_and_branch_points():
    for path in (follow(heavy_column(7.0), "rod.weight", 12.5),
                 follow(RodProblem(Rod(bending=(1.0, 1.3)), Clamp(), Free()), "end.force[0]", -3.5)):
        assert path.stop.kind.complete
        _changes_only_at_special_points(path)
    # a strongly pre-curved tube under a tip load snaps as its base turns: a fold pair a turn
    snapping = follow(RodProblem(Rod(torsion=0.7, curvature=(0.0, 6.0, 0.0)), Clamp(normal=(0, 1, 0)),
                                 Free(force=(0.0, 0.0, -8.0))), "start.twist", 2 * math.pi, max_points=150)
    assert sum(r.kind == "fold" for r in snapping.rows) >= 3
    assert {r.stability.stable for r in snapping.rows} == {True, False}
    _changes_only_at_special_points(snapping)


def test_an_isotropic_pinned_pinned_column_buckles_at_eulers_load_and_goes_on_buckled():
    # two generators (the rod turned whole, its sections spun) coincide on the straight state
    problem = RodProblem(Rod(length=2.0, bending=(3.0, 3.0), torsion=2.0), Pin(), Pin(position=(2, 0, 0)))
    path = follow(problem, "end.position[0]", 1.95)
    assert path.stop.kind.complete
    (bp,) = path.special
    assert bp.kind == "branch"
    assert bp.state.outputs()["end.force"][0] == pytest.approx(-math.pi**2 * 3.0 / 4.0, abs=1e-8)
    assert path.rows[-1].state.parameters["end.position[0]"] == pytest.approx(1.95, abs=1e-12)
