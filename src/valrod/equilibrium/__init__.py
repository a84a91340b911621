"""Equilibria of a problem at given controls: the multiple-shooting residual and Jacobian
(``shooting``), the bordered Newton and the equilibrium it returns (``solver``), the loads
of a state (``loads``: energy, pull, load response), the load rows of a bordered Newton
(``rows``) and the states with one point of self-contact (``contact_state``).
``valrod.solve`` (Newton, then the twist path) and imposed loads are studies
(``valrod.studies.equilibria``, ``valrod.studies.controls``).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('contact_state', 'loads', 'rod3d', 'rod_state', 'rows', 'shooting',
                                         'solver'))
