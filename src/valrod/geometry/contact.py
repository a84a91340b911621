"""Thickness of a state and the self-contact of a rod of radius r (issue 12, section 2).

A rod of radius r (scaled by the span L) whose centreline has thickness Delta < r
overlaps itself. The thickness of an open curve in the sense of Gonzalez and Maddocks
(2002) is the smallest of

- the local radius of curvature 1/kappa(s), kappa = |(M2, M3)| (the bending curvature in
  units of 1/L, DESIGN.md section 2): a tube thicker than that folds over itself at s;
- half the distance of the closest pair of centreline points whose chord is normal to the
  rod at both ends (a double critical point of the distance |r(s1) - r(s2)|): a tube
  thicker than that touches itself across the chord.

``thickness(eq)`` finds both: the curvature maximum by Newton on d(k^2)/ds = 0 from the
largest sampled curvature, the pairs from the local minima of the distance on a sampling
(pairs beside the diagonal s1 = s2 excluded: those shrink to 0 with the spacing, and are the
curvature's business), each refined by Newton on the two arc lengths until the chord is
normal to both tangents to rounding. The sampling is fine enough to resolve a loop under
the state's tension (a loop's size is about 1/sqrt(|F|) L). A crossing (the planar loop)
has thickness 0.

``contact_event(r)`` is the continuation event of first contact (``Event``): the
thickness falls to r (``valrod.studies.onset_chart`` compares that contact with the snaps
of the twist path over st).

Arc lengths s are in [0, 1] (fractions of the rod's length st L), positions in units of L.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

# Samples per unit of rod length st L, times (1 + sqrt(|F|)): a loop under tension |F| has
# a length of about 2 pi/sqrt(|F|) L, so about a hundred samples along it
SAMPLES_PER_LENGTH = 16
MIN_SAMPLES, MAX_SAMPLES = 401, 20_001
# Two points of the centreline closer than this (units of L) are a crossing: the distance's
# gradient vanishes there whatever the chord's direction, which is then rounding
CROSSING = 1e-10
# A refined pair this close (in s1 + s2) to an excluded pair is that pair
EXCLUDED = 1e-6
# Distance rows per block of the pairwise search (its memory: BLOCK x samples doubles, 40 MB)
BLOCK = 256


class Centreline(Protocol):
    """What the thickness needs of a state: its centreline and curvature along s in [0, 1].

    ``length``: dr/ds = length d1 (positions and curvatures in one unit of length);
    ``states(s)``: (n, 13) states at increasing s, quaternion at 6:10, position at 10:13;
    ``bending(s, states)``: (n, 2) curvatures (k2, k3) of the centreline about d2, d3;
    ``bending_rates(s, y)``: (d k^2/ds, d^2 k^2/ds^2) at one state, k^2 = k2^2 + k3^2;
    ``samples()``: how many samples resolve its loops; ``straight``: known to be straight.
    """

    length: float
    straight: bool

    def states(self, s: np.ndarray) -> np.ndarray: ...  # pragma: no cover

    def bending(self, s: np.ndarray, states: np.ndarray) -> np.ndarray: ...  # pragma: no cover

    def bending_rates(self, s: float, y: np.ndarray) -> tuple[float, float]: ...  # pragma: no cover

    def samples(self) -> int: ...  # pragma: no cover


class ValCurve:
    """The centreline of a state of the VAL elastica (an equilibrium or a contact state: st,
    alpha, unknowns, shape): length st, curvatures (M2, M3) in units of 1/L."""

    def __init__(self, eq: Any) -> None:
        self.eq = eq
        self.length = float(eq.st)
        self.straight = eq.st == 1.0

    def states(self, s: np.ndarray) -> np.ndarray:
        return np.asarray(self.eq.shape(s).states)

    def bending(self, s: np.ndarray, states: np.ndarray) -> np.ndarray:
        return states[:, 4:6]

    def bending_rates(self, s: float, y: np.ndarray) -> tuple[float, float]:
        return _bending_rates(y, self.eq.st, self.eq.alpha)

    def samples(self) -> int:
        return samples_for(self.eq)


class RodCurve:
    """The centreline of a state of any rod problem (``RodState``): positions, lengths and
    curvatures in the problem's length scale; curvatures u0 + m / B about d2, d3."""

    def __init__(self, state: Any) -> None:
        self.state = state
        self.length = state.length
        self.straight = False

    def states(self, s: np.ndarray) -> np.ndarray:
        return np.asarray(self.state.at(s))

    def bending(self, s: np.ndarray, states: np.ndarray) -> np.ndarray:
        return np.asarray(self.state.curvatures(s, states))[:, 1:3]

    def bending_rates(self, s: float, y: np.ndarray) -> tuple[float, float]:
        sec = int(self.state.section_of(np.array([s]))[0])
        return rod_bending_rates(y, self.state.shooting.params(self.state.v)[sec])

    def samples(self) -> int:
        force = float(np.max(np.linalg.norm(self.state.node_states()[:, 0:3], axis=1)))
        return sample_count(self.length, force)


def rod_bending_rates(y: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """(d k^2/ds, d^2 k^2/ds^2) of any rod at the state y under the kernel parameters p
    (``kernels.rod3d``: [ell, C, B2, B3, u0, f]), k^2 = u2^2 + u3^2, u = u0 + K^-1 m: from
    m' = ell (m x u + w x e1) and w' = -ell (u x w + R^T f), w = R^T n the body force."""
    from valrod.rod.layout import rotation

    ell, K, u0, f = p[0], p[1:4], p[4:7], p[7:10]
    m = y[3:6]
    u = u0 + m / K
    Rt = rotation(y[6:10] / np.linalg.norm(y[6:10])).T
    w = Rt @ y[0:3]
    e1 = np.array([1.0, 0.0, 0.0])
    dm = ell * (np.cross(m, u) + np.cross(w, e1))
    du = dm / K
    dw = -ell * (np.cross(u, w) + Rt @ f)
    ddm = ell * (np.cross(dm, u) + np.cross(m, du) + np.cross(dw, e1))
    g = 2.0 * (u[1] * du[1] + u[2] * du[2])
    h = 2.0 * (du[1] ** 2 + du[2] ** 2 + u[1] * ddm[1] / K[1] + u[2] * ddm[2] / K[2])
    return float(g), float(h)


def centreline(eq: Any) -> Centreline:
    """eq as a Centreline: a rod problem's state (``RodState``) or a VAL state."""
    return RodCurve(eq) if hasattr(eq, "twist_turns") else ValCurve(eq)


@dataclass(frozen=True)
class Thickness:
    """The thickness of one state and where it is attained.

    value: Delta (units of L); kind: "curvature" (the local radius of curvature at s1 =
    s2) or "pair" (half the distance of the closest double-critical pair s1 < s2);
    point1, point2: the centreline points there (equal for "curvature");
    curvature_radius: the smallest local radius of curvature (at s_curvature);
    pair_distance: the distance of the closest double-critical pair (inf if none).
    """

    value: float
    kind: str
    s1: float
    s2: float
    point1: tuple[float, float, float]
    point2: tuple[float, float, float]
    curvature_radius: float
    s_curvature: float
    pair_distance: float

    def to_dict(self) -> dict[str, Any]:
        """The JSON keys of ``valrod solve``: infinite (the straight rod) is null."""
        finite = math.isfinite(self.value)
        return {"thickness": self.value if finite else None, "thickness_kind": self.kind if finite else None,
                "thickness_s1": self.s1 if finite else None, "thickness_s2": self.s2 if finite else None}


def samples_for(eq: Any) -> int:
    """Number of centreline samples that resolves the loops of eq."""
    return sample_count(eq.st, float(np.linalg.norm(eq.unknowns[0:3])))


def sample_count(length: float, force: float) -> int:
    """Samples that resolve the loops of a rod this long under this force (both scaled): a loop
    is about 2 pi / sqrt(force) long, so SAMPLES_PER_LENGTH (1 + sqrt(force)) a unit length."""
    n = SAMPLES_PER_LENGTH * length * (1.0 + math.sqrt(force))
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, math.ceil(n))))


def tangent_frames(states: np.ndarray, bend: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents d1 (n, 3) and their derivatives per unit of rod length, d1' = R (w x e1)
    (n, 3), from states (n, 13) and the curvatures (k2, k3) about d2, d3 (n, 2; default the
    VAL state's (M2, M3)): w x e1 = (0, k3, -k2)."""
    q = states[:, 6:10] / np.linalg.norm(states[:, 6:10], axis=1)[:, None]
    q0, q1, q2, q3 = q.T
    col = np.array([
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)],
        [2 * (q1 * q2 - q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 + q0 * q1)],
        [2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ])  # col[k] = R e_k, each (3, n)
    d1 = col[0].T
    k = states[:, 4:6] if bend is None else bend
    dd1 = (col[1] * k[:, 1] - col[2] * k[:, 0]).T
    return d1, dd1


def _bending_rates(y: np.ndarray, st: float, alpha: float) -> tuple[float, float]:
    """(d k^2/ds, d^2 k^2/ds^2) at the state y, k^2 = M2^2 + M3^2, from the rod equations:
    M' = st (M x w + F x e1), M'' = st (M' x w + M x w' + F' x e1), w = (alpha M1, M2, M3)."""
    from valrod.rod.equations import rhs

    d = rhs(y, st, alpha)
    F1, M, M1 = d[0:3], y[3:6], d[3:6]
    w = np.array([alpha * M[0], M[1], M[2]])
    w1 = np.array([alpha * M1[0], M1[1], M1[2]])
    M2 = st * (np.cross(M1, w) + np.cross(M, w1) + np.array([0.0, F1[2], -F1[1]]))
    g = 2.0 * (M[1] * M1[1] + M[2] * M1[2])
    h = 2.0 * (M1[1] ** 2 + M1[2] ** 2 + M[1] * M2[1] + M[2] * M2[2])
    return float(g), float(h)


def _curvature_radius(c: Centreline, s: np.ndarray, states: np.ndarray) -> tuple[float, float]:
    """(smallest local radius of curvature, where): the largest sampled curvature refined by
    Newton on d k^2/ds = 0 within its two neighbouring samples."""
    bend = c.bending(s, states)
    k2 = bend[:, 0] ** 2 + bend[:, 1] ** 2
    i = int(np.argmax(k2))
    if k2[i] == 0.0:
        return math.inf, float(s[i])
    lo, hi = float(s[max(i - 1, 0)]), float(s[min(i + 1, s.size - 1)])
    x, best, y = float(s[i]), float(k2[i]), states[i]
    for _ in range(20):
        g, h = c.bending_rates(x, y)
        if not h < 0.0:  # not a maximum's neighbourhood: keep the sample
            break
        xn = min(max(x - g / h, lo), hi)
        if xn == x:
            break
        at = np.array([xn])
        yn = c.states(at)[0]
        bn = c.bending(at, yn[None, :])[0]
        kn = float(bn[0] ** 2 + bn[1] ** 2)
        if kn < best * (1.0 - 1e-15):  # Newton overshot: the sample's neighbourhood is flat
            break
        step, x, y, best = abs(xn - x), xn, yn, max(best, kn)
        if step < 1e-13:
            break
    return 1.0 / math.sqrt(best), x


def _pair_candidates(P: np.ndarray, gap: int) -> list[tuple[int, int]]:
    """Index pairs (i, j), j - i > gap, 0 < i < j < n - 1, at which the sampled distance
    |P_i - P_j| is a local minimum over its eight neighbours (those by the diagonal
    included): first the minima along each row, then the full test on those few."""
    n = P.shape[0]
    sq = np.sum(P * P, axis=1)
    rows_all, cols_all = [], []
    for a in range(1, n - 1, BLOCK):
        rows = np.arange(a, min(a + BLOCK, n - 1))
        D = sq[rows, None] + sq[None, :] - 2.0 * (P[rows] @ P.T)
        row_min = (D[:, 1:-1] <= D[:, :-2]) & (D[:, 1:-1] <= D[:, 2:])
        # j - i > gap (the row minimum at the diagonal is no pair)
        row_min &= np.arange(1, n - 1)[None, :] - rows[:, None] > gap
        ii, jj = np.nonzero(row_min)
        rows_all.append(rows[ii])
        cols_all.append(jj + 1)
    first = np.concatenate(rows_all) if rows_all else np.zeros(0, int)
    second = np.concatenate(cols_all) if cols_all else np.zeros(0, int)

    def d2(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        v = P[i] - P[j]
        return np.sum(v * v, axis=1)

    here = d2(first, second)
    keep = np.ones(first.size, dtype=bool)
    for di in (-1, 1):
        for dj in (-1, 0, 1):
            keep &= here <= d2(first + di, second + dj)
    return [(int(i), int(j)) for i, j in zip(first[keep], second[keep])]


def _refine_pair(c: Centreline, s1: float, s2: float, max_iter: int = 30
                 ) -> tuple[float, float, np.ndarray, np.ndarray] | None:
    """Newton on (s1, s2) for the double critical point of f = |r(s1) - r(s2)|^2 / 2:
    (r1 - r2) . d1(s1) = 0 and (r1 - r2) . d1(s2) = 0 (the chord normal to both tangents).
    None if it leaves the rod or the pair collapses onto the diagonal."""
    L = c.length  # d r / ds = L d1 and d d1 / ds = L d1'
    for _ in range(max_iter):
        at = np.array([s1, s2])
        y = c.states(at)
        d, dd = tangent_frames(y, c.bending(at, y))
        ch = y[0, 10:13] - y[1, 10:13]
        g = np.array([L * (ch @ d[0]), -L * (ch @ d[1])])
        H = np.array([[L * L * (d[0] @ d[0]) + L * L * (ch @ dd[0]), -L * L * (d[0] @ d[1])],
                      [-L * L * (d[0] @ d[1]), L * L * (d[1] @ d[1]) - L * L * (ch @ dd[1])]])
        try:
            step = np.linalg.solve(H, -g)
        except np.linalg.LinAlgError:
            return None
        s1n, s2n = s1 + float(step[0]), s2 + float(step[1])
        if not (0.0 < s1n < s2n < 1.0):
            return None
        s1, s2 = s1n, s2n
        if float(np.max(np.abs(step))) < 1e-13:
            break
    at = np.array([s1, s2])
    y = c.states(at)
    d, _ = tangent_frames(y, c.bending(at, y))
    ch = y[0, 10:13] - y[1, 10:13]
    dist = float(np.linalg.norm(ch))
    if dist < CROSSING:  # the centreline passes through itself here: thickness 0
        return s1, s2, y[0, 10:13], y[1, 10:13]
    # a double critical point has its chord normal to both tangents; one beside the
    # diagonal (chord ~ arc) is the curvature's limit, not a pair
    if max(abs(ch @ d[0]), abs(ch @ d[1])) > 1e-8 * dist or dist > 0.999 * L * (s2 - s1):
        return None
    return s1, s2, y[0, 10:13], y[1, 10:13]


def thickness(eq: Any, samples: int | None = None, exclude: tuple[float, float] | None = None) -> Thickness:
    """Thickness of the centreline of eq (Gonzalez and Maddocks), to rounding; infinite for
    the straight rod (st = 1: no curvature, no pair). ``exclude``: a pair (s1, s2) left out
    (a contact already made: the thickness elsewhere). eq: a VAL state or a ``Centreline``
    (a state of any rod problem); lengths in the units of its positions."""
    c = centreline(eq)
    if c.straight:
        far = (math.nan, math.nan, math.nan)
        return Thickness(math.inf, "curvature", math.nan, math.nan, far, far, math.inf, math.nan, math.inf)
    n = samples or c.samples()
    s = np.linspace(0.0, 1.0, n)
    states = c.states(s)
    rho, s_rho = _curvature_radius(c, s, states)
    P = states[:, 10:13]
    # pairs closer along the rod than a few samples are the curvature's (see _refine_pair)
    best: tuple[float, float, float, np.ndarray, np.ndarray] | None = None
    for i, j in _pair_candidates(P, gap=2):
        found = _refine_pair(c, float(s[i]), float(s[j]))
        if found is None:
            continue
        s1, s2, p1, p2 = found
        if exclude is not None and abs(s1 - exclude[0]) + abs(s2 - exclude[1]) < EXCLUDED:
            continue
        dist = float(np.linalg.norm(p1 - p2))
        if best is None or dist < best[0]:
            best = (dist, s1, s2, p1, p2)
    pair = best[0] if best is not None else math.inf
    at = c.states(np.array([s_rho]))[0, 10:13]
    if best is not None and 0.5 * pair < rho:
        _, s1, s2, p1, p2 = best
        return Thickness(0.5 * pair, "pair", s1, s2, _point(p1), _point(p2), rho, s_rho, pair)
    pt = _point(at)
    return Thickness(rho, "curvature", s_rho, s_rho, pt, pt, rho, s_rho, pair)


def _point(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def thickness_value(eq: Any) -> float:
    """thickness(eq).value: the quantity of the contact event (picklable)."""
    return thickness(eq).value


def contact_facts(eq: Any) -> dict[str, float]:
    """Where a state at contact touches itself: the two arc lengths and the contact point
    (the chord's midpoint; the point of largest curvature for a curvature contact)."""
    th = thickness(eq)
    mid = 0.5 * (np.asarray(th.point1) + np.asarray(th.point2))
    return {"s1": th.s1, "s2": th.s2, "x": float(mid[0]), "y": float(mid[1]), "z": float(mid[2]),
            "thickness": th.value, "curvature_contact": float(th.kind == "curvature")}


def check_radius(radius: Any) -> float:
    """radius as a float, or ValueError: a rod radius is a positive finite number (units of
    L), below half the span (a thicker rod cannot bend between clamp and sleeve)."""
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"the rod radius must be a number, got {radius!r}") from None
    if isinstance(radius, bool) or not (0.0 < r < 0.5):  # also nan, inf
        raise ValueError(f"the rod radius must lie in (0, 0.5) (units of the span L), got {radius!r}")
    return r


def contact_event(radius: float) -> Any:
    """The continuation event of first contact of a rod of radius ``radius`` (units of L):
    the thickness of the centreline falls to it."""
    from valrod.paths.continuation import Event

    return Event(kind="contact", quantity=thickness_value, level=check_radius(radius), name="thickness",
                 describe=contact_facts)
