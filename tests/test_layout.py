"""The package is laid out by concept (one module a concept, in subpackages); the modules'
earlier flat names (valrod.chart, valrod.shooting, ...) are gone with their alias table."""

from __future__ import annotations

import importlib
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

import valrod

PACKAGE = Path(valrod.__file__).resolve().parent
TOP_MODULES = {"__init__", "__main__", "_entry", "_lazy", "interrupts", "plots", "stability"}
SUBPACKAGES = ("analysis", "cli", "equilibrium", "geometry", "io", "kernels", "paper", "paths", "rod",
               "studies")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(PACKAGE.parent) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_top_level_holds_only_the_entry_points_and_subpackages() -> None:
    top = {p.stem for p in PACKAGE.glob("*.py")}
    assert top == TOP_MODULES
    dirs = {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert dirs == set(SUBPACKAGES)
    for d in dirs:
        assert (PACKAGE / d / "__init__.py").is_file()


# the modules' flat names before the package was laid out by concept
FLAT_NAMES = ("branch", "chart", "closed_form", "contact", "contact_state", "continuation",
              "controls", "equilibria", "files", "kinds", "loads", "locate", "model", "output",
              "past_contact", "planar", "point_contact", "problem", "report", "reproduce", "runner",
              "shooting", "solver", "sweeps", "tasks", "topology")


@pytest.mark.parametrize("old", FLAT_NAMES)
def test_an_earlier_flat_name_no_longer_imports(old: str) -> None:
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(f"valrod.{old}")
    with pytest.raises(AttributeError):
        getattr(valrod, old)
    assert not (PACKAGE / f"{old}.py").exists()


def test_one_module_by_either_import_route_in_a_fresh_process() -> None:
    """A module imported by ``from`` and by attribute, lazily: one module."""
    code = """
import json, importlib, pickle
import valrod
from valrod.equilibrium.shooting import evaluate
import valrod.equilibrium.shooting as new
import valrod.paths.continuation as cont
from valrod.paths import continuation
from valrod.studies import twist_path          # the loading processes, re-exported
out = {
    "same_from": evaluate is new.evaluate,
    "same_package": continuation is cont,
    "trace_lazy": valrod.paths.continuation.trace is cont.trace,
    "twist": twist_path.__module__,
    "table2": list(valrod.paper.TABLE2_ST)[:2],
    "pickled": pickle.loads(pickle.dumps(valrod.studies.tasks.get)).__module__,
}
print(json.dumps(out))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=_env())
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out == {"same_from": True, "same_package": True, "trace_lazy": True,
                   "twist": "valrod.studies.loading", "table2": [1.2, 2.0],
                   "pickled": "valrod.studies.tasks"}


@pytest.mark.parametrize("package", [p for p in SUBPACKAGES if p != "kernels"])
def test_a_subpackage_names_its_modules_lazily(package: str) -> None:
    pkg = importlib.import_module(f"valrod.{package}")
    modules = sorted(p.stem for p in (PACKAGE / package).glob("*.py") if p.stem != "__init__")
    for name in modules:
        assert getattr(pkg, name) is importlib.import_module(f"valrod.{package}.{name}")
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        pkg.nothing_here  # noqa: B018


def test_an_unknown_name_is_still_an_import_error() -> None:
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("valrod.no_such_module")
    with pytest.raises(AttributeError):
        valrod.no_such_module  # noqa: B018


def test_re_exported_namespaces_are_their_modules_public_names() -> None:
    from valrod import paper, studies
    from valrod.paper import published
    from valrod.studies import clamped, equilibria, loading

    reached = ("first_on_twist_path", "on_twist_path", "solve_all")  # equilibria on the twist path
    assert set(studies.__all__) == set(loading.__all__) | set(reached) | {"clamped_rod_path"}
    for name in loading.__all__:
        assert getattr(studies, name) is getattr(loading, name)
    for name in reached:
        assert getattr(studies, name) is getattr(equilibria, name)
    assert studies.clamped_rod_path is clamped.clamped_rod_path
    public = {n for n, v in vars(loading).items()
              if not n.startswith("_") and getattr(v, "__module__", None) == loading.__name__}
    assert public <= set(loading.__all__)  # nothing public of the module left out
    for name in published.__all__:
        assert getattr(paper, name) is getattr(published, name)


def test_a_moved_class_pickles_under_its_new_name() -> None:
    from valrod.paths.kinds import Special

    data = pickle.dumps(Special.FOLD)
    assert b"valrod.paths.kinds" in data
    assert pickle.loads(data) is Special.FOLD
