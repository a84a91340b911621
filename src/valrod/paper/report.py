"""report.md and report.html of ``valrod reproduce``: each figure beside the paper's caption.

Every figure's section quotes the paper's caption (``valrod.paper``), shows the image and
tables with named columns built from the numbers its draw function returned
(``data/numbers_NAME.json``), and puts the paper's printed value beside ours with the
difference (ours - paper) where the paper prints one. Closed-form values
(``valrod.rod.closed_form``) stand beside the computed ones where they exist. A last section
lists where the paper is wrong and what we do instead, with the numbers that show it.
"""

from __future__ import annotations

import math
import platform
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from valrod import __version__
from valrod.io.files import read_json, write_text
from valrod.paper import published as paper
from valrod.paths.branch import reduce_phi
from valrod.rod import closed_form

TWO_PI = 2.0 * math.pi
REDUCTION_RULE = ("phi reduced: phi - 4 pi k with the integer k that puts it in (-2 pi, 2 pi]. The path "
                  "keeps the total twist phi applied to the sleeve; equilibria at phi and phi + 4 pi are the "
                  "same configuration, so the reduced value names the state within one period.")
NOT_REACHED = "not reached"


@dataclass
class Figure:
    """A figure of the paper to recompute: the datasets it needs and how it is drawn."""

    name: str
    caption: str
    needs: tuple[str, ...]
    draw: Callable[[dict[str, Any], Path], dict[str, Any]]  # returns numbers for the report
    notes: str = ""


@dataclass
class Result:
    """A reproduction run: where it wrote, what, and how long it took (s)."""

    out: Path
    figures: list[str]
    files: list[Path]
    seconds: float
    dataset_seconds: dict[str, float] = field(default_factory=dict)
    numbers: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------ small pure helpers
def reduced_phi(phi: float) -> float:
    """phi (rad) reduced by whole multiples of 4 pi into (-2 pi, 2 pi].

    A phi within round-off (1e-9 relative) of the lower end -2 pi is taken as 2 pi, so the
    loop at phi = 2 pi stays at 2 pi whichever side of it the computed phi fell.
    """
    r = float(reduce_phi(phi))
    return r + 2.0 * TWO_PI if r <= -TWO_PI * (1.0 - 1e-9) else r


def num(v: float | None) -> str:
    """A value for a table (10 significant digits); None is a path that did not get there."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return NOT_REACHED
    return f"{float(v):.10g}"


def diff(ours: float | None, ref: float | None) -> str:
    """ours - ref for a table, signed; a dash when either is missing."""
    if ours is None or ref is None or math.isnan(float(ours)):
        return "–"
    return f"{float(ours) - float(ref):+.2e}"


def phi_cells(phi: float | None) -> list[str]:
    """phi and phi reduced (rad) as two cells."""
    return [num(phi), "–" if phi is None else num(reduced_phi(float(phi)))]


def paper_cell(p: paper.PrintedValue | None) -> str:
    """The paper's value for a table: its number, or a dash (the paper prints none there)."""
    return "–" if p is None else num(p.value)


AGREES = "agrees to the printed digits"
DIFFERS = "differs beyond the printed digits"
KNOWN_SLIP = "known slip"


def tolerance(p: paper.PrintedValue) -> float:
    """How far a value may lie from a printed one and still agree with it: half a unit of the
    last printed digit, or round-off (1e-8 relative) for an exact value such as 2 pi."""
    return 0.5 * p.step * (1.0 + 1e-9) if p.step > 0 else 1e-8 * (1.0 + abs(p.value))


def verdict(ours: float | None, p: paper.PrintedValue | None, closed: float | None = None) -> str:
    """Our value against the paper's printed one, in words: it agrees to the printed digits,
    or (for phi) names the same state a whole number of periods 4 pi away, or the printed
    number is a known slip of the paper, or it differs (by how much, and on whose side the
    closed form ``closed`` is, when there is one). A dash when either value is missing."""
    if p is None or ours is None or math.isnan(float(ours)):
        return "–"
    d, tol = float(ours) - p.value, tolerance(p)
    slip = f"; {KNOWN_SLIP}: {p.slip}" if p.slip else ""
    if abs(d) <= tol:
        return AGREES + slip
    if p.quantity == "phi" and abs(reduced_phi(float(ours)) - reduced_phi(p.value)) <= tol:
        k = round(d / (2.0 * TWO_PI))
        return f"{AGREES} modulo 4 pi (the same state, {k:+d} periods of 4 pi from the paper's)" + slip
    if p.slip:
        return f"{KNOWN_SLIP}: {p.slip} (ours - paper {d:+.3g})"
    out = f"{DIFFERS}: ours - paper = {d:+.3g}, beyond ±{tol:.2g}"
    if closed is not None and abs(closed - float(ours)) <= tol < abs(closed - p.value):
        out += f"; the closed form {num(closed)} agrees with ours, not with the paper"
    return out


def table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """Markdown table lines."""
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "/") for c in r) + " |" for r in rows]
    return lines + [""]


def _st_of(key: str) -> float | None:
    """The st in a numbers key such as 'st=2.5' or 'T_VAL(st=10)'."""
    m = re.search(r"st=([0-9.eE+-]+)", key)
    return float(m.group(1)) if m else None


def _panel_of(title: str) -> str:
    """The panel letter of a figure title '(c) A: ...' ('' if none)."""
    m = re.match(r"\s*\(([a-z])\)", title)
    return m.group(1) if m else ""


def _by_st(numbers: dict[str, Any]) -> list[tuple[float, dict[str, Any]]]:
    rows = [(_st_of(k), v) for k, v in numbers.items() if isinstance(v, dict)]
    return sorted(((st, v) for st, v in rows if st is not None), key=lambda r: r[0])


def loop_tension(st: float) -> float | None:
    """Closed-form tension of the planar loop at st (T L^2/EI), None where it has none."""
    try:
        return closed_form.planar_loop_axial_force(st)
    except ValueError:
        return None


# ------------------------------------------------------------------ sections
@dataclass
class _Context:
    """What a section may look at: the output directory, the figures present, what was said."""

    out: Path
    present: list[str]
    figs: dict[str, Figure]
    said: set[str] = field(default_factory=set)

    def once(self, key: str, lines: list[str]) -> list[str]:
        """lines the first time key is asked for, [] after that (no block twice)."""
        if key in self.said:
            return []
        self.said.add(key)
        return lines


def _tmax_sentence(ctx: _Context, example: tuple[float, float] | None) -> list[str]:
    law = ""
    if example is not None:
        st, ours = example
        ref = loop_tension(st)
        if ref is not None:
            law = (f" At st = {st:g} ours is {num(ours)} and the closed form {num(ref)} "
                   f"(T (st - 1)^2 = {ref * (st - 1.0) ** 2:.6g}).")
    return ctx.once("tmax", [
        "T_max is the tension of the planar loop (the state without inflection point at phi = 2 pi, "
        "Fig. 5(d)), not a cap on the computation: its closed form (valrod.rod.closed_form."
        "planar_loop_axial_force, T = (2 k K / st)^2) grows like 16/(st - 1)^2 as st -> 1, so short rods "
        "carry very large tensions." + law, ""])


def _fig1(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    rows = []
    for key, v in nums.items():
        st = _st_of(key)
        ref = None
        if st is not None and key.startswith("T_VAL"):
            what, ref = "VAL elastica, T L^2/EI (span L)", closed_form.planar_axial_force(st)
        elif st is not None and key.startswith("T_fixed"):
            what = "fixed arc length, T l^2/EI (rod length l)"
            ref = closed_form.planar_axial_force(st) * st**2
        else:
            what = key
        rows.append([what, "–" if st is None else f"{st:g}", num(v), num(ref), diff(v, ref)])
    return ["Axial force at the end of the path; the closed form is the planar clamped elastica "
            "(first mode), rescaled by st^2 for the fixed-length rod.", ""] + table(
        ["quantity", "st", "ours", "closed form", "ours - closed form"], rows)


def _path_numbers_note(ctx: _Context) -> list[str]:
    return ctx.once("path-order", [
        "Each path runs from the planar state O at phi = 0 in the paper's direction (phi increasing for "
        "st <= 3, decreasing for st > 3) to its return D; folds are listed in that path order.", ""])


def _fig4(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    rows, folds = [], []
    for st, v in _by_st(nums):
        reason = v.get("reason") or ""
        rows.append([f"{st:g}", num(v.get("Q_cr")), *phi_cells(v.get("phi_at_Q_cr")),
                     str(v.get("points", "–")), reason])
        for k, f in enumerate(v.get("phi_folds") or [], 1):
            phi, q, t = (f["phi"], f["Q"], f["T"]) if isinstance(f, dict) else f
            folds.append([f"{st:g}", str(k), *phi_cells(phi), num(q), num(t)])
    out = _path_numbers_note(ctx)
    out += ["Torque maximum Q_cr of each path (the limit load under torque control):", ""]
    out += table(["st", "Q_cr", "phi at Q_cr (rad)", "phi reduced (rad)", "path points", "stop reason"], rows)
    out += ["phi-folds (limit points under twist control, where a driven twist snaps through; the "
            "paper's A and C are among them):", ""]
    return out + table(["st", "fold", "phi (rad)", "phi reduced (rad)", "Q", "T"], folds)


def _fig6(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    rows = []
    example = None
    for st, v in _by_st(nums):
        t, ref = v.get("T_max"), loop_tension(st)
        example = example or ((st, t) if t is not None else None)
        phi = phi_cells(v.get("phi_at_T_max")) if "phi_at_T_max" in v else ["–", "–"]
        rows.append([f"{st:g}", num(t), *phi, num(ref), diff(t, ref)])
    out = _path_numbers_note(ctx)
    out += table(["st", "T_max", "phi at T_max (rad)", "phi reduced (rad)", "planar loop T (closed form)",
                  "ours - closed form"], rows)
    return out + _tmax_sentence(ctx, example)


def _states(name: str, nums: dict[str, Any], ctx: _Context, quantity: str) -> list[str]:
    rows = []
    for title, v in nums.items():
        if not isinstance(v, dict):
            continue
        letter = _panel_of(title)
        p = paper.lookup(name, letter, quantity)
        ours = v.get(quantity)
        cells = [letter or "–", paper.plain(title), paper_cell(p), num(ours),
                 diff(ours, p.value if p else None), verdict(ours, p)]
        if quantity == "phi":
            cells.append("–" if ours is None else num(reduced_phi(float(ours))))
        rows.append(cells + [num(v.get("Q")), num(v.get("T"))])
    head = ["panel", "state", f"paper {quantity}", f"ours {quantity}", "ours - paper", "agreement"]
    head += ["phi reduced (rad)"] if quantity == "phi" else []
    return table(head + ["Q", "T"], rows)


def _fig5(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    out = _states(name, nums, ctx, "phi")
    st = _dataset_st(ctx, name)
    loop = next((v for t, v in nums.items() if _panel_of(t) == "d" and isinstance(v, dict)), None)
    if st is not None and loop is not None and loop.get("T") is not None:
        ref = loop_tension(st)
        out += [f"Panel (d) is the planar loop: its T = {num(loop['T'])} against the closed-form loop "
                f"tension {num(ref)} at st = {st:g} (ours - closed form {diff(loop['T'], ref)}).", ""]
    return out + _mirror_sentence(nums)


def _mirror_sentence(nums: dict[str, Any]) -> list[str]:
    """A and C (panels c, e) are mirror states a period apart: phi_A + phi_C = 4 pi, ours and
    the paper's."""
    ours = {_panel_of(t): v.get("phi") for t, v in nums.items() if isinstance(v, dict)}
    a, c = ours.get("c"), ours.get("e")
    pa, pc = paper.lookup("fig5", "c", "phi"), paper.lookup("fig5", "e", "phi")
    if a is None or c is None or pa is None or pc is None:
        return []
    return [f"A and C are mirror images one period apart (Q(-phi) = -Q(phi), period 4 pi), so phi_A + phi_C "
            f"= 4 pi = {num(2.0 * TWO_PI)}: ours {num(float(a) + float(c))}, the paper's "
            f"{pa.printed.split('=')[-1].rstrip('$')} + ({pc.printed.split('=')[-1].rstrip('$')}) = "
            f"{pa.value + pc.value:.4g}.", ""]


def _dataset_st(ctx: _Context, name: str) -> float | None:
    for need in ctx.figs[name].needs:
        m = re.fullmatch(r"twist_st([0-9.]+)", need)
        if m:
            return float(m.group(1))
    return None


def _fig7(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    in_table2 = "table2" in ctx.present
    shown = [(st, v) for st, v in _by_st(nums) if not (in_table2 and st in paper.TABLE2_ST)]
    out = ["The st of Table 2 are in the Table 2 section; the others drawn here:", ""] if in_table2 else []
    rows = [[f"{st:g}", num(v.get("Q_cr")), num(v.get("T_max")), num(loop_tension(st)),
             diff(v.get("T_max"), loop_tension(st))] for st, v in shown]
    out += table(["st", "Q_cr", "T_max", "planar loop T (closed form)", "T_max - closed form"], rows)
    return out + _tmax_sentence(ctx, None)


def _fig8_points(nums: dict[str, Any]) -> list[list[str]]:
    rows = []
    for label, v in nums.items():
        if not isinstance(v, dict):
            continue
        for kind, key in (("branch point", "branch_points"), ("st-limit (fold in st)", "st_limits")):
            for st, t in v.get(key) or []:
                rows.append([paper.plain(label), kind, num(st), num(t)])
    return rows


#: The paper's named points of Fig. 8: name, dataset, special-point kind (first in path order).
FIG8_POINTS = (("B1", "slacken_phi0", "branch_point"), ("B2", "loop_2pi", "branch_point"),
               ("st-limit at phi(1) = 3 pi", "slacken_phi3pi", "fold"),
               ("st-limit at phi(1) = 4 pi", "slacken_phi4pi", "fold"))


def _special(out: Path, dataset: str, kind: str) -> tuple[float, float] | None:
    """(st, T) of the first special point of a kind on a stored dataset, None if absent."""
    from valrod.paths.branch import Branch

    try:
        br = Branch.read_csv(out / "data" / f"{dataset}.csv")
    except (OSError, ValueError):
        return None
    sp = br.specials(kind)
    return (sp[0].st, sp[0].T) if sp else None


def _fig8(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    out = table(["branch", "point", "st", "T"], _fig8_points(nums))
    rows = []
    for point, dataset, kind in FIG8_POINTS:
        p = paper.lookup("fig8", point, "st")
        got = _special(ctx.out, dataset, kind)
        st, t = got if got else (None, None)
        rows.append([point, f"data/{dataset}.csv", paper_cell(p), num(st), diff(st, p.value if p else None),
                     verdict(st, p), num(t)])
    out += ["The paper's named points (its section 6.2):", ""]
    return out + table(["point", "dataset", "paper st", "ours st", "ours - paper", "agreement", "T"], rows)


def _fig9(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    return _states(name, nums, ctx, "st")


def _fig10(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    return ['The caption\'s "phi(1)" values are values of st (see the slips below).', ""] + _states(
        name, nums, ctx, "st")


def table2_lines(nums: dict[str, Any]) -> list[str]:
    """Table 2 as two Markdown tables (Q_cr, T_max per st) with the paper's columns."""
    q_rows, t_rows = [], []
    for st, v in _by_st(nums):
        pq = paper.lookup("table2", f"st = {st:g}", "Q_cr")
        pt = paper.lookup("table2", f"st = {st:g}", "T_max")
        q, t, ref = v.get("Q_cr"), v.get("T_max"), loop_tension(st)
        q_rows.append([f"{st:g}", num(q), paper_cell(pq), diff(q, pq.value if pq else None), verdict(q, pq),
                       *phi_cells(v.get("phi_at_Q_cr")), num(v.get("T_at_Q_cr"))])
        t_rows.append([f"{st:g}", num(t), paper_cell(pt), diff(t, pt.value if pt else None),
                       verdict(t, pt, ref), *phi_cells(v.get("phi_at_T_max")), num(ref), diff(t, ref)])
    out = ["Critical torque Q_cr (largest torque on the twist path):", ""]
    out += table(["st", "Q_cr", "paper Q_cr", "ours - paper", "agreement", "phi at Q_cr (rad)",
                  "phi reduced (rad)", "T at Q_cr"], q_rows)
    out += ["Maximum axial force T_max (largest tension on the twist path):", ""]
    return out + table(["st", "T_max", "paper T_max", "ours - paper", "agreement", "phi at T_max (rad)",
                        "phi reduced (rad)", "planar loop T (closed form)", "ours - closed form"], t_rows)


def _table2(name: str, nums: dict[str, Any], ctx: _Context) -> list[str]:
    rows = _by_st(nums)
    out = table2_lines(nums)
    first = next(((st, v["T_max"]) for st, v in rows if v.get("T_max") is not None), None)
    out += _tmax_sentence(ctx, first)
    out += _outside_one_period(rows)
    if any(st == 3.0 for st, _ in rows):
        out += ["At st = 3 the planar start O is itself the branch point B1 of the planar branch (Fig. 8): "
                "the path's tangent there is orthogonal to phi, and valrod takes it from the null vector of "
                "the augmented Jacobian, not from the phi direction.", ""]
    return out + _claims_on_table2(rows)


def _outside_one_period(rows: list[tuple[float, dict[str, Any]]]) -> list[str]:
    """A sentence on the st whose Q_cr lies outside phi in [0, 4 pi]."""
    out = [(st, v["phi_at_Q_cr"]) for st, v in rows
           if v.get("phi_at_Q_cr") is not None and not 0.0 <= v["phi_at_Q_cr"] <= 2.0 * TWO_PI]
    if not out:
        return []
    st, phi = max(out, key=lambda r: abs(r[1]))
    turns = round((phi - reduced_phi(phi)) / (2.0 * TWO_PI))
    return [f"phi at Q_cr lies outside [0, 4 pi] for st = {', '.join(f'{s:g}' for s, _ in out)}: on its way "
            "from O to D the path leaves the first period of phi (furthest at st = "
            f"{st:g}: phi = {num(phi)} rad, {turns} periods of 4 pi and {num(reduced_phi(phi))} rad). The "
            "reduced column gives the same state within (-2 pi, 2 pi].", ""]


def _claims_on_table2(rows: list[tuple[float, dict[str, Any]]]) -> list[str]:
    """The paper's sentences about the trends of Table 2, checked on our values."""
    q = {st: v["Q_cr"] for st, v in rows if v.get("Q_cr") is not None}
    t = [(st, v["T_max"]) for st, v in rows if v.get("T_max") is not None]
    out = []
    rises = [f"{b:g}" for a, b in zip(sorted(q), sorted(q)[1:]) if q[b] > q[a]]
    if len(q) > 1:
        agree = " (as the paper says)" if rises == ["4", "5"] else ""
        out.append("The paper (section 6.1) says Q_cr decreases with st but rises slightly at st = 4 and 5. "
                   + (f"Ours rises from the previous st at st = {', '.join(rises)}{agree}." if rises
                      else "Ours decreases at every st of the table."))
    if len(t) > 1:
        mono = all(b[1] < a[1] for a, b in zip(t, t[1:]))
        out.append("The paper (conclusion 4) says T_max decreases monotonically with st; "
                   + ("so does ours." if mono else "ours does not at every st of the table."))
    return [" ".join(out), ""] if out else []


Section = Callable[[str, dict[str, Any], _Context], list[str]]
SECTIONS: dict[str, Section] = {"fig1": _fig1, "fig4a": _fig4, "fig4b": _fig4, "fig5": _fig5, "fig6a": _fig6,
                                "fig6b": _fig6, "fig7": _fig7, "fig8": _fig8, "fig9": _fig9, "fig10": _fig10,
                                "table2": _table2}


def _any(v: Any) -> str:
    """A number as num(), anything else as text."""
    return num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def _generic(name: str, nums: Any, ctx: _Context) -> list[str]:
    """A numbers file no section knows: one row per value, never a raw dump."""
    def flat(prefix: str, v: Any) -> Iterable[list[str]]:
        if isinstance(v, dict):
            for k, w in v.items():
                yield from flat(f"{prefix}{k}." if not isinstance(w, dict) else f"{prefix}{k}: ", w)
        elif isinstance(v, (list, tuple)):
            yield [prefix.rstrip(". "), ", ".join(_any(x) for x in v)]
        else:
            yield [prefix.rstrip(". "), _any(v)]

    return table(["quantity", "value"], list(flat("", nums)))


# ------------------------------------------------------------------ the paper's slips
def _slope_at_o(out: Path, st: float) -> float | None:
    """dQ/dphi at the planar start O of the stored twist path at st (None if not stored)."""
    from valrod.paths.branch import Branch

    try:
        br = Branch.read_csv(out / "data" / f"twist_st{st:g}.csv")
    except (OSError, ValueError):
        return None
    if len(br) < 2 or br["phi"][1] == br["phi"][0]:
        return None
    return float((br["Q"][1] - br["Q"][0]) / (br["phi"][1] - br["phi"][0]))


def slips(ctx: _Context, numbers: dict[str, Any]) -> list[str]:
    """Where the paper is wrong and what valrod does instead, with the numbers that show it."""
    euler = closed_form.buckling_axial_force(0.0)
    greenhill = closed_form.buckling_torque(0.0)
    items = [
        "Buckling condition, eqs. (34)-(35): as printed, m = QL/(4 pi EI) and the square root on the right "
        "holds m^2 - 4t^2. Read with m = QL/(2 pi EI) and m^2 - 4t in both roots, it gives the clamped Euler "
        f"load at Q = 0 (T = {num(euler)}, that is -4 pi^2 = {num(-4 * math.pi**2)}) and the clamped "
        f"Greenhill torque at T = 0 (Q = {num(greenhill)}); valrod uses that reading.",
        "Curvature, eqs. (19)-(22): M1 stands where alpha M1 belongs (the twist rate is alpha M1); the two "
        "agree for the paper's alpha = 1, so its results are unaffected; valrod keeps alpha general.",
        "Rotation matrix, eq. (1): the matrix printed is half the rotation matrix; eqs. (23)-(25) already "
        "carry the factor 2, so only eq. (1) is off.",
        "End conditions, eqs. (26)-(28): the equations keep |q| = 1 exactly, so one residual is identically "
        "zero and two others fix q2, q3 only to second order; Newton's matrix is singular there. valrod "
        "imposes q2(1) = 0, q3(1) = 0 and q1 cos(phi/2) - q0 sin(phi/2) = 0 instead, and removes the "
        "rotational symmetry about the span with a phase condition.",
        "Section 6.1 swaps odd and even: phi = 2 n pi with n even (0, 4 pi) gives the planar shape with "
        "inflection points and n odd (2 pi) the loop without inflection point, as Fig. 5(a), (d), (f) show.",
        "The Fig. 10 caption writes phi(1) where it means st (the panels are at st = 1.5, the st-limit and "
        "1.275, all at phi(1) = 3 pi).",
    ]
    slopes: list[tuple[float, float]] = []
    for st in _twist_sts(ctx):
        slope = _slope_at_o(ctx.out, st) if st < 3.0 else None
        if slope is not None:
            slopes.append((st, slope))
    if slopes:
        falling = [f"{st:g}" for st, s in slopes if s < 0]
        vals = ", ".join(f"{s:+.3g} at st = {st:g}" for st, s in slopes)
        items.append("Section 6.1 says the torque rises from O for every 1 < st < 3. The slope dQ/dphi at O "
                     f"of our paths is {vals}"
                     + (f": it falls at st = {', '.join(falling)}." if falling else ": it rises at each."))
    return ["## The paper's slips and what we do instead", ""] + [f"- {s}" for s in items] + [""]


def _twist_sts(ctx: _Context) -> list[float]:
    sts = set()
    for name in ctx.present:
        for need in ctx.figs[name].needs:
            m = re.fullmatch(r"twist_st([0-9.]+)", need)
            if m:
                sts.add(float(m.group(1)))
    return sorted(sts)


# ------------------------------------------------------------------ the report
def _caption_lines(name: str, fig: Figure) -> list[str]:
    cap = paper.CAPTIONS.get(name)
    out = []
    if cap is not None:
        out += [f"> {cap.label} (paper): \u201c{cap.text}\u201d", ""]
    if fig.caption:
        out += [f"Here: {fig.caption}", ""]
    return out


def _read_numbers(res: Result, figs: dict[str, Figure], made: dict[str, Any]
                  ) -> tuple[list[str], list[str], dict[str, Any]]:
    present, damaged = [], []
    numbers: dict[str, Any] = {}
    for fig_name in figs:
        path = res.out / "data" / f"numbers_{fig_name}.json"
        if fig_name not in made or not path.exists():
            continue
        try:
            numbers[fig_name] = read_json(path)
            present.append(fig_name)
        except ValueError as exc:
            damaged.append(f"{fig_name} ({exc})")
    return present, damaged, numbers


def _seconds(out: Path) -> dict[str, float]:
    seconds: dict[str, float] = {}
    for p in (out / "data").glob("seconds_*.json"):
        try:
            seconds[p.stem[len("seconds_"):]] = float(read_json(p))
        except (ValueError, TypeError):
            continue
    return seconds


def report_markdown(res: Result, figs: dict[str, Figure], manifest: dict[str, Any] | None = None) -> str:
    """The report as Markdown (see ``write_report``)."""
    made = (manifest or {}).get("figures") or {f: "this run" for f in res.figures}
    present, damaged, numbers = _read_numbers(res, figs, made)
    seconds = _seconds(res.out)
    this_run = set(res.figures)
    earlier = [n for n in present if n not in this_run]
    ctx = _Context(res.out, present, figs)
    lines = ["# valrod: the paper reproduced", "",
             f"valrod {__version__}, Python {platform.python_version()}, numpy {np.__version__}, "
             f"{platform.machine()}; last run: {', '.join(res.figures)} in {res.seconds:.1f} s "
             f"(wall time); datasets total {sum(seconds.values()):.1f} s of compute.", "",
             f'Paper: "{paper.TITLE}". Its captions are quoted as printed; each figure\'s numbers follow in '
             "tables.", "",
             "Quantities are scaled as in the paper (eq. 12): Q = M1 L/EI, T = F1 L^2/EI (tension positive), "
             "st = s_t/L, alpha = EI/GJ = 1; phi in radians. Solid: stable, dashed: unstable (direct "
             "conjugate-point test).", "",
             'Columns: "paper" is the number the paper prints ("–": nothing to compare); "ours - paper" '
             'and "ours - closed form" are differences of our value; "agreement" says whether ours '
             f'{AGREES} (within half a unit of its last printed digit), whether the paper\'s number is one '
             f'of its known slips, or that ours {DIFFERS} and by how much; "{NOT_REACHED}": the path '
             "stopped before that point. " + REDUCTION_RULE, ""]
    if earlier:
        lines += [f"Figures from earlier runs into this directory (each marked): {', '.join(earlier)}.", ""]
    if damaged:
        lines += ["Left out, their numbers files are damaged (rerun them with --only): "
                  + "; ".join(damaged) + ".", ""]
    for name in present:
        f = figs[name]
        when = "" if name in this_run else f" (from the earlier run {made[name]})"
        lines += [f"## {name}{when}", ""] + _caption_lines(name, f)
        if name != "table2":
            lines += [f"![{name}]({name}.png)", ""]
        nums = numbers[name]
        section = SECTIONS.get(name) if isinstance(nums, dict) else None
        lines += (section or _generic)(name, nums, ctx)
    if present:
        lines += slips(ctx, numbers)
    lines += ["## Datasets", ""]
    lines += table(["dataset", "seconds"], [[k, f"{v:.2f}"] for k, v in sorted(seconds.items())])
    return "\n".join(lines).rstrip("\n") + "\n"


def write_report(res: Result, figs: dict[str, Figure], manifest: dict[str, Any] | None = None) -> None:
    """report.md and report.html: each figure the manifest lists (computed in this run, or
    in an earlier run into the same directory, said so) beside the paper's caption, with its
    numbers in tables."""
    md = report_markdown(res, figs, manifest)
    write_text(res.out / "report.md", md)
    write_text(res.out / "report.html", _html(md))


def _tex(text: str) -> str:
    """The text with its TeX spans ($...$: the paper's captions) shown as plain text; the rest,
    valrod's own words (Q_cr, data/slacken_phi0.csv), as written."""
    import re

    return re.sub(r"\$[^$]*\$", lambda m: paper.plain(m.group(0)), text)


def _html_table(rows: list[list[str]]) -> str:
    import html

    head = "<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in rows[0]) + "</tr>"
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_tex(c))}</td>" for c in r) + "</tr>"
                   for r in rows[1:])
    return f"<table>{head}{body}</table>"


def _html(md: str) -> str:
    """The report's Markdown as HTML: headings, quotes, lists, tables (first row the header),
    images, paragraphs; the paper's TeX shown as plain text (s̄t, φ, π)."""
    import html

    out = ["<!doctype html><html><head><meta charset='utf-8'><title>valrod report</title>",
           "<style>body{font-family:sans-serif;max-width:72em;margin:auto}img{max-width:100%}"
           "pre{background:#f4f4f4;padding:.5em}table{border-collapse:collapse;margin:.5em 0}"
           "td,th{border:1px solid #ccc;padding:.2em .5em}th{background:#eee}"
           "blockquote{border-left:3px solid #999;margin-left:0;padding-left:1em}</style></head><body>"]
    in_code = False
    rows: list[list[str]] = []
    items: list[str] = []
    for line in md.splitlines():
        if line.startswith("```"):
            out.append("</pre>" if in_code else "<pre>")
            in_code = not in_code
            continue
        if in_code:
            out.append(html.escape(line))
            continue
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= {"-", " ", ":"} for c in cells):
                rows.append(cells)
            continue
        if rows:
            out.append(_html_table(rows))
            rows = []
        if line.startswith("- "):
            items.append(f"<li>{html.escape(_tex(line[2:]))}</li>")
            continue
        if items:
            out.append("<ul>" + "".join(items) + "</ul>")
            items = []
        text = html.escape(_tex(line))
        if line.startswith("## "):
            out.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            out.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("> "):
            out.append(f"<blockquote>{html.escape(_tex(line[2:]))}</blockquote>")
        elif line.startswith("!["):
            src = line[line.index("(") + 1 : line.rindex(")")]
            out.append(f"<p><img src='{html.escape(src)}' alt='{html.escape(src)}'></p>")
        elif line:
            out.append(f"<p>{text}</p>")
    if rows:
        out.append(_html_table(rows))
    if items:
        out.append("<ul>" + "".join(items) + "</ul>")
    out.append("</body></html>")
    return "\n".join(out)
