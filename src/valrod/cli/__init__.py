"""Command-line interface: ``valrod solve``, and the studies built on it.

Only the library is called from here; heavy modules are imported inside commands so
that ``valrod --help`` stays fast. Errors are one line on stderr: exit code 2 for bad
input, 1 for a computation that did not converge.

One module a command (``solve``, ``twist``, ``slacken``, ``switch``, ``clamped``, ``critical``,
``chart``, ``reproduce``, ``sweep``, ``path``), each registered on the group ``main`` here; below them the
pieces they share: ``params`` (parameter types, the command class), ``common`` (exit codes, the
error line, help texts, output checks, the progress bar), ``tables``, ``problems``
(problem files: read, solve, show), ``branches`` (the path
commands' run and report), ``workers`` (where tasks run), ``group`` (the group's one-line errors).
Command modules import those, never each other.
"""

from __future__ import annotations

from typing import Any

import click

from valrod._lazy import lazy_submodules
from valrod.cli import chart, clamped, critical, path, reproduce, slacken, solve, sweep, switch, twist
from valrod.cli.chart import CHART_CURVES, chart_tables
from valrod.cli.common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, plural
from valrod.cli.critical import critical_tables
from valrod.cli.group import OneLineErrors, start_numba_without_blas_probe
from valrod.cli.params import ANGLE, REAL, Angle, Command, Count, Real, spread_values
from valrod.cli.reproduce import FIGURES
from valrod.cli.sweep import SWEEP_TASKS
from valrod.cli.tables import (
    STABILITY_WORDS,
    STATUS_WORDS,
    format_table,
    legend,
    path_halves,
    special_points_table,
    stability_word,
)
from valrod.cli.workers import CONNECT_TIMEOUT, where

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
main.add_command(reproduce.reproduce)
main.add_command(sweep.sweep)
main.add_command(path.path)


# names that tests and earlier code import from valrod.cli
_describe = solve.describe
_where = where

_submodule = lazy_submodules(__name__, ("__main__",))


def __getattr__(name: str) -> Any:
    """parse_real and parse_angle (valrod.io.numbers), imported when first named so that
    ``valrod --help`` does without them; and ``__main__`` (python -m valrod.cli), named like
    every subpackage's modules."""
    if name in ("parse_real", "parse_angle"):
        from valrod.io import numbers

        return getattr(numbers, name)
    return _submodule(name)
