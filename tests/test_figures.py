"""Figures read without us: no text on top of another, legends list only styles in use, the
paper's points named, Fig. 5(f) the planar return at 4 pi (rendered, checked on the artists)."""

from __future__ import annotations

import math
from pathlib import Path
from unittest.mock import patch

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from valrod import plots  # noqa: E402
from valrod.paper import reproduce as rep  # noqa: E402
from valrod.paths.continuation import ContinuationOptions  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def visible_texts(fig: Figure) -> list[tuple[Text, object]]:
    """Every text the renderer actually draws (non-empty), with its box on the canvas.

    Recorded during a draw: 3D axes keep labels of ticks outside their limits, undrawn.
    """
    drawn: dict[int, Text] = {}
    draw = Text.draw

    def record(self, renderer):
        draw(self, renderer)
        if self.get_visible() and self.get_text().strip():
            drawn[id(self)] = self

    with patch.object(Text, "draw", record):
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    out = []
    for t in drawn.values():
        bb = Text.get_window_extent(t, renderer)
        if bb.width > 0 and bb.height > 0:
            out.append((t, bb))
    return out


def overlapping_texts(fig: Figure, pad: float = 0.0) -> list[tuple[str, str]]:
    """Pairs of texts whose boxes overlap (more than ``pad`` pixels each way)."""
    boxes = visible_texts(fig)
    pairs = []
    for i, (a, ba) in enumerate(boxes):
        for b, bb in boxes[i + 1:]:
            if ba.x0 < bb.x1 - pad and bb.x0 < ba.x1 - pad and ba.y0 < bb.y1 - pad and bb.y0 < ba.y1 - pad:
                pairs.append((a.get_text(), b.get_text()))
    return pairs


def unused_legend_styles(fig: Figure) -> list[str]:
    """Legend entries whose line style (and colour) no line in view of that axes uses."""
    missing = []
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        lines = [ln for a in fig.axes for ln in a.get_lines()
                 if a.bbox.overlaps(ax.bbox) and plots.in_view(ln, a)]
        for handle, text in zip(leg.legend_handles, leg.get_texts()):
            if not isinstance(handle, Line2D) or handle.get_linestyle() in ("None", "none"):
                continue
            style, color = handle.get_linestyle(), handle.get_color()
            gray = color == "0.2"  # a style key: any colour
            if not any(ln.get_linestyle() == style and (gray or ln.get_color() == color) for ln in lines):
                missing.append(text.get_text())
    return missing


def label_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.texts if t.get_gid() == plots.LABEL_GID and t.get_visible()]


# ------------------------------------------------------------------ the checks check
def test_the_overlap_check_sees_overlaps() -> None:
    fig, ax = plt.subplots()
    ax.text(0.5, 0.5, "one label")
    ax.text(0.5, 0.5, "on another")
    assert overlapping_texts(fig) == [("one label", "on another")]
    ax.plot([0, 1], [0, 1], ":", color="C3")
    ax.legend([Line2D([], [], color="0.2", linestyle="--")], ["unstable"])
    assert unused_legend_styles(fig) == ["unstable"]


def test_labels_at_one_spot_are_moved_apart() -> None:
    # many labels on one point of one curve: the placer spreads them, none on another
    fig, ax = plt.subplots(figsize=(5, 4))
    x = np.linspace(0, 1, 50)
    ax.plot(x, x**2, color="C0")
    for k in range(8):
        plots.label_point(ax, 0.5, 0.25, f"label {k}")
    ax.legend(["curve"], loc="upper left")
    fig.tight_layout()
    plots.tidy(fig)
    assert overlapping_texts(fig) == []
    assert len(label_texts(ax)) == 8


# ------------------------------------------------------------------ a small real path
@pytest.fixture(scope="module")
def path_st2():
    from valrod.studies import twist_path

    return twist_path(2.0, both=False, direction=1, options=ContinuationOptions(milestones=(6.0,)))


def test_twist_path_figure_names_the_paper_points_without_overlaps(path_st2) -> None:
    br = path_st2
    pts = rep.paper_points(br)
    assert sorted(pts.values()) == ["A", "B", "C", "D", "O"]
    phi = br["phi"]
    rows = {v: k for k, v in pts.items()}
    assert phi[rows["O"]] == 0.0 and abs(phi[rows["B"]] - 2 * math.pi) < 1e-6
    assert abs(phi[rows["D"]] - 4 * math.pi) < 1e-6 and rows["A"] < rows["B"] < rows["C"] < rows["D"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    plots.load_deflection([br, br], "phi", "Q", ax=a1, names=[pts, pts], labels=["x", "y"])
    plots.load_deflection(br, "phi", "T", ax=a2, names=[pts])
    fig.tight_layout()
    plots.tidy(fig)
    assert overlapping_texts(fig) == []
    assert unused_legend_styles(fig) == []
    for ax in (a1, a2):
        texts = label_texts(ax)
        assert sorted(t for t in texts if len(t) == 1) == ["A", "B", "C", "D", "O"]  # once each
        assert "fold" not in texts  # the folds are A and C
    # each label sits within reach of its point and inside the axes
    renderer = fig.canvas.get_renderer()
    for ax in (a1, a2):
        box = ax.get_window_extent(renderer)
        for t in ax.texts:
            bb = Text.get_window_extent(t, renderer)
            assert box.x0 <= bb.x0 and bb.x1 <= box.x1 and box.y0 <= bb.y0 and bb.y1 <= box.y1
            anchor = ax.transData.transform(t.xy)
            far = math.hypot(anchor[0] - 0.5 * (bb.x0 + bb.x1), anchor[1] - 0.5 * (bb.y0 + bb.y1))
            assert far < 90 * fig.dpi / 72


def test_fig5_panel_f_is_the_planar_return_at_4pi(path_st2, tmp_path: Path) -> None:
    br = path_st2
    picks = rep._fig5_states(br, phi_b=6.0)
    assert [t.split(")")[0] for t, _ in picks] == ["(a", "(b", "(c", "(d", "(e", "(f"]
    (_, a), (_, f) = picks[0], picks[-1]
    assert abs(br["phi"][f] - 4 * math.pi) < 1e-6 and f == len(br) - 1 != picks[3][1]
    assert abs(br["T"][f] - br["T"][a]) < 1e-6 * abs(br["T"][a]) and abs(br["Q"][f]) < 1e-6
    assert abs(br["phi"][picks[1][1]] - 6.0) < 1e-9
    fig = plots.rod_grid([br.equilibrium(i) for _, i in picks], titles=[t for t, _ in picks], ncols=3)
    axes = fig.axes
    assert len({(ax.elev, ax.azim) for ax in axes}) == 1  # one camera
    assert len({(ax.get_xlim(), ax.get_ylim(), ax.get_zlim()) for ax in axes}) == 1  # one box
    assert all({"valrod-clamp", "valrod-sleeve"} <= {c.get_gid() for c in ax.collections} for ax in axes)
    assert overlapping_texts(fig) == []


def test_saved_in_three_formats_at_300_dpi(tmp_path: Path) -> None:
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, 1])
    rep._save(fig, tmp_path, "f")
    from PIL import Image

    with Image.open(tmp_path / "f.png") as im:
        assert im.size == (600, 450)
    assert (tmp_path / "f.svg").read_text().lstrip().startswith("<?xml")
    assert (tmp_path / "f.pdf").read_bytes()[:5] == b"%PDF-"


# ------------------------------------------------------------------ every figure, from real data
@pytest.mark.slow
def test_every_figure_renders_without_overlapping_text_or_unused_styles(tmp_path: Path,
                                                                     monkeypatch) -> None:
    checked = {}

    def check(fig, out, name, layout=True):
        if layout:
            fig.tight_layout()
        plots.tidy(fig)
        checked[name] = (overlapping_texts(fig), unused_legend_styles(fig))
        plt.close(fig)

    monkeypatch.setattr(rep, "_save", check)
    # in this process (jobs=1): pool workers would draw with the real _save
    rep.run(tmp_path, only=[f for f in rep.figures() if f != "table2"], jobs=1)
    assert set(checked) == {f for f in rep.figures() if f != "table2"}
    assert {k: v for k, v in checked.items() if v != ([], [])} == {}
