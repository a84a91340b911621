"""``valrod chart``: the critical curves in two parameters (the folds of every control continued
in st, B1 over alpha), their files and the stability chart."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from valrod.cli.common import (
    ALPHA_HELP,
    EXIT_FAILED,
    EXIT_OK,
    FORCE_HELP,
    check_out_path,
    fail_usage,
    guarded,
    plural,
    progress_bar,
    refuse_foreign,
    write_error,
)
from valrod.cli.params import REAL, Command, Count
from valrod.cli.tables import fixed, format_table

CHART_CURVES = ("Q_cr", "Q_fold", "phi_fold", "st_fold", "P_fold", "B1")


def _named(option: str, check: Callable[..., Any], *args: Any) -> None:
    """Run ``check(*args)``; a ValueError it raises is raised again with the option's name in front."""
    try:
        check(*args)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from exc


@click.command(cls=Command, many=("--at", "--seed-at", "--alpha-at", "--count-at"))
@click.option("--st-min", type=REAL, default=1.2, show_default=True,
              help="Smallest st = s_t/L of the curves (dimensionless, > 1).")
@click.option("--st-max", type=REAL, default=20.0, show_default=True, help="Largest st of the curves.")
@click.option("--alpha", type=REAL, default=1.0, help=ALPHA_HELP)
@click.option("--at", "at", type=REAL, multiple=True, metavar="ST...",
              help="st values every curve lands on exactly [default: the st of Table 2 in the range].")
@click.option("--seed-at", "seed_at", type=REAL, multiple=True, metavar="ST...",
              help="st of the twist paths whose folds start the curves [default: 2 and 10 in the "
                   "range, else its middle; with Q_cr these are always added, so that every branch "
                   "of torque maxima is found].")
@click.option("--curves", "curves", default="Q_cr,Q_fold,phi_fold,B1", show_default=True, metavar="LIST",
              help="Which curves, comma-separated: Q_cr (the torque maximum, envelope of the Q_fold "
                   "maxima), Q_fold (dQ/dphi = 0), phi_fold (phi-folds of the twist paths over st), "
                   "st_fold (the same set as the st-limits of the slackening paths over phi), P_fold "
                   "(dP/dst = 0), B1 (branch point of the planar branch over alpha).")
@click.option("--alpha-min", type=REAL, default=0.3, show_default=True,
              help="Smallest alpha of the B1 curve.")
@click.option("--alpha-max", type=REAL, default=3.0, show_default=True, help="Largest alpha of the B1 curve.")
@click.option("--alpha-at", "alpha_at", type=REAL, multiple=True, metavar="ALPHA...",
              help="alpha values the B1 curve lands on exactly [default: 1].")
@click.option("--out", default=None, metavar="PATH.csv",
              help="Write one CSV per curve beside PATH (PATH_KIND[_N].csv) and the JSON sidecar "
                   "PATH.json, atomically; the path is checked before computing.")
@click.option("--force", is_flag=True, help=FORCE_HELP)
@click.option("--json", "as_json", is_flag=True,
              help="Print the chart as JSON (curves, their points, stops, codimension-two points).")
@click.option("--workers", type=Count(1, 1024), default=None,
              help="Worker processes, one kind of curve each [default: the number of cores].")
@click.option("--figure", "figure", default=None, metavar="PATH",
              help="Draw the stability chart to PATH (.png, .svg or .pdf): the fold curves in (st, phi "
                   "mod 4 pi), each region labelled by its number of stable equilibria (from the twist "
                   "paths at the --count-at st), and Q_cr(st), T_max(st) [default: not drawn].")
@click.option("--count-at", "count_at", type=REAL, multiple=True, metavar="ST...",
              help="st of the twist paths that count the stable equilibria of each region of --figure "
                   "[default: 1.3 1.6 2 2.5 3.5 5 8 14, those in the range].")
def chart(st_min: float, st_max: float, alpha: float, at: tuple[float, ...], seed_at: tuple[float, ...],
          curves: str, alpha_min: float, alpha_max: float, alpha_at: tuple[float, ...], out: str | None,
          force: bool, as_json: bool, workers: int | None, figure: str | None, count_at: tuple[float, ...]
          ) -> int:
    """Critical curves in two parameters: the folds of every control continued in st.

    Q_cr(st) is where the rod snaps under torque control, the phi_fold curve where it snaps
    under angle control (read at fixed phi: the st-limits of the slackening paths), P_fold
    where it snaps under pull control, B1(alpha) where the spatial branch leaves the planar
    one. Every curve lands exactly on the --at st, on phi = k pi and on both ends. Exit code
    1 if a curve stops before the end of its range (its stop says where and why).
    """
    import time

    from valrod.studies import chart as charts

    t0 = time.perf_counter()
    kinds = _kinds(curves)
    _check_ranges(st_min, st_max, alpha, at, seed_at, kinds, alpha_min, alpha_max, alpha_at)
    marks = list(at) or charts.default_marks(st_min, st_max)
    seeds = list(seed_at) or charts.default_seeds(st_min, st_max)
    if "Q_cr" in kinds:  # Q_cr is the largest maximum of the curves traced: seed every branch
        seeds = sorted(set(seeds) | set(charts.default_seeds(st_min, st_max)))
    out_path = check_out_path("chart", out, "chart.csv")
    if out_path is not None:
        refuse_foreign("chart", "--out", _chart_targets(Path(out_path)), force)
    counted = (sorted(set(count_at)) or [s for s in charts.COUNT_AT if st_min <= s <= st_max]
               or [0.5 * (st_min + st_max)])
    _check_figure(figure, count_at, counted, st_min, st_max, alpha)
    needs = {"Q_fold": "Q_cr", "phi_fold": "st_fold"}  # Q_cr and st_fold come from these curves
    fold_kinds = [k for k in ("Q_fold", "phi_fold", "P_fold") if k in kinds or needs.get(k) in kinds]

    bar = progress_bar(total=len(fold_kinds) + ("B1" in kinds), desc="chart", unit=" curves")

    b1: dict[str, Any] | None = None
    if "B1" in kinds:
        b1 = {"alpha_min": alpha_min, "alpha_max": alpha_max, "alpha_at": list(alpha_at) or [1.0],
              "st_min": st_min, "st_max": st_max}

    from valrod import interrupts

    stopped: list[interrupts.Interrupted] = []
    ch, code = guarded("chart", bar, lambda: _compute(st_min, st_max, alpha, marks, seeds, kinds, fold_kinds,
                                                      b1, workers, bar, stopped))
    if stopped and not (ch is not None and any(len(c) for c in ch.curves)):
        what = ch.meta.get("interrupted") if isinstance(ch, charts.Chart) else None
        click.echo(f"valrod chart: {what or f'{stopped[0]} before any point of a curve was computed'}; "
                   "nothing was written", err=True)
        return stopped[0].exit_code
    if ch is None:
        return code
    seconds = time.perf_counter() - t0
    written: list[Path] = []
    if out_path:
        try:
            written = charts.write_chart(ch, out_path)
        except OSError as exc:
            click.echo(f"valrod: error: {write_error(exc, out_path)}", err=True)
            return EXIT_FAILED
    if stopped:
        return _report_stopped_chart(ch, stopped[0], out_path, written, as_json, figure)
    if figure is not None:
        failed = _count_and_draw(ch, counted, alpha, figure, stopped)
        if stopped:
            return _report_stopped_chart(ch, stopped[0], out_path, written, as_json, figure)
        if failed is not None:
            return failed
        seconds = time.perf_counter() - t0
    return _report(ch, as_json, out_path, written, figure, counted, seconds)


def _kinds(curves: str) -> list[str]:
    """The curves named in --curves; one error line and exit 2 for an unknown one, or none."""
    kinds = [k.strip() for k in curves.split(",") if k.strip()]
    bad = [k for k in kinds if k not in CHART_CURVES]
    if bad or not kinds:
        fail_usage("chart", f"--curves: unknown curve {bad[0]!r}; choose from {', '.join(CHART_CURVES)}"
                   if bad else "--curves: no curve named")
    return kinds


def _check_ranges(st_min: float, st_max: float, alpha: float, at: tuple[float, ...],
                  seed_at: tuple[float, ...], kinds: list[str], alpha_min: float, alpha_max: float,
                  alpha_at: tuple[float, ...]) -> None:
    """One error line and exit 2 unless the st and alpha ranges and the values in them are valid."""
    from valrod.equilibrium.solver import validate_inputs

    try:
        for name, v in (("--st-min", st_min), ("--st-max", st_max)):
            _named(name, validate_inputs, v, 0.0, 1.0)
            if v == 1.0:
                raise ValueError(f"{name} must be > 1: at st = 1 the rod is straight")
        if not st_min < st_max:
            raise ValueError(f"--st-min {st_min:g} must be below --st-max {st_max:g}")
        for name, values in (("--alpha", (alpha,)), ("--alpha-min", (alpha_min,)),
                             ("--alpha-max", (alpha_max,)), ("--alpha-at", alpha_at)):
            for a in values:
                _named(name, validate_inputs, 2.0, 0.0, a)
        for name, values in (("--at", at), ("--seed-at", seed_at)):
            for s in values:
                _named(name, validate_inputs, s, 0.0, alpha)
            outside = [s for s in values if not st_min <= s <= st_max]
            if outside:
                raise ValueError(f"{name} values must lie in [st_min, st_max] = [{st_min:g}, {st_max:g}], "
                                 f"got {outside[0]:g}")
        if "B1" in kinds and not alpha_min < alpha_max:
            raise ValueError(f"--alpha-min {alpha_min:g} must be below --alpha-max {alpha_max:g}")
        outside = [a for a in alpha_at if not alpha_min <= a <= alpha_max]
        if outside:
            raise ValueError(f"--alpha-at values must lie in [{alpha_min:g}, {alpha_max:g}], "
                             f"got {outside[0]:g}")
    except ValueError as exc:
        fail_usage("chart", str(exc))


def _check_figure(figure: str | None, count_at: tuple[float, ...], counted: list[float], st_min: float,
                  st_max: float, alpha: float) -> None:
    """One error line and exit 2 unless --figure names a file that can be drawn and the st of
    --count-at (counted) are valid; --count-at without --figure is refused."""
    from valrod.equilibrium.solver import validate_inputs

    if count_at and figure is None:
        fail_usage("chart", "--count-at: the stable equilibria are counted for --figure only; "
                   "name the figure")
    if figure is not None:
        if Path(figure).suffix.lower() not in (".png", ".svg", ".pdf"):
            fail_usage("chart", f"--figure {figure}: the file must end in .png, .svg or .pdf")
        try:
            from valrod.io.files import check_directory, check_target

            check_target(Path(figure))
            check_directory(Path(figure), created=True)  # _write_figure makes missing directories
        except ValueError as exc:
            fail_usage("chart", f"--figure {figure}: {exc}")
        try:
            for s in counted:
                validate_inputs(s, 0.0, alpha)
                if s == 1.0:
                    raise ValueError("--count-at: st must be > 1 (at st = 1 the rod is straight)")
                if not st_min <= s <= st_max:
                    raise ValueError(f"--count-at values must lie in [st_min, st_max] = [{st_min:g}, "
                                     f"{st_max:g}], got {s:g}")
        except ValueError as exc:
            fail_usage("chart", str(exc))


def _compute(st_min: float, st_max: float, alpha: float, marks: list[float], seeds: list[float],
             kinds: list[str], fold_kinds: list[str], b1: dict[str, Any] | None, workers: int | None,
             bar: Any, stopped: list[Any]) -> Any:
    """The chart's curves, on worker processes if more than one is asked for and there is more
    than one part; a stop signal is appended to stopped and what was computed returned."""
    from valrod import interrupts
    from valrod.studies import chart as charts

    n_parts = len(fold_kinds) + (b1 is not None)
    n = min(workers or os.cpu_count() or 1, n_parts)
    try:
        if n > 1:
            ch = charts.chart_on_workers(st_min, st_max, alpha, at=marks, seed_at=seeds,
                                         kinds=fold_kinds, b1=b1, workers=n,
                                         done=lambda name: bar.update(1))
        else:
            ch = (charts.chart(st_min, st_max, alpha, at=marks, seed_at=seeds, kinds=fold_kinds)
                  if fold_kinds else charts.Chart(alpha, [], [], 0.0))
            if b1 is not None:
                ch.curves.append(charts.b1_curve(**b1))
                if interrupts.pending() is not None:
                    raise interrupts.Interrupted(interrupts.pending() or 0, partial=ch)
    except interrupts.Interrupted as exc:
        part = exc.partial
        stopped.append(exc)
        if not (isinstance(part, charts.Chart) and any(len(c) for c in part.curves)):
            return part  # no point of a curve: its meta says where it was (the seed paths)
        # no Q_cr without every Q_fold curve: then keep those it would have come from
        no_q_cr = "Q_cr" in kinds and not part.of("Q_cr")
        return part.only([*kinds, *(["Q_fold"] if no_q_cr else [])])
    return ch.only(kinds)  # Q_cr comes with the Q_fold curves, and each without the other


def _count_and_draw(ch: Any, counted: list[float], alpha: float, figure: str, stopped: list[Any]
                    ) -> int | None:
    """Count the stable equilibria on the twist paths at the counted st and draw the stability
    chart to figure: None when drawn, else the exit code (a stop signal is appended to stopped,
    and said in ch.meta)."""
    from valrod import interrupts
    from valrod.studies import chart as charts

    bar2 = progress_bar(total=1, desc="stable counts", unit=" figure")

    def count() -> Any:
        try:
            return charts.stable_counts(counted, alpha)
        except interrupts.Interrupted as exc:  # the chart is whole: keep it as if cut
            stopped.append(exc)
            ch.meta["interrupted"] = (f"{exc} while counting the stable equilibria for --figure "
                                      f"(twist paths at st = {', '.join(f'{s:g}' for s in counted)}); "
                                      "the chart itself is complete")
            return None

    counts, code = guarded("chart", bar2, count)
    if stopped or counts is None:
        return code
    try:
        _write_figure(ch, counts, figure)
    except OSError as exc:
        click.echo(f"valrod: error: {write_error(exc, figure)}", err=True)
        return EXIT_FAILED
    return None


def _report(ch: Any, as_json: bool, out_path: str | None, written: list[Path], figure: str | None,
            counted: list[float], seconds: float) -> int:
    """Print the chart (tables, or JSON), what was written, and exit 1 if a curve stopped short."""
    from valrod.io import output

    if as_json:
        click.echo(output.to_json(ch.to_dict()))
    else:
        click.echo("\n".join(chart_tables(ch)))
        if out_path:
            click.echo(f"  wrote {plural(len(written) - 1, 'curve file')} beside {out_path} "
                       f"and {written[-1]}")
        if figure is not None:
            click.echo(f"  wrote the stability chart to {figure} (stable equilibria counted at st = "
                       f"{', '.join(f'{s:g}' for s in counted)})")
        click.echo(f"  {plural(len(ch.curves), 'curve')} in {seconds:.2f} s")
    incomplete = [c for c in ch.curves if not c.complete]
    if incomplete:
        click.echo(f"valrod chart: {plural(len(incomplete), 'curve')} stopped before the end of the range: "
                   + "; ".join(dict.fromkeys(r.message for c in incomplete for r in c.stops)), err=True)
        return EXIT_FAILED
    return EXIT_OK


def _chart_targets(csv_path: Path) -> list[Path]:
    """The files a chart's --out may replace: its sidecar and every existing file named as
    one of its curve files would be (STEM_KIND.csv, STEM_KIND_N.csv; studies.chart.curve_files)."""
    from valrod.io.files import sidecar_of

    stem = csv_path.name[:-4] if csv_path.name.lower().endswith(".csv") else csv_path.name
    curve = re.compile(re.escape(stem) + "_(" + "|".join(CHART_CURVES) + r")(_[0-9]+)?\.csv")
    try:
        beside = sorted(p for p in csv_path.parent.iterdir() if curve.fullmatch(p.name))
    except OSError:  # a directory still to be made
        beside = []
    return [sidecar_of(csv_path), *beside]


def _report_stopped_chart(ch: Any, exc: Any, out_path: str | None, written: list[Path],
                          as_json: bool, figure: str | None) -> int:
    """The curves an interrupted chart kept (already written if --out): printed as usual,
    then one line saying what stopped it and what is kept; 128 + the signal."""
    from valrod.io import output

    if as_json:
        click.echo(output.to_json({**ch.to_dict(), "interrupted": ch.meta.get("interrupted", str(exc))}))
    else:
        click.echo("\n".join(chart_tables(ch)))
    from valrod.studies.chart import was_interrupted

    what = ch.meta.get("interrupted", str(exc))
    cut = sum(was_interrupted(c) for c in ch.curves)
    where = f"; written beside {out_path} and to {written[-1]}" if written else ""
    click.echo(f"valrod chart: {what}; kept {plural(len(ch.curves), 'curve')} ({cut} cut short, "
               f"{sum(len(c) for c in ch.curves)} points){where}" + ("; no figure drawn" if figure else ""),
               err=True)
    return int(exc.exit_code)


def _write_figure(ch: Any, counts: Any, path: str) -> None:
    """The stability chart with its region counts, written atomically (format by suffix)."""
    from functools import partial

    import matplotlib

    matplotlib.use("Agg")
    from valrod import plots
    from valrod.io.files import write_files

    fig = plots.chart_figure(ch, counts=counts)
    write_files([(Path(path), partial(fig.savefig, format=Path(path).suffix[1:].lower(), dpi=200))],
                binary=True)


_CURVE_TITLES = {
    "Q_cr": "Q_cr: torque maximum of the twist path (snap under torque control), the largest "
            "Q_fold maximum",
    "Q_fold": "Q_fold: dQ/dphi = 0 at fixed st (torque extrema of the twist paths)",
    "phi_fold": "phi_fold: phi-folds of the twist paths = st-limits of the slackening paths",
    "st_fold": "st_fold: st-limits of the slackening paths at fixed phi (the phi_fold set, landed on "
               "phi = k pi)",
    "P_fold": "P_fold: dP/dst = 0 at fixed phi (snap under pull control)",
    "B1": "B1: branch point of the planar branch (phi = 0) over alpha",
}


def chart_tables(ch: Any) -> list[str]:
    """Per curve: its landed points (the requested st, phi = k pi, alpha) and its stops."""
    lines = [f"critical curves (alpha = {ch.alpha:g}; Q in M1 L/EI, T and P in F L^2/EI, phi in rad)"]
    for c in ch.curves:
        pts = [p for p in c.points if p.landed]
        extra = ""
        if c.meta.get("image_of") is not None:
            extra = f" (mirror image of curve {c.meta['image_of'] + 1}: phi -> 4 pi - phi, Q -> -Q)"
        title = _CURVE_TITLES.get(c.kind, c.kind)
        lines.append(f"{title}: {plural(len(c), 'point')}, {len(pts)} landed{extra}")
        if c.kind == "B1":
            rows = [[fixed(p.alpha, 6), fixed(p.st, 10), fixed(p.T, 8)] for p in pts]
            lines += format_table(["alpha", "st", "T"], rows)
        else:
            rows = [[p.landed, fixed(p.st, 10), fixed(p.phi, 8), fixed(p.Q, 10), fixed(p.T, 8),
                     fixed(p.P, 8), p.extremum] for p in pts]
            lines += format_table(["at", "st", "phi", "Q", "T", "P", "extremum"], rows, left=(0, 6))
        lines += [f"  stop: {r.message}" for r in c.stops]
        lines += [f"  note: {s}" for s in c.meta.get("notes", [])]
        lines += [_switch_line(sw) for sw in c.meta.get("switches", [])]
    # seeds that gave no curve: a curve that no seed met is missing from the chart
    lines += [f"seeds: {f}" for f in ch.meta.get("failures", [])]
    return lines


def _switch_line(sw: dict[str, Any]) -> str:
    """One line on a change of branch of Q_cr (chart.with_switches)."""
    if sw["status"] != "converged":
        a, b = sw["bracket"]
        return (f"  switch: the torque maximum changes branch between st = {a['st']:.10g} and "
                f"{b['st']:.10g} (not located)")
    return (f"  switch: at st = {sw['st']:.10f} the torque maximum changes branch, from phi = "
            f"{sw['before']['phi']:.8f} to {sw['after']['phi']:.8f} (the two maxima equal: "
            f"Q = {sw['Q']:.10f})")
