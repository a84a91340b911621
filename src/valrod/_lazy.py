"""Lazy submodules: a package's ``__getattr__`` that imports its modules when first named."""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


def lazy_submodules(package: str, names: tuple[str, ...]) -> Any:
    """A subpackage's ``__getattr__``: its modules imported when first named
    (``valrod.paths.continuation`` after a plain ``import valrod``)."""

    def __getattr__(name: str) -> ModuleType:
        if name in names:
            return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
