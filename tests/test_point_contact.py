"""Issue 12, section 3: the path past first contact, with one frictionless point contact.

Truths from outside the contact solver: the free path (the contact branch must start on it
at the onset, with f = 0, and rejoin it where f returns to 0), the energy identity
Q = dU/dphi (finite differences of the strain energy along the contact branch: the contact
force does no work on a chord of fixed length), an independent integrator (scipy's DOP853
across the force jumps, from the clamp to the sleeve), the contact's own geometry (chord
2r, normal to both tangents), a brute-force closest approach on a fine sampling (where the
contact spreads), the Calugareanu identity (the rod never passes through itself on the
contact branch) and the Jacobian against central differences.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st_

from valrod.equilibrium import contact_state
from valrod.equilibrium.solver import SolverOptions
from valrod.geometry import point_contact as pc
from valrod.paths.branch import Branch
from valrod.rod.equations import rhs, rotation_matrix, twist_quaternion
from valrod.stability import stability_of
from valrod.studies import twist_path

RADIUS = 0.02


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "valrod", *args], capture_output=True, text=True,
                          timeout=600)


def _onset(st: float, options: SolverOptions | None = None) -> tuple[object, pc.ContactState]:
    """The free path's first contact (a PathPoint-like special point and its equilibrium) and
    the contact state built on it."""
    br = twist_path(st, both=False, radius=RADIUS, classify=False, topology=False)
    (sp,) = br.specials("contact")
    eq = br.equilibrium(sp.index)
    if options is not None:
        eq = replace(eq, options=options)
    return sp, pc.onset_state(eq, RADIUS, sp.info["s1"], sp.info["s2"], options)


@pytest.fixture(scope="module")
def st3() -> tuple[object, pc.ContactState, pc.ContactPath]:
    sp, onset = _onset(3.0)
    return sp, onset, pc.follow_contact(onset, 0)


def test_the_onset_is_the_free_state_with_no_force(st3) -> None:  # type: ignore[no-untyped-def]
    sp, onset, _ = st3
    assert onset.converged and abs(onset.Q - sp.Q) < 1e-9 and abs(onset.T - sp.T) < 1e-9
    # from a guess that presses (f = 0.5) and is off by 1e-3 in s1, s2, Newton comes back to
    # the free state at the contact: f = 0 there, where the free path has thickness r
    x = onset.unknowns.copy()
    x[-3:] += (1e-3, -1e-3, 0.5)
    again = pc.solve_contact(x, onset.st, onset.phi, onset.alpha, RADIUS, onset.mesh)
    assert again.converged and abs(again.f) < 1e-9
    assert abs(again.s1 - sp.info["s1"]) < 1e-7 and abs(again.s2 - sp.info["s2"]) < 1e-7
    assert abs(again.Q - sp.Q) < 1e-9 and abs(again.chord["chord_error"]) < 1e-9


def test_contact_rows_press_on_a_chord_of_2r_normal_to_the_rod(st3) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    assert len(path.points) > 20
    for p in path.points:
        s = p.state
        assert s.converged and s.residual < 1e-10 and abs(s.unfolding) < 1e-10
        assert s.f >= 0.0
        c = contact_state.chord_facts(s)
        assert abs(c["chord_error"]) < 1e-9 and abs(c["cos1"]) < 1e-9 and abs(c["cos2"]) < 1e-9
        assert 0.0 < s.s1 < s.s2 < 1.0
    assert max(p.state.f for p in path.points) > 10.0  # far past the onset


def _independent_end(s: pc.ContactState) -> np.ndarray:
    """r(1) and q(1) from scipy's DOP853 across the two force jumps, from F(0), M(0) and f;
    the chord n from this integration's own r(s1), r(s2) (a fixed point: n is needed at s1
    before r(s2) is known)."""
    from scipy.integrate import solve_ivp

    def shoot(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = np.concatenate((s.unknowns[0:6], [1.0, 0, 0, 0], [0.0, 0, 0]))
        at = []
        for a, b, sign in ((0.0, s.s1, 1.0), (s.s1, s.s2, -1.0), (s.s2, 1.0, 0.0)):
            sol = solve_ivp(lambda _s, z: rhs(z, s.st, s.alpha), (a, b), y, method="DOP853", rtol=1e-12,
                            atol=1e-13)
            y = sol.y[:, -1].copy()
            at.append(y[10:13].copy())
            if sign:  # n(s+) = n(s-) + sign f n in space; F = R^T n in the body frame
                R = rotation_matrix(y[6:10] / np.linalg.norm(y[6:10]))
                y[0:3] += sign * s.f * (R.T @ n)
        chord = at[1] - at[0]
        return y, chord / np.linalg.norm(chord)

    pts = s.shape(np.array([s.s1, s.s2])).position
    n = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
    y, n_own = shoot(n)
    # the chord of this integration agrees with the solver's to the integration accuracy
    # (it is not iterated to its own fixed point: that iteration drifts, the end condition
    # being far more sensitive to n than n is to the end)
    assert np.max(np.abs(n_own - n)) < 1e-8
    return y


def test_an_independent_integrator_meets_the_sleeve(st3) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    for p in path.points[5::10]:
        y = _independent_end(p.state)
        q = twist_quaternion(p.state.phi)
        assert np.max(np.abs(y[10:13] - [1.0, 0.0, 0.0])) < 1e-7
        assert min(np.max(np.abs(y[6:10] - q)), np.max(np.abs(y[6:10] + q))) < 1e-7


def test_torque_is_the_derivative_of_the_energy_on_the_contact_branch(st3) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    checked = 0
    for p in path.points[2:-2]:
        slope = p.dQ / p.tangent_lam
        if abs(p.tangent_lam) < 0.05 or not math.isfinite(slope):
            continue  # near a fold phi +- h may have no neighbour on the branch
        U = []
        for h in (-1e-4, 1e-4):
            guess = p.state.unknowns + h / p.tangent_lam * p.tangent_x
            s = pc.solve_contact(guess, p.state.st, p.state.phi + h, p.state.alpha, RADIUS, p.state.mesh)
            assert s.converged
            U.append(pc.strain_energy(s))
        dU = (U[1] - U[0]) / 2e-4
        assert abs(dU - p.state.Q) <= 1e-6 * max(1.0, abs(p.state.Q))
        checked += 1
    assert checked >= 10


def test_the_branch_leaves_with_f_growing_and_rejoins_the_free_path_where_f_is_0(st3) -> None:  # type: ignore[no-untyped-def]
    sp, onset, path = st3
    mid = path.points[len(path.points) // 3].state
    back = pc.follow_contact(mid, 0, direction=-1)
    assert back.stop.kind == "contact_lost"
    end = back.points[-1].state
    assert abs(end.f) < 1e-9
    assert abs(end.phi - sp.phi) < 1e-8 and abs(end.Q - sp.Q) < 1e-8 and abs(end.T - sp.T) < 1e-8
    assert abs(end.s1 - onset.s1) < 1e-6 and abs(end.s2 - onset.s2) < 1e-6


def test_the_path_stops_where_the_contact_spreads(st3) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    assert path.stop.kind == "contact_spreads"
    end = path.points[-1]
    assert abs(pc.contact_stiffness(end.state)) < 1e-9
    before = path.points[-2].state

    def closest_near(s: pc.ContactState, w: float = 0.03, n: int = 1501) -> float:
        a = s.shape(np.linspace(s.s1 - w, s.s1 + w, n)).position
        b = s.shape(np.linspace(s.s2 - w, s.s2 + w, n)).position
        return float(np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)))

    # before: the contact pair is the closest around it (to the sampling's resolution)
    assert closest_near(before) > 2 * RADIUS - 1e-7
    # beyond (the same branch, the spreading test off): nearby points closer than 2r
    more = pc.follow_contact(end.state, 1, pc.ContactOptions(second_contact=False, max_points=6),
                             direction=1 if end.state.f >= before.f else -1)
    beyond = more.points[-1].state
    assert pc.contact_stiffness(beyond) < 0 and closest_near(beyond) < 2 * RADIUS - 1e-6


def test_contact_rows_keep_the_link_of_the_free_path(st3) -> None:  # type: ignore[no-untyped-def]
    from valrod.geometry import topology as topo

    _, _, path = st3
    for p in path.points[::8]:
        t = topo.topology(p.state, tol=1e-9)
        assert not t.crossing
        off = t.Lk - p.state.phi / (2 * math.pi)
        # the curvature's derivative jumps at s1 and s2, which slows the writhe's extrapolation
        assert abs(off - round(off)) < 1e-6 and round(off) == 0


@pytest.mark.slow  # about 15 s
def test_stability_at_the_onset_and_along_the_branch() -> None:
    # st = 3: the rod touches itself on the stable stretch before Q_cr; the onset is stable
    # and the gap opens when the points are pushed apart (a . H^-1 . a > 0 for H > 0: this
    # also checks the sign of the force jumps, which with f >= 0 must push apart)
    sp, onset = _onset(3.0)
    free = twist_path(3.0, both=False, radius=RADIUS, classify=False, topology=False)
    k = stability_of(free.equilibrium(free.specials("contact")[0].index)).index
    c = pc.gap_compliance(onset)
    assert k == 0 and c > 0 and pc.onset_index(k, c) == 0
    # st = 2: the contact comes after the fold A, on the unstable stretch (index 1); pushing the
    # points apart brings them together, and the contact holds the rod: index 0
    sp2, onset2 = _onset(2.0)
    assert onset2.phi > 7.0
    free2 = twist_path(2.0, both=False, radius=RADIUS, classify=False, topology=False)
    k2 = stability_of(free2.equilibrium(free2.specials("contact")[0].index)).index
    c2 = pc.gap_compliance(onset2)
    assert k2 == 1 and c2 < 0 and pc.onset_index(k2, c2) == 0
    path = pc.follow_contact(onset2, 0)
    index = pc.stability_along(path)
    folds = [i for i, p in enumerate(path.points) if p.special == "fold"]
    assert folds, "the contact branch at st = 2 turns back in phi"
    k = folds[0]
    # before the fold Q falls steeply (dQ/dphi -> -inf on the stable side): index 0 -> 1
    assert set(index[1:k]) == {0} and index[k + 1] == 1
    assert path.points[k - 1].dQ / path.points[k - 1].tangent_lam < 0


@pytest.mark.slow
def test_the_spreading_point_is_located_to_1e_8_against_tight_tolerances(st3) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    tight = SolverOptions(tol=1e-12, rtol=1e-12, atol=1e-14)
    _, onset = _onset(3.0, tight)
    p2 = pc.follow_contact(onset, 0)
    assert p2.stop.kind == "contact_spreads"
    assert abs(p2.points[-1].state.phi - path.points[-1].state.phi) < 1e-8


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=st_.integers(0, 10_000), scale=st_.floats(1e-6, 1e-2), seed=st_.integers(0, 2**31))
def test_the_jacobian_is_the_derivative_of_the_residual(st3, k: int, scale: float, seed: int) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    s = path.points[k % len(path.points)].state
    rng = np.random.default_rng(seed)
    x = s.unknowns + scale * rng.standard_normal(s.unknowns.size) * np.maximum(1.0, np.abs(s.unknowns)) * 1e-2
    integ = s.options.integration
    ev = pc.evaluate(x, s.st, s.phi, s.alpha, RADIUS, s.mesh, integ)
    assert ev.ok and ev.jac_u is not None
    d = rng.standard_normal(x.size)
    d /= np.linalg.norm(d)
    h = 1e-6
    up = pc.evaluate(x + h * d, s.st, s.phi, s.alpha, RADIUS, s.mesh, integ, ev.grids, jacobian=False)
    down = pc.evaluate(x - h * d, s.st, s.phi, s.alpha, RADIUS, s.mesh, integ, ev.grids, jacobian=False)
    fd = (up.residual - down.residual) / (2 * h)
    exact = ev.jac_u @ d
    assert np.max(np.abs(fd - exact)) <= 1e-6 * max(1.0, float(np.max(np.abs(exact))))
    for name, jac, dp in (("st", ev.column("st"), "st"), ("phi", ev.column("phi"), "phi")):
        args = {"st": s.st, "phi": s.phi}
        hi = {**args, dp: args[dp] + h}
        lo = {**args, dp: args[dp] - h}
        r_hi = pc.evaluate(x, hi["st"], hi["phi"], s.alpha, RADIUS, s.mesh, integ, ev.grids, jacobian=False)
        r_lo = pc.evaluate(x, lo["st"], lo["phi"], s.alpha, RADIUS, s.mesh, integ, ev.grids, jacobian=False)
        fd_p = (r_hi.residual - r_lo.residual) / (2 * h)
        assert jac is not None
        assert np.max(np.abs(fd_p - jac)) <= 1e-6 * max(1.0, float(np.max(np.abs(jac)))), name


def test_a_finer_mesh_gives_the_same_contact_state(st3) -> None:  # type: ignore[no-untyped-def]
    _, _, path = st3
    s = path.points[len(path.points) // 2].state
    fine = pc.Mesh(tuple(2 * k for k in s.mesh.pieces))  # type: ignore[arg-type]
    nodes = fine.nodes(s.s1, s.s2)[:-1]
    from valrod.equilibrium import shooting as sh

    x0 = np.concatenate((sh.pack(s.shape(nodes).states), s.unknowns[-3:]))
    f2 = pc.solve_contact(x0, s.st, s.phi, s.alpha, RADIUS, fine)
    assert f2.converged
    assert abs(f2.f - s.f) < 1e-8 * max(1.0, s.f) and abs(f2.Q - s.Q) < 1e-9 and abs(f2.s1 - s.s1) < 1e-9


def test_cli_twist_past_contact_and_its_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = run_cli("twist", "--st", "3", "--phi-min", "0", "--radius", "0.02", "--contact", "--out",
                  str(tmp_path / "c.csv"), "--json")
    assert res.returncode == 0, res.stderr
    side = json.loads(res.stdout)
    assert side["complete"] and side["stop"][0]["kind"] == "contact_spreads"
    kinds = [p["kind"] for p in side["special_points"]]
    assert kinds.index("contact") < kinds.index("contact_spreads")
    br = Branch.read_csv(tmp_path / "c.csv")
    rows = np.flatnonzero(np.isfinite(br["s1"]))
    assert rows.size > 20 and np.all(br["f_contact"][rows] >= 0) and np.all(br["f_contact"][:rows[0]] == 0)
    assert np.all(np.abs(br["thickness"][rows] - 0.02) < 1e-9) and not np.any(br["penetrating"])
    i = int(rows[len(rows) // 2])
    again = br.equilibrium(i)
    assert isinstance(again, pc.ContactState) and again.converged
    assert abs(again.f - br["f_contact"][i]) < 1e-8 * max(1.0, br["f_contact"][i])
    assert abs(again.s1 - br["s1"][i]) < 1e-10 and abs(again.Q - br["Q"][i]) < 1e-10


def test_cli_contact_needs_a_radius() -> None:
    bad = run_cli("twist", "--st", "3", "--contact")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "--radius" in bad.stderr


@pytest.mark.slow  # a slackening path to its contact and on to st = 2.5 (over 10 s on 2 cores)
def test_slacken_past_contact_has_the_pull_as_minus_the_energy_derivative() -> None:
    from valrod.studies import slacken_path

    br = slacken_path(3 * math.pi, radius=RADIUS, contact=True, st_max=2.5, classify=False, topology=False)
    assert br.meta["complete"] and br.meta["stop"][0]["kind"] == "bound"
    (sp,) = br.specials("contact")
    rows = np.flatnonzero(np.isfinite(br["s1"]))
    assert rows.size > 10 and rows[0] == sp.index + 1  # the contact rows follow the onset
    assert np.all(br["f_contact"][rows] > 0) and abs(br["st"][rows[-1]] - 2.5) < 1e-12
    for i in rows[2:-2:max(1, rows.size // 6)]:
        s = br.equilibrium(int(i))
        assert s.converged and abs(s.f - br["f_contact"][i]) < 1e-8 * max(1.0, s.f)
        U = []
        for h in (-1e-5, 1e-5):
            n = pc.solve_contact(s.unknowns, s.st + h, s.phi, s.alpha, RADIUS, s.mesh)
            assert n.converged
            U.append(pc.strain_energy(n))
        # P = -dU/dst: the sleeve feeds rod against the pull; the contact does no work
        assert abs(-(U[1] - U[0]) / 2e-5 - s.P) <= 1e-6 * max(1.0, abs(s.P))
        c = contact_state.chord_facts(s)
        assert abs(c["chord_error"]) < 1e-9 and max(abs(c["cos1"]), abs(c["cos2"])) < 1e-9


@pytest.mark.slow  # four CLI runs (over 10 s on 2 cores)
def test_cli_contact_budget_cap_and_a_rod_touching_at_the_start(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # the free half stops at its contact: the budget left is the contact branch's
    res = run_cli("twist", "--st", "3", "--phi-min", "0", "--radius", "0.02", "--contact", "--max-points",
                  "60", "--out", str(tmp_path / "b.csv"), "--json")
    assert res.returncode == 1, res.stderr
    side = json.loads(res.stdout)
    assert side["points"] == 60 and side["stop"][0]["kind"] == "max_points"
    br = Branch.read_csv(tmp_path / "b.csv")
    rows = int(np.isfinite(br["s1"]).sum())
    assert rows == 60 - 1 - br.specials("contact")[0].index
    assert f"after {rows} points of the contact branch" in side["stop"][0]["message"]
    # the safety cap on the contact branch is an incomplete stop, as on the free path
    cap = run_cli("twist", "--st", "3", "--phi-min", "0", "--radius", "0.02", "--contact", "--phi-limit", "8",
                  "--json")
    assert cap.returncode == 1 and json.loads(cap.stdout)["stop"][0]["kind"] == "safety_cap"
    # a rod already overlapping itself has no first contact to continue past
    bad = run_cli("twist", "--st", "5", "--radius", "0.12", "--contact")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "at the start" in bad.stderr
    # a path that never reaches its contact still has the contact columns
    short = run_cli("twist", "--st", "3", "--phi-min", "0", "--phi-max", "5", "--radius", "0.02", "--contact",
                    "--out", str(tmp_path / "s.csv"))
    assert short.returncode == 0, short.stderr
    s = Branch.read_csv(tmp_path / "s.csv")
    assert np.all(s["f_contact"] == 0) and np.all(np.isnan(s["s1"]))


def test_a_contact_at_the_start_reads_back(tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = run_cli("twist", "--st", "5", "--phi-min", "-1", "--phi-max", "1", "--radius", "0.12", "--out",
                  str(tmp_path / "a.csv"))
    assert res.returncode == 0, res.stderr
    br = Branch.read_csv(tmp_path / "a.csv")
    (sp,) = br.specials("contact")
    assert sp.status == "at start" and np.all(br["penetrating"] == 1)


BEND = Path(__file__).parent / "data" / "bend_radius_st1.2_r0.02.json"


def test_a_stop_where_the_bend_radius_reaches_r_names_that_cause() -> None:
    """Issue 32 item 2: at st = 1.2, r = 0.02 the contact branch stops where the rod's bend
    radius 1/|(M2, M3)| reaches r at s = 0.5 (it said "touches itself a second time").
    Checked on the shape sampled: the bend radius there is r, and no two points away from
    the contact pair and the bend come closer than 2r."""
    d = json.loads(BEND.read_text())
    start = pc.solve_contact(np.array(d["unknowns"]), d["st"], d["phi"], d["alpha"], d["radius"],
                             pc.Mesh(tuple(d["mesh"])))
    assert start.converged, start.message
    path = pc.follow_contact(start, None, pc.ContactOptions(max_points=60), "phi", direction=1)
    end = path.points[-1]
    assert path.stop.kind == "bend_radius" and end.special == "bend_radius", path.stop.message
    assert "bend radius" in path.stop.message and "second time" not in path.stop.message
    assert end.info["second_curvature"] == 1.0 and abs(end.info["second_s1"] - 0.5) < 1e-3
    s = np.linspace(0.0, 1.0, 4001)
    y = end.state.shape(s).states
    bend = 1.0 / np.hypot(y[:, 4], y[:, 5])  # kappa L = |(M2, M3)| in the scaled moments
    assert bend.min() == pytest.approx(RADIUS, rel=1e-5) and abs(s[np.argmin(bend)] - 0.5) < 1e-3
    x = y[:, 10:13]
    S1, S2 = np.meshgrid(s, s, indexing="ij")
    away = (S2 - S1 > 0.05) & ~((abs(S1 - end.state.s1) < 0.01) & (abs(S2 - end.state.s2) < 0.01))
    assert np.min(np.linalg.norm(x[:, None] - x[None], axis=2)[away]) > 2 * RADIUS
    from valrod.paths.kinds import Stop

    assert Stop(path.stop.kind).complete  # as far as the model goes, like second_contact
