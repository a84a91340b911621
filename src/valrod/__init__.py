"""valrod: equilibria of the variable-arc-length (VAL) elastica, a Kirchhoff rod clamped
at one end and sliding through a twisting sleeve at the other.

Heavy modules (numba kernels, scipy) load on first use, so ``import valrod`` is fast.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import _numba_cache

__version__ = "0.1.0"

# before numba is imported: a writable cache directory for the compiled kernels
_numba_cache.configure()

_LAZY = {
    "solve": "valrod.solver",
    "Equilibrium": "valrod.solver",
    "SolverOptions": "valrod.solver",
    "Status": "valrod.solver",
    "Shape": "valrod.solver",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'valrod' has no attribute {name!r}")
