"""Shared fixtures: solved equilibria reused across tests (solving is the slow part)."""

from __future__ import annotations

from valrod._entry import pin_blas_threads
from valrod.kernels import blas as _blas

# BLAS on one thread before numpy loads, as the ``valrod`` command runs (valrod._entry), so
# that the tests check what the command computes (a threaded BLAS changes round-off only:
# tests/test_critical_range.py runs the st = 1.05 path, the most sensitive, with two threads)
if pin_blas_threads():
    _blas.pinned_to_one_thread()

import numpy as np  # noqa: E402
import pytest

from valrod.equilibrium.solver import Equilibrium
from valrod.paths.branch import Branch
from valrod.studies import twist_path
from valrod.studies.equilibria import solve  # Newton, then the twist path


def pytest_configure(config: pytest.Config) -> None:
    """Build (on a fresh checkout) or load the kernels once, here, before any test or test
    worker runs: a test that runs the command then never meets the first-compile note,
    whichever of the two workers (pytest-xdist) starts first."""
    if hasattr(config, "workerinput"):  # a worker: the controller has done it
        return
    from valrod.studies.runner import warm_up

    warm_up()


@pytest.fixture(scope="session")
def spatial_equilibria() -> dict[tuple[float, float], Equilibrium]:
    """Twisted (non-planar) equilibria reached by small steps in phi from the planar shape."""
    out: dict[tuple[float, float], Equilibrium] = {}
    # st = 5 > 3 folds back in phi just below phi = 0.9 (paper Fig. 4b)
    paths = {1.2: np.linspace(0.5, 3.0, 6), 2.0: np.linspace(0.5, 3.0, 6), 5.0: np.linspace(0.2, 0.8, 4)}
    for st, phis in paths.items():
        eq = solve(st, 0.0)
        for phi in phis:
            eq = solve(st, float(phi), guess=eq)
            assert eq.converged, eq.message
            out[(st, round(float(phi), 6))] = eq
    return out


@pytest.fixture(scope="session")
def twist2_full() -> Branch:
    """The whole st = 2 twist path (both directions from phi = 0, classified); tests must
    not modify it."""
    return twist_path(2.0)


@pytest.fixture(scope="session")
def twist2_forward() -> Branch:
    """The st = 2 twist path from phi = 0 towards phi > 0 (the paper's O-A-B-C-D),
    unclassified; tests must not modify it."""
    return twist_path(2.0, both=False, direction=1, classify=False)
