"""Twist, writhe and link of equilibria (issue 12, item 1), against truths not from valrod:
the Gauss integral by quadrature, Fuller's formula for the writhe of a curve that a straight
line deforms into, the helix's n (1 - cos theta), planarity, the mirror symmetry and the
Calugareanu-White-Fuller theorem on real twist paths."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from valrod.equilibrium.solver import Status
from valrod.geometry import topology as tp
from valrod.paper import TABLE2_ST
from valrod.studies import paper_direction, twist_path
from valrod.studies.equilibria import solve  # Newton, then the twist path

FOUR_PI = 4.0 * math.pi


def _gauss_pair(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, p4: np.ndarray,
                nodes: int = 200) -> float:
    """(1/4 pi) int int (t1 x t2).(r1 - r2)/|r1 - r2|^3 over two segments, by Gauss-Legendre
    quadrature (the integrand is smooth for segments apart)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    u, wu = (x + 1) / 2, w / 2
    t1, t2 = p2 - p1, p4 - p3
    r = (p1 + u[:, None] * t1)[:, None, :] - (p3 + u[:, None] * t2)[None, :, :]
    f = r @ np.cross(t1, t2) / np.einsum("ijk,ijk->ij", r, r) ** 1.5
    return float(wu @ f @ wu) / (4.0 * math.pi)


def test_segment_pair_is_the_gauss_integral() -> None:
    """Klenin-Langowski's solid angle of two segments against the double integral: the open
    polygon p1 p2 p3 p4 has one pair of non-adjacent segments, counted twice."""
    rng = np.random.default_rng(12)
    for _ in range(4):
        p1, p2, p3, p4 = rng.normal(size=(4, 3))
        p3, p4 = p3 + 2.0 * p1 / np.linalg.norm(p1), p4 + 2.0 * p1 / np.linalg.norm(p1)
        g = _gauss_pair(p1, p2, p3, p4)
        assert abs(g - _gauss_pair(p1, p2, p3, p4, 300)) < 1e-12  # the quadrature has converged
        assert abs(g) > 1e-4
        assert tp.polygon_writhe(np.array([p1, p2, p3, p4]), "open") == pytest.approx(2.0 * g, abs=1e-12)


def test_rays_are_exact_and_long_segments_converge_to_them_like_1_over_L2() -> None:
    """The rays as long segments of length L: the far part of a ray sees the rest of the
    curve as a dipole, so the truncation error falls like 1/L^2 (constant error L^2)."""
    t = tp.sampling(64)
    P = np.c_[t, 0.3 * np.sin(math.pi * t) ** 2, 0.2 * np.sin(2 * math.pi * t)]
    exact = tp.polygon_writhe(P, "rays")
    e = np.array([1.0, 0.0, 0.0])
    scaled = []
    for L in (100.0, 1000.0, 10000.0):
        with_segments = np.vstack([P[0] - L * e, P, P[-1] + L * e])
        scaled.append((tp.polygon_writhe(with_segments, "open") - exact) * L**2)
    assert abs(scaled[0]) > 1e-4  # the rays matter here
    assert scaled[1] == pytest.approx(scaled[0], rel=0.02)
    assert scaled[2] == pytest.approx(scaled[1], rel=0.002)


def _wound(turns: float, radius: float):  # noqa: ANN202 - a curve and its derivatives
    """x = t, and a helix about x of radius radius sin^2(pi t): tangent along x at both ends."""
    w = 2.0 * math.pi * turns

    def r(t: np.ndarray) -> np.ndarray:
        rho = radius * np.sin(math.pi * t) ** 2
        return np.c_[t, rho * np.sin(w * t), rho * np.cos(w * t) - 0.0 * t]

    def d(t: float) -> tuple[np.ndarray, np.ndarray]:
        rho = radius * math.sin(math.pi * t) ** 2
        drho = radius * math.pi * math.sin(2 * math.pi * t)
        ddrho = 2 * radius * math.pi**2 * math.cos(2 * math.pi * t)
        s, c = math.sin(w * t), math.cos(w * t)
        r1 = np.array([1.0, drho * s + rho * w * c, drho * c - rho * w * s])
        r2 = np.array([0.0, ddrho * s + 2 * drho * w * c - rho * w * w * s,
                       ddrho * c - 2 * drho * w * s - rho * w * w * c])
        return r1, r2

    return r, d


def _fuller(d) -> float:  # noqa: ANN001
    """Fuller's formula against the straight line: Wr = (1/2 pi) int (e x t).t'/(1 + e.t),
    exact when the deformation to the line keeps the tangent off -e and the curve off
    itself (radius -> 0 keeps x increasing)."""
    e = np.array([1.0, 0.0, 0.0])

    def f(t: float) -> float:
        r1, r2 = d(t)
        n = np.linalg.norm(r1)
        T = r1 / n
        Tp = (r2 - T * np.dot(T, r2)) / n
        return float(np.dot(np.cross(e, T), Tp) / (1.0 + T[0]))

    v, _ = integrate.quad(f, 0.0, 1.0, limit=400, epsabs=1e-14, epsrel=1e-13)
    return v / (2.0 * math.pi)


@pytest.mark.parametrize("turns, radius", [(2.0, 0.1), (-3.0, 0.15)])
def test_writhe_of_a_wound_curve_is_fullers_integral(turns: float, radius: float) -> None:
    r, d = _wound(turns, radius)
    res = tp.curve_writhe(r)
    assert res.converged and not res.crossing
    assert abs(res.value) > 0.1
    assert res.value == pytest.approx(_fuller(d), abs=1e-10)


def test_helix_closed_by_rays_has_writhe_n_times_1_minus_cos_theta() -> None:
    """The published helix value (Fuller 1971): n turns at pitch angle theta to the axis,
    closed by rays along it, Wr = -n (1 - cos theta) for this left-handed helix. The rays
    meet it at a kink, where the polygon's error is O(h): first-order extrapolation."""
    turns, radius = 2, 0.1
    w = 2 * math.pi * turns

    def helix(n: int) -> np.ndarray:
        t = np.linspace(0.0, 1.0, n + 1)
        return np.c_[t, radius * np.sin(w * t), radius * np.cos(w * t)]

    cos_theta = 1.0 / math.hypot(1.0, radius * w)
    exact = -turns * (1.0 - cos_theta)
    w1, w2 = tp.polygon_writhe(helix(1000)), tp.polygon_writhe(helix(2000))
    assert abs(w2 - exact) < 1e-3  # converging ...
    assert (w1 - exact) / (w2 - exact) == pytest.approx(2.0, rel=0.02)  # ... like h
    assert 2 * w2 - w1 == pytest.approx(exact, abs=2e-5)


def test_writhe_of_a_state_converges_like_h2(spatial_equilibria) -> None:  # noqa: ANN001
    """Polygons of a real state (st = 2, phi = 1.5): the error of the writhe falls 4-fold
    per halving of the spacing; the extrapolated value is 1e-11 from the limit."""
    eq = spatial_equilibria[(2.0, 1.5)]
    ref = tp.topology(eq, tol=1e-13)
    assert ref.converged
    errors = [tp.polygon_writhe(eq.shape(tp.sampling(n)).position) - ref.Wr
              for n in (64, 128, 256, 512)]
    assert abs(errors[0]) > 1e-6
    for a, b in zip(errors, errors[1:]):
        assert a / b == pytest.approx(4.0, rel=0.03)
    assert abs(tp.topology(eq).Wr - ref.Wr) < 1e-11


def _planar_self_crossing(st: float) -> bool:
    """Whether the closed-form planar buckled shape (DESIGN.md section 5), closed by the x
    axis beyond its ends, crosses itself: a brute-force test of every pair of chords of a
    fine sampling (strict sign changes of the 2D orientations)."""
    from valrod.rod import closed_form as cf

    xy = cf.planar_state(st, np.linspace(0.0, 1.0, 1201))[:, 10:12]
    far = 10.0 * st
    pts = np.vstack([[-far, 0.0], xy, [1.0 + far, 0.0]])
    a, b = pts[:-1], pts[1:]

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    A, B = a[:, None, :], b[:, None, :]
    C, D = a[None, :, :], b[None, :, :]
    cross = (orient(A, B, C) * orient(A, B, D) < 0) & (orient(C, D, A) * orient(C, D, B) < 0)
    return bool(np.any(np.triu(cross, 2)))


def test_planar_states_have_no_writhe() -> None:
    for st in (2.0, 4.0, 6.0):  # st > 3: the planar branch beyond its branch point
        assert not _planar_self_crossing(st)
        t = tp.topology(solve(st, 0.0))
        assert t.converged and not t.crossing
        assert abs(t.Wr) < 1e-13 and abs(t.Tw) < 1e-13


def test_a_planar_shape_that_crosses_itself_has_no_writhe() -> None:
    """From st ~ 7 the planar buckled shape's lobes overlap: its centreline passes through
    itself (exactly in its plane, where every solid angle is 0), so Wr is undefined."""
    for st in (7.0, 10.0):
        assert _planar_self_crossing(st)
        t = tp.topology(solve(st, 0.0))
        assert t.crossing and math.isnan(t.Wr) and math.isnan(t.Lk)


def test_straight_rod_is_all_twist() -> None:
    eq = solve(1.0, 2.5)
    t = tp.topology(eq)
    assert t.Wr == 0.0
    assert t.Tw == pytest.approx(2.5 / (2 * math.pi), rel=1e-14)


def test_mirror_image_has_opposite_twist_and_writhe() -> None:
    for phi in (1.0, 2.5):
        a, b = solve(2.0, phi), solve(2.0, -phi)
        assert a.converged and b.converged
        ta, tb = tp.topology(a), tp.topology(b)
        assert abs(ta.Wr) > 0.05
        assert tb.Wr == pytest.approx(-ta.Wr, abs=1e-10)
        assert tb.Tw == pytest.approx(-ta.Tw, abs=1e-10)


def _offsets(br) -> np.ndarray:  # noqa: ANN001
    """(phi - alpha Q st - 2 pi Wr) / 4 pi per row: a whole number on a twist path."""
    return (br["phi"] - br.alpha * br["Q"] * br["st"] - 2 * math.pi * br["Wr"]) / FOUR_PI


def _is_planar(eq) -> bool:  # noqa: ANN001
    P = eq.shape(201).position
    return bool(np.linalg.svd(P - P.mean(axis=0), compute_uv=False)[-1] < 1e-8)


def _check_link_identity(br) -> None:  # noqa: ANN001
    """phi - alpha Q st - 2 pi Wr is a multiple of 4 pi to 1e-8 at every row where Wr is
    defined; it is undefined only at planar states whose centreline passes through itself
    (the loop; for st >~ 7 also the planar shapes at phi = 0 and 4 pi), and it changes only
    across those: 0 from phi = 0 to the loop, then 4 pi (phi decreasing through the loop
    at +2 pi) or -4 pi (increasing through -2 pi)."""
    x = _offsets(br)
    np.testing.assert_allclose(br["Tw"], br.alpha * br["Q"] * br["st"] / (2 * math.pi), rtol=0,
                               atol=1e-15)
    assert np.all(np.isfinite(br["Tw"]))
    defined = np.isfinite(x)
    undefined = np.nonzero(~defined)[0]
    assert all(_is_planar(br.equilibrium(int(i))) for i in undefined), undefined
    loops = [p for p in br.special_points if p.kind == "planar" and p.info.get("loop")]
    # at the loop: its phi (at st = 3 a fold sits there too, and the planar row of the loop
    # can be one of several rows at phi = 2 pi)
    assert loops and all(np.min(np.abs(br["phi"][undefined] - p.phi)) <= 1e-9 for p in loops)
    n = np.round(x[defined])
    assert np.max(np.abs(x[defined] - n)) * FOUR_PI < 1e-8
    rows = np.nonzero(defined)[0]
    start = int(np.nonzero(br["step"] == 0)[0][0])
    first = int(np.argmin(np.abs(rows - start)))  # the start, or the next row if it crosses
    assert n[first] == 0
    for k in range(len(rows) - 1):
        if n[k] != n[k + 1]:
            lo, hi = rows[k], rows[k + 1]
            assert np.any((undefined > lo) & (undefined < hi)), (lo, hi, n[k], n[k + 1])
            assert abs(n[k + 1] - n[k]) == 1  # one crossing: Wr jumps by 2
    assert set(np.unique(n).tolist()) <= {-1.0, 0.0, 1.0}


def test_link_identity_on_the_st2_twist_path(twist2_forward) -> None:  # noqa: ANN001
    br = twist2_forward
    _check_link_identity(br)
    n = np.round(_offsets(br))
    assert set(n[np.isfinite(n)].tolist()) == {0.0, 1.0}  # the loop at +2 pi is passed


def test_loop_is_a_crossing_and_the_writhe_tends_to_plus_and_minus_one(twist2_forward) -> None:  # noqa: ANN001
    """At the planar loop (phi = 2 pi) the centreline passes through itself: Wr undefined.
    Just above 2 pi (before the loop, in path order) Wr -> +1, just below it Wr -> -1; Tw
    -> 0 (Q = 0 at the loop)."""
    br = twist2_forward
    loop = next(p for p in br.special_points if p.kind == "planar" and p.info.get("loop"))
    eq = br.equilibrium(loop.index)
    t = tp.topology(eq)
    assert t.crossing and math.isnan(t.Wr) and math.isnan(br["Wr"][loop.index])
    for delta in (1e-2, 1e-4):
        above = tp.topology(solve(2.0, 2 * math.pi + delta, guess=eq))
        below = tp.topology(solve(2.0, 2 * math.pi - delta, guess=eq))
        assert not above.crossing and not below.crossing
        assert abs(above.Wr - 1.0) < 2 * delta and abs(below.Wr + 1.0) < 2 * delta
        assert abs(above.Tw) < 2 * delta and abs(below.Tw) < 2 * delta


def test_branch_columns_are_the_topology_of_the_rows(twist2_forward) -> None:  # noqa: ANN001
    br = twist2_forward
    for i in (0, len(br) // 3, len(br) - 1):
        t = tp.topology(br.equilibrium(i))
        assert br["Tw"][i] == pytest.approx(t.Tw, abs=1e-12)
        assert br["Wr"][i] == pytest.approx(t.Wr, abs=1e-10)
        assert br["Lk"][i] == pytest.approx(t.Lk, abs=1e-10)


def test_not_an_equilibrium_has_no_topology() -> None:
    bad = replace(solve(2.0, 1.0), status=Status.MAX_ITERATIONS)
    with pytest.raises(ValueError, match="not an equilibrium"):
        tp.topology(bad)


@pytest.mark.slow
@pytest.mark.parametrize("st", [s for s in TABLE2_ST if s != 2.0])
def test_link_identity_on_the_table2_paths(st: float) -> None:
    br = twist_path(st, both=False, direction=paper_direction(st), classify=False)
    _check_link_identity(br)
