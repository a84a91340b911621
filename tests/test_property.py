"""Property tests over the whole input range (issue 8): every state ``solve`` calls converged
is an equilibrium by an independent integrator (scipy's DOP853 on the numpy model), with
its unfolding within the tolerance, and is one of the states ``solve_all`` lists; anything
else is a failure status, never an exception or a hang."""

from __future__ import annotations

import faulthandler
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st_
from scipy.integrate import solve_ivp

from valrod.equilibrium.shooting import node_states, uniform_nodes
from valrod.equilibrium.solver import Equilibrium, Status
from valrod.rod import equations as model
from valrod.stability import MARGINAL, stability_of
from valrod.studies import solve_all
from valrod.studies.equilibria import solve  # Newton, then the twist path

HANG_SECONDS = 120  # a hang (e.g. inside a compiled kernel) aborts the run with a traceback


def independent_residual(eq: Equilibrium) -> float:
    """Max-norm of the shooting residual of eq re-integrated by scipy's DOP853 (rtol 1e-12)
    on the numpy model: continuity of F, M relative to 1 + |F|, |M|; end conditions plain."""
    Y = node_states(eq.unknowns, eq.segments)
    nodes = uniform_nodes(eq.segments)
    worst = 0.0
    for j in range(eq.segments):
        sol = solve_ivp(lambda s, y: model.rhs(y, eq.st, eq.alpha), (nodes[j], nodes[j + 1]), Y[j],
                        method="DOP853", rtol=1e-12, atol=1e-14)
        assert sol.success, sol.message
        end = sol.y[:, -1]
        if j + 1 < eq.segments:
            nxt = Y[j + 1]
            d = np.abs(end - nxt)
            d[0:6] /= 1.0 + np.max(np.abs(nxt[0:6]))
            worst = max(worst, float(np.max(d)))
        else:
            c, s = math.cos(eq.phi / 2), math.sin(eq.phi / 2)
            ends = [end[10] - 1.0, end[11], end[12], end[8], end[9], end[7] * c - end[6] * s]
            worst = max(worst, float(np.max(np.abs(ends))))
            assert end[6] * c + end[7] * s > 0.0, "spurious root: q(1) is minus the sleeve rotation"
    return worst


def check_state(st: float, phi: float, alpha: float) -> Equilibrium:
    faulthandler.dump_traceback_later(HANG_SECONDS, exit=True)
    try:
        eq = solve(st, phi, alpha)
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert isinstance(eq.status, Status)
    if eq.converged:
        assert eq.residual <= eq.options.tol
        assert abs(eq.unfolding) <= eq.options.tol
        assert independent_residual(eq) < 1e-9
        # the direct test decides every converged state but one at a fold or branch point
        res = stability_of(eq)
        assert res.status in ("stable", "unstable", "marginal"), res.message
        if res.status == "marginal":
            assert res.stable is None and not res.margin >= MARGINAL, res.message
        else:
            assert res.stable is (res.index == 0) and res.margin >= MARGINAL, res.message
    else:
        assert not eq.success and eq.message
    return eq


def is_listed(eq: Equilibrium) -> bool:
    listed = solve_all(eq.st, eq.phi, eq.alpha)
    return any(abs(pe.eq.Q - eq.Q) <= 1e-7 * (1 + abs(eq.Q)) and abs(pe.eq.T - eq.T) <= 1e-7 * (1 + abs(eq.T))
               for pe in listed)


states = dict(st=st_.floats(1.01, 10.0), phi=st_.floats(-20.0, 20.0), alpha=st_.floats(0.3, 3.0))


@seed(20261215)
@settings(max_examples=12, deadline=None, derandomize=False,
          suppress_health_check=[HealthCheck.too_slow])
@given(**states)
def test_solve_is_an_equilibrium_or_a_failure(st: float, phi: float, alpha: float) -> None:
    check_state(st, phi, alpha)


@pytest.mark.slow
@seed(8)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**states)
def test_solve_is_an_equilibrium_or_a_failure_wide(st: float, phi: float, alpha: float) -> None:
    check_state(st, phi, alpha)


@pytest.mark.slow
@seed(9)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st=st_.floats(1.3, 10.0), phi=st_.floats(-20.0, 20.0), alpha=st_.floats(0.3, 3.0))
def test_a_converged_state_is_one_that_solve_all_lists(st: float, phi: float, alpha: float) -> None:
    eq = check_state(st, phi, alpha)
    if eq.converged:
        assert is_listed(eq), f"{eq} is not on the twist path"


@pytest.mark.parametrize("st, phi, alpha", [(3.0, 1.5, 1.0), (1.01, 10.0, 0.3), (5.0, 10.0, 1.0),
                                            (1.015625, 10.0, 0.3125), (2.0, 20.0, 1.0)])
def test_found_cases_are_equilibria_and_on_the_path(st: float, phi: float, alpha: float) -> None:
    eq = check_state(st, phi, alpha)
    assert eq.converged


def test_found_cases_take_the_state_an_independent_code_relaxes_to() -> None:
    # the independent Cosserat-rod code, seeded with the old false "solution" at st = 3,
    # phi = 1.5, relaxes to Q ~ -0.797, T ~ -3.601; at st = 1.01, phi = 10, alpha = 0.3 the
    # equilibrium has Q ~ 32.46 (issue 8)
    a = solve(3.0, 1.5)
    assert a.converged and abs(a.Q + 0.797) < 1e-3 and abs(a.T + 3.601) < 1e-3
    b = solve(1.01, 10.0, 0.3)
    assert b.converged and abs(b.Q - 32.46) < 1e-2


def check_listing(st: float, phi: float, at_least: int) -> None:
    eq = solve(st, phi)
    listed = solve_all(st, phi)
    assert len(listed) >= at_least
    assert any(abs(pe.eq.Q - eq.Q) < 1e-8 for pe in listed)
    for pe in listed:
        assert pe.eq.converged and pe.eq.phi == phi
        assert independent_residual(pe.eq) < 1e-9
        k = (pe.path_phi - phi) / (4 * math.pi)
        assert abs(k - round(k)) < 1e-9
    # the mirror image at -phi has -Q and the same T (DESIGN.md section 5)
    mirror = solve_all(st, -phi)
    assert sorted(round(-pe.eq.Q, 6) for pe in mirror) == sorted(round(pe.eq.Q, 6) for pe in listed)
    assert sorted(round(pe.eq.T, 6) for pe in mirror) == sorted(round(pe.eq.T, 6) for pe in listed)


def test_solve_all_lists_every_crossing_of_the_twist_path() -> None:
    # st = 2: O (0) -> A (fold, phi 9.61) -> B (loop, 2 pi) -> C (fold, 2.96) -> D (4 pi);
    # phi = 5 is met once on each of the three legs
    check_listing(2.0, 5.0, 3)


@pytest.mark.slow
def test_solve_all_lists_every_crossing_of_a_short_rod_path() -> None:
    check_listing(1.2, 9.0, 5)


@pytest.mark.parametrize("st, phi, alpha", [(4.0, 4.5, 2.5), (6.0, 3.5, 2.0), (5.0, 10.0, 1.0)])
def test_solve_is_mirror_symmetric(st: float, phi: float, alpha: float) -> None:
    # the state at -phi is the mirror image of the one at phi (DESIGN.md section 5), also
    # when it is found along the twist path (which path is tried first must not matter)
    a, b = solve(st, phi, alpha), solve(st, -phi, alpha)
    assert a.converged and b.converged
    assert abs(a.Q + b.Q) < 1e-8 * (1 + abs(a.Q)) and abs(a.T - b.T) < 1e-8 * (1 + abs(a.T))
    assert stability_of(a).stable == stability_of(b).stable


def test_solve_all_lists_a_degenerate_crossing_once() -> None:
    # st = 3, phi = 2 pi: folds A and C merge into the loop state there; several path rows
    # meet it, one state is listed. There phi - 2 pi grows like Q^3 along the path, so a
    # state solved at phi = 2 pi to a residual of 1e-12 has Q = 0 only to about 1e-4 (the
    # cube root of the residual; it comes out at 3e-5 or 1e-6 by the row it starts from)
    listed = solve_all(3.0, 2 * math.pi)
    assert len(listed) == 1 and abs(listed[0].eq.Q) < 1e-4


def test_a_state_a_hair_past_the_start_is_listed() -> None:
    """Found by the slow property test: at st = 4 the twist path leaves O towards phi < 0 and
    comes back to D = 4 pi from above, so the planar state at phi = 1e-8 is met only within
    the landing tolerance of D (relative to 4 pi), which was skipped as 'O again'."""
    eq = check_state(4.0, 1e-8, 1.0)
    assert eq.converged and is_listed(eq)
