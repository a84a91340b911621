"""Single-threaded BLAS/LAPACK while valrod solves (its matrices are at most ~830 square).

numpy and scipy ship OpenBLAS builds that start one thread per core. On matrices of the
size of valrod's bordered systems (13 unknowns per shooting segment) the threads buy
nothing, and on a loaded machine they cost a great deal: an idle OpenBLAS thread spins,
so each LU or SVD competes with the integrator and with the other processes for the
cores. The twist path at st = 1.1 took 29 s single-threaded and 453 s with two threads
on two shared cores (the same 766 points; ``lu_factor`` of a 190-square matrix 2.1 ms
instead of 0.34 ms, and the integrator slowed as much).

``single_threaded`` limits every loaded BLAS to one thread for the duration of a call
(threadpoolctl, about 10 us a call) and restores the previous counts afterwards
(re-entrant: nested calls cost nothing), so a caller's own large numpy work is not
affected outside valrod's solves. In the ``valrod`` command's own process the counts are
set to 1 before numpy loads (``valrod._entry``), and ``single_threaded`` then does nothing.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_state: dict[str, Any] = {"controller": None, "scanned_with": None, "depth": 0, "pinned": False}


def pinned_to_one_thread() -> None:
    """Record that the BLAS thread counts were set to 1 before numpy loaded
    (``valrod._entry``): from then on ``single_threaded_blas`` has nothing to do."""
    _state["pinned"] = True


def _controller() -> Any:
    """threadpoolctl's view of the loaded BLAS libraries, rebuilt when numpy or
    scipy.linalg (each with its own OpenBLAS) has been imported since."""
    key = ("numpy" in sys.modules, "scipy.linalg" in sys.modules)
    if key != _state["scanned_with"]:
        from threadpoolctl import ThreadpoolController

        _state["controller"], _state["scanned_with"] = ThreadpoolController(), key
    return _state["controller"]


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with BLAS on one thread (previous counts restored after)."""
    if _state["pinned"] or _state["depth"] > 0:
        _state["depth"] += 1
        try:
            yield
        finally:
            _state["depth"] -= 1
        return
    _state["depth"] += 1
    try:
        with _controller().limit(limits=1, user_api="blas"):
            yield
    finally:
        _state["depth"] -= 1


def single_threaded(fn: F) -> F:
    """Decorator form of ``single_threaded_blas``."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_threaded_blas():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
