"""A twist path that turns back on itself is never reported as reaching D (issue 8).

At st = 1.05 the loop under T ~ 6400 slides along the rod at a stiffness below the
integration error of the Jacobian; the computed path passed its loop B, came back to it,
retraced the half O-B and stopped at its own start O, which the stopping rule took for D
(5 phi-folds reported instead of 2). ``ReturnToPlanar`` now calls that ``retraced``, and
``critical_values`` takes the values of such a path from its half O-B and the path's
symmetry about B, checked here against a path at st = 2 computed whole.
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace

import pytest

from valrod.studies import ReturnToPlanar, critical_values


@pytest.fixture(scope="module")
def path2(twist2_forward):
    return twist2_forward


def _rows(br):
    loop = next(sp for sp in br.special_points if sp.kind == "planar" and sp.info.get("loop"))
    return 0, loop.index, len(br) - 1


def _feed(rule, br, rows):
    for i in rows:
        r = rule(SimpleNamespace(eq=br.equilibrium(i)))
        if r is not None:
            return r
    return None


def test_the_whole_path_ends_at_D(path2) -> None:
    o, b, d = _rows(path2)
    assert path2.meta["stop"][0]["kind"] == "planar"
    assert abs(path2["phi"][d] - 4 * math.pi) < 1e-9
    r = _feed(ReturnToPlanar(), path2, [o, o + 5, b, b + 5, d])
    assert r is not None and r.kind == "planar"


def test_back_at_the_loop_after_leaving_it_is_retraced(path2) -> None:
    o, b, _ = _rows(path2)
    r = _feed(ReturnToPlanar(), path2, [o, o + 5, b, b + 3, b])
    assert r is not None and r.kind == "retraced" and "loop" in r.message


def test_the_loop_met_twice_in_one_visit_is_not_retraced(path2) -> None:
    # the located T_max and the phi = 2 pi milestone are the same loop, two rows apart
    o, b, d = _rows(path2)
    r = _feed(ReturnToPlanar(), path2, [o, b, b, d])
    assert r is not None and r.kind == "planar"


def test_back_at_the_start_after_the_loop_is_retraced(path2) -> None:
    o, b, _ = _rows(path2)
    r = _feed(ReturnToPlanar(), path2, [o, o + 5, b, b - 5, o])
    assert r is not None and r.kind == "retraced" and "start" in r.message


def test_a_retraced_path_is_completed_by_its_symmetry_about_the_loop(path2) -> None:
    whole = critical_values(path2)
    _, b, _ = _rows(path2)
    half = copy.deepcopy(path2)
    half.meta["stop"] = [{"kind": "retraced", "message": "the path came back to its loop"}]
    half.meta["complete"] = False
    # what the computed rows beyond B say must not matter: only O-B is read
    half.special_points = [sp for sp in half.special_points if sp.index <= b]
    c = critical_values(half)
    assert c["complete"] and "symmetry" in c["note"]
    assert whole["note"] is None
    assert c["Q_cr"] == pytest.approx(whole["Q_cr"], rel=1e-10)
    assert c["T_max"] == pytest.approx(whole["T_max"], rel=1e-10)
    assert len(c["phi_folds"]) == len(whole["phi_folds"]) == 2
    for f, g in zip(c["phi_folds"], whole["phi_folds"], strict=True):
        # the fold C computed on the whole path against the mirror image of A
        assert f["phi"] == pytest.approx(g["phi"], abs=1e-7)
        assert f["Q"] == pytest.approx(g["Q"], abs=1e-7)
        assert f["T"] == pytest.approx(g["T"], abs=1e-6)
    assert c["phi_folds"][1]["by_symmetry"] and "by_symmetry" not in c["phi_folds"][0]


def test_a_path_cut_short_before_its_loop_has_no_critical_values(path2) -> None:
    _, b, _ = _rows(path2)
    half = copy.deepcopy(path2)
    half.meta["stop"] = [{"kind": "retraced", "message": "the path came back to its start"}]
    half.meta["complete"] = False
    half.special_points = [sp for sp in half.special_points if sp.index < b]
    c = critical_values(half)
    assert not c["complete"] and c["Q_cr"] is None and "came back" in c["reason"]
