"""Sweeps over any numbers of a problem file (issue 29, item 5): ``valrod sweep problem
--problem FILE --vary KEY=VALUES`` and ``valrod.sweep("problem", grid, problem=FILE)``, checked
against straight heavy columns, the exact cantilever elastica (computed here with scipy), resumes,
changed files and bad input; with ``--control KEY --to V`` a path per case, checked against
Greenhill's critical load of a heavy column."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import valrod
from valrod import cli
from valrod.studies import sweeps
from valrod.studies.tasks import flat_outputs, problem_task

ROOT = Path(__file__).resolve().parents[1]
COLUMN = ROOT / "examples" / "heavy_column.toml"
STRIP = ROOT / "examples" / "strip_cantilever.toml"
GREENHILL = 7.837347  # q L^3 / B2 at which the heavy column buckles


def _sweep(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any] | None, list[str]]:
    """Run ``valrod sweep problem ARGS --workers 1 --json`` here: (exit code, the JSON or None,
    stderr lines)."""
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", "problem", *args, "--workers", "1", "--json"])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return int(ex.value.code or 0), (json.loads(out) if out.strip() else None), lines


def test_heavy_column_below_greenhill_is_straight_and_stable(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "col"
    code, doc, _ = _sweep(capsys, "--problem", str(COLUMN), "--vary", "rod.weight=0:7:1", "--set",
                          "rod.length=1", "--out", str(out))
    assert code == 0 and doc is not None and (doc["cases"], doc["ran"], doc["failed"]) == (8, 8, 0)
    df = valrod.sweep.load(out)
    assert list(df["rod.weight"]) == [float(w) for w in range(8)] and max(df["rod.weight"]) < GREENHILL
    assert df.converged.all() and (df.stable == True).all()  # noqa: E712 - True, not merely truthy
    assert (df.residual < 1e-10).all()
    for i, want in enumerate((0.0, 0.0, 1.0)):  # the free top is the length up the column
        assert np.allclose(df[f"end.position[{i}]"], want, rtol=0, atol=1e-10)
    assert np.allclose(df["start.force[2]"], df["rod.weight"], rtol=0, atol=1e-10)  # the base holds q L


def _elastica_tip(p: float, bending: float = 1.0, length: float = 1.0) -> tuple[float, float]:
    """Tip (x, y) of a cantilever along x under a dead tip load (0, -p): B theta'' = p cos theta,
    theta(0) = 0, theta'(L) = 0, shot on theta'(0) with scipy (independent of valrod)."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    def rhs(s: float, y: np.ndarray) -> list[float]:
        th, k, _, _ = y
        return [k, p / bending * math.cos(th), math.cos(th), math.sin(th)]

    def shoot(k0: float) -> np.ndarray:
        sol = solve_ivp(rhs, (0.0, length), [0.0, k0, 0.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-13)
        return sol.y[:, -1]

    k0 = brentq(lambda k: shoot(k)[1], -p * length / bending, 0.0, xtol=1e-14, rtol=1e-14)
    end = shoot(k0)
    return float(end[2]), float(end[3])


def test_cantilever_tip_is_the_exact_elastica(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The strip made isotropic (--set) bends in its plane far beyond the linear range; the
    smallest load also gives the linear beam's F L^3 / (3 B)."""
    out = tmp_path / "tip"
    loads = (-0.001, -0.5, -1, -2, -4)
    code, doc, _ = _sweep(capsys, "--problem", str(STRIP), "--set", "rod.bending[1]=1",
                          "--vary", "end.force[1]=" + ",".join(str(f) for f in loads), "--out", str(out))
    assert code == 0 and doc is not None and doc["ran"] == len(loads)
    df = valrod.sweep.load(out).sort_values("end.force[1]", ascending=False)
    assert df.converged.all() and (df.stable == True).all()  # noqa: E712
    for _, row in df.iterrows():
        x, y = _elastica_tip(-row["end.force[1]"])
        assert abs(row["end.position[0]"] - x) < 1e-8 and abs(row["end.position[1]"] - y) < 1e-8, row
        assert abs(row["end.position[2]"]) < 1e-12
    small = df.iloc[0]
    assert abs(small["end.position[1]"] - small["end.force[1]"] / 3.0) < 1e-8  # F L^3 / (3 B)
    assert df["end.position[1]"].iloc[-1] < -0.6  # far from linear: 4/3 by the linear formula


def test_a_two_key_grid_is_their_product_with_every_output_a_column(tmp_path: Path) -> None:
    grid = {"rod.weight": [0.5, 1.0, 2.0], "rod.length": [1.0, 1.5]}
    res = valrod.sweep("problem", grid, problem=COLUMN, workers=1, out=tmp_path / "two", progress=False)
    assert (res.cases, res.ran, res.failed, res.incomplete) == (6, 6, 0, 0)
    df = valrod.sweep.load(tmp_path / "two")
    from valrod.rod.problem_file import read_problem
    from valrod.studies.rod_study import shape_facts, solve

    state = solve(read_problem(COLUMN))[0]
    flat = list(flat_outputs(state.outputs())) + list(flat_outputs(shape_facts(state)))
    assert "end.position[2]" in flat and "energy" in flat and "Lk" in flat and "thickness" in flat
    assert list(df.columns) == ["case", "rod.weight", "rod.length", "case_status", "converged", "residual",
                                "stable", "stability", *flat, "error", *(f"work_{s}" for s in sweeps.STATS),
                                "valrod_version"]
    assert len(df) == 6 and sorted(zip(df["rod.weight"], df["rod.length"])) == \
        sorted((w, ln) for w in grid["rod.weight"] for ln in grid["rod.length"])
    assert np.allclose(df["end.position[2]"], df["rod.length"], rtol=0, atol=1e-10)
    header = (tmp_path / "two" / sweeps.RESULTS_CSV).read_text().splitlines()[0].split(",")
    assert header == list(df.columns)


def test_resume_runs_nothing_and_a_changed_file_reuses_no_case(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "column.toml"
    shutil.copy(COLUMN, mine)
    out = tmp_path / "sw"
    args = ("--problem", str(mine), "--vary", "rod.weight=1", "2", "3", "--out", str(out))
    code, first, _ = _sweep(capsys, *args)
    assert code == 0 and first is not None and (first["cases"], first["ran"]) == (3, 3)
    code, again, err = _sweep(capsys, *args)
    assert code == 0 and again is not None and (again["done_before"], again["ran"]) == (3, 0)
    assert "3 of 3 done" in err[0]
    mine.write_text(mine.read_text() + "# a comment changes no number\n")
    code, same, _ = _sweep(capsys, *args)
    assert code == 0 and same is not None and same["ran"] == 0
    mine.write_text(mine.read_text().replace("bending = [1.0, 1.5]", "bending = [1.0, 2.0]"))
    code, doc, err = _sweep(capsys, *args)  # the directory is the other file's: refused
    assert code == 2 and doc is None and len(err) == 1 and "holds a sweep of the problem" in err[0], err
    # merged by hand into a sweep of the changed file, the old case files count for nothing
    task = problem_task(mine, ["rod.weight"])
    plan = sweeps.plan(task, {"rod.weight": [1.0, 2.0, 3.0]}, tmp_path / "new")
    sweeps.claim(plan)
    for f in (out / sweeps.CASES).glob("*.json"):
        shutil.copy(f, tmp_path / "new" / sweeps.CASES / f.name)
    plan = sweeps.plan(task, {"rod.weight": [1.0, 2.0, 3.0]}, tmp_path / "new")
    assert plan.done == [] and len(plan.todo) == 3


def test_a_case_the_problem_refuses_stops_the_sweep_before_it_runs(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A rod of length 1 pinned at 1.5 from its clamp is no problem at all: one line, exit 2,
    and no case runs (every case is checked first)."""
    pinned = tmp_path / "pinned.toml"
    pinned.write_text('[rod]\nlength = 1.0\n[start]\ntype = "clamp"\nposition = [0.0, 0.0, 0.0]\n'
                      'tangent = [1.0, 0.0, 0.0]\n[end]\ntype = "pin"\nposition = [0.5, 0.0, 0.0]\n')
    code, doc, err = _sweep(capsys, "--problem", str(pinned), "--vary", "end.position[0]=0.9,1.5",
                            "--out", str(tmp_path / "far"))
    assert code == 2 and doc is None and "1.5 apart but the rod is only 1 long" in err[-1]
    cases = tmp_path / "far" / sweeps.CASES
    assert not cases.exists() or not list(cases.iterdir())


@pytest.mark.parametrize("args, words", [
    (("--vary", "rod.weight=1"), ("--problem",)),
    (("--problem", str(COLUMN)), ("--vary",)),
    (("--problem", str(COLUMN), "--vary", "rod.wait=1"), ("heavy_column.toml", "rod.wait", "rod.weight,")),
    (("--problem", str(COLUMN), "--vary", "rod.weight=a"), ("heavy_column.toml", "'a' is not a number")),
    (("--problem", str(COLUMN), "--vary", "rod.weight=2:1:1"), ("heavy_column.toml", "range is empty")),
    (("--problem", str(COLUMN), "--vary", "rod.weight=nan"), ("heavy_column.toml", "NaN")),
    (("--problem", str(COLUMN), "--vary", "rod.weight="), ("heavy_column.toml", "no values")),
    (("--problem", str(COLUMN), "--vary", "2"), ("heavy_column.toml", "KEY=VALUES")),
    (("--problem", str(COLUMN), "--vary", "rod.length=1,2,-1"), ("heavy_column.toml", "rod.length = -1",
                                                                  "positive")),
    (("--problem", str(COLUMN), "--vary", "rod.weight=1", "--set", "rod.wait=1"), ("heavy_column.toml",
                                                                                 "rod.wait")),
    (("--problem", "BAD", "--vary", "rod.weight=1"), ("bad.toml", "not valid TOML")),
    (("--problem", "MISSING", "--vary", "rod.weight=1"), ("missing.toml", "cannot read")),
])
def test_bad_input_is_one_line_naming_the_problem_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        args: tuple[str, ...], words: tuple[str, ...]
                                                        ) -> None:
    (tmp_path / "bad.toml").write_text("[rod]\nlength = 1\n[start\n")
    where = {"BAD": str(tmp_path / "bad.toml"), "MISSING": str(tmp_path / "missing.toml")}
    args = tuple(where.get(a, a) for a in args)
    out = tmp_path / "sw"
    code, doc, err = _sweep(capsys, *args, "--out", str(out))
    assert code == 2 and doc is None and len(err) == 1, err
    assert all(w in err[0] for w in words), err[0]
    assert not out.exists()  # nothing was started or written


def test_another_task_s_directory_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    valrod.sweep("solve", {"st": 2.0}, workers=1, out=tmp_path / "sw", progress=False)
    code, _, err = _sweep(capsys, "--problem", str(COLUMN), "--vary", "rod.weight=1", "--out",
                          str(tmp_path / "sw"))
    assert code == 2 and len(err) == 1 and "holds a sweep of task 'solve'" in err[0]
    with pytest.raises(ValueError, match="needs problem=FILE"):
        valrod.sweep("problem", {"rod.weight": 1.0}, out=tmp_path / "py")
    with pytest.raises(ValueError, match="problem="):
        sweeps.plan("problem", {"rod.weight": 1.0}, tmp_path / "py")


# ---------------------------------------------------------------------------- a path per case
def _greenhill() -> float:
    """q L^3 / B at which a heavy column clamped at its base buckles: (9/4) j^2, j the first zero
    of the Bessel function J_{-1/3} (Greenhill 1881), computed with scipy."""
    from scipy.optimize import brentq
    from scipy.special import jv

    return 2.25 * brentq(lambda x: jv(-1.0 / 3.0, x), 1.0, 2.5) ** 2


PATH_ARGS = ("--control", "rod.weight", "--step", "0.5", "--max-points", "200")


def test_a_path_per_case_gives_greenhill_s_critical_curve(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """The column (B3 = 1.5) swept over B2 along its weight to 12: the first branch point is at
    q = 7.837 min(B2, B3) / L^3, about d2 while B2 < B3 and about d3 for B2 = 2 > B3; each case's
    rows are those of valrod path --out; a resume runs nothing; another --to is another sweep."""
    out = tmp_path / "curve"
    args = ("--problem", str(COLUMN), "--vary", "rod.bending[0]=0.5,1,2", *PATH_ARGS, "--to", "12",
            "--out", str(out))
    code, doc, _ = _sweep(capsys, *args)
    assert code == 0 and doc is not None and (doc["cases"], doc["ran"], doc["failed"]) == (3, 3, 0)
    df = valrod.sweep.load(out).set_index("rod.bending[0]")
    assert list(df.columns)[:10] == ["case", "case_status", "complete", "stop", "points", "first_branch",
                                     "first_fold", "first_contact", "special_points", "stable_at_start"]
    length, weak = 1.0, np.minimum(df.index, 1.5)
    assert np.allclose(df.first_branch, _greenhill() * weak / length**3, rtol=0, atol=1e-8)
    assert df.complete.all() and (df.stop == "reached 12").all() and (df.stable_at_start == True).all()  # noqa: E712
    assert df.first_fold.isna().all() and df.first_contact.isna().all()
    branches = [[float(p.removeprefix("branch=")) for p in df.special_points[b].split()] for b in df.index]
    assert np.allclose(branches[1], [df.first_branch[1.0], df.first_branch[2.0]], rtol=0, atol=1e-8)  # d2, d3
    for b2, row in df.iterrows():
        rows = (out / row["branch"]).read_text().splitlines()
        assert len(rows) == row["points"] + 1 and rows[0].startswith("kind,stable,rod.weight,"), b2
    # the case at B2 = 2 is the path valrod path writes, byte for byte
    mine = tmp_path / "path.csv"
    with pytest.raises(SystemExit) as ex:
        cli.main(["path", "--problem", str(COLUMN), "--set", "rod.bending[0]=2", *PATH_ARGS, "--to", "12",
                  "--out", str(mine)])
    assert ex.value.code == 0
    capsys.readouterr()
    assert (out / df.branch[2.0]).read_text() == mine.read_text()
    code, again, _ = _sweep(capsys, *args)
    assert code == 0 and again is not None and (again["done_before"], again["ran"]) == (3, 0)
    code, doc, err = _sweep(capsys, *args[:-3], "13", "--out", str(out))  # another --to: not this directory
    assert code == 2 and doc is None and len(err) == 1 and "to 12" in err[0] and "to 13" in err[0], err
    task = problem_task(COLUMN, ["rod.bending[0]"], control="rod.weight", to=13.0, step=0.5, max_points=200)
    plan = sweeps.plan(task, {"rod.bending[0]": [0.5, 1.0, 2.0]}, tmp_path / "new")
    sweeps.claim(plan)
    for f in (out / sweeps.CASES).glob("*.json"):  # the old cases, copied in, count for nothing
        shutil.copy(f, tmp_path / "new" / sweeps.CASES / f.name)
    plan = sweeps.plan(task, {"rod.bending[0]": [0.5, 1.0, 2.0]}, tmp_path / "new")
    assert plan.done == [] and len(plan.todo) == 3


def test_a_path_sweep_in_python_below_the_critical_and_cut_short(tmp_path: Path) -> None:
    """valrod.sweep("problem", ..., control=, to=): no branch point below Greenhill's load; a path
    out of points is incomplete (complete False, its stop says why)."""
    res = valrod.sweep("problem", {"rod.length": [1.0]}, problem=COLUMN, control="rod.weight", to=7.0,
                       step=0.5, workers=1, out=tmp_path / "below", progress=False)
    assert (res.cases, res.ran, res.failed, res.incomplete) == (1, 1, 0, 0)
    row = valrod.sweep.load(tmp_path / "below").iloc[0]
    assert row.complete and row.first_branch is None and row.special_points == "" and row.points > 2
    res = valrod.sweep("problem", {"rod.length": [1.0]}, problem=COLUMN, control="rod.weight", to=12.0,
                       max_points=3, workers=1, out=tmp_path / "short", progress=False)
    assert (res.ran, res.incomplete) == (1, 1)
    row = valrod.sweep.load(tmp_path / "short").iloc[0]
    assert not row.complete and row.points == 3 and "budget" in row.stop
    with pytest.raises(ValueError, match="control= and to=|needs both"):
        valrod.sweep("problem", {"rod.length": [1.0]}, problem=COLUMN, control="rod.weight",
                     out=tmp_path / "no_to")


def test_a_taut_rod_s_path_is_a_failed_case(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The paper's rod at st = 1 is straight and taut: its twist cannot be followed (as valrod path
    refuses it): a failed case with the reason, exit 1."""
    code, doc, err = _sweep(capsys, "--problem", str(ROOT / "examples" / "val_elastica.toml"), "--vary",
                            "rod.length=1", "--control", "end.twist", "--to", "1", "--out",
                            str(tmp_path / "t"))
    assert code == 1 and doc is not None and doc["failed"] == 1
    assert "taut" in err[-1] and "Traceback" not in err[-1]
    assert "taut" in valrod.sweep.load(tmp_path / "t").error[0]


@pytest.mark.parametrize("args, words", [
    (("--control", "rod.wait", "--to", "3"), ("heavy_column.toml", "rod.wait", "rod.weight,")),
    (("--control", "rod.length", "--to", "3"), ("heavy_column.toml", "rod.length", "varied")),
    (("--control", "rod.radius", "--to", "3"), ("heavy_column.toml", "rod.radius", "another number")),
    (("--control", "rod.weight"), ("--to",)),
    (("--to", "3", "--switch"), ("--to, --switch", "--control")),
    (("--max-points", "10"), ("--max-points", "--control")),
    (("--control", "rod.weight", "--to", "3", "--step", "0"), ("step", "positive")),
])
def test_bad_path_options_are_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              args: tuple[str, ...], words: tuple[str, ...]) -> None:
    out = tmp_path / "sw"
    code, doc, err = _sweep(capsys, "--problem", str(COLUMN), "--vary", "rod.length=1,2", *args, "--out",
                            str(out))
    assert code == 2 and doc is None and len(err) == 1, err
    assert all(w in err[0] for w in words), err[0]
    assert not out.exists()
