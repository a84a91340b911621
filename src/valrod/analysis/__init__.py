"""Analysis of a state of any rod problem: its stability (``rod_stability``)."""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('rod_stability',))
