"""The options that every path study of the command line shares (``valrod twist``, ``valrod
slacken``), written once: where and how the branch is written, its budget and first step,
and the rod's radius with the contact branch."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

from valrod.cli.common import (
    CONTACT_HELP,
    FORCE_HELP,
    JSON_HELP,
    MAX_POINTS_HELP,
    OUT_HELP,
    RADIUS_HELP,
    SHAPES_HELP,
    STEP_HELP,
)
from valrod.cli.params import REAL, Count

Decorator = Callable[[Any], Any]


def _in_order(*decorators: Decorator) -> Decorator:
    """The click options given, listed in --help in this order."""
    def apply(f: Any) -> Any:
        for d in reversed(decorators):
            f = d(f)
        return f

    return apply


branch_outputs = _in_order(
    click.option("--out", type=str, default=None, metavar="PATH", help=OUT_HELP),
    click.option("--json", "as_json", is_flag=True, help=JSON_HELP),
    click.option("--max-points", type=Count(1, 10_000_000), default=20_000, help=MAX_POINTS_HELP),
    click.option("--step", type=REAL, default=0.05, help=STEP_HELP),
)


def contact_options(whose: str) -> Decorator:
    """--radius (its help saying that ``whose`` first contact is a special point: "The", or
    "Each direction's"), --contact, --shapes and --force."""
    marked = (f" {whose} first contact is the special point 'contact'; the rows beyond it are marked "
              "penetrating.")
    return _in_order(
        click.option("--radius", type=REAL, default=None, help=RADIUS_HELP + marked),
        click.option("--contact", is_flag=True, help=CONTACT_HELP),
        click.option("--shapes", type=str, default=None, metavar="DIR", help=SHAPES_HELP),
        click.option("--force", is_flag=True, help=FORCE_HELP),
    )
