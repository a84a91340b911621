"""Loads at the sleeve, the strain energy, and the controls that impose a load.

Scaled as everywhere (span L, bending stiffness EI): energy U L/EI, torque Q = M1 L/EI,
pull P L^2/EI. The strain energy of the rod between clamp and sleeve is

    U(st, phi) = (st / 2) int_0^1 (alpha M1^2 + M2^2 + M3^2) ds,

and its derivatives along the equilibria are the loads the sleeve applies: Q = dU/dphi, and
P = -dU/dst = F1(1) + W(1), the pull that feeds rod through the sleeve, with
W = (alpha M1^2 + M2^2 + M3^2) / 2 the strain energy density at the sleeve (DESIGN.md
section 6): the axial force T = F1(1) plus an Eshelby-like term carried by the curvature
that crosses the sleeve. T stays the reported axial force.

Each sleeve quantity is imposed or left free with its conjugate load imposed: the angle phi
or the torque Q, the length st or the pull P. The equilibria are the same set under every
control; stability is not. ``stability_under`` gives the Morse index under any control from
the direct test with st and phi imposed (``valrod.stability``) and the stiffness matrix of
``response`` (Haynsworth's inertia additivity, see there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import (
    PHI_MAX,
    Bordering,
    Equilibrium,
    Factored,
    SolverOptions,
    Status,
    _failed,
    check_number,
    equilibrium_from,
    newton,
    solve,
    symmetry_left_null,
    validate_inputs,
)
from valrod.rod.problem import VAL

CONTROLS = ("angle", "torque")  # sleeve rotation: phi imposed, or the torque Q (phi free)
FEEDS = ("length", "pull")  # sleeve feed: st imposed, or the pull P (st free)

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


def _pull_of(u: np.ndarray, st: float, phi: float, alpha: float, segments: int,
             integration: sh.Integration) -> float:
    """P of the state with these unknowns: one integration, no Jacobian (NaN if it fails)."""
    if not np.all(np.isfinite(u)):
        return math.nan
    ev = sh.evaluate(u, st, phi, alpha, segments, integration, jacobian=False)
    return float(ev.ends[-1][0]) + energy_density(ev.ends[-1], alpha) if ev.ok else math.nan


def pull_column(states: Any) -> np.ndarray:
    """P of each equilibrium (NaN where it cannot be computed), from its own unknowns."""
    return np.array([math.nan if eq.status is Status.STRAIGHT else
                     _pull_of(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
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


@dataclass(frozen=True)
class ControlStability:
    """Stability of a state under the chosen controls: stable None when undecided."""

    control: str
    feed: str
    stable: bool | None
    index: int | None
    message: str


# A stiffness eigenvalue below this (relative to 1 + |K|) is a fold of that control: undecided
MARGINAL_STIFFNESS = 1e-8


def stability_under(eq: Equilibrium, control: str = "angle", feed: str = "length") -> ControlStability:
    """Stability with the sleeve's rotation under ``control`` (angle | torque) and its feed
    under ``feed`` (length | pull).

    The direct test (``eq.stability()``) gives the Morse index i0 of the second variation
    with st and phi imposed. A freed quantity adds one direction to the variations, on
    which the loads' potential (-Q phi, +P st: linear) adds nothing of second order; the
    Schur complement of the fixed-control Hessian in the free-control one is the stiffness
    K of ``response`` restricted to the freed quantities. By Haynsworth's inertia
    additivity the index under the chosen controls is i0 + (negative eigenvalues of that
    K): under torque control a state stable with phi imposed stays stable while dQ/dphi > 0
    and loses stability at the torque maximum; under pull control while dP/dst < 0.
    """
    if control not in CONTROLS:
        raise ValueError(f"control must be one of {', '.join(CONTROLS)}, got {control!r}")
    if feed not in FEEDS:
        raise ValueError(f"feed must be one of {', '.join(FEEDS)}, got {feed!r}")
    base = eq.stability()
    if control == "angle" and feed == "length":
        return ControlStability(control, feed, base.stable, base.index if base.stable is not None else None,
                                base.message)
    if base.stable is None:
        return ControlStability(control, feed, None, None, f"undecided: {base.message}")
    K = response(eq).stiffness
    keep = [i for i, free in enumerate((control == "torque", feed == "pull")) if free]
    Ks = K[np.ix_(keep, keep)]
    if not np.all(np.isfinite(Ks)):
        return ControlStability(control, feed, None, None, "undecided: the stiffness is not finite")
    eig = np.linalg.eigvalsh(Ks)
    names = {0: "dQ/dphi", 1: "-dP/dst"}
    what = ", ".join(f"{names[i]} = {K[i, i]:.6g}" for i in keep)
    if np.min(np.abs(eig)) < MARGINAL_STIFFNESS * (1.0 + float(np.max(np.abs(Ks)))):
        return ControlStability(control, feed, None, None,
                                f"marginal: a fold under these controls ({what})")
    index = int(base.index) + int(np.sum(eig < 0))
    where = f"index {base.index} with st and phi imposed, stiffness {what}"
    return ControlStability(control, feed, index == 0, index,
                            f"{'stable' if index == 0 else 'unstable'}: Morse index {index} ({where})")


# ---------------------------------------------------------------------------- torque control
def solve_at_torque(st: float, Q: float, alpha: float = 1.0, *, options: SolverOptions | None = None,
                    raise_on_failure: bool = False) -> Equilibrium:
    """The equilibrium at (st, Q), phi free: the one of the twist path that is stable under
    torque control.

    One period of the twist path through the planar shape (``valrod.equilibrium.equilibria``: it holds
    every equilibrium of the path) is computed, and each of its crossings of Q is landed on
    by Newton with the torque row M1(0) - Q = 0 and phi free. The first crossing (in the
    paper's direction) that is stable under torque control (``stability_under``) is
    returned; if none is, the first crossing, unstable (its message says so). If |Q| exceeds
    the path's torque maximum Q_cr, where the rod snaps under torque control, there is none:
    a failed Equilibrium (or RuntimeError) names Q_cr. ``eq.reached`` records the control,
    the number of crossings and the stability under torque control.
    """
    st, _, alpha = validate_inputs(st, 0.0, alpha)
    Q = check_number("Q", Q, meaning="torque M1 L/EI")
    options = options or SolverOptions()
    if st == 1.0:
        if abs(alpha * Q) > PHI_MAX:
            raise ValueError(f"Q = {Q:g} twists the straight rod by phi = alpha Q = {alpha * Q:g}, beyond "
                             f"the {PHI_MAX:g} rad that double precision resolves")
        return solve(1.0, alpha * Q, alpha, options=options, raise_on_failure=raise_on_failure)
    from valrod.paths.continuation import ContinuationOptions
    from valrod.studies.loading import paper_direction, twist_path

    br = twist_path(st, alpha, both=False, direction=paper_direction(st),
                    options=ContinuationOptions(solver=options), classify=False, topology=False)
    Qs = br["Q"]
    rows = [i for i in range(len(br) - 1) if (Qs[i] - Q) * (Qs[i + 1] - Q) <= 0.0 and Qs[i] != Qs[i + 1]]
    landed: list[tuple[Equilibrium, ControlStability]] = []
    for i in rows:
        eq = _land_on_torque(br.equilibrium(i), br.equilibrium(i + 1), Q, options)
        if not eq.success or any(_same_state(eq, o) for o, _ in landed):
            continue
        cs = stability_under(eq, "torque")
        landed.append((eq, cs))
        if cs.stable:
            break
    if not landed:
        q_cr = float(np.max(np.abs(Qs)))
        message = (f"no equilibrium of the twist path at st = {st:g} has Q = {Q:g}: |Q| exceeds its torque "
                   f"maximum Q_cr = {q_cr:.10g}, where the rod snaps under torque control"
                   if abs(Q) > q_cr else
                   f"the crossings of Q = {Q:g} on the twist path at st = {st:g} could not be landed on")
        none = _failed(st, math.nan, alpha, options, Status.NO_EQUILIBRIUM, message, raise_on_failure)
        none.reached = {"reached_by": "twist path, torque row", "control": "torque", "Q_imposed": Q,
                        "crossings": len(rows)}
        return none
    eq, cs = next(((e, c) for e, c in landed if c.stable), landed[0])
    eq.reached = {"reached_by": "twist path, torque row", "control": "torque", "Q_imposed": Q,
                  "crossings": len(rows)}
    if not cs.stable:
        eq.message = (f"{eq.message}; no crossing of Q = {Q:g} on the twist path is stable under torque "
                      f"control: this one is {cs.message}")
    return eq


def _same_state(a: Equilibrium, b: Equilibrium) -> bool:
    return abs(a.phi - b.phi) <= 1e-9 * (1.0 + abs(a.phi)) and abs(a.T - b.T) <= 1e-9 * (1.0 + abs(a.T))


def _land_on_torque(a: Equilibrium, b: Equilibrium, Q: float, options: SolverOptions) -> Equilibrium:
    """Newton with M1(0) = Q and phi free, from the path between a and b, then the state
    re-solved at its phi (a plain equilibrium, as ``solve`` returns it)."""
    if a.segments == b.segments and b.Q != a.Q:
        r = (Q - a.Q) / (b.Q - a.Q)
        u0, phi0 = (1 - r) * a.unknowns + r * b.unknowns, (1 - r) * a.phi + r * b.phi
    else:
        u0, phi0 = b.unknowns.copy(), b.phi
    t_u = np.zeros(u0.size)
    t_u[3] = 1.0
    u_pred = u0.copy()
    u_pred[3] = Q
    return _land(u0, b.st, phi0, b, options, free="phi", t_u=t_u, t_lam=0.0, u_pred=u_pred, lam_pred=phi0)


def _land(u0: np.ndarray, st0: float, phi0: float, near: Equilibrium, options: SolverOptions,
          **row: Any) -> Equilibrium:
    """Bordered Newton from (u0, st0, phi0) with the free parameter and extra row of ``row``
    (``Bordering`` fields), then the state re-solved at its st and phi, so that it is a plain
    equilibrium as ``solve`` returns it; ``near`` gives the mesh and the unfolding direction."""
    n = u0.size
    w = near.left_null if near.left_null is not None and near.left_null.size == n else None
    if w is None:
        ev = sh.evaluate(u0, st0, phi0, near.alpha, near.segments, options.integration)
        if not ev.ok or ev.jac_u is None:
            return _failed(st0, phi0, near.alpha, options, Status.INTEGRATION_FAILED, ev.message, False)
        w = symmetry_left_null(ev.jac_u, ev.column(row["free"]))
    bord = Bordering(u_ref=u0, g=sh.phase_direction(u0), w=w, **row)
    opts = replace(options, segments=near.segments)
    res = newton(u0, st0, phi0, near.alpha, near.segments, bord, opts)
    eq = equilibrium_from(res, near.alpha, opts)
    if res.status is not Status.CONVERGED:
        return eq
    out = solve(eq.st, eq.phi, eq.alpha, guess=eq, options=opts, fallback=False)
    out.iterations += res.iterations  # the load row's Newton, then the check at its st and phi
    return out


# ---------------------------------------------------------------------------- pull control
def _pull_row(P: float, alpha: float, segments: int, n: int) -> Any:
    """The row P(u, st) - P = 0 of a bordered Newton with st free (``Bordering.row``)."""
    first = 0 if segments == 1 else sh.N_CLAMP + sh.N_STATE * (segments - 2)

    def row(ev: sh.Evaluation) -> tuple[float, np.ndarray | None, float]:
        y1 = ev.ends[-1]
        value = float(y1[0]) + energy_density(y1, alpha) - P
        S = ev.end_sensitivity
        if S is None:
            return value, None, 0.0
        dP = np.zeros(sh.N_STATE)
        dP[0] = 1.0
        dP[3:6] = (alpha * y1[3], y1[4], y1[5])
        d_u = np.zeros(n)
        d_u[first:first + S.shape[1] - 1] = dP @ S[:, :-1]
        return value, d_u, float(dP @ S[:, -1])

    return row


def solve_at_pull(P: float, phi: float = 0.0, alpha: float = 1.0, *, options: SolverOptions | None = None,
                  st_max: float = 10.0, raise_on_failure: bool = False) -> Equilibrium:
    """The equilibrium at (P, phi), st free: the one of the twist-slackening path at phi
    (``studies.slacken_path``, st from 1.01 to ``st_max``) that is stable under pull control.

    Each crossing of P on the path is landed on by Newton with the pull row
    F1(1) + W(1) - P = 0 and st free; the first that is stable with st free
    (``stability_under(eq, "angle", "pull")``) is returned, else the first (its message says
    it is unstable). No crossing: a failed Equilibrium (or RuntimeError) gives the range of P
    on the path, its extrema located between rows (``_pull_points``), not only sampled.
    """
    _, phi, alpha = validate_inputs(1.0, phi, alpha)
    P = check_number("P", P, meaning="pull at the sleeve, L^2/EI")
    options = options or SolverOptions()
    from valrod.paths.continuation import ContinuationOptions
    from valrod.studies.loading import slacken_path

    br = slacken_path(phi, alpha, st_max=st_max, options=ContinuationOptions(solver=options),
                      classify=False, topology=False)
    path = _pull_points(br, options)
    Ps = np.array([p for p, _ in path])
    rows = [i for i in range(len(path) - 1)
            if np.isfinite(Ps[i] + Ps[i + 1]) and (Ps[i] - P) * (Ps[i + 1] - P) <= 0.0 and Ps[i] != Ps[i + 1]]
    landed: list[tuple[Equilibrium, ControlStability]] = []
    for i in rows:
        a, b = (br.equilibrium(x) if isinstance(x, int) else x for x in (path[i][1], path[i + 1][1]))
        at_extremum = not (isinstance(path[i][1], int) and isinstance(path[i + 1][1], int))
        eq = _land_on_pull(a, b, Ps[i], Ps[i + 1], P, options, at_extremum)
        if not eq.success or any(abs(eq.st - o.st) <= 1e-9 * o.st for o, _ in landed):
            continue
        cs = stability_under(eq, "angle", "pull")
        landed.append((eq, cs))
        if cs.stable:
            break
    if not landed:
        lo, hi = float(np.nanmin(Ps)), float(np.nanmax(Ps))
        message = (f"no equilibrium of the slackening path at phi = {phi:g} (st up to {st_max:g}) has "
                   f"P = {P:g}: P ranges over [{lo:.10g}, {hi:.10g}] on it" if not lo <= P <= hi else
                   f"the crossings of P = {P:g} on the slackening path at phi = {phi:g} could not be "
                   "landed on")
        none = _failed(math.nan, phi, alpha, options, Status.NO_EQUILIBRIUM, message, raise_on_failure)
        none.reached = {"reached_by": "slackening path, pull row", "feed": "pull", "P_imposed": P,
                        "crossings": len(rows)}
        return none
    eq, cs = next(((e, c) for e, c in landed if c.stable), landed[0])
    eq.reached = {"reached_by": "slackening path, pull row", "feed": "pull", "P_imposed": P,
                  "crossings": len(rows)}
    if not cs.stable:
        eq.message = (f"{eq.message}; no crossing of P = {P:g} on the slackening path is stable under "
                      f"pull control: this one is {cs.message}")
    return eq


def _row_pull(br: Any, i: int, options: SolverOptions) -> float:
    """P of row i of a branch from its stored unknowns."""
    return _pull_of(br.unknowns[i], float(br["st"][i]), float(br["phi"][i]), br.alpha,
                    int(br["segments"][i]), options.integration)


def _pull_points(br: Any, options: SolverOptions) -> list[tuple[float, int | Equilibrium]]:
    """P along the path in order: (P, row) for each row and (P, state) for each extremum of
    P located between rows (``_pull_extremum``), so that its range reaches the located
    extremum, not only the largest sampled row."""
    Ps = [_row_pull(br, i, options) for i in range(len(br))]
    out: list[tuple[float, int | Equilibrium]] = []
    for i, P in enumerate(Ps):
        out.append((P, i))
        turns = 0 < i < len(Ps) - 1 and (P - Ps[i - 1]) * (Ps[i + 1] - P) < 0.0
        eq = _pull_extremum(br, i, options) if turns else None
        if eq is None:
            continue
        Pe = pull(eq)
        if eq.st < float(br["st"][i]):  # keep the path order in st
            out.insert(len(out) - 1, (Pe, eq))
        else:
            out.append((Pe, eq))
    return out


def _pull_extremum(br: Any, i: int, options: SolverOptions) -> Equilibrium | None:
    """The extremum of P (dP/dst = 0 at fixed phi, a fold under pull control) next to row i,
    where the sampled P turns, located by the Illinois method on dP/dst in st; None where st
    is not monotone across rows i - 1 .. i + 1 (a fold of st) or the search fails."""
    from valrod.paths.locate import illinois

    st = [float(br["st"][j]) for j in (i - 1, i, i + 1)]
    if not (st[0] < st[1] < st[2]) or len({int(br["segments"][j]) for j in (i - 1, i, i + 1)}) != 1:
        return None
    try:
        eqs = [br.equilibrium(j) for j in (i - 1, i, i + 1)]
        g = [response(e).dP_dst if e.success else math.nan for e in eqs]
    except (LoadError, ValueError):
        return None
    if not all(math.isfinite(x) for x in g):
        return None
    k = 0 if g[0] * g[1] <= 0.0 else 1
    if g[k] * g[k + 1] > 0.0:
        return None

    def slope(x: float, lo: Equilibrium | None, hi: Equilibrium | None) -> tuple[float, Equilibrium] | None:
        assert lo is not None and hi is not None
        r = (x - lo.st) / (hi.st - lo.st)
        guess = replace(hi, unknowns=(1 - r) * lo.unknowns + r * hi.unknowns, st=x)
        eq = solve(x, hi.phi, hi.alpha, guess=guess, options=options, fallback=False)
        if not eq.success:
            return None
        try:
            return response(eq).dP_dst, eq
        except LoadError:
            return None

    root = illinois(slope, st[k], g[k], st[k + 1], g[k + 1], xtol=1e-12 * st[k + 1],
                    pa=eqs[k], pb=eqs[k + 1])
    return root.payload if root.converged else None


def _land_on_pull(a: Equilibrium, b: Equilibrium, Pa: float, Pb: float, P: float,
                  options: SolverOptions, at_extremum: bool = False) -> Equilibrium:
    """Newton with the pull row and st free from the path between a and b, then the state
    re-solved at its st (a plain equilibrium). Next to an extremum of P that Newton is
    singular (it stalls, or stops where the pull row holds and P is 1e-9 off): between an
    extremum and a row (``at_extremum``), and where Newton fails or leaves [a.st, b.st],
    P(st) = P is solved in st instead (``_land_in_st``)."""
    if at_extremum:
        found = _land_in_st(a, b, Pa, Pb, P, options)
        if found is not None:
            return found
    if a.segments == b.segments:
        r = (P - Pa) / (Pb - Pa)
        u0, st0 = (1 - r) * a.unknowns + r * b.unknowns, (1 - r) * a.st + r * b.st
    else:
        u0, st0 = b.unknowns.copy(), b.st
    eq = _land(u0, st0, b.phi, b, options, free="st", row=_pull_row(P, b.alpha, b.segments, u0.size))
    lo, hi = sorted((a.st, b.st))
    if eq.success and lo - 1e-9 * hi <= eq.st <= hi * (1 + 1e-9):
        return eq
    other = _land_in_st(a, b, Pa, Pb, P, options)
    return other if other is not None else eq


def _land_in_st(a: Equilibrium, b: Equilibrium, Pa: float, Pb: float, P: float,
                options: SolverOptions) -> Equilibrium | None:
    """The state between a and b (same phi and mesh) where P(st) = P, by the Illinois method
    in st, each trial solved at its st from the interpolation of the bracket's ends; None
    where a and b do not allow it or the search fails."""
    from valrod.paths.locate import illinois

    if a.segments != b.segments or a.phi != b.phi or a.st == b.st:
        return None

    def g(x: float, lo: Equilibrium | None, hi: Equilibrium | None) -> tuple[float, Equilibrium] | None:
        assert lo is not None and hi is not None
        r = (x - lo.st) / (hi.st - lo.st)
        guess = replace(hi, unknowns=(1 - r) * lo.unknowns + r * hi.unknowns, st=x)
        eq = solve(x, hi.phi, hi.alpha, guess=guess, options=options, fallback=False)
        return (pull(eq) - P, eq) if eq.success else None

    root = illinois(g, a.st, Pa - P, b.st, Pb - P, xtol=1e-13 * max(a.st, b.st), pa=a, pb=b)
    return root.payload if root.converged and root.payload is not None else None


# ---------------------------------------------------------------------------- pull and torque
def _torque_row(Q: float, n: int) -> Any:
    """The row M1 - Q = 0 of a bordered Newton with phi free (``Bordering.more``). M1 is
    constant along an isotropic rod, exactly so in the integration (M1' = 0 term by term),
    so the end of the first segment carries the unknown u[3]."""
    d_u = np.zeros(n)
    d_u[3] = 1.0

    def row(ev: sh.Evaluation) -> tuple[float, np.ndarray | None, dict[str, float]]:
        return float(ev.ends[0][3]) - Q, d_u, {}

    return row


# The family of equilibria at constant pull: its point budget per direction, its bounds
# (a twist beyond which the family is not followed, rad), and the step control (arclength in
# the norm sqrt(|du|^2/n + dphi^2 + dst^2); largest turn of the tangent per step, rad)
_FAMILY_POINTS = 600
_FAMILY_PHI = 60.0
_FAMILY_STEP = (0.05, 1e-6, 2.0)  # first, smallest, largest
_FAMILY_TURN = 0.3
_STRAIGHT = 1e-5  # st - 1 below which the family has reached the straight rod
_ENTRY_PHI = tuple(k * math.pi for k in range(5))  # where a family at constant pull is entered


@dataclass
class _FamilyPoint:
    u: np.ndarray
    st: float
    phi: float
    tangent: np.ndarray  # (u, phi, st), unit in the arclength norm
    w: np.ndarray
    arclength: float


def _more_row(name: str, row: Any) -> Any:
    """A ``Bordering.row`` (value, d/du, d/d its control) as a row of ``Bordering.more``
    (value, d/du, {control: d/dcontrol})."""
    def more(ev: sh.Evaluation) -> tuple[float, np.ndarray | None, dict[str, float]]:
        value, d_u, d_lam = row(ev)
        return value, d_u, {name: d_lam}

    return more


def _family_tangent(lu: Factored, n: int, previous: np.ndarray | None) -> np.ndarray:
    """The unit tangent (u, phi, st) of the constant-pull family from the factored bordered
    matrix [J w J_phi J_st; g; arclength row; pull row] (its arclength row is row n + 1)."""
    rhs = np.zeros(lu.dr.size)
    rhs[n + 1] = 1.0
    z = lu.solve(rhs)
    t = np.concatenate((z[:n], [z[n + 1], z[n + 2]]))
    t /= math.sqrt(float(t[:n] @ t[:n]) / n + t[n] ** 2 + t[n + 1] ** 2)
    if previous is not None and _dot(t, previous, n) < 0:
        t = -t
    return t


def _dot(a: np.ndarray, b: np.ndarray, n: int) -> float:
    return float(a[:n] @ b[:n]) / n + float(a[n:] @ b[n:])


def _pull_family(start: Equilibrium, P: float, direction: int, options: SolverOptions, st_max: float,
                 Q: float) -> tuple[list[_FamilyPoint], list[int], str]:
    """The equilibria at pull P through ``start``, followed by pseudo-arclength in phi (st
    free with the pull row) in ``direction`` of phi: (points, indices i after which Q
    crosses the target Q, why it stopped)."""
    n, alpha, segs = start.unknowns.size, start.alpha, start.segments
    more = (("st", _more_row("st", _pull_row(P, alpha, segs, n))),)
    ev = sh.evaluate(start.unknowns, start.st, start.phi, alpha, segs, options.integration)
    if not ev.ok or ev.jac_u is None:
        return [], [], f"could not start: {ev.message}"
    w = symmetry_left_null(ev.jac_u, np.column_stack((ev.column("phi"), ev.column("st"))))
    b = Bordering(u_ref=start.unknowns, g=sh.phase_direction(start.unknowns), w=w, free="phi",
                  t_u=np.zeros(n), t_lam=1.0, u_pred=start.unknowns, lam_pred=start.phi, more=more)
    from valrod.equilibrium.solver import _bordered_matrix, _left_null_from_lu

    t = _family_tangent(Factored.of(_bordered_matrix(ev, b)), n, None)
    if t[n] * direction < 0:
        t = -t
    pts = [_FamilyPoint(start.unknowns.copy(), start.st, start.phi, t, w, 0.0)]
    crossings: list[int] = []
    h, h_min, h_max = _FAMILY_STEP
    why = f"reached its budget of {_FAMILY_POINTS} points"
    while len(pts) < _FAMILY_POINTS:
        a = pts[-1]
        u_p, phi_p, st_p = a.u + h * a.tangent[:n], a.phi + h * a.tangent[n], a.st + h * a.tangent[n + 1]
        c = None
        if st_p > 1.0:
            bord = Bordering(u_ref=u_p, g=sh.phase_direction(u_p), w=a.w, free="phi", t_u=a.tangent[:n] / n,
                             t_lam=a.tangent[n], u_pred=u_p, lam_pred=phi_p, more=more)
            res = newton(u_p, st_p, phi_p, alpha, segs, bord, options)
            if res.status is Status.CONVERGED and res.lu is not None and res.st > 1.0:
                tt = _family_tangent(res.lu, n, a.tangent)
                if math.acos(max(-1.0, min(1.0, _dot(tt, a.tangent, n)))) <= _FAMILY_TURN:
                    c = _FamilyPoint(res.u.copy(), res.st, res.phi, tt, _left_null_from_lu(res.lu, n),
                                     a.arclength + h)
        if c is None:
            h *= 0.5
            if h < h_min:
                why = (f"reached the straight rod (st = 1) at phi = {a.phi:.10g}" if a.st - 1.0 < _STRAIGHT
                       else f"found no equilibrium within a step of {h_min:g} beyond phi = {a.phi:.10g}, "
                            f"st = {a.st:.10g}")
                break
            continue
        pts.append(c)
        if (a.u[3] - Q) * (c.u[3] - Q) <= 0.0 and a.u[3] != c.u[3]:
            crossings.append(len(pts) - 2)
        if res.iterations <= 3:
            h = min(1.5 * h, h_max)
        if c.st >= st_max or abs(c.phi) >= _FAMILY_PHI:
            why = f"left st <= {st_max:g}, |phi| <= {_FAMILY_PHI:g} at phi = {c.phi:.10g}, st = {c.st:.10g}"
            break
    return pts, crossings, why


def solve_at_loads(P: float, Q: float, alpha: float = 1.0, *, options: SolverOptions | None = None,
                   st_max: float = 10.0, raise_on_failure: bool = False) -> Equilibrium:
    """The equilibrium under an imposed pull P and torque Q, st and phi both free.

    The equilibria at pull P form families in phi. One is entered at the state at P of the
    slackening path at phi = 0 (the planar state, ``solve_at_pull(P, 0)``), or where P is
    beyond that path's range, at pi, 2 pi, 3 pi or 4 pi, and followed both ways in phi by
    pseudo-arclength (st free with the pull row), through its folds, up to st_max or
    |phi| = 60. Each crossing of Q is landed on by Newton with the pull and torque rows; the
    crossing nearest the entry (along the family) that is stable under both loads
    (``stability_under(eq, "torque", "pull")``) is returned, else the nearest crossing (its
    message says it is unstable). No crossing: a failed Equilibrium (or RuntimeError) gives
    the range of Q on the families followed.
    """
    P = check_number("P", P, meaning="pull at the sleeve, L^2/EI")
    Q = check_number("Q", Q, meaning="torque M1 L/EI")
    _, _, alpha = validate_inputs(1.0, 0.0, alpha)
    options = options or SolverOptions()
    reached: dict[str, Any] = {"reached_by": "equilibria at constant pull, torque row", "control": "torque",
                               "feed": "pull", "P_imposed": P, "Q_imposed": Q}
    found: list[tuple[float, Equilibrium, ControlStability]] = []
    q_lo, q_hi = math.inf, -math.inf
    stops, entries = [], []
    for phi0 in _ENTRY_PHI:
        start = solve_at_pull(P, phi0, alpha, options=options, st_max=st_max)
        if not start.success:
            continue
        entries.append(f"{phi0 / math.pi:g} pi" if phi0 else "0")
        opts = replace(options, segments=start.segments)
        for d in (1, -1):
            pts, crossings, why = _pull_family(start, P, d, opts, st_max, Q)
            stops.append(why)
            q_lo = min([q_lo, *(float(p.u[3]) for p in pts)])
            q_hi = max([q_hi, *(float(p.u[3]) for p in pts)])
            for i in crossings:
                eq = _land_on_loads(pts[i], pts[i + 1], P, Q, start, opts)
                if eq.success and not any(_same_state(eq, o) for _, o, _ in found):
                    found.append((pts[i].arclength, eq, stability_under(eq, "torque", "pull")))
        if found:
            break
    reached["crossings"] = len(found)
    if not found:
        where = (f"on the families of equilibria at this pull entered at phi = {', '.join(entries)} Q ranges "
                 f"over [{q_lo:.10g}, {q_hi:.10g}] (followed until they {'; '.join(stops)})" if entries else
                 f"no slackening path at phi = 0, pi, ..., 4 pi reaches P = {P:g} (st up to {st_max:g})")
        message = f"no equilibrium at pull P = {P:g} has Q = {Q:g}: {where}"
        none = _failed(math.nan, math.nan, alpha, options, Status.NO_EQUILIBRIUM, message, raise_on_failure)
        none.reached = reached
        return none
    found.sort(key=lambda x: x[0])
    _, eq, cs = next((f for f in found if f[2].stable), found[0])
    reached["stable_under_loads"] = cs.stable
    if not cs.stable:
        eq.message = (f"{eq.message}; no crossing of Q = {Q:g} at pull P = {P:g} is stable under both loads: "
                      f"this one is {cs.message}")
    eq.reached = reached
    return eq


def _land_on_loads(a: _FamilyPoint, b: _FamilyPoint, P: float, Q: float, near: Equilibrium,
                   options: SolverOptions) -> Equilibrium:
    """Newton with the pull and torque rows, st and phi free, from the family between a
    and b, then the state re-solved at its st and phi (a plain equilibrium)."""
    r = (Q - a.u[3]) / (b.u[3] - a.u[3])
    u0 = (1 - r) * a.u + r * b.u
    n = u0.size
    near = replace(near, left_null=a.w)  # the family point's unfolding direction, not the entry's
    return _land(u0, (1 - r) * a.st + r * b.st, (1 - r) * a.phi + r * b.phi, near, options, free="st",
                 row=_pull_row(P, near.alpha, near.segments, n), more=(("phi", _torque_row(Q, n)),))
