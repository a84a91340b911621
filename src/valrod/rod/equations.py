"""Kirchhoff rod equations of the VAL elastica in Euler parameters (paper eqs. 13-25).

Non-dimensionalisation (paper eq. 12, DESIGN.md section 1): forces by EI/L^2, moments
by EI/L, lengths by the span L; s in [0, 1] is arc length divided by the total arc
length st*L, so every derivative d/ds carries a factor st.

State layout (13 components), forces and moments in the body (material) frame::

    y = [F1, F2, F3, M1, M2, M3, q0, q1, q2, q3, x, y, z]

q is a scalar-first unit quaternion that maps body components to space components
(active rotation). Angular velocity (curvature and twist) in the body frame is
omega = (alpha*M1, M2, M3), alpha = EI/GJ. The equations, all times st, are

    F' = F x omega,   M' = M x omega + F x e1,   q' = q (x) (0, omega) / 2,
    r' = R(q) e1,

which are eqs. (13)-(25) with alpha put where eqs. (19)-(22) drop it. R(q) is the
rotation matrix of q / |q| (2U of eq. (1) on the unit sphere); dividing by |q|^2 keeps
the conservation laws exact for iterates that are slightly off the sphere.

This module is the plain numpy reference; the compiled kernels in ``_kernels`` must
agree with it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

N_STATE = 13
FORCE = slice(0, 3)
MOMENT = slice(3, 6)
QUAT = slice(6, 10)
POSITION = slice(10, 13)

# Components that the rotational symmetry about the x axis turns as planar vectors:
# (F2, F3), (M2, M3), (q2, q3), (y, z).
SYMMETRY_PAIRS = ((1, 2), (4, 5), (8, 9), (11, 12))


def clamp_state(force: Array, moment: Array) -> Array:
    """Full state at the clamp s = 0 (q = identity, r = 0) from F(0), M(0)."""
    y = np.zeros(N_STATE)
    y[FORCE] = force
    y[MOMENT] = moment
    y[6] = 1.0
    return y


def rotation_matrix(q: Array) -> Array:
    """Rotation matrix R (body -> space) of the quaternion q (normalised), 3x3."""
    q0, q1, q2, q3 = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
        ]
    )


def quat_mul(p: Array, q: Array) -> Array:
    """Quaternion product p (x) q, scalar first."""
    p0, pv = p[0], np.asarray(p[1:])
    q0, qv = q[0], np.asarray(q[1:])
    return np.concatenate(([p0 * q0 - pv @ qv], p0 * qv + q0 * pv + np.cross(pv, qv)))


def twist_quaternion(phi: float) -> Array:
    """Quaternion of the sleeve: rotation by the twist angle phi about x."""
    return np.array([np.cos(phi / 2), np.sin(phi / 2), 0.0, 0.0])


def rhs(y: Array, st: float, alpha: float) -> Array:
    """Right-hand side dy/ds of eqs. (13)-(25) for one state y (13,)."""
    F, M, q = y[FORCE], y[MOMENT], y[QUAT]
    omega = np.array([alpha * M[0], M[1], M[2]])
    e1 = np.array([1.0, 0.0, 0.0])
    dF = np.cross(F, omega)
    dM = np.cross(M, omega) + np.cross(F, e1)
    dq = 0.5 * quat_mul(q, np.concatenate(([0.0], omega)))
    dr = rotation_matrix(q)[:, 0]
    return st * np.concatenate((dF, dM, dq, dr))


def rhs_jacobian(y: Array, st: float, alpha: float) -> Array:
    """Exact Jacobian d(rhs)/dy, 13x13 (for the variational equations)."""
    F, M, q = y[FORCE], y[MOMENT], y[QUAT]
    omega = np.array([alpha * M[0], M[1], M[2]])
    domega = np.diag([alpha, 1.0, 1.0])  # d omega / d M
    J = np.zeros((N_STATE, N_STATE))
    # F' = F x omega = -[omega]x F = [F]x omega
    J[FORCE, FORCE] = -_skew(omega)
    J[FORCE, MOMENT] = _skew(F) @ domega
    # M' = M x omega + F x e1
    J[MOMENT, MOMENT] = -_skew(omega) + _skew(M) @ domega
    J[MOMENT, FORCE] = -_skew(np.array([1.0, 0.0, 0.0]))
    # q' = q (x) (0, omega) / 2 = L(q) (0, omega) / 2 = R((0, omega)) q / 2
    J[QUAT, QUAT] = 0.5 * _right_mul_matrix(np.concatenate(([0.0], omega)))
    J[QUAT, MOMENT] = 0.5 * _left_mul_matrix(q)[:, 1:] @ domega
    # r' = P(q) / |q|^2 with P quadratic: dr'/dq = (dP - d1 (2 q)^T) / |q|^2
    n2 = q @ q
    q0, q1, q2, q3 = q
    dP = 2.0 * np.array(
        [[q0, q1, -q2, -q3], [q3, q2, q1, q0], [-q2, q3, -q0, q1]]
    )
    d1 = rotation_matrix(q)[:, 0]
    J[POSITION, QUAT] = (dP - np.outer(d1, 2.0 * q)) / n2
    return st * J


def _skew(v: Array) -> Array:
    """Matrix [v]x with [v]x w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _left_mul_matrix(p: Array) -> Array:
    """Matrix L(p) with p (x) q = L(p) q."""
    p0, p1, p2, p3 = p
    return np.array([[p0, -p1, -p2, -p3], [p1, p0, -p3, p2], [p2, p3, p0, -p1], [p3, -p2, p1, p0]])


def _right_mul_matrix(q: Array) -> Array:
    """Matrix Rm(q) with p (x) q = Rm(q) p."""
    q0, q1, q2, q3 = q
    return np.array([[q0, -q1, -q2, -q3], [q1, q0, q3, -q2], [q2, -q3, q0, q1], [q3, q2, -q1, q0]])


def frame_sensitivity(y0: Array, y1: Array) -> Array:
    """d y1 / d(q(s0), r(s0)), (13, 7), of the flow y0 -> y1 of one segment, from its ends.

    F and M do not depend on the frame or the position (their equations hold in the body
    frame), q' is linear in q and commutes with left multiplication, and r' = R(q) e1 with
    R of q / |q|: so q1 = q0 (x) p and r1 = r0 + R(q0) D with p and D set by F(s0), M(s0)
    alone. The same holds step by step for a Runge-Kutta flow on a fixed grid, so this is
    also the derivative of the discrete flow that integrating the variational equations
    would give, without integrating its seven columns.
    """
    # scalar arithmetic: called for every segment of every Jacobian, where numpy's
    # per-call overhead on 3- and 4-vectors cost more than the integration it saves
    a0, a1, a2, a3 = (float(v) for v in y0[6:10])
    b0, b1, b2, b3 = (float(v) for v in y1[6:10])
    n2 = a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3
    # p = conj(q0) (x) q1 / |q0|^2
    p0 = (a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3) / n2
    p1 = (a0 * b1 - a1 * b0 - a2 * b3 + a3 * b2) / n2
    p2 = (a0 * b2 + a1 * b3 - a2 * b0 - a3 * b1) / n2
    p3 = (a0 * b3 - a1 * b2 + a2 * b1 - a3 * b0) / n2
    r0, r1, r2 = (float(y1[k] - y0[k]) for k in (10, 11, 12))  # R(q0) D
    # D = R(q0)^T (r1 - r0), R2 the unnormalised rotation matrix (R = R2 / |q0|^2)
    d0 = ((a0 * a0 + a1 * a1 - a2 * a2 - a3 * a3) * r0 + 2 * (a1 * a2 + a0 * a3) * r1
          + 2 * (a1 * a3 - a0 * a2) * r2) / n2
    d1 = (2 * (a1 * a2 - a0 * a3) * r0 + (a0 * a0 - a1 * a1 + a2 * a2 - a3 * a3) * r1
          + 2 * (a2 * a3 + a0 * a1) * r2) / n2
    d2 = (2 * (a1 * a3 + a0 * a2) * r0 + 2 * (a2 * a3 - a0 * a1) * r1
          + (a0 * a0 - a1 * a1 - a2 * a2 + a3 * a3) * r2) / n2
    # gradient of R2(q) D = (a0^2 - |a|^2) D + 2 (a.D) a + 2 a0 a x D, a = (a1, a2, a3),
    # then of R(q) D = R2(q) D / |q|^2: subtract 2 q (R D) and divide by |q|^2
    ad = a1 * d0 + a2 * d1 + a3 * d2
    cx, cy, cz = a2 * d2 - a3 * d1, a3 * d0 - a1 * d2, a1 * d1 - a2 * d0  # a x D
    g = (
        (2 * (a0 * d0 + cx), 2 * (-d0 * a1 + ad + a1 * d0), 2 * (-d0 * a2 + a1 * d1 + a0 * d2),
         2 * (-d0 * a3 + a1 * d2 - a0 * d1)),
        (2 * (a0 * d1 + cy), 2 * (-d1 * a1 + a2 * d0 - a0 * d2), 2 * (-d1 * a2 + ad + a2 * d1),
         2 * (-d1 * a3 + a2 * d2 + a0 * d0)),
        (2 * (a0 * d2 + cz), 2 * (-d2 * a1 + a3 * d0 + a0 * d1), 2 * (-d2 * a2 + a3 * d1 - a0 * d0),
         2 * (-d2 * a3 + ad + a3 * d2)),
    )
    q = (a0, a1, a2, a3)
    rr = (r0, r1, r2)
    pos = [[(g[i][k] - 2.0 * rr[i] * q[k]) / n2 for k in range(4)] for i in range(3)]
    out = np.zeros((N_STATE, 7))
    # dq1/dq0: right multiplication by p
    out[6:10, 0:4] = ((p0, -p1, -p2, -p3), (p1, p0, p3, -p2), (p2, -p3, p0, p1), (p3, p2, -p1, p0))
    out[10:13, 0:4] = pos
    out[10, 4] = out[11, 5] = out[12, 6] = 1.0
    return out


def symmetry_generator(y: Array) -> Array:
    """Infinitesimal rotation of a state (or stack of states) about the x axis.

    Rotating a whole equilibrium about x, with the material frame counter-rotated at
    the clamp, gives another equilibrium (DESIGN.md section 3). Its generator turns
    each pair of SYMMETRY_PAIRS as (a, b) -> (-b, a).
    """
    y = np.asarray(y, dtype=float)
    g = np.zeros_like(y)
    for a, b in SYMMETRY_PAIRS:
        g[..., a] = -y[..., b]
        g[..., b] = y[..., a]
    return g


def invariants(states: Array, alpha: float) -> dict[str, Array]:
    """Quantities conserved along s by the rod equations, per state (n, 13).

    ``quaternion_norm`` |q|, ``force_norm`` |F|, ``force_dot_moment`` F.M,
    ``hamiltonian`` H = (alpha M1^2 + M2^2 + M3^2)/2 + F1, ``torque`` M1, and
    ``axial_moment`` e_x.(R M + r x R F) - M1 (the Noether quantity of the symmetry,
    zero at the clamp).
    """
    Y = np.atleast_2d(states)
    F, M, q, r = Y[:, FORCE], Y[:, MOMENT], Y[:, QUAT], Y[:, POSITION]
    R = np.array([rotation_matrix(qi) for qi in q])
    F_space = np.einsum("nij,nj->ni", R, F)
    M_space = np.einsum("nij,nj->ni", R, M)
    axial = M_space[:, 0] + np.cross(r, F_space)[:, 0] - M[:, 0]
    return {
        "quaternion_norm": np.linalg.norm(q, axis=1),
        "force_norm": np.linalg.norm(F, axis=1),
        "force_dot_moment": np.einsum("ni,ni->n", F, M),
        "hamiltonian": 0.5 * (alpha * M[:, 0] ** 2 + M[:, 1] ** 2 + M[:, 2] ** 2) + F[:, 0],
        "torque": M[:, 0],
        "axial_moment": axial,
    }
