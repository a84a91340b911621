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
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from valrod.cli import main
from valrod.io.files import branch_files
from valrod.paths.branch import Branch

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


# ------------------------------------------------------------------ identities between columns
def test_an_st_altered_in_the_first_row_of_a_twist_path_names_that_row(branch: Any) -> None:
    p = branch("twist")
    _set(p, 2, "st", "2.001")
    _refused(p, "line 2: st = 2.001 differs from st = 2.0")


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
