"""The paper: its printed numbers and captions (``published``; re-exported here, so
``valrod.paper.TABLE2_ST``), its reproduction (``reproduce``: every figure and table,
``valrod reproduce``) and the report comparing the two (``report``).
"""

from valrod._lazy import lazy_submodules
from valrod.paper.published import *  # noqa: F403 - the paper's numbers
from valrod.paper.published import __all__  # noqa: F401

__getattr__ = lazy_submodules(__name__, ('published', 'report', 'reproduce'))
