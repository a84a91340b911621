"""The paper's loading processes as studies that return branches.

- ``twist_path``: slackening-twist process (paper section 6.1): at fixed st, start at the
  planar buckled shape (phi = 0) and continue in phi in both directions until the path has
  passed its loop and returns to the planar state (the paper's point D at +-4 pi).
- ``slacken_path``: twist-slackening process (section 6.2): at fixed phi, continue in st
  from just above 1 to st_max or through a fold of st.
- ``critical``: per st, the critical torque Q_cr (largest Q on the twist path), T_max,
  and the phi-folds (paper Table 2, DESIGN.md section 4).

Every row of a branch is classified by the direct stability test, and the fold rule is
applied from the start point's classification as a cross-check (DESIGN.md section 4).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from valrod import __version__, interrupts
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import Equilibrium, solve, validate_inputs
from valrod.paths import kinds
from valrod.paths.branch import Branch, SpecialPoint
from valrod.paths.continuation import (
    ContinuationOptions,
    PathPoint,
    StopReason,
    is_planar,
    switch_branch,
    trace,
)
from valrod.paths.kinds import Stop
from valrod.rod.problem import VAL

__all__ = ["Progress", "TWO_PI", "RETRACE_AWAY", "ReturnToPlanar", "assemble", "branch_from_point",
           "critical", "critical_values", "has_inflection", "onset_chart",
           "critical_task", "follow", "not_reached_row",
           "paper_direction", "slacken_path", "twist_path", "twist_path_options",
           "study_meta", "twist_safety_cap", "with_contact", "with_work"]

Progress = Callable[[PathPoint], None]

TWO_PI = 2.0 * math.pi


def _stability_of(eq: Equilibrium) -> tuple[float, str]:
    """(1.0 stable, 0.0 unstable or nan, and the reason): the ``stable`` and
    ``stability_status`` cells of a branch row. A test that cannot be made says why
    ("failed: ..."), never an anonymous unknown."""
    from valrod.stability import stability

    try:
        res = stability(eq)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return math.nan, f"failed: {exc}"
    value = math.nan if res.stable is None else float(res.stable)
    if res.status == "failed":
        return value, f"failed: {res.message}"
    return value, res.status


def follow(start: Equilibrium | PathPoint, parameter: str, direction: int,
            options: ContinuationOptions, progress: Progress | None,
            until: Callable[[PathPoint], StopReason | None] | None = None
            ) -> tuple[list[PathPoint], StopReason]:
    stop: list[StopReason] = []
    points: list[PathPoint] = []
    sig = interrupts.pending()
    if sig is not None:  # the other half of a path was interrupted
        return points, kinds.interrupted(sig, parameter, None, started=False)
    try:
        for p in trace(start, parameter, direction, options, stop, until):
            points.append(p)
            if progress is not None:
                progress(p)
    except interrupts.Interrupted as exc:  # keep the points so far (the flag stays set)
        return points, kinds.interrupted(exc.signum, parameter, points[-1] if points else None)
    return points, (stop[0] if stop else StopReason(Stop.STOPPED, "stopped"))


def assemble(parameter: str, alpha: float, halves: list[list[PathPoint]],
             meta: dict[str, Any], classify: bool = True, topology: bool = True,
             control: str = "angle", thickness: bool = False) -> Branch:
    """Join paths that start at the same point (the first reversed) into one Branch.

    Computes the direct stability of each row, the fold-rule stability propagated from
    the start, the special-point list (folds, extrema, branch points, planar states,
    endpoints) and, with ``topology``, the derived columns of each row: twist, writhe and
    link (Tw, Wr, Lk: ``valrod.geometry.topology``; Wr and Lk blank where the centreline passes
    through itself) and the pull P conjugate to st (``valrod.equilibrium.loads``). The column
    ``thickness`` (``valrod.geometry.contact``) comes with ``thickness`` or a rod radius (then the
    rows carry it already), and ``penetrating`` with the radius.

    ``control`` "torque" (a path in phi): ``stable`` is the stability with the torque
    imposed (``stability_under``) and the fold rule flips at the torque extrema, the
    folds of that control; "pull" (a path in st): with the pull imposed, the fold rule
    flipping at the extrema of P (rows). The test with st and phi imposed is then kept as
    the column ``stable_angle``.
    """
    if not any(halves):
        sig = interrupts.pending()
        if sig is not None:  # stopped before the first point: nothing to assemble
            raise interrupts.Interrupted(sig)
        raise RuntimeError("the path has no points")
    rows, sign_of_half, start_row = _joined(halves)
    n = len(rows)
    arclength = np.array([s * p.arclength for s, p in zip(sign_of_half, rows)])
    stable, stability_status, stable_angle = _stability_columns(rows, classify, control)
    pull = None
    if control == "pull" or (topology and interrupts.pending() is None):
        from valrod.equilibrium.loads import pull_column

        pull = pull_column(p.eq for p in rows)
    fold_rule = _fold_rule(rows, stable, start_row, _control_folds(rows, control, pull))
    cols: dict[str, np.ndarray] = {
        "step": np.arange(n, dtype=float) - start_row,
        "arclength": arclength,
        "phi": np.array([p.eq.phi for p in rows]),
        "st": np.array([p.eq.st for p in rows]),
        "Q": np.array([p.eq.Q for p in rows]),
        "T": np.array([p.eq.T for p in rows]),
        "iterations": np.array([p.eq.iterations for p in rows], dtype=float),
        "step_size": np.array([p.step_size for p in rows]),
        "stable": stable,
        "stability_status": stability_status,
        "stable_fold_rule": fold_rule,
        "special": np.array([_special_name(p, i, n) for i, p in enumerate(rows)], dtype=object),
        "segments": np.array([p.eq.segments for p in rows], dtype=float),
    }
    if control != "angle":
        cols["stable_angle"] = stable_angle
    cols.update(_derived_columns(rows, meta, topology, thickness, sign_of_half, arclength))
    if pull is not None:
        cols["P"] = pull
    specials = _special_points(rows, cols, stable, sign_of_half, arclength)
    disagree = [i for i in range(n) if not math.isnan(stable[i]) and not math.isnan(fold_rule[i])
                and stable[i] != fold_rule[i] and not cols["special"][i]]
    meta = {**meta, "stability_disagreements": disagree}
    return Branch(parameter=parameter, alpha=rows[0].eq.alpha, columns=cols,
                  unknowns=[p.eq.unknowns.copy() for p in rows], special_points=specials, meta=meta)


def _joined(halves: list[list[PathPoint]]) -> tuple[list[PathPoint], list[int], int]:
    """The rows of the halves in path order (the second reversed, its start dropped), the
    sign of each row's half, and the row of the start."""
    if len(halves) == 2 and not halves[0]:  # the first half was stopped at its start
        rows = halves[1][::-1]
        return rows, [-1] * len(rows), len(rows) - 1
    if len(halves) == 2 and halves[1]:
        back = halves[1][1:][::-1]
        return back + halves[0], [-1] * len(back) + [1] * len(halves[0]), len(back)
    return halves[0], [1] * len(halves[0]), 0


def _stability_columns(rows: list[PathPoint], classify: bool, control: str
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stable, stability_status, stable_angle) of each row: the direct test, under
    ``control`` (the test with st and phi imposed then in stable_angle); not classified
    without ``classify`` or once a stop is asked for."""
    n = len(rows)
    stable = np.full(n, np.nan)
    stability_status = np.full(n, "not classified", dtype=object)
    stable_angle = np.full(n, np.nan)
    if classify and interrupts.pending() is None:  # an interrupted study stops promptly
        for i, p in enumerate(rows):
            stable[i], stability_status[i] = _stability_of(p.eq)
            if control != "angle":
                stable_angle[i] = stable[i]
                stable[i], stability_status[i] = _stability_under_of(p.eq, control, stable[i],
                                                                     stability_status[i])
    return stable, stability_status, stable_angle


def _control_folds(rows: list[PathPoint], control: str, pull: np.ndarray | None) -> set[int]:
    """The rows where the fold rule flips under ``control``: the folds (angle), the torque
    extrema (torque), the extrema of P along the path, to the row (pull: not located)."""
    if control == "angle":
        return {i for i, p in enumerate(rows) if p.special == "fold"}
    if control == "torque":
        return {i for i, p in enumerate(rows) if p.special in ("Q_max", "Q_min")}
    assert pull is not None
    d = np.diff(pull)
    return {i for i in range(1, len(rows) - 1) if d[i - 1] * d[i] < 0}


def _derived_columns(rows: list[PathPoint], meta: dict[str, Any], topology: bool, thickness: bool,
                     sign_of_half: list[int], arclength: np.ndarray) -> dict[str, np.ndarray]:
    """Tw, Wr, Lk (``topology``), thickness and penetrating (a rod radius) of each row."""
    cols: dict[str, np.ndarray] = {}
    if topology and interrupts.pending() is None:
        from valrod.geometry import topology as topo
        cols.update(topo.columns(p.eq for p in rows))
    if any("thickness" in p.values for p in rows) or (thickness and interrupts.pending() is None):
        from valrod.geometry.contact import thickness_value

        cols["thickness"] = np.array([p.values["thickness"] if "thickness" in p.values
                                      else thickness_value(p.eq) for p in rows])
    if "radius" in meta.get("inputs", {}):
        cols["penetrating"] = _penetrating(rows, sign_of_half, arclength)
    return cols


def _special_points(rows: list[PathPoint], cols: dict[str, np.ndarray], stable: np.ndarray,
                    sign_of_half: list[int], arclength: np.ndarray) -> list[SpecialPoint]:
    """The special point of each row that has one (its bracket in path arclength)."""
    specials: list[SpecialPoint] = []
    for i, p in enumerate(rows):
        kind = cols["special"][i]
        if not kind:
            continue
        st_ = None if math.isnan(stable[i]) else bool(stable[i])
        info: dict[str, Any] = dict(p.info)
        if kind == "planar":
            info["loop"] = not has_inflection(p.eq)
        bracket = None
        if p.bracket is not None:
            lo, hi = (sign_of_half[i] * b for b in p.bracket)
            bracket = (min(lo, hi), max(lo, hi))
        specials.append(SpecialPoint(kind=kind, index=i, st=p.eq.st, phi=p.eq.phi, Q=p.eq.Q, T=p.eq.T,
                                     stable=st_, status=p.special_status or "converged",
                                     arclength=float(arclength[i]), bracket=bracket, info=info))
    return specials


def _penetrating(rows: list[PathPoint], sign_of_half: list[int], arclength: np.ndarray) -> np.ndarray:
    """1 for the rows of each half beyond its first contact (the free path there passes
    through the rod's own volume), else 0; every row when the rod overlaps itself already
    at the start (a contact ``at start``)."""
    out = np.zeros(len(rows))
    if any(p.special == "contact" and p.special_status == "at start" for p in rows):
        return np.ones(len(rows))
    for sign in (-1, 1):
        at = [abs(arclength[i]) for i, p in enumerate(rows)
              if p.special == "contact" and sign_of_half[i] == sign]
        if at:
            first = min(at)
            for i in range(len(rows)):
                if sign_of_half[i] == sign and abs(arclength[i]) > first:
                    out[i] = 1.0
    return out


def _special_name(p: PathPoint, i: int, n: int) -> str:
    if p.special == "milestone":
        return "planar" if p.parameter == "phi" and _is_planar_milestone(p) else ""
    if p.special in ("endpoint", "branch_switch"):
        return "endpoint" if i in (0, n - 1) else ""
    if i in (0, n - 1) and not p.special:
        return "endpoint"
    return p.special


def _is_planar_milestone(p: PathPoint) -> bool:
    k = p.eq.phi / TWO_PI
    return abs(k - round(k)) < 1e-12 and is_planar(p.eq)


def has_inflection(eq: Equilibrium, n: int = 401) -> bool:
    """True if the (planar) centreline's curvature changes sign along the rod."""
    shape = eq.shape(n)
    M = shape.moment
    # signed curvature about the plane normal (the bending direction at the clamp)
    m0 = M[0, 1:3]
    if np.linalg.norm(m0) == 0:
        return False
    from valrod.rod.equations import rotation_matrix

    normal = np.array([0.0, m0[0], m0[1]]) / np.linalg.norm(m0)
    signed = np.array([rotation_matrix(q) @ np.array([0.0, m[1], m[2]]) for q, m in
                       zip(shape.quaternion, M)]) @ normal
    big = np.abs(signed) > 1e-6 * np.max(np.abs(signed))
    s = np.sign(signed[big])
    return bool(np.any(s[1:] != s[:-1]))


def _stability_under_of(eq: Equilibrium, control: str, angle: float, status: str) -> tuple[float, str]:
    """The ``stable`` and ``stability_status`` cells under ``control`` (torque or pull), from
    the row's direct test with st and phi imposed (``angle``, ``status``) and its stiffness."""
    from valrod.equilibrium.loads import LoadError
    from valrod.stability import stability_under

    if math.isnan(angle):  # at a fold of st or phi that test is singular: no index to add to
        return math.nan, "undecided" if status == "marginal" else status
    try:
        cs = stability_under(eq, "torque") if control == "torque" else stability_under(eq, "angle", "pull")
    except (ValueError, LoadError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return math.nan, f"failed: {exc}"
    if cs.stable is None:
        return math.nan, "marginal" if cs.message.startswith("marginal") else "undecided"
    return float(cs.stable), "stable" if cs.stable else "unstable"


def _fold_rule(rows: list[PathPoint], direct: np.ndarray, start: int, fold_rows: set[int]) -> np.ndarray:
    """Stability propagated from the start row, flipped at every fold of the control
    (``fold_rows``: folds of the continued parameter for angle/length control, the torque
    extrema for torque control, the extrema of P for pull control).

    Nothing is inferred across a branch point (the rule says nothing there): after one,
    the direct classification of the next row re-seeds it.
    """
    n = len(rows)
    out = np.full(n, np.nan)
    out[start] = direct[start]
    bps = [i for i, r in enumerate(rows) if r.special == "branch_point"]
    for step in (1, -1):
        state = direct[start]
        i = start + step
        while 0 <= i < n:
            special = rows[i].special
            kind = "fold" if i in fold_rows else ("branch_point" if special == "branch_point" else "")
            if kind == "fold" and any(abs(i - b) <= 2 for b in bps):
                kind = "branch_point"  # a fold at a branch point (pitchfork): the rule is silent
            if kind == "fold":
                state = 1.0 - state if not math.isnan(state) else state
                out[i] = np.nan
            elif kind == "branch_point":
                out[i] = np.nan
                state = direct[i + step] if 0 <= i + step < n else np.nan
            else:
                out[i] = state
            i += step
    return out


def with_work(study: Callable[..., Branch]) -> Callable[..., Branch]:
    """The study, with the shooting work it did kept in its branch's ``meta["work"]``
    (evaluations and right-hand sides, ``shooting.counting``)."""

    @functools.wraps(study)
    def counted(*args: Any, **kwargs: Any) -> Branch:
        with sh.counting() as work:
            br = study(*args, **kwargs)
        br.meta["work"] = work.to_dict()
        return br

    return counted


def study_meta(study: str, inputs: dict[str, Any], options: ContinuationOptions,
               stops: list[StopReason], seconds: float) -> dict[str, Any]:
    """The meta of a study's branch: the study, its problem, inputs, settings, stops, time."""
    return {
        "study": study,
        "problem": VAL.key,  # problem.PROBLEMS: the boundary-value problem its rows solve
        "inputs": inputs,
        "settings": {"continuation": {k: getattr(options, k) for k in
                                      ("step", "max_step", "max_dlam", "max_turn", "max_points",
                                       "bounds", "locate_tol")},
                     "solver": {k: getattr(options.solver, k) for k in ("tol", "rtol", "atol", "max_iter")}},
        "stop": [{"kind": s.kind, "message": s.message} for s in stops],
        "complete": all(s.kind.complete for s in stops),
        "seconds": seconds,
        "valrod_version": __version__,
    }


def twist_safety_cap(st: float, alpha: float = 1.0) -> float:
    """Default hard stop |phi| of a twist path at st (alpha = EI/GJ): generous, never a
    result.

    The path's torque and twist grow as the rod gets short: the localized loop of a rod
    with st - 1 small carries Q ~ 4 / (st - 1) and its fold A lies near phi ~ 4 st / (st - 1)
    + 2 pi (phi = 27 at st = 1.2, 47 at st = 1.1). The cap is four times that and at least
    8 pi beyond the paper's point D at 4 pi; a path that reaches it did not return to the
    planar state and is reported incomplete. The twist part of phi, alpha Q st, grows with
    alpha, so that term does too (at alpha = 10 the folds of st = 18 lie at phi = 83, beyond
    the cap of alpha = 1, 42).
    """
    return 8.0 * math.pi + 16.0 * st / (st - 1.0) * max(1.0, alpha)


class ReturnToPlanar:
    """Stopping rule of the slackening-twist path: the paper's point D.

    The path O-A-B-C-D runs from the planar shape with inflection points (O, phi = 0)
    through its torque maximum and phi-folds to the planar loop without inflection point
    (B, at phi = 2 pi mod 4 pi) and back to a planar shape with inflection points (D, the
    configuration of O again, at phi = 4 pi mod 4 pi, the path's phi never reduced). From
    there the path repeats itself shifted by the phi of D, so D ends it: the first planar
    state with inflection points after a loop. Planar states lie only on phi = 2 k pi
    (Q = 0 leaves no material twist); a point counts as one when it is within 1e-6 of such a
    phi and ``is_planar`` (Q = 0, centreline in a plane through x), which also catches a
    degenerate D that is located as an extremum next to its milestone (st = 3).

    A path that meets its loop B a second time after moving away from it, or comes back to
    its start O, has turned back on itself: that is an incomplete stop (kind ``retraced``),
    never the point D. It happens at st = 1.05, where the loop under T ~ 6400 slides along
    the rod at a stiffness below the integration error of the Jacobian.
    """

    def __init__(self, start_phi: float = 0.0) -> None:
        self.start_phi = start_phi
        self.loop_phi: float | None = None
        self.away = 0.0  # largest |phi - loop phi| since the loop

    def __call__(self, p: PathPoint) -> StopReason | None:
        phi = p.eq.phi
        if self.loop_phi is not None:
            self.away = max(self.away, abs(phi - self.loop_phi))
        k = round(phi / TWO_PI)
        if abs(phi - k * TWO_PI) > 1e-6 or not is_planar(p.eq):
            return None
        if not has_inflection(p.eq):
            if self.loop_phi is None:
                self.loop_phi = phi
            elif abs(phi - self.loop_phi) < 1e-6 and self.away > RETRACE_AWAY:
                return StopReason(Stop.RETRACED, f"the path came back to its loop at phi = {self.loop_phi:g} "
                                              f"(T = {p.eq.T:.6g}) after leaving it: it turned back on "
                                              "itself, its points beyond the loop are not one path")
            return None
        if self.loop_phi is None:
            return None  # the start O (or a point next to it)
        if abs(k * TWO_PI - self.start_phi) < 1e-6:
            return StopReason(Stop.RETRACED, f"the path came back to its start at phi = {self.start_phi:g} "
                                          f"after the loop at phi = {self.loop_phi:g}: it turned back on "
                                          "itself instead of reaching D")
        return StopReason(Stop.PLANAR, f"returned to the planar state at phi = {k * TWO_PI:g} (point D) "
                                    f"after the loop at phi = {self.loop_phi:g}")


RETRACE_AWAY = 1e-3  # rad: a return to the loop closer than this is the same visit


def _step_scale(st: float) -> float:
    """Factor on the largest arclength step of a twist path: the path's tension T_max over
    100, at least 1, with T_max ~ 16/(st - 1)^2 (the planar loop's tension; the closed form
    ``closed_form.planar_loop_axial_force`` agrees to 1e-6 where the factor exceeds 1, and
    would cost a scipy import on every path).

    Arclength is measured on the shooting unknowns, whose forces grow to T_max; under
    T ~ 1000 (st <= 1.1) a step of fixed arclength moves phi by ~0.03 and the stretch from
    the fold A to the loop (phi = 47 -> 2 pi at st = 1.1) would take thousands of steps.
    Paths with T_max <= 100 (st >= 1.4, the README's st = 2) are unchanged.
    """
    return max(1.0, 16.0 / (st - 1.0) ** 2 / 100.0)


def with_contact(options: ContinuationOptions, radius: float | None) -> ContinuationOptions:
    """options with the event of first self-contact of a rod of this radius (None: as is)."""
    if radius is None:
        return options
    from valrod.geometry.contact import contact_event

    return replace(options, events=(*options.events, contact_event(radius)))


def twist_path_options(st: float, bounds: tuple[float, float],
                       options: ContinuationOptions | None = None) -> ContinuationOptions:
    """The continuation settings of a twist path at st within ``bounds`` (landing on every
    multiple of pi, steps scaled by the loop tension); with ``ReturnToPlanar`` as the stop,
    every caller follows the same path."""
    base = options or ContinuationOptions()
    return replace(base, bounds=bounds, milestone_spacing=math.pi, stop_at_planar=(),
                   max_step=base.max_step * _step_scale(st))


def _window_edge(name: str, value: float | None) -> float | None:
    """A user's phi bound: None or +-inf mean none."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if math.isnan(v):
        raise ValueError(f"{name} must be a number, got nan")
    return v if math.isfinite(v) else None


@with_work
def twist_path(st: float, alpha: float = 1.0, phi_min: float | None = None,
               phi_max: float | None = None, *, phi_limit: float | None = None,
               both: bool = True, direction: int = 1, options: ContinuationOptions | None = None,
               progress: Progress | None = None, classify: bool = True,
               topology: bool = True, control: str = "angle", radius: float | None = None,
               thickness: bool = False, contact: bool = False) -> Branch:
    """Slackening-twist path at fixed st through the planar shape at phi = 0.

    Each direction is followed through its torque maximum, its phi-folds and its loop until
    it comes back to the planar state (the paper's point D, ``ReturnToPlanar``), which is
    where the path ends by its physics: phi = +-4 pi for every st, after excursions that
    grow as st -> 1 (the fold A is near phi = 27 at st = 1.2). ``phi_min`` / ``phi_max``
    (None or +-inf: none) stop a direction earlier when it reaches them (a complete stop).
    ``phi_limit`` is the safety cap on |phi| (default ``twist_safety_cap(st, alpha)``); reaching it
    is an incomplete stop, never a result. ``classify``: the direct stability test of
    every row; ``topology``: the columns Tw, Wr, Lk and P, ``thickness`` the column
    thickness (``assemble``; about 5 ms a row);
    ``control``: "angle" (phi imposed, the paper's) or "torque" (a dead torque: rows
    classified under it). ``radius``: the rod's radius (units of L): each direction's first
    self-contact is a located special point ``contact`` and the rows beyond it are marked
    ``penetrating`` (``valrod.geometry.contact``). With ``contact`` (needs the radius) each direction
    goes on past its first contact on the branch with one point contact instead
    (``valrod.geometry.past_contact``): its rows carry f_contact, s1 and s2 and end where the contact
    is lost, a second contact appears, a contact point reaches an end, or at the phi bound.
    """
    st, _, alpha = validate_inputs(st, 0.0, alpha)
    if control not in ("angle", "torque"):
        raise ValueError(f"control must be 'angle' or 'torque', got {control!r}")
    _check_contact(contact, radius, "--control torque" if control != "angle" else None)
    if st == 1.0:
        raise ValueError("st must be > 1 for a twist path: at st = 1 the rod is straight")
    lo_user, hi_user, cap = _twist_window(st, alpha, phi_min, phi_max, phi_limit)
    lo = max(lo_user, -cap) if lo_user is not None else -cap
    hi = min(hi_user, cap) if hi_user is not None else cap
    opts = with_contact(twist_path_options(st, (lo, hi), options), radius)
    t0 = time.perf_counter()
    start = solve(st, 0.0, alpha, options=opts.solver)
    if not start.converged:
        raise RuntimeError(f"no planar start at st = {st:g}: {start.message}")
    if contact:
        _check_clear_at_start(start, radius)
    halves: list[list[PathPoint]] = []
    stops: list[StopReason] = []
    beyond: dict[int, Any] = {}
    for d in ((1, -1) if both else (direction,)):
        if (d > 0 and hi_user == 0.0) or (d < 0 and lo_user == 0.0):
            continue
        pts, stop, path = _twist_half(start, d, opts, progress, radius if contact else None, classify,
                                      (lo, hi), cap, hi_user if d > 0 else lo_user)
        if path is not None:
            beyond[1 if not halves else -1] = path  # the first half's rows follow the start's
        halves.append(pts)
        stops.append(stop)
    meta = study_meta("twist", {"st": st, "alpha": alpha, "phi_min": lo_user, "phi_max": hi_user,
                           "phi_limit": cap}, opts, stops, time.perf_counter() - t0)
    if control != "angle":
        meta["inputs"]["control"] = control
    if radius is not None:
        meta["inputs"]["radius"] = radius
    if contact:
        meta["inputs"]["contact"] = True
    br = assemble("phi", alpha, halves, meta, classify, topology, control, thickness)
    if contact:  # the contact columns even where no contact row was computed
        from valrod.geometry.past_contact import join

        br = join(br, beyond, topology, classify)
    return br


def _twist_window(st: float, alpha: float, phi_min: float | None, phi_max: float | None,
                  phi_limit: float | None) -> tuple[float | None, float | None, float]:
    """The user's phi window (None: no edge) and the safety cap on |phi| of a twist path."""
    lo_user, hi_user = _window_edge("phi_min", phi_min), _window_edge("phi_max", phi_max)
    if (lo_user is not None and lo_user > 0.0) or (hi_user is not None and hi_user < 0.0) \
            or (lo_user == 0.0 and hi_user == 0.0):
        raise ValueError(f"the phi window must contain phi = 0, got [{phi_min}, {phi_max}]")
    if phi_limit is None:
        return lo_user, hi_user, twist_safety_cap(st, alpha)
    cap = float(phi_limit)
    if math.isnan(cap) or cap <= 0.0:
        raise ValueError(f"phi_limit (safety cap on |phi|) must be > 0, got {phi_limit!r}")
    return lo_user, hi_user, cap


def _twist_half(start: Equilibrium, d: int, opts: ContinuationOptions, progress: Progress | None,
                radius: float | None, classify: bool, bounds: tuple[float, float], cap: float,
                edge: float | None) -> tuple[list[PathPoint], StopReason, Any]:
    """One direction of a twist path from the planar start: its points, its stop and (with a
    ``radius`` for the contact branch) the contact path beyond its first contact (or None).
    ``edge``: the user's bound on this side; reaching the safety cap ``cap`` instead is the
    stop ``safety_cap``."""
    until: Callable[[PathPoint], StopReason | None] = ReturnToPlanar()
    if radius is not None:
        from valrod.geometry.past_contact import UntilContact

        until = UntilContact(until)
    pts, stop = follow(start, "phi", d, opts, progress, until=until)
    last: Any = pts[-1].eq if pts else None  # the path's last state, free or with a contact
    beyond = None
    if radius is not None and interrupts.pending() is None:
        from valrod.geometry.past_contact import continue_half

        pts, path, contact_stop = continue_half(pts, radius, bounds, opts.max_points - len(pts), progress,
                                                classify=classify)
        if path is not None and len(path.points) > 1:
            beyond = path
            last = path.points[-1].state
        stop = contact_stop or stop
    at_cap = last is not None and math.isfinite(cap) and abs(abs(last.phi) - cap) <= 1e-12
    if stop.kind == "bound" and at_cap and last.phi != edge:
        stop = StopReason(Stop.SAFETY_CAP, f"reached the safety cap |phi| = {cap:g} at Q = "
                                        f"{last.Q:.6g}, T = {last.T:.6g} before "
                                        "returning to the planar state (raise phi_limit)")
    return pts, stop, beyond


@with_work
def slacken_path(phi: float, alpha: float = 1.0, st_start: float = 1.01, st_max: float = 10.0,
                 *, st_min: float = 1.001, max_force: float = 600.0,
                 options: ContinuationOptions | None = None, progress: Progress | None = None,
                 classify: bool = True, topology: bool = True, feed: str = "length",
                 radius: float | None = None, thickness: bool = False, contact: bool = False) -> Branch:
    """Twist-slackening path at fixed phi: twist the nearly straight rod at st_start to
    phi, then continue in st up to st_max, through a fold of st if there is one (the
    path then returns towards smaller st on the upper branch until st_min or |F| >
    max_force). ``feed``: "length" (st imposed) or "pull" (rows classified with the pull
    P imposed, ``assemble``). ``radius``, ``thickness``, ``contact``: as for ``twist_path``
    (the contact branch continued in st, its folds those of st in the (st, -P) diagram).
    """
    if feed not in ("length", "pull"):
        raise ValueError(f"feed must be 'length' or 'pull', got {feed!r}")
    _check_contact(contact, radius, "--feed pull" if feed != "length" else None)
    st_start, phi, alpha = validate_inputs(st_start, phi, alpha)
    if not 1.0 < st_min <= st_start < st_max:
        raise ValueError(f"need 1 < st_min <= st_start < st_max, got {st_min:g}, {st_start:g}, {st_max:g}")
    base = options or ContinuationOptions()
    t0 = time.perf_counter()
    eq = solve(st_start, 0.0, alpha, options=base.solver)
    if not eq.converged:
        raise RuntimeError(f"no planar start at st = {st_start:g}: {eq.message}")
    stops: list[StopReason] = []
    if phi != 0.0:
        # twist at fixed st_start up to the first landing on phi
        tw = replace(base, bounds=(min(0.0, phi), max(0.0, phi)), milestones=(phi,), stop_at_planar=())
        pts, stop = follow(eq, "phi", 1 if phi > 0 else -1, tw, None)
        interrupts.check()  # interrupted before the path proper began: nothing to keep
        if stop.kind != "bound" or abs(pts[-1].eq.phi - phi) > 1e-12:
            raise RuntimeError(f"could not twist the rod at st = {st_start:g} to phi = {phi:g}: "
                               f"{stop.message}")
        eq = pts[-1].eq
    if contact:
        _check_clear_at_start(eq, radius)
    opts = with_contact(replace(base, bounds=(st_min, st_max), max_force=max_force,
                                milestones=tuple(sorted(set(base.milestones) | {st_start}))), radius)
    path = None
    if contact:
        from valrod.geometry.past_contact import UntilContact, continue_half

        pts, stop = follow(eq, "st", 1, opts, progress, until=UntilContact())
        if interrupts.pending() is None:
            assert radius is not None
            pts, path, contact_stop = continue_half(pts, radius, (st_min, st_max), opts.max_points - len(pts),
                                                    progress, parameter="st", classify=classify)
            stop = contact_stop or stop
    else:
        pts, stop = follow(eq, "st", 1, opts, progress)
    stops.append(stop)
    meta = study_meta("slacken", {"phi": phi, "alpha": alpha, "st_start": st_start, "st_max": st_max,
                             "st_min": st_min, "max_force": max_force}, opts, stops,
                 time.perf_counter() - t0)
    if feed != "length":
        meta["inputs"]["feed"] = feed
    if radius is not None:
        meta["inputs"]["radius"] = radius
    if contact:
        meta["inputs"]["contact"] = True
    br = assemble("st", alpha, [pts], meta, classify, topology, "pull" if feed == "pull" else "angle",
                  thickness)
    if contact:
        from valrod.geometry.past_contact import join

        br = join(br, {1: path} if path is not None and len(path.points) > 1 else {}, topology, classify)
    return br


def _check_contact(contact: bool, radius: float | None, other_control: str | None) -> None:
    """ValueError unless a path continued past contact has a radius and st, phi imposed
    (``other_control``: the option that imposes another control, if given)."""
    if contact and radius is None:
        raise ValueError("--contact (contact=True) needs the rod's radius: --radius R (radius=R)")
    if contact and other_control:
        raise ValueError(f"--contact classifies with st and phi imposed only: it cannot be combined "
                         f"with {other_control}")


def _check_clear_at_start(eq: Equilibrium, radius: float | None) -> None:
    """ValueError if a rod of this radius already overlaps itself at the path's start: there
    is no first contact to continue past."""
    from valrod.geometry.contact import thickness_value

    assert radius is not None
    th = thickness_value(eq)
    if th <= radius:
        raise ValueError(f"a rod of radius {radius:g} L overlaps itself at the start of the path (st = "
                         f"{eq.st:g}, phi = {eq.phi:g}: thickness {th:.6g} L): there is no first contact to "
                         "continue past (without --contact the free path is followed, every row penetrating)")


@with_work
def branch_from_point(branch: Branch, index: int, direction: int = 1,
                      bounds: tuple[float, float] | None = None,
                      options: ContinuationOptions | None = None, progress: Progress | None = None,
                      classify: bool = True, topology: bool = True, radius: float | None = None,
                      thickness: bool = False) -> Branch:
    """Switch at the branch point in row ``index`` of ``branch`` and follow the other branch
    (``radius``, ``thickness``: as for ``twist_path``)."""
    from valrod.paths.continuation import start_point

    if branch.columns["special"][index] != "branch_point":
        raise ValueError(f"row {index} is not a branch point (it is {branch.columns['special'][index]!r})")
    eq = branch.equilibrium(index)
    base = options or ContinuationOptions()
    p = start_point(eq, branch.parameter, 1)
    sw = switch_branch(p, direction)
    lo_hi = bounds or (1.001, 10.0) if branch.parameter == "st" else bounds or (-8 * math.pi, 8 * math.pi)
    locate = tuple(k for k in base.locate if k != "branch_point")
    opts = with_contact(replace(base, bounds=lo_hi, locate=locate), radius)
    t0 = time.perf_counter()
    pts, stop = follow(sw, branch.parameter, direction, opts, progress)
    meta = study_meta("branch_switch", {"from": branch.meta.get("inputs"), "row": index,
                                   "direction": direction}, opts, [stop], time.perf_counter() - t0)
    if radius is not None:
        meta["inputs"]["radius"] = radius
    # test functions change sign right at the branch point as the new path leaves it;
    # what is located there is the branch point itself, already known
    for p in pts[1:]:
        if p.special and p.special != "milestone" and _near(p, pts[0]):
            p.special = ""
    return assemble(branch.parameter, branch.alpha, [pts], meta, classify, topology, thickness=thickness)


def _near(p: PathPoint, q: PathPoint, tol: float = 1e-4) -> bool:
    return abs(p.eq.st - q.eq.st) < tol and abs(p.eq.phi - q.eq.phi) < tol and abs(p.eq.Q - q.eq.Q) < tol


def critical(st_values: list[float], alpha: float = 1.0, *, options: ContinuationOptions | None = None,
             jobs: int | None = None, done: Callable[[dict[str, Any]], None] | None = None,
             executor: Any = None, radius: float | None = None, shapes: bool = False) -> list[dict[str, Any]]:
    """Q_cr, T_max and the phi-folds of the twist path at each st (paper Table 2); with a
    rod ``radius``, also its first self-contact and which values come before it
    (``critical_values``); with ``shapes``, the shapes of each path's special points
    (``tasks.critical_task``).

    The twist path is odd in phi (Q(-phi) = -Q(phi)), so one direction, which runs
    through the whole period O-A-B-C-D, carries every value; the paper's direction is
    taken (``paper_direction``). phi is not reduced, but equilibria at phi and phi + 4 pi
    are the same configurations, so each fold also carries phi mod 4 pi. Each st is one
    ``valrod.studies.tasks.critical_task``, run by ``valrod.studies.runner.run``: in ``jobs`` worker
    processes (default: the number of cores), or on ``executor`` (a concurrent.futures
    executor or a Dask client); ``done`` is called per path. A path that raised is a row
    with its ``error``; on a stop signal ``Interrupted.partial`` holds the finished rows
    in st order.
    """
    import os

    from valrod.studies import runner

    for st in st_values:
        validate_inputs(st, 0.0, alpha)
        if st == 1.0:
            raise ValueError("st must be > 1 for a twist path: at st = 1 the rod is straight")
    workers = max(1, min(jobs or os.cpu_count() or 1, len(st_values)))
    calls = [(critical_task, {"st": float(st), "alpha": float(alpha), "options": options,
                           **({} if radius is None else {"radius": float(radius)}),
                           **({"shapes": True} if shapes else {})}) for st in st_values]
    try:
        out = runner.run(calls, executor=executor, workers=workers,
                         done=lambda i, oc: done(_critical_row(st_values[i], alpha, oc)) if done else None)
    except interrupts.Interrupted as exc:
        exc.partial = [_critical_row(st_values[i], alpha, oc) for i, oc in sorted(exc.partial.items())]
        raise
    return [_critical_row(st, alpha, oc) for st, oc in zip(st_values, out)]


def _critical_row(st: float, alpha: float, oc: Any) -> dict[str, Any]:
    """The row of a finished critical task, or a row that says the path failed and why."""
    if oc.ok:
        return dict(oc.outputs)
    return {"st": float(st), "alpha": float(alpha), "complete": False,
            "error": oc.message if oc.error_type == "RuntimeError" else oc.error}


def paper_direction(st: float) -> int:
    """Direction of the paper's path O-A-B-C-D from phi = 0 to the planar return at 4 pi.

    For st < 3 the fold A is a maximum of phi (the path first twists forward); for
    st > 3 it is a minimum (paper section 6.1), so the path starts towards phi < 0.
    """
    return 1 if st <= 3.0 else -1


_CRITICAL_KEYS = ("Q_cr", "phi_at_Q_cr", "T_at_Q_cr", "Q_cr_status", "T_max", "phi_at_T_max")


def not_reached_row(st: float, alpha: float, reason: str, points: int, seconds: float | None
                 ) -> dict[str, Any]:
    row: dict[str, Any] = {"st": st, "alpha": alpha}
    row.update({k: None for k in _CRITICAL_KEYS})
    row.update({"phi_folds": None, "points": points, "complete": False, "reason": reason, "note": None,
                "seconds": seconds})
    return row


def critical_values(br: Branch) -> dict[str, Any]:
    """Q_cr (largest Q), T_max (largest T) and the folds of a twist branch.

    Only a path that completed (returned to the planar state, or reached the user's
    window) carries them: for any other the values are None and ``reason`` says where the
    path stopped; a maximum over a path cut short is not a critical value. The exception is
    a path that passed its loop B and then turned back on itself (``retraced``, st = 1.05):
    the path is symmetric about B, so its half O-B carries every value; ``note`` says so.
    """
    loop = _loop_before_retrace(br)
    if not br.meta.get("complete") and loop is None:
        stops = "; ".join(s["message"] for s in br.meta.get("stop", [])) or "the path did not complete"
        return not_reached_row(float(br["st"][0]), br.alpha, stops, len(br), br.meta.get("seconds"))
    Q, T, phi = br["Q"], br["T"], br["phi"]
    last = len(br) if loop is None else loop.index + 1
    folds: list[dict[str, Any]] = [
        {"phi": sp.phi, "phi_mod_4pi": sp.phi % (4 * math.pi), "Q": sp.Q, "T": sp.T, "status": sp.status}
        for sp in br.special_points if sp.kind == "fold" and sp.index < last]
    note = None
    if loop is not None:
        # B is the centre of the path's symmetry phi -> 2 phi_B - phi, Q -> -Q, T -> T (the
        # mirror phi -> -phi composed with the period 4 pi): the half O-B carries every value
        mirror = [{"phi": 2 * loop.phi - f["phi"], "phi_mod_4pi": (2 * loop.phi - f["phi"]) % (4 * math.pi),
                   "Q": -f["Q"], "T": f["T"], "status": f["status"], "by_symmetry": True}
                  for f in reversed(folds)]
        folds = folds + mirror
        note = (f"{br.meta['stop'][0]['message']}; the values come from the half O-B up to the loop at "
                f"phi = {loop.phi:.10g}, those beyond it by the path's symmetry about B "
                "(phi -> 2 phi_B - phi, Q -> -Q)")
    iq, it = int(np.argmax(Q[:last])), int(np.argmax(T[:last]))
    q_cr, phi_q = float(Q[iq]), float(phi[iq])
    if loop is not None and -float(np.min(Q[:last])) > q_cr:  # the mirror of the half's minimum
        iq = int(np.argmin(Q[:last]))
        q_cr, phi_q = -float(Q[iq]), 2 * loop.phi - float(phi[iq])
    q_special = {sp.index: sp for sp in br.special_points if sp.kind in ("Q_max", "Q_min")}
    contact = _contact_keys(br, {"Q_cr": iq if loop is None or iq < last else None, "T_max": it},
                            folds, last)
    return {
        "st": float(br["st"][0]),
        "alpha": br.alpha,
        "Q_cr": q_cr,
        "phi_at_Q_cr": phi_q,
        "T_at_Q_cr": float(T[iq]),
        "Q_cr_status": q_special[iq].status if iq in q_special else "path point (not an interior maximum)",
        "T_max": float(T[it]),
        "phi_at_T_max": float(phi[it]),
        "phi_folds": folds,
        "points": len(br),
        "complete": True,
        "reason": None,
        "note": note,
        "seconds": br.meta.get("seconds"),
        **contact,
    }


def _contact_keys(br: Branch, rows: dict[str, int | None], folds: list[dict[str, Any]],
                  last: int) -> dict[str, Any]:
    """With a rod radius (``twist_path(radius=...)``): the first self-contact along the path
    (``contact``: its phi, Q, T, arc lengths and point, or None if the rod never touches
    itself) and, per critical value, whether the twist reaches it before that contact
    (``Q_cr_before_contact``, ``T_max_before_contact``, ``before_contact`` in each fold;
    values from the path's symmetry lie beyond its loop, after any contact). Empty
    without a radius."""
    radius = br.meta.get("inputs", {}).get("radius")
    if radius is None:
        return {}
    sp = next((p for p in sorted(br.special_points, key=lambda p: p.index) if p.kind == "contact"), None)
    at = math.inf if sp is None else sp.index

    def before(i: int | None) -> bool:
        return i is not None and i < at

    fold_rows = [p.index for p in sorted(br.special_points, key=lambda p: p.index)
                 if p.kind == "fold" and p.index < last]
    for f, i in zip(folds, fold_rows + [None] * (len(folds) - len(fold_rows))):
        f["before_contact"] = before(i)
    out: dict[str, Any] = {"radius": float(radius), "contact": None}
    if sp is not None:
        out["contact"] = {"phi": sp.phi, "Q": sp.Q, "T": sp.T, "status": sp.status,
                          **{k: sp.info[k] for k in ("s1", "s2", "x", "y", "z") if k in sp.info}}
    out["Q_cr_before_contact"] = before(rows["Q_cr"])
    out["T_max_before_contact"] = before(rows["T_max"])
    return out


def _loop_before_retrace(br: Branch) -> SpecialPoint | None:
    """The loop B of a one-direction twist path that turned back on itself after B (stop
    kind ``retraced``, see ``ReturnToPlanar``), or None for any other path."""
    stops = br.meta.get("stop", [])
    if len(stops) != 1 or stops[0].get("kind") != "retraced" or br.meta.get("study") != "twist":
        return None
    start = next((sp for sp in br.special_points if sp.kind == "endpoint" and sp.phi == 0.0), None)
    if start is None or start.index != 0:
        return None
    return next((sp for sp in sorted(br.special_points, key=lambda sp: sp.index)
                 if sp.kind == "planar" and sp.info.get("loop")), None)


def onset_chart(st_values: Any, radii: Any = (0.005, 0.01, 0.02, 0.05), alpha: float = 1.0,
                options: Any = None) -> list[dict[str, Any]]:
    """Snap or contact first: per st, the twist at which a rod of each radius first touches
    itself along the twist path, with the path's torque maximum and phi-folds.

    One path per st, in the paper's direction (``paper_direction``), with one
    contact event per radius; every phi is the path's own. Rows: ``st``, ``Q_cr``,
    ``phi_at_Q_cr``, ``folds`` (phi of each fold before the loop, in path order),
    ``contact`` (radius -> phi at first contact, None if the rod never touches itself),
    ``contact_first`` (radius -> True if the contact comes before the torque maximum and
    before the first fold along the path), ``complete``.
    """
    from valrod.geometry.contact import check_radius, contact_event

    radii = tuple(check_radius(r) for r in radii)
    base = options or ContinuationOptions()
    rows = []
    for st in st_values:
        d = paper_direction(float(st))
        opts = replace(base, events=(*base.events, *(contact_event(r) for r in radii)))
        br = twist_path(float(st), alpha, both=False, direction=d, options=opts, classify=False,
                        topology=False)
        c = critical_values(br)
        met = {sp.info["thickness_level"]: sp for sp in br.special_points if sp.kind == "contact"}
        # the start can carry one special point: the radii it is thinner than all meet there
        start = next((sp for sp in br.special_points if sp.index == 0), None)
        if start is not None and br["thickness"][0] <= max(radii):
            for r in radii:
                if br["thickness"][0] <= r:
                    met[r] = start
        loop = next((sp.index for sp in br.special_points if sp.kind == "planar" and sp.info.get("loop")),
                    len(br))
        folds = [sp for sp in br.special_points if sp.kind == "fold" and sp.index < loop]
        q_max = max((sp for sp in br.special_points if sp.kind == "Q_max"), key=lambda sp: sp.Q,
                    default=None)
        snap = min([sp.index for sp in folds[:1]] + ([q_max.index] if q_max is not None else []),
                   default=len(br))
        rows.append({
            "st": float(st), "complete": bool(c["complete"]),
            "Q_cr": c["Q_cr"], "phi_at_Q_cr": c["phi_at_Q_cr"],
            "folds": [sp.phi for sp in folds],
            "contact": {r: (met[r].phi if r in met else None) for r in radii},
            "contact_first": {r: (r in met and met[r].index < snap) for r in radii},
        })
    return rows


def critical_task(st: float, alpha: float = 1.0, *, max_points: int = 20_000, step: float = 0.05,
                  radius: float | None = None, options: Any = None, shapes: bool = False) -> dict[str, Any]:
    """Q_cr, T_max and the phi-folds of the twist path at st (one row of ``valrod critical
    --json``; ``complete`` False with a ``reason`` when the path did not complete). With
    ``shapes`` the row also has "shapes": (KIND_ROW, s, states) of each special point of
    the path (``output.special_shapes``), for ``critical --shapes`` to write.

    The path runs one direction, the paper's O-A-B-C-D (``paper_direction``),
    unclassified; ``options`` (a ContinuationOptions) replaces max_points and step. With a
    rod ``radius`` (units of L) the row also says where the rod first touches itself and
    which values come before that (``critical_values``).
    """
    st, alpha = float(st), float(alpha)
    opts = options if options is not None else ContinuationOptions(max_points=int(max_points),
                                                                   step=float(step))
    try:
        br = twist_path(st, alpha, both=False, direction=paper_direction(st), options=opts,
                        classify=False, topology=False, radius=radius)
    except RuntimeError as exc:  # no planar start: a row that says why
        return not_reached_row(st, alpha, str(exc), points=0, seconds=None)
    row = critical_values(br)
    if shapes:
        from valrod.io.output import special_shapes

        row["shapes"] = special_shapes(br)
    return row
