"""A --dask-local sweep ends quietly (issue 32, item 11): a hang-up (or Ctrl-C, SIGTERM) of
its process group prints no resource_tracker or KeyboardInterrupt tracebacks and stops the
workers at once, a worker's heartbeat cut off by the shutdown is not logged as an ERROR,
and distributed's real warnings are still printed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")

pytest.importorskip("distributed")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _noise(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "Traceback" in ln or "ERROR" in ln or "Error" in ln]


def _python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True,
                          text=True, env=_env(), timeout=300)


def test_dask_local_sweep_prints_no_traceback_and_no_error(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "valrod.cli", "sweep", "solve", "--st", "2", "--phi", "0:1:0.5",
                        "--out", str(tmp_path / "sw"), "--dask-local", "2", "--json"], capture_output=True,
                       text=True, env=_env(), timeout=300)
    assert p.returncode == 0, p.stderr
    assert _noise(p.stderr) == [] and len(p.stderr.splitlines()) == 1, p.stderr  # the plan line only


# The workers heartbeat every 2 ms (distributed's own heartbeat, on its own periodic
# callback, stopped by Worker.close like the usual one), so that one is in flight when the
# cluster shuts down: without valrod's filter it logs "Failed to communicate with scheduler
# during heartbeat" at ERROR with two chained tracebacks.
HEARTBEATS = """
    import sys
    from pathlib import Path
    from valrod import cli
    from valrod.studies import sweeps

    def frequent(dask_worker):
        from tornado.ioloop import PeriodicCallback
        pc = PeriodicCallback(dask_worker.heartbeat, 2)
        dask_worker.periodic_callbacks["test-heartbeat"] = pc
        dask_worker.loop.add_callback(pc.start)

    if __name__ == "__main__":
        with cli._where("sweep solve", None, None, None, 2, 5.0) as (client, _):
            client.run(frequent)
            plan = sweeps.plan("solve", {"st": [2.0], "phi": [0.0, 0.5, 1.0]}, Path(sys.argv[1]))
            res = sweeps.run(plan, executor=client, progress=False)
        print("ran", res.ran, file=sys.stderr)
"""


def test_heartbeats_cut_off_by_the_shutdown_are_not_errors(tmp_path: Path) -> None:
    for trial in range(2):
        p = _python(HEARTBEATS, str(tmp_path / f"sw{trial}"))
        assert p.returncode == 0 and "ran 3" in p.stderr, p.stderr
        assert _noise(p.stderr) == [], p.stderr


def test_a_real_warning_of_a_dask_worker_is_printed(tmp_path: Path) -> None:
    p = _python("""
        import logging
        from valrod import cli

        def warn():
            logging.getLogger("distributed.worker").warning("valrod-test: memory use is high")

        if __name__ == "__main__":
            with cli._where("sweep solve", None, None, None, 1, 5.0) as (client, _):
                client.run(warn)
    """)
    assert p.returncode == 0, p.stderr
    assert "valrod-test: memory use is high" in p.stderr and _noise(p.stderr) == [], p.stderr


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _signal_group(args: list[str], sig: int, ready: str, delay: float, cases: Path | None = None
                  ) -> tuple[int, str, float, int]:
    """Start valrod in a process group of its own, send ``sig`` to the whole group (as a
    terminal does) ``delay`` s after stderr shows ``ready`` (and, with ``cases``, a case
    file is there): (exit code, stderr, seconds from the signal to the exit, the group id)."""
    proc = subprocess.Popen([sys.executable, "-m", "valrod.cli", *args], env=_env(), text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    assert proc.stderr is not None
    first = proc.stderr.readline()
    assert ready in first, first
    deadline = time.monotonic() + 120
    while cases is not None and not any(cases.glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(delay)
    os.killpg(proc.pid, sig)
    t0 = time.monotonic()
    rest = proc.stderr.read()
    proc.wait(timeout=120)
    return proc.returncode, first + rest, time.monotonic() - t0, proc.pid


def _assert_quiet_stop(code: int, stderr: str, pgid: int, sig: int) -> None:
    assert code == 128 + sig, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert _noise(stderr) == [] and "resource_tracker" not in stderr and "WARNING" not in stderr, stderr
    assert len(lines) == 2 and f"interrupted by {signal.Signals(sig).name}" in lines[1], stderr
    deadline = time.monotonic() + 10
    while _group_alive(pgid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(pgid)  # no worker, nanny or resource tracker left behind


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_to_the_process_group_of_a_dask_local_sweep(tmp_path: Path, sig: int) -> None:
    """SIGHUP (a closed terminal), SIGINT (Ctrl-C) or SIGTERM to every process of the group:
    valrod, the cluster's workers and multiprocessing's resource tracker."""
    out = tmp_path / "sw"
    args = ["sweep", "solve", "--st", "3", "--phi", "0:3:0.1", "--out", str(out), "--dask-local", "2"]
    code, stderr, _, pgid = _signal_group(args, sig, "running 31", 0.0, out / "cases")
    _assert_quiet_stop(code, stderr, pgid, sig)
    cases = list((out / "cases").iterdir())
    assert 0 < len(cases) < 31  # stopped in the middle, the finished cases kept


def test_a_stop_signal_during_long_cases_stops_the_workers_at_once(tmp_path: Path) -> None:
    """Cases of a minute each (charts): the workers are given half a second, then killed, as
    a local pool is terminated; the stop takes about a second, not the nannies' 4 s."""
    args = ["sweep", "chart", "--alpha", "1", "2", "--out", str(tmp_path / "sw"), "--dask-local", "2"]
    code, stderr, seconds, pgid = _signal_group(args, signal.SIGINT, "running 2", 2.0)
    _assert_quiet_stop(code, stderr, pgid, signal.SIGINT)
    assert seconds < 3.0, stderr
