"""The fixed-length clamped rod computed as its own problem (FIXED_LENGTH, continued in the end
shortening d) against the VAL elastica's slackening path rescaled (st = 1/(1 - d),
T_l = T st^2, Q_l = Q st): the same equilibria in two scalings, computed by two paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from valrod.paths.continuation import ContinuationOptions
from valrod.studies import clamped_rod_path, slacken_path
from valrod.studies.clamped import shortening

MARKS = (1.5, 2.5, 4.0)  # st landed on by both paths


@pytest.mark.parametrize("phi, alpha", [(0.0, 1.0), (1.5, 1.3), (4.0, 0.7)])
def test_the_fixed_length_path_is_the_rescaled_val_path(phi: float, alpha: float) -> None:
    opts = ContinuationOptions(milestones=MARKS)
    fixed = clamped_rod_path(5.0, phi, alpha, options=opts)
    val = slacken_path(phi, alpha, st_max=5.0, options=opts)
    assert fixed.meta["problem"] == "val" and fixed.meta["computed_as"] == "fixed_length"
    for st in MARKS:
        i = int(np.flatnonzero(np.abs(fixed["end_shortening"] - shortening(st)) < 1e-13)[0])
        j = int(np.flatnonzero(np.abs(val["st"] - st) < 1e-13)[0])
        T, Q = val["T"][j], val["Q"][j]
        assert abs(fixed["T_fixed"][i] - T * st**2) <= 1e-9 * (1 + abs(T * st**2))
        assert abs(fixed["Q_fixed"][i] - Q * st) <= 1e-9 * (1 + abs(Q * st))
        assert abs(fixed["T"][i] - T) <= 1e-9 * (1 + abs(T)) and abs(fixed["Q"][i] - Q) <= 1e-9 * (1 + abs(Q))
        assert fixed["stable"][i] == val["stable"][j] or (math.isnan(fixed["stable"][i])
                                                          and math.isnan(val["stable"][j]))
    np.testing.assert_allclose(fixed["st"], 1.0 / (1.0 - fixed["end_shortening"]), rtol=1e-15)
    assert fixed.meta["stop"][0]["message"].endswith("(st = 5)")


def test_every_row_is_a_val_equilibrium_by_its_own_residual() -> None:
    """The rows are re-integrated as VAL states (their unknowns, st, phi) when read back."""
    br = clamped_rod_path(3.0, 2.0)
    from valrod.equilibrium import shooting as sh
    from valrod.rod.problem import VAL

    for k in range(0, len(br), 5):
        u = br.unknowns[k]
        segments = (u.size - 6) // 13 + 1
        system = sh.Shooting(VAL, 1.0, segments, sh.Integration())
        ev = system.evaluate(u, {"st": float(br["st"][k]), "phi": float(br["phi"][k])}, None)
        assert ev.ok and system.scaled_norm(ev.residual, u) < 1e-9


def test_a_bad_st_max_is_refused() -> None:
    for bad in (1.0, 1.0000001, math.nan, math.inf, -3.0):
        with pytest.raises(ValueError, match=f"st_max must be a finite number > 1.01 .* got {bad!r}"):
            clamped_rod_path(bad)


def test_every_row_up_to_st_20_is_classified_and_reads_back(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Towards st = 20 the rescaled state's VAL residual exceeds tol by the integration's
    rounding (2e-10 at st = 17, found by the trial of issue 28): polished, it is an equilibrium
    by its own residual, and the rows keep their stability; the file reads back."""
    br = clamped_rod_path(20.0)
    assert set(br["stability_status"]) <= {"stable", "unstable", "marginal"}, set(br["stability_status"])
    assert br["st"][-1] == pytest.approx(20.0, rel=1e-12)
    np.testing.assert_allclose(br["T_fixed"], br["T"] * br["st"] ** 2, rtol=1e-9)
    from valrod.paths.branch import Branch

    br.to_csv(tmp_path / "c.csv")
    back = Branch.read_csv(tmp_path / "c.csv")
    np.testing.assert_array_equal(back["T_fixed"], br["T_fixed"])


def test_a_state_carries_its_problem_its_controls_and_its_outputs() -> None:
    """An equilibrium of either problem says which problem it solves, its controls (a mapping)
    and its outputs (a mapping) in that problem's scaling; as_val turns one into the other."""
    import valrod
    from valrod.equilibrium.solver import SolverOptions, equilibrium_from, solve_problem
    from valrod.rod.problem import FIXED_LENGTH
    from valrod.studies.clamped import as_val

    eq = valrod.solve(2.0, 0.0)
    assert eq.problem.key == "val" and eq.params == {"st": 2.0, "phi": 0.0}
    assert eq.outputs == {"Q": eq.Q, "T": eq.T}
    res = solve_problem(FIXED_LENGTH, {"d": 0.5, "phi": 0.0}, 1.0, options=SolverOptions())
    fixed = equilibrium_from(res, 1.0, SolverOptions(), FIXED_LENGTH)
    assert fixed.converged and fixed.problem is FIXED_LENGTH and fixed.params == {"d": 0.5, "phi": 0.0}
    assert math.isnan(fixed.st)  # the VAL control is not one of its controls
    val = as_val(fixed)
    assert val.converged and val.problem.key == "val" and val.st == 2.0
    assert fixed.outputs["T"] == pytest.approx(4.0 * val.T, rel=1e-14)  # T_l = T st^2
    assert val.T == pytest.approx(eq.T, rel=1e-9) and abs(val.Q) < 1e-9
