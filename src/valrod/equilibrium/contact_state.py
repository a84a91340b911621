"""Equilibria with one frictionless point contact: the contact state, its residual and Newton.

The contact problem (``valrod.geometry.point_contact`` states it in full and continues its
states past first contact): the multiple-shooting unknowns of ``valrod.equilibrium.shooting``
on a mesh whose nodes include the contact arc lengths s1 < s2, then (s1, s2, f) with f the
contact force along the chord. Continuity at every node with the force jumps at s1 and s2,
the six sleeve conditions and the three contact conditions (chord 2 r, normal to the rod at
both ends) make a square system with the rotational symmetry of the free rod, bordered the
same way.

Scaled as everywhere: lengths by the span L, forces by EI/L^2 (f too), s in [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.loads import energy_density
from valrod.equilibrium.solver import (
    Bordering,
    Equilibrium,
    NewtonResult,
    Shape,
    SolverOptions,
    Status,
    solve_system,
)
from valrod.kernels import compiled as kern
from valrod.rod.equations import N_STATE
from valrod.rod.problem import VAL

N_CONTACT = 3  # s1, s2, f
# A contact point closer to the clamp or the sleeve than this (fraction of the rod) has
# reached an end: the path stops there (the rod would touch the clamp or the sleeve)
END_MARGIN = 1e-3
_COMPLEX_STEP = 1e-30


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


def phase_row(x: np.ndarray, mesh: Mesh) -> np.ndarray:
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
    thickness_cache: Any = field(default=None, repr=False, compare=False)  # away from the contact (geometry)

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
        s_arr = sh.sample_points(s)
        out = sh.sample_states(self.node_states(), self.nodes, s_arr, self.st, self.alpha,
                               self.options.integration, f"cannot compute the shape of {self!r}")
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


def newton_contact(x0: np.ndarray, params: dict[str, float], alpha: float, radius: float, mesh: Mesh,
            b: Bordering, options: SolverOptions) -> NewtonResult:
    return solve_system(ContactSystem(alpha, radius, mesh, options.integration), x0, params, b, options)


def state_from(res: NewtonResult, alpha: float, radius: float, mesh: Mesh,
           options: SolverOptions) -> ContactState:
    end = res.ends[-1] if res.ends is not None else np.full(N_STATE, np.nan)
    return ContactState(st=res.params["st"], phi=res.params["phi"], alpha=alpha, radius=radius, mesh=mesh,
                        unknowns=res.u.copy(), status=res.status, message=res.message, residual=res.residual,
                        unfolding=res.unfolding, iterations=res.iterations, T=float(end[0]),
                        P=float(end[0]) + energy_density(end, alpha), nfev=res.nfev, options=options)


def unfolding_direction(J: np.ndarray | None) -> np.ndarray:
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
    b = Bordering(u_ref=x0.copy(), g=phase_row(x0, mesh), w=unfolding_direction(ev.jac_u))
    res = newton_contact(x0, {"st": st, "phi": phi}, alpha, radius, mesh, b, opts)
    out = state_from(res, alpha, radius, mesh, opts)
    if out.converged:
        out.chord = chord_facts(out)
    return out
