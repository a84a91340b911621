"""Equilibria with one frictionless point contact, continued past first contact.

Past its first self-contact (``valrod.geometry.contact``) a rod of radius r presses on itself at
two arc lengths s1 < s2: an equal and opposite force of size f >= 0 along the unit chord
n = (r(s2) - r(s1)) / |r(s2) - r(s1)| pushes the two points apart. The contact is
frictionless and acts on the chord, through both centreline points, so the moment is
continuous and the internal force (exerted on [0, s] by the rest of the rod) jumps::

    n(s1+) = n(s1-) + f n,    n(s2+) = n(s2-) - f n    (F = R^T n in the body frame).

The tubes touch where the chord has length 2r and is normal to the rod at both ends::

    |r(s2) - r(s1)| = 2 r,    (r(s2) - r(s1)) . d1(s1) = 0,    (r(s2) - r(s1)) . d1(s2) = 0.

Unknowns: the multiple-shooting unknowns of ``valrod.equilibrium.shooting`` on a mesh whose nodes
include s1 and s2 (pieces [0, s1], [s1, s2], [s2, 1], each of equal segments; the node
states at s1 and s2 are those just after the jump), then (s1, s2, f). The conditions are
continuity at every node (with the jumps), the six sleeve conditions and the three
contact conditions: a square system with the same rotational symmetry about x as the free
rod, bordered the same way (phase condition, unfolding parameter). Each segment is
integrated over a unit interval at the rate st times its length, so that the step grid
replays while s1 and s2 move.

Scaled as everywhere: lengths by the span L, forces by EI/L^2 (f too), s in [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valrod import interrupts
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.loads import energy_density, strain_energy  # strain_energy: U of a contact state too
from valrod.equilibrium.solver import (
    Bordering,
    Equilibrium,
    Factored,
    NewtonResult,
    Shape,
    SolverOptions,
    Status,
    solve_system,
)
from valrod.kernels import compiled as kern
from valrod.paths.locate import illinois
from valrod.rod.equations import N_STATE, rhs
from valrod.rod.problem import VAL

__all__ = ["Mesh", "ContactState", "ContactPoint", "ContactPath", "onset_state", "solve_contact",
           "follow_contact", "strain_energy", "second_contact_gap", "END_MARGIN"]

N_CONTACT = 3  # s1, s2, f
# A contact point closer to the clamp or the sleeve than this (fraction of the rod) has
# reached an end: the path stops there (the rod would touch the clamp or the sleeve)
END_MARGIN = 1e-3
_COMPLEX_STEP = 1e-30
_AT_NODE = 1e-12  # an arc length this close above a node is sampled from the node's state


@dataclass(frozen=True)
class Mesh:
    """Shooting segments on [0, s1], [s1, s2] and [s2, 1]."""

    pieces: tuple[int, int, int]

    @property
    def segments(self) -> int:
        return sum(self.pieces)

    @property
    def contact_nodes(self) -> tuple[int, int]:
        """Indices of the nodes at s1 and s2."""
        k1, k2, _ = self.pieces
        return k1, k1 + k2

    @property
    def size(self) -> int:
        """Number of unknowns: the shooting unknowns, then s1, s2, f."""
        return sh.n_unknowns(self.segments) + N_CONTACT

    def nodes(self, s1: float, s2: float) -> np.ndarray:
        k1, k2, k3 = self.pieces
        return np.concatenate((np.linspace(0.0, s1, k1 + 1)[:-1], np.linspace(s1, s2, k2 + 1)[:-1],
                               np.linspace(s2, 1.0, k3 + 1)))

    def length_derivatives(self) -> np.ndarray:
        """(segments, 2): d(segment length)/d s1 and d/d s2."""
        k1, k2, k3 = self.pieces
        return np.array([(1.0 / k1, 0.0)] * k1 + [(-1.0 / k2, 1.0 / k2)] * k2 + [(0.0, -1.0 / k3)] * k3)

    @classmethod
    def around(cls, segments: int, s1: float, s2: float) -> Mesh:
        """About ``segments`` segments (at least one a piece), shared by length."""
        n = max(segments, 3)
        parts = (s1, s2 - s1, 1.0 - s2)
        return cls(tuple(max(1, round(n * p)) for p in parts))  # type: ignore[arg-type]


def _columns(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3): row k is R(q) e_k, the body axis d_k in space (q a unit quaternion)."""
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)],
        [2 * (q1 * q2 - q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 + q0 * q1)],
        [2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _terms(v: np.ndarray, radius: float) -> np.ndarray:
    """(..., 9): the force jumps at s1 and s2 (body frame) and the three contact conditions,
    from v = (q(s1), r(s1), q(s2), r(s2), f) (..., 15). Analytic, so that a complex step
    differentiates it to rounding."""
    q1, r1, q2, r2, f = v[..., 0:4], v[..., 4:7], v[..., 7:11], v[..., 11:14], v[..., 14]
    d = r2 - r1
    length = np.sqrt(np.sum(d * d, axis=-1))
    n = d / length[..., None]
    C1, C2 = _columns(q1), _columns(q2)
    jump1 = f[..., None] * np.einsum("...kj,...j->...k", C1, n)
    jump2 = -f[..., None] * np.einsum("...kj,...j->...k", C2, n)
    cond = np.stack((length - 2.0 * radius, np.sum(d * C1[..., 0, :], axis=-1),
                     np.sum(d * C2[..., 0, :], axis=-1)), axis=-1)
    return np.concatenate((jump1, jump2, cond), axis=-1)


def _terms_jacobian(v: np.ndarray, radius: float) -> np.ndarray:
    """d _terms / d v, 9 x 15, by complex steps (exact to rounding)."""
    z = np.tile(v.astype(complex), (v.size, 1))
    z[np.arange(v.size), np.arange(v.size)] += 1j * _COMPLEX_STEP
    return np.asarray(_terms(z, radius).imag.T / _COMPLEX_STEP)


def _node_cols(j: int) -> slice:
    return slice(0, sh.N_CLAMP) if j == 0 else slice(sh.N_CLAMP + N_STATE * (j - 1), sh.N_CLAMP + N_STATE * j)


def _contact_vector(starts: np.ndarray, mesh: Mesh, f: float) -> np.ndarray:
    c1, c2 = mesh.contact_nodes
    return np.concatenate((starts[c1, 6:10], starts[c1, 10:13], starts[c2, 6:10], starts[c2, 10:13], [f]))


def evaluate(x: np.ndarray, st: float, phi: float, alpha: float, radius: float, mesh: Mesh,
             integration: sh.Integration, grids: list[np.ndarray] | None = None,
             jacobian: bool = True) -> sh.Evaluation:
    """Integrate every segment and assemble the residual (and Jacobian) of the contact
    system at x (module docstring)."""
    N = mesh.segments
    nu = sh.n_unknowns(N)
    n = mesh.size
    ends = np.empty((N, N_STATE))
    s1, s2, f = (float(v) for v in x[nu:])
    if not (0.0 < s1 < s2 < 1.0) or not np.all(np.isfinite(x)):
        return sh.Evaluation(np.full(n, np.nan), ends, ok=False,
                                 message=f"the contact points left the rod (s1 = {s1:g}, s2 = {s2:g})")
    nodes = mesh.nodes(s1, s2)
    ell = np.diff(nodes)
    starts = sh.node_states(x[:nu], N)
    V: list[np.ndarray] = []
    new_grids: list[np.ndarray] = []
    nfev = 0
    for j in range(N):
        seg = sh.flow(starts[j], 0.0, 1.0, st * ell[j], alpha, integration,
                      None if grids is None else grids[j], jacobian, frame=j > 0)
        new_grids.append(seg.grid)
        nfev += seg.nfev
        if seg.status != kern.STATUS_OK:
            return sh.Evaluation(np.full(n, np.nan), ends, grids=new_grids, nfev=nfev, ok=False,
                                     message=f"{kern.status_message(seg.status)} on segment {j + 1} of {N}")
        ends[j] = seg.end
        if jacobian:
            assert seg.sensitivity is not None
            V.append(seg.sensitivity)
    sh._count(nfev)
    c1, c2 = mesh.contact_nodes
    v = _contact_vector(starts, mesh, f)
    terms = _terms(v, radius)
    residual = np.empty(n)
    for j in range(N - 1):
        residual[N_STATE * j: N_STATE * (j + 1)] = ends[j] - starts[j + 1]
    residual[N_STATE * (c1 - 1): N_STATE * (c1 - 1) + 3] += terms[0:3]
    residual[N_STATE * (c2 - 1): N_STATE * (c2 - 1) + 3] += terms[3:6]
    residual[nu - sh.N_END: nu] = sh.end_residual(ends[-1], phi)
    residual[nu:] = terms[6:9]
    ev = sh.Evaluation(residual, ends, grids=new_grids, nfev=nfev)
    if not jacobian:
        return ev
    J = np.zeros((n, n))
    Jst = np.zeros(n)
    Jphi = np.zeros(n)
    B, dphi = sh.end_residual_jacobian(ends[-1], phi)
    dl = mesh.length_derivatives()
    for j in range(N):
        dstart, drate = V[j][:, :-1], V[j][:, -1]
        d_s = st * np.outer(drate, dl[j])  # d end / d (s1, s2): the rate is st * length
        d_st = ell[j] * drate
        if j < N - 1:
            rows = slice(N_STATE * j, N_STATE * (j + 1))
            J[rows, _node_cols(j)] = dstart
            J[rows, _node_cols(j + 1)] -= np.eye(N_STATE)
            J[rows, nu: nu + 2] = d_s
            Jst[rows] = d_st
        else:
            rows = slice(nu - sh.N_END, nu)
            J[rows, _node_cols(j)] = B @ dstart
            J[rows, nu: nu + 2] = B @ d_s
            Jst[rows] = B @ d_st
    Jphi[nu - sh.N_END: nu] = dphi
    D = _terms_jacobian(v, radius)
    c1q, c2q = _node_cols(c1).start, _node_cols(c2).start
    # the contact terms' variables: q and r at the node of s1, at the node of s2, and f
    var_cols = np.array([*range(c1q + 6, c1q + 13), *range(c2q + 6, c2q + 13), nu + 2])
    for first, block in ((N_STATE * (c1 - 1), D[0:3]), (N_STATE * (c2 - 1), D[3:6]), (nu, D[6:9])):
        J[np.ix_(np.arange(first, first + 3), var_cols)] += block
    for arr in (J, Jst):  # subnormals from planar states slow LAPACK down (shooting.evaluate)
        arr[np.abs(arr) < 1e-200] = 0.0
    ev.jac_u, ev.columns = J, {"st": Jst, "phi": Jphi}
    return ev


def _phase_row(x: np.ndarray, mesh: Mesh) -> np.ndarray:
    """The symmetry generator through x (unit; s1, s2, f are invariant)."""
    nu = sh.n_unknowns(mesh.segments)
    g = np.zeros(x.size)
    g[:nu] = sh.phase_direction(x[:nu])
    return g


def _scaled_norm(res: np.ndarray, x: np.ndarray, mesh: Mesh) -> float:
    nu = sh.n_unknowns(mesh.segments)
    return max(sh.scaled_norm(res[:nu], x[:nu], mesh.segments), float(np.max(np.abs(res[nu:]))))


@dataclass
class ContactState:
    """One equilibrium with a point contact (or the record of a failed attempt).

    st, phi, alpha, Q, T as for ``Equilibrium`` (T = F1 at the sleeve), P = F1(1) + W(1) the
    pull conjugate to st (``valrod.equilibrium.loads``); radius: the rod's
    radius r (units of L); s1 < s2: the arc lengths in contact; f: the contact force
    (EI/L^2); ``unknowns`` the shooting unknowns on ``mesh`` followed by s1, s2, f.
    """

    st: float
    phi: float
    alpha: float
    radius: float
    mesh: Mesh
    unknowns: np.ndarray
    status: Status
    message: str
    residual: float
    unfolding: float
    iterations: int
    T: float = math.nan
    P: float = math.nan
    nfev: int = 0
    options: SolverOptions = field(default_factory=SolverOptions)
    chord: dict[str, float] = field(default_factory=dict)
    _elsewhere: Any = field(default=None, repr=False, compare=False)  # thickness away from the contact

    @property
    def segments(self) -> int:
        return self.mesh.segments

    @property
    def s1(self) -> float:
        return float(self.unknowns[-3])

    @property
    def s2(self) -> float:
        return float(self.unknowns[-2])

    @property
    def f(self) -> float:
        return float(self.unknowns[-1])

    @property
    def Q(self) -> float:
        return float(self.unknowns[3])

    @property
    def success(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def nodes(self) -> np.ndarray:
        return self.mesh.nodes(self.s1, self.s2)

    def node_states(self) -> np.ndarray:
        return sh.node_states(self.unknowns[: sh.n_unknowns(self.segments)], self.segments)

    def __repr__(self) -> str:
        return (f"ContactState(st={self.st:g}, phi={self.phi:g}, radius={self.radius:g}, s1={self.s1:.6g}, "
                f"s2={self.s2:.6g}, f={self.f:.6g}, Q={self.Q:.10g}, status={self.status.name}, "
                f"residual={self.residual:.1e})")

    def shape(self, s: np.ndarray | int = 201) -> Shape:
        """The rod state at arc lengths s (or n equally spaced), each integrated from the
        node on its left; at s1 and s2 the state just after the force jump."""
        s_arr = np.linspace(0.0, 1.0, s) if isinstance(s, int) else np.asarray(s, float)
        if s_arr.ndim != 1 or np.any(np.diff(s_arr) < 0) or s_arr.min() < 0 or s_arr.max() > 1:
            raise ValueError("s must be an increasing array of values in [0, 1]")
        nodes = self.nodes
        starts = self.node_states()
        out = np.empty((s_arr.size, N_STATE))
        seg = np.clip(np.searchsorted(nodes, s_arr, side="right") - 1, 0, self.segments - 1)
        for j in np.unique(seg):
            idx = np.nonzero(seg == j)[0]
            # within rounding of the node: its state, one Euler step on (an integration over
            # a few ulps underflows the step size)
            ds = s_arr[idx] - nodes[j]
            at_node = ds <= _AT_NODE
            if np.any(at_node):
                dy = rhs(starts[j], self.st, self.alpha)
                out[idx[at_node]] = starts[j][None, :] + ds[at_node, None] * dy[None, :]
            idx = idx[~at_node]
            if idx.size == 0:
                continue
            pts = np.concatenate(([nodes[j]], s_arr[idx]))
            states, status = kern.sample(starts[j], pts, self.st, self.alpha, self.options.rtol,
                                         self.options.atol, self.options.max_steps)
            if status != kern.STATUS_OK or not np.all(np.isfinite(states)):
                raise sh.IntegrationError(f"cannot compute the shape of {self!r}: "
                                          f"{kern.status_message(status)} on segment {j + 1}", status)
            out[idx] = states[1:]
        return Shape(s_arr, out)

    def to_dict(self) -> dict[str, Any]:
        return {"st": self.st, "phi": self.phi, "alpha": self.alpha, "Q": self.Q, "T": self.T,
                "radius": self.radius, "s1": self.s1, "s2": self.s2, "f_contact": self.f,
                "residual": self.residual, "converged": self.converged, "status": self.status.name.lower(),
                "message": self.message, "unfolding": self.unfolding, "iterations": self.iterations,
                "pieces": list(self.mesh.pieces), **self.chord}


def chord_facts(state: ContactState) -> dict[str, float]:
    """The contact's geometry: chord length minus 2r and the chord's cosines with the two
    tangents (all zero at a contact), and the contact point (the chord's midpoint)."""
    y = state.shape(np.array([state.s1, state.s2])).states
    d = y[1, 10:13] - y[0, 10:13]
    length = float(np.linalg.norm(d))
    t = _columns(y[:, 6:10] / np.linalg.norm(y[:, 6:10], axis=1)[:, None])[:, 0, :]
    mid = 0.5 * (y[0, 10:13] + y[1, 10:13])
    return {"chord_error": length - 2.0 * state.radius, "cos1": float(d @ t[0]) / length,
            "cos2": float(d @ t[1]) / length, "x": float(mid[0]), "y": float(mid[1]), "z": float(mid[2])}


# ------------------------------------------------------------------ Newton
@dataclass(frozen=True)
class ContactSystem:
    """The contact system (module docstring) on ``mesh`` for a rod of radius ``radius``
    (alpha = EI/GJ): what ``solver.solve_system`` iterates on, controls st and phi."""

    alpha: float
    radius: float
    mesh: Mesh
    integration: sh.Integration

    @property
    def segments(self) -> int:
        return self.mesh.segments

    def evaluate(self, x: np.ndarray, params: Mapping[str, float], grids: list[np.ndarray] | None,
                 jacobian: bool = True) -> sh.Evaluation:
        return evaluate(x, params["st"], params["phi"], self.alpha, self.radius, self.mesh,
                        self.integration, grids, jacobian)

    def scaled_norm(self, residual: np.ndarray, x: np.ndarray) -> float:
        return _scaled_norm(residual, x, self.mesh)

    def residual_weights(self, x: np.ndarray) -> np.ndarray:
        nu = sh.n_unknowns(self.mesh.segments)
        return np.concatenate((sh.residual_weights(x[:nu], self.mesh.segments), np.ones(x.size - nu)))

    def spurious(self, ev: sh.Evaluation, params: Mapping[str, float]) -> bool:
        return VAL.spurious(ev.ends[-1], params)

    def inadmissible(self, params: Mapping[str, float]) -> str | None:
        return VAL.inadmissible(params)

    def moved(self, x: np.ndarray, x_grid: np.ndarray) -> bool:
        """Any move: s1 and s2 set every segment's rate, so a grid replayed after they moved
        is not the integration of the solution's own segments (checked again, fresh)."""
        return not np.array_equal(x, x_grid)


def _newton(x0: np.ndarray, params: dict[str, float], alpha: float, radius: float, mesh: Mesh,
            b: Bordering, options: SolverOptions) -> NewtonResult:
    return solve_system(ContactSystem(alpha, radius, mesh, options.integration), x0, params, b, options)


def _state(res: NewtonResult, alpha: float, radius: float, mesh: Mesh,
           options: SolverOptions) -> ContactState:
    end = res.ends[-1] if res.ends is not None else np.full(N_STATE, np.nan)
    return ContactState(st=res.params["st"], phi=res.params["phi"], alpha=alpha, radius=radius, mesh=mesh,
                        unknowns=res.u.copy(), status=res.status, message=res.message, residual=res.residual,
                        unfolding=res.unfolding, iterations=res.iterations, T=float(end[0]),
                        P=float(end[0]) + energy_density(end, alpha), nfev=res.nfev, options=options)


def _unfolding_direction(J: np.ndarray | None) -> np.ndarray:
    """The left singular vector of the smallest singular value of the square Jacobian J
    (the symmetry's left null direction)."""
    assert J is not None
    U, _, _ = np.linalg.svd(J)
    return np.asarray(U[:, -1])


def onset_state(eq: Equilibrium, radius: float, s1: float, s2: float,
                options: SolverOptions | None = None) -> ContactState:
    """The free equilibrium ``eq`` at first contact as a contact state with f = 0, on a
    mesh with nodes at its closest pair (s1, s2), polished by Newton."""
    opts = options or eq.options
    mesh = Mesh.around(eq.segments, s1, s2)
    states = eq.shape(mesh.nodes(s1, s2)[:-1]).states
    x0 = np.concatenate((sh.pack(states), [s1, s2, 0.0]))
    return solve_contact(x0, eq.st, eq.phi, eq.alpha, radius, mesh, opts)


def solve_contact(x0: np.ndarray, st: float, phi: float, alpha: float, radius: float, mesh: Mesh,
                  options: SolverOptions | None = None) -> ContactState:
    """The contact equilibrium at (st, phi) from the guess x0 (unknowns on ``mesh``)."""
    opts = options or SolverOptions()
    ev = evaluate(x0, st, phi, alpha, radius, mesh, opts.integration)
    if not ev.ok:
        return ContactState(st, phi, alpha, radius, mesh, x0.copy(), Status.INTEGRATION_FAILED, ev.message,
                            math.inf, math.nan, 0, options=opts)
    b = Bordering(u_ref=x0.copy(), g=_phase_row(x0, mesh), w=_unfolding_direction(ev.jac_u))
    res = _newton(x0, {"st": st, "phi": phi}, alpha, radius, mesh, b, opts)
    out = _state(res, alpha, radius, mesh, opts)
    if out.converged:
        out.chord = chord_facts(out)
    return out


def thickness_elsewhere(state: ContactState) -> Any:
    """``contact.Thickness`` of the rod away from its contact pair (computed once a state)."""
    from valrod.geometry.contact import thickness

    if state._elsewhere is None:
        state._elsewhere = thickness(state, exclude=(state.s1, state.s2))
    return state._elsewhere


def state_thickness(state: ContactState) -> float:
    """The thickness of a contact state: half its chord (r, to the solver's tolerance) or the
    thickness away from the contact, whichever is smaller."""
    y = state.shape(np.array([state.s1, state.s2])).states
    return min(0.5 * float(np.linalg.norm(y[1, 10:13] - y[0, 10:13])), thickness_elsewhere(state).value)


def second_contact_gap(state: ContactState) -> float:
    """Thickness of the rod away from its contact pair, minus r: it falls to 0 where the
    rod touches itself a second time (or folds over itself at its sharpest bend)."""
    return float(thickness_elsewhere(state).value) - state.radius


def contact_stiffness(state: ContactState) -> float:
    """Smallest eigenvalue of the Hessian of |r(s1) - r(s2)|^2 / 2 in (s1, s2) at the
    contact, per unit of rod length squared: positive while the contact pair is the
    closest pair around it. Where it falls to 0 the contact spreads: beside it the tubes
    come closer than 2r, and the rod touches itself at two points."""
    from valrod.geometry.contact import _frames

    y = state.shape(np.array([state.s1, state.s2])).states
    d, dd = _frames(y)
    c = y[0, 10:13] - y[1, 10:13]
    H = np.array([[d[0] @ d[0] + c @ dd[0], -(d[0] @ d[1])],
                  [-(d[0] @ d[1]), d[1] @ d[1] - c @ dd[1]]])
    return float(np.linalg.eigvalsh(H)[0])


# ------------------------------------------------------------------ continuation
@dataclass
class ContactPoint:
    """One point of a contact path: the state, its unit tangent (x, lam), bookkeeping."""

    state: ContactState
    tangent_x: np.ndarray
    tangent_lam: float
    arclength: float
    step_size: float
    w: np.ndarray
    special: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    parameter: str = "phi"

    @property
    def eq(self) -> ContactState:
        """The state (the name a free path's point gives it)."""
        return self.state

    @property
    def lam(self) -> float:
        return float(getattr(self.state, self.parameter))

    @property
    def dQ(self) -> float:
        return float(self.tangent_x[3])


@dataclass
class ContactPath:
    """A contact path from its start: points, why it stopped, and the Morse index of the
    start (phi and st imposed; None if not known), from which ``stability_along`` gives
    every point's."""

    points: list[ContactPoint]
    stop_kind: str
    stop_message: str
    start_index: int | None


def _tangent(ev: sh.Evaluation, b: Bordering, free: str, t_old: np.ndarray | None) -> np.ndarray:
    """Unit tangent (x, lam) of the solution curve: the null vector of [J w J_lam; g 0 0],
    oriented along t_old (or as SVD gives it)."""
    assert ev.jac_u is not None
    n = ev.jac_u.shape[0]
    A = np.zeros((n + 1, n + 2))
    A[:n, :n] = ev.jac_u
    A[:n, n] = ev.column(free)
    A[:n, n + 1] = b.w
    A[n, :n] = b.g
    _, _, Vt = np.linalg.svd(A)
    v = Vt[-1]
    t = np.concatenate((v[:n], [v[n]]))
    t /= np.linalg.norm(t)
    if t_old is not None and float(t @ t_old) < 0:
        t = -t
    return t


def onset_index(free_index: int | None, compliance: float) -> int | None:
    """Morse index of the contact state at its onset: the free index k restricted to
    variations that keep the gap (Haynsworth's inertia for one linear constraint a):
    k - 1 if a.H^{-1}.a < 0 (pushing the points apart would bring them together), else k.
    ``compliance`` is that a.H^{-1}.a: d(gap)/d(force pushing the points apart)."""
    if free_index is None or not math.isfinite(compliance) or compliance == 0.0:
        return None
    return free_index - 1 if compliance < 0.0 else free_index


def gap_compliance(state: ContactState) -> float:
    """d(gap)/df at s1, s2 fixed, with the chord unconstrained: the response of the free
    rod (phi, st imposed) to a unit pair of forces that push the contact points apart."""
    opts = state.options
    ev = evaluate(state.unknowns, state.st, state.phi, state.alpha, state.radius, state.mesh,
                  opts.integration)
    assert ev.jac_u is not None
    J = ev.jac_u
    nu = sh.n_unknowns(state.segments)
    # the free rows and the shooting unknowns, bordered by the symmetry as in a free solve
    A = np.zeros((nu + 1, nu + 1))
    A[:nu, :nu] = J[:nu, :nu]
    A[:nu, nu] = _unfolding_direction(J[:nu, :nu])
    A[nu, :nu] = _phase_row(state.unknowns, state.mesh)[:nu]
    rhs = np.zeros(nu + 1)
    rhs[:nu] = -J[:nu, nu + 2]
    du = Factored.of(A).solve(rhs)[:nu]
    return float(J[nu, :nu] @ du + J[nu, nu + 2])


@dataclass(frozen=True)
class ContactOptions:
    """Settings of a contact path: step sizes (unit-tangent arclength over the unknowns
    and the parameter), the largest turn of the tangent per step, the parameter bounds
    and the point budget."""

    initial_step: float = 0.05
    min_step: float = 1e-6
    max_step: float = 2.0
    max_turn: float = 0.3
    bounds: tuple[float, float] = (-math.inf, math.inf)
    max_points: int = 2000
    second_contact: bool = True


def follow_contact(start: ContactState, start_index: int | None = None, options: ContactOptions | None = None,
                   parameter: str = "phi", direction: int = 1,
                   progress: Callable[[ContactPoint], None] | None = None) -> ContactPath:
    """Continue the contact equilibria from ``start`` (an onset, f = 0, or any contact
    state), leaving it with f growing (``direction`` 1) or falling (-1). ``start_index``
    is the start's Morse index (``onset_index`` at an onset).

    Stops, each at a located point: ``contact_lost`` (f back to 0: the rod leaves itself
    and rejoins the free path), ``second_contact`` (the rod touches itself elsewhere),
    ``bend_radius`` (elsewhere its bend radius falls to r: the tube folds over itself),
    ``contact_spreads`` (the contact pair stops being the closest pair around it:
    ``contact_stiffness``),
    ``contact_at_end`` (a contact point within END_MARGIN of the clamp or the sleeve),
    ``endpoint`` (a bound of the parameter); or unlocated: the point budget, a step below
    min_step, an interrupt. Folds of the parameter and extrema of Q are located special
    points (``fold``, ``Q_max``, ``Q_min``).
    """
    if not start.converged:
        raise ValueError(f"a contact path needs a converged contact state, got {start!r}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be 1 or -1, got {direction!r}")
    o = options or ContactOptions()
    opts = start.options
    mesh, alpha, radius = start.mesh, start.alpha, start.radius
    ev = evaluate(start.unknowns, start.st, start.phi, alpha, radius, mesh, opts.integration)
    w = _unfolding_direction(ev.jac_u)
    b = Bordering(u_ref=start.unknowns.copy(), g=_phase_row(start.unknowns, mesh), w=w)
    t = _tangent(ev, b, parameter, None)
    if t[-2] * direction < 0:  # f is the last unknown of x, then lam
        t = -t
    first = ContactPoint(start, t[:-1], float(t[-1]), 0.0, 0.0, w, special="start", parameter=parameter)
    points = [first]
    h = o.initial_step

    def corrected(prev: ContactPoint, hh: float) -> ContactPoint | None:
        st0 = prev.state
        z_x = st0.unknowns + hh * prev.tangent_x
        lam = getattr(st0, parameter) + hh * prev.tangent_lam
        params = {"st": st0.st, "phi": st0.phi, parameter: lam}
        rows = Bordering(u_ref=z_x, g=_phase_row(z_x, mesh), w=prev.w, free=parameter, t_u=prev.tangent_x,
                         t_lam=prev.tangent_lam, u_pred=z_x, lam_pred=lam)
        res = _newton(z_x, params, alpha, radius, mesh, rows, opts)
        if res.status is not Status.CONVERGED:
            return None
        stt = _state(res, alpha, radius, mesh, opts)
        assert res.evaluation is not None
        tt = _tangent(res.evaluation, rows, parameter, np.concatenate((prev.tangent_x, [prev.tangent_lam])))
        return ContactPoint(stt, tt[:-1], float(tt[-1]), prev.arclength + hh, hh,
                            _unfolding_direction(res.evaluation.jac_u), parameter=parameter)

    lo, hi = o.bounds
    quantities = {
        "contact_lost": lambda p: p.state.f,
        "contact_at_end": lambda p: min(p.state.s1, 1.0 - p.state.s2) - END_MARGIN,
        "fold": lambda p: p.tangent_lam,
        "Q_extremum": lambda p: p.dQ,
        "bound_hi": lambda p: hi - getattr(p.state, parameter),
        "bound_lo": lambda p: getattr(p.state, parameter) - lo,
    }
    if o.second_contact:
        quantities["second_contact"] = lambda p: second_contact_gap(p.state)
        quantities["contact_spreads"] = lambda p: contact_stiffness(p.state)
    values = {k: q(first) for k, q in quantities.items()}
    stop_kind = "max_points"
    stop_message = (f"stopped after {o.max_points - 1} points of the contact branch (the point budget, "
                    "max_points)")
    try:
        while len(points) < o.max_points:
            prev = points[-1]
            c = corrected(prev, h)
            if c is not None:
                turn = math.acos(min(1.0, abs(float(np.concatenate((c.tangent_x, [c.tangent_lam]))
                                                  @ np.concatenate((prev.tangent_x, [prev.tangent_lam]))))))
                if turn > o.max_turn:
                    c = None
            if c is None:
                h *= 0.5
                if h < o.min_step:
                    stop_kind = "step_too_small"
                    stop_message = (f"no contact equilibrium within a step of {o.min_step:g} beyond "
                                    f"{parameter} = {getattr(prev.state, parameter):.10g}")
                    break
                continue
            new = {k: q(c) for k, q in quantities.items()}
            # folds and extrema change sign; the other quantities fall through 0 from above
            crossed = [k for k in new if (values[k] * new[k] < 0 if k in _SIGN_CHANGES
                                          else new[k] < 0.0 < values[k])]
            located = None
            if crossed:
                located = _first_crossing(prev, c, h, crossed, quantities, values, new, corrected)
                if located is None:  # never step over an event unlocated (f < 0 would follow)
                    stop_kind = "locate_failed"
                    stop_message = (f"could not locate the {' or '.join(crossed)} between {parameter} = "
                                    f"{prev.lam:.10g} and {c.lam:.10g}")
                    break
            if located is not None:
                kind, p = located
                if kind == "Q_extremum":
                    p.special = "Q_max" if _is_max(prev.dQ, p) else "Q_min"
                elif kind == "second_contact":  # a pair, or the sharpest bend reaching r
                    p.info = _second_pair(p.state)
                    p.special = "bend_radius" if p.info["second_curvature"] else kind
                elif kind in ("bound_hi", "bound_lo"):
                    p.special = "endpoint"
                else:
                    p.special = kind
                points.append(p)
                if progress is not None:
                    progress(p)
                values = {k: q(p) for k, q in quantities.items()}
                if kind in ("fold", "Q_extremum"):
                    values[kind] = math.nan  # zero at the point: the next step's sign decides
                    continue
                stop_kind = p.special
                stop_message = _stop_message(p, parameter)
                break
            points.append(c)
            if progress is not None:
                progress(c)
            values = new
            if c.state.iterations <= 3:
                h = min(h * 1.5, o.max_step)
    except interrupts.Interrupted as exc:  # the points so far are kept (the flag stays set)
        stop_kind = "interrupted"
        stop_message = interrupts.stop_reason(exc.signum, parameter, points[-1]).message
    return ContactPath(points, stop_kind, stop_message, start_index)


_SIGN_CHANGES = ("fold", "Q_extremum")


def _is_max(dq_before: float, p: ContactPoint) -> bool:
    return dq_before > 0


def _second_pair(state: ContactState) -> dict[str, float]:
    """Where the rod touches itself a second time: the pair (or the bend) of the thickness
    away from the first contact."""
    th = thickness_elsewhere(state)
    return {"second_s1": th.s1, "second_s2": th.s2, "second_curvature": float(th.kind == "curvature")}


def _stop_message(p: ContactPoint, parameter: str) -> str:
    s = p.state
    where = f"{parameter} = {getattr(s, parameter):.10g}"
    if p.special == "contact_lost":
        return f"the contact force fell to 0 at {where}: the rod leaves itself and rejoins the free path"
    if p.special == "second_contact":
        return f"the rod touches itself a second time at {where} (the model has one contact)"
    if p.special == "bend_radius":
        return (f"the bend radius falls to the rod's radius {s.radius:g} at s = {p.info['second_s1']:.6g} "
                f"(fraction of the rod's length), {where}: the tube folds over itself there, which the "
                "model's one point contact does not hold")
    if p.special == "contact_spreads":
        return (f"the contact spreads at {where}: beside it the rod comes closer than 2r, so it touches "
                "itself at two points (the model has one contact)")
    if p.special == "contact_at_end":
        return (f"a contact point reached an end of the rod at {where} (s1 = {s.s1:.6g}, "
                f"s2 = {s.s2:.6g})")
    return f"reached the bound {where}"


def _first_crossing(prev: ContactPoint, c: ContactPoint, h: float, crossed: list[str],
                    quantities: dict[str, Any], before: dict[str, float], after: dict[str, float],
                    corrected: Any) -> tuple[str, ContactPoint] | None:
    """The crossing nearest to prev along the step, located by ``locate.illinois`` on the
    step length: (kind, point), or None if none could be located (a failed correction
    leaves its crossing unlocated)."""
    best: tuple[float, str, ContactPoint] | None = None
    for kind in crossed:
        q = quantities[kind]

        def trial(x: float, lo: Any, hi: Any, q: Any = q) -> tuple[float, ContactPoint] | None:
            p = corrected(prev, x)
            return None if p is None else (q(p), p)

        fa, fb = before[kind], after[kind]
        root = illinois(trial, 0.0, fa, h, fb, xtol=1e-13 * h, gtol=1e-12 * max(1.0, abs(fa), abs(fb)),
                        retry_midpoint=False)
        found = root.payload if root.converged else None
        if found is not None and (best is None or found.step_size < best[0]):
            best = (found.step_size, kind, found)
    if best is None:
        return None
    return best[1], best[2]


def conjugate_load(state: ContactState, parameter: str) -> float:
    """dU/d(parameter) along the equilibria: Q for phi, -P for st (``valrod.equilibrium.loads``)."""
    return state.Q if parameter == "phi" else -state.P


def stability_along(path: ContactPath) -> list[int | None]:
    """Morse index of every point of a contact path (phi and st imposed): the start's index,
    changed at each fold of the parameter lam by Maddocks' rule in the distinguished diagram
    (lam, mu = dU/dlam: Q for phi, -P for st). Near a simple fold the slope
    dmu/dlam = -(b.v)^2/sigma has the sign opposite to the critical eigenvalue sigma: the
    side where mu falls steeply has one fewer negative direction. ``None`` where the index
    is not known."""
    out: list[int | None] = []
    index = path.start_index
    pts = path.points
    for i, p in enumerate(pts):
        if p.special == "fold" and index is not None and i > 0:
            b = pts[i - 1]  # the side before the fold
            if b.parameter == "phi" and b.tangent_lam != 0.0:
                slope = b.dQ / b.tangent_lam  # dQ/dphi, exact
            else:  # the secant to the fold itself (mu = -P has no tangent component here)
                dlam = p.lam - b.lam
                slope = ((conjugate_load(p.state, p.parameter) - conjugate_load(b.state, b.parameter)) / dlam
                         if dlam != 0 else math.nan)
            if math.isnan(slope):
                index = None
            else:
                # the side before the fold: slope -> -inf has sigma > 0 (one fewer)
                index = index + 1 if slope < 0 else index - 1
                if index < 0:
                    index = None
            out.append(None)
            continue
        out.append(index)
    return out


