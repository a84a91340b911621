"""The reproduce report: tables with named columns, the paper's own captions and numbers,
differences computed, the closed-form loop tension beside T_max, no JSON dumps."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from valrod import paper
from valrod.paper import reproduce as rep
from valrod.paper.report import (
    AGREES,
    DIFFERS,
    KNOWN_SLIP,
    REDUCTION_RULE,
    reduced_phi,
    report_markdown,
    table,
    verdict,
)
from valrod.rod import closed_form
from valrod.studies import critical_values, paper_direction

_COPY = Path("shared") / "paper" / "val-elastica.md"
#: The paper's reference copy: shared/paper/val-elastica.md beside the checkout or any folder above it
#: (/work/shared for /work/main and for the worktrees /work/wt/NAME).
PAPER_COPY = next((d / _COPY for d in Path(__file__).resolve().parents if (d / _COPY).is_file()),
                  Path(__file__).resolve().parents[1].parent / _COPY)


def _copy() -> str:
    if not PAPER_COPY.is_file():
        pytest.skip(f"the paper's reference copy is not at {PAPER_COPY}")
    return PAPER_COPY.read_text()


def _copy_table2() -> dict[str, dict[float, str]]:
    """Table 2 of the copy, read from its Markdown: {"Q_cr" | "T_max": {st: cell as printed}}."""
    lines = _copy().split("Table 2 Critical torque", 1)[1].splitlines()
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines if ln.startswith("|")]
    heads = next(r for r in rows if r[1] == "1.2")
    out: dict[str, dict[float, str]] = {}
    for r in rows:
        name = {r"$\bar{Q}_{c r}$": "Q_cr", r"$\bar{T}_{\text {max }}$": "T_max"}.get(r[0])
        if name:
            out[name] = {float(h): c for h, c in zip(heads[1:], r[1:], strict=True)}
    assert set(out) == {"Q_cr", "T_max"}, rows
    return out


# ------------------------------------------------------------------ a small real run
@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory, twist2_forward) -> Path:
    """fig1, fig5 and fig9 by `reproduce.run`, then fig4a, fig6a and Table 2 from the real st = 2
    twist path (the only st of those written), reported together."""
    out = tmp_path_factory.mktemp("report")
    rep.run(out, only=["fig1", "fig5", "fig9"], jobs=1)
    assert paper_direction(2.0) == 1
    br = twist2_forward
    br.to_csv(out / "data" / "twist_st2.csv")
    numbers = {"fig4a": {"st=2": rep._path_numbers(br)}, "fig6a": {"st=2": rep._path_numbers(br)},
               "table2": rep.table2_numbers([critical_values(br)])}
    for name, nums in numbers.items():
        (out / "data" / f"numbers_{name}.json").write_text(json.dumps(nums))
    manifest = json.loads((out / rep.MANIFEST).read_text())
    manifest["figures"].update({name: "this run" for name in numbers})
    res = rep.Result(out, list(numbers), [], 1.0)
    rep.write_report(res, rep.figures(), manifest)
    return out


def _md(out: Path) -> str:
    return (out / "report.md").read_text()


def _tables(md: str) -> list[list[list[str]]]:
    """Every Markdown table of the report as rows of cells (header first)."""
    tables, cur = [], []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= {"-", " "} for c in cells):
                cur.append(cells)
        elif cur:
            tables.append(cur)
            cur = []
    return tables


def _sections(md: str) -> dict[str, str]:
    parts = re.split(r"^## ", md, flags=re.M)[1:]
    return {p.split("\n", 1)[0].split(" ")[0]: p for p in parts}


def test_no_json_dump_and_every_figure_in_tables(small_run: Path) -> None:
    md = _md(small_run)
    ours = "\n".join(line for line in md.splitlines() if not line.startswith("> "))  # quotes are TeX
    assert "```" not in md and "[[" not in md and "{" not in ours
    assert not re.search(r'"[^"\n]*": [-0-9\[{"]', md)  # no "key": value
    secs = _sections(md)
    for name in ("fig1", "fig4a", "fig6a", "fig9", "table2"):
        assert name in secs and "| --- |" in secs[name], name
    heads = [t[0] for t in _tables(md)]
    assert ["st", "Q_cr", "phi at Q_cr (rad)", "phi reduced (rad)", "path points", "stop reason"] in heads
    assert ["st", "fold", "phi (rad)", "phi reduced (rad)", "Q", "T"] in heads


def test_no_block_twice(small_run: Path) -> None:
    md = _md(small_run)
    blocks = ["\n".join("|".join(r) for r in t) for t in _tables(md)]
    assert len(blocks) == len(set(blocks))
    assert md.count(REDUCTION_RULE) == 1  # the reduction rule is stated once
    assert md.count("T_max is the tension of the planar loop") == 1
    paragraphs = [p for p in md.split("\n\n") if p.strip() and not p.startswith(("|", "##", "!", ">"))]
    assert len(paragraphs) == len(set(paragraphs))


def test_captions_are_the_papers_text(small_run: Path) -> None:
    text = _copy()
    for key, cap in paper.CAPTIONS.items():
        assert f"{cap.label} {cap.text}" in text, key
    md = _md(small_run)
    quotes = re.findall(r"^> (Fig\. \d+|Table \d+) \(paper\): \u201c(.*)\u201d$", md, flags=re.M)
    assert len(quotes) == 6  # fig1, fig4a, fig5, fig6a, fig9, table2
    for label, quote in quotes:
        assert f"{label} {quote}" in text
    # the complete copy: every caption valrod quotes is printed whole, with its numbers
    assert "withheld" not in text and not any("withheld" in c.text for c in paper.CAPTIONS.values())


def _printed_number(snippet: str) -> tuple[float, float]:
    """The number a printed snippet states ('=4.05', '=-10.65', '=2 \\pi', '=0', 'st=3') and the
    unit of its last printed digit (0 for a multiple of pi)."""
    m = re.search(r"=\s*(-?[0-9.]*)\s*(\\pi)?\$", snippet)
    assert m, snippet
    coef = float(m.group(1)) if m.group(1) else 1.0
    if m.group(2):
        return coef * math.pi, 0.0
    return coef, 10.0 ** -len(m.group(1).partition(".")[2])


def test_every_printed_value_is_in_the_copy_with_its_number() -> None:
    text, cells = _copy(), _copy_table2()
    for p in paper.PRINTED:
        assert p.printed in text, p
        if p.figure == "table2":
            st = float(p.point.removeprefix("st = "))
            assert cells[p.quantity][st] == p.printed, p  # the cell of its row and column
            assert float(cells[p.quantity][st]) == p.value, p
            assert p.step == pytest.approx(10.0 ** -len(p.printed.partition(".")[2])), p
        elif p.figure == "fig8" and "st-limit" in p.point:
            number = re.findall(r"[0-9]+\.[0-9]+", p.printed)[0]
            assert float(number) == p.value and p.step == pytest.approx(1e-4), p
        else:
            value, step = _printed_number(p.printed)
            assert value == pytest.approx(p.value, rel=1e-15) and p.step == pytest.approx(step), p
    # every cell of Table 2 and every panel number of a caption valrod quotes is one of them
    assert {(p.quantity, p.point) for p in paper.printed("table2")} == {
        (q, f"st = {st:g}") for q in cells for st in cells[q]}
    for name, cap in paper.CAPTIONS.items():
        panels = re.findall(r"\(([a-f])\) \$\\(?:phi\(1\)|bar\{s\}_\{t\})=([^$]*)\$", cap.text)
        for letter, number in panels:
            p = next((q for q in paper.printed(name) if q.point == letter), None)
            assert p is not None and p.printed.endswith(f"={number}$"), (name, letter)
    assert len(paper.printed("fig5")) == 6 and len(paper.printed("fig10")) == 3
    # the st-limits of section 6.2 are those of the Fig. 10 caption, to its digits
    limit = paper.lookup("fig8", "st-limit at phi(1) = 3 pi", "st")
    fig10b = paper.lookup("fig10", "b", "st")
    assert limit and fig10b and round(limit.value, 3) == fig10b.value


def _col(header: list[str], name: str) -> int:
    return header.index(name)


def test_paper_numbers_shown_are_the_papers_and_differences_are_computed(small_run: Path) -> None:
    values = {p.value for p in paper.PRINTED}
    checked = 0
    for t in _tables(_md(small_run)):
        head = t[0]
        for j, h in enumerate(head):
            if not h.startswith("paper"):
                continue
            quantity = h.removeprefix("paper ")
            ours_col = _col(head, f"ours {quantity}" if f"ours {quantity}" in head else quantity)
            diff_col, agree_col = _col(head, "ours - paper"), _col(head, "agreement")
            for row in t[1:]:
                cell = row[j]
                if cell == "–":
                    assert row[diff_col] == "–" and row[agree_col] == "–"
                    continue
                assert any(float(cell) == pytest.approx(v, rel=1e-8) for v in values), cell
                ours = float(row[ours_col])
                assert float(row[diff_col]) == pytest.approx(ours - float(cell), rel=0.01, abs=1e-7)
                assert row[agree_col].startswith((AGREES, DIFFERS, KNOWN_SLIP)), row
                checked += 1
    assert checked >= 5  # fig9's three panels and Table 2's two rows at least


def test_table2_shows_the_papers_number_beside_ours(small_run: Path) -> None:
    """The st = 2 column of the copy's Table 2 beside ours: Q_cr agrees to the printed digits;
    the printed T_max 15.684 does not (the loop's closed-form tension is 15.68269), and the
    report says so with the difference and the closed form."""
    printed = _copy_table2()
    sec = _sections(_md(small_run))["table2"]
    q, t = _tables(sec)[:2]
    assert q[0][:5] == ["st", "Q_cr", "paper Q_cr", "ours - paper", "agreement"]
    assert t[0][:5] == ["st", "T_max", "paper T_max", "ours - paper", "agreement"]
    assert [r[0] for r in q[1:]] == ["2"] and [r[0] for r in t[1:]] == ["2"]
    assert float(q[1][2]) == float(printed["Q_cr"][2.0]) and float(t[1][2]) == float(printed["T_max"][2.0])
    ours_q, ours_t = float(q[1][1]), float(t[1][1])
    assert abs(ours_q - float(printed["Q_cr"][2.0])) <= 0.0005  # 2.566, to its printed digits
    assert q[1][4] == AGREES and float(q[1][3]) == pytest.approx(ours_q - 2.566, rel=0.01)
    assert q[1][6] == f"{reduced_phi(float(q[1][5])):.10g}"  # phi at Q_cr reduced
    ref = closed_form.planar_loop_axial_force(2.0)
    assert abs(ours_t - ref) < 1e-6 and abs(ref - float(printed["T_max"][2.0])) > 0.0005
    assert t[1][4].startswith(DIFFERS) and f"{ours_t - 15.684:+.3g}" in t[1][4]
    assert f"the closed form {ref:.10g} agrees with ours" in t[1][4]


def test_fig5_points_a_and_c_beside_the_printed_23_2_and_minus_10_65(small_run: Path) -> None:
    """Fig. 5 at st = 1.25: our A agrees with the printed 23.2 to its digits; our C lies beyond
    the printed -10.65's last digit and the agreement column says by how much. A and C are
    mirror states a period apart, phi_A + phi_C = 4 pi, which ours meet to round-off."""
    sec = _sections(_md(small_run))["fig5"]
    t = _tables(sec)[0]
    rows = {r[0]: dict(zip(t[0], r, strict=True)) for r in t[1:]}
    assert [rows[k]["paper phi"] for k in "abcdef"] == [
        "0", "12", "23.2", f"{2 * math.pi:.10g}", "-10.65", f"{4 * math.pi:.10g}"]
    a, c = float(rows["c"]["ours phi"]), float(rows["e"]["ours phi"])
    assert abs(a - 23.2) <= 0.05 and rows["c"]["agreement"] == AGREES
    assert a + c == pytest.approx(4 * math.pi, abs=1e-7)
    if abs(c + 10.65) <= 0.005:
        assert rows["e"]["agreement"] == AGREES
    else:
        assert rows["e"]["agreement"].startswith(f"{DIFFERS}: ours - paper = {c + 10.65:+.3g}")
    for k in "adf":  # O, the loop B and the return D at their exact phi
        assert rows[k]["agreement"] == AGREES, rows[k]
    m = re.search(rf"phi_A \+ phi_C = 4 pi = {4 * math.pi:.10g}: ours ([0-9.]+),", sec)
    assert m and float(m.group(1)) == pytest.approx(4 * math.pi, abs=1e-7)
    assert "the paper's 23.2 + (-10.65) = 12.55." in sec


def _pv(figure: str, point: str, quantity: str) -> paper.PrintedValue:
    p = paper.lookup(figure, point, quantity)
    assert p is not None, (figure, point, quantity)
    return p


def test_verdict_names_agreement_slips_periods_and_disagreement() -> None:
    """verdict against the printed digits: Table 2's 19.994 holds 19.9943 and not 19.9956;
    the exact 2 pi takes round-off only; a phi 4 pi away is the same state; Fig. 10's
    caption numbers are st (a known slip) and say so."""
    q12 = _pv("table2", "st = 1.2", "Q_cr")
    assert verdict(19.9943, q12) == AGREES and verdict(19.9936, q12) == AGREES
    assert verdict(19.9956, q12).startswith(f"{DIFFERS}: ours - paper = +0.0016")
    assert verdict(None, q12) == "–" and verdict(1.0, None) == "–"
    q5 = _pv("table2", "st = 5", "Q_cr")  # printed "1.02": two decimals
    assert verdict(1.0246, q5) == AGREES and verdict(1.0252, q5).startswith(DIFFERS)
    loop = _pv("fig5", "d", "phi")
    assert verdict(2 * math.pi + 1e-9, loop) == AGREES
    assert verdict(2 * math.pi + 1e-6, loop).startswith(DIFFERS)
    a = _pv("fig5", "c", "phi")  # the paper's 23.2 = 10.634 + 4 pi
    same = verdict(23.2 - 4 * math.pi, a)
    assert same.startswith(f"{AGREES} modulo 4 pi") and "-1 periods" in same
    b = _pv("fig10", "b", "st")
    assert verdict(2.0279, b) == f"{AGREES}; {KNOWN_SLIP}: the caption writes phi(1) where it means st"
    assert verdict(2.1, b).startswith(KNOWN_SLIP)
    t12 = _pv("table2", "st = 1.2", "T_max")
    ref = closed_form.planar_loop_axial_force(1.2)
    assert "agrees with ours" in verdict(ref, t12, ref) and "agrees with ours" not in verdict(400.2, t12, ref)


def test_t_max_beside_the_closed_form_loop_tension(small_run: Path) -> None:
    md = _md(small_run)
    nums = json.loads((small_run / "data" / "numbers_table2.json").read_text())["st=2"]
    ref = closed_form.planar_loop_axial_force(2.0)
    t = _tables(_sections(md)["table2"])[1]
    row = t[1]
    cf, dcf = _col(t[0], "planar loop T (closed form)"), _col(t[0], "ours - closed form")
    assert float(row[cf]) == pytest.approx(ref, rel=1e-8)
    assert float(row[dcf]) == pytest.approx(nums["T_max"] - ref, rel=0.01, abs=1e-12)
    assert abs(nums["T_max"] - ref) < 1e-6 * ref  # our T_max is the loop's tension
    assert "16/(st - 1)^2" in md and f"{ref:.10g}" in md


def test_phi_reduced_to_one_period() -> None:
    four_pi = 4 * math.pi
    assert reduced_phi(0.0) == 0.0
    assert reduced_phi(2 * math.pi) == pytest.approx(2 * math.pi)
    assert reduced_phi(-2 * math.pi) == pytest.approx(2 * math.pi)  # (-2 pi, 2 pi]: -2 pi is 2 pi
    assert reduced_phi(27.14) == pytest.approx(27.14 - 2 * four_pi)
    assert reduced_phi(-10.66) == pytest.approx(-10.66 + four_pi)
    for phi in (-40.0, -7.0, -1.0, 3.0, 13.0, 50.0):
        r = reduced_phi(phi)
        periods = (phi - r) / four_pi
        assert -2 * math.pi < r <= 2 * math.pi and periods == pytest.approx(round(periods))
    # the loop at 2 pi stays at 2 pi whichever side of it round-off put the computed phi
    assert reduced_phi(2 * math.pi * (1 + 1e-15)) == pytest.approx(2 * math.pi)
    assert reduced_phi(-2 * math.pi * (1 - 1e-15)) == pytest.approx(2 * math.pi)


def test_slips_in_our_words_with_their_numbers(small_run: Path) -> None:
    sec = _sections(_md(small_run))["The"]
    assert "Fig. 10 caption writes phi(1) where it means st" in sec
    assert f"{closed_form.buckling_torque(0.0):.10g}" in sec  # computed, not typed
    from valrod.paths.branch import Branch

    br = Branch.read_csv(small_run / "data" / "twist_st2.csv")
    slope = (br["Q"][1] - br["Q"][0]) / (br["phi"][1] - br["phi"][0])
    assert f"{slope:+.3g} at st = 2" in sec


def test_html_renders_the_same_tables(small_run: Path) -> None:
    md = _md(small_run)
    html = (small_run / "report.html").read_text()
    assert html.count("<table>") == len(_tables(md))
    assert "<th>paper st</th>" in html and "<blockquote>" in html
    assert "$" not in html and "\\phi" not in html  # the paper's TeX shown as text
    assert "agrees to the printed digits" in html and "withheld" not in html


def test_unknown_numbers_are_a_table_not_a_dump(tmp_path: Path) -> None:
    figs = {"figx": rep.Figure("figx", "made up", (), lambda d, o: {})}
    (tmp_path / "data").mkdir()
    nums: dict[str, Any] = {"a": 1.5, "b": {"c": [1.0, 2.0]}}
    (tmp_path / "data" / "numbers_figx.json").write_text(json.dumps(nums))
    md = report_markdown(rep.Result(tmp_path, ["figx"], [], 0.1), figs)
    assert "| a | 1.5 |" in md and "| b: c | 1, 2 |" in md and "```" not in md


def test_table_lines() -> None:
    assert table(["x", "y"], [["1", "a|b"]]) == ["| x | y |", "| --- | --- |", "| 1 | a/b |", ""]


#: Where our Table 2 values differ from the printed ones beyond the printed digits (the copy's
#: Table 2 against `valrod critical`): Q_cr(10) = 0.75396 is printed 0.753; the printed T_max
#: at st = 1.2, 2, 7 are off the closed-form loop tension, which ours meet to 1e-8.
TABLE2_DIFFERS = {("Q_cr", 10.0), ("T_max", 1.2), ("T_max", 2.0), ("T_max", 7.0)}


@pytest.mark.slow
def test_table2_against_the_printed_digits(tmp_path: Path) -> None:
    """Every st of Table 2 (about 40 s): our Q_cr and T_max agree with the copy's printed
    values to their printed digits, except where the report's agreement column names the
    difference; for T_max there the closed form sides with ours, not with the paper."""
    from valrod.studies import critical

    printed = _copy_table2()
    nums = rep.table2_numbers(critical(list(paper.TABLE2_ST), jobs=1))
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "numbers_table2.json").write_text(json.dumps(nums))
    md = report_markdown(rep.Result(tmp_path, ["table2"], [], 1.0), rep.figures())
    q, t = _tables(_sections(md)["table2"])[:2]
    differs = set()
    for name, tab in (("Q_cr", q), ("T_max", t)):
        assert [float(r[0]) for r in tab[1:]] == list(paper.TABLE2_ST)
        for row in tab[1:]:
            st, ours, cell = float(row[0]), float(row[1]), printed[name][float(row[0])]
            half = 0.5 * 10.0 ** -len(cell.partition(".")[2])
            assert float(row[2]) == float(cell)
            if abs(ours - float(cell)) <= half * (1 + 1e-9):
                assert row[4] == AGREES, row
                continue
            differs.add((name, st))
            assert row[4].startswith(f"{DIFFERS}: ours - paper = {ours - float(cell):+.3g}"), row
            if name == "T_max":
                ref = closed_form.planar_loop_axial_force(st)
                assert abs(ours - ref) <= 1e-8 * ref
                assert f"the closed form {ref:.10g} agrees with ours" in row[4]
    assert differs <= TABLE2_DIFFERS, differs - TABLE2_DIFFERS
    assert ("T_max", 1.2) in differs  # 400.109 against the loop's 400.000: the paper's, not ours


def test_report_html_keeps_valrods_own_underscores_and_shows_the_papers_tex_plain() -> None:
    from valrod.paper.report import _html

    page = _html("Q_cr of data/slacken_phi0.csv\n> the paper: $\\bar{Q}_{c r}$ at $\\bar{s}_{t}$\n"
                 "| a | b |\n| --- | --- |\n| T_max | $\\phi(1)$ |")
    assert "Q_cr of data/slacken_phi0.csv" in page and "<td>T_max</td>" in page
    assert "$" not in page and "\\bar" not in page and "Q\u0304cr" in page and "φ(1)" in page
