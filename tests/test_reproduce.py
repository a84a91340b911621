"""`valrod reproduce`: files, the data behind the figures, partial redraws, headless runs."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from valrod.paper import reproduce as rep
from valrod.paths.branch import Branch


def _nonempty(p: Path) -> bool:
    return p.is_file() and p.stat().st_size > 0


def test_only_computes_what_the_figure_needs_and_keeps_the_others(tmp_path: Path) -> None:
    first = rep.run(tmp_path, only=["fig9"], jobs=1)
    assert set(first.dataset_seconds) == {"slacken_phipi"}
    png9 = tmp_path / "fig9.png"
    before = png9.stat().st_mtime_ns
    second = rep.run(tmp_path, only=["fig1"], jobs=1)
    assert set(second.dataset_seconds) == {"clamped"}
    assert png9.stat().st_mtime_ns == before  # fig9 was not redrawn
    for name in ("fig1", "fig9"):
        assert _nonempty(tmp_path / f"{name}.png") and _nonempty(tmp_path / f"{name}.svg")
    report = (tmp_path / "report.md").read_text()
    assert "## fig1\n" in report and "## fig9 (from the earlier run" in report  # both, marked
    assert "fig9.png" in (tmp_path / "report.html").read_text()
    # the data behind fig9: the phi = pi slackening path with stability per row
    br = Branch.read_csv(tmp_path / "data" / "slacken_phipi.csv")
    assert np.all(np.abs(br["phi"] - math.pi) < 1e-12)
    assert not np.any(np.isnan(br.stable[1:-1]))
    # no figure shows the topology: the datasets leave it out, and it comes from the files
    assert "Wr" not in br.columns
    from valrod.geometry.topology import topology

    lk = np.array([topology(br.equilibrium(i)).Lk for i in range(0, len(br), max(1, len(br) // 6))])
    ok = np.isfinite(lk)
    assert ok.sum() >= 4
    offset = lk[ok] - math.pi / (2 * math.pi)  # phi = pi: Lk - phi / 2 pi is a whole number
    assert np.all(np.abs(offset - np.round(offset)) < 1e-8)
    states = (tmp_path / "data" / "fig9_states.csv").read_text().splitlines()
    assert len(states) == 4 and "4.05" in states[2]
    # fig1: VAL softening, fixed length hardening
    cl = Branch.read_csv(tmp_path / "data" / "clamped.csv")
    assert np.all(np.diff(np.abs(cl["T"])) < 0) and np.all(np.diff(np.abs(cl["T_fixed"])) > 0)


def test_figures_drawn_on_the_workers_are_those_drawn_here(tmp_path: Path) -> None:
    """With workers, each figure is drawn by a worker as soon as its datasets are in: the same
    numbers and files as drawn in this process."""
    here = rep.run(tmp_path / "here", only=["fig1"], jobs=1)
    pool = rep.run(tmp_path / "pool", only=["fig1"], jobs=2)
    assert pool.numbers == here.numbers and pool.numbers["fig1"]
    for ext in rep.FIGURE_FORMATS:
        assert _nonempty(tmp_path / "pool" / f"fig1.{ext}")
    assert [p.name for p in pool.files] == [p.name for p in here.files]


def test_a_directory_of_other_files_is_refused_unless_forced(tmp_path: Path) -> None:
    (tmp_path / "thesis.tex").write_text("mine\n")
    with pytest.raises(ValueError, match="did not write"):
        rep.run(tmp_path, only=["fig1"], jobs=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.tex"]  # nothing written
    p = subprocess.run([sys.executable, "-m", "valrod.cli", "reproduce", "--out", str(tmp_path),
                        "--only", "fig1"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--force" in p.stderr
    rep.run(tmp_path, only=["fig1"], jobs=1, force=True)
    assert (tmp_path / "thesis.tex").read_text() == "mine\n" and _nonempty(tmp_path / "fig1.png")


def test_report_marks_figures_of_earlier_runs_and_survives_a_damaged_numbers_file(tmp_path: Path) -> None:
    rep.run(tmp_path, only=["fig1"], jobs=1)
    (tmp_path / "data" / "numbers_fig1.json").write_text('{"broken": ')
    rep.run(tmp_path, only=["fig9"], jobs=1)
    report = (tmp_path / "report.md").read_text()
    assert "## fig9\n" in report  # this run
    assert "## fig1" not in report and "damaged" in report and "numbers_fig1.json" in report
    # a full record of which run made which figure
    import json

    man = json.loads((tmp_path / rep.MANIFEST).read_text())
    assert set(man["figures"]) == {"fig1", "fig9"} and len(man["runs"]) == 2


def test_unknown_figure_is_a_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="fig99"):
        rep.run(tmp_path, only=["fig99"])


def test_cli_headless_single_figure(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["MPLBACKEND"] = ""  # no backend preference: reproduce must choose a headless one itself
    p = subprocess.run([sys.executable, "-m", "valrod.cli", "reproduce", "--out", str(tmp_path),
                        "--only", "fig10", "--jobs", "1"], capture_output=True, text=True, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    assert "fig10" in p.stdout and "report" in p.stdout
    assert _nonempty(tmp_path / "fig10.png")


@pytest.mark.slow
def test_full_reproduction(tmp_path: Path) -> None:
    res = rep.run(tmp_path)
    for name in rep.figures():
        if name == "table2":
            assert _nonempty(tmp_path / "table2.csv") and _nonempty(tmp_path / "table2.md")
        else:
            assert _nonempty(tmp_path / f"{name}.png") and _nonempty(tmp_path / f"{name}.svg")
    assert res.seconds > 0
    # fig8: five twist angles, with stability per point
    phis = []
    for n in rep.FIG8_PHI_NAMES:
        br = Branch.read_csv(tmp_path / "data" / f"slacken_phi{n}.csv")
        phis.append(float(br["phi"][0]))
        assert np.mean(~np.isnan(br.stable)) > 0.9
    np.testing.assert_allclose(phis, rep.FIG8_PHI)
    b1 = Branch.read_csv(tmp_path / "data" / "spatial_b1.csv")
    assert abs(b1["st"][0] - 3.0) < 1e-6
    # fig4/fig6: the chosen st values
    for st in rep.FIG4A_ST + rep.FIG4B_ST:
        br = Branch.read_csv(tmp_path / "data" / f"twist_st{st:g}.csv")
        assert np.all(br["st"] == st) and br.meta["complete"]
    table = (tmp_path / "table2.csv").read_text().splitlines()
    assert len(table) == 11
    # the report: every figure in a section, tables not JSON, Table 2's paper columns honest
    report = (tmp_path / "report.md").read_text()
    assert "```" not in report and all(f"## {name}\n" in report for name in rep.figures())
    table2 = report.split("## table2\n", 1)[1].split("\n## ", 1)[0]
    _table2_beside_the_paper(table2)
    html = (tmp_path / "report.html").read_text()
    assert html.count("<table>") == sum(line.startswith("| --- |") for line in report.splitlines())


def _table2_beside_the_paper(section: str) -> None:
    """Both tables of the report's Table 2: every st with the paper's printed number, the
    difference and a verdict (agrees to the printed digits, or differs and by how much)."""
    from valrod import paper
    from valrod.paper.report import AGREES, DIFFERS

    tables = [[ln.strip("|").split("|") for ln in block.splitlines() if ln.startswith("|")][2:]
              for block in section.split("\n\n") if block.startswith("| st |")]
    assert len(tables) == 2
    for quantity, rows in zip(("Q_cr", "T_max"), tables, strict=True):
        assert [float(r[0]) for r in rows] == list(rep.TABLE2_ST)
        for r in rows:
            p = paper.lookup("table2", f"st = {float(r[0]):g}", quantity)
            assert p is not None and float(r[2]) == p.value
            agree = abs(float(r[1]) - p.value) <= 0.5 * p.step * (1 + 1e-9)
            assert r[4].strip() == AGREES if agree else r[4].strip().startswith(DIFFERS), r
