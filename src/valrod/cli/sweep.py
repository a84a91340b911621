"""``valrod sweep TASK``: a study for every point of a grid of inputs, one result file per case,
resumable; the subcommands are built from valrod.studies.tasks when asked for."""

from __future__ import annotations

import os
from collections.abc import Collection
from typing import Any

import click

from valrod.cli.common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, fail_usage, plural
from valrod.cli.params import ANGLE, Command, Count, is_sweep_value
from valrod.cli.problems import SET_HELP, load_problem
from valrod.cli.tables import inputs_text
from valrod.cli.workers import where, where_options

SWEEP_TASKS = ("critical", "twist", "slacken", "solve", "chart")  # studies.tasks.CLI_TASKS, not imported
PROBLEM = "problem"  # studies.tasks.PROBLEM: the numbers of a problem file (its own options)


class _SweepGroup(click.Group):
    """The sweep subcommands, built from valrod.studies.tasks only when one is asked for (the
    registry's import is ~10 ms that no other command needs)."""

    command_class = Command

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [*SWEEP_TASKS, PROBLEM]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in (*SWEEP_TASKS, PROBLEM):
            return None
        if cmd_name not in self.commands:
            self.add_command(_problem_command() if cmd_name == PROBLEM else _sweep_command(cmd_name))
        return self.commands[cmd_name]


@click.group(cls=_SweepGroup)
def sweep() -> None:
    """Run a study for every point of a grid of inputs, one result file per case, resumable.

    'valrod sweep critical --st 1.2:3:0.2 --alpha 0.5 1 2 --out DIR': every option takes one
    or more values, and ranges START:STOP:STEP (STOP included); the cases are the product of
    the values. Each case's result is written to DIR/cases as soon as it finishes, and
    DIR/results.csv at the end; running the same command again runs only the cases without
    a result (--retry-failed also those that failed). Read the results in Python with
    valrod.sweep.load(DIR) (a pandas DataFrame).

    'valrod sweep problem --problem FILE --vary rod.weight=0:5:1 --out DIR' sweeps any numbers
    of a problem file (docs/sweeps.md); with --control KEY --to VALUE it follows a path from
    every case (a critical curve: the first branch point, fold or contact per case).
    """


def _sweep_command(name: str) -> click.Command:
    from valrod.studies.tasks import TASKS

    task = TASKS[name]
    opts = {inp.name: "--" + inp.name.replace("_", "-") for inp in task.inputs}
    params: list[click.Parameter] = []
    for inp in task.inputs:
        kind = {"real": "numbers", "angle": "angles in rad (4pi, pi/2 allowed)", "count": "whole numbers"}
        default = ("required" if inp.required else "default: none" if inp.default is None
                   else f"default: {inp.default:g}")
        params.append(click.Option([opts[inp.name]], multiple=True, type=str, metavar="VALUE...",
                                   help=f"{inp.help} One or more {kind[inp.kind]} or ranges "
                                        f"START:STOP:STEP [{default}]."))
    params += _run_options()

    def run(out: str, as_json: bool, retry_failed: bool, workers: int | None, jobs: int | None,
            scheduler: str | None, dask_local: int | None, connect_timeout: float, **axes: Any) -> int:
        return _run_sweep(name, opts, out, as_json, retry_failed, workers, jobs, scheduler, dask_local,
                          connect_timeout, axes)

    cmd = Command(name, params=params, callback=run, help=f"Sweep {task.summary}.",
                  short_help=task.summary, many=tuple(opts.values()), is_value=is_sweep_value)
    where_options(cmd)
    return cmd


def _problem_command() -> click.Command:
    """``valrod sweep problem``: the problem file solved at every point of a grid of its numbers."""
    params: list[click.Parameter] = [
        click.Option(["--problem", "problem_path"], type=str, required=True, metavar="FILE",
                     help="The problem file (TOML: [rod], [start], [end]; docs/problems.md, examples/)."),
        click.Option(["--vary"], multiple=True, required=True, metavar="KEY=VALUES",
                     help="A number of the file by its dotted key and its values: one or more numbers "
                          "(comma- or space-separated; angles may be written 4pi, pi/2) or ranges "
                          "START:STOP:STEP, e.g. rod.weight=0:5:1 or end.force[1]=-1,-2; repeat for "
                          "several keys (the cases are their product)."),
        click.Option(["--set", "settings"], multiple=True, metavar="KEY=VALUE",
                     help=SET_HELP + " [default: the file's values]."),
        *_path_options(),
        *_run_options(),
    ]

    def run(problem_path: str, vary: tuple[str, ...], settings: tuple[str, ...], out: str, as_json: bool,
            retry_failed: bool, workers: int | None, jobs: int | None, scheduler: str | None,
            dask_local: int | None, connect_timeout: float, **path: Any) -> int:
        from valrod.studies import sweeps
        from valrod.studies.tasks import problem_task

        command = f"sweep {PROBLEM}"
        problem = load_problem(command, problem_path, settings)
        grid = _vary_grid(command, problem_path, problem.values(), vary)
        given = _path_given(command, path)
        try:
            task = problem_task(problem, list(grid), source=problem_path, **given)
            plan = sweeps.plan(task, grid, out, retry_failed)
        except ValueError as exc:
            fail_usage(command, str(exc))
            return EXIT_USAGE
        return _execute(command, plan, as_json, workers, jobs, scheduler, dask_local, connect_timeout)

    cmd = Command(PROBLEM, params=params, callback=run, short_help="any numbers of a problem file",
                  help="Sweep the numbers of a problem file: solve its rod (valrod solve --problem) at "
                       "every point of the product of the --vary values, each case's state (converged, "
                       "residual, stable, stability and every output by key) one row of DIR/results.csv. "
                       "With --control KEY --to VALUE each case follows the path from its state to KEY = "
                       "VALUE instead (valrod path): its row has complete, stop, points, first_branch, "
                       "first_fold, first_contact (KEY's value there), special_points and stable_at_start, "
                       "its rows are in DIR/branches/ (the CSV of valrod path --out).",
                  many=("--vary",), is_value=is_sweep_value)
    where_options(cmd)
    return cmd


def _path_options() -> list[click.Parameter]:
    """--control, --to, --switch, --max-points and --step: a path per case, as ``valrod path``."""
    return [
        click.Option(["--control"], default=None, metavar="KEY",
                     help="Follow a path per case in this number of the file (rod.weight, end.force[2]; "
                          "not a --vary key, not rod.radius) [default: none, each case solved]."),
        click.Option(["--to", "target"], type=ANGLE, default=None, metavar="VALUE",
                     help="The value of the control where each path ends (with --control)."),
        click.Option(["--switch"], is_flag=True,
                     help="At the first branch point, go on along the other branch (with --control)."),
        click.Option(["--max-points"], type=Count(2, 1_000_000), default=None,
                     help="Points of each path at most (with --control) [default: 2000]."),
        click.Option(["--step"], type=float, default=None,
                     help="Largest continuation step of each path (scaled arclength; with --control) "
                          "[default: 0.1]."),
    ]


def _path_given(command: str, path: dict[str, Any]) -> dict[str, Any]:
    """The path options given, as problem_task's keywords (a usage error for one without
    --control, or --control without --to)."""
    given = {"control": path["control"], "to": path["target"], "switch": path["switch"] or None,
             "max_points": path["max_points"], "step": path["step"]}
    given = {k: v for k, v in given.items() if v is not None}
    if given and "control" not in given:
        names = ", ".join("--" + k.replace("_", "-") for k in given)
        fail_usage(command, f"{names}: only with --control KEY (a path per case)")
    if "control" in given and "to" not in given:
        fail_usage(command, f"--control {given['control']}: give --to VALUE, where each path ends")
    return given


def _vary_grid(command: str, path: str, keys: Collection[str], vary: tuple[str, ...]) -> dict[str, list[Any]]:
    """The grid of the --vary options: KEY=VALUES, and values given after it (``--vary rod.weight=1
    2 3``) belong to it; a usage error (one line naming the problem) for a bad key or value."""
    import re

    from valrod.studies import sweeps

    grid: dict[str, list[Any]] = {}
    key: str | None = None
    for item in vary:
        name, sep, text = item.partition("=")
        if sep:
            key = name.strip()
            if key not in keys:
                fail_usage(command, f"{path}: --vary {key}: no such number in {path}; its keys are "
                                    f"{', '.join(keys)}")
            grid.setdefault(key, [])
        elif key is None:
            fail_usage(command, f"{path}: --vary {item}: write KEY=VALUES, e.g. rod.weight=0:5:1")
        else:
            text = item
        parts = [t for t in re.split(r"[,\s]+", text) if t]
        if not parts:
            fail_usage(command, f"{path}: --vary {item}: no values (write e.g. {key}=1,2 or {key}=0:5:1)")
        for part in parts:
            try:
                grid[str(key)] += sweeps.parse_values(part, "number")
            except ValueError as exc:
                fail_usage(command, f"{path}: --vary {key}: {exc}")
    return grid


def _run_options() -> list[click.Parameter]:
    """--out, --json and --retry-failed, which every sweep takes."""
    return [
        click.Option(["--out"], type=str, required=True, metavar="DIR",
                     help="Directory of the sweep: DIR/cases (one file per case), DIR/results.csv; "
                          "created if missing; a directory of an earlier run of this task resumes it."),
        click.Option(["--json", "as_json"], is_flag=True,
                     help="Print one JSON object (cases, done_before, ran, failed, out, ...) and no "
                          "progress bar."),
        click.Option(["--retry-failed"], is_flag=True,
                     help="Run again the cases whose earlier run failed (they are kept otherwise)."),
    ]


def _run_sweep(name: str, opts: dict[str, str], out: str, as_json: bool, retry_failed: bool,
               workers: int | None, jobs: int | None, scheduler: str | None, dask_local: int | None,
               connect_timeout: float, axes: dict[str, tuple[str, ...]]) -> int:
    from valrod.studies import sweeps
    from valrod.studies.tasks import TASKS

    command = f"sweep {name}"
    task = TASKS[name]
    grid: dict[str, list[Any]] = {}
    for inp in task.inputs:
        texts = axes.get(inp.name) or ()
        if not texts:
            if inp.required:
                fail_usage(command, f"{opts[inp.name]} is required: give one or more values or a range "
                                    "START:STOP:STEP")
            continue
        values: list[Any] = []
        for text in texts:
            try:
                values += sweeps.parse_values(text, inp.kind)
            except ValueError as exc:
                fail_usage(command, f"{opts[inp.name]}: {exc}")
        grid[inp.name] = values
    try:
        plan = sweeps.plan(task, grid, out, retry_failed)
    except ValueError as exc:
        fail_usage(command, str(exc))
        return EXIT_USAGE
    return _execute(command, plan, as_json, workers, jobs, scheduler, dask_local, connect_timeout)


def _execute(command: str, plan: Any, as_json: bool, workers: int | None, jobs: int | None,
             scheduler: str | None, dask_local: int | None, connect_timeout: float) -> int:
    """Claim the plan's directory, run its cases where asked, report: the exit code."""
    from valrod.io import output
    from valrod.studies import sweeps

    with where(command, workers, jobs, scheduler, dask_local, connect_timeout) as (executor, n):
        if executor is None and n is None:
            n = os.cpu_count() or 1
        try:  # the directory is this task's, or one line and exit 2 (another sweep claimed it)
            sweeps.claim(plan)
        except ValueError as exc:
            fail_usage(command, str(exc))
        click.echo(f"{command}: {plan.message}", err=True)
        try:
            res = sweeps.run(plan, executor=executor, workers=n, progress=not as_json)
        except (OSError, ValueError) as exc:  # a result file could not be written or read back
            click.echo(f"valrod {command}: error: {exc}", err=True)
            return EXIT_FAILED
    if as_json:
        click.echo(output.to_json(res.to_dict()))
    else:
        click.echo(f"{command}: {plural(res.cases, 'case')} in {res.out}: {res.done_before} done before, "
                   f"{res.ran} run now, {res.failed} failed, in {res.seconds:.1f} s")
        click.echo(f"  results: {res.out / sweeps.RESULTS_CSV} "
                   f"(valrod.sweep.load({str(res.out)!r}) in Python)")
    if res.interrupted is not None:
        import signal

        kept = res.done_before + res.ran
        click.echo(f"valrod {command}: interrupted by {res.interrupted}; the {kept} of "
                   f"{plural(res.cases, 'case')} that finished are kept in {res.out} (run the same command "
                   "again to finish)", err=True)
        return 128 + int(getattr(signal, res.interrupted, signal.SIGINT))
    if res.failed:
        shown = "; ".join(inputs_text(c) + f": {e}" for c, e in res.errors[:3])
        more = f"; {shown}" if shown else ""
        click.echo(f"valrod {command}: {res.failed} of {plural(res.cases, 'case')} failed{more} (errors and "
                   f"tracebacks in {res.out / sweeps.CASES}; --retry-failed runs them again)", err=True)
        return EXIT_FAILED
    if res.incomplete:  # as critical and the path commands: values cut short are not results
        click.echo(f"valrod {command}: {res.incomplete} of {plural(res.cases, 'case')} "
                   f"{plan.task.incomplete}", err=True)
        return EXIT_FAILED
    return EXIT_OK
