"""Compiled kernel of the writhe: the exact Gauss double sum over the segments of a polygon.

For two straight segments, p1 -> p2 and p3 -> p4, the Gauss integral

    G = (1/4 pi) int int (t1 x t2) . (r1 - r2) / |r1 - r2|^3 ds1 ds2

is the signed area, over 4 pi, of the patch that the unit vector along r1 - r2 sweeps on the
sphere. Seen from a point of one segment the other is a great-circle arc, so the patch is
the geodesic quadrilateral whose corners are the directions from the ends of one segment to
the ends of the other (r13, r14, r24, r23, r_ab = p_b - p_a). Its area is the sum of the
angles between the unit normals of consecutive sides (Klenin and Langowski 2000, eq. 15),

    n1 = r13 x r14, n2 = r14 x r24, n3 = r24 x r23, n4 = r23 x r13   (normalised)
    Omega = sign((r34 x r12) . r13) (asin(n1.n2) + asin(n2.n3) + asin(n3.n4) + asin(n4.n1)),

and G = Omega / (4 pi). Each asin(a.b) is evaluated as atan2(a.b, |a x b|) (the same
angle): asin loses half the digits when its argument is near +-1, which is the case for
every pair of a nearly planar curve, where the four terms nearly cancel.

A semi-infinite straight segment (the rays along x that close the rod's centreline) is
the limit p1 -> p2 - L e (or p2 -> p1 + L e), L -> infinity, of the same formula: the
normals that involve the far end tend to e x r (see ``_ray_before`` and ``_ray_after``),
so the rays are exact, with no truncation.

Three collinear corners (a normal of zero length) make the four points coplanar: the pair
then contributes 0 (a pair of segments that cross exactly has no defined writhe anyway).

Plain loops over the pairs, compiled by numba (and ahead of time with the other kernels,
``valrod.kernels.aot``): about 20 ns per pair.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from valrod.kernels import numba_cache as _numba_cache

_numba_cache.harden()

# as the rod kernels: reassociation and contraction only, no assumptions on NaN or infinity
_FAST = {"reassoc", "contract", "arcp", "nsz"}


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _cross(a0: float, a1: float, a2: float, b0: float, b1: float,
           b2: float) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _turn(a0: float, a1: float, a2: float, b0: float, b1: float,
          b2: float) -> tuple[float, float]:
    """(|a x b|, a . b): asin(a . b / |a| |b|) is the argument of |a x b| + i a . b, with no
    loss of digits near +-pi/2 (where asin loses half of them)."""
    x0, x1, x2 = _cross(a0, a1, a2, b0, b1, b2)
    return math.sqrt(x0 * x0 + x1 * x1 + x2 * x2), a0 * b0 + a1 * b1 + a2 * b2


# atan(t) = t (1 - t^2/3 + t^4/5 - ...): the terms up to t^15 give it to within 1e-18 |t|
# for |t| <= 1/16, with no call to the (slow: ~50 ns) library arctangent.
_ATAN_SMALL = 0.0625
_HALF_PI = 0.5 * math.pi


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _arg(x: float, y: float) -> float:
    """atan2(y, x), by its Taylor series near the positive real axis."""
    if x > 0.0 and abs(y) <= _ATAN_SMALL * x:
        t = y / x
        u = t * t
        return t * (1.0 - u * (1.0 / 3.0 - u * (1.0 / 5.0 - u * (1.0 / 7.0 - u * (
            1.0 / 9.0 - u * (1.0 / 11.0 - u * (1.0 / 13.0 - u * (1.0 / 15.0))))))))
    return math.atan2(y, x)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _floor_of_arg(x: float, y: float) -> float:
    """The lower end of the quadrant of atan2(y, x): arg(x + iy) is within pi/2 above it."""
    if y >= 0.0:
        return 0.0 if x >= 0.0 else _HALF_PI
    return -_HALF_PI if x >= 0.0 else -math.pi


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _omega(p0: float, p1: float, p2: float, q0: float, q1: float, q2: float, r0: float,
           r1: float, r2: float, t0: float, t1: float, t2: float, triple: float) -> float:
    """Klenin and Langowski's unsigned Omega* from the normals (of any length) n1 .. n4 =
    p, q, r, t of the four sides of the quadrilateral (``_signed`` applies the sign of the
    triple product). Omega* is 2 pi for two segments that cross, even when they are
    exactly coplanar (triple product 0, Omega 0): that is how a crossing is seen.

    Each angle asin(n_k . n_k+1) (in [-pi/2, pi/2]) is the argument of s_k + i c_k,
    s_k = |n_k x n_k+1|, c_k = n_k . n_k+1, whatever the lengths of the normals (none is
    normalised), and without asin's loss of half the digits near +-pi/2. Their sum is the
    argument of the product z12 z34 (z12 = z1 z2, z34 = z3 z4) plus the multiple of 2 pi
    that the quadrants of z12 and z34 fix: arg z12 + arg z34 lies in an interval of width
    pi that their quadrants give, and only one value of arg(z12 z34) + 2 pi k does. One
    arctangent per pair, most often by a short series (far segments: Omega small).
    """
    if (p0 * p0 + p1 * p1 + p2 * p2 == 0.0 or q0 * q0 + q1 * q1 + q2 * q2 == 0.0
            or r0 * r0 + r1 * r1 + r2 * r2 == 0.0 or t0 * t0 + t1 * t1 + t2 * t2 == 0.0):
        return 0.0  # three collinear corners: the four points are coplanar
    s1, c1 = _turn(p0, p1, p2, q0, q1, q2)
    s2, c2 = _turn(q0, q1, q2, r0, r1, r2)
    s3, c3 = _turn(r0, r1, r2, t0, t1, t2)
    s4, c4 = _turn(t0, t1, t2, p0, p1, p2)
    if s1 == 0.0 or s2 == 0.0 or s3 == 0.0 or s4 == 0.0:
        # coplanar (the normals are parallel): each angle is +-pi/2, and the sum, 0 or 2 pi,
        # is 2 pi exactly when all four turn the same way (the segments cross); the product
        # below would hinge on the signs of zeros here
        return 2.0 * math.pi if (c1 > 0.0 and c2 > 0.0 and c3 > 0.0 and c4 > 0.0) else 0.0
    x12, y12 = s1 * s2 - c1 * c2, s1 * c2 + c1 * s2
    x34, y34 = s3 * s4 - c3 * c4, s3 * c4 + c3 * s4
    # scale both to |.| ~ 1 before the product (the normals' lengths can be far from 1)
    m12 = abs(x12) + abs(y12)
    m34 = abs(x34) + abs(y34)
    if not (m12 > 0.0 and m34 > 0.0):
        return 0.0
    x12, y12, x34, y34 = x12 / m12, y12 / m12, x34 / m34, y34 / m34
    a = _arg(x12 * x34 - y12 * y34, x12 * y34 + y12 * x34)
    mid = _floor_of_arg(x12, y12) + _floor_of_arg(x34, y34) + _HALF_PI
    if mid - a > math.pi:  # (mid is in [-3 pi/2, 3 pi/2], a in (-pi, pi]: one turn at most)
        a += 2.0 * math.pi
    elif mid - a < -math.pi:
        a -= 2.0 * math.pi
    return a


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _signed(w: float, triple: float) -> tuple[float, float]:
    """(Omega, Omega*): Omega* with the sign of the triple product (0 if it is 0)."""
    if triple > 0.0:
        return w, w
    if triple < 0.0:
        return -w, w
    return 0.0, w


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _corners(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, c0: float,
             c1: float, c2: float, d0: float, d1: float, d2: float,
             triple: float) -> tuple[float, float]:
    """(Omega, Omega*) from the corners a, b, c, d (r13, r14, r24, r23): normals a x b,
    b x c, c x d, d x a."""
    p0, p1, p2 = _cross(a0, a1, a2, b0, b1, b2)
    q0, q1, q2 = _cross(b0, b1, b2, c0, c1, c2)
    r0, r1, r2 = _cross(c0, c1, c2, d0, d1, d2)
    t0, t1, t2 = _cross(d0, d1, d2, a0, a1, a2)
    return _signed(_omega(p0, p1, p2, q0, q1, q2, r0, r1, r2, t0, t1, t2, triple), triple)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _triple(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, c0: float,
            c1: float, c2: float) -> float:
    """(a x b) . c"""
    return (a1 * b2 - a2 * b1) * c0 + (a2 * b0 - a0 * b2) * c1 + (a0 * b1 - a1 * b0) * c2


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _pair(P: np.ndarray, i: int, i2: int, j: int, j2: int) -> tuple[float, float]:
    """(Omega, Omega*) of the segments P[i] -> P[i2] and P[j] -> P[j2]."""
    x1, y1, z1 = P[i, 0], P[i, 1], P[i, 2]
    x2, y2, z2 = P[i2, 0], P[i2, 1], P[i2, 2]
    x3, y3, z3 = P[j, 0], P[j, 1], P[j, 2]
    x4, y4, z4 = P[j2, 0], P[j2, 1], P[j2, 2]
    t = _triple(x4 - x3, y4 - y3, z4 - z3, x2 - x1, y2 - y1, z2 - z1, x3 - x1, y3 - y1, z3 - z1)
    return _corners(x3 - x1, y3 - y1, z3 - z1, x4 - x1, y4 - y1, z4 - z1,
                    x4 - x2, y4 - y2, z4 - z2, x3 - x2, y3 - y2, z3 - z2, t)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _ray_before(P: np.ndarray, e: np.ndarray, j: int) -> tuple[float, float]:
    """(Omega, Omega*) of the ray from infinity along e to P[0] and the segment P[j] -> P[j + 1].

    The ray is p1 -> p2 = P[0] with p1 = P[0] - L e, L -> infinity: r13 and r14 tend to
    L e, so n1 -> unit(e x r34), n2 -> unit(e x r24), n4 -> unit(r23 x e) (r13 x r14 =
    r23 x r24 + L e x r34), and the sign is that of (r34 x e) . r23.
    """
    e0, e1, e2 = e[0], e[1], e[2]
    a0, a1, a2 = P[j, 0] - P[0, 0], P[j, 1] - P[0, 1], P[j, 2] - P[0, 2]  # r23
    b0, b1, b2 = P[j + 1, 0] - P[0, 0], P[j + 1, 1] - P[0, 1], P[j + 1, 2] - P[0, 2]  # r24
    c0, c1, c2 = b0 - a0, b1 - a1, b2 - a2  # r34
    p0, p1, p2 = _cross(e0, e1, e2, c0, c1, c2)
    q0, q1, q2 = _cross(e0, e1, e2, b0, b1, b2)
    r0, r1, r2 = _cross(b0, b1, b2, a0, a1, a2)
    t0, t1, t2 = _cross(a0, a1, a2, e0, e1, e2)
    t = _triple(c0, c1, c2, e0, e1, e2, a0, a1, a2)
    return _signed(_omega(p0, p1, p2, q0, q1, q2, r0, r1, r2, t0, t1, t2, t), t)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _ray_after(P: np.ndarray, e: np.ndarray, j: int) -> tuple[float, float]:
    """(Omega, Omega*) of the ray from P[-1] along e to infinity and the segment P[j] -> P[j + 1].

    The ray is p1 = P[-1] -> p2 = p1 + L e, L -> infinity: r23 and r24 tend to -L e, so
    n2 -> unit(e x r14), n3 -> unit(e x r34), n4 -> unit(r13 x e), and the sign is that
    of (r34 x e) . r13.
    """
    n = P.shape[0] - 1
    e0, e1, e2 = e[0], e[1], e[2]
    a0, a1, a2 = P[j, 0] - P[n, 0], P[j, 1] - P[n, 1], P[j, 2] - P[n, 2]  # r13
    b0, b1, b2 = P[j + 1, 0] - P[n, 0], P[j + 1, 1] - P[n, 1], P[j + 1, 2] - P[n, 2]  # r14
    c0, c1, c2 = b0 - a0, b1 - a1, b2 - a2  # r34
    p0, p1, p2 = _cross(a0, a1, a2, b0, b1, b2)
    q0, q1, q2 = _cross(e0, e1, e2, b0, b1, b2)
    r0, r1, r2 = _cross(e0, e1, e2, c0, c1, c2)
    t0, t1, t2 = _cross(a0, a1, a2, e0, e1, e2)
    t = _triple(c0, c1, c2, e0, e1, e2, a0, a1, a2)
    return _signed(_omega(p0, p1, p2, q0, q1, q2, r0, r1, r2, t0, t1, t2, t), t)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def writhe_sum(P: np.ndarray, e: np.ndarray, closure: int) -> tuple[float, float]:
    """Writhe of a polygon with vertices P (n x 3): the sum over pairs of segments of
    Omega / 4 pi, each unordered pair counted twice (the Gauss integrand is symmetric);
    and the largest Omega* of a pair (2 pi only for two segments that cross, coplanar ones
    included).

    closure 0: the closed polygon P[0] -> ... -> P[n-1] -> P[0]. closure 1: the open polygon
    closed by two rays along the unit vector e, from infinity to P[0] and from P[n-1] to
    infinity. closure 2: the open polygon alone (its own pairs of segments). Segments that
    share a vertex contribute 0 (they are coplanar), and so do the two rays (parallel).
    (nan, nan) if P has a non-finite entry.
    """
    n = P.shape[0]
    for i in range(n):
        for k in range(3):
            if not np.isfinite(P[i, k]):
                return np.nan, np.nan
    total = 0.0
    big = 0.0
    if closure == 0:
        for i in range(n):  # segment i: P[i] -> P[(i + 1) % n]
            i2 = (i + 1) % n
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue  # adjacent through the closing segment
                w, ws = _pair(P, i, i2, j, (j + 1) % n)
                total += w
                big = max(big, ws)
    else:
        m = n - 1  # segments
        for i in range(m):
            for j in range(i + 2, m):
                w, ws = _pair(P, i, i + 1, j, j + 1)
                total += w
                big = max(big, ws)
        if closure == 2:
            return 2.0 * total / (4.0 * math.pi), big
        for j in range(1, m):
            w, ws = _ray_before(P, e, j)
            total += w
            big = max(big, ws)
        for j in range(0, m - 1):
            w, ws = _ray_after(P, e, j)
            total += w
            big = max(big, ws)
    return 2.0 * total / (4.0 * math.pi), big
