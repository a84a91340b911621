"""Twist, writhe, link and thickness of any rod problem's state (issue 29, item 5), each against
a truth that is not the code under test: closed forms (a straight twisted rod, the helix of a
free naturally curved and twisted rod, a circular arc), Fuller's single-integral writhe, the
Calugareanu-White-Fuller integer, the paper's rod through its own VAL code, and derivatives by
finite differences."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as hs
from scipy.optimize import brentq

import valrod
from valrod.analysis.rod_stability import stability
from valrod.cli import main
from valrod.equilibrium.rod_state import solve_problem
from valrod.geometry.contact import RodCurve, thickness
from valrod.geometry.topology import closure_axis, topology
from valrod.rod.layout import rotation
from valrod.rod.problem_file import assign, read_problem
from valrod.studies.rod_study import shape_facts, solve


def _free_helix(tau: float, kap: float, length: float = 1.0) -> valrod.Problem:
    rod = valrod.Rod(length=length, curvature=(tau, kap, 0.0), torsion=0.8)
    return valrod.Problem(rod, valrod.Clamp(), valrod.Free())


def _helix_thickness(tau: float, kap: float, length: float) -> float:
    """Closed form: min of 1/kappa and half of every double-critical chord of the helix of radius
    a = k/w^2 and pitch 2 pi b, b = tau/w^2: d(dt)^2 = 4 a^2 sin^2(dt/2) + b^2 dt^2 is critical
    where a^2 sin(dt) + b^2 dt = 0, for turning angles dt = w ds up to w L."""
    w2 = tau * tau + kap * kap
    a, b, w = kap / w2, tau / w2, math.sqrt(w2)
    f = lambda d: a * a * math.sin(d) + b * b * d  # noqa: E731
    grid = np.linspace(1e-6, w * length, 40_001)
    vals = [f(g) for g in grid]
    best = 1.0 / kap
    for lo, hi, flo, fhi in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if flo * fhi < 0:
            d = brentq(f, lo, hi, xtol=1e-15)
            best = min(best, 0.5 * math.sqrt(4 * a * a * math.sin(d / 2) ** 2 + b * b * d * d))
    return best


@pytest.mark.parametrize("tau, kap", [(5.0, 30.0), (8.0, 25.0), (10.0, 20.0)])
def test_helix_thickness_and_twist_closed_forms(tau: float, kap: float) -> None:
    st = solve_problem(_free_helix(tau, kap))
    assert st.converged
    th = thickness(st)
    assert th.value == pytest.approx(_helix_thickness(tau, kap, 1.0), abs=1e-11)
    # no moment in a free unloaded rod: u1 = tau along it, Tw = tau L / 2 pi
    assert st.twist_turns() == pytest.approx(tau / (2 * math.pi), abs=1e-12)


def test_straight_twisted_rod_closed_forms() -> None:
    """u0 = (tau, 0, 0) and a tip moment M along the rod: straight, u1 = tau + M / C, Wr = 0."""
    tau, M, C, L = 3.0, 0.7, 2.5, 1.7
    rod = valrod.Rod(length=L, torsion=C, curvature=(tau, 0.0, 0.0), bending=(1.0, 1.4))
    pr = valrod.Problem(rod, valrod.Clamp(tangent=(0.0, 0.0, 1.0)), valrod.Free(moment=(0.0, 0.0, M)))
    st, _ = solve(pr)
    facts = shape_facts(st)
    assert facts["Tw"] == pytest.approx((tau + M / C) * L / (2 * math.pi), abs=1e-12)
    assert abs(facts["Wr"]) < 1e-12 and facts["thickness"] is None
    assert facts["closure"] == pytest.approx([0.0, 0.0, 1.0])
    # no polygon: a straight rod lies along its rays (its polygons' writhe is round-off, which
    # no refinement resolves: it went on to 8192 segments, 3 s a state)
    assert topology(st).segments == 0


def test_arc_thickness_is_its_radius_of_curvature() -> None:
    """A rod of natural curvature k0 under an end moment M about d3 is an arc of curvature
    k0 + M / B3 (in the plane of d1, d2): thickness 1 / (k0 + M / B3), Tw = Wr = 0."""
    k0, M, B3 = 1.0, 0.5, 1.3
    rod = valrod.Rod(length=1.0, bending=(1.0, B3), curvature=(0.0, 0.0, k0))
    pr = valrod.Problem(rod, valrod.Clamp(normal=(0.0, 1.0, 0.0)), valrod.Free(moment=(0.0, 0.0, M)))
    st, _ = solve(pr)
    facts = shape_facts(st)
    assert facts["thickness"] == pytest.approx(1.0 / (k0 + M / B3), abs=1e-10)
    assert facts["thickness_kind"] == "curvature"
    assert abs(facts["Tw"]) < 1e-12 and abs(facts["Wr"]) < 1e-12


@pytest.mark.parametrize("phi", [1.0, 3.0])
def test_paper_rod_as_a_problem_has_the_val_topology_and_thickness(phi: float) -> None:
    pr = assign(read_problem("examples/val_elastica.toml"), (f"end.twist={phi}",))
    st, _ = solve(pr)
    eq = valrod.solve(st=2.0, phi=phi)
    assert st.outputs()["end.moment"][0] == pytest.approx(-eq.Q, abs=1e-9) or \
        st.outputs()["end.moment"][0] == pytest.approx(eq.Q, abs=1e-9)
    mine, theirs = topology(st), topology(eq)
    for a, b in ((mine.Tw, theirs.Tw), (mine.Wr, theirs.Wr), (mine.Lk, theirs.Lk)):
        assert a == pytest.approx(b, abs=1e-9)
    # the problem's length scale is the rod's length st L; VAL's is the span L
    assert thickness(st).value * 2.0 == pytest.approx(thickness(eq).value, abs=1e-9)


def _fuller_writhe(st: valrod.equilibrium.rod_state.RodState, e: np.ndarray, n: int = 40) -> float:
    """Fuller: Wr = (1/2 pi) int (e x t) . t' / (1 + e . t) ds for a curve closed by rays along e
    whose tangent never points along -e (a kink at an end, t turning on the great circle from e,
    adds nothing); Gauss-Legendre with n points on each shooting segment."""
    xg, wg = np.polynomial.legendre.leggauss(n)
    nodes = st.shooting.nodes
    total = 0.0
    for a, b in zip(nodes[:-1], nodes[1:]):
        s = a + (b - a) * (xg + 1) / 2
        y = st.at(s)
        u = st.curvatures(s, y)
        for k in range(len(s)):
            R = rotation(y[k, 6:10])
            t = R[:, 0]
            dt = st.length * R @ np.cross(u[k], [1.0, 0.0, 0.0])
            total += wg[k] * (b - a) / 2 * float(np.cross(e, t) @ dt) / (1.0 + e @ t)
    return total / (2 * math.pi)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(force=hs.lists(hs.floats(-1.5, 1.5), min_size=3, max_size=3),
       moment=hs.lists(hs.floats(-1.0, 1.0), min_size=3, max_size=3),
       curv=hs.lists(hs.floats(-0.8, 0.8), min_size=3, max_size=3),
       b3=hs.floats(0.5, 3.0), c=hs.floats(0.3, 3.0))
def test_writhe_agrees_with_fuller_on_bent_cantilevers(force: list[float], moment: list[float],
                                                       curv: list[float], b3: float, c: float) -> None:
    rod = valrod.Rod(length=1.0, bending=(1.0, b3), torsion=c, curvature=tuple(curv))
    pr = valrod.Problem(rod, valrod.Clamp(), valrod.Free(force=tuple(force), moment=tuple(moment)))
    st = solve_problem(pr)
    assume(st.converged)
    e = closure_axis(st)
    tangents = [rotation(y[6:10])[:, 0] for y in st.at(np.linspace(0, 1, 41))]
    assume(min(float(t @ e) for t in tangents) > -0.5)  # Fuller's form needs t away from -e
    topo = topology(st)
    assert topo.converged
    assert topo.Wr == pytest.approx(_fuller_writhe(st, e), abs=1e-9)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=hs.floats(-2.5, 2.5), dy=hs.floats(-0.2, 0.2), dz=hs.floats(-0.2, 0.2),
       b3=hs.floats(0.5, 3.0), curv=hs.lists(hs.floats(-1.0, 1.0), min_size=3, max_size=3),
       weight=hs.floats(-3.0, 3.0))
def test_link_of_a_rod_clamped_along_one_axis_is_a_whole_number(phi: float, dy: float, dz: float, b3: float,
                                                              curv: list[float], weight: float) -> None:
    """Calugareanu-White-Fuller: with both clamps' tangents along e (the rays), the ribbon closed
    at infinity by turning back the end twist phi links a whole number of times:
    Tw + Wr - phi / 2 pi is an integer, for any stiffness, natural curvature and weight."""
    rod = valrod.Rod(length=1.25, bending=(1.0, b3), curvature=tuple(curv), weight=weight,
                     weight_direction=(0.0, 0.3, -1.0))
    start = valrod.Clamp(normal=(0.0, 1.0, 0.0))
    end = valrod.Clamp(position=(1.0, dy, dz), normal=(0.0, 1.0, 0.0), twist=phi)
    st, _ = solve(valrod.Problem(rod, start, end))
    assume(st.converged)
    topo = topology(st)
    assume(topo.converged)
    k = topo.Lk - phi / (2 * math.pi)
    assert abs(k - round(k)) < 1e-8


def test_bending_rates_are_the_derivatives_of_the_curvature() -> None:
    rod = valrod.Rod(length=1.3, bending=(1.0, 2.2), torsion=0.7, curvature=(0.4, -0.9, 1.1), weight=2.0,
                     weight_direction=(0.2, -0.5, -1.0))
    pr = valrod.Problem(rod, valrod.Clamp(), valrod.Free(force=(0.3, 0.8, -0.4), moment=(0.2, 0.0, 0.5)))
    st = solve_problem(pr)
    assert st.converged
    c = RodCurve(st)

    def k2(s: float) -> float:
        b = c.bending(np.array([s]), c.states(np.array([s])))[0]
        return float(b @ b)

    h = 1e-4
    for s in (0.17, 0.5, 0.83):
        g, gg = c.bending_rates(s, c.states(np.array([s]))[0])
        assert g == pytest.approx((k2(s + h) - k2(s - h)) / (2 * h), rel=1e-6, abs=1e-8)
        assert gg == pytest.approx((k2(s + h) - 2 * k2(s) + k2(s - h)) / h**2, rel=1e-5, abs=1e-5)


ARC = """
[rod]
length = 1.0
radius = 0.25
curvature = [0.0, 0.0, 0.0]
[start]
type = "clamp"
position = [0.0, 0.0, 0.0]
tangent = [1.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
[end]
type = "free"
"""


def test_path_locates_first_contact_of_a_curling_rod(tmp_path) -> None:
    """Curling a rod of radius r by its natural curvature k0: an arc whose thickness 1/k0 falls to
    r at k0 = 1/r (here 4): the path's contact point, to the location tolerance."""
    f = tmp_path / "arc.toml"
    f.write_text(ARC)
    res = CliRunner().invoke(main, ["path", "--problem", str(f), "--control", "rod.curvature[1]", "--to", "5",
                                    "--step", "0.4", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    contact = [r for r in doc["special_points"] if r["kind"] == "contact"]
    assert len(contact) == 1
    assert contact[0]["parameters"]["rod.curvature[1]"] == pytest.approx(4.0, abs=1e-8)
    assert contact[0]["shape"]["thickness"] == pytest.approx(0.25, abs=1e-8)
    last = doc["rows"][-1]["shape"]
    assert last["penetrating"] is True and last["thickness"] == pytest.approx(0.2, abs=1e-10)
    assert doc["rows"][0]["shape"]["penetrating"] is False


def test_solve_json_and_text_show_the_shape(tmp_path) -> None:
    f = tmp_path / "arc.toml"
    f.write_text(ARC.replace("[0.0, 0.0, 0.0]\n[start]", "[0.5, 2.0, 0.0]\n[start]"))
    res = CliRunner().invoke(main, ["solve", "--problem", str(f), "--json"])
    assert res.exit_code == 0, res.output
    shape = json.loads(res.output)["shape"]
    assert set(shape) >= {"Tw", "Wr", "Lk", "thickness", "thickness_kind", "thickness_at", "penetrating",
                          "closure"}
    assert shape["Tw"] == pytest.approx(0.5 / (2 * math.pi), abs=1e-12)
    text = CliRunner().invoke(main, ["solve", "--problem", str(f)]).output
    assert "Tw, Wr, Lk" in text and "thickness" in text and "self-contact" in text


def test_radius_is_not_a_control_and_must_not_be_negative(tmp_path) -> None:
    f = tmp_path / "arc.toml"
    f.write_text(ARC)
    res = CliRunner().invoke(main, ["path", "--problem", str(f), "--control", "rod.radius", "--to", "1"])
    assert res.exit_code == 2 and "rod.radius" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(main, ["solve", "--problem", str(f), "--set", "rod.radius=-1"])
    assert res.exit_code == 2 and "rod.radius must be >= 0" in res.output


# ---------------------------------------------------------------- stability with no clamp
def _along_x(problem: valrod.Problem, n0: tuple[float, float, float]) -> Any:
    """The straight state of a pinned rod along +x with the force n0 at its pin (solve itself
    would turn a compressed one round to hang along its load)."""
    from valrod.equilibrium.rod3d import Shooting, guess_from_start

    sh = Shooting.of(problem)
    v = sh.layout.vector(problem)
    x0 = guess_from_start(sh, v, np.concatenate((n0, np.zeros(3))))
    return solve_problem(problem, x0=x0, shooting=sh)


def _pin_free_index(P: float, bends: tuple[float, float]) -> int:
    """A straight rod pinned at its base, its free top under a dead axial compression P (length 1):
    in each plane of stiffness B the modes y = sin(k x) + a rigid turn give 1 + floor(k / pi)
    unstable directions, k = sqrt(P / B) (the turn about the pin is always one: an inverted
    pendulum); none under tension."""
    if P <= 0:
        return 0
    return sum(1 + int(math.floor(math.sqrt(P / B) / math.pi)) for B in bends)


@settings(max_examples=14, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(P=hs.floats(-30.0, 60.0), b3=hs.sampled_from([1.0]) | hs.floats(1.05, 3.0))
def test_a_pinned_rod_under_a_dead_end_load_counts_its_modes_in_closed_form(P: float, b3: float) -> None:
    # b3 isotropic or 5 % apart at least: closer, the planes' conjugate points can fall closer
    # together than the test's finest samples (a limit of the sampled sign of det D)
    for B in (1.0, b3):  # away from the critical loads k = n pi, where the count changes
        k = math.sqrt(abs(P) / B) / math.pi
        assume(abs(k - round(k)) > 0.02 or P < 0)
    assume(abs(P) > 0.05)
    rod = valrod.Rod(length=1.0, bending=(1.0, b3))
    st = _along_x(valrod.Problem(rod, valrod.Pin(), valrod.Free(force=(-P, 0.0, 0.0))), (-P, 0.0, 0.0))
    assert st.converged
    stab = stability(st)
    assert stab.index == _pin_free_index(P, (1.0, b3)), stab.reason
    assert stab.stable is (P < 0)


@pytest.mark.parametrize("weight, stable", [(3.0, True), (-0.5, False)])
def test_a_heavy_rod_hangs_stably_from_a_pin_and_falls_standing_on_it(weight: float, stable: bool) -> None:
    """Weight along +x, the rod from the pin along +x: hanging (weight > 0) or standing (< 0)."""
    rod = valrod.Rod(length=1.0, bending=(1.0, 1.5), weight=weight, weight_direction=(1.0, 0, 0))
    pr = valrod.Problem(rod, valrod.Pin(), valrod.Free())
    st = _along_x(pr, (weight, 0.0, 0.0))
    stab = stability(st)
    assert stab.stable is stable and stab.index == (0 if stable else 2), stab.reason


def test_a_pinned_pinned_arch_in_its_first_mode_is_stable_and_a_taut_rod_is_not_assessed() -> None:
    rod = valrod.Rod(length=1.0, bending=(1.0, 2.0))
    st, stab = solve(valrod.Problem(rod, valrod.Pin(), valrod.Pin(position=(0.8, 0.0, 0.0))))
    assert st.converged and stab.stable is True and stab.index == 0, stab.reason
    taut_rod = solve_problem(valrod.Problem(rod, valrod.Pin(), valrod.Pin(position=(1.0, 0.0, 0.0))))
    assert stability(taut_rod).stable is None and "axial force" in stability(taut_rod).reason


def test_a_path_from_a_taut_rod_in_another_number_is_refused_in_one_line() -> None:
    """The paper's rod at st = 1: straight and taut, its axial force free; twisting it from there
    is refused (exit 2, one line)."""
    args = ["path", "--problem", "examples/val_elastica.toml", "--set", "rod.length=1",
            "--control", "end.twist", "--to", "10"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1
    assert "taut" in res.output and "Traceback" not in res.output


# ------------------------------------------------- what a new user's trial found (issue 29)
PINNED = """
[rod]
length = 2.5
bending = [3.0, 4.0]
[start]
type = "pin"
position = [0.0, 0.0, 0.0]
[end]
type = "pin"
position = [0.0, 0.0, 2.4]
"""


@pytest.mark.parametrize("args, words", [
    (["--control", "rod.bending[0]", "--to", "0"], "must stay positive"),
    (["--control", "rod.length", "--to", "-1"], "must stay positive"),
    (["--control", "end.position[2]", "--to", "2.6"], "2.6 apart but the rod is only 2.5 long"),
    (["--control", "end.position[2]", "--to", "2.4"], "nothing to follow"),
    (["--control", "rod.weight", "--to", "1", "--set", "rod.length=3", "--set", "rod.length=2.6"],
     "given twice"),
    (["--control", "rod.weight", "--to", "1", "--out", "/dev/null"], "device or special file"),
    (["--control", "rod.weight", "--to", "1", "--out", ""], "empty"),
    (["--control", "rod.weight", "--to", "1", "--out", "no/such/dir/x.csv"], "does not exist"),
])
def test_bad_paths_are_refused_in_one_line_before_computing(tmp_path, args: list[str], words: str) -> None:
    f = tmp_path / "pp.toml"
    f.write_text(PINNED)
    res = CliRunner().invoke(main, ["path", "--problem", str(f), *args])
    assert res.exit_code == 2, res.output
    assert words in res.output and len(res.output.strip().splitlines()) == 1
    assert Path("/dev/null").is_char_device()


def test_path_out_keeps_a_file_valrod_did_not_write_and_rewrites_its_own(tmp_path) -> None:
    mine = tmp_path / "notes.csv"
    mine.write_text("hello\n")
    args = ["path", "--problem", "examples/heavy_column.toml", "--control", "rod.weight", "--to", "2",
            "--out"]
    res = CliRunner().invoke(main, [*args, str(mine)])
    assert res.exit_code == 2 and "give --force" in res.output and mine.read_text() == "hello\n"
    out = str(tmp_path / "rows") + "/"
    assert CliRunner().invoke(main, [*args, out]).exit_code == 0
    assert (tmp_path / "rows" / "path.csv").read_text().startswith("kind,stable,")
    assert CliRunner().invoke(main, [*args, out]).exit_code == 0  # its own file: replaced
    assert CliRunner().invoke(main, [*args, str(mine), "--force"]).exit_code == 0


@pytest.mark.slow
def test_a_path_that_pulls_a_rod_taut_stops_there(tmp_path) -> None:
    f = tmp_path / "pp.toml"
    f.write_text(PINNED)
    args = ["path", "--problem", str(f), "--control", "end.position[2]", "--to", "2.5", "--json"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert "taut" in doc["stop"]["message"] and doc["complete"]
    assert doc["rows"][-1]["parameters"]["end.position[2]"] == pytest.approx(2.5, abs=1e-6)


@pytest.mark.parametrize("force", [(0.0, 0.0, 0.5), (0.0, 0.0, 1e-3), (-2.0, 0.0, 0.0), (0.0, 3.0, -1.0)])
def test_a_pinned_rod_under_an_end_load_hangs_along_it(force: tuple[float, float, float]) -> None:
    """A rod pinned at one end, a dead force on the other: the stable state is the straight rod
    along the force (a pendulum hanging), which solve finds (it found the rod upside down)."""
    rod = valrod.Rod(length=2.0, bending=(3.0, 3.0))
    st, stab = solve(valrod.Problem(rod, valrod.Pin(), valrod.Free(force=force)))
    F = np.array(force)
    assert st.converged and stab.stable is True, stab.reason
    assert st.outputs()["end.position"] == pytest.approx(list(2.0 * F / np.linalg.norm(F)), abs=1e-9)
