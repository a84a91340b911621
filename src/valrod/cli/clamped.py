"""``valrod clamped``: the fixed-length clamped rod with its end shortening controlled, in both
scalings."""

from __future__ import annotations

from typing import Any

import click

from valrod.cli.branches import report_branch
from valrod.cli.common import (
    ALPHA_HELP,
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
from valrod.cli.params import ANGLE, REAL, Command
from valrod.cli.tables import Column, branch_summary, fixed, format_table, inputs_text

_FIXED_COLUMNS: list[Column] = [
    # the fixed-length columns that clamped_rod_path stores with each row
    ("d", lambda br, sp: fixed(br["end_shortening"][sp.index], 6)),
    ("T l^2/EI", lambda br, sp: fixed(br["T_fixed"][sp.index], 8)),
    ("Q l/EI", lambda br, sp: fixed(br["Q_fixed"][sp.index], 10)),
    ("st", lambda br, sp: fixed(sp.st, 6)),
    ("T L^2/EI", lambda br, sp: fixed(sp.T, 8)),
    ("Q L/EI", lambda br, sp: fixed(sp.Q, 10)),
]
_FIXED_SCALING = ("  fixed-length scaling (rod length l): end shortening d = 1 - 1/st, "
                  "T l^2/EI = T L^2/EI st^2, Q l/EI = Q L/EI st;",
                  "  then the same state in VAL scaling (span L, st = l/L)")


def _clamped_summary(br: Any, samples: int = 12) -> str:
    """A sample of the rows and the special points, both scalings, with their headers."""
    idx = sorted({round(i * (len(br) - 1) / max(samples - 1, 1)) for i in range(min(samples, len(br)))})
    rows = [[str(i), fixed(br["end_shortening"][i], 6), fixed(br["T_fixed"][i], 8),
             fixed(br["Q_fixed"][i], 10), fixed(br["st"][i], 6), fixed(br["T"][i], 8),
             fixed(br["Q"][i], 10)] for i in idx]
    inputs = inputs_text({k: v for k, v in br.meta.get("inputs", {}).items() if k in ("phi", "alpha")})
    lines = [f"fixed-length clamped rod ({inputs}): {len(idx)} of {plural(len(br), 'row')}",
             *_FIXED_SCALING,
             *format_table(["row", *(h for h, _ in _FIXED_COLUMNS)], rows)]
    title = (f"fixed-length clamped rod: {plural(len(br.special_points), 'special point')}, "
             "fixed-length scaling first")
    lines.append(branch_summary(br, _FIXED_COLUMNS, title))
    return "\n".join(lines)


@click.command(cls=Command)
@click.option("--st-max", type=REAL, default=10.0,
              help="Largest rod length over span, st = l/L (dimensionless); the end shortening "
                   "d = 1 - 1/st runs up to 1 - 1/st-max.")
@click.option("--phi", type=ANGLE, default=0.0,
              help="Twist angle held fixed, in rad; multiples of pi may be written 2pi, pi/2.")
@click.option("--alpha", type=REAL, default=1.0, help=ALPHA_HELP)
@click.option("--out", type=str, default=None, metavar="PATH", help=OUT_HELP)
@click.option("--json", "as_json", is_flag=True, help=JSON_HELP)
@click.option("--radius", type=REAL, default=None, help=RADIUS_HELP + " The first contact is the "
              "special point 'contact'; the rows beyond it are marked penetrating.")
@click.option("--shapes", type=str, default=None, metavar="DIR", help=SHAPES_HELP)
@click.option("--force", is_flag=True, help=FORCE_HELP)
def clamped(st_max: float, phi: float, alpha: float, out: str | None, as_json: bool,
            radius: float | None, shapes: str | None, force: bool) -> int:
    """Fixed-length clamped rod with end shortening controlled (the paper's Fig. 1 comparison).

    Printed in fixed-length scaling (rod length l: T l^2/EI, Q l/EI, end shortening d)
    beside the VAL scaling of the same states (span L)."""
    out = branch_out("clamped", out, force)
    import time

    from valrod.studies import clamped_rod_path

    check_shapes_dir("clamped", shapes)
    t0 = time.perf_counter()
    try:
        br = clamped_rod_path(st_max, phi, alpha, radius=radius, thickness=out is not None)
    except ValueError as exc:
        fail_usage("clamped", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod clamped: {exc}", err=True)
        return EXIT_FAILED
    return report_branch(br, out, as_json, time.perf_counter() - t0, _clamped_summary, shapes, force)
