"""Critical curves: folds of the twist path continued in st (issue 11; not yet a command).

Status: the torque maximum is continued along each of its branches; what ``valrod chart``
still needs is the envelope of the branches (the global Q_cr switches branch between
st = 2.5 and 3), their ends (cusps, where a maximum meets a minimum: st ~ 3.3131 and ~ 1.615
for the two branches through st = 2), and speed in the tight-loop regime (st < 1.2, where
phi ~ 1/(st - 1) and every equilibrium needs many segments).

The torque maximum of the twist path at fixed st (``Q_cr``, the limit load under torque
control, paper Table 2) is a fold of torque control: there dQ/dphi = 0 along the
equilibria. valrod continues it in st as the zero set of the minimally augmented system

    F(u, st, phi) = 0 (with the phase condition),   sigma(u, st, phi) = dQ/dphi = 0,

where sigma comes from one bordered linear solve with the exact shooting Jacobian
(``loads.response``). At each st the equation sigma = 0 is solved for phi by the secant
method, each trial an equilibrium by Newton from the nearest one; successive st are
predicted by extrapolating along the curve, with adaptive steps that land exactly on every
requested st. A point is converged only if its equilibrium residual is within the solver
tolerance and |sigma| is within ``FOLD_TOL`` of the scale of the stiffness.

The curve starts from the torque maximum of one twist path (at the st in the range
nearest ``START_ST``) and is followed from there in both directions.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import interrupts
from .loads import pull, response
from .solver import Equilibrium, SolverOptions, solve, validate_inputs

START_ST = 2.0  # where a curve starts when the range contains it (a short twist path)
FOLD_TOL = 1e-10  # |sigma| / (1 + |d sigma / d phi|) of a converged fold point
MAX_SECANT = 12


@dataclass
class CurvePoint:
    """One point of a critical curve: the fold's state and its loads (scaled as everywhere)."""

    st: float
    phi: float
    Q: float
    T: float
    P: float
    alpha: float
    sigma: float  # the fold's test function there (dQ/dphi for Q_cr)
    residual: float
    converged: bool
    eq: Equilibrium = field(repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"st": self.st, "phi": self.phi, "Q": self.Q, "T": self.T, "P": self.P, "alpha": self.alpha,
                "sigma": self.sigma, "residual": self.residual, "converged": self.converged}


@dataclass
class Curve:
    """A critical curve: its kind, its points in increasing st, and how it ended."""

    kind: str
    alpha: float
    points: list[CurvePoint]
    complete: bool
    stops: list[str]
    seconds: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)

    def column(self, name: str) -> np.ndarray:
        return np.array([getattr(p, name) for p in self.points], dtype=float)

    def at(self, st: float) -> CurvePoint:
        """The point at exactly this st (a value the curve was asked to land on)."""
        for p in self.points:
            if p.st == st:
                return p
        raise KeyError(f"the {self.kind} curve has no point at st = {st:g}")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "alpha": self.alpha, "complete": self.complete, "stops": self.stops,
                "seconds": self.seconds, **self.meta, "points": [p.to_dict() for p in self.points]}


class FoldFailed(RuntimeError):
    """The fold could not be located at one st (says why)."""


def _sigma(eq: Equilibrium) -> float:
    return response(eq).dQ_dphi


def torque_fold(st: float, guess: Equilibrium, phi0: float, options: SolverOptions,
                tol: float = FOLD_TOL) -> tuple[Equilibrium, float]:
    """The torque maximum (dQ/dphi = 0) at st near phi0: secant iteration on phi, each
    trial solved by Newton from the nearest trial (the first from ``guess``)."""
    def at(phi: float, near: Equilibrium) -> tuple[Equilibrium, float]:
        eq = solve(st, phi, near.alpha, guess=near, options=options, fallback=False)
        if not eq.converged:
            raise FoldFailed(f"no equilibrium at st = {st:g}, phi = {phi:.10g}: {eq.message}")
        return eq, _sigma(eq)

    a_phi = phi0
    a_eq, a_s = at(a_phi, guess)
    b_phi = a_phi + 1e-4 * (1.0 if a_s > 0 else -1.0)  # towards the maximum: Q rises with phi
    b_eq, b_s = at(b_phi, a_eq)
    for _ in range(MAX_SECANT):
        interrupts.check()
        slope = (b_s - a_s) / (b_phi - a_phi)
        if slope == 0.0 or not math.isfinite(slope):
            raise FoldFailed(f"the stiffness dQ/dphi does not change with phi at st = {st:g}")
        scale = 1.0 + abs(slope)
        if abs(b_s) <= tol * scale:
            return b_eq, b_s
        step = -b_s / slope
        if slope > 0:  # a minimum of Q, not a maximum: not the fold sought
            raise FoldFailed(f"the fold near phi = {b_phi:.6g} at st = {st:g} is a torque minimum")
        nxt = b_phi + max(-0.5, min(0.5, step))
        a_phi, a_eq, a_s = b_phi, b_eq, b_s
        b_phi = nxt
        b_eq, b_s = at(b_phi, a_eq)
        if abs(b_phi - a_phi) <= 1e-13 * (1.0 + abs(b_phi)):
            break
    if abs(b_s) <= tol * (1.0 + abs((b_s - a_s) / (b_phi - a_phi))):
        return b_eq, b_s
    raise FoldFailed(f"the secant iteration on dQ/dphi = 0 at st = {st:g} did not converge "
                     f"(|dQ/dphi| = {abs(b_s):.1e})")


def _point(eq: Equilibrium, sigma: float) -> CurvePoint:
    return CurvePoint(st=eq.st, phi=eq.phi, Q=eq.Q, T=eq.T, P=pull(eq), alpha=eq.alpha, sigma=sigma,
                      residual=eq.residual, converged=bool(eq.converged), eq=eq)


def _start(st: float, alpha: float, options: SolverOptions) -> CurvePoint:
    """The torque maximum of the twist path at st (one half, the paper's direction), refined."""
    from .continuation import ContinuationOptions
    from .studies import paper_direction, twist_path

    br = twist_path(st, alpha, both=False, direction=paper_direction(st),
                    options=ContinuationOptions(solver=options), classify=False, topology=False)
    i = int(np.argmax(br["Q"]))
    eq = br.equilibrium(i)
    return _point(*torque_fold(st, eq, eq.phi, options))


def q_cr_curve(st_min: float = 1.05, st_max: float = 20.0, alpha: float = 1.0, *,
               at: tuple[float, ...] = (), options: SolverOptions | None = None,
               step: float = 0.05, min_step: float = 1e-6, max_step: float = 2.0) -> Curve:
    """The torque maximum Q_cr and its state as a curve over st in [st_min, st_max], landing
    exactly on every st of ``at`` (and on both ends)."""
    st_min, _, alpha = validate_inputs(st_min, 0.0, alpha)
    st_max, _, _ = validate_inputs(st_max, 0.0, alpha)
    if not 1.0 < st_min < st_max:
        raise ValueError(f"need 1 < st_min < st_max, got st_min = {st_min:g}, st_max = {st_max:g}")
    marks = sorted({float(validate_inputs(s, 0.0, alpha)[0]) for s in at} | {st_min, st_max})
    outside = [s for s in marks if not st_min <= s <= st_max]
    if outside:
        raise ValueError(f"--at values must lie in [st_min, st_max] = [{st_min:g}, {st_max:g}], got "
                         f"{', '.join(f'{s:g}' for s in outside)}")
    options = options or SolverOptions()
    t0 = time.perf_counter()
    st0 = min(max(START_ST, st_min), st_max)
    first = _start(st0, alpha, options)
    lower, upper = [s for s in marks if s < st0][::-1], [s for s in marks if s > st0]
    below, stop_lo = _follow(first, lower, -1, options, step, min_step, max_step)
    above, stop_hi = _follow(first, upper, 1, options, step, min_step, max_step)
    points = below[::-1] + [first] + above
    stops = [s for s in (stop_lo, stop_hi) if s]
    return Curve("Q_cr", alpha, points, complete=not stops, stops=stops,
                 seconds=time.perf_counter() - t0,
                 meta={"st_min": st_min, "st_max": st_max, "at": list(marks), "start_st": st0})


def _follow(first: CurvePoint, marks: list[float], direction: int, options: SolverOptions,
            step: float, min_step: float, max_step: float) -> tuple[list[CurvePoint], str]:
    """Continue the fold from ``first`` in st towards the marks (in order), landing on each.

    Pseudo-arclength in the (st, phi) plane: predict along the secant of the last two points
    (the equilibrium's unknowns extrapolated the same way), then solve sigma = 0 on the line
    through the prediction normal to it (secant in the normal coordinate). Where the curve
    is steep in phi (tight loops as st -> 1, phi ~ 1/(st - 1)) the corrector moves st at
    nearly fixed phi, where it is flat it moves phi. A step that would pass the next mark is
    shortened to land on it, with the corrector then at that st (natural in phi).
    """
    out: list[CurvePoint] = []
    if not marks:
        return out, ""
    prev2: CurvePoint | None = None
    prev = first
    h = step  # arclength in (st, phi)
    k = 0
    t0 = _first_tangent(first, direction, options)
    while k < len(marks):
        interrupts.check()
        target = marks[k]
        if prev2 is None:
            t = t0
        else:
            t = np.array([prev.st - prev2.st, prev.phi - prev2.phi])
            t /= np.linalg.norm(t)
        if t[0] * direction <= 0:  # the curve turns back in st: a fold of the fold curve
            return out, (f"the Q_cr curve turns back in st at st = {prev.st:.10g} (phi = {prev.phi:.10g}): "
                         "a fold of the critical curve")
        pred = np.array([prev.st, prev.phi]) + h * t
        land = (pred[0] - target) * direction >= 0.0
        try:
            if land:  # natural parameter at the mark
                r = (target - prev.st) / (pred[0] - prev.st)
                pred = np.array([target, prev.phi + r * (pred[1] - prev.phi)])
                eq, s = _fold_on_line(pred, np.array([0.0, 1.0]), prev, prev2, options)
            else:
                eq, s = _fold_on_line(pred, np.array([-t[1], t[0]]), prev, prev2, options)
        except FoldFailed as exc:
            h *= 0.5
            if h < min_step:
                return out, (f"the Q_cr curve stopped at st = {prev.st:.10g}: {exc} (step "
                             f"{h:.1e} below the least)")
            continue
        if (eq.st - prev.st) * direction <= 0:
            h *= 0.5
            if h < min_step:
                return out, f"the Q_cr curve turns back in st at st = {prev.st:.10g}"
            continue
        pt = _point(eq, s)
        out.append(pt)
        prev2, prev = prev, pt
        if land:
            k += 1
        h = min(max_step, h * 2.0)
    return out, ""


def _first_tangent(first: CurvePoint, direction: int, options: SolverOptions) -> np.ndarray:
    """Unit tangent (dst, dphi) of the curve at its first point, towards ``direction`` in st:
    dphi/dst = -(d sigma/d st) / (d sigma/d phi), both by central differences."""
    d = 1e-5
    eq = first.eq

    def sig(st: float, phi: float) -> float:
        e = solve(st, phi, eq.alpha, guess=eq, options=options, fallback=False)
        if not e.converged:
            raise FoldFailed(f"no equilibrium next to the first point: {e.message}")
        return _sigma(e)

    s_st = (sig(eq.st + d, eq.phi) - sig(eq.st - d, eq.phi)) / (2 * d)
    s_phi = (sig(eq.st, eq.phi + d) - sig(eq.st, eq.phi - d)) / (2 * d)
    t = np.array([1.0, -s_st / s_phi]) * direction
    return t / np.linalg.norm(t)


def _fold_on_line(pred: np.ndarray, normal: np.ndarray, prev: CurvePoint, prev2: CurvePoint | None,
                  options: SolverOptions) -> tuple[Equilibrium, float]:
    """sigma = 0 on the line pred + tau normal of the (st, phi) plane: secant in tau, each
    trial an equilibrium by Newton from the nearest trial (the first from the unknowns of the
    last two curve points extrapolated to pred)."""
    def at(tau: float, near: Equilibrium) -> tuple[Equilibrium, float]:
        st, phi = pred + tau * normal
        if st <= 1.0:
            raise FoldFailed(f"the corrector left the range st > 1 (st = {st:.6g})")
        eq = solve(float(st), float(phi), near.alpha, guess=near, options=options, fallback=False)
        if not eq.converged:
            raise FoldFailed(f"no equilibrium at st = {st:.10g}, phi = {phi:.10g}: {eq.message}")
        return eq, _sigma(eq)

    guess = prev.eq
    if prev2 is not None and prev2.eq.segments == prev.eq.segments:
        d = np.hypot(prev.st - prev2.st, prev.phi - prev2.phi)
        r = float(np.hypot(pred[0] - prev.st, pred[1] - prev.phi) / d) if d > 0 else 0.0
        u = prev.eq.unknowns + r * (prev.eq.unknowns - prev2.eq.unknowns)
        from dataclasses import replace

        guess = replace(prev.eq, unknowns=u, st=float(pred[0]), phi=float(pred[1]), left_null=None)
    a_t, (a_eq, a_s) = 0.0, at(0.0, guess)
    b_t = 1e-4
    b_eq, b_s = at(b_t, a_eq)
    for _ in range(MAX_SECANT):
        slope = (b_s - a_s) / (b_t - a_t)
        if slope == 0.0 or not math.isfinite(slope):
            raise FoldFailed("the stiffness dQ/dphi does not change across the curve")
        if abs(b_s) <= FOLD_TOL * (1.0 + abs(slope)):
            return b_eq, b_s
        step = -b_s / slope
        if abs(step) > 0.5:
            raise FoldFailed(f"the corrector would move {abs(step):.2g} off the prediction")
        a_t, a_eq, a_s = b_t, b_eq, b_s
        b_t = b_t + step
        b_eq, b_s = at(b_t, a_eq)
    raise FoldFailed(f"the secant iteration on dQ/dphi = 0 did not converge (|dQ/dphi| = {abs(b_s):.1e})")
