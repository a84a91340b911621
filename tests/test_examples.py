"""The problem files of examples/ run as their comments say, from the command line, with the
values the closed forms give; bad problem files and settings are one error line and exit 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from scipy.optimize import brentq
from scipy.special import jv

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))


def valrod(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "valrod", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_there_are_the_five_examples():
    assert {p.stem for p in EXAMPLES} == {"heavy_column", "riser", "strip_cantilever", "precurved_tube",
                                          "val_elastica"}


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_solves(path: Path):
    out = valrod("solve", "--problem", str(path), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["converged"] and doc["residual"] < 1e-10
    assert {"start.force", "start.moment", "end.force", "end.moment", "end.position"} <= set(doc["outputs"])


def test_the_heavy_column_example_buckles_at_greenhills_load(tmp_path: Path):
    j = brentq(lambda x: jv(-1.0 / 3.0, x), 1.0, 2.5)
    out = valrod("path", "--problem", "examples/heavy_column.toml", "--set", "rod.weight=7", "--control",
                 "rod.weight", "--to", "8.5", "--json", "--out", str(tmp_path / "rows.csv"))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["complete"] and doc["stop"]["kind"] == "bound"
    (bp,) = doc["special_points"]
    assert bp["kind"] == "branch" and bp["parameters"]["rod.weight"] == pytest.approx(2.25 * j * j, abs=1e-6)
    below = [r for r in doc["rows"] if r["parameters"]["rod.weight"] < 7.8]
    above = [r for r in doc["rows"] if r["parameters"]["rod.weight"] > 7.9]
    assert all(r["stable"] is True for r in below) and all(r["stable"] is False for r in above)
    lines = (tmp_path / "rows.csv").read_text().splitlines()
    assert lines[0].startswith("kind,stable,rod.weight,") and len(lines) == len(doc["rows"]) + 1


@pytest.mark.slow
def test_the_paper_rod_example_gives_the_folds_of_valrod_twist():
    out = valrod("path", "--problem", "examples/val_elastica.toml", "--control", "end.twist", "--to", "4pi",
                 "--json")
    assert out.returncode == 0, out.stderr
    folds = [s for s in json.loads(out.stdout)["special_points"] if s["kind"] == "fold"]
    ref = valrod("twist", "--st", "2", "--phi-max", "4pi", "--json")
    ref_folds = [s for s in json.loads(ref.stdout)["special_points"] if s["kind"] == "fold"]
    # the twist study runs from phi = 0 both ways; its folds are the mirror images (-phi, -Q)
    ours = sorted((round(s["parameters"]["end.twist"], 6), s["outputs"]["end.moment"][0]) for s in folds)
    theirs = sorted((round(-s["phi"], 6), -s["Q"]) for s in ref_folds if s["phi"] < 0)
    assert [p for p, _ in ours] == [p for p, _ in theirs]
    assert [q for _, q in ours] == pytest.approx([q for _, q in theirs], abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name, control, to", [("strip_cantilever", "end.force[1]", "-5"),
                                               ("precurved_tube", "start.twist", "2pi"),
                                               ("riser", "rod.length", "1.8")])
def test_every_example_path_runs_to_its_end(name: str, control: str, to: str):
    out = valrod("path", "--problem", f"examples/{name}.toml", "--control", control, "--to", to, "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["complete"]
    last = doc["rows"][-1]["parameters"][control]
    assert last == pytest.approx(float(to.replace("2pi", str(2 * math.pi))), abs=1e-9)


BAD_FILES = {
    "unknown key": ('[rod]\nlength = 1\ncolour = 2\n[start]\ntype = "clamp"\nposition = [0,0,0]\n'
                    'tangent = [1,0,0]\n[end]\ntype = "free"\n', "unknown key rod.colour"),
    "missing type": ('[rod]\nlength = 1\n[start]\nposition = [0,0,0]\n[end]\ntype = "free"\n',
                     "missing start.type"),
    "missing position": ('[rod]\nlength = 1\n[start]\ntype = "pin"\n[end]\ntype = "free"\n',
                         "missing start.position"),
    "bad type": ('[rod]\nlength = 1\n[start]\ntype = "hinge"\n[end]\ntype = "free"\n', "start.type must be"),
    "negative stiffness": ('[rod]\nlength = 1\nbending = [-1, 1]\n[start]\ntype = "clamp"\n'
                           'position = [0,0,0]\ntangent = [1,0,0]\n[end]\ntype = "free"\n', "positive"),
    "short vector": ('[rod]\nlength = 1\n[start]\ntype = "clamp"\nposition = [0,0]\ntangent = [1,0,0]\n'
                     '[end]\ntype = "free"\n', "3 numbers"),
    "not toml": ("[rod\nlength = 1\n", "not valid TOML"),
    "free at both ends": ('[rod]\nlength = 1\n[start]\ntype = "free"\n[end]\ntype = "free"\n',
                          "held nowhere"),
    "zero tangent": ('[rod]\nlength = 1\n[start]\ntype = "clamp"\nposition = [0,0,0]\ntangent = [0,0,0]\n'
                     '[end]\ntype = "free"\n', "zero vector"),
}


@pytest.mark.parametrize("name", BAD_FILES)
def test_a_bad_problem_file_is_one_error_line(tmp_path: Path, name: str):
    text, words = BAD_FILES[name]
    f = tmp_path / "p.toml"
    f.write_text(text)
    for args in (("solve", "--problem", str(f)), ("path", "--problem", str(f), "--control", "rod.length",
                                                  "--to", "2")):
        out = valrod(*args)
        assert out.returncode == 2, (args, out.stderr)
        assert out.stderr.count("\n") == 1 and words in out.stderr and "Traceback" not in out.stderr


HEAVY = "examples/heavy_column.toml"


@pytest.mark.parametrize("args, words", [
    (("solve", "--problem", "examples/heavy_column.toml", "--set", "rod.weigth=2"), "no such number"),
    (("solve", "--problem", "examples/heavy_column.toml", "--set", "rod.weight"), "KEY=VALUE"),
    (("solve", "--problem", "examples/heavy_column.toml", "--set", "rod.weight=heavy"), "not a number"),
    (("solve", "--problem", "examples/heavy_column.toml", "--set", "rod.length=-1"), "positive"),
    (("solve", "--problem", "examples/heavy_column.toml", "--st", "2"), "cannot go with --problem"),
    (("solve", "--set", "rod.weight=2"), "needs --problem"),
    (("solve", "--problem", "no/such.toml"), "cannot read"),
    (("path", "--problem", HEAVY, "--control", "rod.wait", "--to", "2"), "no such number"),
    (("path", "--problem", HEAVY, "--control", "rod.weight", "--to", "nan"), "finite"),
    (("path", "--problem", HEAVY, "--control", "rod.weight", "--to", "2", "--step", "-1"), "positive"),
])
def test_bad_settings_are_one_error_line(args: tuple[str, ...], words: str):
    out = valrod(*args)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and words in out.stderr and "Traceback" not in out.stderr
