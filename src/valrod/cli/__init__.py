"""Command-line interface: ``valrod solve``, and the studies built on it.

Only the library is called from here; heavy modules are imported inside commands so
that ``valrod --help`` stays fast. Errors are one line on stderr: exit code 2 for bad
input, 1 for a computation that did not converge.

One module a command (``solve``, ``twist``, ``slacken``, ``switch``, ``clamped``, ``critical``,
``chart``, ``reproduce``, ``sweep``), each registered on the group ``main`` here; below them the
pieces they share: ``params`` (parameter types, the command class), ``common`` (exit codes, the
error line, help texts, output checks, the progress bar), ``tables``, ``branches`` (the path
commands' run and report), ``workers`` (where tasks run), ``group`` (the group's one-line errors).
Command modules import those, never each other.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import click

from valrod._lazy import lazy_submodules
from valrod.cli import chart, clamped, critical, slacken, solve, switch, twist
from valrod.cli.chart import CHART_CURVES, chart_tables
from valrod.cli.common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, fail_usage, plural, progress_bar
from valrod.cli.critical import critical_tables
from valrod.cli.group import OneLineErrors, start_numba_without_blas_probe
from valrod.cli.params import ANGLE, REAL, Angle, Command, Count, Real, is_sweep_value, spread_values
from valrod.cli.tables import (
    STABILITY_WORDS,
    STATUS_WORDS,
    format_table,
    inputs_text,
    legend,
    path_halves,
    special_points_table,
    stability_word,
)
from valrod.cli.workers import CONNECT_TIMEOUT, where, where_options
from valrod.io.numbers import parse_angle, parse_real

__all__ = ["main", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "parse_real", "parse_angle", "Real",
           "Count", "REAL", "Angle", "ANGLE", "Command", "spread_values", "plural", "format_table",
           "legend", "stability_word", "path_halves", "special_points_table", "STABILITY_WORDS",
           "STATUS_WORDS", "CONNECT_TIMEOUT", "CHART_CURVES", "chart_tables", "critical_tables",
           "FIGURES", "SWEEP_TASKS"]


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"],
                                                  "show_default": True})
@click.version_option(package_name="valrod", prog_name="valrod")
def main() -> None:
    """Equilibria of the variable-arc-length (VAL) elastica: a rod clamped at one end,
    sliding through a sleeve that twists it at the other.

    Scaled quantities throughout (span L, bending stiffness EI): st = s_t/L, twist
    angle phi in radians, torque Q = M1 L/EI, axial force T = F1 L^2/EI (tension > 0).
    An option's value follows it (--st 2); only critical --st and reproduce --only take
    several (--st 1.2 2 3), and flags such as --json take none. 'valrod COMMAND --help'
    lists a command's options with their units and defaults.
    """
    start_numba_without_blas_probe()  # every command computes: numba loads without scipy


main.add_command(solve.solve)
main.add_command(twist.twist)
main.add_command(slacken.slacken)
main.add_command(switch.switch)
main.add_command(clamped.clamped)
main.add_command(critical.critical)
main.add_command(chart.chart)


# the names of valrod.paper.reproduce.figures(), listed here so that --help needs no numerics
# (tests/test_cli.py checks that the two lists agree)
FIGURES = ("fig1", "fig4a", "fig4b", "fig5", "fig6a", "fig6b", "fig7", "fig8", "fig9", "fig10", "table2",
           "chart")


@main.command(many=("--only",))
@click.option("--out", type=click.Path(file_okay=False), default="reproduce", metavar="DIR",
              help="Directory for figures, data and report (created if missing).")
@click.option("--only", multiple=True, type=click.Choice(FIGURES), metavar="FIGURE...",
              help=f"Only these figures, one or more: --only fig4a fig8 (also repeatable); choose "
                   f"from {', '.join(FIGURES)} [default: all].")
@click.option("--force", is_flag=True,
              help="Write into a directory that holds files valrod reproduce did not write.")
@where_options
def reproduce(out: str, only: tuple[str, ...], workers: int | None, jobs: int | None, scheduler: str | None,
              dask_local: int | None, connect_timeout: float, force: bool) -> int:
    """Recompute the paper's table and figures (PNG, SVG, CSV data, report.md/html)."""
    import time

    from valrod.paper import reproduce as rep

    t0 = time.perf_counter()
    figs = rep.figures()
    only = tuple(dict.fromkeys(only))  # a figure named twice is drawn once
    bad = [f for f in only if f not in figs]
    if bad:
        fail_usage("reproduce", f"unknown figure {bad[0]!r}; choose from {', '.join(figs)}")
    needed = {n for f in (only or figs) for n in figs[f].needs}
    bar = progress_bar(total=len(needed), desc="reproduce", unit=" datasets")

    def advance(name: str) -> None:
        bar.update(1)
        bar.set_postfix_str(name)

    from valrod.interrupts import Interrupted

    try:
        rep.check_output_dir(Path(out), force)
    except ValueError as exc:
        bar.close()
        fail_usage("reproduce", str(exc))
    try:
        with where("reproduce", workers, jobs, scheduler, dask_local, connect_timeout) as (executor, n):
            res = rep.run(out, only=list(only) or None, jobs=n, progress=advance, force=force,
                          executor=executor)
    except ValueError as exc:
        bar.close()
        fail_usage("reproduce", str(exc))
        return EXIT_USAGE
    except OSError as exc:  # a file could not be written (the message names it)
        bar.close()
        click.echo(f"valrod reproduce: {exc}", err=True)
        return EXIT_FAILED
    except Interrupted as exc:
        bar.close()
        kept = exc.partial or []
        click.echo(f"valrod reproduce: {exc}; kept the {len(kept)} of {plural(len(needed), 'dataset')} "
                   f"that finished in {out}/data, no figures drawn", err=True)
        return exc.exit_code
    except (RuntimeError, StopIteration) as exc:
        bar.close()
        click.echo(f"valrod reproduce: {exc}", err=True)
        return EXIT_FAILED
    bar.close()
    n_fig = sum(1 for p in res.files if p.suffix == ".png")
    click.echo(f"reproduced {', '.join(res.figures)}: {plural(n_fig, 'figure')}, "
               f"{plural(len(res.files), 'file')} in {res.out}/ "
               f"(data in {res.out / 'data'}, report {res.out / 'report.html'}) "
               f"in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


SWEEP_TASKS = ("critical", "twist", "slacken", "solve", "chart")  # studies.tasks.CLI_TASKS, not imported


class _SweepGroup(click.Group):
    """The sweep subcommands, built from valrod.studies.tasks only when one is asked for (the
    registry's import is ~10 ms that no other command needs)."""

    command_class = Command

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(SWEEP_TASKS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in SWEEP_TASKS:
            return None
        if cmd_name not in self.commands:
            self.add_command(_sweep_command(cmd_name))
        return self.commands[cmd_name]


@main.group(cls=_SweepGroup)
def sweep() -> None:
    """Run a study for every point of a grid of inputs, one result file per case, resumable.

    'valrod sweep critical --st 1.2:3:0.2 --alpha 0.5 1 2 --out DIR': every option takes one
    or more values, and ranges START:STOP:STEP (STOP included); the cases are the product of
    the values. Each case's result is written to DIR/cases as soon as it finishes, and
    DIR/results.csv at the end; running the same command again runs only the cases without
    a result (--retry-failed also those that failed). Read the results in Python with
    valrod.sweep.load(DIR) (a pandas DataFrame).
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
    params += [
        click.Option(["--out"], type=str, required=True, metavar="DIR",
                     help="Directory of the sweep: DIR/cases (one file per case), DIR/results.csv; "
                          "created if missing; a directory of an earlier run of this task resumes it."),
        click.Option(["--json", "as_json"], is_flag=True,
                     help="Print one JSON object (cases, done_before, ran, failed, out, ...) and no "
                          "progress bar."),
        click.Option(["--retry-failed"], is_flag=True,
                     help="Run again the cases whose earlier run failed (they are kept otherwise)."),
    ]

    def run(out: str, as_json: bool, retry_failed: bool, workers: int | None, jobs: int | None,
            scheduler: str | None, dask_local: int | None, connect_timeout: float, **axes: Any) -> int:
        return _run_sweep(name, opts, out, as_json, retry_failed, workers, jobs, scheduler, dask_local,
                          connect_timeout, axes)

    cmd = Command(name, params=params, callback=run, help=f"Sweep {task.summary}.",
                  short_help=task.summary, many=tuple(opts.values()), is_value=is_sweep_value)
    where_options(cmd)
    return cmd


def _run_sweep(name: str, opts: dict[str, str], out: str, as_json: bool, retry_failed: bool,
               workers: int | None, jobs: int | None, scheduler: str | None, dask_local: int | None,
               connect_timeout: float, axes: dict[str, tuple[str, ...]]) -> int:
    from valrod.io import output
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
        click.echo(f"valrod {command}: {res.incomplete} of {plural(res.cases, 'case')} did not complete "
                   "(complete = False in results.csv; the reason or stop column says why)", err=True)
        return EXIT_FAILED
    return EXIT_OK


# names that tests and earlier code import from valrod.cli
_describe = solve.describe
_where = where

# python -m valrod.cli runs __main__; named here like every subpackage's modules
__getattr__ = lazy_submodules(__name__, ("__main__",))
