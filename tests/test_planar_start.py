"""The scipy-free planar start of solve (valrod.rod.planar) is the closed form of closed_form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import planar_guess
from valrod.rod import closed_form as cf
from valrod.rod import planar as _planar


@pytest.mark.parametrize("m", [0.0, 1e-12, 0.1, 0.5, 0.826, 0.9, 0.999])
def test_agm_elliptic_integrals_match_scipy(m):
    K, E = _planar.ellipk_ellipe(m)
    assert abs(K / special.ellipk(m) - 1) < 1e-15  # a few ulp
    assert abs(E / special.ellipe(m) - 1) < 1e-15


@pytest.mark.parametrize("st", [1.0, 1.0001, 1.2, 2.0, 3.0, 10.0, 1e3, 1e4])
def test_planar_parameter_and_clamp_values_match_closed_form(st):
    # the root is ill-conditioned as st -> 1 (m ~ 0): 4e-13 relative at st = 1.0001 in both
    m = _planar.planar_parameter(st)
    assert math.isclose(m, cf.planar_parameter(st), rel_tol=1e-11, abs_tol=1e-300)
    T, M3 = _planar.planar_clamp(st)
    assert math.isclose(T, cf.planar_axial_force(st), rel_tol=1e-14)
    assert math.isclose(M3, cf.planar_clamp_moment(st), rel_tol=1e-11, abs_tol=1e-300)


@pytest.mark.parametrize("st, segments", [(1.2, 1), (2.0, 3), (5.0, 4), (10.0, 8)])
def test_planar_guess_is_the_closed_form_shape_at_the_nodes(st, segments):
    nodes = sh.uniform_nodes(segments)
    exact = sh.pack(cf.planar_state(st, nodes[:-1]))
    np.testing.assert_allclose(planar_guess(st, segments), exact, rtol=0, atol=1e-8)


def test_elliptic_parameter_out_of_range_is_refused():
    with pytest.raises(ValueError):
        _planar.ellipk_ellipe(1.0)
