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

The modules' earlier flat names (``valrod.chart``, ``valrod.shooting``, ...) still import:
each is the moved module itself, not a copy (``_MOVED``).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import ModuleType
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
}
_ATTRIBUTE = {"sweep": "sweep_entry"}  # a lazy name bound to another attribute of its module

# the public submodules and subpackages, imported on first attribute access
# (valrod.studies.twist_path(...))
_SUBMODULES = ("cli", "equilibrium", "geometry", "interrupts", "io", "paper", "paths", "plots", "rod",
               "stability", "studies")

# the modules' flat names before the package was laid out by concept -> where they are now
_MOVED = {
    "model": "valrod.rod.equations", "closed_form": "valrod.rod.closed_form", "problem": "valrod.rod.problem",
    "shooting": "valrod.equilibrium.shooting", "solver": "valrod.equilibrium.solver",
    "loads": "valrod.equilibrium.loads", "equilibria": "valrod.studies.equilibria",
    "controls": "valrod.studies.controls", "planar": "valrod.rod.planar",
    "continuation": "valrod.paths.continuation", "kinds": "valrod.paths.kinds",
    "locate": "valrod.paths.locate",
    "branch": "valrod.paths.branch",
    "topology": "valrod.geometry.topology", "contact": "valrod.geometry.contact",
    "point_contact": "valrod.geometry.point_contact", "contact_state": "valrod.equilibrium.contact_state",
    "past_contact": "valrod.geometry.past_contact",
    "chart": "valrod.studies.chart", "sweeps": "valrod.studies.sweeps", "tasks": "valrod.studies.tasks",
    "runner": "valrod.studies.runner",
    "reproduce": "valrod.paper.reproduce", "report": "valrod.paper.report",
    "files": "valrod.io.files", "output": "valrod.io.output",
}


class _MovedModule(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``import valrod.chart`` (an earlier flat name) gives the module where it is now.

    The import system binds the moved module under the old name too (sys.modules, the
    package attribute), so old and new names are one module: patching either patches both.
    """

    def find_spec(self, fullname: str, path: Any = None, target: Any = None
                  ) -> importlib.machinery.ModuleSpec | None:
        package, _, name = fullname.rpartition(".")
        if package != __name__ or name not in _MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(_MOVED[spec.name.rpartition(".")[2]])
        spec.loader_state = module.__spec__  # the import system sets __spec__ to this one next
        return module

    def exec_module(self, module: ModuleType) -> None:
        spec = module.__spec__
        if spec is not None and isinstance(spec.loader_state, importlib.machinery.ModuleSpec):
            module.__spec__ = spec.loader_state  # its own again


if not any(isinstance(f, _MovedModule) for f in sys.meta_path):
    sys.meta_path.append(_MovedModule())

__all__ = ["__version__", *_LAZY]  # the submodules stay out: ``import *`` loads nothing heavy


def __getattr__(name: str) -> Any:
    """``valrod.solve`` etc. and ``valrod.<submodule>``, imported on first use."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), _ATTRIBUTE.get(name, name))
    if name in _SUBMODULES or name in _MOVED:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'valrod' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES) | set(_MOVED))
