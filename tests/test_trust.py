"""Issue 8: a state reported as converged is an equilibrium (its own residual says so)."""

from __future__ import annotations

import numpy as np
import pytest

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import SolverOptions, Status
from valrod.studies.equilibria import solve  # Newton, then the twist path


def plain_residual(eq) -> float:
    """Scaled max-norm of the unbordered shooting residual, re-evaluated at eq."""
    ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration,
                     jacobian=False)
    assert ev.ok
    return sh.scaled_norm(ev.residual, eq.unknowns, eq.segments)


@pytest.mark.parametrize("st, phi, alpha", [(3.0, 1.5, 1.0), (1.015625, 10.0, 0.3125), (1.01, 10.0, 0.3)])
def test_found_false_convergence_is_not_reported_as_converged(st, phi, alpha):
    # Newton from the planar guess used to stop on r + mu w = 0 with r, mu of order 0.1
    eq = solve(st, phi, alpha)
    if eq.converged:
        assert plain_residual(eq) <= eq.options.tol
        assert abs(eq.unfolding) <= eq.options.tol
    else:
        assert eq.status is not Status.CONVERGED


@pytest.mark.parametrize("name", ["tol", "rtol"])
@pytest.mark.parametrize("value", [1.0, 0.5, 1e-3])
def test_tolerances_too_loose_for_an_equilibrium_are_bad_input(name, value):
    with pytest.raises(ValueError, match=name):
        SolverOptions(**{name: value})


def test_loose_integrator_tolerance_is_not_converged_below_its_symmetry_breaking():
    # rtol 1e-5 breaks the rotational symmetry of the discrete flow by ~1e-7 > tol 1e-10
    eq = solve(2.0, 1.0, options=SolverOptions(rtol=1e-5))
    if eq.converged:
        assert abs(eq.unfolding) <= eq.options.tol
        assert plain_residual(eq) <= eq.options.tol
    np.testing.assert_(eq.residual == eq.residual)
