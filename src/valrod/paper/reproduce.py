"""Recompute the paper's table and figures: data (CSV), figures (PNG, SVG, PDF), report.

Each figure declares the datasets it needs; a dataset is one computed branch (or a
table), written to ``DIR/data/NAME.csv`` with its JSON sidecar. ``run(only=...)``
computes only what the chosen figures need, so one figure can be redrawn without
recomputing the others. Independent datasets are computed in parallel processes.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from valrod import __version__, interrupts
from valrod.io.files import write_files, write_text
from valrod.paper.published import TABLE2_ST
from valrod.paper.report import Figure, Result, table2_lines, write_report
from valrod.paths.branch import Branch, cell

PI = math.pi
FIG4A_ST = (1.25, 1.5, 2.0, 2.5)
FIG4B_ST = (3.5, 4.0, 6.0, 9.0)  # st = 3 itself is a branch point at O: no unique path
FIG7_EXTRA_ST = (1.5, 2.5, 3.5, 4.5, 5.5)
FIG8_PHI = (0.0, PI, 2 * PI, 3 * PI, 4 * PI)
FIG8_PHI_NAMES = ("0", "pi", "2pi", "3pi", "4pi")


# ------------------------------------------------------------------ dataset recipes
# Each dataset is one call (task, inputs) for valrod.studies.runner. No figure shows the
# topology of a path (Tw, Wr, Lk: a third of the run's work, the writhe of every row) or its
# pull P, so the paths leave those columns out (valrod.geometry.topology.branch_columns
# computes them from the files); thickness likewise. Recipes: the twist paths, the
# slackening paths and the critical rows are the public tasks of valrod.studies.tasks (the
# ones valrod critical and valrod sweep run); the two branches that start from another one
# are recipes of their own.
def _b1_branch() -> dict[str, Any]:
    """The spatial branch leaving the planar branch phi = 0 at B1 (st = 3)."""
    from valrod.studies.loading import branch_from_point, slacken_path

    planar = slacken_path(0.0, st_max=3.5, classify=False, topology=False)
    row = planar.specials("branch_point")[0].index
    return {"branch": branch_from_point(planar, row, 1, bounds=(1.001, 10.0), topology=False)}


def _loop_branch() -> dict[str, Any]:
    """The planar loop branch at phi = 2 pi (no inflection point), through B2 at st = 3."""
    from valrod.paths.continuation import ContinuationOptions as CO
    from valrod.studies.loading import assemble, follow, twist_path

    # for st > 3 the loop at +2 pi is on the phi < 0 start
    br = twist_path(4.0, classify=False, topology=False)
    loop = next(sp for sp in br.specials("planar") if sp.info.get("loop") and sp.phi > 0)
    eq = br.equilibrium(loop.index)
    opts = CO(bounds=(2.0, 10.0), max_force=600.0)
    halves = [follow(eq, "st", d, opts, None)[0] for d in (1, -1)]
    return {"branch": assemble("st", 1.0, halves, {"study": "planar loop", "inputs": {"phi": 2 * PI},
                                                   "stop": [], "complete": True}, topology=False)}


def _slacken_inputs(phi: float) -> dict[str, Any]:
    marks = {PI: (1.5, 4.05, 10.0), 3 * PI: (1.5, 1.275)}.get(phi, ())
    # the upper branches only as far as the figures need: Fig. 8 shows T < 60, Fig. 10 the
    # tight loop at st = 1.275 (T ~ 200)
    force = {3 * PI: 300.0, 4 * PI: 100.0}.get(phi, 600.0)
    return {"phi": phi, "max_force": force, "milestones": marks, "topology": False}


def dataset_recipes() -> dict[str, tuple[Any, dict[str, Any]]]:
    """Name -> (task, inputs) computing it: a task function of valrod.studies.tasks or a
    top-level function (so that it runs in workers); a branch dataset's value is its outputs'
    "branch"."""
    from valrod.studies.tasks import clamped_task, critical_task, slacken_task, twist_task

    r: dict[str, tuple[Any, dict[str, Any]]] = {}
    for st in sorted(set(FIG4A_ST + FIG4B_ST)):
        # one direction: the path O-A-B-C-D of the paper (the other is its mirror image);
        # for st > 3 the paper's A is a minimum of phi, so that path starts towards phi < 0
        r[f"twist_st{st:g}"] = (twist_task, {"st": st, "direction": "paper", "topology": False,
                                          "milestones": (12.0,) if st == 1.25 else ()})
    for phi, name in zip(FIG8_PHI, FIG8_PHI_NAMES):
        r[f"slacken_phi{name}"] = (slacken_task, _slacken_inputs(phi))
    r["spatial_b1"] = (_b1_branch, {})
    r["loop_2pi"] = (_loop_branch, {})
    r["clamped"] = (clamped_task, {"st_max": 10.0})
    for st in sorted(set(TABLE2_ST + FIG7_EXTRA_ST)):
        r[f"critical_st{st:g}"] = (critical_task, {"st": st})
    for kind in CHART_KINDS:
        r[f"chart_{kind}"] = (_chart_part, {"kind": kind})
    return r


# The stability chart (not in the paper, issue 11): its curves over st in CHART_RANGE, each
# kind its own dataset, and the stable equilibria counted at COUNT_ST
CHART_RANGE = (1.2, 20.0)
CHART_KINDS = ("Q_fold", "phi_fold")
# counted on the (classified, paper-direction) twist paths that Figs. 4-6 compute anyway
COUNT_ST = tuple(sorted(set(FIG4A_ST + FIG4B_ST)))


def _chart_part(kind: str) -> Any:
    """The chart's curves of one kind over CHART_RANGE, landing on the st of Table 2."""
    from valrod.studies.chart import chart, default_marks, default_seeds

    lo, hi = CHART_RANGE
    return chart(lo, hi, at=default_marks(lo, hi), seed_at=default_seeds(lo, hi), kinds=(kind,))


def dataset_value(outputs: Any) -> Any:
    """The dataset a task's outputs give: the branch of a path task, else the outputs (a row,
    or a chart)."""
    return outputs["branch"] if isinstance(outputs, dict) and "branch" in outputs else outputs


# ------------------------------------------------------------------ figures
def _twists(data: dict[str, Any], sts: Sequence[float]) -> list[Branch]:
    return [data[f"twist_st{st:g}"] for st in sts]


def _draw_load(data: dict[str, Any], out: Path, name: str, sts: Sequence[float], y: str) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    from valrod import plots

    brs = _twists(data, sts)
    labels = [rf"$\bar s_t = {st:g}$" for st in sts]
    small = _small_curves(brs, y)
    if small:  # a second panel magnifies the curves that the first squashes
        fig, (ax, zoom) = plt.subplots(1, 2, figsize=(12, 5), width_ratios=(1.25, 1))
    else:
        fig, ax = plt.subplots(figsize=(7.5, 5))
    colors = [f"C{j}" for j in range(len(brs))]
    plots.load_deflection(brs, x="phi", y=y, ax=ax, labels=labels, colors=colors,
                          names=[paper_points(br) for br in brs])
    if small:
        plots.load_deflection([brs[j] for j in small], x="phi", y=y, ax=zoom,
                              labels=[labels[j] for j in small], colors=[colors[j] for j in small],
                              names=[paper_points(brs[j]) for j in small])
        ax.set_title("(i) all paths", fontsize="medium")
        zoom.set_title("(ii) " + ", ".join(labels[j] for j in small) + f": ${y}$ magnified",
                       fontsize="medium")
    _save(fig, out, name)
    return {f"st={st:g}": _path_numbers(br) for st, br in zip(sts, brs)}


def _small_curves(brs: Sequence[Branch], y: str, share: float = 0.35) -> list[int]:
    """Indices of the branches whose range of y is below ``share`` of the widest range (they
    would look flat beside it); none if that leaves fewer than one wide branch."""
    spans = [float(np.nanmax(br[y]) - np.nanmin(br[y])) for br in brs]
    small = [j for j, v in enumerate(spans) if v < share * max(spans)]
    return small if len(small) < len(brs) else []


def paper_points(br: Branch) -> dict[int, str]:
    """Rows of the paper's points on a twist path O-A-B-C-D (section 6.1): O the start at
    phi = 0, A the first phi-fold, B the loop at phi = 2 pi, C the first phi-fold after B, D
    the planar return at phi = 4 pi that ends the path; each only if the path has it."""
    pts = {0: "O"}
    folds = sorted(br.specials("fold"), key=lambda f: f.index)
    loop = next((sp for sp in br.specials("planar") if sp.info.get("loop")), None)
    if folds:
        pts[folds[0].index] = "A"
    if loop is not None:
        pts[loop.index] = "B"
        after = [f for f in folds if f.index > loop.index]
        if after:
            pts[after[0].index] = "C"
    end = planar_return(br)
    if end is not None:
        pts[end] = "D"
    return pts


def planar_return(br: Branch, tol: float = 1e-6) -> int | None:
    """Row of point D, the planar state at phi = +-4 pi where the path ends (None if it does
    not get there): the last row, or a planar special point, whichever is nearer 4 pi."""
    phi = np.asarray(br["phi"], float)
    rows = [sp.index for sp in br.specials("planar") if not sp.info.get("loop")] + [len(br) - 1]
    i = min(rows, key=lambda r: abs(abs(phi[r]) - 4 * PI))
    return i if i > 0 and abs(abs(phi[i]) - 4 * PI) <= tol * 4 * PI else None


def _path_numbers(br: Branch) -> dict[str, Any]:
    from valrod.studies.loading import critical_values

    c = critical_values(br)
    return {"Q_cr": c["Q_cr"], "phi_at_Q_cr": c["phi_at_Q_cr"], "T_max": c["T_max"],
            "phi_at_T_max": c["phi_at_T_max"],
            "phi_folds": [(f["phi"], f["Q"], f["T"]) for f in c["phi_folds"] or []], "points": len(br),
            "reason": c["reason"]}


def _fig5_states(br: Branch, phi_b: float = 12.0) -> list[tuple[str, int]]:
    """Rows of the st = 1.25 path for the paper's Fig. 5: O (phi = 0), phi = phi_b (12, on
    O-A), A, B (the loop at 2 pi), C and D (the planar return at 4 pi, the end of the path)."""
    pts = {name: row for row, name in paper_points(br).items()}
    missing = [p for p in "OABCD" if p not in pts]
    if missing:
        raise ValueError(f"the path lacks the paper's point(s) {', '.join(missing)}")
    phi = np.asarray(br["phi"], float)
    on_oa = [i for i in plots_rows(br, phi_b) if i <= pts["A"]]
    if not on_oa:
        raise ValueError(f"the path does not pass phi = {phi_b:g} between O and A")
    return [(r"(a) O: $\phi(1) = 0$", pts["O"]), (rf"(b) $\phi(1) = {phi_b:g}$", on_oa[0]),
            (rf"(c) A: $\phi(1) = {phi[pts['A']]:.4f}$", pts["A"]),
            (r"(d) B: $\phi(1) = 2\pi$", pts["B"]),
            (rf"(e) C: $\phi(1) = {phi[pts['C']]:.4f}$", pts["C"]),
            (r"(f) D: $\phi(1) = 4\pi$", pts["D"])]


def plots_rows(br: Branch, phi: float) -> list[int]:
    """Rows where the path passes phi (the nearest row of each crossing, path order)."""
    from valrod.plots import nearest_rows

    return nearest_rows(br, phi, "phi")


def _draw_fig5(data: dict[str, Any], out: Path) -> dict[str, Any]:
    from valrod import plots

    br = data["twist_st1.25"]
    picks = _fig5_states(br)
    eqs = [br.equilibrium(i) for _, i in picks]
    fig = plots.rod_grid(eqs, titles=[t for t, _ in picks], ncols=3)
    _save(fig, out, "fig5", layout=False)
    _write_rows(out / "data" / "fig5_states.csv", br, [i for _, i in picks], [t for t, _ in picks])
    return {t: {"phi": float(br["phi"][i]), "Q": float(br["Q"][i]), "T": float(br["T"][i])} for t, i in picks}


def _draw_fig7(data: dict[str, Any], out: Path) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    rows = sorted((data[k] for k in data if k.startswith("critical_st")), key=lambda r: r["st"])
    st = np.array([r["st"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(st, [_num(r["Q_cr"]) for r in rows], "o-", color="C0", label=r"$\bar Q_{cr}$")
    ax.set_xlabel(r"$\bar s_t$")
    ax.set_ylabel(r"$\bar Q_{cr}$")
    ax2 = ax.twinx()
    ax2.plot(st, [_num(r["T_max"]) for r in rows], "s-", color="C3", label=r"$\bar T_{max}$")  # solid:
    # line styles mean stability everywhere, and these are values of stable states
    ax2.set_yscale("log")
    ax2.set_ylabel(r"$\bar T_{max}$ (log scale)", color="C3")
    ax.set_ylabel(r"$\bar Q_{cr}$", color="C0")
    ax2.legend(ax.get_lines() + ax2.get_lines(),
               [r"$\bar Q_{cr}$ (left axis)", r"$\bar T_{max}$ (right axis)"], loc="upper right",
               fontsize="small")
    ax.grid(alpha=0.3)
    _save(fig, out, "fig7")
    _write_table(out / "data" / "fig7.csv", rows, ("st", "Q_cr", "phi_at_Q_cr", "T_max", "phi_at_T_max"))
    return {f"st={r['st']:g}": {"Q_cr": r["Q_cr"], "T_max": r["T_max"]} for r in rows}


def _fig8_branches(data: dict[str, Any]) -> tuple[list[Branch], list[str]]:
    brs, labels = [], []
    for phi_name, tex in zip(FIG8_PHI_NAMES, ("0", r"\pi", r"2\pi", r"3\pi", r"4\pi")):
        brs.append(data[f"slacken_phi{phi_name}"])
        labels.append(rf"$\phi(1) = {tex}$")
    brs.append(data["spatial_b1"])
    labels.append(r"$\phi(1) = 0$, spatial branch from $B_1$")
    brs.append(data["loop_2pi"])
    labels.append(r"$\phi(1) = 2\pi$, planar loop")
    return brs, labels


def _fig8_names(brs: Sequence[Branch]) -> list[dict[int, str]]:
    """The paper's B1 (st = 3 on phi = 0, where the spatial branch leaves) and B2 (st = 3 on
    phi = 2 pi, where the planar loop branch meets it) on each branch of Fig. 8."""
    names: list[dict[int, str]] = []
    for br in brs:
        phi = float(br["phi"][0])
        name = "B1" if abs(phi) < 1e-9 else ("B2" if abs(phi - 2 * PI) < 1e-6 else None)
        rows = [sp.index for sp in br.specials("branch_point") if abs(sp.st - 3.0) < 1e-3]
        if name and not rows and abs(float(br["st"][0]) - 3.0) < 1e-3:
            rows = [0]  # the spatial branch starts at B1
        names.append({r: f"$B_{name[1]}$" for r in rows} if name else {})
    return names


def _draw_fig8(data: dict[str, Any], out: Path) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    from valrod import plots

    brs, labels = _fig8_branches(data)
    fig, ax = plt.subplots(figsize=(8, 5.5))
    plots.load_deflection(brs, x="st", y="T", ax=ax, labels=labels, names=_fig8_names(brs))
    ax.set_ylim(-45, 60)
    _save(fig, out, "fig8")
    nums: dict[str, Any] = {}
    for lab, br in zip(labels, brs):
        nums[lab] = {"branch_points": [(sp.st, sp.T) for sp in br.specials("branch_point")],
                     "st_limits": [(sp.st, sp.T) for sp in br.specials("fold")], "points": len(br)}
    return nums


def _draw_shapes(data: dict[str, Any], out: Path, name: str, key: str,
                 picks: Callable[[Branch], list[tuple[str, int]]]) -> dict[str, Any]:
    from valrod import plots

    br = data[key]
    chosen = picks(br)
    fig = plots.rod_grid([br.equilibrium(i) for _, i in chosen], titles=[t for t, _ in chosen])
    _save(fig, out, name, layout=False)
    _write_rows(out / "data" / f"{name}_states.csv", br, [i for _, i in chosen], [t for t, _ in chosen])
    return {t: {"st": float(br["st"][i]), "Q": float(br["Q"][i]), "T": float(br["T"][i])} for t, i in chosen}


def _first_row(br: Branch, st: float) -> int:
    return next(i for i in range(len(br)) if abs(br["st"][i] - st) < 1e-9)


def _fig9_picks(br: Branch) -> list[tuple[str, int]]:
    return [(rf"({c}) $\bar s_t = {st:g}$", _first_row(br, st)) for c, st in zip("abc", (1.5, 4.05, 10.0))]


def _fig10_picks(br: Branch) -> list[tuple[str, int]]:
    fold = br.specials("fold")[0]
    upper = next(i for i in range(fold.index, len(br)) if abs(br["st"][i] - 1.275) < 1e-9)
    return [(r"(a) $\bar s_t = 1.5$", _first_row(br, 1.5)),
            (rf"(b) $\bar s_t = {fold.st:.5f}$ (limit)", fold.index),
            (r"(c) $\bar s_t = 1.275$, upper branch", upper)]


def _draw_fig1(data: dict[str, Any], out: Path) -> dict[str, Any]:
    """Fig. 1 as compressive force -T on a log scale, so both paths show over their range
    (VAL: 4 pi^2 down to 0.76; fixed length: up to ~400); colour tells the paths apart, line
    style their stability (the VAL rod's is computed; the fixed-length rod's is not)."""
    import matplotlib.pyplot as plt

    from valrod import plots

    br = data["clamped"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    st = np.asarray(br["st"], float)
    val = ("C0", "VAL elastica, $-TL^2/EI$ (softening)", br.stable, -np.asarray(br["T"], float))
    fixed = ("C1", "fixed total arc length, $-Tl^2/EI$ (hardening)", np.full(len(br), np.nan),
             -np.asarray(br["T_fixed"], float))
    for color, label, stable, y in (val, fixed):
        for k, (state, xs, ys) in enumerate(plots.stability_runs(*plots.smooth_curve(stable, st, y))):
            ax.plot(xs, ys, color=color, linewidth=1.4, gid=f"valrod-fig1:{state}",
                    label=label if k == 0 else "_nolegend_", **plots.STYLE[state])
    ax.plot([1.0], [4 * PI**2], "o", color="0.2", markersize=4, zorder=3)
    plots.label_point(ax, 1.0, 4 * PI**2, r"$4\pi^2$ (clamped Euler load)", towards=0.25 * PI)
    for i in (sp.index for sp in br.specials("branch_point")):
        ax.plot([st[i]], [-br["T"][i]], "s", color="C0", markerfacecolor="white", markersize=5, zorder=3)
        plots.label_point(ax, float(st[i]), float(-br["T"][i]), "$B_1$", color="C0", towards=-0.5 * PI)
    ax.set_yscale("log")
    ax.set_xlabel(r"$\bar s_t$ = arc length / span")
    ax.set_ylabel(r"compressive axial force $-\bar T$ (log scale)")
    handles, texts = ax.get_legend_handles_labels()
    for state in plots.STYLE:
        if any(str(ln.get_gid()).endswith(":" + state) and plots.in_view(ln, ax) for ln in ax.get_lines()):
            handles.append(plt.Line2D([], [], color="0.2", linewidth=1.0, **plots.STYLE[state]))
            texts.append(plots.STYLE_NAMES[state])
    ax.legend(handles, texts, loc="lower left", fontsize="small")
    ax.grid(alpha=0.3, which="both")
    _save(fig, out, "fig1")
    return {"T_VAL(st=10)": float(br["T"][-1]), "T_fixed(st=10)": float(br["T_fixed"][-1])}


def figures() -> dict[str, Figure]:
    f4a = tuple(f"twist_st{st:g}" for st in FIG4A_ST)
    f4b = tuple(f"twist_st{st:g}" for st in FIG4B_ST)
    crit = tuple(f"critical_st{st:g}" for st in sorted(set(TABLE2_ST + FIG7_EXTRA_ST)))
    f8 = tuple(f"slacken_phi{n}" for n in FIG8_PHI_NAMES) + ("spatial_b1", "loop_2pi")
    return {
        "fig1": Figure("fig1", "Axial force against st for the VAL rod (T L^2/EI, span L fixed) and the "
                       "fixed-length rod (T l^2/EI, its length l fixed, end shortening 1 - 1/st); both "
                       "start near the clamped Euler load -4 pi^2", ("clamped",), _draw_fig1),
        "fig4a": Figure("fig4a", f"st = {_list(FIG4A_ST)}, each path from O in the paper's direction; "
                        "stability from the direct conjugate-point test", f4a,
                        lambda d, o: _draw_load(d, o, "fig4a", FIG4A_ST, "Q")),
        "fig4b": Figure("fig4b", f"st = {_list(FIG4B_ST)} (st = 3 itself starts at the branch point B1, so "
                        "3.5 stands for the lower end of the range)", f4b,
                        lambda d, o: _draw_load(d, o, "fig4b", FIG4B_ST, "Q")),
        "fig5": Figure("fig5", "st = 1.25: (a) phi = 0, (b) phi = 12, (c) the phi-fold A, (d) the loop at "
                       "phi = 2 pi, (e) the phi-fold C, (f) the planar return at phi = 4 pi",
                       ("twist_st1.25",), _draw_fig5),
        "fig6a": Figure("fig6a", "the paths of fig4a, axial force against twist", f4a,
                        lambda d, o: _draw_load(d, o, "fig6a", FIG4A_ST, "T")),
        "fig6b": Figure("fig6b", "the paths of fig4b, axial force against twist", f4b,
                        lambda d, o: _draw_load(d, o, "fig6b", FIG4B_ST, "T")),
        "fig7": Figure("fig7", f"the st of Table 2 and st = {_list(FIG7_EXTRA_ST)}; T_max on a log scale",
                       crit, _draw_fig7),
        "fig8": Figure("fig8", "the five slackening paths from st = 1.01, the spatial branch leaving phi = 0 "
                       "at B1 and the planar loop branch (phi = 2 pi) through B2", f8, _draw_fig8),
        "fig9": Figure("fig9", "phi(1) = pi: st = 1.5, 4.05, 10", ("slacken_phipi",),
                       lambda d, o: _draw_shapes(d, o, "fig9", "slacken_phipi", _fig9_picks)),
        "fig10": Figure("fig10", "phi(1) = 3 pi: st = 1.5, the st-limit, st = 1.275 on the upper branch",
                        ("slacken_phi3pi",),
                        lambda d, o: _draw_shapes(d, o, "fig10", "slacken_phi3pi", _fig10_picks)),
        "table2": Figure("table2", "Q_cr is the largest torque of the twist path, T_max its largest tension "
                         "(the planar loop)", tuple(f"critical_st{st:g}" for st in TABLE2_ST), _draw_table2),
        "chart": Figure("chart", "not in the paper: the stability chart. Left, the fold curves in (st, phi "
                        "mod 4 pi), every region labelled by its number of stable equilibria (st and phi "
                        f"imposed, counted from the twist paths at st = {_list(COUNT_ST)}); right, Q_cr(st) "
                        "and T_max(st), marked at the st of Table 2 (valrod chart --figure)",
                        (*(f"chart_{k}" for k in CHART_KINDS), *(f"twist_st{st:g}" for st in COUNT_ST)),
                        _draw_chart),
    }


def _draw_chart(data: dict[str, Any], out: Path) -> dict[str, Any]:
    from valrod import plots
    from valrod.studies.chart import Chart, shifted_curve

    parts = [data[f"chart_{k}"] for k in CHART_KINDS]
    curves: list[Any] = []
    for part in parts:
        curves += [shifted_curve(c, len(curves)) for c in part.curves]
    ch = Chart(parts[0].alpha, curves, parts[0].seeds, sum(p.seconds for p in parts),
               meta=dict(parts[0].meta))
    from valrod.studies.chart import counts_on_path

    counts = [counts_on_path(data[f"twist_st{st:g}"]) for st in COUNT_ST]
    fig = plots.chart_figure(ch, counts=counts)
    _save(fig, out, "chart", layout=False)
    q_cr = ch.of("Q_cr")[0] if ch.of("Q_cr") else None
    values: dict[str, float] = {}
    for p in q_cr.points if q_cr is not None else []:
        # the two states at a switch have the same st and Q: one entry, the first
        values.setdefault(f"st = {p.st:g}" if p.landed != "switch" else f"switch at st = {p.st:.10g}", p.Q)
    return {"Q_cr": values,
            "stable equilibria": {f"st = {r['st']:g}": [iv["count"] for iv in r["intervals"]]
                                  for r in counts}}


def _list(values: Sequence[float]) -> str:
    """st values for a caption: '1.25, 1.5, 2, 2.5'."""
    return ", ".join(f"{v:g}" for v in values)


def _num(v: float | None) -> float:
    """A critical value for a plot: a path that did not complete has none (a gap)."""
    return math.nan if v is None else float(v)


def _draw_table2(data: dict[str, Any], out: Path) -> dict[str, Any]:

    rows = [data[f"critical_st{st:g}"] for st in TABLE2_ST]
    cols = ("st", "Q_cr", "phi_at_Q_cr", "T_max", "phi_at_T_max")
    _write_table(out / "table2.csv", rows, cols)
    nums = table2_numbers(rows)
    write_text(out / "table2.md", "\n".join(table2_lines(nums)))
    return nums


def table2_numbers(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Table 2's numbers per st from ``critical_values`` rows (Q, T scaled as in eq. 12, phi in rad)."""
    keys = ("Q_cr", "phi_at_Q_cr", "T_at_Q_cr", "T_max", "phi_at_T_max", "reason")
    return {f"st={r['st']:g}": {k: r.get(k) for k in keys} for r in rows}


# ------------------------------------------------------------------ files
#: Figure file formats: PNG for the report and screens (300 dpi), SVG and PDF for print.
FIGURE_FORMATS = ("png", "svg", "pdf")
DPI = 300


def _save(fig: Any, out: Path, name: str, layout: bool = True) -> None:
    """Lay out, place the labels in the final geometry, write PNG/SVG/PDF atomically."""
    import matplotlib.pyplot as plt

    from valrod import plots

    if layout:
        fig.tight_layout()
    plots.tidy(fig)
    for ext in FIGURE_FORMATS:
        write_files([(out / f"{name}.{ext}", partial(fig.savefig, format=ext, dpi=DPI))], binary=True)
    plt.close(fig)


def _write_table(path: Path, rows: list[dict[str, Any]], cols: Sequence[str]) -> None:
    import csv

    def write(fh: Any) -> None:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([repr(float(r[c])) for c in cols])

    write_files([(path, write)])


def _write_rows(path: Path, br: Branch, rows: list[int], titles: list[str]) -> None:
    import csv

    def write(fh: Any) -> None:
        w = csv.writer(fh)
        w.writerow(("title", "row", "st", "phi", "Q", "T", "stable"))
        for t, i in zip(titles, rows):
            w.writerow((t, i, repr(float(br["st"][i])), repr(float(br["phi"][i])), repr(float(br["Q"][i])),
                        repr(float(br["T"][i])), cell("stable", br.stable[i])))

    write_files([(path, write)])


def _store(out: Path, name: str, value: Any) -> None:
    from valrod.io.output import to_json
    from valrod.studies.chart import Chart, write_chart

    if isinstance(value, Branch):
        value.to_csv(out / "data" / f"{name}.csv")
    elif isinstance(value, Chart):
        write_chart(value, out / "data" / f"{name}.csv")
    else:
        write_text(out / "data" / f"{name}.json", to_json(value))


MANIFEST = "valrod-reproduce.json"


def check_output_dir(out: Path, force: bool = False) -> dict[str, Any]:
    """The directory's manifest of earlier valrod runs ({} for a new or empty directory).

    A directory that holds files valrod did not write (no manifest) is refused unless
    ``force``: its files would be overwritten and stale ones mixed into the report.
    ValueError (one line) for a path that is not a directory or a damaged manifest.
    """
    from valrod.io.files import read_json

    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is not a directory")
    if not out.exists() or not any(out.iterdir()):
        return {}
    man = out / MANIFEST
    if not man.exists():
        if force:
            return {}
        raise ValueError(f"{out} already holds files that valrod reproduce did not write; choose a new "
                         "directory, or --force to write into it anyway")
    data = read_json(man)
    if not (isinstance(data, dict) and isinstance(data.get("figures"), dict)
            and isinstance(data.get("runs"), dict)):
        raise ValueError(f"{man} is not a valrod reproduce manifest (remove the directory or use "
                         "another one)")
    return data


def run(out: str | Path = "reproduce", only: Sequence[str] | None = None, jobs: int | None = None,
        progress: Callable[[str], None] | None = None, force: bool = False, executor: Any = None) -> Result:
    """Compute the datasets the chosen figures need and write figures, data and report.

    ``out`` is a new directory, or one an earlier run wrote (its manifest lists which run
    made each figure; ``only`` replaces the chosen figures and keeps the others, and the
    report says which run each comes from). Any other non-empty directory is refused
    unless ``force``. The datasets run in ``jobs`` local processes (default: the number
    of cores) or on ``executor`` (a concurrent.futures executor or a Dask client).
    """
    import matplotlib

    matplotlib.use("Agg")
    figs = figures()
    chosen = list(only) if only else list(figs)
    unknown = [f for f in chosen if f not in figs]
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}; choose from {', '.join(figs)}")
    out = Path(out)
    manifest = check_output_dir(out, force)
    (out / "data").mkdir(parents=True, exist_ok=True)
    if not manifest:  # mark the directory as valrod's before anything else is written
        from valrod.io.output import to_json

        manifest = {"valrod_version": __version__, "runs": {}, "figures": {}}
        write_text(out / MANIFEST, to_json(manifest))
    from datetime import datetime

    run_id = datetime.now().isoformat(timespec="microseconds")
    t0 = time.perf_counter()
    recipes = dataset_recipes()
    needed = sorted({n for f in chosen for n in figs[f].needs})
    data: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    workers = max(1, jobs if jobs is not None else (os.cpu_count() or 1))
    numbers: dict[str, Any] = {}
    try:
        _compute(recipes, needed, workers, data, seconds, progress, executor,
                 draw=[(f, figs[f].needs) for f in chosen], out=out, numbers=numbers)
    except interrupts.Interrupted as exc:
        # keep the datasets that finished; the rest is not computed
        for n in needed:
            if n in data:
                _store(out, n, data[n])
        exc.partial = sorted(data)
        raise
    for n in needed:
        _store(out, n, data[n])
    from valrod.io.output import to_json

    numbers = {f: numbers[f] for f in chosen}  # in the figures' order
    for f in chosen:
        write_text(out / "data" / f"numbers_{f}.json", to_json(numbers[f]))
    for n in needed:
        write_text(out / "data" / f"seconds_{n}.json", to_json(seconds[n]))
    total = time.perf_counter() - t0
    result = Result(out, chosen, [], total, seconds, numbers)
    manifest = _record_run(out, manifest, run_id, chosen, figs, only is None)
    write_report(result, figs, manifest)
    result.files = [p for f in chosen for p in _files_of(out, f)]
    return result


def _compute(recipes: dict[str, tuple[Any, dict[str, Any]]], needed: list[str], workers: int,
             data: dict[str, Any], seconds: dict[str, float], progress: Callable[[str], None] | None,
             executor: Any = None, draw: Sequence[tuple[str, Sequence[str]]] = (), out: Path = Path("."),
             numbers: dict[str, Any] | None = None) -> None:
    """Fill data/seconds with the needed datasets (valrod.studies.runner.run) and draw each
    figure of ``draw`` (name, datasets it needs) into ``out`` on the same workers as soon as
    its datasets are in, its numbers into ``numbers``. Interrupted on a stop signal (what
    finished stays in data); a dataset or figure whose task raised raises its error here
    (RuntimeError, with the task's message)."""
    from valrod.studies import runner

    order = _heaviest_first(needed) if workers > 1 or executor is not None else list(needed)
    waiting = list(draw)
    drawn: list[str] = []  # the figure of each call after the datasets'

    def done(i: int, oc: runner.Outcome) -> None:
        name = order[i] if i < len(order) else drawn[i - len(order)]
        if not oc.ok:
            what = "dataset" if i < len(order) else "figure"
            raise RuntimeError(f"{what} {name}: {oc.error}")
        if i >= len(order):
            if numbers is not None:
                numbers[name] = oc.outputs
            return
        data[name], seconds[name] = dataset_value(oc.outputs), oc.stats["seconds"]
        if progress:
            progress(name)

    def then(i: int, oc: runner.Outcome) -> list[runner.Call]:
        ready = [item for item in waiting if all(n in data for n in item[1])]
        for item in ready:
            waiting.remove(item)
            drawn.append(item[0])
        return [(draw_figure, {"name": f, "out": str(out), "data": {n: data[n] for n in needs}})
                for f, needs in ready]

    runner.run([recipes[n] for n in order], executor=executor, workers=workers, done=done, then=then)


def draw_figure(name: str, out: str, data: dict[str, Any]) -> dict[str, Any]:
    """Draw one figure from its datasets into the directory ``out`` (a task for the workers:
    matplotlib's Agg backend); its numbers for the report."""
    import matplotlib

    matplotlib.use("Agg")
    return figures()[name].draw(data, Path(out))


def _files_of(out: Path, name: str) -> list[Path]:
    """The files a figure writes (its images or tables, its numbers)."""
    paths = [out / f"{name}.{ext}" for ext in (*FIGURE_FORMATS, "csv", "md")]
    return [p for p in paths if p.exists()] + [out / "data" / f"numbers_{name}.json"]


def _heaviest_first(names: list[str]) -> list[str]:
    weight = {"chart_Q_fold": 12, "chart_phi_fold": 12, "twist_st1.25": 10, "critical_st1.2": 10,
              "slacken_phi3pi": 8, "slacken_phi4pi": 8, "critical_st1.5": 6, "twist_st1.5": 6}
    return sorted(names, key=lambda n: -weight.get(n, 1))


def _record_run(out: Path, manifest: dict[str, Any], run_id: str, chosen: list[str],
                figs: dict[str, Figure], full: bool) -> dict[str, Any]:
    """The manifest with this run: which run made each figure (a full run replaces all)."""
    runs = {} if full else dict(manifest.get("runs", {}))
    made = {} if full else dict(manifest.get("figures", {}))
    runs[run_id] = {"valrod_version": __version__, "figures": chosen}
    made.update({f: run_id for f in chosen})
    made = {f: r for f, r in made.items() if f in figs and r in runs}
    runs = {r: v for r, v in runs.items() if r in made.values()}
    new = {"valrod_version": __version__, "runs": runs, "figures": made}
    from valrod.io.output import to_json

    write_text(out / MANIFEST, to_json(new))
    return new
