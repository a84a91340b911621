"""Studies: the paper's loading processes (``loading``: the twist path, the slackening path,
the critical values over st; re-exported here, so ``valrod.studies.twist_path``), the
critical curves and stability chart (``chart``), parameter sweeps (``sweeps``, on tasks
``tasks`` run by ``runner``, in processes or on a Dask cluster).
"""

from valrod._lazy import lazy_submodules
from valrod.studies.loading import *  # noqa: F403 - the public study functions
from valrod.studies.loading import __all__  # noqa: F401

__getattr__ = lazy_submodules(__name__, ('chart', 'loading', 'runner', 'sweeps', 'tasks'))
