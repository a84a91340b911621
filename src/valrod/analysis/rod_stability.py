"""Stability of an equilibrium of any rod problem with a clamp (or sleeve) at one end: the
direct test by conjugate points of the shortened rods.

The Jacobi fields (solutions of the linearised equilibrium equations) that satisfy the
linearised conditions of the other end (the "natural" end: a pin, a free end, or a clamp) span
six directions. Integrated from that end toward the clamped one, they give at every s the 6 x 6
matrix D(s) of their configuration perturbations (body rotation dtheta, position dr). The rod
between s and the natural end, clamped at s, has a neutral mode exactly where D(s) is
singular; it is stable while s is near the natural end, and each such s (a conjugate point)
adds one unstable direction. So the equilibrium is stable if det D changes sign nowhere between
the two ends (and critical where det D vanishes at the clamp itself). The fields come by the
complex step through the compiled flow, on the state's own nodes.

**Neither end clamped** (pins, or a pin and a free end): the start is held at its place and
orientation in the equilibrium (a clamp there, ``held_at_start``: the same state, an
equilibrium of that problem too) and the direct test counts the unstable directions of the
held rod. Releasing the start adds the dofs w it had (its rotation at a pin; its position and
rotation at a free end): by the inertia additivity of the second variation (Haynsworth), the
count is the held rod's plus the negative eigenvalues of the Hessian S of the energy reduced to
w (every other variation relaxed), S = -d(m0, n0)/d(theta, r0): the change of the held start's
reactions as it is turned by theta (body frame) and moved by r0, by central differences of
re-solved states. Eigenvalues within ``NEUTRAL`` of zero are the rotations a symmetry makes
free (a straight rod turned about its axis between pins) and are not counted.

Where it does not apply, ``stable`` is None with the reason: a dead end moment (not
conservative in space), a straight twisted state of a rod symmetric about its axis.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from valrod.equilibrium.rod3d import STEP, Shooting
from valrod.equilibrium.rod_state import RodState, solve_problem
from valrod.rod.layout import N_STATE, Layout, exp_quat, quat_mul, rotation
from valrod.rod.model import Clamp, Free, Pin, RodProblem
from valrod.rod.symmetry import symmetries

SAMPLES = 12  # sign checks of det D per shooting segment
# tolerance of the Jacobi fields' flow: a sign of det D needs far fewer digits than the states
# (each segment starts again from the state's own node)
FIELD_TOL = 1e-9
TURN = 1e-5  # the central differences' step of the held start (rad; lengths of the scale)
NEUTRAL = 1e-5  # |eigenvalue| of S below this times its largest: a symmetry's free rotation


@dataclass(frozen=True)
class RodStability:
    """``stable`` (None: not assessed), the number of conjugate points ``index`` (the count of
    unstable directions), the s of each, and ``reason`` in words."""

    stable: bool | None
    index: int | None
    conjugate: tuple[float, ...]
    reason: str


def stability(state: RodState) -> RodStability:
    """The direct test (module docstring) of a converged state."""
    p = state.problem
    if not state.converged:
        return RodStability(None, None, (), "not an equilibrium by its own residual")
    if taut(state):
        return RodStability(None, None, (), "straight between its held ends at its own length: its axial "
                            "force is not fixed by its shape (not assessed)")
    if isinstance(p.start, Clamp):
        natural, which = p.end, "end"
    elif isinstance(p.end, Clamp):
        natural, which = p.start, "start"
    else:
        return released(state)
    if isinstance(natural, Free) and any(natural.moment):
        return RodStability(None, None, (), "a dead moment at a free end is not conservative")
    sh, double, orbit = state.shooting, 1, False
    if sh.symmetry:
        if len(sh.phase_rows(state.x, state.v)):
            orbit = True  # the orbit's Jacobi field meets both ends' conditions: det D = 0 at the clamp
        elif sh.splittable(state.x, state.v):
            sh, double = sh.split_planes(), 2  # every mode double: count those of one plane
        else:
            return RodStability(None, None, (), "a straight twisted state of a problem symmetric about "
                                "its axis (not yet assessed)")
    signs, where = _sweep(state, which, sh)
    if orbit:  # the last sample, at the clamp, is the orbit's zero, not a conjugate point
        signs, where = signs[:-1], where[:-1]
    changes = [where[i] for i in range(1, len(signs)) if signs[i] != signs[i - 1] and signs[i] != 0]
    n = len(changes) * double
    text = "no conjugate point" if n == 0 else f"{n} conjugate point{'s' if n > 1 else ''} at s = " + \
        ", ".join(f"{s:.6g}" for s in changes) + (" (each double: the rod and its loads are symmetric about "
                                                  "its axis)" if double == 2 else "")
    return RodStability(n == 0, n, tuple(changes), text)


TAUT = 1e-9  # an end-to-end distance within this (relative) of the length: a taut rod


def taut(state: RodState, tol: float = TAUT) -> bool:
    """Whether both ends hold their positions (clamps, sleeves, pins) at a distance equal to the
    rod's length: the rod is straight and its axial force a free multiplier (every Jacobi field
    of a change of it vanishes, so det D does too)."""
    p = state.problem
    if not all(isinstance(e, Clamp | Pin) for e in (p.start, p.end)):
        return False
    ends = state.node_states()[[0, -1], 10:13]
    return bool(np.linalg.norm(ends[1] - ends[0]) >= state.length * (1.0 - tol))


def released(state: RodState) -> RodStability:
    """The test of a rod clamped at neither end (module docstring): the held rod's count plus
    the negative eigenvalues of the released start's reduced Hessian."""
    p = state.problem
    if any(isinstance(e, Free) and any(e.moment) for e in (p.start, p.end)):
        return RodStability(None, None, (), "a dead moment at a free end is not conservative")
    held = held_at_start(state)
    if not held.converged:
        return RodStability(None, None, (), "the rod held at its start is not an equilibrium by its residual")
    base = stability(held)
    if base.stable is None or base.index is None:
        return base
    S = reduced_hessian(held, 6 if isinstance(p.start, Free) else 3)
    if S is None:
        return RodStability(None, None, (), "the rod held at its start could not be turned by re-solving it")
    eig = np.linalg.eigvalsh(0.5 * (S + S.T))
    neg = int(np.sum(eig < -NEUTRAL * max(1.0, float(np.max(np.abs(eig))))))
    n = base.index + neg
    what = "its position and rotation" if isinstance(p.start, Free) else "its rotation"
    text = (f"held at its start: {base.reason}; releasing {what}: "
            + ("no unstable direction" if neg == 0 else f"{neg} unstable direction{'s' if neg > 1 else ''}"))
    return RodStability(n == 0, n, base.conjugate, text)


def held_at_start(state: RodState) -> RodState:
    """The same state as an equilibrium of the problem with its start clamped where and as it
    is (the same nodes and scales)."""
    p, sh = state.problem, state.shooting
    y0 = state.node_states()[0]
    R = rotation(y0[6:10] / np.linalg.norm(y0[6:10]))
    L = sh.layout.scales.length
    clamp = Clamp(position=tuple(y0[10:13] * L), tangent=tuple(R[:, 0]), normal=tuple(R[:, 1]))
    problem = RodProblem(p.rod, clamp, p.end)
    lay = Layout.of(problem, sh.layout.scales)
    held = replace(sh, layout=lay, symmetry=tuple(symmetries(problem)))
    v = lay.vector(problem)
    x = held.unknowns(state.node_states(), v)
    return solve_problem(problem, x0=x, shooting=held, tol=1e-12, max_iter=5)


def reduced_hessian(held: RodState, dofs: int) -> np.ndarray | None:
    """S (dofs x dofs) = -d(m0 body, n0 space)/d(theta body, r0): the held start turned (and, for
    6 dofs, moved) by +-TURN, re-solved from the state, its reactions differenced (None if a
    re-solve fails)."""
    y0 = held.node_states()[0]
    q0 = y0[6:10] / np.linalg.norm(y0[6:10])
    L = held.shooting.layout.scales.length
    S = np.zeros((dofs, dofs))
    for j in range(dofs):
        react = []
        for sign in (1.0, -1.0):
            dw = np.zeros(6)
            dw[j] = sign * TURN
            R = rotation(quat_mul(q0, exp_quat(dw[0:3])))
            clamp = Clamp(position=tuple((y0[10:13] + dw[3:6]) * L), tangent=tuple(R[:, 0]),
                          normal=tuple(R[:, 1]))
            moved = solve_problem(replace(held.problem, start=clamp), x0=held.x, shooting=held.shooting,
                                  tol=1e-12, max_iter=6)
            if not moved.converged:
                return None
            y = moved.node_states()[0]
            react.append(-np.concatenate((y[3:6], y[0:3]))[:dofs])
        S[:, j] = (react[0] - react[1]) / (2.0 * TURN)
    return S


def natural_fields(state: RodState, which: str, y: np.ndarray) -> np.ndarray:
    """The six directions (6, 13) of the linearised conditions at the natural end (state y)."""
    end = getattr(state.problem, which)
    q = y[6:10]
    out = np.zeros((6, N_STATE))
    for j in range(3):
        e = np.eye(3)[j]
        dq = 0.5 * quat_mul(q, np.concatenate(([0.0], e)))
        if isinstance(end, Clamp):
            out[j, j] = 1.0  # dn
            out[3 + j, 3 + j] = 1.0  # dm
        elif isinstance(end, Pin):
            out[j, j] = 1.0  # dn
            out[3 + j, 6:10] = dq  # dtheta, with dm = 0
        else:
            out[j, 10 + j] = 1.0  # dr
            out[3 + j, 6:10] = dq  # dtheta (dm = m x dtheta = 0: no end moment)
    return out


def _sweep(state: RodState, which: str, sh: Shooting) -> tuple[list[int], list[float]]:
    """The sign of det D at every sample, from the natural end to the clamped one; between two
    samples where |det D| dips without a change of sign (two conjugate points close together,
    as in a nearly isotropic rod's two planes), FINE samples more."""
    nodes = state.node_states()
    params = sh.params(state.v)
    K = len(sh.nodes) - 1
    order = range(K - 1, -1, -1) if which == "end" else range(K)
    y0 = nodes[K] if which == "end" else nodes[0]
    Z = np.vstack((y0, y0 + 1j * STEP * natural_fields(state, which, y0))).astype(complex)
    starts: list[tuple[np.ndarray, np.ndarray, float]] = []
    batches_all: list[np.ndarray] = []
    where: list[float] = []
    for k in order:
        a, b = sh.nodes[k], sh.nodes[k + 1]
        p = params[sh.owner[k]].astype(complex)
        if which == "end":
            p = p.copy()
            p[0] = -p[0]  # backwards: s runs from b down to a
            Z[:, :] = np.real(nodes[k + 1]) + 1j * np.imag(Z)
        else:
            Z[:, :] = np.real(nodes[k]) + 1j * np.imag(Z)
        P = np.repeat(p[None, :], Z.shape[0], axis=0)
        batches = _samples(sh, Z, P, float(b - a))
        h = float(b - a) / SAMPLES
        starts += [(Z.copy() if j == 0 else batches[j - 1], P, h) for j in range(SAMPLES)]
        steps = np.arange(1, SAMPLES + 1) * (b - a) / SAMPLES
        batches_all.append(batches)
        where.extend(float(x) for x in (b - steps if which == "end" else a + steps))
        Z = batches[-1].copy()
    signs, logs = _det_signs(np.concatenate(batches_all))
    return _refined(sh, starts, list(signs), list(logs), where, -1.0 if which == "end" else 1.0)


FINE = 32  # samples within each of the two intervals beside a dip of |det D|


def _refined(sh: Shooting, starts: list[tuple[np.ndarray, np.ndarray, float]], signs: list[int],
             logs: list[float], where: list[float], direction: float) -> tuple[list[int], list[float]]:
    """signs and where with FINE samples put in the two intervals beside each sample i where
    log |det D| has a local minimum and the sign does not change (starts[i]: the batch at the
    start of the interval that ends at sample i, its parameters and its length)."""
    out_signs, out_where = [signs[0]], [where[0]]
    dips = {i for i in range(1, len(signs) - 1) if signs[i - 1] == signs[i] == signs[i + 1]
            and logs[i] < logs[i - 1] and logs[i] < logs[i + 1]}
    fine = {j for i in dips for j in (i, i + 1)}
    for i in range(1, len(signs)):
        if i in fine:
            Z, P, h = starts[i]
            sub = _samples(sh, Z, P, h, FINE)
            out_signs += [int(x) for x in _det_signs(sub)[0][:-1]]
            out_where += [where[i] - direction * h * (1.0 - (j + 1) / FINE) for j in range(FINE - 1)]
        out_signs.append(signs[i])
        out_where.append(where[i])
    return out_signs, out_where


def _samples(sh: Shooting, Z: np.ndarray, P: np.ndarray, length: float, count: int = SAMPLES) -> np.ndarray:
    """The batch at ``count`` even steps over ``length`` of arc (the sign of P[0] the direction)."""
    from valrod.kernels.defs import STATUS_OK, status_message
    from valrod.kernels.rod3d import flow_samples

    out, status = flow_samples(np.ascontiguousarray(Z), np.ascontiguousarray(P), 0.0, length, count,
                               max(sh.rtol, FIELD_TOL), max(sh.atol, FIELD_TOL), sh.max_steps)
    if status != STATUS_OK:
        raise RuntimeError(status_message(status))
    return out


def _det_signs(batches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sign det D, log |det D|) at every sample (S,) of batches (S, 7, 13): D's columns are the
    fields of rows 1..6, their body rotation dtheta = 2 A(q) dq / |q|^2 and their position dr."""
    y = np.real(batches[:, 0, :])
    q0, q1, q2, q3 = y[:, 6], y[:, 7], y[:, 8], y[:, 9]
    A = np.stack([np.stack([-q1, q0, q3, -q2], -1), np.stack([-q2, -q3, q0, q1], -1),
                  np.stack([-q3, q2, -q1, q0], -1)], 1)  # (S, 3, 4)
    d = np.imag(batches[:, 1:7, :]) / STEP  # (S, 6 fields, 13)
    n2 = np.sum(y[:, 6:10] ** 2, axis=1)
    D = np.empty((len(y), 6, 6))
    D[:, 0:3, :] = 2.0 * np.einsum("sij,sfj->sif", A, d[:, :, 6:10]) / n2[:, None, None]
    D[:, 3:6, :] = np.transpose(d[:, :, 10:13], (0, 2, 1))
    sign, logdet = np.linalg.slogdet(D)
    return sign.astype(int), logdet
