"""Critical curves (valrod.studies.chart, ``valrod chart``): each curve against the one-parameter
studies computed independently at the same st or phi (twist paths, slackening paths, the
planar branch), the fold condition at every point, and the symmetries of the equilibria."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from valrod.equilibrium import loads
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import SolverOptions, left_null_vector
from valrod.paper import TABLE2_ST
from valrod.stability import stability_of
from valrod.studies import chart, critical, slacken_path, twist_path

PI = math.pi


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "valrod", *args], capture_output=True, text=True,
                          timeout=300)


def _path_extrema(st: float, kind: str) -> list[float]:
    br = twist_path(st, both=False, direction=1, classify=False, topology=False)
    return sorted(p.Q for p in br.special_points if p.kind == kind)


@pytest.fixture(scope="module")
def small_chart() -> chart.Chart:
    """Q_fold and phi_fold over st in [1.8, 3.2], seeded from the twist path at st = 2."""
    return chart.chart(1.8, 3.2, at=(2.0, 2.5, 3.0), seed_at=(2.0,), kinds=("Q_fold", "phi_fold"))


def test_refined_seed_is_the_located_maximum_of_the_path(twist2_forward) -> None:
    opts = SolverOptions()
    test = chart.TESTS["Q_fold"]
    for sp in (p for p in twist2_forward.special_points if p.kind == "Q_max"):
        eq = twist2_forward.equilibrium(sp.index)
        p = chart.refine(test, eq, opts)
        assert p.converged and p.residual <= 1e-10 and p.st == 2.0
        assert abs(loads.response(p.eq).dQ_dphi) <= 1e-9
        assert p.Q == pytest.approx(sp.Q, rel=1e-10)
        assert p.extremum == "max"


def test_q_fold_curves_land_on_the_torque_extrema_of_other_paths(small_chart) -> None:
    curves = small_chart.of("Q_fold")
    for st in (2.5, 3.0):  # paths computed on their own, at st the curves were continued to
        landed = [p for c in curves for p in c.at(st)]
        assert landed, f"no Q_fold point at st = {st}"
        for p in landed:
            assert p.converged and p.residual <= 1e-10
        maxima = sorted({round(p.Q, 9): p.Q for p in landed if p.extremum == "max"}.values())
        path_max = _path_extrema(st, "Q_max")
        for q in path_max:  # every maximum of the path is on a curve, to 1e-9
            assert min(abs(q - m) for m in maxima) <= 1e-9 * abs(q), (st, q, maxima)


def test_q_cr_is_the_largest_maximum_and_matches_critical(small_chart) -> None:
    q_cr = small_chart.of("Q_cr")[0]
    rows = {r["st"]: r for r in critical([2.5, 3.0])}
    for st in (2.5, 3.0):
        (p,) = [p for p in q_cr.points if p.st == st]
        assert p.Q == pytest.approx(rows[st]["Q_cr"], rel=1e-8)
        # the same configuration: phi agrees modulo 4 pi
        k = round((p.phi - rows[st]["phi_at_Q_cr"]) / (4 * PI))
        assert p.phi - 4 * PI * k == pytest.approx(rows[st]["phi_at_Q_cr"], abs=1e-7)


def test_curve_points_are_folds_and_equilibria(small_chart) -> None:
    for c in small_chart.curves:
        if c.kind == "Q_cr" or c.meta.get("image_of") is not None:
            continue
        computed = [p for p in c.points if not p.image]
        assert computed
        for p in computed:
            assert p.converged and p.residual <= 1e-10
            r = loads.response(p.eq)
            if c.kind == "Q_fold":
                assert abs(r.dQ_dphi) <= 1e-8 * (1 + abs(r.dQ_dst))
            else:
                assert abs(r.dphi_dQ) <= 1e-8


def _bordered_singular_ratio(eq) -> float:
    """Smallest over largest singular value of the angle-controlled bordered Jacobian."""
    ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
    n = eq.unknowns.size
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = ev.jac_u
    A[:n, n] = left_null_vector(ev.jac_u)
    A[n, :n] = sh.phase_direction(eq.unknowns)
    s = np.linalg.svd(A, compute_uv=False)
    return float(s[-1] / s[0])


def test_phi_fold_points_make_the_angle_controlled_jacobian_singular(small_chart) -> None:
    c = small_chart.of("phi_fold")[0]
    pts = [p for p in c.points if p.landed == "st" and not p.image]
    assert pts
    for p in pts:
        assert _bordered_singular_ratio(p.eq) <= 1e-9
    # and the test discriminates: a state off the fold is far from singular
    from valrod import solve

    off = solve(pts[0].st, pts[0].phi - 0.2, guess=pts[0].eq, fallback=False)
    assert off.converged and _bordered_singular_ratio(off) > 1e-7


def test_phi_fold_curve_holds_the_folds_of_the_twist_path(small_chart) -> None:
    (row,) = critical([2.5])
    landed = [p for c in small_chart.of("phi_fold") for p in c.at(2.5)]
    for f in row["phi_folds"]:
        near = [p for p in landed if abs(p.Q - f["Q"]) <= 1e-6 * (1 + abs(f["Q"]))]
        assert near, (f, [(p.phi, p.Q) for p in landed])
        k = round((near[0].phi - f["phi"]) / (4 * PI))
        assert near[0].phi - 4 * PI * k == pytest.approx(f["phi"], rel=1e-8)
        assert near[0].T == pytest.approx(f["T"], rel=1e-8)


@pytest.mark.slow
def test_st_fold_is_the_st_limit_of_the_slackening_paths() -> None:
    ch = chart.chart(1.6, 2.4, at=(2.0,), seed_at=(2.0,), kinds=("st_fold",))
    assert ch.of("st_fold") and not ch.of("phi_fold")
    pts = [p for c in ch.of("st_fold") for p in c.points if p.landed == "phi"]
    for phi in (3 * PI, 4 * PI):
        br = slacken_path(phi, classify=False, topology=False)
        (fold,) = [sp for sp in br.special_points if sp.kind == "fold"][:1]
        on = [p for p in pts if abs(math.remainder(p.phi - phi, 4 * PI)) <= 1e-9]
        assert on, phi
        assert min(abs(p.st - fold.st) for p in on) <= 1e-8 * fold.st, (phi, fold.st, [p.st for p in on])


def test_b1_at_alpha_one_is_st_three_and_lands_on_requested_alpha() -> None:
    c = chart.b1_curve(0.9, 1.3, (1.0, 1.15))
    by_alpha = {p.alpha: p for p in c.points}
    assert by_alpha[1.0].st == pytest.approx(3.0, abs=1e-9)
    assert 1.15 in by_alpha and by_alpha[1.15].landed == "alpha"
    sts = [p.st for p in sorted(c.points, key=lambda p: p.alpha)]
    assert all(a > b for a, b in zip(sts, sts[1:]))  # B1 falls as torsion softens


def test_b1_off_alpha_one_is_where_the_planar_branch_path_branches() -> None:
    # independent: the branch point located by the slackening path's own test (det sign)
    alpha = 1.3
    c = chart.b1_curve(1.2, 1.4, (alpha,))
    (p,) = [p for p in c.points if p.alpha == alpha]
    br = slacken_path(0.0, alpha, st_start=1.5, st_max=4.0, classify=False, topology=False)
    bps = [sp for sp in br.special_points if sp.kind == "branch_point"]
    assert bps and min(abs(sp.st - p.st) for sp in bps) <= 1e-8 * p.st


def test_mirror_images_are_torque_extrema_of_the_path(small_chart) -> None:
    # points not computed but mirrored (phi -> 2 c - phi, Q -> -Q) are checked against the
    # extrema of a path computed on its own
    st = 2.5
    extrema = _path_extrema(st, "Q_max") + _path_extrema(st, "Q_min")
    images = [p for c in small_chart.of("Q_fold") for p in c.at(st) if p.image]
    assert images
    for p in images:
        assert min(abs(p.Q - q) for q in extrema) <= 1e-9 * (1 + abs(p.Q)), (p.Q, extrema)


def test_each_mirror_image_names_the_curve_it_mirrors(small_chart) -> None:
    # image_of is an index into the chart's curves: Q_cr put first used to leave every one
    # pointing at the curve before its own
    images = [c for c in small_chart.curves if c.meta.get("image_of") is not None]
    assert images
    for c in images:
        src = small_chart.curves[c.meta["image_of"]]
        assert src.kind == c.kind and src.meta.get("image_of") is None and len(src) == len(c)
        for p, q in zip(c.points, src.points, strict=True):
            assert p.st == q.st and p.Q == -q.Q and p.T == q.T
            assert abs(p.phi - (4 * math.pi - q.phi)) < 1e-12 * (1 + abs(q.phi))


def test_a_chart_of_some_kinds_keeps_their_curves_and_images(small_chart) -> None:
    images = [c for c in small_chart.curves if c.meta.get("image_of") is not None]
    assert images  # the fixture has mirror images to renumber
    for kinds in (["Q_fold"], ["Q_cr"], ["phi_fold", "Q_cr"], [c.kind for c in images[:1]]):
        sub = small_chart.only(kinds)
        assert [c.kind for c in sub.curves] == [c.kind for c in small_chart.curves if c.kind in kinds]
        for c, orig in zip(sub.curves, [c for c in small_chart.curves if c.kind in kinds], strict=True):
            j = orig.meta.get("image_of")
            if j is None:
                assert c is orig
                continue
            i = c.meta["image_of"]
            src = small_chart.curves[j]
            assert (i is None) == (src.kind not in kinds)
            assert i is None or sub.curves[i] is src
    # the chart itself is left as it was
    assert [c.meta.get("image_of") for c in images] == [c.meta.get("image_of") for c in small_chart.curves
                                                         if c.meta.get("image_of") is not None]
    assert small_chart.only([]).curves == []


def test_chart_input_errors() -> None:
    with pytest.raises(ValueError, match="st_min < st_max"):
        chart.chart(3.0, 2.0)
    with pytest.raises(ValueError, match="unknown curve kind"):
        chart.chart(1.5, 2.5, kinds=("nope",))
    with pytest.raises(ValueError, match="must lie in"):
        chart.chart(1.5, 2.5, at=(3.0,))


def test_cli_chart_json_and_files(tmp_path) -> None:
    out = tmp_path / "c.csv"
    r = run_cli("chart", "--st-min", "1.9", "--st-max", "2.6", "--at", "2", "2.5", "--seed-at", "2",
                "--curves", "Q_cr,Q_fold", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    kinds = [c["kind"] for c in d["curves"]]
    assert kinds[0] == "Q_cr" and "Q_fold" in kinds
    q_cr = d["curves"][0]["points"]
    assert [p["st"] for p in q_cr if p["landed"] == "st"] == [1.9, 2.0, 2.5, 2.6]
    # the change of branch between 2.5 and 2.6, located (test_q_cr_switch_is_located)
    assert [p["landed"] for p in q_cr if p["landed"] != "st"] == ["switch", "switch"]
    assert [c["status"] for c in d["codim2"] if c["kind"] == "switch"] == ["converged"]
    assert set(q_cr[0]) >= {"st", "phi", "Q", "T", "P", "alpha"}
    assert "codim2" in d
    side = json.loads((tmp_path / "c.json").read_text())
    for name in side["files"]:
        text = open(name).read().splitlines()
        assert text[0].startswith("st,phi,Q,T,P")
        assert len(text) > 1


def test_st_fold_is_the_phi_fold_set_read_by_phi() -> None:
    """st_fold asked for alone, or with phi_fold: the phi_fold curves of the same chart, each
    mirror image pointing at its own kind's curve; from the CLI landed on phi = k pi."""
    kw = {"at": (2.0,), "seed_at": (2.0,)}
    phi = chart.chart(1.8, 2.2, kinds=("phi_fold",), **kw)
    both = chart.chart(1.8, 2.2, kinds=("phi_fold", "st_fold"), **kw)
    assert [c.kind for c in both.curves] == ["phi_fold"] * len(phi.curves) + ["st_fold"] * len(phi.curves)
    for i, c in enumerate(both.curves):
        ref = phi.curves[i % len(phi.curves)]
        assert [(p.st, p.phi, p.Q, p.T) for p in c.points] == [(p.st, p.phi, p.Q, p.T) for p in ref.points]
        j = c.meta.get("image_of")
        if j is not None:
            assert both.curves[j].kind == c.kind and j != i
    assert any(c.meta.get("image_of") is not None for c in both.of("st_fold"))
    # on workers: one part traces the set for both names, in the same order
    workers = chart.chart_on_workers(1.8, 2.2, kinds=("phi_fold", "st_fold"), workers=2, **kw)
    assert [c.kind for c in workers.curves] == [c.kind for c in both.curves]
    def phis(ch: chart.Chart) -> list[list[float]]:
        return [[p.phi for p in c.points] for c in ch.curves]

    assert phis(workers) == phis(both)
    r = run_cli("chart", "--st-min", "1.8", "--st-max", "2.2", "--at", "2", "--seed-at", "2",
                "--curves", "st_fold", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {c["kind"] for c in d["curves"]} == {"st_fold"}
    landed = [p for c in d["curves"] for p in c["points"] if p["landed"] == "phi"]
    assert landed and all(abs(math.remainder(p["phi"], math.pi)) <= 1e-9 for p in landed)
    assert all(p["converged"] and p["residual"] <= 1e-10 for c in d["curves"] for p in c["points"])


@pytest.mark.parametrize("args, message", [
    (("--st-min", "3", "--st-max", "2"), "must be below"),
    (("--st-min", "0.5"), "st"),
    (("--curves", "Q_cr,bogus"), "unknown curve"),
    (("--alpha-at", "5"), "--alpha-at"),
    (("--st-min", "nan"), "st"),
    (("--count-at", "2", "5"), "--figure"),  # counting is for the figure only
    (("--count-at", "2", "50", "--figure", "/tmp/valrod-never.png"), "--count-at values must lie"),
    (("--out", "/proc/valrod-never.csv"), "cannot write in directory /proc"),
    (("--figure", "/proc/valrod-never.png"), "cannot write in directory /proc"),
    # each message names the option it is about (these failed in a worker, exit 1, before)
    (("--at", "0.5"), "--at: st"),
    (("--seed-at", "0.9"), "--seed-at: st"),
    (("--seed-at", "30"), "--seed-at values must lie"),
    (("--alpha-min", "0"), "--alpha-min: alpha"),
    (("--alpha", "-1"), "--alpha: alpha"),
])
def test_cli_chart_bad_input_is_one_line_exit_2(args, message) -> None:
    """Before any computing (an unwritable place too: /proc passes a permission check)."""
    if "/proc" in " ".join(args) and not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    r = run_cli("chart", *args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr


@pytest.mark.slow
def test_q_cr_curve_matches_critical_at_every_table2_st() -> None:
    ch = chart.chart(1.2, 10.0, at=TABLE2_ST, seed_at=(2.0, 5.0, 10.0), kinds=("Q_fold",))
    q_cr = {p.st: p for p in ch.of("Q_cr")[0].points}
    rows = {r["st"]: r for r in critical(list(TABLE2_ST))}
    for st in TABLE2_ST:
        assert q_cr[st].Q == pytest.approx(rows[st]["Q_cr"], rel=1e-8), st


def test_chart_figure_draws_every_curve(small_chart) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from valrod import plots

    fig = plots.chart_figure(small_chart)
    left, right = fig.axes[0], fig.axes[1]
    n_fold = sum(1 for c in small_chart.curves if c.kind == "phi_fold")
    styles = [ln.get_linestyle() for ln in left.lines]
    assert styles.count("-") == n_fold and "--" in styles and ":" in styles
    markers = [ln for ln in right.lines if ln.get_marker() == "o"]
    q_cr = small_chart.of("Q_cr")[0]
    assert len(markers) == 1
    assert list(markers[0].get_ydata()) == [p.Q for p in q_cr.points if p.landed != "switch"]
    stars = [ln for ln in right.lines if ln.get_marker() == "*"]
    assert [list(ln.get_ydata()) for ln in stars] == (
        [[p.Q for p in q_cr.points if p.landed == "switch"]] if q_cr.meta.get("switches") else [])
    # the branches of torque maxima: one line per stretch of maxima with Q > 0, through
    # every Q_cr point
    runs = [r for c in small_chart.of("Q_fold") for r in plots._max_runs(c)]
    branches = [ln for ln in right.lines if ln.get_marker() in ("None", "") and ln.get_color() == "tab:blue"]
    assert len(branches) == len(runs) > 0
    drawn = {(float(x), float(y)) for ln in branches for x, y in zip(ln.get_xdata(), ln.get_ydata())}
    assert all((p.st, p.Q) in drawn for p in q_cr.points if p.landed == "st")


def test_q_cr_does_not_depend_on_alpha_and_phi_shifts_by_the_twist() -> None:
    # an isotropic rod's centreline depends on the torque only: the equations of the shape
    # hold Q, not alpha, and the sleeve angle is the twist alpha Q st plus a part of the
    # shape (the writhe), so Q_cr(st) is the same for every alpha and its phi moves by
    # (alpha - 1) Q_cr st (the relation is not built into the chart)
    base = chart.chart(1.9, 2.3, at=(2.0, 2.2), seed_at=(2.0,), kinds=("Q_fold",), alpha=1.0)
    other = chart.chart(1.9, 2.3, at=(2.0, 2.2), seed_at=(2.0,), kinds=("Q_fold",), alpha=1.7)
    for p, q in zip(base.of("Q_cr")[0].points, other.of("Q_cr")[0].points):
        assert p.st == q.st
        assert q.Q == pytest.approx(p.Q, rel=1e-9)
        assert q.phi - p.phi == pytest.approx(0.7 * p.Q * p.st, rel=1e-8)


def _stable_at(st: float, phi: float) -> int:
    from valrod.studies import solve_all

    return sum(1 for pe in solve_all(st, phi) if stability_of(pe.eq).stable)


def _count_at(row: dict, phi: float) -> int:  # type: ignore[type-arg]
    from valrod.studies.chart import reduce_phi

    r = reduce_phi(phi)
    return next(iv["count"] for iv in row["intervals"] if iv["lo"] < r <= iv["hi"])


def test_stable_counts_agree_with_every_equilibrium_solved_on_its_own() -> None:
    """The region counts of the stability chart against solve_all, which lands on every
    equilibrium of the twist path at (st, phi) and tests each one directly."""
    from valrod.studies.chart import stable_counts

    (row,) = stable_counts([2.0])
    assert row["complete"] and len(row["folds"]) == 2
    # away from phi = 0 by more than the fold C: bistable; near the planar state: one
    for phi in (0.7, 5.0, -5.0):  # one phi in each of the three regions
        assert _count_at(row, phi) == _stable_at(2.0, phi), phi
    assert {iv["count"] for iv in row["intervals"]} == {1, 2}


@pytest.mark.slow
@pytest.mark.parametrize("st", [1.5, 4.0, 8.0])
def test_stable_counts_agree_with_solve_all_over_st(st: float) -> None:
    from valrod.studies.chart import stable_counts

    (row,) = stable_counts([st])
    for iv in row["intervals"]:
        for phi in (iv["lo"] + 0.3 * (iv["hi"] - iv["lo"]), iv["lo"] + 0.7 * (iv["hi"] - iv["lo"])):
            assert _count_at(row, phi) == _stable_at(st, phi), (st, phi)


@pytest.mark.slow  # a chart and a classified path (about 10 s on 2 cores)
def test_cli_chart_figure_is_drawn_and_bad_paths_are_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = subprocess.run([sys.executable, "-m", "valrod", "chart", "--st-min", "1.8", "--st-max", "2.6",
                          "--curves", "phi_fold", "--at", "2", "--seed-at", "2", "--count-at", "2",
                          "--figure", str(tmp_path / "c.svg")], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "c.svg").read_text()
    assert text.lstrip().startswith("<?xml") and "stable equilibria" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "valrod", "chart", "--figure", str(tmp_path / "c.txt")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and ".png" in bad.stderr


def test_q_cr_switch_is_located_where_the_twist_paths_torque_maximum_changes_branch() -> None:
    # Q_cr(st) is the larger of two torque maxima of the twist path between st = 2.5 and 3;
    # where they are equal it jumps from one to the other. Checked against critical, which
    # takes the largest torque maximum along whole twist paths
    from valrod.studies import critical

    ch = chart.chart(2.45, 2.65, at=(2.5, 2.6), seed_at=(2.5,), kinds=("Q_fold",))
    switches = [c for c in chart.codim2(ch) if c["kind"] == "switch"]
    assert len(switches) == 1 and switches[0]["status"] == "converged", switches
    sw = switches[0]
    st = sw["st"]
    assert 2.5 < st < 2.6
    before, after = sw["before"], sw["after"]
    assert abs(before["Q"] - after["Q"]) <= 1e-11 * abs(before["Q"])
    assert abs(before["phi"] - after["phi"]) > 1.0  # two different states
    q_cr = ch.of("Q_cr")[0]
    pair = [p for p in q_cr.points if p.landed == "switch"]
    assert len(pair) == 2 and all(p.converged and p.extremum == "max" for p in pair)
    at, below, above = critical([st, st - 1e-3, st + 1e-3])
    assert at["Q_cr"] == pytest.approx(sw["Q"], rel=1e-8)
    assert below["phi_at_Q_cr"] == pytest.approx(before["phi"], abs=0.05)
    assert above["phi_at_Q_cr"] == pytest.approx(after["phi"], abs=0.05)


def test_counts_from_a_figure_path_are_the_charts_counts() -> None:
    # reproduce counts the stable equilibria on the twist paths its figures compute (the
    # twist task, paper direction, with topology): the same rows as stable_counts' own paths
    from valrod.paper import reproduce
    from valrod.studies import twist_path

    task, inputs = reproduce.dataset_recipes()["twist_st2.5"]
    from valrod.studies.runner import execute

    outcome = execute(task, inputs)
    assert outcome.ok, outcome.error
    row = chart.counts_on_path(reproduce.dataset_value(outcome.outputs))
    assert row == chart.stable_counts([2.5])[0]
    with pytest.raises(ValueError, match="classified"):
        chart.counts_on_path(twist_path(2.5, both=False, classify=False, topology=False))


@pytest.mark.parametrize("kind", ["phi_fold", "Q_fold"])
def test_a_seed_at_an_end_of_the_range_gives_a_curve_inside_it(kind: str) -> None:
    """A seed on st_max (the default seed st = 10 with --st-max 10): the curve starts there and
    stays in the range; it used to walk on beyond st_max without end."""
    ch = chart.chart(8.0, 10.0, seed_at=(10.0,), kinds=(kind,))
    curves = ch.of(kind)
    assert curves and all(c.complete for c in curves)
    for c in curves:
        sts = c.column("st")
        assert sts.min() == 8.0 and sts.max() == 10.0  # landed on both ends, nothing beyond
        assert c.points[0].st in (8.0, 10.0) and c.points[-1].st in (8.0, 10.0)


def test_b1_keeps_to_the_st_range_and_finds_where_it_enters() -> None:
    """B1 = 3 at alpha = 1 lies outside [1.2, 2.999]: the curve starts outside, enters the
    range at larger alpha and keeps only its points inside (it used to raise IndexError)."""
    c = chart.b1_curve(0.3, 3.0, st_max=2.999)
    sts = c.column("st")
    assert len(c) > 5 and np.all(sts <= 2.999) and c.complete
    assert any("enters the range" in n for n in c.meta["notes"])
    assert c.column("alpha").min() > 1.0  # B1 falls as alpha grows
    inside = chart.b1_curve(0.3, 3.0, st_min=5.0)
    assert len(inside) >= 1 and np.all(inside.column("st") >= 5.0)
    assert all(n == inside.meta["notes"][i] for i, n in enumerate(dict.fromkeys(inside.meta["notes"])))
    # the default alpha_at = 1 outside [alpha_min, alpha_max] is not on the curve
    c2 = chart.b1_curve(1.5, 2.0)
    assert c2.meta["alpha_at"] == [1.5, 2.0] and c2.column("alpha").min() == 1.5


def test_b1_at_large_st_against_the_out_of_plane_linearisation() -> None:
    """B1 at st from 20 to 92 (alpha 0.51 to 0.55), where the planar compliance's noise
    (~1e-9, of the size alpha st of the compliance) kept the secant above FOLD_TOL
    (1 + |slope|): the curve stopped at alpha = 0.537 (st = 31). Checked against the
    independent reduced problem of test_stability (scipy's DOP853 on the Jacobi fields)."""
    from scipy.optimize import brentq

    from test_stability import out_of_plane_branch_function

    c = chart.b1_curve(0.51, 0.7, (0.5125, 0.525, 0.55), st_max=100.0)  # from st = 6 down
    assert c.complete, c.stops
    by_alpha = {p.alpha: p for p in c.points}
    for alpha in (0.5125, 0.525, 0.55):
        p = by_alpha[alpha]
        assert p.converged and p.landed == "alpha"
        root = brentq(out_of_plane_branch_function, 0.95 * p.st, 1.05 * p.st, args=(alpha,),
                      xtol=1e-13, rtol=1e-15)
        assert p.st == pytest.approx(root, rel=1e-8), alpha
    assert by_alpha[0.5125].st > 90.0


def test_chart_figure_without_q_cr_draws_and_says_so() -> None:
    import matplotlib

    matplotlib.use("Agg")
    from valrod import plots

    ch = chart.Chart(1.0, [chart.b1_curve(2.0, 3.0, (2.5,))], [], 0.0)
    fig = plots.chart_figure(ch)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("not computed" in s for s in texts)


def test_q_cr_with_a_user_seed_still_seeds_every_branch_of_maxima() -> None:
    """--seed-at 10 alone used to miss the branch of maxima that holds Q_cr at st = 2 (and
    report a smaller one): with Q_cr the default seeds are always added."""
    r = run_cli("chart", "--curves", "Q_cr", "--st-min", "1.9", "--st-max", "10", "--at", "2",
                "--seed-at", "10", "--json", "--workers", "1")
    assert r.returncode == 0, r.stderr
    q_cr = next(c for c in json.loads(r.stdout)["curves"] if c["kind"] == "Q_cr")
    at2 = next(p for p in q_cr["points"] if p["st"] == 2.0)
    want = critical([2.0])[0]["Q_cr"]  # the largest torque maximum along the twist path
    assert abs(at2["Q"] - want) < 1e-8 * abs(want)


def test_points_landed_on_phi_keep_the_kind_of_extremum_of_their_stretch() -> None:
    """A Q_fold point landed at phi = k pi (at fixed phi) used to have no extremum, which cut
    the branch of maxima in the figure (st 4 to 4.8 around phi = 0)."""
    ch = chart.chart(3.5, 5.5, at=(4.0, 5.0), seed_at=(4.0,), kinds=("Q_fold",))
    checked = 0
    for c in ch.of("Q_fold"):
        pts = c.points
        for i in range(1, len(pts) - 1):
            if pts[i].landed == "phi" and pts[i - 1].extremum and pts[i - 1].extremum == pts[i + 1].extremum:
                assert pts[i].extremum == pts[i - 1].extremum
                checked += 1
    assert checked >= 2  # phi = 0 and its mirror image 4 pi, crossed by the Q_cr branch


def test_q_fold_extremum_kind_is_that_of_q_along_the_twist_path(twist2_forward) -> None:
    # Q_fold is continued in the (st, T) plane, where the kind of extremum comes through
    # dT/dphi: checked on the located torque maxima and minima of the twist path at st = 2
    # both ways (phi -> -phi flips the sign of dT/dphi and turns a maximum into a minimum)
    opts = SolverOptions()
    backward = twist_path(2.0, both=False, direction=-1, classify=False, topology=False)
    signs = set()
    for br in (twist2_forward, backward):
        for sp in (q for q in br.special_points if q.kind in ("Q_max", "Q_min")):
            p = chart.refine(chart.TESTS["Q_fold"], br.equilibrium(sp.index), opts)
            assert p.converged and p.Q == pytest.approx(sp.Q, rel=1e-9)
            assert p.extremum == sp.kind[2:], (sp.phi, sp.kind, p.extremum)
            signs.add(np.sign(loads.response(p.eq).dT_dphi))
    assert signs == {-1.0, 1.0}


@pytest.fixture(scope="module")
def tight_chart() -> chart.Chart:
    """Q_fold (and Q_cr) over st in [1.05, 2], seeded at st = 2 (about 1 min)."""
    return chart.chart(1.05, 2.0, at=(1.05, 1.1, 1.15), seed_at=(2.0,), kinds=("Q_fold",))


@pytest.fixture(scope="module")
def tight_rows() -> dict[float, dict]:  # type: ignore[type-arg]
    """``critical`` at st = 1.1 and 1.15, by st: its twist paths take about 4 min on 2 cores."""
    return {r["st"]: r for r in critical([1.1, 1.15])}


@pytest.mark.slow
def test_q_cr_curve_reaches_the_tight_loops_below_st_1_2(tight_chart, tight_rows) -> None:
    # below st = 1.2 the loop at the torque maximum is tight (T = 800 at st = 1.1) and nearly
    # free to slide along the rod; continued in the (st, T) plane the curve gets there
    q_cr = tight_chart.of("Q_cr")[0]
    assert q_cr.complete, q_cr.stops
    rows = tight_rows
    for st in (1.1, 1.15):
        (p,) = q_cr.at(st)
        assert p.converged and p.residual <= 1e-10
        assert p.Q == pytest.approx(rows[st]["Q_cr"], rel=1e-8)
        assert abs(p.sigma) <= 1e-9 * (1.0 + abs(p.slope))


@pytest.mark.slow
def test_phi_fold_curve_reaches_the_tight_loops_from_the_seed_at_st_2(tight_rows) -> None:
    """As `valrod chart --st-min 1.1` continues it. On the way down it stopped at st = 1.1619
    (a remesh at a phi-fold took the fold's null vector for the symmetry's), at 1.1322 (a
    start extrapolated from two points 1e-9 apart) and then at 1.1324: a tight loop's slide
    along the rod is a curved near-null valley, along which no Newton step decreased the
    residual left at 1e-10 (solver._curved_step)."""
    ch = chart.chart(1.1, 2.0, at=(1.1, 1.15), seed_at=(2.0,), kinds=("phi_fold",))
    curves = ch.of("phi_fold")
    assert curves and all(c.complete for c in curves), [c.stops for c in curves]
    for st in (1.1, 1.15):
        landed = [p for c in curves for p in c.at(st)]
        folds = tight_rows[st]["phi_folds"]
        assert folds
        for f in folds:
            near = [p for p in landed if abs(p.Q - f["Q"]) <= 1e-6 * (1 + abs(f["Q"]))]
            assert near, (st, f, [(p.phi, p.Q) for p in landed])
            p = near[0]
            assert p.converged and p.residual <= 1e-10
            assert _bordered_singular_ratio(p.eq) <= 1e-9
            k = round((p.phi - f["phi"]) / (4 * PI))
            assert p.phi - 4 * PI * k == pytest.approx(f["phi"], rel=1e-8)
            assert p.Q == pytest.approx(f["Q"], rel=1e-8) and p.T == pytest.approx(f["T"], rel=1e-8)


@pytest.mark.slow
def test_q_cr_tends_to_the_torque_maximum_of_the_localized_loop(tight_chart) -> None:
    # as st -> 1 the rod at its torque maximum is a localized loop on a nearly straight
    # twisted rod, whose end-shortening D(T, Q) is known in closed form (infinite rod).
    # At fixed D = st - 1 the largest Q of the loops is the limit of Q_cr; at st = 1.05
    # the finite rod's correction, ~exp(-sqrt(T) ...), is far below 1e-9
    from scipy.optimize import brentq, minimize_scalar

    from valrod.rod.closed_form import localized_loop_end_shortening as D

    st = 1.05
    (p,) = tight_chart.of("Q_cr")[0].at(st)
    assert p.converged and p.residual <= 1e-10

    def q_of(T: float) -> float:  # the Q of the loop with end-shortening st - 1 under tension T
        return brentq(lambda q: D(T, q) - (st - 1.0), 0.0, 2.0 * math.sqrt(T) * (1 - 1e-15), xtol=1e-14)

    hi = (4.0 / (st - 1.0)) ** 2  # D(T, 0) = 4 / sqrt(T): no loop this long above it
    best = minimize_scalar(lambda T: -q_of(T), bounds=(1e-2 * hi, hi * (1 - 1e-12)), method="bounded",
                           options={"xatol": 1e-10 * hi})
    assert p.Q == pytest.approx(q_of(best.x), rel=1e-9)
    assert p.T == pytest.approx(best.x, rel=1e-6)  # Q is flat in T at its maximum: a weaker check


def test_q_fold_at_another_alpha_is_the_same_states_with_the_twist_added() -> None:
    # the twisting moment M1 = Q is constant along an isotropic rod and the centreline
    # equations do not contain alpha: the equilibria at alpha are those at alpha = 1 with
    # the sleeve turned further by the extra twist (alpha - 1) Q st, so Q_fold (dQ/dphi = 0
    # at fixed st) has the same st, Q and T, and phi shifted by it (mod 4 pi)
    one = chart.chart(3.8, 4.2, 1.0, at=(4.0,), seed_at=(4.0,), kinds=("Q_fold",))
    two = chart.chart(3.8, 4.2, 2.0, at=(4.0,), seed_at=(4.0,), kinds=("Q_fold",))
    a = sorted((p for c in one.of("Q_fold") for p in c.at(4.0)), key=lambda p: p.Q)
    b = sorted((p for c in two.of("Q_fold") for p in c.at(4.0)), key=lambda p: p.Q)
    assert len(a) == len(b) >= 2
    for p, q in zip(a, b):
        assert q.Q == pytest.approx(p.Q, abs=1e-9) and q.T == pytest.approx(p.T, abs=1e-8)
        shift = q.phi - p.phi - p.Q * 4.0
        assert abs(shift - 4 * math.pi * round(shift / (4 * math.pi))) <= 1e-8, (p.phi, q.phi, p.Q)
        assert q.extremum == p.extremum


def test_the_unfolding_direction_at_a_phi_fold_is_the_symmetry_s_after_a_remesh() -> None:
    """At a phi-fold the angle-controlled Jacobian J has two left null vectors, the symmetry's
    and the fold's, and the smallest singular vector of J is a mix of them. The torque row
    (phi free) needs the symmetry's, the one orthogonal to dF/dphi: with the mix it converges
    to a point that is not an equilibrium. A phi_fold curve continued from st = 1.2 stopped at
    st = 1.1619 that way, where the tension asked for one more shooting segment (a remesh,
    after which the direction is recomputed)."""
    from valrod.equilibrium.solver import symmetry_left_null

    br = twist_path(1.5, both=False, direction=1, classify=False, topology=False)
    folds = [sp for sp in br.special_points if sp.kind == "fold"]
    assert len(folds) == 2
    for sp in folds:
        eq = br.equilibrium(sp.index)
        ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
        c = ev.column("phi")
        w = symmetry_left_null(ev.jac_u, c)
        scale = float(np.linalg.norm(ev.jac_u, 2))
        assert np.linalg.norm(w @ ev.jac_u) <= 1e-10 * scale and abs(w @ c) <= 1e-12 * np.linalg.norm(c)
        assert abs(left_null_vector(ev.jac_u) @ c) > 1e-3 * np.linalg.norm(c)  # J's own is the mix
        for dQ in (-1e-3, 1e-4):  # either side of the fold's torque, on a finer mesh
            r = chart._torque_row(eq, eq.st, eq.Q + dQ, eq.options, segments=eq.segments + 1)
            assert r.converged and r.residual <= 1e-10 and r.segments == eq.segments + 1, r.message
            assert r.Q == pytest.approx(eq.Q + dQ, rel=1e-12)


def test_a_start_is_not_extrapolated_far_beyond_the_last_chord() -> None:
    """After the step was cut, the last two points lie close together and their difference is
    mostly noise (largest along a tight loop's sliding, a near-null direction). Extrapolated
    over a step 5e7 times their distance it gave a start Newton diverged from (residual 5e3),
    which stopped the phi_fold curve at st = 1.1322; beyond MAX_EXTRAPOLATION chords the last
    state is the start."""
    from dataclasses import replace

    from valrod import solve

    test = chart.TESTS["phi_fold"]
    eq = solve(2.0, 1.0)
    rng = np.random.default_rng(0)

    def point(e):  # type: ignore[no-untyped-def]
        return chart.CurvePoint(st=e.st, phi=e.phi, Q=e.Q, T=e.T, P=0.0, alpha=1.0, sigma=0.0,
                                residual=e.residual, converged=True, eq=e)

    a = point(eq)
    noise = 1e-6 * rng.standard_normal(eq.unknowns.size)
    b = point(replace(eq, st=eq.st + 1e-9, unknowns=eq.unknowns + noise))
    xy_b = chart._coords(test, b.eq)
    chord = xy_b - chart._coords(test, a.eq)
    near = chart._extrapolated(b, a, test, xy_b + 1.5 * chord)  # a step like the last: extrapolated
    expected = b.eq.unknowns + 1.5 * (b.eq.unknowns - a.eq.unknowns)
    assert np.allclose(near.unknowns, expected, rtol=0, atol=1e-15)
    far = chart._extrapolated(b, a, test, xy_b + 5e7 * chord)
    assert far is b.eq


def test_an_error_in_the_first_tangent_dies_out_along_the_curve() -> None:
    """Carried along points of a known curve (the parabola y = x^2 / 2, chord 0.05), a
    tangent that starts 0.06 rad off: the circle's reflection alone brings the error back
    with its sign flipped at every step; averaged with the three points' it halves, down
    to DAMP_MIN (3e-3 rad), below which the circle's tangent is kept as it is."""
    xs = np.linspace(0.0, 2.0, 41)
    pts = np.column_stack((xs, 0.5 * xs**2))

    def truth(x: float) -> np.ndarray:
        return np.array([1.0, x]) / math.hypot(1.0, x)

    def error(t: np.ndarray, x: float) -> float:
        return math.acos(min(1.0, float(np.dot(t, truth(x)))))

    err = 0.06
    t0 = np.array([math.cos(err), math.sin(err)])
    t_circle, t_damped = t0, t0
    for k in range(1, len(xs)):
        t_circle = chart._tangent_at_end(pts[k - 1], pts[k], t_circle)
        t_damped = chart.next_tangent(pts[k - 2] if k > 1 else None, pts[k - 1], pts[k], t_damped)
    assert error(t_circle, xs[-1]) > 0.04  # still there after 40 steps
    assert error(t_damped, xs[-1]) < chart.DAMP_MIN


def test_p_fold_from_the_seed_at_st_2_takes_steps_of_its_own_size() -> None:
    """The P_fold curve from st = 2 to 12: it carried a 0.06 rad tangent error from its
    seed, every other prediction missed and the steps fell to 0.004 (about 800 points, 20 s
    in that range); with the damped tangent it needs a few dozen, and lands where the curve
    traced from st = 10 does."""
    a = chart.chart(2.0, 12.0, at=(10.0,), seed_at=(2.0,), kinds=("P_fold",)).curves[0]
    b = chart.chart(9.0, 12.0, at=(10.0,), seed_at=(10.0,), kinds=("P_fold",)).curves[0]
    assert a.complete and len(a) < 120, len(a)
    (pa,), (pb,) = a.at(10.0), b.at(10.0)
    assert pa.converged and pb.converged
    assert pa.phi == pytest.approx(pb.phi, rel=1e-9) and pa.Q == pytest.approx(pb.Q, rel=1e-8)


@pytest.mark.slow
def test_seed_paths_at_large_alpha_reach_their_folds() -> None:
    """The twist part of phi grows with alpha: at alpha = 10 the folds of the st = 18 path
    lie at |phi| = 83, beyond the safety cap of alpha = 1 (42), where the path used to stop
    and the chart had no seed and no curve, silently. The cap now grows with alpha: the path
    returns to the planar state, and the curve its folds seed is traced; its other fold is
    that curve's mirror image, skipped before it is refined (its torque row stalled at
    8e-5)."""
    from valrod.studies.loading import paper_direction, twist_path

    br = twist_path(18.0, 10.0, both=False, direction=paper_direction(18.0), classify=False, topology=False)
    assert br.meta["complete"], br.meta["stop"]
    folds = [sp.phi for sp in br.special_points if sp.kind == "fold"]
    assert folds and max(abs(p) for p in folds) > 42.0
    ch = chart.chart(17.0, 19.0, 10.0, at=(18.0,), seed_at=(18.0,), kinds=("phi_fold",))
    assert len(ch.curves) == 2 and not ch.meta["failures"]
    for c in ch.curves:
        (p,) = [q for q in c.points if q.landed == "st" and q.st == 18.0] or [None]
        assert p is not None and p.converged
        assert min(abs(p.phi - f) for f in folds + [-f for f in folds]) < 1e-6


def _cp(st: float, phi: float, Q: float, T: float = 1.0, P: float = 1.0) -> chart.CurvePoint:
    return chart.CurvePoint(st=st, phi=phi, Q=Q, T=T, P=P, alpha=1.0, sigma=0.0, residual=0.0,
                            converged=True, eq=None)  # type: ignore[arg-type]


def test_a_step_across_its_mirror_state_is_told_from_one_across_q_zero_elsewhere() -> None:
    """Through its mirror state (phi = 2 pi, Q = 0) phi - 2 pi is odd in Q along a curve:
    a step across it, short or long, is a crossing (interpolated through the point before
    it); one across Q = 0 at phi = 2 pi + 1e-3 is not."""
    def on(q: float, off: float = 0.0) -> chart.CurvePoint:  # phi - 2 pi = 0.3 Q + 2 Q^3 (odd)
        return _cp(3.0 - 4.0 * q * q, 2 * math.pi + off + 0.3 * q + 2.0 * q**3, q)

    for qa, qb in ((-1e-3, 2e-3), (-0.01, 0.005), (-0.005, 0.015), (-2e-4, 0.02)):
        assert chart._crosses_mirror(on(qa), on(qb), on(1.1 * qa)), (qa, qb)
        assert not chart._crosses_mirror(on(qa, 1e-3), on(qb, 1e-3), on(1.1 * qa, 1e-3)), (qa, qb)
        assert not chart._crosses_mirror(on(qa, 1e-3), on(qb, 1e-3)), (qa, qb)
    assert chart._crosses_mirror(on(-1e-3), on(2e-3))  # without the point before: the chord
    # long steps miss by the cube of the step, and are not taken for crossings (the curve is
    # then traced through its mirror state instead of completed by the image)
    assert not chart._crosses_mirror(on(-0.1), on(0.05))
    assert not chart._crosses_mirror(on(-0.3), on(0.2), on(-0.33))
    assert not chart._crosses_mirror(on(-0.02), on(-0.01))  # Q does not change sign
    assert chart._crosses_mirror(_cp(2.0, 6 * math.pi - 1e-9, -1e-3), _cp(2.0, 6 * math.pi + 1e-9, 1e-3))


def test_a_mirror_state_crossed_is_extrapolated_from_the_even_loads() -> None:
    """st, T and P are even in Q through the mirror state: from points approaching it along
    st = 3 - 4 Q^2 + 50 Q^4 (T, P alike) their values at Q = 0 to the Q^4 term's size, with
    the bracket its last point and that point's image."""
    qs = -np.geomspace(1.5e-2, 1.5e-3, 12)
    side = [_cp(3.0 - 4 * q * q + 50 * q**4, 2 * math.pi + 0.1 * q, q, T=3.5 + q * q, P=3.9 - 2 * q * q)
            for q in qs]
    x = chart._crossing(side)
    assert x["status"] == "extrapolated" and x["phi"] == 2 * math.pi and x["fitted_points"] == 12
    assert abs(x["st"] - 3.0) <= 1e-6 and abs(x["T"] - 3.5) <= 1e-12 and abs(x["P"] - 3.9) <= 1e-12
    assert x["error"]["st"] <= 1e-5
    lo, hi = x["bracket"]
    assert lo["Q"] == -hi["Q"] == qs[-1] and lo["phi"] + hi["phi"] == pytest.approx(4 * math.pi, abs=1e-15)
    assert chart._crossing(side[-2:])["status"] == "bracketed"  # too few points to fit


def test_a_blind_first_probe_tries_the_other_side_and_shorter() -> None:
    def at(t: float):  # type: ignore[no-untyped-def]
        if t > -1e-5:
            raise chart.FoldFailed("no equilibrium on this side")
        return None, t, None

    assert chart._probe(at, 1e-4)[0] == -1e-4  # the other side

    def near(t: float):  # type: ignore[no-untyped-def]
        if abs(t) > 1e-5:
            raise chart.FoldFailed("no equilibrium this far")
        return None, t, None

    assert chart._probe(near, 1e-4)[0] == pytest.approx(1e-6, rel=1e-12)  # then shorter

    def never(t: float):  # type: ignore[no-untyped-def]
        raise chart.FoldFailed("none anywhere")

    with pytest.raises(chart.FoldFailed, match="none anywhere"):
        chart._probe(never, 1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [1.0, 2.0])
def test_p_fold_curves_pass_their_mirror_state_at_the_planar_loop(alpha: float) -> None:
    """valrod chart --curves P_fold: one pair of curves meets at phi = 2 pi, Q = 0, where
    neither plane is regular (it exited 1 there, and at alpha = 2 another curve stopped 1e-8
    short of st = 20, its landing probe beyond a phi-fold). The state there is the planar
    loop: its tension is the closed form's at the extrapolated st (and at alpha = 1 that st
    is 3, where B1 is); every curve is complete."""
    from valrod.rod import closed_form

    r = run_cli("chart", "--curves", "P_fold", "--alpha", f"{alpha:g}", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["curves"] and all(c["complete"] and not c["stops"] for c in d["curves"])
    (x,) = [e for e in d["codim2"] if e["kind"] == "mirror_state"]
    assert x["status"] == "extrapolated" and abs(math.remainder(x["phi"], 2 * math.pi)) == 0.0
    assert x["T"] == pytest.approx(closed_form.planar_loop_axial_force(x["st"]), rel=1e-6)
    if alpha == 1.0:
        assert x["st"] == pytest.approx(3.0, abs=1e-6)
    lo, hi = x["bracket"]
    assert lo["st"] == hi["st"] and abs(lo["Q"]) <= 1e-2 and lo["Q"] == -hi["Q"]
    c = d["curves"][x["curve"]]
    assert c["mirrored_points"] * 2 == len(c["points"])
    assert all(p["converged"] and p["residual"] <= 1e-10 for c in d["curves"] for p in c["points"])


@pytest.mark.slow
def test_a_p_fold_curve_that_stalls_at_b1_is_completed_by_its_image() -> None:
    """Seeded at st = 3.2 the P_fold curve runs from its symmetric state at phi = 0 (landed)
    into B1 (st = 3, phi = 0, Q = 0), where neither plane is regular and the steps stall
    before crossing it; its points approach it evenly in Q, so it is completed by its image
    (it exited 1 there). B1's planar state has the closed-form planar tension."""
    from valrod.rod import closed_form

    r = run_cli("chart", "--st-min", "2.5", "--st-max", "3.5", "--at", "3", "--seed-at", "3.2",
                "--curves", "P_fold", "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert all(c["complete"] for c in d["curves"])
    (x,) = [e for e in d["codim2"] if e["kind"] == "mirror_state"]
    assert x["status"] == "extrapolated" and x["phi"] == 0.0
    assert x["st"] == pytest.approx(3.0, abs=1e-6)
    assert x["T"] == pytest.approx(closed_form.planar_axial_force(3.0), rel=1e-6)


def test_st_fold_copies_follow_the_last_phi_fold_curve_and_b1_stays_last() -> None:
    def curve(kind: str, image_of: int | None = None) -> chart.Curve:
        meta = {} if image_of is None else {"image_of": image_of}
        return chart.Curve(kind, 1.0, [], True, [], 0.0, meta=meta)

    ch = chart.Chart(1.0, [curve("Q_fold"), curve("phi_fold"), curve("phi_fold", 1), curve("B1")], [], 0.0)
    for kinds, want in ((("st_fold", "B1"), ["st_fold", "st_fold", "B1"]),
                        (("phi_fold", "st_fold", "B1"), ["phi_fold", "phi_fold", "st_fold", "st_fold", "B1"]),
                        (("Q_fold", "st_fold"), ["Q_fold", "st_fold", "st_fold"])):
        got = ch.only(kinds).curves
        assert [c.kind for c in got] == want, kinds
        for i, c in enumerate(got):
            j = c.meta.get("image_of")
            if j is not None:
                assert got[j].kind == c.kind and got[j].meta.get("image_of") is None and j == i - 1


def test_default_marks_are_the_column_heads_of_table2() -> None:
    from valrod.paper.published import TABLE2_ST as printed
    from valrod.studies.chart import DEFAULT_MARKS, default_marks

    assert DEFAULT_MARKS == printed
    assert default_marks(2.0, 5.0) == [2.0, 3.0, 4.0, 5.0] and default_marks(11.0, 20.0) == []
