"""Plots: checked on their artists (line styles and data, labels, legends, 3D limits), not pixels."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from mpl_toolkits.mplot3d import Axes3D  # noqa: E402

from valrod import plots  # noqa: E402
from valrod.equilibrium.solver import Equilibrium  # noqa: E402
from valrod.paths.branch import Branch, SpecialPoint  # noqa: E402
from valrod.studies.equilibria import solve  # noqa: E402

NAN = math.nan


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def synthetic(stable: list[float], st: float = 2.0, specials: list[tuple[str, int, dict]] = (),
              q_scale: float = 1.0) -> Branch:
    """A twist branch phi = 0..n-1 with a known stability pattern and special points."""
    n = len(stable)
    phi = np.arange(n, dtype=float)
    Q = q_scale * np.sin(phi / 2.0)
    T = phi**2 - 10.0
    cols = {"phi": phi, "st": np.full(n, st), "Q": Q, "T": T, "stable": np.array(stable, float),
            "special": np.array([""] * n, dtype=object), "T_fixed": 4.0 * T}
    sps = []
    for kind, i, info in specials:
        cols["special"][i] = kind
        sps.append(SpecialPoint(kind=kind, index=i, st=st, phi=phi[i], Q=Q[i], T=T[i], stable=None,
                                status="converged", arclength=float(i), info=dict(info)))
    return Branch(parameter="phi", alpha=1.0, columns=cols, unknowns=[np.zeros(6)] * n,
                  special_points=sps, meta={"inputs": {"st": st}})


def curves(ax) -> list:
    return [ln for ln in ax.get_lines() if str(ln.get_gid()).startswith("valrod-branch")]


def by_style(ax) -> dict[str, list[list[float]]]:
    out: dict[str, list[list[float]]] = {"-": [], "--": [], ":": []}
    for ln in curves(ax):
        out[ln.get_linestyle()].append(list(ln.get_xdata()))
    return out


# ------------------------------------------------------------------ load-deflection
PATTERN = [1, 1, 1, NAN, 0, 0, 0, 1, 1, NAN, NAN]


def test_draws_on_the_given_ax_and_returns_it() -> None:
    fig, ax = plt.subplots()
    assert plots.load_deflection(synthetic(PATTERN), ax=ax) is ax
    assert len(curves(ax)) > 0
    new = plots.load_deflection(synthetic(PATTERN))
    assert new is not ax and len(curves(new)) > 0


def test_stable_solid_unstable_dashed_unknown_dotted() -> None:
    # an unknown row between two states joins both (a fold); a flip between known rows is
    # split at the midpoint; only an interval between two unknown rows is dotted
    ax = plots.load_deflection(synthetic(PATTERN), mark_special=False, smooth=False)
    lines = by_style(ax)
    assert lines["-"] == [[0, 1, 2, 3], [6.5, 7, 8, 9]]
    assert lines["--"] == [[3, 4, 5, 6, 6.5]]
    assert lines[":"] == [[9, 10]]
    for ln in curves(ax):  # y data are the rows' Q (midpoints interpolated)
        x = np.asarray(ln.get_xdata())
        np.testing.assert_allclose(ln.get_ydata(), np.interp(x, np.arange(11), np.sin(np.arange(11) / 2)))


def test_solid_lines_cover_exactly_the_stable_rows() -> None:
    rng = np.random.default_rng(3)
    stable = list(rng.choice([0.0, 1.0, NAN], size=60, p=[0.4, 0.5, 0.1]))
    ax = plots.load_deflection(synthetic(stable), mark_special=False, smooth=False)
    lines = by_style(ax)
    rows = {"-": set(), "--": set()}
    for style in rows:
        for xs in lines[style]:
            rows[style] |= {int(v) for v in xs if float(v).is_integer()}
    s = np.array(stable)
    assert {i for i in range(60) if s[i] == 1.0} <= rows["-"]
    assert {i for i in range(60) if s[i] == 0.0} <= rows["--"]
    assert not {i for i in range(60) if s[i] == 0.0} & rows["-"]
    assert not {i for i in range(60) if s[i] == 1.0} & rows["--"]
    # every interval is drawn once: the runs tile [0, 59]
    total = sum(max(xs) - min(xs) for style in lines for xs in lines[style])
    assert total == pytest.approx(59.0)


def test_all_unknown_is_dotted() -> None:
    ax = plots.load_deflection(synthetic([NAN] * 5), mark_special=False, smooth=False)
    assert by_style(ax) == {"-": [], "--": [], ":": [[0, 1, 2, 3, 4]]}


def test_smooth_curves_pass_through_every_row_in_its_style_and_follow_the_shape() -> None:
    # Q = sin(phi/2) sampled at whole phi: the drawn curve keeps every row, in the row's
    # style, and lies closer to the sine between rows than the straight segments do
    ax = plots.load_deflection(synthetic(PATTERN), mark_special=False)
    lines = by_style(ax)
    drawn = {style: np.concatenate(xs) if xs else np.empty(0) for style, xs in lines.items()}
    assert sum(len(v) for v in drawn.values()) > 5 * len(PATTERN)  # denser than the rows
    for row, state in enumerate(PATTERN):
        styles = {style for style, xs in drawn.items() if np.any(xs == row)}
        if state == 1:
            assert "-" in styles and "--" not in styles
        elif state == 0:
            assert "--" in styles and "-" not in styles
    assert drawn[":"].min() == 9 and drawn[":"].max() == 10
    x = np.concatenate([ln.get_xdata() for ln in curves(ax)])
    y = np.concatenate([ln.get_ydata() for ln in curves(ax)])
    smooth_err = np.max(np.abs(y - np.sin(x / 2)))
    linear_err = np.max(np.abs(np.interp(x, np.arange(11.0), np.sin(np.arange(11.0) / 2)) - np.sin(x / 2)))
    assert smooth_err < 0.5 * linear_err


def test_special_points_are_marked_and_labelled() -> None:
    specials = [("planar", 0, {"loop": False}), ("Q_max", 3, {}), ("fold", 5, {}),
                ("planar", 8, {"loop": True}), ("branch_point", 11, {}), ("Q_max", 15, {}),
                ("Q_min", 9, {}), ("endpoint", 19, {})]
    br = synthetic([1.0] * 20, specials=specials)
    br.columns["Q"][15] = 0.5  # a lower local maximum
    br.special_points[5].Q = 0.5
    ax = plots.load_deflection(br)
    texts = {t.get_text(): t.xy for t in ax.texts}
    assert texts[plots.Q_CR_LABEL] == (3.0, pytest.approx(np.sin(1.5)))
    assert texts["fold"] == (5.0, pytest.approx(np.sin(2.5)))
    assert texts["loop"][0] == 8.0
    assert texts["B"][0] == 11.0
    assert texts[r"$\bar Q_{\max}$"][0] == 15.0
    assert "end" not in texts and "planar" not in texts and r"$\bar Q_{\min}$" not in texts
    marked = sorted((float(ln.get_xdata()[0]), ln.get_gid().split(":")[1]) for ln in ax.get_lines()
                    if str(ln.get_gid()).startswith("valrod-special"))
    assert marked == sorted((float(i), kind) for kind, i, _ in specials)


def test_no_marks_or_no_labels_on_request() -> None:
    br = synthetic([1.0] * 10, specials=[("fold", 4, {})])
    ax = plots.load_deflection(br, mark_special=False)
    assert not ax.texts and len(ax.get_lines()) == len(curves(ax))
    ax = plots.load_deflection(br, annotate=False)
    assert not ax.texts and len(ax.get_lines()) == len(curves(ax)) + 1


def test_special_label() -> None:
    def sp(kind: str, **info) -> SpecialPoint:
        return SpecialPoint(kind, 0, 2.0, 0.0, 0.0, 0.0, True, "converged", 0.0, info=info)

    assert plots.special_label(sp("fold")) == "fold"
    assert plots.special_label(sp("branch_point")) == "B"
    assert plots.special_label(sp("planar", loop=True)) == "loop"
    assert plots.special_label(sp("planar", loop=False)) == "planar"
    assert plots.special_label(sp("Q_max")) == r"$\bar Q_{\max}$"
    assert plots.special_label(sp("T_max")) == r"$\bar T_{\max}$"
    assert set(plots.STYLE) == {"stable", "unstable", "unknown"}
    assert plots.STYLE["stable"]["linestyle"] != plots.STYLE["unstable"]["linestyle"]


def test_several_branches_one_legend_entry_each() -> None:
    a, b = synthetic([1.0] * 6, st=1.25), synthetic([0.0] * 6, st=3.0, q_scale=2.0)
    ax = plots.load_deflection([a, b])
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == [r"$\bar s_t = 1.25$", r"$\bar s_t = 3$", "stable", "unstable"]
    colors = {ln.get_color() for ln in curves(ax)}
    assert len(colors) == 2
    # composing: a third call on the same axes adds its entry, the style key appears once
    plots.load_deflection(synthetic([NAN, 1.0, 1.0]), ax=ax, labels=["c"])
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == [r"$\bar s_t = 1.25$", r"$\bar s_t = 3$", "c", "stable", "unstable"]
    assert len({ln.get_color() for ln in curves(ax)}) == 3


def test_single_unlabelled_branch_has_only_the_style_key() -> None:
    ax = plots.load_deflection(synthetic(PATTERN))
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["stable", "unstable", "not classified"]


def test_axis_labels_ticks_and_columns() -> None:
    br = synthetic([1.0] * 13)
    ax = plots.load_deflection(br, x="phi", y="T")
    assert ax.get_xlabel() == r"$\phi(1)$ [rad]" and ax.get_ylabel() == r"$\bar T = TL^2/EI$"
    ax.figure.canvas.draw()
    ticks = ax.get_xticks() / math.pi
    np.testing.assert_allclose(ticks * 4, np.round(ticks * 4), atol=1e-9)
    assert any("\\pi" in t.get_text() for t in ax.get_xticklabels())
    ax = plots.load_deflection(br, x="T_fixed", y="Q", linewidth=3)
    assert ax.get_xlabel() == plots.AXIS_LABELS["T_fixed"]
    assert all(ln.get_linewidth() == 3 for ln in curves(ax))
    with pytest.raises(ValueError, match="'nope'"):
        plots.load_deflection(br, y="nope")
    with pytest.raises(ValueError, match="STYLE"):
        plots.load_deflection(br, linestyle="-")
    with pytest.raises(ValueError, match="labels"):
        plots.load_deflection([br, br], labels=["one"])


def test_pi_ticks() -> None:
    loc = plots.PiLocator()
    np.testing.assert_allclose(loc.tick_values(-4 * math.pi, 4 * math.pi), np.arange(-4, 5) * math.pi)
    assert len(loc.tick_values(-25.0, 25.0)) <= 11
    assert plots.pi_formatter(0.0) == "$0$"
    assert plots.pi_formatter(-2 * math.pi) == r"$-2\pi$"
    assert plots.pi_formatter(1.5 * math.pi) == r"$3\pi/2$"
    assert plots.pi_formatter(1.0) == "$1$"


def test_nearest_rows_finds_every_crossing() -> None:
    br = synthetic([1.0] * 5)
    br.columns["phi"] = np.array([0.0, 1.0, 3.0, 0.0, 2.0])
    assert plots.nearest_rows(br, 1.4) == [1, 3, 4]  # the path passes 1.4 three times
    assert plots.nearest_rows(br, 3.0) == [2]
    assert plots.nearest_rows(br, 5.0) == []


# ------------------------------------------------------------------ 3D shapes
@pytest.fixture(scope="module")
def twisted() -> Equilibrium:
    eq = solve(2.0, 0.0)
    for phi in (0.5, 1.0, 1.5):
        eq = solve(2.0, phi, guess=eq)
        assert eq.converged, eq.message
    return eq


def centreline(ax) -> np.ndarray:
    ln = next(ln for ln in ax.get_lines() if ln.get_gid() == "valrod-centreline")
    return np.column_stack(ln.get_data_3d())


def test_rod_3d_centreline_and_equal_box(twisted: Equilibrium) -> None:
    ax = plots.rod_3d(twisted)
    assert isinstance(ax, Axes3D)
    P = centreline(ax)
    np.testing.assert_allclose(P[0], [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(P[-1], [1, 0, 0], atol=1e-6)
    assert np.ptp(P[:, 2]) > 0.01  # spatial
    ranges = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], ranges / ranges[0], rtol=1e-9)
    lo = np.array([ax.get_xlim()[0], ax.get_ylim()[0], ax.get_zlim()[0]])
    hi = np.array([ax.get_xlim()[1], ax.get_ylim()[1], ax.get_zlim()[1]])
    assert np.all(P >= lo) and np.all(P <= hi)
    gids = {c.get_gid() for c in ax.collections}
    assert {"valrod-clamp", "valrod-sleeve"} <= gids


def test_rod_3d_options_on_given_ax(twisted: Equilibrium) -> None:
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    out = plots.rod_3d(twisted.shape(101), ax=ax, tube=True, frame=True, twist_stripe=True,
                       color="k", title="t")
    assert out is ax and ax.get_title() == "t"
    gids = {c.get_gid() for c in ax.collections}
    assert {"valrod-tube", "valrod-frame"} <= gids
    assert centreline(ax).shape == (101, 3)
    ax2 = plots.rod_3d(twisted, twist_stripe=True)
    assert any(ln.get_gid() == "valrod-stripe" for ln in ax2.get_lines())
    with pytest.raises(ValueError, match="3D"):
        plots.rod_3d(twisted, ax=plt.figure().add_subplot())


def test_rod_3d_view_looks_along_least_spread() -> None:
    eq = solve(2.0, 0.0)  # planar: the view direction is close to the plane normal
    ax = plots.rod_3d(eq)
    P = centreline(ax)
    normal = np.linalg.eigh(np.cov((P - P.mean(0)).T))[1][:, 0]
    e, a = math.radians(ax.elev), math.radians(ax.azim)
    view = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    assert abs(view @ normal) > math.cos(math.radians(30))


def test_rod_row(twisted: Equilibrium) -> None:
    flat = solve(2.0, 0.0)
    fig = plots.rod_row([flat, twisted, twisted.shape(51)])
    assert len(fig.axes) == 3 and all(isinstance(a, Axes3D) for a in fig.axes)
    assert [a.get_title() for a in fig.axes] == [r"(a) $\phi(1) = 0$", r"(b) $\phi(1) = 1.5$", "(c)"]
    fig = plots.rod_row([flat, twisted], titles=["x", "y"], tube=True)
    assert [a.get_title() for a in fig.axes] == ["x", "y"]


# ------------------------------------------------------------------ a real path, headless
def test_real_twist_path_renders_png(tmp_path, twist2_full) -> None:
    br = twist2_full
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    plots.load_deflection(br, "phi", "Q", ax=a1)
    plots.load_deflection(br, "phi", "T", ax=a2)
    out = tmp_path / "st2.png"
    fig.savefig(out, dpi=60)
    assert out.stat().st_size > 5000
    # stable rows of the real branch lie on solid lines, unstable ones on dashed lines
    solid = {(x, y) for ln in curves(a1) if ln.get_linestyle() == "-"
             for x, y in zip(ln.get_xdata(), ln.get_ydata())}
    dashed = {(x, y) for ln in curves(a1) if ln.get_linestyle() == "--"
              for x, y in zip(ln.get_xdata(), ln.get_ydata())}
    rows = list(zip(br["phi"], br["Q"]))
    assert all(rows[i] in solid for i in np.nonzero(br.stable == 1.0)[0])
    assert all(rows[i] in dashed for i in np.nonzero(br.stable == 0.0)[0])
    assert np.any(br.stable == 0.0) and np.any(br.stable == 1.0)
    labels = [t.get_text() for t in a1.texts]
    assert any(plots.Q_CR_LABEL in t for t in labels) and "loop" in labels
    row = plots.rod_row([br.equilibrium(i) for i in (0, len(br) // 3)])
    out = tmp_path / "shapes.png"
    row.savefig(out, dpi=50)
    assert out.stat().st_size > 2000


def test_topology_plot_of_a_real_twist_path(tmp_path, twist2_forward) -> None:
    """Wr, Tw and Lk against phi in their styles, Lk on the reference lines phi/2pi + n,
    the loop marked, headless."""
    br = twist2_forward
    ax = plots.topology(br)
    assert ax.get_xlabel() == plots.AXIS_LABELS["phi"] and ax.get_ylabel() == "turns"
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == [text for _, text in plots.TOPOLOGY_CURVES.values()]
    for name in ("Wr", "Tw", "Lk"):
        lines = [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith(f"valrod-topology:{name}:")]
        assert lines
        drawn = {(x, y) for ln in lines for x, y in zip(ln.get_xdata(), ln.get_ydata()) if y == y}
        rows = {(x, y) for x, y in zip(br["phi"], br[name]) if y == y}
        assert rows <= drawn
    refs = [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith("valrod-topology:reference:")]
    assert sorted(int(ln.get_gid().rsplit(":", 1)[1]) for ln in refs) == [-2, 0]
    crossings = [ln for ln in ax.get_lines() if ln.get_gid() == "valrod-topology:crossing"]
    loop = next(p for p in br.special_points if p.kind == "planar" and p.info.get("loop"))
    assert crossings and all(ln.get_xdata()[0] == pytest.approx(loop.phi, abs=1e-9) for ln in crossings)
    out = tmp_path / "topology.png"
    ax.figure.savefig(out, dpi=60)
    assert out.stat().st_size > 5000


def test_topology_plot_refuses_a_path_in_st() -> None:
    br = synthetic([1.0] * 4)
    br.parameter = "st"
    with pytest.raises(ValueError, match="against phi"):
        plots.topology(br)
