"""The path commands' common run (twist, slacken, switch, clamped): a study under a progress
bar, then its branch written (--out), the shapes of its special points (--shapes) and its summary,
with the exit code of a path that did not complete or was stopped."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from valrod.cli.common import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    check_shapes_dir,
    guarded,
    plural,
    progress_bar,
    write_error,
)
from valrod.cli.tables import branch_summary


def _progress(desc: str) -> Any:
    """A bar of points on stderr when it is a terminal, and its per-point update."""
    bar = progress_bar(desc=desc, unit=" pts", leave=False)

    def update(point: Any) -> None:
        bar.update(1)
        bar.set_postfix_str(f"{point.parameter}={point.lam:.4f} Q={point.eq.Q:.4g} T={point.eq.T:.4g}",
                            refresh=False)

    return bar, update


def run_branch_study(name: str, desc: str, compute: Any, out: str | None, as_json: bool,
                     summary: Callable[[Any], str] | None = None, shapes: str | None = None,
                     force: bool = False) -> int:
    """Run compute(progress) under a progress bar; one-line errors; report the branch (and
    write the shape of each special point into ``shapes``, a directory)."""
    import time

    check_shapes_dir(name, shapes)
    t0 = time.perf_counter()
    bar, update = _progress(desc)
    br, code = guarded(name, bar, lambda: compute(update))
    if br is None:
        return code
    return report_branch(br, out, as_json, time.perf_counter() - t0, summary, shapes, force)


def write_special_shapes(br: Any, folder: Path, points: int = 201, force: bool = False) -> int:
    """The centreline and state of each special point of br as a shape CSV (the columns of
    ``solve --shape``), named KIND_ROW.csv (row: its row in the branch file)."""
    from valrod.io import output

    return output.write_shapes(folder, output.special_shapes(br, points), force=force)


def report_branch(br: Any, out: str | None, as_json: bool, seconds: float,
                  summary: Callable[[Any], str] | None = None, shapes: str | None = None,
                  force: bool = False) -> int:
    """Write the branch (if --out) and the shapes of its special points (if --shapes),
    print its summary (or the sidecar with --json), and return the exit code: 1 for a path
    that did not complete, 128 + signal if stopped."""
    from valrod.io import output
    from valrod.io.files import unknowns_of

    name = br.meta.get("study", "")
    if out:  # first: the path is kept whatever happens to the shapes
        try:
            csv_path, side = br.to_csv(out)
        except OSError as exc:  # the disk, not the input: exit 1, earlier files unchanged
            click.echo(f"valrod: error: {write_error(exc, out)}", err=True)
            return EXIT_FAILED
    written, shapes_failed, shapes_code = 0, None, EXIT_FAILED
    if shapes is not None:
        try:
            written = write_special_shapes(br, Path(shapes), force=force)
        except OSError as exc:
            shapes_failed = write_error(exc, shapes)
        except RuntimeError as exc:  # a special point that cannot be re-solved
            shapes_failed = str(exc)
        except ValueError as exc:  # a shape file that valrod did not write, without --force
            shapes_failed, shapes_code = str(exc), EXIT_USAGE
    if as_json:
        click.echo(output.to_json(br.sidecar()))
    else:
        click.echo((summary or branch_summary)(br))
        for s in br.meta.get("stop", []):
            click.echo(f"  stop: {s['message']}")
        if out:
            click.echo(f"  wrote {csv_path} ({plural(len(br), 'row')}), {unknowns_of(csv_path)} and {side}")
        if shapes is not None and shapes_failed is None:
            click.echo(f"  wrote the shapes of {plural(written, 'special point')} to {shapes}")
        click.echo(f"  {plural(len(br), 'point')} in {seconds:.2f} s")
    if shapes_failed is not None:
        click.echo(f"valrod {name}: error: --shapes: {shapes_failed}"
                   + (f"; the path is written to {csv_path}" if out else ""), err=True)
    from valrod import interrupts

    sig = interrupts.pending()
    if sig is not None:
        done = bool(br.meta.get("complete"))  # the signal came after the last point
        click.echo(f"valrod {br.meta.get('study', '')}: interrupted by {interrupts.signal_name(sig)}"
                   + (f" after the study finished; its {plural(len(br), 'point')} are"
                      if done else f"; {plural(len(br), 'point')} computed so far")
                   + (f" kept in {out} (complete: {'true' if done else 'false'})" if out else ""), err=True)
        return 128 + sig
    if shapes_failed is not None:
        return shapes_code
    if not br.meta.get("complete", True):
        click.echo("valrod: the path did not complete; every point computed so far was kept"
                   + (f" in {out}" if out else ""), err=True)
        return EXIT_FAILED
    return EXIT_OK
