"""valrod: equilibria of the variable-arc-length (VAL) elastica, a Kirchhoff rod clamped
at one end and sliding through a twisting sleeve at the other.

Heavy modules (numba kernels, scipy) load on first use, so ``import valrod`` is fast:
``valrod.solve``, ``valrod.sweep`` and the public submodules (``valrod.studies``,
``valrod.continuation``, ``valrod.plots``, ...) are imported when first named, after a plain
``import valrod``.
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
    "sweep": "valrod.sweeps",  # the callable valrod.sweeps.sweep_entry: valrod.sweep(...), .load(DIR)
}
_ATTRIBUTE = {"sweep": "sweep_entry"}  # a lazy name bound to another attribute of its module

# the public submodules, imported on first attribute access (valrod.studies.twist_path(...))
_SUBMODULES = ("branch", "chart", "cli", "closed_form", "continuation", "equilibria", "files", "interrupts",
              "loads", "model", "output", "plots", "reproduce", "runner", "shooting", "solver", "stability",
              "studies", "sweeps", "tasks", "topology")

__all__ = ["__version__", *_LAZY]  # the submodules stay out: ``import *`` loads nothing heavy


def __getattr__(name: str) -> Any:
    """``valrod.solve`` etc. and ``valrod.<submodule>``, imported on first use."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), _ATTRIBUTE.get(name, name))
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'valrod' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES))
