"""Studies: the paper's loading processes (``loading``: the twist path, the slackening path,
the critical values over st; re-exported here, so ``valrod.studies.twist_path``), the
equilibria at a point reached along the twist path (``equilibria``: ``valrod.solve``,
``on_twist_path``, ``solve_all``, also re-exported), the equilibria at an imposed torque or
pull (``controls``), the critical curves and stability chart (``chart``), parameter sweeps
(``sweeps``, on tasks ``tasks`` run by ``runner``, in processes or on a Dask cluster); and any
rod problem's solve and paths (``rod_study``).
"""

from valrod._lazy import lazy_submodules
from valrod.studies.clamped import clamped_rod_path
from valrod.studies.equilibria import first_on_twist_path, on_twist_path, solve_all
from valrod.studies.loading import *  # noqa: F403 - the public study functions
from valrod.studies.loading import __all__ as _loading_all

__all__ = [*_loading_all, "clamped_rod_path", "first_on_twist_path", "on_twist_path", "solve_all"]

__getattr__ = lazy_submodules(__name__, ('chart', 'clamped', 'controls', 'equilibria', 'loading', 'rod_rows',
                                         'rod_study', 'runner', 'sweeps', 'tasks'))
