"""The paper's own words and numbers, for the report to quote and compare against.

Source: the complete reference copy of "Large deflections of spatial variable-arc-length
elastica under terminal forces" (``paper/val-elastica.md``). Captions are quoted verbatim (TeX
as in the copy); every number the paper prints for a figure or table valrod recomputes is
here with its snippet as printed, its value and the unit of its last printed digit. These
are the paper's facts, shipped as data to be shown beside ours: nothing computes with them.
Where a printed number is one of the paper's known slips (DESIGN.md, "Known paper slips")
its ``slip`` says which, so that the report does not count it as our error.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

__all__ = ["TITLE", "Caption", "PrintedValue", "CAPTIONS", "TABLE2_ST", "TABLE2", "PRINTED",
           "printed", "lookup", "plain"]

TITLE = "Large deflections of spatial variable-arc-length elastica under terminal forces"


@dataclass(frozen=True)
class Caption:
    """A caption of the paper: its label ("Fig. 4") and its text, verbatim from the copy."""

    label: str
    text: str


@dataclass(frozen=True)
class PrintedValue:
    """A number the paper prints for one of its figures or tables.

    ``printed``: the snippet as it stands in the copy (TeX; for Table 2 the cell); ``value``:
    its number; ``step``: the unit of its last printed digit (0.001 for "19.994", 0 for an
    exact value such as 2 pi), so a value agrees with it to the printed digits within step/2;
    ``quantity``: the report's column it compares with (phi in rad, st = s_t/L, Q = M1 L/EI,
    T = F1 L^2/EI); ``point``: the figure panel or point name; ``where``: caption, section or
    table it is printed in; ``slip``: why the printed number is a known slip of the paper
    ("" if it is none).
    """

    figure: str
    point: str
    quantity: str
    printed: str
    value: float
    where: str
    step: float = 0.0
    slip: str = ""


_FIG4 = Caption("Fig. 4", r"Load-deflection curve between torque $\bar{Q}$ and twist angle $\phi(1)$ at "
                r"various values of total arc-length $\bar{s}_{t}$ : (a) $1<\bar{s}_{t}<3$; (b) "
                r"$3 \leq \bar{s}_{t}<10$ : solid line is stable path, dash line is unstable path")
_FIG6 = Caption("Fig. 6", r"Relationship between axial force $\bar{T}$ and twist angle $\phi(1)$ at various "
                r"values of total arc-length $\bar{s}_{t}$ : (a) $1<\bar{s}_{t}<3$, (b) "
                r"$3 \leq \bar{s}_{t}<10$")

#: Caption of each figure valrod reproduces (fig4a and fig4b share the paper's Fig. 4).
CAPTIONS: dict[str, Caption] = {
    "fig1": Caption("Fig. 1", "Equilibrium paths for clamped VAL and fixed total arc-length elastica"),
    "fig4a": _FIG4,
    "fig4b": _FIG4,
    "fig5": Caption("Fig. 5", r"Equilibrium configurations of VAL elastica for $\bar{s}_{t}=1.25$ : (a) "
                    r"$\phi(1)=0$, (b) $\phi(1)=12$, (c) $\phi(1)=23.2$, (d) $\phi(1)=2 \pi$, (e) "
                    r"$\phi(1)=-10.65$, (f) $\phi(1)=4 \pi$"),
    "fig6a": _FIG6,
    "fig6b": _FIG6,
    "fig7": Caption("Fig. 7", r"Critical torque $\bar{Q}_{c r}$ and maximum axial force $\bar{T}_{\max }$ at "
                    r"various total arc-length $\bar{s}_{t}$"),
    "fig8": Caption("Fig. 8", r"Load-deflection curves between axial force $\bar{T}$ and total arc-length "
                    r"$\bar{s}_{t}$ at various values of twist angle $\phi(1)=0, \pi, 2 \pi, 3 \pi$ and "
                    r"$4 \pi$ : solid line is stable path, dash line is unstable path"),
    "fig9": Caption("Fig. 9", r"Equilibrium configuration of VAL elastica in slackening process for the case "
                    r"of $\phi(1)=\pi$ : (a) $\bar{s}_{t}=1.5$, (b) $\bar{s}_{t}=4.05$, "
                    r"(c) $\bar{s}_{t}=10$"),
    "fig10": Caption("Fig. 10", r"Equilibrium configuration of VAL elastica in slackening process for the "
                     r"case of $\phi(1)=3 \pi$ : (a) $\phi(1)=1.5$, (b) $\phi(1)=2.028$, (c) "
                     r"$\phi(1)=1.275$"),
    "table2": Caption("Table 2", r"Critical torque $\bar{Q}_{c r}$ and maximum axial force "
                      r"$\bar{T}_{\text {max }}$"),
}

#: The st of the paper's Table 2 (printed as its column heads).
TABLE2_ST = (1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)

#: Table 2's cells as printed, one row per quantity, in the order of TABLE2_ST.
TABLE2: dict[str, tuple[str, ...]] = {
    "Q_cr": ("19.994", "2.566", "0.853", "1.008", "1.02", "0.979", "0.922", "0.862", "0.806", "0.753"),
    "T_max": ("400.109", "15.684", "3.508", "1.361", "0.672", "0.381", "0.238", "0.158", "0.110", "0.080"),
}

_PI = math.pi
_FIG10_SLIP = "the caption writes phi(1) where it means st"  # DESIGN.md section 6, known paper slips


def _step(number: str) -> float:
    """The unit of the last digit of a printed number: '19.994' -> 0.001, '12' -> 1."""
    return 10.0 ** -len(number.partition(".")[2])


def _panel(figure: str, point: str, quantity: str, printed: str, value: float | str, slip: str = ""
           ) -> PrintedValue:
    """A caption's panel value: a float is an exact value (n pi), a string the number as printed."""
    where = f"{CAPTIONS[figure].label} caption"
    if isinstance(value, str):
        return PrintedValue(figure, point, quantity, printed, float(value), where, _step(value), slip)
    return PrintedValue(figure, point, quantity, printed, value, where, 0.0, slip)


def _text(figure: str, point: str, number: str, printed: str, where: str) -> PrintedValue:
    return PrintedValue(figure, point, "st", printed, float(number), where, _step(number))


def _table2() -> tuple[PrintedValue, ...]:
    """Table 2's cells as printed values, point 'st = 1.2' etc., quantity Q_cr or T_max."""
    return tuple(PrintedValue("table2", f"st = {st:g}", q, cell, float(cell), f"Table 2, row {q}",
                              _step(cell))
                 for q, cells in TABLE2.items() for st, cell in zip(TABLE2_ST, cells, strict=True))


#: Every number the paper prints that one of valrod's figures or tables recomputes.
PRINTED: tuple[PrintedValue, ...] = (
    _panel("fig5", "a", "phi", r"(a) $\phi(1)=0$", "0"),
    _panel("fig5", "b", "phi", r"(b) $\phi(1)=12$", "12"),
    _panel("fig5", "c", "phi", r"(c) $\phi(1)=23.2$", "23.2"),
    _panel("fig5", "d", "phi", r"(d) $\phi(1)=2 \pi$", 2 * _PI),
    _panel("fig5", "e", "phi", r"(e) $\phi(1)=-10.65$", "-10.65"),
    _panel("fig5", "f", "phi", r"(f) $\phi(1)=4 \pi$", 4 * _PI),
    _panel("fig9", "a", "st", r"(a) $\bar{s}_{t}=1.5$", "1.5"),
    _panel("fig9", "b", "st", r"(b) $\bar{s}_{t}=4.05$", "4.05"),
    _panel("fig9", "c", "st", r"(c) $\bar{s}_{t}=10$", "10"),
    _panel("fig10", "a", "st", r"(a) $\phi(1)=1.5$", "1.5", _FIG10_SLIP),
    _panel("fig10", "b", "st", r"(b) $\phi(1)=2.028$", "2.028", _FIG10_SLIP),
    _panel("fig10", "c", "st", r"(c) $\phi(1)=1.275$", "1.275", _FIG10_SLIP),
    _text("fig8", "B1", "3", r"At total arc-length $\bar{s}_{t}=3$, there is a bifurcation point $B_{1}$",
          "section 6.2"),
    _text("fig8", "B2", "3", r"at $\bar{s}_{t}=3$ (secondary bifurcation point $B_{2}$ )", "section 6.2"),
    _text("fig8", "st-limit at phi(1) = 3 pi", "2.0279", r"never larger than 2.0279 and", "section 6.2"),
    _text("fig8", "st-limit at phi(1) = 4 pi", "1.6668", r"and 1.6668 for twist angle", "section 6.2"),
) + _table2()


def printed(figure: str, quantity: str | None = None) -> list[PrintedValue]:
    """The paper's printed values for one figure (optionally of one quantity)."""
    return [p for p in PRINTED if p.figure == figure and (quantity is None or p.quantity == quantity)]


def lookup(figure: str, point: str, quantity: str) -> PrintedValue | None:
    """The paper's printed value for a point of a figure, None if the paper prints none there."""
    return next((p for p in PRINTED if (p.figure, p.point, p.quantity) == (figure, point, quantity)), None)


_SYMBOLS = ((r"\phi", "φ"), (r"\pi", "π"), (r"\leq", "≤"), (r"\geq", "≥"), (r"\max", "max"),
            (r"\min", "min"), (r"\alpha", "α"))


def plain(tex: str) -> str:
    """TeX snippets (the paper's captions, our panel titles) as plain Unicode text: s̄t, φ, π, ≤."""
    s = re.sub(r"\\text\s*\{([^}]*)\}", r"\1", tex)
    s = re.sub(r"\\bar\s*\{?([A-Za-z])\}?", lambda m: m.group(1) + "\u0304", s)
    for a, b in _SYMBOLS:
        s = s.replace(a, b)
    s = re.sub(r"_\{([^}]*)\}", lambda m: m.group(1).replace(" ", ""), s)
    s = re.sub(r"_([A-Za-z0-9])", r"\1", s)
    s = re.sub(r"(\d)\s+π", r"\1π", s)
    return s.replace("$", "").replace("{", "").replace("}", "")
