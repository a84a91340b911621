"""Pseudo-arclength continuation of equilibria in one control (phi at fixed st, or st at
fixed phi), through folds, with special points located on the way.

The path's problem is its start's (``Equilibrium.problem``: the VAL elastica, or another
``valrod.rod.problem.Problem``): its controls, end conditions, symmetry and the admissible
range of each control are read from it. It must name the outputs Q and T (the torque and
the axial force, whose extrema are located), and its unknowns start with the clamp's
F(0), M(0), as every problem of the clamped rod's shooting does.

The corrector is the bordered Newton of ``valrod.equilibrium.solver`` with one more unknown (the
control lambda) and one more row, the pseudo-arclength condition
t_u.(u - u_pred) + t_lam (lam - lam_pred) = 0 (Keller). Arclength is measured in the
weighted norm ||(du, dlam)||^2 = |du|^2 / n + dlam^2, n the number of shooting unknowns.

``trace`` is a generator that yields one ``PathPoint`` per accepted step (progress bars,
live plots, early stops cost nothing); ``continue_path`` runs both directions from a start
and returns a ``Branch`` (see ``valrod.paths.branch``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import (
    Bordering,
    Equilibrium,
    Factored,
    NewtonResult,
    SolverOptions,
    Status,
    equilibrium_from,
    integer,
    left_null_from_lu,
    left_null_vector,
    positive_real,
    set_field,
    solve_system,
)
from valrod.kernels.blas import single_threaded
from valrod.paths.engine import Event as EngineEvent
from valrod.paths.engine import Failed, Hit, Retry, Run, Step, StepControl, drive, iteration_rules
from valrod.paths.kinds import Special, Stop, StopReason
from valrod.paths.locate import illinois
from valrod.rod.problem import Problem


@dataclass(frozen=True)
class Event:
    """A special point where a scalar quantity of the state falls to a level for the first
    time along a path (e.g. the thickness of the centreline to the rod's radius: contact).

    ``quantity(eq)`` must be continuous along a path and picklable (a module-level
    function); it is evaluated at every point and kept in ``PathPoint.values[name]``. The
    crossing is located by the same regula falsi as the other special points, to
    ``locate_tol`` in arclength; the special point is of kind ``kind``, with ``level`` in
    its info under ``name + "_level"``, with what ``describe(eq)`` adds.
    """

    kind: str
    quantity: Callable[[Equilibrium], float]
    level: float
    name: str
    describe: Callable[[Equilibrium], dict[str, float]] | None = None  # facts for its info

    def __post_init__(self) -> None:
        if self.kind not in SPECIAL_KINDS:
            raise ValueError(f"unknown special point kind {self.kind!r}; known: {SPECIAL_KINDS}")
        set_field(self, "level", positive_real(f"the level of {self.name}", self.level))


@dataclass(frozen=True)
class ContinuationOptions:
    """Step control and stopping rules; lengths are arclengths in the weighted norm.

    bounds: the interval of the control outside which the path stops (the bound itself is
    landed on exactly; +-inf for none). milestones: control values to land on exactly.
    milestone_spacing: land also on every multiple of this (e.g. pi for phi = k pi), found
    step by step, so an unbounded path costs no list of milestones.
    max_dlam: largest change of the control in one step (resolution of the curves).
    max_turn: largest angle (rad) between successive tangents before a step is rejected.
    """

    step: float = 0.05
    min_step: float = 1e-7
    max_step: float = 1.0
    max_dlam: float = 0.3
    max_turn: float = 0.25
    target_iterations: int = 4
    max_points: int = 20_000
    bounds: tuple[float, float] = (-math.inf, math.inf)
    milestones: tuple[float, ...] = ()
    milestone_spacing: float | None = None
    stop_at_planar: tuple[float, ...] = ()
    max_force: float = math.inf
    locate: tuple[str, ...] = ("fold", "Q_max", "Q_min", "T_max", "T_min", "branch_point")
    locate_tol: float = 1e-10
    solver: SolverOptions = field(default_factory=SolverOptions)
    events: tuple[Event, ...] = ()

    def __post_init__(self) -> None:
        for name in ("step", "min_step", "max_step", "max_dlam", "max_turn", "locate_tol"):
            set_field(self, name, positive_real(name, getattr(self, name)))
        set_field(self, "max_force", positive_real("max_force", self.max_force, allow_inf=True))
        if self.min_step > self.max_step:
            raise ValueError(f"min_step ({self.min_step}) must not exceed max_step ({self.max_step})")
        if self.milestone_spacing is not None:
            set_field(self, "milestone_spacing", positive_real("milestone_spacing", self.milestone_spacing))
        if not self.min_step <= self.step <= self.max_step:
            raise ValueError(f"step ({self.step:g}) must lie in [min_step, max_step] = "
                             f"[{self.min_step:g}, {self.max_step:g}]")
        try:
            lo, hi = (float(b) for b in self.bounds)
        except (TypeError, ValueError):
            raise ValueError(f"bounds must be a pair of numbers, got {self.bounds!r}") from None
        if not lo < hi:  # also refuses NaN
            raise ValueError(f"bounds must be an increasing pair, got {self.bounds!r}")
        set_field(self, "bounds", (lo, hi))
        for name in ("milestones", "stop_at_planar"):
            set_field(self, name, _finite_tuple(name, getattr(self, name)))
        set_field(self, "max_points", integer("max_points", self.max_points, 1, 10**9))
        set_field(self, "target_iterations",
             integer("target_iterations", self.target_iterations, 1, 1000))
        if not isinstance(self.solver, SolverOptions):
            raise ValueError(f"solver must be a SolverOptions, got {self.solver!r}")
        set_field(self, "events", tuple(self.events))
        if not all(isinstance(e, Event) for e in self.events):
            raise ValueError(f"events must be Event objects, got {self.events!r}")
        unknown = set(self.locate) - set(SPECIAL_KINDS)
        if unknown:
            raise ValueError(f"unknown special point kind(s) {sorted(unknown)}; known: {SPECIAL_KINDS}")


def _finite_tuple(name: str, values: object) -> tuple[float, ...]:
    """A tuple of finite floats, or ValueError naming ``name``."""
    try:
        out = tuple(float(v) for v in values)  # type: ignore[attr-defined]
        ok = all(not isinstance(v, (bool, np.bool_)) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        out, ok = (), False
    if not ok or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be a sequence of finite numbers, got {values!r}")
    return out


# the special points of a free path (the contact branch adds the other kinds.Special)
SPECIAL_KINDS = tuple(Special(k) for k in ("fold", "Q_max", "Q_min", "T_max", "T_min", "branch_point",
                                            "planar", "endpoint", "milestone", "contact"))


@dataclass
class PathPoint:
    """One computed point of a path: the equilibrium, its tangent, and bookkeeping.

    tangent = (t_u, t_lam) in the weighted norm; det_sign is the sign of the determinant
    of the extended Jacobian (a change of sign between two points brackets a branch
    point). ``special`` names the special point that this point is, if any.
    """

    eq: Equilibrium
    parameter: str
    tangent_u: np.ndarray
    tangent_lam: float
    step_size: float
    det_sign: float
    det_log: float = 0.0
    special: str = ""
    special_status: str = ""
    index: int = 0
    arclength: float = 0.0
    bracket: tuple[float, float] | None = None
    info: dict[str, float] = field(default_factory=dict)  # extra facts for the special point
    values: dict[str, float] = field(default_factory=dict)  # the events' quantities here

    @property
    def lam(self) -> float:
        return float(self.eq.params[self.parameter])

    @property
    def params(self) -> dict[str, float]:
        """The values of the problem's controls at this point (``Equilibrium.params``)."""
        return self.eq.params

    @property
    def outputs(self) -> dict[str, float]:
        """The problem's outputs at this point, by name (``Equilibrium.outputs``)."""
        return self.eq.outputs

    @property
    def dQ(self) -> float:
        """dQ/ds along the path (Q = M1(0), an unknown)."""
        return self.eq.problem.outputs["Q"].of(self.tangent_u)

    @property
    def dT(self) -> float:
        """dT/ds along the path (T = F1(0), an unknown)."""
        return self.eq.problem.outputs["T"].of(self.tangent_u)


def _weighted_norm(du: np.ndarray, dlam: float) -> float:
    return math.sqrt(float(du @ du) / du.size + dlam * dlam)


def _normalise(tu: np.ndarray, tl: float) -> tuple[np.ndarray, float]:
    nrm = _weighted_norm(tu, tl)
    return tu / nrm, tl / nrm


def _tangent_from_lu(lu: Factored, n: int) -> tuple[np.ndarray, float]:
    """Tangent (v_u, v_lam) with the extended matrix: J v = 0, g.v_u = 0, t_old.v = 1."""
    rhs = np.zeros(lu.dr.size)
    rhs[-1] = 1.0
    # with a near-null direction besides the tangent (a tight loop sliding along the rod)
    # the LU solve adds it with a noise-sized weight; the truncated solve leaves it out
    z = lu.solve_truncated(rhs) if lu.ill_conditioned() else lu.solve(rhs)
    return _normalise(z[:n], float(z[n + 1]))


def _soft_uv(lu: Factored, n: int) -> np.ndarray:
    """The soft directions of the extended matrix (``Factored.soft_directions``) as
    (u, lam) vectors, rows of length n + 1 (the unfolding parameter mu left out)."""
    S = lu.soft_directions()
    if S.shape[1] == 0:
        return np.zeros((0, n + 1))
    return np.concatenate((S[:n], S[n + 1:n + 2]), axis=0).T


def _without(soft: np.ndarray, tu: np.ndarray, tl: float) -> tuple[np.ndarray, float]:
    """(tu, tl) with its component along the soft directions removed, orthogonally in the
    weighted norm of the arclength. That component is set by the integration error of the
    Jacobian (the adaptive grid switching between two nearly equal points), not by the
    path: at st = 1.05, T = 5800 it turned the tangent of one point by 0.34-0.75 rad
    between two solves, and the turn-angle test then rejected every step down to min_step.
    Used for the turn angle and the test functions of special points; the predictor keeps
    the full tangent."""
    if soft.shape[0] == 0:
        return tu, tl
    n = tu.size
    wts = np.ones(n + 1)
    wts[:n] = 1.0 / n
    x = np.concatenate((tu, [tl]))
    G = (soft * wts) @ soft.T
    c = np.linalg.lstsq(G, (soft * wts) @ x, rcond=None)[0]
    x = x - soft.T @ c
    return x[:n], float(x[n])


def initial_tangent(eq: Equilibrium, parameter: str, direction: int) -> tuple[np.ndarray, float]:
    """Unit tangent of the solution curve through eq: the null vector of the augmented
    Jacobian [J_u, w, J_lam; g, 0, 0] (not the unit vector in lambda, which fails at a
    branch point where the path is vertical in lambda; DESIGN.md section 6).

    ``direction`` +1 means increasing lambda (or, where dlam = 0, increasing Q).
    """
    n = eq.unknowns.size
    _, Vt = _augmented_null_space(eq, parameter, "cannot start continuation")
    v = Vt[-1]
    tu, tl = _normalise(v[:n], float(v[n + 1]))
    dQ = eq.problem.outputs["Q"].of(tu)
    sign = math.copysign(1.0, tl) if abs(tl) > 1e-8 else math.copysign(1.0, dQ if dQ != 0 else 1.0)
    if sign * direction < 0:
        tu, tl = -tu, -tl
    return tu, tl


@single_threaded
def _augmented_null_space(eq: Equilibrium, parameter: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Singular values and right singular vectors (rows, unscaled) of the augmented
    Jacobian [J_u, w, J_lam; g, 0, 0] at eq, with u scaled as in the weighted norm."""
    u = eq.unknowns
    ev = _shooting(eq).evaluate(u, eq.params, None)
    if not ev.ok or ev.jac_u is None:
        raise RuntimeError(f"{what}: {ev.message}")
    n = u.size
    A = np.zeros((n + 1, n + 2))
    A[:n, :n] = ev.jac_u
    A[:n, n] = eq.left_null if eq.left_null is not None else left_null_vector(ev.jac_u)
    A[:n, n + 1] = ev.column(parameter)
    A[n, :n] = sh.phase_direction(u, eq.problem.symmetry)
    D = np.ones(n + 2)
    D[:n] = 1.0 / math.sqrt(n)
    _, sv, Vt = np.linalg.svd(A / D)
    return sv, Vt / D


def _shooting(eq: Equilibrium, segments: int | None = None) -> sh.Shooting:
    """The shooting system of eq's problem, at its alpha, on its segments (or ``segments``)."""
    return sh.Shooting(eq.problem, eq.alpha, segments or eq.segments, eq.options.integration)


@dataclass
class _Corrected:
    res: NewtonResult
    tangent_u: np.ndarray
    tangent_lam: float
    det_sign: float
    det_log: float
    w_next: np.ndarray
    soft: np.ndarray | None = None  # soft (u, lam) directions at the point, rows


@single_threaded
def _correct(prev: PathPoint, w: np.ndarray, h: float, options: ContinuationOptions,
             lam_fixed: float | None = None,
             start: tuple[np.ndarray, float] | None = None, min_iter: int = 0) -> _Corrected | None:
    """Predict along the tangent by arclength h and correct (or land on lam_fixed).

    ``start`` (u, lam), if given, is where Newton starts instead of the tangent predictor;
    the point sought is the same (the arclength row still measures h along the tangent).
    """
    eq = prev.eq
    p = prev.parameter
    u_pred = eq.unknowns + h * prev.tangent_u
    lam_pred = prev.lam + h * prev.tangent_lam
    g = sh.phase_direction(eq.unknowns, eq.problem.symmetry)
    if lam_fixed is not None:
        # natural-parameter corrector at lam_fixed: the row is lam - lam_fixed = 0
        h_lam = (lam_fixed - prev.lam) / prev.tangent_lam
        u_pred = eq.unknowns + h_lam * prev.tangent_u
        b = Bordering(u_ref=eq.unknowns, g=g, w=w, free=p,
                      t_u=np.zeros_like(u_pred), t_lam=1.0, u_pred=u_pred, lam_pred=lam_fixed)
        lam_pred = lam_fixed
    else:
        b = Bordering(u_ref=eq.unknowns, g=g, w=w, free=p,
                      t_u=prev.tangent_u / u_pred.size, t_lam=prev.tangent_lam,
                      u_pred=u_pred, lam_pred=lam_pred)
    u0, lam0 = (u_pred, lam_pred) if start is None else start
    params = {**eq.params, p: lam0}
    if eq.problem.inadmissible(params):
        return None
    system = sh.Shooting(eq.problem, eq.alpha, eq.segments, options.solver.integration)
    res = solve_system(system, u0, params, b, options.solver, min_iter)
    if res.status is not Status.CONVERGED or res.lu is None:
        return None
    n = res.u.size
    if lam_fixed is not None:
        # tangent at the landed point: re-factor with the arclength row of the old tangent
        assert res.evaluation is not None
        b2 = replace(b, t_u=prev.tangent_u / n, t_lam=prev.tangent_lam)
        from valrod.equilibrium.solver import bordered_matrix

        lu = Factored.of(bordered_matrix(res.evaluation, b2))
    else:
        lu = res.lu
    soft = _soft_uv(lu, n)
    tu, tl = _tangent_from_lu(lu, n)
    # the sign of a numerically singular determinant is noise: 0 means unknown (no branch
    # point is bracketed by it)
    sign, logabs = (0.0, 0.0) if lu.ill_conditioned() else lu.det()
    return _Corrected(res, tu, tl, sign, logabs, left_null_from_lu(lu, n), soft)


def _point(c: _Corrected, prev: PathPoint, h: float, options: ContinuationOptions) -> PathPoint:
    eq = equilibrium_from(c.res, prev.eq.alpha, options.solver, prev.eq.problem)
    eq.left_null = c.w_next
    return PathPoint(eq=eq, parameter=prev.parameter, tangent_u=c.tangent_u,
                     tangent_lam=c.tangent_lam, step_size=h, det_sign=c.det_sign,
                     det_log=c.det_log, arclength=prev.arclength + h)


def _secant(prev: PathPoint, u: np.ndarray, lam: float) -> np.ndarray:
    """The step prev -> (u, lam) in the path's observables (lambda, Q, T)."""
    return np.concatenate(([lam - prev.lam], _observed(prev.eq.problem, u - prev.eq.unknowns)))


def _observed(problem: Problem, du: np.ndarray) -> np.ndarray:
    """A change of the unknowns in the problem's observables (Q, T): the outputs are
    components of the unknowns, so this is their change too."""
    return np.array([problem.outputs[k].of(du) for k in ("Q", "T")])


def _reverses(last: np.ndarray | None, step: np.ndarray) -> bool:
    """True if a step goes back along the previous one in (lambda, Q, T): their dot
    product negative, with at least two of the three moving the other way. A fold turns
    lambda back and an extremum Q or T, one at a time; at st = 50 (Q ~ 0.2, T ~ 0.01) phi
    outweighs Q and T in the dot product and a phi-fold alone would look like a reversal.
    The observables, not the unknowns: a tight loop's slide along the rod (a soft
    direction) moves on steadily in the unknowns while the state goes back."""
    if last is None:
        return False
    return float(last @ step) < 0.0 and int(np.sum(last * step < 0.0)) >= 2


def _along(c: _Corrected, step: np.ndarray, problem: Problem) -> _Corrected:
    """c with its tangent pointing the way the step to it went, in (lambda, Q, T): turned
    back if it points against the step (``_reverses``).

    The extended solve orients the new tangent by the old one (t_old.v = 1); where the old
    one is mostly a soft direction that sign is noise (st = 1.05 past its loop: the new
    tangent turned all of lambda, Q and T back on a step that went forward). A flipped
    tangent flips the sign of the determinant det [J; t] with it."""
    if not _reverses(step, np.concatenate(([c.tangent_lam], _observed(problem, c.tangent_u)))):
        return c
    return replace(c, tangent_u=-c.tangent_u, tangent_lam=-c.tangent_lam, det_sign=-c.det_sign)


def _oriented(prev: PathPoint, c: _Corrected, opts: ContinuationOptions) -> _Corrected | None:
    """c with its tangent pointing the way the step to it went (``_along``), or None if that
    tangent turned by more than max_turn from prev's.

    Where c has a soft direction (a tight loop's slide) its tangent from the extended
    solve can be mostly that direction with a noise-set sign, turned away from the path
    while the step itself went on smoothly (st = 1.05 at T = 6350: every step down to
    min_step converged along prev's tangent, and each new tangent pointed back). There the
    secant prev -> c, if it keeps within max_turn of prev's tangent, is c's tangent."""
    lam = _lam_of(c, prev.parameter)
    c = _along(c, _secant(prev, c.res.u, lam), prev.eq.problem)
    if _turn_angle(prev, c.tangent_u, c.tangent_lam, c.soft) <= opts.max_turn:
        return c
    if c.soft is None or c.soft.shape[0] == 0 or prev.tangent_u.size != c.res.u.size:
        return None
    su, sl = _normalise(c.res.u - prev.eq.unknowns, lam - prev.lam)
    if _turn_angle(prev, su, sl, c.soft) > opts.max_turn:
        return None
    return replace(c, tangent_u=su, tangent_lam=sl)


def _turn_angle(a: PathPoint, tu: np.ndarray, tl: float,
                soft: np.ndarray | None = None) -> float:
    """Angle between the tangent of ``a`` and (tu, tl), both taken without the soft
    directions of the new point (its own tangent has none; the old one may, e.g. from
    the SVD after a remesh, or from the other point's slightly different soft mode)."""
    n = tu.size
    ta, la = a.tangent_u, a.tangent_lam
    if soft is not None and soft.shape[0] and ta.size == n:
        ta, la = _normalise(*_without(soft, ta, la))
        tu, tl = _normalise(*_without(soft, tu, tl))
    cos = float(ta @ tu) / n + la * tl
    return math.acos(max(-1.0, min(1.0, cos)))


def start_point(eq: Equilibrium, parameter: str, direction: int) -> PathPoint:
    """The first point of a path through the converged equilibrium eq."""
    if parameter not in eq.problem.control_names:
        raise ValueError(f"parameter must be one of the controls of the {eq.problem.name}, "
                         f"{' or '.join(repr(c) for c in eq.problem.control_names)}; got {parameter!r}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    if not eq.converged:
        raise ValueError(f"the start of a path must be a converged equilibrium ({eq.message})")
    tu, tl = initial_tangent(eq, parameter, direction)
    p = PathPoint(eq=eq, parameter=parameter, tangent_u=tu, tangent_lam=tl, step_size=0.0,
                  det_sign=0.0, special="endpoint", special_status="converged")
    if abs(tl) < 1e-6:
        # vertical start (e.g. phi-path at st = 3, a branch point): the control moves at
        # second order; orient the tangent by a trial step so that lambda moves as asked
        w = eq.left_null if eq.left_null is not None else None
        if w is not None:
            trial = _correct(p, w, 1e-2, ContinuationOptions(solver=eq.options))
            if trial is not None and trial.res.params[parameter] * direction < p.lam * direction:
                p = replace(p, tangent_u=-tu, tangent_lam=-tl)
    return p


def trace(start: Equilibrium | PathPoint, parameter: str, direction: int = 1,
          options: ContinuationOptions | None = None,
          stop: list[StopReason] | None = None,
          until: Callable[[PathPoint], StopReason | None] | None = None) -> Iterator[PathPoint]:
    """Yield the points of the path through ``start`` in one direction, one per step.

    The first point yielded is the start (an Equilibrium, or a PathPoint whose tangent is
    used as given, e.g. for branch switching). Stops at the bounds (landed on exactly), on
    return to a planar state at one of ``stop_at_planar``, when |F| exceeds max_force,
    after max_points, when the step size falls below min_step, or when ``until`` (called
    with every point after the start, located special points included) returns a reason;
    the reason is appended to ``stop`` if given. Points keep everything needed to re-solve
    them or draw them. The steps are ``engine.drive``'s, of a ``_PathSystem``.
    """
    opts = options or ContinuationOptions()
    first = _first_point(start, parameter, direction, opts)
    yield first
    path = _PathSystem(first, parameter, opts, until)
    run = Run(path, path.steps, path.events, opts.max_points, stops=stop if stop is not None else [])
    # a step's special points come first, by arclength, then its own point
    for index, p in enumerate(drive(run, first), start=1):
        p.index = index
        yield p


def _first_point(start: Equilibrium | PathPoint, parameter: str, direction: int,
                 opts: ContinuationOptions) -> PathPoint:
    """The start of a path (index 0, arclength 0) with its events' quantities, marked as
    the point of every event met there already (``_met_at``)."""
    if isinstance(start, PathPoint):
        first = replace(start, index=0, arclength=0.0)
    else:
        first = start_point(start, parameter, direction)
    first.index = 0
    _evaluate_events(first, list(opts.events))
    for e in opts.events:
        if _met_at(first, e):
            _mark_at_start(first, e)
    return first


def _met_at(p: PathPoint, e: Event) -> bool:
    """True if e's quantity is at or below its level at p: met there (at a path's start,
    the rod overlaps itself before any twist), not to be met again."""
    return p.values.get(e.name, math.nan) <= e.level


class _PathSystem:
    """A path of equilibria in one control as the ``engine.System`` that ``drive`` steps:
    pseudo-arclength steps in the weighted norm (``steps``), landed on the milestones and
    bounds of the control, corrected by ``_correct``; its special points and the options'
    events are ``events``. It keeps what one step hands the next: the vector w of the
    bordering, and the secant of the step that reached the last point."""

    def __init__(self, first: PathPoint, parameter: str, opts: ContinuationOptions,
                 until: Callable[[PathPoint], StopReason | None] | None) -> None:
        self.parameter, self.opts, self.until = parameter, opts, until
        self.w = first.eq.left_null if first.eq.left_null is not None else _left_null_of(first.eq)
        control = first.eq.problem.control(parameter)
        self.lo, self.hi = max(opts.bounds[0], control.lower), min(opts.bounds[1], control.upper)
        self.targets = sorted(set(opts.milestones) | set(opts.stop_at_planar)
                              | {v for v in (self.lo, self.hi) if math.isfinite(v)})
        self.last_secant: np.ndarray | None = None  # of the step that reached prev, (lam, Q, T)
        self.last_step: tuple[np.ndarray, float] | None = None  # the same as a unit (u, lam) tangent
        self.on_secant = False  # prev's tangent was replaced by last_step (see advance)
        self.landing: float | None = None  # the milestone or bound the last step landed on
        self.steps = StepControl(opts.step, opts.min_step, opts.max_step,
                                 iteration_rules(opts.target_iterations))
        tests = _tests(first.eq.problem)
        fold = _TestEvent(self, "fold", tests["fold"], ("fold", "fold"))
        self.events: list[EngineEvent[PathPoint]] = [
            fold, _TestEvent(self, "Q", tests["Q"], ("Q_max", "Q_min")),
            _TestEvent(self, "T", tests["T"], ("T_max", "T_min")), _BranchPointEvent(self, fold),
            *(_UserEvent(self, e, pending=not _met_at(first, e)) for e in opts.events)]

    def limit(self, prev: PathPoint, h: float) -> float:
        """h within max_step, and within max_dlam of the control."""
        h = min(h, self.opts.max_step)
        if abs(prev.tangent_lam) * h > self.opts.max_dlam:
            h = self.opts.max_dlam / abs(prev.tangent_lam)
        return h

    def advance(self, prev: PathPoint, h: float) -> Step[PathPoint] | Retry[PathPoint] | Failed:
        """The step of arclength h from prev, landed on the nearest milestone or bound that
        the prediction crosses (by the free step where that fails, once h <= 4 min_step).
        Refused if it goes past a bound, over a milestone the prediction did not cross, or
        back along the step that reached prev (then tried again once, along that step)."""
        landing = self._landing(prev, h)
        c = None if landing is None else self._corrected(prev, h, landing)
        if landing is not None and c is None and h > 4 * self.opts.min_step:
            return Failed("no corrector converged on the milestone")
        if c is None:
            landing = None
            c = self._corrected(prev, h, None)
            if c is not None and self._refused(prev, c, h):
                c = None
        if c is None:
            return Failed("no corrector converged")
        if _reverses(self.last_secant, _secant(prev, c.res.u, _lam_of(c, self.parameter))):
            # prev's tangent is mostly a soft direction (a tight loop's slide, st = 1.05 at
            # T = 4400): its arclength row measured the step along noise, and the corrector
            # went back along the path. Step along the secant that reached prev instead
            if not self.on_secant and self.last_step is not None:
                self.on_secant = True
                return Retry(replace(prev, tangent_u=self.last_step[0], tangent_lam=self.last_step[1]))
            return Failed("the corrector went back along the path")
        h_eff = _arclength_between(prev, c.res.u, c.res.params[self.parameter])
        point = _point(c, prev, h_eff, self.opts)
        if landing is not None:
            point.special = "milestone"
            point.special_status = "converged"
        self.evaluate(point)
        self.landing = landing
        return Step(point, h_eff, c.res.iterations, data=c)

    def _landing(self, prev: PathPoint, h: float) -> float | None:
        """The milestone or bound nearest prev that the predicted step by h crosses."""
        lam_next = prev.lam + h * prev.tangent_lam
        crossed = _crossings(prev.lam, lam_next, self.targets, self.opts.milestone_spacing)
        return min(crossed, key=lambda t: abs(t - prev.lam)) if crossed else None

    def _corrected(self, prev: PathPoint, h: float, landing: float | None) -> _Corrected | None:
        """The corrected point by h from prev (on the control ``landing``), its tangent
        oriented (``_oriented``); None if either fails."""
        c = _correct(prev, self.w, h, self.opts, lam_fixed=landing)
        return None if c is None else _oriented(prev, c, self.opts)

    def _refused(self, prev: PathPoint, c: _Corrected, h: float) -> bool:
        """True for a free step to c that goes beyond a bound (never without landing on it),
        or whose corrector crossed a milestone the predictor did not: a step over a fold (up
        past the fold, back down past phi = 3 pi at st = 2), which would leave it out.
        Shorter, until the prediction crosses it."""
        lam_new = c.res.params[self.parameter]
        if not self.lo - 1e-12 <= lam_new <= self.hi + 1e-12:
            return True
        return h > 4 * self.opts.min_step and bool(
            _crossings(prev.lam, lam_new, self.targets, self.opts.milestone_spacing))

    def stuck(self, prev: PathPoint, h: float, failure: Failed) -> StopReason:
        eq = prev.eq
        return StopReason(Stop.STEP_TOO_SMALL,
                          f"continuation stopped at {self.parameter} = {prev.lam:.10g} (Q = {eq.Q:.6g}, "
                          f"T = {eq.T:.6g}): no corrector converged down to step {self.opts.min_step:g}")

    def keep(self, prev: PathPoint, step: Step[PathPoint]) -> PathPoint:
        """The step's point on a finer mesh if its tension asks for one (``_maybe_remesh``),
        and the step's secant for the next step's reversal test."""
        c: _Corrected = step.data
        self.w = c.w_next
        point = _maybe_remesh(step.point, self.opts)
        if point.eq.segments != prev.eq.segments:
            assert point.eq.left_null is not None
            self.w = point.eq.left_null
        self.last_secant = _secant(prev, c.res.u, _lam_of(c, self.parameter))  # the same across a remesh
        self.last_step = (_normalise(point.eq.unknowns - prev.eq.unknowns, point.lam - prev.lam)
                          if point.eq.unknowns.size == prev.eq.unknowns.size else None)
        self.on_secant = False
        return point

    def stop_at(self, p: PathPoint, located: bool) -> StopReason | None:
        """A bound landed on, |F| beyond max_force, a return to a planar state at one of
        stop_at_planar, or the caller's ``until``, after the point p (``located``: a special
        point, for which only the last two count)."""
        why = self._planar_special(p) if located else self._stop_after_step(p)
        if why is None and self.until is not None:
            why = self.until(p)
        return why

    def _planar_special(self, sp: PathPoint) -> StopReason | None:
        """Where the return to the planar state is itself degenerate (at st = 3 the path
        meets phi = 4 pi with a vertical tangent), it is found as a located extremum next to
        the milestone rather than on it."""
        target = next((t for t in self.opts.stop_at_planar if abs(sp.lam - t) < 1e-6), None)
        if target is not None and is_planar(sp.eq):
            return StopReason(Stop.PLANAR, f"returned to a planar state at {self.parameter} = {target:g}")
        return None

    def _stop_after_step(self, p: PathPoint) -> StopReason | None:
        landing, opts, name = self.landing, self.opts, self.parameter
        if landing is not None and landing in (self.lo, self.hi):
            return StopReason(Stop.BOUND, f"reached the bound {name} = {landing:g}")
        if float(np.linalg.norm(p.eq.unknowns[0:3])) > opts.max_force:
            return StopReason(Stop.MAX_FORCE, f"|F| exceeded max_force = {opts.max_force:g} at "
                              f"{name} = {p.lam:.10g} (T = {p.eq.T:.6g})")
        if landing is not None and landing in opts.stop_at_planar and is_planar(p.eq):
            return StopReason(Stop.PLANAR, f"returned to a planar state at {name} = {landing:g}")
        return None

    def budget(self, count: int) -> StopReason:
        points = f"{self.opts.max_points} point" + ("" if self.opts.max_points == 1 else "s")
        return StopReason(Stop.MAX_POINTS, f"stopped after {points} (max_points)")

    def locate_failed(self, prev: PathPoint, step: Step[PathPoint], labels: str) -> str:
        """(None of a path's events is required: one not located is passed by.)"""
        return f"could not locate {labels} after {self.parameter} = {prev.lam:.10g}"

    def located(self, prev: PathPoint, step: Step[PathPoint], fa: float, fb: float,
                tau: Callable[[_Corrected], float], kind: str) -> PathPoint | None:
        """The special point of this kind in the step from prev, where tau (fa at prev, fb
        at the step's point) is zero (``_regula_falsi``); None if not located."""
        return _regula_falsi(prev, self.w, step.h, fa, fb, tau, self.opts, kind, step.data)

    def evaluate(self, p: PathPoint) -> None:
        """The options' events' quantities at p, into p.values."""
        _evaluate_events(p, list(self.opts.events))


def _left_null_of(eq: Equilibrium) -> np.ndarray:
    """The left null vector of eq's Jacobian J_u, by SVD (for a start that has none)."""
    ev = _shooting(eq).evaluate(eq.unknowns, eq.params, None)
    assert ev.jac_u is not None
    return left_null_vector(ev.jac_u)


class _PathEvent:
    """What the events of a path share: none ends it by itself (``_PathSystem.stop_at``
    decides after each of its points); a hit carries its point's arclength along the path,
    which orders the hits of a step."""

    label = ""
    terminal = False

    def __init__(self, path: _PathSystem) -> None:
        self.path = path

    def stop(self, hit: Hit[PathPoint]) -> StopReason:
        return StopReason(Stop.STOPPED, f"stopped at {self.label}")


class _TestEvent(_PathEvent):
    """The special points where a test function of the tangent (t_u, t_lam) changes sign
    along a step: the fold (t_lam), the extrema of Q (dQ/ds) or of T (dT/ds), of kind
    ``kinds[0]`` where the test falls from positive, ``kinds[1]`` where it rises; located by
    regula falsi on the arclength. Both tangents are taken without the loop-slide directions
    (``_without``): their component there is integration noise, which flips the signs of the
    test functions at random."""

    def __init__(self, path: _PathSystem, label: str, test: Callable[[np.ndarray, float], float],
                 kinds: tuple[str, str]) -> None:
        super().__init__(path)
        self.label, self.test, self.kinds = label, test, kinds
        self.last: tuple[Step[PathPoint], PathPoint | None] | None = None  # the last step scanned

    def hits(self, prev: PathPoint, step: Step[PathPoint]) -> list[Hit[PathPoint]]:
        sp = self._located(prev, step)
        self.last = (step, sp)
        if sp is None:
            return []
        self.path.evaluate(sp)
        return [Hit(sp, self, sp.arclength)]

    def found(self, step: Step[PathPoint]) -> PathPoint | None:
        """The point this event located in ``step`` (None: none, or not scanned yet)."""
        return self.last[1] if self.last is not None and self.last[0] is step else None

    def _located(self, prev: PathPoint, step: Step[PathPoint]) -> PathPoint | None:
        c: _Corrected = step.data
        n = c.res.u.size
        soft = c.soft if c.soft is not None and prev.tangent_u.size == n else np.zeros((0, n + 1))
        test = self.test
        a = test(*_without(soft, prev.tangent_u, prev.tangent_lam))
        b = test(*_without(soft, c.tangent_u, c.tangent_lam))
        # test functions that vanish identically (dQ/ds on a planar branch) are noise
        if abs(a) < _NOISE or abs(b) < _NOISE or (a > 0) == (b > 0):
            return None
        kind = self.kinds[0] if a > 0 else self.kinds[1]
        if kind not in self.path.opts.locate:
            return None

        def tau(cc: _Corrected) -> float:
            sc = cc.soft if cc.soft is not None else np.zeros((0, n + 1))
            return test(*_without(sc, cc.tangent_u, cc.tangent_lam))

        return self.path.located(prev, step, a, b, tau, kind)


class _BranchPointEvent(_PathEvent):
    """The branch points: the determinant of the extended Jacobian changes sign along a step
    (its sign known at both ends, on the same mesh), located by regula falsi. A pitchfork
    met along its bifurcating branch: that branch folds exactly at the branch point, and the
    fold is located far better than the sign of a determinant whose corrector lands on the
    other branch past the corner; so a branch point only bracketed in a step whose fold was
    located (by ``fold``, scanned before this event) is that fold, relabelled."""

    label = "branch_point"

    def __init__(self, path: _PathSystem, fold: _TestEvent) -> None:
        super().__init__(path)
        self.fold = fold

    def hits(self, prev: PathPoint, step: Step[PathPoint]) -> list[Hit[PathPoint]]:
        c: _Corrected = step.data
        if not ("branch_point" in self.path.opts.locate and prev.det_sign != 0.0 and c.det_sign != 0.0
                and prev.eq.segments == c.res.segments and prev.det_sign != c.det_sign
                and prev.tangent_u.size == c.res.u.size):
            return []
        ref = prev.det_log

        def tau_det(cc: _Corrected) -> float:
            return cc.det_sign * math.exp(max(-700.0, min(700.0, cc.det_log - ref)))

        sp = self.path.located(prev, step, prev.det_sign, tau_det(c), tau_det, "branch_point")
        if sp is None:
            return []
        fold = self.fold.found(step)
        if fold is not None and sp.special_status != "converged":
            sp = replace(fold, special="branch_point", special_status="bracketed")
        self.path.evaluate(sp)
        return [Hit(sp, self, sp.arclength)]


class _UserEvent(_PathEvent):
    """An ``Event`` of the options, met the first time its quantity falls through its level
    along the path (``pending`` until then; never if met at the start), located by
    ``_locate_event``."""

    def __init__(self, path: _PathSystem, event: Event, pending: bool) -> None:
        super().__init__(path)
        self.event, self.label, self.pending = event, event.name, pending

    def hits(self, prev: PathPoint, step: Step[PathPoint]) -> list[Hit[PathPoint]]:
        if not self.pending or not _crossed(self.event, prev, step.point):
            return []
        self.pending = False
        met = _locate_event(self.event, prev, step.data, step.point, step.h, self.path.w, self.path.opts)
        if met is None:
            return []
        self.path.evaluate(met)
        return [Hit(met, self, met.arclength)]


def _evaluate_events(p: PathPoint, events: list[Event]) -> None:
    """The quantities of the events at p, into p.values (NaN where one cannot be computed,
    which brackets nothing)."""
    for e in events:
        if e.name not in p.values:
            try:
                p.values[e.name] = float(e.quantity(p.eq))
            except (RuntimeError, ValueError, FloatingPointError):
                p.values[e.name] = math.nan


def _mark_at_start(p: PathPoint, e: Event) -> None:
    """The start p as the point of event e, met there already (status ``at start``): a rod
    that overlaps itself before any twist. A start that is another special point keeps
    that name, with the event's facts in its info."""
    if p.special in ("", "endpoint"):
        p.special, p.special_status = e.kind, "at start"
    _record_facts(p, e)


def _record_facts(p: PathPoint, e: Event) -> None:
    """Event e's level and what its ``describe`` says of p's state, into p.info."""
    p.info[e.name + "_level"] = e.level
    if e.describe is not None:
        try:
            p.info.update(e.describe(p.eq))
        except (RuntimeError, ValueError, FloatingPointError):
            pass


def _crossed(e: Event, a: PathPoint, b: PathPoint) -> bool:
    """True if e's quantity falls through its level from a to b."""
    fa, fb = a.values.get(e.name, math.nan), b.values.get(e.name, math.nan)
    return fa > e.level >= fb


def _locate_event(e: Event, prev: PathPoint, c: _Corrected, point: PathPoint, h: float,
                  w: np.ndarray, opts: ContinuationOptions) -> PathPoint | None:
    """The point between prev and c (``point``, with its events' values) where e's
    quantity equals its level."""
    alpha = prev.eq.alpha

    def tau(cc: _Corrected) -> float:
        try:
            return float(e.quantity(equilibrium_from(cc.res, alpha, opts.solver, prev.eq.problem))) - e.level
        except (RuntimeError, ValueError, FloatingPointError):
            return math.nan

    fa = prev.values[e.name] - e.level
    fb = point.values[e.name] - e.level
    if not (fa > 0 >= fb):
        return None
    # on states solved and integrated to 1e-12 where they can be: a quantity that changes
    # slowly along the path (the thickness before a tight loop, dphi/dthickness ~ 500 at
    # st = 1.2) carries the states' 1e-10 error into its location (2e-8 in phi there)
    solver = opts.solver
    tight = replace(opts, solver=replace(solver, tol=min(solver.tol, 1e-12), rtol=min(solver.rtol, 1e-12),
                                         atol=min(solver.atol, 1e-14)))
    sp = _regula_falsi(prev, w, h, fa, fb, tau, tight, e.kind, c)
    if sp is None or sp.special_status != "converged":
        sp = _regula_falsi(prev, w, h, fa, fb, tau, opts, e.kind, c) or sp
    if sp is None:
        return None
    _evaluate_events(sp, [e])
    _record_facts(sp, e)
    return sp


def _arclength_between(prev: PathPoint, u: np.ndarray, lam: float) -> float:
    """Arclength of a step: the projection of the secant on the previous tangent."""
    return float(prev.tangent_u @ (u - prev.eq.unknowns)) / u.size + prev.tangent_lam * (lam - prev.lam)


_NOISE = 1e-12

def _tests(problem: Problem) -> dict[str, Callable[[np.ndarray, float], float]]:
    """The test functions of the special points along a path of ``problem``, of its
    tangent (t_u, t_lam): the fold's t_lam, dQ/ds and dT/ds."""
    Q, T = problem.outputs["Q"], problem.outputs["T"]
    return {"fold": lambda tu, tl: tl, "Q": lambda tu, tl: Q.of(tu), "T": lambda tu, tl: T.of(tu)}


def _regula_falsi(prev: PathPoint, w: np.ndarray, h: float, fa: float, fb: float,
                  tau: Callable[[_Corrected], float], opts: ContinuationOptions,
                  kind: str, end: _Corrected, max_iter: int = 40) -> PathPoint | None:
    """Zero of tau(arclength) in (0, h) by ``locate.illinois``.

    ``end`` is the corrected point at h. Each trial point's Newton starts from the line
    between the two corrected points that bracket it (error O(width^2), so the late trials
    start within rounding of the answer) rather than from the tangent at prev.
    """
    param = prev.parameter
    # a bracket end: (arclength, unknowns, lam, its corrected point); None is prev itself
    End = tuple[float, np.ndarray, float, _Corrected]

    def trial(x: float, lo: End | None, hi: End | None) -> tuple[float, End] | None:
        a_, ua, la = (0.0, prev.eq.unknowns, prev.lam) if lo is None else lo[:3]
        b_, ub, lb = (h, end.res.u, _lam_of(end, param)) if hi is None else hi[:3]
        r = (x - a_) / (b_ - a_)
        cc = _correct(prev, w, x, opts, start=((1 - r) * ua + r * ub, (1 - r) * la + r * lb))
        if cc is None:
            cc = _correct(prev, w, x, opts)  # from the tangent predictor after all
        if cc is None:
            return None
        fx = tau(cc)
        return (fx, (x, cc.res.u, _lam_of(cc, param), cc)) if math.isfinite(fx) else None

    root = illinois(trial, 0.0, fa, h, fb, xtol=opts.locate_tol * max(1.0, h), gtol=1e-13,
                    max_iter=max_iter, pa=None, pb=(h, end.res.u, _lam_of(end, param), end))
    if root.payload is None:
        return None
    x, cc = root.x, root.payload[3]
    # a trial that started within tolerance stopped there: one Newton step more for the
    # special point itself
    polished = _correct(prev, w, x, opts, start=(cc.res.u, _lam_of(cc, param)), min_iter=1)
    if polished is not None:
        cc = polished
    h_eff = _arclength_between(prev, cc.res.u, cc.res.params[param])
    p = _point(cc, prev, h_eff, opts)
    p.special = kind
    p.special_status = "converged" if root.converged else "bracketed"
    p.bracket = (prev.arclength, prev.arclength + h)
    return p


def _lam_of(c: _Corrected, parameter: str) -> float:
    """The continued parameter's value at a corrected point."""
    return float(c.res.params[parameter])


def _maybe_remesh(point: PathPoint, opts: ContinuationOptions) -> PathPoint:
    """Refine the shooting mesh when the tension makes segments too long (never coarsen)."""
    eq = point.eq
    if opts.solver.segments is not None:
        return point
    want = sh.segments_for(float(np.linalg.norm(eq.unknowns[0:3])), eq.rate)
    if want <= eq.segments:
        return point
    want = max(want, eq.segments + 2)
    integ = opts.solver.integration
    try:
        u_new = sh.remesh(eq.unknowns, eq.rate, eq.alpha, eq.segments, want, integ)
    except sh.IntegrationError:
        return point  # keep the point on its old mesh: it is a converged equilibrium there
    # polish on the new mesh at the same control, then recompute the tangent there
    from valrod.equilibrium.solver import solve_problem

    res = solve_problem(eq.problem, eq.params, eq.alpha, u_new, want, replace(opts.solver, segments=want))
    if res.status is not Status.CONVERGED:
        return point
    new_eq = equilibrium_from(res, eq.alpha, opts.solver, eq.problem)
    direction = int(math.copysign(1, point.tangent_lam)) if abs(point.tangent_lam) > 1e-8 else 1
    tu, tl = initial_tangent(new_eq, point.parameter, direction)
    # orient like the old tangent (compare the control and the force/moment at the clamp)
    old_dir = np.concatenate((point.tangent_u[:6], [point.tangent_lam]))
    new_dir = np.concatenate((tu[:6], [tl]))
    if float(old_dir @ new_dir) < 0:
        tu, tl = -tu, -tl
    return replace(point, eq=new_eq, tangent_u=tu, tangent_lam=tl, det_sign=0.0, det_log=0.0)


def is_planar(eq: Equilibrium, tol: float = 1e-5) -> bool:
    """True if Q = 0 and the centreline lies in one plane through the x axis.

    The tolerance is loose enough for planar states that are also branch points (at
    st = 3 the start O and the return D are), where the solution is determined only to
    ~1e-6; a genuine non-planar crossing of phi = 2 k pi has |Q| of order one.
    """
    if abs(eq.Q) > tol * (1.0 + abs(eq.T)):
        return False
    Y = eq.node_states()
    # a planar rod bends about the plane normal: the clamp moment (0, M2, M3) is along it
    m = np.array([0.0, eq.unknowns[4], eq.unknowns[5]])
    if np.linalg.norm(m) == 0:
        return False
    normal = m / np.linalg.norm(m)
    scale = 1.0 + float(np.max(np.abs(Y[:, 0:3])))
    out_of_plane = float(np.max(np.abs(Y[:, 10:13] @ normal)))
    return out_of_plane < tol * scale


def run(start: Equilibrium, parameter: str, direction: int = 1,
        options: ContinuationOptions | None = None) -> tuple[list[PathPoint], StopReason]:
    """All points of ``trace`` in a list, with the reason it stopped."""
    stop: list[StopReason] = []
    pts = list(trace(start, parameter, direction, options, stop))
    return pts, (stop[0] if stop else StopReason(Stop.STOPPED, "stopped"))


def milestones_between(lo: float, hi: float, spacing: float) -> Iterator[float]:
    """Multiples of ``spacing`` inside [lo, hi] (e.g. phi = k pi), generated lazily.

    The interval must be finite (an unbounded path takes ``milestone_spacing`` instead).
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"milestones need a finite interval and a positive spacing, got "
                         f"[{lo!r}, {hi!r}] by {spacing!r}")
    k0 = math.ceil(lo / spacing - 1e-9)
    k1 = math.floor(hi / spacing + 1e-9)
    return (k * spacing for k in range(k0, k1 + 1))


def _crossings(a: float, b: float, targets: list[float], spacing: float | None) -> list[float]:
    """The targets t with a < t <= b (or b <= t < a) other than a itself, and the nearest
    multiple of ``spacing`` so placed (``_lattice_crossing``)."""
    out = [t for t in targets if (a < t <= b or b <= t < a) and abs(t - a) > 1e-12]
    if spacing is not None:
        t = _lattice_crossing(a, b, spacing)
        if t is not None:
            out.append(t)
    return out


def _lattice_crossing(a: float, b: float, spacing: float) -> float | None:
    """The multiple k * spacing nearest to a with a < t <= b (or b <= t < a), if any, that
    is not a itself (|t - a| > 1e-12), the same float that ``milestones_between`` gives."""
    lo, hi = min(a, b), max(a, b)
    k0 = math.ceil(lo / spacing - 1e-9)
    k1 = math.floor(hi / spacing + 1e-9)
    ks = range(k0, k1 + 1) if b >= a else range(k1, k0 - 1, -1)
    for k in ks:
        t = k * spacing
        if (a < t <= b or b <= t < a) and abs(t - a) > 1e-12:
            return t
    return None


def switch_branch(bp: PathPoint, direction: int = 1) -> PathPoint:
    """Start point on the other branch through the branch point bp.

    At a simple branch point the augmented Jacobian [J_u, w, J_lam; g, 0, 0] has a
    two-dimensional null space holding both branches' tangents; the new branch is taken
    along the null vector orthogonal (in the weighted norm) to the tangent of the branch
    that was followed. ``direction`` chooses the sign (+1: increasing Q, or the control
    where Q does not move).
    """
    eq = bp.eq
    n = eq.unknowns.size
    sv, Vt = _augmented_null_space(eq, bp.parameter, "cannot switch branch")
    null = Vt[-2:]  # the two smallest singular directions
    old = np.concatenate((bp.tangent_u, [0.0, bp.tangent_lam]))
    W = np.ones(n + 2)
    W[:n] = 1.0 / n
    W[n] = 0.0
    # component of the null space orthogonal to the old tangent
    coeff = np.array([float((v * W) @ old) for v in null])
    v = coeff[1] * null[0] - coeff[0] * null[1]
    tu, tl = _normalise(v[:n], float(v[n + 1]))
    dQ = eq.problem.outputs["Q"].of(tu)
    key = dQ if abs(dQ) > 1e-8 else (tl if abs(tl) > 1e-8 else float(np.max(tu[1:3])))
    if key * direction < 0:
        tu, tl = -tu, -tl
    return replace(bp, tangent_u=tu, tangent_lam=tl, special="branch_switch", det_sign=0.0,
                   det_log=0.0, index=0, arclength=0.0, bracket=None,
                   special_status="converged",
                   info={"null_space_gap": float(sv[-2] / max(sv[-3], 1e-300))})
