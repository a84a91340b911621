"""``valrod critical``: the critical torque Q_cr, T_max and the phi-folds of the twist path per st."""

from __future__ import annotations

import math
from typing import Any

import click

from valrod.cli.common import (
    ALPHA_HELP,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    FORCE_HELP,
    RADIUS_HELP,
    check_shapes_dir,
    continuation_options,
    fail_usage,
    guarded,
    plural,
    progress_bar,
    write_error,
)
from valrod.cli.params import REAL, Command, Count
from valrod.cli.tables import STATUS_WORDS, fixed, format_table, legend, wrap
from valrod.cli.workers import where, where_options


@click.command(cls=Command, many=("--st",))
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
    from valrod.interrupts import Interrupted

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

    check_shapes_dir("critical", shapes)
    try:  # bad input before a cluster is reached or started
        _check_inputs(st_list, alpha, radius)
    except ValueError as exc:
        bar.close()
        fail_usage("critical", str(exc))
    with where("critical", workers, jobs, scheduler, dask_local, connect_timeout) as (executor, n_workers):
        rows, code = guarded("critical", bar, compute)
    if rows is None:
        return code
    written, shapes_failed, shapes_code = _write_path_shapes(rows, shapes, force)
    if as_json:
        click.echo(output.to_json(rows))
    else:
        click.echo("\n".join(critical_tables(rows, alpha)))
        if shapes is not None and shapes_failed is None:
            click.echo(f"wrote the shapes of {plural(written, 'special point')} to {shapes}")
        click.echo(f"{plural(len(rows), 'path')} in {time.perf_counter() - t0:.2f} s")
    if shapes_failed is not None:
        click.echo(f"valrod critical: error: --shapes: {shapes_failed}", err=True)
    return _exit_code(rows, len(st_list), stopped, shapes_failed, shapes_code)


def _check_inputs(st_list: list[float], alpha: float, radius: float | None) -> None:
    """ValueError (one line) for a bad radius, st or alpha, or st = 1 (no twist path)."""
    from valrod.equilibrium.solver import validate_inputs

    if radius is not None:
        from valrod.geometry.contact import check_radius

        check_radius(radius)
    for st in st_list:
        validate_inputs(st, 0.0, alpha)
        if st == 1.0:
            raise ValueError("st must be > 1 for a twist path: at st = 1 the rod is straight")


def _write_path_shapes(rows: list[dict[str, Any]], shapes: str | None, force: bool
                       ) -> tuple[int, str | None, int]:
    """Take the shapes out of the rows and write them into ``shapes`` (if given): (shapes
    written, why writing failed or None, the exit code of that failure)."""
    from valrod.io import output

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
    return written, shapes_failed, shapes_code


def _exit_code(rows: list[dict[str, Any]], asked: int, stopped: Any, shapes_failed: str | None,
               shapes_code: int) -> int:
    """128 + a stop signal, the code of a --shapes failure, 1 for a path that failed or did not
    complete (each said in one line), else 0."""
    from valrod.interrupts import signal_name

    if stopped is not None:
        click.echo(f"valrod critical: interrupted by {signal_name(stopped.signum)}; kept the "
                   f"{len(rows)} of {plural(asked, 'row')} that finished", err=True)
        return int(stopped.exit_code)
    if shapes_failed is not None:
        return shapes_code
    failed = [r for r in rows if "error" in r]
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
