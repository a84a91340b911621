"""Where a command's tasks run: --workers (local processes), --scheduler (a Dask cluster),
--dask-local (a Dask LocalCluster started for the command), checked as one error line."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Any

import click

from valrod.cli.common import fail_usage
from valrod.cli.params import REAL, Count

CONNECT_TIMEOUT = 5.0  # seconds to reach a Dask scheduler before --scheduler is bad input


def where_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """--workers N | --scheduler ADDRESS | --dask-local N (and the older --jobs N, hidden):
    where the command's tasks run (valrod.studies.runner)."""
    options = [
        click.option("--workers", type=Count(1, 1024), default=None,
                     help="Local worker processes (a count) [default: the number of cores]."),
        click.option("--jobs", type=Count(1, 1024), default=None,
                     help="The older name of --workers: local worker processes (a count) [default: the "
                          "number of cores]."),
        click.option("--scheduler", type=str, default=None, metavar="ADDRESS",
                     help="Run on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT); "
                          "needs valrod[dask] here and on the workers [default: none, local workers]."),
        click.option("--dask-local", type=Count(1, 1024), default=None, metavar="N",
                     help="Run on a Dask LocalCluster of N worker processes (a count) started for this "
                          "command [default: none, local workers]."),
        click.option("--connect-timeout", type=REAL, default=CONNECT_TIMEOUT,
                     help="Seconds to wait for the --scheduler before giving up (exit 2)."),
    ]
    # a function's decorators apply bottom-up; a Command takes its parameters in order
    for opt in options if isinstance(f, click.Command) else reversed(options):
        f = opt(f)
    return f


@contextlib.contextmanager
def where(command: str, workers: int | None, jobs: int | None, scheduler: str | None,
          dask_local: int | None, timeout: float) -> Any:
    """(executor or None, workers) for valrod.studies.runner.run; bad or exclusive choices and an
    unreachable scheduler are one error line and exit 2. Closes what it started."""
    given = [name for name, v in (("--workers", workers), ("--jobs", jobs), ("--scheduler", scheduler),
                                  ("--dask-local", dask_local)) if v is not None]
    if workers is not None and jobs is not None:
        fail_usage(command, "--jobs is the older name of --workers: give one of them")
    if len(given) > 1:
        fail_usage(command, f"{given[0]} and {given[1]} exclude each other: choose local workers, "
                            "a Dask scheduler or a local Dask cluster")
    if not (math.isfinite(timeout) and timeout > 0):
        fail_usage(command, f"--connect-timeout must be a positive number of seconds, got {timeout:g}")
    from valrod.studies import runner

    if scheduler is not None:
        if not scheduler.strip():
            fail_usage(command, "--scheduler: the address is empty (write tcp://HOST:PORT)")
        try:
            client = runner.connect(scheduler, timeout)
        except ValueError as exc:
            fail_usage(command, f"--scheduler: {exc}")
        try:
            yield client, None
        finally:
            with contextlib.suppress(Exception):
                client.close()
    elif dask_local is not None:
        try:
            client, cluster = runner.local_cluster(dask_local)
        except ValueError as exc:
            fail_usage(command, f"--dask-local: {exc}")
        try:
            yield client, None
        finally:
            runner.close_cluster(client, cluster)
    else:
        yield None, workers if workers is not None else jobs
