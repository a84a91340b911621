"""What the commands share: exit codes, the one error line, help texts (every number says its
unit), the --out / --shape / --shapes checks made before computing, one-line errors of a
computation, and the progress bar."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


def plural(n: int, word: str, many: str | None = None) -> str:
    """'1 figure', '2 figures', '1 equilibrium', '3 equilibria'."""
    return f"{n} {word if n == 1 else many or word + 's'}"


def fail_usage(command: str, message: str) -> None:
    click.echo(f"valrod {command}: error: {message}", err=True)
    sys.exit(EXIT_USAGE)


# help texts shared by several commands; every number says its unit
ST_HELP = "Arc-length ratio st = s_t/L: rod length over the span (dimensionless, >= 1)."
PHI_HELP = "Twist angle of the sleeve in rad; multiples of pi may be written 2pi, -4pi, pi/2."
ALPHA_HELP = "Stiffness ratio alpha = EI/GJ, bending over torsional stiffness (dimensionless, > 0)."
CONTACT_HELP = ("With --radius: go on past each first contact with the rod pressing on itself at one "
                "point (rows with f_contact, s1, s2), until the contact is lost, spreads or meets "
                "another, or a bound (docs/contact.md).")
SHAPES_HELP = ("Write the shape of each special point to DIR/KIND_ROW.csv (KIND: fold, Q_max, contact, "
               "...; ROW: its row in the branch file), in the columns of solve --shape; DIR is created; "
               "checked before computing, written after --out (a failure keeps the path) "
               "[default: not written].")
FORCE_HELP = ("Replace output files that valrod did not write. Without it such a file is refused before "
              "computing; valrod knows its own by their first line (its CSV headers, its sidecars) "
              "and replaces them, and empty files, on every run.")
RADIUS_HELP = ("Radius of the rod, in units of the span L (0 < R < 0.5): where the centreline's "
               "thickness (Gonzalez-Maddocks) falls to R the rod touches itself (docs/contact.md) "
               "[default: a rod without thickness].")
JSON_HELP = "Print the JSON sidecar (inputs, settings, stop reason, special points) instead of tables."
MAX_POINTS_HELP = ("Most points the path may have (a count); a path that needs more stops there, "
                   "incomplete (exit code 1).")
STEP_HELP = ("First continuation step, as a pseudo-arclength in the weighted norm of the unknowns "
             "and the control (dimensionless, 1e-7 ... 1); adapted along the path.")
OUT_HELP = ("Write the path as PATH.csv (one row per point), its solver unknowns as "
            "PATH.unknowns.csv and its sidecar PATH.json (inputs, settings, special points), side "
            "by side. PATH.csv is used as given; any other name gets .csv added (--out run writes "
            "run.csv, run.unknowns.csv and run.json). A directory (existing, or a path ending in "
            "/) gets branch.csv, branch.unknowns.csv and branch.json. Not .json, not a device; "
            "checked before computing; files are replaced whole or not at all [default: not "
            "written].")


def check_out_path(command: str, out: str | None, default_name: str = "branch.csv", sidecar: bool = True
                   ) -> str | None:
    """--out / --shape by valrod's rules (valrod.io.files.check_output), before any computation;
    bad input is one error line and exit 2."""
    if out is None:
        return None
    from valrod.io.files import check_output

    try:
        return str(check_output(out, default_name, sidecar))
    except ValueError as exc:
        fail_usage(command, f"--{'out' if sidecar else 'shape'}: {exc}")
        raise AssertionError("unreachable") from None


def refuse_foreign(command: str, option: str, targets: Sequence[Path], force: bool) -> None:
    """Exit 2 with one line, before computing, if a target exists that valrod did not write
    (valrod.io.files.check_replaceable), unless --force."""
    from valrod.io.files import check_replaceable

    try:
        check_replaceable(targets, force)
    except ValueError as exc:
        fail_usage(command, f"{option}: {exc}")


def branch_out(command: str, out: str | None, force: bool) -> str | None:
    """--out of a branch study: its rules (check_out_path), and none of its three files may be
    one that valrod did not write, unless --force."""
    path = check_out_path(command, out)
    if path is not None:
        from valrod.io.files import branch_files

        refuse_foreign(command, "--out", branch_files(path), force)
    return path


def check_shapes_dir(name: str, shapes: str | None) -> None:
    """Exit 2 with one line, before computing, unless --shapes names a directory that
    exists or can be made and that a file can be written in (valrod.io.files.check_folder)."""
    if shapes is None:
        return
    from valrod.io.files import check_folder

    try:
        check_folder(shapes)
    except ValueError as exc:
        fail_usage(name, f"--shapes: {exc}")


def write_error(exc: OSError, path: str) -> str:
    """'cannot write FILE: reason', naming the file that failed (a sidecar, a directory)."""
    return f"cannot write {exc.filename or path}: {exc.strerror or exc}"


def continuation_options(max_points: int, step: float) -> Any:
    from valrod.paths.continuation import ContinuationOptions

    return ContinuationOptions(max_points=max_points, step=step)


def guarded(name: str, bar: Any, compute: Any) -> tuple[Any, int]:
    """(result, EXIT_OK), or (None, exit code) after one error line: ValueError is bad
    input (2), RuntimeError a computation that could not go on (1), a stop signal 128 + it
    (a study that keeps its points returns them instead of raising). Closes the bar."""
    from valrod import interrupts

    try:
        return compute(), EXIT_OK
    except interrupts.Interrupted as exc:
        click.echo(f"valrod {name}: {exc} before any point was computed; nothing was written", err=True)
        return None, exc.exit_code
    except ValueError as exc:
        fail_usage(name, str(exc))
        return None, EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod {name}: {exc}", err=True)
        return None, EXIT_FAILED
    finally:
        bar.close()


class NoBar:
    """The progress bar when stderr is not a terminal: prints nothing (and spares the
    tqdm import, ~50 ms of every scripted run)."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(**kwargs: Any) -> Any:
    """A tqdm bar on stderr when it is a terminal; otherwise one that prints nothing."""
    if not sys.stderr.isatty():
        return NoBar()
    from tqdm import tqdm

    return tqdm(file=sys.stderr, **kwargs)
