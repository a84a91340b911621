"""The command line as a user meets it: output, JSON, files, one-line errors and exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from valrod import closed_form as cf
from valrod.output import read_shape_csv


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "valrod.cli", *args], capture_output=True, text=True,
                          timeout=300)


def test_solve_prints_torque_and_axial_force() -> None:
    p = run("solve", "--st", "2", "--phi", "0")
    assert p.returncode == 0, p.stderr
    assert "Q (torque" in p.stdout and "T (axial force" in p.stdout
    T = float(p.stdout.split("T (axial force, F1 L^2/EI) =")[1].split()[0])
    assert abs(T / cf.planar_axial_force(2.0) - 1) < 1e-9


def test_solve_json_has_the_documented_keys() -> None:
    p = run("solve", "--st", "2", "--phi", "1", "--alpha", "1.2", "--json")
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    for key in ("st", "phi", "alpha", "Q", "T", "residual", "converged"):
        assert key in data
    assert data["converged"] is True and data["alpha"] == 1.2 and data["residual"] <= 1e-10


def test_solve_writes_the_shape(tmp_path: Path) -> None:
    path = tmp_path / "shape.csv"
    p = run("solve", "--st", "3", "--shape", str(path), "--points", "51")
    assert p.returncode == 0, p.stderr
    s, states = read_shape_csv(path)
    assert s.size == 51
    exact = cf.planar_state(3.0, s)
    np.testing.assert_allclose(states[:, 10:12], exact[:, 10:12], atol=1e-8)
    assert path.read_text().splitlines()[0] == "s,x,y,z,q0,q1,q2,q3,F1,F2,F3,M1,M2,M3"


def test_straight_rod_says_axial_force_is_not_determined() -> None:
    p = run("solve", "--st", "1", "--phi", "2", "--json")
    assert p.returncode == 0
    data = json.loads(p.stdout)
    assert data["T"] is None and data["Q"] == 2.0 and "not determined" in data["message"]


@pytest.mark.parametrize(
    "args, word",
    [
        (("solve", "--st", "0.5"), "st"),
        (("solve", "--st", "nan"), "st"),
        (("solve", "--st", "inf"), "st"),
        (("solve", "--st", "2", "--phi", "nan"), "phi"),
        (("solve", "--st", "2", "--alpha", "0"), "alpha"),
        (("solve", "--st", "2", "--alpha", "-3"), "alpha"),
        (("solve", "--st", "2", "--frobnicate", "1"), "frobnicate"),
        (("solve", "--st", "two"), "--st"),
        (("solve",), "--st"),
        (("solve", "--st", "2", "--segments", "0"), "segments"),
        (("explode",), "explode"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args: tuple[str, ...], word: str) -> None:
    p = run(*args)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert word in lines[0] and "Traceback" not in p.stderr


def test_no_convergence_is_exit_code_1_with_the_cause() -> None:
    # forced: a tolerance below round-off is reached neither from the planar shape nor on
    # the path, and the message names that cause
    p = run("solve", "--st", "1.2", "--phi", "9", "--tol", "1e-15")
    assert p.returncode == 1
    assert "residual" in p.stderr and "loosen tol" in p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_far_target_is_reached_along_the_twist_path_and_says_so() -> None:
    p = run("solve", "--st", "1.2", "--phi", "9", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["converged"] and d["status"] == "converged" and d["stable"] is True
    assert "twist path" in d["message"]
    assert d["residual"] <= 1e-10 and abs(d["unfolding"]) <= 1e-10


def test_solve_reports_an_unstable_state_as_unstable() -> None:
    p = run("solve", "--st", "4", "--phi", "0.3")
    assert p.returncode == 0, p.stderr
    assert "unstable (st and phi imposed)" in p.stdout


def test_help_is_fast_to_import() -> None:
    """--help must not load numba, scipy or matplotlib."""
    code = ("import sys; from valrod import cli; "
            "print(any(m in sys.modules for m in ('numba', 'scipy', 'matplotlib')))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.stdout.strip() == "False"


def test_twist_writes_branch_and_sidecar(tmp_path: Path) -> None:
    out = tmp_path / "tw.csv"
    p = run("twist", "--st", "2", "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    side = json.loads(p.stdout)
    assert side == json.loads(out.with_suffix(".json").read_text())
    kinds = {sp["kind"] for sp in side["special_points"]}
    assert {"fold", "Q_max", "planar"} <= kinds
    for sp in side["special_points"]:
        for key in ("kind", "st", "phi", "Q", "T", "stable", "status"):
            assert key in sp
    header = out.read_text().splitlines()[0].split(",")
    for col in ("step", "phi", "st", "Q", "T", "iterations", "step_size", "stable", "special"):
        assert col in header


def test_slacken_prints_special_points() -> None:
    p = run("slacken", "--phi", "0", "--st-max", "4")
    assert p.returncode == 0, p.stderr
    assert "branch_point" in p.stdout and "3.000000" in p.stdout


def test_critical_json_keys() -> None:
    p = run("critical", "--st", "2", "10", "--json", "--jobs", "2")
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)
    assert [r["st"] for r in rows] == [2.0, 10.0]
    for r in rows:
        for key in ("st", "Q_cr", "phi_at_Q_cr", "T_max", "phi_at_T_max", "phi_folds"):
            assert key in r
        assert r["Q_cr"] > 0 and len(r["phi_folds"]) == 2


@pytest.mark.parametrize(
    "args, word",
    [
        (("twist", "--st", "0.9"), "st"),
        (("twist", "--st", "1"), "st"),
        (("twist", "--st", "2", "--alpha", "nan"), "alpha"),
        (("twist", "--st", "2", "--phi-min", "1"), "phi"),
        (("slacken", "--phi", "inf"), "phi"),
        (("critical", "--st", "0.5"), "st"),
        (("reproduce", "--only", "fig99"), "fig99"),
    ],
)
def test_study_bad_input_is_one_line(args: tuple[str, ...], word: str) -> None:
    p = run(*args)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0], p.stderr


def test_switch_from_a_corrupt_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "b.csv"
    bad.write_text("garbage\n")
    (tmp_path / "b.json").write_text("[1, 2")
    p = run("switch", str(bad))
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "JSON" in lines[0]


def test_solve_along_the_path_reaches_far_twist() -> None:
    p = run("solve", "--st", "1.2", "--phi", "9", "--path", "--json")
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert data["converged"] and data["phi"] == 9.0 and data["residual"] <= 1e-10


def test_angles_accept_multiples_of_pi() -> None:
    import math

    from valrod.cli import ANGLE

    assert ANGLE.convert("4pi", None, None) == 4 * math.pi
    assert ANGLE.convert("-2.5pi", None, None) == -2.5 * math.pi
    assert ANGLE.convert("pi/2", None, None) == math.pi / 2
    assert ANGLE.convert("1.25", None, None) == 1.25
    p = run("solve", "--st", "2", "--phi", "2xpi")
    assert p.returncode == 2 and "is not an angle" in p.stderr and len(p.stderr.splitlines()) == 1


def _special_rows(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip().split(" ")[0] in
            ("planar", "fold", "Q_max", "Q_min", "T_max", "T_min", "branch_point")]


def test_twist_ends_at_point_d_and_unbounded_windows_work() -> None:
    """The default path ends by its physics (point D); an infinite window or a huge safety
    cap are the same path, with no list of milestones proportional to the window."""
    default = run("twist", "--st", "2")
    assert default.returncode == 0, default.stderr
    assert default.stdout.count("(point D)") == 2
    for extra in (("--phi-max", "inf", "--phi-min", "-inf"), ("--phi-limit", "1e8")):
        p = run("twist", "--st", "2", *extra)
        assert p.returncode == 0, p.stderr
        assert _special_rows(p.stdout) == _special_rows(default.stdout)
        assert len(_special_rows(p.stdout)) == 18


@pytest.mark.parametrize("extra, word", [
    (("--phi-limit", "0"), "phi_limit"), (("--phi-limit", "nan"), "phi_limit"),
    (("--phi-max", "nan"), "phi_max"), (("--phi-limit", "-3"), "phi_limit")])
def test_twist_bad_windows_are_one_line(extra: tuple[str, ...], word: str) -> None:
    p = run("twist", "--st", "2", *extra)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0], p.stderr


def test_critical_values_not_reached_are_never_printed_as_values() -> None:
    # st = 2 completes in 114 points, st = 100 needs about 130: with 122 only st = 2 finishes
    p = run("critical", "--st", "2", "100", "--max-points", "122", "--jobs", "2")
    assert p.returncode == 1
    rows = {ln.split()[0]: ln for ln in p.stdout.splitlines()[1:-1]}
    assert "not reached" in rows["100"] and "max_points" in rows["100"]
    assert set(rows) == {"2", "100"}
    assert "not reached" not in rows["2"] and "2.5661189719" in rows["2"]
    assert "not reached" in p.stderr
    j = run("critical", "--st", "2", "100", "--max-points", "122", "--json", "--jobs", "2")
    assert j.returncode == 1
    data = {r["st"]: r for r in json.loads(j.stdout)}
    assert data[100.0]["complete"] is False and "max_points" in data[100.0]["reason"]
    for key in ("Q_cr", "phi_at_Q_cr", "T_at_Q_cr", "T_max", "phi_at_T_max", "phi_folds"):
        assert data[100.0][key] is None
    assert data[2.0]["complete"] is True and data[2.0]["reason"] is None
    assert abs(data[2.0]["T_max"] / cf.planar_loop_axial_force(2.0) - 1) < 1e-9


@pytest.mark.parametrize("angle", ["pi/0", "pi/1e-400", "1e400pi"])
def test_angles_that_divide_by_zero_or_overflow_are_one_line(angle: str) -> None:
    p = run("solve", "--st", "2", "--phi", angle)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_one_newton_iteration_is_a_valid_option() -> None:
    p = run("solve", "--st", "2", "--phi", "0.1", "--max-iter", "1", "--json")
    assert p.returncode in (0, 1) and "target_iterations" not in p.stderr
