"""The rod: the Kirchhoff equations and their invariants (``equations``), the closed forms
they are tested against (``closed_form``), and the boundary-value problems posed on the rod,
as values (``problem``: the VAL elastica, the fixed-length clamped rod); and any rod with its
two ends (``model``), as numbers for the shooting (``layout``), its symmetries about its axis
(``symmetry``), written in a problem file (``problem_file``).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('closed_form', 'equations', 'layout', 'model', 'planar', 'problem',
                                         'problem_file', 'symmetry'))
