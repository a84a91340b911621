"""Equilibria of any rod problem (``valrod.rod.model``) by multiple shooting and Newton.

Unknowns x: the start's six (``rod.layout``), then the full state at every interior shooting
node. Residual: the jump of the state at every interior node, then the six end conditions.
Its Jacobian, and its derivative along any value of the problem (a control), come exactly by
the complex step through the compiled flow (``kernels.rod3d``): every segment's flow is
integrated once with its perturbed copies.

A problem with a continuous symmetry (``rod.symmetry``) has a singular Jacobian along its
orbits: one phase row per generator, xi . (x - x_ref) = 0, makes Newton's least-squares steps
unique and quadratic. A state is ``converged`` only if its own residual (max norm, scaled) is
at most the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from valrod.kernels.defs import STATUS_OK, status_message
from valrod.rod.layout import N_START, N_STATE, Layout, quat_mul, quaternion_of, rotation
from valrod.rod.model import Clamp, Free, Pin, RodProblem, Scales
from valrod.rod.symmetry import Symmetry, symmetries

STEP = 1e-30  # the complex step
_EYE = np.eye(N_STATE)
TOL = 1e-10  # Newton's tolerance on the scaled residual (max norm)
FIXED = 1e-9  # a state whose symmetry generator is below this (relative) is left in place by it
SPLIT = 1e3  # how much stiffer B3 is made where the planes are split (Shooting.split_planes)


class ShootingError(RuntimeError):
    """An integration failed (its message says why)."""


@dataclass(frozen=True)
class Shooting:
    """The shooting of one problem's structure (its values come as a vector v)."""

    layout: Layout
    nodes: np.ndarray
    owner: np.ndarray
    rtol: float = 1e-12
    atol: float = 1e-12
    max_steps: int = 20_000
    symmetry: tuple[Symmetry, ...] = ()
    split: float = 1.0

    @classmethod
    def of(cls, problem: RodProblem, scales: Scales | None = None, segments: int = 8,
           rtol: float = 1e-12) -> Shooting:
        layout = Layout.of(problem, scales)
        nodes, owner = layout.segments(segments)
        return cls(layout, nodes, owner, rtol=rtol, atol=rtol, symmetry=tuple(symmetries(problem)))

    def params(self, v: np.ndarray) -> list[np.ndarray]:
        """The kernel parameters of every section (B3 times ``split``: see ``split_planes``)."""
        out = self.layout.section_params(v)
        if self.split != 1.0:
            for p in out:
                p[3] = p[3] * self.split
        return out

    def split_planes(self) -> Shooting:
        """The same shooting with B3 made SPLIT times stiffer. At a straight, untwisted state
        of an isotropic rod (a state its symmetry leaves in place), the two planes of bending
        decouple and are alike, so every buckling mode is double; the state is an equilibrium
        of the split rod too, whose d3-plane modes are moved far off: there the modes of the d2
        plane, which are those of either plane, are simple (tests that count sign changes see
        them)."""
        return replace(self, split=SPLIT, symmetry=tuple(g for g in self.symmetry if g.kind == "rigid"))

    def splittable(self, x: np.ndarray, v: np.ndarray) -> bool:
        """True at a straight state of a rod symmetric about its axis, isotropic and untwisted,
        with no moment: where ``split_planes`` applies."""
        if not self.symmetry or not any(g.kind in ("conjugate", "spin") for g in self.symmetry):
            return False
        if any(p.curvature[0] != 0.0 for p in self.layout.problem.rod.pieces()):
            return False
        states = self.states(x, v)
        return bool(np.max(np.abs(states[:, 3:6])) <= 1e-9 * max(1.0, float(np.max(np.abs(states[:, 0:3])))))

    @property
    def size(self) -> int:
        return N_START + N_STATE * (len(self.nodes) - 2)

    def flow(self, Z: np.ndarray, P: np.ndarray, k: int) -> np.ndarray:
        """The batch Z (rows, 13) carried over segment k with parameters P (rows, NP)."""
        from valrod.kernels.rod3d import flow

        Z1, _, _, status = flow(np.ascontiguousarray(Z, dtype=np.complex128),
                                np.ascontiguousarray(P, dtype=np.complex128),
                                float(self.nodes[k]), float(self.nodes[k + 1]), -1.0,
                                self.rtol, self.atol, self.max_steps)
        if status != STATUS_OK:
            raise ShootingError(status_message(status))
        return Z1

    def node_state(self, x: np.ndarray, v: np.ndarray, k: int) -> np.ndarray:
        """The state at node k (0: from the start's unknowns)."""
        if k == 0:
            return self.layout.start_state(x[:N_START], v)
        i = N_START + N_STATE * (k - 1)
        return x[i: i + N_STATE]

    def residual(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        F, _, _ = self.linearise(x, v, jacobian=False)
        return F

    def linearise(self, x: np.ndarray, v: np.ndarray, jacobian: bool = True,
                  control: int | None = None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Residual F, Jacobian dF/dx (None unless asked) and dF/dv[control] (None if no control)."""
        n, K = self.size, len(self.nodes) - 1
        F = np.zeros(n)
        J = np.zeros((n, n)) if jacobian else None
        Fc = np.zeros(n) if control is not None else None
        params = self.params(v)
        vc = None
        if control is not None:
            vc = v.astype(complex)
            vc[control] += 1j * STEP
            params_c = self.params(vc)
        for k in range(K):
            y = self.node_state(x, v, k)
            cols = _input_columns(self, x, v, k) if jacobian else []
            rows = [y[None, :].astype(complex)]
            if cols:
                rows.append(y + 1j * STEP * np.array([d for d, _ in cols]))
            if vc is not None:
                rows.append((self.node_state(x, vc, k) if k == 0 else y.astype(complex))[None, :])
            count = 1 + len(cols) + (vc is not None)
            prows = np.repeat(params[self.owner[k]][None, :].astype(complex), count, 0)
            if vc is not None:
                prows[-1] = params_c[self.owner[k]]
            Z1 = self.flow(np.vstack(rows), prows, k)
            _assemble(self, k, x, v, vc, Z1, cols, F, J, Fc)
        for part in (F, J, Fc):
            if part is not None and not np.all(np.isfinite(part)):
                raise ShootingError("the rod state or its derivatives overflowed")
        return F, J, Fc

    def states(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The state at every node (K + 1, 13) (the last from the flow)."""
        out = [self.node_state(x, v, 0)]
        params = self.params(v)
        for k in range(len(self.nodes) - 1):
            y = self.node_state(x, v, k)
            Z1 = self.flow(y[None, :], params[self.owner[k]][None, :], k)
            out.append(Z1[0].real)
        return np.array(out)

    def unknowns(self, states: np.ndarray, v: np.ndarray) -> np.ndarray:
        """x from the node states (the inverse of ``node_state``)."""
        return np.concatenate((start_unknowns(self.layout, states[0]), *states[1:-1]))

    def phase_rows(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """One row per symmetry that moves the state x: the generator's direction in the unknowns
        at x (unit). None at a state the symmetry leaves in place (a straight rod on the axis)."""
        if not self.symmetry:
            return np.zeros((0, self.size))
        states = [self.node_state(x, v, k) for k in range(len(self.nodes) - 1)]
        rows = []
        for g in self.symmetry:
            h = 1e-7
            y0p = states[0] + h * g.of(states[0])
            y0m = states[0] - h * g.of(states[0])
            head = (start_unknowns(self.layout, y0p) - start_unknowns(self.layout, y0m)) / (2 * h)
            row = np.concatenate((head, g.of(np.array(states[1:])).reshape(-1)))
            nrm = np.linalg.norm(row)
            if nrm > FIXED * max(1.0, float(np.linalg.norm(x))):
                rows.append(row / nrm)
        if len(rows) < 2:
            return np.array(rows).reshape(len(rows), self.size)
        # generators that move the state alike (the whole rod turned, or its sections spun, when
        # it is straight) fix one orbit: an orthonormal basis of the rows they span
        _, sv, Vt = np.linalg.svd(np.array(rows), full_matrices=False)
        return Vt[sv > 1e-6 * sv[0]]


def _input_columns(sh: Shooting, x: np.ndarray, v: np.ndarray, k: int) -> list[tuple[np.ndarray, int]]:
    """(direction of the segment's start state, unknown index) for each unknown it depends on."""
    if k == 0:
        if isinstance(sh.layout.problem.start, Clamp):  # the unknowns are n(0), m(0) themselves
            return [(_EYE[j], j) for j in range(N_START)]
        out = []
        for j in range(N_START):
            xc = x[:N_START].astype(complex)
            xc[j] += 1j * STEP
            d = np.imag(sh.layout.start_state(xc, v)) / STEP
            out.append((d, j))
        return out
    base = N_START + N_STATE * (k - 1)
    return [(_EYE[i], base + i) for i in range(N_STATE)]


def _assemble(sh: Shooting, k: int, x: np.ndarray, v: np.ndarray, vc: np.ndarray | None, Z1: np.ndarray,
              cols: list[tuple[np.ndarray, int]], F: np.ndarray, J: np.ndarray | None,
              Fc: np.ndarray | None) -> None:
    """Write segment k's rows of F, J and dF/dcontrol."""
    K = len(sh.nodes) - 1
    y1 = Z1[0].real
    sens = list(np.imag(Z1[1: 1 + len(cols)]) / STEP)
    dctl = np.imag(Z1[-1]) / STEP if vc is not None else None
    if k < K - 1:
        r0 = N_STATE * k
        nxt = N_START + N_STATE * k
        F[r0: r0 + N_STATE] = y1 - x[nxt: nxt + N_STATE]
        if J is not None and cols:
            J[r0: r0 + N_STATE, [j for _, j in cols]] += np.array(sens).T
            J[r0: r0 + N_STATE, nxt: nxt + N_STATE] -= _EYE
        if Fc is not None and dctl is not None:
            Fc[r0: r0 + N_STATE] = dctl
        return
    r0 = N_STATE * (K - 1)
    F[r0:] = np.real(sh.layout.end_residual(y1, v))
    if J is None and Fc is None:
        return
    dE = np.imag(sh.layout.end_residual(y1 + 1j * STEP * _EYE, v)).T / STEP
    if J is not None and cols:
        J[r0:, [j for _, j in cols]] += dE @ np.array(sens).T
    if Fc is not None and dctl is not None and vc is not None:
        direct = np.imag(sh.layout.end_residual(y1.astype(complex), vc)) / STEP
        Fc[r0:] = dE @ dctl + direct


def start_unknowns(layout: Layout, y0: np.ndarray) -> np.ndarray:
    """The start's six unknowns of a state at s = 0 (inverse of ``Layout.start_state``)."""
    st = layout.problem.start
    if isinstance(st, Clamp):
        return np.array(y0[0:6], dtype=float)
    qref = quaternion_of(layout.reference_frame("start"))
    rel = quat_mul(np.concatenate((qref[:1], -qref[1:])), y0[6:10] / np.linalg.norm(y0[6:10]))
    theta = log_quat(rel)
    if isinstance(st, Pin):
        return np.concatenate((y0[0:3], theta))
    return np.concatenate((y0[10:13], theta))


def log_quat(q: np.ndarray) -> np.ndarray:
    """The rotation vector of a unit quaternion (angle in [0, pi])."""
    q = q if q[0] >= 0 else -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return 2.0 * q[1:]
    return 2.0 * math.atan2(s, q[0]) * q[1:] / s


@dataclass
class Solution:
    """Newton's outcome: the unknowns, the residual history (scaled, max norm), the iterations,
    ``converged`` (the last residual <= tol) and why it stopped when not."""

    x: np.ndarray
    residuals: list[float] = field(default_factory=list)
    converged: bool = False
    message: str = ""

    @property
    def residual(self) -> float:
        return self.residuals[-1] if self.residuals else math.inf


def newton(sh: Shooting, x0: np.ndarray, v: np.ndarray, tol: float = TOL, max_iter: int = 40,
           x_ref: np.ndarray | None = None) -> Solution:
    """Damped Newton from x0 at the values v (least squares with the phase rows if symmetric).
    It goes on past tol while the residual still falls by 10x (to the last digits)."""
    x = np.array(x0, dtype=float)
    ref = x.copy() if x_ref is None else x_ref
    out = Solution(x)
    try:
        F = sh.residual(x, v)
    except ShootingError as exc:
        out.message = str(exc)
        return out
    out.residuals.append(_size(F))
    rows = sh.phase_rows(ref, v)
    for _ in range(max_iter):
        if out.residuals[-1] <= tol * 1e-3:
            break
        _, J, _ = sh.linearise(x, v)
        assert J is not None
        dx = _step(J, F, x, ref, rows)
        x_new, F_new = _damped(sh, x, dx, v, out.residuals[-1])
        if x_new is None or F_new is None:
            break
        if out.residuals[-1] <= tol and _size(F_new) > 0.1 * out.residuals[-1]:
            break
        x, F = x_new, F_new
        out.residuals.append(_size(F))
    out.x = x
    out.converged = out.residual <= tol
    if not out.converged:
        out.message = (f"Newton did not converge: residual {out.residual:.3g} after "
                       f"{len(out.residuals) - 1} iterations (tolerance {tol:g})")
    return out


def _size(F: np.ndarray) -> float:
    return float(np.max(np.abs(F))) if np.all(np.isfinite(F)) else math.inf


def _step(J: np.ndarray, F: np.ndarray, x: np.ndarray, ref: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The Newton step: J dx = -F, with the phase rows xi . (x - ref) = 0 (least squares)."""
    if len(rows) == 0:
        try:
            return np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(J, -F, rcond=None)[0]
    A = np.vstack((J, rows))
    b = np.concatenate((-F, -(rows @ (x - ref))))
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _damped(sh: Shooting, x: np.ndarray, dx: np.ndarray, v: np.ndarray,
            size: float) -> tuple[np.ndarray | None, np.ndarray | None]:
    """x + t dx for the first t in 1, 1/2, ... (8 halvings) whose residual is finite and below
    twice the present one (None: none is)."""
    t = 1.0
    for _ in range(9):
        trial = x + t * dx
        try:
            F = sh.residual(trial, v)
        except ShootingError:
            F = None
        if F is not None and _size(F) < max(2.0 * size, 1e-300) and (t == 1.0 or _size(F) < size):
            return trial, F
        t *= 0.5
    return None, None


def natural_guess(sh: Shooting, v: np.ndarray) -> np.ndarray:
    """Unknowns of the rod in its natural shape from the start, with the forces of global
    balance when the end is free (the start Newton is given when no state is)."""
    lay = sh.layout
    p = lay.problem
    x0 = np.zeros(N_START)
    if isinstance(p.start, Clamp | Pin) and isinstance(p.end, Free):
        Fs = lay.scales.force
        ell = lay.get(v, "rod.length") / lay.scales.length
        f = lay.section_params(v)[0][7:10]
        x0[0:3] = lay.get(v, "end.force", 3) / Fs + ell * f
        if isinstance(p.start, Pin):  # free to turn: hang along the load (in tension), not across it
            x0[3:6] = _turn_to(lay.reference_frame("start"), x0[0:3])
    if isinstance(p.start, Free) and isinstance(p.end, Clamp | Pin):
        x0[0:3] = _free_start_position(lay, v)
    return guess_from_start(sh, v, x0)


def guess_from_start(sh: Shooting, v: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The unknowns of the start's unknowns x0 with every node's state integrated from them."""
    lay = sh.layout
    states = [lay.start_state(x0, v)]
    params = lay.section_params(v)
    for k in range(len(sh.nodes) - 2):
        Z1 = sh.flow(states[-1][None, :], params[sh.owner[k]][None, :], k)
        states.append(Z1[0].real)
    return np.concatenate((x0, *states[1:]))


def bent_guesses(sh: Shooting, v: np.ndarray) -> list[np.ndarray]:
    """Starts for a rod held at both ends with slack: compressed along the start's tangent
    (0, pi^2, 4 pi^2 in B / length^2) and bent about d2 or d3 at the start (+-pi, +-2 pi in
    B / length), as start unknowns of a clamp or a pin (empty for other starts)."""
    p = sh.layout.problem
    if not isinstance(p.start, Clamp | Pin) or isinstance(p.end, Free):
        return []
    R0 = rotation(sh.layout.start_state(np.zeros(N_START), v)[6:10])
    out = []
    for push in (math.pi**2, 4 * math.pi**2, 0.0):
        for axis in (2, 1):
            for m in (2 * math.pi, math.pi, -2 * math.pi, -math.pi):
                x0 = np.zeros(N_START)
                x0[0:3] = -push * R0[:, 0]
                if isinstance(p.start, Clamp):
                    x0[3 + axis] = m
                else:
                    x0[3 + 3 - axis] = 0.5 * m  # a pin: lean its frame instead
                out.append(x0)
    return out


def _turn_to(frame: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The body-frame rotation vector that turns the frame's d1 onto ``direction`` (none for a
    zero direction; about the frame's d2 when they are opposite)."""
    size = float(np.linalg.norm(direction))
    if size == 0.0:
        return np.zeros(3)
    d1, d = frame[:, 0], direction / size
    axis = np.cross(d1, d)
    s, c = float(np.linalg.norm(axis)), float(d1 @ d)
    if s < 1e-12:
        return np.zeros(3) if c > 0 else math.pi * np.array([0.0, 1.0, 0.0])
    return frame.T @ (axis / s * math.atan2(s, c))


def _free_start_position(lay: Layout, v: np.ndarray) -> np.ndarray:
    """r(0) of a straight rod ending at the other end's position along its tangent (or along
    the reference frame)."""
    L = lay.scales.length
    ell = lay.get(v, "rod.length") / L
    end = lay.problem.end
    t = np.array(end.tangent) / np.linalg.norm(end.tangent) if isinstance(end, Clamp) else \
        lay.reference_frame("start")[:, 0]
    return np.asarray(lay.get(v, "end.position", 3), dtype=float) / L - ell * t


