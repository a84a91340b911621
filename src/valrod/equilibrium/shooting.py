"""Multiple-shooting discretisation of the VAL elastica boundary-value problem.

Unknowns ``u``: F(0) and M(0) (6 values; q(0) = identity and r(0) = 0 are given), then
the full 13-state at each interior node s_1 < ... < s_{N-1}. Residual: continuity
y(s_j^-) - Y_j at each interior node (13 each) and six end conditions at s = 1
(DESIGN.md section 3)::

    x - 1, y, z, q2, q3, q1 cos(phi/2) - q0 sin(phi/2).

The rotational symmetry about x makes the square Jacobian singular at every solution
(null vector: the symmetry generator; left null vector: the Noether quantity of the
symmetry). The solver borders it with a phase condition and an unfolding parameter
(``valrod.equilibrium.solver``); this module only evaluates the residual and its exact Jacobian.

Every integration over a segment is recorded (``grids``) so that it can be replayed
with the same steps: the Jacobian is then the exact derivative of the discrete
residual, and Newton converges without step-size noise (DESIGN.md section 6).
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from valrod.kernels import compiled as kern
from valrod.kernels.compiled import IntegrationError  # raised here, caught as sh.IntegrationError
from valrod.rod.equations import N_STATE, clamp_state, frame_sensitivity, rhs, symmetry_generator
from valrod.rod.problem import N_END, VAL, Params, Problem  # N_END: end conditions at s = 1

N_CLAMP = 6  # unknowns at s = 0: F(0), M(0)


# Work counters: shooting evaluations and right-hand-side evaluations of the integrator
# (each counts the state and its sensitivities once). The work of one computation is
# counted with ``counting()``, which is per call (a context variable, so threads of one
# worker process that run different tasks count apart): no process-wide total. Studies
# keep theirs in ``Branch.meta["work"]``, sweeps with each result.


@dataclass
class WorkStats:
    """The work of one computation: shooting evaluations and right-hand-side evaluations."""

    evaluations: int = 0
    rhs: int = 0
    parent: WorkStats | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, int]:
        return {"evaluations": self.evaluations, "rhs": self.rhs}


_work: contextvars.ContextVar[WorkStats | None] = contextvars.ContextVar("valrod_work", default=None)


@contextlib.contextmanager
def counting() -> Iterator[WorkStats]:
    """Count the shooting work done inside the block (nested blocks count in each)."""
    stats = WorkStats(parent=_work.get())
    token = _work.set(stats)
    try:
        yield stats
    finally:
        _work.reset(token)


def _count(nfev: int) -> None:
    w = _work.get()
    while w is not None:
        w.evaluations += 1
        w.rhs += nfev
        w = w.parent


def n_unknowns(segments: int) -> int:
    """Length of the unknown vector for ``segments`` shooting segments."""
    return N_CLAMP + N_STATE * (segments - 1)


def uniform_nodes(segments: int) -> np.ndarray:
    """Nodes 0 = s_0 < ... < s_N = 1, equally spaced (a read-only array)."""
    return _nodes(segments)


@functools.lru_cache(maxsize=128)
def _nodes(segments: int) -> np.ndarray:
    nodes = np.linspace(0.0, 1.0, segments + 1)
    nodes.flags.writeable = False
    return nodes


@functools.lru_cache(maxsize=4)
def _seeded(nvar: int) -> np.ndarray:
    """The augmented start z0 of a segment with nvar unit sensitivity columns and a zero
    st column, state left zero (read-only: copied and filled per segment)."""
    ncol = nvar + 1 if nvar else 0
    z0 = np.zeros(N_STATE * (1 + ncol))
    for c in range(nvar):
        z0[N_STATE + N_STATE * c + c] = 1.0
    z0.flags.writeable = False
    return z0


# DOP853's record of steps of an adaptive integration, reused by the evaluations of a
# thread (allocating 400 kB per evaluation cost a page-fault storm)
_step_buffer = threading.local()


def _buffer(size: int) -> np.ndarray:
    buf: np.ndarray | None = getattr(_step_buffer, "array", None)
    if buf is None or buf.size < size:
        buf = np.empty(size)
        _step_buffer.array = buf
    return buf


def segments_for(force_norm: float, st: float, growth_per_segment: float = 3.0) -> int:
    """Number of segments that keeps the growth exp(st*sqrt(|F|)*ds) per segment moderate.

    Under tension the linearised equations grow like exp(sqrt(T) st s) (DESIGN.md
    section 3); single shooting loses all digits when that exceeds ~1e8.
    """
    rate = st * np.sqrt(max(force_norm, 0.0))
    return int(min(64, max(1, np.ceil(rate / growth_per_segment))))


def node_states(u: np.ndarray, segments: int) -> np.ndarray:
    """Start state of each segment, (segments, 13)."""
    Y = np.empty((segments, N_STATE))
    Y[0] = clamp_state(u[0:3], u[3:6])
    if segments > 1:
        Y[1:] = u[N_CLAMP:].reshape(segments - 1, N_STATE)
    return Y



AT_NODE = 1e-12  # an arc length this close above a node is sampled from the node's state


def sample_points(s: np.ndarray | int) -> np.ndarray:
    """The arc lengths of a shape: n equally spaced on [0, 1], or the increasing values given
    in [0, 1] (ValueError otherwise)."""
    s_arr = np.linspace(0.0, 1.0, s) if isinstance(s, int) else np.asarray(s, float)
    if s_arr.ndim != 1 or np.any(np.diff(s_arr) < 0) or s_arr.min() < 0 or s_arr.max() > 1:
        raise ValueError("s must be an increasing array of values in [0, 1]")
    return s_arr


def sample_states(starts: np.ndarray, nodes: np.ndarray, s: np.ndarray, rate: float, alpha: float,
                  integration: Integration, what: str) -> np.ndarray:
    """The rod's states (len(s), 13) at the arc lengths s, each integrated (DOP853, dense
    output) from the node on its left, whose state is ``starts[j]`` at ``nodes[j]``; within
    AT_NODE above a node the node's state one Euler step on (an integration over a few ulps
    underflows the step size). IntegrationError naming ``what`` and the segment if one fails."""
    segments = starts.shape[0]
    out = np.empty((s.size, N_STATE))
    seg = np.clip(np.searchsorted(nodes, s, side="right") - 1, 0, segments - 1)
    for j in np.unique(seg):
        idx = np.nonzero(seg == j)[0]
        ds = s[idx] - nodes[j]
        near = ds <= AT_NODE
        if np.any(near):
            out[idx[near]] = starts[j][None, :] + ds[near, None] * rhs(starts[j], rate, alpha)[None, :]
        idx = idx[~near]
        if idx.size == 0:
            continue
        states, status = kern.sample(starts[j], np.concatenate(([nodes[j]], s[idx])), rate, alpha,
                                     integration.rtol, integration.atol, integration.max_steps)
        if status == kern.STATUS_OK and not np.all(np.isfinite(states)):
            status = kern.STATUS_NOT_FINITE
        if status != kern.STATUS_OK:
            raise IntegrationError(f"{what}: {kern.status_message(status)} on segment {j + 1} of {segments}",
                                   status)
        out[idx] = states[1:]
    return out


def pack(states: np.ndarray) -> np.ndarray:
    """Unknown vector from the start states of the segments (segments, 13)."""
    return np.concatenate((states[0, 0:6], states[1:].ravel()))


def phase_direction(u_ref: np.ndarray,
                    generator: Callable[[np.ndarray], np.ndarray] = symmetry_generator) -> np.ndarray:
    """Unit generator of the symmetry orbit through u_ref (the phase-condition row); the
    symmetry's ``generator`` acts on states (..., 13) (a problem's ``symmetry``; the rotation
    about x by default).

    The condition g.(u - u_ref) = 0 fixes the rotation about x. It is regular for every
    non-straight shape because the interior nodes carry the whole rod, not only the
    clamp moment (which vanishes on tight loops).
    """
    g = np.empty_like(u_ref)
    g[0:6] = generator(np.concatenate((u_ref[0:6], np.zeros(7))))[0:6]
    if u_ref.size > N_CLAMP:
        g[N_CLAMP:] = generator(u_ref[N_CLAMP:].reshape(-1, N_STATE)).ravel()
    norm = np.linalg.norm(g)
    if not np.isfinite(norm):
        raise ValueError("the reference state is not finite: the phase condition is undefined")
    if norm == 0.0:
        raise ValueError("the reference state is straight: the phase condition is undefined")
    return g / norm


@dataclass
class Evaluation:
    """Residual of a shooting system at u, and (optionally) its exact derivatives:
    ``jac_u`` with respect to the unknowns and ``columns[c]`` with respect to each control c."""

    residual: np.ndarray
    ends: np.ndarray  # (segments, 13): state at the end of each segment
    jac_u: np.ndarray | None = None
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    # d(state at s = 1) / d(start of the last segment, rate): (13, 7 or 14), the last column
    # the rate (st for the VAL problem)
    end_sensitivity: np.ndarray | None = None
    grids: list[np.ndarray] = field(default_factory=list)
    nfev: int = 0
    ok: bool = True
    message: str = ""

    def column(self, control: str) -> np.ndarray:
        """d residual / d control (computed with the Jacobian)."""
        try:
            return self.columns[control]
        except KeyError:
            raise ValueError(f"no derivative with respect to {control!r} in this evaluation "
                             f"(it has {', '.join(self.columns) or 'none'})") from None


@dataclass(frozen=True)
class Integration:
    """Integrator settings: DOP853 tolerances and step budget per segment."""

    rtol: float = 1e-10
    atol: float = 1e-12
    max_steps: int = 50_000


def end_residual(y1: np.ndarray, phi: float) -> np.ndarray:
    """The six end conditions of the VAL problem at the sleeve (``problem.VAL``)."""
    return VAL.end_residual(y1, {"phi": phi})


def end_residual_jacobian(y1: np.ndarray, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """d(end_residual)/dy(1), 6x13, and d/dphi, (6,)."""
    B, d = VAL.end_jacobian(y1, {"phi": phi})
    return B, d["phi"]


def is_spurious_end(y1: np.ndarray, phi: float) -> bool:
    """True if q(1) = -(sleeve quaternion): the rotation phi + 2 pi, not phi."""
    return VAL.spurious(y1, {"phi": phi})


@dataclass
class SegmentFlow:
    """One segment integrated: its end state, d(end)/d(start, st) (13 x 14; 13 x 7 with
    only the F and M columns of the start), the step grid and the work."""

    end: np.ndarray
    sensitivity: np.ndarray | None
    grid: np.ndarray
    nfev: int
    status: int


def flow(start: np.ndarray, s0: float, s1: float, st: float, alpha: float, integration: Integration,
         grid: np.ndarray | None = None, jacobian: bool = True, frame: bool = True) -> SegmentFlow:
    """Integrate the rod equations from ``start`` at s0 to s1 (rate st), on ``grid`` if given
    (replayed) or on steps DOP853 chooses (recorded in the result).

    The sensitivities to F and M at the start and to st are integrated; with ``frame`` those
    to the start's q and r follow from the ends (``model.frame_sensitivity``).
    """
    # sensitivities integrated: to F and M at the start and to st (last column)
    nvar = N_CLAMP if jacobian else 0
    ncol = nvar + 1 if jacobian else 0
    z0 = _seeded(nvar).copy()
    z0[:N_STATE] = start
    if grid is not None:
        z1, ng, fe, status = kern.integrate(z0, s0, s1, st, alpha, ncol, integration.rtol,
                                            integration.atol, grid, grid.size,
                                            integration.max_steps, ncol - 1)
        used = grid
    else:
        buf = _buffer(integration.max_steps + 2)
        z1, ng, fe, status = kern.integrate(z0, s0, s1, st, alpha, ncol, integration.rtol,
                                            integration.atol, buf, 0, integration.max_steps,
                                            ncol - 1)
        used = buf[:ng].copy()
    if status == kern.STATUS_OK and not np.all(np.isfinite(z1)):
        status = kern.STATUS_NOT_FINITE
    end = z1[:N_STATE].copy()
    sens = None
    if jacobian and status == kern.STATUS_OK:
        sens = z1[N_STATE:].reshape(ncol, N_STATE).T
        if frame:
            sens = np.concatenate((sens[:, :N_CLAMP], frame_sensitivity(start, end), sens[:, N_CLAMP:]),
                                  axis=1)
    return SegmentFlow(end, sens, used, fe, status)


def evaluate(
    u: np.ndarray,
    st: float,
    phi: float,
    alpha: float,
    segments: int,
    integration: Integration,
    grids: list[np.ndarray] | None = None,
    jacobian: bool = True,
) -> Evaluation:
    """``evaluate_problem`` for the VAL problem at (st, phi)."""
    return evaluate_problem(VAL, u, {"st": st, "phi": phi}, alpha, segments, integration, grids,
                            jacobian)


def evaluate_problem(
    problem: Problem,
    u: np.ndarray,
    params: Params,
    alpha: float,
    segments: int,
    integration: Integration,
    grids: list[np.ndarray] | None = None,
    jacobian: bool = True,
) -> Evaluation:
    """Integrate every segment and assemble the residual (and Jacobian) of ``problem`` at u
    and its controls ``params``.

    With ``grids`` the recorded steps are replayed; without, DOP853 chooses them and the
    new grids are returned in the evaluation.
    """
    nodes = uniform_nodes(segments)
    starts = node_states(u, segments)
    n = n_unknowns(segments)
    ends = np.empty((segments, N_STATE))
    V: list[np.ndarray] = []
    new_grids: list[np.ndarray] = []
    nfev = 0
    rate = problem.rate(params)
    for j in range(segments):
        seg = flow(starts[j], nodes[j], nodes[j + 1], rate, alpha, integration,
                   None if grids is None else grids[j], jacobian, frame=j > 0)
        new_grids.append(seg.grid)
        nfev += seg.nfev
        if seg.status != kern.STATUS_OK:
            reason = kern.status_message(seg.status)
            return Evaluation(
                residual=np.full(n, np.nan), ends=ends, grids=new_grids, nfev=nfev,
                ok=False, message=f"{reason} on segment {j + 1} of {segments}",
            )
        ends[j] = seg.end
        if jacobian:
            assert seg.sensitivity is not None
            V.append(seg.sensitivity)

    _count(nfev)
    residual = np.empty(n)
    for j in range(segments - 1):
        residual[N_STATE * j : N_STATE * (j + 1)] = ends[j] - starts[j + 1]
    residual[n - N_END :] = problem.end_residual(ends[-1], params)
    ev = Evaluation(residual=residual, ends=ends, grids=new_grids, nfev=nfev)
    if not jacobian:
        return ev

    J = np.zeros((n, n))
    J_rate = np.zeros(n)
    B, d_end = problem.end_jacobian(ends[-1], params)
    for j in range(segments):
        cols = slice(0, N_CLAMP) if j == 0 else slice(N_CLAMP + N_STATE * (j - 1), N_CLAMP + N_STATE * j)
        dstart = V[j][:, :-1]
        if j < segments - 1:
            rows = slice(N_STATE * j, N_STATE * (j + 1))
            J[rows, cols] = dstart
            next_cols = slice(N_CLAMP + N_STATE * j, N_CLAMP + N_STATE * (j + 1))
            J[rows, next_cols] -= np.eye(N_STATE)
            J_rate[rows] = V[j][:, -1]
        else:
            rows = slice(n - N_END, n)
            J[rows, cols] = B @ dstart
            J_rate[rows] = B @ V[j][:, -1]
    # Planar states give subnormal entries that slow LAPACK down by orders of magnitude.
    for arr in (J, J_rate):
        arr[np.abs(arr) < 1e-200] = 0.0
    columns: dict[str, np.ndarray] = {}
    for c in problem.control_names:
        k = problem.rate_derivative.get(c, 0.0)
        col = J_rate if k == 1.0 else k * J_rate
        if c in d_end:
            col = col.copy() if k == 1.0 else col
            col[n - N_END :] += d_end[c]
        columns[c] = col
    ev.jac_u, ev.columns = J, columns
    ev.end_sensitivity = V[-1]
    return ev


def residual_weights(u: np.ndarray, segments: int) -> np.ndarray:
    """Weights of the residual rows in ``scaled_norm``: continuity rows of F and M divided
    by 1 + max(|F|, |M|) at their node, all other rows 1."""
    wts = np.ones(u.size)
    if segments > 1:
        # the interior node states follow the clamp unknowns, N_STATE each (node_states)
        Y = u[N_CLAMP : N_CLAMP + N_STATE * (segments - 1)].reshape(segments - 1, N_STATE)
        rows = wts[: N_STATE * (segments - 1)].reshape(segments - 1, N_STATE)
        rows[:, 0:6] = (1.0 / (1.0 + np.max(np.abs(Y[:, 0:6]), axis=1)))[:, None]
    return wts


def scaled_norm(residual: np.ndarray, u: np.ndarray, segments: int) -> float:
    """Max-norm of the residual, continuity rows of F and M relative to 1 + |F|, |M|.

    End conditions (positions and quaternion components) are O(1) quantities and are
    not scaled.
    """
    if not residual.size:
        return 0.0
    return float(np.max(np.abs(residual) * residual_weights(u, segments)))


# A step grid chosen by DOP853 for one trajectory serves any trajectory within this
# relative distance of it (its local error estimates change by about as much).
GRID_REUSE = 1e-2


@dataclass(frozen=True)
class Shooting:
    """The multiple-shooting system of ``problem`` for a free rod (alpha = EI/GJ) on
    ``segments`` equal segments: what ``solver.solve_system`` iterates on."""

    problem: Problem
    alpha: float
    segments: int
    integration: Integration

    def evaluate(self, x: np.ndarray, params: Params, grids: list[np.ndarray] | None,
                 jacobian: bool = True) -> Evaluation:
        return evaluate_problem(self.problem, x, params, self.alpha, self.segments,
                                self.integration, grids, jacobian)

    def scaled_norm(self, residual: np.ndarray, x: np.ndarray) -> float:
        return scaled_norm(residual, x, self.segments)

    def residual_weights(self, x: np.ndarray) -> np.ndarray:
        return residual_weights(x, self.segments)

    def spurious(self, ev: Evaluation, params: Params) -> bool:
        return self.problem.spurious(ev.ends[-1], params)

    def inadmissible(self, params: Params) -> str | None:
        return self.problem.inadmissible(params)

    def moved(self, x: np.ndarray, x_grid: np.ndarray) -> bool:
        """A step grid chosen by DOP853 for one trajectory serves any within 1% of it (its
        local error estimates change by about as much)."""
        return float(np.max(np.abs(x - x_grid))) > GRID_REUSE * (1.0 + float(np.max(np.abs(x))))


def remesh(u: np.ndarray, st: float, alpha: float, old: int, new: int,
           integration: Integration) -> np.ndarray:
    """Unknowns on ``new`` equal segments from a solution on ``old`` segments.

    Each new node state is integrated from the nearest old node on its left, so the
    growth of errors under tension stays bounded by one old segment. IntegrationError if
    one of those integrations fails (non-finite unknowns, overflow, step budget).
    """
    if new == old:
        return u.copy()
    old_nodes = uniform_nodes(old)
    starts = node_states(u, old)
    new_nodes = uniform_nodes(new)
    out = np.empty((new, N_STATE))
    out[0] = starts[0]
    for k in range(1, new):
        s = new_nodes[k]
        j = int(np.searchsorted(old_nodes, s, side="right") - 1)
        j = min(max(j, 0), old - 1)
        if abs(old_nodes[j] - s) < 1e-15:
            out[k] = starts[j]
            continue
        states, status = kern.sample(
            starts[j], np.array([old_nodes[j], s]), st, alpha, integration.rtol,
            integration.atol, integration.max_steps,
        )
        if status == kern.STATUS_OK and not np.all(np.isfinite(states[-1])):
            status = kern.STATUS_NOT_FINITE
        if status != kern.STATUS_OK:
            raise IntegrationError(
                f"cannot move the solution from {old} to {new} segments: "
                f"{kern.status_message(status)} (from s = {old_nodes[j]:.6g} to {s:.6g})", status)
        out[k] = states[-1]
    return pack(out)
