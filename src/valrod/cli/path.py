"""``valrod path``: the path of equilibria of a problem file's rod in one of its numbers."""

from __future__ import annotations

import math

import click

from valrod.cli.common import EXIT_FAILED, EXIT_OK, fail_usage, write_error
from valrod.cli.params import ANGLE, Command, Count
from valrod.cli.problems import SET_HELP, describe_path, load_problem, write_path


@click.command(cls=Command)
@click.option("--problem", "problem_path", required=True, metavar="FILE",
              help="The problem file (TOML: [rod], [start], [end]; docs/problems.md, examples/).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help=SET_HELP + " [default: the file's values].")
@click.option("--control", required=True, metavar="KEY",
              help="The number continued, by its dotted key (rod.weight, end.force[2], start.twist).")
@click.option("--to", "target", type=ANGLE, required=True,
              help="The value of the control where the path ends (a number; angles may be written 4pi).")
@click.option("--switch", is_flag=True,
              help="At the first branch point, go on along the other branch (the buckled one).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--out", "out_path", default=None, metavar="FILE",
              help="Write the path's rows to FILE: JSON if it ends in .json, else CSV (a directory or a "
                   "path ending in / gets path.csv); checked before computing, written whole or not at "
                   "all; a file valrod did not write is kept unless --force [default: not written].")
@click.option("--force", is_flag=True, help="Replace an --out file that valrod did not write.")
@click.option("--max-points", type=Count(2, 1_000_000), default=2000, help="Points at most (a count).")
@click.option("--step", type=float, default=0.1,
              help="Largest continuation step (scaled arclength, dimensionless).")
@click.option("--segments", type=Count(1, 256), default=8, help="Shooting segments (a count).")
def path(problem_path: str, settings: tuple[str, ...], control: str, target: float, switch: bool,
         as_json: bool, out_path: str | None, force: bool, max_points: int, step: float,
         segments: int) -> int:
    """The path of equilibria of a problem file's rod in one of its numbers, from the state at
    the file's values to --to: every row with its stability, folds and branch points located,
    and for a rod with a radius (rod.radius) its first self-contact. With --json or --out every
    row has its twist, writhe, link and thickness too."""
    from valrod.io import output
    from valrod.studies.rod_rows import path_dict
    from valrod.studies.rod_study import follow

    problem = load_problem("path", problem_path, settings)
    if control not in problem.values():
        fail_usage("path", f"--control {control}: no such number in {problem_path}; its keys are "
                           f"{', '.join(problem.values())}")
    if control == "rod.radius":
        fail_usage("path", "--control rod.radius: the radius does not change the equilibrium (it says only "
                           "where the rod touches itself); continue another number")
    if not math.isfinite(target):
        fail_usage("path", f"--to must be a finite number, got {target}")
    from valrod.rod.layout import positive

    if positive(control) and not target > 0.0:
        fail_usage("path", f"--to {target:g}: {control} must stay positive")
    try:
        problem.with_value(control, target)
    except ValueError as exc:
        fail_usage("path", f"--to {target:g}: {exc}")
    if target == problem.value(control):
        fail_usage("path", f"--to {target:g} is the file's own {control}: nothing to follow (give another "
                           "value, or --set the start)")
    if not (math.isfinite(step) and step > 0):
        fail_usage("path", f"--step must be a positive number, got {step}")
    out_path = _checked_out(out_path, force)
    try:
        result = follow(problem, control, target, segments=segments, switch=switch, max_points=max_points,
                        step=step)
    except ValueError as exc:
        fail_usage("path", f"{problem_path}: {exc}")
    doc = path_dict(result, problem_path, target, shape=as_json or out_path is not None)
    if out_path is not None:
        try:
            write_path(out_path, doc)
        except OSError as exc:
            click.echo(f"valrod path: error: {write_error(exc, out_path)}", err=True)
            return EXIT_FAILED
    click.echo(output.to_json(doc) if as_json else describe_path(doc))
    if result.stop.kind.value == "interrupted":
        kept = f"; its {len(result.rows)} rows are in {out_path}" if out_path else ""
        click.echo(f"valrod path: {result.stop.message}: the path is not complete{kept}", err=True)
        return 128 + int(result.signal or 2)
    return EXIT_OK if result.rows and result.stop.kind.complete else EXIT_FAILED




def _checked_out(out_path: str | None, force: bool) -> str | None:
    """--out by valrod's file rules, before computing (one line and exit 2 if it breaks one)."""
    if out_path is None:
        return None
    from valrod.io.files import check_file_output, check_replaceable

    try:
        target = check_file_output(out_path, "path.csv")
        check_replaceable([target], force)
    except ValueError as exc:
        fail_usage("path", f"--out: {exc}")
    return str(target)
