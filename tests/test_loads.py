"""Loads (valrod.equilibrium.loads) and controls (valrod.studies.controls): energy
identities, the planar closed form, the stiffness matrix, torque control, and stability under each control."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st_
from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

from valrod.equilibrium import loads
from valrod.equilibrium.solver import Equilibrium, Status
from valrod.stability import stability_of, stability_under
from valrod.studies import controls
from valrod.studies.equilibria import solve  # Newton, then the twist path

H = 1e-4  # central differences: truncation ~ H^2 U''' ~ 1e-8


def _energy_at(eq: Equilibrium, st: float, phi: float) -> float:
    near = solve(st, phi, eq.alpha, guess=eq)
    assert near.converged, near.message
    return loads.strain_energy(near)


def _fd_loads(eq: Equilibrium) -> tuple[float, float]:
    """dU/dphi and -dU/dst by central differences of the computed energy."""
    dphi = (_energy_at(eq, eq.st, eq.phi + H) - _energy_at(eq, eq.st, eq.phi - H)) / (2 * H)
    dst = (_energy_at(eq, eq.st + H, eq.phi) - _energy_at(eq, eq.st - H, eq.phi)) / (2 * H)
    return dphi, -dst


@pytest.mark.parametrize(("st", "phi", "alpha"), [(2.0, 1.0, 1.0), (1.3, 5.0, 1.0), (3.5, 2.0, 1.0),
                                                  (1.1, 6.0, 1.0), (2.0, 3.0, 0.5), (1.5, 4.0, 2.5)])
def test_torque_and_pull_are_the_energy_derivatives(st: float, phi: float, alpha: float) -> None:
    eq = solve(st, phi, alpha)
    assert eq.converged
    dU_dphi, minus_dU_dst = _fd_loads(eq)
    assert dU_dphi == pytest.approx(eq.Q, rel=1e-6, abs=1e-6)
    P = loads.pull(eq)
    assert minus_dU_dst == pytest.approx(P, rel=1e-6, abs=1e-6)
    # the pull is not the axial force: W(1) > 0 whenever the rod is bent at the sleeve
    assert P - eq.T == pytest.approx(loads.energy_density(eq.shape(np.array([1.0])).states[0], alpha))
    assert P > eq.T


def _planar_closed_form(st: float) -> tuple[float, float]:
    """U and T of the planar clamped-clamped elastica (DESIGN.md section 5), from scipy's
    complete elliptic integrals: M3 = 2 k sqrt(-T) cn(4 K s), int_0^K cn^2 = (E - k'^2 K)/k^2."""
    m_inf = brentq(lambda m: 2 * ellipe(m) - ellipk(m), 0.5, 0.99)  # st -> infinity there
    m = brentq(lambda m: ellipk(m) / (2 * ellipe(m) - ellipk(m)) - st, 1e-12, m_inf - 1e-12, xtol=1e-15)
    K, E = ellipk(m), ellipe(m)
    T = -16.0 * (2 * E - K) ** 2
    mean_M3_sq = 4.0 * (-T) * (E - (1 - m) * K) / K
    return 0.5 * st * mean_M3_sq, T


@pytest.mark.parametrize("st", [1.05, 1.5, 2.0, 2.9])
def test_planar_energy_matches_the_elliptic_closed_form(st: float) -> None:
    eq = solve(st, 0.0)
    U, T = _planar_closed_form(st)
    assert eq.T == pytest.approx(T, rel=1e-9)
    assert loads.strain_energy(eq) == pytest.approx(U, rel=1e-10)


def test_straight_rod_energy_and_torque() -> None:
    eq = solve(1.0, 3.0, 2.0)
    assert eq.status is Status.STRAIGHT
    assert loads.strain_energy(eq) == pytest.approx(0.5 * 2.0 * (3.0 / 2.0) ** 2)
    assert loads.response(eq).dQ_dphi == pytest.approx(0.5)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st=st_.floats(1.05, 4.0), phi=st_.floats(-3.0, 3.0), alpha=st_.floats(0.3, 3.0))
@example(st=2.0, phi=2.0, alpha=2.0)  # found by hypothesis: where h^2 differences were too coarse
@example(st=2.0, phi=0.0, alpha=2.0)
@example(st=3.5625, phi=0.0, alpha=0.8828125)  # found by hypothesis: beside B1, see derivative
def test_response_is_the_derivative_of_the_loads_and_symmetric(st: float, phi: float, alpha: float) -> None:
    eq = solve(st, phi, alpha)  # Newton, then the twist path: every state of this range is reached
    assert eq.converged, eq.message
    r = loads.response(eq)
    scale = 1.0 + max(abs(r.dQ_dphi), abs(r.dQ_dst), abs(r.dP_dst))
    # Maxwell: K is the Hessian of U(phi, st)
    assert r.dQ_dst == pytest.approx(-r.dP_dphi, abs=1e-7 * scale)

    def derivative(of, d_st: float, d_phi: float) -> tuple[float, float]:
        """Central difference extrapolated (Richardson: error h^4, not h^2; at (2, 2) with
        alpha = 2 the plain one at h = 1e-4 is off by 1e-5 relative in dP/dst), and a bound
        on its error. Next to a branch point the loads turn within h (st = 3.5625, phi = 0,
        alpha = 0.883, beside B1: the central difference is -108 at h = 1e-3, -166 at 6e-5,
        against the exact -166.77): h is halved until two differences agree."""
        def central(h: float) -> float:
            plus = solve(st + h * d_st, phi + h * d_phi, alpha, guess=eq)
            minus = solve(st - h * d_st, phi - h * d_phi, alpha, guess=eq)
            # within h of a fold there is no neighbour on both sides: not this test's matter
            assume(plus.converged and minus.converged)
            assume(max(abs(plus.T - eq.T), abs(minus.T - eq.T)) < 1e-2 * (1 + abs(eq.T)))
            return (of(plus) - of(minus)) / (2 * h)

        h = H
        c = [central(h), central(h / 2)]
        while abs(c[-1] - c[-2]) > 1e-5 * scale and h > H / 64:
            h /= 2
            c.append(central(h / 2))
        # the h^2 error of the last difference bounds that of the extrapolation (h^4)
        return (4 * c[-1] - c[-2]) / 3, abs(c[-1] - c[-2]) / 3

    for exact, (fd, err) in ((r.dQ_dphi, derivative(lambda e: e.Q, 0, 1)),
                             (r.dQ_dst, derivative(lambda e: e.Q, 1, 0)),
                             (r.dP_dst, derivative(loads.pull, 1, 0))):
        assert err <= 1e-3 * scale  # the differences resolved the derivative
        assert exact == pytest.approx(fd, abs=1e-6 * scale + err)


# ---------------------------------------------------------------------------- torque control
@pytest.mark.parametrize(("st", "phi"), [(2.0, 6.0), (1.3, 5.0), (3.5, 9.0), (2.0, -7.0)])
def test_torque_control_returns_the_angle_controlled_state(st: float, phi: float) -> None:
    by_angle = solve(st, phi)
    assert by_angle.converged
    assert stability_under(by_angle, "torque").stable  # the state torque control keeps
    by_torque = controls.solve_at_torque(st, by_angle.Q)
    assert by_torque.converged, by_torque.message
    assert by_torque.Q == pytest.approx(by_angle.Q, abs=1e-10)
    assert by_torque.T == pytest.approx(by_angle.T, abs=1e-9 * (1 + abs(by_angle.T)))
    d = by_torque.phi - by_angle.phi
    assert abs(d - 4 * math.pi * round(d / (4 * math.pi))) < 1e-9  # phi is defined modulo 4 pi
    s = np.linspace(0, 1, 41)
    xyz_a, xyz_t = by_angle.shape(s).states[:, 10:13], by_torque.shape(s).states[:, 10:13]
    # the same shape up to the rotation about x (the symmetry): compare distances from the axis
    np.testing.assert_allclose(xyz_t[:, 0], xyz_a[:, 0], atol=1e-9)
    np.testing.assert_allclose(np.hypot(xyz_t[:, 1], xyz_t[:, 2]), np.hypot(xyz_a[:, 1], xyz_a[:, 2]),
                               atol=1e-9)
    assert by_torque.reached["control"] == "torque"


def test_torque_beyond_the_torque_maximum_has_no_equilibrium(twist2_forward) -> None:
    q_cr = float(np.max(np.abs(twist2_forward["Q"])))
    located = [p.Q for p in twist2_forward.special_points if p.kind == "Q_max"]
    assert max(located) == pytest.approx(q_cr, rel=1e-12)
    below = controls.solve_at_torque(2.0, q_cr * (1 - 1e-4))
    assert below.converged and below.Q == pytest.approx(q_cr * (1 - 1e-4), abs=1e-10)
    above = controls.solve_at_torque(2.0, q_cr * (1 + 1e-4))
    assert above.status is Status.NO_EQUILIBRIUM and not above.success
    assert f"{q_cr:.10g}" in above.message
    with pytest.raises(RuntimeError, match="torque maximum"):
        controls.solve_at_torque(2.0, -q_cr * (1 + 1e-4), raise_on_failure=True)


def test_torque_control_on_the_straight_rod() -> None:
    eq = controls.solve_at_torque(1.0, 0.7, alpha=2.0)
    assert eq.status is Status.STRAIGHT and eq.phi == pytest.approx(1.4)


# ---------------------------------------------------------------------------- stability
def test_torque_control_loses_stability_at_the_torque_maximum(twist2_forward) -> None:
    """Along the st = 2 path the index under torque control is the index with phi imposed
    plus one where dQ/dphi < 0; it changes at the Q extrema, not at the phi-folds."""
    br = twist2_forward
    qmax = next(p for p in br.special_points if p.kind == "Q_max" and p.Q > 1.0)
    i = qmax.index
    for j, expect in ((i - 2, True), (i + 2, False)):
        eq = br.equilibrium(j)
        cs = stability_under(eq, "torque")
        assert stability_of(eq).stable is True  # still stable with phi imposed: the phi-fold comes after
        assert cs.stable is expect, (j, cs.message)
    at = br.equilibrium(i)
    assert stability_under(at, "torque").stable is None  # the fold of torque control


def test_stability_under_checks_its_arguments() -> None:
    eq = solve(2.0, 1.0)
    with pytest.raises(ValueError, match="control must be"):
        stability_under(eq, "twist")
    with pytest.raises(ValueError, match="feed must be"):
        stability_under(eq, "angle", "force")
    same = stability_under(eq)
    assert same.stable is stability_of(eq).stable and same.index == stability_of(eq).index


def test_index_adds_the_negative_stiffness_directions() -> None:
    eq = solve(2.0, 1.0)  # dQ/dphi < 0 here (the torque first falls on the st = 2 path)
    r = loads.response(eq)
    assert r.dQ_dphi < 0 and stability_of(eq).stable
    assert stability_under(eq, "torque").index == 1
    both = stability_under(eq, "torque", "pull")
    assert both.index == int(np.sum(np.linalg.eigvalsh(r.stiffness) < 0))


# ---------------------------------------------------------------------------- CLI
def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "valrod", *args], capture_output=True, text=True)


def test_cli_solve_under_torque_control() -> None:
    res = _cli("solve", "--st", "2", "--Q", "1.5", "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["Q"] == pytest.approx(1.5, abs=1e-10) and d["control"] == "torque"
    assert d["stable_under_control"] is True and d["P"] > d["T"]
    again = solve(2.0, d["phi"])
    assert again.Q == pytest.approx(1.5, abs=1e-9)
    text = _cli("solve", "--st", "2", "--Q", "1.5")
    assert "stable under torque control (st and Q imposed)" in text.stdout
    assert "P (pull, -dU/dst, L^2/EI)" in text.stdout


def test_cli_torque_and_angle_together_is_a_usage_error() -> None:
    res = _cli("solve", "--st", "2", "--Q", "1", "--phi", "2")
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "--Q" in res.stderr


def test_cli_torque_beyond_its_maximum_fails_in_one_line(twist2_forward) -> None:
    q_cr = float(np.max(np.abs(twist2_forward["Q"])))
    res = _cli("solve", "--st", "2", "--Q", f"{1.01 * q_cr}")
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"torque maximum Q_cr = {q_cr:.10g}" in lines[0]


# ---------------------------------------------------------------------------- pull control
@pytest.mark.parametrize(("st", "phi"), [(2.0, 0.0), (1.5, 3.0)])
def test_pull_control_returns_the_length_controlled_state(st: float, phi: float) -> None:
    by_length = solve(st, phi)
    P = loads.pull(by_length)
    by_pull = controls.solve_at_pull(P, phi)
    assert by_pull.converged, by_pull.message
    assert by_pull.reached["crossings"] == 1  # one state with this pull on the slackening path
    assert by_pull.st == pytest.approx(st, abs=1e-9)
    assert by_pull.T == pytest.approx(by_length.T, abs=1e-9 * (1 + abs(by_length.T)))
    assert by_pull.Q == pytest.approx(by_length.Q, abs=1e-9 * (1 + abs(by_length.Q)))
    assert loads.pull(by_pull) == pytest.approx(P, abs=1e-10)
    # pushed (P < 0) and buckled, the rod is unstable with the pull imposed: -dP/dst < 0
    assert not stability_under(by_pull, "angle", "pull").stable
    assert "unstable" in by_pull.message


def test_pull_control_prefers_the_stable_crossing() -> None:
    P = loads.pull(solve(3.0, 1.0))  # two states on the slackening path at phi = 1 have it
    assert not stability_under(solve(3.0, 1.0), "angle", "pull").stable
    eq = controls.solve_at_pull(P, 1.0)
    assert eq.converged and eq.reached["crossings"] == 2 and eq.st > 3.0
    cs = stability_under(eq, "angle", "pull")
    assert cs.stable and loads.response(eq).dP_dst < 0
    assert loads.pull(eq) == pytest.approx(P, abs=1e-10)


def test_pull_beyond_the_path_has_no_equilibrium() -> None:
    eq = controls.solve_at_pull(100.0, 1.0)
    assert eq.status is Status.NO_EQUILIBRIUM and "P ranges over" in eq.message


def test_cli_solve_under_pull_control() -> None:
    P = loads.pull(solve(1.5, 3.0))
    res = _cli("solve", "--P", repr(P), "--phi", "3", "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["st"] == pytest.approx(1.5, abs=1e-9) and d["feed"] == "pull"
    assert d["P"] == pytest.approx(P, abs=1e-9)
    for args, word in ((("--P", "1", "--st", "2"), "--st"), (("--P", "1", "--Q", "1", "--phi", "1"), "--phi"),
                       (("--phi", "1",), "--st is required")):
        bad = _cli("solve", *args)
        assert bad.returncode == 2 and word in bad.stderr and bad.stderr.strip().count("\n") == 0


def _planar_pull(st: float) -> float:
    """P = T (1 - 2 k^2) = -16 (2E - K)^2 (1 - 2 k^2) of the planar mode: F1(1) = T and
    W(1) = M3(1)^2 / 2 = -2 k^2 T at the sleeve (theta = 0, M3 = 2 k sqrt(-T))."""
    from valrod.rod.closed_form import planar_parameter

    m = planar_parameter(st)
    return float(-16.0 * (2.0 * ellipe(m) - ellipk(m)) ** 2 * (1.0 - 2.0 * m))


def _planar_pull_maximum() -> tuple[float, float]:
    """(st, P) at the largest P of the closed form (a fold under pull control)."""
    from scipy.optimize import minimize_scalar

    best = minimize_scalar(lambda s: -_planar_pull(s), bounds=(2.5, 4.5), method="bounded",
                           options={"xatol": 1e-10})
    assert _planar_pull(2.0) < 0.0 < -float(best.fun)  # a maximum inside, in tension
    return float(best.x), -float(best.fun)


@pytest.mark.parametrize("f", [0.01, 0.2, 0.5, 0.8, 0.95, 0.999, 1.0 - 1e-6, 1.0 - 1e-9])
def test_pull_control_at_phi_0_follows_the_closed_form_up_to_its_maximum(f: float) -> None:
    """P = f P_max at phi = 0 lands on the first crossing of the closed form's P(st) (those
    near P_max were refused: the range was read from the sampled rows, 1e-3 short of it)."""
    st_max, P_max = _planar_pull_maximum()
    P = f * P_max
    eq = controls.solve_at_pull(P, 0.0)
    assert eq.converged, eq.message
    assert loads.pull(eq) == pytest.approx(P, abs=1e-10)
    assert _planar_pull(eq.st) == pytest.approx(P, abs=1e-9)  # the closed form at its st
    first = brentq(lambda s: _planar_pull(s) - P, 2.0, st_max, xtol=1e-14)
    slope = abs(_planar_pull(first + 1e-6) - _planar_pull(first - 1e-6)) / 2e-6
    assert eq.st == pytest.approx(first, abs=1e-9 + 1e-9 / slope)
    assert eq.reached["crossings"] == (2 if _planar_pull(10.0) < P else 1)


def test_cli_pull_control_reaches_the_located_pull_maximum() -> None:
    """The issue's P near the maximum are reached at phi = 0 (they were refused), a P beyond
    the closed form's maximum is refused quoting the located maximum, and that is reached."""
    _, P_max = _planar_pull_maximum()
    for P in (1.4005, 1.401, 1.402):
        res = _cli("solve", "--P", repr(P), "--phi", "0", "--json")
        assert res.returncode == 0, res.stderr
        d = json.loads(res.stdout)
        assert d["P"] == pytest.approx(P, abs=1e-9) and d["feed"] == "pull"
        assert _planar_pull(d["st"]) == pytest.approx(P, abs=1e-9)
    res = _cli("solve", "--P", repr(P_max + 1e-7), "--phi", "0")
    assert res.returncode == 1 and res.stderr.strip().count("\n") == 0, res.stderr
    hi = float(res.stderr.split("P ranges over [")[1].split("]")[0].split(",")[1])
    assert hi == pytest.approx(P_max, abs=1e-9)
    eq = controls.solve_at_pull(hi - 1e-9, 0.0)  # the quoted maximum, to its 10 digits
    assert eq.converged and loads.pull(eq) == pytest.approx(hi - 1e-9, abs=1e-10), eq.message


# ---------------------------------------------------------------------------- studies
def test_twist_path_under_torque_control_direct_test_and_fold_rule_agree(tmp_path) -> None:
    from valrod.paths.branch import Branch
    from valrod.studies import twist_path

    br = twist_path(2.0, both=False, control="torque", topology=False)
    direct, rule, angle = br["stable"], br["stable_fold_rule"], br["stable_angle"]
    known = ~np.isnan(direct) & ~np.isnan(rule)
    assert known.sum() > 0.9 * len(br) and np.all(direct[known] == rule[known])
    # under torque control stability changes at the torque extrema, never at the phi-folds
    both = [i for i in range(1, len(br) - 1) if not np.isnan(direct[i - 1] + direct[i + 1])]
    kinds = {br["special"][i] for i in both if direct[i - 1] != direct[i + 1]}
    assert kinds <= {"Q_max", "Q_min"} and kinds
    folds = [i for i in range(1, len(br) - 1) if br["special"][i] == "fold"]
    assert folds and all(direct[i - 1] == direct[i + 1] for i in folds)
    assert all(angle[i - 1] != angle[i + 1] for i in folds)  # with phi imposed they change there
    for i in (5, 20, 50):
        eq = br.equilibrium(i)
        assert float(stability_of(eq).stable) == angle[i]
        assert float(stability_under(eq, "torque").stable) == direct[i]
    assert br.meta["inputs"]["control"] == "torque"
    csv_path, _ = br.to_csv(tmp_path / "tq")
    back = Branch.read_csv(csv_path)
    assert back.meta["inputs"]["control"] == "torque"
    np.testing.assert_array_equal(np.isnan(back["stable_angle"]), np.isnan(angle))


def test_cli_twist_under_torque_control() -> None:
    res = _cli("twist", "--st", "2", "--phi-min", "0", "--control", "torque", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["inputs"]["control"] == "torque"
    text = _cli("twist", "--st", "2", "--phi-min", "0", "--control", "torque")
    assert "st and Q imposed" in text.stdout
    bad = _cli("twist", "--st", "2", "--control", "pull")
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0


def test_branches_carry_the_pull_of_every_row(twist2_forward) -> None:
    P = twist2_forward["P"]
    assert P.size == len(twist2_forward) and np.all(np.isfinite(P))
    for i in (0, 10, 60, len(twist2_forward) - 1):
        assert P[i] == pytest.approx(loads.pull(twist2_forward.equilibrium(i)), abs=1e-9)
    assert np.all(P > twist2_forward["T"] - 1e-12)  # W(1) >= 0


def test_slackening_path_under_pull_control_direct_test_and_fold_rule_agree() -> None:
    from valrod.studies import slacken_path

    br = slacken_path(1.0, feed="pull", topology=False)
    direct, rule, P = br["stable"], br["stable_fold_rule"], br["P"]
    known = ~np.isnan(direct) & ~np.isnan(rule)
    assert known.sum() > 0.9 * len(br) and np.all(direct[known] == rule[known])
    d = np.diff(P)
    top = [i for i in range(1, len(br) - 1) if d[i - 1] * d[i] < 0]
    assert len(top) == 1  # one maximum of P on this path, where pull control changes stability
    i = top[0]
    assert np.all(direct[:i - 1][~np.isnan(direct[:i - 1])] == 0.0)  # dP/dst > 0: unstable
    assert np.all(direct[i + 2:][~np.isnan(direct[i + 2:])] == 1.0)  # dP/dst < 0: stable
    assert np.all(br["stable_angle"][~np.isnan(br["stable_angle"])] == 1.0)
    assert br.meta["inputs"]["feed"] == "pull"
    res = _cli("slacken", "--phi", "1", "--feed", "pull", "--st-max", "4")
    assert res.returncode == 0 and "P and phi imposed" in res.stdout


# ---------------------------------------------------------------------------- pull and torque
@pytest.mark.parametrize(("st", "phi"), [(1.5, 3.0), (2.5, 1.0), (4.0, -2.0)])
def test_pull_and_torque_control_returns_the_controlled_state(st: float, phi: float) -> None:
    """Both loads imposed (st and phi free): the state found has the imposed P and Q and is
    the angle/length-controlled equilibrium at its own st and phi."""
    eq0 = solve(st, phi)
    P, Q = loads.pull(eq0), eq0.Q
    eq = controls.solve_at_loads(P, Q)
    assert eq.converged, eq.message
    assert loads.pull(eq) == pytest.approx(P, abs=1e-9) and eq.Q == pytest.approx(Q, abs=1e-9)
    again = solve(eq.st, eq.phi, guess=eq)
    assert again.converged
    assert again.Q == pytest.approx(eq.Q, abs=1e-9) and again.T == pytest.approx(eq.T, abs=1e-9)
    assert np.max(np.abs(again.shape(51).position - eq.shape(51).position)) < 1e-9
    assert eq.reached["control"] == "torque" and eq.reached["feed"] == "pull"
    assert eq.reached["crossings"] >= 1


def test_cli_solve_under_pull_and_torque() -> None:
    eq0 = solve(2.5, 1.0)
    P = loads.pull(eq0)
    res = _cli("solve", "--P", repr(P), "--Q", repr(eq0.Q), "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["P"] == pytest.approx(P, abs=1e-9) and d["Q"] == pytest.approx(eq0.Q, abs=1e-9)
    assert d["control"] == "torque" and d["feed"] == "pull" and d["stable_under_control"] in (True, False)


@pytest.mark.slow  # every entry of the families is tried: five slackening paths
def test_cli_solve_with_a_torque_beyond_every_family_fails_in_one_line() -> None:
    P = loads.pull(solve(2.5, 1.0))
    far = _cli("solve", "--P", repr(P), "--Q", "300")
    assert far.returncode == 1 and far.stderr.strip().count("\n") == 0 and "ranges over" in far.stderr
