"""The command line as a user meets it: output, JSON, files, one-line errors and exit codes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import click
import numpy as np
import pytest

from valrod.io.output import read_shape_csv
from valrod.rod import closed_form as cf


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


def test_solve_json_and_text_have_twist_writhe_and_link() -> None:
    """Tw, Wr, Lk of the state: Tw = alpha Q st / 2 pi, Lk = Tw + Wr, and on the twist path
    near phi = 0 Lk = phi / 2 pi (the Calugareanu integer is 0 there)."""
    p = run("solve", "--st", "2", "--phi", "1", "--json")
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert data["Tw"] == pytest.approx(data["alpha"] * data["Q"] * data["st"] / (2 * math.pi), rel=1e-14)
    assert data["Lk"] == pytest.approx(data["Tw"] + data["Wr"], abs=1e-15)
    assert data["Lk"] == pytest.approx(1.0 / (2 * math.pi), abs=1e-10) and data["Wr"] > 0.2
    text = run("solve", "--st", "2", "--phi", "1").stdout
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("Tw (twist, turns)"))
    assert f"Wr (writhe) = {data['Wr']:.10g}" in line and f"Lk = Tw + Wr = {data['Lk']:.10g}" in line


def test_solve_json_topology_of_the_straight_rod() -> None:
    data = json.loads(run("solve", "--st", "1", "--phi", "2", "--json").stdout)
    assert data["Wr"] == 0.0 and data["Tw"] == pytest.approx(2.0 / (2 * math.pi), rel=1e-14)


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


KINDS = ("planar", "fold", "Q_max", "Q_min", "T_max", "T_min", "branch_point", "endpoint")


def _special_rows(text: str) -> list[str]:
    """The rows of the special-point tables (row number, then kind)."""
    return [ln for ln in text.splitlines() if len(ln.split()) > 1 and ln.split()[1] in KINDS]


@pytest.mark.slow  # long (over 10 s on 2 cores): kept out of the fast tier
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


@pytest.mark.slow  # long (over 10 s on 2 cores): kept out of the fast tier
def test_critical_values_not_reached_are_never_printed_as_values() -> None:
    # st = 2 completes in 114 points, st = 100 needs about 130: with 122 only st = 2 finishes
    p = run("critical", "--st", "2", "100", "--max-points", "122", "--jobs", "2")
    assert p.returncode == 1
    table = p.stdout.split("phi-folds")[0].splitlines()[2:]  # below the title and the header
    rows = {ln.split()[0]: ln for ln in table}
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


# ------------------------------------------------------------------ one convention, as a user meets it
def cli(*args: str) -> tuple[int, str, list[str]]:
    """valrod in this process (click's runner): exit code, stdout, non-blank stderr lines."""
    from click.testing import CliRunner

    from valrod.cli import main

    res = CliRunner().invoke(main, list(args), prog_name="valrod")
    code = res.exit_code if isinstance(res.exit_code, int) else 1
    return code, res.stdout, [ln for ln in res.stderr.splitlines() if ln.strip()]


def _commands() -> dict[str, Any]:
    from valrod.cli import main

    return dict(main.commands)


# the unit (or the words that stand for one) that each option's help must name
UNITS = {"--st": "s_t/L", "--phi": "rad", "--phi-min": "rad", "--phi-max": "rad", "--phi-limit": "rad",
         "--alpha": "EI/GJ", "--st-start": "s_t/L", "--st-max": "st", "--st-min": "s_t/L",
         "--max-force": "L^2/EI", "--step": "dimensionless", "--tol": "dimensionless",
         "--rtol": "dimensionless", "--points": "count", "--segments": "count", "--max-iter": "count",
         "--max-points": "count", "--jobs": "count", "--row": "row", "--Q": "L/EI", "--P": "L^2/EI"}


@pytest.mark.parametrize("name", ["solve", "twist", "slacken", "switch", "critical", "clamped", "reproduce",
                                  "path"])
def test_every_option_has_help_with_its_unit_and_default(name: str) -> None:
    code, out, err = cli(name, "--help")
    assert code == 0 and not err, err
    flat = " ".join(out.split())
    for param in _commands()[name].params:
        if not isinstance(param, click.Option) or param.name == "help":
            continue
        opt = max(param.opts, key=len)
        assert param.help and len(param.help) > 20, (name, opt)
        assert " ".join(param.help.split()[:6]) in flat, (name, opt)  # shown by --help
        if opt in UNITS:
            assert UNITS[opt] in param.help, (name, opt, param.help)
        if param.is_flag or param.required:
            continue
        default = param.get_default(click.Context(_commands()[name]), call=False)
        if default is None or default == () or "UNSET" in repr(default):
            assert "[default:" in param.help, (name, opt)  # says what no value means
        else:
            assert f"[default: {default}]" in flat, (name, opt)
        if isinstance(param.type, click.Choice):
            assert all(c in flat for c in param.type.choices), (name, opt)


def test_python_dash_m_valrod_is_the_valrod_command() -> None:
    direct = subprocess.run([sys.executable, "-m", "valrod", "--help"], capture_output=True, text=True,
                            timeout=120)
    assert direct.returncode == 0, direct.stderr
    assert direct.stdout.startswith("Usage: valrod ") and "critical" in direct.stdout
    assert direct.stdout == run("--help").stdout
    bad = subprocess.run([sys.executable, "-m", "valrod", "solve", "--st", "1_0"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("valrod solve: error:")


@pytest.fixture
def critical_calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[list[float], float]]:
    """Record the st values and alpha that critical computes (the paths are not run)."""
    import valrod.studies

    calls: list[tuple[list[float], float]] = []

    def record(sts: list[float], alpha: float, **kw: Any) -> list[dict[str, Any]]:
        calls.append((list(sts), alpha))
        return [{"st": s, "complete": False, "reason": "recorded only"} for s in sts]

    monkeypatch.setattr(valrod.studies, "critical", record)
    return calls


@pytest.mark.parametrize("args, sts, alpha", [
    (("--st", "1.2", "2", "3"), [1.2, 2.0, 3.0], 1.0),
    (("--st", "2", "3", "--alpha", "1.5"), [2.0, 3.0], 1.5),
    (("--alpha", "1.5", "--st", "2", "3", "--json"), [2.0, 3.0], 1.5),
    (("--st=2", "3"), [2.0, 3.0], 1.0),
    (("--st", "2", "--st", "3"), [2.0, 3.0], 1.0),
    ((), [1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0], 1.0),
])
def test_critical_takes_its_st_values_after_st(critical_calls: list[Any], args: tuple[str, ...],
                                               sts: list[float], alpha: float) -> None:
    code, out, err = cli("critical", *args)
    assert code == 1 and "not reached" in out + " ".join(err)  # the recorded rows did not complete
    assert critical_calls == [(sts, alpha)]


@pytest.mark.parametrize("args, word", [
    (("--st", "2", "--alpha", "1.5", "3"), "unexpected value 3"),  # never st = 3 in silence
    (("2", "3"), "unexpected values 2 3"),  # st values belong after --st
    (("--st", "2", "--json", "3"), "unexpected value 3"),
    (("--st",), "--st"),
    (("--st", "1_0"), "'1_0' is not a number"),
    (("--st", "2", "--jobs", "1_0"), "'1_0' is not a whole number"),
    (("--st", "2", "--max-points", "1e3"), "'1e3' is not a whole number"),
])
def test_critical_stray_values_are_errors(critical_calls: list[Any], args: tuple[str, ...],
                                          word: str) -> None:
    code, out, err = cli("critical", *args)
    assert code == 2 and len(err) == 1 and out == "", err
    assert err[0].startswith("valrod critical: error:") and word in err[0], err
    assert critical_calls == []


@pytest.mark.parametrize("args, word", [
    (("solve", "--st", "1_0"), "'1_0' is not a number"),
    (("solve", "--st", "0x10"), "'0x10' is not a number"),
    (("solve", "--st", ""), "is not a number"),
    (("solve", "--st", "2", "--phi", "1_0"), "is not an angle"),
    (("solve", "--st", "2", "--phi", "1_0pi"), "is not an angle"),
    (("solve", "--st", "2", "--phi", "pi/1_0"), "is not an angle"),
    (("solve", "--st", "2", "--alpha", "1_5"), "is not a number"),
    (("solve", "--st", "2", "--tol", "1_0e-10"), "is not a number"),
    (("solve", "--st", "2", "--points", "1_00"), "is not a whole number"),
    (("solve", "--st", "2", "--points", "100.0"), "is not a whole number"),
    (("solve", "--st", "2", "--segments", "0"), "not in the range 1..256"),
    (("solve", "--st", "2", "--max-iter", "True"), "is not a whole number"),
    (("twist", "--st", "2", "--step", "5_0"), "is not a number"),
    (("twist", "--st", "2", "3"), "unexpected value 3"),
    (("slacken", "--phi", "0", "--max-force", "6_00"), "is not a number"),
    (("switch", "x.csv", "--row", "2_0"), "is not a whole number"),
    (("reproduce", "--only", "fig1", "fig99"), "'fig99' is not one of"),
])
def test_number_parsers_take_numbers_as_written_on_a_command_line(args: tuple[str, ...], word: str) -> None:
    code, out, err = cli(*args)
    assert code == 2 and len(err) == 1 and out == "", err
    assert word in err[0] and err[0].startswith(f"valrod {args[0]}: error:"), err


def test_numbers_that_are_accepted() -> None:
    from valrod.cli import ANGLE, REAL, Count, parse_real

    for text, value in [("2", 2.0), ("-1.5", -1.5), (".5", 0.5), ("2.", 2.0), ("1e-10", 1e-10),
                        ("+3E2", 300.0), (" 4 ", 4.0), ("inf", math.inf), ("-Infinity", -math.inf)]:
        assert parse_real(text) == value and REAL.convert(text, None, None) == value
    assert math.isnan(parse_real("nan"))
    assert ANGLE.convert("-4pi", None, None) == -4 * math.pi and ANGLE.convert("1e0pi", None, None) == math.pi
    assert Count(1, 10).convert("+7", None, None) == 7
    for bad in ("1_0", "0x1", "0b1", "1.5.2", "", "pi", "--2", "1e", "e5", "١"):
        with pytest.raises(ValueError):
            parse_real(bad)


def test_spread_values_gives_each_value_its_option() -> None:
    from valrod.cli import spread_values

    many = ("--st",)
    assert spread_values(["--st", "1", "2", "--json"], many) == ["--st", "1", "--st", "2", "--json"]
    assert spread_values(["--st", "-1", "-2.5"], many) == ["--st", "-1", "--st", "-2.5"]
    assert spread_values(["--st=1", "2"], many) == ["--st=1", "--st", "2"]
    assert spread_values(["--alpha", "1", "2"], many) == ["--alpha", "1", "2"]  # one value: 2 is stray
    assert spread_values(["--st", "1", "--", "2"], many) == ["--st", "1", "--", "2"]


def test_plurals(monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    from valrod.cli import _describe, plural
    from valrod.cli import solve as solve_module  # where _describe and its helpers live

    # a stand-in state has no centreline: its topology line is not what this test is about
    monkeypatch.setattr(solve_module, "_topology_line", lambda eq: "  Tw ...")
    monkeypatch.setattr(solve_module, "_contact_line", lambda eq, radius: "  thickness ...")
    monkeypatch.setattr(solve_module, "_load_lines", lambda eq: ["  P ...", "  U ..."])

    assert [plural(n, "figure") for n in (0, 1, 2)] == ["0 figures", "1 figure", "2 figures"]
    assert plural(1, "equilibrium", "equilibria") == "1 equilibrium"
    assert plural(3, "equilibrium", "equilibria") == "3 equilibria"
    # its direct test already done (stability_of reads it from the memo)
    done = SimpleNamespace(stable=True, message="stable: no conjugate point in (0, 1)")
    eq = SimpleNamespace(st=2.0, phi=0.0, alpha=1.0, Q=0.0, T=-13.3, residual=1e-12,
                         unfolding=0.0, iterations=1, segments=1, message="converged",
                         memo={"stability": done})
    text = _describe(eq)
    assert "1 Newton iteration, 1 segment" in text and "iterations" not in text


# ------------------------------------------------------------------ --out naming
@pytest.mark.parametrize("out, stem, csv_name", [
    ("t2b", "t2b", "t2b.csv"), ("t2b.csv", "t2b", "t2b.csv"), ("T2B.CSV", "T2B", "T2B.CSV"),
    ("run.v2", "run.v2", "run.v2.csv"), ("sub/", "sub/branch", "sub/branch.csv")])
def test_out_writes_path_csv_and_path_json_as_help_says(tmp_path: Path, out: str, stem: str,
                                                        csv_name: str) -> None:
    code, stdout, err = cli("slacken", "--phi", "0", "--st-max", "1.5", "--out", f"{tmp_path}/{out}")
    assert code == 0, err
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    json_name, unknowns_name = f"{stem}.json", f"{stem}.unknowns.csv"
    assert written == sorted([csv_name, json_name, unknowns_name])
    assert (f"wrote {tmp_path / csv_name} (" in stdout and str(tmp_path / json_name) in stdout
            and str(tmp_path / unknowns_name) in stdout)
    from valrod.paths.branch import Branch

    assert Branch.read_csv(tmp_path / csv_name).meta["study"] == "slacken"


@pytest.mark.parametrize("out", ["f/T.JSON", "f/t.json", "f/t.Json", "f/.csv", "f/t.unknowns",
                                 "f/t.UNKNOWNS.csv"])
def test_out_json_or_empty_names_are_refused(tmp_path: Path, out: str) -> None:
    (tmp_path / "f").mkdir()
    code, stdout, err = cli("twist", "--st", "2", "--out", str(tmp_path / out))
    assert code == 2 and len(err) == 1 and stdout == "", err
    assert err[0].startswith("valrod twist: error: --out") and list((tmp_path / "f").iterdir()) == []


def test_old_files_without_suffix_are_still_read(tmp_path: Path) -> None:
    import shutil

    from valrod.paths.branch import Branch

    data = Path(__file__).parent / "data" / "slacken_phi0_v010"  # written by valrod 0.1.0
    shutil.copy(data.with_suffix(".csv"), tmp_path / "old")  # as 0.1.0 wrote --out old
    shutil.copy(data.with_suffix(".json"), tmp_path / "old.json")
    assert len(Branch.read_csv(tmp_path / "old")) == 24
    code, out, err = cli("switch", str(tmp_path / "old"), "--out", str(tmp_path / "new"))
    assert code == 0, err
    assert "switched branch" in out and (tmp_path / "new.csv").is_file()


# ------------------------------------------------------------------ tables
def test_twist_lists_special_points_by_half_outward_with_a_legend(tmp_path: Path) -> None:
    p = run("twist", "--st", "2", "--out", str(tmp_path / "tw.csv"))
    assert p.returncode == 0, p.stderr
    assert "\x1b" not in p.stdout  # plain text when stdout is not a terminal
    text = p.stdout
    pos, neg = text.index("phi > 0 half"), text.index("phi < 0 half")
    from valrod.paths.branch import Branch

    br = Branch.read_csv(tmp_path / "tw.csv")
    for start, end, sign in ((pos, neg, 1), (neg, len(text), -1)):
        rows = _special_rows(text[start:end])
        idx = [int(r.split()[0]) for r in rows]
        assert len(rows) == 9
        steps = [abs(br["step"][i]) for i in idx]
        assert steps == sorted(steps)  # in path order away from phi = 0
        assert all(sign * br["phi"][i] > 0 and sign * br["step"][i] > 0 for i in idx)
        for r in rows:  # the kind printed is the kind of that CSV row
            assert br["special"][int(r.split()[0])] in r.split()[1]
    words = {r.split()[-2] for r in _special_rows(text)}
    assert words == {"stable", "unstable", "marginal"}
    legend = " ".join(ln.strip() for ln in text.splitlines()
                      if ln.strip() and not ln.split()[0].isdigit())  # all but the table rows
    for w in words:
        assert f"{w} = " in legend
    assert "converged = located to tolerance" in legend and "(loop): " in legend
    assert "?" not in text and "{" not in text


def test_switch_prints_a_table_and_no_python_values(tmp_path: Path) -> None:
    code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", str(tmp_path / "sl.csv"))
    assert code == 0, err
    code, out, err = cli("switch", str(tmp_path / "sl.csv"), "--out", str(tmp_path / "b1"))
    assert code == 0, err
    assert "{" not in out and "None" not in out and "gap" not in out
    lines = out.splitlines()
    assert lines[0] == "switched branch"
    table = dict(ln.strip().split("  ", 1) for ln in lines[1:5])
    assert set(table) == {"from", "at row", "direction", "followed in"}
    assert table["at row"].strip().startswith("20: the branch point at st = 3.000000")
    assert "twist-slackening path (phi = 0 rad" in table["from"]
    rows = _special_rows(out)
    assert rows[0].split()[:2] == ["0", "endpoint"] and "marginal" in rows[0]
    assert (tmp_path / "b1.csv").is_file() and (tmp_path / "b1.json").is_file()


@pytest.mark.parametrize("arg, word", [(".", ". is a directory, not a branch CSV"),
                                       ("", "BRANCH_FILE is empty")])
def test_switch_on_a_directory_or_nothing_is_one_clear_line(arg: str, word: str) -> None:
    code, out, err = cli("switch", arg)
    assert code == 2 and out == "" and err == [f"valrod switch: error: {word}" + (
        "" if arg else ": name the CSV of a path written by --out")]


def test_switch_on_a_directory_with_a_branch_points_at_it(tmp_path: Path) -> None:
    (tmp_path / "branch.csv").write_text("x\n")
    code, _, err = cli("switch", str(tmp_path))
    assert code == 2 and len(err) == 1 and f"it holds {tmp_path / 'branch.csv'}: give that" in err[0]


def test_clamped_prints_fixed_length_scaling_with_headers(tmp_path: Path) -> None:
    code, out, err = cli("clamped", "--st-max", "1.5", "--phi", "0.5", "--out", str(tmp_path / "c"))
    assert code == 0, err
    from valrod.paths.branch import Branch

    br = Branch.read_csv(tmp_path / "c.csv")
    assert out.startswith("fixed-length clamped rod (phi = 0.5 rad, alpha = 1)")
    head = "row d T l^2/EI Q l/EI st T L^2/EI Q L/EI"
    sample_header = next(ln for ln in out.splitlines() if ln.split()[:2] == ["row", "d"])
    assert " ".join(sample_header.split()) == head
    below = out.split(sample_header)[1].splitlines()[1:]
    end = next(k for k, ln in enumerate(below) if not ln.split()[0].isdigit())
    sample = [ln.split() for ln in below[:end]]
    assert len(sample) >= 5
    for cells in sample:
        i = int(cells[0])
        assert float(cells[1]) == pytest.approx(br["end_shortening"][i], abs=1e-6)
        assert float(cells[2]) == pytest.approx(br["T_fixed"][i], abs=1e-8)
        assert float(cells[3]) == pytest.approx(br["Q_fixed"][i], abs=1e-10)
        assert float(cells[5]) == pytest.approx(br["T"][i], abs=1e-8)
    sp_rows = [ln.split() for ln in _special_rows(out)]
    assert sp_rows and all(len(r) == 10 for r in sp_rows)
    for r in sp_rows:
        sp = next(s for s in br.special_points if s.index == int(r[0]))
        assert float(r[3]) == pytest.approx(sp.T * sp.st**2, abs=1e-8)  # T l^2/EI
        assert float(r[2]) == pytest.approx(1 - 1 / sp.st, abs=1e-6)
        assert float(r[6]) == pytest.approx(sp.T, abs=1e-8)  # and the VAL value beside it


def test_reproduce_lists_the_figures_that_reproduce_draws() -> None:
    from valrod import cli as valrod_cli
    from valrod.paper import reproduce as rep

    assert valrod_cli.FIGURES == tuple(rep.figures())


def test_reproduce_only_takes_several_names(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from types import SimpleNamespace

    import valrod.paper.reproduce as rep

    seen: list[Any] = []

    def record(out: str, only: list[str] | None = None, **kw: Any) -> Any:
        seen.append(only)
        return SimpleNamespace(figures=only, files=[Path(out) / "fig1.png"], out=Path(out))

    monkeypatch.setattr(rep, "run", record)
    code, out, err = cli("reproduce", "--out", str(tmp_path / "r"), "--only", "fig1", "fig8", "--only",
                         "table2", "--only", "fig1")
    assert code == 0, err
    assert seen == [["fig1", "fig8", "table2"]]
    assert ": 1 figure, 1 file in " in out


@pytest.mark.parametrize("args", [("--st", "2", "--Q", "1e300"), ("--st", "2", "--Q", "-1.7e308"),
                                  ("--P", "1e300", "--phi", "1"), ("--P", "-1e300", "--phi", "0")])
def test_far_loads_are_one_line_without_numpy_warnings(args: tuple[str, ...]) -> None:
    """Issue 32 item 12: a load far beyond the path's range says so in one line, no numpy
    overflow warning before it."""
    p = run("solve", *args)
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("valrod solve: no equilibrium"), p.stderr


@pytest.mark.parametrize("args", [("solve", "--st", "2", "--st", "3"),
                                  ("solve", "--st", "2", "--phi=1", "--phi", "1"),
                                  ("solve", "--st", "2", "--phi", "1", "--json", "--json"),
                                  ("twist", "--st", "2", "--alpha", "1", "--alpha", "2"),
                                  ("critical", "--st", "2", "3", "--max-points", "20", "--max-points", "30"),
                                  ("chart", "--st-min", "4", "--st-min", "5"),
                                  ("sweep", "solve", "--st", "2", "--out", "a", "--out", "b")])
def test_an_option_given_twice_is_one_line_and_exit_code_2(args: tuple[str, ...], tmp_path: Path) -> None:
    """Issue 32 item 12: click keeps the last of a repeated option without a word; valrod
    refuses it (options that take several values, critical --st 2 3, may still repeat)."""
    p = subprocess.run([sys.executable, "-m", "valrod.cli", *args], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "given twice" in lines[0] and p.stdout == "", p.stderr
    assert list(tmp_path.iterdir()) == []  # nothing computed or written


def test_options_that_take_several_values_may_repeat() -> None:
    from valrod.cli import main

    sub = main.get_command(click.Context(main), "critical")
    assert sub is not None
    ctx = click.Context(sub)
    parser = sub.make_parser(ctx)
    opts, _, _ = parser.parse_args(["--st", "2", "--st", "3"])
    assert opts["sts"] == ["2", "3"]
