"""Files (issue 9): writes are whole or leave the earlier file byte-identical; --out rules are
checked before computing; branch and shape files are read strictly, as a whole, with one
error line naming the file, the line and the problem; nothing crashes with a traceback."""

from __future__ import annotations

import copy
import csv
import errno
import io
import json
import os
import shutil
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from valrod.cli import main
from valrod.io import files
from valrod.io.files import WriteError
from valrod.io.output import read_shape_csv, write_shape_csv
from valrod.paths.branch import Branch

DATA = Path(__file__).parent / "data"
# written by valrod 0.1.0 before issue 9: slacken --phi 0 --st-max 3.5 (format 1)
OLD = DATA / "slacken_phi0_v010"
# format 1 as main wrote it at 30f868a (stability_status; the clamped rod's extra columns)
OLD_FILES = [OLD, DATA / "twist_st2_30f868a", DATA / "clamped_st3_30f868a"]


def cli(*args: str) -> Any:
    """valrod in-process: (exit code, stdout, stderr lines); a traceback fails the test."""
    res = CliRunner().invoke(main, list(args))
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise AssertionError(f"valrod {' '.join(args)} raised {res.exception!r}") from res.exception
    return res.exit_code, res.stdout, [ln for ln in res.stderr.splitlines() if ln.strip()]


@pytest.fixture
def pair(tmp_path: Path) -> Path:
    """A copy of a branch pair written by valrod 0.1.0: tmp/b.csv + tmp/b.json."""
    shutil.copy(OLD.with_suffix(".csv"), tmp_path / "b.csv")
    shutil.copy(OLD.with_suffix(".json"), tmp_path / "b.json")
    return tmp_path / "b.csv"


def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): b"<dir>" if p.is_dir() else p.read_bytes() for p in sorted(d.rglob("*"))}


# ------------------------------------------------------------------ old files, round trip
def _fields(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("old", OLD_FILES, ids=lambda p: p.name)
def test_old_branch_files_still_load_and_rewrite_the_same_data(tmp_path: Path, old: Path) -> None:
    br = Branch.read_csv(old.with_suffix(".csv"))
    side = json.loads(old.with_suffix(".json").read_text())
    assert len(br) == side["points"] and br.meta["study"] == side["study"]
    assert [(p.kind, p.index) for p in br.special_points] == [(d["kind"], d["index"])
                                                                for d in side["special_points"]]
    assert all(u.size == 6 + 13 * (int(s) - 1) for u, s in zip(br.unknowns, br["segments"]))
    out = tmp_path / "again.csv"
    br.to_csv(out)
    # the same sidecar, now saying which file format it describes
    assert json.loads(out.with_suffix(".json").read_text()) == {"format_version": 3, "problem": "val", **side}
    # the same numbers in every column, each written as the old file wrote it or as a whole
    # number where the column is one (3, not 3.0); the unknowns in their own file
    old_rows, new_rows = _fields(old.with_suffix(".csv")), _fields(out)
    assert len(old_rows) == len(new_rows) == len(br)
    for o, n in zip(old_rows, new_rows):
        for c, v in o.items():
            if c[:1] == "u" and c[1:].isdigit():
                continue
            assert n[c] == v or float(n[c]) == float(v) and "." not in n[c], (c, v, n[c])
    unknown_rows = (tmp_path / "again.unknowns.csv").read_text().splitlines()
    for o, line in zip(old_rows, unknown_rows[1:]):
        us = [o[f"u{k}"] for k in range(6 + 13 * (int(float(o["segments"])) - 1))]
        assert line.split(",")[2:2 + len(us)] == us
    if "stability_status" not in old_rows[0]:
        assert list(br["stability_status"]) == [""] * len(br)  # a column the old file did not have
    again = Branch.read_csv(out)
    for c in br.columns:
        np.testing.assert_array_equal(again[c], br[c])
    for a, b in zip(again.unknowns, br.unknowns, strict=True):
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------ atomic writes
class _Disk:
    """Replaces files._open_tmp: the k-th file opened fails with ENOSPC after `after` chars
    (or at fsync if fail_fsync)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, fail_file: int, after: int = 0,
                 fail_fsync: bool = False) -> None:
        self.opened = 0
        real = files._open_tmp

        def opener(fd: int, binary: bool) -> Any:
            fh = real(fd, binary)
            self.opened += 1
            if self.opened != fail_file:
                return fh
            if fail_fsync:
                monkeypatch.setattr(os, "fsync", _enospc)
                return fh
            count = [0]
            write = fh.write

            def limited(data: Any) -> int:
                count[0] += len(data)
                if count[0] > after:
                    _enospc()
                return write(data)

            fh.write = limited  # type: ignore[method-assign]
            return fh

        monkeypatch.setattr(files, "_open_tmp", opener)


def _enospc(*_: Any) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _changed(br: Branch) -> Branch:
    new = copy.deepcopy(br)
    new.meta["study"] = "twist_elsewhere"
    new.columns["step_size"] = new.columns["step_size"] * 2
    return new


@pytest.mark.parametrize("fail_file, after, fail_fsync, named", [
    (1, 1500, False, "b.csv"),            # disk full in the middle of the CSV
    (1, 0, True, "b.csv"),                # fsync of the CSV fails
    (2, 5000, False, "b.unknowns.csv"),   # disk full in the middle of the unknowns
    (2, 0, True, "b.unknowns.csv"),       # fsync of the unknowns fails
    (3, 100, False, "b.json"),            # disk full in the middle of the sidecar
    (3, 0, True, "b.json"),               # fsync of the sidecar fails
])
def test_a_failed_branch_write_leaves_the_earlier_pair_byte_identical(
        pair: Path, monkeypatch: pytest.MonkeyPatch, fail_file: int, after: int, fail_fsync: bool,
        named: str) -> None:
    before = _snapshot(pair.parent)
    new = _changed(Branch.read_csv(pair))
    _Disk(monkeypatch, fail_file, after, fail_fsync)
    with pytest.raises(WriteError) as info:
        new.to_csv(pair)
    assert _snapshot(pair.parent) == before  # byte-identical, no fragment, no temporary file
    msg = str(info.value)
    assert msg == f"cannot write {pair.parent / named}: No space left on device"
    monkeypatch.undo()
    new.to_csv(pair)  # and once the disk has room the pair is replaced, consistently
    assert Branch.read_csv(pair).meta["study"] == "twist_elsewhere"


def test_a_failed_shape_write_leaves_the_earlier_file(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "shape.csv"
    s = np.linspace(0, 1, 50)
    states = np.zeros((50, 13))
    states[:, 6] = 1.0
    write_shape_csv(path, s, states)
    before = _snapshot(tmp_path)
    _Disk(monkeypatch, 1, after=300)
    with pytest.raises(WriteError, match=f"cannot write {path}: No space"):
        write_shape_csv(path, s * 2, states)
    assert _snapshot(tmp_path) == before


def test_cli_write_failure_is_one_line_naming_the_sidecar_exit_1(
        pair: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = _snapshot(pair.parent)
    _Disk(monkeypatch, 3, after=10)  # the CSV, the unknowns, then the sidecar
    code, _, err = cli("switch", str(pair), "--out", str(pair))
    assert code == 1 and len(err) == 1, err
    assert err[0] == f"valrod: error: cannot write {pair.with_suffix('.json')}: No space left on device"
    assert _snapshot(pair.parent) == before


def test_replacing_a_symlink_replaces_the_link_not_its_target(pair: Path) -> None:
    d = pair.parent
    elsewhere = d / "precious.csv"
    elsewhere.write_text("keep me\n")
    link = d / "link.csv"
    link.symlink_to(elsewhere)
    br = Branch.read_csv(pair)
    br.to_csv(link)
    ref = d / "ref.csv"
    br.to_csv(ref)
    assert elsewhere.read_text() == "keep me\n"
    assert not link.is_symlink() and link.read_bytes() == ref.read_bytes()


def test_new_files_get_the_usual_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        p = files.write_text(tmp_path / "a.json", "{}")
    finally:
        os.umask(old)
    assert (p.stat().st_mode & 0o777) == 0o644  # not mkstemp's 0600


# ------------------------------------------------------------------ --out rules
@pytest.fixture
def no_compute(monkeypatch: pytest.MonkeyPatch) -> None:
    """Bad --out must be refused before any computation starts."""
    import valrod.studies

    def boom(*a: Any, **k: Any) -> None:
        raise AssertionError("computation started")

    for name in ("twist_path", "slacken_path", "clamped_rod_path", "branch_from_point"):
        monkeypatch.setattr(valrod.studies, name, boom)
    monkeypatch.setattr("valrod.equilibrium.solver.solve", boom)


@pytest.mark.usefixtures("no_compute")
@pytest.mark.parametrize("cmd", [("twist", "--st", "2"), ("slacken", "--phi", "0"), ("clamped",),
                                 ("switch", str(OLD.with_suffix(".csv"))), ("solve", "--st", "2")])
@pytest.mark.parametrize("out, word", [("", "empty"), ("run.json", ".json"), ("RUN.JSON", ".json"),
                                       ("/dev/null", "device"), ("/dev/full", "device"),
                                       ("{tmp}/missing/x.csv", "does not exist"),
                                       ("{tmp}/x.csv", "is a directory")])
def test_bad_out_is_one_line_exit_2_before_computing(tmp_path: Path, cmd: tuple[str, ...], out: str,
                                                     word: str) -> None:
    (tmp_path / "x.json").mkdir()  # the sidecar would replace a directory
    if cmd[0] == "solve" and out == "{tmp}/x.csv":
        out = str(tmp_path / "d") + "/"
        (tmp_path / "d" / "shape.csv").mkdir(parents=True)  # the shape would replace a directory
    before = _snapshot(tmp_path)
    flag = "--shape" if cmd[0] == "solve" else "--out"
    code, stdout, err = cli(*cmd, flag, out.format(tmp=tmp_path))
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"valrod {cmd[0]}: error: {flag}") and word in err[0], err
    assert stdout == "" and _snapshot(tmp_path) == before
    assert not Path("/dev/null.json").exists()


@pytest.mark.usefixtures("no_compute")
@pytest.mark.parametrize("cmd", [("twist", "--st", "2"), ("slacken", "--phi", "0"), ("clamped",),
                                 ("switch", str(OLD.with_suffix(".csv")))])
@pytest.mark.parametrize("out, word", [("{tmp}/z.csv", "z.unknowns.csv is a directory"),
                                       ("{tmp}/run.unknowns.csv", "not an unknowns file")])
def test_bad_out_for_the_unknowns_file_is_one_line_exit_2(tmp_path: Path, cmd: tuple[str, ...], out: str,
                                                          word: str) -> None:
    (tmp_path / "z.unknowns.csv").mkdir()  # the unknowns would replace a directory
    before = _snapshot(tmp_path)
    code, stdout, err = cli(*cmd, "--out", out.format(tmp=tmp_path))
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"valrod {cmd[0]}: error: --out") and word in err[0], err
    assert stdout == "" and _snapshot(tmp_path) == before


def test_out_directory_rules(tmp_path: Path) -> None:
    code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", f"{tmp_path}/new/")
    assert code == 0, err
    three = ["branch.csv", "branch.json", "branch.unknowns.csv"]
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == three
    code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", str(tmp_path / "new"))
    assert code == 0, err  # an existing directory, without the slash
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == three
    code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", str(tmp_path / "run"))
    assert code == 0, err  # a name without .csv gets it: run.csv, run.unknowns.csv, run.json
    assert not (tmp_path / "run").exists()
    assert Branch.read_csv(tmp_path / "run.csv").meta["study"] == "slacken"
    assert (tmp_path / "run.json").is_file() and (tmp_path / "run.unknowns.csv").is_file()
    Branch.read_csv(tmp_path / "new" / "branch.csv")
    code, _, err = cli("solve", "--st", "2", "--shape", f"{tmp_path}/shapes/")
    assert code == 0, err
    assert read_shape_csv(tmp_path / "shapes" / "shape.csv")[0].size == 201
    # a chart writes several files beside its --out: the new directory is made for them too
    code, _, err = cli("chart", "--curves", "B1", "--alpha-min", "0.9", "--alpha-max", "1.1",
                       "--out", f"{tmp_path}/charts/a/")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "charts" / "a").iterdir()) == ["chart.json", "chart_B1.csv"]


_SHAPES_CMDS = [("twist", "--st", "2"), ("slacken", "--phi", "0"), ("clamped",),
                ("switch", str(OLD.with_suffix(".csv"))), ("critical", "--st", "2")]


@pytest.mark.usefixtures("no_compute")
@pytest.mark.parametrize("cmd", _SHAPES_CMDS, ids=lambda c: c[0])
@pytest.mark.parametrize("shapes, word", [
    ("", "the directory path is empty"),             # issue 32, item 12: not the current directory
    (" ", "the directory path is empty"),
    ("{tmp}/plain", "plain exists and is not a directory"),
    ("{tmp}/plain/x", "plain is not a directory"),    # issue 32, item 4: a regular file as parent
    ("{tmp}/plain/x/y/", "plain is not a directory"),
    ("/proc/valrod-shapes", "cannot write in directory /proc"),  # read-only, even for root
])
def test_bad_shapes_dir_is_one_line_exit_2_before_computing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cmd: tuple[str, ...], shapes: str,
        word: str) -> None:
    import valrod.studies

    monkeypatch.setattr(valrod.studies, "critical", lambda *a, **k: pytest.fail("computation started"))
    (tmp_path / "plain").write_text("not a directory\n")
    before = _snapshot(tmp_path)
    monkeypatch.chdir(tmp_path)
    code, stdout, err = cli(*cmd, "--shapes", shapes.format(tmp=tmp_path))
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"valrod {cmd[0]}: error: --shapes: ") and word in err[0], err
    assert stdout == "" and _snapshot(tmp_path) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only directory")
@pytest.mark.usefixtures("no_compute")
def test_a_read_only_shapes_dir_is_refused_before_computing(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for shapes in (ro, ro / "new"):
            code, _, err = cli("twist", "--st", "2", "--out", str(tmp_path / "b.csv"),
                               "--shapes", str(shapes))
            assert code == 2 and len(err) == 1 and "cannot write in directory" in err[0], err
    finally:
        ro.chmod(0o755)
    assert not (tmp_path / "b.csv").exists()


@pytest.mark.parametrize("cmd", [("slacken", "--phi", "0", "--st-max", "3.2", "--out", "{tmp}/b.csv"),
                                 ("slacken", "--phi", "0", "--st-max", "3.2", "--json"),
                                 ("critical", "--st", "2")], ids=["out", "json", "critical"])
def test_shapes_on_a_full_disk_keep_the_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             cmd: tuple[str, ...]) -> None:
    """Issue 32, item 4: --shapes on a full disk (the first shape file fails, the --out files
    have room) writes the path all the same and prints what was found; one error line naming
    the shape file, exit 1."""
    from valrod.io import output

    def full(path: Any, *_: Any) -> None:
        raise WriteError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(output, "write_shape_csv", full)
    args = [a.format(tmp=tmp_path) for a in cmd]
    code, stdout, err = cli(*args, "--shapes", str(tmp_path / "shp"))
    assert code == 1 and len(err) == 1, err
    assert err[0].startswith(f"valrod {cmd[0]}: error: --shapes: cannot write {tmp_path}/shp/"), err
    assert err[0].endswith(": No space left on device" + (f"; the path is written to {tmp_path}/b.csv"
                                                          if "--out" in cmd else "")), err
    assert stdout.strip(), "the summary is printed"
    if "--out" in cmd:
        br = Branch.read_csv(tmp_path / "b.csv")
        assert br.meta["complete"] and any(sp.kind == "branch_point" for sp in br.special_points)
    if "--json" in cmd:
        assert json.loads(stdout)["study"] == "slacken"


# ------------------------------------------------------------------ files valrod did not write
_BRANCH_CMDS = [("twist", "--st", "2"), ("slacken", "--phi", "0"), ("clamped",),
                ("switch", str(OLD.with_suffix(".csv")))]


@pytest.mark.usefixtures("no_compute")
@pytest.mark.parametrize("cmd", _BRANCH_CMDS, ids=lambda c: c[0])
@pytest.mark.parametrize("foreign", ["victim.csv", "victim.json", "victim.unknowns.csv"])
@pytest.mark.parametrize("out", ["victim.csv", "victim"])
def test_out_refuses_a_file_valrod_did_not_write(tmp_path: Path, cmd: tuple[str, ...], foreign: str,
                                                 out: str) -> None:
    """Issue 32, item 6: --out victim.csv replaced the user's victim.csv and victim.json
    without a word. Now any of the three files that exists and is not valrod's is refused
    before computing: one line naming it, exit 2, nothing changed."""
    content = {"victim.csv": "name,amount\nrent,1200\n", "victim.json": '{"mine": [1, 2]}\n',
               "victim.unknowns.csv": "step,notes\n"}[foreign]
    (tmp_path / foreign).write_text(content)
    before = _snapshot(tmp_path)
    code, stdout, err = cli(*cmd, "--out", str(tmp_path / out))
    assert code == 2 and len(err) == 1 and stdout == "", err
    assert err[0].startswith(f"valrod {cmd[0]}: error: --out: {tmp_path / foreign} exists and is not a "
                             "file valrod wrote"), err
    assert err[0].endswith("give --force to replace it"), err
    assert ("beside" in err[0]) == (foreign != "victim.csv"), err
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("foreign", ["victim.csv", "victim.json"])
def test_force_replaces_a_file_valrod_did_not_write(tmp_path: Path, foreign: str) -> None:
    (tmp_path / foreign).write_text("name,amount\nrent,1200\n")
    out = str(tmp_path / "victim.csv")
    code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", out, "--force")
    assert code == 0, err
    assert Branch.read_csv(tmp_path / "victim.csv").meta["study"] == "slacken"


def test_valrod_files_are_replaced_on_rerun(tmp_path: Path) -> None:
    """valrod's own files need no --force: a branch over itself, over another study's, over
    the old format-1 files of tests/data, over an empty file; a shape and a chart likewise."""
    out = tmp_path / "b.csv"
    for cmd in (("slacken", "--phi", "0", "--st-max", "3.2"), ("slacken", "--phi", "0", "--st-max", "3.3"),
                ("clamped", "--st-max", "2")):
        code, _, err = cli(*cmd, "--out", str(out))
        assert code == 0, err
    assert Branch.read_csv(out).meta["study"] == "clamped_rod"
    for old in OLD_FILES:
        shutil.copy(old.with_suffix(".csv"), tmp_path / "old.csv")
        shutil.copy(old.with_suffix(".json"), tmp_path / "old.json")
        code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", str(tmp_path / "old.csv"))
        assert code == 0, (old.name, err)
    (tmp_path / "empty.csv").touch()
    code, _, err = cli("slacken", "--phi", "0", "--st-max", "3.2", "--out", str(tmp_path / "empty.csv"))
    assert code == 0, err
    for _ in range(2):
        code, _, err = cli("solve", "--st", "2", "--shape", str(tmp_path / "shape.csv"))
        assert code == 0, err
        code, _, err = cli("chart", "--curves", "B1", "--alpha-min", "0.9", "--alpha-max", "1.1",
                           "--out", str(tmp_path / "c.csv"))
        assert code == 0, err


@pytest.mark.parametrize("name, text, valrods", [
    ("a.csv", "name,amount\nrent,1200\n", False),
    ("a.csv", "step,notes\n1,x\n", False),
    ("a.csv", "s,x,y,z\n0,0,0,0\n", False),            # a shape header must be the whole one
    ("a.csv", "\xff\xfe\x00step", False),
    ("a.json", '{"study": "mine"}', False),
    ("a.json", "[1, 2]", False),
    ("a.json", "{not json", False),
    ("a.csv", "", True),
])
def test_valrod_file_recognition(tmp_path: Path, name: str, text: str, valrods: bool) -> None:
    p = tmp_path / name
    p.write_bytes(text.encode("latin-1"))
    assert files.valrod_file(p) is valrods


def test_valrod_file_recognises_what_valrod_writes(tmp_path: Path) -> None:
    for old in OLD_FILES:  # written by earlier valrod versions
        assert files.valrod_file(old.with_suffix(".csv")) and files.valrod_file(old.with_suffix(".json"))
    br = Branch.read_csv(OLD.with_suffix(".csv"))
    br.to_csv(tmp_path / "b.csv")
    assert all(files.valrod_file(p) for p in files.branch_files(tmp_path / "b.csv"))
    code, _, err = cli("chart", "--curves", "B1", "--alpha-min", "0.9", "--alpha-max", "1.1",
                       "--out", str(tmp_path / "c.csv"), "--json")
    assert code == 0, err
    code, _, err = cli("solve", "--st", "2", "--shape", str(tmp_path / "s.csv"))
    assert code == 0, err
    for name in ("c.json", "c_B1.csv", "s.csv"):
        assert files.valrod_file(tmp_path / name), name
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "b.csv")
    assert files.valrod_file(link)
    (tmp_path / "dangling.csv").symlink_to(tmp_path / "nowhere.csv")
    assert not files.valrod_file(tmp_path / "dangling.csv")
    os.mkfifo(tmp_path / "c_Q_fold.csv")  # not read (it would block): not valrod's
    assert not files.valrod_file(tmp_path / "c_Q_fold.csv")
    for name in ("b.csv", "b.json"):  # a byte-order mark (an editor's save) is read past, as the reader does
        bom = tmp_path / f"bom_{name}"
        bom.write_bytes(b"\xef\xbb\xbf" + (tmp_path / name).read_bytes())
        assert files.valrod_file(bom), name


@pytest.mark.usefixtures("no_compute")
def test_solve_shape_and_chart_out_refuse_a_file_valrod_did_not_write(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from valrod.studies import chart as charts

    for name in ("chart", "chart_on_workers", "b1_curve"):
        monkeypatch.setattr(charts, name, lambda *a, **k: pytest.fail("computation started"))
    (tmp_path / "s.csv").write_text("my notes\n")
    (tmp_path / "c_P_fold_2.csv").write_text("my notes\n")  # a name one of its curves may take
    before = _snapshot(tmp_path)
    for cmd, foreign in ((("solve", "--st", "2", "--shape", str(tmp_path / "s")), "s.csv"),
                         (("chart", "--curves", "B1", "--out", str(tmp_path / "c.csv")), "c_P_fold_2.csv")):
        code, stdout, err = cli(*cmd)
        assert code == 2 and len(err) == 1 and stdout == "", err
        assert f"{tmp_path / foreign} exists and is not a file valrod wrote" in err[0], err
    assert _snapshot(tmp_path) == before


def test_shapes_refuse_a_file_valrod_did_not_write_and_keep_the_path(tmp_path: Path) -> None:
    """A shape file that valrod did not write is not replaced (its name is known only
    after computing): one line, exit 2, no shape written, the --out path written."""
    cmd = ("slacken", "--phi", "0", "--st-max", "3.2")
    code, _, err = cli(*cmd, "--shapes", str(tmp_path / "first"))
    assert code == 0, err
    names = sorted(p.name for p in (tmp_path / "first").iterdir())
    assert names
    shp = tmp_path / "shp"
    shp.mkdir()
    (shp / names[-1]).write_text("my notes\n")
    code, stdout, err = cli(*cmd, "--out", str(tmp_path / "b.csv"), "--shapes", str(shp))
    assert code == 2 and len(err) == 1 and stdout.strip(), err
    assert f"--shapes: {shp / names[-1]} exists and is not a file valrod wrote" in err[0], err
    assert err[0].endswith(f"the path is written to {tmp_path / 'b.csv'}"), err
    assert [p.name for p in shp.iterdir()] == [names[-1]] and (shp / names[-1]).read_text() == "my notes\n"
    assert Branch.read_csv(tmp_path / "b.csv").meta["study"] == "slacken"
    code, _, err = cli(*cmd, "--shapes", str(shp), "--force")
    assert code == 0, err
    assert sorted(p.name for p in shp.iterdir()) == names


def test_help_states_the_out_rules() -> None:
    for cmd in ("twist", "slacken", "switch", "clamped"):
        _, out, _ = cli(cmd, "--help")
        flat = " ".join(out.split())
        assert ".json" in flat and "directory" in flat and "device" in flat, cmd
    _, out, _ = cli("solve", "--help")
    assert "shape.csv" in " ".join(out.split())


# ------------------------------------------------------------------ standard output
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_stdout_on_a_full_disk_is_one_line_exit_1() -> None:
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "valrod.cli", "solve", "--st", "2"], stdout=full,
                           stderr=subprocess.PIPE, text=True, timeout=120)
    assert p.returncode == 1, p.stderr
    assert p.stderr.strip() == "valrod: error: cannot write to standard output: No space left on device"


def test_stdout_into_a_closed_pipe_is_one_line_exit_1() -> None:
    p = subprocess.Popen([sys.executable, "-m", "valrod.cli", "solve", "--st", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # like `| head` exiting before valrod writes
    err = p.stderr.read()
    assert p.wait(timeout=120) == 1, err
    assert err.strip().startswith("valrod: error: cannot write to standard output") and "Traceback" not in err


_CLOSED_STDOUT_CASES = [
    (["solve", "--st", "2", "--phi", "1", "--shape", "s.csv"], ["s.csv"]),
    (["twist", "--st", "2", "--out", "t.csv"], ["t.csv", "t.json"]),
    (["critical", "--st", "2", "--json"], []),  # critical has no --out
    (["chart", "--st-min", "1.8", "--st-max", "2.4", "--at", "2", "--seed-at", "2", "--curves", "Q_fold",
      "--workers", "1", "--out", "ch.csv"], ["ch.json"]),
    (["sweep", "solve", "--st", "2", "--phi", "0", "0.5", "--out", "sw", "--workers", "1"],
     ["sw/results.csv"]),
]


@pytest.mark.parametrize(("args", "written"), _CLOSED_STDOUT_CASES,
                         ids=[args[0] for args, _ in _CLOSED_STDOUT_CASES])
def test_closed_stdout_exits_quietly_with_the_files_written(tmp_path: Path, args: list[str],
                                                            written: list[str]) -> None:
    """``valrod ... >&-``: stdout is not open at all (Python's sys.stdout is None), not /dev/null."""
    p = subprocess.run([sys.executable, "-m", "valrod", *args], cwd=tmp_path, stdin=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True, timeout=300, preexec_fn=lambda: os.close(1))
    assert p.returncode in (0, 120), p.stderr
    assert "Traceback" not in p.stderr and "Error" not in p.stderr, p.stderr
    for name in written:
        assert (tmp_path / name).is_file(), name


# ------------------------------------------------------------------ strict readers
def _lines(pair: Path) -> list[str]:
    return pair.read_text().splitlines(keepends=True)


def _side(pair: Path) -> dict[str, Any]:
    return json.loads(pair.with_suffix(".json").read_text())


def _put(pair: Path, lines: list[str] | None = None, side: Any = None, raw_side: str | None = None) -> None:
    if lines is not None:
        pair.write_text("".join(lines))
    if side is not None:
        pair.with_suffix(".json").write_text(json.dumps(side))
    if raw_side is not None:
        pair.with_suffix(".json").write_text(raw_side)


def _cell(lines: list[str], i: int, col: str, value: str) -> list[str]:
    header = next(csv.reader([lines[0]]))
    row = next(csv.reader([lines[i]]))
    row[header.index(col)] = value
    buf = io.StringIO()
    csv.writer(buf).writerow(row)
    return [*lines[:i], buf.getvalue(), *lines[i + 1:]]


def _sp(side: dict[str, Any], k: int, **kw: Any) -> dict[str, Any]:
    side["special_points"][k].update(kw)
    for key in [key for key, v in kw.items() if v is _DEL]:
        del side["special_points"][k][key]
    return side


_DEL = object()


def _mutations(pair: Path) -> dict[str, tuple[Any, str]]:
    L, S = _lines(pair), _side(pair)
    huge = "9" * 200_000
    d = copy.deepcopy
    return {
        "header only": (lambda: _put(pair, L[:1]), "ends after 0 rows"),
        "empty csv": (lambda: _put(pair, []), "line 1: empty file"),
        "cut mid-line": (lambda: _put(pair, [*L[:-1], L[-1][: len(L[-1]) // 2]]), "line 25: cut off"),
        "cut after a number": (lambda: pair.write_text("".join(L)[:-2]), "line 25: cut off"),
        "row deleted": (lambda: _put(pair, [*L[:5], *L[6:]]), "ends after 23 rows"),
        "row duplicated": (lambda: _put(pair, [*L[:5], L[5], *L[5:]]), "line 26: more rows"),
        "short unknowns": (lambda: _put(pair, [*L[:3], L[3].rstrip("\r\n").rsplit(",", 1)[0] + "\r\n",
                                               *L[4:]]), "line 4: 43 fields, the header has 44"),
        "column deleted": (lambda: _put(pair, [",".join(r.split(",")[:3] + r.split(",")[4:]) for r in L]),
                           "line 1: not a valrod branch file"),
        "column duplicated": (lambda: _put(pair, [r.rstrip("\r\n") + "," + r.split(",")[2] + "\r\n"
                                                  for r in L]), "column 45 is 'phi', expected u32"),
        "NaN unknown": (lambda: _put(pair, _cell(L, 7, "u3", "nan")), "line 8: unknown u3 = nan"),
        "NaN Q": (lambda: _put(pair, _cell(L, 7, "Q", "nan")), "line 8: Q = 'nan' must be a finite number"),
        "text in T": (lambda: _put(pair, _cell(L, 2, "T", "abc")), "line 3: T = 'abc' is not a number"),
        "bad segments": (lambda: _put(pair, _cell(L, 2, "segments", "2.5")), "segments = '2.5'"),
        "segments vs unknowns": (lambda: _put(pair, _cell(L, 2, "segments", "2")), "than the 19 unknowns"),
        "huge field": (lambda: _put(pair, _cell(L, 3, "special", huge)), "line 4: field larger"),
        "huge line": (lambda: _put(pair, [*L[:3], "1" * (files.MAX_LINE + 10) + "\r\n", *L[3:]]),
                      "line 4: longer than"),
        "NUL byte": (lambda: _put(pair, [*L[:3], "\x00" + L[3], *L[4:]]), "line 4"),
        "not utf-8": (lambda: pair.write_bytes(b"\xff\xfe" * 40), "not UTF-8"),
        "stable 0.5": (lambda: _put(pair, _cell(L, 3, "stable", "0.5")), "stable = '0.5' must be"),
        "rows swapped": (lambda: _put(pair, [*L[:5], L[6], L[5], *L[7:]]), "line 6: step"),
        "step not whole": (lambda: _put(pair, _cell(L, 5, "step", "10.5")), "consecutive whole steps"),
        "Q edited": (lambda: _put(pair, _cell(L, 9, "Q", "0.125")), "line 10: Q = 0.125"),
        "inputs deleted": (lambda: _put(pair, side={k: v for k, v in d(S).items() if k != "inputs"}),
                           "has no 'inputs'"),
        "st varies on a phi path": (lambda: _put(pair, side=dict(d(S), parameter="phi", study="x")),
                                    "line 3: st = "),
        "phi varies on an st path": (lambda: _put(pair, _cell(L, 9, "phi", "0.25")), "line 10: phi = 0.25"),
        "sidecar {}": (lambda: _put(pair, raw_side="{}"), "not a valrod branch sidecar: key 'parameter'"),
        "sidecar list": (lambda: _put(pair, raw_side="[1, 2]"), "a JSON object is expected, found list"),
        "sidecar broken": (lambda: _put(pair, raw_side='{"parameter": '), "is not valid JSON"),
        "sidecar missing": (lambda: pair.with_suffix(".json").unlink(), "its sidecar"),
        "csv missing": (lambda: pair.unlink(), "b.csv is missing (its sidecar"),
        "points more": (lambda: _put(pair, side=dict(d(S), points=30)), "ends after 24 rows"),
        "points text": (lambda: _put(pair, side=dict(d(S), points="24")), "points must be a whole number"),
        "alpha text": (lambda: _put(pair, side=dict(d(S), alpha="1")), "alpha must be a positive number"),
        "alpha vs inputs": (lambda: _put(pair, side=dict(d(S), alpha=2.0)), "alpha = 2.0 but inputs.alpha"),
        "parameter vs study": (lambda: _put(pair, side=dict(d(S), parameter="phi")),
                               "a slacken path is continued in st"),
        "phi vs inputs": (lambda: _put(pair, side={**d(S), "inputs": {**S["inputs"], "phi": 1.0}}),
                          "inputs.phi"),
        "newer major version": (lambda: _put(pair, side=dict(d(S), valrod_version="1.0.0")),
                                "newer major version"),
        "version garbage": (lambda: _put(pair, side=dict(d(S), valrod_version="x")), "not a version"),
        "special without index": (lambda: _put(pair, side=_sp(d(S), 1, index=_DEL)), "has no 'index'"),
        "special index 9999": (lambda: _put(pair, side=_sp(d(S), 1, index=9999)), "out of range 0..23"),
        "special index -1": (lambda: _put(pair, side=_sp(d(S), 1, index=-1)), "out of range 0..23"),
        "special index text": (lambda: _put(pair, side=_sp(d(S), 1, index="20")), "index must be a whole"),
        "special not object": (lambda: _put(pair, side={**d(S), "special_points": [1]}), "must be an object"),
        "special list not list": (lambda: _put(pair, side={**d(S), "special_points": {}}), "must be a list"),
        "special wrong row": (lambda: _put(pair, side=_sp(d(S), 1, index=5)), "line 7: row 5 is marked ''"),
        "special wrong Q": (lambda: _put(pair, side=_sp(d(S), 1, Q=0.5)), "Q = 0.5 for special point 1"),
        "special bad kind": (lambda: _put(pair, side=_sp(d(S), 1, kind="nonsense")), "unknown kind"),
        "special bad bracket": (lambda: _put(pair, side=_sp(d(S), 1, bracket=[1])), "bracket must be"),
        "special bad stable": (lambda: _put(pair, side=_sp(d(S), 1, stable="yes")), "stable must be"),
    }


def _all_mutations() -> list[str]:
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        p = Path(t) / "b.csv"
        shutil.copy(OLD.with_suffix(".csv"), p)
        shutil.copy(OLD.with_suffix(".json"), p.with_suffix(".json"))
        return list(_mutations(p))


@pytest.mark.parametrize("name", _all_mutations())
def test_each_broken_branch_file_is_one_error_line(pair: Path, name: str) -> None:
    action, word = _mutations(pair)[name]
    action()
    with pytest.raises(ValueError) as info:
        Branch.read_csv(pair)
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 400, msg
    assert str(pair.parent) in msg and ("b.csv" in msg or "b.json" in msg), msg
    assert word in msg, msg


@pytest.mark.parametrize("ok", ["older version", "no version", "NaN flag", "extra column", "no specials"])
def test_still_valid_branch_files_load(pair: Path, ok: str) -> None:
    L, S = _lines(pair), _side(pair)
    if ok == "older version":
        _put(pair, side=dict(S, valrod_version="0.0.1"))
    elif ok == "no version":
        del S["valrod_version"]
        _put(pair, side=S)
    elif ok == "NaN flag":
        _put(pair, _cell(L, 4, "stable_fold_rule", ""))
    elif ok == "extra column":
        head = L[0].split(",u0,")
        body = [r.split(",") for r in L[1:]]
        _put(pair, [head[0] + ",extra,u0," + head[1]] + [",".join(r[:12] + ["1.5"] + r[12:]) for r in body])
    elif ok == "no specials":
        _put(pair, _cell(_cell(L, 1, "special", ""), 21, "special", ""), side=dict(S, special_points=[]))
    br = Branch.read_csv(pair)
    assert len(br) == 24


def test_switch_cli_errors_are_one_line_exit_2(pair: Path) -> None:
    code, _, err = cli("switch", str(pair), "--row", "9999")
    assert code == 2 and err == [f"valrod switch: error: --row 9999 is out of range: {pair} has rows "
                                 "0..23 (branch points at rows 20)"]
    code, _, err = cli("switch", str(pair), "--row", "-1")
    assert code == 2 and "out of range" in err[0]
    code, _, err = cli("switch", str(pair), "--row", "3")
    assert code == 2 and "not a branch point" in err[0] and "rows 20" in err[0]
    code, _, err = cli("switch", str(pair.with_suffix(".json")))
    assert code == 2 and "is a sidecar" in err[0]
    code, _, err = cli("switch", str(pair.parent))
    assert code == 2 and len(err) == 1
    pair.with_suffix(".json").unlink()
    code, _, err = cli("switch", str(pair))
    assert code == 2 and len(err) == 1 and "sidecar" in err[0] and "missing" in err[0]


# ------------------------------------------------------------------ hypothesis: mutated pairs
def _mutate(data: st.DataObject, pair: Path) -> None:
    L, S = _lines(pair), _side(pair)
    for _ in range(data.draw(st.integers(0, 3))):
        op = data.draw(st.sampled_from(["truncate", "delete_row", "dup_row", "delete_col", "dup_col",
                                        "nan", "huge", "json_key", "json_value", "known", "harmless"]))
        n = len(L)
        if op == "harmless" and n > 3:  # still a valid file: an undecided fold-rule flag
            L = _cell(L, data.draw(st.integers(1, n - 1)), "stable_fold_rule", "")
        elif op == "truncate":
            text = "".join(L)
            L = [text[: data.draw(st.integers(0, len(text)))]]
            L = "".join(L).splitlines(keepends=True)
        elif op == "delete_row" and n > 1:
            del L[data.draw(st.integers(0, n - 1))]
        elif op == "dup_row" and n > 0:
            i = data.draw(st.integers(0, n - 1))
            L.insert(i, L[i])
        elif op in ("delete_col", "dup_col") and n > 0:
            j = data.draw(st.integers(0, 60))
            rows = [r.rstrip("\r\n").split(",") for r in L]
            for r in rows:
                if j < len(r) and op == "dup_col":
                    r.insert(j, r[j])
                elif j < len(r):
                    r.pop(j)
            L = [",".join(r) + "\r\n" for r in rows]
        elif op in ("nan", "huge") and n > 1:
            i = data.draw(st.integers(1, n - 1))
            r = L[i].rstrip("\r\n").split(",")
            j = data.draw(st.integers(0, len(r) - 1))
            size = data.draw(st.sampled_from([200, 140_000, files.MAX_LINE + 1]))
            r[j] = "nan" if op == "nan" else "7" * size
            L[i] = ",".join(r) + "\r\n"
        elif op == "json_key":
            S = copy.deepcopy(S)
            key = data.draw(st.sampled_from(["parameter", "alpha", "points", "special_points", "study",
                                             "valrod_version", "inputs"]))
            S.pop(key, None)
        elif op == "json_value":
            S = copy.deepcopy(S)
            key = data.draw(st.sampled_from(["parameter", "alpha", "points", "study", "valrod_version",
                                             "special_points", "inputs"]))
            S[key] = data.draw(st.one_of(st.none(), st.booleans(), st.integers(-5, 100), st.floats(),
                                         st.text(max_size=5), st.just([]), st.just({}), st.just("2.0.0")))
        elif op == "known" and S.get("special_points") and isinstance(S["special_points"], list):
            S = copy.deepcopy(S)
            sp = S["special_points"][data.draw(st.integers(0, len(S["special_points"]) - 1))]
            if isinstance(sp, dict):
                key = data.draw(st.sampled_from(["index", "kind", "Q", "status", "bracket", "stable"]))
                sp[key] = data.draw(st.one_of(st.none(), st.integers(-3, 40), st.text(max_size=4),
                                              st.floats(allow_nan=True)))
    text = json.dumps(S)
    if data.draw(st.integers(0, 9)) == 0:  # json_cut
        text = text[: data.draw(st.integers(0, len(text)))]
    _put(pair, L, raw_side=text)


def _check_mutated(data: st.DataObject, tmp: Path) -> None:
    for p in tmp.iterdir():
        p.unlink()
    pair = tmp / "b.csv"
    shutil.copy(OLD.with_suffix(".csv"), pair)
    shutil.copy(OLD.with_suffix(".json"), tmp / "b.json")
    _mutate(data, pair)
    t0 = time.perf_counter()
    try:
        Branch.read_csv(pair)
        valid = True
    except ValueError as exc:
        valid = False
        assert "\n" not in str(exc) and str(tmp) in str(exc), str(exc)
    code, _, err = cli("switch", str(pair))
    if valid:
        assert code in (0, 1), err
    else:
        assert code == 2 and len(err) == 1 and err[0].startswith("valrod switch: error: "), err
    assert time.perf_counter() - t0 < 10


@seed(9)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_branch_files_are_read_or_refused_in_one_line(tmp_path: Path, data: st.DataObject) -> None:
    _check_mutated(data, tmp_path)


@pytest.mark.slow
@seed(10)
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_branch_files_many(tmp_path: Path, data: st.DataObject) -> None:
    _check_mutated(data, tmp_path)


# ------------------------------------------------------------------ memory
def test_reading_streams_rows(pair: Path) -> None:
    """Memory while reading stays within a small multiple of the numbers read (the old reader
    held every field of the file as a str: ~10x)."""
    L, S = _lines(pair), _side(pair)
    body = L[1:] + L[4:20] * 300  # extra rows carry no special points
    first = float(body[0].split(",")[0])
    body = [",".join([repr(first + k), *ln.split(",")[1:]]) for k, ln in enumerate(body)]  # steps in order
    _put(pair, [L[0], *body], side=dict(S, points=len(body)))
    numbers = len(body) * (12 + 32)
    tracemalloc.start()
    try:
        br = Branch.read_csv(pair)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(br) == len(body)
    assert peak < 3 * 8 * numbers, (peak, 8 * numbers)


# ------------------------------------------------------------------ shape files
@pytest.fixture
def shape(tmp_path: Path) -> Path:
    s = np.linspace(0, 2, 11)
    states = np.zeros((11, 13))
    states[:, 6] = 1.0
    states[:, 10] = s
    return write_shape_csv(tmp_path / "shape.csv", s, states)


@pytest.mark.parametrize("edit, word", [
    (lambda L: L[:1], "line 2: no rows"),
    (lambda L: [], "line 1: not a valrod shape file"),
    (lambda L: [*L[:-1], L[-1][:10]], "line 12: cut off"),
    (lambda L: [*L[:3], L[3].replace(",", ",nan,", 1)], "line 4: 15 fields"),
    (lambda L: [*L[:3], "nan" + L[3][L[3].index(","):], *L[4:]], "line 4: s must be a finite number"),
    (lambda L: [*L[:3], "x" + L[3], *L[4:]], "line 4: s = "),
    (lambda L: [L[0], L[3], L[2], *L[4:]], "line 3: s = 0.2 decreases"),
    (lambda L: [*L[:3], L[3].replace(",1.0,", ",2.0,", 1), *L[4:]], "line 4: |q| = 2"),
    (lambda L: [*L[:3], "9" * 200_000 + L[3], *L[4:]], "line 4: field larger"),
])
def test_broken_shape_files_are_one_error_line(shape: Path, edit: Any, word: str) -> None:
    lines = shape.read_text().splitlines(keepends=True)
    shape.write_text("".join(edit(lines)))
    with pytest.raises(ValueError) as info:
        read_shape_csv(shape)
    msg = str(info.value)
    assert "\n" not in msg and str(shape) in msg and word in msg, msg


def test_shape_round_trip(shape: Path) -> None:
    s, states = read_shape_csv(shape)
    assert s.size == 11 and states[-1, 10] == 2.0 and s.flags.writeable


def test_reproduce_writers_are_atomic_too(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from valrod.paper import reproduce

    path = tmp_path / "table2.csv"
    reproduce._write_table(path, [{"st": 2.0, "Q_cr": 1.5}], ("st", "Q_cr"))
    before = _snapshot(tmp_path)
    _Disk(monkeypatch, 1, after=10)
    with pytest.raises(WriteError, match="table2.csv: No space"):
        reproduce._write_table(path, [{"st": 3.0, "Q_cr": 2.5}] * 10, ("st", "Q_cr"))
    assert _snapshot(tmp_path) == before
