"""Paths: continuation through folds, special points, stability, symmetry and files."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st_

from valrod.paths.branch import Branch
from valrod.paths.continuation import ContinuationOptions, run, trace
from valrod.rod import closed_form as cf
from valrod.studies import branch_from_point, critical_values, slacken_path, twist_path
from valrod.studies.equilibria import solve  # Newton, then the twist path

FOUR_PI = 4 * math.pi


@pytest.fixture(scope="module")
def twist2(twist2_full: Branch) -> Branch:
    return twist2_full


@pytest.fixture(scope="module")
def twist5() -> Branch:
    return twist_path(5.0)


@pytest.fixture(scope="module")
def planar_st_path() -> Branch:
    return slacken_path(0.0, st_max=4.0)


def test_path_near_st_one_approaches_the_buckling_curve() -> None:
    """T - T_buckling(Q) -> 0 linearly in st - 1 (corrected eq. 34)."""
    devs = []
    for st in (1.004, 1.001):
        opts = ContinuationOptions(bounds=(-1.0, 4.0), milestones=(2.0, 4.0))
        pts, stop = run(solve(st, 0.0), "phi", 1, opts)
        assert stop.kind == "bound"
        marks = [p for p in pts if p.special == "milestone"]
        devs.append(np.array([p.eq.T - cf.buckling_axial_force(p.eq.Q) for p in marks]))
    ratio = devs[0] / devs[1]
    np.testing.assert_allclose(ratio, 4.0, rtol=0.02)  # (st - 1) ratio
    assert np.all(np.abs(devs[1]) < 0.1)


def test_first_branch_point_of_the_planar_branch_is_st_3(planar_st_path: Branch) -> None:
    bps = planar_st_path.specials("branch_point")
    assert len(bps) == 1
    assert abs(bps[0].st - 3.0) < 1e-6
    assert bps[0].status == "converged"
    # T along the planar branch is the elliptic closed form
    i = len(planar_st_path) // 2
    assert abs(planar_st_path["T"][i] / cf.planar_axial_force(planar_st_path["st"][i]) - 1) < 1e-8


def test_branch_switching_at_b1_gives_a_stable_spatial_branch(planar_st_path: Branch) -> None:
    row = planar_st_path.specials("branch_point")[0].index
    new = branch_from_point(planar_st_path, row, 1, bounds=(1.001, 4.0))
    assert len(new) > 10
    Q = new["Q"]
    assert np.max(np.abs(Q)) > 0.3  # twisted: not the planar branch (Q = 0) again
    assert np.all(new["st"][5:] > 3.0)
    inner = new.stable[5:]
    decided = inner[~np.isnan(inner)]
    assert decided.size > 0.9 * inner.size
    assert np.all(decided == 1.0)  # paper Fig. 8: the spatial branch is stable


def test_twist_path_is_odd_in_phi(twist2: Branch) -> None:
    qmax = twist2.specials("Q_max")
    qmin = twist2.specials("Q_min")
    for p in qmax:
        mirror = min(qmin, key=lambda m: abs(m.phi + p.phi))
        assert abs(mirror.phi + p.phi) < 1e-7
        assert abs(mirror.Q + p.Q) < 1e-9
        assert abs(mirror.T - p.T) < 1e-8


def test_returns_to_the_planar_shape_at_4pi_and_loops_at_2pi(twist2: Branch) -> None:
    planar = twist2.specials("planar")
    ends = [p for p in planar if abs(abs(p.phi) - FOUR_PI) < 1e-12]
    assert len(ends) == 2
    for p in ends:
        assert abs(p.Q) < 1e-8
        assert abs(p.T / cf.planar_axial_force(2.0) - 1) < 1e-9
        assert p.info["loop"] is False
    loops = [p for p in planar if abs(abs(p.phi) - 2 * math.pi) < 1e-12]
    assert loops and all(p.info["loop"] for p in loops)
    assert all(abs(p.Q) < 1e-8 for p in loops)
    # T_max of the path is at the loop
    assert abs(twist2["phi"][np.argmax(twist2["T"])]) == pytest.approx(2 * math.pi)


def test_critical_torque_is_a_local_maximum(twist2: Branch) -> None:
    c = critical_values(twist2)
    assert c["Q_cr_status"] == "converged"
    i = int(np.argmax(twist2["Q"]))
    eq = twist2.equilibrium(i)
    for d in (-1e-3, 1e-3):
        nb = solve(2.0, c["phi_at_Q_cr"] + d, guess=eq)
        assert nb.converged and nb.Q < c["Q_cr"]
    # the phi-fold is past the maximum: no nearby equilibrium beyond it
    fold = max(c["phi_folds"], key=lambda f: f["phi"])
    assert fold["phi"] > c["phi_at_Q_cr"]


@pytest.mark.parametrize("name, expected", [("twist2", 1.0), ("twist5", 0.0)])
def test_stability_leaving_the_planar_start(name: str, expected: float, request) -> None:  # type: ignore[no-untyped-def]
    """Paper Fig. 4: for st < 3 the path leaving phi = 0 is stable, for st > 3 unstable."""
    br: Branch = request.getfixturevalue(name)
    start = int(np.nonzero(br["step"] == 0)[0][0])
    assert br.stable[start - 2] == expected and br.stable[start + 2] == expected


@pytest.mark.parametrize("name", ["twist2", "twist5"])
def test_fold_rule_and_direct_test_agree(name: str, request) -> None:  # type: ignore[no-untyped-def]
    br: Branch = request.getfixturevalue(name)
    assert br.meta["stability_disagreements"] == []
    known = ~np.isnan(br["stable_fold_rule"])
    assert known.sum() > 0.9 * len(br)


@pytest.mark.parametrize("name", ["twist2", "twist5"])
def test_branch_invariants(name: str, request, tmp_path) -> None:  # type: ignore[no-untyped-def]
    br: Branch = request.getfixturevalue(name)
    assert br.meta["complete"]
    for sp in br.special_points:
        if sp.bracket is not None:
            assert sp.bracket[0] - 1e-12 <= sp.arclength <= sp.bracket[1] + 1e-12
        assert sp.status in ("converged", "bracketed")
    folds = br.specials("fold")
    assert folds
    for f in folds:
        before, after = br.stable[f.index - 1], br.stable[f.index + 1]
        assert not (np.isnan(before) or np.isnan(after)), "stability undecided next to a fold"
        assert before != after  # stability changes at a fold
    csv_path, side = br.to_csv(tmp_path / "path.csv")
    back = Branch.read_csv(csv_path)
    assert len(back) == len(br)
    for c in ("phi", "st", "Q", "T", "stable", "arclength"):
        np.testing.assert_array_equal(back[c], br[c])
    assert list(back["special"]) == list(br["special"])
    assert [p.to_dict() for p in back.special_points] == [p.to_dict() for p in br.special_points]
    for a, b in zip(back.unknowns, br.unknowns, strict=True):
        np.testing.assert_array_equal(a, b)
    eq = back.equilibrium(len(back) // 3)  # any stored point re-solves in place
    assert eq.converged and eq.iterations <= 1


def test_trace_is_a_generator_that_can_stop_early() -> None:
    gen = trace(solve(2.0, 0.0), "phi", 1)
    first = [next(gen) for _ in range(4)]
    gen.close()
    assert first[0].lam == 0.0 and first[-1].lam > 0


def test_a_path_that_cannot_go_on_stops_cleanly_and_keeps_its_points(tmp_path) -> None:  # type: ignore[no-untyped-def]
    br = twist_path(2.0, options=ContinuationOptions(max_points=30), both=False, classify=False)
    assert len(br) == 30
    assert not br.meta["complete"]
    assert "max_points" in br.meta["stop"][0]["message"]
    path, _ = br.to_csv(tmp_path / "partial.csv")
    assert len(Branch.read_csv(path)) == 30


def test_corrupt_branch_file_is_one_clear_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        Branch.read_csv(bad)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="not a valrod branch"):
        Branch.read_csv(bad)


@pytest.mark.slow
def test_tight_loop_at_st_1p2_is_followed_through() -> None:
    """The st = 1.2 path runs through the tight loop at phi = 2 pi (T ~ 400) and back."""
    br = twist_path(1.2, both=False)
    assert br.meta["complete"]
    loop = [p for p in br.specials("planar") if abs(p.phi - 2 * math.pi) < 1e-12]
    assert loop and loop[0].info["loop"] and loop[0].T > 300
    # the long-rod localized loop: st - 1 = 4 / sqrt(T) at Q = 0 (Neukirch et al.)
    assert abs(cf.localized_loop_end_shortening(loop[0].T, 0.0) - 0.2) < 1e-6
    end = br.specials("planar")[-1]
    assert abs(end.phi - FOUR_PI) < 1e-12 and abs(end.Q) < 1e-8
    assert abs(end.T / cf.planar_axial_force(1.2) - 1) < 1e-8
    assert br.meta["stability_disagreements"] == []


@pytest.mark.slow
@pytest.mark.parametrize("st", [1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
def test_every_table2_path_completes(st: float) -> None:
    br = twist_path(st, both=False, classify=False)
    assert br.meta["complete"], br.meta["stop"]
    c = critical_values(br)
    assert c["Q_cr"] > 0 and c["T_max"] > c["T_at_Q_cr"] - 1e-9


def test_far_targets_are_reached_along_the_twist_path() -> None:
    from valrod.studies import on_twist_path

    assert not solve(1.2, 9.0, fallback=False).success  # the planar start is no guess for phi = 9
    eq = on_twist_path(1.2, 9.0)
    assert eq.converged and eq.phi == 9.0
    # it is a genuine equilibrium there: Newton from it at the same phi stays put
    again = solve(1.2, 9.0, guess=eq)
    assert again.converged and abs(again.Q - eq.Q) < 1e-9
    # and it lies on the path: between the milestone neighbours of the computed branch
    br = twist_path(1.2, both=False, classify=False, phi_max=4 * math.pi)
    first = next(i for i in range(1, len(br)) if br["phi"][i] >= 9.0)
    assert min(br["Q"][first - 1], br["Q"][first]) <= eq.Q <= max(br["Q"][first - 1], br["Q"][first])


def test_torsional_stiffness_only_shifts_the_twist() -> None:
    """Isotropic rod: the centreline and (Q, T) do not depend on alpha = EI/GJ; only the
    material twist does, so the state at Q_cr reappears at phi + (alpha - 1) Q_cr st."""
    one = critical_values(twist_path(2.0, 1.0, both=False, classify=False))
    soft = critical_values(twist_path(2.0, 0.7, both=False, classify=False))
    assert abs(soft["Q_cr"] - one["Q_cr"]) < 1e-9
    assert abs(soft["T_at_Q_cr"] - one["T_at_Q_cr"]) < 1e-8
    shift = (0.7 - 1.0) * one["Q_cr"] * 2.0
    assert abs(soft["phi_at_Q_cr"] - one["phi_at_Q_cr"] - shift) < 1e-8
    assert abs(soft["T_max"] - one["T_max"]) < 1e-8  # the loop (Q = 0) is not shifted


def test_path_work_is_bounded() -> None:  # computes its own path: it counts the work
    """The st = 2 path O-A-B-C-D with its special points: a bound on the work, not on time
    (measured 114 points, 564 shooting evaluations, 3.1e5 rhs evaluations)."""
    from valrod.equilibrium import shooting

    with shooting.counting() as work:
        br = twist_path(2.0, both=False, classify=False)
    assert len(br) < 200
    assert work.evaluations < 900
    assert work.rhs < 600_000
    assert br.meta["work"] == work.to_dict()  # the branch carries the work that made it


def test_fixed_length_clamped_rod_is_the_rescaled_planar_elastica() -> None:
    """Fixed length l, end-shortening d = 1 - 1/st: T l^2/EI = -16 K(m)^2 (hardening)."""
    from scipy.special import ellipk

    from valrod.studies import clamped_rod_path

    br = clamped_rod_path(4.0)
    d = br["end_shortening"]
    assert np.all(np.diff(d) > 0) and abs(d[0] - (1 - 1 / 1.01)) < 1e-12
    exact = np.array([-16 * ellipk(cf.planar_parameter(st)) ** 2 for st in br["st"]])
    np.testing.assert_allclose(br["T_fixed"], exact, rtol=1e-8)
    assert np.all(np.diff(br["T_fixed"]) < 0)  # |T| grows with end-shortening


def test_twist_path_ends_at_point_d_after_its_loop(twist2: Branch) -> None:
    """Both directions stop at the first planar state with inflection points after the loop
    (the paper's D at +-4 pi), not at a bound."""
    stops = twist2.meta["stop"]
    assert [s["kind"] for s in stops] == ["planar", "planar"]
    assert all("point D" in s["message"] for s in stops)
    assert twist2.meta["inputs"]["phi_min"] is None and twist2.meta["inputs"]["phi_max"] is None
    phi = twist2["phi"]
    assert phi.max() == FOUR_PI and phi.min() == -FOUR_PI
    # T_max is the tension of the planar clamped loop (closed form, no solver)
    assert abs(twist2["T"].max() / cf.planar_loop_axial_force(2.0) - 1) < 1e-9


def test_explicit_window_edge_is_a_complete_stop_and_the_safety_cap_is_not() -> None:
    edge = twist_path(2.0, phi_max=3.0, both=False, classify=False)
    assert edge.meta["complete"] and edge.meta["stop"][0]["kind"] == "bound"
    assert edge["phi"][-1] == 3.0
    capped = twist_path(2.0, phi_limit=5.0, both=False, classify=False)
    assert not capped.meta["complete"]
    assert capped.meta["stop"][0]["kind"] == "safety_cap"
    c = critical_values(capped)
    assert c["complete"] is False and "safety cap" in c["reason"]
    assert c["Q_cr"] is None and c["T_max"] is None and c["phi_folds"] is None


def test_milestones_are_generated_lazily() -> None:
    import itertools

    from valrod.paths.continuation import _lattice_crossing, milestones_between

    gen = milestones_between(-1e8, 1e8, math.pi)
    assert not isinstance(gen, (list, tuple))
    assert list(itertools.islice(gen, 2)) == [math.ceil(-1e8 / math.pi - 1e-9) * math.pi,
                                              (math.ceil(-1e8 / math.pi - 1e-9) + 1) * math.pi]
    with pytest.raises(ValueError, match="finite"):
        milestones_between(-math.inf, math.inf, math.pi)
    assert _lattice_crossing(0.0, 3.2, math.pi) == math.pi
    assert _lattice_crossing(math.pi, 3.2, math.pi) is None  # not the start itself
    assert _lattice_crossing(7.0, 6.0, math.pi) == 2 * math.pi
    assert _lattice_crossing(0.1, 0.2, math.pi) is None


@settings(max_examples=6, deadline=None)
@given(st=st_.floats(1.3, 12.0))
def test_every_crossing_of_a_milestone_is_landed_on(st: float) -> None:
    """Between two consecutive points of a twist path no phi = k pi lies strictly inside:
    each crossing is a point, also where a step goes over a fold (at st = 2, phi = 3 pi on
    the way back from the fold A was stepped over)."""
    opts = ContinuationOptions(bounds=(0.0, 14.0), milestone_spacing=math.pi)
    pts, stop = run(solve(st, 0.0), "phi", 1, opts)
    assert stop.kind.value in ("bound", "planar")
    for a, b in zip(pts, pts[1:]):
        lo, hi = sorted((a.lam, b.lam))
        inside = [k for k in range(math.ceil(lo / math.pi), math.floor(hi / math.pi) + 1)
                  if lo + 1e-9 < k * math.pi < hi - 1e-9]
        assert not inside, (a.lam, b.lam, a.special, b.special)


def test_a_tangent_is_oriented_by_the_step_that_reached_it() -> None:
    """The guards against a path retracing itself (st = 1.05, where a tangent mostly along
    the loop's slide mode pointed backwards): a tangent turned against the secant in
    (phi, Q, T) is flipped back, with the determinant's sign, and a step back along the
    previous one is a reversal; along a regular path neither fires."""
    from dataclasses import replace

    from valrod.paths import continuation as ct
    from valrod.rod.problem import VAL

    pts = list(trace(solve(2.0, 0.0), "phi", 1, ContinuationOptions(max_points=4)))
    a, b = pts[1], pts[2]
    c = ct._correct(a, a.eq.left_null, b.step_size, ContinuationOptions())
    assert c is not None
    step = ct._secant(a, c.res.u, c.res.phi)
    assert step[0] > 0.0  # phi grows from the start in direction +1
    assert ct._along(c, step, VAL) is c
    back = replace(c, tangent_u=-c.tangent_u, tangent_lam=-c.tangent_lam, det_sign=-c.det_sign)
    fixed = ct._along(back, step, VAL)
    assert np.array_equal(fixed.tangent_u, c.tangent_u) and fixed.tangent_lam == c.tangent_lam
    assert fixed.det_sign == c.det_sign
    before = ct._secant(pts[0], a.eq.unknowns, a.eq.phi)
    assert not ct._reverses(before, step)
    assert ct._reverses(before, -step)
    assert not ct._reverses(None, -step)



def test_a_branch_point_only_bracketed_at_a_fold_is_that_fold(monkeypatch: pytest.MonkeyPatch) -> None:
    """The pitchfork B1 (st = 3, phi = 0) met along its spatial branch, which folds in st
    there: a branch point of that step located only to a bracket is the step's fold,
    relabelled; one located to tolerance keeps its own location."""
    from dataclasses import replace

    from valrod.equilibrium.solver import solve as newton
    from valrod.paths import continuation as ct

    opts = ContinuationOptions(bounds=(1.001, 4.0))
    b1 = next(p for p in trace(newton(1.5, 0.0), "st", 1, opts) if p.special == "branch_point")
    top = list(trace(ct.switch_branch(ct.start_point(b1.eq, "st", 1)), "st", 1, opts))[-1]
    back = replace(top, tangent_u=-top.tangent_u, tangent_lam=-top.tangent_lam, det_sign=-top.det_sign,
                   special="")  # down again: det [J; t] changes sign with t

    def specials() -> list[ct.PathPoint]:
        return [p for p in trace(back, "st", -1, opts) if p.special in ("fold", "branch_point")]

    fold, bp = specials()
    assert fold.special == "fold" and bp.special == "branch_point" and bp.arclength != fold.arclength
    locate = ct._regula_falsi

    def bracketed(*args: Any, **kw: Any) -> ct.PathPoint | None:
        p = locate(*args, **kw)
        if p is not None and p.special == "branch_point":
            p.special_status = "bracketed"
        return p

    monkeypatch.setattr(ct, "_regula_falsi", bracketed)
    fold2, bp2 = specials()
    assert (bp2.special, bp2.special_status, bp2.index) == ("branch_point", "bracketed", fold2.index + 1)
    assert bp2.arclength == fold2.arclength == fold.arclength
    assert np.array_equal(bp2.eq.unknowns, fold.eq.unknowns)


def _compression(eq: Any) -> float:
    return -eq.T


def test_an_event_is_located_where_its_quantity_falls_to_its_level() -> None:
    """The generic event (continuation.Event): the first state along the path where -T falls
    to 5, i.e. T = -5, located by regula falsi to the solver's accuracy, once per direction."""
    from valrod.paths.continuation import ContinuationOptions, Event
    from valrod.studies import twist_path

    ev = Event(kind="contact", quantity=_compression, level=5.0, name="compression")
    br = twist_path(2.0, both=False, classify=False, topology=False,
                    options=ContinuationOptions(events=(ev,)))
    met = [sp for sp in br.special_points if sp.kind == "contact"]
    assert len(met) == 1 and met[0].status == "converged"
    assert abs(met[0].T + 5.0) < 1e-9 and met[0].info["compression_level"] == 5.0
    # it is the first crossing: every row before it is more compressed
    assert np.all(-br["T"][: met[0].index] > 5.0)
    with pytest.raises(ValueError, match="kind"):
        Event(kind="nonsense", quantity=_compression, level=1.0, name="x")
