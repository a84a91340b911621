"""Numbers and angles as written on a command line or in a sweep's axis.

Pure parsing, no click: ``valrod.cli`` wraps these in its parameter types and
``valrod.studies.sweeps`` reads range bounds with them.
"""

from __future__ import annotations

import math
import re

_DECIMAL = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")  # ASCII digits only
_WORDS = re.compile(r"[+-]?(inf|infinity|nan)", re.IGNORECASE)


def parse_real(text: str) -> float:
    """A number as written on a command line: 2, -1.5, .5, 1e-10, inf or nan (the studies
    say which are allowed where); ValueError for anything else, including Python-only
    spellings such as 1_0, 0x10 or an empty string."""
    t = text.strip()
    if _DECIMAL.fullmatch(t) or _WORDS.fullmatch(t):
        return float(t)
    raise ValueError(f"{text!r} is not a number")


def parse_angle(text: str) -> float:
    """A twist angle in radians: a number, or a multiple of pi written as 4pi, -2.5pi, pi/2
    (spaces and ``*`` ignored); ValueError for anything else."""
    t = text.strip().lower().replace(" ", "").replace("*", "")
    try:
        if "pi" not in t:
            return parse_real(t)
        head, _, tail = t.partition("pi")
        factor = 1.0 if head in ("", "+") else -1.0 if head == "-" else parse_real(head)
        if tail.startswith("/"):
            factor /= parse_real(tail[1:])
        elif tail:
            raise ValueError(tail)
        return factor * math.pi
    except (ZeroDivisionError, OverflowError):
        raise ValueError(f"{text!r} is not an angle") from None
