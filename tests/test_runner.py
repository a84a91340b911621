"""valrod.studies.runner: calls added as others finish (``then``) run on the same workers, here,
in a local pool or on an executor; outcomes come back in call order; a worker that dies is
replaced; a stop signal stops the added calls too."""

from __future__ import annotations

import os
import signal
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from valrod import interrupts
from valrod.studies import runner


def cube(x: float, die_once: str = "") -> dict[str, Any]:
    """x**3; kills its own process once when ``die_once`` names a file that does not exist yet."""
    if die_once and not os.path.exists(die_once):
        Path(die_once).touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return {"cube": x**3, "pid": os.getpid()}


def chain(i: int, oc: runner.Outcome) -> list[runner.Call]:
    """Each cube of x < 30 adds the cube of 10 x + 1, 10 x + 2 (a tree three levels deep)."""
    x = round(oc.outputs["cube"] ** (1 / 3))
    return [(cube, {"x": 10 * x + k}) for k in (1, 2)] if x < 30 else []


def _expected() -> list[int]:
    xs, level = [1, 2], [1, 2]
    while level:
        level = [10 * x + k for x in level if x < 30 for k in (1, 2)]
        xs += level
    return xs


@pytest.mark.parametrize("where", ["here", "pool", "executor"])
def test_added_calls_run_and_come_back_in_call_order(where: str) -> None:
    seen: list[int] = []
    kw: dict[str, Any] = {"workers": 1} if where == "here" else {"workers": 2}
    with ThreadPoolExecutor(2) as ex:
        if where == "executor":
            kw = {"executor": ex}
        out = runner.run([(cube, {"x": 1}), (cube, {"x": 2})], then=chain,
                         done=lambda i, oc: seen.append(i), warm=False, **kw)
    xs = [round(oc.outputs["cube"] ** (1 / 3)) for oc in out]
    assert all(oc.ok for oc in out)
    assert sorted(xs) == sorted(_expected()) and len(xs) == 14
    assert sorted(seen) == list(range(14))
    # every added call comes after the call that added it
    for i, x in enumerate(xs):
        if x > 2:
            assert xs.index(x // 10) < i
    if where == "pool":
        assert len({oc.outputs["pid"] for oc in out} - {os.getpid()}) >= 1


def test_an_added_call_whose_worker_dies_runs_again(tmp_path: Path) -> None:
    marker = tmp_path / "died"

    def then(i: int, oc: runner.Outcome) -> list[runner.Call]:
        return [(cube, {"x": 5, "die_once": str(marker)})] if i == 0 else []

    out = runner.run([(cube, {"x": 1}), (cube, {"x": 2})], workers=2, then=then, warm=False)
    assert marker.exists()  # its first worker died
    assert [oc.outputs["cube"] for oc in out] == [1, 8, 125]


def test_a_stop_signal_stops_the_added_calls() -> None:
    calls = 0

    def then(i: int, oc: runner.Outcome) -> list[runner.Call]:
        nonlocal calls
        calls += 1
        if calls == 3:
            interrupts.request(signal.SIGTERM)  # as the handler does on a signal
        return [(cube, {"x": calls})]

    try:
        with pytest.raises(interrupts.Interrupted) as exc:
            runner.run([(cube, {"x": 0})], workers=1, then=then, warm=False)
    finally:
        interrupts.clear()
    assert exc.value.signum == signal.SIGTERM
    assert sorted(exc.value.partial) == [0, 1, 2]  # the call added after the signal never ran
    assert calls == 3
