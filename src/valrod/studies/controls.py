"""Equilibria at an imposed load: the torque Q (phi free), the pull P (st free), or both.

Each sleeve quantity is imposed or left free with its conjugate load imposed: the angle phi
or the torque Q, the length st or the pull P (``valrod.equilibrium.loads``). The equilibria
are the same set under every control; stability is not (``valrod.stability.stability_under``).
The states at a load are found on the twist or slackening path that holds them, landed on
by Newton with the load's row, and the one stable under that control is returned.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.loads import LoadError, pull, pull_of, response
from valrod.equilibrium.rows import pull_row, torque_fields, torque_row
from valrod.equilibrium.solver import (
    PHI_MAX,
    Bordering,
    Equilibrium,
    Factored,
    SolverOptions,
    Status,
    check_number,
    equilibrium_from,
    newton,
    refused,
    solve,
    symmetry_left_null,
    validate_inputs,
)
from valrod.paths import engine
from valrod.paths.kinds import Stop, StopReason
from valrod.stability import ControlStability, stability_under


# ---------------------------------------------------------------------------- torque control
def solve_at_torque(st: float, Q: float, alpha: float = 1.0, *, options: SolverOptions | None = None,
                    raise_on_failure: bool = False) -> Equilibrium:
    """The equilibrium at (st, Q), phi free: the one of the twist path that is stable under
    torque control.

    One period of the twist path through the planar shape (``valrod.studies.equilibria``: it holds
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
    rows = [i for i in range(len(br) - 1) if _crossed(Qs[i], Qs[i + 1], Q)]
    crossings = (_land_on_torque(br.equilibrium(i), br.equilibrium(i + 1), Q, options) for i in rows)
    landed = _first_stable(crossings, _same_state, ("torque",))
    reached = {"reached_by": "twist path, torque row", "control": "torque", "Q_imposed": Q,
               "crossings": len(rows)}
    if landed:
        return _chosen(landed, reached, f"Q = {Q:g} on the twist path", "torque")
    q_cr = float(np.max(np.abs(Qs)))
    message = (f"no equilibrium of the twist path at st = {st:g} has Q = {Q:g}: |Q| exceeds its torque "
               f"maximum Q_cr = {q_cr:.10g}, where the rod snaps under torque control"
               if abs(Q) > q_cr else
               f"the crossings of Q = {Q:g} on the twist path at st = {st:g} could not be landed on")
    none = refused(st, math.nan, alpha, options, Status.NO_EQUILIBRIUM, message, raise_on_failure)
    return _none(none, reached)


def _none(record: Equilibrium, reached: dict[str, Any]) -> Equilibrium:
    """The record of a load no landed state has, with how it was looked for."""
    record.reached = reached
    return record


def _chosen(landed: list[tuple[Equilibrium, ControlStability]], reached: dict[str, Any], crossing: str,
            control: str) -> Equilibrium:
    """The first landed state stable under ``control``, else the first, its message saying
    that no ``crossing`` is stable; ``reached`` recorded in it."""
    eq, cs = next(((e, c) for e, c in landed if c.stable), landed[0])
    eq.reached = reached
    if not cs.stable:
        eq.message = (f"{eq.message}; no crossing of {crossing} is stable under {control} control: this "
                      f"one is {cs.message}")
    return eq


def _crossed(a: float, b: float, x: float) -> bool:
    """True if the load goes from a to b (a != b) through x, ends included; compared, not
    multiplied, so a target near the largest double (1e300) does not overflow. NaN: False."""
    return a != b and (a <= x <= b or b <= x <= a)


def _first_stable(states: Iterator[Equilibrium], same: Callable[[Equilibrium, Equilibrium], bool],
                  controls: tuple[str, ...]) -> list[tuple[Equilibrium, ControlStability]]:
    """The states landed on (drawn from ``states`` one by one: each costs a Newton), each new
    one classified under ``controls`` (``stability_under``), until the first stable one."""
    landed: list[tuple[Equilibrium, ControlStability]] = []
    for eq in states:
        if not eq.success or any(same(eq, o) for o, _ in landed):
            continue
        cs = stability_under(eq, *controls)
        landed.append((eq, cs))
        if cs.stable:
            break
    return landed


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
    return _land(u0, b.st, phi0, b, options, free="phi", lam_pred=phi0, **torque_fields(u0, Q))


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
            return refused(st0, phi0, near.alpha, options, Status.INTEGRATION_FAILED, ev.message, False)
        w = symmetry_left_null(ev.jac_u, ev.column(row["free"]))
    bord = Bordering(u_ref=u0, g=sh.phase_direction(u0), w=w, **row)
    opts = replace(options, segments=near.segments)
    res = newton(u0, st0, phi0, near.alpha, near.segments, bord, opts)
    eq = equilibrium_from(res, near.alpha, opts)
    if res.status is not Status.CONVERGED:
        return eq
    out = solve(eq.st, eq.phi, eq.alpha, guess=eq, options=opts)
    out.iterations += res.iterations  # the load row's Newton, then the check at its st and phi
    return out


# ---------------------------------------------------------------------------- pull control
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
            if np.isfinite(Ps[i] + Ps[i + 1]) and _crossed(Ps[i], Ps[i + 1], P)]
    landed: list[tuple[Equilibrium, ControlStability]] = []
    def land(i: int) -> Equilibrium:
        a, b = (br.equilibrium(x) if isinstance(x, int) else x for x in (path[i][1], path[i + 1][1]))
        at_extremum = not (isinstance(path[i][1], int) and isinstance(path[i + 1][1], int))
        return _land_on_pull(a, b, Ps[i], Ps[i + 1], P, options, at_extremum)

    landed = _first_stable((land(i) for i in rows), lambda e, o: abs(e.st - o.st) <= 1e-9 * o.st,
                           ("angle", "pull"))
    reached = {"reached_by": "slackening path, pull row", "feed": "pull", "P_imposed": P,
               "crossings": len(rows)}
    if landed:
        return _chosen(landed, reached, f"P = {P:g} on the slackening path", "pull")
    lo, hi = float(np.nanmin(Ps)), float(np.nanmax(Ps))
    message = (f"no equilibrium of the slackening path at phi = {phi:g} (st up to {st_max:g}) has "
               f"P = {P:g}: P ranges over [{lo:.10g}, {hi:.10g}] on it" if not lo <= P <= hi else
               f"the crossings of P = {P:g} on the slackening path at phi = {phi:g} could not be "
               "landed on")
    none = refused(math.nan, phi, alpha, options, Status.NO_EQUILIBRIUM, message, raise_on_failure)
    return _none(none, reached)


def _row_pull(br: Any, i: int, options: SolverOptions) -> float:
    """P of row i of a branch from its stored unknowns."""
    return pull_of(br.unknowns[i], float(br["st"][i]), float(br["phi"][i]), br.alpha,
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
        eq = solve(x, hi.phi, hi.alpha, guess=guess, options=options)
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
    eq = _land(u0, st0, b.phi, b, options, free="st", row=pull_row(P, b.alpha, b.segments, u0.size))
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
        eq = solve(x, hi.phi, hi.alpha, guess=guess, options=options)
        return (pull(eq) - P, eq) if eq.success else None

    root = illinois(g, a.st, Pa - P, b.st, Pb - P, xtol=1e-13 * max(a.st, b.st), pa=a, pb=b)
    return root.payload if root.converged and root.payload is not None else None


# ---------------------------------------------------------------------------- pull and torque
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
    free with the pull row) in ``direction`` of phi on ``valrod.paths.engine``: (points,
    indices i after which Q crosses the target Q, why it stopped)."""
    n, alpha, segs = start.unknowns.size, start.alpha, start.segments
    more = (("st", _more_row("st", pull_row(P, alpha, segs, n))),)
    ev = sh.evaluate(start.unknowns, start.st, start.phi, alpha, segs, options.integration)
    if not ev.ok or ev.jac_u is None:
        return [], [], f"could not start: {ev.message}"
    w = symmetry_left_null(ev.jac_u, np.column_stack((ev.column("phi"), ev.column("st"))))
    b = Bordering(u_ref=start.unknowns, g=sh.phase_direction(start.unknowns), w=w, free="phi",
                  t_u=np.zeros(n), t_lam=1.0, u_pred=start.unknowns, lam_pred=start.phi, more=more)
    from valrod.equilibrium.solver import bordered_matrix

    t = _family_tangent(Factored.of(bordered_matrix(ev, b)), n, None)
    if t[n] * direction < 0:
        t = -t
    first = _FamilyPoint(start.unknowns.copy(), start.st, start.phi, t, w, 0.0)
    run = engine.Run(_PullFamily(alpha, segs, more, options, st_max), engine.StepControl(*_FAMILY_STEP),
                     max_points=_FAMILY_POINTS)
    pts = [first, *engine.drive(run, first)]
    crossings = [i for i in range(len(pts) - 1) if _crossed(pts[i].u[3], pts[i + 1].u[3], Q)]
    return pts, crossings, run.stop.message


@dataclass
class _PullFamily:
    """The family of equilibria at constant pull for ``engine.drive``: a step predicts
    (u, phi, st) along the tangent and corrects with the bordered Newton (pull row, st free);
    the tangent may turn by at most _FAMILY_TURN a step; st stays above 1."""

    alpha: float
    segments: int
    more: Any
    options: SolverOptions
    st_max: float

    def limit(self, prev: _FamilyPoint, h: float) -> float:
        return h

    def advance(self, a: _FamilyPoint, h: float) -> engine.Step[_FamilyPoint] | engine.Failed:
        from valrod.equilibrium.solver import left_null_from_lu

        n = a.u.size
        u_p, phi_p, st_p = a.u + h * a.tangent[:n], a.phi + h * a.tangent[n], a.st + h * a.tangent[n + 1]
        if st_p <= 1.0:
            return engine.Failed("predicted st <= 1")
        bord = Bordering(u_ref=u_p, g=sh.phase_direction(u_p), w=a.w, free="phi", t_u=a.tangent[:n] / n,
                         t_lam=a.tangent[n], u_pred=u_p, lam_pred=phi_p, more=self.more)
        res = newton(u_p, st_p, phi_p, self.alpha, self.segments, bord, self.options)
        if res.status is not Status.CONVERGED or res.lu is None or not res.st > 1.0:
            return engine.Failed("no convergence")
        tt = _family_tangent(res.lu, n, a.tangent)
        if math.acos(max(-1.0, min(1.0, _dot(tt, a.tangent, n)))) > _FAMILY_TURN:
            return engine.Failed("turn")
        c = _FamilyPoint(res.u.copy(), res.st, res.phi, tt, left_null_from_lu(res.lu, n), a.arclength + h)
        return engine.Step(c, h, res.iterations)

    def stuck(self, a: _FamilyPoint, h: float, failure: engine.Failed) -> StopReason:
        if a.st - 1.0 < _STRAIGHT:
            return StopReason(Stop.BOUND, f"reached the straight rod (st = 1) at phi = {a.phi:.10g}")
        return StopReason(Stop.STEP_TOO_SMALL, f"found no equilibrium within a step of {_FAMILY_STEP[1]:g} "
                          f"beyond phi = {a.phi:.10g}, st = {a.st:.10g}")

    def keep(self, prev: _FamilyPoint, step: engine.Step[_FamilyPoint]) -> _FamilyPoint:
        return step.point

    def stop_at(self, c: _FamilyPoint, located: bool) -> StopReason | None:
        if c.st >= self.st_max or abs(c.phi) >= _FAMILY_PHI:
            return StopReason(Stop.BOUND, f"left st <= {self.st_max:g}, |phi| <= {_FAMILY_PHI:g} at phi = "
                              f"{c.phi:.10g}, st = {c.st:.10g}")
        return None

    def budget(self, count: int) -> StopReason:
        return StopReason(Stop.MAX_POINTS, f"reached its budget of {_FAMILY_POINTS} points")

    def locate_failed(self, prev: _FamilyPoint, step: engine.Step[_FamilyPoint], labels: str) -> str:
        return f"could not locate the {labels}"  # pragma: no cover (a family has no events)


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
        none = refused(math.nan, math.nan, alpha, options, Status.NO_EQUILIBRIUM, message, raise_on_failure)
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
                 row=pull_row(P, near.alpha, near.segments, n), more=(("phi", torque_row(Q, n)),))
