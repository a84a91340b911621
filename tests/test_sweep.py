"""Sweeps (issue 13): one task over a grid, one atomic result file per case, resumable,
on a local pool or a Dask cluster, with the same task functions as `critical`."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

import valrod
from valrod import cli, interrupts
from valrod.studies import sweeps, tasks
from valrod.studies.tasks import Input, Task

SRC = str(Path(__file__).resolve().parents[1] / "src")
COUNTER = "VALROD_TEST_SWEEP_COUNTER"  # a file each execution of the test task appends to


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args: str) -> tuple[int, str, list[str]]:
    """Run valrod in a child process: (exit code, stdout, stderr lines)."""
    p = subprocess.run([sys.executable, "-m", "valrod.cli", *args], capture_output=True, text=True,
                       env=_env(), timeout=300)
    return p.returncode, p.stdout, [ln for ln in p.stderr.splitlines() if ln.strip()]


# ------------------------------------------------------------------ a task of the tests
def square(x: float, fail_at: float = -1.0, die_at: float = -1.0) -> dict[str, Any]:
    """x**2; raises at x == fail_at; kills its own worker process once at x == die_at (a
    marker file beside the counter says it did); every execution appends x to the counter."""
    path = os.environ.get(COUNTER)
    if path:
        with open(path, "a") as fh:
            fh.write(f"{x!r}\n")
        marker = path + ".died"
        if x == die_at and not os.path.exists(marker):
            open(marker, "w").close()
            os.kill(os.getpid(), signal.SIGKILL)
    if x == fail_at:
        raise ArithmeticError(f"no square at x = {x:g} (on purpose)")
    return {"square": x * x, "pid": os.getpid()}


SQUARE = Task("square", square, (Input("x", "real"), Input("fail_at", "real", -1.0),
                                 Input("die_at", "real", -1.0)), "x squared", ("square",))


def _executions(path: Path) -> list[float]:
    return [float(x) for x in path.read_text().split()] if path.exists() else []


@pytest.fixture
def counter(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "executions.txt"
    monkeypatch.setenv(COUNTER, str(path))  # inherited by the (forked) pool workers
    return path


# ------------------------------------------------------------------ grids
def test_ranges_include_the_stop_and_refuse_bad_steps() -> None:
    assert sweeps.parse_values("1:2:0.25", "real") == [1.0, 1.25, 1.5, 1.75, 2.0]
    tenths = sweeps.parse_values("0:1:0.1", "real")
    assert len(tenths) == 11 and tenths[-1] == 1.0 and tenths[3] == 0.1 * 3
    assert sweeps.parse_values("0:4pi:pi", "angle")[-1] == 4 * math.pi
    assert len(sweeps.parse_values("0:4pi:pi", "angle")) == 5
    assert sweeps.parse_values("1.5:1.6:1", "real") == [1.5]  # the stop is not reached
    assert sweeps.parse_values("10:30:10", "count") == [10, 20, 30]
    assert sweeps.parse_values("-1:1:1", "real") == [-1.0, 0.0, 1.0]
    for bad, word in [("1:2:0", "step"), ("1:2:-0.5", "step"), ("2:1:0.5", "empty"), ("nan", "NaN"),
                      ("1:nan:1", "NaN"), ("inf", "infinite"), ("1:2", "range"), ("1_0", "not a number"),
                      ("2.5", "whole")]:
        with pytest.raises(ValueError, match=word):
            sweeps.parse_values(bad, "count" if bad == "2.5" else "real")


def test_grid_is_the_product_with_defaults_and_checked_inputs() -> None:
    cases = sweeps.expand("critical", {"st": [2.0, 3.0], "alpha": [0.5, 1.0]})
    assert [(c["st"], c["alpha"]) for c in cases] == [(2.0, 0.5), (2.0, 1.0), (3.0, 0.5), (3.0, 1.0)]
    assert all(c["max_points"] == 20_000 and c["step"] == 0.05 for c in cases)
    assert len(sweeps.expand("solve", {"st": [2, 2.0], "phi": 0})) == 1  # the same case once
    for grid, word in [({"st": []}, "empty"), ({"st": [0.5]}, "st"), ({"st": [1.0]}, "st must be > 1"),
                       ({"st": [float("nan")]}, "NaN"), ({"st": [2], "radius": [1]}, "radius")]:
        with pytest.raises(ValueError, match=word):
            sweeps.expand("critical", grid)
    with pytest.raises(ValueError, match="unknown task 'atlas'"):
        sweeps.expand("atlas", {"st": [2]})
    with pytest.raises(ValueError, match="st_min 5 must be below st_max 4"):
        sweeps.expand("chart", {"st_min": [5], "st_max": [4]})


@pytest.mark.parametrize("args, word", [
    (("critical", "--st", "nan"), "NaN"),
    (("critical", "--st", "0.5"), "st"),
    (("critical", "--st", "3:2:0.5"), "empty"),
    (("critical", "--st", "1:2:0"), "step"),
    (("critical", "--st", "2", "--alpha", "-1"), "alpha"),
    (("critical", "--alpha", "1"), "--st is required"),
    (("critical", "--st"), "--st"),
    (("solve", "--st", "2", "--phi", "0:1:0.5", "--workers", "2", "--dask-local", "2"), "exclude"),
    (("chart", "--st", "2"), "chart"),
])
def test_bad_grids_are_one_line_exit_2_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       args: tuple[str, ...], word: str) -> None:
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", *args, "--out", str(out)] if args[-1] != "--st" else ["sweep", *args])
    _, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert ex.value.code == 2 and len(lines) == 1 and word in lines[0], err
    assert not out.exists()  # nothing was started or written


@pytest.mark.parametrize("address, word", [("tcp://127.0.0.1:9", "cannot reach the Dask scheduler at"),
                                           ("nonsense", "is not a scheduler address")])
def test_unreachable_scheduler_is_one_line_exit_2_within_seconds(tmp_path: Path, address: str,
                                                                 word: str) -> None:
    t0 = time.monotonic()
    code, stdout, err = _cli("sweep", "solve", "--st", "2", "--out", str(tmp_path / "sw"),
                             "--scheduler", address, "--connect-timeout", "1")
    assert code == 2 and len(err) == 1, err  # no traceback of a half-made client at exit either
    assert word in err[0] and address in err[0] and stdout == ""
    assert time.monotonic() - t0 < 15.0
    assert not (tmp_path / "sw").exists()


# ------------------------------------------------------------------ results
def test_pool_sweep_equals_serial_and_the_solve_command(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    grid = {"st": [2.0, 1.5], "phi": [0.0, 0.5, 1.0]}
    pool = valrod.sweep("solve", grid, workers=2, out=tmp_path / "pool", progress=False)
    here = valrod.sweep("solve", grid, workers=1, out=tmp_path / "here", progress=False)
    assert (pool.cases, pool.ran, pool.failed, here.ran) == (6, 6, 0, 6)
    a, b = valrod.sweep.load(tmp_path / "pool"), valrod.sweep.load(tmp_path / "here")
    same = [c for c in a.columns if not c.startswith("work_")]
    assert a[same].equals(b[same])
    here_pid = f":{os.getpid()}"
    assert not any(w.endswith(here_pid) for w in a["work_worker"])  # in the pool's processes
    assert all(w.endswith(here_pid) for w in b["work_worker"]) and (a["work_rhs"] > 0).all()
    # the row of (st, phi) = (1.5, 1) is what `valrod solve --json` prints
    with pytest.raises(SystemExit):
        cli.main(["solve", "--st", "1.5", "--phi", "1", "--json"])
    one = json.loads(capsys.readouterr()[0])
    row = a[(a.st == 1.5) & (a.phi == 1.0)].iloc[0]
    for key in ("Q", "T", "residual", "converged", "iterations", "stable", "status"):
        assert row[key] == one[key], key
    header = (tmp_path / "pool" / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["case", "st", "phi", "alpha", "case_status"] and "Q" in header and "T" in header


def test_critical_sweep_rows_are_the_critical_command_rows(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", "critical", "--st", "2", "--out", str(out), "--workers", "1", "--json"])
    so, err = capsys.readouterr()
    assert ex.value.code == 0, err
    summary = json.loads(so)
    assert {k: summary[k] for k in ("cases", "done_before", "ran", "failed")} == \
        {"cases": 1, "done_before": 0, "ran": 1, "failed": 0}
    assert "0 of 1 done, running 1" in err
    with pytest.raises(SystemExit):
        cli.main(["critical", "--st", "2", "--json", "--workers", "1"])
    row = json.loads(capsys.readouterr()[0])[0]
    df = valrod.sweep.load(out)
    for key in ("st", "alpha", "Q_cr", "phi_at_Q_cr", "T_at_Q_cr", "T_max", "phi_at_T_max", "phi_folds",
                "points", "complete"):
        assert df[key][0] == row[key], key
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert {"st", "alpha", "Q_cr", "T_max", "phi_folds"} <= set(header)


def test_chart_sweep_rows_are_the_chart_command_curves(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """A chart per stiffness ratio: the sweep's curves are those of valrod chart (same
    curves, marks and seeds); Q_cr does not depend on alpha (the torque maximum of the
    twist path is alpha-free, its phi shifts by (alpha - 1) Q_cr st)."""
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", "chart", "--alpha", "1", "1.5", "--st-min", "4", "--st-max", "5",
                  "--out", str(out), "--workers", "1", "--json"])
    so, err = capsys.readouterr()
    assert ex.value.code == 0, err
    assert json.loads(so)["ran"] == 2
    with pytest.raises(SystemExit):
        cli.main(["chart", "--st-min", "4", "--st-max", "5", "--curves", "Q_cr,Q_fold,phi_fold", "--json",
                  "--workers", "1"])
    ref = json.loads(capsys.readouterr()[0])
    df = valrod.sweep.load(out).sort_values("alpha")
    one = df[df.alpha == 1.0].iloc[0]
    assert one["complete"] and one["seeds"] == ref["seeds"]
    assert [c["kind"] for c in one["curves"]] == [c["kind"] for c in ref["curves"]]
    for a, b in zip(one["curves"], ref["curves"]):
        assert [p["st"] for p in a["points"]] == [p["st"] for p in b["points"]]
        assert [p["Q"] for p in a["points"]] == [p["Q"] for p in b["points"]]
    q_cr = {row.alpha: next(c for c in row.curves if c["kind"] == "Q_cr") for row in df.itertuples()}
    for p, q in zip(q_cr[1.0]["points"], q_cr[1.5]["points"]):
        assert abs(p["Q"] - q["Q"]) < 1e-8 * abs(p["Q"])
        assert abs(q["phi"] - p["phi"] - 0.5 * p["Q"] * p["st"]) < 1e-6


def test_cases_cut_short_are_kept_and_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", "critical", "--st", "2", "--max-points", "20", "--out", str(out), "--workers", "1",
                  "--json"])
    so, err = capsys.readouterr()
    assert ex.value.code == 1 and "1 of 1 case did not complete" in err.splitlines()[-1]
    assert json.loads(so)["incomplete"] == 1
    df = valrod.sweep.load(out)
    assert df.case_status[0] == "done" and not df.complete[0] and "max_points" in df.reason[0]
    assert df.Q_cr.isna()[0]  # no critical value from a path cut short


def test_a_raising_case_is_recorded_and_the_others_finish(tmp_path: Path, counter: Path) -> None:
    grid = {"x": [1.0, 2.0, 3.0, 4.0], "fail_at": 2.0}
    res = valrod.sweep(SQUARE, grid, workers=2, out=tmp_path / "sw", progress=False)
    assert (res.cases, res.ran, res.failed) == (4, 4, 1)
    df = valrod.sweep.load(tmp_path / "sw")
    failed = df[df.case_status == "failed"]
    assert list(failed.x) == [2.0] and "ArithmeticError: no square at x = 2" in failed.error.iloc[0]
    assert list(df[df.case_status == "done"].square) == [1.0, 9.0, 16.0]
    rec = json.loads((tmp_path / "sw" / "cases" / f"square-{failed.case.iloc[0]}.json").read_text())
    assert "Traceback" in rec["traceback"] and "raise ArithmeticError" in rec["traceback"]
    assert sorted(_executions(counter)) == [1.0, 2.0, 3.0, 4.0]
    again = valrod.sweep(SQUARE, grid, workers=2, out=tmp_path / "sw", progress=False)
    assert (again.done_before, again.ran) == (4, 0)  # a failure is kept, not rerun
    retry = valrod.sweep(SQUARE, grid, workers=1, out=tmp_path / "sw", progress=False, retry_failed=True)
    assert (retry.ran, retry.failed) == (1, 1)
    assert sorted(_executions(counter)) == [1.0, 2.0, 2.0, 3.0, 4.0]


def test_interrupted_sweep_resumes_with_only_the_missing_cases(tmp_path: Path, counter: Path) -> None:
    grid = {"x": [float(i) for i in range(8)]}
    seen: list[float] = []

    def stop_after_three(case: dict[str, Any], record: dict[str, Any]) -> None:
        seen.append(case["x"])
        if len(seen) == 3:
            interrupts.request(signal.SIGINT)

    try:
        res = sweeps.run(sweeps.plan(SQUARE, grid, tmp_path / "sw"), workers=1, progress=False,
                         on_case=stop_after_three)
    finally:
        interrupts.clear()
    assert res.interrupted == "SIGINT" and res.ran == 3
    assert len(valrod.sweep.load(tmp_path / "sw")) == 3  # results.csv and load show what finished
    p = sweeps.plan(SQUARE, grid, tmp_path / "sw")
    assert p.message == "3 of 8 done, running 5"
    sweeps.run(p, workers=1, progress=False)
    assert sorted(_executions(counter)) == [float(i) for i in range(8)]  # each case ran once


def test_killed_sweep_process_reruns_only_the_missing_cases(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    args = ["sweep", "solve", "--st", "2", "--phi", "0:1.2:0.05", "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen([sys.executable, "-m", "valrod.cli", *args], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(list((out / "cases").glob("solve-*.json"))) < 6 and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.kill()  # SIGKILL: no handler runs, nothing is tidied up
    proc.wait()
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "cases").glob("solve-*.json")}
    for name in before:  # every file there is a complete case
        sweeps.read_case(out / "cases" / name)
    n = len(before)
    assert 6 <= n < 25
    code, stdout, err = _cli(*args, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert (summary["cases"], summary["done_before"], summary["ran"]) == (25, n, 25 - n)
    assert f"{n} of 25 done, running {25 - n}" in err[0]
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "cases").glob("solve-*.json")}
    assert len(after) == 25 and all(after[k] == v for k, v in before.items())  # not computed again
    assert (valrod.sweep.load(out).case_status == "done").all()


def test_a_pool_worker_killed_mid_sweep_is_replaced_and_its_case_rerun(tmp_path: Path, counter: Path) -> None:
    grid = {"x": [1.0, 2.0, 3.0, 4.0, 5.0], "die_at": 3.0}
    res = valrod.sweep(SQUARE, grid, workers=2, out=tmp_path / "sw", progress=False)
    assert (res.ran, res.failed) == (5, 0)
    assert Path(str(counter) + ".died").exists()  # the worker did die
    df = valrod.sweep.load(tmp_path / "sw")
    assert sorted(df.square) == [1.0, 4.0, 9.0, 16.0, 25.0]
    assert _executions(counter).count(3.0) == 2  # run again after its worker died


def test_a_corrupt_case_file_is_one_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sw"
    valrod.sweep("solve", {"st": 2.0, "phi": [0.0, 0.5]}, workers=1, out=out, progress=False)
    victim = sorted((out / "cases").glob("*.json"))[0]
    victim.write_text(victim.read_text()[:40])
    with pytest.raises(ValueError, match=f"{victim.name} is not valid JSON"):
        valrod.sweep.load(out)
    victim.write_text(json.dumps({"format": "valrod-sweep-case", "format_version": 1}))
    with pytest.raises(ValueError, match="is not a valrod sweep case file"):
        valrod.sweep.load(out)
    with pytest.raises(SystemExit) as ex:
        cli.main(["sweep", "solve", "--st", "2", "--phi", "0", "0.5", "--out", str(out)])
    err = [ln for ln in capsys.readouterr()[1].splitlines() if ln.strip()]
    assert ex.value.code == 2 and len(err) == 1 and victim.name in err[0]


def test_parquet_beside_the_csv_when_pyarrow_is_installed(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    import pandas as pd

    out = tmp_path / "sw"
    valrod.sweep("solve", {"st": [2.0, 1.0], "phi": 0.5}, workers=1, out=out, progress=False)
    pq, df = pd.read_parquet(out / "results.parquet"), valrod.sweep.load(out)
    assert list(pq.columns) == list(df.columns) and list(pq.Q) == list(df.Q)
    csv = pd.read_csv(out / "results.csv")
    assert list(csv.columns) == list(df.columns) and list(csv.Q) == list(df.Q)


def test_a_directory_of_another_task_or_other_files_is_refused(tmp_path: Path) -> None:
    valrod.sweep("solve", {"st": 2.0}, workers=1, out=tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match="holds a sweep of task 'solve'"):
        valrod.sweep("critical", {"st": 2.0}, out=tmp_path / "a")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="did not write"):
        valrod.sweep("solve", {"st": 2.0}, out=tmp_path / "b")


def test_work_is_counted_per_call_not_in_a_global() -> None:
    from valrod.equilibrium import shooting
    from valrod.studies import runner

    calls = [(tasks.solve_task, {"st": 2.0, "phi": phi}) for phi in (0.5, 1.0)]
    a, b = runner.run(calls, workers=1)
    with shooting.counting() as w:
        tasks.solve_task(2.0, 1.0)
    assert b.stats["evaluations"] == w.evaluations and b.stats["rhs"] == w.rhs > 0
    assert a.stats["rhs"] != b.stats["rhs"]


def test_valrod_sweep_is_callable_and_has_load() -> None:
    assert callable(valrod.sweep) and valrod.sweep.load is sweeps.load
    assert set(tasks.CLI_TASKS) <= set(tasks.TASKS) and "chart" in tasks.CLI_TASKS
    from valrod import cli

    assert cli.SWEEP_TASKS == tasks.CLI_TASKS  # the CLI names them without importing tasks


# ------------------------------------------------------------------ Dask
def _dask() -> Any:
    return pytest.importorskip("distributed")


@pytest.mark.slow
def test_dask_local_cluster_equals_serial_and_the_critical_command(tmp_path: Path) -> None:
    _dask()
    from valrod.studies import runner

    grid = {"st": [2.0, 3.0]}
    client, cluster = runner.local_cluster(2)
    try:
        assert len(client.scheduler_info()["workers"]) == 2
        dask = valrod.sweep("critical", grid, executor=client, out=tmp_path / "dask", progress=False)
    finally:
        client.close()
        cluster.close()
    serial = valrod.sweep("critical", grid, workers=1, out=tmp_path / "serial", progress=False)
    assert (dask.ran, dask.failed, serial.ran) == (2, 0, 2)
    a, b = valrod.sweep.load(tmp_path / "dask"), valrod.sweep.load(tmp_path / "serial")
    same = [c for c in a.columns if not c.startswith("work_") and c != "seconds"]
    assert a[same].equals(b[same])
    code, stdout, err = _cli("critical", "--st", "2", "3", "--json", "--workers", "2")
    assert code == 0, err
    for row, (_, r) in zip(json.loads(stdout), a.iterrows()):
        for key, value in row.items():
            if key != "seconds":
                assert r[key] == value or (value is None and r[key] is None), key


@pytest.mark.slow
def test_dask_worker_killed_mid_sweep_still_completes(tmp_path: Path) -> None:
    _dask()
    from valrod.studies import runner

    grid = {"st": [3.0], "phi": [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2]}  # about 1 s each
    client, cluster = runner.local_cluster(2)
    killed: list[int] = []

    def kill_one(case: dict[str, Any], record: dict[str, Any]) -> None:
        if not killed:
            pids = client.run(os.getpid)
            victim = next(p for p in pids.values() if str(p) != record["stats"]["worker"].split(":")[1])
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    try:
        res = sweeps.run(sweeps.plan("solve", grid, tmp_path / "dask"), executor=client, progress=False,
                         on_case=kill_one)
    finally:
        client.close()
        cluster.close()
    assert killed and (res.ran, res.failed) == (8, 0)
    for p in (tmp_path / "dask" / "cases").glob("*.json"):
        sweeps.read_case(p)  # none is corrupt
    df = valrod.sweep.load(tmp_path / "dask")
    serial = valrod.sweep("solve", grid, workers=1, out=tmp_path / "serial", progress=False)
    assert serial.ran == 8
    ref = valrod.sweep.load(tmp_path / "serial")
    assert list(df.Q) == list(ref.Q) and list(df["T"]) == list(ref["T"])


@pytest.mark.slow
def test_sweep_command_on_a_dask_local_cluster(tmp_path: Path) -> None:
    _dask()
    code, stdout, err = _cli("sweep", "solve", "--st", "2", "--phi", "0:1:0.5", "--out", str(tmp_path / "sw"),
                             "--dask-local", "2", "--json")
    assert code == 0, err
    assert json.loads(stdout)["ran"] == 3
    assert (valrod.sweep.load(tmp_path / "sw").case_status == "done").all()


@pytest.mark.slow  # about 15 s
def test_path_sweeps_take_a_rod_radius(tmp_path: Path) -> None:
    """--radius on the path tasks: the twist sweep's contact is the twist command's, and a
    bad radius is refused before any work."""
    from valrod.studies import twist_path

    res = valrod.sweep("twist", {"st": 2.0, "radius": [0.02, 0.05]}, workers=1, out=tmp_path / "sw",
                       progress=False)
    assert res.failed == 0
    df = valrod.sweep.load(tmp_path / "sw").sort_values("radius")
    for row in df.itertuples():
        got = [sp for sp in row.special_points if sp["kind"] == "contact"]
        ref = [sp for sp in twist_path(2.0, radius=row.radius, classify=False, topology=False).special_points
               if sp.kind == "contact"]
        assert [sp["phi"] for sp in got] == [sp.phi for sp in ref] and len(got) == 2
    with pytest.raises(ValueError, match="radius"):
        sweeps.expand("slacken", {"phi": 3.0, "radius": [0.0]})
