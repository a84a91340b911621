"""Paths of equilibria of any rod problem in one of its numbers (a control, by key), on the
continuation engine (``paths.engine``): pseudo-arclength in z = (x, lambda / unit), special
points as events.

- ``fold``: the control turns back (the tangent's lambda component changes sign);
- ``branch``: the determinant of the bordered Jacobian [[J, F_lambda, W], [t, 0, 0], [Xi, 0, 0]]
  changes sign (W: left null vectors of the symmetry orbits, Xi: the phase rows; none without a
  symmetry), a simple branch point;
- ``target``: the control reaches the value asked (terminal).

Each is located by Brent's method along the arclength of the step, every trial point
corrected onto the path. ``branch_off`` starts the other branch of a branch point.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from valrod.equilibrium.rod3d import TOL, Shooting, ShootingError
from valrod.paths import engine
from valrod.paths.kinds import Stop, StopReason
from valrod.rod.layout import rotation

MAX_ITER = 10
MAX_TURN = 0.6  # radians the tangent may turn in one step


@dataclass
class ArcPoint:
    """A point of a path: unknowns x, the control's value lam, the unit tangent in the scaled
    coordinates (x, lam / unit), the left null vectors W of a symmetric problem, and the event
    quantities ``values`` (memo of the engine's events); ``kind``: a special point's kind."""

    x: np.ndarray
    lam: float
    tangent: np.ndarray
    arclength: float
    W: np.ndarray | None = None
    values: dict[str, float] = field(default_factory=dict)
    kind: str | None = None
    residual: float = math.nan
    A: np.ndarray | None = field(default=None, repr=False)  # [dF/dx, dF/dlam] (scaled) at the point
    Xi: np.ndarray | None = field(default=None, repr=False)  # its phase rows
    iterations: int = 0
    bend: np.ndarray | None = field(default=None, repr=False)  # d tangent / d arclength, last step
    facts: dict[str, Any] = field(default_factory=dict, repr=False)  # what events computed of it


@dataclass
class PathSystem:
    """The engine's system for a path of ``shooting`` in the value ``control`` (an index into
    the value vector v, which holds the other values)."""

    shooting: Shooting
    v: np.ndarray
    control: int
    unit: float
    weight: float  # of x in the arclength: 1 / sqrt(its size), an RMS

    def values_at(self, lam: float) -> np.ndarray:
        v = self.v.copy()
        v[self.control] = lam
        return v

    def scaled(self, x: np.ndarray, lam: float) -> np.ndarray:
        return np.concatenate((x * self.weight, [lam / self.unit]))

    def linear(self, x: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
        """F and the Jacobian [dF/dx, dF/d(lam/unit)] in the scaled coordinates, with the phase rows."""
        v = self.values_at(lam)
        F, J, Fc = self.shooting.linearise(x, v, control=self.control)
        assert J is not None and Fc is not None
        A = np.hstack((J / self.weight, Fc[:, None] * self.unit))
        return F, A

    def phase(self, x: np.ndarray, lam: float) -> np.ndarray:
        rows = self.shooting.phase_rows(x, self.values_at(lam))
        return np.hstack((rows / self.weight, np.zeros((len(rows), 1))))

    def tangent(self, A: np.ndarray, Xi: np.ndarray, t_prev: np.ndarray) -> np.ndarray:
        """The unit null vector of [A; Xi] along t_prev."""
        M = np.vstack((A, Xi, t_prev))
        rhs = np.zeros(len(M))
        rhs[-1] = 1.0
        t = _solve(M, rhs)
        t /= np.linalg.norm(t)
        return t if t @ t_prev >= 0 else -t

    def correct(self, z_pred: np.ndarray, t: np.ndarray, ref: ArcPoint, t_prev: np.ndarray | None = None,
                arclength: float = 0.0) -> ArcPoint | None:
        """Newton onto the path in the hyperplane through z_pred normal to t; the point with its
        tangent (along t_prev, default t) and the linearisation there (None: no convergence)."""
        n = len(ref.x)
        x, lam = z_pred[:n] / self.weight, z_pred[n] * self.unit
        Xi = self.phase(ref.x, ref.lam)
        z_ref = self.scaled(ref.x, ref.lam)
        small = False
        for it in range(MAX_ITER + 1):
            try:
                F, A = self.linear(x, lam)
            except ShootingError:
                return None
            size = float(np.max(np.abs(F))) if np.all(np.isfinite(F)) else math.inf
            if size <= TOL and (small or size <= 1e-3 * TOL):
                return self._point(x, lam, F, A, t if t_prev is None else t_prev, arclength, ref.W, it)
            if it == MAX_ITER or not math.isfinite(size):
                return None
            z = self.scaled(x, lam)
            G = np.concatenate((F, Xi @ (z - z_ref), [t @ (z - z_pred)]))
            try:
                dz = _solve(np.vstack((A, Xi, t)), -G)
            except ShootingError:
                return None
            x, lam = x + dz[:n] / self.weight, lam + dz[n] * self.unit
            small = bool(np.max(np.abs(dz)) < 1e-9 * max(1.0, float(np.max(np.abs(z)))))
        return None

    def _point(self, x: np.ndarray, lam: float, F: np.ndarray, A: np.ndarray, t_prev: np.ndarray,
               arclength: float, W_prev: np.ndarray | None, iterations: int) -> ArcPoint:
        Xi = self.phase(x, lam)
        t = self.tangent(A, Xi, t_prev)
        W = _left_null(A, len(Xi), W_prev)
        return ArcPoint(x, lam, t, arclength, W, residual=float(np.max(np.abs(F))), A=A, Xi=Xi,
                        iterations=iterations)

    # the engine's System protocol
    def limit(self, prev: ArcPoint, h: float) -> float:
        return h

    def advance(self, prev: ArcPoint, h: float) -> engine.Step[ArcPoint] | engine.Failed:
        """Predict along the tangent and the path's bend (the change of tangent per arclength
        over the last step: a second-order predictor) and correct."""
        z_pred = self.scaled(prev.x, prev.lam) + h * prev.tangent
        if prev.bend is not None:
            z_pred = z_pred + 0.5 * h * h * prev.bend
        p = self.correct(z_pred, prev.tangent, prev, arclength=prev.arclength + h)
        if p is None:
            return engine.Failed("no convergence")
        if math.acos(max(-1.0, min(1.0, float(p.tangent @ prev.tangent)))) > MAX_TURN:
            return engine.Failed("the tangent turned too far")
        p.bend = (p.tangent - prev.tangent) / h
        return engine.Step(p, h, p.iterations)

    def stuck(self, prev: ArcPoint, h: float, failure: engine.Failed) -> StopReason:
        return StopReason(Stop.STEP_TOO_SMALL, f"found no equilibrium within the least step beyond "
                          f"{prev.lam:.10g} ({failure.why})")

    def keep(self, prev: ArcPoint, step: engine.Step[ArcPoint]) -> ArcPoint:
        return step.point

    def stop_at(self, p: ArcPoint, located: bool) -> StopReason | None:
        return None

    def budget(self, count: int) -> StopReason:
        return StopReason(Stop.MAX_POINTS, f"reached its budget of {count} points")

    def locate_failed(self, prev: ArcPoint, step: engine.Step[ArcPoint], labels: str) -> str:
        return f"could not locate the {labels} between {prev.lam:.10g} and {step.point.lam:.10g}"

    # test functions and their location
    def branch_test(self, p: ArcPoint) -> float:
        """The signed geometric mean of the bordered determinant (module docstring); at a state
        its symmetry leaves in place with double modes, that of the split rod
        (``Shooting.split_planes``), whose modes are simple."""
        sign, logdet, size = self.branch_det(p)
        return float(sign * math.exp(logdet / size))  # continuous: the signed geometric mean

    def branch_det(self, p: ArcPoint) -> tuple[float, float, int]:
        """(sign, log |det|, size) of the bordered matrix of ``branch_test`` (memo in p.facts)."""
        if "branch_det" not in p.facts:
            p.facts["branch_det"] = self._bordered_det(p)
        return p.facts["branch_det"]

    def locate_branch(self) -> Locator:
        """The branch event's locator: the zero of the determinant itself, scaled by its size at
        the step's ends (the geometric mean that brackets it is all but a step function near its
        zero, where the secant would not help)."""
        def find(prev: ArcPoint, step: engine.Step[ArcPoint], fa: float,
                 fb: float) -> tuple[ArcPoint, float] | None:
            ref = max(self.branch_det(prev)[1], self.branch_det(step.point)[1])

            def scaled(p: ArcPoint) -> float:
                sign, logdet, _ = self.branch_det(p)
                return sign * math.exp(logdet - ref)

            found = root_along(lambda sigma: self.along(prev, sigma), scaled, step.h, scaled(prev),
                               scaled(step.point))
            if found is not None:
                found[0].kind = "branch"
            return found

        return find

    def _bordered_det(self, p: ArcPoint) -> tuple[float, float, int]:
        if p.A is None or p.Xi is None:
            _, p.A = self.linear(p.x, p.lam)
            p.Xi = self.phase(p.x, p.lam)
        A, Xi = p.A, p.Xi
        W = p.W
        if self.shooting.symmetry and self.shooting.splittable(p.x, self.values_at(p.lam)):
            split = replace(self, shooting=self.shooting.split_planes())
            _, A = split.linear(p.x, p.lam)
            Xi = split.phase(p.x, p.lam)
            W = _left_null(A, len(Xi), None)
            if W is not None:  # oriented by a rule (no previous point here): largest entry > 0
                W = W * np.sign(W[np.argmax(np.abs(W), axis=0), np.arange(W.shape[1])])
        d = len(Xi)
        top = A if d == 0 or W is None else np.hstack((A, W))
        rows = [top, np.concatenate((p.tangent, np.zeros(d)))[None, :]]
        if d:
            rows.append(np.hstack((Xi, np.zeros((d, d)))))
        M = np.vstack(rows)
        sign, logdet = np.linalg.slogdet(M)
        return float(sign), float(logdet), len(M)

    def along(self, prev: ArcPoint, sigma: float) -> ArcPoint | None:
        """The corrected point at arclength sigma from prev along its tangent."""
        if sigma == 0.0:
            return prev
        return self.correct(self.scaled(prev.x, prev.lam) + sigma * prev.tangent, prev.tangent, prev,
                            arclength=prev.arclength + sigma)

    def locate(self, test: Callable[[ArcPoint], float], kind: str) -> Locator:
        """The event's locator: the zero of ``test`` along the step (``root_along``)."""
        def find(prev: ArcPoint, step: engine.Step[ArcPoint], fa: float,
                 fb: float) -> tuple[ArcPoint, float] | None:
            found = root_along(lambda sigma: self.along(prev, sigma), test, step.h, fa, fb)
            if found is not None:
                found[0].kind = kind
            return found

        return find


Locator = Callable[[ArcPoint, engine.Step[ArcPoint], float, float], "tuple[ArcPoint, float] | None"]


def root_along(point_at: Callable[[float], ArcPoint | None], test: Callable[[ArcPoint], float], h: float,
               fa: float, fb: float, xtol: float = 1e-12) -> tuple[ArcPoint, float] | None:
    """The arclength sigma in (0, h) where ``test`` changes sign, by Illinois steps (bisection
    where a trial point cannot be corrected, as near a branch point, where the corrector is
    singular): the last point found on the far side of the sign change (None: none found)."""
    a, b = 0.0, h
    best: tuple[ArcPoint, float] | None = None
    side = 0
    for _ in range(100):
        if b - a <= xtol * max(1.0, h):
            break
        c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        if not a < c < b:
            c = 0.5 * (a + b)
        p = point_at(c)
        if p is None and c != 0.5 * (a + b):
            c = 0.5 * (a + b)
            p = point_at(c)
        if p is None:
            break
        fc = test(p)
        if fc == 0.0:
            return p, c
        if fc * fa < 0:
            b, fb, best = c, fc, (p, c)
            fa = fa * 0.5 if side == -1 else fa  # Illinois: halve the end that stays
            side = -1
        else:
            a, fa = c, fc
            fb = fb * 0.5 if side == 1 else fb
            side = 1
    if best is None:
        p = point_at(b)
        return None if p is None else (p, b)
    return best


def _solve(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """M z = b: by LU when M is square and regular, else least squares (ShootingError if
    neither gives a finite solution)."""
    if M.shape[0] == M.shape[1]:
        try:
            z = np.linalg.solve(M, b)
            if np.all(np.isfinite(z)):
                return z
        except np.linalg.LinAlgError:
            pass
    try:
        z = np.linalg.lstsq(M, b, rcond=None)[0]
    except np.linalg.LinAlgError:
        raise ShootingError("the linear system of the corrector is singular") from None
    if not np.all(np.isfinite(z)):
        raise ShootingError("the linear system of the corrector is singular")
    return z


def _left_null(A: np.ndarray, d: int, W_prev: np.ndarray | None) -> np.ndarray | None:
    """The d left singular vectors of A with the least singular values, oriented as W_prev."""
    if d == 0:
        return None
    U, _, _ = np.linalg.svd(A)
    W = U[:, -d:]
    if W_prev is not None and W_prev.shape == W.shape:
        for j in range(d):
            if W[:, j] @ W_prev[:, j] < 0:
                W[:, j] = -W[:, j]
    return W


def events(system: PathSystem, target: float | None, start: float,
           extra: Sequence[engine.LevelEvent[ArcPoint]] = ()) -> list[engine.LevelEvent[ArcPoint]]:
    """The fold, branch and target events of a path from ``start`` toward ``target``, and
    ``extra`` ones (``falling_event``)."""
    def turning(p: ArcPoint) -> float:
        t = float(p.tangent[-1])
        return 0.0 if abs(t) < 1e-10 else t  # a path along which the control stays: no fold

    out: list[engine.LevelEvent[ArcPoint]] = [
        engine.LevelEvent("fold", turning, system.locate(turning, "fold")),
        engine.LevelEvent("branch", system.branch_test, system.locate_branch()),
    ]
    if target is not None:
        out.append(engine.LevelEvent(
            "target", lambda p: p.lam, system.locate(lambda p: p.lam - target, "target"), level=target,
            terminal=True, ends=lambda p: StopReason(Stop.BOUND, f"reached {target:.10g}")))
    return out + list(extra)


def falling_event(system: PathSystem, label: str, quantity: Callable[[ArcPoint], float],
                  level: float) -> engine.LevelEvent[ArcPoint]:
    """The event where ``quantity`` falls to ``level`` for the first time along the path (the
    thickness to the rod's radius: first contact), located as the others; not terminal."""
    return engine.LevelEvent(label, quantity, system.locate(lambda p: quantity(p) - level, label),
                             level=level, crossing=engine.Crossing.FALLING)


def first_tangent(system: PathSystem, x: np.ndarray, lam: float, direction: float) -> ArcPoint:
    """The start point of a path: its tangent (the least right singular vector of [A; Xi])
    oriented so that lam moves along ``direction``; where the path starts with lam held (a
    straight rod between its ends, as the length is changed), so that the axial force at the
    start falls (compression: the way such a path turns, by buckling)."""
    n = len(x)
    F, A = system.linear(x, lam)
    Xi = system.phase(x, lam)
    t = np.linalg.svd(np.vstack((A, Xi)))[2][-1]
    if abs(t[n]) > 1e-8:
        t = t if t[n] * direction > 0 else -t
    else:
        y0 = system.shooting.layout.start_state(x[:6] + 0j, system.values_at(lam))
        dy0 = system.shooting.layout.start_state(x[:6] + 1e-30j * t[:6] / system.weight,
                                                 system.values_at(lam))
        axial = float(np.imag(dy0[0:3]) @ rotation(np.real(y0[6:10]))[:, 0])
        t = t if axial <= 0 else -t
    W = _left_null(A, len(Xi), None)
    return ArcPoint(x, lam, t, 0.0, W, kind="endpoint", residual=float(np.max(np.abs(F))), A=A, Xi=Xi)


def branch_off(system: PathSystem, p: ArcPoint, along: np.ndarray, sign: float = 1.0) -> ArcPoint:
    """The other branch at a branch point p: the null direction of [A; Xi] orthogonal to the
    tangent ``along`` of the branch that came to it (``sign`` picks one of its two ways)."""
    F, A = system.linear(p.x, p.lam)
    Xi = system.phase(p.x, p.lam)
    _, _, Vt = np.linalg.svd(np.vstack((A, Xi)))
    span = Vt[-2:].T  # the two least right singular vectors
    c = span.T @ along
    t = span @ np.array([-c[1], c[0]])
    t /= np.linalg.norm(t)
    k = int(np.argmax(np.abs(t)))
    t = t * (sign if t[k] > 0 else -sign)
    # the test's sign belongs to the branch that came in: none is bracketed by the first step
    return ArcPoint(p.x, p.lam, t, p.arclength, p.W, values={"branch": math.nan}, residual=p.residual)

