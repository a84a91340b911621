"""Direct stability test (conjugate points of the second variation), ``valrod.stability``.

Independent truths: the branch point B1 of the planar branch at st = 3 (DESIGN.md section 5)
and, for any alpha, the out-of-plane linearisation of the closed-form planar elastica
integrated here with scipy (its own variables: small body rotations, no quaternions); the
extra singularity of the bordered shooting Jacobian at branch points; the paper's stability
of the twisting paths at st = 2 and st = 5; invariance under the number of shooting
segments and under the rotational symmetry about x.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from valrod import stability as stab
from valrod.equilibrium import shooting as sh
from valrod.equilibrium.solver import Equilibrium, SolverOptions, Status
from valrod.kernels import integrate as kern
from valrod.rod.closed_form import planar_axial_force, planar_clamp_moment
from valrod.rod.equations import SYMMETRY_PAIRS, rotation_matrix, symmetry_generator
from valrod.stability import MARGINAL, StabilityResult, stability
from valrod.studies.equilibria import solve  # Newton, then the twist path


@functools.cache
def planar(st: float, alpha: float = 1.0, segments: int | None = None) -> Equilibrium:
    eq = solve(st, 0.0, alpha, options=SolverOptions(segments=segments))
    assert eq.converged, eq.message
    return eq


@functools.cache
def twisted(st: float, phi: float, dphi: float = 0.1) -> Equilibrium:
    """Equilibrium reached from the planar shape by small steps in phi."""
    eq = planar(st)
    n = max(1, math.ceil(abs(phi) / dphi))
    for p in np.linspace(0.0, phi, n + 1)[1:]:
        eq = solve(st, float(p), guess=eq)
        assert eq.converged, eq.message
    return eq


# ------------------------------------------------ out-of-plane linearisation (independent)


def out_of_plane_fields(st: float, alpha: float = 1.0):
    """Out-of-plane Jacobi fields of the planar clamped elastica, with scipy.

    Base: theta' = st kappa, kappa' = st T sin(theta) from the closed-form T and clamp
    moment; body force (T cos theta, -T sin theta, 0). Perturbation (dF3, dM1, dM2, dth1,
    dth2, dz), linearised from F' = st F x w, M' = st (M x w + F x e1), dth' = st (dw - w x
    dth), dz' = st (R (dth x e1))_z. Fields start from dM1(0) = 1, dF3(0) = 1 and dM2(0) = 1
    (the last is the symmetry field: its clamp data is (F2(0), 0, -M3(0)) with F2(0) = 0).
    """
    T, k0 = planar_axial_force(st), planar_clamp_moment(st)

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        th, ka = y[0], y[1]
        F1, F2 = T * math.cos(th), -T * math.sin(th)
        out = np.empty_like(y)
        out[0] = st * ka
        out[1] = st * T * math.sin(th)
        for b in (2, 8, 14):
            dF3, dM1, dM2, t1, t2, _ = y[b : b + 6]
            out[b] = st * (F1 * dM2 - alpha * F2 * dM1)
            out[b + 1] = 0.0
            out[b + 2] = st * ((alpha - 1.0) * ka * dM1 + dF3)
            out[b + 3] = st * (alpha * dM1 + ka * t2)
            out[b + 4] = st * (dM2 - ka * t1)
            out[b + 5] = -st * t2
        return out

    y0 = np.zeros(20)
    y0[1] = k0
    y0[2 + 1] = 1.0  # dM1
    y0[8 + 0] = 1.0  # dF3
    y0[14 + 2] = 1.0  # dM2
    return solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=1e-12, atol=1e-12,
                     dense_output=True)


def out_of_plane_branch_function(st: float, alpha: float = 1.0) -> float:
    """Zero iff a second out-of-plane Jacobi field (besides the symmetry) vanishes at s = 1.

    The symmetry field vanishes at 1 with d(dth2)/ds != 0 there, so the remaining condition
    is the (dth1, dz) minor of the other two fields.
    """
    y = out_of_plane_fields(st, alpha).y[:, -1]
    a, b = y[5:8], y[11:14]
    return float(a[0] * b[2] - a[2] * b[0])


def bisect_index_change(lo: float, hi: float, alpha: float = 1.0, width: float = 2e-5) -> float:
    """st where the planar branch's Morse index goes from 0 (at lo) to 1 (at hi).

    The bracket is split off-centre so that the iterates do not land on st = 3 itself.
    """
    assert stability(solve(lo, 0.0, alpha)).index == 0
    assert stability(solve(hi, 0.0, alpha)).index == 1
    while hi - lo > width:
        mid = lo + 0.45 * (hi - lo)
        r = stability(solve(mid, 0.0, alpha))
        assert r.stable is not None, r.message
        if r.index == 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------- planar branch


@pytest.mark.parametrize("st", [1.05, 1.5, 2.0, 2.9])
def test_planar_branch_stable_below_b1(st: float) -> None:
    r = stability(planar(st))
    assert isinstance(r, StabilityResult)
    assert r.index == 0 and r.stable is True, r.message
    assert r.conjugate_points == []
    assert r.margin > 100 * MARGINAL


@pytest.mark.parametrize("st", [3.1, 4.0, 5.0])
def test_planar_branch_index_one_above_b1(st: float) -> None:
    r = stability(planar(st))
    assert r.index == 1 and r.stable is False, r.message
    assert len(r.conjugate_points) == 1 and 0.0 < r.conjugate_points[0] < 1.0


def test_b1_located_at_st_3_by_bisection() -> None:
    assert abs(bisect_index_change(2.9, 3.1) - 3.0) < 1e-4


def test_out_of_plane_linearisation_gives_b1_at_3() -> None:
    # the independent reduced problem has its root at exactly st = 3 (DESIGN.md section 5)
    assert abs(brentq(out_of_plane_branch_function, 2.5, 3.5, xtol=1e-13) - 3.0) < 1e-9


def test_b1_moves_with_alpha_as_the_linearisation_predicts() -> None:
    # st = 3 is special to alpha = 1: with alpha = 1.3 both methods must move together
    alpha = 1.3
    root = brentq(lambda s: out_of_plane_branch_function(s, alpha), 2.0, 3.0, xtol=1e-12)
    assert abs(root - 3.0) > 0.3
    assert abs(bisect_index_change(2.2, 2.6, alpha) - root) < 1e-4


@pytest.mark.parametrize("st", [4.0, 10.0])
def test_conjugate_point_location_matches_linearisation(st: float) -> None:
    sol = out_of_plane_fields(st)

    def det3(s: float) -> float:
        y = sol.sol(s)
        return float(np.linalg.det(np.array([y[5:8], y[11:14], y[17:20]])))

    grid = np.linspace(0.05, 0.99, 95)
    vals = [det3(s) for s in grid]
    roots = [brentq(det3, grid[i], grid[i + 1], xtol=1e-14)
             for i in range(grid.size - 1) if (vals[i] > 0) != (vals[i + 1] > 0)]
    r = stability(planar(st))
    assert len(roots) == 1 and r.index == 1
    assert abs(r.conjugate_points[0] - roots[0]) < 1e-7


def test_no_further_branch_points_up_to_st_10() -> None:
    # index stays 1 on (3, 10]; the linearisation has no further root there either
    grid = [3.5, 5.0, 7.0, 10.0]
    assert [stability(planar(st)).index for st in grid] == [1, 1, 1, 1]
    assert all(out_of_plane_branch_function(st) > 0 for st in np.linspace(3.2, 10.0, 18))


def _bordered_det(eq: Equilibrium) -> float:
    """det of the single-shooting Jacobian bordered by the q2(1) row and the phase row."""
    ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, eq.options.integration)
    assert ev.jac_u is not None
    n = ev.jac_u.shape[0]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = ev.jac_u
    A[n - 3, n] = 1.0
    A[n, :n] = sh.phase_direction(eq.unknowns)
    return float(np.linalg.det(A))


def test_index_changes_where_the_shooting_jacobian_is_singular() -> None:
    # branch points (in or out of plane) are extra singularities of the bordered Jacobian
    grid = [1.2, 2.0, 2.9, 3.1, 4.0, 6.0, 8.0, 10.0]
    eqs = [planar(st, 1.0, 1) for st in grid]
    ref = math.copysign(1.0, _bordered_det(eqs[0]))
    flipped = [math.copysign(1.0, _bordered_det(eq)) != ref for eq in eqs]
    index = [stability(eq).index for eq in eqs]
    assert flipped == [i == 1 for i in index]
    assert index == [0, 0, 0, 1, 1, 1, 1, 1]


def test_near_straight_rod_is_stable() -> None:
    r = stability(planar(1.01))
    assert r.stable is True and r.index == 0, r.message


# ------------------------------------------------------------------- twisting paths


def test_slackening_twist_path_at_st_2_stable_near_o() -> None:
    eq = planar(2.0)
    for phi in np.arange(0.25, 2.01, 0.25):
        eq = solve(2.0, float(phi), guess=eq)
        assert eq.converged, eq.message
        r = stability(eq)
        assert r.stable is True and r.index == 0, (phi, r.message)


@pytest.mark.parametrize("phi", [0.1, 0.3])
def test_path_leaving_o_at_st_5_unstable(phi: float) -> None:
    r = stability(twisted(5.0, phi))
    assert r.index >= 1 and r.stable is False, r.message


def test_high_tension_state_near_the_torque_maximum_at_st_125() -> None:
    # O -> A of paper Fig. 5 is stable; T ~ 120 makes the fields grow by ~1e6 over the rod
    eq = planar(1.25)
    for phi in np.linspace(0.5, 23.0, 46):
        eq = solve(1.25, float(phi), guess=eq)
        assert eq.converged, eq.message
    assert eq.T > 100.0
    results = [stability(eq)]
    for n in (3, 10):
        other = solve(1.25, 23.0, guess=eq, options=SolverOptions(segments=n))
        assert other.converged, other.message
        results.append(stability(other))
    for r in results:
        assert r.stable is True and r.index == 0, r.message
        assert r.margin == pytest.approx(results[0].margin, rel=1e-6)


# ------------------------------------------------------------------- invariance


@pytest.mark.parametrize("st, phi", [(2.0, 0.5), (5.0, 0.3), (4.0, 0.0)])
def test_independent_of_the_number_of_segments(st: float, phi: float) -> None:
    base = twisted(st, phi) if phi else planar(st)
    results = []
    for n in (1, 3, 6):
        eq = solve(st, phi, guess=base, options=SolverOptions(segments=n))
        assert eq.converged and eq.segments == n, eq.message
        results.append(stability(eq))
    r0 = results[0]
    for r in results[1:]:
        assert r.index == r0.index and r.stable == r0.stable
        assert np.allclose(r.conjugate_points, r0.conjugate_points, atol=1e-7, rtol=0)
        assert r.margin == pytest.approx(r0.margin, rel=1e-6)


def _rotated(eq: Equilibrium, beta: float) -> Equilibrium:
    """The equilibrium turned by beta about x (material frame counter-rotated)."""
    c, s = math.cos(beta), math.sin(beta)
    Y = eq.node_states().copy()
    for a, b in SYMMETRY_PAIRS:
        Y[:, a], Y[:, b] = c * Y[:, a] - s * Y[:, b], s * Y[:, a] + c * Y[:, b]
    return dataclasses.replace(eq, unknowns=sh.pack(Y))


@pytest.mark.parametrize("st, phi", [(2.0, 0.5), (5.0, 0.3)])
def test_invariant_under_rotation_about_x(st: float, phi: float) -> None:
    eq = twisted(st, phi)
    r0 = stability(eq)
    for beta in (0.7, 2.5, -1.9):
        rot = _rotated(eq, beta)
        ev = sh.evaluate(rot.unknowns, st, phi, eq.alpha, eq.segments, eq.options.integration,
                         jacobian=False)
        assert sh.scaled_norm(ev.residual, rot.unknowns, eq.segments) < 1e-8  # still solved
        r = stability(rot)
        assert r.index == r0.index and r.stable == r0.stable
        assert np.allclose(r.conjugate_points, r0.conjugate_points, atol=1e-9, rtol=0)
        assert r.margin == pytest.approx(r0.margin, rel=1e-8)


# ------------------------------------------------- unreduced determinant, by hand


def _clamp_fields(eq: Equilibrium, segments: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """State and the six clamp fields (13 x 6) at the end of the first ``segments``
    segments, with the plain variational kernel (no re-orthonormalisation)."""
    starts, nodes = eq.node_states(), sh.uniform_nodes(eq.segments)
    V = np.zeros((13, 6))
    V[0:6] = np.eye(6)
    y = starts[0]
    opts = eq.options
    for j in range(segments or eq.segments):
        z0 = np.concatenate((starts[j], V.T.ravel()))
        buf = np.empty(opts.max_steps + 2)
        z1, _, _, status = kern.integrate(z0, nodes[j], nodes[j + 1], eq.st, eq.alpha, 6,
                                          opts.rtol, opts.atol, buf, 0, opts.max_steps)
        assert status == kern.STATUS_OK
        y, V = z1[:13], z1[13:].reshape(6, 13).T
    return y, V


def _configuration(y: np.ndarray, V: np.ndarray) -> np.ndarray:
    """[dtheta; dr] of the fields V: dtheta = 2 A(q) dq / |q|^2 (paper eq. (5))."""
    q0, q1, q2, q3 = y[6:10]
    A = np.array([[-q1, q0, q3, -q2], [-q2, -q3, q0, q1], [-q3, q2, -q1, q0]])
    return np.vstack((2.0 * A @ V[6:10] / (y[6:10] @ y[6:10]), V[10:13]))


def test_symmetry_field_closed_form_at_an_interior_node() -> None:
    eq = twisted(2.0, 0.5)
    y, V = _clamp_fields(eq, segments=1)  # s = 1/3
    F, M = eq.unknowns[0:3], eq.unknowns[3:6]
    c_h = np.array([0.0, -F[2], F[1], 0.0, -M[2], M[1]])
    h = V @ c_h
    assert np.allclose(h, symmetry_generator(y), atol=1e-8 * np.abs(h).max())
    R = rotation_matrix(y[6:10])
    ex = np.array([1.0, 0.0, 0.0])
    D_h = np.concatenate((R.T @ ex - ex, np.cross(ex, y[10:13])))
    assert np.abs(D_h).max() > 0.05
    assert np.allclose(_configuration(y, h[:, None])[:, 0], D_h, atol=1e-9)


def test_unreduced_determinant_vanishes_at_1_and_reduced_does_not() -> None:
    eq = twisted(2.0, 0.5)
    y1, V = _clamp_fields(eq)
    D1 = _configuration(y1, V)
    hadamard = abs(np.linalg.det(D1)) / np.prod(np.linalg.norm(D1, axis=0))
    assert hadamard < 1e-8
    r = stability(eq)
    assert r.stable is True and r.margin > 1e-3
    # the reduced matrix rebuilt by hand: any orthonormal basis of the five other fields
    C_perp, norm_h = stab._clamp_basis(eq)
    Q = np.linalg.qr(V @ C_perp)[0]
    limit = eq.st * np.array([0.0, y1[5], -y1[4], 0.0, 0.0, 0.0])  # -dD_h/ds at s = 1
    X = np.column_stack((limit / np.linalg.norm(limit), _configuration(y1, Q)))
    sv = np.linalg.svd(X, compute_uv=False)
    assert sv[-1] / sv[0] == pytest.approx(r.margin, rel=1e-6)


# ------------------------------------------------------------------- API and work


def test_straight_rod_undecided() -> None:
    r = stability(solve(1.0, 0.5))
    assert r.stable is None and "straight" in r.message


def test_unconverged_equilibrium_rejected() -> None:
    bad = dataclasses.replace(planar(2.0), status=Status.MAX_ITERATIONS)
    with pytest.raises(ValueError, match="converged"):
        stability(bad)


def test_branch_point_itself_is_marginal() -> None:
    r = stability(planar(3.0))
    assert r.stable is None and r.margin < MARGINAL and "marginal" in r.message


@pytest.mark.parametrize("st, phi", [(2.0, 0.5), (10.0, 0.0)])
def test_work_is_bounded(st: float, phi: float) -> None:
    eq = twisted(st, phi) if phi else planar(st)
    assert len(stability(eq).trace[0]) < 150


@pytest.mark.slow
def test_index_changes_exactly_at_phi_folds_on_the_st_125_path() -> None:
    """Maddocks: under rotation control stability changes at phi-folds (paper Fig. 5)."""
    from valrod.paths.continuation import ContinuationOptions, run

    pts, _ = run(planar(1.25), "phi", 1, ContinuationOptions(bounds=(-12.0, 24.0), max_dlam=0.2))
    res = [stability(p.eq) for p in pts]
    decided = [(p, r) for p, r in zip(pts, res, strict=True) if r.stable is not None]
    folds_seen = 0
    for (pa, ra), (pb, rb) in zip(decided, decided[1:], strict=False):
        fold = (pa.tangent_lam > 0) != (pb.tangent_lam > 0)
        folds_seen += fold
        assert (ra.index != rb.index) == fold, (pa.eq.phi, pb.eq.phi)
    assert folds_seen >= 2
    for p, r in zip(pts, res, strict=True):
        if p.special == "fold":
            assert r.margin < 1e-6
