"""The rod: the Kirchhoff equations and their invariants (``equations``), the closed forms
they are tested against (``closed_form``), and the boundary-value problems posed on the rod,
as values (``problem``: the VAL elastica, the fixed-length clamped rod).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('closed_form', 'equations', 'planar', 'problem'))
