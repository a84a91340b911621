"""Topology of an equilibrium: twist Tw, writhe Wr and link Lk = Tw + Wr (issue 12, item 1).

The rod's centreline runs from the clamp at the origin to the sleeve at (1, 0, 0), both end
tangents along x. It is closed by the two rays of the x axis beyond its ends: from
x = -infinity to the clamp, and from the sleeve to x = +infinity (where the rod leaves
through the sleeve). That closed curve has a writhe (the Gauss double integral over it)
as long as it does not pass through itself.

- ``twist(eq)``: Tw = alpha Q st / (2 pi), the total rotation of the cross-section about
  the tangent, in turns. The twist rate (curvature-twist omega1 = alpha M1, DESIGN.md
  section 2) is alpha Q per unit length of span L; the rod is st long. Q is the scaled
  torque Q L / EI of the rest of valrod; the straight rod (st = 1, Q = phi / alpha) has
  Tw = phi / (2 pi).
- ``writhe(eq)``: Wr of the closed curve, by the exact solid-angle form of the Gauss
  integral for polygons (Klenin and Langowski 2000; kernel in ``_topology_kernels``) on
  the centreline sampled at s = sin^2(pi sigma / 2), sigma equally spaced. The rays are
  exact (semi-infinite segments, no truncation). The polygon's error is a series in even
  powers of the spacing h of sigma (the sampling crowds the points at the two ends, where
  the rays meet the rod: uniform sampling there leaves an h^3 term), so the polygon
  writhes at 32, 64, 128, ... segments are extrapolated by Romberg's scheme (up to h^8)
  until two successive estimates agree to ``tol``.
- ``link(eq)``: Lk = Tw + Wr.

**The Calugareanu-White-Fuller relation.** Extend the material frame along each ray
unchanged (it is e_y at the clamp, e_y turned by phi about x at the sleeve) and close the
ribbon at infinity by turning it back by -phi: the closed ribbon's linking number is a
whole number, Tw + Wr - phi / (2 pi). So ``link_offset`` = Lk - phi / (2 pi) is an
integer for every state, and it cannot change while the state changes continuously and
the closed curve does not pass through itself (Tw, Wr and phi are continuous then). Where
the centreline passes through itself Wr jumps by 2 (the writhe of a crossing changes from
+1 to -1) while Tw and phi are continuous, so the integer changes by +-2. On the twist
path it is 0 at phi = 0 (the planar shape: Q = 0, Wr = 0), hence **even at every point**:
phi - alpha Q st - 2 pi Wr is a multiple of 4 pi, not only of 2 pi. (The same parity
follows from the Euler parameters: the lift q(s) of the frame to unit quaternions ends at
(cos(phi/2), sin(phi/2), 0, 0), which fixes the homotopy class of the frame path in
pi_1(SO(3)) = Z_2, and with it the parity of the link.) Across the planar loop at
phi = 2 pi (a crossing) the integer changes from 0 to -2 (phi decreasing through 2 pi) or
+2 (phi increasing, the mirror half), and it stays there to the return to the planar
shape at phi = +-4 pi, where Q = 0, Wr = 0 and Lk - phi / (2 pi) = -+2. (From st ~ 6.61
the planar shape at phi = 0 and 4 pi crosses itself as well, its lobes overlapping; its
two crossings resolve with opposite signs, and the integer does not change there.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from valrod.kernels import compiled as kern

E_X = np.array([1.0, 0.0, 0.0])  # direction of the rays (the clamp and sleeve axis)

WRITHE_TOL = 1e-10  # default absolute tolerance on Wr
FIRST_SEGMENTS = 32  # polygon segments of the first level (then 64, 128, ...)
MAX_SEGMENTS = 8192  # the finest level tried (8192 segments: 3.4e7 pairs, ~2 s)
ROMBERG_COLUMNS = 3  # extrapolation of the h^2, h^4, h^6 terms: the estimate is O(h^8)
MIN_LEVELS = 4  # at least 32, 64, 128 and 256 segments

# A pair of segments sweeps a solid angle |Omega| <= 2 pi, equal to 2 pi only when the two
# cross. The closed curve is taken to pass through itself when its finest polygon has a
# pair within this of 2 pi: two segments of length h at distance d sweep about
# 2 pi - 8 d / h, so d < ~1e-10 at h ~ 1e-3 (a span L of 1). The writhe is then undefined.
CROSSING_GAP = 1e-6

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Topology:
    """Twist, writhe and link of a state (turns; dimensionless).

    Tw = alpha Q st / (2 pi); Wr: writhe of the centreline closed by the rays along x
    (nan where the curve passes through itself, ``crossing``); Lk = Tw + Wr.
    ``Wr_error``: the last change of the extrapolated writhe (an error estimate, normally
    far above the error itself); ``segments``: polygon segments of the finest level used.
    ``converged``: Wr is defined and resolved to the tolerance asked for.
    """

    Tw: float
    Wr: float
    Lk: float
    Wr_error: float = 0.0
    segments: int = 0
    crossing: bool = False
    converged: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {"Tw": _finite_or_none(self.Tw), "Wr": _finite_or_none(self.Wr),
                "Lk": _finite_or_none(self.Lk)}


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def twist(eq: Any) -> float:
    """Tw = alpha Q st / (2 pi): the twist of the rod in turns (Q scaled by EI/L)."""
    return float(eq.alpha * eq.Q * eq.st / TWO_PI)


def sampling(n: int) -> np.ndarray:
    """The n + 1 arc lengths s in [0, 1] of a polygon of n segments: s = sin^2(pi sigma/2)
    at sigma = j / n. The points crowd at both ends (spacing ~h^2 there), which keeps odd
    powers of h out of the polygon's error; every level's points are among the next's."""
    sigma = np.arange(n + 1) / n
    s = np.sin(0.5 * math.pi * sigma) ** 2
    s[0], s[-1] = 0.0, 1.0
    return s


def polygon_writhe(points: Any, closure: str = "rays") -> float:
    """Writhe of the polygon through ``points`` (n x 3), exact for the polygon.

    closure "rays": the polygon closed by two rays along x, from x = -infinity to its
    first point and from its last point to x = +infinity (as the rod's centreline is);
    "closed": the closed polygon (the last point joined to the first); "open": the open
    polygon alone (the Gauss sum over its own segments). nan if a point is not finite.
    """
    P = np.ascontiguousarray(np.asarray(points, dtype=float))
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise ValueError(f"points must be an (n, 3) array with n >= 2, got shape {P.shape}")
    if closure not in _CLOSURES:
        raise ValueError(f"closure must be one of {', '.join(map(repr, _CLOSURES))}, got {closure!r}")
    return float(kern.writhe_sum(P, E_X, _CLOSURES[closure])[0])


_CLOSURES = {"closed": 0, "rays": 1, "open": 2}  # the kernel's closure codes


def _check_state(eq: Any) -> None:
    if hasattr(eq, "twist_turns"):  # a rod problem's state
        if not eq.converged:
            raise ValueError(f"not an equilibrium ({eq.message or 'not converged'}): it has no topology")
        return
    if not getattr(eq, "success", False):
        raise ValueError(f"not an equilibrium ({eq.status.value}): it has no topology")


@dataclass(frozen=True)
class WritheResult:
    """An extrapolated writhe: value, error estimate, polygon segments of the finest level,
    whether the curve passes through itself (value nan then) and whether ``error <= tol``."""

    value: float
    error: float
    segments: int
    crossing: bool
    converged: bool


def curve_writhe(position: Callable[[np.ndarray], np.ndarray], tol: float = WRITHE_TOL,
                 max_segments: int = MAX_SEGMENTS, axis: np.ndarray = E_X) -> WritheResult:
    """Writhe of the curve s -> position(s), s in [0, 1] (position takes an increasing array
    of s and returns the points, (n, 3)), closed by the rays along ``axis`` (a unit vector,
    default x) beyond its ends.

    Polygons of 32, 64, 128, ... segments at ``sampling(n)``, extrapolated by Romberg's
    scheme, until the error estimate (``_error_estimate``) is below ``tol`` after at least
    four levels, or ``max_segments`` is reached (``converged`` False). A polygon with a pair
    of segments that (nearly) cross, at two successive levels, is a curve that passes
    through itself: value nan, ``crossing`` True. For a curve with a smooth tangent that
    meets the rays along x at its ends (the rod does); at a kink the error is O(h).
    """
    if not tol > 0.0:
        raise ValueError(f"tol must be > 0, got {tol!r}")
    if max_segments < 4 * FIRST_SEGMENTS:
        raise ValueError(f"max_segments must be >= {4 * FIRST_SEGMENTS}, got {max_segments!r}")
    # the points of the first MIN_LEVELS levels at once, each level a subset of the next
    top = FIRST_SEGMENTS * 2 ** (MIN_LEVELS - 1)
    P_top = np.asarray(position(sampling(top)), dtype=float)
    n = FIRST_SEGMENTS
    P = P_top[:: top // n]
    table: list[list[float]] = []
    best: list[float] = []
    changes: list[float] = []
    crossed = 0
    while True:
        w, big = kern.writhe_sum(np.ascontiguousarray(P), axis, 1)
        row = [float(w)]
        for m in range(1, min(len(table), ROMBERG_COLUMNS) + 1):
            row.append(row[m - 1] + (row[m - 1] - table[-1][m - 1]) / (4.0 ** m - 1.0))
        table.append(row)
        best.append(row[-1])
        if len(best) > 1:
            changes.append(abs(best[-1] - best[-2]))
        err = _error_estimate(changes)
        # a crossing seen at two successive levels (a coarse polygon can cross where the
        # curve does not)
        crossed = crossed + 1 if TWO_PI - big < CROSSING_GAP else 0
        if crossed >= 2 or (len(best) >= MIN_LEVELS and err <= tol) or 2 * n > max_segments:
            break
        n *= 2
        if n <= top:
            P = P_top[:: top // n]
            continue
        # the new points halfway (in sigma) between the old ones
        new = np.asarray(position(sampling(n)[1::2]), dtype=float)
        P2 = np.empty((n + 1, 3))
        P2[0::2] = P
        P2[1::2] = new
        P = P2
    if crossed >= 2:
        return WritheResult(math.nan, math.nan, n, True, False)
    return WritheResult(best[-1], err, n, False, err <= tol)


def topology(eq: Any, tol: float = WRITHE_TOL, max_segments: int = MAX_SEGMENTS) -> Topology:
    """Tw, Wr and Lk of the equilibrium ``eq`` (the module docstring says how).

    Wr to ``tol`` (absolute, estimated) with at most ``max_segments`` polygon segments
    (``converged`` False if that is not enough; Wr is then the last estimate); Wr and Lk
    nan where the centreline passes through itself (``crossing``). ValueError if eq is not
    an equilibrium.
    """
    _check_state(eq)
    if hasattr(eq, "twist_turns"):
        return rod_topology(eq, tol, max_segments)
    tw = twist(eq)
    r = curve_writhe(lambda s: eq.shape(s).position, tol, max_segments)
    return Topology(tw, r.value, tw + r.value, r.error, r.segments, r.crossing, r.converged)


def closure_axis(state: Any) -> np.ndarray:
    """The direction of the rays that close the centreline of a rod problem's state: the start's
    tangent at a clamp or sleeve, else the end's, else the span from the start's position to
    the end's (the problem's, or the state's where an end is free)."""
    from valrod.rod.model import Clamp

    lay = state.shooting.layout
    problem = state.problem
    for which in ("start", "end"):
        if isinstance(getattr(problem, which), Clamp):
            t = np.asarray(lay.get(state.v, f"{which}.tangent", 3), dtype=float)
            return t / np.linalg.norm(t)
    ends = state.at(np.array([0.0, 1.0]))[:, 10:13]
    span = ends[1] - ends[0]
    size = float(np.linalg.norm(span))
    return span / size if size > 0.0 else E_X


def rod_topology(state: Any, tol: float = WRITHE_TOL, max_segments: int = MAX_SEGMENTS) -> Topology:
    """Tw, Wr and Lk of a state of any rod problem (``RodState``): Tw = int u1 ds / (2 pi) (the
    turns of d2 about the tangent, by Gauss quadrature), Wr of the centreline closed by two rays
    along ``closure_axis`` (from infinity to r(0), from r(L) to infinity), Lk = Tw + Wr. For the
    paper's rod (clamp at the origin, sleeve on the x axis) these are ``topology``'s."""
    tw = state.twist_turns()
    if straight(state):  # a straight rod lies along its rays: no writhe (its polygons: round-off)
        return Topology(tw, 0.0, tw, 0.0, 0, False, True)
    r = curve_writhe(lambda s: state.at(s)[:, 10:13], tol, max_segments, closure_axis(state))
    return Topology(tw, r.value, tw + r.value, r.error, r.segments, r.crossing, r.converged)


STRAIGHT_BEND = 1e-10  # a bending curvature below this (per unit of the length scale): straight


def straight(state: Any) -> bool:
    """Whether a rod problem's state is straight: its bending curvature, at 65 points, below
    STRAIGHT_BEND (the rays that close it then lie along it: ``closure_axis``)."""
    s = np.linspace(0.0, 1.0, 65)
    u = state.curvatures(s, state.at(s))
    return bool(np.max(np.hypot(u[:, 1], u[:, 2])) * state.length <= STRAIGHT_BEND)


def _error_estimate(changes: list[float]) -> float:
    """Error of the last extrapolated writhe from the changes c_k between successive ones.

    The last change is about the error of the previous estimate; the last estimate's error
    is about c_k times the rate at which the changes fall, taken as the slower of the last
    two rates (one level can agree with the next by chance, e.g. at st = 1.2, phi = -26.5,
    where c falls 7000-fold and then only 10-fold) and never faster than the O(h^8) of the
    extrapolation (2^-8 per level).
    """
    if len(changes) < 3:
        return math.inf if not changes else changes[-1]
    c2, c1, c0 = changes[-3:]
    rates = [c1 / c2 if c2 > 0.0 else 1.0, c0 / c1 if c1 > 0.0 else 1.0, 2.0 ** -8]
    return c0 * min(1.0, max(rates))


def writhe(eq: Any, tol: float = WRITHE_TOL, max_segments: int = MAX_SEGMENTS) -> float:
    """Wr of the centreline of ``eq`` closed by the rays along x (nan where it passes
    through itself)."""
    return topology(eq, tol, max_segments).Wr


def link(eq: Any, tol: float = WRITHE_TOL, max_segments: int = MAX_SEGMENTS) -> float:
    """Lk = Tw + Wr of ``eq`` (turns)."""
    return topology(eq, tol, max_segments).Lk


def link_offset(eq: Any, topo: Topology | None = None) -> float:
    """Lk - phi / (2 pi): a whole number (to round-off and the writhe's tolerance), even on
    the twist path (module docstring); it changes only where the centreline passes through
    itself."""
    t = topo if topo is not None else topology(eq)
    return float(t.Lk - eq.phi / TWO_PI)


def columns(states: Iterable[Any], tol: float = WRITHE_TOL) -> dict[str, np.ndarray]:
    """The branch columns Tw, Wr, Lk of a sequence of states: Tw of every equilibrium, Wr
    and Lk where the writhe is defined and resolved to ``tol`` (nan elsewhere, and all
    three nan for a state that is not an equilibrium or whose shape cannot be drawn)."""
    rows = []
    for eq in states:
        t = math.nan, math.nan, math.nan
        try:
            if eq.success:
                topo = topology(eq, tol)
                t = (topo.Tw, topo.Wr, topo.Lk) if topo.converged else (topo.Tw, math.nan, math.nan)
        except RuntimeError:  # the shape could not be integrated (shooting.IntegrationError)
            pass
        rows.append(t)
    out = np.array(rows, dtype=float).reshape(-1, 3).T
    return {"Tw": out[0], "Wr": out[1], "Lk": out[2]}


def branch_columns(branch: Any, tol: float = WRITHE_TOL) -> dict[str, np.ndarray]:
    """Tw, Wr, Lk of every row of a branch, from its re-solved rows (for files written
    before the branch columns existed): ``columns``."""
    return columns((branch.equilibrium(i) for i in range(len(branch))), tol)
