"""The continuous symmetries of a rod problem about its span, as generators acting on states.

A problem has a symmetry only where its rod, its loads and both ends have it; each one is a
one-parameter group of motions that maps equilibria to equilibria, so the shooting Jacobian is
singular along its orbits and a phase condition fixes the orbit (``equilibrium.rod3d``). Given
an axis (point c, unit direction a; the span):

- ``rigid``: the whole rod turned about the axis (R -> Q R). Needs every load along the axis,
  no clamp or sleeve (they fix the orientation), every pin on the axis.
- ``conjugate``: turned about the axis with the sections turned back about their own tangent
  (R -> Q R Q_b^T, b = R(0)^T a): the symmetry of the VAL elastica. Needs an isotropic section
  (B2 = B3) whose natural curvature is twist only, loads along the axis, clamps and sleeves on
  the axis with their tangent along it, pins on it.
- ``spin``: every section turned about its tangent (R -> R Q_b, b = e1). Needs an isotropic,
  twist-only section and no clamp or sleeve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from valrod.rod.model import Clamp, Free, Pin, RodProblem

_TOL = 1e-12


@dataclass(frozen=True)
class Symmetry:
    """One generator: ``kind`` (rigid, conjugate, spin), the axis (point, direction) and the
    body axis b of the section's counter-rotation (conjugate, spin)."""

    kind: str
    point: np.ndarray
    axis: np.ndarray
    body: np.ndarray

    def of(self, y: np.ndarray) -> np.ndarray:
        """The generator's direction at the states y (..., 13) (n space, m body, q, r)."""
        a, b = self.axis, self.body
        out = np.zeros(np.shape(y))
        q = y[..., 6:10]
        if self.kind in ("rigid", "conjugate"):
            out[..., 0:3] = np.cross(a, y[..., 0:3])
            out[..., 10:13] = np.cross(a, y[..., 10:13] - self.point)
            out[..., 6:10] = 0.5 * _left(a, q)
        if self.kind in ("conjugate", "spin"):
            out[..., 3:6] = np.cross(b, y[..., 3:6])
            out[..., 6:10] -= 0.5 * _right(q, b)
        return out


def _left(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(0, a) (x) q for quaternions q (..., 4)."""
    q0, qv = q[..., :1], q[..., 1:]
    return np.concatenate((-(qv @ a)[..., None], q0 * a + np.cross(a, qv)), axis=-1)


def _right(q: np.ndarray, b: np.ndarray) -> np.ndarray:
    """q (x) (0, b) for quaternions q (..., 4)."""
    q0, qv = q[..., :1], q[..., 1:]
    return np.concatenate((-(qv @ b)[..., None], q0 * b + np.cross(qv, b)), axis=-1)


def _parallel(v: np.ndarray, a: np.ndarray) -> bool:
    return bool(np.linalg.norm(np.cross(v, a)) <= _TOL * max(1.0, float(np.linalg.norm(v))))


def _on_axis(p: np.ndarray, c: np.ndarray, a: np.ndarray) -> bool:
    d = p - c
    return bool(np.linalg.norm(d - (d @ a) * a) <= _TOL * max(1.0, float(np.linalg.norm(d))))


def span_axis(problem: RodProblem) -> tuple[np.ndarray, np.ndarray] | None:
    """The axis of the problem (a point and a unit direction): through the start's position
    along its tangent (clamp, sleeve), or the line through the two positions."""
    s, e = problem.start, problem.end
    if isinstance(s, Clamp):
        return np.array(s.position), np.array(s.tangent) / np.linalg.norm(s.tangent)
    if isinstance(e, Clamp):
        return np.array(e.position), np.array(e.tangent) / np.linalg.norm(e.tangent)
    if isinstance(s, Pin) and isinstance(e, Pin):
        d = np.subtract(e.position, s.position)
        if np.linalg.norm(d) > 0:
            return np.array(s.position), d / np.linalg.norm(d)
    return None


def _loads_along(problem: RodProblem, a: np.ndarray) -> bool:
    rod = problem.rod
    if rod.weight != 0.0 and not _parallel(np.array(rod.weight_direction), a):
        return False
    for end in (problem.start, problem.end):
        if isinstance(end, Free) and not (_parallel(np.array(end.force), a)
                                          and _parallel(np.array(end.moment), a)):
            return False
    return True


def _isotropic(problem: RodProblem) -> bool:
    return all(p.bending[0] == p.bending[1] and p.curvature[1] == 0.0 and p.curvature[2] == 0.0
               for p in problem.rod.pieces())


def _ends_fit(problem: RodProblem, c: np.ndarray, a: np.ndarray, clamps: bool) -> bool:
    for end in (problem.start, problem.end):
        if isinstance(end, Clamp):
            if not clamps or not (_on_axis(np.array(end.position), c, a)
                                  and _parallel(np.array(end.tangent), a)):
                return False
        elif isinstance(end, Pin) and not _on_axis(np.array(end.position), c, a):
            return False
    return True


def symmetries(problem: RodProblem) -> list[Symmetry]:
    """The problem's symmetry generators (module docstring)."""
    axis = span_axis(problem)
    if axis is None:
        return []
    c, a = axis
    if not _loads_along(problem, a):
        return []
    out = []
    has_clamp = any(isinstance(e, Clamp) for e in (problem.start, problem.end))
    e1 = np.array([1.0, 0.0, 0.0])
    if not has_clamp and _ends_fit(problem, c, a, clamps=False):
        out.append(Symmetry("rigid", c, a, np.zeros(3)))
    if _isotropic(problem) and _ends_fit(problem, c, a, clamps=True):
        if has_clamp:
            # b = R_c^T a for a clamp of frame R_c: its tangent is along a, so b = +-e1
            clamp = problem.start if isinstance(problem.start, Clamp) else problem.end
            assert isinstance(clamp, Clamp)
            sign = 1.0 if float(np.dot(np.array(clamp.tangent), a)) > 0 else -1.0
            out.append(Symmetry("conjugate", c, a, sign * e1))
        else:
            out.append(Symmetry("spin", c, a, e1))
    return out
