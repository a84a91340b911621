"""Loads at the sleeve and the strain energy of an equilibrium.

Scaled as everywhere (span L, bending stiffness EI): energy U L/EI, torque Q = M1 L/EI,
pull P L^2/EI. The strain energy of the rod between clamp and sleeve is

    U(st, phi) = (st / 2) int_0^1 (alpha M1^2 + M2^2 + M3^2) ds,

and its derivatives along the equilibria are the loads the sleeve applies: Q = dU/dphi, and
P = -dU/dst = F1(1) + W(1), the pull that feeds rod through the sleeve, with
W = (alpha M1^2 + M2^2 + M3^2) / 2 the strain energy density at the sleeve (DESIGN.md
section 6): the axial force T = F1(1) plus an Eshelby-like term carried by the curvature
that crosses the sleeve. T stays the reported axial force.

``response`` gives the load response of a state (its stiffness and compliance) from the
exact shooting Jacobian. Stability under each control is ``valrod.stability.stability_under``;
the equilibria at an imposed torque or pull are found by ``valrod.studies.controls``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import Equilibrium, Status, symmetry_left_null
from valrod.rod.problem import VAL

_GAUSS = np.polynomial.legendre.leggauss(8)
ENERGY_RTOL = 1e-12  # relative agreement of two quadrature levels for a converged energy


class LoadError(RuntimeError):
    """A load quantity that cannot be computed to its tolerance (says why)."""


def _end_state(eq: Equilibrium) -> np.ndarray:
    return eq.shape(np.array([1.0])).states[0]


def energy_density(state: np.ndarray, alpha: float) -> float:
    """W = (alpha M1^2 + M2^2 + M3^2) / 2 of one state, scaled by EI/L^2."""
    return 0.5 * float(alpha * state[3] ** 2 + state[4] ** 2 + state[5] ** 2)


def pull(eq: Equilibrium) -> float:
    """P = F1(1) + W(1), the force conjugate to st (P = -dU/dst), scaled by EI/L^2."""
    _need_state(eq, "the pull P")
    y1 = _end_state(eq)
    return float(y1[0]) + energy_density(y1, eq.alpha)


def pull_of(u: np.ndarray, st: float, phi: float, alpha: float, segments: int,
             integration: sh.Integration) -> float:
    """P of the state with these unknowns: one integration, no Jacobian (NaN if it fails)."""
    if not np.all(np.isfinite(u)):
        return math.nan
    ev = sh.evaluate(u, st, phi, alpha, segments, integration, jacobian=False)
    return float(ev.ends[-1][0]) + energy_density(ev.ends[-1], alpha) if ev.ok else math.nan


def pull_column(states: Any) -> np.ndarray:
    """P of each equilibrium (NaN where it cannot be computed), from its own unknowns."""
    return np.array([math.nan if eq.status is Status.STRAIGHT else
                     pull_of(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
                     for eq in states], dtype=float)


def strain_energy(eq: Equilibrium, rtol: float = ENERGY_RTOL, max_panels: int = 1024) -> float:
    """U L/EI of the equilibrium (or of a ``point_contact.ContactState``, whose segment ends
    include s1 and s2, where the curvature's derivative jumps): composite 8-point
    Gauss-Legendre on every shooting segment, the panels doubled until two levels agree to
    ``rtol`` (LoadError if they never do)."""
    _need_state(eq, "the strain energy U")
    if eq.status is Status.STRAIGHT:
        return 0.5 * eq.st * eq.alpha * eq.Q ** 2
    x, wq = _GAUSS
    nodes = eq.nodes
    previous = math.nan
    panels = 4
    while panels <= max_panels:
        edges = np.concatenate([np.linspace(a, b, panels + 1)[:-1] for a, b in zip(nodes[:-1], nodes[1:])]
                               + [nodes[-1:]])
        half = 0.5 * np.diff(edges)
        mid = 0.5 * (edges[:-1] + edges[1:])
        s = (mid[:, None] + half[:, None] * x[None, :]).ravel()
        w = (half[:, None] * wq[None, :]).ravel()
        M = eq.shape(s).states[:, 3:6]
        U = 0.5 * eq.st * float(w @ (eq.alpha * M[:, 0] ** 2 + M[:, 1] ** 2 + M[:, 2] ** 2))
        if abs(U - previous) <= rtol * abs(U) + 1e-300:
            return U
        previous = U
        panels *= 2
    raise LoadError(f"the strain energy did not converge: {max_panels} Gauss panels per segment "
                    f"still changed it by {abs(U - previous):.1e}")


def _need_state(eq: Equilibrium, what: str) -> None:
    if not eq.success:
        raise ValueError(f"{what} needs an equilibrium, got status {eq.status.name} ({eq.message})")


@dataclass(frozen=True)
class Response:
    """How the loads change along the equilibria at one state (st, phi imposed, both varied).

    K = [[dQ/dphi, dQ/dst], [-dP/dphi, -dP/dst]] is the Hessian of U(phi, st) along the
    equilibria, so it is symmetric: dQ/dst = -dP/dphi (a Maxwell relation, a check).
    """

    dQ_dphi: float
    dQ_dst: float
    dP_dphi: float
    dP_dst: float
    dphi_dQ: float = math.nan
    """The torsional compliance at fixed st, from its own bordered solve (phi free, Q row):
    finite and zero where the angle-controlled Jacobian is singular (the phi-folds and the
    st-folds, one curve in the (st, phi) plane), infinite at a torque extremum."""
    dT_dphi: float = math.nan
    """The change of the axial force T = F1(1) with phi at fixed st (along the twist path)."""

    @property
    def stiffness(self) -> np.ndarray:
        """K, symmetrised (the asymmetry is a measure of the error)."""
        k12 = 0.5 * (self.dQ_dst - self.dP_dphi)
        return np.array([[self.dQ_dphi, k12], [k12, -self.dP_dst]])


def response(eq: Equilibrium) -> Response:
    """The derivatives of Q and P along the equilibria through ``eq`` (``Response``), from the
    exact shooting Jacobian: J du = -dF/dlam with the phase condition, for lam = phi, st."""
    _need_state(eq, "the load response")
    if eq.status is Status.STRAIGHT:  # Q = phi / alpha; the axial force is indeterminate
        return Response(1.0 / eq.alpha, 0.0, math.nan, math.nan, eq.alpha)
    u, n = eq.unknowns, eq.unknowns.size
    ev = sh.evaluate(u, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
    if not ev.ok or ev.jac_u is None or ev.end_sensitivity is None:
        raise LoadError(f"the Jacobian at the state could not be computed: {ev.message}")
    w = symmetry_left_null(ev.jac_u, ev.column("phi"), eq.left_null)  # also at a phi-fold
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = ev.jac_u
    A[:n, n] = w
    A[n, :n] = sh.phase_direction(u)
    rhs = np.zeros((n + 1, 2))
    rhs[:n, 0] = -ev.column("phi")
    rhs[:n, 1] = -ev.column("st")
    du = np.linalg.solve(A, rhs)[:n]
    M = np.zeros((n + 2, n + 2))  # the torque-controlled system: phi an unknown, Q fixed
    M[:n + 1, :n + 1] = A
    M[:n, n + 1] = ev.column("phi")
    M[n + 1, VAL.outputs["Q"].index] = 1.0
    e = np.zeros(n + 2)
    e[n + 1] = 1.0
    dphi_dQ = float(np.linalg.solve(M, e)[n + 1])
    S = ev.end_sensitivity
    first = 0 if eq.segments == 1 else sh.N_CLAMP + sh.N_STATE * (eq.segments - 2)
    dy = S[:, :-1] @ du[first:first + S.shape[1] - 1]
    dy[:, 1] += S[:, -1]
    y1 = ev.ends[-1]
    dP = np.zeros(sh.N_STATE)  # dP/dy(1)
    dP[0] = 1.0
    dP[3:6] = (eq.alpha * y1[3], y1[4], y1[5])
    dPdphi, dPdst = dP @ dy
    return Response(float(du[3, 0]), float(du[3, 1]), float(dPdphi), float(dPdst), dphi_dQ, float(dy[0, 0]))
