"""The compiled kernels as the rest of valrod calls them, and their status codes.

``integrate`` and ``sample`` (``integrate``), ``conjugate_sweep`` (``stability``)
and ``writhe_sum`` (``topology``) take the arguments and return the results
documented there. The first call picks the implementation once per process
(``valrod.kernels.aot.load``): the ahead-of-time compiled module when there is one or it can be
built (numba is then never imported), else numba's JIT of the same functions.
``backend()`` says which. Importing this module imports neither.

The compiled module takes exact types: float64 arrays of the documented dimensions (any
strides), floats and ints; the wrappers here convert the inputs (no copy when they are
float64 already) and refuse an output buffer the kernel could not write into in place.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from valrod.kernels import aot as _aot
from valrod.kernels.defs import (  # noqa: F401 - the one place callers import these from
    MAX_CONJUGATE,
    NFIELD,
    STATUS_BAD_INPUT,
    STATUS_BAD_STEP,
    STATUS_MESSAGES,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_STEP_TOO_SMALL,
    STATUS_TOO_MANY_STEPS,
    N,
    status_message,
)


class IntegrationError(RuntimeError):
    """An integration of the rod equations failed; ``status`` is the kernel status."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class _Kernels:
    name: str  # "aot" or "jit"
    integrate: Callable[..., Any]
    sample: Callable[..., Any]
    conjugate_sweep: Callable[..., Any]
    writhe_sum: Callable[..., Any]


_chosen: list[_Kernels] = []


def _array(a: Any, ndim: int, what: str) -> np.ndarray:
    """a as a float64 array of ndim dimensions (no copy if it is one already)."""
    out = np.asarray(a, dtype=np.float64)
    if out.ndim != ndim:
        raise ValueError(f"{what} must have {ndim} dimension(s), not {out.ndim}")
    return out


def _buffer(a: Any, what: str) -> np.ndarray:
    """An output vector the kernel writes into: it must be a writeable float64 vector."""
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1
            and a.flags.writeable):
        raise TypeError(f"{what} must be a writeable float64 vector (the kernel fills it)")
    return a


def _native_kernels(module: Any) -> _Kernels:
    """The compiled module's entry points behind exact-type conversions."""

    def integrate(z0: Any, s0: float, s1: float, st: float, alpha: float, ncol: int,
                  rtol: float, atol: float, grid: Any, ngrid: int, max_steps: int,
                  stcol: int = -1) -> Any:
        return module.integrate(_array(z0, 1, "z0"), float(s0), float(s1), float(st),
                                float(alpha), int(ncol), float(rtol), float(atol),
                                _buffer(grid, "grid"), int(ngrid), int(max_steps), int(stcol))

    def sample(y0: Any, s_out: Any, st: float, alpha: float, rtol: float, atol: float,
               max_steps: int) -> Any:
        return module.sample(_array(y0, 1, "y0"), _array(s_out, 1, "s_out"), float(st),
                             float(alpha), float(rtol), float(atol), int(max_steps))

    def conjugate_sweep(starts: Any, nodes: Any, st: float, alpha: float, fields0: Any,
                        hscale: float, rtol: float, atol: float, hmax: float, max_steps: int,
                        trace_s: Any, trace_delta: Any, conj: Any) -> Any:
        return module.conjugate_sweep(
            _array(starts, 2, "starts"), _array(nodes, 1, "nodes"), float(st), float(alpha),
            _array(fields0, 2, "fields0"), float(hscale), float(rtol), float(atol), float(hmax),
            int(max_steps), _buffer(trace_s, "trace_s"), _buffer(trace_delta, "trace_delta"),
            _buffer(conj, "conj"))

    def writhe_sum(P: Any, e: Any, closure: int) -> Any:
        return module.writhe_sum(_array(P, 2, "P"), _array(e, 1, "e"), int(closure))

    return _Kernels("aot", integrate, sample, conjugate_sweep, writhe_sum)


def _jit_kernels() -> _Kernels:
    from valrod.kernels import integrate, stability, topology

    return _Kernels("jit", integrate.integrate, integrate.sample, stability.conjugate_sweep,
                    topology.writhe_sum)


def _kernels() -> _Kernels:
    if not _chosen:
        module = _aot.load()
        _chosen.append(_jit_kernels() if module is None else _native_kernels(module))
    return _chosen[0]


def backend() -> str:
    """Which kernels this process runs: "aot" (the compiled module) or "jit" (numba)."""
    return _kernels().name


def integrate(z0: Any, s0: float, s1: float, st: float, alpha: float, ncol: int, rtol: float,
              atol: float, grid: Any, ngrid: int, max_steps: int,
              stcol: int = -1) -> tuple[np.ndarray, int, int, int]:
    """``integrate.integrate``: (z1, grid nodes, rhs evaluations, status)."""
    return _kernels().integrate(z0, s0, s1, st, alpha, ncol, rtol, atol, grid, ngrid,  # type: ignore[no-any-return]
                                max_steps, stcol)


def sample(y0: Any, s_out: Any, st: float, alpha: float, rtol: float, atol: float,
           max_steps: int) -> tuple[np.ndarray, int]:
    """``integrate.sample``: (states (len(s_out), 13), status)."""
    return _kernels().sample(y0, s_out, st, alpha, rtol, atol, max_steps)  # type: ignore[no-any-return]


def conjugate_sweep(starts: Any, nodes: Any, st: float, alpha: float, fields0: Any, hscale: float,
                    rtol: float, atol: float, hmax: float, max_steps: int, trace_s: Any,
                    trace_delta: Any, conj: Any) -> tuple[int, int, np.ndarray, np.ndarray, int, int]:
    """``stability.conjugate_sweep``: (sign changes, trace length, final 6x6 matrix,
    final state, rhs evaluations, status)."""
    return _kernels().conjugate_sweep(starts, nodes, st, alpha, fields0, hscale, rtol,  # type: ignore[no-any-return]
                                      atol, hmax, max_steps, trace_s, trace_delta, conj)


def writhe_sum(P: Any, e: Any, closure: int) -> tuple[float, float]:
    """``topology.writhe_sum``: (writhe of the polygon P, largest |Omega| of a pair)."""
    return _kernels().writhe_sum(P, e, closure)  # type: ignore[no-any-return]
