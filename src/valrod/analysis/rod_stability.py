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

Where it does not apply, ``stable`` is None with the reason: no clamp or sleeve at either end,
a dead end moment (not conservative in space), a continuous symmetry (its orbit makes every
conjugate point double: not yet done).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from valrod.equilibrium.rod3d import STEP, Shooting
from valrod.equilibrium.rod_state import RodState
from valrod.rod.layout import N_STATE, quat_mul
from valrod.rod.model import Clamp, Free, Pin

SAMPLES = 12  # sign checks of det D per shooting segment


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
    if isinstance(p.start, Clamp):
        natural, which = p.end, "end"
    elif isinstance(p.end, Clamp):
        natural, which = p.start, "start"
    else:
        return RodStability(None, None, (), "the direct test needs a clamp or sleeve at one end")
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
    """The sign of det D at every sample, from the natural end to the clamped one."""
    nodes = state.node_states()
    params = sh.params(state.v)
    K = len(sh.nodes) - 1
    order = range(K - 1, -1, -1) if which == "end" else range(K)
    y0 = nodes[K] if which == "end" else nodes[0]
    Z = np.vstack((y0, y0 + 1j * STEP * natural_fields(state, which, y0))).astype(complex)
    signs: list[int] = []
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
        steps = np.arange(1, SAMPLES + 1) * (b - a) / SAMPLES
        signs.extend(int(x) for x in _det_signs(batches))
        where.extend(float(x) for x in (b - steps if which == "end" else a + steps))
        Z = batches[-1]
    return signs, where


def _samples(sh: Shooting, Z: np.ndarray, P: np.ndarray, length: float) -> np.ndarray:
    """The batch at SAMPLES even steps over ``length`` of arc (the sign of P[0] the direction)."""
    from valrod.kernels.defs import STATUS_OK, status_message
    from valrod.kernels.rod3d import flow_samples

    out, status = flow_samples(np.ascontiguousarray(Z), np.ascontiguousarray(P), 0.0, length, SAMPLES,
                               sh.rtol, sh.atol, sh.max_steps)
    if status != STATUS_OK:
        raise RuntimeError(status_message(status))
    return out


def _det_signs(batches: np.ndarray) -> np.ndarray:
    """sign det D at every sample (S,) of batches (S, 7, 13): D's columns are the fields of rows
    1..6, their body rotation dtheta = 2 A(q) dq / |q|^2 and their position dr."""
    y = np.real(batches[:, 0, :])
    q0, q1, q2, q3 = y[:, 6], y[:, 7], y[:, 8], y[:, 9]
    A = np.stack([np.stack([-q1, q0, q3, -q2], -1), np.stack([-q2, -q3, q0, q1], -1),
                  np.stack([-q3, q2, -q1, q0], -1)], 1)  # (S, 3, 4)
    d = np.imag(batches[:, 1:7, :]) / STEP  # (S, 6 fields, 13)
    n2 = np.sum(y[:, 6:10] ** 2, axis=1)
    D = np.empty((len(y), 6, 6))
    D[:, 0:3, :] = 2.0 * np.einsum("sij,sfj->sif", A, d[:, :, 6:10]) / n2[:, None, None]
    D[:, 3:6, :] = np.transpose(d[:, :, 10:13], (0, 2, 1))
    return np.linalg.slogdet(D)[0].astype(int)
