"""Studies of any rod problem: a solve with its stability, and a path in one of its numbers
with its special points, every state classified by the direct test.

``solve`` tries Newton from the rod's natural shape; if that fails it follows the problem from
its unloaded natural state (every load and end displacement scaled by t from 0 to 1,
``homotopy``) and lands on t = 1. ``follow`` continues a state in the number at a key to a
target value, optionally switching at the first branch point onto the other branch; for a rod
with a radius it locates the first self-contact (``contact``: the thickness of the centreline
falls to the radius). ``shape_facts``: a state's twist, writhe, link and thickness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valrod import interrupts
from valrod.analysis.rod_stability import RodStability, stability, taut
from valrod.equilibrium.rod3d import Shooting
from valrod.equilibrium.rod_state import RodState, solve_problem
from valrod.geometry.contact import thickness
from valrod.geometry.topology import closure_axis, straight, topology
from valrod.paths import engine
from valrod.paths import rod_path as rp
from valrod.paths.kinds import Stop, StopReason
from valrod.rod.layout import key_unit
from valrod.rod.model import RodProblem

DEFAULT_SEGMENTS = 8
TAUT_STOP = 1e-7  # a path stops where its ends are this close (relative) to the rod's length


@dataclass
class Row:
    """A state of a path with its stability and its special kind (None: an ordinary point)."""

    state: RodState
    stability: RodStability
    kind: str | None = None


@dataclass
class RodPath:
    """The rows of a path in ``control`` (in order of arclength), and why it stopped."""

    problem: RodProblem
    control: str
    rows: list[Row] = field(default_factory=list)
    stop: StopReason = field(default_factory=lambda: StopReason(Stop.STOPPED, "not run"))
    signal: int | None = None  # the stop signal that interrupted it

    @property
    def special(self) -> list[Row]:
        return [r for r in self.rows if r.kind in ("fold", "branch")]


def solve(problem: RodProblem, segments: int = DEFAULT_SEGMENTS) -> tuple[RodState, RodStability]:
    """The equilibrium of the problem at its values, and its stability: Newton from the natural
    shape; else reached from zero loads (``_by_homotopy``); else from bent shapes
    (``rod3d.bent_guesses``), keeping the converged state of least potential energy. Where
    Newton's state is unstable and loading from zero reaches a stable one, that one."""
    state = solve_problem(problem, segments=segments)
    if not state.converged:
        state = _by_homotopy(problem, segments) or _from_bent_shapes(problem, state) or state
    stab = stability(state)
    if stab.stable is False:  # Newton found an unstable state: the one loading reaches may be stable
        loaded = _by_homotopy(problem, segments)
        if loaded is not None:
            loaded_stab = stability(loaded)
            if loaded_stab.stable:
                return loaded, loaded_stab
    return state, stab


def _from_bent_shapes(problem: RodProblem, failed: RodState) -> RodState | None:
    from valrod.equilibrium.rod3d import ShootingError, bent_guesses, guess_from_start

    sh = failed.shooting
    best: RodState | None = None
    for x0 in bent_guesses(sh, failed.v):
        try:
            x = guess_from_start(sh, failed.v, x0)
        except ShootingError:
            continue
        st = solve_problem(problem, x0=x, shooting=sh, max_iter=15)
        if st.converged and (best is None or _potential(st) < _potential(best) - 1e-9):
            best = st
    return best


def _potential(st: RodState) -> float:
    out = st.outputs()
    return float(out["energy"] + out["load_potential"])


def _by_homotopy(problem: RodProblem, segments: int) -> RodState | None:
    """The problem reached from zero loads by continuation in the load factor of every
    force, moment and the weight (None if that fails too)."""
    loads = [k for k in problem.values() if k.split(".")[-1].split("[")[0] in ("force", "moment", "weight")]
    if not loads:
        return None
    zero = problem
    for k in loads:
        zero = zero.with_value(k, 0.0)
    st0 = solve_problem(zero, segments=segments)
    if not st0.converged:
        return None
    state = st0
    for t in np.linspace(0.1, 1.0, 10):
        step = problem
        for k in loads:
            step = step.with_value(k, t * problem.value(k))
        nxt = solve_problem(step, segments=segments, x0=state.x, shooting=state.shooting)
        if not nxt.converged:
            return None
        state = nxt
    return solve_problem(problem, segments=segments, x0=state.x, shooting=state.shooting)


def follow(problem: RodProblem, key: str, to: float, *, segments: int = DEFAULT_SEGMENTS,
           switch: bool = False, max_points: int = 2000, step: float = 0.1,
           start: RodState | None = None) -> RodPath:
    """The path from the problem's state at its values to ``key = to`` (special points located,
    every row classified). ``switch``: at the first branch point, go on along the other branch
    (also done where the path cannot move its control at all until a branch point: a straight
    rod between two held ends as their distance or its length is changed). ValueError from a
    taut straight rod (``rod_stability.taut``) for any other key: its axial force is free."""
    first = start or solve(problem, segments)[0]
    out = RodPath(problem, key)
    if not first.converged:
        out.stop = StopReason(Stop.STEP_TOO_SMALL, f"no equilibrium at the start: {first.message}")
        return out
    if taut(first) and not _stretches(key):
        raise ValueError(f"the rod starts straight and taut between its held ends (its length is their "
                         f"distance), so its axial force is not fixed and {key} cannot be followed from "
                         "there; make rod.length differ from the ends' distance, or continue the length or "
                         "an end's position")
    sh = first.shooting
    system = rp.PathSystem(sh, first.v.copy(), sh.layout.index(key), key_unit(key, sh.layout.scales),
                           1.0 / math.sqrt(sh.size))
    lam0 = float(first.v[system.control])
    p0 = rp.first_tangent(system, first.x, lam0, 1.0 if to >= lam0 else -1.0)
    out.rows.append(_row(problem, sh, system, p0))
    if to == lam0:
        out.stop = StopReason(Stop.BOUND, f"reached {to:.10g}")
        return out
    _drive(out, problem, sh, system, p0, to, switch, max_points, step)
    return out


def _became_taut(out: RodPath) -> bool:
    """Whether the path's last row is taut (to TAUT_STOP) and its first was not: its tension grows
    without bound as an inextensible rod is pulled straight, and the path could only creep on."""
    return taut(out.rows[-1].state, TAUT_STOP) and not taut(out.rows[0].state, TAUT_STOP)


def _stretches(key: str) -> bool:
    """Whether the number at key changes the rod's length or its ends' distance."""
    return key == "rod.length" or key.startswith(("start.position[", "end.position["))


def _drive(out: RodPath, problem: RodProblem, sh: Shooting, system: rp.PathSystem, p0: rp.ArcPoint,
           to: float, switch: bool, max_points: int, step: float) -> None:
    """Run the engine from p0, rows appended as they come; a switch restarts at the branch."""
    control = engine.StepControl(initial=step / 4, least=1e-9, most=step,
                                 rules=engine.iteration_rules(4))
    run = engine.Run(system, control, rp.events(system, to, p0.lam, _contact(problem, system)),
                     max_points=max_points)
    held = abs(p0.tangent[-1]) <= 1e-8  # the control cannot move: only a branch point lets it
    try:
        for p in engine.drive(run, p0):
            out.rows.append(_row(problem, sh, system, p))
            if _became_taut(out):
                run.stops.append(StopReason(Stop.BOUND, f"the rod became taut between its held ends at "
                                            f"{out.control} = {p.lam:.10g}: it goes no further"))
                break
            if p.kind == "branch" and (switch or held and abs(p.lam - p0.lam) <= 1e-12 * (1 + abs(p0.lam))):
                switch = True
                run.stops.append(StopReason(Stop.STOPPED, "switched"))
                break
    except interrupts.Interrupted as exc:
        where = out.rows[-1].state.v[system.control]
        out.stop = StopReason(Stop.INTERRUPTED, f"{exc} at {out.control} = {where:.10g}")
        out.signal = exc.signum
        return
    except (ValueError, ZeroDivisionError, FloatingPointError) as exc:  # the control left its domain
        where = out.rows[-1].state.v[system.control]
        out.stop = StopReason(Stop.STEP_TOO_SMALL, f"cannot go on beyond {out.control} = {where:.10g}: {exc}")
        return
    out.stop = run.stop
    if switch and out.rows[-1].kind == "branch":
        bp = rp.branch_off(system, out.rows[-1].state.memo["arc"], out.rows[-2].state.memo["arc"].tangent)
        _drive(out, problem, sh, system, bp, to, False, max_points - len(out.rows), step)


def _row(problem: RodProblem, sh: Shooting, system: rp.PathSystem, p: rp.ArcPoint) -> Row:
    v = system.values_at(p.lam)
    pr = problem.with_value(sh.layout.keys[system.control], p.lam)
    st = RodState(pr, sh, v, p.x, p.residual, bool(p.residual <= 1e-10))
    st.memo["arc"] = p
    if "thickness" in p.facts:
        st.memo["thickness"] = p.facts["thickness"]
    return Row(st, stability(st), p.kind)


def _contact(problem: RodProblem, system: rp.PathSystem) -> list[engine.LevelEvent[rp.ArcPoint]]:
    """The first-contact event of a rod with a radius (none for a centreline)."""
    radius = problem.rod.radius
    if radius <= 0.0:
        return []
    sh = system.shooting

    def gap(p: rp.ArcPoint) -> float:
        if "thickness" not in p.facts:
            st = RodState(problem, sh, system.values_at(p.lam), p.x, p.residual, True)
            p.facts["thickness"] = thickness(st)
        return float(p.facts["thickness"].value)

    return [rp.falling_event(system, "contact", gap, radius / sh.layout.scales.length)]


def shape_facts(state: RodState) -> dict[str, Any]:
    """Twist, writhe and link (``geometry.topology``; Wr, Lk None where the centreline passes
    through itself or the writhe is not resolved), the thickness of the centreline (Gonzalez
    and Maddocks; None if unbounded) and the two arc lengths where it is attained, in the
    problem's length unit; for a rod with a radius, whether it overlaps itself there."""
    L = state.shooting.layout.scales.length
    topo = topology(state)
    out: dict[str, Any] = {"Tw": topo.Tw, "Wr": None, "Lk": None,
                           "closure": [float(x) for x in closure_axis(state)]}
    if topo.converged:
        out.update(Wr=topo.Wr, Lk=topo.Lk)
    if "thickness" not in state.memo:
        state.memo["thickness"] = thickness(state)
    th = state.memo["thickness"]
    finite = math.isfinite(th.value) and not straight(state)  # round-off curvature: unbounded
    length = state.length * L
    out["thickness"] = th.value * L if finite else None
    out["thickness_kind"] = th.kind if finite else None
    out["thickness_at"] = [th.s1 * length, th.s2 * length] if finite else None
    if state.problem.rod.radius > 0.0:
        out["penetrating"] = bool(finite and th.value * L < state.problem.rod.radius)
    return out
