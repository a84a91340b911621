"""Single-threaded BLAS/LAPACK while valrod solves (its matrices are at most ~830 square).

numpy and scipy ship OpenBLAS builds that start one thread per core. On matrices of the
size of valrod's bordered systems (13 unknowns per shooting segment) the threads buy
nothing, and on a loaded machine they cost a great deal: an idle OpenBLAS thread spins,
so each LU or SVD competes with the integrator and with the other processes for the
cores. The twist path at st = 1.1 took 29 s single-threaded and 453 s with two threads
on two shared cores (the same 766 points; ``lu_factor`` of a 190-square matrix 2.1 ms
instead of 0.34 ms, and the integrator slowed as much).

``single_threaded`` sets every loaded OpenBLAS to one thread for the duration of a call
and restores the previous count afterwards (re-entrant: nested calls cost nothing), so
a caller's own large numpy work is not affected outside valrod's solves. Libraries are
found in /proc/self/maps (Linux); elsewhere, or for another BLAS, it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

# (get, set) symbol names of the OpenBLAS builds: plain, numpy's 64-bit-integer
# scipy-openblas, scipy's 32-bit scipy-openblas
_SYMBOLS = (
    ("openblas_get_num_threads", "openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
)

_controls: dict[str, tuple[Any, Any]] = {}  # library path -> (get, set)
_scanned_with: tuple[bool, ...] | None = None
_depth = 0


def _scan() -> list[tuple[Any, Any]]:
    """The (get, set) functions of every loaded OpenBLAS (rescanned when numpy or
    scipy.linalg has been imported since the last scan)."""
    global _scanned_with
    key = ("numpy" in sys.modules, "scipy.linalg" in sys.modules)
    if key != _scanned_with:
        _scanned_with = key
        try:
            with open("/proc/self/maps") as fh:
                paths = {line.split()[-1] for line in fh if "openblas" in line.lower()}
        except OSError:
            paths = set()
        for path in sorted(paths):
            if path in _controls or not os.path.basename(path).lower().startswith("lib"):
                continue
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for get_name, set_name in _SYMBOLS:
                get_fn, set_fn = getattr(lib, get_name, None), getattr(lib, set_name, None)
                if get_fn is not None and set_fn is not None:
                    get_fn.restype = ctypes.c_int
                    get_fn.argtypes = []
                    set_fn.restype = None
                    set_fn.argtypes = [ctypes.c_int]
                    _controls[path] = (get_fn, set_fn)
                    break
    return list(_controls.values())


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with OpenBLAS on one thread (previous counts restored after)."""
    global _depth
    if _depth > 0:
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
        return
    saved: list[tuple[Any, int]] = []
    _depth += 1
    try:
        for get_fn, set_fn in _scan():
            n = int(get_fn())
            if n != 1:
                set_fn(1)
                saved.append((set_fn, n))
        yield
    finally:
        _depth -= 1
        for set_fn, n in saved:
            set_fn(n)


def single_threaded(fn: F) -> F:
    """Decorator form of ``single_threaded_blas``."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_threaded_blas():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
