"""Every equilibrium at a given (st, phi), found on the slackening-twist path.

The shooting residual is 4 pi-periodic in phi (a turn of 4 pi maps the sleeve quaternion
to itself), so the twist path through the planar shape O at phi = 0 is a closed curve of
configurations: it returns to O (the paper's point D) at phi = +-4 pi, and continuing past
D repeats it with phi shifted by 4 pi. One period O -> D therefore holds every
equilibrium of the path; those at a twist phi are its crossings of phi + 4 pi k.

``solve_all`` lists them (the states a snap-through can jump between); ``first_on_twist_path``
returns the one a quasi-static twist from O reaches first, which is what ``solve``
(``valrod.solve``) falls back on when Newton from the planar shape fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from valrod.equilibrium import solver
from valrod.equilibrium.solver import Equilibrium, SolverOptions, Status, validate_inputs
from valrod.paths.branch import Branch
from valrod.paths.continuation import ContinuationOptions, trace

FOUR_PI = 4.0 * math.pi


@dataclass
class PathEquilibrium:
    """An equilibrium at the requested (st, phi) and where the twist path meets it.

    path_phi: the unwrapped twist at which the path (followed from O in ``direction``)
    meets this configuration, phi + 4 pi k; arclength: the path's arclength from O there;
    period: 0 for the first period O -> D, 1 for the next one, ...; stable: the direct
    stability test (None if undecided).
    """

    eq: Equilibrium
    path_phi: float
    arclength: float
    direction: int
    period: int
    stable: bool | None

    def to_dict(self) -> dict[str, Any]:
        from valrod.stability import summary

        d = summary(self.eq)
        d.update({"path_phi": self.path_phi, "path_arclength": self.arclength,
                  "path_direction": self.direction, "path_period": self.period, "stable": self.stable})
        return d


def _crossing_rows(phi: np.ndarray, t: float) -> list[int]:
    """Rows i at which the path meets phi = t: phi[i] == t (to 1e-9 relative), or t
    strictly between rows i and i + 1 (in path order)."""
    f = phi - t
    at = np.abs(f) <= 1e-9 * (1.0 + abs(t))
    hits = []
    for i in range(f.size):
        if at[i]:
            hits.append(i)
        elif i + 1 < f.size and not at[i + 1] and f[i] * f[i + 1] < 0.0:
            hits.append(i)
    return hits


def _period_drift(br: Branch) -> float | None:
    """phi at the planar return D of a complete half (+-4 pi), None if it did not return."""
    stops = br.meta.get("stop", [])
    if not stops or stops[-1].get("kind") != "planar":
        return None
    end = float(br["phi"][-1])
    return end if abs(abs(end) - FOUR_PI) < 1e-6 else None


def _land(br: Branch, i: int, t: float, phi: float, options: SolverOptions) -> Equilibrium | None:
    """The equilibrium at the branch's crossing of t next to row i, returned at twist phi."""
    start = br.equilibrium(i)
    if not start.converged:
        return None
    ahead = float(br["phi"][i + 1]) if i + 1 < len(br) else t
    return _land_from(start, ahead, t, phi, options)


def _land_from(start: Equilibrium, ahead: float, t: float, phi: float,
               options: SolverOptions) -> Equilibrium | None:
    """From a path point, continue towards the next point's twist ``ahead`` and land on t
    exactly (natural-parameter corrector), so that a nearby second crossing (next to a
    fold) is not mistaken for this one; the result is returned at twist phi (= t - 4 pi k,
    the same configuration)."""
    if abs(start.phi - t) <= 1e-9 * (1.0 + abs(t)):
        # too close for a continuation step: Newton at t from the path point
        eq = start if start.phi == t else solver.solve(start.st, t, start.alpha, guess=start,
                                                options=replace(options, segments=start.segments))
    else:
        direction = 1 if ahead > start.phi else -1
        lo, hi = sorted((start.phi, t))
        copts = ContinuationOptions(solver=options, milestones=(t,), bounds=(lo - 1.0, hi + 1.0),
                                    locate=(), max_points=200)
        found = None
        for p in trace(start, "phi", direction, copts):
            if p.special == "milestone" and p.eq.phi == t:
                found = p.eq
                break
        if found is None:
            return None
        eq = found
    if t == phi:
        return eq
    # the same configuration at phi = t - 4 pi k: re-solve there (one Newton step)
    return solver.solve(eq.st, phi, eq.alpha, guess=eq, options=replace(options, segments=eq.segments))


def _arclength(br: Branch, i: int) -> float:
    return abs(float(br["arclength"][i]))


def solve_all(st: float, phi: float, alpha: float = 1.0, *,
              options: SolverOptions | None = None) -> list[PathEquilibrium]:
    """Every equilibrium at (st, phi) on the slackening-twist path, in path order.

    One period of the path (O -> D, in the paper's direction) is computed and each of its
    crossings of phi + 4 pi k is landed on exactly; each state carries its stability.
    """
    from valrod.stability import stability
    from valrod.studies.loading import paper_direction, twist_path

    st, phi, alpha = validate_inputs(st, phi, alpha)
    options = options or SolverOptions()
    if st == 1.0:
        eq = solve(st, phi, alpha, options=options)
        return [PathEquilibrium(eq, phi, 0.0, 1, 0, None)]
    d = paper_direction(st)
    br = twist_path(st, alpha, both=False, direction=d, options=ContinuationOptions(solver=options),
                    classify=False, topology=False)
    if _period_drift(br) is None:
        stop = "; ".join(s["message"] for s in br.meta.get("stop", []))
        raise RuntimeError(f"the twist path at st = {st:g} did not return to the planar state: {stop}")
    P = br["phi"]
    found: list[PathEquilibrium] = []
    k0 = math.floor((float(np.min(P)) - phi) / FOUR_PI)
    k1 = math.ceil((float(np.max(P)) - phi) / FOUR_PI)
    for k in range(k0, k1 + 1):
        t = phi + FOUR_PI * k
        for i in _crossing_rows(P, t):
            if i == len(br) - 1 and len(br) > 1 and P[i] == t:
                continue  # D is O again (met within the tolerance but not on it, it is landed:
                # its neighbour O is then not within the tolerance of t, which is relative)
            landed = _land(br, i, t, phi, options)
            if landed is None or not landed.converged:
                raise RuntimeError(f"could not land on phi = {t:g} next to row {i} of the twist path "
                                   f"at st = {st:g}")
            found.append(PathEquilibrium(landed, t, _arclength(br, i), d, 0, stability(landed).stable))
    found.sort(key=lambda pe: pe.arclength)
    return _distinct(found)


def _distinct(items: list[PathEquilibrium]) -> list[PathEquilibrium]:
    """Drop repeats of one configuration: the same point of the path (several rows meet a
    degenerate crossing, e.g. a fold at a milestone) or the same Q, T and clamp loads up to
    rotation."""
    out: list[PathEquilibrium] = []
    for pe in items:
        key = _invariant_key(pe.eq)
        if not any(abs(pe.arclength - o.arclength) <= 1e-4 * (1.0 + o.arclength)
                   or np.allclose(key, _invariant_key(o.eq), rtol=1e-7, atol=1e-7) for o in out):
            out.append(pe)
    return out


def _invariant_key(eq: Equilibrium) -> np.ndarray:
    # Q, T and the clamp loads' rotation invariants about x identify a configuration
    F, M = eq.unknowns[0:3], eq.unknowns[3:6]
    return np.array([eq.Q, eq.T, math.hypot(F[1], F[2]), math.hypot(M[1], M[2]),
                     F[1] * M[1] + F[2] * M[2], F[1] * M[2] - F[2] * M[1]])


def first_on_twist_path(st: float, phi: float, alpha: float = 1.0, *,
                        options: SolverOptions | None = None) -> PathEquilibrium:
    """The first equilibrium at twist phi that the twist path from O meets.

    The path leaving O in the sense of phi is followed first, then the other one (for
    st > 3 the path leaves O towards the opposite sign before it turns at its fold A); each
    until it lands on phi or returns to the planar state D. Past D the path repeats with phi
    shifted by D's 4 pi, so a phi beyond the first period is met in a later one, which is
    looked for only when neither first period meets phi. The choice is mirror-symmetric:
    the state at -phi is the mirror image of the one at phi. RuntimeError if no direction
    meets phi.
    """
    from valrod.stability import stability, stability_of
    from valrod.studies.loading import ReturnToPlanar, twist_path_options, twist_safety_cap

    st, phi, alpha = validate_inputs(st, phi, alpha)
    options = options or SolverOptions()
    start = solver.solve(st, 0.0, alpha, options=options)
    if phi == 0.0 or st == 1.0 or not start.converged:
        eq = start if phi == 0.0 else solver.solve(st, phi, alpha, options=options)
        return PathEquilibrium(eq, phi, 0.0, 1, 0, stability_of(eq).stable)
    first = 1 if phi > 0 else -1
    halves: list[tuple[int, list[Any], float | None, list[Any]]] = []
    cap = twist_safety_cap(st, alpha) + abs(phi)
    copts = replace(twist_path_options(st, (-cap, cap), ContinuationOptions(solver=options)),
                    milestones=(phi,), locate=())
    for d in (first, -first):
        stop: list[Any] = []
        pts = []
        for p in trace(start, "phi", d, copts, stop, ReturnToPlanar()):
            pts.append(p)
            if p.special == "milestone" and p.eq.phi == phi:
                return PathEquilibrium(p.eq, phi, abs(p.arclength), d, 0, stability(p.eq).stable)
        # the path repeats past D, shifted by D's twist (+-4 pi)
        drift = FOUR_PI * round(pts[-1].eq.phi / FOUR_PI) if stop and stop[0].kind == "planar" else None
        halves.append((d, pts, drift, stop))
    tried: list[str] = []
    for later in (False, True):  # a crossing missed by the landing, then later periods
        for d, pts, drift, stop in halves:
            P = np.array([p.eq.phi for p in pts])
            lo, hi = float(np.min(P)), float(np.max(P))
            for k in _periods_meeting(phi, lo, hi, drift):
                if (k > 0) != later:
                    continue
                t = phi - k * drift if drift else phi
                rows = [i for i in _crossing_rows(P, t) if i < len(pts) - 1 or k == 0]
                if not rows:
                    continue
                i = rows[0]
                landed = _land_from(pts[i].eq, float(P[i + 1]) if i + 1 < len(P) else t, t, phi, options)
                if landed is None or not landed.converged:
                    raise RuntimeError(f"could not land on phi = {t:g} next to point {i} of the twist "
                                       f"path at st = {st:g}")
                return PathEquilibrium(landed, phi, abs(pts[i].arclength), d, k, stability(landed).stable)
            if later:
                why = "; ".join(r.message for r in stop)
                tried.append(f"leaving O towards {'+' if d > 0 else '-'}phi it covers phi in "
                             f"[{lo:.6g}, {hi:.6g}]" + (f" and {why}" if why else ""))
    raise RuntimeError(f"the twist path at st = {st:g} does not reach phi = {phi:g}: " + "; ".join(tried))


def _periods_meeting(phi: float, lo: float, hi: float, drift: float | None) -> range:
    """The periods k >= 0 of the extended path whose phi range [lo, hi] + k drift holds phi."""
    if not drift:
        return range(0, 1) if lo <= phi <= hi else range(0)
    a, b = sorted(((phi - hi) / drift, (phi - lo) / drift))
    return range(max(0, math.ceil(a - 1e-12)), max(0, math.floor(b + 1e-12) + 1))


def reached_message(pe: PathEquilibrium, why: str) -> str:
    """How a state was found along the path, for Equilibrium.message."""
    where = "" if pe.period == 0 else f" in its period {pe.period + 1} (past {pe.period} returns to O)"
    return (f"{why}; reached along the twist path from phi = 0 instead (leaving O towards "
            f"{'+' if pe.direction > 0 else '-'}phi): the first equilibrium at this phi{where}, "
            f"path arclength {pe.arclength:.4g}")


__all__ = ["PathEquilibrium", "first_on_twist_path", "solve_all"]


def solve(st: float, phi: float = 0.0, alpha: float = 1.0, *, guess: Equilibrium | None = None,
          options: SolverOptions | None = None, raise_on_failure: bool = False,
          fallback: bool = True) -> Equilibrium:
    """Equilibrium of the clamped/sleeve VAL elastica at (st, phi) for alpha = EI/GJ
    (``valrod.solve``).

    Newton (``valrod.equilibrium.solver.solve``) from ``guess``, or from the planar
    closed-form shape at st. If that fails without a guess (far targets) or lands on the
    spurious root, and ``fallback`` is set, the slackening-twist path is followed from
    phi = 0 and the first equilibrium at phi on it is returned (the one a quasi-static twist
    reaches; ``message`` says so); not where the tolerances, not the start, are the cause.
    st = 1 exactly gives the straight rod (status STRAIGHT). ``stability_of(eq).stable``
    tells whether the state is stable (it may be an unstable one).

    Bad arguments raise ValueError. Non-convergence returns an Equilibrium with
    ``success`` False (or raises RuntimeError with ``raise_on_failure``).
    """
    solver.check_flag("fallback", fallback)
    solver.check_flag("raise_on_failure", raise_on_failure)
    eq = solver.solve(st, phi, alpha, guess=guess, options=options)
    if (not eq.success and guess is None and fallback and eq.status is not Status.STRAIGHT
            and solver.tolerance_cause(eq) is None):
        eq.message = eq.message.removesuffix("; " + solver.TWIST_PATH_ADVICE)
        eq = _along_twist_path(eq, eq.options)
    if not eq.success and raise_on_failure:
        raise RuntimeError(eq.message)
    return eq


def _along_twist_path(failed: Equilibrium, options: SolverOptions) -> Equilibrium:
    """The first equilibrium at (st, phi) on the twist path, after Newton from the planar
    shape failed; the failed attempt (saying why the path did not help) otherwise."""
    why = f"Newton from the planar shape: {failed.status.value} (residual {failed.residual:.1e})"
    try:
        pe = first_on_twist_path(failed.st, failed.phi, failed.alpha, options=options)
    except RuntimeError as exc:
        failed.message = f"{failed.message}; {exc}"
        return failed
    if not pe.eq.success:
        failed.message = f"{failed.message}; the twist path could not start either ({pe.eq.status.value})"
        return failed
    pe.eq.message = reached_message(pe, why)
    pe.eq.reached = {"reached_by": "twist path", "path_phi": pe.path_phi,
                     "path_arclength": pe.arclength, "path_direction": pe.direction,
                     "path_period": pe.period}
    return pe.eq


def on_twist_path(st: float, phi: float, alpha: float = 1.0, *,
                  options: ContinuationOptions | None = None) -> Equilibrium:
    """The first equilibrium at twist phi reached along the slackening-twist path at st
    (from the planar shape at phi = 0; see ``first_on_twist_path``).

    RuntimeError if the path meets phi in neither direction.
    """
    base = options or ContinuationOptions()
    return first_on_twist_path(st, phi, alpha, options=base.solver).eq
