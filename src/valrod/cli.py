"""Command-line interface: ``valrod solve``, and the studies built on it.

Only the library is called from here; heavy modules are imported inside commands so
that ``valrod --help`` stays fast. Errors are one line on stderr: exit code 2 for bad
input, 1 for a computation that did not converge.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import Any

import click

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class _OneLineErrors(click.Group):
    """A click group whose usage errors are a single line, never a traceback."""

    def main(self, args: Any = None, prog_name: str | None = None, **extra: Any) -> Any:  # type: ignore[override]
        from . import interrupts

        try:
            # SIGINT/SIGTERM/SIGHUP only set a flag; studies stop at the next safe point
            with interrupts.handling():
                rv = super().main(args=args, prog_name=prog_name or "valrod", standalone_mode=False,
                                  **extra)
                sig = interrupts.pending()
            if sig is not None and rv in (None, EXIT_OK, EXIT_FAILED):
                # a command that finished without reaching a safe point after the signal
                click.echo(f"valrod: interrupted by {interrupts.signal_name(sig)} as the command "
                           "finished; its output above is complete", err=True)
                rv = 128 + sig
        except interrupts.Interrupted as exc:
            click.echo(f"valrod: {exc}; nothing was written", err=True)
            sys.exit(exc.exit_code)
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
        except OSError as exc:  # --help or --version into a full disk (commands: invoke)
            if not _stdout_failure(exc):
                raise
            _fail_stdout(exc)
        sys.exit(rv if isinstance(rv, int) else EXIT_OK)

    def invoke(self, ctx: click.Context) -> Any:
        """Run the command; a failure to write standard output (a full disk behind
        ``> FILE``, a closed pipe as in ``| head``) is one line on stderr and exit 1."""
        try:
            rv = super().invoke(ctx)
        except OSError as exc:
            if not _stdout_failure(exc):
                raise
            _fail_stdout(exc)
        try:
            sys.stdout.flush()
        except OSError as exc:
            _fail_stdout(exc)
        return rv


def _stdout_failure(exc: OSError) -> bool:
    """True if exc was raised writing the output (a broken pipe, or inside click.echo)."""
    if isinstance(exc, BrokenPipeError):
        return True
    tb = exc.__traceback__
    while tb is not None:
        code = tb.tb_frame.f_code
        if code.co_name == "echo" and "click" in code.co_filename:
            return True
        tb = tb.tb_next
    return False


def _fail_stdout(exc: OSError) -> None:
    _quiet_stdout()
    with contextlib.suppress(OSError):
        click.echo(f"valrod: error: cannot write to standard output: {exc.strerror or exc}", err=True)
    sys.exit(EXIT_FAILED)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's last flush cannot fail again."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)


class Angle(click.ParamType):
    """A twist angle in radians: a number, or a multiple of pi written as 4pi, -2.5pi, pi/2."""

    name = "angle"

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        if isinstance(value, float):
            return value
        text = str(value).strip().lower().replace(" ", "").replace("*", "")
        try:
            if "pi" not in text:
                return float(text)
            head, _, tail = text.partition("pi")
            factor = 1.0 if head in ("", "+") else -1.0 if head == "-" else float(head)
            if tail.startswith("/"):
                factor /= float(tail[1:])
            elif tail:
                raise ValueError(tail)
            import math

            return factor * math.pi
        except (ValueError, ZeroDivisionError, OverflowError):
            self.fail(f"{value!r} is not an angle (a number of radians, or e.g. 4pi, -2pi, pi/2)",
                      param, ctx)


ANGLE = Angle()


def _fail_usage(command: str, message: str) -> None:
    click.echo(f"valrod {command}: error: {message}", err=True)
    sys.exit(EXIT_USAGE)


_OUT_HELP = ("Write the path to this CSV file (one row per point) and its sidecar beside it with "
             ".json (inputs, settings, special points). A directory (existing, or a path ending "
             "in /) gets branch.csv and branch.json. Not .json, not a device; checked before "
             "computing; files are replaced whole or not at all.")


def _out_path(command: str, out: str | None, default_name: str = "branch.csv", sidecar: bool = True
              ) -> str | None:
    """--out / --shape by valrod's rules (valrod.files.check_output), before any computation;
    bad input is one error line and exit 2."""
    if out is None:
        return None
    from .files import check_output

    try:
        return str(check_output(out, default_name, sidecar))
    except ValueError as exc:
        _fail_usage(command, f"--{'out' if sidecar else 'shape'}: {exc}")
        raise AssertionError("unreachable") from None


@click.group(cls=_OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="valrod", prog_name="valrod")
def main() -> None:
    """Equilibria of the variable-arc-length (VAL) elastica: a rod clamped at one end,
    sliding through a sleeve that twists it at the other.

    Scaled quantities throughout (span L, bending stiffness EI): st = s_t/L, twist
    angle phi in radians, torque Q = M1 L/EI, axial force T = F1 L^2/EI (tension > 0).
    """
    _start_numba_without_blas_probe()  # every command computes: numba loads without scipy


_BLAS_PROBE = "scipy.linalg.cython_blas"


def _start_numba_without_blas_probe() -> None:
    """Load numba's array library without its scipy BLAS probe: ~0.15-0.25 s of ``valrod solve``.

    When numba first compiles or loads a function it imports ``numba.np.arraymath``, which
    imports ``scipy.linalg.cython_blas`` (all of scipy.linalg, and with it numpy.f2py) only to
    decide whether np.correlate / np.convolve in compiled code may call BLAS. valrod's kernels
    use neither, so in this process (the CLI's own, no user code runs in it) the probe is
    answered "no BLAS" and those two fall back to numba's plain loop. Any other BLAS or LAPACK
    use in compiled code checks again when it is compiled and finds the real scipy, since the
    stand-in is removed at once. If anything goes wrong the normal import runs. Nothing to do
    when the ahead-of-time compiled kernels run (``valrod._aot``): numba is not imported then.
    """
    if "numba.np.arraymath" in sys.modules or _BLAS_PROBE in sys.modules:
        return
    from . import _aot

    if _aot.expects_native():
        return
    sys.modules[_BLAS_PROBE] = None  # type: ignore[assignment]  # import -> ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    except Exception:  # noqa: BLE001 - a different numba: let it import normally below
        pass
    finally:
        if sys.modules.get(_BLAS_PROBE, 0) is None:
            del sys.modules[_BLAS_PROBE]


def _solver_options(segments: int | None, tol: float, rtol: float, max_iter: int = 40) -> Any:
    from .solver import SolverOptions

    return SolverOptions(segments=segments, tol=tol, rtol=rtol, max_iter=max_iter)


@main.command()
@click.option("--st", type=float, required=True, help="Arc-length ratio s_t/L (>= 1).")
@click.option("--phi", type=ANGLE, default=0.0, show_default=True,
              help="Twist angle of the sleeve (rad; 2pi, pi/2 also accepted).")
@click.option("--alpha", type=float, default=1.0, show_default=True, help="Stiffness ratio EI/GJ (> 0).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--shape", "shape_path", type=str, default=None,
              help="Write the shape (s, x, y, z, q0..q3, F1..F3, M1..M3) to this CSV file (a "
                   "directory, existing or ending in /, gets shape.csv; not .json, not a device; "
                   "checked before solving; replaced whole or not at all).")
@click.option("--points", type=click.IntRange(2, 1_000_000), default=201, show_default=True,
              help="Number of points along the rod in --shape.")
@click.option("--segments", type=click.IntRange(1, 256), default=None,
              help="Shooting segments (default: chosen from the tension).")
@click.option("--tol", type=float, default=1e-10, show_default=True,
              help="Residual tolerance (scaled max-norm of the end conditions; <= 1e-4).")
@click.option("--rtol", type=float, default=1e-10, show_default=True,
              help="Integrator relative tolerance (<= 1e-4).")
@click.option("--max-iter", type=click.IntRange(1, 1000), default=40, show_default=True,
              help="Newton iterations per solve.")
@click.option("--path", "along_path", is_flag=True,
              help="Reach phi along the slackening-twist path from phi = 0 directly (solve falls "
                   "back on it anyway when Newton from the planar shape fails).")
@click.option("--all", "list_all", is_flag=True,
              help="List every equilibrium at (st, phi) on the whole twist path (one 4 pi period of "
                   "configurations), each with its stability and where the path meets it.")
def solve(st: float, phi: float, alpha: float, as_json: bool, shape_path: str | None, points: int,
          segments: int | None, tol: float, rtol: float, max_iter: int, along_path: bool,
          list_all: bool) -> int:
    """One equilibrium at (st, phi): prints the torque Q, the axial force T and its stability.

    Newton starts from the planar buckled shape; if that fails, the equilibrium that a
    quasi-static twist from phi = 0 reaches first is found along the twist path (the
    output says so)."""
    from . import output
    from .solver import solve as solve_equilibrium

    shape_path = _out_path("solve", shape_path, "shape.csv", sidecar=False)
    try:
        options = _solver_options(segments, tol, rtol, max_iter)
        if list_all:
            from .equilibria import solve_all

            found = solve_all(st, phi, alpha, options=options)
            if shape_path:
                raise ValueError("--shape writes one state; it cannot be combined with --all")
        elif along_path:
            from .equilibria import first_on_twist_path

            eq = first_on_twist_path(st, phi, alpha, options=options).eq
        else:
            eq = solve_equilibrium(st, phi, alpha, options=options)
    except ValueError as exc:
        _fail_usage("solve", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod solve: {exc}", err=True)
        return EXIT_FAILED
    if list_all:
        if as_json:
            click.echo(output.to_json({"st": st, "phi": phi, "alpha": alpha,
                                       "equilibria": [pe.to_dict() for pe in found]}))
        else:
            click.echo(_describe_all(st, phi, alpha, found))
        return EXIT_OK
    if eq.success and shape_path:
        shape = eq.shape(points)
        try:
            Path(shape_path).parent.mkdir(parents=True, exist_ok=True)
            output.write_shape_csv(shape_path, shape.s, shape.states)
        except OSError as exc:  # the disk, not the input: exit 1, earlier file unchanged
            click.echo(f"valrod solve: error: {_write_error(exc, shape_path)}", err=True)
            return EXIT_FAILED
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
        lines.append(f"  {_stable_word(eq.stable)} (st and phi imposed): {eq.stability().message}")
        lines.append(f"  residual {eq.residual:.1e}, unfolding {eq.unfolding:.1e}, "
                     f"{eq.iterations} Newton iterations, {eq.segments} segments")
        if eq.message != "converged":
            lines.append(f"  note: {eq.message}")
    else:
        lines.append("  T (axial force)            = not determined")
        lines.append(f"  {eq.message}")
    return "\n".join(lines)


def _stable_word(stable: bool | None) -> str:
    return {True: "stable", False: "unstable", None: "stability undecided"}[stable]


def _describe_all(st: float, phi: float, alpha: float, found: list[Any]) -> str:
    lines = [f"VAL elastica at st = {st:g}, phi = {phi:g} rad, alpha = {alpha:g}: {len(found)} "
             f"equilibri{'um' if len(found) == 1 else 'a'} on the twist path (one 4 pi period, "
             "in path order)"]
    lines.append(f"  {'Q':>18}{'T':>18}  {'stability':<12}{'path phi':>12}{'arclength':>11}")
    for pe in found:
        T = f"{pe.eq.T:>18.12g}" if pe.eq.T == pe.eq.T else f"{'not determined':>18}"
        lines.append(f"  {pe.eq.Q:>18.12g}{T}  {_stable_word(pe.stable):<12}"
                     f"{pe.path_phi:>12.6f}{pe.arclength:>11.4f}")
    lines.append("  path phi: the twist (phi + 4 pi k) at which the path from the planar shape "
                 "meets the state")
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
    from . import interrupts

    try:
        return compute(), EXIT_OK
    except interrupts.Interrupted as exc:
        click.echo(f"valrod {name}: {exc} before any point was computed; nothing was written", err=True)
        return None, exc.exit_code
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
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            csv_path, side = br.to_csv(out)
        except OSError as exc:  # the disk, not the input: exit 1, earlier files unchanged
            click.echo(f"valrod: error: {_write_error(exc, out)}", err=True)
            return EXIT_FAILED
    if as_json:
        click.echo(output.to_json(br.sidecar()))
    else:
        click.echo(_branch_summary(br))
        for s in br.meta.get("stop", []):
            click.echo(f"  stop: {s['message']}")
        if out:
            click.echo(f"  wrote {csv_path} ({len(br)} rows) and {side}")
        click.echo(f"  {len(br)} points in {seconds:.2f} s")
    from . import interrupts

    sig = interrupts.pending()
    if sig is not None:
        click.echo(f"valrod {br.meta.get('study', '')}: interrupted by {interrupts.signal_name(sig)}; "
                   f"{len(br)} points computed so far" + (f" kept in {out} (complete: false)" if out else ""),
                   err=True)
        return 128 + sig
    if not br.meta.get("complete", True):
        click.echo("valrod: the path did not complete; every point computed so far was kept"
                   + (f" in {out}" if out else ""), err=True)
        return EXIT_FAILED
    return EXIT_OK


def _write_error(exc: OSError, path: str) -> str:
    """'cannot write FILE: reason', naming the file that failed (a sidecar, a directory)."""
    return f"cannot write {exc.filename or path}: {exc.strerror or exc}"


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
@click.option("--phi-min", type=ANGLE, default=None,
              help="Stop the phi < 0 direction when it reaches this twist (default: where the "
                   "path returns to the planar state, point D).")
@click.option("--phi-max", type=ANGLE, default=None,
              help="Stop the phi > 0 direction when it reaches this twist (default: where the "
                   "path returns to the planar state, point D).")
@click.option("--phi-limit", type=ANGLE, default=None,
              help="Safety cap on |phi|; reaching it is an incomplete path (default: "
                   "8 pi + 16 st/(st - 1)).")
@click.option("--out", type=str, default=None, help=_OUT_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print the JSON sidecar instead of the table.")
@click.option("--max-points", type=click.IntRange(1, 10_000_000), default=20_000, show_default=True)
@click.option("--step", type=float, default=0.05, show_default=True, help="Initial arclength step.")
def twist(st: float, alpha: float, phi_min: float | None, phi_max: float | None, phi_limit: float | None,
          out: str | None, as_json: bool, max_points: int, step: float) -> int:
    """Slackening-twist path: twist the planar buckled rod at fixed st, both directions."""
    out = _out_path("twist", out)
    from .studies import twist_path

    return _run_branch_study("twist", f"twist st={st:g}", lambda update: twist_path(
        st, alpha, phi_min, phi_max, phi_limit=phi_limit,
        options=_continuation_options(max_points, step), progress=update), out, as_json)


@main.command()
@click.option("--phi", type=ANGLE, required=True, help="Twist angle held fixed (rad; 2pi also accepted).")
@click.option("--alpha", type=float, default=1.0, show_default=True, help="Stiffness ratio EI/GJ.")
@click.option("--st-start", type=float, default=1.01, show_default=True,
              help="Nearly straight st at which the rod is twisted to phi first.")
@click.option("--st-max", type=float, default=10.0, show_default=True, help="Largest st.")
@click.option("--st-min", type=float, default=1.001, show_default=True,
              help="Stop when the path returns below this st (upper branch after a fold).")
@click.option("--max-force", type=float, default=600.0, show_default=True,
              help="Stop when |F| exceeds this (tight loops).")
@click.option("--out", type=str, default=None, help=_OUT_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print the JSON sidecar instead of the table.")
@click.option("--max-points", type=click.IntRange(1, 10_000_000), default=20_000, show_default=True)
@click.option("--step", type=float, default=0.05, show_default=True, help="Initial arclength step.")
def slacken(phi: float, alpha: float, st_start: float, st_max: float, st_min: float, max_force: float,
            out: str | None, as_json: bool, max_points: int, step: float) -> int:
    """Twist-slackening path: twist the nearly straight rod to phi, then let st grow."""
    out = _out_path("slacken", out)
    from .studies import slacken_path

    return _run_branch_study("slacken", f"slacken phi={phi:g}", lambda update: slacken_path(
        phi, alpha, st_start, st_max, st_min=st_min, max_force=max_force,
        options=_continuation_options(max_points, step), progress=update), out, as_json)


@main.command()
@click.argument("branch_file", type=str)
@click.option("--row", type=int, default=None, help="Row of the branch point (default: the first one).")
@click.option("--direction", type=click.Choice(["1", "-1"]), default="1", show_default=True,
              help="Which way to leave the branch point on the new branch.")
@click.option("--out", type=str, default=None, help=_OUT_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print the JSON sidecar instead of the table.")
def switch(branch_file: str, row: int | None, direction: str, out: str | None, as_json: bool) -> int:
    """Switch onto the other branch at a branch point of a written path (e.g. B1 at st = 3)."""
    out = _out_path("switch", out)
    import time

    from .branch import Branch
    from .studies import branch_from_point

    t0 = time.perf_counter()
    try:
        br = Branch.read_csv(branch_file)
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
    from .interrupts import Interrupted, signal_name

    stopped: Interrupted | None = None

    def compute() -> Any:
        nonlocal stopped
        try:
            return critical_study(sts, alpha, jobs=jobs, options=_continuation_options(max_points, 0.05),
                                  done=lambda r: bar.update(1))
        except Interrupted as exc:  # keep the rows that finished
            if not exc.partial:
                raise
            stopped = exc
            return exc.partial

    rows, code = _guarded("critical", bar, compute)
    if rows is None:
        return code
    failed = [r for r in rows if "error" in r]
    ok_rows = [r for r in rows if "error" not in r]
    if as_json:
        click.echo(output.to_json(rows))
    else:
        click.echo(f"{'st':>6}{'Q_cr':>16}{'phi(Q_cr)':>14}{'T_max':>16}{'phi(T_max)':>13}  "
                   "phi-folds (phi, Q, T)")
        for r in ok_rows:
            if not r["complete"]:
                click.echo(f"{r['st']:>6g}{'not reached':>16}{'-':>14}{'not reached':>16}{'-':>13}  "
                           f"- ({r['reason']})")
                continue
            folds = "; ".join(f"({f['phi']:.6f}, {f['Q']:.8f}, {f['T']:.6f})" for f in r["phi_folds"])
            click.echo(f"{r['st']:>6g}{r['Q_cr']:>16.10f}{r['phi_at_Q_cr']:>14.8f}{r['T_max']:>16.8f}"
                       f"{r['phi_at_T_max']:>13.8f}  {folds or '-'}")
        for r in failed:
            click.echo(f"{r['st']:>6g}  failed: {r['error']}")
        click.echo(f"{len(rows)} paths in {time.perf_counter() - t0:.2f} s")
    if stopped is not None:
        click.echo(f"valrod critical: interrupted by {signal_name(stopped.signum)}; kept the "
                   f"{len(rows)} of {len(sts)} rows that finished", err=True)
        return stopped.exit_code
    if failed:
        click.echo(f"valrod critical: {len(failed)} of {len(rows)} paths failed: "
                   + "; ".join(f"st = {r['st']:g}: {r['error']}" for r in failed), err=True)
        return EXIT_FAILED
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
@click.option("--phi", type=ANGLE, default=0.0, show_default=True,
              help="Twist angle held fixed (rad; 2pi also accepted).")
@click.option("--alpha", type=float, default=1.0, show_default=True)
@click.option("--out", type=str, default=None, help=_OUT_HELP)
@click.option("--json", "as_json", is_flag=True)
def clamped(st_max: float, phi: float, alpha: float, out: str | None, as_json: bool) -> int:
    """Fixed-length clamped rod with end-shortening controlled (the paper's Fig. 1 comparison)."""
    out = _out_path("clamped", out)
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
@click.option("--force", is_flag=True,
              help="Write into a directory that holds files valrod reproduce did not write.")
@click.option("--jobs", type=click.IntRange(1, 64), default=None,
              help="Worker processes (default: the number of cores).")
def reproduce(out: str, only: tuple[str, ...], jobs: int | None, force: bool) -> int:
    """Recompute the paper's table and figures (PNG, SVG, CSV data, report.md/html)."""
    import time
    from pathlib import Path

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

    from .interrupts import Interrupted

    try:
        rep.check_output_dir(Path(out), force)
    except ValueError as exc:
        bar.close()
        _fail_usage("reproduce", str(exc))
    try:
        res = rep.run(out, only=list(only) or None, jobs=jobs, progress=advance, force=force)
    except ValueError as exc:
        bar.close()
        _fail_usage("reproduce", str(exc))
        return EXIT_USAGE
    except OSError as exc:  # a file could not be written (the message names it)
        bar.close()
        click.echo(f"valrod reproduce: {exc}", err=True)
        return EXIT_FAILED
    except Interrupted as exc:
        bar.close()
        kept = exc.partial or []
        click.echo(f"valrod reproduce: {exc}; kept the {len(kept)} of {len(needed)} datasets that "
                   f"finished in {out}/data, no figures drawn", err=True)
        return exc.exit_code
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
