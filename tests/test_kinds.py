"""Special-point kinds and stop reasons are enumerations that read and write as the strings
of the file formats."""

from __future__ import annotations

import json

import pytest

from valrod.io.output import to_json
from valrod.paths.branch import SpecialPoint
from valrod.paths.continuation import SPECIAL_KINDS, StopReason
from valrod.paths.kinds import Special, Stop


def test_kinds_are_their_file_strings() -> None:
    assert Special("fold") is Special.FOLD and Special.FOLD == "fold"
    assert json.loads(to_json({"kind": Stop.SAFETY_CAP}))["kind"] == "safety_cap"
    assert f"{Special.CONTACT_SPREADS}" == "contact_spreads"
    assert set(SPECIAL_KINDS) <= set(Special)


def test_unknown_kinds_are_refused_naming_the_value() -> None:
    with pytest.raises(ValueError, match="'folded'"):
        StopReason("folded", "a misspelt stop")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="'Qmax'"):
        SpecialPoint(kind="Qmax", index=0, st=2.0, phi=0.0, Q=0.0, T=0.0,  # type: ignore[arg-type]
                     stable=None, status="converged", arclength=0.0)


def test_which_stops_leave_a_complete_path() -> None:
    complete = {s for s in Stop if s.complete}
    assert complete == {Stop.BOUND, Stop.PLANAR, Stop.MAX_FORCE, Stop.CONTACT_LOST, Stop.SECOND_CONTACT,
                        Stop.BEND_RADIUS, Stop.CONTACT_SPREADS, Stop.CONTACT_AT_END, Stop.SYMMETRIC}
    assert not any(s.complete for s in (Stop.MAX_POINTS, Stop.SAFETY_CAP, Stop.INTERRUPTED,
                                        Stop.STEP_TOO_SMALL, Stop.LOCATE_FAILED))
    assert StopReason("bound", "reached it").kind is Stop.BOUND  # type: ignore[arg-type]
