"""``valrod switch``: the other branch at a branch point of a path written by --out."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from valrod.cli.branches import report_branch
from valrod.cli.common import (
    EXIT_FAILED,
    EXIT_USAGE,
    FORCE_HELP,
    JSON_HELP,
    OUT_HELP,
    RADIUS_HELP,
    SHAPES_HELP,
    branch_out,
    check_shapes_dir,
    fail_usage,
    plural,
)
from valrod.cli.params import REAL, Command, Count
from valrod.cli.tables import STUDY_TITLES, branch_summary, fixed, format_table, inputs_text


@click.command(cls=Command)
@click.argument("branch_file", type=str)
@click.option("--row", type=Count(-(10**9), 10**9), default=None,
              help="Row of the branch point in BRANCH_FILE, from 0 (the 'row' column of the "
                   "special-point table) [default: the first branch point].")
@click.option("--direction", type=click.Choice(["1", "-1"]), default="1",
              help="Which way to leave the branch point on the new branch: 1 = with Q increasing "
                   "(or the control increasing, where Q does not move), -1 = the other way.")
@click.option("--out", type=str, default=None, metavar="PATH", help=OUT_HELP)
@click.option("--json", "as_json", is_flag=True, help=JSON_HELP)
@click.option("--radius", type=REAL, default=None, help=RADIUS_HELP + " The first contact on the new "
              "branch is the special point 'contact'; the rows beyond it are marked penetrating.")
@click.option("--shapes", type=str, default=None, metavar="DIR", help=SHAPES_HELP)
@click.option("--force", is_flag=True, help=FORCE_HELP)
def switch(branch_file: str, row: int | None, direction: str, out: str | None, as_json: bool,
           radius: float | None, shapes: str | None, force: bool) -> int:
    """Follow the other branch at a branch point of a path written by --out.

    BRANCH_FILE is the CSV of a path (its .json sidecar beside it), e.g. the one of
    'valrod slacken --phi 0 --out sl.csv', whose branch point at st = 3 is the paper's B1."""
    out = branch_out("switch", out, force)
    import time

    from valrod.paths.branch import Branch
    from valrod.studies import branch_from_point

    check_shapes_dir("switch", shapes)
    t0 = time.perf_counter()
    try:
        br = Branch.read_csv(_branch_file(branch_file))
        rows = [sp.index for sp in br.special_points if sp.kind == "branch_point"]
        where = f"branch points at rows {', '.join(map(str, rows))}" if rows else "it has no branch point"
        if row is None:
            if not rows:
                raise ValueError(f"{branch_file} has no branch point")
            row = rows[0]
        elif not 0 <= row < len(br):
            raise ValueError(f"--row {row} is out of range: {branch_file} has rows 0..{len(br) - 1}"
                             f" ({where})")
        elif row not in rows:
            raise ValueError(f"--row {row} of {branch_file} is not a branch point (it is "
                             f"{br['special'][row] or 'a regular point'}); {where}")
        new = branch_from_point(br, row, int(direction), topology=out is not None, radius=radius,
                                thickness=out is not None)
    except ValueError as exc:
        fail_usage("switch", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod switch: {exc}", err=True)
        return EXIT_FAILED
    source = next(sp for sp in br.special_points if sp.index == row and sp.kind == "branch_point")
    return report_branch(new, out, as_json, time.perf_counter() - t0,
                         lambda b: _switch_summary(b, br, branch_file, source, int(direction)), shapes,
                         force)


def _branch_file(name: str) -> str:
    """The BRANCH_FILE argument of switch, or ValueError (one line) for a directory."""
    if not name.strip():
        raise ValueError("BRANCH_FILE is empty: name the CSV of a path written by --out")
    p = Path(name)
    if p.is_dir():
        inside = p / "branch.csv"
        hint = f" (it holds {inside}: give that)" if inside.is_file() else ""
        raise ValueError(f"{name} is a directory, not a branch CSV{hint}")
    return name


def _switch_summary(new: Any, old: Any, name: str, bp: Any, direction: int) -> str:
    """Where the switch happened (a table), then the new branch's special points."""
    study = old.meta.get("study", "path")
    rows = [["from", f"{name}: {STUDY_TITLES.get(study, study)} "
                     f"({inputs_text(old.meta.get('inputs', {}))})"],
            ["at row", f"{bp.index}: the branch point at st = {bp.st:.6f}, phi = {fixed(bp.phi, 8)} rad "
                       f"(Q L/EI = {fixed(bp.Q, 10)}, T L^2/EI = {fixed(bp.T, 8)})"],
            ["direction", f"{direction:+d}: " + ("Q increasing (or the control, where Q does not move)"
                                                if direction > 0 else "Q decreasing (or the control)")],
            ["followed in", f"{new.parameter}, from {new[new.parameter][0]:g} to "
                            f"{new[new.parameter][-1]:g}"]]
    lines = ["switched branch", *format_table(["", ""], rows, left=(0, 1))[1:]]
    title = (f"switched branch: {plural(len(new.special_points), 'special point')} "
             "(the first row is the branch point it leaves)")
    return "\n".join(lines + [branch_summary(new, title=title)])
