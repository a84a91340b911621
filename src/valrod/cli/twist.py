"""``valrod twist``: the slackening-twist path, the planar buckled rod twisted at fixed st."""

from __future__ import annotations

import click

from valrod.cli.branches import run_branch_study
from valrod.cli.common import (
    ALPHA_HELP,
    ST_HELP,
    branch_out,
    continuation_options,
)
from valrod.cli.params import ANGLE, REAL, Command
from valrod.cli.path_options import branch_outputs, contact_options


@click.command(cls=Command)
@click.option("--st", type=REAL, required=True, help=ST_HELP.replace(">= 1", "> 1"))
@click.option("--alpha", type=REAL, default=1.0, help=ALPHA_HELP)
@click.option("--phi-min", type=ANGLE, default=None,
              help="Stop the phi < 0 direction when it reaches this twist, in rad (2pi etc. accepted) "
                   "[default: where the path returns to the planar state, point D].")
@click.option("--phi-max", type=ANGLE, default=None,
              help="Stop the phi > 0 direction when it reaches this twist, in rad (2pi etc. accepted) "
                   "[default: where the path returns to the planar state, point D].")
@click.option("--phi-limit", type=ANGLE, default=None,
              help="Safety cap on |phi| in rad; reaching it is an incomplete path "
                   "[default: 8 pi + 16 st/(st - 1)].")
@branch_outputs
@click.option("--control", type=click.Choice(["angle", "torque"]), default="angle",
              help="How the sleeve's rotation is imposed when the rows are classified: the angle phi "
                   "(the paper's), or a dead torque Q (stability then changes at the torque extrema, "
                   "not at the phi-folds; docs/controls.md).")
@contact_options("Each direction's")
def twist(st: float, alpha: float, phi_min: float | None, phi_max: float | None, phi_limit: float | None,
          out: str | None, as_json: bool, max_points: int, step: float, control: str,
          radius: float | None, contact: bool, shapes: str | None, force: bool) -> int:
    """Slackening-twist path: twist the planar buckled rod at fixed st, both directions.

    Prints the special points of each half (phi > 0 and phi < 0), in the order the twist
    reaches them, with their stability."""
    out = branch_out("twist", out, force)
    from valrod.studies import twist_path

    # Tw, Wr, Lk of every row are columns of the branch file only: computed when written
    return run_branch_study("twist", f"twist st={st:g}", lambda update: twist_path(
        st, alpha, phi_min, phi_max, phi_limit=phi_limit,
        options=continuation_options(max_points, step), progress=update,
        topology=out is not None, control=control, radius=radius, thickness=out is not None,
        contact=contact), out, as_json, shapes=shapes, force=force)
