"""The branch reader checks what the files say, not only their format (issue 32, item 8).

Each test tampers with a branch that the CLI wrote (in a session directory, copied per
test) the way a hand edit or a mixed-up script would, and the reader refuses it in one line
that names the line (CSV line numbers count the header as line 1) and the column; `valrod
switch`, the command that reads branch files, exits 2 with that line. The identities checked
are the documented ones (docs/file-format.md, docs/topology.md): Tw = alpha Q st / (2 pi),
Lk = Tw + Wr with Lk - phi / (2 pi) a whole number, the clamped rod's T_fixed = T st^2;
and a handful of rows is re-integrated from its unknowns (st, phi and P against the state).
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from valrod.cli import main
from valrod.io.files import branch_files
from valrod.paths.branch import SAMPLE_ROWS, Branch, reduce_phi, sample_rows

DATA = Path(__file__).parent / "data"
RUNS = {  # name: the command that writes it
    "twist": ["twist", "--st", "2", "--phi-min", "-1", "--phi-max", "7"],  # Tw, Wr, Lk away from 0
    "pull": ["slacken", "--phi", "0", "--feed", "pull"],  # a branch point; stable and fold rule differ
    "slacken": ["slacken", "--phi", "3", "--st-max", "4"],  # st continued, Q != 0
    "clamped": ["clamped", "--st-max", "3", "--phi", "1"],  # end_shortening, T_fixed, Q_fixed
}


@pytest.fixture(scope="session")
def cli_branches(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The branches of RUNS, written by the CLI once per session; tests copy them."""
    d = tmp_path_factory.mktemp("branches")
    out = {}
    for name, args in RUNS.items():
        res = CliRunner().invoke(main, [*args, "--out", str(d / f"{name}.csv")])
        assert res.exit_code == 0, res.output
        out[name] = d / f"{name}.csv"
    return out


def _copy(src: Path, dest: Path) -> Path:
    for a, b in zip(branch_files(src), branch_files(dest / src.name)):
        shutil.copyfile(a, b)
    return dest / src.name


@pytest.fixture
def branch(cli_branches: dict[str, Path], tmp_path: Path) -> Callable[[str], Path]:
    return lambda name: _copy(cli_branches[name], tmp_path)


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


def _write(path: Path, rows: list[list[str]]) -> None:
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    path.write_text(buf.getvalue(), encoding="utf-8")


def _edit(path: Path, fn: Callable[[list[list[str]]], Any]) -> None:
    rows = _rows(path)
    fn(rows)
    _write(path, rows)


def _col(rows: list[list[str]], name: str) -> int:
    return rows[0].index(name)


def _set(path: Path, line: int, name: str, value: str) -> None:
    def fn(rows: list[list[str]]) -> None:
        rows[line - 1][_col(rows, name)] = value
    _edit(path, fn)


def _get(path: Path, line: int, name: str) -> str:
    rows = _rows(path)
    return rows[line - 1][_col(rows, name)]


def _rename(path: Path, a: str, b: str) -> None:
    """Swap the names of columns a and b in the header (the cells stay)."""
    def fn(rows: list[list[str]]) -> None:
        i, j = _col(rows, a), _col(rows, b)
        rows[0][i], rows[0][j] = b, a
    _edit(path, fn)


def _drop(path: Path, *names: str) -> None:
    def fn(rows: list[list[str]]) -> None:
        keep = [j for j, c in enumerate(rows[0]) if c not in names]
        rows[:] = [[r[j] for j in keep] for r in rows]
    _edit(path, fn)


def _sidecar(path: Path, fn: Callable[[dict[str, Any]], Any]) -> None:
    side = path.with_suffix(".json")
    d = json.loads(side.read_text())
    fn(d)
    side.write_text(json.dumps(d))


def _refused(path: Path, *words: str) -> str:
    """The reader's one error line, with every word in it; `valrod switch` exits 2 with it."""
    with pytest.raises(ValueError) as info:
        Branch.read_csv(path)
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 400, msg
    for w in words:
        assert w in msg, (w, msg)
    res = CliRunner().invoke(main, ["switch", str(path)])
    err = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(err) == 1 and msg in err[0], (res.exit_code, err)
    return msg


def _mid(path: Path) -> int:
    """A row the reader re-integrates on every read (the middle one of its sample)."""
    n = len(_rows(path)) - 1
    rows = sample_rows(n)
    return rows[len(rows) // 2]


# ------------------------------------------------------------------ identities between columns
def test_swapped_tw_and_wr_headers_are_refused_at_the_first_row_they_differ(branch: Any) -> None:
    p = branch("twist")
    rows = _rows(p)
    tw, wr = _col(rows, "Tw"), _col(rows, "Wr")
    first = next(k for k, r in enumerate(rows) if k and r[tw] != r[wr]) + 1
    _rename(p, "Tw", "Wr")
    _refused(p, f"line {first}: Tw = ", "alpha Q st / (2 pi)", "Tw and Wr columns swapped")


def test_a_tw_altered_in_one_row_is_named(branch: Any) -> None:
    p = branch("twist")
    _set(p, 9, "Tw", repr(float(_get(p, 9, "Tw")) + 1e-4))
    msg = _refused(p, "line 9: Tw = ", "is not alpha Q st / (2 pi)")
    assert "swapped" not in msg


def test_lk_that_is_not_tw_plus_wr_is_named(branch: Any) -> None:
    p = branch("twist")
    _set(p, 12, "Lk", repr(float(_get(p, 12, "Lk")) + 2.0))  # still a whole number from phi / 2 pi
    _refused(p, "line 12: Lk = ", "is not Tw + Wr")


def test_wr_and_lk_altered_together_leave_lk_off_a_whole_number(branch: Any) -> None:
    p = branch("twist")
    for c in ("Wr", "Lk"):
        _set(p, 14, c, repr(float(_get(p, 14, c)) + 0.25))
    _refused(p, "line 14: Lk - phi / (2 pi) = ", "not a whole number")


def test_an_lk_without_its_wr_is_named(branch: Any) -> None:
    p = branch("twist")
    _set(p, 5, "Wr", "")
    _refused(p, "line 5: Wr is empty but Lk = ")


def test_an_st_altered_in_one_row_of_a_path_in_st_is_named(branch: Any) -> None:
    p = branch("slacken")
    line = 8 if 8 - 2 not in sample_rows(len(_rows(p)) - 1) else 9  # found by Tw, not the sample
    _set(p, line, "st", repr(float(_get(p, line, "st")) + 1e-3))
    _refused(p, f"line {line}: st = ", "not an equilibrium at this st")


def test_an_st_altered_in_the_first_row_of_a_twist_path_names_that_row(branch: Any) -> None:
    p = branch("twist")
    _set(p, 2, "st", "2.001")
    _refused(p, "line 2: st = 2.001 differs from st = 2.0")


def test_the_clamped_rods_columns_follow_from_t_q_and_st(branch: Any) -> None:
    p = branch("clamped")
    _set(p, 7, "T_fixed", repr(float(_get(p, 7, "T_fixed")) * 1.001))
    _refused(p, "line 7: T_fixed = ", "T st^2")
    p = branch("clamped")
    _set(p, 4, "end_shortening", "0.5")
    _refused(p, "line 4: end_shortening = 0.5", "1 - 1/st")


# ------------------------------------------------------------------ rows re-evaluated from the unknowns
def test_an_st_altered_in_a_sampled_row_is_found_from_its_unknowns(branch: Any) -> None:
    p = branch("slacken")
    _drop(p, "Tw", "Wr", "Lk", "P")  # only the re-evaluation can tell
    line = _mid(p) + 2
    _set(p, line, "st", repr(float(_get(p, line, "st")) * 1.0001))
    _refused(p, f"line {line}: st = ", "not an equilibrium at this st", "slacken.unknowns.csv")


def test_a_phi_altered_in_a_sampled_row_is_found_from_its_unknowns(branch: Any) -> None:
    p = branch("twist")
    _drop(p, "Tw", "Wr", "Lk")
    line = _mid(p) + 2
    phi = float(_get(p, line, "phi")) + 0.01
    _set(p, line, "phi", repr(phi))
    _set(p, line, "phi_reduced", repr(reduce_phi(phi)))
    _refused(p, f"line {line}: phi = {phi!r} is not the turn of the sleeve", "rad (mod 4 pi)")


def test_a_phi_moved_by_2_pi_is_the_other_rotation_of_the_sleeve(branch: Any) -> None:
    p = branch("twist")
    _drop(p, "Tw", "Wr", "Lk")
    line = _mid(p) + 2
    phi = float(_get(p, line, "phi")) + 2 * math.pi
    _set(p, line, "phi", repr(phi))
    _set(p, line, "phi_reduced", repr(reduce_phi(phi)))
    _refused(p, f"line {line}: phi = {phi!r} is not the turn of the sleeve")


def test_a_pull_altered_in_a_sampled_row_is_named(branch: Any) -> None:
    p = branch("twist")
    line = _mid(p) + 2
    _set(p, line, "P", repr(float(_get(p, line, "P")) + 1e-3))
    _refused(p, f"line {line}: P = ", "F1(1) + W(1)")


def test_unknowns_altered_in_a_sampled_row_are_found(branch: Any) -> None:
    p = branch("twist")
    u = branch_files(p)[1]
    line = _mid(p) + 2
    _set(u, line, "u4", repr(float(_get(u, line, "u4")) + 1e-3))
    _refused(p, f"line {line}: the row's unknowns (twist.unknowns.csv line {line}) are not an equilibrium "
                "at st = 2.0")


# ------------------------------------------------------------------ stability
def test_swapped_stable_and_fold_rule_headers_are_refused(branch: Any) -> None:
    p = branch("pull")
    rows = _rows(p)
    s, f = _col(rows, "stable"), _col(rows, "stable_fold_rule")
    first = next(k for k, r in enumerate(rows) if k and r[s] != r[f]) + 1
    _rename(p, "stable", "stable_fold_rule")
    _refused(p, f"line {first}: stable = ", "stability_status is ",
             "stable and stable_fold_rule columns swapped")


def test_a_stable_flag_that_contradicts_its_status_is_named(branch: Any) -> None:
    p = branch("twist")
    assert _get(p, 6, "stability_status") == "stable"
    _set(p, 6, "stable", "0")
    msg = _refused(p, "line 6: stable = 0, but stability_status is 'stable'")
    assert "swapped" not in msg


def test_an_unknown_stability_status_is_named(branch: Any) -> None:
    p = branch("twist")
    _set(p, 6, "stability_status", "stabel")
    _refused(p, "line 6: stability_status = 'stabel' is not one of")


def test_a_fold_rule_disagreement_not_in_the_sidecar_is_named(branch: Any) -> None:
    p = branch("twist")
    _set(p, 10, "stable_fold_rule", "0")
    _refused(p, "line 10: stable = 1 and stable_fold_rule = 0 disagree", "stability_disagreements")


def test_a_listed_disagreement_that_is_none_is_named(branch: Any) -> None:
    p = branch("twist")
    _sidecar(p, lambda d: d.update(stability_disagreements=[3]))
    _refused(p, "line 5: ", "stability_disagreements lists row 3")


def test_a_special_points_stability_is_that_of_its_row(branch: Any) -> None:
    p = branch("pull")
    side = json.loads(p.with_suffix(".json").read_text())
    k, sp = next((k, sp) for k, sp in enumerate(side["special_points"]) if sp["kind"] == "endpoint")
    _sidecar(p, lambda d: d["special_points"][k].update(stable=not sp["stable"]))
    _refused(p, f"line {sp['index'] + 2}: stable = ", f"special point {k} (endpoint)")


# ------------------------------------------------------------------ special rows and stops
def test_a_row_marked_branch_point_without_a_sidecar_entry_is_named(branch: Any) -> None:
    p = branch("twist")
    _set(p, 11, "special", "branch_point")
    _refused(p, "line 11: special = 'branch_point'", "has no special point at row 9")


def test_an_unknown_stop_kind_is_named(branch: Any) -> None:
    p = branch("twist")
    _sidecar(p, lambda d: d["stop"][1].update(kind="gave_up"))
    _refused(p, "stop 1: unknown kind 'gave_up'", "bound")


def test_a_complete_path_cannot_have_stopped_short(branch: Any) -> None:
    p = branch("twist")
    _sidecar(p, lambda d: d["stop"][0].update(kind="max_points"))
    _refused(p, "complete is true, but stop 0 is max_points")


# ------------------------------------------------------------------ what still reads
def test_untampered_files_read_with_a_handful_of_rows_re_evaluated(
        cli_branches: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    from valrod.equilibrium import shooting

    calls: list[int] = []
    real = shooting.evaluate

    def counted(*args: Any, **kw: Any) -> Any:
        calls.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(shooting, "evaluate", counted)
    kinds = set()
    for name, p in cli_branches.items():
        calls.clear()
        br = Branch.read_csv(p)
        assert len(br) > SAMPLE_ROWS and 0 < len(calls) <= SAMPLE_ROWS, (name, len(calls))
        kinds |= {sp.kind for sp in br.special_points}
    assert {"branch_point", "endpoint", "Q_min"} <= kinds
    for old in ("twist_st2_30f868a.csv", "clamped_st3_30f868a.csv", "slacken_phi0_v010.csv"):
        assert len(Branch.read_csv(DATA / old).special_points) >= 1  # format 1, valrod 0.1.0


def test_a_file_with_a_branch_point_still_switches(cli_branches: dict[str, Path], tmp_path: Path) -> None:
    p = _copy(cli_branches["pull"], tmp_path)
    res = CliRunner().invoke(main, ["switch", str(p), "--json"])
    assert res.exit_code in (0, 1), res.output  # read and followed (1: the new path cut short)
    assert json.loads(res.stdout)["study"] == "branch_switch"


@pytest.mark.parametrize("which", [0, 1, 2])
def test_a_byte_order_mark_is_read(branch: Any, which: int) -> None:
    p = branch("twist")
    before = Branch.read_csv(p)
    f = branch_files(p)[which]
    f.write_bytes(b"\xef\xbb\xbf" + f.read_bytes())
    br = Branch.read_csv(p)
    np.testing.assert_array_equal(br["phi"], before["phi"])
    assert list(br.columns) == list(before.columns) and len(br.special_points) == len(before.special_points)
