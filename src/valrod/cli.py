"""Command-line interface: ``valrod solve``, and the studies built on it.

Only the library is called from here; heavy modules are imported inside commands so
that ``valrod --help`` stays fast. Errors are one line on stderr: exit code 2 for bad
input, 1 for a computation that did not converge.
"""

from __future__ import annotations

import sys
from typing import Any

import click

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class _OneLineErrors(click.Group):
    """A click group whose usage errors are a single line, never a traceback."""

    def main(self, args: Any = None, prog_name: str | None = None, **extra: Any) -> Any:  # type: ignore[override]
        try:
            rv = super().main(args=args, prog_name=prog_name or "valrod", standalone_mode=False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:
            click.echo(exc.ctx.get_help() if exc.ctx is not None else "valrod --help")
            sys.exit(EXIT_OK)
        except click.UsageError as exc:
            cmd = exc.ctx.command_path if exc.ctx is not None else "valrod"
            click.echo(f"{cmd}: error: {exc.format_message()} (see '{cmd} --help')", err=True)
            sys.exit(EXIT_USAGE)
        except click.ClickException as exc:
            click.echo(f"valrod: error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        except click.exceptions.Abort:
            click.echo("valrod: aborted", err=True)
            sys.exit(130)
        sys.exit(rv if isinstance(rv, int) else EXIT_OK)


def _fail_usage(command: str, message: str) -> None:
    click.echo(f"valrod {command}: error: {message}", err=True)
    sys.exit(EXIT_USAGE)


@click.group(cls=_OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="valrod", prog_name="valrod")
def main() -> None:
    """Equilibria of the variable-arc-length (VAL) elastica: a rod clamped at one end,
    sliding through a sleeve that twists it at the other.

    Scaled quantities throughout (span L, bending stiffness EI): st = s_t/L, twist
    angle phi in radians, torque Q = M1 L/EI, axial force T = F1 L^2/EI (tension > 0).
    """


def _solver_options(segments: int | None, tol: float, rtol: float) -> Any:
    from .solver import SolverOptions

    return SolverOptions(segments=segments, tol=tol, rtol=rtol)


@main.command()
@click.option("--st", type=float, required=True, help="Arc-length ratio s_t/L (>= 1).")
@click.option("--phi", type=float, default=0.0, show_default=True, help="Twist angle of the sleeve (rad).")
@click.option("--alpha", type=float, default=1.0, show_default=True, help="Stiffness ratio EI/GJ (> 0).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--shape", "shape_path", type=click.Path(dir_okay=False, writable=True),
              help="Write the shape (s, x, y, z, q0..q3, F1..F3, M1..M3) to this CSV file.")
@click.option("--points", type=click.IntRange(2, 1_000_000), default=201, show_default=True,
              help="Number of points along the rod in --shape.")
@click.option("--segments", type=click.IntRange(1, 256), default=None,
              help="Shooting segments (default: chosen from the tension).")
@click.option("--tol", type=float, default=1e-10, show_default=True, help="Residual tolerance.")
@click.option("--rtol", type=float, default=1e-10, show_default=True, help="Integrator relative tolerance.")
def solve(st: float, phi: float, alpha: float, as_json: bool, shape_path: str | None, points: int,
          segments: int | None, tol: float, rtol: float) -> int:
    """One equilibrium at (st, phi): prints the torque Q and the axial force T."""
    from . import output
    from .solver import solve as solve_equilibrium

    try:
        options = _solver_options(segments, tol, rtol)
        eq = solve_equilibrium(st, phi, alpha, options=options)
    except ValueError as exc:
        _fail_usage("solve", str(exc))
        return EXIT_USAGE
    if eq.success and shape_path:
        shape = eq.shape(points)
        try:
            output.write_shape_csv(shape_path, shape.s, shape.states)
        except OSError as exc:
            _fail_usage("solve", f"cannot write {shape_path}: {exc.strerror}")
    if as_json:
        click.echo(output.to_json(eq.to_dict()))
    elif eq.success:
        click.echo(_describe(eq))
        if shape_path:
            click.echo(f"shape written to {shape_path} ({points} points)")
    if not eq.success:
        click.echo(f"valrod solve: {eq.message}", err=True)
        return EXIT_FAILED
    return EXIT_OK


def _describe(eq: Any) -> str:
    lines = [f"VAL elastica at st = {eq.st:g}, phi = {eq.phi:g} rad, alpha = {eq.alpha:g}"]
    lines.append(f"  Q (torque, M1 L/EI)        = {eq.Q:.12g}")
    if eq.T == eq.T:
        lines.append(f"  T (axial force, F1 L^2/EI) = {eq.T:.12g}")
        lines.append(f"  residual {eq.residual:.1e}, unfolding {eq.unfolding:.1e}, "
                     f"{eq.iterations} Newton iterations, {eq.segments} segments")
    else:
        lines.append("  T (axial force)            = not determined")
        lines.append(f"  {eq.message}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    main()
