"""locate.illinois, the root finder of every special point, event and switch."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from valrod.paths.locate import illinois


def _plain(f):
    """A trial function that checks the payloads it is given bracket the trial."""
    def trial(x, lo, hi):
        if lo is not None:
            assert lo <= x
        if hi is not None:
            assert x <= hi
        return f(x), x
    return trial


@settings(max_examples=200, deadline=None)
@given(root=st.floats(-5.0, 5.0), steep=st.floats(0.05, 5.0), left=st.floats(0.01, 4.0),
       right=st.floats(0.01, 4.0), kind=st.sampled_from(["tanh", "cubic", "exp"]))
def test_illinois_finds_the_zero_of_smooth_monotone_functions(root, steep, left, right, kind) -> None:
    # the values at the ends differ by up to e^20 (the halvings of Illinois take ~30 trials
    # to undo that; the quantities of a path step differ by far less)
    f = {"tanh": lambda x: math.tanh(steep * (x - root)),
         "cubic": lambda x: (x - root) ** 3 + steep * (x - root),
         "exp": lambda x: math.expm1(steep * (x - root))}[kind]
    a, b = root - left, root + right
    r = illinois(_plain(f), a, f(a), b, f(b), xtol=1e-12, gtol=1e-13, pa=a, pb=b)
    assert r.converged
    assert abs(r.x - root) <= 1e-9 * (1.0 + abs(root)) or abs(f(r.x)) <= 1e-12
    assert r.lo <= root + 1e-12 and root - 1e-12 <= r.hi  # the root stays bracketed
    assert r.payload == r.x
    assert r.trials <= 45  # plain regula falsi takes hundreds on the steep exponentials


def test_illinois_is_superlinear_on_a_smooth_function() -> None:
    # plain regula falsi on a convex function keeps one end and converges linearly; the
    # Illinois weighting halves that end's value, so a few trials do
    f = lambda x: math.exp(x) - 2.0  # noqa: E731
    r = illinois(_plain(f), 0.0, f(0.0), 3.0, f(3.0), xtol=1e-14, gtol=1e-15)
    assert r.converged and abs(r.x - math.log(2.0)) < 1e-13
    assert r.trials <= 12


def test_a_trial_that_fails_stops_the_search_unconverged_or_retries_the_midpoint() -> None:
    calls: list[float] = []

    def failing(x, lo, hi):  # x^2 - 0.09, which cannot be evaluated below x = 0.1
        calls.append(x)
        return None if x < 0.1 else (x * x - 0.09, x)

    # the first secant trial is 0.09, which fails
    r = illinois(failing, 0.0, -0.09, 1.0, 0.91, xtol=1e-12, retry_midpoint=False)
    assert not r.converged and r.payload is None and calls == [pytest.approx(0.09)]
    calls.clear()
    r = illinois(failing, 0.0, -0.09, 1.0, 0.91, xtol=1e-12)
    assert calls[:2] == [pytest.approx(0.09), 0.5]
    assert r.converged and r.x == pytest.approx(0.3, abs=1e-11)


def test_not_a_bracket_is_refused() -> None:
    with pytest.raises(ValueError, match="not a bracket"):
        illinois(_plain(lambda x: x), 1.0, 1.0, 2.0, 2.0, xtol=1e-9)


def test_an_end_at_the_zero_is_returned_with_its_payload() -> None:
    r = illinois(lambda x, lo, hi: (-x, x), 0.0, 0.0, 1.0, -1.0, xtol=1e-12)
    assert r.converged and r.x == 0.0 and r.payload is None and r.trials == 0
    r = illinois(lambda x, lo, hi: (-x, x), 1.0, -1.0, 0.0, 0.0, xtol=1e-12, pb="zero")
    assert r.converged and r.x == 0.0 and r.payload == "zero"


def test_an_unconverged_search_keeps_its_bracket_and_last_trial() -> None:
    f = lambda x: math.tanh(3.0 * (x - 0.4))  # noqa: E731
    r = illinois(_plain(f), 0.0, f(0.0), 1.0, f(1.0), xtol=1e-15, max_iter=3)
    assert not r.converged and r.trials == 3
    assert 0.0 <= r.lo <= 0.4 <= r.hi <= 1.0 and r.lo <= r.x <= r.hi
    assert r.payload == r.x
