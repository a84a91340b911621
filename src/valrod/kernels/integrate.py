"""Compiled kernels: the rod equations with their variational equations, integrated by
an 8th-order Dormand-Prince pair (DOP853, Hairer's coefficients: ``dop853_tableau``).

This is the hot loop of every solve, so it runs in numba (``cache=True``: compiled once
per machine, then loaded from disk). The equations are those of ``valrod.rod.equations``, which
is the plain numpy reference the tests compare these kernels with.

Augmented state z (length 13 + 13*ncol): the state y, then the 13 x ncol sensitivity
matrix V stored column by column: directional derivatives d y / d y(s_start) along the
initial columns, and one column (``stcol``) for d y / d st. The first shooting segment
needs only the six clamp unknowns and st (ncol = 7), the others all 13 and st (14).
Integrating V with the same Runge-Kutta steps as y makes V the exact derivative of the
discrete flow map, so Newton sees the true Jacobian of the residual it reduces (keep the
step grid fixed within one Newton solve: ``grid`` replay mode).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from valrod.kernels import dop853_tableau as _dop
from valrod.kernels import numba_cache as _numba_cache
from valrod.kernels.defs import (  # noqa: F401 - the statuses are re-exported for the kernels' callers
    STATUS_BAD_INPUT,
    STATUS_BAD_STEP,
    STATUS_MESSAGES,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_STEP_TOO_SMALL,
    STATUS_TOO_MANY_STEPS,
    N,
    status_message,
)

_numba_cache.harden()  # writable cache, corrupt entries recompiled, first-compile note

NCOL = 14
NZ = N + N * NCOL

STAGES = _dop.N_STAGES  # 12
_A = np.ascontiguousarray(_dop.A)
_B = np.ascontiguousarray(_dop.B)
_C = np.ascontiguousarray(_dop.C)
_E3 = np.ascontiguousarray(_dop.E3)
_E5 = np.ascontiguousarray(_dop.E5)

_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0
_EXPONENT = -1.0 / 8.0

# Reassociation and contraction (FMA) only: no assumptions about NaN or infinity, so the
# finiteness checks keep working.
_FAST = {"reassoc", "contract", "arcp", "nsz"}

# Consecutive rejections of a non-finite error estimate after which the step is given up
# as an overflow (0.2**40 ~ 1e-28: far below any step that could cure it).
_MAX_NONFINITE = 40

# Every kernel is compiled with error_model="numpy": a float division by zero gives inf or
# nan (then reported as a status) instead of a ZeroDivisionError raised out of compiled code.


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def rhs_into(y, st, alpha, out):
    """dy/ds for the 13-state y, written into out[0:13]."""
    F1, F2, F3 = y[0], y[1], y[2]
    M1, M2, M3 = y[3], y[4], y[5]
    q0, q1, q2, q3 = y[6], y[7], y[8], y[9]
    w1 = alpha * M1
    w2 = M2
    w3 = M3
    # F' = F x omega
    out[0] = st * (F2 * w3 - F3 * w2)
    out[1] = st * (F3 * w1 - F1 * w3)
    out[2] = st * (F1 * w2 - F2 * w1)
    # M' = M x omega + F x e1,  F x e1 = (0, F3, -F2)
    out[3] = st * (M2 * w3 - M3 * w2)
    out[4] = st * (M3 * w1 - M1 * w3 + F3)
    out[5] = st * (M1 * w2 - M2 * w1 - F2)
    # q' = q (x) (0, omega) / 2
    h = 0.5 * st
    out[6] = h * (-q1 * w1 - q2 * w2 - q3 * w3)
    out[7] = h * (q0 * w1 + q2 * w3 - q3 * w2)
    out[8] = h * (q0 * w2 + q3 * w1 - q1 * w3)
    out[9] = h * (q0 * w3 + q1 * w2 - q2 * w1)
    # r' = R(q) e1 (q normalised)
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    c = st / n2
    out[10] = c * (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)
    out[11] = c * 2.0 * (q1 * q2 + q0 * q3)
    out[12] = c * 2.0 * (q1 * q3 - q0 * q2)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def aug_rhs(z, st, alpha, ncol, out, stcol=-1):
    """d z / ds: the state and the first ``ncol`` sensitivity columns.

    Column ``stcol`` (if >= 0) is d/dst; the others are directional derivatives.
    """
    rhs_into(z, st, alpha, out)
    F1, F2, F3 = z[0], z[1], z[2]
    M1, M2, M3 = z[3], z[4], z[5]
    q0, q1, q2, q3 = z[6], z[7], z[8], z[9]
    w1 = alpha * M1
    w2 = M2
    w3 = M3
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    d10 = (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) / n2
    d11 = 2.0 * (q1 * q2 + q0 * q3) / n2
    d12 = 2.0 * (q1 * q3 - q0 * q2) / n2
    inv_st = 1.0 / st
    h = 0.5 * st
    for c in range(ncol):
        b = N + N * c
        a1, a2, a3 = z[b + 0], z[b + 1], z[b + 2]
        m1, m2, m3 = z[b + 3], z[b + 4], z[b + 5]
        p0, p1, p2, p3 = z[b + 6], z[b + 7], z[b + 8], z[b + 9]
        v1 = alpha * m1
        o = out
        # dF' = dF x omega + F x domega
        o[b + 0] = st * (a2 * w3 - a3 * w2 + F2 * m3 - F3 * m2)
        o[b + 1] = st * (a3 * w1 - a1 * w3 + F3 * v1 - F1 * m3)
        o[b + 2] = st * (a1 * w2 - a2 * w1 + F1 * m2 - F2 * v1)
        # dM' = dM x omega + M x domega + dF x e1
        o[b + 3] = st * (m2 * w3 - m3 * w2 + M2 * m3 - M3 * m2)
        o[b + 4] = st * (m3 * w1 - m1 * w3 + M3 * v1 - M1 * m3 + a3)
        o[b + 5] = st * (m1 * w2 - m2 * w1 + M1 * m2 - M2 * v1 - a2)
        # dq' = (dq (x) (0, omega) + q (x) (0, domega)) / 2
        o[b + 6] = h * (-p1 * w1 - p2 * w2 - p3 * w3 - q1 * v1 - q2 * m2 - q3 * m3)
        o[b + 7] = h * (p0 * w1 + p2 * w3 - p3 * w2 + q0 * v1 + q2 * m3 - q3 * m2)
        o[b + 8] = h * (p0 * w2 + p3 * w1 - p1 * w3 + q0 * m2 + q3 * v1 - q1 * m3)
        o[b + 9] = h * (p0 * w3 + p1 * w2 - p2 * w1 + q0 * m3 + q1 * m2 - q2 * v1)
        # dr' = (dP - d1 * 2 q.dq) / |q|^2
        qdq = 2.0 * (q0 * p0 + q1 * p1 + q2 * p2 + q3 * p3)
        k = st / n2
        o[b + 10] = k * (2.0 * (q0 * p0 + q1 * p1 - q2 * p2 - q3 * p3) - d10 * qdq)
        o[b + 11] = k * (2.0 * (q3 * p0 + q2 * p1 + q1 * p2 + q0 * p3) - d11 * qdq)
        o[b + 12] = k * (2.0 * (-q2 * p0 + q3 * p1 - q0 * p2 + q1 * p3) - d12 * qdq)
        if c == stcol:
            # d/dst column: the equations are st * g(y), so add g(y) = rhs / st
            for i in range(N):
                o[b + i] += out[i] * inv_st


@njit(cache=True, error_model="numpy")
def _rms_scaled(v, scale):
    acc = 0.0
    for i in range(N):
        t = v[i] / scale[i]
        acc += t * t
    return acc


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def dop853_step(z, hstep, st, alpha, ncol, nz, K, ztmp, znew, stcol=-1):
    """One DOP853 step of length hstep; fills K[0..STAGES] and znew. K[0] = f(z)."""
    for s in range(1, STAGES):
        for i in range(nz):
            acc = 0.0
            for j in range(s):
                a = _A[s, j]
                if a != 0.0:
                    acc += a * K[j, i]
            ztmp[i] = z[i] + hstep * acc
        aug_rhs(ztmp, st, alpha, ncol, K[s], stcol)
    for i in range(nz):
        acc = 0.0
        for j in range(STAGES):
            b = _B[j]
            if b != 0.0:
                acc += b * K[j, i]
        znew[i] = z[i] + hstep * acc
    aug_rhs(znew, st, alpha, ncol, K[STAGES], stcol)


@njit(cache=True, error_model="numpy")
def _error_norm(K, hstep, z, znew, rtol, atol, err5, err3, scale):
    for i in range(N):
        scale[i] = atol + max(abs(z[i]), abs(znew[i])) * rtol
        e5 = 0.0
        e3 = 0.0
        for j in range(STAGES + 1):
            e5 += K[j, i] * _E5[j]
            e3 += K[j, i] * _E3[j]
        err5[i] = e5
        err3[i] = e3
    n5 = _rms_scaled(err5, scale)
    n3 = _rms_scaled(err3, scale)
    if n5 == 0.0 and n3 == 0.0:
        return 0.0
    denom = n5 + 0.01 * n3
    return abs(hstep) * n5 / np.sqrt(denom * N)


@njit(cache=True, error_model="numpy")
def valid_input(z, nz, s0, s1, st, alpha, rtol, atol, max_steps):
    """True if an integration from z over [s0, s1] can start: everything finite, s0 <= s1,
    positive tolerances and step budget, and a quaternion whose squared norm is a normal
    positive number (the rod equations divide by it)."""
    if not (np.isfinite(s0) and np.isfinite(s1) and s0 <= s1):
        return False
    if not (np.isfinite(st) and np.isfinite(alpha)):
        return False
    if not (rtol > 0.0 and np.isfinite(rtol) and atol > 0.0 and np.isfinite(atol)):
        return False
    if max_steps < 1 or z.shape[0] < nz or nz < N:
        return False
    for i in range(nz):
        if not np.isfinite(z[i]):
            return False
    n2 = z[6] * z[6] + z[7] * z[7] + z[8] * z[8] + z[9] * z[9]
    return np.isfinite(n2) and n2 >= 1e-290


@njit(cache=True, error_model="numpy")
def initial_step(z, K0, length, st, alpha, rtol, atol, ztmp):
    """Hairer's initial step estimate on the 13 state components; returns (h, rhs evals)."""
    d0 = 0.0
    d1 = 0.0
    for i in range(N):
        sc = atol + abs(z[i]) * rtol
        d0 += (z[i] / sc) ** 2
        d1 += (K0[i] / sc) ** 2
    d0 = np.sqrt(d0 / N)
    d1 = np.sqrt(d1 / N)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, length)
    for i in range(N):
        ztmp[i] = z[i] + h0 * K0[i]
    y1f = np.empty(N)
    rhs_into(ztmp, st, alpha, y1f)
    d2 = 0.0
    for i in range(N):
        sc = atol + abs(z[i]) * rtol
        d2 += ((y1f[i] - K0[i]) / sc) ** 2
    if not (h0 > 0.0 and np.isfinite(h0)):
        return h0, 1  # d0 or d1 overflowed: the caller reports the bad step
    d2 = np.sqrt(d2 / N) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    if not np.isfinite(h1):
        return h1, 1
    return min(100.0 * h0, h1, length), 1


@njit(cache=True, error_model="numpy")
def accepted_step(z, s, s1, hcur, st, alpha, ncol, nz, K, ztmp, znew, rtol, atol, err5, err3,
                  scale, min_step, stcol=-1):
    """Try steps from s (shrinking on rejection) until one passes the DOP853 error test.

    On return znew and K hold the accepted step. Returns (s_new, next step size, rhs
    evaluations, status).
    """
    nfev = 0
    rejected = False
    nonfinite = 0
    while True:
        # every pass either returns or shrinks hcur by a factor <= 0.9, so the loop ends;
        # a NaN step would compare false everywhere and loop for ever: refused first
        if not np.isfinite(hcur):
            return s, hcur, nfev, STATUS_BAD_STEP
        if not hcur >= min_step:  # also zero, negative and subnormal steps
            if nonfinite > 0:
                return s, hcur, nfev, STATUS_NOT_FINITE
            return s, hcur, nfev, STATUS_STEP_TOO_SMALL
        snew = s + hcur
        if snew > s1 or s1 - snew < min_step:
            snew = s1
        hstep = snew - s
        dop853_step(z, hstep, st, alpha, ncol, nz, K, ztmp, znew, stcol)
        nfev += STAGES
        en = _error_norm(K, hstep, z, znew, rtol, atol, err5, err3, scale)
        if not np.isfinite(en):
            nonfinite += 1
            if nonfinite >= _MAX_NONFINITE:
                return s, hcur, nfev, STATUS_NOT_FINITE
            hcur = hstep * _MIN_FACTOR
            rejected = True
            continue
        nonfinite = 0
        if en < 1.0:
            if en == 0.0:
                factor = _MAX_FACTOR
            else:
                factor = min(_MAX_FACTOR, _SAFETY * en**_EXPONENT)
            if rejected:
                factor = min(1.0, factor)
            return snew, hstep * factor, nfev, STATUS_OK
        hcur = hstep * max(_MIN_FACTOR, _SAFETY * en**_EXPONENT)
        rejected = True


@njit(cache=True, error_model="numpy")
def integrate(z0, s0, s1, st, alpha, ncol, rtol, atol, grid, ngrid, max_steps, stcol=-1):
    """Integrate the augmented state from s0 to s1 (``ncol`` sensitivity columns, of which
    column ``stcol`` is d/dst).

    Adaptive mode (ngrid == 0): DOP853 error control on the 13 state components; the
    accepted nodes s0 = g_0 < ... < g_n = s1 are written into ``grid`` (capacity
    max_steps + 1). Replay mode (ngrid > 0): take exactly the steps of grid[0:ngrid].

    Returns (z1, number of grid nodes, rhs evaluations, status).
    """
    nz = N + N * ncol
    z = z0[:nz].copy()
    if not valid_input(z, nz, s0, s1, st, alpha, rtol, atol, max_steps):
        return z, 0, 0, STATUS_BAD_INPUT
    if ngrid == 0 and grid.shape[0] < max_steps + 1:
        return z, 0, 0, STATUS_BAD_INPUT
    K = np.empty((STAGES + 1, nz))
    ztmp = np.empty(nz)
    znew = np.empty(nz)
    err5 = np.empty(N)
    err3 = np.empty(N)
    scale = np.empty(N)
    nfev = 0
    aug_rhs(z, st, alpha, ncol, K[0], stcol)
    nfev += 1
    for i in range(nz):
        if not np.isfinite(K[0, i]):
            return z, 0, nfev, STATUS_NOT_FINITE  # the derivatives overflow at the start
    if ngrid > 0:
        for k in range(ngrid - 1):
            hstep = grid[k + 1] - grid[k]
            dop853_step(z, hstep, st, alpha, ncol, nz, K, ztmp, znew, stcol)
            nfev += STAGES
            for i in range(nz):
                z[i] = znew[i]
                K[0, i] = K[STAGES, i]
        for i in range(N):
            if not np.isfinite(z[i]):
                return z, ngrid, nfev, STATUS_NOT_FINITE
        return z, ngrid, nfev, STATUS_OK

    hcur, fe = initial_step(z, K[0], s1 - s0, st, alpha, rtol, atol, ztmp)
    nfev += fe
    s = s0
    grid[0] = s0
    n = 1
    min_step = 1e-14 * max(1.0, abs(s0), abs(s1))
    while s < s1:
        if n > max_steps:
            return z, n, nfev, STATUS_TOO_MANY_STEPS
        s, hcur, fe, status = accepted_step(z, s, s1, hcur, st, alpha, ncol, nz, K, ztmp, znew, rtol,
                                            atol, err5, err3, scale, min_step, stcol)
        nfev += fe
        if status != STATUS_OK:
            return z, n, nfev, status
        grid[n] = s
        n += 1
        for i in range(nz):
            z[i] = znew[i]
            K[0, i] = K[STAGES, i]
    return z, n, nfev, STATUS_OK


@njit(cache=True, error_model="numpy")
def sample(y0, s_out, st, alpha, rtol, atol, max_steps):
    """States at the increasing arc lengths s_out (s_out[0] is the start of y0).

    State only (no sensitivities); each output point is reached exactly by a step.
    Returns (states (len(s_out), 13), status).
    """
    m = s_out.shape[0]
    out = np.full((m, N), np.nan)
    if y0.shape[0] < N:
        return out, STATUS_BAD_INPUT
    if m == 0:
        return out, STATUS_OK
    z = y0[:N].copy()
    for k in range(m):
        if not np.isfinite(s_out[k]):
            return out, STATUS_BAD_INPUT
    if not valid_input(z, N, s_out[0], s_out[0], st, alpha, rtol, atol, max_steps):
        return out, STATUS_BAD_INPUT
    for i in range(N):
        out[0, i] = z[i]
    grid = np.empty(max_steps + 1)
    for k in range(1, m):
        if s_out[k] <= s_out[k - 1]:
            for i in range(N):
                out[k, i] = z[i]
            continue
        z, n, nfev, status = integrate(z, s_out[k - 1], s_out[k], st, alpha, 0, rtol, atol,
                                       grid, 0, max_steps)
        if status != STATUS_OK:
            return out, status
        for i in range(N):
            out[k, i] = z[i]
    return out, STATUS_OK
