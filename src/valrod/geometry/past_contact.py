"""A path continued past its first self-contact on the contact branch (issue 12, section 3).

Each direction of a free path (``studies.twist_path``) that meets its first contact at a
pair s1 < s2 is cut there; from that state the contact equilibria (``point_contact``) are
followed with the contact force growing from 0, and their rows follow the free rows in the
branch. The contact rows carry ``f_contact``, ``s1`` and ``s2`` (the free rows f_contact =
0 and s1, s2 blank), their unknowns are the contact system's (the shooting unknowns on the
contact mesh, then s1, s2, f) and the mesh of each direction is in the sidecar
(``contact_meshes``), so that every row can be re-solved.

Stability on the contact rows is that of the constrained rod with phi and st imposed: the
Morse index at the onset (``point_contact.onset_index``: the free index and the
compliance of the gap) carried along by Maddocks' fold rule (``stability_along``);
``stability_status`` says "fold rule" there (no direct test is made on a contact row).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from valrod import interrupts
from valrod.geometry import point_contact as pc
from valrod.paths.branch import Branch, SpecialPoint
from valrod.paths.continuation import PathPoint, StopReason
from valrod.paths.kinds import Special, Stop
from valrod.stability import stability_of

CONTACT_COLUMNS = ("f_contact", "s1", "s2")


class UntilContact:
    """A free half's stop at its first located contact (where ``continue_half`` takes
    over), and otherwise ``then``'s."""

    def __init__(self, then: Any = None) -> None:
        self.then = then

    def __call__(self, p: PathPoint) -> StopReason | None:
        if p.special == "contact" and p.special_status != "at start":
            return StopReason(Stop.CONTACT, f"first contact at {p.parameter} = {p.lam:.10g}")
        return self.then(p) if self.then is not None else None


def first_contact(points: list[PathPoint]) -> int | None:
    """Row of the first located contact of a free half (None: none, or met at its start)."""
    return next((i for i, p in enumerate(points) if p.special == "contact"
                 and p.special_status != "at start"), None)


def continue_half(points: list[PathPoint], radius: float, bounds: tuple[float, float], max_points: int,
                  progress: Any = None, parameter: str = "phi", classify: bool = True
                  ) -> tuple[list[PathPoint], pc.ContactPath | None, StopReason | None]:
    """(the free points up to the first contact, the contact path from there, its stop) for
    one direction of a free path; the half unchanged and None, None if it meets no contact
    to continue from."""
    i = first_contact(points)
    if i is None:
        return points, None, None
    p = points[i]
    if max_points < 1:
        return points[: i + 1], None, StopReason(
            Stop.MAX_POINTS, f"stopped at the first contact ({parameter} = {p.lam:.10g}): the point budget "
            "(max_points) leaves no point for the contact branch")
    where = f"{parameter} = {p.lam:.10g}"
    if p.special_status != "converged":
        return points[: i + 1], None, StopReason(
            Stop.CONTACT_FAILED, f"the first contact near {where} was only bracketed, not located: the "
            "contact branch needs its onset (try a smaller --step)")
    if p.info.get("curvature_contact"):
        return points[: i + 1], None, StopReason(
            Stop.CONTACT_CURVATURE, f"the first contact at {where} is the rod's sharpest bend reaching the "
            "radius (the tube folds over itself): no point contact to continue on")
    onset = pc.onset_state(p.eq, radius, float(p.info["s1"]), float(p.info["s2"]))
    if not onset.converged:
        return points[: i + 1], None, StopReason(
            Stop.CONTACT_FAILED, f"the contact system at the onset {where} did not converge: {onset.message}")
    index = None
    if classify:
        free = stability_of(p.eq)
        index = pc.onset_index(free.index if free.stable is not None else None, pc.gap_compliance(onset))
    path = pc.follow_contact(onset, index, pc.ContactOptions(bounds=bounds, max_points=max_points + 1),
                             parameter, progress=progress)
    return points[: i + 1], path, path.stop


Rows = tuple[dict[str, np.ndarray], list[np.ndarray], list[tuple[int, pc.ContactPoint]]]


def _rows(path: pc.ContactPath, sign: int, step0: float, arc0: float, names: list[str],
          topology: bool, classify: bool = True) -> Rows:
    """The columns of a contact path's rows after its start (in path order), their unknowns
    and the special ones (row within these, point)."""
    pts = path.points[1:]
    index = pc.stability_along(path)[1:]
    n = len(pts)
    stable = np.array([math.nan if k is None else float(k == 0) for k in index])
    stopped = interrupts.pending() is not None or not classify  # as the free rows: not classified
    if stopped:
        stable[:] = math.nan
    cols: dict[str, np.ndarray] = {
        "step": step0 + sign * np.arange(1, n + 1, dtype=float),
        "arclength": arc0 + sign * np.array([p.arclength for p in pts]),
        "phi": np.array([p.state.phi for p in pts]),
        "st": np.array([p.state.st for p in pts]),
        "Q": np.array([p.state.Q for p in pts]),
        "T": np.array([p.state.T for p in pts]),
        "iterations": np.array([p.state.iterations for p in pts], dtype=float),
        "step_size": np.array([p.step_size for p in pts]),
        "stable": stable,
        "stability_status": np.array(["not classified" if stopped else "marginal" if p.special == "fold"
                                      else "undecided" if k is None else "fold rule"
                                      for p, k in zip(pts, index)], dtype=object),
        "stable_fold_rule": stable.copy(),
        "special": np.array([p.special if p.special not in ("", "start") else
                             ("endpoint" if i == n - 1 else "") for i, p in enumerate(pts)], dtype=object),
        "segments": np.array([p.state.segments for p in pts], dtype=float),
        "f_contact": np.array([p.state.f for p in pts]),
        "s1": np.array([p.state.s1 for p in pts]),
        "s2": np.array([p.state.s2 for p in pts]),
    }
    if "penetrating" in names:
        cols["penetrating"] = np.zeros(n)
    if "thickness" in names:
        cols["thickness"] = np.array([pc.state_thickness(p.state) for p in pts])
    if "P" in names:
        cols["P"] = np.array([p.state.P for p in pts])
    if topology and "Tw" in names and interrupts.pending() is None:
        from valrod.geometry import topology as topo

        cols.update(topo.columns(p.state for p in pts))
    specials = [(i, p) for i, p in enumerate(pts) if cols["special"][i]]
    return cols, [p.state.unknowns.copy() for p in pts], specials


def join(br: Branch, paths: dict[int, pc.ContactPath], topology: bool, classify: bool = True) -> Branch:
    """The free branch ``br`` (each half cut at its contact) with the contact rows of each
    direction (1: after its last row, -1: before its first), special points re-indexed."""
    names = list(br.columns)
    n0 = len(br)
    parts_before: dict[str, np.ndarray] | None = None
    parts_after: dict[str, np.ndarray] | None = None
    u_before: list[np.ndarray] = []
    u_after: list[np.ndarray] = []
    sp_before: list[tuple[int, pc.ContactPoint]] = []
    sp_after: list[tuple[int, pc.ContactPoint]] = []
    if -1 in paths:
        parts_before, u_before, sp_before = _rows(paths[-1], -1, float(br["step"][0]),
                                                  float(br["arclength"][0]), names, topology, classify)
    if 1 in paths:
        parts_after, u_after, sp_after = _rows(paths[1], 1, float(br["step"][-1]),
                                               float(br["arclength"][-1]), names, topology, classify)
    nb = len(u_before)
    cols: dict[str, np.ndarray] = {}
    for name in [*names, *(c for c in CONTACT_COLUMNS if c not in names)]:
        free = br.columns.get(name)
        if free is None:
            free = np.zeros(n0) if name == "f_contact" else np.full(n0, math.nan)
        pieces = []
        if parts_before is not None:
            pieces.append(_column(parts_before, name, nb)[::-1])
        pieces.append(free)
        if parts_after is not None:
            pieces.append(_column(parts_after, name, len(u_after)))
        cols[name] = np.concatenate(pieces) if free.dtype != object else np.array(
            [v for piece in pieces for v in piece], dtype=object)
    specials = [replace(sp, index=sp.index + nb) for sp in br.special_points]
    for sign, found, base in ((-1, sp_before, None), (1, sp_after, nb + n0)):
        for i, p in found:
            row = nb - 1 - i if sign < 0 else (base or 0) + i
            s = p.state
            info = {"s1": s.s1, "s2": s.s2, "f_contact": s.f, "radius": s.radius, **(s.chord or {}), **p.info}
            stable = None if math.isnan(cols["stable"][row]) else bool(cols["stable"][row])
            specials.append(SpecialPoint(kind=Special(str(cols["special"][row])), index=row, st=s.st,
                                         phi=s.phi, Q=s.Q, T=s.T, stable=stable, status="converged",
                                         arclength=float(cols["arclength"][row]), info=info))
    specials.sort(key=lambda sp: sp.index)
    unknowns = [*u_before[::-1], *br.unknowns, *u_after]
    meta = dict(br.meta)
    meta["stability_disagreements"] = [i + nb for i in meta.get("stability_disagreements", [])]
    meta["contact_meshes"] = {str(k): list(v.points[0].state.mesh.pieces) for k, v in paths.items()}
    return Branch(parameter=br.parameter, alpha=br.alpha, columns=cols, unknowns=unknowns,
                  special_points=specials, meta=meta)


def _column(part: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    if name in part:
        return part[name]
    return np.full(n, "", dtype=object) if name == "stability_status" else np.full(n, math.nan)
