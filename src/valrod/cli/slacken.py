"""``valrod slacken``: the twist-slackening path, the nearly straight rod twisted to phi, then
st let grow."""

from __future__ import annotations

import click

from valrod.cli.branches import run_branch_study
from valrod.cli.common import (
    ALPHA_HELP,
    branch_out,
    continuation_options,
)
from valrod.cli.params import ANGLE, REAL, Command
from valrod.cli.path_options import branch_outputs, contact_options


@click.command(cls=Command)
@click.option("--phi", type=ANGLE, required=True,
              help="Twist angle held fixed, in rad; multiples of pi may be written 2pi, pi/2.")
@click.option("--alpha", type=REAL, default=1.0, help=ALPHA_HELP)
@click.option("--st-start", type=REAL, default=1.01,
              help="Nearly straight st (s_t/L) at which the rod is twisted to phi first.")
@click.option("--st-max", type=REAL, default=10.0, help="Largest st (s_t/L): the path stops there.")
@click.option("--st-min", type=REAL, default=1.001,
              help="Stop when the path returns below this st (s_t/L) on the upper branch after a fold.")
@click.option("--max-force", type=REAL, default=600.0,
              help="Stop when the force |F| exceeds this, in units of EI/L^2 (|F| L^2/EI; tight loops).")
@branch_outputs
@click.option("--feed", type=click.Choice(["length", "pull"]), default="length",
              help="How the sleeve's feed is imposed when the rows are classified: the length st, or "
                   "the pull P = F1(1) + W(1) (stability then changes at the extrema of P, not at the "
                   "folds of st; docs/controls.md).")
@contact_options("The")
def slacken(phi: float, alpha: float, st_start: float, st_max: float, st_min: float, max_force: float,
            out: str | None, as_json: bool, max_points: int, step: float, feed: str,
            radius: float | None, contact: bool, shapes: str | None, force: bool) -> int:
    """Twist-slackening path: twist the nearly straight rod to phi, then let st grow."""
    out = branch_out("slacken", out, force)
    from valrod.studies import slacken_path

    return run_branch_study("slacken", f"slacken phi={phi:g}", lambda update: slacken_path(
        phi, alpha, st_start, st_max, st_min=st_min, max_force=max_force,
        options=continuation_options(max_points, step), progress=update,
        topology=out is not None, feed=feed, radius=radius, thickness=out is not None, contact=contact),
        out, as_json, shapes=shapes, force=force)
