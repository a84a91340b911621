"""Any Kirchhoff rod and its two ends, as values; a problem is a rod plus a start and an end.

Units are the user's (any consistent set): lengths, stiffnesses (force x length^2), forces,
moments, a dead load per length. The computation is scaled by a reference length and bending
stiffness (``Scales``, by default the rod's length and its first bending stiffness B2), so
that its numbers are of order one whatever the units; results come back in the user's units.

Every number of a problem has a dotted key (``rod.weight``, ``end.force[1]``,
``start.twist``): ``values`` lists them, ``with_value`` returns the problem with one changed.
Those keys are what continuation may free and what the command line's ``--set`` assigns.

The rod (``Rod``): bending stiffnesses B2, B3 about the section axes d2, d3, torsional
stiffness C, natural twist and curvatures u0 = (u1, u2, u3) in the body frame (per length),
a dead load ``weight`` per length along ``weight_direction`` in space (weight minus buoyancy),
the ``radius`` of its cross-section (where the rod touches itself; 0: a centreline), and
optionally ``sections``: pieces of the rod (a share of its length each) with their own
stiffnesses and natural curvature.

The ends: ``Clamp`` (position, tangent, section axis d2 = ``normal`` turned by ``twist`` about
the tangent), ``Sleeve`` (the same constraint; the rod's length is then its feed through the
sleeve), ``Pin`` (position; no moment), ``Free`` (a dead force and moment, space frame).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

Vector = tuple[float, ...]


def _vec(v: Any, n: int, what: str) -> Vector:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{what} must have {n} components, got {len(a)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {list(a)}")
    return tuple(float(x) for x in a)


def _unit(v: Vector, what: str) -> Vector:
    n = math.sqrt(sum(x * x for x in v))
    if not n > 1e-300:
        raise ValueError(f"{what} must not be the zero vector")
    return v


def _finite(x: Any, what: str, positive: bool = False) -> float:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {x!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value}")
    if positive and not value > 0.0:
        raise ValueError(f"{what} must be positive, got {value:g}")
    return value


@dataclass(frozen=True)
class Section:
    """A piece of the rod: its share of the length and its own stiffness and natural curvature."""

    share: float
    bending: Vector = (1.0, 1.0)
    torsion: float = 1.0
    curvature: Vector = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "share", _finite(self.share, "a section's share", positive=True))
        _check_section(self, "a section's ")


def _check_section(obj: Any, prefix: str) -> None:
    """Validate (and make tuples of) the bending, torsion and curvature of a rod or a section."""
    object.__setattr__(obj, "bending", _vec(obj.bending, 2, f"{prefix}bending"))
    if min(obj.bending) <= 0.0:
        raise ValueError(f"{prefix}bending must be positive, got {list(obj.bending)}")
    object.__setattr__(obj, "torsion", _finite(obj.torsion, f"{prefix}torsion", positive=True))
    object.__setattr__(obj, "curvature", _vec(obj.curvature, 3, f"{prefix}curvature"))


@dataclass(frozen=True)
class Rod:
    """A Kirchhoff rod (module docstring). ``sections`` () means one uniform section."""

    length: float = 1.0
    bending: Vector = (1.0, 1.0)
    torsion: float = 1.0
    curvature: Vector = (0.0, 0.0, 0.0)
    weight: float = 0.0
    weight_direction: Vector = (0.0, 0.0, -1.0)
    radius: float = 0.0  # of its cross-section, for self-contact (0: a centreline, none checked)
    sections: tuple[Section, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", _finite(self.length, "rod.length", positive=True))
        _check_section(self, "rod.")
        object.__setattr__(self, "weight", _finite(self.weight, "rod.weight"))
        d = _unit(_vec(self.weight_direction, 3, "rod.weight_direction"), "rod.weight_direction")
        object.__setattr__(self, "weight_direction", d)
        radius = _finite(self.radius, "rod.radius")
        if radius < 0.0:
            raise ValueError(f"rod.radius must be >= 0 (0: no self-contact checked), got {radius:g}")
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "sections", tuple(self.sections))

    def pieces(self) -> tuple[Section, ...]:
        """The sections, shares normalised to sum 1 (one section of the rod's own values if none)."""
        if not self.sections:
            return (Section(1.0, self.bending, self.torsion, self.curvature),)
        total = sum(p.share for p in self.sections)
        return tuple(replace(p, share=p.share / total) for p in self.sections)

    def load(self) -> np.ndarray:
        """The dead load per length (3,), space frame: weight x unit direction."""
        d = np.array(self.weight_direction)
        return self.weight * d / np.linalg.norm(d)


@dataclass(frozen=True)
class Clamp:
    """Position and orientation given: tangent d1, section axis d2 = normal turned by twist."""

    position: Vector = (0.0, 0.0, 0.0)
    tangent: Vector = (1.0, 0.0, 0.0)
    normal: Vector | None = None  # None: a fixed choice perpendicular to the tangent
    twist: float = 0.0
    kind = "clamp"

    def __post_init__(self) -> None:
        _end_vectors(self)


@dataclass(frozen=True)
class Sleeve(Clamp):
    """A clamp through which the rod is fed: the rod's length is the feed, ``twist`` is phi."""

    kind = "sleeve"


@dataclass(frozen=True)
class Pin:
    """Position given, free to turn: no moment."""

    position: Vector = (0.0, 0.0, 0.0)
    kind = "pin"

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec(self.position, 3, "a pin's position"))


@dataclass(frozen=True)
class Free:
    """No constraint: a dead force and a dead moment on the end, space frame."""

    force: Vector = (0.0, 0.0, 0.0)
    moment: Vector = (0.0, 0.0, 0.0)
    kind = "free"

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", _vec(self.force, 3, "a free end's force"))
        object.__setattr__(self, "moment", _vec(self.moment, 3, "a free end's moment"))


End = Clamp | Pin | Free
END_TYPES: dict[str, type] = {"clamp": Clamp, "sleeve": Sleeve, "pin": Pin, "free": Free}


def _end_vectors(end: Clamp) -> None:
    object.__setattr__(end, "position", _vec(end.position, 3, f"a {end.kind}'s position"))
    t = _unit(_vec(end.tangent, 3, f"a {end.kind}'s tangent"), f"a {end.kind}'s tangent")
    object.__setattr__(end, "tangent", t)
    if end.normal is not None:
        nv = _unit(_vec(end.normal, 3, f"a {end.kind}'s normal"), f"a {end.kind}'s normal")
        tt = np.array(t) / np.linalg.norm(t)
        perp = np.array(nv) - (np.array(nv) @ tt) * tt
        if np.linalg.norm(perp) < 1e-8 * np.linalg.norm(nv):
            raise ValueError(f"a {end.kind}'s normal must not be parallel to its tangent")
        object.__setattr__(end, "normal", nv)
    object.__setattr__(end, "twist", _finite(end.twist, f"a {end.kind}'s twist"))


@dataclass(frozen=True)
class Scales:
    """Reference length and bending stiffness of the computation: forces scale by
    bending / length^2, moments by bending / length, a load per length by bending / length^3."""

    length: float
    bending: float

    @property
    def force(self) -> float:
        return self.bending / self.length**2

    @property
    def moment(self) -> float:
        return self.bending / self.length


@dataclass(frozen=True)
class RodProblem:
    """A rod, the end at s = 0 (``start``) and the end at s = L (``end``)."""

    rod: Rod = field(default_factory=Rod)
    start: End = field(default_factory=Clamp)
    end: End = field(default_factory=Free)

    def __post_init__(self) -> None:
        if isinstance(self.start, Free) and isinstance(self.end, Free):
            raise ValueError("a rod free at both ends is held nowhere: make one end a clamp, sleeve or pin")
        for which in ("start", "end"):
            if not isinstance(getattr(self, which), Clamp | Pin | Free):
                raise ValueError(f"{which} must be a Clamp, Sleeve, Pin or Free end, "
                                 f"got {type(getattr(self, which)).__name__}")
        if isinstance(self.start, Clamp | Pin) and isinstance(self.end, Clamp | Pin):
            gap = float(np.linalg.norm(np.subtract(self.end.position, self.start.position)))
            if gap > self.rod.length * (1.0 + 1e-12):
                raise ValueError(f"the ends are {gap:.10g} apart but the rod is only {self.rod.length:.10g} "
                                 "long (rod.length is the rod's length, or a sleeve's feed)")

    def scales(self) -> Scales:
        return Scales(self.rod.length, self.rod.pieces()[0].bending[0])

    def values(self) -> dict[str, float]:
        """Every number of the problem by its dotted key."""
        return dict(_keys(self))

    def value(self, key: str) -> float:
        vals = self.values()
        if key not in vals:
            raise KeyError(_unknown_key(key, vals))
        return vals[key]

    def with_value(self, key: str, value: float) -> RodProblem:
        """The problem with the number at ``key`` set to ``value`` (KeyError naming the keys)."""
        return with_values(self, {key: value})


def _keys(obj: Any, prefix: str = "") -> Iterator[tuple[str, float]]:
    """(dotted key, value) of every number in a problem, its ends, its rod and sections."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, int | float):
            yield name, float(v)
        elif isinstance(v, tuple) and v and isinstance(v[0], Section):
            for i, sec in enumerate(v):
                yield from _keys(sec, f"{name}[{i}].")
        elif isinstance(v, tuple):
            for i, x in enumerate(v):
                yield f"{name}[{i}]", float(x)
        elif hasattr(v, "__dataclass_fields__"):
            yield from _keys(v, name + ".")


def _unknown_key(key: str, vals: Mapping[str, float]) -> str:
    return f"no number {key!r} in the problem; its keys are {', '.join(vals)}"


def with_values(problem: RodProblem, changes: Mapping[str, float]) -> RodProblem:
    """The problem with the numbers at the given keys changed (validated as at construction)."""
    vals = problem.values()
    for key in changes:
        if key not in vals:
            raise KeyError(_unknown_key(key, vals))
    return _rebuild(problem, "", changes)


def _rebuild(obj: Any, prefix: str, changes: Mapping[str, float]) -> Any:
    kwargs: dict[str, Any] = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, int | float):
            if name in changes:
                kwargs[f.name] = float(changes[name])
        elif isinstance(v, tuple) and v and isinstance(v[0], Section):
            kwargs[f.name] = tuple(_rebuild(sec, f"{name}[{i}].", changes) for i, sec in enumerate(v))
        elif isinstance(v, tuple):
            new = tuple(float(changes.get(f"{name}[{i}]", x)) for i, x in enumerate(v))
            if new != v:
                kwargs[f.name] = new
        elif hasattr(v, "__dataclass_fields__"):
            kwargs[f.name] = _rebuild(v, name + ".", changes)
    return replace(obj, **kwargs) if kwargs else obj
