"""The continuation driver: the one loop that follows a curve of solutions step by step.

Every curve valrod follows (a path of equilibria in one control, the contact branch, a family at
constant pull, a fold curve in a plane of two controls, the B1 curve in alpha) runs on ``drive``.
What differs between them is a ``System``: how a step of length h is predicted and corrected
(and whether it is accepted), what to do when the step falls below the least, how a kept point
is finished (a remesh) and which checks stop the curve after it. What is the same is here:

- the step size, set by a ``StepControl`` (cut after a failure, grown by the corrector's
  iteration count after a success);
- the events, objects that say whether a quantity crossed a level between two points and
  locate where (``LevelEvent``: a condition, a direction, terminal or not, how to locate it, a
  label); the located points of one step are kept in the order of arclength;
- the stops, ``valrod.paths.kinds.StopReason`` (one enum ``Stop`` of outcomes, with a message);
- the stop signals (``valrod.interrupts``: checked before every step) and the point budget.

Lengths are in the system's own arclength (for example the weighted norm of the path of
equilibria); the driver compares them only with each other and with the step control's bounds.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

from valrod import interrupts
from valrod.paths.kinds import Stop, StopReason

P = TypeVar("P")


@dataclass(frozen=True)
class StepControl:
    """The step-size controller: start at ``initial``; after a failed step multiply by ``cut``
    (the curve stops, or its system changes course, once the step falls below ``least``); after
    a step whose corrector took k iterations multiply by the factor of the first rule (k_max,
    factor) with k <= k_max (none: unchanged), never beyond ``most``."""

    initial: float
    least: float
    most: float = math.inf
    rules: tuple[tuple[float, float], ...] = ((3, 1.5),)
    cut: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.least <= self.initial <= self.most:
            raise ValueError(f"the step control needs 0 < least <= initial <= most, got {self.least:g}, "
                             f"{self.initial:g}, {self.most:g}")
        if not 0.0 < self.cut < 1.0:
            raise ValueError(f"the cut of a failed step must lie in (0, 1), got {self.cut:g}")

    def after_success(self, h: float, iterations: int) -> float:
        """The next step after a step h whose corrector took ``iterations``."""
        for k_max, factor in self.rules:
            if iterations <= k_max:
                return min(h * factor, self.most)
        return min(h, self.most)

    def after_failure(self, h: float) -> float:
        return h * self.cut

    def too_small(self, h: float) -> bool:
        return h < self.least


def iteration_rules(target: int) -> tuple[tuple[float, float], ...]:
    """The rules of a path of equilibria aiming at ``target`` Newton iterations a step: x1.6 at
    two or fewer, x1.25 below the target, unchanged about it, x0.6 above target + 1."""
    return ((2, 1.6), (target - 1, 1.25), (target + 1, 1.0), (math.inf, 0.6))


@dataclass
class Step(Generic[P]):
    """A step the system took and accepted: the new point, the arclength from the previous one,
    the corrector's iterations (for the step control) and what the system's events need of
    the step (its corrector's factors, say). ``stop``: the curve ends after the step's events,
    its point not kept (it lies beyond an end that no event landed on)."""

    point: P
    h: float
    iterations: int
    data: Any = None
    stop: StopReason | None = None


@dataclass
class Retry(Generic[P]):
    """No step taken, but the step is tried again, at the same size, from ``prev`` as given
    (the same point with another tangent)."""

    prev: P


@dataclass
class Failed:
    """No step: the corrector failed or the step was refused (``why``; ``detail`` for the
    system's ``stuck``). The step is cut."""

    why: str = ""
    detail: Any = None


@dataclass
class Hit(Generic[P]):
    """A located event: the point, the event, and its arclength from the step's start (which
    orders the hits of one step)."""

    point: P
    event: Event[P]
    arclength: float


class NotLocated(Exception):
    """An event was crossed but could not be located (a required event: the curve stops)."""


class Event(Protocol[P]):
    """Something located between two points of a curve."""

    @property
    def label(self) -> str: ...  # pragma: no cover

    @property
    def terminal(self) -> bool:
        """Whether the curve ends at it."""
        ...  # pragma: no cover

    def hits(self, prev: P, step: Step[P]) -> list[Hit[P]]:
        """The points of this event between prev and step.point ([] if none; NotLocated if it
        is crossed but could not be located and must be)."""
        ...  # pragma: no cover

    def stop(self, hit: Hit[P]) -> StopReason:
        """Why the curve ends at a hit of a terminal event."""
        ...  # pragma: no cover


class Crossing(enum.Enum):
    """How a quantity crosses its level: any change of sign (a fold, an extremum), or falling
    from above the level to it or below (a contact, a force that vanishes)."""

    SIGN = "sign"
    FALLING = "falling"


@dataclass(frozen=True)
class LevelEvent(Generic[P]):
    """The event where ``quantity(point) - level`` crosses zero as ``crossing`` says.

    ``locate(prev, step, f_prev, f_new)`` returns the point where it is zero (None: not
    located; then the curve stops with ``locate_failed`` if ``required``, else the event is
    passed by). The quantity is evaluated once a point and kept in its ``values`` under
    ``label`` (NaN where it cannot be computed, which brackets nothing); at a located point of
    a sign event it is NaN (zero there: the next step's sign decides)."""

    label: str
    quantity: Callable[[P], float]
    locate: Callable[[P, Step[P], float, float], tuple[P, float] | None]
    level: float = 0.0
    crossing: Crossing = Crossing.SIGN
    terminal: bool = False
    required: bool = False
    ends: Callable[[P], StopReason] | None = None

    def value(self, p: P) -> float:
        """quantity(p) - level, memoised in p.values."""
        values: dict[str, float] = p.values  # type: ignore[attr-defined]
        if self.label not in values:
            try:
                values[self.label] = float(self.quantity(p))
            except (RuntimeError, ValueError, FloatingPointError):
                values[self.label] = math.nan
        return values[self.label] - self.level

    def crossed(self, a: float, b: float) -> bool:
        if self.crossing is Crossing.SIGN:
            return a * b < 0.0
        return a > 0.0 >= b

    def hits(self, prev: P, step: Step[P]) -> list[Hit[P]]:
        fa, fb = self.value(prev), self.value(step.point)
        if not self.crossed(fa, fb):
            return []
        found = self.locate(prev, step, fa, fb)
        if found is None:
            if self.required:
                raise NotLocated(self.label)
            return []
        point, x = found
        if self.crossing is Crossing.SIGN:
            point.values[self.label] = math.nan  # type: ignore[attr-defined]
        return [Hit(point, self, x)]

    def stop(self, hit: Hit[P]) -> StopReason:
        if self.ends is None:
            return StopReason(Stop.STOPPED, f"stopped at {self.label}")
        return self.ends(hit.point)


class System(Protocol[P]):
    """A curve's own part of the continuation (see the module's docstring)."""

    def limit(self, prev: P, h: float) -> float:
        """The step to try from prev, at most h (a cap on the change of a control, say)."""
        ...  # pragma: no cover

    def advance(self, prev: P, h: float) -> Step[P] | Retry[P] | Failed | StopReason:
        """Predict by h from prev and correct (a StopReason: the curve ends at prev, no step
        taken: the prediction leaves the range, say)."""
        ...  # pragma: no cover

    def stuck(self, prev: P, h: float, failure: Failed) -> StopReason | tuple[P, float]:
        """The step fell below the least after ``failure``: a stop, or (prev, h) to go on from."""
        ...  # pragma: no cover

    def keep(self, prev: P, step: Step[P]) -> P:
        """The point of an accepted step as kept (after a remesh, say)."""
        ...  # pragma: no cover

    def stop_at(self, p: P, located: bool) -> StopReason | None:
        """A stop after the point p is kept (``located``: p is an event's point)."""
        ...  # pragma: no cover

    def budget(self, count: int) -> StopReason:
        """The stop when the point budget (``count`` points) is spent."""
        ...  # pragma: no cover

    def locate_failed(self, prev: P, step: Step[P], labels: str) -> str:
        """The message of a stop where required events (``labels``) could not be located."""
        ...  # pragma: no cover


@dataclass
class Run(Generic[P]):
    """How one curve is driven: its system, step control, events, point budget; ``resume``:
    after a located non-terminal event the curve goes on from that point, dropping the step
    beyond it (the contact branch), instead of keeping both (paths of equilibria)."""

    system: System[P]
    control: StepControl
    events: Sequence[Event[P]] = ()
    max_points: int = 20_000
    resume: bool = False
    stops: list[StopReason] = field(default_factory=list)

    @property
    def stop(self) -> StopReason:
        return self.stops[0] if self.stops else StopReason(Stop.STOPPED, "stopped")


def drive(run: Run[P], first: P) -> Iterator[P]:
    """The points of the curve after ``first`` (which the caller has), one per accepted step
    or located event, until a stop (appended to ``run.stops``). A stop signal raises
    ``interrupts.Interrupted`` between steps; the points yielded so far are the caller's."""
    system, control = run.system, run.control
    prev, h, count = first, control.initial, 1
    while count < run.max_points:
        interrupts.check()
        h = system.limit(prev, h)
        trial = system.advance(prev, h)
        if isinstance(trial, StopReason):
            run.stops.append(trial)
            return
        if isinstance(trial, Retry):
            prev = trial.prev
            continue
        if isinstance(trial, Failed):
            h = control.after_failure(h)
            if control.too_small(h):
                out = system.stuck(prev, h, trial)
                if isinstance(out, StopReason):
                    run.stops.append(out)
                    return
                prev, h = out
            continue
        try:
            hits = _hits(run.events, prev, trial)
        except NotLocated as exc:
            run.stops.append(StopReason(Stop.LOCATE_FAILED, system.locate_failed(prev, trial, str(exc))))
            return
        for hit in hits[:1] if run.resume else hits:
            yield hit.point
            count += 1
            why = hit.event.stop(hit) if hit.event.terminal else system.stop_at(hit.point, True)
            if why is not None:
                run.stops.append(why)
                return
        if trial.stop is not None:
            run.stops.append(trial.stop)
            return
        if run.resume and hits:
            prev = hits[0].point
            continue
        point = system.keep(prev, trial)
        yield point
        count += 1
        h = control.after_success(h, trial.iterations)
        why = system.stop_at(point, False)
        if why is not None:
            run.stops.append(why)
            return
        prev = point
    run.stops.append(system.budget(count))


def _hits(events: Sequence[Event[P]], prev: P, step: Step[P]) -> list[Hit[P]]:
    """The located events of a step, by arclength. Every event is scanned (each one's quantity
    is kept at both points); if none was located but required ones were crossed, NotLocated
    names them all."""
    hits: list[Hit[P]] = []
    missed: list[str] = []
    for e in events:
        try:
            hits.extend(e.hits(prev, step))
        except NotLocated as exc:
            missed.append(str(exc))
    if missed and not hits:
        raise NotLocated(" or ".join(missed))
    hits.sort(key=lambda hit: hit.arclength)
    return hits
