"""Issue 8, item 2: critical values over the whole range of st and alpha, from paths that
end by their physics (point D), checked against the planar-loop closed form and against
themselves under tightened tolerances.

T_max is the tension of the planar clamped loop at phi = 2 pi (closed form, independent of
the solver). Q_cr and the phi-folds have no closed form: they must not move when the
Newton, integrator and location tolerances are tightened by two orders.
"""

from __future__ import annotations

import math

import pytest

from valrod.equilibrium.solver import SolverOptions
from valrod.paths.continuation import ContinuationOptions
from valrod.rod import closed_form as cf
from valrod.studies import critical_values, paper_direction, twist_path

TIGHT = ContinuationOptions(solver=SolverOptions(tol=1e-12, rtol=1e-12), locate_tol=1e-12)


def _critical(st: float, alpha: float = 1.0, options: ContinuationOptions | None = None) -> dict:
    # as the critical command runs it: no direct stability test, no topology columns (the
    # writhe of a tight loop takes up to 0.16 s a row)
    br = twist_path(st, alpha, both=False, direction=paper_direction(st), options=options,
                    classify=False, topology=False)
    c = critical_values(br)
    assert c["complete"], c["reason"]
    return c


def _check_against_closed_form(c: dict) -> None:
    loop = cf.planar_loop_axial_force(c["st"])
    assert abs(c["T_max"] / loop - 1.0) < 1e-8
    # the loop (mod 4 pi on the path); T is flat there (dT/dphi = 0): at st = 1.1,
    # d2T/dphi2 = -3.6e4, so 3e-7 in phi moves T by 1.6e-9 = 1e-12 relative, its round-off,
    # and no computation can place the maximum closer than that (the compiled kernels, 4e-16
    # from the JIT, put it 2.0e-7 from 2 pi; the JIT 1e-9)
    assert abs(abs(c["phi_at_T_max"]) - 2.0 * math.pi) < 1e-6
    assert c["Q_cr_status"] == "converged"
    assert len(c["phi_folds"]) == 2 and all(f["status"] == "converged" for f in c["phi_folds"])
    # the two folds are mirror images (Q -> -Q, T unchanged)
    a, b = c["phi_folds"]
    assert abs(a["Q"] + b["Q"]) < 1e-7 * (1.0 + abs(a["Q"]))
    assert abs(a["T"] - b["T"]) < 1e-7 * (1.0 + abs(a["T"]))


def _check_converged(c: dict, tight: dict) -> None:
    assert abs(c["Q_cr"] - tight["Q_cr"]) <= 1e-7 * abs(tight["Q_cr"])
    assert abs(c["phi_at_Q_cr"] - tight["phi_at_Q_cr"]) <= 1e-7 * (1.0 + abs(tight["phi_at_Q_cr"]))
    assert len(c["phi_folds"]) == len(tight["phi_folds"]) == 2
    for f, g in zip(c["phi_folds"], tight["phi_folds"], strict=True):
        assert abs(f["phi"] - g["phi"]) <= 1e-7 * (1.0 + abs(g["phi"]))
        assert abs(f["Q"] - g["Q"]) <= 1e-7 * (1.0 + abs(g["Q"]))
    assert abs(tight["T_max"] / cf.planar_loop_axial_force(tight["st"]) - 1.0) < 1e-8


def test_tight_loop_at_st_1p2_reaches_the_planar_loop_tension() -> None:
    """Fast representative: at st = 1.2 the fold A lies near phi = 27, the loop at 2 pi has
    T = 400 (the path used to stop at T = 247); Q_cr ~ 4 / (st - 1) at T ~ 8 / (st - 1)^2."""
    c = _critical(1.2)
    _check_against_closed_form(c)
    assert c["phi_at_Q_cr"] > 8 * math.pi
    assert abs(c["Q_cr"] * 0.2 / 4.0 - 1.0) < 1e-3
    assert abs(c["T_at_Q_cr"] * 0.04 / 8.0 - 1.0) < 3e-3


# st = 1.15 and 1.05 (T_max = 711, 6400) used to stop (step_too_small) where the turn-angle
# test rejected every step over tangent noise along the loop's slide mode; they complete
# since the turn is measured without it. At 1.05 the path then passed its loop, turned back
# on itself and stopped at its start O, taken for D (5 phi-folds): now that is a
# ``retraced`` stop, and the values come from the half O-B and the symmetry about B
# (tests/test_retrace.py checks that completion against a whole path).
@pytest.mark.slow
@pytest.mark.parametrize("st", [1.05, 1.1, 1.15, 50.0, 100.0])
def test_critical_values_over_the_range_of_st(st: float) -> None:
    c = _critical(st)
    _check_against_closed_form(c)
    if st >= 1.2:
        # tol = 1e-12 is below the residual's round-off under T ~ 1000 (st <= 1.15): the
        # tight path stops there, so the tightened-tolerance check runs where it can
        _check_converged(c, _critical(st, options=TIGHT))


@pytest.mark.slow
def test_tight_tolerances_do_not_move_the_critical_values_at_st_1p2() -> None:
    _check_converged(_critical(1.2), _critical(1.2, options=TIGHT))


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.25, 0.5, 2.0, 4.0])
def test_critical_values_over_the_range_of_alpha(alpha: float) -> None:
    """Isotropic rod: the centreline and (Q, T) do not depend on alpha; the state at Q_cr
    reappears at phi + (alpha - 1) Q_cr st, the loop (Q = 0) is not shifted."""
    st = 1.2
    one = _critical(st)
    c = _critical(st, alpha)
    _check_against_closed_form(c)
    assert abs(c["Q_cr"] - one["Q_cr"]) < 1e-9 * one["Q_cr"]
    assert abs(c["T_at_Q_cr"] - one["T_at_Q_cr"]) < 1e-8 * one["T_at_Q_cr"]
    shift = (alpha - 1.0) * one["Q_cr"] * st
    assert abs(c["phi_at_Q_cr"] - one["phi_at_Q_cr"] - shift) < 1e-7
    assert abs(c["T_max"] - one["T_max"]) < 1e-8 * one["T_max"]


@pytest.mark.slow
def test_st_1p05_does_not_depend_on_the_blas_thread_count() -> None:
    """With a two-thread OpenBLAS the st = 1.05 path used to retrace itself from a point
    past its fold A (a tangent 99.5 % along the loop's slide mode pointed backwards): 6
    phi-folds instead of 2. The command run with two threads now gives the one-thread
    values, whole path (no ``retraced`` stop, no values by symmetry)."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-m", "valrod", "critical", "--st", "1.05", "--json"],
                         env=env, capture_output=True, text=True, timeout=900, check=True)
    two = json.loads(out.stdout)[0]
    one = _critical(1.05)
    assert two["complete"] and two["note"] is None and one["note"] is None
    _check_against_closed_form(two)
    assert abs(two["Q_cr"] - one["Q_cr"]) <= 1e-8 * one["Q_cr"]
    for f, g in zip(two["phi_folds"], one["phi_folds"], strict=True):
        assert abs(f["phi"] - g["phi"]) <= 1e-7 * (1.0 + abs(g["phi"]))
        assert abs(f["Q"] - g["Q"]) <= 1e-7 * (1.0 + abs(g["Q"]))
