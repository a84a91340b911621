"""The fixed-length clamped rod with its end shortening controlled, computed as its own
problem (``valrod.rod.problem.FIXED_LENGTH``: lengths by the rod's length l, forces by EI/l^2,
moments by EI/l; controls the end shortening d and the twist phi).

The path is continued in d; every row is then also shown as the same state of the VAL
elastica (span L = l (1 - d), st = 1/(1 - d)), whose columns, stability test, topology and
contact the branch keeps as for the other studies, beside the fixed-length columns
``end_shortening`` (d), ``T_fixed`` (T l^2/EI) and ``Q_fixed`` (Q l/EI) read off the
fixed-length states themselves.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from valrod import interrupts
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import Equilibrium, Status, equilibrium_from, solve_problem
from valrod.equilibrium.solver import solve as newton_solve
from valrod.paths.branch import Branch
from valrod.paths.continuation import ContinuationOptions, Event, PathPoint
from valrod.paths.kinds import Stop, StopReason
from valrod.rod.problem import FIXED_LENGTH, VAL, val_unknowns
from valrod.studies.loading import assemble, follow, study_meta, validate_inputs, with_contact, with_work

ST_START, ST_MIN, MAX_FORCE = 1.01, 1.001, 600.0  # as the slackening path: st = l/L, |F| L^2/EI
D_STEP = 0.03  # largest change of d in one step (resolution of the curves over d in [0, 1))


def shortening(st: float) -> float:
    """The end shortening d = 1 - 1/st (a fraction of l) of a rod st times its span."""
    return 1.0 - 1.0 / st


def as_val(eq: Equilibrium) -> Equilibrium:
    """``_as_val`` of eq, computed once a state (kept in ``eq.memo``: the events of a path ask
    for it at every point, and its rows again)."""
    if "as_val" not in eq.memo:
        eq.memo["as_val"] = _as_val(eq)
    return eq.memo["as_val"]


def _as_val(eq: Equilibrium) -> Equilibrium:
    """The state of the fixed-length problem as an equilibrium of the VAL elastica (st =
    1/(1 - d); F by 1/st^2, M by 1/st, r by st), converged by the VAL system's own residual: the
    rescaled unknowns as they are if they meet the tolerance there, else polished by Newton on
    the same mesh (the integration in the span's scaling differs by its rounding: 2e-10 at
    st = 17). A state that does not converge so says why."""
    st = 1.0 / (1.0 - eq.params["d"])
    u = val_unknowns(eq.unknowns, st)
    system = sh.Shooting(VAL, eq.alpha, eq.segments, eq.options.integration)
    ev = system.evaluate(u, {"st": st, "phi": eq.phi}, None)
    residual = system.scaled_norm(ev.residual, u) if ev.ok else math.inf
    view = replace(eq, st=st, Q=eq.Q / st, T=eq.T / st**2, unknowns=u, residual=residual, left_null=None,
                   problem=VAL, controls=None)
    if not eq.converged or residual <= eq.options.tol:
        return view
    same_mesh = replace(eq.options, segments=eq.segments)
    polished = newton_solve(st, eq.phi, eq.alpha, guess=view, options=same_mesh)
    if polished.converged:
        return polished
    return replace(view, status=Status.NOT_EQUILIBRIUM,
                   message=f"as a VAL state its residual is {residual:.1e} and Newton did not bring it "
                           f"within tol = {eq.options.tol:g}: {polished.message}")


@dataclass(frozen=True)
class _OnVal:
    """An event's function of a VAL state, applied to a fixed-length state (picklable)."""

    f: Any

    def __call__(self, eq: Equilibrium) -> Any:
        return self.f(as_val(eq))


@dataclass(frozen=True)
class _ForceAbove:
    """The stop where |F| in the VAL scaling (EI/L^2) exceeds ``limit`` (the slackening path's)."""

    limit: float

    def __call__(self, p: PathPoint) -> StopReason | None:
        st = 1.0 / (1.0 - p.lam)
        F = float(np.linalg.norm(p.eq.unknowns[0:3])) / st**2
        if F <= self.limit:
            return None
        return StopReason(Stop.MAX_FORCE, f"|F| exceeded max_force = {self.limit:g} at st = {st:.10g} "
                                          f"(T = {p.eq.T / st**2:.6g})")


def _start(phi: float, alpha: float, opts: ContinuationOptions) -> Equilibrium:
    """The fixed-length state at st = ST_START (d = 1 - 1/1.01), twisted at that d to phi."""
    d0 = shortening(ST_START)
    res = solve_problem(FIXED_LENGTH, {"d": d0, "phi": 0.0}, alpha, options=opts.solver)
    eq = equilibrium_from(res, alpha, opts.solver, FIXED_LENGTH)
    if not eq.converged:
        raise RuntimeError(f"no planar start at st = {ST_START:g}: {eq.message}")
    if phi == 0.0:
        return eq
    tw = replace(opts, bounds=(min(0.0, phi), max(0.0, phi)), milestones=(phi,), stop_at_planar=(),
                 events=())
    pts, stop = follow(eq, "phi", 1 if phi > 0 else -1, tw, None)
    interrupts.check()  # interrupted before the path proper began: nothing to keep
    if stop.kind != "bound" or abs(pts[-1].eq.phi - phi) > 1e-12:
        raise RuntimeError(f"could not twist the rod at st = {ST_START:g} to phi = {phi:g}: {stop.message}")
    return pts[-1].eq


@with_work
def clamped_rod_path(st_max: float = 10.0, phi: float = 0.0, alpha: float = 1.0,
                     options: ContinuationOptions | None = None, radius: float | None = None,
                     thickness: bool = False) -> Branch:
    """Fixed-length clamped rod (length l) with its end shortening d controlled, from
    d = 1 - 1/1.01 up to 1 - 1/st_max (or back, past a fold of d, to 1 - 1/1.001), at the twist
    phi: continued in d on the fixed-length problem itself. The branch's rows are its states in
    both scalings: the VAL columns (st = 1/(1 - d), T = T_l / st^2, Q = Q_l / st, the stability,
    topology and contact of the same equilibria) and ``end_shortening``, ``T_fixed``, ``Q_fixed``.
    Its special points are the fixed-length problem's (folds of d, extrema of T_l and Q_l)."""
    if not (math.isfinite(st_max) and st_max > ST_START):  # also nan
        raise ValueError(f"st_max must be a finite number > {ST_START:g} (the path starts at st = "
                         f"{ST_START:g}, nearly straight), got {st_max!r}")
    _, phi, alpha = validate_inputs(ST_START, phi, alpha)
    base = options or ContinuationOptions()
    t0 = time.perf_counter()
    val_events = with_contact(base, radius).events  # functions of VAL states
    marks = {shortening(s) for s in base.milestones} | {shortening(ST_START)}
    opts = replace(base, bounds=(shortening(ST_MIN), shortening(st_max)), max_dlam=min(base.max_dlam, D_STEP),
                   milestones=tuple(sorted(marks)),
                   events=tuple(_on_val(e) for e in val_events))
    pts, stop = follow(_start(phi, alpha, opts), "d", 1, opts, None, until=_ForceAbove(MAX_FORCE))
    if stop.kind == "bound" and pts:  # the bound in both scalings
        d = pts[-1].lam
        stop = replace(stop, message=f"{stop.message} (st = {1.0 / (1.0 - d):.10g})")
    fixed = [p.eq for p in pts]
    rows = [replace(p, eq=as_val(p.eq)) for p in pts]
    meta = study_meta("clamped_rod", {"phi": phi, "alpha": alpha, "st_start": ST_START, "st_max": st_max,
                                 "st_min": ST_MIN, "max_force": MAX_FORCE}, opts, [stop],
                 time.perf_counter() - t0)
    meta["computed_as"] = FIXED_LENGTH.key  # the problem continued; the rows are VAL states
    if radius is not None:
        meta["inputs"]["radius"] = radius
    br = assemble("st", alpha, [rows], meta, True, True, "angle", thickness)
    br.columns["end_shortening"] = np.array([e.params["d"] for e in fixed])
    br.columns["T_fixed"] = np.array([e.T for e in fixed])
    br.columns["Q_fixed"] = np.array([e.Q for e in fixed])
    return br


def _on_val(e: Event) -> Event:
    """The event e (a function of a VAL state) on the fixed-length path."""
    describe = None if e.describe is None else _OnVal(e.describe)
    return replace(e, quantity=_OnVal(e.quantity), describe=describe)


__all__ = ["clamped_rod_path", "as_val", "shortening"]
