"""A sweep's directory (issue 32, items 5 and 12): one task claims a new directory
atomically, so of two sweeps of different tasks started at once on it one runs and the
other is one line and exit 2; a directory that cannot be written, or an option without
its value, is refused before any case runs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from valrod import cli
from valrod.studies import sweeps
from valrod.studies.tasks import Input, Task

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env


def square(x: float) -> dict[str, Any]:
    return {"square": x * x}


def cube(x: float) -> dict[str, Any]:
    return {"cube": x ** 3}


SQUARE = Task("square", square, (Input("x", "real"),), "x squared", ("square",))
CUBE = Task("cube", cube, (Input("x", "real"),), "x cubed", ("cube",))


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


# ------------------------------------------------------------------ item 5: one task per directory
def test_two_tasks_planned_on_one_new_directory_only_the_first_to_run_claims_it(tmp_path: Path) -> None:
    """The interleaving of two sweeps started at once: both check the new directory (it
    does not exist yet for either), then both run; the second must not run its cases."""
    out = tmp_path / "sw"
    a = sweeps.plan(SQUARE, {"x": [1.0, 2.0]}, out)
    b = sweeps.plan(CUBE, {"x": [3.0]}, out)  # planned before a wrote anything
    sweeps.run(a, workers=1, progress=False)
    with pytest.raises(ValueError, match="holds a sweep of task 'square', not 'cube'"):
        sweeps.run(b, workers=1, progress=False)
    assert json.loads((out / "sweep.json").read_text())["task"] == "square"
    assert sorted(p.name.split("-")[0] for p in (out / "cases").iterdir()) == ["square", "square"]
    assert len(_lines((out / "results.csv").read_text())) == 3  # header and the two cases


def test_claims_made_before_either_runs_leave_one_owner(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    a = sweeps.plan(SQUARE, {"x": [1.0]}, out)
    b = sweeps.plan(CUBE, {"x": [1.0]}, out)
    sweeps.claim(b)
    with pytest.raises(ValueError, match="holds a sweep of task 'cube', not 'square'"):
        sweeps.claim(a)
    sweeps.claim(b)  # the owner claims again: nothing changes
    assert json.loads((out / "sweep.json").read_text())["task"] == "cube"
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no staged manifest left


def test_two_sweep_commands_started_at_once_on_one_new_directory(tmp_path: Path) -> None:
    """Started together as separate processes, several times: one exits 0 with its case in
    results.csv, the other says one line and exits 2, and its task has no file there."""
    commands = {"solve": ["solve", "--st", "2", "--phi", "0.5"],
                "slacken": ["slacken", "--phi", "0.5", "--st-max", "1.05"]}
    for trial in range(6):
        out = tmp_path / f"sw{trial}"
        procs = {name: subprocess.Popen([sys.executable, "-m", "valrod.cli", "sweep", *args, "--out",
                                         str(out), "--workers", "1"], env=_env(), text=True,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                 for name, args in commands.items()}
        done = {name: (p.wait(timeout=120), *p.communicate()) for name, p in procs.items()}
        codes = {name: d[0] for name, d in done.items()}
        assert sorted(codes.values()) == [0, 2], (trial, done)
        winner = next(name for name, c in codes.items() if c == 0)
        loser = next(name for name, c in codes.items() if c == 2)
        err = _lines(done[loser][2])
        assert len(err) == 1 and f"not '{loser}'" in err[0] and "Traceback" not in err[0], err
        assert json.loads((out / "sweep.json").read_text())["task"] == winner
        names = [p.name for p in (out / "cases").iterdir()]
        assert len(names) == 1 and names[0].startswith(winner + "-"), names
        rows = _lines((out / "results.csv").read_text())
        assert len(rows) == 2 and rows[1].split(",")[0] in names[0]


# ------------------------------------------------------------------ item 12: checked before any case runs
def _read_only_run(ro: Path, args: list[str]) -> subprocess.CompletedProcess[str]:
    """Run valrod with the directory ``ro`` read-only: a read-only bind mount as root (who
    may write in any directory), mode 0555 otherwise."""
    cmd = [sys.executable, "-m", "valrod.cli", *args]
    if os.geteuid() != 0:
        mode = ro.stat().st_mode
        ro.chmod(0o555)
        try:
            return subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
        finally:
            ro.chmod(mode)
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-m", "true"]).returncode != 0:
        pytest.skip("as root this needs unshare -m (a private read-only mount)")
    script = f'mount --bind -o ro "{ro}" "{ro}" && exec "$@"'
    return subprocess.run(["unshare", "-m", "sh", "-c", script, "sh", *cmd], capture_output=True, text=True,
                          env=_env(), timeout=300)


def test_a_sweep_directory_inside_a_read_only_one_is_refused_before_any_case(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    p = _read_only_run(ro, ["sweep", "solve", "--st", "2", "--phi", "0", "0.5", "--out", str(ro / "sw"),
                            "--workers", "1"])
    err = _lines(p.stderr)
    assert p.returncode == 2 and len(err) == 1, p.stderr
    assert "cannot write in directory" in err[0] and str(ro) in err[0] and "Errno" not in err[0]
    assert not (ro / "sw").exists()


def test_a_read_only_sweep_directory_is_refused_before_the_next_case(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    sw = ro / "sw"
    sweeps.sweep("solve", {"st": [2.0]}, workers=1, out=sw, progress=False)
    p = _read_only_run(ro, ["sweep", "solve", "--st", "2", "3", "--out", str(sw), "--workers", "1"])
    err = _lines(p.stderr)
    assert p.returncode == 2 and len(err) == 1, p.stderr
    assert "cannot write in directory" in err[0] and str(sw) in err[0] and "Errno" not in err[0]
    assert len(list((sw / "cases").iterdir())) == 1  # the second case did not run


@pytest.mark.parametrize("args, word", [
    (["solve", "--st", "--out", "SW"], "--st needs a value"),
    (["solve", "--st", "2", "--phi", "--out", "SW"], "--phi needs a value"),
    (["solve", "--out", "--st", "2"], "--out needs a value"),
])
def test_an_option_without_its_value_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             args: list[str], word: str) -> None:
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", *[str(out) if a == "SW" else a for a in args]])
    err = _lines(capsys.readouterr()[1])
    assert ex.value.code == 2 and len(err) == 1 and word in err[0], err
    assert not out.exists() and not (Path.cwd() / "2").exists()
