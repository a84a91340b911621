"""The class of the ``valrod`` group: usage errors and failures to write standard output are one
line on stderr (never a traceback), stop signals end a command at a safe point; and what every
command does first (numba without its scipy BLAS probe)."""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Any

import click

from valrod.cli.common import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from valrod.cli.params import Command


class OneLineErrors(click.Group):
    """A click group whose usage errors are a single line, never a traceback."""

    def main(self, args: Any = None, prog_name: str | None = None, **extra: Any) -> Any:  # type: ignore[override]
        from valrod import interrupts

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
            if sys.stdout is not None:  # None when stdout is closed (valrod solve >&-)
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


OneLineErrors.command_class = Command


_BLAS_PROBE = "scipy.linalg.cython_blas"


def start_numba_without_blas_probe() -> None:
    """Load numba's array library without its scipy BLAS probe: ~0.15-0.25 s of ``valrod solve``.

    When numba first compiles or loads a function it imports ``numba.np.arraymath``, which
    imports ``scipy.linalg.cython_blas`` (all of scipy.linalg, and with it numpy.f2py) only to
    decide whether np.correlate / np.convolve in compiled code may call BLAS. valrod's kernels
    use neither, so in this process (the CLI's own, no user code runs in it) the probe is
    answered "no BLAS" and those two fall back to numba's plain loop. Any other BLAS or LAPACK
    use in compiled code checks again when it is compiled and finds the real scipy, since the
    stand-in is removed at once. If anything goes wrong the normal import runs. Nothing to do
    when the ahead-of-time compiled kernels run (``valrod.kernels.aot``): numba is not imported then.
    """
    if "numba.np.arraymath" in sys.modules or _BLAS_PROBE in sys.modules:
        return
    from valrod.kernels import aot as _aot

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
