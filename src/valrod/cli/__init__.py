"""Command-line interface: ``valrod solve``, and the studies built on it.

Only the library is called from here; heavy modules are imported inside commands so
that ``valrod --help`` stays fast. Errors are one line on stderr: exit code 2 for bad
input, 1 for a computation that did not converge.

One module a command (``solve``, ``twist``, ``slacken``, ``switch``, ``clamped``, ``critical``,
``chart``, ``reproduce``, ``sweep``), each registered on the group ``main`` here; below them the
pieces they share: ``params`` (parameter types, the command class), ``common`` (exit codes, the
error line, help texts, output checks, the progress bar), ``tables``, ``branches`` (the path
commands' run and report), ``workers`` (where tasks run), ``group`` (the group's one-line errors).
Command modules import those, never each other.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from valrod._lazy import lazy_submodules
from valrod.cli import clamped, slacken, solve, switch, twist
from valrod.cli.common import (
    ALPHA_HELP,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    FORCE_HELP,
    RADIUS_HELP,
    check_out_path,
    check_shapes_dir,
    continuation_options,
    fail_usage,
    guarded,
    plural,
    progress_bar,
    refuse_foreign,
    write_error,
)
from valrod.cli.group import OneLineErrors, start_numba_without_blas_probe
from valrod.cli.params import ANGLE, REAL, Angle, Command, Count, Real, is_sweep_value, spread_values
from valrod.cli.tables import (
    STABILITY_WORDS,
    STATUS_WORDS,
    fixed,
    format_table,
    inputs_text,
    legend,
    path_halves,
    special_points_table,
    stability_word,
    wrap,
)
from valrod.cli.workers import CONNECT_TIMEOUT, where, where_options
from valrod.io.numbers import parse_angle, parse_real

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


@main.command(many=("--st",))
@click.option("--st", "sts", type=REAL, multiple=True, metavar="ST...",
              help="One or more arc-length ratios st = s_t/L (dimensionless, > 1): --st 1.2 2 3 "
                   "[default: the st of the paper's Table 2, 1.2 2 3 ... 10].")
@click.option("--alpha", type=REAL, default=1.0, help=ALPHA_HELP + " One value for every st.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list of objects, one per st.")
@where_options
@click.option("--max-points", type=Count(1, 10_000_000), default=20_000,
              help="Point budget of each twist path (a count); a path cut short has no critical "
                   "values (exit code 1).")
@click.option("--radius", type=REAL, default=None, help=RADIUS_HELP + " Each row then says where the "
              "rod first touches itself and which critical values the twist reaches before that.")
@click.option("--shapes", type=str, default=None, metavar="DIR",
              help="Write the shape of each special point of each path to DIR/stST_KIND_ROW.csv (ROW: "
                   "its row along the path from phi = 0), in the columns of 'solve --shape' "
                   "[default: not written].")
@click.option("--force", is_flag=True, help=FORCE_HELP)
def critical(sts: tuple[float, ...], alpha: float, as_json: bool, workers: int | None, jobs: int | None,
             scheduler: str | None, dask_local: int | None, connect_timeout: float,
             max_points: int, radius: float | None, shapes: str | None, force: bool) -> int:
    """Critical torque Q_cr, T_max and the phi-folds per st (default: the st of Table 2).

    A path that does not return to the planar state has no critical values: its row says
    'not reached' (JSON null and a reason) and the exit code is 1.
    """
    import time

    from valrod.io import output
    from valrod.paper.published import TABLE2_ST
    from valrod.studies import critical as critical_study

    st_list = list(sts) or list(TABLE2_ST)
    t0 = time.perf_counter()
    bar = progress_bar(total=len(st_list), desc="critical", unit=" paths")
    from valrod.interrupts import Interrupted, signal_name

    stopped: Interrupted | None = None

    def compute() -> Any:
        nonlocal stopped
        try:
            return critical_study(st_list, alpha, jobs=n_workers, executor=executor,
                                  options=continuation_options(max_points, 0.05),
                                  done=lambda r: bar.update(1), radius=radius, shapes=shapes is not None)
        except Interrupted as exc:  # keep the rows that finished
            if not exc.partial:
                raise
            stopped = exc
            return exc.partial

    from valrod.equilibrium.solver import validate_inputs

    check_shapes_dir("critical", shapes)
    try:  # bad input before a cluster is reached or started
        if radius is not None:
            from valrod.geometry.contact import check_radius

            check_radius(radius)
        for st in st_list:
            validate_inputs(st, 0.0, alpha)
            if st == 1.0:
                raise ValueError("st must be > 1 for a twist path: at st = 1 the rod is straight")
    except ValueError as exc:
        bar.close()
        fail_usage("critical", str(exc))
    with where("critical", workers, jobs, scheduler, dask_local, connect_timeout) as (executor, n_workers):
        rows, code = guarded("critical", bar, compute)
    if rows is None:
        return code
    written, shapes_failed, shapes_code = 0, None, EXIT_FAILED
    for r in rows:
        path_shapes = r.pop("shapes", None)
        if shapes is not None and path_shapes and shapes_failed is None:
            try:
                written += output.write_shapes(shapes, path_shapes, prefix=f"st{r['st']:g}_", force=force)
            except OSError as exc:  # the rows are printed all the same
                shapes_failed = write_error(exc, shapes)
            except ValueError as exc:  # a shape file that valrod did not write, without --force
                shapes_failed, shapes_code = str(exc), EXIT_USAGE
    failed = [r for r in rows if "error" in r]
    if as_json:
        click.echo(output.to_json(rows))
    else:
        click.echo("\n".join(critical_tables(rows, alpha)))
        if shapes is not None and shapes_failed is None:
            click.echo(f"wrote the shapes of {plural(written, 'special point')} to {shapes}")
        click.echo(f"{plural(len(rows), 'path')} in {time.perf_counter() - t0:.2f} s")
    if shapes_failed is not None:
        click.echo(f"valrod critical: error: --shapes: {shapes_failed}", err=True)
    if stopped is not None:
        click.echo(f"valrod critical: interrupted by {signal_name(stopped.signum)}; kept the "
                   f"{len(rows)} of {plural(len(st_list), 'row')} that finished", err=True)
        return stopped.exit_code
    if shapes_failed is not None:
        return shapes_code
    if failed:
        click.echo(f"valrod critical: {len(failed)} of {plural(len(rows), 'path')} failed: "
                   + "; ".join(f"st = {r['st']:g}: {r['error']}" for r in failed), err=True)
        return EXIT_FAILED
    missing = [r for r in rows if not r["complete"]]
    if missing:
        click.echo("valrod critical: the twist path did not complete at st = "
                   + ", ".join(f"{r['st']:g}" for r in missing)
                   + "; their critical values were not reached", err=True)
        return EXIT_FAILED
    return EXIT_OK


CHART_CURVES = ("Q_cr", "Q_fold", "phi_fold", "st_fold", "P_fold", "B1")


def _named(option: str, check: Callable[..., Any], *args: Any) -> None:
    """Run ``check(*args)``; a ValueError it raises is raised again with the option's name in front."""
    try:
        check(*args)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from exc


@main.command(many=("--at", "--seed-at", "--alpha-at", "--count-at"))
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

    from valrod.equilibrium.solver import validate_inputs
    from valrod.io import output
    from valrod.studies import chart as charts

    t0 = time.perf_counter()
    kinds = [k.strip() for k in curves.split(",") if k.strip()]
    bad = [k for k in kinds if k not in CHART_CURVES]
    if bad or not kinds:
        fail_usage("chart", f"--curves: unknown curve {bad[0]!r}; choose from {', '.join(CHART_CURVES)}"
                   if bad else "--curves: no curve named")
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
    marks = list(at) or charts.default_marks(st_min, st_max)
    seeds = list(seed_at) or charts.default_seeds(st_min, st_max)
    if "Q_cr" in kinds:  # Q_cr is the largest maximum of the curves traced: seed every branch
        seeds = sorted(set(seeds) | set(charts.default_seeds(st_min, st_max)))
    out_path = check_out_path("chart", out, "chart.csv")
    if out_path is not None:
        refuse_foreign("chart", "--out", _chart_targets(Path(out_path)), force)
    counted = (sorted(set(count_at)) or [s for s in charts.COUNT_AT if st_min <= s <= st_max]
               or [0.5 * (st_min + st_max)])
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
    needs = {"Q_fold": "Q_cr", "phi_fold": "st_fold"}  # Q_cr and st_fold come from these curves
    fold_kinds = [k for k in ("Q_fold", "phi_fold", "P_fold") if k in kinds or needs.get(k) in kinds]

    bar = progress_bar(total=len(fold_kinds) + ("B1" in kinds), desc="chart", unit=" curves")

    b1: dict[str, Any] | None = None
    if "B1" in kinds:
        b1 = {"alpha_min": alpha_min, "alpha_max": alpha_max, "alpha_at": list(alpha_at) or [1.0],
              "st_min": st_min, "st_max": st_max}
    n_parts = len(fold_kinds) + (b1 is not None)

    from valrod import interrupts

    stopped: list[interrupts.Interrupted] = []

    def compute() -> Any:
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

    ch, code = guarded("chart", bar, compute)
    if stopped and not (ch is not None and any(len(c) for c in ch.curves)):
        what = ch.meta.get("interrupted") if isinstance(ch, charts.Chart) else None
        click.echo(f"valrod chart: {what or f'{stopped[0]} before any point of a curve was computed'}; "
                   "nothing was written", err=True)
        return stopped[0].exit_code
    if ch is None:
        return code
    seconds = time.perf_counter() - t0
    if out_path:
        try:
            written = charts.write_chart(ch, out_path)
        except OSError as exc:
            click.echo(f"valrod: error: {write_error(exc, out_path)}", err=True)
            return EXIT_FAILED
    if stopped:
        return _report_stopped_chart(ch, stopped[0], out_path, written if out_path else [], as_json, figure)
    if figure is not None:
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
        if stopped:
            return _report_stopped_chart(ch, stopped[0], out_path, written if out_path else [], as_json,
                                         figure)
        if counts is None:
            return code
        try:
            _write_figure(ch, counts, figure)
        except OSError as exc:
            click.echo(f"valrod: error: {write_error(exc, figure)}", err=True)
            return EXIT_FAILED
        seconds = time.perf_counter() - t0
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


def critical_tables(rows: list[dict[str, Any]], alpha: float) -> list[str]:
    """The critical values (one row per st) and the phi-folds (one row per fold)."""
    lines = [f"critical values of the twist path (alpha = {alpha:g}; Q in M1 L/EI, T in F1 L^2/EI, "
             "phi in rad)"]
    table, folds = [], []
    for r in rows:
        st = f"{r['st']:g}"
        if "error" in r:
            table.append([st, "failed", "-", "-", "-", "-", r["error"]])
        elif not r["complete"]:
            table.append([st, "not reached", "-", "not reached", "-", "-", r["reason"]])
        else:
            table.append([st, fixed(r["Q_cr"], 10), fixed(r["phi_at_Q_cr"], 8), fixed(r["T_max"], 8),
                          fixed(r["phi_at_T_max"], 8), str(len(r["phi_folds"])),
                          "past the loop B by symmetry (below)" if r.get("note") else ""])
            folds += [[st, fixed(f["phi"], 8), fixed(f["phi_mod_4pi"], 8), fixed(f["Q"], 10),
                       fixed(f["T"], 8), f["status"]] for f in r["phi_folds"]]
    header = ["st", "Q_cr", "phi at Q_cr", "T_max", "phi at T_max", "folds", "note"]
    if not any(r[-1] for r in table):  # every path completed: no notes
        header, table = header[:-1], [r[:-1] for r in table]
    lines += format_table(header, table, left=(6,))
    if folds:
        lines.append("phi-folds (turning points of phi along the path; phi and phi + 4 pi are the "
                     "same configuration)")
        lines += format_table(["st", "phi", "phi mod 4 pi", "Q", "T", "status"], folds, left=(5,))
        lines += legend("status", STATUS_WORDS, {f[-1] for f in folds})
    lines += [f"note at st = {r['st']:g}: {r['note']}" for r in rows if r.get("note")]
    contact = [r for r in rows if "radius" in r and r.get("complete")]
    if contact:
        lines += wrap(f"self-contact of a rod of radius {contact[0]['radius']:g} L (the first along the "
                      "path; s1, s2: where on the rod, as fractions of its length; 'yes': the twist "
                      "reaches the value before the rod touches itself; folds in the order of the "
                      "fold table)")
        table = []
        for r in contact:
            c = r["contact"]
            yes = {True: "yes", False: "no"}
            before_folds = " ".join(yes[f["before_contact"]] for f in r["phi_folds"]) or "-"
            first = [yes[r["Q_cr_before_contact"]], yes[r["T_max_before_contact"]], before_folds]
            if c is None:
                table.append([f"{r['st']:g}", "none", "-", "-", "-", "-", "-", *first])
            else:
                table.append([f"{r['st']:g}", fixed(c["phi"], 8), fixed(c["Q"], 10), fixed(c["T"], 8),
                              f"{c.get('s1', math.nan):.6f}", f"{c.get('s2', math.nan):.6f}",
                              c["status"], *first])
        lines += format_table(["st", "phi at contact", "Q", "T", "s1", "s2", "status", "Q_cr first",
                               "T_max first", "folds first"], table, left=(6, 9))
    return lines


# the names of valrod.paper.reproduce.figures(), listed here so that --help needs no numerics
# (tests/test_cli.py checks that the two lists agree)
FIGURES = ("fig1", "fig4a", "fig4b", "fig5", "fig6a", "fig6b", "fig7", "fig8", "fig9", "fig10", "table2",
           "chart")


@main.command(many=("--only",))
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


SWEEP_TASKS = ("critical", "twist", "slacken", "solve", "chart")  # studies.tasks.CLI_TASKS, not imported


class _SweepGroup(click.Group):
    """The sweep subcommands, built from valrod.studies.tasks only when one is asked for (the
    registry's import is ~10 ms that no other command needs)."""

    command_class = Command

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(SWEEP_TASKS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in SWEEP_TASKS:
            return None
        if cmd_name not in self.commands:
            self.add_command(_sweep_command(cmd_name))
        return self.commands[cmd_name]


@main.group(cls=_SweepGroup)
def sweep() -> None:
    """Run a study for every point of a grid of inputs, one result file per case, resumable.

    'valrod sweep critical --st 1.2:3:0.2 --alpha 0.5 1 2 --out DIR': every option takes one
    or more values, and ranges START:STOP:STEP (STOP included); the cases are the product of
    the values. Each case's result is written to DIR/cases as soon as it finishes, and
    DIR/results.csv at the end; running the same command again runs only the cases without
    a result (--retry-failed also those that failed). Read the results in Python with
    valrod.sweep.load(DIR) (a pandas DataFrame).
    """


def _sweep_command(name: str) -> click.Command:
    from valrod.studies.tasks import TASKS

    task = TASKS[name]
    opts = {inp.name: "--" + inp.name.replace("_", "-") for inp in task.inputs}
    params: list[click.Parameter] = []
    for inp in task.inputs:
        kind = {"real": "numbers", "angle": "angles in rad (4pi, pi/2 allowed)", "count": "whole numbers"}
        default = ("required" if inp.required else "default: none" if inp.default is None
                   else f"default: {inp.default:g}")
        params.append(click.Option([opts[inp.name]], multiple=True, type=str, metavar="VALUE...",
                                   help=f"{inp.help} One or more {kind[inp.kind]} or ranges "
                                        f"START:STOP:STEP [{default}]."))
    params += [
        click.Option(["--out"], type=str, required=True, metavar="DIR",
                     help="Directory of the sweep: DIR/cases (one file per case), DIR/results.csv; "
                          "created if missing; a directory of an earlier run of this task resumes it."),
        click.Option(["--json", "as_json"], is_flag=True,
                     help="Print one JSON object (cases, done_before, ran, failed, out, ...) and no "
                          "progress bar."),
        click.Option(["--retry-failed"], is_flag=True,
                     help="Run again the cases whose earlier run failed (they are kept otherwise)."),
    ]

    def run(out: str, as_json: bool, retry_failed: bool, workers: int | None, jobs: int | None,
            scheduler: str | None, dask_local: int | None, connect_timeout: float, **axes: Any) -> int:
        return _run_sweep(name, opts, out, as_json, retry_failed, workers, jobs, scheduler, dask_local,
                          connect_timeout, axes)

    cmd = Command(name, params=params, callback=run, help=f"Sweep {task.summary}.",
                  short_help=task.summary, many=tuple(opts.values()), is_value=is_sweep_value)
    where_options(cmd)
    return cmd


def _run_sweep(name: str, opts: dict[str, str], out: str, as_json: bool, retry_failed: bool,
               workers: int | None, jobs: int | None, scheduler: str | None, dask_local: int | None,
               connect_timeout: float, axes: dict[str, tuple[str, ...]]) -> int:
    from valrod.io import output
    from valrod.studies import sweeps
    from valrod.studies.tasks import TASKS

    command = f"sweep {name}"
    task = TASKS[name]
    grid: dict[str, list[Any]] = {}
    for inp in task.inputs:
        texts = axes.get(inp.name) or ()
        if not texts:
            if inp.required:
                fail_usage(command, f"{opts[inp.name]} is required: give one or more values or a range "
                                    "START:STOP:STEP")
            continue
        values: list[Any] = []
        for text in texts:
            try:
                values += sweeps.parse_values(text, inp.kind)
            except ValueError as exc:
                fail_usage(command, f"{opts[inp.name]}: {exc}")
        grid[inp.name] = values
    try:
        plan = sweeps.plan(task, grid, out, retry_failed)
    except ValueError as exc:
        fail_usage(command, str(exc))
        return EXIT_USAGE
    with where(command, workers, jobs, scheduler, dask_local, connect_timeout) as (executor, n):
        if executor is None and n is None:
            n = os.cpu_count() or 1
        try:  # the directory is this task's, or one line and exit 2 (another sweep claimed it)
            sweeps.claim(plan)
        except ValueError as exc:
            fail_usage(command, str(exc))
        click.echo(f"{command}: {plan.message}", err=True)
        try:
            res = sweeps.run(plan, executor=executor, workers=n, progress=not as_json)
        except (OSError, ValueError) as exc:  # a result file could not be written or read back
            click.echo(f"valrod {command}: error: {exc}", err=True)
            return EXIT_FAILED
    if as_json:
        click.echo(output.to_json(res.to_dict()))
    else:
        click.echo(f"{command}: {plural(res.cases, 'case')} in {res.out}: {res.done_before} done before, "
                   f"{res.ran} run now, {res.failed} failed, in {res.seconds:.1f} s")
        click.echo(f"  results: {res.out / sweeps.RESULTS_CSV} "
                   f"(valrod.sweep.load({str(res.out)!r}) in Python)")
    if res.interrupted is not None:
        import signal

        kept = res.done_before + res.ran
        click.echo(f"valrod {command}: interrupted by {res.interrupted}; the {kept} of "
                   f"{plural(res.cases, 'case')} that finished are kept in {res.out} (run the same command "
                   "again to finish)", err=True)
        return 128 + int(getattr(signal, res.interrupted, signal.SIGINT))
    if res.failed:
        shown = "; ".join(inputs_text(c) + f": {e}" for c, e in res.errors[:3])
        more = f"; {shown}" if shown else ""
        click.echo(f"valrod {command}: {res.failed} of {plural(res.cases, 'case')} failed{more} (errors and "
                   f"tracebacks in {res.out / sweeps.CASES}; --retry-failed runs them again)", err=True)
        return EXIT_FAILED
    if res.incomplete:  # as critical and the path commands: values cut short are not results
        click.echo(f"valrod {command}: {res.incomplete} of {plural(res.cases, 'case')} did not complete "
                   "(complete = False in results.csv; the reason or stop column says why)", err=True)
        return EXIT_FAILED
    return EXIT_OK


# names that tests and earlier code import from valrod.cli
_describe = solve.describe
_where = where

# python -m valrod.cli runs __main__; named here like every subpackage's modules
__getattr__ = lazy_submodules(__name__, ("__main__",))
