"""Paths of equilibria: the one continuation driver every curve runs on (``engine``),
pseudo-arclength continuation of equilibria on it with its events (``continuation``),
the kinds of special points and of stops (``kinds``), the root finder that locates them
(``locate``) and the branch, the column store a path is returned and saved as (``branch``).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('branch', 'continuation', 'engine', 'kinds', 'locate', 'rod_path'))
