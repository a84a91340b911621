"""valrod: equilibria of the variable-arc-length (VAL) elastica, a Kirchhoff rod clamped
at one end and sliding through a twisting sleeve at the other.

Heavy modules (numba kernels, scipy) load on first use, so ``import valrod`` is fast:
``valrod.solve``, ``valrod.sweep`` and the public submodules (``valrod.studies``,
``valrod.paths.continuation``, ``valrod.plots``, ...) are imported when first named, after a plain
``import valrod``.

The package, by concept (docs/model.md, "The package"):

- ``rod``: the equations, the closed forms, the problems posed on the rod;
- ``equilibrium``: shooting, the bordered Newton, the loads of a state;
- ``paths``: continuation, its events and kinds, the root finder, the branch;
- ``stability``: the direct test; ``geometry``: link, twist, writhe, self-contact;
- ``studies``: the loading processes, solve with its twist-path fallback, imposed loads,
  the critical curves, sweeps;
- ``paper``: the paper's numbers, its reproduction and report; ``io``: files and tables;
- ``plots``, ``cli``; ``kernels``: the compiled code (private).
"""

from __future__ import annotations

import importlib
from typing import Any

from valrod.kernels import numba_cache as _numba_cache

__version__ = "0.1.0"

# before numba is imported: a writable cache directory for the compiled kernels
_numba_cache.configure()

_LAZY = {
    "solve": "valrod.studies.equilibria",  # Newton, then the twist path if Newton fails
    "Equilibrium": "valrod.equilibrium.solver",
    "SolverOptions": "valrod.equilibrium.solver",
    "Status": "valrod.equilibrium.solver",
    "Shape": "valrod.equilibrium.solver",
    "stability_of": "valrod.stability",
    "sweep": "valrod.studies.sweeps",  # the callable sweeps.sweep_entry: valrod.sweep(...), .load(DIR)
    # any rod (docs/problems.md): the rod, its ends, the problem
    "Rod": "valrod.rod.model",
    "Section": "valrod.rod.model",
    "Clamp": "valrod.rod.model",
    "Sleeve": "valrod.rod.model",
    "Pin": "valrod.rod.model",
    "Free": "valrod.rod.model",
    "Problem": "valrod.rod.model",
    "read_problem": "valrod.rod.problem_file",
    "solve_problem": "valrod.studies.rod_study",  # rod_study.solve: (state, stability)
    "follow": "valrod.studies.rod_study",
}
# a lazy name bound to another attribute of its module
_ATTRIBUTE = {"sweep": "sweep_entry", "Problem": "RodProblem", "solve_problem": "solve"}

# the public submodules and subpackages, imported on first attribute access
# (valrod.studies.twist_path(...))
_SUBMODULES = ("analysis", "cli", "equilibrium", "geometry", "interrupts", "io", "paper", "paths", "plots",
               "rod", "stability", "studies")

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
