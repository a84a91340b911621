"""The kinds of special point on a path and the reasons a path stops, as enumerations.

Both are string enumerations: a member equals its value ("fold" == Special.FOLD), which is
what branch files, JSON and the CLI's tables carry, so files written before the enumerations
read the same. Building one from an unknown string is a ValueError that lists the known
values: a misspelt kind cannot pass silently.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from valrod.interrupts import signal_name


class Special(enum.StrEnum):
    """A special point of a path (``PathPoint.special``, ``SpecialPoint.kind``)."""

    FOLD = "fold"  # the control turns back (a limit point)
    BRANCH_POINT = "branch_point"  # the extended Jacobian's determinant changes sign
    Q_MAX = "Q_max"
    Q_MIN = "Q_min"
    T_MAX = "T_max"
    T_MIN = "T_min"
    PLANAR = "planar"  # the path returns to a planar state (the paper's D, or the loop)
    ENDPOINT = "endpoint"  # a bound of the control, or the start of a path
    MILESTONE = "milestone"  # a control value landed on exactly
    CONTACT = "contact"  # the rod first touches itself (thickness = radius)
    CONTACT_LOST = "contact_lost"  # the contact force returns to zero
    SECOND_CONTACT = "second_contact"  # the rod touches itself away from the contact
    BEND_RADIUS = "bend_radius"  # away from the contact the bend radius falls to r (the tube folds)
    CONTACT_SPREADS = "contact_spreads"  # beside the contact the tubes come closer than 2r
    CONTACT_AT_END = "contact_at_end"  # a contact point reaches the clamp or the sleeve


class Stop(enum.StrEnum):
    """Why a path (one direction of a study) or a chart curve stopped (``StopReason.kind``)."""

    BOUND = "bound"
    PLANAR = "planar"
    MAX_FORCE = "max_force"
    RETRACED = "retraced"  # came back to its own start or loop
    CONTACT = "contact"  # a free half cut at its first contact, where the contact branch goes on
    CONTACT_LOST = "contact_lost"
    SECOND_CONTACT = "second_contact"
    BEND_RADIUS = "bend_radius"
    CONTACT_SPREADS = "contact_spreads"
    CONTACT_AT_END = "contact_at_end"
    MAX_POINTS = "max_points"
    SAFETY_CAP = "safety_cap"
    STEP_TOO_SMALL = "step_too_small"
    LOCATE_FAILED = "locate_failed"
    CONTACT_FAILED = "contact_failed"
    CONTACT_CURVATURE = "contact_curvature"
    INTERRUPTED = "interrupted"
    STOPPED = "stopped"  # the generator was closed by its caller
    SYMMETRIC = "symmetric"  # a chart curve reached its own mirror state: it goes on as its image

    @property
    def complete(self) -> bool:
        """True if a path that stops here has been followed as far as it goes (the study is
        complete), False for a budget, a failure or an interrupt."""
        return self in _COMPLETE


# a retraced twist path is a loop closed on itself, which ``studies`` reports on its own
_COMPLETE = frozenset({Stop.BOUND, Stop.PLANAR, Stop.MAX_FORCE, Stop.CONTACT_LOST, Stop.SECOND_CONTACT,
                       Stop.BEND_RADIUS, Stop.CONTACT_SPREADS, Stop.CONTACT_AT_END, Stop.SYMMETRIC})


@dataclass
class StopReason:
    """Why a path or a chart curve ended: a bound, the point budget, or a failure (with
    where). ``kind`` is a ``Stop`` (a string given is converted, ValueError if it is not one)."""

    kind: Stop
    message: str

    def __post_init__(self) -> None:
        self.kind = Stop(self.kind)

    def to_dict(self) -> dict[str, str]:
        return {"kind": str(self.kind), "message": self.message}


def interrupted(signum: int, parameter: str, last: Any, started: bool = True) -> StopReason:
    """The stop of a path ended by a signal (kind "interrupted", naming it); ``last`` is the
    last point kept (its ``lam`` is the control's value), None if there is none."""
    name = signal_name(signum)
    if not started:
        return StopReason(Stop.INTERRUPTED, f"interrupted by {name} before this direction began")
    where = f" at {parameter} = {last.lam:.10g}" if last is not None else ""
    return StopReason(Stop.INTERRUPTED, f"interrupted by {name}{where}; the points so far are kept")
