"""Plain-text tables of the commands' output: the special points of a branch by half of the path,
with a legend line for every mark used."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from typing import Any

from valrod.cli.common import plural


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]], left: Sequence[int] = (),
                 indent: str = "  ") -> list[str]:
    """Lines of a plain-text table: columns as wide as their widest cell, numbers right-
    aligned, the columns in ``left`` left-aligned; no trailing blanks."""
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]

    def line(cells: Sequence[str]) -> str:
        parts = [str(c).ljust(w) if i in left else str(c).rjust(w)
                 for i, (c, w) in enumerate(zip(cells, widths))]
        return (indent + "  ".join(parts)).rstrip()

    return [line(header), *(line(r) for r in rows)]


def fixed(value: float, digits: int) -> str:
    """value with ``digits`` decimals, without a minus sign on a printed zero."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


STUDY_TITLES = {"twist": "slackening-twist path", "slacken": "twist-slackening path",
                "branch_switch": "switched branch", "clamped_rod": "fixed-length clamped rod"}

STABILITY_WORDS = {
    "stable": "no conjugate point (an energy minimum)",
    "unstable": "a conjugate point (Morse index > 0)",
    "marginal": "on the stability boundary, where stability changes (folds, branch points)",
    "undecided": "the test cannot decide (straight rod; with the torque or the pull imposed, a fold of "
                 "phi or st, where the test with st and phi imposed that it builds on is singular)",
    "failed": "the test could not be completed (the CSV's stability_status says why)",
    "not classified": "not tested (the study was stopped)",
}
STATUS_WORDS = {"converged": "located to tolerance",
                "bracketed": "only enclosed between two rows (its bracket is in the sidecar)",
                "at start": "met where the path starts (a rod that overlaps itself before any load)"}


def inputs_text(inputs: dict[str, Any]) -> str:
    """'st = 2, alpha = 1, phi_min = not set': a study's scalar inputs (nested ones left out)."""
    parts = []
    for k, v in inputs.items():
        if isinstance(v, dict):
            continue
        text = "not set" if v is None else f"{v:g}" if isinstance(v, float) else str(v)
        unit = " rad" if k.startswith("phi") and isinstance(v, float) and math.isfinite(v) else ""
        parts.append(f"{k} = {text}{unit}")
    return ", ".join(parts)


def stability_word(br: Any, sp: Any) -> str:
    """stable / unstable, or why neither (the row's stability_status: marginal, ...)."""
    if sp.stable is not None:
        return "stable" if sp.stable else "unstable"
    status = str(br["stability_status"][sp.index]) if "stability_status" in br.columns else "undecided"
    return "failed" if status.startswith("failed") else status


def path_halves(br: Any) -> list[tuple[str, list[Any]]]:
    """The special points grouped by the direction in which the path left its start
    (rows with step >= 0 and step < 0), each group in path order away from the start:
    [(label such as 'phi > 0 half', points)]; one group for a one-way path."""
    sps = list(br.special_points)
    step = br.columns.get("step")
    if step is None or not any(s < 0 for s in step):
        return [("in path order", sps)]
    lam = br[br.parameter]
    start = min(range(len(br)), key=lambda i: abs(step[i]))

    def label(first: int) -> str:
        # named by the way the half leaves the start (at st > 3 a half that leaves towards
        # phi > 0 turns back at a fold near phi = 0.8 and ends at phi = -4 pi)
        rel = ">" if lam[first] > lam[start] else "<" if lam[first] < lam[start] else "="
        return (f"{br.parameter} {rel} {lam[start]:g} half, in path order from "
                f"{br.parameter} = {lam[start]:g}")

    ahead = sorted((sp for sp in sps if step[sp.index] >= 0), key=lambda sp: step[sp.index])
    back = sorted((sp for sp in sps if step[sp.index] < 0), key=lambda sp: -step[sp.index])
    return [(label(min(start + 1, len(br) - 1)), ahead), (label(max(start - 1, 0)), back)]


Column = tuple[str, Callable[[Any, Any], str]]  # header, cell(branch, special point)

VAL_COLUMNS: list[Column] = [
    ("st", lambda br, sp: fixed(sp.st, 6)),
    ("phi (rad)", lambda br, sp: fixed(sp.phi, 8)),
    ("Q L/EI", lambda br, sp: fixed(sp.Q, 10)),
    ("T L^2/EI", lambda br, sp: fixed(sp.T, 8)),
]


def special_points_table(br: Any, values: list[Column]) -> list[str]:
    """The special points of a branch, grouped by half of the path, with a legend line
    for every mark used (stability words, status words, loop)."""
    lines: list[str] = []
    words: set[str] = set()
    statuses: set[str] = set()
    loop = False
    header = ["row", "kind", *(h for h, _ in values), "stability", "status"]
    for label, sps in path_halves(br):
        rows = []
        for sp in sps:
            word = stability_word(br, sp)
            words.add(word)
            statuses.add(sp.status)
            loop = loop or bool(sp.info.get("loop"))
            rows.append([str(sp.index), sp.kind + (" (loop)" if sp.info.get("loop") else ""),
                         *(cell(br, sp) for _, cell in values), word, sp.status])
        lines.append(f"  {label}:" if rows else f"  {label}: no special points")
        if rows:
            lines += format_table(header, rows, left=(1, len(header) - 2, len(header) - 1), indent="    ")
    if words:
        inputs = br.meta.get("inputs", {})
        imposed = ("st and Q imposed" if inputs.get("control") == "torque" else
                   "P and phi imposed" if inputs.get("feed") == "pull" else "st and phi imposed")
        lines += legend(f"stability (direct conjugate-point test, {imposed})", STABILITY_WORDS, words)
        lines += legend("status", STATUS_WORDS, statuses)
        lines += wrap("row: the point's row in the CSV of --out, from 0 (switch --row takes it)"
                      + ("; (loop): a planar shape with no inflection point" if loop else ""))
        if any(sp.kind == "contact" for sp in br.special_points) and inputs.get("contact"):
            lines += wrap(f"contact: where a rod of radius {inputs.get('radius', 0.0):g} L first touches "
                          "itself (thickness = radius); past it the path goes on with the rod pressing on "
                          "itself at one point (rows with f_contact > 0, s1, s2), whose stability is the "
                          "fold rule's from the Morse index at the contact (no direct test there); held by "
                          "its contact the rod can be stable where the free state at the contact is not")
        elif any(sp.kind == "contact" for sp in br.special_points):
            lines += wrap(f"contact: where a rod of radius {inputs.get('radius', 0.0):g} L first touches "
                          "itself (thickness = radius); the rows beyond it are marked penetrating: the "
                          "free path there passes through the rod")
    return lines


def wrap(text: str, width: int = 100) -> list[str]:
    """A legend line, wrapped to ``width`` columns, indented by two and continued by four."""
    return textwrap.wrap(text, width, initial_indent="  ", subsequent_indent="    ",
                         break_on_hyphens=False)


def legend(title: str, meanings: dict[str, str], used: set[str]) -> list[str]:
    """'title: word = meaning; ...' for the words used (known ones first, in their order)."""
    known = [w for w in meanings if w in used] + sorted(used - set(meanings))
    return wrap(f"{title}: " + "; ".join(f"{w} = {meanings.get(w, w)}" for w in known))


def branch_summary(br: Any, values: list[Column] | None = None, title: str | None = None) -> str:
    study = br.meta.get("study", "path")
    head = title or (f"{STUDY_TITLES.get(study, study)} ({inputs_text(br.meta.get('inputs', {}))}): "
                     f"{plural(len(br.special_points), 'special point')}")
    lines = [head, *special_points_table(br, values or VAL_COLUMNS)]
    dis = br.meta.get("stability_disagreements", [])
    if dis:
        shown = ", ".join(map(str, dis[:10])) + (", ..." if len(dis) > 10 else "")
        lines.append(f"  the fold rule and the direct stability test disagree at "
                     f"{plural(len(dis), 'row')}: {shown}")
    return "\n".join(lines)
