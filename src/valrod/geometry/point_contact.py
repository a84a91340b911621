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
from valrod.paths import engine, kinds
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
    values: dict[str, float] = field(default_factory=dict)  # its events' quantities (valrod.paths.engine)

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
    stop: kinds.StopReason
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
    ``bound`` (a bound of the parameter, the point an ``endpoint``); or unlocated: the point
    budget, a step below min_step, an interrupt. Folds of the parameter and extrema of Q are
    located special points (``fold``, ``Q_max``, ``Q_min``). Runs on ``valrod.paths.engine``.
    """
    if not start.converged:
        raise ValueError(f"a contact path needs a converged contact state, got {start!r}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be 1 or -1, got {direction!r}")
    o = options or ContactOptions()
    system = _ContactSystem(start, parameter, o)
    first = system.first(direction)
    run = engine.Run(system, engine.StepControl(o.initial_step, o.min_step, o.max_step), _events(system),
                     max_points=o.max_points, resume=True)
    points = [first]
    try:
        for p in engine.drive(run, first):
            points.append(p)
            if progress is not None:
                progress(p)
        stop = run.stop
    except interrupts.Interrupted as exc:  # the points so far are kept (the flag stays set)
        stop = kinds.interrupted(exc.signum, parameter, points[-1])
    return ContactPath(points, stop, start_index)


class _ContactSystem:
    """The contact branch for ``engine.drive``: pseudo-arclength in (x, lam) over the contact
    system's unknowns x and the parameter lam, the tangent's turn per step at most max_turn."""

    def __init__(self, start: ContactState, parameter: str, options: ContactOptions) -> None:
        self.start, self.parameter, self.o = start, parameter, options

    def first(self, direction: int) -> ContactPoint:
        s = self.start
        ev = evaluate(s.unknowns, s.st, s.phi, s.alpha, s.radius, s.mesh, s.options.integration)
        w = unfolding_direction(ev.jac_u)
        b = Bordering(u_ref=s.unknowns.copy(), g=phase_row(s.unknowns, s.mesh), w=w)
        t = _tangent(ev, b, self.parameter, None)
        if t[-2] * direction < 0:  # f is the last unknown of x, then lam
            t = -t
        return ContactPoint(s, t[:-1], float(t[-1]), 0.0, 0.0, w, special="start", parameter=self.parameter)

    def corrected(self, prev: ContactPoint, h: float) -> ContactPoint | None:
        """The contact state at arclength h from prev along its tangent (None: no convergence)."""
        st0, mesh, p = prev.state, prev.state.mesh, self.parameter
        z_x = st0.unknowns + h * prev.tangent_x
        lam = getattr(st0, p) + h * prev.tangent_lam
        params = {"st": st0.st, "phi": st0.phi, p: lam}
        rows = Bordering(u_ref=z_x, g=phase_row(z_x, mesh), w=prev.w, free=p, t_u=prev.tangent_x,
                         t_lam=prev.tangent_lam, u_pred=z_x, lam_pred=lam)
        res = newton_contact(z_x, params, st0.alpha, st0.radius, mesh, rows, st0.options)
        if res.status is not Status.CONVERGED:
            return None
        stt = state_from(res, st0.alpha, st0.radius, mesh, st0.options)
        assert res.evaluation is not None
        tt = _tangent(res.evaluation, rows, p, np.concatenate((prev.tangent_x, [prev.tangent_lam])))
        return ContactPoint(stt, tt[:-1], float(tt[-1]), prev.arclength + h, h,
                            unfolding_direction(res.evaluation.jac_u), parameter=p)

    def limit(self, prev: ContactPoint, h: float) -> float:
        return h

    def advance(self, prev: ContactPoint, h: float) -> engine.Step[ContactPoint] | engine.Failed:
        c = self.corrected(prev, h)
        if c is None:
            return engine.Failed("no convergence")
        t_new, t_old = (np.concatenate((p.tangent_x, [p.tangent_lam])) for p in (c, prev))
        if math.acos(min(1.0, abs(float(t_new @ t_old)))) > self.o.max_turn:
            return engine.Failed("turn")
        return engine.Step(c, h, c.state.iterations)

    def stuck(self, prev: ContactPoint, h: float, failure: engine.Failed) -> kinds.StopReason:
        return kinds.StopReason(kinds.Stop.STEP_TOO_SMALL, f"no contact equilibrium within a step of "
                                f"{self.o.min_step:g} beyond {self.parameter} = {prev.lam:.10g}")

    def keep(self, prev: ContactPoint, step: engine.Step[ContactPoint]) -> ContactPoint:
        return step.point

    def stop_at(self, p: ContactPoint, located: bool) -> None:
        return None  # the stops of a contact path are its terminal events

    def budget(self, count: int) -> kinds.StopReason:
        return kinds.StopReason(kinds.Stop.MAX_POINTS, f"stopped after {self.o.max_points - 1} points of the "
                                "contact branch (the point budget, max_points)")

    def locate_failed(self, prev: ContactPoint, step: engine.Step[ContactPoint], labels: str) -> str:
        return (f"could not locate the {labels} between {self.parameter} = {prev.lam:.10g} and "
                f"{step.point.lam:.10g}")

    def locator(self, label: str) -> Callable[..., tuple[ContactPoint, float] | None]:
        """How the event ``label`` is located: ``locate.illinois`` on the step length, the
        located point named as its special point."""
        q = _QUANTITIES[label]

        def locate(prev: ContactPoint, step: engine.Step[ContactPoint], fa: float,
                   fb: float) -> tuple[ContactPoint, float] | None:
            def trial(x: float, lo: Any, hi: Any) -> tuple[float, ContactPoint] | None:
                p = self.corrected(prev, x)
                return None if p is None else (q(self, p), p)

            root = illinois(trial, 0.0, fa, step.h, fb, xtol=1e-13 * step.h,
                            gtol=1e-12 * max(1.0, abs(fa), abs(fb)), retry_midpoint=False)
            if not root.converged or root.payload is None:
                return None
            p = root.payload
            _name(p, label, prev)
            return p, p.step_size

        return locate


def _name(p: ContactPoint, label: str, prev: ContactPoint) -> None:
    """The special point that the located event ``label`` makes p."""
    if label == "Q_extremum":
        p.special = "Q_max" if prev.dQ > 0 else "Q_min"
    elif label == "second_contact":  # a pair, or the sharpest bend reaching r
        p.info = _second_pair(p.state)
        p.special = "bend_radius" if p.info["second_curvature"] else label
    elif label in ("bound_hi", "bound_lo"):
        p.special = "endpoint"
    else:
        p.special = label


# the events' quantities, in the order they are scanned (a tie goes to the first)
_QUANTITIES: dict[str, Callable[[_ContactSystem, ContactPoint], float]] = {
    "contact_lost": lambda s, p: p.state.f,
    "contact_at_end": lambda s, p: min(p.state.s1, 1.0 - p.state.s2) - END_MARGIN,
    "fold": lambda s, p: p.tangent_lam,
    "Q_extremum": lambda s, p: p.dQ,
    "bound_hi": lambda s, p: s.o.bounds[1] - p.lam,
    "bound_lo": lambda s, p: p.lam - s.o.bounds[0],
    "second_contact": lambda s, p: second_contact_gap(p.state),
    "contact_spreads": lambda s, p: contact_stiffness(p.state),
}


def _events(system: _ContactSystem) -> list[engine.LevelEvent[ContactPoint]]:
    """The contact path's events: folds and extrema of Q (sign changes, not terminal), the
    others falling through 0 from above and ending the path; all required (never stepped over
    unlocated: f < 0 would follow)."""
    def quantity(label: str) -> Callable[[ContactPoint], float]:
        return lambda p: _QUANTITIES[label](system, p)

    def ends(p: ContactPoint) -> kinds.StopReason:
        return _stop(p, system.parameter)

    elsewhere = ("second_contact", "contact_spreads")
    labels = [k for k in _QUANTITIES if system.o.second_contact or k not in elsewhere]
    sign, falling = engine.Crossing.SIGN, engine.Crossing.FALLING
    return [engine.LevelEvent(k, quantity(k), system.locator(k), required=True, ends=ends,
                              crossing=sign if k in _SIGN_CHANGES else falling,
                              terminal=k not in _SIGN_CHANGES)
            for k in labels]


def _stop(p: ContactPoint, parameter: str) -> kinds.StopReason:
    """The stop of a contact path at its terminal special point p (a bound: ``bound``)."""
    kind = kinds.Stop.BOUND if p.special == "endpoint" else kinds.Stop(p.special)
    return kinds.StopReason(kind, _stop_message(p, parameter))


_SIGN_CHANGES = ("fold", "Q_extremum")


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


