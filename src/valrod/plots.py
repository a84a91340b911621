"""Plots of branches and rod shapes (matplotlib; only the CLI and users import this module).

Every function draws on an optional ``ax`` (a new figure if None) and returns it, so the
plots compose in Jupyter:

- ``load_deflection``: any two columns of one or more branches against each other (paper
  Figs. 4, 6, 8); stable parts solid, unstable dashed, unknown dotted; special points marked
  and labelled.
- ``rod_3d``: the centreline of one equilibrium in 3D with the clamp and the sleeve, equal
  scales, optionally as a tube, with the material frame or a twist stripe (Figs. 5, 9, 10).
- ``rod_row``: a row of ``rod_3d`` panels titled "(a) phi(1) = 0", ...
- ``nearest_rows``: the rows where a path passes a given phi (or st); a path passes some
  values several times, so pick the crossing you mean.
- ``topology``: writhe, twist and link along a twist path against phi.

Styling conventions: ``STYLE`` (line styles by stability), ``AXIS_LABELS`` (the paper's
scaled symbols), ``special_label`` (text of a special point).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping, Sequence
from fractions import Fraction
from typing import Any, cast

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colors as mcolors
from matplotlib import ticker
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.text import Annotation, Text
from matplotlib.transforms import Bbox
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from scipy.interpolate import Akima1DInterpolator

from valrod.equilibrium.solver import Equilibrium, Shape
from valrod.paths.branch import Branch, SpecialPoint
from valrod.rod.equations import rotation_matrix

__all__ = ["STYLE", "STYLE_NAMES", "AXIS_LABELS", "special_label", "load_deflection", "smooth_curve",
           "tidy", "place_labels", "label_point", "in_view", "rod_3d", "rod_row", "rod_grid", "box_limits",
           "view_angles", "nearest_rows", "stability_runs", "PiLocator", "pi_formatter", "topology",
           "TOPOLOGY_CURVES"]

#: Line style by stability state (the paper: solid stable, dashed unstable).
STYLE: dict[str, dict[str, Any]] = {
    "stable": {"linestyle": "-"},
    "unstable": {"linestyle": "--"},
    "unknown": {"linestyle": ":"},
}

#: Axis labels with the paper's scaling (eq. 12); other columns are labelled by name.
AXIS_LABELS: dict[str, str] = {
    "phi": r"$\phi(1)$ [rad]",
    "st": r"$\bar s_t$",
    "Q": r"$\bar Q = QL/EI$",
    "T": r"$\bar T = TL^2/EI$",
    "end_shortening": r"end-shortening $d = 1 - L/l$",
    "T_fixed": r"$\bar T_l = Tl^2/EI$",
    "Q_fixed": r"$\bar Q_l = Ql/EI$",
    "arclength": "path arclength",
}

_LABELS = {
    "fold": "fold",
    "branch_point": "B",
    "Q_max": r"$\bar Q_{\max}$",
    "Q_min": r"$\bar Q_{\min}$",
    "T_max": r"$\bar T_{\max}$",
    "T_min": r"$\bar T_{\min}$",
    "endpoint": "end",
}
Q_CR_LABEL = r"$\bar Q_{cr}$"
_MARKERS = {"fold": "o", "branch_point": "s", "Q_max": "^", "Q_min": "v", "T_max": "^",
            "T_min": "v", "planar": "D", "endpoint": "o"}
_GID = "valrod-branch"


def special_label(sp: SpecialPoint) -> str:
    """Text for a special point: "fold", "B" (branch point), "loop", "planar", extrema."""
    if sp.kind == "planar":
        return "loop" if sp.info.get("loop") else "planar"
    return _LABELS.get(sp.kind, sp.kind)


# ----------------------------------------------------------------------------- load-deflection
def load_deflection(branches: Branch | Sequence[Branch], x: str = "phi", y: str = "Q",
                    ax: Axes | None = None, labels: Sequence[str] | None = None,
                    colors: str | Sequence[Any] | None = None, mark_special: bool = True,
                    annotate: bool = True, names: Sequence[Mapping[int, str]] | None = None,
                    smooth: bool = True, **line_kw: Any) -> Axes:
    """Column y against column x of each branch (paper Figs. 4, 6, 8).

    Stable rows solid, unstable dashed, unknown dotted: an interval between two rows takes
    the state they share, the known one if the other is unknown, and is split at its
    midpoint where the state flips between two known rows. Several branches get a legend
    (default labels from the fixed control); ``line_kw`` goes to ``Axes.plot``.

    ``names``: one mapping per branch, row -> text (the paper's O, A, B, ...); the row is
    marked and labelled with it, and generic labels of special points at the same place are
    left out. ``smooth``: draw a smooth curve through the rows (for drawing only, every row
    is a vertex of it) instead of straight segments. Labels are placed so that none overlaps
    another, the legend or the axes edge; call ``tidy(fig)`` again after a layout change.
    """
    brs = [branches] if isinstance(branches, Branch) else list(branches)
    if not brs:
        raise ValueError("branches is empty: pass a Branch or a list of Branches")
    for key in ("linestyle", "ls"):
        if key in line_kw:
            raise ValueError(f"{key!r} is set by stability; change plots.STYLE instead")
    if labels is not None and len(labels) != len(brs):
        raise ValueError(f"labels has {len(labels)} entries for {len(brs)} branches")
    if names is not None and len(names) != len(brs):
        raise ValueError(f"names has {len(names)} entries for {len(brs)} branches")
    for br in brs:
        for col in (x, y):
            if col not in br.columns:
                raise ValueError(f"column {col!r} is not in the branch; it has "
                                 f"{', '.join(br.columns)}")
    ax = ax if ax is not None else plt.figure().add_subplot()
    first = _next_branch_id(ax)
    if labels is None and len(brs) > 1:
        labels = [_default_label(br) for br in brs]
    for j, br in enumerate(brs):
        color = _pick(colors, j, f"C{(first + j) % 10}")
        label = labels[j] if labels is not None else None
        _draw_branch(ax, br, x, y, first + j, color, label, line_kw, smooth)
        if mark_special:
            _draw_specials(ax, br, x, y, color, annotate, dict(names[j]) if names is not None else {})
    ax.set_xlabel(AXIS_LABELS.get(x, x))
    ax.set_ylabel(AXIS_LABELS.get(y, y))
    for col, axis in ((x, ax.xaxis), (y, ax.yaxis)):
        if col == "phi":
            axis.set_major_locator(PiLocator())
            axis.set_major_formatter(ticker.FuncFormatter(pi_formatter))
    if mark_special and annotate:
        ax.margins(y=0.1)  # room for the labels of extrema
    _legends(ax)
    place_labels(ax)
    return ax


def stability_runs(stable: np.ndarray, x: np.ndarray, y: np.ndarray
                   ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Split a polyline into runs of one stability state: (state, x, y) per run.

    Consecutive runs share their boundary point, so the curve stays continuous.
    """
    s, xs, ys = _split_flips(np.asarray(stable, float), np.asarray(x, float), np.asarray(y, float))
    if s.size < 2:
        return [(_state(s[0]), xs, ys)] if s.size else []
    iv = [_interval_state(a, b) for a, b in zip(s[:-1], s[1:])]
    runs: list[tuple[str, np.ndarray, np.ndarray]] = []
    start = 0
    for k in range(1, len(iv) + 1):
        if k == len(iv) or iv[k] != iv[start]:
            runs.append((iv[start], xs[start:k + 1], ys[start:k + 1]))
            start = k
    return runs


def smooth_curve(stable: np.ndarray, x: np.ndarray, y: np.ndarray, step: float = 0.004,
                 most: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points for drawing a smooth curve through the rows (x, y): (stable, x, y), denser.

    A modified-Akima interpolant in chord length (x and y scaled by their spans, so both
    count alike) splits each interval into pieces of at most ``step`` of the span (at most
    ``most`` pieces); every row is kept exactly. Inner points take the state of their
    interval (split at its middle where it flips). For drawing only: the data are unchanged.
    Curves with non-finite values or fewer than four rows come back as they are.
    """
    stable, x, y = (np.asarray(v, float) for v in (stable, x, y))
    P = np.column_stack((x / _span(x), y / _span(y)))
    if len(x) < 4 or not np.all(np.isfinite(P)):
        return stable, x, y
    du = np.linalg.norm(np.diff(P, axis=0), axis=1)
    u = np.concatenate(([0.0], np.cumsum(du)))
    keep = np.concatenate(([True], du > 0))
    if np.count_nonzero(keep) < 4:
        return stable, x, y
    fx = Akima1DInterpolator(u[keep], x[keep], method="makima")
    fy = Akima1DInterpolator(u[keep], y[keep], method="makima")
    pieces = np.clip(np.ceil(du / step), 1, most).astype(int)
    U, S = [], []
    for k, m in enumerate(pieces):
        U.append(np.linspace(u[k], u[k + 1], m + 1)[:-1])
        S.append(_inner_states(stable[k], stable[k + 1], m))
    U_all = np.concatenate(U + [u[-1:]])
    S_all = np.concatenate(S + [stable[-1:]])
    at = np.concatenate((np.cumsum([0] + [int(m) for m in pieces[:-1]]), [len(U_all) - 1]))
    X, Y = fx(U_all), fy(U_all)
    X[at], Y[at] = x, y  # the rows themselves, exactly
    return S_all, X, Y


def _inner_states(a: float, b: float, m: int) -> np.ndarray:
    """States of the m points starting an interval (row a first): as stability_runs reads it."""
    out = np.empty(m)
    out[0] = a
    if m == 1:
        return out
    if math.isnan(a) or math.isnan(b) or a == b:
        out[1:] = b if math.isnan(a) else a
    else:  # a flip: the first half keeps a, the second half takes b
        half = np.arange(1, m) >= m / 2.0
        out[1:] = np.where(half, b, a)
    return out


def _split_flips(s: np.ndarray, x: np.ndarray, y: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Insert an unknown midpoint between two rows of opposite known stability."""
    flip = np.nonzero(~np.isnan(s[:-1]) & ~np.isnan(s[1:]) & (s[:-1] != s[1:]))[0]
    if flip.size == 0:
        return s, x, y
    at = flip + 1
    return (np.insert(s, at, np.nan), np.insert(x, at, 0.5 * (x[flip] + x[at])),
            np.insert(y, at, 0.5 * (y[flip] + y[at])))


def _state(v: float) -> str:
    return "unknown" if math.isnan(v) else ("stable" if v == 1.0 else "unstable")


def _interval_state(a: float, b: float) -> str:
    return _state(b) if math.isnan(a) else _state(a)


#: Colour of the rows beyond a rod's first self-contact (``penetrating``), whatever the branch's.
PENETRATING_COLOR = "0.65"


def penetrating_runs(penetrating: np.ndarray) -> list[tuple[bool, int, int]]:
    """(penetrating, first row, last row) of the maximal runs of intervals between rows that
    are, or are not, beyond a first contact (an interval is if either of its rows is);
    consecutive runs share their boundary row."""
    pen = np.asarray(penetrating, float) == 1.0
    n = pen.size
    if n < 2:
        return [(bool(pen[0]), 0, 0)] if n else []
    iv = pen[:-1] | pen[1:]  # interval k joins rows k and k + 1
    runs: list[tuple[bool, int, int]] = []
    start = 0
    for k in range(1, n):
        if k == n - 1 or iv[k] != iv[start]:
            runs.append((bool(iv[start]), start, k))
            start = k
    return runs


def _draw_branch(ax: Axes, br: Branch, x: str, y: str, bid: int, color: Any, label: str | None,
                 line_kw: dict[str, Any], smooth: bool) -> None:
    """The branch by stability (``STYLE``); rows beyond a first self-contact (the column
    ``penetrating`` of a study with a rod radius) in ``PENETRATING_COLOR``."""
    stable = br.columns.get("stable", np.full(len(br), np.nan))
    X, Y = np.asarray(br[x], float), np.asarray(br[y], float)
    pieces = penetrating_runs(br.columns["penetrating"]) if "penetrating" in br.columns else \
        [(False, 0, len(br) - 1)]
    labelled = False
    for beyond, a, b in pieces:
        cut = slice(a, b + 1)
        pts = smooth_curve(stable[cut], X[cut], Y[cut]) if smooth else (stable[cut], X[cut], Y[cut])
        for state, xs, ys in stability_runs(*pts):
            show = label if (label and not labelled and not beyond) else "_nolegend_"
            labelled = labelled or show != "_nolegend_"
            ax.plot(xs, ys, color=PENETRATING_COLOR if beyond else color,
                    gid=f"{_GID}{bid}:{'penetrating:' if beyond else ''}{state}", label=show,
                    **{"linewidth": 1.4, **line_kw, **STYLE[state]})


def _draw_specials(ax: Axes, br: Branch, x: str, y: str, color: Any, annotate: bool,
                   names: dict[int, str]) -> None:
    X, Y = np.asarray(br[x], float), np.asarray(br[y], float)
    scale = np.array([_span(X), _span(Y)])
    named = [(np.array([X[i], Y[i]]) / scale, text, i) for i, text in names.items()]
    special_rows = {sp.index for sp in br.special_points}
    for i in names:
        if not 0 <= i < len(br):
            raise ValueError(f"names: row {i} is not in the branch (it has {len(br)} rows)")
        if i not in special_rows:
            ax.plot([X[i]], [Y[i]], linestyle="none", marker="o", markersize=4, color=color,
                    gid="valrod-special:named", label="_nolegend_", zorder=3)
    groups: list[tuple[np.ndarray, list[str], int]] = []
    for sp in br.special_points:
        text = _annotation(sp, br, x, y)
        if sp.kind[:2] in ("Q_", "T_") and sp.kind[0] not in (x, y) and not text:
            continue  # an extremum of a quantity not on the axes (Q_cr is always shown)
        small = sp.kind == "endpoint" or (sp.kind == "planar" and not sp.info.get("loop"))
        ax.plot([X[sp.index]], [Y[sp.index]], linestyle="none",
                marker="o" if small else _MARKERS.get(sp.kind, "o"),
                markersize=3 if small else 5, color=color, markeredgecolor=color,
                markerfacecolor="white" if sp.kind == "branch_point" else color,
                gid=f"valrod-special:{sp.kind}", label="_nolegend_", zorder=3)
        if not (annotate and text):
            continue
        p = np.array([X[sp.index], Y[sp.index]]) / scale
        if any(np.linalg.norm(q - p) < 0.03 for q, _, _ in named):
            continue  # the paper's name of this point stands for it
        near = next((g for g in groups if np.linalg.norm(g[0] - p) < 0.03), None)
        if near is None:
            groups.append((p, [text], sp.index))
        elif text not in near[1]:
            near[1].append(text)
    if annotate:
        groups += [(p, [text], i) for p, text, i in named]
    for _, texts, i in groups:
        _add_label(ax, ", ".join(texts), X, Y, i, scale, color)


def _annotation(sp: SpecialPoint, br: Branch, x: str, y: str) -> str:
    """Label drawn for a special point ("" for none): Q_cr for the largest torque."""
    if sp.kind == "Q_max":
        if br.parameter != "phi" and "Q" not in (x, y):
            return ""  # Q_cr belongs to twist paths; on an (st, T) diagram it is noise
        qmax = float(np.nanmax(br["Q"]))
        if sp.Q >= qmax - 1e-6 * max(1.0, abs(qmax)):
            return Q_CR_LABEL
        return special_label(sp) if "Q" in (x, y) else ""
    if sp.kind in ("fold", "branch_point") or (sp.kind == "planar" and sp.info.get("loop")):
        return special_label(sp)
    if sp.kind == "T_max" and "T" in (x, y):
        return special_label(sp)
    return ""


def _add_label(ax: Axes, text: str, X: np.ndarray, Y: np.ndarray, i: int, scale: np.ndarray,
               color: Any) -> None:
    """A label for row i, placed later by place_labels (first choice: the convex side)."""
    for t in _labels(ax):  # the same label at the same place from another branch (loops at 2 pi)
        if t.get_text() == text and np.hypot((t.xy[0] - X[i]) / scale[0], (t.xy[1] - Y[i]) / scale[1]) < 0.03:
            return
    out = _outward(np.column_stack((X, Y)) / scale, i)
    label_point(ax, float(X[i]), float(Y[i]), text, color, math.atan2(out[1], out[0]))


def label_point(ax: Axes, x: float, y: float, text: str, color: Any = "0.2",
                towards: float = 0.5 * math.pi) -> Annotation:
    """A label for the data point (x, y), placed by ``place_labels`` (on ``tidy``) with the
    others so that none overlaps; first choice in the direction ``towards`` (radians, 0 =
    right). A label set off from its point gets a thin leader line."""
    t = ax.annotate(text, (x, y), xytext=(7.0 * math.cos(towards), 7.0 * math.sin(towards)),
                    textcoords="offset points", ha="center", va="center", fontsize="small",
                    color=color, gid=LABEL_GID, annotation_clip=False,
                    arrowprops={"arrowstyle": "-", "color": color, "linewidth": 0.6, "shrinkA": 1.0,
                                "shrinkB": 2.5})
    t.set_in_layout(False)  # placed after the layout, inside the axes
    _PREFERRED[t] = towards
    return t


def _outward(P: np.ndarray, i: int, reach: float = 0.02) -> np.ndarray:
    """Unit vector away from the centre of curvature of the polyline P at row i."""
    def neighbour(step: int) -> np.ndarray:
        j = i
        while 0 <= j + step < len(P) and np.linalg.norm(P[j] - P[i]) < reach:
            j += step
        return P[j]

    a, b = neighbour(-1), neighbour(1)
    chord = b - a
    t = chord / np.linalg.norm(chord) if np.linalg.norm(chord) > 0 else np.array([1.0, 0.0])
    turn = 2.0 * P[i] - a - b
    turn = turn - (turn @ t) * t  # the part normal to the chord
    if np.linalg.norm(turn) < 0.05 * reach:  # (nearly) straight: the normal that points up
        turn = np.array([-t[1], t[0]])
        turn = turn if turn[1] >= 0 else -turn
    return turn / np.linalg.norm(turn)


def _span(v: np.ndarray) -> float:
    finite = v[np.isfinite(v)]
    span = float(np.ptp(finite)) if finite.size else 0.0
    return span if span > 0 else 1.0


def _pick(colors: str | Sequence[Any] | None, j: int, default: Any) -> Any:
    if colors is None:
        return default
    if isinstance(colors, str):
        return colors
    return colors[j % len(colors)]


def _branch_lines(ax: Axes) -> list[Line2D]:
    return [ln for ln in ax.get_lines() if str(ln.get_gid() or "").startswith(_GID)]


def _next_branch_id(ax: Axes) -> int:
    ids = [int(str(ln.get_gid())[len(_GID):].split(":")[0]) for ln in _branch_lines(ax)]
    return max(ids) + 1 if ids else 0


def _default_label(br: Branch) -> str:
    """The control held fixed along the branch, e.g. "$\\bar s_t = 2$" for a twist path."""
    if br.parameter == "phi":
        return rf"$\bar s_t = {float(br['st'][0]):.4g}$"
    return rf"$\phi(1) = {_pi_text(float(br['phi'][0]))}$"


#: What the line styles mean, in the legend.
STYLE_NAMES = {"stable": "stable", "unstable": "unstable", "unknown": "not classified"}


def _legends(ax: Axes) -> None:
    """One legend, rebuilt on every call: labelled branches, then the key of the styles in view."""
    lines = _branch_lines(ax)
    if not lines:
        return
    named = [ln for ln in lines if not str(ln.get_label()).startswith("_")]
    handles = [Line2D([], [], color=ln.get_color(), linewidth=ln.get_linewidth()) for ln in named]
    texts = [str(ln.get_label()) for ln in named]
    for state in STYLE:
        if any(str(ln.get_gid()).endswith(":" + state) and in_view(ln, ax) for ln in lines):
            handles.append(Line2D([], [], color="0.2", linewidth=1.0, **STYLE[state]))
            texts.append(STYLE_NAMES[state])
    if any(":penetrating:" in str(ln.get_gid()) and in_view(ln, ax) for ln in lines):
        handles.append(Line2D([], [], color=PENETRATING_COLOR, linewidth=3.0))
        texts.append("beyond first contact")
    ax.legend(handles, texts, loc="best", fontsize="small", handlelength=2.4)


def in_view(line: Line2D, ax: Axes, min_length: float = 6.0) -> bool:
    """True if at least ``min_length`` points of the line's drawn length lie inside the view
    (a style a reader can see; a sliver under a marker does not count)."""
    xy = np.asarray(line.get_xydata(), float)
    if len(xy) < 2 or line.get_linestyle() in ("None", "none", " ", ""):
        return False
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    inside = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    both = inside[:-1] & inside[1:]
    P = ax.transData.transform(xy)
    seg = np.hypot(*np.diff(P, axis=0).T)
    return bool(np.nansum(seg[both]) * 72.0 / ax.figure.dpi >= min_length)


# ----------------------------------------------------------------------------- label placement
LABEL_GID = "valrod-label"
_PREFERRED: weakref.WeakKeyDictionary[Annotation, float] = weakref.WeakKeyDictionary()
_RADII = (6.0, 10.0, 15.0, 22.0, 30.0, 40.0, 52.0, 66.0)  # label offsets tried, points
_TURNS = 16  # directions tried at each offset


def _labels(ax: Axes) -> list[Annotation]:
    return [t for t in ax.texts if isinstance(t, Annotation) and t.get_gid() == LABEL_GID]


def tidy(fig: Figure) -> None:
    """Rebuild the legends for the lines in view and place every label without overlaps.

    Call after the last change of layout or limits (``tight_layout``, ``set_ylim``): labels
    are placed in the figure's final geometry.
    """
    for ax in fig.axes:
        if _branch_lines(ax):
            _legends(ax)
        place_labels(ax)


def place_labels(ax: Axes) -> None:
    """Move each label of ax to the nearest free spot around its point.

    Tried in order of distance (then turning away from the preferred, convex side): a spot
    must lie inside the axes and clear of other labels, texts and the legend; among those,
    fewer curve pixels and markers under the text win. Far spots get a thin leader line.
    Labels whose point is outside the view are hidden.
    """
    labels = _labels(ax)
    if not labels:
        return
    renderer = ax.figure.canvas.get_renderer()  # type: ignore[attr-defined]
    box = ax.get_window_extent(renderer)
    legend = ax.get_legend()
    obstacles = []
    if legend is not None:
        obstacles.append(_freeze_legend(ax, legend, renderer))
    obstacles += [Text.get_window_extent(t, renderer) for t in ax.texts
                  if t.get_visible() and t.get_text() and t not in labels]
    curve = _curve_pixels(ax, box)
    marks = _marker_pixels(ax)
    px = ax.figure.dpi / 72.0
    placed: list[Bbox] = []
    for t in labels:
        anchor = ax.transData.transform(t.xy)
        if not box.expanded(1.001, 1.001).contains(*anchor):
            t.set_visible(False)
            continue
        t.set_visible(True)
        bb = _best_spot(t, renderer, box, obstacles + placed, curve, marks, px)
        placed.append(bb)


def _best_spot(t: Annotation, renderer: Any, box: Bbox, taken: list[Bbox], curve: np.ndarray,
               marks: np.ndarray, px: float) -> Bbox:
    """Set t at the cheapest free offset (see place_labels) and return its text box."""
    pref = _PREFERRED.get(t, math.pi / 2)
    order = [0] + [s * k for k in range(1, _TURNS // 2 + 1) for s in (1, -1)][:_TURNS - 1]
    best: tuple[float, tuple[float, float], str, str] | None = None
    for r in _RADII:
        for k, turn in enumerate(order):
            a = pref + turn * 2.0 * math.pi / _TURNS
            c, s = math.cos(a), math.sin(a)
            ha = "left" if c > 0.3 else ("right" if c < -0.3 else "center")
            va = "bottom" if s > 0.3 else ("top" if s < -0.3 else "center")
            bb = _try(t, (r * c, r * s), ha, va, renderer)
            if not _inside(bb, box) or any(_overlap(bb, o, 1.5) for o in taken):
                continue
            cost = 3.0 * _count(curve, bb) + 40.0 * _count(marks, bb) + 0.4 * r + 0.3 * k
            if best is None or cost < best[0]:
                best = (cost, (r * c, r * s), ha, va)
        if best is not None and best[0] < 0.4 * r + 3.0:
            break  # a clear spot at this distance: farther ones cost more
    if best is None:  # nowhere free: the preferred side, the overlap shows in the test
        best = (0.0, (7.0 * math.cos(pref), 7.0 * math.sin(pref)), "center", "center")
    _, off, ha, va = best
    bb = _try(t, off, ha, va, renderer)
    if t.arrow_patch is not None:  # a leader line only for a label set off from its point
        t.arrow_patch.set_visible(math.hypot(*off) > 12.0)
    return bb


def _try(t: Annotation, off: tuple[float, float], ha: str, va: str, renderer: Any) -> Bbox:
    t.xyann = off
    t.set_horizontalalignment(ha)  # type: ignore[arg-type]  # one of left/center/right
    t.set_verticalalignment(va)  # type: ignore[arg-type]  # one of bottom/center/top
    t.update_positions(renderer)
    return Text.get_window_extent(t, renderer)


def _inside(bb: Bbox, box: Bbox, pad: float = 2.0) -> bool:
    return bool(bb.x0 >= box.x0 + pad and bb.x1 <= box.x1 - pad and bb.y0 >= box.y0 + pad
                and bb.y1 <= box.y1 - pad)


def _overlap(a: Bbox, b: Bbox, pad: float = 0.0) -> bool:
    return bool(a.x0 < b.x1 + pad and b.x0 < a.x1 + pad and a.y0 < b.y1 + pad and b.y0 < a.y1 + pad)


def _count(pts: np.ndarray, bb: Bbox) -> int:
    if pts.size == 0:
        return 0
    return int(np.count_nonzero((pts[:, 0] >= bb.x0 - 1) & (pts[:, 0] <= bb.x1 + 1)
                                & (pts[:, 1] >= bb.y0 - 1) & (pts[:, 1] <= bb.y1 + 1)))


def _freeze_legend(ax: Axes, legend: Any, renderer: Any) -> Bbox:
    """Fix the legend where "best" put it (so labels can avoid it) and return its box."""
    bb = legend.get_window_extent(renderer)
    x0, y0 = ax.transAxes.inverted().transform((bb.x0, bb.y0))
    legend.set_loc((float(x0), float(y0)))
    return cast(Bbox, legend.get_window_extent(renderer))


def _curve_pixels(ax: Axes, box: Bbox, spacing: float = 2.0) -> np.ndarray:
    """Display points every ``spacing`` pixels along the drawn lines of ax, inside box."""
    out = [np.empty((0, 2))]
    for ln in ax.get_lines():
        if not ln.get_visible() or ln.get_linestyle() in ("None", "none", " ", ""):
            continue
        xy = np.asarray(ln.get_xydata(), float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy) < 2:
            continue
        P = ln.get_transform().transform(xy)
        seg = np.diff(P, axis=0)
        n = np.clip(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing), 1, 2000).astype(int)
        k = np.repeat(np.arange(len(seg)), n)
        f = np.concatenate([np.arange(m) / m for m in n])
        pts = P[k] + f[:, None] * seg[k]
        inside = (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)
        out.append(pts[inside])
    return np.vstack(out)


def _marker_pixels(ax: Axes) -> np.ndarray:
    pts = [ln.get_transform().transform(np.asarray(ln.get_xydata(), float)) for ln in ax.get_lines()
           if ln.get_visible() and ln.get_marker() not in (None, "None", "none", "")]
    return np.vstack(pts) if pts else np.empty((0, 2))


# ----------------------------------------------------------------------------- pi ticks
class PiLocator(ticker.Locator):
    """Ticks at multiples of pi (or of pi/2, 2 pi, 4 pi, ... so that at most max_ticks show)."""

    def __init__(self, max_ticks: int = 11) -> None:
        self.max_ticks = max_ticks

    def __call__(self) -> np.ndarray:  # type: ignore[override]  # as matplotlib's own locators
        lo, hi = self.axis.get_view_interval() if self.axis is not None else (0.0, 1.0)
        return self.tick_values(lo, hi)

    def tick_values(self, vmin: float, vmax: float) -> np.ndarray:  # type: ignore[override]
        lo, hi = min(vmin, vmax), max(vmin, vmax)
        span = (hi - lo) / math.pi
        step = 0.25
        while span / step > self.max_ticks - 1:
            step *= 2.0
        k = np.arange(math.ceil(lo / (step * math.pi) - 1e-9), math.floor(hi / (step * math.pi) + 1e-9) + 1)
        return k * step * math.pi


def pi_formatter(value: float, pos: int | None = None) -> str:
    """Tick text of a multiple of pi: 0, $\\pi/2$, $-2\\pi$, ..."""
    return f"${_pi_text(value)}$"


def _pi_text(value: float) -> str:
    """value as a mathtext multiple of pi when it is one (denominator <= 4), else %.4g."""
    f = Fraction(value / math.pi).limit_denominator(4)
    if abs(float(f) * math.pi - value) > 1e-9 * max(1.0, abs(value)):
        return f"{value:.4g}"
    if f == 0:
        return "0"
    sign = "-" if f < 0 else ""
    num = abs(f.numerator)
    head = r"\pi" if num == 1 else rf"{num}\pi"
    return sign + head + (f"/{f.denominator}" if f.denominator != 1 else "")


def nearest_rows(br: Branch, value: float, column: str = "phi") -> list[int]:
    """Rows where the path passes column = value (nearest row of each crossing), in path order."""
    d = np.asarray(br[column], float) - value
    rows = set(np.nonzero(d == 0)[0].tolist())
    for i in np.nonzero(d[:-1] * d[1:] < 0)[0]:
        rows.add(int(i) if abs(d[i]) <= abs(d[i + 1]) else int(i) + 1)
    return sorted(rows)


# ----------------------------------------------------------------------------- topology
#: Colours and legend texts of the topology plot (turns, dimensionless).
TOPOLOGY_CURVES: dict[str, tuple[str, str]] = {
    "Wr": ("C0", r"$Wr$ (writhe of the centreline closed along $x$)"),
    "Tw": ("C1", r"$Tw = \alpha \bar Q \bar s_t / 2\pi$ (twist)"),
    "Lk": ("C2", r"$Lk = Tw + Wr$ (link)"),
}


def topology(branch: Branch, ax: Axes | None = None, **line_kw: Any) -> Axes:
    """Writhe Wr, twist Tw and link Lk (in turns) along a twist path against phi.

    Stable parts solid, unstable dashed, unknown dotted (``STYLE``). Thin grey lines are
    phi / 2 pi + n for the whole numbers n = Lk - phi / 2 pi that the path takes (the
    Calugareanu-White-Fuller theorem puts Lk on them); a vertical dotted line marks each
    row where the centreline passes through itself (the planar loop: Wr undefined, and
    jumping by 2 across it). A branch without the columns Tw, Wr, Lk (files written before
    them) gets them computed from its rows (``valrod.geometry.topology.branch_columns``).
    """
    if branch.parameter != "phi":
        raise ValueError(f"the topology plot is against phi: this branch is continued in "
                         f"{branch.parameter!r} (plot it with load_deflection(br, 'st', 'Wr'))")
    for key in ("linestyle", "ls", "color", "c"):
        if key in line_kw:
            raise ValueError(f"{key!r} is set by the plot (stability and quantity)")
    cols = dict(branch.columns)
    if not all(k in cols for k in TOPOLOGY_CURVES):
        from valrod.geometry.topology import branch_columns

        cols.update(branch_columns(branch))
    ax = ax if ax is not None else plt.figure().add_subplot()
    phi = np.asarray(branch["phi"], float)
    stable = cols.get("stable", np.full(len(branch), np.nan))
    offset = np.asarray(cols["Lk"], float) - phi / (2.0 * math.pi)
    whole = sorted({int(v) for v in np.round(offset[np.isfinite(offset)])})
    grid = np.linspace(np.nanmin(phi), np.nanmax(phi), 200)
    for n in whole:
        ax.plot(grid, grid / (2.0 * math.pi) + n, color="0.75", linewidth=0.8,
                gid=f"valrod-topology:reference:{n}", label="_nolegend_", zorder=1)
    for name, (color, text) in TOPOLOGY_CURVES.items():
        first = True
        for state, xs, ys in stability_runs(stable, phi, np.asarray(cols[name], float)):
            ax.plot(xs, ys, color=color, gid=f"valrod-topology:{name}:{state}",
                    label=text if first else "_nolegend_",
                    **{"linewidth": 1.4, **line_kw, **STYLE[state]})
            first = False
    for i in np.nonzero(~np.isfinite(np.asarray(cols["Wr"], float)))[0]:
        ax.axvline(phi[i], color="0.4", linestyle=":", linewidth=0.8,
                   gid="valrod-topology:crossing", label="_nolegend_")
    ax.set_xlabel(AXIS_LABELS["phi"])
    ax.set_ylabel("turns")
    ax.xaxis.set_major_locator(PiLocator())
    ax.xaxis.set_major_formatter(ticker.FuncFormatter(pi_formatter))
    ax.legend(fontsize="small", loc="best")
    return ax


def contact_onset(rows: Sequence[Mapping[str, Any]], ax: Axes | None = None) -> Axes:
    """Snap or contact first (rows of ``valrod.studies.onset_chart``): against st, the twist
    phi at which a rod of each radius first touches itself along the twist path, with the
    path's phi-folds (snap-through under angle control) and its torque maximum Q_cr
    (snap-through under torque control) on the same axes.

    phi is taken modulo 4 pi (the same configuration); a filled marker is a contact that
    comes before both snaps along the path, an open one a contact after them.
    """
    if not rows:
        raise ValueError("rows is empty: compute them with valrod.studies.onset_chart")
    ax = ax if ax is not None else plt.figure().add_subplot()
    four_pi = 4.0 * math.pi
    st = np.array([float(r["st"]) for r in rows])
    radii = sorted({float(k) for r in rows for k in r["contact"]})
    for j, rad in enumerate(radii):
        phi = np.array([np.nan if r["contact"].get(rad) is None else float(r["contact"][rad]) % four_pi
                        for r in rows])
        first = np.array([bool(r["contact_first"].get(rad)) for r in rows])
        color = f"C{j % 10}"
        ax.plot(st, phi, color=color, linewidth=1.2, gid=f"valrod-contact:{rad:g}",
                label=f"contact, r = {rad:g} L")
        ax.plot(st[first], phi[first], linestyle="none", marker="o", color=color, markersize=5,
                label="_nolegend_")
        ax.plot(st[~first], phi[~first], linestyle="none", marker="o", markerfacecolor="white",
                color=color, markersize=5, label="_nolegend_")
    fs = [(float(r["st"]), float(f) % four_pi) for r in rows for f in r["folds"]]
    if fs:
        ax.plot(*zip(*fs), linestyle="none", marker="s", color="0.15", markersize=5,
                gid="valrod-contact:folds", label="phi-fold (snap, angle control)")
    qs = [(float(r["st"]), float(r["phi_at_Q_cr"]) % four_pi) for r in rows if r["phi_at_Q_cr"] is not None]
    if qs:
        ax.plot(*zip(*qs), linestyle="none", marker="^", color="0.15", markersize=6,
                gid="valrod-contact:Q_cr", label="torque maximum Q_cr (snap, torque control)")
    ax.set_xlabel(AXIS_LABELS.get("st", "st"))
    ax.set_ylabel(r"$\phi$ mod $4\pi$")
    ax.yaxis.set_major_locator(PiLocator())
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(pi_formatter))
    ax.set_title("first self-contact (filled: before both snaps along the path)", fontsize="small")
    ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.02, 0.5))
    return ax


# ----------------------------------------------------------------------------- 3D shapes
def rod_3d(eq_or_shape: Equilibrium | Shape, ax: Axes3D | None = None, tube: bool | float = False,
           frame: bool = False, twist_stripe: bool = False, n: int = 401, color: Any = None,
           title: str | None = None, view: tuple[float, float] | None = None,
           limits: tuple[np.ndarray, np.ndarray] | None = None) -> Axes3D:
    """Centreline of one equilibrium in 3D, with the clamp (x = 0) and the sleeve (x = 1).

    Equal scales in x, y, z; the view looks along the direction of least spread of the
    centreline (so loops show), or from ``view`` = (elevation, azimuth) in degrees;
    ``limits`` = (lower, upper) corners of the box in units of L (default: around this rod).
    ``tube``: draw a tube (True, or its radius in units of L) built on the material frame;
    ``frame``: d2 arrows along the rod; ``twist_stripe``: a line along d2 that winds around
    the centreline with the twist.
    """
    shape = eq_or_shape.shape(n) if isinstance(eq_or_shape, Equilibrium) else eq_or_shape
    if ax is None:
        ax = cast(Axes3D, plt.figure().add_subplot(projection="3d"))
    elif not isinstance(ax, Axes3D):
        raise ValueError("ax must be a 3D axes (add_subplot(projection='3d'))")
    P = np.asarray(shape.position, float)
    D = np.array([rotation_matrix(q) for q in shape.quaternion])  # columns d1, d2, d3
    size = _rod_size(P) if limits is None else float(np.max(limits[1] - limits[0])) / 1.1
    color = color if color is not None else "C0"
    radius = (0.012 * size if tube is True else float(tube)) if tube else 0.0
    if radius > 0:
        _tube(ax, P, D, radius, color, stripe=twist_stripe)
    ax.plot(P[:, 0], P[:, 1], P[:, 2], color=color, linewidth=1.0 if radius else 1.8,
            gid="valrod-centreline")
    if twist_stripe and radius == 0:
        off = P + 0.02 * size * D[:, :, 1]
        ax.plot(off[:, 0], off[:, 1], off[:, 2], color="C3", linewidth=0.8, gid="valrod-stripe")
    if frame:
        k = np.linspace(0, len(P) - 1, 21).round().astype(int)
        u = 0.06 * size * D[k, :, 1]
        ax.quiver(P[k, 0], P[k, 1], P[k, 2], u[:, 0], u[:, 1], u[:, 2], color="C2",
                  linewidth=0.8, arrow_length_ratio=0.3, gid="valrod-frame")
    box = _supports(ax, 0.05 * size)
    for name, setter in (("x", ax.set_xlabel), ("y", ax.set_ylabel), ("z", ax.set_zlabel)):
        setter(f"${name}/L$", fontsize="small", labelpad=2)
    lo, hi = limits if limits is not None else box_limits(np.vstack((P, box)))
    _apply_box(ax, np.asarray(lo, float), np.asarray(hi, float))
    elev, azim = view if view is not None else view_angles(P)
    _set_view(ax, elev, azim)
    if title:
        ax.set_title(title, fontsize="medium")
    return ax


def _rod_size(P: np.ndarray) -> float:
    """Length scale of a centreline for its supports and tube: its largest extent, at least L."""
    return max(float(np.ptp(P, axis=0).max()), 1.0)


def _tube(ax: Axes3D, P: np.ndarray, D: np.ndarray, radius: float, color: Any, stripe: bool) -> None:
    theta = np.linspace(0.0, 2.0 * np.pi, 17)
    ring = np.cos(theta)[None, :, None] * D[:, None, :, 1] + np.sin(theta)[None, :, None] * D[:, None, :, 2]
    S = P[:, None, :] + radius * ring
    rgba = np.broadcast_to(np.array(mcolors.to_rgba(color)), (len(P) - 1, 16, 4)).copy()
    if stripe:
        rgba[:, [0, 15]] = mcolors.to_rgba("C3")
    ax.plot_surface(S[..., 0], S[..., 1], S[..., 2], facecolors=rgba, rcount=len(P), ccount=17,
                    linewidth=0, antialiased=False, shade=True, gid="valrod-tube")


def _support_points(a: float) -> tuple[np.ndarray, np.ndarray]:
    """Clamp plate corners at x = 0 and the sleeve's far end, for a support size a (units of L)."""
    wall = np.array([[0.0, -2 * a, -2 * a], [0.0, 2 * a, -2 * a], [0.0, 2 * a, 2 * a], [0.0, -2 * a, 2 * a]])
    return wall, np.array([[1.0 + 3 * a, 0.0, 0.0]])


def _supports(ax: Axes3D, a: float) -> np.ndarray:
    """Clamp plate at x = 0 and sleeve tube along x at x = 1; returns their corner points."""
    wall, end = _support_points(a)
    ax.add_collection3d(Poly3DCollection([wall], facecolor="0.6", edgecolor="0.3", alpha=0.6,
                                         gid="valrod-clamp"))
    th = np.linspace(0.0, 2.0 * np.pi, 25)
    xs = np.array([1.0, 1.0 + 3 * a])
    X, TH = np.meshgrid(xs, th)
    ax.plot_surface(X, a * np.cos(TH), a * np.sin(TH), color="0.5", alpha=0.6, linewidth=0,
                    shade=True, gid="valrod-sleeve")
    return np.vstack((wall, end))


def box_limits(pts: np.ndarray, thinnest: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of a box around the points (units of L), each side at least
    ``thinnest`` of the longest, with a margin of a tenth of the longest side."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    longest = float((hi - lo).max())
    half = 0.5 * np.maximum(hi - lo + 0.1 * longest, thinnest * 1.1 * longest)
    mid = 0.5 * (lo + hi)
    return mid - half, mid + half


def _apply_box(ax: Axes3D, lo: np.ndarray, hi: np.ndarray) -> None:
    """Limits lo..hi with the box equal in data units and a few ticks per axis."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(hi[2] - lo[2])))
    longest = float((hi - lo).max())
    for axis, width in zip((ax.xaxis, ax.yaxis, ax.zaxis), hi - lo):
        bins = 3 if width > 0.6 * longest else 2
        axis.set_major_locator(ticker.MaxNLocator(nbins=bins, steps=[1, 2, 2.5, 5, 10]))
    ax.tick_params(labelsize="x-small", pad=0)


def view_angles(P: np.ndarray, tilt: float = 25.0) -> tuple[float, float]:
    """Elevation and azimuth (degrees) looking along the axis of least spread of the points,
    tilted towards the middle one, with x to the right."""
    C = np.cov((P - P.mean(axis=0)).T)
    _, vecs = np.linalg.eigh(C)  # ascending
    t = math.radians(tilt)
    v = math.cos(t) * vecs[:, 0] + math.sin(t) * vecs[:, 1]
    v = v if v[1] <= 0 else -v  # screen right is (-sin azim, cos azim, 0): x to the right iff v_y < 0
    return (math.degrees(math.asin(max(-1.0, min(1.0, v[2])))), math.degrees(math.atan2(v[1], v[0])))


def _set_view(ax: Axes3D, elev: float, azim: float) -> None:
    ax.view_init(elev=elev, azim=azim)
    e, a = math.radians(elev), math.radians(azim)
    v = np.abs([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    for axis, along in zip((ax.xaxis, ax.yaxis, ax.zaxis), v):
        if along > 0.9:  # seen end-on: its ticks would pile up
            axis.set_major_formatter(ticker.NullFormatter())
            axis.set_label_text("")


#: The camera of rod_grid (elevation, azimuth in degrees): oblique, x to the right, so that
#: shapes in any plane through the x axis show (the symmetry turns them about x).
GRID_VIEW = (24.0, -64.0)


def rod_grid(items: Sequence[Equilibrium | Shape], titles: Sequence[str] | None = None,
             ncols: int | None = None, fig: Figure | None = None, n: int = 401,
             view: tuple[float, float] = GRID_VIEW, **kw: Any) -> Figure:
    """Panels of rod_3d in a grid (``ncols`` per row, default all in one row), titled
    "(a) phi(1) = 0", ..., all seen by one camera (``view``) in one box of equal scales, so
    that sizes and shapes compare across panels."""
    if titles is not None and len(titles) != len(items):
        raise ValueError(f"titles has {len(titles)} entries for {len(items)} items")
    if not items:
        raise ValueError("items is empty: pass at least one equilibrium or shape")
    shapes = [it.shape(n) if isinstance(it, Equilibrium) else it for it in items]
    cols = len(items) if ncols is None else max(1, min(int(ncols), len(items)))
    rows = -(-len(items) // cols)
    pts = [np.asarray(s.position, float) for s in shapes]
    size = max(_rod_size(P) for P in pts)
    wall, end = _support_points(0.05 * size)
    limits = box_limits(np.vstack(pts + [wall, end]))
    if fig is None:  # rows as tall as the box looks from the camera, plus title and ticks
        row = 3.4 * 0.8 * _screen_aspect(limits[1] - limits[0], view) + 1.1
        fig = plt.figure(figsize=(3.4 * cols, row * rows))
        fig.subplots_adjust(left=0.0, right=0.94, bottom=0.02, top=1.0 - 0.35 / (row * rows),
                            wspace=0.08, hspace=0.05)
    titles = list(titles) if titles is not None else _row_titles(items)
    for k, (shape, title) in enumerate(zip(shapes, titles)):
        ax = cast(Axes3D, fig.add_subplot(rows, cols, k + 1, projection="3d"))
        rod_3d(shape, ax=ax, title=title, view=view, limits=limits, **kw)
    return fig


def _screen_aspect(sides: np.ndarray, view: tuple[float, float]) -> float:
    """Height over width of a box with these sides (x, y, z) seen from view (degrees)."""
    e, a = math.radians(view[0]), math.radians(view[1])
    dx, dy, dz = (float(v) for v in sides)
    width = dx * abs(math.sin(a)) + dy * abs(math.cos(a))
    height = dz * math.cos(e) + (dx * abs(math.cos(a)) + dy * abs(math.sin(a))) * math.sin(e)
    return height / width


def rod_row(items: Sequence[Equilibrium | Shape], titles: Sequence[str] | None = None,
            fig: Figure | None = None, **kw: Any) -> Figure:
    """A row of rod_3d panels (see rod_grid: one camera, one box), titled "(a) phi(1) = 0", ...
    (or by st if phi is common)."""
    titles = list(titles) if titles is not None else _row_titles(items)
    return rod_grid(items, titles=titles, fig=fig, **kw)


def _row_titles(items: Sequence[Equilibrium | Shape]) -> list[str]:
    """(a), (b), ... with phi(1) of each equilibrium, or st if all share one phi."""
    eqs = [it for it in items if isinstance(it, Equilibrium)]
    by_st = len(eqs) > 1 and len({e.phi for e in eqs}) == 1 and len({e.st for e in eqs}) > 1
    out = []
    for k, it in enumerate(items):
        head = f"({chr(ord('a') + k)})"
        if isinstance(it, Equilibrium):
            head += rf" $\bar s_t = {it.st:.4g}$" if by_st else rf" $\phi(1) = {_pi_text(it.phi)}$"
        out.append(head)
    return out


# ---------------------------------------------------------------------------- critical curves
def _wrapped(st: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A curve with phi reduced to (-2 pi, 2 pi], broken (NaN) where the reduction wraps."""
    from valrod.studies.chart import reduce_phi

    r = np.array([reduce_phi(float(p)) if math.isfinite(p) else math.nan for p in phi])
    jumps = np.flatnonzero(np.abs(np.diff(r)) > 2 * math.pi) + 1
    return np.insert(np.asarray(st, float), jumps, math.nan), np.insert(r, jumps, math.nan)


def _max_runs(curve: Any) -> list[list[Any]]:
    """The stretches of a Q_fold curve along which it is a torque maximum with Q > 0 (those
    that can be Q_cr), in continuation order."""
    from valrod.studies.chart import on_maximum

    runs: list[list[Any]] = [[]]
    for p in curve.points:
        if on_maximum(p) and p.Q > 0:
            runs[-1].append(p)
        elif runs[-1]:
            runs.append([])
    return [r for r in runs if len(r) > 1]


def chart_figure(ch: Any, fig: Figure | None = None, counts: Any = None) -> Figure:
    """The stability chart of a ``valrod.studies.chart.Chart``: left, the fold curves in the (st, phi)
    plane with phi reduced to (-2 pi, 2 pi] (the equilibria at phi and phi + 4 pi are the same
    configurations; phi-folds solid, torque maxima dashed, minima dotted, cusps marked), each
    region labelled by its number of stable equilibria where ``counts``
    (``chart.stable_counts``) is given; right, Q_cr(st) along the torque maxima with the
    values marked (the st of Table 2 by default), and T_max(st), the closed-form tension of the
    planar loop (the largest axial force on the twist path), marked at the same st."""
    fig = fig or plt.figure(figsize=(11.0, 4.4))
    ax, aq = fig.subplots(1, 2)
    _fold_panel(ax, aq, ch, counts)
    _critical_panel(aq, ch)
    fig.tight_layout()
    return fig


def _fold_panel(ax: Any, aq: Any, ch: Any, counts: Any) -> None:
    """The chart's left panel: its fold curves in (st, phi mod 4 pi), cusps and region counts
    (both panels' st axes made logarithmic on the way, as they were drawn before)."""
    from valrod.studies.chart import codim2, reduce_phi

    styles = {"phi_fold": ("0.1", "-"), "st_fold": ("0.1", "-"), "P_fold": ("tab:green", "-.")}
    drawn: set[str] = set()
    for c in ch.curves:
        if c.kind == "st_fold" and ch.of("phi_fold"):
            continue  # the phi_fold set, drawn once
        if c.kind in styles:
            color, ls = styles[c.kind]
            ax.plot(*_wrapped(c.column("st"), c.column("phi")), color=color, ls=ls, lw=1.2,
                    label=None if c.kind in drawn else c.kind)
            drawn.add(c.kind)
        elif c.kind == "Q_fold":
            for ext, ls in (("max", "--"), ("min", ":")):
                pts = [(p.st, p.phi, p.Q) if p.extremum == ext else (math.nan, math.nan, math.nan)
                       for p in c.points]
                arr = np.array(pts, dtype=float)
                label = f"torque {ext}imum" if ext not in drawn else None
                ax.plot(*_wrapped(arr[:, 0], arr[:, 1]), color="tab:blue", ls=ls, lw=0.9, label=label)
                drawn.add(ext)
    cusps = [d for d in codim2(ch) if d["kind"] == "cusp" and d["status"] == "converged"]
    if cusps:
        ax.plot([d["st"] for d in cusps], [reduce_phi(d["phi"]) for d in cusps], "kD", ms=5, label="cusp")
    for row in counts or ():
        for iv in row["intervals"]:
            if iv["hi"] - iv["lo"] > 0.25:  # "?": the path did not complete, the count may be short
                text = str(iv["count"]) + ("" if row.get("complete", True) else "?")
                ax.text(row["st"], 0.5 * (iv["lo"] + iv["hi"]), text, ha="center",
                        va="center", fontsize=8,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "0.6", "lw": 0.5})
    if counts:
        ax.plot([], [], " ", label="n: stable equilibria")
    ax.set_ylim(-2 * math.pi, 2 * math.pi)
    for a in (ax, aq):
        a.set_xscale("log")
        a.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        a.xaxis.set_minor_formatter(ticker.FormatStrFormatter("%g"))
    ax.set_xlabel(r"$\bar s_t$")
    ax.set_ylabel(r"$\phi$ (rad)")
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(pi_formatter))
    ax.yaxis.set_major_locator(ticker.MultipleLocator(2 * math.pi))
    ax.set_title(r"fold curves ($\phi$ mod $4\pi$)" + (": stable equilibria per region" if counts else ""))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, frameon=False)


def _critical_panel(aq: Any, ch: Any) -> None:
    """The chart's right panel: the torque maxima, Q_cr(st) with its marks and branch changes,
    and (on a second axis) the closed-form tension of the planar loop."""
    from valrod.rod import closed_form

    q_cr = next((c for c in ch.curves if c.kind == "Q_cr"), None)
    branch_drawn = False
    for c in ch.curves:  # the branches of torque maxima that Q_cr is the envelope of
        if c.kind != "Q_fold":
            continue
        for run in _max_runs(c):
            aq.plot([p.st for p in run], [p.Q for p in run], color="tab:blue", lw=0.8, alpha=0.45,
                    label=None if branch_drawn else "torque maxima")
            branch_drawn = True
    if q_cr is not None and len(q_cr):
        marks_q = [p for p in q_cr.points if p.landed != "switch"]
        aq.plot([p.st for p in marks_q], [p.Q for p in marks_q], "o", color="tab:blue", ms=4,
                label=r"$\bar Q_{cr}$")
        switch = [p for p in q_cr.points if p.landed == "switch"]
        if switch:
            aq.plot([p.st for p in switch], [p.Q for p in switch], "*", color="black", ms=8,
                    label=r"$\bar Q_{cr}$ changes branch")

    lo = min((float(np.nanmin(c.column("st"))) for c in ch.curves if len(c) and c.kind != "B1"), default=1.2)
    hi = max((float(np.nanmax(c.column("st"))) for c in ch.curves if len(c) and c.kind != "B1"), default=20.0)
    grid = np.geomspace(lo, hi, 200)
    at = aq.twinx()
    at.plot(grid, [closed_form.planar_loop_axial_force(s) for s in grid], color="tab:red", lw=1.0,
            label=r"$\bar T_{\max}$ (planar loop)")
    marks = [s for s in ch.meta.get("at", []) if lo <= s <= hi]
    if marks:  # at the landed st (the st of Table 2 by default), as Q_cr is
        at.plot(marks, [closed_form.planar_loop_axial_force(s) for s in marks], "s", color="tab:red", ms=3.5)
    at.set_yscale("log")
    at.set_ylabel(r"$\bar T_{\max}$", color="tab:red")
    if branch_drawn or (q_cr is not None and len(q_cr)):
        aq.set_yscale("log")
    else:  # a chart without Q_cr (--curves B1, phi_fold, ...)
        aq.text(0.5, 0.5, r"$\bar Q_{cr}$ not computed (not among the curves)", transform=aq.transAxes,
                ha="center", va="center", fontsize=8, color="tab:blue")
    aq.set_xlabel(r"$\bar s_t$")
    aq.set_ylabel(r"$\bar Q_{cr}$", color="tab:blue")
    aq.set_title("critical torque and largest axial force")
    handles = aq.get_legend_handles_labels()[0] + at.get_legend_handles_labels()[0]
    aq.legend(handles=handles, fontsize=8, loc="lower left")
