"""Issue 12, section 2: the thickness of a state and the first self-contact of a rod of
radius r along a path.

Truths from outside the thickness code: a brute-force minimum over all sampled pairs of the
point-tangent radius (the radius of the circle tangent to the rod at one point through
another, Gonzalez and Maddocks' characterisation of thickness), the planar loop (a
centreline through itself, thickness 0), and the located contact's own definition
(thickness = r) under tightened tolerances.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import valrod
from valrod.equilibrium.solver import SolverOptions
from valrod.geometry.contact import check_radius, contact_event, tangent_frames, thickness
from valrod.paths.continuation import ContinuationOptions
from valrod.studies import critical_values, twist_path


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "valrod", *args], capture_output=True, text=True,
                          timeout=300)


def _brute_force_thickness(eq: valrod.Equilibrium, n: int) -> float:
    """min over sampled pairs i != j of the point-tangent radius |d|^2 / (2 |t_i x d|),
    d = r_j - r_i: the local radius of curvature as j -> i, half the chord of a
    double-critical pair."""
    y = eq.shape(n).states
    P = y[:, 10:13]
    t, _ = tangent_frames(y)
    best = math.inf
    for i in range(n):
        d = P - P[i]
        cross = np.linalg.norm(np.cross(t[i], d), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.sum(d * d, axis=1) / (2.0 * cross)
        r[i] = math.inf
        r[~np.isfinite(r)] = math.inf
        best = min(best, float(np.min(r)))
    return best


def test_thickness_of_the_planar_buckled_shape_against_brute_force() -> None:
    eq = valrod.solve(2.0, 0.0)
    th = thickness(eq)
    assert th.kind == "curvature" and math.isinf(th.pair_distance)
    # the brute force converges like the square of the spacing: 1e-7 at 3001 samples
    assert abs(th.value / _brute_force_thickness(eq, 3001) - 1.0) < 1e-6
    # the planar shape's curvature is largest at its middle (and, by its symmetry, 1/|M(0.5)|)
    y = eq.shape(np.array([0.5])).states[0]
    assert abs(th.value * math.hypot(y[4], y[5]) - 1.0) < 1e-10  # integration noise


def test_thickness_of_a_spatial_state_set_by_a_pair_against_brute_force() -> None:
    eq = valrod.solve(3.0, 2.0)
    th = thickness(eq)
    assert th.kind == "pair" and th.value < th.curvature_radius
    assert abs(th.value - _brute_force_thickness(eq, 3001)) < 1e-9
    # the chord of the pair is normal to the rod at both ends, and twice the thickness long
    y = eq.shape(np.array([th.s1, th.s2])).states
    t, _ = tangent_frames(y)
    chord = y[0, 10:13] - y[1, 10:13]
    assert abs(np.linalg.norm(chord) - 2.0 * th.value) < 1e-12
    assert max(abs(chord @ t[0]), abs(chord @ t[1])) < 1e-10
    # converged: a finer search sampling finds the same pair
    assert abs(thickness(eq, samples=4001).value - th.value) < 1e-12


def test_thickness_falls_to_zero_at_the_planar_loop() -> None:
    br = twist_path(2.0, both=False, classify=False, topology=False, radius=0.02)
    loop = next(sp for sp in br.special_points if sp.kind == "planar" and sp.info.get("loop"))
    th = br["thickness"]
    assert th[loop.index] < 1e-6
    before = th[loop.index - 6:loop.index + 1]
    assert np.all(np.diff(before) < 0)  # closing in on the loop
    # and the located contact comes before the loop, where the thickness is the radius
    sp = next(sp for sp in br.special_points if sp.kind == "contact")
    assert sp.index < loop.index and abs(th[sp.index] - 0.02) < 1e-9


def test_contact_onset_at_st_2_is_located_to_1e_8() -> None:
    _check_onset(2.0, 0.02)


def _check_onset(st: float, r: float) -> None:
    def onset(options: ContinuationOptions | None) -> tuple[float, float, valrod.Equilibrium]:
        br = twist_path(st, both=False, classify=False, topology=False, radius=r, options=options)
        sp = [sp for sp in br.special_points if sp.kind == "contact"]
        assert len(sp) == 1 and sp[0].status == "converged"
        return sp[0].phi, br["thickness"][sp[0].index], br.equilibrium(sp[0].index)

    phi, th, eq = onset(None)
    tight = ContinuationOptions(solver=SolverOptions(tol=1e-12, rtol=1e-12), locate_tol=1e-12)
    phi_t, th_t, _ = onset(tight)
    assert abs(th - r) < 1e-9 and abs(th_t - r) < 1e-9
    assert abs(phi - phi_t) < 1e-8
    # the stored state, re-solved from the branch file's unknowns, has that thickness
    assert abs(thickness(eq).value - r) < 1e-9


@pytest.mark.slow
def test_contact_onset_at_st_1p2_is_located_to_1e_8() -> None:
    _check_onset(1.2, 0.02)


def test_contact_moves_monotonically_with_the_radius() -> None:
    radii = (0.005, 0.01, 0.02, 0.05)
    opts = ContinuationOptions(events=tuple(contact_event(r) for r in radii))
    br = twist_path(2.0, both=False, classify=False, topology=False, options=opts)
    at = {sp.info["thickness_level"]: sp for sp in br.special_points if sp.kind == "contact"}
    assert sorted(at) == sorted(radii)
    # a thicker rod touches itself earlier along the path
    arcs = [at[r].arclength for r in radii]
    assert all(a > b for a, b in zip(arcs, arcs[1:]))
    for r in radii:
        assert abs(br["thickness"][at[r].index] - r) < 1e-9


def test_rows_beyond_the_first_contact_are_penetrating() -> None:
    br = twist_path(2.0, classify=False, topology=False, radius=0.05)
    pen, th, arc = br["penetrating"], br["thickness"], br["arclength"]
    contacts = [sp for sp in br.special_points if sp.kind == "contact"]
    assert len(contacts) == 2  # one per direction, mirror images
    assert abs(contacts[0].phi + contacts[1].phi) < 1e-8
    for sp in contacts:
        side = np.sign(sp.arclength)
        same = np.sign(arc) == side
        beyond = same & (np.abs(arc) > abs(sp.arclength))
        assert np.all(pen[beyond] == 1.0) and np.all(pen[same & ~beyond] == 0.0)
        # up to the contact the rod is thicker than its radius
        assert np.all(th[same & (np.abs(arc) < abs(sp.arclength))] > 0.05)


def test_critical_values_say_what_comes_before_contact() -> None:
    br = twist_path(2.0, both=False, classify=False, topology=False, radius=0.02)
    c = critical_values(br)
    assert c["radius"] == 0.02 and c["contact"] is not None
    assert set(c["contact"]) >= {"phi", "Q", "T", "s1", "s2", "x", "y", "z"}
    # at st = 2 the torque maximum comes first; the loop's T_max (a crossing) never does
    assert c["Q_cr_before_contact"] is True and c["T_max_before_contact"] is False
    assert [f["before_contact"] for f in c["phi_folds"]] == [True, False]
    # without a radius none of these keys
    assert "contact" not in critical_values(twist_path(2.0, both=False, classify=False, topology=False))


@pytest.mark.parametrize("bad", [0.0, -0.01, 0.5, math.nan, math.inf])
def test_a_radius_out_of_range_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="radius"):
        check_radius(bad)
    with pytest.raises(ValueError, match="radius"):
        twist_path(2.0, radius=bad)


def test_cli_twist_reports_the_contact_and_refuses_a_bad_radius() -> None:
    res = run_cli("twist", "--st", "2", "--phi-min", "0", "--radius", "0.02", "--json")
    assert res.returncode == 0, res.stderr
    side = json.loads(res.stdout)
    sp = [p for p in side["special_points"] if p["kind"] == "contact"]
    assert len(sp) == 1 and abs(sp[0]["thickness"] - 0.02) < 1e-9
    bad = run_cli("twist", "--st", "2", "--radius", "-1")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "radius" in bad.stderr


def test_cli_solve_json_has_the_thickness() -> None:
    res = run_cli("solve", "--st", "3", "--phi", "2", "--radius", "0.25", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert abs(out["thickness"] - thickness(valrod.solve(3.0, 2.0)).value) < 1e-12
    assert out["thickness_kind"] == "pair" and out["penetrating"] is True


def test_cli_shapes_writes_each_special_point_and_the_contact_touches(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from valrod.io.output import read_shape_csv

    res = run_cli("twist", "--st", "2", "--phi-min", "0", "--radius", "0.05", "--json",
                  "--shapes", str(tmp_path / "shapes"))
    assert res.returncode == 0, res.stderr
    side = json.loads(res.stdout)
    names = sorted(p.name for p in (tmp_path / "shapes").iterdir())
    assert names == sorted(f"{sp['kind']}_{sp['index']}.csv" for sp in side["special_points"])
    sp = next(sp for sp in side["special_points"] if sp["kind"] == "contact")
    s, states = read_shape_csv(tmp_path / "shapes" / f"contact_{sp['index']}.csv")
    # the closest approach of the written centreline, by brute force, away from the diagonal
    P = states[:, 10:13]
    d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
    i, j = np.triu_indices(len(s), k=20)
    k = int(np.argmin(d[i, j]))
    assert abs(d[i[k], j[k]] - 2 * 0.05) < 1e-3  # 201 points: the sampled minimum
    assert abs(s[i[k]] - sp["s1"]) < 1e-2 and abs(s[j[k]] - sp["s2"]) < 1e-2
    bad = run_cli("twist", "--st", "2", "--shapes", str(tmp_path / "shapes" / names[0]))
    assert bad.returncode == 2 and "--shapes" in bad.stderr


def test_plots_draw_the_rows_beyond_contact_in_grey() -> None:
    import matplotlib

    matplotlib.use("Agg")
    from valrod import plots

    br = twist_path(2.0, both=False, topology=False, radius=0.05)
    ax = plots.load_deflection(br)
    lines = [ln for ln in ax.get_lines() if str(ln.get_gid()).startswith("valrod-branch")]
    grey = [ln for ln in lines if ":penetrating:" in str(ln.get_gid())]
    assert grey and all(ln.get_color() == plots.PENETRATING_COLOR for ln in grey)
    # the stability styles are kept beyond contact: both stable and unstable rows lie there
    assert {str(ln.get_gid()).rsplit(":", 1)[1] for ln in grey} >= {"stable", "unstable"}
    # every point beyond the contact is drawn grey, every point before it in colour
    sp = next(sp for sp in br.special_points if sp.kind == "contact")
    phi_beyond = br["phi"][sp.index + 1:]
    drawn_grey = np.concatenate([ln.get_xdata() for ln in grey])
    assert all(np.min(np.abs(drawn_grey - p)) < 1e-12 for p in phi_beyond)
    assert "beyond first contact" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_a_rod_thicker_than_its_planar_shape_is_in_contact_from_the_start() -> None:
    """Radius above the planar shape's thickness (0.2011 at st = 2): the contact is the start
    itself (status 'at start'), every row is penetrating, no critical value comes first."""
    r = 0.25
    assert thickness(valrod.solve(2.0, 0.0)).value < r
    br = twist_path(2.0, classify=False, topology=False, radius=r)
    start = [sp for sp in br.special_points if sp.kind == "contact"]
    assert len(start) == 1 and start[0].status == "at start" and start[0].phi == 0.0
    assert np.all(br["penetrating"] == 1.0)
    c = critical_values(twist_path(2.0, both=False, classify=False, topology=False, radius=r))
    assert c["contact"]["status"] == "at start"
    assert not c["Q_cr_before_contact"] and not any(f["before_contact"] for f in c["phi_folds"])


def test_cli_straight_rod_with_a_radius_says_it_does_not_touch() -> None:
    res = run_cli("solve", "--st", "1", "--phi", "1", "--radius", "0.1")
    assert res.returncode == 0, res.stderr
    assert "thickness: unbounded" in res.stdout and "does not touch itself" in res.stdout
    out = json.loads(run_cli("solve", "--st", "1", "--phi", "1", "--radius", "0.1", "--json").stdout)
    assert out["thickness"] is None and out["penetrating"] is False


def test_onset_chart_puts_every_radius_thicker_than_the_start_at_the_start() -> None:
    """At st = 7 the planar shape's lobes cross (thickness 0): every rod touches itself
    before any twist, whatever its radius."""
    from valrod.studies import onset_chart

    (row,) = onset_chart([7.0], radii=(0.005, 0.05))
    assert row["contact"] == {0.005: 0.0, 0.05: 0.0}
    assert row["contact_first"] == {0.005: True, 0.05: True}


def test_a_branch_with_a_contact_reads_back(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from valrod.paths.branch import Branch

    res = run_cli("twist", "--st", "3", "--phi-min", "0", "--phi-max", "8", "--radius", "0.02",
                  "--out", str(tmp_path / "t.csv"))
    assert res.returncode == 0, res.stderr
    br = Branch.read_csv(tmp_path / "t.csv")
    (sp,) = br.specials("contact")
    assert sp.phi == br["phi"][sp.index] and abs(br["thickness"][sp.index] - 0.02) < 1e-9
    assert sp.info["s1"] < sp.info["s2"]


def test_cli_critical_shapes_writes_each_path_s_special_points(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from valrod.io.output import read_shape_csv

    res = run_cli("critical", "--st", "2", "3", "--radius", "0.02", "--json", "--shapes", str(tmp_path / "s"))
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    assert all("shapes" not in r for r in rows)  # the shapes go to files, not into the JSON
    names = {p.name for p in (tmp_path / "s").iterdir()}
    for r in rows:
        (c,) = [n for n in names if n.startswith(f"st{r['st']:g}_contact_")]
        s, states = read_shape_csv(tmp_path / "s" / c)
        # the contact shape's closest pair (brute force on its 201 points) is the row's contact
        P = states[:, 10:13]
        d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
        i, j = np.triu_indices(len(s), k=20)
        k = int(np.argmin(d[i, j]))
        assert abs(d[i[k], j[k]] - 0.04) < 1e-3
        assert abs(s[i[k]] - r["contact"]["s1"]) < 1e-2
        assert any(n.startswith(f"st{r['st']:g}_Q_max_") for n in names)
