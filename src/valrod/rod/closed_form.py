"""Closed-form equilibria of clamped elastic rods: the independent truths of the test suite.

Everything here is analytical (elliptic functions, a transcendental buckling condition) and
depends on numpy and scipy only, never on the numerical solver it is used to check.

Scaling (DESIGN.md section 1): lengths by the span L, forces by EI/L^2, moments by EI/L, and
s in [0, 1] is arc length divided by the total arc length st*L. T is the axial force (T < 0 is
compression), Q the torque M1.

Contents:

- the planar clamped-clamped elastica, first symmetric mode (the planar buckled shape with
  inflection points that starts every slackening-twist path), DESIGN.md section 5;
- the linear buckling curve of the clamped twisted rod, the corrected eq. (34), DESIGN.md
  section 2;
- the planar clamped-clamped loop (tangent angle turning once, no inflection point, Q = 0):
  the tension of the twist path at phi = 2 pi, its T_max;
- the end-shortening of the localized loop of a long twisted rod under tension (Neukirch,
  van der Heijden & Thompson 2002).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, special

__all__ = [
    "CLAMPED_EULER_FORCE",
    "CLAMPED_GREENHILL_TORQUE",
    "PLANAR_PARAMETER_LIMIT",
    "PlanarShape",
    "buckling_axial_force",
    "buckling_residual",
    "buckling_torque",
    "localized_loop_end_shortening",
    "planar_axial_force",
    "planar_clamp_moment",
    "planar_loop_axial_force",
    "planar_loop_parameter",
    "planar_parameter",
    "planar_shape",
    "planar_state",
]

_XTOL = 1e-300  # brentq: stop on the relative tolerance alone (4 eps)
_RTOL = 4.0 * np.finfo(float).eps


# --------------------------------------------------------------------------- validation


def _real(name: str, value: object) -> float:
    """``value`` as a finite Python float, or ValueError naming ``name``."""
    is_real = isinstance(value, numbers.Real) or (
        isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"
    )
    if not is_real or isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be a real scalar, got {value!r}")
    out = float(value)  # type: ignore[arg-type]
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    return out


def _arc_length_ratio(st: object) -> float:
    value = _real("st", st)
    if value < 1.0:
        raise ValueError(f"st (total arc length / span) must be >= 1, got {value!r}")
    return value


def _unit_abscissa(s: ArrayLike) -> NDArray[np.float64]:
    raw = np.asarray(s)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"s must be a real scalar or 1-D array, got {s!r}")
    arr = raw.astype(float)
    if arr.ndim > 1:
        raise ValueError(f"s must be a scalar or 1-D array, got shape {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < 0.0) | (arr > 1.0)
    if np.any(bad):
        raise ValueError(f"s must lie in [0, 1] (arc length / total arc length), got {arr[bad][0]!r}")
    return arr


# ------------------------------------------------------------- planar clamped elastica


def _parameter_limit() -> float:
    """m* with 2E(m*) = K(m*): the parameter of the planar mode as st -> infinity."""
    return float(
        optimize.brentq(
            lambda m: 2.0 * special.ellipe(m) - special.ellipk(m), 0.5, 0.99, xtol=_XTOL, rtol=_RTOL
        )
    )


PLANAR_PARAMETER_LIMIT: float = _parameter_limit()
"""m* = 0.826114765...: planar_parameter(st) -> m* as st -> infinity (2E(m*) = K(m*))."""

CLAMPED_EULER_FORCE: float = -4.0 * math.pi**2
"""Axial force of the first clamped-clamped Euler mode, -4 pi^2 (scaled by EI/L^2)."""


def planar_parameter(st: float) -> float:
    """Elliptic parameter m = k^2 of the planar first symmetric mode at arc-length ratio st.

    The root in [0, m*) of st = K(m) / (2E(m) - K(m)), found with brentq to full double
    precision; m = 0 at st = 1 (straight rod at the Euler load), m -> m* as st -> infinity.
    """
    st = _arc_length_ratio(st)
    if st == 1.0:
        return 0.0

    # K - st (2E - K), increasing in m: negative at m = 0, positive where 2E < K.
    def residual(m: float) -> float:
        return float((1.0 + st) * special.ellipk(m) - 2.0 * st * special.ellipe(m))

    return float(optimize.brentq(residual, 0.0, 0.9, xtol=_XTOL, rtol=_RTOL, maxiter=200))


def planar_axial_force(st: float) -> float:
    """Axial force T = -16 (2E - K)^2 = -16 K^2 / st^2 of the planar mode (scaled by EI/L^2).

    T < 0 (compression); T = -4 pi^2 at st = 1 and T -> 0 as st -> infinity.
    """
    st = _arc_length_ratio(st)
    K = float(special.ellipk(planar_parameter(st)))
    return -16.0 * K * K / (st * st)  # = -16 (2E - K)^2 without its cancellation


def planar_clamp_moment(st: float) -> float:
    """Bending moment M3 at the clamp, 2 k sqrt(-T) = 8 k K / st (scaled by EI/L)."""
    st = _arc_length_ratio(st)
    m = planar_parameter(st)
    return 8.0 * math.sqrt(m) * float(special.ellipk(m)) / st


def _jacobi_reduced(
    n: NDArray[np.float64], r: NDArray[np.float64], m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """sn, cn, dn and E(am u | m) at u = 2 n K + r, n integer, |r| <= K.

    Uses the half-period shifts sn(u + 2K) = -sn u, cn(u + 2K) = -cn u, dn(u + 2K) = dn u and
    E(am u) = 2 n E + E(am r); on |r| <= K, am r lies in [-pi/2, pi/2] and Carlson's form
    E(phi) = sin RF(cos^2, dn^2, 1) - (m/3) sin^3 RD(cos^2, dn^2, 1) holds with sin = sn r,
    cos^2 = cn^2 r. This avoids ellipeinc, which some scipy releases get wrong at isolated
    inputs (scipy issue 19498).
    """
    sn, cn, dn, _ = special.ellipj(r, m)
    c2, d2 = cn * cn, dn * dn
    eps_r = sn * special.elliprf(c2, d2, 1.0) - (m / 3.0) * sn**3 * special.elliprd(c2, d2, 1.0)
    sign = 1.0 - 2.0 * np.mod(n, 2.0)
    return sign * sn, sign * cn, dn, 2.0 * n * special.ellipe(m) + eps_r


def _jacobi_epsilon(u: ArrayLike, m: float) -> NDArray[np.float64]:
    """Jacobi's epsilon function E(am u | m) = integral_0^u dn^2(v | m) dv, any real u."""
    u = np.asarray(u, dtype=float)
    K = special.ellipk(m)
    n = np.round(u / (2.0 * K))
    return _jacobi_reduced(n, u - 2.0 * K * n, m)[3]


@dataclass(frozen=True)
class PlanarShape:
    """Planar clamped-clamped elastica, first symmetric mode, sampled at s.

    Arrays have the shape of ``s``. ``theta`` is the tangent angle (rad) from the x axis,
    ``x``, ``y`` the position (scaled by L), ``M3`` the bending moment (scaled by EI/L, equal to
    the curvature d theta / d(arc length / L)). ``parameter`` is m = k^2, ``axial_force`` T.
    """

    st: float
    parameter: float
    axial_force: float
    s: NDArray[np.float64]
    theta: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    M3: NDArray[np.float64]


_Arr = NDArray[np.float64]


def _planar_fields(st: float, s: _Arr) -> tuple[float, float, _Arr, _Arr, _Arr, _Arr, _Arr]:
    """m, T, sn, cn, dn, x, y at s for the planar mode (u = 4 K s)."""
    m = planar_parameter(st)
    k = math.sqrt(m)
    K = float(special.ellipk(m))
    n = np.round(2.0 * s)
    r = 4.0 * K * (s - 0.5 * n)  # s - n/2 is exact (Sterbenz), so the reduction adds no error
    sn, cn, dn, eps = _jacobi_reduced(n, r, m)
    u = 4.0 * K * s
    scale = st / (4.0 * K)
    x = scale * (2.0 * eps - u)
    y = scale * 2.0 * k * (1.0 - cn)
    return m, -16.0 * K * K / (st * st), sn, cn, dn, x, y


def planar_shape(st: float, s: ArrayLike) -> PlanarShape:
    """Shape of the planar first symmetric clamped-clamped mode (DESIGN.md section 5).

    With u = 4 K s: sin(theta/2) = k sn(u | m), M3 = 2 k sqrt(-T) cn u,
    x = (st / 4K) (2 E(am u | m) - u), y = (st / 4K) 2 k (1 - cn u). The rod buckles towards
    y > 0, with inflection points at s = 1/4, 3/4; x(1) = 1, y(1) = 0, theta(1) = 0.
    """
    st = _arc_length_ratio(st)
    s_arr = _unit_abscissa(s)
    m, T, sn, cn, dn, x, y = _planar_fields(st, s_arr)
    k = math.sqrt(m)
    theta = 2.0 * np.arctan2(k * sn, dn)  # cos(theta/2) = dn > 0
    M3 = 2.0 * k * math.sqrt(-T) * cn
    return PlanarShape(st=st, parameter=m, axial_force=T, s=s_arr, theta=theta, x=x, y=y, M3=M3)


def planar_state(st: float, s: ArrayLike) -> NDArray[np.float64]:
    """Full rod state of the planar mode, shape s.shape + (13,), in valrod's layout.

    Columns [F1, F2, F3, M1, M2, M3, q0, q1, q2, q3, x, y, z]: F and M in the body frame,
    F = R^T (T, 0, 0) = (T cos theta, -T sin theta, 0), M = (0, 0, M3); q = (cos(theta/2), 0, 0,
    sin(theta/2)) (scalar first, body to space); r = (x, y, 0). An exact solution of the rod
    equations y' = st f(y) (DESIGN.md section 2) for any alpha, since M1 = 0.
    """
    st = _arc_length_ratio(st)
    s_arr = _unit_abscissa(s)
    m, T, sn, cn, dn, x, y = _planar_fields(st, s_arr)
    k = math.sqrt(m)
    ksn = k * sn
    out = np.zeros(s_arr.shape + (13,))
    out[..., 0] = T * (dn * dn - ksn * ksn)  # T cos theta
    out[..., 1] = -T * 2.0 * ksn * dn  # -T sin theta
    out[..., 5] = 2.0 * k * math.sqrt(-T) * cn
    out[..., 6] = dn  # cos(theta/2)
    out[..., 9] = ksn  # sin(theta/2)
    out[..., 10] = x
    out[..., 11] = y
    return out


# --------------------------------------------------- linear buckling of the twisted rod


def _cos_sqrt(x: float) -> float:
    """cos(pi sqrt(x)), continued to x < 0 as cosh(pi sqrt(-x))."""
    return math.cos(math.pi * math.sqrt(x)) if x >= 0.0 else math.cosh(math.pi * math.sqrt(-x))


def _sin_sqrt_over_sqrt(x: float) -> float:
    """sin(pi sqrt(x)) / sqrt(x), continued to x < 0 as sinh(pi sqrt(-x)) / sqrt(-x); pi at 0."""
    if x == 0.0:
        return math.pi
    if x > 0.0:
        r = math.sqrt(x)
        return math.sin(math.pi * r) / r
    r = math.sqrt(-x)
    return math.sinh(math.pi * r) / r


def buckling_residual(Q: float, T: float) -> float:
    """Residual of the linear buckling condition of the clamped twisted rod (corrected eq. (34)).

    cos(pi sqrt(x)) - cos(pi m) - 2 pi t sin(pi sqrt(x)) / sqrt(x), x = m^2 - 4t, with
    m = Q / (2 pi), t = T / (4 pi^2) (Q scaled by EI/L, T by EI/L^2), continued analytically
    (cosh, sinh) to x < 0. Zero on every buckling branch; note t = 0 is a spurious *double* root
    for every Q (the residual is O(t^2) there).
    """
    m = _real("Q", Q) / (2.0 * math.pi)
    t = _real("T", T) / (4.0 * math.pi**2)
    x = m * m - 4.0 * t
    return _cos_sqrt(x) - math.cos(math.pi * m) - 2.0 * math.pi * t * _sin_sqrt_over_sqrt(x)


def _reduced_residual(p: ArrayLike, d: ArrayLike) -> NDArray[np.float64]:
    """Eq. (34) with its double root at t = 0 divided out, in a = pi m, b = pi sqrt(x).

    With p = (a + b)/2, d = (a - b)/2 (so T = 4 p d), eq. (34) reads
    sinc(p) sinc(d) = sinc(b), sinc z = sin z / z, and its residual equals 2 d^2 G / b with
    G = sinc(d) (p cos p - sin p) + p sin p j1(d), j1 the spherical Bessel function. G has no
    cancellation at d = 0, where it vanishes iff tan p = p. Vectorised over p, d.
    """
    p = np.asarray(p, dtype=float)
    d = np.asarray(d, dtype=float)
    sinc_d = np.sinc(d / np.pi)
    return sinc_d * (p * np.cos(p) - np.sin(p)) + p * np.sin(p) * special.spherical_jn(1, d)


# b = pi sqrt(m^2 - 4t) on the first branch: 2 pi at Q = 0, tan b = b (4.49) at T = 0, pi at
# (m, t) = (3, 2), -> pi as Q -> infinity; the second branch lies above b = 6.2 (and no
# branch has m^2 < 4t). The scan window below brackets the first root and only it.
_B_SCAN = np.linspace(1.0, 2.0 * math.pi + 1.0, 129)


def _first_sign_change(values: NDArray[np.float64], what: str) -> int:
    idx = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0.0)[0]
    if idx.size == 0:
        raise RuntimeError(f"no first-branch buckling root bracketed for {what}")
    return int(idx[0])


def _greenhill_torque() -> float:
    x = optimize.brentq(
        lambda z: z * math.cos(z) - math.sin(z), math.pi, 1.5 * math.pi, xtol=_XTOL, rtol=_RTOL
    )
    return 2.0 * float(x)


CLAMPED_GREENHILL_TORQUE: float = _greenhill_torque()
"""Torque buckling the clamped rod at T = 0: 2 x, tan x = x, x = 4.4934094579 (scaled by EI/L)."""


def buckling_axial_force(Q: float) -> float:
    """Axial force T on the first buckling branch of the clamped rod twisted by torque Q.

    The branch through (Q, T) = (0, -4 pi^2) (clamped Euler load), crossing T = 0 at the
    clamped Greenhill torque Q = 8.9868189 and in tension beyond, through the exact point
    (m, t) = (3, 2), i.e. (Q, T) = (6 pi, 8 pi^2). Even in Q. Units: Q by EI/L, T by EI/L^2.
    """
    a = abs(_real("Q", Q)) / 2.0  # a = pi m
    if a == 0.0:
        return CLAMPED_EULER_FORCE

    def g(d: float) -> float:  # p = a - d, b = a - 2d
        return float(_reduced_residual(a - d, d))

    values = _reduced_residual(0.5 * (a + _B_SCAN), 0.5 * (a - _B_SCAN))
    i = _first_sign_change(values, f"Q = {Q!r}")
    d_lo, d_hi = 0.5 * (a - _B_SCAN[i + 1]), 0.5 * (a - _B_SCAN[i])
    d = float(optimize.brentq(g, d_lo, d_hi, xtol=_XTOL, rtol=_RTOL, maxiter=200))
    return 4.0 * (a - d) * d  # T = 4 p d = a^2 - b^2


def buckling_torque(T: float) -> float:
    """Torque Q >= 0 on the first buckling branch at axial force T >= -4 pi^2 (inverse of
    buckling_axial_force on Q >= 0). Q = 0 at T = -4 pi^2, 8.9868189 at T = 0, 6 pi at 8 pi^2.
    """
    T = _real("T", T)
    if T < CLAMPED_EULER_FORCE:
        raise ValueError(
            f"T must be >= -4 pi^2 = {CLAMPED_EULER_FORCE!r} (the first branch starts at the "
            f"clamped Euler load), got {T!r}"
        )
    if T == CLAMPED_EULER_FORCE:
        return 0.0

    def g(a: ArrayLike) -> NDArray[np.float64]:  # b = sqrt(a^2 - T), d = (a - b)/2 = T/(4p)
        a = np.asarray(a, dtype=float)
        p = 0.5 * (a + np.sqrt(a * a - T))
        return _reduced_residual(p, 0.25 * T / p)

    b_min = math.sqrt(max(-T, 0.0))  # a = 0 there
    b_scan = _B_SCAN[_B_SCAN > b_min]
    if b_min >= 1.0:
        b_scan = np.concatenate(([b_min], b_scan))
    a_scan = np.sqrt(np.maximum(T + b_scan * b_scan, 0.0))
    i = _first_sign_change(g(a_scan), f"T = {T!r}")
    a = float(
        optimize.brentq(lambda z: float(g(z)), a_scan[i], a_scan[i + 1], xtol=_XTOL, rtol=_RTOL, maxiter=200)
    )
    return 2.0 * a


# ------------------------------------------------------------- planar clamped loop
#
# The tangent angle theta(sigma) (sigma = arc length / L) of a planar rod under the end
# force T e_x obeys theta'' = T sin theta; theta = 0 (straight, along the tension) is the
# saddle. With psi = theta - pi, psi'' = -T sin psi is the pendulum, and the loop that turns
# theta monotonically from 0 to 2 pi (psi from -pi to pi, no inflection point) is its
# circulating solution psi / 2 = am(u | m), u = sqrt(T) sigma / k, m = k^2, over
# u in [-K, K]. It is clamped at both ends along x (theta = 0 and 2 pi) with y(end) = 0 by
# the oddness of sin psi = 2 sn cn, and
#
#   length          st     = 2 k K / sqrt(T),
#   span            1      = (k / sqrt(T)) (4 (K - E) / k^2 - 2 K),
#   end-shortening  st - 1 = 4 (E - (1 - m) K) / (k sqrt(T)).
#
# Eliminating T: (st - 1) / st = 2 (E - (1 - m) K) / (m K). In Carlson's forms with
# m1 = 1 - m, K = RF(0, m1, 1) and E - (1 - m) K = m (RF - RD / 3), RD = RD(0, m1, 1), so
#
#   RD / RF = 3 (st + 1) / (2 st),   T = 4 m RF^2 / st^2,
#
# which needs no cancelling difference and takes m1 directly (m1 ~ 16 exp(-2K) is 1e-35 at
# st = 1.05, far below the spacing of doubles near m = 1). Limits: T (st - 1)^2 -> 16 as
# st -> 1 (the localized loop, st - 1 = 4 / sqrt(T)); T st^3 -> 8 pi^2 as st -> infinity.

_LOG_M1_MIN = math.log(np.finfo(float).tiny)  # m1 below the smallest normal double


def _loop_ratio(log_m1: float) -> float:
    """RD / RF at m1 = exp(log_m1): 3/2 at m1 = 1 (st = infinity), -> 3 as m1 -> 0 (st = 1)."""
    m1 = math.exp(log_m1)
    return float(special.elliprd(0.0, m1, 1.0) / special.elliprf(0.0, m1, 1.0))


def planar_loop_parameter(st: float) -> float:
    """Complementary parameter m1 = 1 - k^2 of the planar clamped loop at arc-length ratio st.

    The root of RD(0, m1, 1) / RF(0, m1, 1) = 3 (st + 1) / (2 st), bracketed in log m1 and
    found with brentq to full double precision. m1 -> 1 as st -> infinity, m1 -> 0 (like
    16 exp(-4 / (st - 1))) as st -> 1; st so close to 1 that m1 underflows (st - 1 below about
    0.0056) is refused with ValueError.
    """
    st = _arc_length_ratio(st)
    if st == 1.0:
        raise ValueError("st must be > 1 for a loop (at st = 1 the rod is straight)")
    target = 3.0 * (st + 1.0) / (2.0 * st)

    def residual(x: float) -> float:
        return _loop_ratio(x) - target

    hi = 0.0  # m1 = 1: ratio 3/2 < target
    if residual(_LOG_M1_MIN) < 0.0:
        raise ValueError(f"st = {st!r} is too close to 1 for the loop's parameter in double precision "
                         "(st - 1 must be above about 0.0056)")
    x = optimize.brentq(residual, _LOG_M1_MIN, hi, xtol=1e-15, rtol=_RTOL, maxiter=400)
    return math.exp(float(x))


def planar_loop_axial_force(st: float) -> float:
    """Tension T of the planar clamped-clamped loop at st (scaled by EI/L^2), T > 0.

    The loop is the planar state without inflection point of the slackening-twist path
    (phi = 2 pi) and carries its largest tension T_max. T = (2 k K / st)^2, see above;
    T ~ 16 / (st - 1)^2 as st -> 1 and T ~ 8 pi^2 / st^3 as st -> infinity.
    """
    m1 = planar_loop_parameter(st)
    rf = float(special.elliprf(0.0, m1, 1.0))
    return 4.0 * (1.0 - m1) * rf * rf / (st * st)


# ---------------------------------------------------------------- localized loop


def localized_loop_end_shortening(T: float, Q: float) -> float:
    """End-shortening D of the localized loop of an infinitely long twisted rod under tension.

    D = 2 sqrt(B/T) sqrt(4 - m^2), m = Q / sqrt(B T) (Neukirch, van der Heijden & Thompson
    2002), here with B = 1: T scaled by EI/L^2, Q by EI/L, D by L. Requires T > 0 and
    0 <= |m| < 2 (m = 2 is the helical bifurcation, D = 0); D is even in Q (mirror image).
    """
    T = _real("T", T)
    Q = _real("Q", Q)
    if T <= 0.0:
        raise ValueError(f"T must be > 0 (tension), got {T!r}")
    m = abs(Q) / math.sqrt(T)
    if m >= 2.0:
        raise ValueError(f"|Q| / sqrt(T) must be < 2 for a localized loop, got {m!r} (Q={Q!r}, T={T!r})")
    return 2.0 * math.sqrt(4.0 - m * m) / math.sqrt(T)
