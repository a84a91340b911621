"""``valrod reproduce``: the paper's table and figures recomputed."""

from __future__ import annotations

from pathlib import Path

import click

from valrod.cli.common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, fail_usage, plural, progress_bar
from valrod.cli.params import Command
from valrod.cli.workers import where, where_options

# the names of valrod.paper.reproduce.figures(), listed here so that --help needs no numerics
# (tests/test_cli.py checks that the two lists agree)
FIGURES = ("fig1", "fig4a", "fig4b", "fig5", "fig6a", "fig6b", "fig7", "fig8", "fig9", "fig10", "table2",
           "chart")


@click.command(cls=Command, many=("--only",))
@click.option("--out", type=click.Path(file_okay=False), default="reproduce", metavar="DIR",
              help="Directory for figures, data and report (created if missing).")
@click.option("--only", multiple=True, type=click.Choice(FIGURES), metavar="FIGURE...",
              help=f"Only these figures, one or more: --only fig4a fig8 (also repeatable); choose "
                   f"from {', '.join(FIGURES)} [default: all].")
@click.option("--force", is_flag=True,
              help="Write into a directory that holds files valrod reproduce did not write.")
@where_options
def reproduce(out: str, only: tuple[str, ...], workers: int | None, jobs: int | None, scheduler: str | None,
              dask_local: int | None, connect_timeout: float, force: bool) -> int:
    """Recompute the paper's table and figures (PNG, SVG, CSV data, report.md/html)."""
    import time

    from valrod.paper import reproduce as rep

    t0 = time.perf_counter()
    figs = rep.figures()
    only = tuple(dict.fromkeys(only))  # a figure named twice is drawn once
    bad = [f for f in only if f not in figs]
    if bad:
        fail_usage("reproduce", f"unknown figure {bad[0]!r}; choose from {', '.join(figs)}")
    needed = {n for f in (only or figs) for n in figs[f].needs}
    bar = progress_bar(total=len(needed), desc="reproduce", unit=" datasets")

    def advance(name: str) -> None:
        bar.update(1)
        bar.set_postfix_str(name)

    from valrod.interrupts import Interrupted

    try:
        rep.check_output_dir(Path(out), force)
    except ValueError as exc:
        bar.close()
        fail_usage("reproduce", str(exc))
    try:
        with where("reproduce", workers, jobs, scheduler, dask_local, connect_timeout) as (executor, n):
            res = rep.run(out, only=list(only) or None, jobs=n, progress=advance, force=force,
                          executor=executor)
    except ValueError as exc:
        bar.close()
        fail_usage("reproduce", str(exc))
        return EXIT_USAGE
    except OSError as exc:  # a file could not be written (the message names it)
        bar.close()
        click.echo(f"valrod reproduce: {exc}", err=True)
        return EXIT_FAILED
    except Interrupted as exc:
        bar.close()
        kept = exc.partial or []
        click.echo(f"valrod reproduce: {exc}; kept the {len(kept)} of {plural(len(needed), 'dataset')} "
                   f"that finished in {out}/data, no figures drawn", err=True)
        return exc.exit_code
    except (RuntimeError, StopIteration) as exc:
        bar.close()
        click.echo(f"valrod reproduce: {exc}", err=True)
        return EXIT_FAILED
    bar.close()
    n_fig = sum(1 for p in res.files if p.suffix == ".png")
    click.echo(f"reproduced {', '.join(res.figures)}: {plural(n_fig, 'figure')}, "
               f"{plural(len(res.files), 'file')} in {res.out}/ "
               f"(data in {res.out / 'data'}, report {res.out / 'report.html'}) "
               f"in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK
