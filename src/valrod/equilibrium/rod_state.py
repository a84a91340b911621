"""An equilibrium of any rod problem: its problem, values, unknowns and what it gives in the
user's units (loads at both ends, positions, tangents, energy), read off its own states.

Outputs by key, space frame, in the problem's units (``Scales``):

- ``start.force``, ``start.moment``: the load the support at s = 0 exerts on the rod;
- ``end.force``, ``end.moment``: the load at s = L on the rod (a free end's: its dead load);
- ``start.position``, ``end.position``, ``start.tangent``, ``end.tangent``;
- ``energy``: the elastic energy U = int (u - u0) . K (u - u0) / 2 ds; ``load_potential``: the
  dead loads' potential, -int f . r ds - F . r at a free end (U + load_potential is what is
  stationary; a dead moment has none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valrod.equilibrium.rod3d import Shooting
from valrod.rod.layout import rotation
from valrod.rod.model import Free, RodProblem

_GAUSS = np.polynomial.legendre.leggauss(16)


@dataclass
class RodState:
    """A state of ``problem`` (at the values ``v``; unknowns ``x``; ``converged`` by its own
    residual ``residual``, the scaled max norm of the shooting residual)."""

    problem: RodProblem
    shooting: Shooting
    v: np.ndarray
    x: np.ndarray
    residual: float
    converged: bool
    message: str = ""
    residuals: list[float] = field(default_factory=list)
    memo: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def parameters(self) -> dict[str, float]:
        """Every number of the problem at this state, by key."""
        return {k: float(x) for k, x in zip(self.shooting.layout.keys, self.v)}

    def node_states(self) -> np.ndarray:
        if "nodes" not in self.memo:
            self.memo["nodes"] = self.shooting.states(self.x, self.v)
        return self.memo["nodes"]

    def outputs(self) -> dict[str, Any]:
        """The outputs by key (module docstring): vectors as lists, energies as floats."""
        if "outputs" not in self.memo:
            self.memo["outputs"] = _outputs(self)
        return self.memo["outputs"]

    def sample(self, per_segment: int = 32) -> tuple[np.ndarray, np.ndarray]:
        """(s, states) at ``per_segment`` evenly spaced points of every segment and its ends
        (non-dimensional states, ``kernels.rod3d``)."""
        sh = self.shooting
        nodes = self.node_states()
        params = sh.params(self.v)
        s_all, y_all = [0.0], [nodes[0]]
        for k in range(len(sh.nodes) - 1):
            y = nodes[k]
            grid = np.linspace(sh.nodes[k], sh.nodes[k + 1], per_segment + 1)
            for a, b in zip(grid[:-1], grid[1:]):
                y = _flow_between(sh, y, params[sh.owner[k]], a, b)
                s_all.append(b)
                y_all.append(y)
        return np.array(s_all), np.array(y_all)

    @property
    def length(self) -> float:
        """The rod's length in units of the problem's length scale (dr/ds = length d1)."""
        return float(self.shooting.params(self.v)[0][0])

    def at(self, s: np.ndarray) -> np.ndarray:
        """The (non-dimensional) states at the arc lengths s in [0, 1] (any order), each flowed
        from the node before it and the point before it in its segment."""
        s = np.asarray(s, dtype=float)
        sh = self.shooting
        nodes = self.node_states()
        params = sh.params(self.v)
        seg = np.clip(np.searchsorted(sh.nodes, s, side="right") - 1, 0, len(sh.nodes) - 2)
        out = np.empty((s.size, nodes.shape[1]))
        for k in np.unique(seg):
            y, a = nodes[k], float(sh.nodes[k])
            for i in np.flatnonzero(seg == k)[np.argsort(s[seg == k], kind="stable")]:
                if s[i] > a:
                    y, a = _flow_between(sh, y, params[sh.owner[k]], a, float(s[i])), float(s[i])
                out[i] = y
        return out

    def section_of(self, s: np.ndarray) -> np.ndarray:
        """The section index at each arc length s (the first section's at a break)."""
        b = self.shooting.layout.breaks()
        return np.clip(np.searchsorted(b, np.asarray(s, dtype=float), side="right") - 1, 0, len(b) - 2)

    def curvatures(self, s: np.ndarray, states: np.ndarray) -> np.ndarray:
        """u = u0 + K^-1 m (n, 3) at arc lengths s with their states: the twist rate and the
        curvatures about d2, d3, per unit of the length scale."""
        P = np.array(self.shooting.params(self.v))[self.section_of(s)]
        return P[:, 4:7] + states[:, 3:6] / P[:, 1:4]

    def twist_turns(self) -> float:
        """Tw = int u1 ds / (2 pi): the turns of the section about the tangent (d2' . d3 = u1)."""
        return float(_quadrature(self)[2] / (2.0 * math.pi))  # memoised with the energies


SHORT = 1e-9  # a flow shorter than this (in s) is one Euler step: error ~1e-18, no step-size underflow


def _flow_between(sh: Shooting, y: np.ndarray, p: np.ndarray, a: float, b: float) -> np.ndarray:
    from valrod.kernels.defs import STATUS_OK, status_message
    from valrod.kernels.rod3d import flow, rhs_row

    if abs(b - a) < SHORT:
        dy = np.zeros(y.size, dtype=complex)
        rhs_row(y.astype(complex), p.astype(complex), dy)
        return y + (b - a) * dy.real

    Z1, _, _, status = flow(y.astype(complex)[None, :], p.astype(complex)[None, :], float(a), float(b),
                            -1.0, sh.rtol, sh.atol, sh.max_steps)
    if status != STATUS_OK:
        raise RuntimeError(status_message(status))
    return Z1[0].real


def _quadrature(st: RodState) -> tuple[float, float, float]:
    """(U, load potential, int u1 ds) non-dimensional, by 16-point Gauss-Legendre on every
    segment."""
    if "quadrature" in st.memo:
        return st.memo["quadrature"]
    sh = st.shooting
    nodes = st.node_states()
    params = sh.params(st.v)
    U = V = turn = 0.0
    xg, wg = _GAUSS
    for k in range(len(sh.nodes) - 1):
        a, b = sh.nodes[k], sh.nodes[k + 1]
        p = params[sh.owner[k]]
        y, s = nodes[k], a
        for xi, wi in zip(xg, wg):
            t = a + (b - a) * (xi + 1) / 2
            y, s = _flow_between(sh, y, p, s, t), t
            ell, K = p[0], p[1:4]
            U += wi * (b - a) / 2 * ell * 0.5 * float(np.sum(y[3:6] ** 2 / K))
            V -= wi * (b - a) / 2 * ell * float(p[7:10] @ y[10:13])
            turn += wi * (b - a) / 2 * ell * float(p[4] + y[3] / p[1])
    st.memo["quadrature"] = U, V, turn
    return U, V, turn


def _outputs(st: RodState) -> dict[str, Any]:
    sc = st.shooting.layout.scales
    nodes = st.node_states()
    y0, y1 = nodes[0], nodes[-1]
    R0, R1 = rotation(y0[6:10]), rotation(y1[6:10])
    U, V, _ = _quadrature(st)
    if isinstance(st.problem.end, Free):  # a dead force's potential -F . r
        V -= float(y1[0:3] @ y1[10:13])
    if isinstance(st.problem.start, Free):  # F = -n(0) on the rod
        V += float(y0[0:3] @ y0[10:13])
    energy = sc.bending / sc.length
    return {
        "start.force": list(-y0[0:3] * sc.force),
        "start.moment": list(-(R0 @ y0[3:6]) * sc.moment),
        "end.force": list(y1[0:3] * sc.force),
        "end.moment": list((R1 @ y1[3:6]) * sc.moment),
        "start.position": list(y0[10:13] * sc.length),
        "end.position": list(y1[10:13] * sc.length),
        "start.tangent": list(R0[:, 0]),
        "end.tangent": list(R1[:, 0]),
        "energy": U * energy,
        "load_potential": V * energy,
    }


def solve_problem(problem: RodProblem, *, segments: int = 8, tol: float | None = None,
                  x0: np.ndarray | None = None, shooting: Shooting | None = None,
                  max_iter: int = 40) -> RodState:
    """Newton on the problem from x0 (None: the natural shape, ``rod3d.natural_guess``)."""
    from valrod.equilibrium.rod3d import TOL, ShootingError, natural_guess, newton

    sh = shooting or Shooting.of(problem, segments=segments)
    v = sh.layout.vector(problem)
    try:
        start = natural_guess(sh, v) if x0 is None else x0
    except ShootingError as exc:
        return RodState(problem, sh, v, np.zeros(sh.size), math.inf, False, str(exc))
    sol = newton(sh, start, v, tol=TOL if tol is None else tol, max_iter=max_iter)
    return RodState(problem, sh, v, sol.x, sol.residual, sol.converged, sol.message, sol.residuals)
