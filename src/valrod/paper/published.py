"""The paper's own words and numbers, for the report to quote and compare against.

Source: the reference copy of "Large deflections of spatial variable-arc-length elastica
under terminal forces" (``paper/val-elastica.md``). Captions are quoted verbatim (TeX as in
the copy). A few published numbers are marked ``[withheld]`` in that copy; they are absent
here (``value`` None) and the report says "not in our copy" instead of guessing them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

__all__ = ["TITLE", "WITHHELD", "NOT_IN_COPY", "Caption", "PrintedValue", "CAPTIONS", "TABLE2_ST", "PRINTED",
           "printed", "lookup", "plain"]

TITLE = "Large deflections of spatial variable-arc-length elastica under terminal forces"
WITHHELD = "[withheld]"
NOT_IN_COPY = "not in our copy"


@dataclass(frozen=True)
class Caption:
    """A caption of the paper: its label ("Fig. 4") and its text, verbatim from the copy."""

    label: str
    text: str


@dataclass(frozen=True)
class PrintedValue:
    """A number the paper prints for one of its figures or tables.

    ``printed``: the snippet as it stands in the copy (TeX); ``value``: its number, None when
    the copy withholds it; ``quantity``: the report's column it compares with (phi in rad,
    st = s_t/L dimensionless, Q = M1 L/EI, T = F1 L^2/EI); ``point``: the figure panel or
    point name; ``where``: caption or section it is printed in.
    """

    figure: str
    point: str
    quantity: str
    printed: str
    value: float | None
    where: str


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
                    r"$\phi(1)=0$, (b) $\phi(1)=12$, (c) $\phi(1)=[withheld]$, (d) $\phi(1)=2 \pi$, (e) "
                    r"$\phi(1)=[withheld]$, (f) $\phi(1)=4 \pi$"),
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
                     r"case of $\phi(1)=3 \pi$ : (a) $\phi(1)=1.5$, (b) $\phi(1)=[withheld]$, (c) "
                     r"$\phi(1)=1.275$"),
    "table2": Caption("Table 2", r"Critical torque $\bar{Q}_{c r}$ and maximum axial force "
                      r"$\bar{T}_{\text {max }}$"),
}

#: The st of the paper's Table 2 (printed as its column heads).
TABLE2_ST = (1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)

_PI = math.pi


def _panel(figure: str, point: str, quantity: str, printed: str, value: float | None) -> PrintedValue:
    return PrintedValue(figure, point, quantity, printed, value, f"{CAPTIONS[figure].label} caption")


#: Every number the paper prints that one of valrod's figures or tables recomputes.
PRINTED: tuple[PrintedValue, ...] = (
    _panel("fig5", "a", "phi", r"(a) $\phi(1)=0$", 0.0),
    _panel("fig5", "b", "phi", r"(b) $\phi(1)=12$", 12.0),
    _panel("fig5", "c", "phi", r"(c) $\phi(1)=[withheld]$", None),
    _panel("fig5", "d", "phi", r"(d) $\phi(1)=2 \pi$", 2 * _PI),
    _panel("fig5", "e", "phi", r"(e) $\phi(1)=[withheld]$", None),
    _panel("fig5", "f", "phi", r"(f) $\phi(1)=4 \pi$", 4 * _PI),
    _panel("fig9", "a", "st", r"(a) $\bar{s}_{t}=1.5$", 1.5),
    _panel("fig9", "b", "st", r"(b) $\bar{s}_{t}=4.05$", 4.05),
    _panel("fig9", "c", "st", r"(c) $\bar{s}_{t}=10$", 10.0),
    # the Fig. 10 caption writes phi(1) where it means st (its panels vary st at phi = 3 pi)
    _panel("fig10", "a", "st", r"(a) $\phi(1)=1.5$", 1.5),
    _panel("fig10", "b", "st", r"(b) $\phi(1)=[withheld]$", None),
    _panel("fig10", "c", "st", r"(c) $\phi(1)=1.275$", 1.275),
    PrintedValue("fig8", "B1", "st", r"At total arc-length $\bar{s}_{t}=3$, there is a bifurcation point "
                 r"$B_{1}$", 3.0, "section 6.2"),
    PrintedValue("fig8", "B2", "st", r"at $\bar{s}_{t}=3$ (secondary bifurcation point $B_{2}$ )", 3.0,
                 "section 6.2"),
    PrintedValue("fig8", "st-limit at phi(1) = 3 pi", "st", r"never larger than [withheld]", None,
                 "section 6.2"),
    PrintedValue("fig8", "st-limit at phi(1) = 4 pi", "st", r"and [withheld] for twist angle", None,
                 "section 6.2"),
) + tuple(PrintedValue("table2", f"st = {st:g}", q, WITHHELD, None, "Table 2")
          for q in ("Q_cr", "T_max") for st in TABLE2_ST)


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
