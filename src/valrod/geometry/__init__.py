"""The rod's shape in space: link, twist and writhe (``topology``), the distance of the
rod to itself and its first contact (``contact``), equilibria with a point of self-contact
(``point_contact``) and paths continued past first contact (``past_contact``).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('contact', 'past_contact', 'point_contact', 'topology'))
