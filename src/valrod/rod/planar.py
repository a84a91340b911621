"""The planar buckled start of a solve, computed without scipy.

``solve`` without a guess starts Newton from the planar first symmetric mode at st
(``closed_form.planar_state``), which needs scipy's elliptic functions and root finder:
~0.2 s of imports in every ``valrod solve``. The guess needs only two numbers, the elliptic
parameter m of the mode and K(m), for the clamp values F(0) = (T, 0, 0), M(0) = (0, 0, M3)
with T = -16 K^2 / st^2 and M3 = 8 sqrt(m) K / st; the node states then follow by
integrating the rod equations from the clamp (the same kernels as every solve). K and E come
from the arithmetic-geometric mean and m from bisection, both to full double precision;
``tests/test_planar_start.py`` checks them against ``closed_form`` (scipy).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from valrod.kernels import compiled as kern
from valrod.rod.equations import clamp_state


def ellipk_ellipe(m: float) -> tuple[float, float]:
    """Complete elliptic integrals K(m), E(m) for 0 <= m < 1 (parameter m = k^2), by the AGM:
    K = pi / (2 AGM(1, sqrt(1 - m))), E = K (1 - sum_n 2^(n-1) c_n^2), c_0^2 = m."""
    if not 0.0 <= m < 1.0:
        raise ValueError(f"elliptic parameter m must lie in [0, 1), got {m!r}")
    a, b = 1.0, math.sqrt(1.0 - m)
    total = 0.5 * m
    power = 0.5
    for _ in range(40):
        c = 0.5 * (a - b)
        if c == 0.0:
            break
        a, b = 0.5 * (a + b), math.sqrt(a * b)
        power *= 2.0
        total += power * c * c
        if abs(c) <= 1e-17 * a:
            break
    K = math.pi / (2.0 * a)
    return K, K * (1.0 - total)


def planar_parameter(st: float) -> float:
    """m of the planar first symmetric mode: the root in [0, 0.9] of (1 + st) K - 2 st E,
    which increases in m (``closed_form.planar_parameter``), by bisection to the last bit."""
    if st == 1.0:
        return 0.0

    def residual(m: float) -> float:
        K, E = ellipk_ellipe(m)
        return (1.0 + st) * K - 2.0 * st * E

    lo, hi = 0.0, 0.9
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if residual(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return lo if abs(residual(lo)) <= abs(residual(hi)) else hi


def planar_clamp(st: float) -> tuple[float, float]:
    """(T, M3(0)): axial force and clamp moment of the planar mode at st."""
    m = planar_parameter(st)
    K, _ = ellipk_ellipe(m)
    return -16.0 * K * K / (st * st), 8.0 * math.sqrt(m) * K / st


def planar_guess(st: float, segments: int, integration: Any) -> np.ndarray:
    """Shooting unknowns of the planar mode on ``segments`` equal segments: F(0), M(0), then
    the 13-state at each interior node s = k/segments (the layout of
    ``valrod.equilibrium.shooting``). ``integration``: rtol, atol, max_steps of the kernels;
    ``kern.IntegrationError`` if the kernels fail."""
    T, M3 = planar_clamp(st)
    y0 = clamp_state(np.array([T, 0.0, 0.0]), np.array([0.0, 0.0, M3]))
    starts = np.linspace(0.0, 1.0, segments + 1)[:-1]
    states, status = kern.sample(y0, starts, st, 1.0, integration.rtol, integration.atol,
                                 integration.max_steps)
    if status != kern.STATUS_OK:
        raise kern.IntegrationError(f"planar start at st = {st:g}: {kern.status_message(status)}",
                                    status)
    return np.concatenate((states[0, 0:6], states[1:].ravel()))
