"""Branch files, format 2 (issue 10, docs/file-format.md): the CSV keeps the columns an engineer
reads, whole numbers as whole numbers, phi also reduced to (-2 pi, 2 pi]; the solver unknowns
live in PATH.unknowns.csv, matched row by row; the sidecar says format_version 3. Any branch
round-trips bit for bit; old files load; every broken file is one line naming file and line."""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from valrod.cli import main
from valrod.io.files import branch_files, unknowns_of
from valrod.paths.branch import (
    FORMAT_VERSION,
    INTEGER_COLUMNS,
    ROW_COLUMNS,
    Branch,
    SpecialPoint,
    reduce_phi,
)

DATA = Path(__file__).parent / "data"
TWIST_V1 = DATA / "twist_st2_30f868a.csv"  # format 1, written by main at 30f868a
CLAMPED_V1 = DATA / "clamped_st3_30f868a.csv"
KINDS = ["fold", "branch_point", "Q_max", "Q_min", "T_max", "T_min", "planar", "endpoint"]
TWO_PI, FOUR_PI = 2 * math.pi, 4 * math.pi


# ------------------------------------------------------------------ phi reduced
@pytest.mark.parametrize("phi, want", [
    (0.0, 0.0), (1.0, 1.0), (TWO_PI, TWO_PI), (-TWO_PI, TWO_PI), (FOUR_PI, 0.0), (3 * math.pi, -math.pi),
    (-3 * math.pi, math.pi), (27.14, 27.14 - 2 * FOUR_PI), (-27.14, -27.14 + 2 * FOUR_PI),
    (np.nextafter(TWO_PI, 10.0), np.nextafter(TWO_PI, 10.0) - FOUR_PI)])
def test_reduce_phi_values(phi: float, want: float) -> None:
    r = reduce_phi(phi)
    assert isinstance(r, float) and math.isclose(r, want, rel_tol=0, abs_tol=1e-14), (phi, r, want)
    assert -TWO_PI < r <= TWO_PI


@seed(1)
@settings(max_examples=300, deadline=None)
@given(phi=st.floats(-1e12, 1e12))
def test_reduce_phi_is_a_whole_number_of_4pi_periods_into_the_half_open_range(phi: float) -> None:
    r = reduce_phi(phi)
    assert -TWO_PI < r <= TWO_PI
    k = (phi - r) / FOUR_PI
    assert abs(k - round(k)) <= 1e-9 * max(1.0, abs(k))
    np.testing.assert_array_equal(reduce_phi(np.array([phi, phi])), [r, r])
    assert math.isnan(reduce_phi(math.inf)) and math.isnan(reduce_phi(math.nan))


# ------------------------------------------------------------------ what the files look like
@pytest.fixture
def written(tmp_path: Path) -> Path:
    """A format 1 file (a twist path at st = 2, with phi < 0) rewritten in format 2."""
    br = Branch.read_csv(TWIST_V1)
    br.to_csv(tmp_path / "b.csv")
    return tmp_path / "b.csv"


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


def test_the_csv_has_the_columns_an_engineer_reads_and_whole_numbers_as_such(written: Path) -> None:
    rows = _rows(written)
    assert tuple(rows[0]) == ROW_COLUMNS  # and no u0..u31
    for r in rows[1:]:
        d = dict(zip(rows[0], r))
        for c in (*INTEGER_COLUMNS, "stable", "stable_fold_rule"):
            assert d[c] == "" or d[c].lstrip("-").isdigit(), (c, d[c])
        assert float(d["phi_reduced"]) == reduce_phi(float(d["phi"]))
    assert [r[0] for r in rows[1:4]] == ["-7", "-6", "-5"]  # the phi < 0 half has negative steps
    assert {r[12] for r in rows[1:]} == {"3"}  # segments
    side = json.loads(written.with_suffix(".json").read_text())
    assert side["format_version"] == FORMAT_VERSION == 3 and list(side)[0] == "format_version"


def test_the_unknowns_file_matches_the_csv_row_by_row(written: Path) -> None:
    br = Branch.read_csv(written)
    rows = _rows(unknowns_of(written))
    assert rows[0] == ["step", "segments", *(f"u{k}" for k in range(32))]
    assert len(rows) == len(br) + 1
    for i, r in enumerate(rows[1:]):
        assert r[0] == _rows(written)[i + 1][0] and r[1] == "3"
        assert [float(v) for v in r[2:]] == list(br.unknowns[i])
    assert branch_files(written) == (written, written.parent / "b.unknowns.csv", written.with_suffix(".json"))


def test_extra_columns_of_a_study_follow_the_standard_ones(tmp_path: Path) -> None:
    br = Branch.read_csv(CLAMPED_V1)
    br.to_csv(tmp_path / "c.csv")
    header = _rows(tmp_path / "c.csv")[0]
    assert header == [*ROW_COLUMNS, "end_shortening", "T_fixed", "Q_fixed"]
    back = Branch.read_csv(tmp_path / "c.csv")
    np.testing.assert_array_equal(back["T_fixed"], br["T_fixed"])


def test_study_branches_have_the_topology_columns_and_old_files_do_not(tmp_path: Path) -> None:
    """Tw, Wr, Lk, thickness (asked for) and P follow the standard columns of a study's file
    (Wr blank where the writhe is undefined) and read back bit for bit; files from before
    them load without them; without thickness=True or a radius there is no thickness."""
    from valrod.geometry.topology import columns
    from valrod.studies import twist_path

    br = twist_path(2.0, phi_min=-1.0, phi_max=1.0, classify=False, thickness=True)
    br.columns["Wr"][1] = br.columns["Lk"][1] = math.nan  # as at a crossing (Lk = Tw + Wr is blank too)
    br.to_csv(tmp_path / "t.csv")
    header = _rows(tmp_path / "t.csv")[0]
    assert header == [*ROW_COLUMNS, "Tw", "Wr", "Lk", "thickness", "P"]
    assert _rows(tmp_path / "t.csv")[2][header.index("Wr")] == ""
    back = Branch.read_csv(tmp_path / "t.csv")
    for c in ("Tw", "Wr", "Lk", "thickness", "P"):
        np.testing.assert_array_equal(back[c], br[c])
    np.testing.assert_allclose(back["Lk"][2:], columns([br.equilibrium(i) for i in range(2, len(br))])["Lk"],
                               atol=1e-10)
    for old in (TWIST_V1, CLAMPED_V1):
        assert not {"Tw", "Wr", "Lk", "thickness", "P"} & set(Branch.read_csv(old).columns)
    assert "thickness" not in twist_path(2.0, phi_min=-0.5, phi_max=0.5, classify=False).columns


def test_a_row_of_a_rewritten_old_file_re_solves_in_place(written: Path) -> None:
    old = Branch.read_csv(TWIST_V1)
    back = Branch.read_csv(written)
    for i in (0, 8, len(back) - 1):
        eq = back.equilibrium(i)
        assert eq.converged and eq.iterations <= 1, (i, eq.message)
        assert abs(eq.Q - old["Q"][i]) < 1e-9 and abs(eq.T - old["T"][i]) < 1e-9 * abs(old["T"][i])


def test_phi_reduced_is_computed_from_phi_not_stored(written: Path) -> None:
    br = Branch.read_csv(written)
    assert "phi_reduced" not in br.columns
    np.testing.assert_array_equal(br["phi_reduced"], reduce_phi(br["phi"]))
    br.columns["phi"] = br.columns["phi"] + FOUR_PI  # one period on: the same states
    np.testing.assert_allclose(br.phi_reduced, reduce_phi(br["phi"] - FOUR_PI), atol=1e-14)


def test_switch_reads_and_writes_format_2(tmp_path: Path) -> None:
    src = tmp_path / "slacken.csv"
    Branch.read_csv(DATA / "slacken_phi0_v010.csv").to_csv(src)
    res = CliRunner().invoke(main, ["switch", str(src), "--out", str(tmp_path / "b1.csv")])
    assert res.exit_code == 0, res.output
    b1 = Branch.read_csv(tmp_path / "b1.csv")
    assert len(b1) > 5 and (tmp_path / "b1.unknowns.csv").is_file()


# ------------------------------------------------------------------ round trip, any branch
_finite = st.floats(allow_nan=False, allow_infinity=False)
_flag = st.sampled_from([1.0, 0.0, math.nan])
_text = st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12)
_EXTRA = ["end_shortening", "T_fixed", "Q_fixed", "a note (x, y)"]


@st.composite
def branches(draw: st.DrawFn) -> Branch:
    n = draw(st.integers(0, 10))
    parameter = draw(st.sampled_from(["phi", "st"]))
    fixed = draw(_finite)
    moving = [draw(_finite) for _ in range(n)]
    phi, st_ = (moving, [fixed] * n) if parameter == "phi" else ([fixed] * n, moving)
    first = draw(st.integers(-10**6, 10**6))
    segments = [draw(st.integers(1, 4)) for _ in range(n)]
    Q, T = [draw(_finite) for _ in range(n)], [draw(_finite) for _ in range(n)]
    unknowns = []
    for i, seg in enumerate(segments):
        u = np.array(draw(st.lists(_finite, min_size=6 + 13 * (seg - 1), max_size=6 + 13 * (seg - 1))))
        u[0], u[3] = T[i], Q[i]
        unknowns.append(u)
    special = [draw(st.sampled_from(["", "", *KINDS])) for _ in range(n)]
    cols: dict[str, np.ndarray] = {
        "step": np.arange(n, dtype=float) + first,
        "arclength": np.array([draw(_finite) for _ in range(n)]),
        "phi": np.array(phi, dtype=float), "st": np.array(st_, dtype=float),
        "Q": np.array(Q, dtype=float), "T": np.array(T, dtype=float),
        "iterations": np.array([draw(st.integers(0, 60)) for _ in range(n)], dtype=float),
        "step_size": np.array([draw(_finite) for _ in range(n)]),
        "stable": np.array([draw(_flag) for _ in range(n)]),
        "stable_fold_rule": np.array([draw(_flag) for _ in range(n)]),
        "special": np.array(special, dtype=object),
        "segments": np.array(segments, dtype=float),
        "stability_status": np.array([draw(_text) for _ in range(n)], dtype=object),
    }
    for name in draw(st.lists(st.sampled_from(_EXTRA), unique=True, max_size=3)):
        cols[name] = np.array([draw(st.floats()) for _ in range(n)])  # nan and inf too
    specials = []
    for i, kind in enumerate(special):
        if kind:
            bracket = draw(st.none() | st.tuples(_finite, _finite))
            info = draw(st.sampled_from([{}, {"loop": True}, {"direction": "phi < 0", "period": 1}]))
            specials.append(SpecialPoint(
                kind=kind, index=i, st=st_[i], phi=phi[i], Q=Q[i], T=T[i],
                stable=draw(st.sampled_from([True, False, None])),
                status=draw(st.sampled_from(["converged", "bracketed"])),
                arclength=float(cols["arclength"][i]), bracket=bracket, info=dict(info)))
    inputs = draw(st.sampled_from([{}, {"alpha": None}, {"fixed": None}]))
    alpha = draw(st.floats(1e-6, 1e6))
    if "alpha" in inputs:
        inputs = {"alpha": alpha}
    if "fixed" in inputs:
        inputs = {"st" if parameter == "phi" else "phi": fixed}
    meta = {"study": "custom", "inputs": inputs, "complete": draw(st.booleans()),
            "stop": [{"kind": "bound", "message": draw(_text)}]}
    return Branch(parameter=parameter, alpha=alpha, columns=cols, unknowns=unknowns,
                  special_points=specials, meta=meta)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype == object or b.dtype == object:
        return a.dtype == b.dtype and list(a) == list(b)
    a, b = np.asarray(a, float), np.asarray(b, float)
    nan = np.isnan(a)
    return bool(a.shape == b.shape and np.array_equal(nan, np.isnan(b))
                and np.array_equal(a[~nan].view(np.uint64), b[~nan].view(np.uint64)))


@seed(11)
@settings(max_examples=80, deadline=None)
@given(br=branches())
def test_any_branch_round_trips_bit_for_bit(br: Branch) -> None:
    with tempfile.TemporaryDirectory() as d:
        path, side = br.to_csv(Path(d) / "b.csv")
        back = Branch.read_csv(path)
        again = Path(d) / "again.csv"
        back.to_csv(again)
        for a, b in zip(branch_files(path), branch_files(again)):  # and writes the same bytes again
            assert a.read_bytes() == b.read_bytes(), a.name
    assert back.parameter == br.parameter and back.alpha == br.alpha and len(back) == len(br)
    assert list(back.columns) == [c for c in ROW_COLUMNS if c in br.columns] + [
        c for c in br.columns if c not in ROW_COLUMNS]
    for c, col in br.columns.items():
        assert _same_bits(back.columns[c], col), c
    assert len(back.unknowns) == len(br.unknowns)
    for u, v in zip(back.unknowns, br.unknowns):
        assert _same_bits(u, v)
    assert [p.to_dict() for p in back.special_points] == [p.to_dict() for p in br.special_points]
    assert back.meta == br.meta


# ------------------------------------------------------------------ broken format 2 files
def _edit_csv(path: Path, fn: Any) -> None:
    rows = fn(_rows(path))
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    path.write_text(buf.getvalue())


def _set(rows: list[list[str]], i: int, col: str, value: str) -> list[list[str]]:
    rows = copy.deepcopy(rows)
    rows[i][rows[0].index(col)] = value
    return rows


def _side(path: Path, **kw: Any) -> None:
    side = path.with_suffix(".json")
    d = json.loads(side.read_text())
    d.update(kw)
    side.write_text(json.dumps(d))


def _side_without(path: Path, key: str) -> None:
    side = path.with_suffix(".json")
    d = json.loads(side.read_text())
    del d[key]
    side.write_text(json.dumps(d))


def _drop_col(rows: list[list[str]], col: str) -> list[list[str]]:
    j = rows[0].index(col)
    return [r[:j] + r[j + 1:] for r in rows]


U = "b.unknowns.csv"
BROKEN: dict[str, tuple[Any, str, str]] = {
    # name: (edit of the files at p = b.csv, the file named, words in the message)
    "unknowns missing": (lambda p: unknowns_of(p).unlink(), "b.csv", "unknowns file"),
    "unknowns a directory": (lambda p: (unknowns_of(p).unlink(), unknowns_of(p).mkdir()), "b.csv",
                             "is a directory"),
    "unknowns empty": (lambda p: unknowns_of(p).write_text(""), U, "line 1: empty file"),
    "unknowns header": (lambda p: _edit_csv(unknowns_of(p), lambda r: [["row", *r[0][1:]], *r[1:]]),
                        U, "line 1: not a valrod unknowns file"),
    "unknowns header gap": (lambda p: _edit_csv(unknowns_of(p), lambda r: _drop_col(r, "u7")), U,
                            "line 1: column 10 is 'u8', expected u7"),
    "unknowns row lost": (lambda p: _edit_csv(unknowns_of(p), lambda r: r[:-1]), U,
                          "line 21: the file ends after 19 rows, b.csv has 20"),
    "unknowns row added": (lambda p: _edit_csv(unknowns_of(p), lambda r: [*r, r[-1]]), U,
                           "line 22: more rows than the 20 rows of b.csv"),
    "unknowns rows swapped": (lambda p: _edit_csv(unknowns_of(p), lambda r: [*r[:3], r[4], r[3], *r[5:]]),
                              U, "line 4: step = '-4', but b.csv line 4 has step = -5"),
    "unknowns segments": (lambda p: _edit_csv(unknowns_of(p), lambda r: _set(r, 5, "segments", "2")), U,
                          "line 6: segments = '2', but b.csv line 6 has segments = 3"),
    "unknowns text": (lambda p: _edit_csv(unknowns_of(p), lambda r: _set(r, 5, "u9", "abc")), U,
                      "line 6: unknown u9 'abc' is not a number"),
    "unknowns nan": (lambda p: _edit_csv(unknowns_of(p), lambda r: _set(r, 5, "u9", "nan")), U,
                     "line 6: unknown u9 = nan must be finite"),
    "unknowns short row": (lambda p: _edit_csv(unknowns_of(p), lambda r: [*r[:2], r[2][:-1], *r[3:]]), U,
                           "line 3: 33 fields, the header has 34"),
    "unknowns of another run": (lambda p: _edit_csv(unknowns_of(p), lambda r: _set(r, 4, "u0", "-12.5")),
                                "b.csv", "line 5: Q = "),
    "phi_reduced edited": (lambda p: _edit_csv(p, lambda r: _set(r, 3, "phi_reduced", "0.5")), "b.csv",
                           "line 4: phi_reduced = '0.5' is not phi = "),
    "phi_reduced missing": (lambda p: _edit_csv(p, lambda r: _drop_col(r, "phi_reduced")), "b.csv",
                            "line 1: not a valrod branch file: column phi_reduced is missing"),
    "column twice": (lambda p: _edit_csv(p, lambda r: [[*x, x[1]] for x in r]), "b.csv",
                     "line 1: column 'phi' appears twice"),
    "unnamed column": (lambda p: _edit_csv(p, lambda r: [[*r[0], ""], *[[*x, "1"] for x in r[1:]]]), "b.csv",
                       "line 1: column 15 has no name"),
    "format 1 csv, format 2 sidecar": (lambda p: shutil.copy(TWIST_V1, p), "b.csv",
                                       "column 'u0': in branch file format 3 the unknowns are in "
                                       "b.unknowns.csv"),
    "format 2 csv, format 1 sidecar": (lambda p: _side(p, format_version=1), "b.csv",
                                       "line 1: not a valrod branch file (header must start with"),
    "segments 3.5": (lambda p: _edit_csv(p, lambda r: _set(r, 2, "segments", "3.5")), "b.csv",
                     "line 3: segments = '3.5' must be a whole number"),
    "iterations -1": (lambda p: _edit_csv(p, lambda r: _set(r, 2, "iterations", "-1")), "b.csv",
                      "line 3: iterations must be a whole number >= 0"),
    "stable 2": (lambda p: _edit_csv(p, lambda r: _set(r, 2, "stable", "2")), "b.csv",
                 "line 3: stable = '2' must be 1, 0 or empty"),
    "csv row lost": (lambda p: _edit_csv(p, lambda r: r[:-1]), "b.csv",
                     "line 21: the file ends after 19 rows, b.json says points = 20"),
    "format_version 4": (lambda p: _side(p, format_version=4), "b.json",
                         "written in branch file format 4; this valrod"),
    "format 3, no problem": (lambda p: _side_without(p, "problem"), "b.json",
                             "has no 'problem' (a sidecar of format 3 names the problem its rows solve"),
    "problem unknown": (lambda p: _side(p, problem="cantilever"), "b.json",
                        "problem 'cantilever' is not one this valrod knows (val, fixed_length)"),
    "problem fixed_length": (lambda p: _side(p, problem="fixed_length"), "b.json",
                             "its rows are states of the fixed-length clamped rod; branch files hold"),
    "format_version text": (lambda p: _side(p, format_version="2"), "b.json",
                            "format_version must be a whole number >= 1, not '2'"),
    "format_version true": (lambda p: _side(p, format_version=True), "b.json", "format_version must be"),
    "format_version 0": (lambda p: _side(p, format_version=0), "b.json", "format_version must be"),
}


@pytest.mark.parametrize("name", list(BROKEN))
def test_each_broken_format_2_file_is_one_error_line(written: Path, name: str) -> None:
    edit, named, words = BROKEN[name]
    edit(written)
    with pytest.raises(ValueError) as info:
        Branch.read_csv(written)
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 400, msg
    assert str(written.parent / named) in msg and words in msg, msg
    res = CliRunner().invoke(main, ["switch", str(written)])
    err = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(err) == 1 and err[0].startswith("valrod switch: error: "), err


def test_the_unknowns_file_is_not_a_branch_csv(written: Path) -> None:
    with pytest.raises(ValueError, match=r"b\.unknowns\.csv is the unknowns file of a branch; give "
                                         r"the branch CSV beside it \(b\.csv\)"):
        Branch.read_csv(unknowns_of(written))


@pytest.mark.parametrize("ok", ["columns reordered", "no stability_status", "extra column",
                                "no format_version", "format 2 without problem"])
def test_still_valid_format_2_files_load(written: Path, ok: str) -> None:
    before = Branch.read_csv(written)
    if ok == "columns reordered":  # read by name
        _edit_csv(written, lambda r: [x[::-1] for x in r])
    elif ok == "no stability_status":
        _edit_csv(written, lambda r: _drop_col(r, "stability_status"))
    elif ok == "extra column":
        _edit_csv(written, lambda r: [[*r[0], "load_case"], *[[*x, "2"] for x in r[1:]]])
    elif ok == "format 2 without problem":  # a sidecar of format 2 may leave the problem out: VAL
        _side_without(written, "problem")
        _side(written, format_version=2)
    else:  # a format 1 sidecar (no version) beside format 1 rows: rewrite from the old file
        shutil.copy(TWIST_V1, written)
        side = json.loads(TWIST_V1.with_suffix(".json").read_text())
        written.with_suffix(".json").write_text(json.dumps(side))
    br = Branch.read_csv(written)
    assert len(br) == len(before) and br.meta["problem"] == "val"
    for c in ("step", "phi", "Q", "T", "stable", "segments"):
        np.testing.assert_array_equal(br[c], before[c])
    for u, v in zip(br.unknowns, before.unknowns, strict=True):
        np.testing.assert_array_equal(u, v)


# ------------------------------------------------------------------ docs/file-format.md
DOC = Path(__file__).parent.parent / "docs" / "file-format.md"


def test_the_format_doc_names_every_column_and_sidecar_key(written: Path) -> None:
    from valrod.io.output import SHAPE_COLUMNS

    doc = DOC.read_text()
    for c in (*ROW_COLUMNS, "end_shortening", "T_fixed", "Q_fixed", "Tw", "Wr", "Lk"):
        assert f"| `{c}` |" in doc, c
    for key in json.loads(written.with_suffix(".json").read_text()):
        assert f"| `{key}` |" in doc, key
    for key in json.loads(written.with_suffix(".json").read_text())["special_points"][0]:
        assert f"`{key}`" in doc, key
    assert "step,segments,u0,u1" in doc and ",".join(SHAPE_COLUMNS) in doc
    assert f"**{FORMAT_VERSION}**" in doc and "(-2 pi, 2 pi]" in doc


def test_the_format_doc_examples_run_as_written(capsys: pytest.CaptureFixture[str]) -> None:
    import re

    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 2
    scope: dict[str, Any] = {}
    for code in blocks:  # one session: the second block reads what the first wrote
        exec(compile(code, str(DOC), "exec"), scope)
    out = capsys.readouterr().out.splitlines()
    assert re.fullmatch(r"3 clamped_rod \d+ rows", out[0]) and out[1].startswith("0 1.01 "), out
    assert out[-1].endswith(" True"), out
    shutil.rmtree(scope["out"].parent)


# ------------------------------------------------------------------ hypothesis: mutated format 2 files
def _mutate_v2(data: st.DataObject, path: Path) -> None:
    for _ in range(data.draw(st.integers(1, 3))):
        target = data.draw(st.sampled_from([path, unknowns_of(path), path.with_suffix(".json")]))
        text = target.read_text()
        lines = text.splitlines(keepends=True)
        op = data.draw(st.sampled_from(["truncate", "delete_line", "dup_line", "swap_lines", "cell",
                                        "delete_col"]))
        if op == "truncate":
            text = text[: data.draw(st.integers(0, len(text)))]
        elif op in ("delete_line", "dup_line", "swap_lines") and len(lines) > 2:
            i = data.draw(st.integers(0, len(lines) - 2))
            if op == "delete_line":
                del lines[i]
            elif op == "dup_line":
                lines.insert(i, lines[i])
            else:
                lines[i], lines[i + 1] = lines[i + 1], lines[i]
            text = "".join(lines)
        elif op in ("cell", "delete_col") and target.suffix == ".csv" and len(lines) > 1:
            rows = list(csv.reader(lines))
            j = data.draw(st.integers(0, len(rows[0]) - 1))
            if op == "cell":
                i = data.draw(st.integers(0, len(rows) - 1))
                if j < len(rows[i]):
                    rows[i][j] = data.draw(st.sampled_from(["", "nan", "inf", "-1", "2.5", "x", "1e999",
                                                            "0"]))
            else:
                rows = [r[:j] + r[j + 1:] for r in rows]
            buf = io.StringIO()
            csv.writer(buf).writerows(rows)
            text = buf.getvalue()
        target.write_text(text)


@seed(12)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_mutated_format_2_files_are_read_or_refused_in_one_line(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "b.csv"
        Branch.read_csv(TWIST_V1).to_csv(path)
        _mutate_v2(data, path)
        try:
            br = Branch.read_csv(path)
        except ValueError as exc:
            msg = str(exc)
            assert "\n" not in msg and d in msg and len(msg) < 400, msg
        else:  # what loads is whole: every row has its unknowns, matched by step and segments
            assert len(br.unknowns) == len(br) and all(u.size == 6 + 13 * (int(s) - 1)
                                                       for u, s in zip(br.unknowns, br["segments"]))


def test_a_row_is_re_solved_with_the_settings_of_its_branch(tmp_path: Path) -> None:
    """Branch.equilibrium uses the solver settings the sidecar records, in any process."""
    from valrod.equilibrium.solver import SolverOptions
    from valrod.paths.continuation import ContinuationOptions
    from valrod.studies import twist_path

    tight = SolverOptions(tol=1e-12, rtol=1e-12, atol=1e-14)
    br = twist_path(2.0, both=False, phi_max=2.0, options=ContinuationOptions(solver=tight), classify=False,
                    topology=False)
    br.to_csv(tmp_path / "t.csv")
    back = Branch.read_csv(tmp_path / "t.csv")
    eq = back.equilibrium(len(back) // 2)
    assert eq.converged and eq.options.tol == 1e-12 and eq.options.rtol == 1e-12 and eq.residual <= 1e-12
    # a branch that records no settings re-solves with the defaults
    back.meta.pop("settings")
    assert back.equilibrium(1).options.tol == SolverOptions().tol
