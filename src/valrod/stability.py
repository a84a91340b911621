"""Direct stability test of one equilibrium: conjugate points of the second variation.

Stability is that of the paper's control: st and phi imposed, i.e. a rod of fixed length
clamped at s = 0 and clamped (position and rotation) at the sleeve s = 1. An equilibrium is
a strict local energy minimum, modulo the rotational symmetry about x (DESIGN.md section 3),
iff the second variation is positive definite on variations orthogonal to the symmetry
orbit. Its Morse index (number of negative eigenvalues) is the number of conjugate points in
(0, 1) (Jacobi's test).

Jacobi fields are the solutions of the variational equations of the rod; the six that meet
the linearised clamp (dq(0) = 0, dr(0) = 0) start from dF(0), dM(0). s is conjugate when a
combination of them has zero configuration perturbation D = [dtheta; dr] at s (dtheta =
2 A(q) dq the body-frame small rotation, A of paper eq. (5)): det D(s) = 0.

The symmetry field h (``model.symmetry_generator`` of the state, clamp data
(e1 x F(0), e1 x M(0))) is one of the six and has D_h(s) = [R^T e_x - e1; e_x x r], zero at
s = 1 for every equilibrium, so det D(1) = 0 always. It is factored out: with the clamp basis
[c_h, C_perp] (C_perp an orthonormal complement of c_h in R^6), the reduced determinant

    Delta(s) = det[ D_h(s) / (1 - s), D(s) C_perp ],   Delta(1) with -dD_h/ds(1),

has the sign of det D on (0, 1) and is nonzero at s = 1 at a regular equilibrium. The index
is the number of sign changes of Delta on (0, 1]; Delta(1) = 0 is a fold or a bifurcation
point (stability undecided, ``stable=None``).

The five fields C_perp are integrated numerically (``_stability_kernels``) from each
multiple-shooting node (the base state stays accurate under tension) and re-orthonormalised
at every accepted step, where the sign of Delta is also evaluated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from valrod.equilibrium import shooting as sh
from valrod.equilibrium.loads import response
from valrod.equilibrium.solver import Equilibrium, Status
from valrod.kernels import compiled as kern
from valrod.kernels.blas import single_threaded
from valrod.rod.equations import N_STATE
from valrod.rod.problem import VAL

__all__ = ["StabilityResult", "stability", "stability_of", "stability_keys", "summary", "MARGINAL"]

MARGINAL = 1e-9
"""Margins below this are treated as Delta(1) = 0 (fold or bifurcation point). The margin
falls linearly to a noise floor of 1e-12..1e-15 at folds located to 1e-10 (st = 1.25,
T ~ 140); 2e-4 away in phi it is ~1e-5, and at st = 3 +- 1e-3 on the planar branch 4e-5."""

# Largest step as a fraction of the local growth length 1 / (st (sqrt|F| + |M|)) of the
# Jacobi fields, and in absolute terms, so two close conjugate points are not lost inside
# one step and the fields (which the step control does not see) stay accurate.
_GROWTH_STEP = 0.5
_MAX_STEP = 1.0 / 32.0


@dataclass
class StabilityResult:
    """Outcome of the conjugate-point test of one equilibrium.

    index: Morse index (number of conjugate points in (0, 1)); stable: True iff index is 0,
    None if undecided (straight rod, marginal point, numerical failure);
    conjugate_points: s of each sign change of Delta (located inside its step by the
    Illinois method, to about the integration accuracy); margin: |Delta(1)| normalised, as
    the inverse condition number of the reduced 6x6 matrix at s = 1 built with a unit
    symmetry column and an orthonormal (R^13) basis of the other five fields (in [0, 1],
    independent of that basis and of the rotation about x, zero at folds and branch
    points); message: what was found; status: one word for it, "stable", "unstable",
    "marginal" (Delta(1) ~ 0), "undecided" (straight rod, no symmetry field) or "failed"
    (the sweep could not be completed: ``message`` says why).
    """

    index: int
    stable: bool | None
    conjugate_points: list[float]
    margin: float
    message: str
    trace: tuple[np.ndarray, np.ndarray] = field(
        default_factory=lambda: (np.empty(0), np.empty(0)), repr=False
    )
    """(s, Delta) after every accepted step (Delta up to a positive factor): diagnostics."""
    status: str = ""

    def __post_init__(self) -> None:
        if not self.status:
            self.status = ("undecided" if self.stable is None
                           else "stable" if self.stable else "unstable")


def _clamp_basis(eq: Equilibrium) -> tuple[np.ndarray, float]:
    """(C_perp, |c_h|): an orthonormal complement (6, 5) of c_h = (e1 x F(0), e1 x M(0)).

    C_perp is built in a frame that turns with the equilibrium about x, so rotating the
    equilibrium rotates C_perp with it (the sweep, and hence the margin, are then invariant
    under the symmetry, not only the sign of Delta).
    """
    F, M = eq.unknowns[0:3], eq.unknowns[3:6]
    c_h = np.array([0.0, -F[2], F[1], 0.0, -M[2], M[1]])
    norm = float(np.linalg.norm(c_h))
    if norm == 0.0:
        return np.zeros((6, 5)), 0.0
    f, m = F[1:3], M[1:3]
    a = m if np.linalg.norm(m) >= np.linalg.norm(f) else f
    a = a / np.linalg.norm(a)
    E = np.zeros((6, 6))  # columns: e_F1, e_M1, (a, 0), (Ja, 0), (0, a), (0, Ja)
    E[0, 0] = 1.0
    E[3, 1] = 1.0
    E[1:3, 2] = a
    E[1:3, 3] = (-a[1], a[0])
    E[4:6, 4] = a
    E[4:6, 5] = (-a[1], a[0])
    coords = E.T @ (c_h / norm)  # invariant under the rotation about x
    Qc = np.linalg.qr(coords[:, None], mode="complete")[0]
    return np.ascontiguousarray(E @ Qc[:, 1:]), norm


def _max_step(eq: Equilibrium, starts: np.ndarray) -> float:
    rate = 0.0
    for y in starts:
        rate = max(rate, math.sqrt(float(np.linalg.norm(y[0:3]))) + float(np.linalg.norm(y[3:6])))
    rate *= eq.st
    return _MAX_STEP if rate == 0.0 else min(_MAX_STEP, _GROWTH_STEP / rate)


def _margin(mat: np.ndarray) -> float:
    """Inverse condition number of [unit symmetry column, D of orthonormal fields] at s = 1.

    Independent of the basis chosen for the five fields and of the rotation about x; zero
    exactly where Delta(1) = 0.
    """
    norm = float(np.linalg.norm(mat[:, 0]))
    if norm == 0.0 or not np.all(np.isfinite(mat)):
        return 0.0
    X = mat.copy()
    X[:, 0] /= norm
    sv = np.linalg.svd(X, compute_uv=False)
    return float(sv[-1] / sv[0])


@single_threaded
def stability(eq: Equilibrium) -> StabilityResult:
    """Classify one equilibrium (st and phi imposed) by the conjugate-point test.

    ValueError if ``eq`` is not an equilibrium; a straight rod (status STRAIGHT) returns
    ``stable=None``.
    """
    if eq.status is Status.STRAIGHT:
        return StabilityResult(0, None, [], 0.0,
                               "straight rod: the axial force is indeterminate, stability undecided")
    if not eq.converged:
        raise ValueError(f"stability needs a converged equilibrium, got status {eq.status.name} "
                         f"({eq.message})")
    if not (np.all(np.isfinite(eq.unknowns)) and math.isfinite(eq.st) and math.isfinite(eq.alpha)):
        return StabilityResult(0, None, [], math.nan,
                               "the equilibrium is not finite (NaN or infinite unknowns, st or "
                               "alpha): stability cannot be tested", status="failed")
    C_perp, norm_h = _clamp_basis(eq)
    if norm_h == 0.0:
        return StabilityResult(0, None, [], 0.0,
                               "F(0) and M(0) are both along x (straight shape): the symmetry "
                               "field vanishes, stability undecided")
    starts = np.ascontiguousarray(eq.node_states())
    nodes = sh.uniform_nodes(eq.segments)
    fields0 = np.zeros((N_STATE, kern.NFIELD))
    fields0[0:6] = C_perp
    opts = eq.options
    trace_s = np.empty(opts.max_steps + 1)
    trace_d = np.empty(opts.max_steps + 1)
    conj = np.empty(kern.MAX_CONJUGATE)
    nconj, ntrace, mat, _, _, status = kern.conjugate_sweep(
        starts, nodes, float(eq.st), float(eq.alpha), fields0, 1.0 / norm_h, opts.rtol,
        opts.atol, _max_step(eq, starts), opts.max_steps, trace_s, trace_d, conj,
    )
    trace = (trace_s[:ntrace].copy(), trace_d[:ntrace].copy())
    points = [float(v) for v in conj[: min(nconj, kern.MAX_CONJUGATE)]]
    if status != kern.STATUS_OK:
        return StabilityResult(int(nconj), None, points, math.nan,
                               f"conjugate-point sweep failed: {kern.status_message(status)}",
                               trace, status="failed")
    margin = _margin(mat)
    if not math.isfinite(margin) or margin < MARGINAL:
        return StabilityResult(
            int(nconj), None, points, margin,
            f"marginal: Delta(1) ~ 0 (margin {margin:.1e}), a fold or bifurcation point; "
            f"{nconj} sign change(s) counted", trace, status="marginal",
        )
    if nconj == 0:
        message = "stable: no conjugate point in (0, 1)"
    else:
        where = ", ".join(f"{p:.4f}" for p in points)
        message = f"unstable: Morse index {nconj} (conjugate points at s = {where})"
    return StabilityResult(int(nconj), nconj == 0, points, margin, message, trace)


def stability_of(eq: Equilibrium) -> StabilityResult:
    """The direct test of a state with st and phi imposed, computed once (kept in ``eq.memo``).

    Never raises: a state that is not an equilibrium, or of a problem with no direct test,
    has ``stable`` None and says why."""
    result = eq.memo.get("stability")
    if result is None:
        if eq.problem is not VAL:
            result = StabilityResult(0, None, [], math.nan,
                                     f"no direct stability test for the {eq.problem.name}")
        elif eq.success:
            result = stability(eq)
        else:
            result = StabilityResult(0, None, [], math.nan, f"not an equilibrium: {eq.status.value}")
        eq.memo["stability"] = result
    return result


def stability_keys(eq: Equilibrium) -> dict[str, object]:
    """The JSON keys of a state's stability: ``stable`` (True, False or None) and ``stability``
    (what the test found)."""
    result = stability_of(eq)
    return {"stable": result.stable, "stability": result.message}


def summary(eq: Equilibrium) -> dict[str, object]:
    """``eq.to_dict()`` with its ``stability_keys`` in their place, after ``nfev`` (the
    order of ``valrod solve --json`` and of a sweep's results table)."""
    out: dict[str, object] = {}
    for k, v in eq.to_dict().items():
        out[k] = v
        if k == "nfev":
            out.update(stability_keys(eq))
    return out


# ---------------------------------------------------------------------------- under each control
CONTROLS = ("angle", "torque")  # sleeve rotation: phi imposed, or the torque Q (phi free)
FEEDS = ("length", "pull")  # sleeve feed: st imposed, or the pull P (st free)


@dataclass(frozen=True)
class ControlStability:
    """Stability of a state under the chosen controls: stable None when undecided."""

    control: str
    feed: str
    stable: bool | None
    index: int | None
    message: str


# A stiffness eigenvalue below this (relative to 1 + |K|) is a fold of that control: undecided
MARGINAL_STIFFNESS = 1e-8


def stability_under(eq: Equilibrium, control: str = "angle", feed: str = "length") -> ControlStability:
    """Stability with the sleeve's rotation under ``control`` (angle | torque) and its feed
    under ``feed`` (length | pull).

    The direct test (``stability_of(eq)``) gives the Morse index i0 of the second variation
    with st and phi imposed. A freed quantity adds one direction to the variations, on
    which the loads' potential (-Q phi, +P st: linear) adds nothing of second order; the
    Schur complement of the fixed-control Hessian in the free-control one is the stiffness
    K of ``response`` restricted to the freed quantities. By Haynsworth's inertia
    additivity the index under the chosen controls is i0 + (negative eigenvalues of that
    K): under torque control a state stable with phi imposed stays stable while dQ/dphi > 0
    and loses stability at the torque maximum; under pull control while dP/dst < 0.
    """
    if control not in CONTROLS:
        raise ValueError(f"control must be one of {', '.join(CONTROLS)}, got {control!r}")
    if feed not in FEEDS:
        raise ValueError(f"feed must be one of {', '.join(FEEDS)}, got {feed!r}")
    base = stability_of(eq)
    if control == "angle" and feed == "length":
        return ControlStability(control, feed, base.stable, base.index if base.stable is not None else None,
                                base.message)
    if base.stable is None:
        return ControlStability(control, feed, None, None, f"undecided: {base.message}")
    K = response(eq).stiffness
    keep = [i for i, free in enumerate((control == "torque", feed == "pull")) if free]
    Ks = K[np.ix_(keep, keep)]
    if not np.all(np.isfinite(Ks)):
        return ControlStability(control, feed, None, None, "undecided: the stiffness is not finite")
    eig = np.linalg.eigvalsh(Ks)
    names = {0: "dQ/dphi", 1: "-dP/dst"}
    what = ", ".join(f"{names[i]} = {K[i, i]:.6g}" for i in keep)
    if np.min(np.abs(eig)) < MARGINAL_STIFFNESS * (1.0 + float(np.max(np.abs(Ks)))):
        return ControlStability(control, feed, None, None,
                                f"marginal: a fold under these controls ({what})")
    index = int(base.index) + int(np.sum(eig < 0))
    where = f"index {base.index} with st and phi imposed, stiffness {what}"
    return ControlStability(control, feed, index == 0, index,
                            f"{'stable' if index == 0 else 'unstable'}: Morse index {index} ({where})")
