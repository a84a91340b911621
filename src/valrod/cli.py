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
@click.option("--path", "along_path", is_flag=True,
              help="Reach phi along the slackening-twist path from phi = 0 (for far targets).")
def solve(st: float, phi: float, alpha: float, as_json: bool, shape_path: str | None, points: int,
          segments: int | None, tol: float, rtol: float, along_path: bool) -> int:
    """One equilibrium at (st, phi): prints the torque Q and the axial force T."""
    from . import output
    from .solver import solve as solve_equilibrium

    try:
        options = _solver_options(segments, tol, rtol)
        if along_path:
            from .continuation import ContinuationOptions
            from .studies import on_twist_path

            eq = on_twist_path(st, phi, alpha, options=ContinuationOptions(solver=options))
        else:
            eq = solve_equilibrium(st, phi, alpha, options=options)
    except ValueError as exc:
        _fail_usage("solve", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod solve: {exc}", err=True)
        return EXIT_FAILED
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


# ---------------------------------------------------------------------------- studies
def _progress(desc: str) -> Any:
    """A tqdm bar on stderr when it is a terminal; otherwise nothing is printed."""
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit=" pts", disable=not sys.stderr.isatty(), leave=False, file=sys.stderr)

    def update(point: Any) -> None:
        bar.update(1)
        bar.set_postfix_str(f"{point.parameter}={point.lam:.4f} Q={point.eq.Q:.4g} T={point.eq.T:.4g}",
                            refresh=False)

    return bar, update


def _run_branch_study(name: str, desc: str, compute: Any, out: str | None, as_json: bool) -> int:
    """Run compute(progress) under a progress bar; one-line errors; report the branch."""
    import time

    t0 = time.perf_counter()
    bar, update = _progress(desc)
    br, code = _guarded(name, bar, lambda: compute(update))
    if br is None:
        return code
    return _report_branch(br, out, as_json, time.perf_counter() - t0)


def _guarded(name: str, bar: Any, compute: Any) -> tuple[Any, int]:
    """(result, EXIT_OK), or (None, exit code) after one error line: ValueError is bad
    input (2), RuntimeError a computation that could not go on (1). Closes the bar."""
    try:
        return compute(), EXIT_OK
    except ValueError as exc:
        _fail_usage(name, str(exc))
        return None, EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod {name}: {exc}", err=True)
        return None, EXIT_FAILED
    finally:
        bar.close()


def _continuation_options(max_points: int, step: float) -> Any:
    from .continuation import ContinuationOptions

    return ContinuationOptions(max_points=max_points, step=step)


def _report_branch(br: Any, out: str | None, as_json: bool, seconds: float) -> int:
    from . import output

    if out:
        try:
            csv_path, side = br.to_csv(out)
        except OSError as exc:
            click.echo(f"valrod: error: cannot write {out}: {exc.strerror}", err=True)
            return EXIT_USAGE
    if as_json:
        click.echo(output.to_json(br.sidecar()))
    else:
        click.echo(_branch_summary(br))
        for s in br.meta.get("stop", []):
            click.echo(f"  stop: {s['message']}")
        if out:
            click.echo(f"  wrote {csv_path} ({len(br)} rows) and {side}")
        click.echo(f"  {len(br)} points in {seconds:.2f} s")
    if not br.meta.get("complete", True):
        click.echo("valrod: the path did not complete; every point computed so far was kept"
                   + (f" in {out}" if out else ""), err=True)
        return EXIT_FAILED
    return EXIT_OK


def _branch_summary(br: Any) -> str:
    inputs = br.meta.get("inputs", {})
    head = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in inputs.items())
    lines = [f"{br.meta.get('study', 'path')} path ({head}): special points"]
    lines.append(f"  {'kind':<13}{'st':>12}{'phi':>14}{'Q':>16}{'T':>16}  {'stable':<8}status")
    for sp in br.special_points:
        stable = {True: "yes", False: "no", None: "?"}[sp.stable]
        extra = " (loop)" if sp.info.get("loop") else ""
        lines.append(f"  {sp.kind:<13}{sp.st:>12.6f}{sp.phi:>14.8f}{sp.Q:>16.10f}{sp.T:>16.8f}  "
                     f"{stable:<8}{sp.status}{extra}")
    dis = br.meta.get("stability_disagreements", [])
    if dis:
        lines.append(f"  fold rule and direct stability test disagree at {len(dis)} rows: {dis[:10]}")
    return "\n".join(lines)


_FLOAT = click.FLOAT


@main.command()
@click.option("--st", type=float, required=True, help="Arc-length ratio s_t/L (> 1).")
@click.option("--alpha", type=float, default=1.0, show_default=True, help="Stiffness ratio EI/GJ.")
@click.option("--phi-min", type=float, default=None,
              help="Stop the phi < 0 direction when it reaches this twist (default: where the "
                   "path returns to the planar state, point D).")
@click.option("--phi-max", type=float, default=None,
              help="Stop the phi > 0 direction when it reaches this twist (default: where the "
                   "path returns to the planar state, point D).")
@click.option("--phi-limit", type=float, default=None,
              help="Safety cap on |phi|; reaching it is an incomplete path (default: "
                   "8 pi + 16 st/(st - 1)).")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write PATH.csv and PATH.json.")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON sidecar instead of the table.")
@click.option("--max-points", type=click.IntRange(1, 10_000_000), default=20_000, show_default=True)
@click.option("--step", type=float, default=0.05, show_default=True, help="Initial arclength step.")
def twist(st: float, alpha: float, phi_min: float | None, phi_max: float | None, phi_limit: float | None,
          out: str | None, as_json: bool, max_points: int, step: float) -> int:
    """Slackening-twist path: twist the planar buckled rod at fixed st, both directions."""
    from .studies import twist_path

    return _run_branch_study("twist", f"twist st={st:g}", lambda update: twist_path(
        st, alpha, phi_min, phi_max, phi_limit=phi_limit,
        options=_continuation_options(max_points, step), progress=update), out, as_json)


@main.command()
@click.option("--phi", type=float, required=True, help="Twist angle held fixed (rad).")
@click.option("--alpha", type=float, default=1.0, show_default=True, help="Stiffness ratio EI/GJ.")
@click.option("--st-start", type=float, default=1.01, show_default=True,
              help="Nearly straight st at which the rod is twisted to phi first.")
@click.option("--st-max", type=float, default=10.0, show_default=True, help="Largest st.")
@click.option("--st-min", type=float, default=1.001, show_default=True,
              help="Stop when the path returns below this st (upper branch after a fold).")
@click.option("--max-force", type=float, default=600.0, show_default=True,
              help="Stop when |F| exceeds this (tight loops).")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write PATH.csv and PATH.json.")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON sidecar instead of the table.")
@click.option("--max-points", type=click.IntRange(1, 10_000_000), default=20_000, show_default=True)
@click.option("--step", type=float, default=0.05, show_default=True, help="Initial arclength step.")
def slacken(phi: float, alpha: float, st_start: float, st_max: float, st_min: float, max_force: float,
            out: str | None, as_json: bool, max_points: int, step: float) -> int:
    """Twist-slackening path: twist the nearly straight rod to phi, then let st grow."""
    from .studies import slacken_path

    return _run_branch_study("slacken", f"slacken phi={phi:g}", lambda update: slacken_path(
        phi, alpha, st_start, st_max, st_min=st_min, max_force=max_force,
        options=_continuation_options(max_points, step), progress=update), out, as_json)


@main.command()
@click.argument("branch_file", type=click.Path(exists=True, dir_okay=False))
@click.option("--row", type=int, default=None, help="Row of the branch point (default: the first one).")
@click.option("--direction", type=click.Choice(["1", "-1"]), default="1", show_default=True,
              help="Which way to leave the branch point on the new branch.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write PATH.csv and PATH.json.")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON sidecar instead of the table.")
def switch(branch_file: str, row: int | None, direction: str, out: str | None, as_json: bool) -> int:
    """Switch onto the other branch at a branch point of a written path (e.g. B1 at st = 3)."""
    import time

    from .branch import Branch
    from .studies import branch_from_point

    t0 = time.perf_counter()
    try:
        br = Branch.read_csv(branch_file)
        rows = [sp.index for sp in br.special_points if sp.kind == "branch_point"]
        if row is None:
            if not rows:
                raise ValueError(f"{branch_file} has no branch point")
            row = rows[0]
        new = branch_from_point(br, row, int(direction))
    except ValueError as exc:
        _fail_usage("switch", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod switch: {exc}", err=True)
        return EXIT_FAILED
    return _report_branch(new, out, as_json, time.perf_counter() - t0)


TABLE2_ST = (1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)


@main.command()
@click.option("--st", "st_flag", is_flag=True, help="The values that follow are st values (paper Table 2).")
@click.argument("values", nargs=-1, type=float)
@click.option("--alpha", type=float, default=1.0, show_default=True, help="Stiffness ratio EI/GJ.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list of objects.")
@click.option("--jobs", type=click.IntRange(1, 64), default=None,
              help="Worker processes (default: the number of cores).")
@click.option("--max-points", type=click.IntRange(1, 10_000_000), default=20_000, show_default=True,
              help="Point budget of each twist path (a path cut short has no critical values).")
def critical(st_flag: bool, values: tuple[float, ...], alpha: float, as_json: bool, jobs: int | None,
             max_points: int) -> int:
    """Critical torque Q_cr, T_max and the phi-folds per st (default: the st of Table 2).

    A path that does not return to the planar state has no critical values: its row says
    'not reached' (JSON null and a reason) and the exit code is 1.
    """
    import time

    from . import output
    from .studies import critical as critical_study

    sts = list(values) or list(TABLE2_ST)
    t0 = time.perf_counter()
    from tqdm import tqdm

    bar = tqdm(total=len(sts), desc="critical", unit=" paths", disable=not sys.stderr.isatty(),
               file=sys.stderr)
    rows, code = _guarded("critical", bar, lambda: critical_study(
        sts, alpha, jobs=jobs, options=_continuation_options(max_points, 0.05),
        done=lambda r: bar.update(1)))
    if rows is None:
        return code
    if as_json:
        click.echo(output.to_json(rows))
    else:
        click.echo(f"{'st':>6}{'Q_cr':>16}{'phi(Q_cr)':>14}{'T_max':>16}{'phi(T_max)':>13}  "
                   "phi-folds (phi, Q, T)")
        for r in rows:
            if not r["complete"]:
                click.echo(f"{r['st']:>6g}{'not reached':>16}{'-':>14}{'not reached':>16}{'-':>13}  "
                           f"- ({r['reason']})")
                continue
            folds = "; ".join(f"({f['phi']:.6f}, {f['Q']:.8f}, {f['T']:.6f})" for f in r["phi_folds"])
            click.echo(f"{r['st']:>6g}{r['Q_cr']:>16.10f}{r['phi_at_Q_cr']:>14.8f}{r['T_max']:>16.8f}"
                       f"{r['phi_at_T_max']:>13.8f}  {folds or '-'}")
        click.echo(f"{len(rows)} paths in {time.perf_counter() - t0:.2f} s")
    missing = [r for r in rows if not r["complete"]]
    if missing:
        click.echo("valrod critical: the twist path did not complete at st = "
                   + ", ".join(f"{r['st']:g}" for r in missing)
                   + "; their critical values were not reached", err=True)
        return EXIT_FAILED
    return EXIT_OK


@main.command()
@click.option("--st-max", type=float, default=10.0, show_default=True,
              help="Largest rod length / span (end-shortening 1 - 1/st).")
@click.option("--phi", type=float, default=0.0, show_default=True, help="Twist angle held fixed.")
@click.option("--alpha", type=float, default=1.0, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write PATH.csv and PATH.json.")
@click.option("--json", "as_json", is_flag=True)
def clamped(st_max: float, phi: float, alpha: float, out: str | None, as_json: bool) -> int:
    """Fixed-length clamped rod with end-shortening controlled (the paper's Fig. 1 comparison)."""
    import time

    import numpy as np

    from .studies import clamped_rod_path

    t0 = time.perf_counter()
    try:
        br = clamped_rod_path(st_max, phi, alpha)
    except ValueError as exc:
        _fail_usage("clamped", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod clamped: {exc}", err=True)
        return EXIT_FAILED
    if not as_json:
        click.echo(f"{'end-shortening':>15}{'st':>10}{'T_VAL (EI/L^2)':>18}{'T_fixed (EI/l^2)':>18}")
        for i in np.linspace(0, len(br) - 1, min(12, len(br))).astype(int):
            click.echo(f"{br['end_shortening'][i]:>15.6f}{br['st'][i]:>10.5f}{br['T'][i]:>18.8f}"
                       f"{br['T_fixed'][i]:>18.8f}")
    return _report_branch(br, out, as_json, time.perf_counter() - t0)


@main.command()
@click.option("--out", type=click.Path(file_okay=False), default="reproduce", show_default=True,
              help="Directory for figures, data and report.")
@click.option("--only", multiple=True, help="Only these figures (repeatable), e.g. --only fig8.")
@click.option("--jobs", type=click.IntRange(1, 64), default=None,
              help="Worker processes (default: the number of cores).")
def reproduce(out: str, only: tuple[str, ...], jobs: int | None) -> int:
    """Recompute the paper's table and figures (PNG, SVG, CSV data, report.md/html)."""
    import time

    from tqdm import tqdm

    from . import reproduce as rep

    t0 = time.perf_counter()
    figs = rep.figures()
    bad = [f for f in only if f not in figs]
    if bad:
        _fail_usage("reproduce", f"unknown figure {bad[0]!r}; choose from {', '.join(figs)}")
    needed = {n for f in (only or figs) for n in figs[f].needs}
    bar = tqdm(total=len(needed), desc="reproduce", unit=" datasets", disable=not sys.stderr.isatty(),
               file=sys.stderr)
    def advance(name: str) -> None:
        bar.update(1)
        bar.set_postfix_str(name)

    try:
        res = rep.run(out, only=list(only) or None, jobs=jobs, progress=advance)
    except (RuntimeError, StopIteration) as exc:
        bar.close()
        click.echo(f"valrod reproduce: {exc}", err=True)
        return EXIT_FAILED
    bar.close()
    n_fig = sum(1 for p in res.files if p.suffix == ".png")
    click.echo(f"reproduced {', '.join(res.figures)}: {n_fig} figures, {len(res.files)} files in {res.out}/ "
               f"(data in {res.out / 'data'}, report {res.out / 'report.html'}) "
               f"in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    main()
