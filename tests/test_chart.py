"""The torque maximum continued in st (valrod.chart): against the torque maxima of twist
paths computed independently at each st."""

from __future__ import annotations

import numpy as np
import pytest

from valrod import chart, loads
from valrod.solver import SolverOptions
from valrod.studies import twist_path


def _path_maxima(st: float) -> list[float]:
    br = twist_path(st, both=False, direction=1, classify=False, topology=False)
    return sorted(p.Q for p in br.special_points if p.kind == "Q_max")


def test_torque_fold_is_the_located_maximum_of_the_path(twist2_forward) -> None:
    opts = SolverOptions()
    for sp in (p for p in twist2_forward.special_points if p.kind == "Q_max"):
        eq = twist2_forward.equilibrium(sp.index)
        fold, sigma = chart.torque_fold(2.0, eq, eq.phi + 0.01, opts)  # started off the maximum
        assert fold.converged and fold.residual <= 1e-10
        assert abs(loads.response(fold).dQ_dphi) <= 1e-9
        assert fold.Q == pytest.approx(sp.Q, rel=1e-10)


def test_branches_continued_in_st_land_on_the_maxima_of_other_paths(twist2_forward) -> None:
    opts = SolverOptions()
    targets = [2.5, 3.0]
    found: dict[float, list[float]] = {st: [] for st in targets}
    for sp in (p for p in twist2_forward.special_points if p.kind == "Q_max"):
        eq = twist2_forward.equilibrium(sp.index)
        first = chart._point(*chart.torque_fold(2.0, eq, eq.phi, opts))
        pts, stop = chart._follow(first, targets, 1, opts, 0.1, 1e-6, 2.0)
        assert stop == "", stop
        for p in pts:
            if p.st in found:
                assert p.converged and abs(p.sigma) <= 1e-9
                found[p.st].append(p.Q)
    for st in targets:  # each branch lands exactly on st and on a maximum of that st's path
        np.testing.assert_allclose(sorted(found[st]), _path_maxima(st), rtol=1e-9)
