"""A corrector next to a tight loop whose slide along the rod is soft (issue 8).

Stored state: a point of the st = 1.15 twist path after the loop (phi = -18.447,
T = 527), residual 9.99e-11 under tol = 1e-10, with the slide's singular value at 2e-12
of the largest. Its residual lies mostly along the rows the convergence test weighs
most; the truncated Newton step measured in the equilibration's metric leaves it there
(1.0002e-10, so every corrector stalled and the path crawled in steps of 1e-4), the step
measured in the convergence test's own row weights removes it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import Equilibrium, Factored, SolverOptions, Status
from valrod.paths import continuation as C
from valrod.studies.equilibria import solve  # Newton, then the twist path

DATA = Path(__file__).parent / "data" / "soft_slide_st1.15.json"


@pytest.fixture(scope="module")
def point() -> C.PathPoint:
    d = json.loads(DATA.read_text())
    u = np.array(d["unknowns"])
    guess = Equilibrium(st=d["st"], phi=d["phi"], alpha=d["alpha"], Q=float(u[3]), T=float(u[0]),
                        status=Status.CONVERGED, message="stored", residual=0.0, unfolding=0.0,
                        iterations=0, segments=d["segments"], unknowns=u)
    eq = solve(d["st"], d["phi"], d["alpha"], guess=guess,
               options=SolverOptions(segments=d["segments"]), fallback=False)
    assert eq.converged, eq.message
    eq.left_null = np.array(d["left_null"])
    return C.PathPoint(eq=eq, parameter="phi", tangent_u=np.array(d["tangent_u"]),
                       tangent_lam=d["tangent_lam"], step_size=0.0, det_sign=0.0)


def _corrected_residual(point: C.PathPoint, h: float) -> float | None:
    c = C._correct(point, point.eq.left_null, h, C.ContinuationOptions())
    if c is None:
        return None
    assert c.res.status is Status.CONVERGED
    # the plain residual of the returned unknowns, re-evaluated here
    ev = sh.evaluate(c.res.u, c.res.st, c.res.phi, point.eq.alpha, point.eq.segments,
                     point.eq.options.integration)
    return sh.scaled_norm(ev.residual, c.res.u, point.eq.segments)


def test_the_state_has_a_soft_direction(point: C.PathPoint) -> None:
    ev = sh.evaluate(point.eq.unknowns, point.eq.st, point.eq.phi, point.eq.alpha,
                     point.eq.segments, point.eq.options.integration)
    assert ev.jac_u is not None
    s = np.linalg.svd(ev.jac_u, compute_uv=False)
    # besides the rotation about the axis (removed by the phase condition): the slide
    assert s[-2] < 1e-10 * s[0]
    assert point.eq.residual > 0.5 * point.eq.options.tol


@pytest.mark.parametrize("h", [3e-4, 3e-3])
def test_corrector_next_to_a_soft_slide_converges_well_below_tol(point: C.PathPoint, h: float) -> None:
    r = _corrected_residual(point, h)
    assert r is not None
    assert r < 0.1 * point.eq.options.tol


def test_without_the_weighted_step_the_corrector_stalls(point: C.PathPoint,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    # the regression this guards: the equilibration's truncation alone cannot go on (nor
    # without the curved step, the other way out of a near-null direction, which is off here)
    from valrod.equilibrium import solver

    monkeypatch.setattr(solver, "_CURVED_TRIES", 0)
    monkeypatch.setattr(Factored, "solve_truncated_weighted",
                        lambda self, b, w, rcond=1e-10: self.solve_truncated(b, rcond))
    assert _corrected_residual(point, 3e-3) is None


def test_weighted_truncation_is_the_least_squares_step_off_the_soft_direction() -> None:
    # A = diag(1, 1e-13) in two rows of weights (1, 1e3): the kept step solves row 0
    rng = np.random.default_rng(1)
    Q1, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    A = Q1 @ np.diag([2.0, 1.0, 1e-14]) @ Q1.T
    b = rng.standard_normal(3)
    fac = Factored.of(A)
    w = np.array([1.0, 10.0, 0.1])
    x = fac.solve_truncated_weighted(b, w)
    # the weighted residual left is b's part along the soft left direction of W A, which no
    # step of bounded size can remove, and nothing else
    U, S, _ = np.linalg.svd(w[:, None] * A)
    left = (w * (b - A @ x))
    np.testing.assert_allclose(left, U[:, -1] * (U[:, -1] @ (w * b)), atol=1e-12)
    assert np.max(np.abs(x)) < 1e3


SLIDE = Path(__file__).parent / "data" / "tight_loop_slide_st1.1324.json"


@pytest.mark.parametrize("curved", [True, False])
def test_a_torque_row_next_to_a_tight_loop_follows_the_curved_valley_of_its_slide(
        curved: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Stored: the last phi_fold curve point before `valrod chart --st-min 1.1` stopped at
    st = 1.1324 (T = 483, residual 9.99997e-11 under tol = 1e-10), and the next (st, T) its
    torque row was asked for. The loop's slide has a singular value 3e-9 of the largest, and
    along it the residual grows with the square of the step: the full Newton step (25 long,
    scaled) raises it to 4e-4, every shorter one too, and the truncated step leaves the
    slide's 1e-10 as it is, so Newton stalled just above the tolerance. The full step, then
    truncated steps back down to the valley's floor (solver._curved_step), converge."""
    from valrod.equilibrium import solver
    from valrod.studies import chart

    d = json.loads(SLIDE.read_text())
    u = np.array(d["unknowns"])
    near = Equilibrium(st=d["st"], phi=d["phi"], alpha=d["alpha"], Q=float(u[3]), T=float(u[0]),
                       status=Status.CONVERGED, message="stored", residual=0.0, unfolding=0.0,
                       iterations=0, segments=d["segments"], unknowns=u, left_null=np.array(d["left_null"]))
    if not curved:
        monkeypatch.setattr(solver, "_CURVED_TRIES", 0)
    eq = chart._torque_row(near, d["target_st"], d["target_T"], SolverOptions(), load="T")
    if not curved:  # the test can tell: without the curved step this very state stalls
        assert not eq.converged and eq.residual > 0.99e-10
        return
    assert eq.converged and eq.residual <= 1e-10, eq.message
    # T = F1(0); the row imposes F1(1), equal to it within |F| times the end-condition residual
    assert eq.T == pytest.approx(d["target_T"], rel=1e-10)
    ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
    assert sh.scaled_norm(ev.residual, eq.unknowns, eq.segments) <= 1e-10  # re-evaluated here
