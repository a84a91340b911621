"""Critical curves: the folds of every control, continued in two parameters (issue 11).

A fold of a control is where one of its stiffnesses vanishes along the equilibria. Each kind
of curve is the zero set of one test function sigma, computed at an equilibrium from one
bordered linear solve with the exact shooting Jacobian (``loads.response``):

- ``Q_fold``: sigma = dQ/dphi at fixed st. Its maxima (d sigma/d phi < 0) are the torque
  maxima of the twist paths, where the rod snaps under torque control; the global one at
  each st is the paper's Q_cr (the curve ``Q_cr``, the envelope of the maxima). Where a
  maximum meets a minimum the curve turns back in st: a cusp of the twist path's Q(phi).
- ``phi_fold``: sigma = dphi/dQ at fixed st, zero where the angle-controlled Jacobian is
  singular: the phi-folds of the twist paths (snap-through under angle control) and, read
  the other way, the st-limits of the slackening paths at fixed phi (``st_fold``).
  The same set contains the branch points of the planar branch (``B1``).
- ``P_fold``: sigma = dP/dst at fixed phi: folds under pull control.

A curve lives in a plane of two imposed quantities in which its equilibria are regular:
(st, phi) for ``Q_fold`` and ``P_fold``, (st, Q) for ``phi_fold`` (phi is singular there, so
Q is imposed with phi free: the torque-controlled system). It is the zero set of the
minimally augmented system F(u; x, y) = 0, sigma(u; x, y) = 0, continued by
pseudo-arclength in the plane: predict along the secant of the last two points (the
equilibrium's unknowns extrapolated the same way), then solve sigma = 0 on the line normal
to the secant through the prediction (secant iteration in the normal coordinate, each trial
an equilibrium by Newton from the nearest one). Every requested st, every phi = k pi and
both ends of the st range are landed on exactly. A point is converged only if its
equilibrium residual is within the solver tolerance and |sigma| within ``FOLD_TOL`` of the
scale of its change across the curve.

Curves start from seeds: the torque maxima, phi-folds and pull folds of twist paths
computed at sample st (``seed_at``); a seed that lies on a curve already traced is skipped.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from valrod import interrupts
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.loads import LoadError, Response, pull, response
from valrod.equilibrium.rows import tension_row, torque_fields
from valrod.equilibrium.solver import (
    Bordering,
    Equilibrium,
    SolverOptions,
    equilibrium_from,
    newton,
    solve,
    symmetry_left_null,
    validate_inputs,
)
from valrod.paths.engine import Failed, Hit, Retry, Run, Step, StepControl, drive
from valrod.paths.kinds import Stop, StopReason
from valrod.paths.locate import illinois

FOLD_TOL = 1e-10  # |sigma| / (1 + |d sigma / d tau|) of a converged curve point
MAX_SECANT = 14
LAND_TOL = 1e-12  # relative: a curve point landed on phi = k pi has |phi - k pi| below this
PI = math.pi
SYMMETRY_TOL = 1e-9  # a state with |phi - 2 pi k| and |Q| below this is its own mirror image
MIRROR_NEAR = 1e-6  # relative: phi at Q = 0 interpolated across a step this near 2 pi k: a mirror state
FOUR_PI = 4.0 * math.pi
MAX_EXTRAPOLATION = 3.0  # a start extrapolated from the last two points at most this many chords on
MESH_RETRY = 4  # a torque-row retry refines the mesh up to this many times segments_for's count
TURN_COS = math.cos(0.2)  # a step is retried shorter if the curve turns more than 0.2 rad in it


@dataclass(frozen=True)
class FoldTest:
    """One kind of fold: its test function, and the plane (st, y) it is continued in."""

    kind: str
    y: str  # "phi", "Q" or "T": the second imposed quantity of the plane
    sigma: Callable[[Response], float]
    meaning: str
    alt: str = ""  # a second plane, tried where the first one is singular


TESTS = {
    "Q_fold": FoldTest("Q_fold", "T", lambda r: r.dQ_dphi, "dQ/dphi = 0 at fixed st (torque control)",
                       alt="phi"),
    "phi_fold": FoldTest("phi_fold", "Q", lambda r: r.dphi_dQ,
                         "dphi/dQ = 0 at fixed st (angle control; st-limits at fixed phi)", alt="T"),
    "P_fold": FoldTest("P_fold", "phi", lambda r: r.dP_dst, "dP/dst = 0 at fixed phi (pull control)",
                       alt="Q"),
}


class FoldFailed(RuntimeError):
    """A curve point could not be computed (says why)."""


@dataclass
class CurvePoint:
    """One point of a critical curve: the fold's state and its loads (scaled as everywhere).

    ``dsigma_dphi`` (Q_fold only) tells a torque maximum (< 0) from a minimum (> 0)."""

    st: float
    phi: float
    Q: float
    T: float
    P: float
    alpha: float
    sigma: float
    residual: float
    converged: bool
    eq: Equilibrium = field(repr=False, compare=False)
    landed: str = ""  # "st" or "phi" when the point was landed on a requested value
    dsigma_dphi: float = math.nan
    slope: float = field(default=math.nan, repr=False, compare=False)  # d sigma / d tau across the curve
    image: bool = False  # the mirror image of a computed state (``eq`` is that state)

    @property
    def extremum(self) -> str:
        if not math.isfinite(self.dsigma_dphi) or self.dsigma_dphi == 0.0:
            return ""
        return "max" if self.dsigma_dphi < 0 else "min"

    def to_dict(self) -> dict[str, Any]:
        d = {"st": self.st, "phi": self.phi, "Q": self.Q, "T": self.T, "P": self.P, "alpha": self.alpha,
             "sigma": self.sigma, "residual": self.residual, "converged": self.converged,
             "landed": self.landed or None, "image": self.image}
        if self.extremum:
            d["extremum"] = self.extremum
        return d


@dataclass
class Curve:
    """A critical curve: its kind, its points in continuation order, and how each end ended."""

    kind: str
    alpha: float
    points: list[CurvePoint]
    complete: bool
    stops: list[StopReason]  # why it ended where it did not reach its range's end (none: complete)
    seconds: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)

    def column(self, name: str) -> np.ndarray:
        return np.array([getattr(p, name) for p in self.points], dtype=float)

    def at(self, st: float) -> list[CurvePoint]:
        """The points landed on exactly this st (a curve may cross an st more than once)."""
        return [p for p in self.points if p.st == st and p.landed == "st"]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "alpha": self.alpha, "complete": self.complete,
                "stops": [r.to_dict() for r in self.stops],
                "seconds": self.seconds, **self.meta, "points": [p.to_dict() for p in self.points]}


# ------------------------------------------------------------------ equilibria in a plane
def _coords(test: FoldTest, eq: Equilibrium) -> np.ndarray:
    return np.array([eq.st, eq.phi if test.y == "phi" else eq.Q if test.y == "Q" else eq.T])


def _equilibrium_at(test: FoldTest, st: float, y: float, near: Equilibrium,
                    options: SolverOptions) -> Equilibrium:
    """The equilibrium at (st, y) nearest ``near`` (Newton from it): y = phi, or y = Q with phi
    free (the torque row), the state then re-solved at its phi."""
    if st <= 1.0:
        raise FoldFailed(f"the corrector left the range st > 1 (st = {st:.6g})")
    if test.y == "phi":
        eq = solve(st, y, near.alpha, guess=near, options=options)
    else:
        eq = _torque_row(near, st, y, options, load=test.y)
    if not eq.converged:
        raise FoldFailed(f"no equilibrium at st = {st:.10g}, {test.y} = {y:.10g}: {eq.message}")
    return eq


def _torque_row(near: Equilibrium, st: float, Q: float, options: SolverOptions,
                segments: int | None = None, load: str = "Q") -> Equilibrium:
    """Newton at (st, Q) with phi free (the row M1(0) = Q; with ``load`` "T" the row
    F1(1) = T instead), from ``near``: its phase condition and unfolding direction from
    ``near``, on its mesh or a finer one (``segments``, else as many as the axial force
    needs, ``shooting.segments_for``)."""
    u0 = near.unknowns.copy()
    need = sh.segments_for(float(np.linalg.norm(u0[0:3])), st)
    seg = segments or max(near.segments, need)
    w = near.left_null if near.left_null is not None and near.left_null.size == u0.size else None
    if seg != near.segments:
        try:
            u0 = sh.remesh(u0, near.st, near.alpha, near.segments, seg, options.integration)
        except sh.IntegrationError as exc:
            raise FoldFailed(f"the state at st = {near.st:.10g} could not be remeshed: {exc}") from exc
        w = None
    n = u0.size
    if w is None:  # with phi free: the symmetry's, not a phi-fold's (symmetry_left_null)
        ev = sh.evaluate(u0, st, near.phi, near.alpha, seg, options.integration)
        if not ev.ok or ev.jac_u is None:
            raise FoldFailed(f"the Jacobian at st = {st:.10g} could not be computed: {ev.message}")
        w = symmetry_left_null(ev.jac_u, ev.column("phi"))
    if load == "Q":
        bord = Bordering(u_ref=u0, g=sh.phase_direction(u0), w=w, free="phi", lam_pred=near.phi,
                         **torque_fields(u0, Q))
    else:
        bord = Bordering(u_ref=u0, g=sh.phase_direction(u0), w=w, free="phi", row=tension_row(Q, seg, n))
    opts = replace(options, segments=seg)
    res = newton(u0, st, near.phi, near.alpha, seg, bord, opts)
    eq = equilibrium_from(res, near.alpha, opts)
    if (not eq.converged and res.residual <= 10 * options.tol and segments is None
            and seg < min(64, MESH_RETRY * need)):
        # the bordered system met the tolerance but the state's own residual did not (the
        # conditioning of the shooting on this mesh): once more on a mesh twice as fine, but
        # not beyond MESH_RETRY times the need (the curve keeps its mesh, so every retry would
        # otherwise ratchet it up to 64 segments: 'chart --st-min 1.1' took 232 s so, 136 s)
        return _torque_row(near, st, Q, options, segments=min(64, MESH_RETRY * need, 2 * seg), load=load)
    return eq


def _test_value(test: FoldTest, eq: Equilibrium) -> tuple[float, Response]:
    """sigma at eq, and the load response it came from."""
    try:
        r = response(eq)
        value = test.sigma(r)
    except (LoadError, np.linalg.LinAlgError) as exc:
        raise FoldFailed(f"the test function of {test.kind} could not be computed: {exc}") from exc
    if not math.isfinite(value):
        raise FoldFailed(f"the test function of {test.kind} is not finite at st = {eq.st:.10g}")
    return value, r


def _sigma(test: FoldTest, eq: Equilibrium) -> float:
    return _test_value(test, eq)[0]


def _extrapolated(prev: CurvePoint, prev2: CurvePoint | None, test: FoldTest, xy: np.ndarray) -> Equilibrium:
    """A start for Newton at xy: the unknowns of the last two curve points extrapolated."""
    if prev2 is None or prev2.eq.segments != prev.eq.segments:
        return prev.eq
    a, b = _coords(test, prev2.eq), _coords(test, prev.eq)
    d = float(np.linalg.norm(b - a))
    if d == 0.0:
        return prev.eq
    r = float(np.dot(xy - b, b - a) / d**2)
    if abs(r) > MAX_EXTRAPOLATION:
        # the last two points are close (the step was cut and is growing again): their
        # difference is mostly noise, largest along the near-null directions (a tight loop's
        # sliding), and r times it a start Newton diverges from
        return prev.eq
    u = prev.eq.unknowns + r * (prev.eq.unknowns - prev2.eq.unknowns)
    phi = prev.eq.phi + r * (prev.eq.phi - prev2.eq.phi)
    # keep the unfolding direction of prev: next to a phi-fold the smallest singular vector of
    # the Jacobian is the fold's, not the symmetry's, and would make the bordered system singular
    return replace(prev.eq, unknowns=u, st=float(xy[0]), phi=float(phi))


def _on_line(test: FoldTest, origin: np.ndarray, normal: np.ndarray, start: Equilibrium,
             options: SolverOptions, max_move: float = 0.5,
             slope0: float = math.nan) -> tuple[Equilibrium, float, float, Response]:
    """sigma = 0 on the line origin + tau normal: secant in tau, each trial an equilibrium by
    Newton from the nearest trial; the first step by Newton with ``slope0`` (the slope at the
    last curve point) when given. Returns (state, sigma, d sigma / d tau, the state's load
    response)."""
    def at(tau: float, near: Equilibrium) -> tuple[Equilibrium, float, Response]:
        x, y = origin + tau * normal
        eq = _equilibrium_at(test, float(x), float(y), near, options)
        return (eq, *_test_value(test, eq))

    a_t = 0.0
    a_eq, a_s, a_r = at(a_t, start)
    b_t = 1e-4 * (1.0 + abs(float(np.dot(origin, normal))) * 1e-2)
    if math.isfinite(slope0) and slope0 != 0.0:
        if abs(a_s) <= FOLD_TOL * (1.0 + abs(slope0)):
            return a_eq, a_s, slope0, a_r
        b_t = -a_s / slope0
        if not 1e-9 < abs(b_t) <= max_move:
            b_t = math.copysign(min(max(abs(b_t), 1e-6), max_move), b_t)
        b_eq, b_s, b_r = at(b_t, a_eq)
    else:
        # a blind first probe: next to a fold of the plane's own control there may be no
        # equilibrium on one side of the point (at alpha = 2 the P_fold curve at st = 20 lies
        # within 1e-4 in phi of a phi-fold), so the other side and shorter probes are tried
        b_t, (b_eq, b_s, b_r) = _probe(lambda t: at(t, a_eq), b_t)
    for _ in range(MAX_SECANT):
        interrupts.check()
        slope = (b_s - a_s) / (b_t - a_t)
        if slope == 0.0 or not math.isfinite(slope):
            raise FoldFailed(f"the test function of {test.kind} does not change across the curve")
        if abs(b_s) <= FOLD_TOL * (1.0 + abs(slope)):
            return b_eq, b_s, slope, b_r
        step = -b_s / slope
        if abs(b_t + step) > max_move:
            raise FoldFailed(f"the corrector would move {abs(b_t + step):.2g} off the prediction")
        a_t, a_eq, a_s = b_t, b_eq, b_s
        b_t = b_t + step
        b_eq, b_s, b_r = at(b_t, a_eq)
    raise FoldFailed(f"the secant iteration on sigma = 0 ({test.kind}) did not converge "
                     f"(|sigma| = {abs(b_s):.1e})")


def _probe(at: Callable[[float], tuple[Equilibrium, float, Response]],
           t: float) -> tuple[float, tuple[Equilibrium, float, Response]]:
    """The first of at(t), at(-t), at(t / 100), at(-t / 100) that has an equilibrium (the
    last one's FoldFailed if none has)."""
    for tau in (t, -t, 0.01 * t):
        try:
            return tau, at(tau)
        except FoldFailed:
            pass
    return -0.01 * t, at(-0.01 * t)


def _point(test: FoldTest, eq: Equilibrium, sigma: float, slope: float, normal: np.ndarray,
           landed: str = "", resp: Response | None = None) -> CurvePoint:
    # d sigma/d phi: the gradient of sigma is normal to the curve, so its part along the
    # plane's y is the slope across the curve times the normal's y part; in the (st, T)
    # plane that is d sigma/dT at fixed st, times dT/dphi along the twist path
    ds_dphi = math.nan
    if test.kind == "Q_fold":
        ds_dphi = slope * float(normal[1]) / float(np.dot(normal, normal))
        if test.y == "T":
            try:
                ds_dphi *= (resp if resp is not None else response(eq)).dT_dphi
            except (LoadError, np.linalg.LinAlgError):
                ds_dphi = math.nan
    return CurvePoint(st=eq.st, phi=eq.phi, Q=eq.Q, T=eq.T, P=pull(eq), alpha=eq.alpha, sigma=sigma,
                      residual=eq.residual, converged=bool(eq.converged), eq=eq, landed=landed,
                      dsigma_dphi=ds_dphi, slope=slope)


def refine(test: FoldTest, eq: Equilibrium, options: SolverOptions, along: str = "y") -> CurvePoint:
    """The curve point next to the equilibrium ``eq``: sigma = 0 solved along the line of the
    plane through it in which only ``along`` ("y" at fixed st, or "st" at fixed y) moves."""
    xy = _coords(test, eq)
    normal = np.array([0.0, 1.0]) if along == "y" else np.array([1.0, 0.0])
    found, s, slope, r_eq = _on_line(test, xy, normal, eq, options)
    return _point(test, found, s, slope, normal, landed="st" if along == "y" else "", resp=r_eq)


# ------------------------------------------------------------------ continuation of a curve
@dataclass(frozen=True)
class Marks:
    """Values a curve lands on: st marks (and the range's ends), phi = k pi."""

    st: tuple[float, ...]
    st_min: float
    st_max: float
    phi_step: float = PI  # phi marks k * phi_step (0: none)


def follow(test: FoldTest, first: CurvePoint, direction: int, marks: Marks, options: SolverOptions,
           step: float = 0.05, min_step: float = 1e-7, max_step: float = 1.0,
           start_tangent: np.ndarray | None = None) -> tuple[list[CurvePoint], StopReason]:
    """Continue the curve from ``first`` along ``direction`` (+1: st increasing at the start)
    until it leaves [st_min, st_max] (landing on the end) or closes on itself. Returns the
    points after ``first`` (landed marks included, in order) and why it stopped: ``bound``
    (it left the range), ``retraced`` (it closed on itself), ``symmetric`` (it reached its
    own mirror state), ``interrupted``, or ``step_too_small`` (the plane is singular there).
    Steps (in the plane's units) start at ``step``, are halved after a failure down to
    ``min_step`` and grow x1.6 after a success up to ``_step_cap``."""
    out: list[CurvePoint] = []
    try:  # the first tangent's equilibria may be interrupted too
        tangent = (start_tangent if start_tangent is not None
                   else direction * _first_tangent(test, first, options))
        system = _CurveSystem(test, first, tangent, marks, options, step, max_step, out)
        # no point budget: a curve ends on its range, its mirror state, itself or a singular point
        run = Run(system, StepControl(step, min_step, rules=((math.inf, 1.6),)), [_Landed()],
                  max_points=sys.maxsize)
        for p in drive(run, first):
            out.append(p)
    except interrupts.Interrupted as exc:  # keep the points so far (the flag stays set)
        return out, interrupted(test.kind, exc.signum, out[-1] if out else first)
    return out, run.stop


class _Landed:
    """The marks a step of a fold curve landed on, as the step's events in their order (the
    step lands them, ``_CurveSystem.advance``: one that cannot be landed on fails the step)."""

    label = "landed"
    terminal = False  # an end of the curve among them: ``_CurveSystem.stop_at``

    def hits(self, prev: CurvePoint, step: Step[CurvePoint]) -> list[Hit[CurvePoint]]:
        return [Hit(p, self, float(i)) for i, p in enumerate(step.data)]

    def stop(self, hit: Hit[CurvePoint]) -> StopReason:
        raise NotImplementedError("a landing is not terminal: _CurveSystem.stop_at ends the curve at one")


class _CurveSystem:
    """A fold curve in its plane on ``engine.drive`` (``follow``): a step of h predicts along
    the tangent, corrects on the normal line (``_on_line``, at most h / 2 off the prediction)
    and lands on the marks between its ends; where the corrector fails at the least step the
    curve goes on in its other plane (once a point), from the first step again."""

    def __init__(self, test: FoldTest, first: CurvePoint, tangent: np.ndarray, marks: Marks,
                 options: SolverOptions, step: float, max_step: float, points: list[CurvePoint]) -> None:
        self.test, self.first, self.marks, self.options = test, first, marks, options
        self.step, self.max_step = step, max_step
        self.points = points  # after first, as the driver yields them (``follow`` appends them)
        self.t = tangent / np.linalg.norm(tangent)  # the unit tangent at the last point
        self.prev2: CurvePoint | None = None  # the point before the last
        self.origin = _coords(test, first.eq)  # in the current plane
        self.travelled = 0.0  # the chords' length so far
        self.switched_at: CurvePoint | None = None  # the point where the plane was switched
        self.closed = False  # the last step came back to the start: the curve closes on itself

    def limit(self, prev: CurvePoint, h: float) -> float:
        """At most ``_step_cap`` from prev (the first step, and the first in a new plane, are
        ``step``, below it)."""
        return min(_step_cap(self.test, self.max_step, prev), h)

    def advance(self, prev: CurvePoint, h: float) -> Step[CurvePoint] | Failed:
        """The step of h from prev with its landed marks (``data``); Failed "corrector",
        "turn" (the curve turns more than 0.2 rad within it) or "landing" (a mark between
        prev and the new point could not be landed on), ``detail`` the FoldFailed."""
        test, t = self.test, self.t
        p0 = _coords(test, prev.eq)
        pred = p0 + h * t
        normal = np.array([-t[1], t[0]])
        try:
            eq, s, slope, r_eq = _on_line(test, pred, normal, _extrapolated(prev, self.prev2, test, pred),
                                          self.options, max_move=0.5 * h, slope0=prev.slope)
        except FoldFailed as exc:
            return Failed("corrector", exc)
        new = _point(test, eq, s, slope, normal, resp=r_eq)
        chord = _coords(test, eq) - p0
        if float(np.dot(chord, t)) < TURN_COS * float(np.linalg.norm(chord)):
            return Failed("turn")
        try:
            landed = _landings(test, prev, new, self.marks, self.options)
        except FoldFailed as exc:
            return Failed("landing", exc)
        # a step across the curve's own mirror state, where it could not be landed on (a
        # singular state: neither plane is regular there): beyond it the curve is its image,
        # so only the marks landed on this side of it are kept
        crossing = not any(_symmetric(p) for p in landed) and _crosses_mirror(prev, new, self.prev2)
        if crossing:
            landed = [p for p in landed if p.Q * prev.Q > 0.0]
        return Step(new, h, 0, data=landed, stop=self._beyond(prev, new, crossing))

    def _beyond(self, prev: CurvePoint, new: CurvePoint, crossing: bool) -> StopReason | None:
        """The end of a step whose point is not kept: across the mirror state, or out of the
        range without a landing on its end (the curve started on one: a seed at st_max)."""
        if crossing:
            return StopReason(Stop.SYMMETRIC, f"the {self.test.kind} curve crosses its mirror state at "
                              f"phi = {_centre(new):.10g} between st = {prev.st:.10g}, Q = "
                              f"{prev.Q:.3g} and st = {new.st:.10g}, Q = {new.Q:.3g}")
        if not self.marks.st_min <= new.st <= self.marks.st_max:
            return _left(self.test, new)
        return None

    def stuck(self, prev: CurvePoint, h: float, failure: Failed) -> StopReason | tuple[CurvePoint, float]:
        if failure.why == "turn":
            return StopReason(Stop.STEP_TOO_SMALL, f"the {self.test.kind} curve turns too sharply "
                              f"to follow at st = {prev.st:.10g}, phi = {prev.phi:.10g}")
        if failure.why == "corrector" and self.test.alt and self.switched_at is not prev:
            return self._switch(prev, failure.detail)
        return _stuck(self.test, prev, f"{failure.detail} (step {h:.1e} below the least)",
                      [self.first, *self.points])

    def _switch(self, prev: CurvePoint, exc: FoldFailed) -> StopReason | tuple[CurvePoint, float]:
        """Singular in this plane: go on in the other one from the same point."""
        self.test = replace(self.test, y=self.test.alt, alt=self.test.y)
        try:
            self.t = _reoriented(self.test, prev, self.prev2, self.t, self.options)
        except FoldFailed as exc2:
            return _stuck(self.test, prev, f"{exc}; in the (st, {self.test.y}) plane: {exc2}",
                          [self.first, *self.points])
        prev = replace(prev, slope=math.nan)
        self.switched_at = prev
        self.origin = _coords(self.test, self.first.eq)
        return prev, self.step

    def keep(self, prev: CurvePoint, step: Step[CurvePoint]) -> CurvePoint:
        """The new point; the length travelled and the tangent carried on to it."""
        new = step.point
        p0, p1 = _coords(self.test, prev.eq), _coords(self.test, new.eq)
        self.travelled += float(np.linalg.norm(p1 - p0))
        self.closed = (self.prev2 is not None and self.travelled > 4 * step.h
                       and float(np.linalg.norm(p1 - self.origin)) < step.h)
        before = None if self.prev2 is None or self.switched_at is prev else _coords(self.test, self.prev2.eq)
        self.t = next_tangent(before, p0, p1, self.t)
        self.prev2 = prev
        return new

    def stop_at(self, p: CurvePoint, located: bool) -> StopReason | None:
        """At a landed mark: the end of the range, or the curve's own mirror state; at a step's
        point: back at the start."""
        if not located:
            closes = StopReason(Stop.RETRACED, f"the {self.test.kind} curve closes on itself")
            return closes if self.closed else None
        if _symmetric(p):
            return StopReason(Stop.SYMMETRIC, f"the {self.test.kind} curve reached its own mirror "
                              f"state at st = {p.st:.10g}, phi = {p.phi:.10g}")
        if p.st in (self.marks.st_min, self.marks.st_max) and p.landed == "st":
            return _left(self.test, p)
        return None

    def budget(self, count: int) -> StopReason:
        return StopReason(Stop.MAX_POINTS, f"the {self.test.kind} curve took {count} points")

    def locate_failed(self, prev: CurvePoint, step: Step[CurvePoint], labels: str) -> str:
        return f"the {self.test.kind} curve's {labels} could not be located"


def _step_cap(test: FoldTest, max_step: float, p: CurvePoint) -> float:
    """The longest step from p: ``max_step`` in the plane's units, and in the (st, T) plane a
    tenth of |T| where that is more (T grows as 1/(st - 1)^2 towards the tight loops, where
    the curve runs nearly along T)."""
    return max(max_step, 0.1 * abs(p.T)) if test.y == "T" else max_step


def _stuck(test: FoldTest, prev: CurvePoint, why: str, side: Sequence[CurvePoint] = ()) -> StopReason:
    """The stop of a curve that cannot go on from prev; ``symmetric`` if it got there by
    reaching its own mirror state (``side``: its points so far, prev last)."""
    if side and _reaches_mirror(side):
        return StopReason(Stop.SYMMETRIC, f"the {test.kind} curve reaches its mirror state at phi = "
                          f"{_centre(prev):.10g} from st = {prev.st:.10g}, Q = {prev.Q:.3g}, where it "
                          f"cannot go on ({why})")
    return StopReason(Stop.STEP_TOO_SMALL,
                      f"the {test.kind} curve stopped at st = {prev.st:.10g}, phi = {prev.phi:.10g}: {why}")


def _reaches_mirror(side: Sequence[CurvePoint]) -> bool:
    """Whether a curve that cannot go on from its last point has run into its own mirror
    state (phi = 2 pi k, Q = 0) there: that point is at 2 pi k to ``MIRROR_NEAR``, its |Q|
    small (1e-2 of 1 + |T|) and falling, and st along the last points linear in Q^2 (even,
    as through a mirror state) so that the fits of ``_crossing`` agree to 1e-6."""
    end = side[-1]
    if abs(end.phi - _centre(end)) > MIRROR_NEAR * (1.0 + abs(end.phi)) or end.Q == 0.0:
        return False
    if abs(end.Q) > 1e-2 * (1.0 + abs(end.T)):
        return False
    x = _crossing(side)
    return x["status"] == "extrapolated" and x["error"]["st"] <= 1e-6 * (1.0 + abs(x["st"]))


def _left(test: FoldTest, p: CurvePoint) -> StopReason:
    return StopReason(Stop.BOUND, f"the {test.kind} curve reached the end of its range at st = {p.st:.10g}")


def interrupted(kind: str, signum: int, last: CurvePoint | None = None, at: str = "") -> StopReason:
    """The stop of a curve cut by a signal: where (its last point, or ``at``), and that its
    points so far are kept."""
    where = f" at st = {last.st:.10g}, phi = {last.phi:.10g}" if last is not None else at
    return StopReason(Stop.INTERRUPTED, f"the {kind} curve was interrupted by "
                      f"{interrupts.signal_name(signum)}{where}; the points so far are kept")


def _crosses_mirror(a: CurvePoint, b: CurvePoint, before: CurvePoint | None = None) -> bool:
    """Whether the step from a to b passes through a mirror state (phi = 2 pi k, Q = 0): Q
    changes sign, and phi interpolated in Q to Q = 0 (through ``before``, a and b where
    ``before`` is on a's side, else along the chord) is 2 pi k to ``MIRROR_NEAR`` plus 1e-4
    of the chord. Through its mirror state phi - 2 pi k is odd in Q along a curve, so the
    interpolation misses it by the cube of the step (1e-6 on the P_fold curves, a tenth of
    the tolerance); a curve that crosses Q = 0 elsewhere misses it by its distance from
    2 pi k (a crossing missed is only traced through, one taken wrongly would complete the
    curve by a false image, so the tolerance is kept tight)."""
    if not a.Q * b.Q < 0.0:
        return False
    pts = [a, b] if before is None or not before.Q * a.Q > 0.0 or before.Q == a.Q else [before, a, b]
    phi = 0.0
    for i, p in enumerate(pts):  # Lagrange's interpolation in Q, at Q = 0
        w = 1.0
        for j, q in enumerate(pts):
            if j != i:
                w *= q.Q / (q.Q - p.Q)
        phi += w * p.phi
    chord = math.sqrt((b.st - a.st) ** 2 + (b.phi - a.phi) ** 2 + (b.Q - a.Q) ** 2)
    return abs(phi - _centre(a)) <= MIRROR_NEAR * (1.0 + abs(phi)) + 1e-4 * chord


def _symmetric(p: CurvePoint) -> bool:
    """A state its own image under phi -> 4 pi k - phi, Q -> -Q (phi = 2 pi k and Q = 0): a
    curve through it goes on as the mirror image of the part before it."""
    if p.landed != "phi":
        return False
    return (abs(p.phi - _centre(p)) <= SYMMETRY_TOL * (1.0 + abs(p.phi))
            and abs(p.Q) <= SYMMETRY_TOL * (1.0 + abs(p.T)))


def _reoriented(test: FoldTest, prev: CurvePoint, prev2: CurvePoint | None, t_old: np.ndarray,
                options: SolverOptions) -> np.ndarray:
    """The unit tangent at prev in the plane of ``test``, pointing the way the curve went:
    along the chord from prev2 to prev in the new coordinates (or, without prev2, the st
    direction of the old tangent)."""
    t = _first_tangent(test, prev, options)
    if prev2 is not None:
        chord = _coords(test, prev.eq) - _coords(test, prev2.eq)
        return t if float(np.dot(t, chord)) >= 0 else -t
    return t if t[0] * t_old[0] >= 0 else -t


def _tangent_at_end(p0: np.ndarray, p1: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """The unit tangent at p1 of the circle through p0 and p1 tangent to t0 at p0 (the chord
    turned by the angle it makes with t0): second order where the chord is only first."""
    c = (p1 - p0) / np.linalg.norm(p1 - p0)
    cos = float(np.clip(np.dot(c, t0), -1.0, 1.0))
    t1 = 2.0 * cos * c - t0  # t0 reflected in the chord
    return t1 / np.linalg.norm(t1)


# The tangent carried along a curve: the circle of ``_tangent_at_end`` reflects the old
# tangent in the chord, so an error in the first tangent comes back with its sign flipped
# at every step and never decays (0.06 rad on the P_fold curve from st = 2 to 20: every
# other prediction missed, the steps fell to 0.004 and the curve took 8134 points and
# 510 s). Averaged with the tangent of the last three points, which holds no memory, the
# error halves at each step. Where the two differ by more than DAMP_ANGLE the three points
# do not resolve the curve (a sharp turn: the phi_fold curve at st -> 3, phi -> 2 pi, where
# the chord lengths differ fivefold), and the circle's tangent alone is kept; so it is where
# they agree within DAMP_MIN, the size of the three points' own error on these curves
# (1e-5 to 2e-3 rad on the phi_fold curve from st = 2 to the tight loops at 1.1). There the
# average would gain nothing, and the states of a tight loop are fixed along its slide only
# to about 3e-8 in T by their residual: the landed fold at st = 1.1 moved by that much when
# 1e-5 rad changed the predictions (slow test against `critical`).
DAMP_ANGLE = 0.1
DAMP_MIN = 3e-3


def next_tangent(before: np.ndarray | None, p0: np.ndarray, p1: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """The tangent at p1 of a curve followed from p0 (tangent t0 there; ``before`` the
    point before p0, if any): the circle's, averaged with the three points' where they
    differ by between ``DAMP_MIN`` and ``DAMP_ANGLE``."""
    t_circle = _tangent_at_end(p0, p1, t0)
    if before is None:
        return t_circle
    t_three = _tangent_of_three(before, p0, p1, t_circle)
    cos = float(np.dot(t_circle, t_three))
    if cos < math.cos(DAMP_ANGLE) or cos > math.cos(DAMP_MIN):
        return t_circle
    t = t_circle + t_three
    return t / np.linalg.norm(t)


def _tangent_of_three(a: np.ndarray, b: np.ndarray, c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The unit tangent at c of the parabola through a, b, c (in chord length), pointing
    the way from b to c (``t`` where the points cannot tell)."""
    h1, h2 = float(np.linalg.norm(b - a)), float(np.linalg.norm(c - b))
    if h1 == 0.0 or h2 == 0.0:
        return _tangent_at_end(b, c, t)
    d = (h1 + 2.0 * h2) / (h2 * (h1 + h2)) * (c - b) - h2 / (h1 * (h1 + h2)) * (b - a)
    nrm = float(np.linalg.norm(d))
    if not nrm > 0.0:
        return _tangent_at_end(b, c, t)
    d = d / nrm
    return d if float(np.dot(d, c - b)) >= 0.0 else -d


def _first_tangent(test: FoldTest, first: CurvePoint, options: SolverOptions) -> np.ndarray:
    """Unit tangent (dst, dy) of the curve at its first point, st increasing:
    normal to the gradient of sigma, both components by central differences."""
    eq = first.eq
    xy = _coords(test, eq)
    d = 1e-5

    def sig(x: float, y: float) -> float:
        return _sigma(test, _equilibrium_at(test, x, y, eq, options))

    g = np.array([(sig(xy[0] + d, xy[1]) - sig(xy[0] - d, xy[1])) / (2 * d),
                  (sig(xy[0], xy[1] + d) - sig(xy[0], xy[1] - d)) / (2 * d)])
    t = np.array([-g[1], g[0]])
    if t[0] < 0:
        t = -t
    return t / np.linalg.norm(t)


def _landings(test: FoldTest, a: CurvePoint, b: CurvePoint, marks: Marks,
              options: SolverOptions) -> list[CurvePoint]:
    """The curve points between a and b on every st mark and phi mark they bracket, in order."""
    found: list[tuple[float, CurvePoint]] = []
    lo, hi = sorted((a.st, b.st))
    for s in sorted(set(marks.st) | {marks.st_min, marks.st_max}):
        if s != a.st and (lo < s < hi or s == b.st):
            r = (s - a.st) / (b.st - a.st)
            found.append((r, _land_st(test, a, b, s, options)))
    symmetric_phi: set[float] = set()
    if test.y == "Q" and a.Q * b.Q <= 0.0 and a.Q != 0.0:
        # the (st, Q) plane: a crossing of Q = 0 at phi = 2 pi k is a symmetric state, which
        # the line Q = 0 finds exactly (phi is nearly flat along the curve there)
        p = _land_q0(test, a, b, options)
        if p is not None:
            found.append(((0.0 - a.Q) / (b.Q - a.Q), p))
            symmetric_phi.add(p.phi)
    if marks.phi_step > 0:
        k_lo, k_hi = sorted((a.phi / marks.phi_step, b.phi / marks.phi_step))
        for k in range(math.floor(k_lo) + 1, math.floor(k_hi) + 1):
            if k <= k_lo:
                continue
            target = k * marks.phi_step
            if target in symmetric_phi:
                continue
            r = (target - a.phi) / (b.phi - a.phi)
            p = _land_phi(test, a, b, target, options)
            if p is not None and p.dsigma_dphi == 0.0 and a.dsigma_dphi * b.dsigma_dphi > 0.0:
                # landed at fixed phi, p has no slope across the curve in phi; between two
                # points of one kind of extremum it is that kind (d sigma/d phi is continuous)
                p = replace(p, dsigma_dphi=a.dsigma_dphi + r * (b.dsigma_dphi - a.dsigma_dphi))
            if p is not None:
                found.append((r, p))
    return [p for _, p in sorted(found, key=lambda rp: rp[0])]


def _land_st(test: FoldTest, a: CurvePoint, b: CurvePoint, st: float, options: SolverOptions) -> CurvePoint:
    """The curve point at exactly st, between a and b: sigma = 0 at fixed st."""
    r = (st - a.st) / (b.st - a.st)
    ya, yb = _coords(test, a.eq)[1], _coords(test, b.eq)[1]
    xy = np.array([st, ya + r * (yb - ya)])
    start = _extrapolated(b, a, test, xy)
    normal = np.array([0.0, 1.0])
    try:
        eq, s, slope, r_eq = _on_line(test, xy, normal, start, options, max_move=abs(yb - ya) + 1e-3)
    except FoldFailed:
        eq, s, slope, r_eq = _on_line(test, xy, normal, a.eq if r < 0.5 else b.eq, options,
                                max_move=abs(yb - ya) + 1e-3)
    return _point(test, eq, s, slope, normal, landed="st", resp=r_eq)


def _land_q0(test: FoldTest, a: CurvePoint, b: CurvePoint, options: SolverOptions) -> CurvePoint | None:
    """The curve point at Q = 0 between a and b, if it is a symmetric state (phi a multiple of
    2 pi to ``SYMMETRY_TOL``), landed as phi = 2 pi k."""
    p = _at_fixed_y(test, a, b, 0.0, options)
    if p is None or abs(p.phi - _centre(p)) > SYMMETRY_TOL * (1.0 + abs(p.phi)):
        return None
    return p


def _at_fixed_y(test: FoldTest, a: CurvePoint, b: CurvePoint, y: float,
                options: SolverOptions) -> CurvePoint | None:
    """The curve point between a and b where the plane's second coordinate is y (sigma = 0
    solved along st at that y), landed as "phi"; None if the corrector fails."""
    ya, yb = _coords(test, a.eq)[1], _coords(test, b.eq)[1]
    r = (y - ya) / (yb - ya)
    xy = np.array([a.st + r * (b.st - a.st), y])
    normal = np.array([1.0, 0.0])
    try:
        eq, s, slope, r_eq = _on_line(test, xy, normal, _extrapolated(b, a, test, xy), options,
                                max_move=abs(b.st - a.st) + 1e-3)
    except FoldFailed:
        return None
    return _point(test, eq, s, slope, normal, landed="phi", resp=r_eq)


def _land_phi(test: FoldTest, a: CurvePoint, b: CurvePoint, phi: float,
              options: SolverOptions) -> CurvePoint | None:
    """The curve point at phi (exactly in the (st, phi) plane; in the others by the secant
    method along the chord of a and b, to ``LAND_TOL``)."""
    if test.y == "phi":
        return _at_fixed_y(test, a, b, phi, options)
    pa, pb = _coords(test, a.eq), _coords(test, b.eq)
    chord = pb - pa
    normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
    # secant iteration on g(r) = phi - target along the chord (r = 0 at a, 1 at b), each
    # trial a corrector from the last one; g is smooth, so it converges superlinearly
    pts = [(0.0, a.phi - phi, a.eq, a.slope), (1.0, b.phi - phi, b.eq, b.slope)]
    r = -pts[0][1] / (pts[1][1] - pts[0][1])
    for _ in range(MAX_SECANT):
        if not -0.5 <= r <= 1.5:
            return None
        xy = pa + r * chord
        near = min(pts, key=lambda q: abs(q[0] - r))
        start = near[2] if near[2] is not a.eq and near[2] is not b.eq else _extrapolated(b, a, test, xy)
        try:
            eq, s, slope, r_eq = _on_line(test, xy, normal, start, options,
                                    max_move=float(np.linalg.norm(chord)), slope0=near[3])
        except FoldFailed:
            return None
        g = eq.phi - phi
        if abs(g) <= LAND_TOL * (1.0 + abs(phi)):
            return _point(test, eq, s, slope, normal, landed="phi", resp=r_eq)
        pts = sorted(pts, key=lambda q: abs(q[1]))[:1] + [(r, g, eq, slope)]
        (r0, g0, _, _), (r1, g1, _, _) = pts
        if g1 == g0:
            return None
        r = r1 - g1 * (r1 - r0) / (g1 - g0)
    return None


# ------------------------------------------------------------------ seeds and whole charts
def seeds_from_path(br: Any, options: SolverOptions,
                    kinds: Sequence[str] = tuple(TESTS)) -> dict[str, list[Equilibrium]]:
    """Equilibria next to each fold of each kind on a twist path (a Branch at fixed st): its
    located torque maxima and minima, its phi-folds, and the rows between which dP/dst
    changes sign."""
    out: dict[str, list[Equilibrium]] = {k: [] for k in TESTS}
    for sp in br.special_points:
        if sp.kind in ("Q_max", "Q_min"):
            out["Q_fold"].append(br.equilibrium(sp.index))
        elif sp.kind == "fold":
            out["phi_fold"].append(br.equilibrium(sp.index))
    prev: tuple[Equilibrium, Response] | None = None
    for i in range(len(br) if "P_fold" in kinds else 0):  # a response per row: only when asked
        try:
            eq = br.equilibrium(i)
            r = response(eq)
        except (LoadError, ValueError, RuntimeError):
            prev = None
            continue
        # dP/dst changes sign through zero, not through a pole at a phi-fold (where the
        # compliance dphi/dQ changes sign too)
        if (prev is not None and prev[1].dP_dst * r.dP_dst < 0 and prev[1].dphi_dQ * r.dphi_dQ > 0
                and eq.status.name != "STRAIGHT"):
            out["P_fold"].append(eq if abs(r.dP_dst) < abs(prev[1].dP_dst) else prev[0])
        prev = (eq, r)
    return out


def _unrefined(eq: Equilibrium) -> CurvePoint:
    """A fold located on a seed path, as a curve point (not refined: its sigma unknown)."""
    return CurvePoint(st=eq.st, phi=eq.phi, Q=eq.Q, T=eq.T, P=math.nan, alpha=eq.alpha, sigma=math.nan,
                      residual=eq.residual, converged=False, eq=eq)


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-6 * (1.0 + abs(a))


def _on_curve(p: CurvePoint, curve: Curve, mirror: bool = True) -> bool:
    """Whether the state of p, or an image of it under the symmetries of the equilibria, lies
    on the curve (landed at its st): phi -> phi + 4 pi k (the same end frame) and, with
    ``mirror``, phi -> -phi, Q -> -Q (DESIGN.md section 4)."""
    for q in curve.at(p.st):
        if not _same(p.T, q.T):
            continue
        for sign in ((1.0, -1.0) if mirror else (1.0,)):
            k = round((p.phi - sign * q.phi) / FOUR_PI)
            if _same(p.Q, sign * q.Q) and _same(p.phi, sign * q.phi + k * FOUR_PI):
                return True
    return False


def mirror_image(curve: Curve, index: int) -> Curve:
    """The image of a curve under phi -> 4 pi - phi, Q -> -Q (its states are the mirror
    images, not stored: ``eq`` of its points is that of the original point)."""
    pts = [_image(p) for p in curve.points]
    meta = {k: v for k, v in curve.meta.items() if k != "mirror_crossings"}  # the original's
    return Curve(curve.kind, curve.alpha, pts, curve.complete, list(curve.stops), 0.0,
                 meta={**meta, "image_of": index, "symmetry": "phi -> 4 pi - phi, Q -> -Q"})


def shifted_curve(curve: Curve, offset: int) -> Curve:
    """The curve with ``image_of`` moved by offset (the curves before it in a list grew)."""
    i = curve.meta.get("image_of")
    return curve if i is None else replace(curve, meta={**curve.meta, "image_of": i + offset})


def _self_symmetric(curve: Curve) -> bool:
    """Whether the curve is its own mirror image (it holds the image of its first landed point)."""
    first = next((p for p in curve.points if p.landed == "st"), None)
    if first is None:
        return False
    img = replace(first, phi=FOUR_PI - first.phi, Q=-first.Q)
    return _on_curve(img, curve, mirror=False)


def trace(test: FoldTest, seed: CurvePoint, marks: Marks, options: SolverOptions, **kw: Any) -> Curve:
    """The whole curve through a seed point: followed both ways from it."""
    t0 = time.perf_counter()
    tangent = _first_tangent(test, seed, options)
    up, stop_up = follow(test, seed, 1, marks, options, start_tangent=tangent, **kw)
    closed = stop_up.kind is Stop.RETRACED
    stopped = interrupts.pending()
    down: list[CurvePoint] = []
    stop_down: StopReason | None = None
    if closed:  # whole already
        pass
    elif stopped is not None:
        stop_down = interrupted(test.kind, stopped, at=" before its other direction began")
    else:
        down, stop_down = follow(test, seed, -1, marks, options, start_tangent=-tangent, **kw)
    points = down[::-1] + [seed] + up
    mirrored = 0
    up_symmetric = stop_up.kind is Stop.SYMMETRIC
    down_symmetric = stop_down is not None and stop_down.kind is Stop.SYMMETRIC
    # beyond a symmetric end the curve is the image of its part so far, reversed; an end
    # that is its own image (landed on it) is not repeated, one only bracketing it is
    crossings: list[dict[str, Any]] = []
    if up_symmetric:
        end = points[-1]
        src = points[::-1][1:] if _symmetric(end) else points[::-1]
        if down_symmetric and _symmetric(points[0]):
            src = src[:-1]  # closed: the other end is its own image too
        elif down_symmetric:
            crossings.append(_crossing(points[::-1]))
        image = [_image(p, _centre(end)) for p in src]
        crossings += [] if _symmetric(end) else [_crossing(points)]
        mirrored = len(image)
        points = points + image
        closed = down_symmetric
    elif down_symmetric:
        end = points[0]
        src = points[1:][::-1] if _symmetric(end) else points[::-1]
        image = [_image(p, _centre(end)) for p in src]
        crossings += [] if _symmetric(end) else [_crossing(points[::-1])]
        mirrored = len(image)
        points = image + points
    stops = [r for r in (stop_down, stop_up) if r is not None and not r.kind.complete
             and r.kind is not Stop.RETRACED]
    return Curve(test.kind, seed.alpha, points, complete=not stops, stops=stops,
                 seconds=time.perf_counter() - t0,
                 meta={"closed": closed, "seed_st": seed.st, "mirrored_points": mirrored,
                       **({"mirror_crossings": crossings} if crossings else {})})


def _centre(p: CurvePoint) -> float:
    """The phi = 2 pi k of the mirror state next to p."""
    return 2 * PI * round(p.phi / (2 * PI))


def _crossing(side: Sequence[CurvePoint]) -> dict[str, Any]:
    """The mirror state a curve crosses without landing on it (``side`` the curve up to it,
    its last point the nearest): bracketed by that point and its image, and extrapolated.

    Where a curve passes through its mirror state S, st, T and P are even in Q along it, so
    near S they are linear in Q^2 to O(Q^4): fitted over the last points that approach S
    (|Q| falling, within ten times the last |Q|), their values at Q = 0 are S's. ``error``
    is how far the fit through those in the nearer half of their Q^2 range lies from the
    fit through all."""
    end = side[-1]
    centre = _centre(end)
    out: dict[str, Any] = {"st": end.st, "phi": centre, "Q": 0.0, "T": end.T, "P": end.P,
                           "status": "bracketed", "bracket": [_where(end), _where(_image(end, centre))]}
    near = [end]
    for p in reversed(side[:-1]):
        if not abs(near[-1].Q) < abs(p.Q) <= 10.0 * abs(end.Q):
            break
        near.append(p)
    if len(near) < 3:
        return out
    q2 = np.array([p.Q * p.Q for p in near])
    half = q2 <= 0.5 * (q2.min() + q2.max())  # the nearer half of the Q^2 range (>= 2 points)
    error = {}
    for name in ("st", "T", "P"):
        y = np.array([getattr(p, name) for p in near])
        every = float(np.polyfit(q2, y, 1)[1])
        nearer = float(np.polyfit(q2[half], y[half], 1)[1])
        out[name], error[name] = every, abs(every - nearer)
    out.update(status="extrapolated", error=error, fitted_points=len(near))
    return out


def _image(p: CurvePoint, centre: float = 2 * PI) -> CurvePoint:
    """The point of the mirror state (phi -> 2 centre - phi, Q -> -Q, centre a multiple of
    2 pi); ``eq`` stays the original's."""
    return replace(p, phi=2.0 * centre - p.phi, Q=-p.Q, dsigma_dphi=-p.dsigma_dphi, image=not p.image)


def envelope(curves: Sequence[Curve], marks: Sequence[float]) -> Curve:
    """Q_cr(st): at each st mark, the largest torque maximum among the Q_fold curves."""
    points: list[CurvePoint] = []
    for st in marks:
        cands = [p for c in curves if c.kind == "Q_fold" for p in c.at(st) if p.extremum == "max"]
        if cands:
            best = max(cands, key=lambda p: p.Q)
            points.append(_in_twist_range(best))  # the same configuration, phi >= 0
    alpha = curves[0].alpha if curves else math.nan
    missing = [s for s in marks if s not in [p.st for p in points]]
    stops = ([StopReason(Stop.LOCATE_FAILED, "no torque maximum found at st = "
                         + ", ".join(f"{s:g}" for s in missing))] if missing else [])
    return Curve("Q_cr", alpha, points, complete=not missing, stops=stops, seconds=0.0)


# ------------------------------------------------------------------ Q_cr switches
SWITCH_TOL = 1e-12  # relative: the two maxima at a located switch agree to this (Illinois in st)
MAX_SWITCH = 40


def _point_on(curve: Curve, p: CurvePoint) -> int | None:
    """The index in ``curve`` of the point landed at p's st with p's Q (an envelope point)."""
    return next((i for i, q in enumerate(curve.points)
                 if q.landed == "st" and q.st == p.st and q.Q == p.Q), None)


def on_maximum(p: CurvePoint) -> bool:
    """Whether a Q_fold point is on a stretch of torque maxima (a point landed on phi = k pi
    does not tell a maximum from a minimum: it is taken with its neighbours)."""
    return p.extremum == "max" or (p.landed == "phi" and not p.extremum)


def _max_run(curve: Curve, i: int, towards: float) -> list[CurvePoint]:
    """The torque maxima of ``curve`` from its point i on, in continuation order, while st
    moves towards ``towards`` (until the extremum changes, st turns back, or it passes)."""
    pts = curve.points
    start = pts[i]
    for step in (1, -1):
        run = [start]
        j = i + step
        while 0 <= j < len(pts) and on_maximum(pts[j]):
            q = pts[j]
            if (q.st - run[-1].st) * (towards - start.st) <= 0.0:
                break
            run.append(q)
            if (q.st - towards) * (start.st - towards) <= 0.0:
                break
            j += step
        if len(run) > 1:
            return run
    return [start]


def _on_run(run: list[CurvePoint], st: float, options: SolverOptions) -> CurvePoint | None:
    """The torque maximum of a run of curve points at exactly st (None outside the run): landed
    between the two points that bracket it (on the computed state for an image point, then
    mirrored, the centre of its mirror being halfway between its phi and its state's)."""
    for a, b in zip(run, run[1:]):
        if min(a.st, b.st) <= st <= max(a.st, b.st) and a.image == b.image:
            if st == a.st and a.landed:
                return replace(a, landed="switch")
            p = _land_st(TESTS["Q_fold"], a, b, st, options)
            if a.image:
                p = _image(p, 0.5 * (a.phi + a.eq.phi))
            return replace(p, landed="switch")
    return None


def locate_switch(curves: Sequence[Curve], a: CurvePoint, b: CurvePoint,
                  options: SolverOptions) -> tuple[CurvePoint, CurvePoint] | None:
    """Where Q_cr changes branch between its points a and b (from different Q_fold curves):
    the st at which the two branches' torque maxima are equal, by the Illinois method on
    Q_a(st) - Q_b(st), each value two landings at fixed st. Returns the two maxima there (a's
    branch, b's branch), or None if the branches do not overlap in st with a sign change."""
    def runs() -> tuple[list[CurvePoint], list[CurvePoint]] | None:
        found = []
        for p, other in ((a, b), (b, a)):
            for c in curves:
                if c.kind != "Q_fold":
                    continue
                i = _point_on(c, p)
                if i is not None:
                    found.append(_max_run(c, i, other.st))
                    break
            else:
                return None
        return found[0], found[1]

    pair = runs()
    if pair is None:
        return None
    ra, rb = pair
    lo = max(min(p.st for p in ra), min(p.st for p in rb))
    hi = min(max(p.st for p in ra), max(p.st for p in rb))
    if not lo < hi:
        return None
    # a first bracket from the curves' own points (linear in st between them), then exact
    knots = sorted({p.st for p in ra + rb if lo <= p.st <= hi} | {lo, hi})

    def linear(run: list[CurvePoint], st: float) -> float:
        pts = sorted(run, key=lambda p: p.st)
        return float(np.interp(st, [p.st for p in pts], [p.Q for p in pts]))

    g_lin = [linear(ra, s) - linear(rb, s) for s in knots]
    k = next((k for k in range(len(knots) - 1) if g_lin[k] * g_lin[k + 1] <= 0.0), None)
    if k is None:
        return None

    Pair = tuple[CurvePoint, CurvePoint]

    def trial(st: float, lo: Pair | None, hi: Pair | None) -> tuple[float, Pair] | None:
        try:
            pa, pb = _on_run(ra, st, options), _on_run(rb, st, options)
        except FoldFailed:
            return None
        if pa is None or pb is None:
            return None
        return pa.Q - pb.Q, (pa, pb)

    # the linear bracket may be off by a knot where the curves' points are sparse: the exact
    # differences at the knots, from it outwards, until two neighbours change sign
    exact: dict[int, tuple[float, Pair] | None] = {}

    def at_knot(j: int) -> tuple[float, Pair] | None:
        if j not in exact:
            exact[j] = trial(knots[j], None, None)
        return exact[j]

    for j in sorted(range(len(knots) - 1), key=lambda j: abs(j - k)):
        e0, e1 = at_knot(j), at_knot(j + 1)
        if e0 is not None and e1 is not None and e0[0] * e1[0] <= 0.0:
            x0, x1 = knots[j], knots[j + 1]
            break
    else:
        return None
    scale = 1.0 + abs(e0[1][0].Q)
    root = illinois(trial, x0, e0[0], x1, e1[0], xtol=1e-3 * SWITCH_TOL * (1.0 + abs(x1)),
                    gtol=SWITCH_TOL * scale, max_iter=MAX_SWITCH, pa=e0[1], pb=e1[1], retry_midpoint=False)
    return root.payload if root.converged else None


def with_switches(q_cr: Curve, curves: Sequence[Curve], options: SolverOptions) -> Curve:
    """Q_cr with every change of branch between consecutive points located (``locate_switch``):
    the two maxima at the switch are inserted (``landed`` "switch") and listed in
    ``meta["switches"]``; a switch that could not be located is listed as bracketed."""
    points: list[CurvePoint] = []
    switches: list[dict[str, Any]] = []
    for a, b in zip(q_cr.points, q_cr.points[1:]):
        points.append(a)
        if _branch_of_curves(curves, a) == _branch_of_curves(curves, b):
            continue
        found = locate_switch(curves, a, b, options)
        if found is None:
            switches.append({"status": "bracketed", "bracket": [_where(a), _where(b)]})
            continue
        pa, pb = (_in_twist_range(p) for p in found)
        switches.append({"status": "converged", "st": pa.st, "Q": pa.Q, "Q_difference": pa.Q - pb.Q,
                         "before": _where(pa), "after": _where(pb), "bracket": [_where(a), _where(b)]})
        points += [pa, pb]
    if q_cr.points:
        points.append(q_cr.points[-1])
    return replace(q_cr, points=points, meta={**q_cr.meta, "switches": switches})


def _in_twist_range(p: CurvePoint) -> CurvePoint:
    """The same configuration with phi >= 0 (phi + 4 pi k), as the envelope lists it."""
    return p if p.phi >= 0 else replace(p, phi=p.phi + FOUR_PI * math.ceil(-p.phi / FOUR_PI))


def _branch_of_curves(curves: Sequence[Curve], p: CurvePoint) -> int:
    return next((i for i, c in enumerate(curves) if c.kind == "Q_fold" and _point_on(c, p) is not None), -1)


def b1_curve(alpha_min: float, alpha_max: float, alpha_at: Sequence[float] = (1.0,), *,
             options: SolverOptions | None = None, step: float = 0.1, st_max: float = 20.0,
             st_min: float = 1.0) -> Curve:
    """B1(alpha): the st where the planar branch phi = 0 (Q = 0) meets the phi_fold set, the
    branch point from which the spatial branch leaves, landing on every alpha of ``alpha_at``.

    At each alpha the planar state's torsional compliance dphi/dQ (zero at a singular
    angle-controlled Jacobian) is solved for st by the secant method, from the previous
    alpha's st extrapolated. Where B1 leaves [``st_min``, ``st_max``] (as alpha falls, the
    planar branch stays stable ever longer) the curve ends: a note says between which alpha.
    The ``alpha_at`` outside [alpha_min, alpha_max] are not on it. From alpha = 1 (or the
    nearest end) each side steps to the grid ``step`` apart through the marks, on
    ``engine.drive`` (``_B1System``)."""
    options = options or SolverOptions()
    t0 = time.perf_counter()
    marks = sorted({float(a) for a in alpha_at if alpha_min <= a <= alpha_max} | {alpha_min, alpha_max})
    start = min(max(1.0, alpha_min), alpha_max)
    grid = _grid(alpha_min, alpha_max, marks, step, start)
    points: list[CurvePoint] = []
    stops: list[StopReason] = []
    notes: list[str] = []
    for side in (grid[1], grid[0]):
        system = _B1System(TESTS["phi_fold"], options, st_min, st_max, side[1:], notes)
        stop = _b1_side(system, side[0])
        if stop is not None:
            stops.append(stop)
        points.extend(system.kept if side is grid[1] else system.kept[::-1])
        if interrupts.pending() is not None:
            break
    points.sort(key=lambda p: p.alpha)
    uniq: list[CurvePoint] = []
    for p in points:
        if not uniq or p.alpha != uniq[-1].alpha:
            uniq.append(p)
    stops = list({r.message: r for r in stops}.values())  # both sides may stop at their common start
    notes = list(dict.fromkeys(notes))
    return Curve("B1", math.nan, uniq, complete=not stops, stops=stops, seconds=time.perf_counter() - t0,
                 meta={"alpha_min": alpha_min, "alpha_max": alpha_max, "alpha_at": marks, "st_min": st_min,
                       "st_max": st_max, "notes": notes})


B1_LEAST_STEP = 1e-3  # alpha: a failed step of the B1 curve this long or shorter ends it


def _b1_side(system: _B1System, start: float) -> StopReason | None:
    """One side of the B1 curve from its point at ``start``: the stop if it failed or was
    interrupted (None: it reached the end of the grid or left the st range). Its points in
    the range are ``system.kept``."""
    first = system.first(start)
    if isinstance(first, StopReason):
        return first
    end = system.stop_at(first, False)
    if end is None:
        # the step grows without bound after a success (``limit`` brings it to the next alpha
        # ahead) and is halved after a failure (the midpoint); a failed step of B1_LEAST_STEP
        # or less ends the side: halved, it is at most half of it, below the float just above
        control = StepControl(math.inf, math.nextafter(0.5 * B1_LEAST_STEP, math.inf),
                              rules=((math.inf, math.inf),))
        # no point budget: the grid is finite, and so are the midpoints before a stop
        run = Run(system, control, max_points=sys.maxsize)
        try:
            for _ in drive(run, first):
                pass
        except interrupts.Interrupted as exc:  # keep the points so far (the flag stays set)
            return interrupted("B1", exc.signum, at=f" at alpha = {system.upcoming:g}")
        end = run.stop
    return end if end.kind in (Stop.LOCATE_FAILED, Stop.INTERRUPTED) else None


class _B1System:
    """One side of the B1 curve on ``engine.drive``: the step h is in alpha, to the next alpha
    ahead (the grid's, or one a failed step aimed at), or halved, to the midpoint between the
    last point and it; each point solved at its alpha from the st extrapolated along the
    side's last two points. The range's notes go to ``notes`` (both sides')."""

    def __init__(self, test: FoldTest, options: SolverOptions, st_min: float, st_max: float,
                 ahead: Sequence[float], notes: list[str]) -> None:
        self.test, self.options, self.st_min, self.st_max = test, options, st_min, st_max
        self.ahead = list(ahead)  # the alphas still to reach, nearest first
        self.history: list[CurvePoint] = []  # the points computed on this side (they give the guesses)
        self.kept: list[CurvePoint] = []  # those in [st_min, st_max]
        self.notes = notes
        self.upcoming = self.ahead[0] if self.ahead else math.nan  # the alpha the next step tries
        self.inside = f"{st_min:g} <= st <= {st_max:g}"

    def first(self, alpha: float) -> CurvePoint | StopReason:
        """The side's first point (no step to halve: a failure ends the side)."""
        while (stopped := interrupts.pending()) is None:
            try:
                pt = self._at(alpha, self._guess(alpha))
            except interrupts.Interrupted:
                continue
            except FoldFailed as exc:
                if interrupts.pending() is None:
                    return StopReason(Stop.LOCATE_FAILED, f"B1 stopped at alpha = {alpha:g}: {exc}")
                continue
            self.history.append(pt)
            return pt
        return interrupted("B1", stopped, at=f" at alpha = {alpha:g}")

    def _guess(self, alpha: float) -> float:
        """The st B1's secant starts from at alpha: 3 (in the range) first, then the last
        point's st, then the last two points' extrapolated linearly in alpha."""
        prev = self.history
        if not prev:
            return min(max(3.0, self.st_min), self.st_max)
        if len(prev) == 1:
            return prev[-1].st
        return (prev[-1].st + (alpha - prev[-1].alpha) * (prev[-1].st - prev[-2].st)
                / (prev[-1].alpha - prev[-2].alpha))

    def _at(self, alpha: float, st_guess: float) -> CurvePoint:
        """The point of B1 at alpha, its secant in st from st_guess."""
        near = solve(max(st_guess, 1.0 + 1e-6), 0.0, alpha, options=self.options)
        return _b1_at(self.test, alpha, st_guess, near, self.options)

    def _alpha(self, prev: CurvePoint, h: float) -> float:
        """The alpha a step h from prev goes to: the next one ahead if h reaches it, else (h
        halved after a failure) the midpoint between prev and it."""
        a = self.ahead[0]
        return a if h >= abs(a - prev.alpha) else 0.5 * (a + prev.alpha)

    def limit(self, prev: CurvePoint, h: float) -> float:
        return abs(self._alpha(prev, h) - prev.alpha)

    def advance(self, prev: CurvePoint,
                h: float) -> Step[CurvePoint] | Retry[CurvePoint] | Failed | StopReason:
        """The point at the step's alpha (Failed: ``detail`` that alpha); a stop if its guess
        leaves the range the side is in; a retry where a stop signal cut it (the driver's
        next safe point ends the side)."""
        a = self._alpha(prev, h)
        guess = self._guess(a)
        if self.kept and not self.st_min <= guess <= self.st_max:
            return self._leaves(a)
        try:
            pt = self._at(a, guess)
        except interrupts.Interrupted:
            return Retry(prev)
        except FoldFailed as exc:
            if interrupts.pending() is not None:  # the start's twist path was cut by it
                return Retry(prev)
            if a != self.ahead[0]:
                self.ahead.insert(0, a)  # a failed midpoint: reached later, from nearer
            self.upcoming = 0.5 * (self.ahead[0] + prev.alpha)
            return Failed(str(exc), detail=a)
        return Step(pt, h, 0)

    def stuck(self, prev: CurvePoint, h: float, failure: Failed) -> StopReason:
        return StopReason(Stop.LOCATE_FAILED, f"B1 stopped at alpha = {failure.detail:g}: {failure.why}")

    def keep(self, prev: CurvePoint, step: Step[CurvePoint]) -> CurvePoint:
        p = step.point
        if p.alpha == self.ahead[0]:
            self.ahead.pop(0)
        self.history.append(p)
        self.upcoming = self.ahead[0] if self.ahead else math.nan
        return p

    def stop_at(self, p: CurvePoint, located: bool) -> StopReason | None:
        """The range's notes at p (the side's last point so far) and the side's ends: it
        leaves the range, stays outside moving away from it, or reaches the grid's end."""
        prev = self.history
        if self.st_min <= p.st <= self.st_max:
            if not self.kept and len(prev) > 1:
                self.notes.append(f"B1 enters the range {self.inside} between alpha = {prev[-2].alpha:g} "
                                  f"(st = {prev[-2].st:.6g}) and alpha = {p.alpha:g} (st = {p.st:.6g})")
            self.kept.append(p)
        elif self.kept:
            return self._leaves(p.alpha, f" (st = {p.st:.6g})")
        elif len(prev) == 1:
            self.notes.append(f"B1 is outside the range {self.inside} at alpha = {p.alpha:g} "
                              f"(st = {p.st:.6g})")
        elif self._away(p.st) >= self._away(prev[-2].st):
            return StopReason(Stop.BOUND, f"B1 moves away from the range {self.inside} at alpha = "
                              f"{p.alpha:g}")
        return None if self.ahead else StopReason(Stop.BOUND, f"B1 reached alpha = {p.alpha:g}")

    def _away(self, st: float) -> float:
        return max(self.st_min - st, st - self.st_max, 0.0)

    def _leaves(self, alpha: float, at: str = "") -> StopReason:
        last = self.kept[-1]
        note = (f"B1 leaves the range {self.inside} between alpha = {last.alpha:g} (st = {last.st:.6g}) "
                f"and alpha = {alpha:g}{at}")
        self.notes.append(note)
        return StopReason(Stop.BOUND, note)

    def budget(self, count: int) -> StopReason:
        return StopReason(Stop.MAX_POINTS, f"B1 took {count} points")

    def locate_failed(self, prev: CurvePoint, step: Step[CurvePoint], labels: str) -> str:
        return f"B1's {labels} could not be located"


def _grid(lo: float, hi: float, marks: Sequence[float], step: float,
          start: float) -> tuple[list[float], list[float]]:
    """Values from start up to hi and down to lo, at most ``step`` apart, through every mark."""
    def side(a: float, b: float) -> list[float]:
        pts = sorted({a, b} | {m for m in marks if min(a, b) <= m <= max(a, b)})
        out = [pts[0]]
        for x in pts[1:]:
            base = out[-1]
            n = max(1, math.ceil((x - base) / step - 1e-12))
            out.extend(round(base + (x - base) * (i + 1) / n, 12) for i in range(n - 1))
            out.append(x)
        return out
    up = side(start, hi)
    down = side(lo, start)[::-1]
    return down, up


def _b1_at(test: FoldTest, alpha: float, st0: float, near: Equilibrium, options: SolverOptions) -> CurvePoint:
    def at(st: float, guess: Equilibrium) -> tuple[Equilibrium, float]:
        eq = solve(st, 0.0, alpha, guess=replace(guess, alpha=alpha, st=st), options=options)
        if not eq.converged:  # far from the guess: from the planar closed form at st
            eq = solve(st, 0.0, alpha, options=options)
        if not eq.converged or abs(eq.Q) > 1e-8:
            raise FoldFailed(f"no planar equilibrium at st = {st:.10g}: {eq.message}")
        return eq, _sigma(test, eq)

    def loose(eq: Equilibrium, sigma: float) -> bool:
        # the compliance sigma is of the size alpha st away from B1 (a straight rod's), and so
        # is its noise: at large st it stagnates above FOLD_TOL (1 + |slope|), and is measured
        # against that size instead
        return abs(sigma) <= FOLD_TOL * (1.0 + alpha * eq.st)

    def point(eq: Equilibrium, sigma: float, slope: float) -> CurvePoint:
        within = abs(sigma) <= FOLD_TOL * (1.0 + abs(slope)) or loose(eq, sigma)
        return CurvePoint(st=eq.st, phi=0.0, Q=eq.Q, T=eq.T, P=pull(eq), alpha=alpha, sigma=sigma,
                          residual=eq.residual, converged=bool(eq.converged) and within, eq=eq,
                          landed="alpha", slope=slope)

    a_st, (a_eq, a_s) = st0, at(st0, near)
    b_st = st0 + 1e-4
    b_eq, b_s = at(b_st, a_eq)
    best: tuple[Equilibrium, float, float] | None = None
    for _ in range(3 * MAX_SECANT):
        slope = (b_s - a_s) / (b_st - a_st)
        if slope == 0.0 or not math.isfinite(slope):
            raise FoldFailed("the compliance does not change with st on the planar branch")
        best = min(best or (b_eq, b_s, slope), (b_eq, b_s, slope), key=lambda e: abs(e[1]))
        if abs(b_s) <= FOLD_TOL * (1.0 + abs(slope)):
            return point(b_eq, b_s, slope)
        if abs(b_st - a_st) <= 1e-12 * b_st:
            break  # the secant stands still: its best point, if that is within the noise
        step = max(-0.5, min(0.5, -b_s / slope))
        a_st, a_eq, a_s = b_st, b_eq, b_s
        b_st = b_st + step
        if b_st <= 1.0:
            raise FoldFailed("the secant left st > 1")
        b_eq, b_s = at(b_st, a_eq)
    best = min(best or (b_eq, b_s, slope), (b_eq, b_s, slope), key=lambda e: abs(e[1]))
    found = point(*best)
    if found.converged:  # the noise floor of sigma at large st
        return found
    raise FoldFailed(f"the secant on the planar compliance did not converge (|sigma| = {abs(best[1]):.1e} "
                     f"at best, at st = {best[0].st:.10g})")


@dataclass
class Chart:
    """Every critical curve of one alpha over [st_min, st_max], and where they were seeded."""

    alpha: float
    curves: list[Curve]
    seeds: list[float]
    seconds: float
    meta: dict[str, Any] = field(default_factory=dict)

    def of(self, kind: str) -> list[Curve]:
        return [c for c in self.curves if c.kind == kind]

    def only(self, kinds: Sequence[str]) -> Chart:
        """The chart with the curves of ``kinds`` alone, in their order; each mirror image
        points at its curve's new index (``image_of``; None if that curve was left out).
        ``st_fold`` asked for and not traced gives the ``phi_fold`` curves again as such."""
        keep = [(i, c) for i, c in enumerate(self.curves) if c.kind in kinds]
        if ST_FOLD in kinds and not self.of(ST_FOLD) and self.of("phi_fold"):
            # right after the last phi_fold curve kept (B1 stays last)
            last = max(i for i, c in enumerate(self.curves) if c.kind == "phi_fold")
            at = sum(1 for i, _ in keep if i <= last)
            keep[at:at] = [(i, as_st_fold(c)) for i, c in enumerate(self.curves) if c.kind == "phi_fold"]
        index = {(i, c.kind): j for j, (i, c) in enumerate(keep)}
        curves = [c if c.meta.get("image_of") is None else
                  replace(c, meta={**c.meta, "image_of": index.get((c.meta["image_of"], c.kind))})
                  for _, c in keep]
        return replace(self, curves=curves)

    def to_dict(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "seeds": self.seeds, "seconds": self.seconds, **self.meta,
                "curves": [c.to_dict() for c in self.curves], "codim2": codim2(self)}


def codim2(ch: Chart) -> list[dict[str, Any]]:
    """The codimension-two points of the chart's curves, in curve order:

    - ``cusp`` (Q_fold): a torque maximum meets a minimum, the curve turning back in st.
      Located exactly where the meeting state is symmetric (phi = 2 pi k, Q = 0: the
      maximum meets its own mirror image); otherwise bracketed by the two curve points
      between which the extremum changes.
    - ``mirror_state``: a curve reaches its own mirror state (phi = 2 pi k, Q = 0) where it
      cannot be landed on, and is completed by its image: st, T, P extrapolated in Q^2
      (``_crossing``), with the bracket of its last point and that point's image.
    - ``end``: a curve stops inside the range at a singular point (``stop`` its kind,
      ``reason`` why: most often a fold of one control meets a fold of another, where both
      planes of the curve are singular).
    - ``switch`` (Q_cr): the torque maximum changes branch between two st marks (bracketed).
    """
    out: list[dict[str, Any]] = []
    for i, c in enumerate(ch.curves):
        if c.meta.get("image_of") is not None:
            continue
        if c.kind == "Q_fold":
            for a, b in zip(c.points, c.points[1:]):
                if _symmetric(b) and a.extremum and a.extremum != _after(c, b).extremum:
                    out.append({"kind": "cusp", "curve": i, "status": "converged", **_where(b)})
                elif a.extremum and b.extremum and a.extremum != b.extremum and not _symmetric(a):
                    out.append({"kind": "cusp", "curve": i, "status": "bracketed", **_where(a),
                                "bracket": [_where(a), _where(b)]})
        out += [{"kind": "mirror_state", "curve": i, "status": "bracketed", **x}
                for x in c.meta.get("mirror_crossings", [])]
        for stop in c.stops:
            if stop.kind is not Stop.INTERRUPTED:  # a signal's cut is not a point of the curve
                out.append({"kind": "end", "curve": i, "status": "stopped", "stop": str(stop.kind),
                            "reason": stop.message})
        if c.kind == "Q_cr" and "switches" in c.meta:
            out += [{"kind": "switch", "curve": i, **sw} for sw in c.meta["switches"]]
        elif c.kind == "Q_cr":
            marks = [p for p in c.points if p.landed == "st"]
            for a, b in zip(marks, marks[1:]):
                if _branch_of(ch, a) != _branch_of(ch, b):
                    out.append({"kind": "switch", "curve": i, "status": "bracketed",
                                "bracket": [_where(a), _where(b)]})
    return out


def _after(c: Curve, p: CurvePoint) -> CurvePoint:
    i = c.points.index(p)
    return c.points[i + 1] if i + 1 < len(c.points) else p


def _where(p: CurvePoint) -> dict[str, float]:
    return {"st": p.st, "phi": p.phi, "Q": p.Q, "T": p.T, "P": p.P}


def _branch_of(ch: Chart, p: CurvePoint) -> int:
    """The Q_fold curve a Q_cr point came from (its index in the chart)."""
    for i, c in enumerate(ch.curves):
        if c.kind == "Q_fold" and any(q.st == p.st and q.Q == p.Q and q.landed == "st" for q in c.points):
            return i
    return -1


#: The st a chart lands on unless told: the column heads of the paper's Table 2 (tests check
#: them against ``valrod.paper.published.TABLE2_ST``), where the paper tabulates Q_cr, T_max.
DEFAULT_MARKS = (1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)


def default_marks(st_min: float, st_max: float) -> list[float]:
    """The st of DEFAULT_MARKS in [st_min, st_max]."""
    return [s for s in DEFAULT_MARKS if st_min <= s <= st_max]


def default_seeds(st_min: float, st_max: float) -> list[float]:
    """The st of the twist paths that seed a chart unless told: 2 and 10 where in the range
    (one path each side of st = 3, where the folds change character), else the middle."""
    return [s for s in (2.0, 10.0) if st_min <= s <= st_max] or [0.5 * (st_min + st_max)]


ST_FOLD = "st_fold"


def as_st_fold(curve: Curve) -> Curve:
    """A phi_fold curve read the other way: the st-limits of the slackening paths at fixed
    phi (``st_fold``). At a phi-fold of the twist path at fixed st the Jacobian at fixed
    (st, phi) is singular, which is also the condition for st to turn back along the
    slackening path at fixed phi: the two are one set of (st, phi), landed on phi = k pi."""
    stops = [StopReason(r.kind, r.message.replace("phi_fold", ST_FOLD)) for r in curve.stops]
    return replace(curve, kind=ST_FOLD, stops=stops, meta={**curve.meta, "same_set_as": "phi_fold"})


@dataclass
class _Doing:
    """What a chart was doing (for the message of an interrupt)."""

    doing: str


def _chart_range(st_min: float, st_max: float, alpha: float) -> tuple[float, float, float]:
    """st_min, st_max and alpha of a chart, checked (ValueError naming the problem)."""
    st_min, _, alpha = validate_inputs(st_min, 0.0, alpha)
    st_max, _, _ = validate_inputs(st_max, 0.0, alpha)
    if not 1.0 < st_min < st_max:
        raise ValueError(f"need 1 < st_min < st_max, got st_min = {st_min:g}, st_max = {st_max:g}")
    return st_min, st_max, alpha


def _chart_kinds(kinds: Sequence[str]) -> list[str]:
    """The test functions a chart traces for the curve kinds asked (st_fold: phi_fold's)."""
    unknown = [k for k in kinds if k not in TESTS and k != ST_FOLD]
    if unknown:
        raise ValueError(f"unknown curve kind {unknown[0]!r}: choose from {', '.join(TESTS)}, {ST_FOLD}")
    return [k for k in TESTS if k in kinds or (k == "phi_fold" and ST_FOLD in kinds)]


def _chart_marks(st_min: float, st_max: float, alpha: float, at: Sequence[float],
                 seed_at: Sequence[float]) -> tuple[list[float], list[float]]:
    """The st every curve lands on (``at`` and the ends) and the st of the seeding twist paths
    (``seed_at``, else ``at``, else the middle of the range), checked to lie in the range."""
    marks_st = sorted({float(validate_inputs(s, 0.0, alpha)[0]) for s in at} | {st_min, st_max})
    outside = [s for s in marks_st if not st_min <= s <= st_max]
    if outside:
        raise ValueError(f"--at values must lie in [st_min, st_max] = [{st_min:g}, {st_max:g}], got "
                         f"{', '.join(f'{s:g}' for s in outside)}")
    seeds = sorted({float(s) for s in seed_at} or set(at) or {0.5 * (st_min + st_max)})
    bad = [s for s in seeds if not st_min <= s <= st_max]
    if bad:
        raise ValueError(f"seed st values must lie in [{st_min:g}, {st_max:g}], got "
                         f"{', '.join(f'{s:g}' for s in bad)}")
    return marks_st, seeds


def _trace_seeds(kind: str, eqs: Sequence[Equilibrium], st: float, curves: list[Curve], failures: list[str],
                 marks: Marks, options: SolverOptions, asked: list[str], where: _Doing) -> None:
    """Each seed of ``kind`` found on the twist path at st that is on no curve traced yet:
    refined, traced both ways, and appended to ``curves`` with its mirror image (a seed that
    cannot be refined is a line of ``failures``)."""
    test = TESTS[kind]
    for eq in eqs:
        if any(_on_curve(_unrefined(eq), c) for c in curves if c.kind == kind):
            continue  # a fold of a curve traced already (or of its mirror image)
        if not curves:
            where.doing = (f"while refining a {kind} seed found on the twist path at st = {st:g}, "
                           "before a curve was begun")
        try:
            seed = refine(test, eq, options, along="y")
        except FoldFailed as exc:
            failures.append(f"a {kind} seed at st = {st:g}, phi = {eq.phi:.6g} could not be refined: {exc}")
            continue
        if any(_on_curve(seed, c) for c in curves if c.kind == kind):
            continue
        where.doing = f"while tracing the {', '.join(asked)} curves"
        curve = trace(test, seed, marks, options)
        curves.append(curve)
        if not _self_symmetric(curve):
            curves.append(mirror_image(curve, len(curves) - 1))
        interrupts.check()


def chart(st_min: float = 1.2, st_max: float = 20.0, alpha: float = 1.0, *, at: Sequence[float] = (),
          seed_at: Sequence[float] = (), kinds: Sequence[str] = ("Q_fold", "phi_fold"),
          options: SolverOptions | None = None, phi_step: float = PI,
          done: Callable[[float], Any] | None = None) -> Chart:
    """The critical curves of the VAL elastica at alpha over st in [st_min, st_max].

    Twist paths at the ``seed_at`` st (default: the ``at`` st, or the middle of the range)
    give the seeds; each seed not on a curve already traced is refined and traced both ways.
    Every curve lands on each st of ``at``, on both ends, and on phi = k ``phi_step``. The
    ``Q_cr`` envelope is added when ``Q_fold`` is among the kinds; ``st_fold`` gives the
    phi_fold curves read the other way (``as_st_fold``)."""
    st_min, st_max, alpha = _chart_range(st_min, st_max, alpha)
    asked, kinds = list(kinds), _chart_kinds(kinds)
    marks_st, seeds = _chart_marks(st_min, st_max, alpha, at, seed_at)
    marks = Marks(tuple(sorted(set(marks_st) | set(seeds))), st_min, st_max, phi_step)
    options = options or SolverOptions()
    t0 = time.perf_counter()
    from valrod.paths.continuation import ContinuationOptions
    from valrod.studies.loading import paper_direction, twist_path

    curves: list[Curve] = []
    failures: list[str] = []
    meta = {"st_min": st_min, "st_max": st_max, "at": marks_st, "failures": failures}

    def named(ch: Chart) -> Chart:  # the phi_fold curves again as st_fold, as phi_fold only if asked
        return ch.only([*asked, *(["Q_cr"] if "Q_fold" in asked else [])]) if ST_FOLD in asked else ch

    where = _Doing(f"before the twist path at st = {seeds[0]:g} that seeds the curves was begun")
    try:
        for st in seeds:
            interrupts.check()
            if not curves:
                where.doing = (f"while tracing the twist path at st = {st:g} that seeds the curves, "
                               "before a curve was begun")
            br = twist_path(st, alpha, both=False, direction=paper_direction(st),
                            options=ContinuationOptions(solver=options), classify=False, topology=False)
            interrupts.check()  # an interrupted seed path is not a whole one: its seeds would be missing
            if not br.meta.get("complete"):
                why = "; ".join(str(s.get("message", s)) for s in br.meta.get("stop", []))
                failures.append(f"the twist path at st = {st:g} that seeds the curves did not return to "
                                f"the planar state ({why}): the folds beyond its end give no seeds")
            for kind, eqs in seeds_from_path(br, options, kinds).items():
                if kind in kinds:
                    _trace_seeds(kind, eqs, st, curves, failures, marks, options, asked, where)
            if done is not None:
                done(st)
    except interrupts.Interrupted as exc:
        # the curves so far (the last one cut where it was); no Q_cr: the envelope of an
        # unfinished set of Q_fold curves is not the torque maximum
        raise interrupts.Interrupted(exc.signum, partial=named(Chart(
            alpha, curves, seeds, time.perf_counter() - t0,
            meta={**meta, "interrupted": f"{exc} {where.doing}"}))) from None
    if "Q_fold" in kinds:  # Q_cr first: the images point one further
        try:
            q_cr = with_switches(envelope(curves, marks_st), curves, options)
        except interrupts.Interrupted as exc:  # the Q_fold curves are whole: keep them
            raise interrupts.Interrupted(exc.signum, partial=named(Chart(
                alpha, curves, seeds, time.perf_counter() - t0,
                meta={**meta, "interrupted": f"{exc} while locating the switches of Q_cr"}))) from None
        curves = [q_cr] + [shifted_curve(c, 1) for c in curves]
    return named(Chart(alpha, curves, seeds, time.perf_counter() - t0, meta=meta))



# ------------------------------------------------------------------ files
CSV_COLUMNS = ("st", "phi", "Q", "T", "P", "alpha", "sigma", "residual", "converged", "landed", "extremum",
               "image")


def curve_csv(curve: Curve) -> str:
    """The curve's points as CSV text (one row a point, in continuation order)."""
    lines = [",".join(CSV_COLUMNS)]
    for p in curve.points:
        d = p.to_dict()
        cells = []
        for c in CSV_COLUMNS:
            v = d.get(c)
            cells.append("" if v is None else (repr(float(v)) if isinstance(v, float) else str(v).lower()
                                               if isinstance(v, bool) else str(v)))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def curve_files(ch: Chart, csv_path: str | Path) -> dict[str, str]:
    """File name (beside csv_path) of each curve, by its position: STEM_KIND[_N].csv."""
    p = Path(csv_path)
    stem = p.name[:-4] if p.name.lower().endswith(".csv") else p.name
    counts: dict[str, int] = {}
    for c in ch.curves:
        counts[c.kind] = counts.get(c.kind, 0) + 1
    seen: dict[str, int] = {}
    names: dict[str, str] = {}
    for i, c in enumerate(ch.curves):
        seen[c.kind] = seen.get(c.kind, 0) + 1
        suffix = f"_{seen[c.kind]}" if counts[c.kind] > 1 else ""
        names[str(i)] = str(p.with_name(f"{stem}_{c.kind}{suffix}.csv"))
    return names


def write_chart(ch: Chart, csv_path: str | Path) -> list[Path]:
    """One CSV per curve beside csv_path and the JSON sidecar csv_path.json (atomically, all
    staged before any is replaced)."""
    from valrod.io import output
    from valrod.io.files import sidecar_of, write_files

    names = curve_files(ch, csv_path)
    side = {**ch.to_dict(), "files": {names[str(i)]: c.kind for i, c in enumerate(ch.curves)}}
    items: list[tuple[str | Path, Callable[[Any], Any]]] = []
    for i, c in enumerate(ch.curves):
        items.append((names[str(i)], _writer(curve_csv(c))))
    items.append((sidecar_of(csv_path), _writer(output.to_json(side) + "\n")))
    return write_files(items)


def _writer(text: str) -> Callable[[Any], Any]:
    return lambda fh: fh.write(text)


# ------------------------------------------------------------------ on several cores
def _part(kinds: Sequence[str], kwargs: dict[str, Any]) -> Chart:
    """One group of curve kinds (a worker's share of ``chart_on_workers``); interrupted, the
    curves so far (``meta["interrupted"]`` says so)."""
    try:
        return chart(kinds=kinds, **kwargs)
    except interrupts.Interrupted as exc:
        if isinstance(exc.partial, Chart):
            return exc.partial
        return Chart(kwargs.get("alpha", 1.0), [], [], 0.0,
                     meta={"interrupted": f"{exc} before a {', '.join(kinds)} curve was begun"})


# seconds the chart's workers are given to return their curves so far on a stop signal
DRAIN_SECONDS = 5.0


def chart_on_workers(st_min: float = 1.2, st_max: float = 20.0, alpha: float = 1.0, *,
                     at: Sequence[float] = (), seed_at: Sequence[float] = (),
                     kinds: Sequence[str] = ("Q_fold", "phi_fold"), b1: dict[str, Any] | None = None,
                     workers: int = 2, options: SolverOptions | None = None,
                     done: Callable[[str], Any] | None = None) -> Chart:
    """``chart`` with each kind of curve (and the B1 curve, ``b1``: the keyword arguments of
    ``b1_curve``) computed in its own worker process (``valrod.studies.runner``, ``workers`` at a
    time); the curves are merged in the order of ``kinds``, B1 last. The seed paths are
    computed by every worker that needs them."""
    from valrod.studies import runner

    common = {"st_min": st_min, "st_max": st_max, "alpha": alpha, "at": tuple(at), "seed_at": tuple(seed_at),
              "options": options}
    # st_fold is the phi_fold set: with phi_fold asked too, one part traces it for both
    groups = [("phi_fold", ST_FOLD) if k == "phi_fold" and ST_FOLD in kinds else (k,)
              for k in kinds if not (k == ST_FOLD and "phi_fold" in kinds)]
    calls: list[tuple[Any, dict[str, Any]]] = [(_part, {"kinds": g, "kwargs": common}) for g in groups]
    if b1 is not None:
        calls.append((b1_curve, {**b1, "options": options}))
    names = [*(" and ".join(g) for g in groups), *(["B1"] if b1 is not None else [])]
    t0 = time.perf_counter()
    try:
        out = runner.run(calls, workers=max(1, workers), drain=DRAIN_SECONDS,
                         done=(lambda i, oc: done(names[i])) if done is not None else None)
    except interrupts.Interrupted as exc:  # the parts that returned, whole or cut
        done_ = exc.partial or {}
        got = {i: oc.outputs for i, oc in done_.items() if oc.ok and (
            oc.outputs.curves if isinstance(oc.outputs, Chart) else len(oc.outputs))}
        parts = [got[i] for i in sorted(got)]
        ch = _merged(alpha, parts, time.perf_counter() - t0, workers)
        notes = [p.meta["interrupted"] for p in parts if isinstance(p, Chart) and "interrupted" in p.meta]
        notes += [f"the {names[i]} curve was interrupted by {exc.name}" for i in sorted(got)
                  if isinstance(got[i], Curve) and was_interrupted(got[i])]
        notes += [f"the {names[i]} part failed: {oc.error}" for i, oc in sorted(done_.items()) if not oc.ok]
        lost = [names[i] for i in range(len(calls)) if i not in done_ or (
            done_[i].ok and i not in got and _interrupted_part(done_[i].outputs))]
        ch.meta["interrupted"] = ("; ".join(notes) or str(exc)) + (
            f"; nothing came back of {', '.join(lost)}" if lost else "")
        raise interrupts.Interrupted(exc.signum, partial=ch) from None
    failed = [oc for oc in out if not oc.ok]
    if failed:
        raise RuntimeError(f"a chart worker failed: {failed[0].error}")
    return _merged(alpha, [oc.outputs for oc in out], time.perf_counter() - t0, workers)


def was_interrupted(curve: Curve) -> bool:
    """True if a stop signal cut the curve."""
    return any(r.kind is Stop.INTERRUPTED for r in curve.stops)


def _interrupted_part(part: Chart | Curve) -> bool:
    return (was_interrupted(part) if isinstance(part, Curve)
            else "interrupted" in part.meta or any(was_interrupted(c) for c in part.curves))


def _merged(alpha: float, parts: Sequence[Chart | Curve], seconds: float, workers: int) -> Chart:
    """One chart of the workers' parts, in their order (curve indices shifted to match)."""
    curves: list[Curve] = []
    seeds: list[float] = []
    failures: list[str] = []
    meta: dict[str, Any] = {}
    for part in parts:
        if isinstance(part, Curve):
            curves.append(part)
            continue
        curves += [shifted_curve(c, len(curves)) for c in part.curves]
        seeds = part.seeds or seeds
        failures += part.meta.get("failures", [])
        meta = {**meta, **part.meta}
    meta.pop("interrupted", None)
    return Chart(alpha, curves, seeds, seconds, meta={**meta, "failures": failures, "workers": workers})


# ------------------------------------------------------------------ stable counts
FOUR_PI = 4.0 * PI
# st of the twist paths that count the stable equilibria of the chart's regions unless told
# (off st = 3, where the planar branch has its branch point B1 at phi = 0)
COUNT_AT = (1.3, 1.6, 2.0, 2.5, 3.5, 5.0, 8.0, 14.0)


def reduce_phi(phi: float) -> float:
    """phi - 4 pi k in (-2 pi, 2 pi]: equilibria at phi and phi + 4 pi are the same
    configurations (DESIGN.md section 3)."""
    r = math.fmod(phi + 2 * PI, FOUR_PI)
    r = r + FOUR_PI if r <= 0 else r
    return r - 2 * PI


def stable_counts(st_values: Sequence[float], alpha: float = 1.0, *, options: SolverOptions | None = None,
                  min_width: float = 1e-6) -> list[dict[str, Any]]:
    """Per st: the phi-folds of the twist path (reduced to (-2 pi, 2 pi]) and, on each
    interval between them, the number of stable equilibria (st and phi imposed) that the
    twist path has there.

    One direction of the path runs through a whole period of its configurations (O to D,
    which is O again), so each equilibrium at reduced phi is one crossing of phi + 4 pi k
    by that path; a crossing counts if the rows around it are stable (the direct test,
    ``studies.assemble``; a fold row takes its neighbour's). Rows: ``st``, ``folds`` (the
    reduced fold phis, sorted), ``intervals`` ([{"lo", "hi", "count"}], covering
    (-2 pi, 2 pi]) and ``complete`` (the path returned to the planar state).
    """
    from valrod.paths.continuation import ContinuationOptions
    from valrod.studies.loading import paper_direction, twist_path

    rows = []
    for st in st_values:
        interrupts.check()
        st_, _, alpha_ = validate_inputs(st, 0.0, alpha)
        br = twist_path(st_, alpha_, both=False, direction=paper_direction(st_),
                        options=ContinuationOptions(solver=options or SolverOptions()), topology=False)
        interrupts.check()  # the path keeps its points on a stop, unclassified: no count from it
        rows.append(counts_on_path(br, min_width))
    return rows


def counts_on_path(br: Any, min_width: float = 1e-6) -> dict[str, Any]:
    """``stable_counts``'s row from a classified twist path already computed (one direction,
    the paper's: e.g. a path of ``valrod reproduce``'s figures)."""
    if "stable" not in br.columns or bool(np.all(np.isnan(np.asarray(br["stable"], dtype=float)))):
        raise ValueError("counting stable equilibria needs a classified twist path (classify=True)")
    phi = br["phi"]
    stable = np.array(br["stable"], dtype=float)
    for i in np.flatnonzero(np.isnan(stable)):  # fold and branch-point rows: a neighbour's
        j = i + 1 if i + 1 < len(stable) and not math.isnan(stable[i + 1]) else i - 1
        stable[i] = stable[j] if 0 <= j < len(stable) else math.nan
    folds = sorted({reduce_phi(sp.phi) for sp in br.special_points if sp.kind == "fold"})
    edges = [-2 * PI, *[f for f in folds if -2 * PI < f < 2 * PI], 2 * PI]
    intervals = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo < min_width:
            continue
        # sampled off the middle: with no fold in the range the middle is phi = 0, the row O,
        # which the path meets exactly (and again as D at 4 pi)
        sample = lo + 0.4 * (hi - lo)
        intervals.append({"lo": lo, "hi": hi, "count": _stable_crossings(phi, stable, sample)})
    return {"st": float(br.meta["inputs"]["st"]), "folds": folds, "intervals": intervals,
            "complete": bool(br.meta.get("complete"))}


def _stable_crossings(phi: np.ndarray, stable: np.ndarray, target: float) -> int:
    """Crossings of phi = target + 4 pi k along the path between two stable rows."""
    count = 0
    k_lo = math.floor((float(np.min(phi)) - target) / FOUR_PI)
    k_hi = math.ceil((float(np.max(phi)) - target) / FOUR_PI)
    for k in range(k_lo, k_hi + 1):
        t = target + FOUR_PI * k
        d = phi - t
        cross = np.flatnonzero(d[:-1] * d[1:] < 0)
        count += int(np.sum((stable[cross] == 1.0) & (stable[cross + 1] == 1.0)))
    return count
