"""The continuation driver (valrod.paths.engine) on a curve with a closed form: the circle
x^2 + lam^2 = r^2, followed by pseudo-arclength from (r, 0). Its folds in lam (x = 0, lam = r)
and the crossings of x through a level are known exactly."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from valrod import interrupts
from valrod.paths.engine import (
    Crossing,
    Failed,
    LevelEvent,
    Retry,
    Run,
    Step,
    StepControl,
    drive,
    iteration_rules,
)
from valrod.paths.kinds import Stop, StopReason
from valrod.paths.locate import illinois


@dataclass
class Pt:
    z: np.ndarray  # (x, lam)
    t: np.ndarray  # unit tangent
    s: float = 0.0  # arclength from the start
    values: dict[str, float] = field(default_factory=dict)


@dataclass
class Circle:
    r: float = 1.0
    lam_max: float = math.inf
    fail_below: float = -math.inf  # refuse steps from x below this (to test stuck)
    lam_stop: float = math.inf  # a prediction beyond this lam ends the curve before the step
    x_end: float = -math.inf  # a step to x below this ends the curve after its events, its point not kept
    calls: int = 0
    retries: int = 0
    stuck_calls: int = 0

    def corrected(self, prev: Pt, h: float) -> Pt | None:
        self.calls += 1
        z = prev.z + h * prev.t
        for _ in range(30):
            F = np.array([z @ z - self.r**2, prev.t @ (z - prev.z) - h])
            if np.max(np.abs(F)) < 1e-15 * max(1.0, self.r**2):
                break
            J = np.array([2 * z, prev.t])
            z = z - np.linalg.solve(J, F)
        else:
            return None
        t = np.array([-z[1], z[0]]) / np.linalg.norm(z)
        if t @ prev.t < 0:
            t = -t
        return Pt(z, t, prev.s + h)

    def limit(self, prev: Pt, h: float) -> float:
        return h

    def advance(self, prev: Pt, h: float) -> Step[Pt] | Retry[Pt] | Failed:
        if prev.z[0] < self.fail_below:
            return Failed("refused")
        if prev.z[1] + h * prev.t[1] > self.lam_stop:
            return StopReason(Stop.BOUND, f"the prediction passes lam = {self.lam_stop:g}")
        if self.retries:
            self.retries -= 1
            return Retry(Pt(prev.z, prev.t, prev.s, prev.values))
        p = self.corrected(prev, h)
        if p is None:
            return Failed("no corrector")
        beyond = StopReason(Stop.BOUND, "beyond x_end") if p.z[0] < self.x_end else None
        return Step(p, h, 2, stop=beyond)

    def stuck(self, prev: Pt, h: float, failure: Failed) -> StopReason | tuple[Pt, float]:
        self.stuck_calls += 1
        return StopReason(Stop.STEP_TOO_SMALL, f"{failure.why} at x = {prev.z[0]:.6g}")

    def keep(self, prev: Pt, step: Step[Pt]) -> Pt:
        return step.point

    def stop_at(self, p: Pt, located: bool) -> StopReason | None:
        return StopReason(Stop.BOUND, "lam bound") if p.z[1] >= self.lam_max else None

    def budget(self, count: int) -> StopReason:
        return StopReason(Stop.MAX_POINTS, f"{count} points")

    def locate_failed(self, prev: Pt, step: Step[Pt], labels: str) -> str:
        return f"lost {labels}"

    def locator(self, q):
        def locate(prev: Pt, step: Step[Pt], fa: float, fb: float) -> tuple[Pt, float] | None:
            def g(x: float, lo: object, hi: object) -> tuple[float, Pt] | None:
                p = self.corrected(prev, x)
                return None if p is None else (q(p), p)

            root = illinois(g, 0.0, fa, step.h, fb, xtol=1e-14, gtol=1e-14)
            return (root.payload, root.x) if root.converged and root.payload is not None else None
        return locate


def start(r: float = 1.0) -> Pt:
    return Pt(np.array([r, 0.0]), np.array([0.0, 1.0]))


def fold_event(c: Circle, terminal: bool = False) -> LevelEvent[Pt]:
    return LevelEvent("fold", lambda p: p.t[1], c.locator(lambda p: p.t[1]), terminal=terminal,
                      ends=lambda p: StopReason(Stop.BOUND, f"fold at lam = {p.z[1]:.12g}"))


def run_all(run: Run[Pt], first: Pt) -> list[Pt]:
    return [first, *drive(run, first)]


@settings(max_examples=25, deadline=None)
@given(r=st.floats(0.2, 20.0), level=st.floats(-0.85, 0.95), h0=st.floats(1e-3, 0.3))
def test_events_on_a_circle_are_located_at_their_closed_form(r: float, level: float, h0: float) -> None:
    """Round the circle to x = -0.9 r: one fold at lam = r, one crossing of x = level r."""
    c = Circle(r, lam_max=math.inf)
    x_event = LevelEvent("x_level", lambda p: p.z[0], c.locator(lambda p: p.z[0] - level * r),
                         level=level * r, crossing=Crossing.FALLING)
    # two crossings of x = -0.9 r lie 0.9 r apart, more than the longest step: none is missed
    half = LevelEvent("half", lambda p: p.z[0], c.locator(lambda p: p.z[0] + 0.9 * r), level=-0.9 * r,
                      crossing=Crossing.FALLING, terminal=True,
                      ends=lambda p: StopReason(Stop.BOUND, "half way"))
    run = Run(c, StepControl(h0 * r, 1e-9 * r, 0.5 * r), [fold_event(c), x_event, half])
    pts = run_all(run, start(r))
    assert run.stop.kind is Stop.BOUND and run.stop.message == "half way"
    folds = [p for p in pts if math.isnan(p.values.get("fold", 0.0))]
    assert len(folds) == 1
    assert folds[0].z[1] == pytest.approx(r, rel=1e-12) and abs(folds[0].z[0]) < 1e-10 * r
    cross = [p for p in pts if abs(p.z[0] - level * r) < 1e-9 * r and p is not folds[0]]
    assert len(cross) == 1 and cross[0].z[1] == pytest.approx(r * math.sqrt(1 - level**2), rel=1e-8, abs=1e-8)
    assert pts[-1].z[0] == pytest.approx(-0.9 * r, rel=1e-12)
    s = [p.s for p in pts]
    assert s == sorted(s), "points come in the order of arclength"
    for p in pts:
        assert float(p.z @ p.z) == pytest.approx(r * r, rel=1e-13)


def test_step_control_follows_its_rules() -> None:
    sc = StepControl(0.1, 1e-3, 0.5, iteration_rules(4))
    assert sc.after_success(0.1, 2) == pytest.approx(0.16)
    assert sc.after_success(0.1, 3) == pytest.approx(0.125)
    assert sc.after_success(0.1, 5) == pytest.approx(0.1)
    assert sc.after_success(0.1, 6) == pytest.approx(0.06)
    assert sc.after_success(0.4, 1) == 0.5  # capped
    assert sc.after_failure(0.1) == pytest.approx(0.05)
    assert sc.too_small(9e-4) and not sc.too_small(1e-3)
    with pytest.raises(ValueError, match="least <= initial <= most"):
        StepControl(1.0, 2.0)
    with pytest.raises(ValueError, match="cut"):
        StepControl(0.1, 0.01, cut=1.0)


def test_budget_terminal_event_and_resume() -> None:
    c = Circle()
    run = Run(c, StepControl(0.01, 1e-6, 0.01, ()), max_points=5)
    pts = run_all(run, start())
    assert len(pts) == 5 and run.stop == StopReason(Stop.MAX_POINTS, "5 points")
    # a terminal fold ends the curve at the fold
    run = Run(c, StepControl(0.05, 1e-6, 0.2), [fold_event(c, terminal=True)])
    pts = run_all(run, start())
    assert run.stop.message == f"fold at lam = {pts[-1].z[1]:.12g}"
    assert pts[-1].z[1] == pytest.approx(1.0, rel=1e-12)
    # resume: after a non-terminal event the step beyond it is dropped, the curve goes on from it
    kept, resumed = (Run(c, StepControl(0.3, 1e-6, 0.3, ()), [fold_event(c)], max_points=12, resume=r)
                     for r in (False, True))
    a, b = run_all(kept, start()), run_all(resumed, start())
    fa = next(i for i, p in enumerate(a) if math.isnan(p.values.get("fold", 0)))
    fb = next(i for i, p in enumerate(b) if math.isnan(p.values.get("fold", 0)))
    assert fa == fb and a[fa].z == pytest.approx(b[fb].z, abs=1e-14)
    assert b[fb + 1].s == pytest.approx(b[fb].s + 0.3, rel=1e-12)  # the step from the fold
    assert a[fb + 1].s > a[fb].s and a[fb + 1].s != pytest.approx(b[fb + 1].s)


def test_failures_cut_the_step_until_stuck_and_retries_keep_it() -> None:
    c = Circle(fail_below=0.5)
    run = Run(c, StepControl(0.1, 1e-4, 0.1, ()))
    pts = run_all(run, start())
    assert run.stop.kind is Stop.STEP_TOO_SMALL and c.stuck_calls == 1
    assert pts[-1].z[0] < 0.5 and run.stop.message == f"refused at x = {pts[-1].z[0]:.6g}"
    c = Circle(retries=3)
    run = Run(c, StepControl(0.1, 1e-4, 0.1, ()), max_points=3)
    pts = run_all(run, start())
    assert len(pts) == 3 and pts[1].s == pytest.approx(0.1)  # three retries, the same step after them


def test_a_required_event_that_cannot_be_located_stops_the_curve() -> None:
    c = Circle()
    lost = LevelEvent("x_zero", lambda p: p.z[0], lambda *a: None, crossing=Crossing.FALLING, required=True)
    run = Run(c, StepControl(0.2, 1e-6, 0.2, ()), [lost])
    pts = run_all(run, start())
    assert run.stop == StopReason(Stop.LOCATE_FAILED, "lost x_zero")
    assert pts[-1].z[0] > 0  # the step over it is not kept
    passed = Run(c, StepControl(0.2, 1e-6, 0.2, ()), [LevelEvent("x_zero", lambda p: p.z[0], lambda *a: None,
                                                                  crossing=Crossing.FALLING)], max_points=40)
    pts = run_all(passed, start())
    assert passed.stop.kind is Stop.MAX_POINTS and min(p.z[0] for p in pts) < 0


def test_an_interrupt_stops_between_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    c = Circle()
    run = Run(c, StepControl(0.1, 1e-6, 0.1, ()))
    gen = drive(run, start())
    first = next(gen)
    monkeypatch.setattr(interrupts, "check", lambda: (_ for _ in ()).throw(interrupts.Interrupted(2)))
    with pytest.raises(interrupts.Interrupted):
        next(gen)
    assert first.s == pytest.approx(0.1) and not run.stops


def test_a_system_ends_the_curve_before_a_step_or_after_its_events() -> None:
    """advance may return a stop (the prediction leaves the range: no step is taken), or a
    step with a stop: its events' points are kept, its own point is not."""
    c = Circle(lam_stop=0.5)
    run = Run(c, StepControl(0.1, 1e-6, 0.1, ()))
    pts = run_all(run, start())
    assert run.stop == StopReason(Stop.BOUND, "the prediction passes lam = 0.5")
    assert pts[-1].z[1] <= 0.5 < pts[-1].z[1] + 0.1 * pts[-1].t[1]
    c = Circle(x_end=0.3)
    x_event = LevelEvent("x_level", lambda p: p.z[0], c.locator(lambda p: p.z[0] - 0.3), level=0.3,
                         crossing=Crossing.FALLING)
    run = Run(c, StepControl(0.1, 1e-6, 0.1, ()), [x_event])
    pts = run_all(run, start())
    assert run.stop == StopReason(Stop.BOUND, "beyond x_end")
    assert pts[-1].z[0] == pytest.approx(0.3, abs=1e-12) and min(p.z[0] for p in pts) > 0.3 - 1e-12
