"""Compiled kernel of any Kirchhoff rod: stiffness, natural curvature and a dead load per length
given as a parameter vector (compiled once, for every rod), integrated by DOP853.

State y (13, space-frame force, body-frame moment), non-dimensional (``valrod.rod.model``)::

    y = [n1, n2, n3, m1, m2, m3, q0, q1, q2, q3, x, y, z]

n is the internal force in the space frame, m the internal moment in the body frame (d1, d2,
d3), q the unit quaternion body -> space, r the centreline. With s in [0, 1] the fraction of
the rod's length, ``ell`` its length and u = u0 + K^-1 m its curvatures (K = diag(C, B2, B3)):

    n' = -ell f,   m' = ell (m x u + (R^T n) x e1),   q' = ell q (x) (0, u) / 2,   r' = ell R e1.

Parameters p (NP,): [ell, C, B2, B3, u01, u02, u03, f1, f2, f3].

Derivatives come by the complex step: a batch Z (ncopy, 13) of complex states with their own
parameters P (ncopy, NP) is integrated on one step sequence, chosen by the error of the real
part of row 0. A row started at y0 + i h dy (or with p + i h dp) carries Im(y)/h = the exact
derivative of the discrete flow along dy (dp), with no cancellation; every row has the real part
of row 0, so every row's steps are those of the base state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from valrod.kernels import dop853_tableau as _dop
from valrod.kernels import numba_cache as _numba_cache
from valrod.kernels.defs import (
    STATUS_BAD_INPUT,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_STEP_TOO_SMALL,
    STATUS_TOO_MANY_STEPS,
    N,
)

_numba_cache.harden()

NP = 10  # ell, C, B2, B3, u0 (3), f (3)
STAGES = _dop.N_STAGES
_A = np.ascontiguousarray(_dop.A)
_B = np.ascontiguousarray(_dop.B)
_E3 = np.ascontiguousarray(_dop.E3)
_E5 = np.ascontiguousarray(_dop.E5)
_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0


@njit(cache=True, error_model="numpy")
def rhs_row(y, p, out):
    """dy/ds of one (complex) state y under parameters p, into out."""
    ell = p[0]
    m1, m2, m3 = y[3], y[4], y[5]
    q0, q1, q2, q3 = y[6], y[7], y[8], y[9]
    u1 = p[4] + m1 / p[1]
    u2 = p[5] + m2 / p[2]
    u3 = p[6] + m3 / p[3]
    n2q = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    # rotation matrix of q / |q|, body -> space
    r00 = (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) / n2q
    r10 = 2.0 * (q1 * q2 + q0 * q3) / n2q
    r20 = 2.0 * (q1 * q3 - q0 * q2) / n2q
    r01 = 2.0 * (q1 * q2 - q0 * q3) / n2q
    r11 = (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) / n2q
    r21 = 2.0 * (q2 * q3 + q0 * q1) / n2q
    r02 = 2.0 * (q1 * q3 + q0 * q2) / n2q
    r12 = 2.0 * (q2 * q3 - q0 * q1) / n2q
    r22 = (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) / n2q
    # body components of the force: R^T n (only the second and third are needed)
    nb2 = r01 * y[0] + r11 * y[1] + r21 * y[2]
    nb3 = r02 * y[0] + r12 * y[1] + r22 * y[2]
    out[0] = -ell * p[7]
    out[1] = -ell * p[8]
    out[2] = -ell * p[9]
    out[3] = ell * (m2 * u3 - m3 * u2)
    out[4] = ell * (m3 * u1 - m1 * u3 + nb3)
    out[5] = ell * (m1 * u2 - m2 * u1 - nb2)
    h = 0.5 * ell
    out[6] = h * (-q1 * u1 - q2 * u2 - q3 * u3)
    out[7] = h * (q0 * u1 + q2 * u3 - q3 * u2)
    out[8] = h * (q0 * u2 + q3 * u1 - q1 * u3)
    out[9] = h * (q0 * u3 + q1 * u2 - q2 * u1)
    out[10] = ell * r00
    out[11] = ell * r10
    out[12] = ell * r20


@njit(cache=True, error_model="numpy")
def _rhs_batch(Z, P, out):
    for c in range(Z.shape[0]):
        rhs_row(Z[c], P[c], out[c])


@njit(cache=True, error_model="numpy")
def _step(Z, P, hstep, K, Ztmp, Znew):
    """One DOP853 step of the batch; K[0] holds f(Z) on entry, K[STAGES] f(Znew) on return."""
    nc = Z.shape[0]
    for s in range(1, STAGES):
        for c in range(nc):
            for i in range(N):
                acc = 0.0j
                for j in range(s):
                    a = _A[s, j]
                    if a != 0.0:
                        acc += a * K[j, c, i]
                Ztmp[c, i] = Z[c, i] + hstep * acc
        _rhs_batch(Ztmp, P, K[s])
    for c in range(nc):
        for i in range(N):
            acc = 0.0j
            for j in range(STAGES):
                b = _B[j]
                if b != 0.0:
                    acc += b * K[j, c, i]
            Znew[c, i] = Z[c, i] + hstep * acc
    _rhs_batch(Znew, P, K[STAGES])


@njit(cache=True, error_model="numpy")
def _error(K, hstep, Z, Znew, rtol, atol):
    """Hairer's DOP853 error norm of the real part of row 0."""
    n5 = 0.0
    n3 = 0.0
    for i in range(N):
        sc = atol + max(abs(Z[0, i].real), abs(Znew[0, i].real)) * rtol
        e5 = 0.0
        e3 = 0.0
        for j in range(STAGES + 1):
            e5 += K[j, 0, i].real * _E5[j]
            e3 += K[j, 0, i].real * _E3[j]
        n5 += (e5 / sc) ** 2
        n3 += (e3 / sc) ** 2
    if n5 == 0.0 and n3 == 0.0:
        return 0.0
    return abs(hstep) * n5 / np.sqrt((n5 + 0.01 * n3) * N)


@njit(cache=True, error_model="numpy")
def flow(Z0, P, s0, s1, h0, rtol, atol, max_steps):
    """Integrate the batch Z0 (ncopy, 13) from s0 to s1 (parameters P (ncopy, NP)), starting with
    the step h0 (<= 0: 1e-2 of the interval). Returns (Z1, next step, steps, status)."""
    Z = Z0.copy()
    nc = Z.shape[0]
    if not (s1 >= s0 and rtol > 0.0 and atol > 0.0 and nc >= 1 and P.shape[0] == nc):
        return Z, h0, 0, STATUS_BAD_INPUT
    for c in range(nc):
        for i in range(N):
            if not np.isfinite(Z[c, i].real):
                return Z, h0, 0, STATUS_BAD_INPUT
    if s1 == s0:
        return Z, h0, 0, STATUS_OK
    K = np.empty((STAGES + 1, nc, N), dtype=np.complex128)
    Ztmp = np.empty_like(Z)
    Znew = np.empty_like(Z)
    _rhs_batch(Z, P, K[0])
    h = h0 if h0 > 0.0 else 1e-2 * (s1 - s0)
    s = s0
    steps = 0
    min_step = 1e-14 * max(1.0, abs(s1))
    while s < s1:
        if steps >= max_steps:
            return Z, h, steps, STATUS_TOO_MANY_STEPS
        if not h >= min_step:
            return Z, h, steps, STATUS_STEP_TOO_SMALL
        snew = min(s + h, s1)
        if s1 - snew < min_step:
            snew = s1
        hstep = snew - s
        _step(Z, P, hstep, K, Ztmp, Znew)
        en = _error(K, hstep, Z, Znew, rtol, atol)
        if not np.isfinite(en):
            h = hstep * _MIN_FACTOR
            continue
        if en >= 1.0:
            h = hstep * max(_MIN_FACTOR, _SAFETY * en ** (-1.0 / 8.0))
            continue
        for c in range(nc):
            for i in range(N):
                Z[c, i] = Znew[c, i]
                K[0, c, i] = K[STAGES, c, i]
        s = snew
        steps += 1
        h = hstep * (_MAX_FACTOR if en == 0.0 else min(_MAX_FACTOR, _SAFETY * en ** (-1.0 / 8.0)))
    for i in range(N):
        if not np.isfinite(Z[0, i].real):
            return Z, h, steps, STATUS_NOT_FINITE
    return Z, h, steps, STATUS_OK


@njit(cache=True, error_model="numpy")
def flow_samples(Z0, P, s0, s1, count, rtol, atol, max_steps):
    """The batch at the ``count`` evenly spaced points after s0 up to s1 (each reached by a
    step): (count, ncopy, 13), and the status."""
    out = np.empty((count, Z0.shape[0], N), dtype=np.complex128)
    Z = Z0.copy()
    h = -1.0
    for k in range(count):
        a = s0 + (s1 - s0) * k / count
        b = s0 + (s1 - s0) * (k + 1) / count
        Z, h, _, status = flow(Z, P, a, b, h, rtol, atol, max_steps)
        if status != STATUS_OK:
            return out, status
        out[k] = Z
    return out, STATUS_OK
