"""Compiled kernel of the conjugate-point (Jacobi) stability test (``valrod.stability``).

One sweep integrates the rod state together with five Jacobi fields (solutions of the
variational equations, 13-vectors each) from s = 0 to s = 1 by DOP853 steps, restarting the
base state at every multiple-shooting node while carrying the fields across. After every
accepted step it evaluates the reduced conjugate-point determinant

    Delta(s) = det[ D_h(s) / (1 - s), D(s) V(s) ]            (6 x 6)

where D maps a field to its configuration perturbation [dtheta; dr] (dtheta = 2 A(q) dq the
body-frame small rotation, paper eq. (5)), V are the five propagated fields and D_h is the
symmetry field in closed form, D_h = [R^T e_x - e1; e_x x r], which vanishes at s = 1. At
s = 1 the column D_h / (1 - s) is replaced by its limit -dD_h/ds. The fields are then
re-orthonormalised (modified Gram-Schmidt in R^13: the triangular factor has a positive
diagonal, so the sign of Delta is unchanged by the re-orthonormalisation) and Delta is
rescaled by the same factor, so successive values stay comparable. Sign changes of Delta
between successive steps are conjugate points.

The rod equations and their linearisation are those of ``valrod.kernels.integrate`` (reused, not
copied).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from valrod.kernels.defs import MAX_CONJUGATE, NFIELD  # noqa: F401 - MAX_CONJUGATE: for the callers
from valrod.kernels.integrate import (
    STAGES,
    STATUS_BAD_INPUT,
    STATUS_BAD_STEP,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_TOO_MANY_STEPS,
    N,
    accepted_step,
    aug_rhs,
    dop853_step,
    initial_step,
    valid_input,
)

NZ = N + N * NFIELD

# Below this distance to s = 1 the symmetry column D_h / (1 - s) is evaluated as its
# first-order limit -dD_h/ds (D_h(1) is zero only up to the solver residual).
_NEAR_END = 1e-4


@njit(cache=True, error_model="numpy")
def _det6(a):
    """Determinant of a 6x6 matrix (LU with partial pivoting on a copy)."""
    m = a.copy()
    n = 6
    det = 1.0
    for k in range(n):
        p = k
        big = abs(m[k, k])
        for i in range(k + 1, n):
            if abs(m[i, k]) > big:
                big = abs(m[i, k])
                p = i
        if big == 0.0:
            return 0.0
        if p != k:
            for j in range(n):
                t = m[k, j]
                m[k, j] = m[p, j]
                m[p, j] = t
            det = -det
        piv = m[k, k]
        det *= piv
        for i in range(k + 1, n):
            f = m[i, k] / piv
            if f != 0.0:
                for j in range(k + 1, n):
                    m[i, j] -= f * m[k, j]
    return det


@njit(cache=True, error_model="numpy")
def _symmetry_column(z, s, st, alpha, scale, out):
    """D_h(s) / (1 - s) (or its limit -dD_h/ds near s = 1), times ``scale``, into out[0:6]."""
    q0, q1, q2, q3 = z[6], z[7], z[8], z[9]
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    # b = R^T e_x (first row of R); b - e1 written without cancellation
    b0 = (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) / n2
    b1 = 2.0 * (q1 * q2 - q0 * q3) / n2
    b2 = 2.0 * (q1 * q3 + q0 * q2) / n2
    gap = 1.0 - s
    if gap >= _NEAR_END:
        c = scale / gap
        out[0] = c * (-2.0 * (q2 * q2 + q3 * q3) / n2)
        out[1] = c * b1
        out[2] = c * b2
        out[3] = 0.0
        out[4] = c * (-z[12])
        out[5] = c * z[11]
        return
    # -dD_h/ds: d/ds (R^T e_x) = -st omega x b,  d/ds (e_x x r) = e_x x r' = st e_x x (R e1)
    w1 = alpha * z[3]
    w2 = z[4]
    w3 = z[5]
    c = scale * st
    out[0] = c * (w2 * b2 - w3 * b1)
    out[1] = c * (w3 * b0 - w1 * b2)
    out[2] = c * (w1 * b1 - w2 * b0)
    # R e1 = (d10, d11, d12); e_x x d = (0, -d12, d11)
    d11 = 2.0 * (q1 * q2 + q0 * q3) / n2
    d12 = 2.0 * (q1 * q3 - q0 * q2) / n2
    out[3] = 0.0
    out[4] = -c * (-d12)
    out[5] = -c * d11


@njit(cache=True, error_model="numpy")
def _field_column(z, col, out):
    """Configuration perturbation [dtheta; dr] of field ``col`` into out[0:6]."""
    q0, q1, q2, q3 = z[6], z[7], z[8], z[9]
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    b = N + N * col
    p0, p1, p2, p3 = z[b + 6], z[b + 7], z[b + 8], z[b + 9]
    c = 2.0 / n2  # dtheta = 2 A(q) dq / |q|^2 (the exact body rotation of q / |q|)
    out[0] = c * (-q1 * p0 + q0 * p1 + q3 * p2 - q2 * p3)
    out[1] = c * (-q2 * p0 - q3 * p1 + q0 * p2 + q1 * p3)
    out[2] = c * (-q3 * p0 + q2 * p1 - q1 * p2 + q0 * p3)
    out[3] = z[b + 10]
    out[4] = z[b + 11]
    out[5] = z[b + 12]


@njit(cache=True, error_model="numpy")
def _reduced_matrix(z, s, st, alpha, hscale, mat, col):
    _symmetry_column(z, s, st, alpha, hscale, col)
    for i in range(6):
        mat[i, 0] = col[i]
    for c in range(NFIELD):
        _field_column(z, c, col)
        for i in range(6):
            mat[i, c + 1] = col[i]


@njit(cache=True, error_model="numpy")
def _orthonormalise(z):
    """Modified Gram-Schmidt on the five fields in place; returns prod of the R diagonal."""
    prod = 1.0
    for c in range(NFIELD):
        bc = N + N * c
        for k in range(c):
            bk = N + N * k
            dot = 0.0
            for i in range(N):
                dot += z[bk + i] * z[bc + i]
            for i in range(N):
                z[bc + i] -= dot * z[bk + i]
        nrm = 0.0
        for i in range(N):
            nrm += z[bc + i] * z[bc + i]
        nrm = np.sqrt(nrm)
        if nrm == 0.0 or not np.isfinite(nrm):
            return 0.0
        for i in range(N):
            z[bc + i] /= nrm
            if abs(z[bc + i]) < 1e-200:
                z[bc + i] = 0.0  # keep planar states free of subnormal numbers
        prod *= nrm
    return prod


@njit(cache=True, error_model="numpy")
def _delta_within(za, sa, sig, st, alpha, hscale, Kr, ztmp, zr, mat, col):
    """Delta at sig inside the step that starts at (sa, za); Kr[0] must hold f(za)."""
    dop853_step(za, sig - sa, st, alpha, NFIELD, NZ, Kr, ztmp, zr)
    _reduced_matrix(zr, sig, st, alpha, hscale, mat, col)
    return _det6(mat)


@njit(cache=True, error_model="numpy")
def _locate(za, sa, da, sb, db, st, alpha, hscale, Kr, ztmp, zr, mat, col):
    """Zero of Delta in (sa, sb] by the Illinois method, Delta(sa) = da, Delta(sb) = db."""
    aug_rhs(za, st, alpha, NFIELD, Kr[0])
    a, fa, b, fb = sa, da, sb, db
    c = b
    side = 0
    for _ in range(60):
        den = fb - fa
        c = (a * fb - b * fa) / den if den != 0.0 else 0.5 * (a + b)
        if not (a < c < b):  # also catches a non-finite c
            c = 0.5 * (a + b)
        fc = _delta_within(za, sa, c, st, alpha, hscale, Kr, ztmp, zr, mat, col)
        if fc == 0.0 or not np.isfinite(fc):
            return c
        if (fc > 0.0) == (fb > 0.0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        if b - a < 1e-12:
            break
    return c


@njit(cache=True, error_model="numpy")
def _finite(v):
    """True if every entry of the vector v is finite."""
    for i in range(v.shape[0]):
        if not np.isfinite(v[i]):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _bad_sweep_input(starts, nodes, st, alpha, fields0, hscale, rtol, atol, hmax, max_steps,
                     trace_s, trace_delta):
    """True if the inputs of ``conjugate_sweep`` are inconsistent or not finite."""
    segments = starts.shape[0]
    if (segments < 1 or nodes.shape[0] != segments + 1 or fields0.shape[0] < N
            or fields0.shape[1] < NFIELD or trace_s.shape[0] != trace_delta.shape[0]):
        return True
    if not (np.isfinite(hscale) and np.isfinite(hmax) and hmax > 0.0):
        return True
    for c in range(NFIELD):
        for i in range(N):
            if not np.isfinite(fields0[i, c]):
                return True
    for j in range(segments):
        if not valid_input(starts[j], N, nodes[j], nodes[j + 1], st, alpha, rtol, atol, max_steps):
            return True
    return False


@njit(cache=True, error_model="numpy")
def _restarted_delta(z, s0, st, alpha, hscale, mat, col, prev):
    """Delta re-evaluated on a node state (same fields), as the sign kept across the node.

    A sign flip from the tiny jump of the base state alone is noise at a zero sitting on the
    node: the old sign is kept then, so that the next step counts the net change once."""
    _reduced_matrix(z, s0, st, alpha, hscale, mat, col)
    dn = _det6(mat)
    if dn != 0.0 and (dn > 0.0) == (prev > 0.0):
        return dn
    return prev


@njit(cache=True, error_model="numpy")
def _delta_after_step(z, zsave, s, prev_s, prev, have_prev, st, alpha, hscale, mat, col, conj, nconj,
                      Kr, ztmp, zr, mat2):
    """After a step to s: Delta there, a sign change since prev_s located into conj, and the
    fields orthonormalised. Returns (Delta, the orthonormalisation's scale r (0: degenerate),
    the number of sign changes so far); Delta not finite leaves the fields as they were."""
    _reduced_matrix(z, s, st, alpha, hscale, mat, col)
    d = _det6(mat)
    if not np.isfinite(d):
        return d, 1.0, nconj
    if have_prev and d != 0.0 and prev != 0.0 and (d > 0.0) != (prev > 0.0):
        if nconj < conj.shape[0]:
            conj[nconj] = _locate(zsave, prev_s, prev, s, d, st, alpha, hscale, Kr, ztmp, zr, mat2, col)
        nconj += 1
    return d, _orthonormalise(z), nconj


@njit(cache=True, error_model="numpy")
def conjugate_sweep(starts, nodes, st, alpha, fields0, hscale, rtol, atol, hmax, max_steps,
                    trace_s, trace_delta, conj):
    """Integrate state and five Jacobi fields over [0, 1], counting sign changes of Delta.

    starts: (segments, 13) node states; nodes: (segments + 1,) node arc lengths; fields0:
    (13, 5) initial fields at s = 0; hscale: scale of the symmetry column; hmax: largest step.
    trace_s / trace_delta (capacity max_steps + 1) receive s and the (rescaled) Delta after
    every accepted step; conj (capacity MAX_CONJUGATE) the arc length of every sign change.
    Returns (number of sign changes, trace length, final matrix at s = 1 with orthonormal
    fields (6x6), final state (13,), rhs evaluations, status)."""
    segments = starts.shape[0]
    z = np.zeros(NZ)
    mat = np.empty((6, 6))
    if _bad_sweep_input(starts, nodes, st, alpha, fields0, hscale, rtol, atol, hmax, max_steps,
                        trace_s, trace_delta):
        mat[:, :] = np.nan
        return 0, 0, mat, z[:N].copy(), 0, STATUS_BAD_INPUT
    for c in range(NFIELD):
        for i in range(N):
            z[N + N * c + i] = fields0[i, c]
    K, Kr = np.empty((STAGES + 1, NZ)), np.empty((STAGES + 1, NZ))
    ztmp, znew, zsave, zr = np.empty(NZ), np.empty(NZ), np.empty(NZ), np.empty(NZ)
    err5, err3, scale = np.empty(N), np.empty(N), np.empty(N)
    col, mat2 = np.empty(6), np.empty((6, 6))
    nfev = ntrace = nconj = total = 0  # rhs evaluations, trace entries, sign changes, steps
    prev = prev_s = hcur = 0.0  # the last Delta and its s; the step size
    have_prev = False
    for j in range(segments):
        s0 = nodes[j]
        s1 = nodes[j + 1]
        z[:N] = starts[j]
        aug_rhs(z, st, alpha, NFIELD, K[0])
        nfev += 1
        if have_prev:
            prev = _restarted_delta(z, s0, st, alpha, hscale, mat, col, prev)
            prev_s = s0
        if not _finite(K[0]):
            return nconj, ntrace, mat, z[:N].copy(), nfev, STATUS_NOT_FINITE
        if j == 0:
            hcur, fe = initial_step(z, K[0], s1 - s0, st, alpha, rtol, atol, ztmp)
            nfev += fe
            if not np.isfinite(hcur):
                return nconj, ntrace, mat, z[:N].copy(), nfev, STATUS_BAD_STEP
        s = s0
        min_step = 1e-14
        while s < s1:
            if total >= max_steps:
                return nconj, ntrace, mat, z[:N].copy(), nfev, STATUS_TOO_MANY_STEPS
            hcur = min(hcur, hmax)
            for i in range(NZ):
                zsave[i] = z[i]
            snew, hcur, fe, status = accepted_step(z, s, s1, hcur, st, alpha, NFIELD, NZ, K, ztmp, znew,
                                                   rtol, atol, err5, err3, scale, min_step)
            nfev += fe
            if status != STATUS_OK:
                return nconj, ntrace, mat, z[:N].copy(), nfev, status
            s = snew
            total += 1
            z[:] = znew
            K[0, :] = K[STAGES, :]
            if not _finite(z):
                return nconj, ntrace, mat, z[:N].copy(), nfev, STATUS_NOT_FINITE
            d, r, nconj = _delta_after_step(z, zsave, s, prev_s, prev, have_prev, st, alpha, hscale, mat,
                                            col, conj, nconj, Kr, ztmp, zr, mat2)
            if not np.isfinite(d) or r == 0.0:
                return nconj, ntrace, mat, z[:N].copy(), nfev, STATUS_NOT_FINITE
            # K[0] holds f at the old fields: recompute it for the orthonormal ones
            aug_rhs(z, st, alpha, NFIELD, K[0])
            nfev += 1
            if d != 0.0:
                prev = d / r
                have_prev = True
            prev_s = s
            if ntrace < trace_s.shape[0]:
                trace_s[ntrace] = s
                trace_delta[ntrace] = d / r
                ntrace += 1
    _reduced_matrix(z, 1.0, st, alpha, hscale, mat, col)
    return nconj, ntrace, mat, z[:N].copy(), nfev, STATUS_OK
