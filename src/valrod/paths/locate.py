"""Locating where a scalar changes sign between two points: the one root finder of special
points, events and switches.

Every located point of valrod (a fold, an extremum of Q or T, a branch point, a contact, an
event's level, the change of branch of Q_cr) is the zero of a scalar g(x) of a step x along a
path (or of st along two curves), each value of g costing a corrected equilibrium. The Illinois
variant of regula falsi brackets the zero from both sides and converges superlinearly without
derivatives; each trial receives the payloads (corrected states) of the two ends that bracket
it, so that its Newton can start from their interpolation instead of from the tangent.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from valrod import interrupts

T = TypeVar("T")


@dataclass(frozen=True)
class Root(Generic[T]):
    """A zero of g located (``converged``) or only bracketed: the last trial x, its value, its
    payload (None if no trial succeeded) and the bracket [lo, hi] left."""

    x: float
    value: float
    payload: T | None
    converged: bool
    lo: float
    hi: float
    trials: int


def illinois(g: Callable[[float, T | None, T | None], tuple[float, T] | None], a: float, ga: float,
             b: float, gb: float, *, xtol: float, gtol: float = 0.0, max_iter: int = 60,
             pa: T | None = None, pb: T | None = None, retry_midpoint: bool = True) -> Root[T]:
    """The zero of g in the bracket (a, b), ga and gb of opposite signs (or one zero), by the
    Illinois method: a secant step within the bracket (the midpoint if it falls outside), the
    end kept twice in a row weighted by one half. ``g(x, p_lo, p_hi)`` returns (value, payload)
    or None where it cannot be evaluated (then the midpoint is tried once if
    ``retry_midpoint``, else the search stops, unconverged); p_lo, p_hi are the payloads of
    the current bracket's ends (``pa``, ``pb`` at the start). Converged when |g| <= gtol, g = 0,
    or the bracket is narrower than xtol; an end where g is 0 is returned at once, with the
    payload given for it.
    """
    if not (ga * gb <= 0.0):
        raise ValueError(f"not a bracket: g({a:g}) = {ga:g} and g({b:g}) = {gb:g} have the same sign")
    lo, glo, plo, hi, ghi, phi_ = (a, ga, pa, b, gb, pb) if a <= b else (b, gb, pb, a, ga, pa)
    if glo == 0.0 or ghi == 0.0:  # an end is the zero (its payload as given, None if none)
        x, p = (lo, plo) if glo == 0.0 else (hi, phi_)
        return Root(x, 0.0, p, True, lo, hi, 0)
    best: tuple[float, float, T] | None = None
    side = 0  # -1: lo was replaced last time (hi kept), +1: hi was
    trials = 0
    for _ in range(max_iter):
        interrupts.check()
        x = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not (lo < x < hi) or not math.isfinite(x):
            x = 0.5 * (lo + hi)
        out = g(x, plo, phi_)
        trials += 1
        if out is None and retry_midpoint and x != 0.5 * (lo + hi):
            x = 0.5 * (lo + hi)
            out = g(x, plo, phi_)
            trials += 1
        if out is None:
            break
        gx, px = out
        best = (x, gx, px)
        if gx == 0.0 or abs(gx) <= gtol:
            return Root(x, gx, px, True, lo, hi, trials)
        if (gx > 0) == (glo > 0):
            lo, glo, plo = x, gx, px
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi, phi_ = x, gx, px
            if side == +1:
                glo *= 0.5
            side = +1
        if hi - lo < xtol:
            return Root(x, gx, px, True, lo, hi, trials)
    if best is None:
        return Root(math.nan, math.nan, None, False, lo, hi, trials)
    return Root(best[0], best[1], best[2], False, lo, hi, trials)
