"""Files: atomic writes and validated reads (``files``), tables, JSON and shape files
(``output``), numbers as written on a command line (``numbers``).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('files', 'numbers', 'output'))
