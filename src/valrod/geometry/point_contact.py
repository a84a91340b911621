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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valrod import interrupts
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.contact_state import (
    END_MARGIN,
    ContactState,
    Mesh,
    evaluate,
    newton_contact,
    onset_state,
    phase_row,
    solve_contact,
    state_from,
    unfolding_direction,
)
from valrod.equilibrium.loads import strain_energy  # strain_energy: U of a contact state too
from valrod.equilibrium.solver import (
    Bordering,
    Factored,
    Status,
)
from valrod.paths import kinds
from valrod.paths.locate import illinois

__all__ = ["Mesh", "ContactState", "ContactPoint", "ContactPath", "onset_state", "solve_contact",
           "follow_contact", "strain_energy", "second_contact_gap", "END_MARGIN"]

def thickness_elsewhere(state: ContactState) -> Any:
    """``contact.Thickness`` of the rod away from its contact pair (computed once a state)."""
    from valrod.geometry.contact import thickness

    if state.thickness_cache is None:
        state.thickness_cache = thickness(state, exclude=(state.s1, state.s2))
    return state.thickness_cache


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
    from valrod.geometry.contact import tangent_frames

    y = state.shape(np.array([state.s1, state.s2])).states
    d, dd = tangent_frames(y)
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
    A[:nu, nu] = unfolding_direction(J[:nu, :nu])
    A[nu, :nu] = phase_row(state.unknowns, state.mesh)[:nu]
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
    w = unfolding_direction(ev.jac_u)
    b = Bordering(u_ref=start.unknowns.copy(), g=phase_row(start.unknowns, mesh), w=w)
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
        rows = Bordering(u_ref=z_x, g=phase_row(z_x, mesh), w=prev.w, free=parameter, t_u=prev.tangent_x,
                         t_lam=prev.tangent_lam, u_pred=z_x, lam_pred=lam)
        res = newton_contact(z_x, params, alpha, radius, mesh, rows, opts)
        if res.status is not Status.CONVERGED:
            return None
        stt = state_from(res, alpha, radius, mesh, opts)
        assert res.evaluation is not None
        tt = _tangent(res.evaluation, rows, parameter, np.concatenate((prev.tangent_x, [prev.tangent_lam])))
        return ContactPoint(stt, tt[:-1], float(tt[-1]), prev.arclength + hh, hh,
                            unfolding_direction(res.evaluation.jac_u), parameter=parameter)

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
        stop_message = kinds.interrupted(exc.signum, parameter, points[-1]).message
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


