"""Interrupts keep data (issue 9): a signal during a study stops it at a safe point, the
points so far are written (complete: false, stop kind "interrupted" naming the signal),
one line goes to stderr, the exit code is 128 + the signal, and no worker survives."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from valrod import interrupts
from valrod.paths.kinds import Stop

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _children(pid: int) -> list[int]:
    """Child pids of pid from /proc (all threads)."""
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def _interrupt(args: list[str], sig: int, delay: float, watch_children: bool = False,
               timeout: float = 60.0) -> tuple[subprocess.CompletedProcess[str], list[int], float]:
    """Run valrod with args, send sig after delay seconds; (result, children seen, seconds
    from the signal to the exit)."""
    proc = subprocess.Popen([sys.executable, "-m", "valrod.cli", *args], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids: list[int] = []
    t_end = time.monotonic() + delay
    while time.monotonic() < t_end:
        if watch_children:
            kids = sorted(set(kids) | set(_children(proc.pid)))
        time.sleep(0.05)
    if watch_children:
        kids = sorted(set(kids) | set(_children(proc.pid)))
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), kids, time.monotonic() - t0


def _check_partial_file(csv: Path, sig: int) -> dict:
    side = csv.with_suffix(".json")
    assert csv.exists() and side.exists(), "the points so far must be written"
    meta = json.loads(side.read_text())
    assert meta["complete"] is False
    kinds = [s["kind"] for s in meta["stop"]]
    assert "interrupted" in kinds, meta["stop"]
    name = signal.Signals(sig).name
    assert any(name in s["message"] for s in meta["stop"] if s["kind"] == "interrupted")
    from valrod.paths.branch import Branch

    br = Branch.read_csv(str(csv))
    assert len(br) >= 1
    return meta


# the seed fixes the moments; 2.5 s after start the twist path at st = 1.1 (about 30 s in
# all, both directions through the tight loop) is well under way, with the kernels loaded
# from the cache
_RNG = random.Random(9)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_signal_during_twist_keeps_points(tmp_path: Path, sig: int) -> None:
    delay = _RNG.uniform(2.5, 4.0)
    csv = tmp_path / "t.csv"
    res, _, stop_s = _interrupt(["twist", "--st", "1.1", "--out", str(csv)], sig, delay)
    assert res.returncode == 128 + sig, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr and signal.Signals(sig).name in lines[0]
    _check_partial_file(csv, sig)
    assert stop_s < 5.0


def test_follow_returns_partial_branch_on_interrupt() -> None:
    """Library level: an interrupt in a study gives the partial branch with its stop reason."""
    from valrod.studies import twist_path

    seen = []

    def progress(p: object) -> None:
        seen.append(p)
        if len(seen) == 5:
            interrupts.request(signal.SIGINT)

    try:
        br = twist_path(2.0, progress=progress)
    finally:
        assert interrupts.pending() == signal.SIGINT
        interrupts.clear()
    assert len(br) == 5
    assert br.meta["complete"] is False
    assert br.meta["stop"][0]["kind"] == "interrupted" and "SIGINT" in br.meta["stop"][0]["message"]


def _nap(x: float) -> float:
    time.sleep(x)
    return x


def test_runner_interrupt_keeps_finished_and_leaves_no_worker() -> None:
    from valrod.studies import runner

    kids: list[int] = []

    def done(i: int, r: object) -> None:
        kids.extend(_children(os.getpid()))
        interrupts.request(signal.SIGTERM)

    t0 = time.monotonic()
    with pytest.raises(interrupts.Interrupted) as info:
        runner.run([(_nap, {"x": x}) for x in (0.05, 30.0, 30.0)], workers=2, done=done, warm=False)
    interrupts.clear()
    assert time.monotonic() - t0 < 5.0
    assert list(info.value.partial) == [0] and info.value.partial[0].outputs == 0.05
    assert info.value.exit_code == 143
    time.sleep(0.2)
    assert kids and not [k for k in kids if _alive(k)]


def test_runner_keeps_other_results_when_one_fails() -> None:
    from valrod.studies import runner

    out = runner.run([(_nap, {"x": x}) for x in (0.01, "x", 0.02)], workers=2, warm=False)
    assert out[0].outputs == 0.01 and out[2].outputs == 0.02
    assert out[1].status == "failed" and out[1].error_type == "TypeError"
    assert "Traceback" in (out[1].traceback or "") and "_nap" in (out[1].traceback or "")


def test_worker_dies_with_parent(tmp_path: Path) -> None:
    """A worker whose parent is killed outright (SIGKILL: no handler runs) exits too."""
    code = ("import os, time\n"
            "from valrod import interrupts\n"
            "parent = os.getpid()\n"
            "pid = os.fork()\n"
            "if pid == 0:\n"
            "    interrupts.worker_init(parent)\n"
            "    print(os.getpid(), flush=True)\n"
            "    time.sleep(60)\n"
            "    os._exit(0)\n"
            "time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env=_env(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    child = int(proc.stdout.readline())  # printed by the child once it is a worker
    assert _alive(child)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 3.0
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_critical_keeps_rows_and_no_orphans(sig: int) -> None:
    # st = 1.1 runs ~15 s through its tight loop: the signal lands while it runs
    res, kids, _ = _interrupt(["critical", "--st", "2", "3", "1.1", "--jobs", "2", "--json"], sig,
                              _RNG.uniform(4.0, 6.0), watch_children=True)
    assert res.returncode == 128 + sig, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    if "nothing was written" not in res.stderr:  # no row had finished yet
        rows = json.loads(res.stdout)
        assert rows and all("st" in r for r in rows)
        assert f"kept the {len(rows)} of 3 rows" in res.stderr
    time.sleep(0.5)
    assert kids and not [k for k in kids if _alive(k)]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_reproduce_stops_within_a_second(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "rep"
    res, kids, stop_s = _interrupt(["reproduce", "--out", str(out), "--jobs", "2"], sig,
                                   _RNG.uniform(6.0, 9.0), watch_children=True, timeout=120)
    assert res.returncode == 128 + sig, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert stop_s < 1.5
    time.sleep(0.5)
    assert kids and not [k for k in kids if _alive(k)]
    assert (out / "data").is_dir()


def test_critical_keeps_finished_row_and_names_failure(monkeypatch, capsys) -> None:
    # forced: the path of one st fails inside the study (st values out of range are now bad
    # input before anything runs, so a failure is injected)
    from valrod import cli
    from valrod.studies import loading

    real = loading.critical_task

    def failing(**inputs):  # type: ignore[no-untyped-def]
        if inputs["st"] == 3.0:
            raise RuntimeError("no planar start at st = 3 (injected)")
        return real(**inputs)

    monkeypatch.setattr(loading, "critical_task", failing)  # the task critical() runs per st
    with pytest.raises(SystemExit) as ex:
        cli.main(["critical", "--st", "2", "3", "--jobs", "1", "--json"])
    out, err = capsys.readouterr()
    assert ex.value.code == 1, err
    rows = json.loads(out)
    assert rows[0]["st"] == 2 and rows[0]["complete"] and rows[0]["Q_cr"] > 0.3
    assert rows[1]["st"] == 3 and rows[1]["complete"] is False and rows[1]["error"]
    assert len(err.strip().splitlines()) == 1 and "st = 3" in err


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_the_first_compile(tmp_path: Path, sig: int) -> None:
    """An empty kernel cache: the signal lands while numba compiles (about 15 s); the
    command stops at the first safe point after it, without a traceback."""
    env = _env()
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    csv = tmp_path / "t.csv"
    proc = subprocess.Popen([sys.executable, "-m", "valrod.cli", "twist", "--st", "1.1", "--out", str(csv)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(_RNG.uniform(1.0, 3.0))
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if "compiling kernels" not in ln]
    assert len(lines) == 1 and signal.Signals(sig).name in lines[0], err
    if csv.exists():  # a point was computed before the safe point: a valid partial file
        _check_partial_file(csv, sig)


# ---------------------------------------------------------------- charts keep their curves
def _until_stopped(steps: int) -> tuple[str, int, int]:
    """10 ms steps with a safe point each: ("stopped", steps done, signal) on a stop
    request, ("done", steps, 0) if none comes."""
    k = 0
    try:
        while k < steps:
            interrupts.check()
            time.sleep(0.01)
            k += 1
    except interrupts.Interrupted as exc:
        return "stopped", k, exc.signum
    return "done", k, 0


@pytest.mark.parametrize("drain", [0.0, 5.0])
def test_runner_drain_hands_the_stop_to_running_workers(drain: float) -> None:
    """With ``drain`` the running calls see the parent's stop at their next safe point and
    what they return is kept; without it they are cut (and the call not started is
    cancelled either way)."""
    import threading

    from valrod.studies import runner

    timer = threading.Timer(1.5, interrupts.request, args=(signal.SIGINT,))
    timer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(interrupts.Interrupted) as info:
            runner.run([(_until_stopped, {"steps": 3000})] * 3, workers=2, warm=False, drain=drain)
    finally:
        timer.cancel()
        interrupts.clear()
    assert time.monotonic() - t0 < 10.0
    part = info.value.partial
    if drain == 0.0:
        assert part == {}
        return
    assert {0, 1} <= set(part) <= {0, 1, 2}
    for i, oc in part.items():
        kind, steps, sig = oc.outputs
        assert (kind, sig) == ("stopped", signal.SIGINT)
        # the pool queues one call ahead, which then starts stopped
        assert 0 < steps < 3000 if i < 2 else steps == 0


def test_runner_here_keeps_what_a_drained_call_returns() -> None:
    """workers = 1 runs the calls here: with ``drain`` the call cut by the stop is kept too."""
    import threading

    from valrod.studies import runner

    for drain, kept in ((0.0, []), (1.0, [0])):
        timer = threading.Timer(0.5, interrupts.request, args=(signal.SIGINT,))
        timer.start()
        try:
            with pytest.raises(interrupts.Interrupted) as info:
                runner.run([(_until_stopped, {"steps": 3000})] * 2, workers=1, drain=drain)
        finally:
            timer.cancel()
            interrupts.clear()
        assert sorted(info.value.partial) == kept
        if kept:
            assert info.value.partial[0].outputs[0] == "stopped"


def test_stable_counts_interrupted_is_an_interrupt_not_bad_input(monkeypatch: pytest.MonkeyPatch) -> None:
    """The twist path of a count keeps its points on a stop, unclassified: the count stops
    with the signal (the CLI's exit 130), not with a ValueError about the path (exit 2)."""
    from valrod.studies import chart as charts
    from valrod.studies import loading

    path = loading.twist_path

    def stopped(*args: object, **kwargs: object) -> object:
        interrupts.request(signal.SIGINT)
        return path(*args, **kwargs)

    monkeypatch.setattr(loading, "twist_path", stopped)
    try:
        with pytest.raises(interrupts.Interrupted):
            charts.stable_counts([2.0])
    finally:
        interrupts.clear()


def test_chart_interrupted_keeps_its_curves_so_far(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stop during a curve: ``Interrupted.partial`` is the chart so far, the curve cut
    where it was (incomplete, its stop naming the signal) and its points those of the
    uninterrupted curve."""
    from valrod.studies import chart as charts

    kw = {"at": (2.0,), "seed_at": (2.0,), "kinds": ("phi_fold",)}
    whole = charts.chart(1.5, 4.0, **kw).curves[0]
    made = 0
    point = charts._point

    def counted(*args: object, **kwargs: object) -> object:
        nonlocal made
        made += 1
        if made == 12:
            interrupts.request(signal.SIGINT)
        return point(*args, **kwargs)

    monkeypatch.setattr(charts, "_point", counted)
    try:
        with pytest.raises(interrupts.Interrupted) as info:
            charts.chart(1.5, 4.0, **kw)
    finally:
        interrupts.clear()
    ch = info.value.partial
    assert isinstance(ch, charts.Chart) and "SIGINT" in ch.meta["interrupted"]
    cut, image = ch.curves
    assert image.meta["image_of"] == 0 and len(image) == len(cut)
    assert not cut.complete and 5 <= len(cut) < len(whole)
    assert any(r.kind is Stop.INTERRUPTED and "interrupted by SIGINT at st =" in r.message for r in cut.stops)
    assert any("before its other direction began" in r.message for r in cut.stops)
    full = {(p.st, p.phi) for p in whole.points}
    assert all((p.st, p.phi) in full for p in cut.points)
    assert all(p.converged and p.residual <= 1e-10 for p in cut.points)
    assert not [e for e in charts.codim2(ch) if e["kind"] == "end"]  # a cut is no singular end


def test_sigint_during_chart_writes_the_curves_so_far(tmp_path: Path) -> None:
    """The user's path: Ctrl-C 8 s into a chart on 2 workers writes the curves so far, each
    CSV and the sidecar valid, and says so in one line. The default curves with P_fold (20-50
    s in all): the default ones alone once finished in 7.8 s, before the signal."""
    import csv as csvmod

    out = tmp_path / "run" / ""
    res, _, stop_s = _interrupt(["chart", "--workers", "2", "--curves", "Q_cr,Q_fold,phi_fold,P_fold,B1",
                                 "--out", f"{out}/"], signal.SIGINT, 8.0, timeout=60.0)
    assert res.returncode == 130, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "interrupted by SIGINT" in lines[0] and "kept" in lines[0], lines[0]
    assert stop_s < 15.0
    side = json.loads((tmp_path / "run" / "chart.json").read_text())
    assert "SIGINT" in side["interrupted"]
    assert side["files"] and len(side["curves"]) == len(side["files"])
    for name in side["files"]:
        rows = list(csvmod.DictReader(Path(name).read_text().splitlines()))
        assert rows and all(r["converged"] == "true" for r in rows), name
        assert all(float(r["residual"]) <= 1e-10 for r in rows), name
    assert sum(len(c["points"]) for c in side["curves"]) >= 50


_SLOW_WRITE = """
import sys, time
from pathlib import Path
import valrod.paths.branch as b
from valrod.cli import main

marker = Path(sys.argv[1])
write_rows = b._write_rows

def slow(fh, br, names):  # the CSV is being written (its temporary file exists) for 30 s
    write_rows(fh, br, names)
    fh.flush()
    marker.touch()
    time.sleep(30)

b._write_rows = slow
main(sys.argv[2:])
"""


def test_a_second_sigint_while_writing_leaves_no_temporary_file(tmp_path: Path) -> None:
    """Ctrl-C twice within 50 ms (issue 32, item 7), both while valrod writes the path (a
    slow disk: the CSV's writer sleeps): the first waits for the write, the second stops at
    once (exit 130) and no .b.csv.XXXX.tmp stays behind."""
    d = tmp_path / "out"
    d.mkdir()
    marker = tmp_path / "writing"
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_WRITE, str(marker), "twist", "--st", "1.1",
                             "--max-points", "30", "--out", str(d / "b.csv")], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert marker.exists(), proc.communicate(timeout=5)[1] if proc.poll() is not None else "too slow"
    assert [p.name for p in d.iterdir()][0].startswith(".b.csv."), "the write has begun"
    proc.send_signal(signal.SIGINT)
    time.sleep(0.03)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 130 and "SIGINT again" in err and "Traceback" not in err, err
    assert sorted(p.name for p in d.iterdir()) == []


class _Exited(BaseException):
    pass


def _hard_stop_recorded(monkeypatch: pytest.MonkeyPatch, d: Path) -> list[tuple[int, list[str]]]:
    """os._exit replaced by one that records the code and the files in d as the exit
    finds them (what a real os._exit leaves: no finally runs after it), then raises."""
    exits: list[tuple[int, list[str]]] = []

    def fake_exit(code: int) -> None:
        exits.append((code, sorted(p.name for p in d.iterdir())))
        raise _Exited

    monkeypatch.setattr(interrupts.os, "_exit", fake_exit)
    interrupts.clear()
    return exits


def test_a_hard_stop_mid_write_removes_every_temporary_file(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A second signal while the second of two staged files is written: both temporary
    files go (the first complete, the second half written) and the old files stay as they
    were (issue 32, item 7)."""
    from valrod.io.files import write_files

    exits = _hard_stop_recorded(monkeypatch, tmp_path)
    (tmp_path / "b.csv").write_text("old csv\n")
    (tmp_path / "b.json").write_text("{}\n")

    def interrupted_twice(fh: object) -> None:
        fh.write("half")  # type: ignore[attr-defined]
        interrupts._handler(signal.SIGINT, None)
        interrupts._handler(signal.SIGINT, None)

    try:
        with pytest.raises(_Exited):
            write_files([(tmp_path / "b.csv", lambda fh: fh.write("new\n")),
                         (tmp_path / "b.json", interrupted_twice)])
    finally:
        interrupts.clear()
    assert exits == [(130, ["b.csv", "b.json"])]
    assert (tmp_path / "b.csv").read_text() == "old csv\n"


def test_a_hard_stop_waits_for_the_renames(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A second signal between the renames of a CSV and its sidecar stops valrod only
    once both are in place: never a new CSV beside an old sidecar (issue 32, item 7)."""
    from valrod.io import files

    exits = _hard_stop_recorded(monkeypatch, tmp_path)
    replace = os.replace
    calls: list[str] = []

    def signal_then_replace(src: str, dst: object) -> None:
        interrupts._handler(signal.SIGINT, None)  # the second comes before the sidecar's rename
        replace(src, dst)  # type: ignore[arg-type]
        calls.append(str(dst))

    monkeypatch.setattr(files.os, "replace", signal_then_replace)
    try:
        with pytest.raises(_Exited):
            files.write_files([(tmp_path / "b.csv", lambda fh: fh.write("new\n")),
                               (tmp_path / "b.json", lambda fh: fh.write("{}\n"))])
    finally:
        interrupts.clear()
    assert exits == [(130, ["b.csv", "b.json"])] and len(calls) == 2


_SMALL_CHART = ["chart", "--st-min", "4", "--st-max", "5", "--curves", "Q_fold", "--workers", "1"]


def _signal_in_twist_paths(monkeypatch: pytest.MonkeyPatch, counting_only: bool) -> None:
    """SIGINT arrives inside a twist path: the first one the chart's counts for --figure
    trace (counting_only), or the first seed path of the chart itself."""
    from valrod.studies import chart as charts
    from valrod.studies import loading

    path, counts = loading.twist_path, charts.stable_counts

    def stopped(*args: object, **kwargs: object) -> object:
        interrupts.request(signal.SIGINT)
        return path(*args, **kwargs)

    def counting(*args: object, **kwargs: object) -> object:
        monkeypatch.setattr(loading, "twist_path", stopped)
        return counts(*args, **kwargs)

    if counting_only:
        monkeypatch.setattr(charts, "stable_counts", counting)
    else:
        monkeypatch.setattr(loading, "twist_path", stopped)


def _chart_main(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[object, str, str]:
    from valrod import cli

    try:
        with pytest.raises(SystemExit) as ex:
            cli.main(args)
    finally:
        interrupts.clear()
    out, err = capsys.readouterr()
    return ex.value.code, out, err


@pytest.mark.parametrize("with_out", [False, True])
def test_chart_interrupted_while_counting_for_the_figure_keeps_the_chart(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        with_out: bool) -> None:
    """Issue 32 item 12: a signal in the counts for --figure, after the whole chart was
    computed, said "before any point was computed; nothing was written" and dropped the
    chart. Now the chart is printed (and written with --out), the line says where it stopped."""
    _signal_in_twist_paths(monkeypatch, counting_only=True)
    figure = tmp_path / "f.png"
    out_args = ["--out", str(tmp_path / "c.csv")] if with_out else []
    code, out, err = _chart_main([*_SMALL_CHART, "--json", "--figure", str(figure), "--count-at", "4.5",
                                  *out_args], capsys)
    assert code == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "counting the stable equilibria" in lines[0] and "kept 2 curves" in lines[0]
    assert "no figure drawn" in lines[0] and not figure.exists()
    curves = json.loads(out)["curves"]
    assert len(curves) == 2 and all(c["complete"] and len(c["points"]) > 5 for c in curves)
    if with_out:
        side = json.loads((tmp_path / "c.json").read_text())
        assert "interrupted" not in side and len(side["files"]) == 2  # the chart there is whole
        assert f"written beside {tmp_path / 'c.csv'}" in lines[0]


def test_chart_interrupted_on_its_seed_path_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Before any point of a curve: the line names the seed path that was being traced
    (not "before any point was computed"), and no file is written."""
    _signal_in_twist_paths(monkeypatch, counting_only=False)
    code, out, err = _chart_main([*_SMALL_CHART, "--out", str(tmp_path / "c.csv")], capsys)
    assert code == 130 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "twist path at st = 4.5 that seeds the curves" in lines[0], err
    assert "nothing was written" in lines[0] and list(tmp_path.iterdir()) == []
