"""Equilibria of a problem at given controls: the multiple-shooting residual and Jacobian
(``shooting``), the bordered Newton and the equilibrium it returns (``solver``; ``valrod.solve``),
its planar start (``planar``), the loads and their controls (``loads``: energy, pull, torque
or pull imposed) and all equilibria at one point (``equilibria``).
"""

from valrod._lazy import lazy_submodules

__getattr__ = lazy_submodules(__name__, ('equilibria', 'loads', 'planar', 'shooting', 'solver'))
