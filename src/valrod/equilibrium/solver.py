"""Newton solver for one equilibrium of the VAL elastica, and its result object.

The shooting residual r(u; st, phi) of ``valrod.equilibrium.shooting`` has a singular Jacobian at
every solution because of the rotational symmetry about x. Newton works on the bordered
system (DESIGN.md section 3)::

    r(u) + mu * w = 0          (w: left null direction of dr/du)
    g . (u - u_ref) = 0        (g: symmetry generator at the reference solution)

whose matrix [[J, w], [g^T, 0]] is regular; the unfolding parameter mu must come out
~0 and is reported with every solution. Continuation appends one more unknown (st or
phi) and one more row (the pseudo-arclength condition) to the same system.
"""

from __future__ import annotations

import enum
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from valrod import interrupts
from valrod.equilibrium import shooting as sh
from valrod.kernels.blas import single_threaded
from valrod.rod.equations import N_STATE, invariants
from valrod.rod.problem import VAL, Problem

# Residual and integrator tolerances above this do not give an equilibrium to plotting
# accuracy: they are refused as bad input.
MAX_TOLERANCE = 1e-4

# Below these no solve can succeed in double precision: the end conditions are O(1)
# quantities resolved to about eps = 2.2e-16 at best (tol), and DOP853 cannot control its
# local error below about 100 eps (rtol, as scipy's solve_ivp).
MIN_TOL = 1e-15
MIN_RTOL = 100 * 2.220446049250313e-16

# The integrator's atol when none is given: rtol times this (1e-12 at the default rtol). A
# fixed atol of 1e-12 was the floor of tight tolerances: at rtol = 1e-13 (st 80, phi 60) the
# small forces kept an integration error of 2e-10 (issue 32).
ATOL_PER_RTOL = 1e-2

# Largest arc-length ratio: beyond it the forces (~1/st^2) and moments (~1/st) of the
# buckled rod fall to the round-off of the end conditions (at st = 1e6 Newton stalls at a
# residual of 1e-7), and st -> 1e300 makes the planar start numerically straight.
ST_MAX = 1e4

# Largest |phi|: the sleeve rotation is phi modulo 4 pi, and beyond ~1e4 rad the spacing of
# doubles (1.8e-12 at 1e4, 2e134 at 1e150) no longer resolves it to the solver's accuracy.
PHI_MAX = 1e4

# Largest integration step budget per segment (the kernels allocate max_steps + 2 nodes).
MAX_STEPS_LIMIT = 10_000_000


class Status(enum.Enum):
    """Outcome of a solve. Only CONVERGED and STRAIGHT are equilibria."""

    CONVERGED = "converged"
    STRAIGHT = "straight rod: axial force indeterminate"
    MAX_ITERATIONS = "no convergence within the iteration limit"
    DIVERGED = "Newton iterates diverged"
    INTEGRATION_FAILED = "integration of the rod equations failed"
    SPURIOUS_ROOT = "converged to the sleeve rotation phi + 2 pi (spurious root)"
    SINGULAR = "singular Newton matrix"
    BAD_GUESS = "the guess is not a usable state (non-finite, or unknowns that do not fit its segments)"
    STALLED = "Newton stalled: no decrease of the residual along the Newton direction"
    NOT_EQUILIBRIUM = "the bordered system converged to a point that is not an equilibrium"
    NO_EQUILIBRIUM = "no equilibrium has the imposed load (beyond its limit)"


@dataclass(frozen=True)
class SolverOptions:
    """Newton and integrator settings.

    tol: convergence threshold on the scaled residual max-norm (end conditions
    absolute; continuity of F and M relative to 1 + |F|, |M|).
    rtol, atol: DOP853's relative and absolute tolerances; atol None (the default) follows
    rtol, rtol * ATOL_PER_RTOL (1e-12 at the default rtol). ``tol`` bounds the residual of
    the solver's own integration; ``reach_tolerance`` checks it re-integrated.
    segments: number of shooting segments, or None to choose it from the growth rate
    exp(st*sqrt(|F|)) of the guess.
    """

    tol: float = 1e-10
    max_iter: int = 40
    rtol: float = 1e-10
    atol: float = None  # type: ignore[assignment]  # None: rtol * ATOL_PER_RTOL (__post_init__)
    segments: int | None = None
    max_steps: int = 50_000
    freeze_below: float = 1e-5  # residual below which the step grid is kept fixed

    def __post_init__(self) -> None:
        for name in ("tol", "rtol", "atol", "freeze_below"):
            value = getattr(self, name)
            if name == "atol" and value is None:  # rtol is a checked float by now
                value = self.rtol * ATOL_PER_RTOL
            set_field(self, name, positive_real(name, value))
        for name in ("tol", "rtol", "atol"):
            v = getattr(self, name)
            if v > MAX_TOLERANCE:
                raise ValueError(f"{name} = {v:g} is too loose to give an equilibrium to plotting "
                                 f"accuracy; use a value <= {MAX_TOLERANCE:g}")
        if self.tol < MIN_TOL:
            raise ValueError(f"tol = {self.tol:g} is below the round-off of double precision: the "
                             f"residual (end conditions of order 1) cannot get below ~1e-16; use "
                             f"tol >= {MIN_TOL:g} (1e-12 is reachable at most states)")
        if self.rtol < MIN_RTOL:
            raise ValueError(f"rtol = {self.rtol:g} is below the round-off of double precision: the "
                             f"integrator cannot control its error below {MIN_RTOL:.1e}; use "
                             f"rtol >= {MIN_RTOL:.1e}")
        set_field(self, "max_iter", integer("max_iter", self.max_iter, 1, 100_000))
        set_field(self, "max_steps", integer("max_steps", self.max_steps, 1, MAX_STEPS_LIMIT))
        if self.segments is not None:
            set_field(self, "segments", integer("segments", self.segments, 1, 256, "or None"))

    @property
    def integration(self) -> sh.Integration:
        return sh.Integration(rtol=self.rtol, atol=self.atol, max_steps=self.max_steps)


def set_field(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)  # normalise a field of a frozen dataclass


def positive_real(name: str, value: object, allow_inf: bool = False) -> float:
    """``value`` as a float if it is a real number > 0 (finite unless ``allow_inf``);
    ValueError naming ``name`` otherwise (bools, strings, NaN are refused)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    v = float(value) if ok else math.nan  # type: ignore[arg-type]
    if not (ok and v > 0 and (allow_inf or math.isfinite(v))):
        kind = "positive number" if allow_inf else "positive finite number"
        raise ValueError(f"{name} must be a {kind}, got {value!r}")
    return v


def integer(name: str, value: object, lo: int, hi: int, extra: str = "") -> int:
    """``value`` as an int if it is an integer (Python or numpy, not bool) in [lo, hi]."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not (ok and lo <= int(value) <= hi):  # type: ignore[call-overload]
        rng = f">= {lo}" if hi >= 10**6 else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be an integer {rng}{' ' + extra if extra else ''}, got {value!r}")
    return int(value)  # type: ignore[call-overload]


@dataclass
class Bordering:
    """The extra rows and columns that make the shooting system regular.

    u_ref, g: phase condition g.(u - u_ref) = 0; w: unfolding direction.
    For continuation, ``free`` names the free control ("st" or "phi") and
    (t_u, t_lam, u_pred, lam_pred) define the pseudo-arclength row
    t_u.(u - u_pred) + t_lam (lam - lam_pred) = 0. A nonlinear row (an imposed load, e.g.
    the pull at the sleeve) is given instead as ``row(evaluation)`` -> (value, d/du, d/dlam),
    the derivatives only needed (and only computed) when the evaluation has a Jacobian.
    ``more`` frees further controls, each with its row: (name, row(evaluation) -> (value,
    d/du, {control: d/dcontrol})), e.g. st and phi both free under an imposed pull and
    torque.
    """

    u_ref: np.ndarray
    g: np.ndarray
    w: np.ndarray
    free: str | None = None
    t_u: np.ndarray | None = None
    t_lam: float = 0.0
    u_pred: np.ndarray | None = None
    lam_pred: float = 0.0
    row: Callable[[sh.Evaluation], tuple[float, np.ndarray | None, float]] | None = None
    more: tuple[tuple[str, Callable[[sh.Evaluation], tuple[float, np.ndarray | None, dict[str, float]]]],
                ...] = ()

    @property
    def controls(self) -> list[str]:
        """The free controls, in the order of their columns after u and mu."""
        return ([self.free] if self.free else []) + [name for name, _ in self.more]


# Bordered systems up to this size (8 segments) are solved by numpy (no scipy import),
# larger ones by scipy's reusable LU factors (see Factored).
LAPACK_FACTOR_SIZE = 6 + 13 * 7 + 2

# Vectors of the block inverse iteration that finds near-null directions (a tight loop
# has two: its slide along the rod and, nearly, its turn about it).
_BLOCK = 4


@dataclass
class Factored:
    """LU factors of the row- and column-equilibrated matrix D_r A D_c.

    The bordered matrices mix forces of order 1e3 with positions of order 1 and carry
    rows of very different size (the arclength row, the st column); equilibration keeps
    the partial-pivoting LU accurate.

    Up to ``LAPACK_FACTOR_SIZE`` unknowns (8 segments) each solve is one numpy LAPACK
    gesv (LU with partial pivoting, then the triangular solves): at these sizes the
    refactorisation costs microseconds, and ``valrod solve`` need not import scipy.linalg
    (~0.2 s). Larger systems keep scipy's LU factors (``lu``) and reuse them.
    """

    lu: tuple[np.ndarray, np.ndarray] | None
    dr: np.ndarray
    dc: np.ndarray
    scaled: np.ndarray
    _cache: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = field(
        default=None, repr=False, compare=False)
    _small_sv: np.ndarray | None = field(default=None, repr=False, compare=False)

    @classmethod
    def of(cls, A: np.ndarray) -> Factored:
        r = np.max(np.abs(A), axis=1)
        dr = 1.0 / np.where(r > 0, r, 1.0)
        A1 = A * dr[:, None]
        c = np.max(np.abs(A1), axis=0)
        dc = 1.0 / np.where(c > 0, c, 1.0)
        As = A1 * dc[None, :]
        if As.shape[0] <= LAPACK_FACTOR_SIZE:
            if not np.all(np.isfinite(As)):
                raise ValueError("non-finite entries in the Newton matrix")
            return cls(None, dr, dc, As)
        import scipy.linalg as sla

        return cls(sla.lu_factor(As, check_finite=False), dr, dc, As)

    def _solve_scaled(self, b: np.ndarray, trans: int) -> np.ndarray:
        if self.lu is not None:
            import scipy.linalg as sla

            return sla.lu_solve(self.lu, b, trans=trans, check_finite=False)
        try:
            return np.linalg.solve(self.scaled.T if trans else self.scaled, b)
        except np.linalg.LinAlgError:  # an exactly zero pivot: as scipy's LU, no solution
            return np.full_like(b, np.nan)

    def solve_truncated(self, b: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
        """Minimum-norm x with A x = b restricted to singular values >= rcond * max.

        Used when the full Newton step fails: a localized loop under high tension can
        slide along or turn about the rod at exponentially small cost, which leaves
        near-null directions whose residual is far below the tolerance anyway.

        With LU factors the near-null singular subspaces come from inverse iteration on
        those factors (``_near_null``): x = (I - V V^T) A^-1 (I - U U^T) b, the same
        minimum-norm solution as the truncated SVD at O(n^2) per solve instead of an
        O(n^3) SVD (0.3 s at 64 segments). Small systems take the SVD itself.
        """
        nn = self._near_null(rcond) if self.lu is not None else None
        if nn is None:
            U, S, Vt = np.linalg.svd(self.scaled)
            keep = S >= rcond * S[0]
            y = (Vt[keep].T * (1.0 / S[keep])) @ (U[:, keep].T @ (self.dr * b))
            return self.dc * y
        Un, Vn, _ = nn
        c = self.dr * b
        c = c - Un @ (Un.T @ c)
        y = self._solve_scaled(c, 0)
        y = y - Vn @ (Vn.T @ y)
        return self.dc * y

    def solve_truncated_weighted(self, b: np.ndarray, row_weights: np.ndarray,
                                 rcond: float = 1e-10) -> np.ndarray:
        """Truncated solve of A x = b with the residual measured in the rows' own weights
        (those of the convergence test) instead of the equilibration's.

        Truncation leaves the part of b along the near-null left direction unsolved, and
        which part that is depends on the metric of the rows: with the equilibration's
        it can be the very component the convergence test weighs most (at st = 1.15,
        phi = -18.45, T = 527 it left the scaled residual at 1.0002e-10, just above the
        tolerance, where this metric leaves 5e-12). One SVD, O(n^3): a fallback when
        the other steps fail.
        """
        M = (row_weights / self.dr)[:, None] * self.scaled
        U, S, Vt = np.linalg.svd(M)
        keep = S >= rcond * S[0]
        y = (Vt[keep].T * (1.0 / S[keep])) @ (U[:, keep].T @ (row_weights * b))
        return self.dc * y

    def _extremes(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(largest singular value, the ``_BLOCK`` smallest singular values s ascending,
        their right vectors V and left vectors U) of the equilibrated matrix, from the LU
        factors (cached).

        Block inverse iteration on (A A^T)^-1 = A^-T A^-1 (two sweeps: the near-null
        values of tight loops lie orders of magnitude below the next ones, so the block
        converges to rounding at once) gives the left block; the SVD of A^-1 times it
        (n x 4) gives the triplets, accurate because A^-1 magnifies exactly the
        near-null directions. The largest singular value by power iteration (it only
        sets the scale of the thresholds).
        """
        if self._cache is not None:
            return self._cache
        assert self.lu is not None
        import scipy.linalg as sla

        A = self.scaled
        n = A.shape[0]
        p = min(_BLOCK, n)
        rng = np.random.default_rng(12345)  # fixed: solves are reproducible
        X = np.linalg.qr(rng.standard_normal((n, p)))[0]
        ok = True
        for _ in range(2):
            X = sla.lu_solve(self.lu, X, trans=0, check_finite=False)
            X = sla.lu_solve(self.lu, X, trans=1, check_finite=False)
            if not np.all(np.isfinite(X)):
                ok = False
                break
            X = np.linalg.qr(X)[0]
        x = np.asarray(rng.standard_normal(n), dtype=float)
        top = 0.0
        for _ in range(50):
            y = A.T @ (A @ x)
            nrm = float(np.linalg.norm(y))
            if nrm == 0.0:
                break
            new_top = math.sqrt(nrm / float(np.linalg.norm(x)))
            x = y / nrm
            done = abs(new_top - top) <= 1e-4 * new_top
            top = new_top
            if done:
                break
        Z = sla.lu_solve(self.lu, X, trans=0, check_finite=False) if ok else X
        if not (ok and np.all(np.isfinite(Z))):
            self._cache = (top, np.zeros(0), np.zeros((n, 0)), np.zeros((n, 0)))
            return self._cache
        Vz, Sz, Qt = np.linalg.svd(Z, full_matrices=False)
        with np.errstate(divide="ignore"):
            sv = 1.0 / Sz  # ascending
        self._cache = (top, sv, Vz, X @ Qt.T)
        return self._cache

    def _near_null(self, rcond: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(U, V, s): the singular triplets of the equilibrated matrix below rcond * max,
        or None if the block cannot tell them (all of it below: use the full SVD)."""
        top, sv, V, U = self._extremes()
        if top == 0.0 or sv.size == 0:
            return None
        k = int(np.sum(sv < rcond * top))
        if k == sv.size:
            return None
        return U[:, :k], V[:, :k], sv[:k]

    def soft_directions(self, rcond: float = 1e-9, gate: float = 1e-6) -> np.ndarray:
        """Right singular vectors of the equilibrated matrix below ``rcond`` times the
        largest, in the unscaled unknowns (columns; none if the smallest LU pivot is above
        ``gate`` times the largest, the cheap test that there is nothing to find).

        These are the directions a solve cannot determine from an accurate matrix: the
        slide of a tight loop along the rod, whose stiffness is below the integration
        error of the Jacobian, so its weight in any solution is that error over the
        singular value (a tenth of a radian on a unit tangent at st = 1.05, T ~ 6000).
        """
        n = self.scaled.shape[0]
        if not self.ill_conditioned(gate):
            return np.zeros((n, 0))
        nn = self._near_null(rcond) if self.lu is not None else None
        if nn is None:
            _, S, Vt = np.linalg.svd(self.scaled)
            V = Vt[S < rcond * S[0]].T
        else:
            V = nn[1]
        return self.dc[:, None] * V

    def ill_conditioned(self, ratio: float = 1e-11) -> bool:
        """True if the smallest LU pivot of the equilibrated matrix is below ``ratio`` times
        the largest: a near-null direction, such as the slide of a tight loop along the rod
        (its stiffness falls like exp(-sqrt(T) st), below rounding at T ~ 1000), whose
        component in a solve is rounding noise amplified by 1 / pivot."""
        if self.lu is None:
            # small systems (numpy solves, no LU kept): the singular values, just as cheap,
            # computed once per matrix (Newton and the tangent ask several times)
            if self._small_sv is None:
                self._small_sv = np.linalg.svd(self.scaled, compute_uv=False)
            d = self._small_sv
        else:
            d = np.abs(np.diag(self.lu[0]))
        top = float(np.max(d)) if d.size else 0.0
        return top == 0.0 or float(np.min(d)) < ratio * top

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x with A x = b (NaN if A is exactly singular)."""
        return self.dc * self._solve_scaled(self.dr * b, 0)

    def solve_transposed(self, b: np.ndarray) -> np.ndarray:
        """x with A^T x = b (NaN if A is exactly singular)."""
        return self.dr * self._solve_scaled(self.dc * b, 1)

    def det(self) -> tuple[float, float]:
        """(sign, log|det A|)."""
        scale = float(np.sum(np.log(self.dr)) + np.sum(np.log(self.dc)))
        if self.lu is None:
            sign, logabs = np.linalg.slogdet(self.scaled)
            return float(sign), float(logabs) - scale
        U, piv = self.lu
        d = np.diag(U)
        swaps = int(np.sum(piv != np.arange(piv.size)))
        with np.errstate(divide="ignore"):
            logabs = float(np.sum(np.log(np.abs(d))) - scale)
        return float(np.prod(np.sign(d)) * (-1.0) ** swaps), logabs


@dataclass
class NewtonResult:
    """Raw result of a bordered Newton solve (library internal): the unknowns u, the
    unfolding parameter mu and the controls ``params`` (the free ones as solved)."""

    u: np.ndarray
    mu: float
    params: dict[str, float]
    residual: float
    iterations: int
    status: Status
    message: str
    segments: int
    nfev: int
    lu: Factored | None = None
    ends: np.ndarray | None = None
    evaluation: sh.Evaluation | None = None
    unfolding: float = math.nan  # mu w in the scaled residual norm (signed like mu)

    @property
    def st(self) -> float:
        """The VAL control st (nan for a problem without one)."""
        return self.params.get("st", math.nan)

    @property
    def phi(self) -> float:
        return self.params.get("phi", math.nan)


def bordered_matrix(ev: sh.Evaluation, b: Bordering) -> np.ndarray:
    assert ev.jac_u is not None
    n = ev.jac_u.shape[0]
    free = b.controls
    extra = 1 + len(free)
    A = np.zeros((n + extra, n + extra))
    A[:n, :n] = ev.jac_u
    A[:n, n] = b.w
    A[n, :n] = b.g
    for k, (name, row) in enumerate(b.more):
        i = n + 1 + len(free) - len(b.more) + k
        A[:n, i] = ev.column(name)
        _, d_u, d_par = row(ev)
        assert d_u is not None
        A[i, :n] = d_u
        for j, c in enumerate(free):
            A[i, n + 1 + j] = d_par.get(c, 0.0)
    if b.free:
        A[:n, n + 1] = ev.column(b.free)
        if b.row is not None:
            _, d_u, d_lam = b.row(ev)
            assert d_u is not None
            A[n + 1, :n] = d_u
            A[n + 1, n + 1] = d_lam
        else:
            assert b.t_u is not None
            A[n + 1, :n] = b.t_u
            A[n + 1, n + 1] = b.t_lam
    return A


def _bordered_residual(ev: sh.Evaluation, u: np.ndarray, mu: float, lam: float,
                       b: Bordering) -> np.ndarray:
    extra = [float(b.g @ (u - b.u_ref))]
    if b.free and b.row is not None:
        extra.append(float(b.row(ev)[0]))
    elif b.free:
        assert b.t_u is not None and b.u_pred is not None
        extra.append(float(b.t_u @ (u - b.u_pred) + b.t_lam * (lam - b.lam_pred)))
    extra += [float(row(ev)[0]) for _, row in b.more]
    return np.concatenate((ev.residual + mu * b.w, extra))


class System(Protocol):
    """A discretised boundary-value problem that ``newton`` solves: a residual of the
    unknowns x and the controls, with its exact Jacobian (``shooting.Shooting`` for a free rod,
    ``point_contact.ContactSystem`` for one in contact)."""

    @property
    def segments(self) -> int: ...

    def evaluate(self, x: np.ndarray, params: Mapping[str, float], grids: list[np.ndarray] | None,
                 jacobian: bool = True) -> sh.Evaluation: ...

    def scaled_norm(self, residual: np.ndarray, x: np.ndarray) -> float: ...

    def residual_weights(self, x: np.ndarray) -> np.ndarray: ...

    def spurious(self, ev: sh.Evaluation, params: Mapping[str, float]) -> bool: ...

    def inadmissible(self, params: Mapping[str, float]) -> str | None: ...

    def moved(self, x: np.ndarray, x_grid: np.ndarray) -> bool:
        """Whether the solution x is far enough from x_grid, the iterate whose integration
        chose the replayed step grid, that convergence must be checked again on a new one."""
        ...


@single_threaded
def newton(
    u0: np.ndarray,
    st: float,
    phi: float,
    alpha: float,
    segments: int,
    bordering: Bordering,
    options: SolverOptions,
    min_iter: int = 0,
) -> NewtonResult:
    """``solve_system`` for the free VAL rod on ``segments`` segments at (st, phi)."""
    system = sh.Shooting(VAL, alpha, segments, options.integration)
    return solve_system(system, u0, {"st": st, "phi": phi}, bordering, options, min_iter)


@single_threaded
def solve_system(
    system: System,
    u0: np.ndarray,
    params: Mapping[str, float],
    bordering: Bordering,
    options: SolverOptions,
    min_iter: int = 0,
) -> NewtonResult:
    """Bordered Newton iteration on ``system`` from u0 at the controls ``params`` (those
    that ``bordering`` frees are unknowns too), with the exact Jacobian (at least
    ``min_iter`` steps, so that a start already within tolerance is still polished).

    The step grid is chosen by DOP853 while the residual is large and frozen once it
    is below ``options.freeze_below``; if Newton then moved the solution by more than 1%
    of its size, the grid is refreshed at the solution and convergence is checked again
    on it, so the reported residual belongs to a grid adapted to the solution.
    """
    return _BorderedNewton(system, u0, params, bordering, options, min_iter).run()


# a trial point of Newton: unknowns, unfolding parameter, controls, evaluation, bordered
# residual and its norm
Trial = tuple[np.ndarray, float, dict[str, float], sh.Evaluation, np.ndarray, float]


class _BorderedNewton:
    """One run of ``solve_system``: the iterate (u, mu, the controls), its evaluation and
    residual, the counters, and one method for each kind of step."""

    def __init__(self, system: System, u0: np.ndarray, params: Mapping[str, float],
                 bordering: Bordering, options: SolverOptions, min_iter: int) -> None:
        self.system, self.b, self.options, self.min_iter = system, bordering, options, min_iter
        self.u = u0.copy()
        self.mu = 0.0
        self.params = dict(params)
        self.nfev = 0
        self.ev: sh.Evaluation
        self.F = np.empty(0)
        self.norm = math.inf
        self.frozen = False
        self.soft = False  # a full step near the solution overshot along a near-null direction
        self.refreshes = 0
        self.it = 0
        self.grid_u = self.u.copy()  # the iterate whose adaptive integration chose the current grid
        self.chord: Factored | None = None  # the factorisation the next step reuses (see _CHORD)
        self.theta = math.inf  # the last step's contraction: new residual / old
        self.curved_left = _CURVED_TRIES

    def evaluate_at(self, v: np.ndarray, m: float, p: dict[str, float], grids: list[np.ndarray] | None,
                    jacobian: bool = True) -> tuple[sh.Evaluation, np.ndarray, float]:
        """The evaluation at (v, m, p), its bordered residual and that residual's norm."""
        e = self.system.evaluate(v, p, grids, jacobian)
        self.nfev += e.nfev
        if not e.ok:
            return e, np.empty(0), math.inf
        lam = p[self.b.free] if self.b.free else 0.0
        F = _bordered_residual(e, v, m, lam, self.b)
        nrm = max(self.system.scaled_norm(F[: v.size], v), float(np.max(np.abs(F[v.size :]))))
        return e, F, nrm if math.isfinite(nrm) else math.inf

    def failure(self, status: Status, message: str, nrm: float) -> NewtonResult:
        return NewtonResult(self.u, self.mu, dict(self.params), nrm, self.it, status, message,
                            self.system.segments, self.nfev)

    def take(self, step: Trial) -> None:
        """Move to a trial point (u, mu, params, ev, F, norm)."""
        self.u, self.mu, self.params, self.ev, self.F, self.norm = step

    def reevaluate(self, grids: list[np.ndarray] | None) -> NewtonResult | None:
        """Evaluate again at the iterate (with its Jacobian; on ``grids``, or on new ones);
        the failure if the integration fails."""
        self.ev, self.F, self.norm = self.evaluate_at(self.u, self.mu, self.params, grids)
        return None if self.ev.ok else self.failure(Status.INTEGRATION_FAILED, self.ev.message, math.inf)

    def run(self) -> NewtonResult:
        self.ev, self.F, self.norm = self.evaluate_at(self.u, self.mu, self.params, None)
        if not self.ev.ok:
            return self.failure(Status.INTEGRATION_FAILED, self.ev.message, math.inf)
        if not math.isfinite(self.norm):
            return self.failure(Status.DIVERGED, "non-finite residual at the initial guess", self.norm)
        while True:
            done = self.iteration()
            if done is not None:
                return done

    def iteration(self) -> NewtonResult | None:
        """One pass: the result when the run ends, else None (a step taken or the
        iterate evaluated again)."""
        if self.norm <= self.options.tol and self.it >= self.min_iter:
            return self.at_tolerance()
        interrupts.check()  # a safe point: between iterations, outside the kernels
        if self.it >= self.options.max_iter:
            return self.failure(Status.MAX_ITERATIONS, f"no convergence in {self.options.max_iter} "
                                f"iterations (residual {self.norm:.2e})", self.norm)
        freeze = self.norm < self.options.freeze_below
        if self.chord is not None:
            if self.chord_step(freeze):
                return None
            self.chord = None
        if self.ev.jac_u is None:  # the Jacobian at u for a Newton step, on the grid of its residual
            return self.reevaluate(self.ev.grids)
        return self.newton_step(freeze)

    def at_tolerance(self) -> NewtonResult | None:
        """The residual is within tol: the Jacobian at u if the last evaluation had none, a
        check on a fresh grid if u moved away from the replayed one, else the result."""
        if self.ev.jac_u is None:
            # converged on a residual-only evaluation: the Jacobian at u, on the same grid
            # (the residual is recomputed with it and is what is checked and reported)
            self.chord = None
            return self.reevaluate(self.ev.grids)
        if self.frozen and self.system.moved(self.u, self.grid_u) and self.refreshes < 3:
            # converged on a replayed grid: check again on a grid adapted to this solution
            self.refreshes += 1
            self.frozen = False
            self.grid_u = self.u.copy()
            return self.reevaluate(None)
        return self.finish()

    def finish(self) -> NewtonResult | None:
        """The result at a bordered residual within tol; None where a curved step was taken
        instead (the state's own residual is just above tol)."""
        b, options, u, mu, ev = self.b, self.options, self.u, self.mu, self.ev
        try:
            lu: Factored | None = Factored.of(bordered_matrix(ev, b))
        except (ValueError, np.linalg.LinAlgError):
            lu = None
        # the bordered residual r + mu w is small; the equilibrium is r = 0 with mu = 0,
        # checked on the plain residual of the returned unknowns
        # the unfolding term mu w measured in the residual's own scaled norm: the
        # discrete flow breaks the symmetry at the level of the integration error,
        # which grows with the loads as the continuity rows do
        plain = self.system.scaled_norm(ev.residual, u)
        unfold = mu * self.system.scaled_norm(b.w, u)
        if (plain > (_SOFT_POLISH * options.tol if self.soft else options.tol) and lu is not None
                and abs(unfold) <= options.tol and self.curved_left):
            # the bordered residual met the tolerance and the state's own is just above it
            # (they differ by mu w), or after truncated steps (``soft``) it is still near
            # the tolerance: the rest lies along a near-null direction, and where that is a
            # tight loop's slide the state is only as accurate as it (phi at the st = 1.1
            # phi-fold was 1e-6 off at a residual of 5e-11)
            self.curved_left -= 1
            curved = _curved_step(lu, u, mu, self.params, self.F, self.norm, b,
                                  ev.grids if self.frozen else None, self.evaluate_at, self.system)
            if curved is not None:
                self.take(curved)
                self.it += 1
                return None
        status, message = Status.CONVERGED, "converged"
        if not (plain <= options.tol and abs(unfold) <= options.tol):
            status = Status.NOT_EQUILIBRIUM
            message = (f"{Status.NOT_EQUILIBRIUM.value}: end-condition residual {plain:.2e}, "
                       f"unfolding {unfold:.2e} (parameter {mu:.2e}; tolerance {options.tol:.0e})")
        elif self.system.spurious(ev, self.params):
            status, message = Status.SPURIOUS_ROOT, Status.SPURIOUS_ROOT.value
        return NewtonResult(u, mu, dict(self.params), plain, self.it, status,
                            message, self.system.segments, self.nfev, lu, ev.ends, ev, unfold)

    def stepped(self, step: Trial, freeze: bool) -> None:
        """Take an accepted step: its contraction, the grid frozen from here if ``freeze``."""
        if freeze and not self.frozen:
            self.grid_u = self.u.copy()
        norm = self.norm
        self.take(step)
        self.theta = self.norm / norm
        self.frozen = freeze
        self.it += 1

    def chord_step(self, freeze: bool) -> bool:
        """A step with the kept factorisation; False if it does not decrease the residual."""
        assert self.chord is not None
        step = _chord_step(self.chord, self.u, self.mu, self.params, self.F, self.norm, self.b,
                           self.ev.grids if freeze else None, self.options, self.evaluate_at, self.system)
        if step is None:
            return False
        self.stepped(step, freeze)
        if self.theta > _CHORD:  # converging too slowly for the old Jacobian
            self.chord = None
        return True

    def newton_step(self, freeze: bool) -> NewtonResult | None:
        """A Newton step with the Jacobian at u (full, truncated or weighted, each with a line
        search, then a curved one); the failure where none decreases the residual."""
        F, norm = self.F, self.norm
        try:
            fac = Factored.of(bordered_matrix(self.ev, self.b))
            # a near-null direction takes a step of rounding noise / pivot: drop it at once;
            # near the solution, once a full step has overshot along one, go on without it
            steps = ["truncated"] if fac.ill_conditioned() or self.soft else ["full", "truncated"]
            if freeze:
                # dropped in the metric of the convergence test, which may leave far less
                # (the equilibrated truncation can leave the residual on the very rows that
                # test weighs most); one SVD, so only near the solution
                steps.insert(steps.index("truncated"), "weighted")
            dx = fac.solve(-F) if steps[0] == "full" else fac.solve_truncated(-F)
        except (np.linalg.LinAlgError, ValueError):
            return self.failure(Status.SINGULAR, "singular bordered Jacobian", norm)
        if not np.all(np.isfinite(dx)):
            return self.failure(Status.SINGULAR, "singular bordered Jacobian", norm)
        grids = self.ev.grids if freeze else None
        found = self.search(fac, steps, dx, grids, freeze)
        if found is None and freeze and self.curved_left:
            self.curved_left -= 1
            found = _curved_step(fac, self.u, self.mu, self.params, F, norm, self.b, grids,
                                 self.evaluate_at, self.system)
        if found is None:
            return self.failure(Status.STALLED, f"Newton stalled at residual {norm:.2e} after {self.it} "
                                "iterations (no decrease along the Newton direction)", norm)
        self.stepped(found, freeze)
        if self.ev.jac_u is None and self.theta < _CHORD:
            self.chord = fac  # quadratic convergence: this Jacobian serves the next steps too
        return None

    def search(self, fac: Factored, steps: list[str], dx: np.ndarray, grids: list[np.ndarray] | None,
               freeze: bool) -> Trial | None:
        """The first of the steps (full, weighted, truncated) whose line search decreases the
        residual."""
        F, norm, options = self.F, self.norm, self.options
        for kind in steps:
            if kind == "weighted":
                wts = np.ones(F.size)
                wts[: self.u.size] = self.system.residual_weights(self.u)
                dx = fac.solve_truncated_weighted(-F, wts)
            elif kind == "truncated" and steps[0] != "truncated":
                dx = fac.solve_truncated(-F)
            # a full step that fails twice over is the near-null overshoot, not a matter
            # of length: go to the truncated step rather than halving on
            # in the quadratic regime (last contraction theta) the step lands near
            # norm theta^2: if that is above tol, another step follows, which can reuse
            # this Jacobian, so the trials are evaluated without one
            cheap = kind == "full" and self.theta < _CHORD and norm * self.theta * self.theta > options.tol
            found = _line_search(self.u, self.mu, self.params, dx, norm, self.b, grids, options,
                                 self.evaluate_at, self.system, halvings=3 if kind == "full" else 8,
                                 jacobian=not cheap)
            if found is not None:
                return found
            if kind == "full" and freeze:
                self.soft = True
        return None


def _stepped(u: np.ndarray, mu: float, params: dict[str, float], dx: np.ndarray, b: Bordering,
             step: float = 1.0) -> tuple[np.ndarray, float, dict[str, float]]:
    """(u, mu, params) moved by step * dx, dx ordered as the bordered unknowns
    (u, the unfolding parameter, then the free controls of ``b``)."""
    n = u.size
    p = dict(params)
    for k, name in enumerate(b.controls):
        p[name] += step * dx[n + 1 + k]
    return u + step * dx[:n], mu + step * dx[n], p


# Chord steps. Once a Newton step has cut the residual by this factor, its Jacobian is
# within that relative distance of the one at the new iterate, so the next steps reuse
# its factorisation (each cutting the residual by about the same factor again) and the
# iterates are evaluated without sensitivities, about 6x cheaper. The Jacobian is
# computed again where the iteration converges (for the tangent and the determinant),
# or as soon as a reused one stops cutting the residual by this factor.
_CHORD = 1e-2


def _chord_step(fac: Factored, u: np.ndarray, mu: float, params: dict[str, float], F: np.ndarray,
                norm: float, b: Bordering, grids: list[np.ndarray] | None, options: SolverOptions,
                evaluate_at: Callable[..., tuple[sh.Evaluation, np.ndarray, float]], system: System,
                ) -> tuple[Any, ...] | None:
    """One step with a reused factorisation, residual only; None unless it halves the residual."""
    dx = fac.solve(-F)
    if not np.all(np.isfinite(dx)):
        return None
    trial_u, trial_mu, trial_p = _stepped(u, mu, params, dx, b)
    if system.inadmissible(trial_p):
        return None
    ev_t, F_t, norm_t = evaluate_at(trial_u, trial_mu, trial_p, grids, False)
    if not ev_t.ok or not (norm_t < 0.5 * norm or norm_t <= options.tol):
        return None
    return trial_u, trial_mu, trial_p, ev_t, F_t, norm_t


# A curved step (``_curved_step``): at most this many of them per solve, each with at most
# this many truncated corrections after its full step.
_CURVED_TRIES = 3
_CURVED_CORRECTIONS = 4
_SOFT_POLISH = 0.1  # after truncated steps, a residual above this times tol is polished too


def _curved_step(fac: Factored, u: np.ndarray, mu: float, params: dict[str, float], F: np.ndarray,
                 norm: float, b: Bordering, grids: list[np.ndarray] | None,
                 evaluate_at: Callable[..., tuple[sh.Evaluation, np.ndarray, float]],
                 system: System) -> tuple[Any, ...] | None:
    """The full Newton step, then truncated Newton steps from where it lands; the result if
    its residual is below ``norm``, else None.

    A tight loop's slide along the rod is a near-null direction whose valley is curved: a
    step along it is long (25 in the scaled unknowns at st = 1.132, T = 483), and the
    residual grows with its square, so no step along the Newton direction decreases it and
    the truncated step leaves the slide's part (1e-10) as it is. The full step moves the
    loop, and the truncated steps (which leave the slide alone) come back down to the floor
    of the valley there: 1e-10 -> 3e-14 in four."""
    try:
        v, m, p = _stepped(u, mu, params, fac.solve(-F), b)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(v)) or system.inadmissible(p):
        return None
    for _ in range(_CURVED_CORRECTIONS):
        ev, G, nrm = evaluate_at(v, m, p, grids, True)
        if not ev.ok or not math.isfinite(nrm):
            return None
        if nrm < norm:
            return v, m, p, ev, G, nrm
        try:
            d = Factored.of(bordered_matrix(ev, b)).solve_truncated(-G)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not np.all(np.isfinite(d)):
            return None
        v, m, p = _stepped(v, m, p, d, b)
        if system.inadmissible(p):
            return None
    ev, G, nrm = evaluate_at(v, m, p, grids, True)
    return (v, m, p, ev, G, nrm) if ev.ok and nrm < norm else None


def _line_search(u: np.ndarray, mu: float, params: dict[str, float], dx: np.ndarray, norm: float,
                 b: Bordering, grids: list[np.ndarray] | None, options: SolverOptions,
                 evaluate_at: Callable[..., tuple[sh.Evaluation, np.ndarray, float]], system: System,
                 halvings: int = 8, jacobian: bool = True) -> tuple[Any, ...] | None:
    """Backtracking along dx until the residual decreases (steps capped at half the
    solution's own size); the trials' Jacobians only if ``jacobian``."""
    scale = 1.0 + np.max(np.abs(u))
    size = np.max(np.abs(dx[: u.size]))
    step = min(1.0, 0.5 * scale / size) if size > 0 else 1.0
    for _ in range(halvings):
        trial_u, trial_mu, trial_p = _stepped(u, mu, params, dx, b, step)
        if not system.inadmissible(trial_p):
            ev_t, F_t, norm_t = evaluate_at(trial_u, trial_mu, trial_p, grids, jacobian)
            if ev_t.ok and (norm_t < norm or norm_t <= options.tol):
                return trial_u, trial_mu, trial_p, ev_t, F_t, norm_t
        step *= 0.5
    return None


def left_null_vector(jac_u: np.ndarray) -> np.ndarray:
    """Unit left singular vector of the smallest singular value of jac_u."""
    U, _, _ = np.linalg.svd(jac_u)
    return U[:, -1]


SYMMETRY_NULL_TOL = 1e-8  # |w^T [J, c]| relative to |[J, c]| of a kept unfolding direction


def symmetry_left_null(jac_u: np.ndarray, columns: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Unit w with w^T [J, c] = 0, c = dF/dlam of the parameters left free (one column or
    several): the symmetry's left null vector. At a fold in lam J has a second one, the
    fold's, and the smallest singular vector of J alone is any mix of the two (they are
    equal to rounding there); c is in the symmetry's range (w_s . c = 0) but not in the
    fold's, which picks w_s. A given ``w`` is returned if it is already one."""
    A = np.column_stack((jac_u, columns))
    if w is not None and w.size == jac_u.shape[0]:
        # |A|_F / sqrt(min(m, n)) <= |A|_2: a bound without the SVD that a kept w spares
        scale = np.linalg.norm(A) / math.sqrt(min(A.shape))
        if np.linalg.norm(w @ A) <= SYMMETRY_NULL_TOL * scale * np.linalg.norm(w):
            return w / np.linalg.norm(w)
    U, _, _ = np.linalg.svd(A)
    return U[:, -1]


@dataclass
class Shape:
    """Dense rod state along s in [0, 1]: arrays of shape (n,) or (n, k).

    Coordinates are scaled by the span L, forces by EI/L^2, moments by EI/L; forces and
    moments in the body frame.
    """

    s: np.ndarray
    states: np.ndarray

    @property
    def position(self) -> np.ndarray:
        return self.states[:, 10:13]

    @property
    def quaternion(self) -> np.ndarray:
        return self.states[:, 6:10]

    @property
    def force(self) -> np.ndarray:
        return self.states[:, 0:3]

    @property
    def moment(self) -> np.ndarray:
        return self.states[:, 3:6]

    @property
    def x(self) -> np.ndarray:
        return self.states[:, 10]

    @property
    def y(self) -> np.ndarray:
        return self.states[:, 11]

    @property
    def z(self) -> np.ndarray:
        return self.states[:, 12]


@dataclass
class Equilibrium:
    """One equilibrium of the VAL elastica (or the record of a failed attempt).

    st: arc-length ratio s_t/L (>= 1); phi: twist angle of the sleeve (rad);
    alpha = EI/GJ. Q: torque M1 (scaled by EI/L, paper eq. 12); T: axial force at the
    sleeve F . e_x (scaled by EI/L^2, tension positive). ``unknowns`` are the shooting
    unknowns on ``segments`` equal segments; ``unfolding`` is the unfolding term of the
    symmetry, mu w, in the residual's scaled norm: a converged state has both
    ``residual`` and ``|unfolding|`` within the tolerance.

    An equilibrium of another ``problem`` (``valrod.rod.problem``) has its controls in
    ``controls`` (``params`` gives them for any problem), st and phi where it has them
    (nan otherwise), and Q, T, the unknowns in that problem's own scaling.
    """

    st: float
    phi: float
    alpha: float
    Q: float
    T: float
    status: Status
    message: str
    residual: float
    unfolding: float
    iterations: int
    segments: int
    unknowns: np.ndarray
    nfev: int = 0
    options: SolverOptions = field(default_factory=SolverOptions)
    left_null: np.ndarray | None = None
    memo: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)
    """What analyses computed of this state, kept so each is computed once (``stability``)."""
    reached: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """How the state was found when not by Newton from the start given: e.g. the twist path
    (``reached_by``, ``path_phi``, ``path_arclength``, ``path_direction``, ``path_period``)."""
    problem: Problem = field(default=VAL, repr=False)
    controls: dict[str, float] | None = None  # a problem's controls other than VAL's (st, phi)

    @property
    def params(self) -> dict[str, float]:
        """The values of the problem's controls (for VAL: st and phi)."""
        if self.controls is not None:
            return dict(self.controls)
        return {"st": self.st, "phi": self.phi}

    @property
    def outputs(self) -> dict[str, float]:
        """The problem's outputs at this state, by name (for VAL: Q and T), in its scaling."""
        return self.problem.output_values(self.unknowns)

    @property
    def rate(self) -> float:
        """The factor of d/ds in the rod equations (the VAL elastica's st)."""
        return float(self.problem.rate(self.params))

    def __repr__(self) -> str:
        if self.problem is not VAL:
            where = ", ".join(f"{k}={v:g}" for k, v in self.params.items())
            return (f"Equilibrium({self.problem.name}: {where}, alpha={self.alpha:g}, Q={self.Q:.10g}, "
                    f"T={self.T:.10g}, status={self.status.name}, residual={self.residual:.1e}, "
                    f"segments={self.segments})")
        return (f"Equilibrium(st={self.st:g}, phi={self.phi:g}, alpha={self.alpha:g}, Q={self.Q:.10g}, "
                f"T={self.T:.10g}, status={self.status.name}, residual={self.residual:.1e}, "
                f"segments={self.segments})")

    @property
    def success(self) -> bool:
        return self.status in (Status.CONVERGED, Status.STRAIGHT)

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def force0(self) -> np.ndarray:
        """F(0), body = space frame at the clamp."""
        return self.unknowns[0:3].copy()

    @property
    def moment0(self) -> np.ndarray:
        """M(0), body = space frame at the clamp."""
        return self.unknowns[3:6].copy()

    @property
    def nodes(self) -> np.ndarray:
        """The shooting nodes 0 = s_0 < ... < s_N = 1 (equally spaced)."""
        return sh.uniform_nodes(self.segments)

    def node_states(self) -> np.ndarray:
        """State at the start of each shooting segment, (segments, 13)."""
        return sh.node_states(self.unknowns, self.segments)

    def shape(self, s: np.ndarray | int = 201) -> Shape:
        """Re-integrate the rod state at the arc lengths s (or at n equally spaced s).

        Each point is integrated from the shooting node on its left, so accuracy does not
        degrade under high tension. ``shooting.IntegrationError`` (a RuntimeError) if the
        integration fails, e.g. for non-finite unknowns: never a shape with holes.
        """
        from valrod.kernels import compiled as kern

        if isinstance(s, (numbers.Integral, bool, np.bool_)):
            s = integer("shape(n): n", s, 2, 10**8)
        s_arr = sh.sample_points(s)
        if self.status is Status.STRAIGHT:
            return Shape(s_arr, _straight_states(s_arr, self.phi, self.Q, self.alpha))
        what = f"cannot compute the shape of {self!r}"
        if not (np.all(np.isfinite(self.unknowns)) and self.unknowns.size == sh.n_unknowns(self.segments)):
            raise sh.IntegrationError(f"{what}: its unknowns are not finite or do not fit its "
                                      f"{self.segments} segments", kern.STATUS_BAD_INPUT)
        out = sh.sample_states(self.node_states(), sh.uniform_nodes(self.segments), s_arr, self.rate,
                               self.alpha, self.options.integration, what)
        return Shape(s_arr, out)

    def invariant_drift(self, n: int = 401) -> dict[str, float]:
        """Largest deviation along s of each conserved quantity from its value at s = 0."""
        inv = invariants(self.shape(n).states, self.alpha)
        return {k: float(np.max(np.abs(v - v[0]))) for k, v in inv.items()}

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (T is None where it is indeterminate); its stability is
        ``valrod.stability.stability_keys``."""
        return {
            "st": self.st,
            "phi": self.phi,
            "alpha": self.alpha,
            "Q": _finite_or_none(self.Q),
            "T": _finite_or_none(self.T),
            "residual": _finite_or_none(self.residual),
            "converged": self.success,
            "status": self.status.name.lower(),
            "message": self.message,
            "unfolding": _finite_or_none(self.unfolding),
            "iterations": self.iterations,
            "segments": self.segments,
            "force0": [float(v) for v in self.unknowns[0:3]],
            "moment0": [float(v) for v in self.unknowns[3:6]],
            "nfev": self.nfev,
            "reached_by": "newton",
            **self.reached,
            **({"problem": self.problem.key, "controls": self.params} if self.problem is not VAL else {}),
        }


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _straight_states(s: np.ndarray, phi: float, Q: float, alpha: float) -> np.ndarray:
    """Straight rod under uniform twist: q = rotation by phi*s about x, r = (s, 0, 0)."""
    Y = np.zeros((s.size, N_STATE))
    Y[:, 3] = Q
    Y[:, 6] = np.cos(phi * s / 2)
    Y[:, 7] = np.sin(phi * s / 2)
    Y[:, 10] = s
    Y[:, 11:13] = 0.0
    Y[:, 0] = np.nan  # axial force is not determined by the equations
    return Y


def check_number(name: str, value: float, *, minimum: float | None = None,
                 exclusive: bool = False, meaning: str = "") -> float:
    """Validate a finite real argument; ValueError names it and the allowed range."""
    label = f"{name} ({meaning})" if meaning else name
    # numbers only (numpy scalars included): not bools, not strings such as '2'
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{label} must be a real number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range, e.g. 10**400
        raise ValueError(f"{label} must be finite, got an integer of {len(str(abs(int(value))))} "
                         "digits") from None
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{label} must be finite, got {value!r}")
    if minimum is not None and (v <= minimum if exclusive else v < minimum):
        rel = ">" if exclusive else ">="
        raise ValueError(f"{label} must be {rel} {minimum:g}, got {v:g}")
    return v


def validate_inputs(st: float, phi: float, alpha: float) -> tuple[float, float, float]:
    """The control parameters and the stiffness ratio, checked."""
    st = check_number("st", st, minimum=1.0,
                      meaning="arc-length ratio s_t/L; the rod cannot be shorter than its span")
    if st > ST_MAX:
        raise ValueError(f"st (arc-length ratio s_t/L) must be <= {ST_MAX:g}, got {st:g}: beyond "
                         "it the forces (~1/st^2) fall to round-off and no equilibrium can be resolved")
    phi = check_number("phi", phi, meaning="twist angle in radians")
    if abs(phi) > PHI_MAX:
        raise ValueError(f"phi (twist angle in radians) must lie in [-{PHI_MAX:g}, {PHI_MAX:g}], got "
                         f"{phi:g}: beyond it double precision does not resolve phi modulo 4 pi")
    alpha = check_number("alpha", alpha, minimum=0.0, exclusive=True, meaning="stiffness ratio EI/GJ")
    if not ALPHA_RANGE[0] <= alpha <= ALPHA_RANGE[1]:
        raise ValueError(f"alpha (stiffness ratio EI/GJ) must lie in [{ALPHA_RANGE[0]:g}, "
                         f"{ALPHA_RANGE[1]:g}], got {alpha:g} (1 + Poisson's ratio for a circular "
                         "section, about 1.3)")
    return st, phi, alpha


# Stiffness ratios EI/GJ outside this range are no rod: the twist would be rigid or free
ALPHA_RANGE = (1e-4, 1e4)


def _check_solve_arguments(guess: Any, options: Any, raise_on_failure: Any) -> None:
    if guess is not None and not isinstance(guess, Equilibrium):
        raise ValueError(f"guess must be an Equilibrium (an earlier solution), got {type(guess).__name__}")
    if options is not None and not isinstance(options, SolverOptions):
        raise ValueError(f"options must be a SolverOptions, got {type(options).__name__}")
    check_flag("raise_on_failure", raise_on_failure)


def check_flag(name: str, v: Any) -> None:
    """ValueError unless v is True or False."""
    if not isinstance(v, bool):
        raise ValueError(f"{name} must be True or False, got {v!r}")


def equilibrium_from(res: NewtonResult, alpha: float, options: SolverOptions,
                     problem: Problem = VAL) -> Equilibrium:
    """Package a Newton result of ``problem`` as an Equilibrium (its outputs Q and T: for
    both problems Q = M1(0), T = F1(0) = F1(1), nan for a problem without them)."""
    left = None
    if res.lu is not None:
        left = left_null_from_lu(res.lu, res.u.size)

    def out(name: str) -> float:
        return problem.output(name, res.u) if name in problem.outputs else math.nan

    return Equilibrium(
        st=res.st, phi=res.phi, alpha=alpha, Q=out("Q"), T=out("T"),
        status=res.status, message=res.message, residual=res.residual,
        unfolding=res.unfolding if math.isfinite(res.unfolding) else res.mu,
        iterations=res.iterations, segments=res.segments, unknowns=res.u.copy(),
        nfev=res.nfev, options=options, left_null=left, problem=problem,
        controls=None if problem is VAL else {c: float(res.params[c]) for c in problem.control_names},
    )


def left_null_from_lu(lu: Factored, n: int) -> np.ndarray:
    """Left null vector psi of dr/du from the factored bordered matrix.

    Solving A^T (psi, nu) = (0, ..., 0, 1 at the w column) gives psi with psi^T J = 0 and
    psi^T w = 1 at a regular solution.
    """
    m = lu.dr.size
    rhs = np.zeros(m)
    rhs[n] = 1.0
    psi = lu.solve_transposed(rhs)[:n]
    return psi / np.linalg.norm(psi)


def solve(
    st: float,
    phi: float = 0.0,
    alpha: float = 1.0,
    *,
    guess: Equilibrium | None = None,
    options: SolverOptions | None = None,
    raise_on_failure: bool = False,
) -> Equilibrium:
    """Equilibrium of the clamped/sleeve VAL elastica at (st, phi) for alpha = EI/GJ, by
    Newton alone.

    Without ``guess`` Newton starts from the planar closed-form shape at st (phi = 0); a
    target it does not reach so is reached along the twist path by ``valrod.solve``
    (``valrod.studies.equilibria.solve``). st = 1 exactly gives the straight rod, Q = phi/alpha,
    with the axial force indeterminate (status STRAIGHT). ``stability_of(eq).stable`` tells whether
    the state is stable (it may be an unstable one).

    Bad arguments raise ValueError. Non-convergence returns an Equilibrium with
    ``success`` False (or raises RuntimeError with ``raise_on_failure``).
    """
    _check_solve_arguments(guess, options, raise_on_failure)
    st, phi, alpha = validate_inputs(st, phi, alpha)
    options = options or SolverOptions()
    if st == 1.0:
        return Equilibrium(
            st=st, phi=phi, alpha=alpha, Q=phi / alpha, T=math.nan, status=Status.STRAIGHT,
            message=("st = 1: the rod is straight with uniform twist, Q = phi/alpha; an "
                     "inextensible straight rod is in equilibrium under any axial force, so T "
                     "is not determined"),
            residual=0.0, unfolding=0.0, iterations=0, segments=1,
            unknowns=np.array([math.nan, 0, 0, phi / alpha, 0, 0]), options=options,
        )
    if guess is not None:
        bad = _guess_problem(guess)
        if bad:
            return refused(st, phi, alpha, options, Status.BAD_GUESS, f"{bad}: {Status.BAD_GUESS.value}",
                           raise_on_failure)
        u0, seg0, w = np.asarray(guess.unknowns, dtype=float), int(guess.segments), guess.left_null
        with np.errstate(over="ignore"):
            segments = options.segments or max(seg0, sh.segments_for(_force_norm(u0), st))
        try:
            u0 = sh.remesh(u0, float(guess.st), alpha, seg0, segments, options.integration)
        except sh.IntegrationError as exc:
            return refused(st, phi, alpha, options, Status.INTEGRATION_FAILED,
                           f"{Status.INTEGRATION_FAILED.value} on the guess: {exc}"
                           + _size_hint(u0), raise_on_failure)
        if segments != seg0 or w is None or not np.all(np.isfinite(w)):
            w = None
    else:
        from valrod.rod.planar import planar_clamp

        T0, _ = planar_clamp(st)
        segments = options.segments or sh.segments_for(abs(T0), st)
        try:
            u0 = planar_guess(st, segments, options.integration)
        except sh.IntegrationError as exc:
            return refused(st, phi, alpha, options, Status.INTEGRATION_FAILED,
                           f"{Status.INTEGRATION_FAILED.value}: {exc}", raise_on_failure)
        w = None
    try:
        res = _solve_from(u0, st, phi, alpha, segments, w, options)
    except ValueError as exc:  # the phase condition of a straight guess
        if guess is None:
            raise
        return refused(st, phi, alpha, options, Status.BAD_GUESS,
                       f"the guess cannot start Newton ({exc}): {Status.BAD_GUESS.value}",
                       raise_on_failure)
    eq = equilibrium_from(res, alpha, options)
    if not eq.success:
        eq.message = _failure_advice(eq, guess is not None)
        if guess is not None and res.iterations == 0 and res.status is Status.INTEGRATION_FAILED:
            eq.message += _size_hint(u0)
    if not eq.success and raise_on_failure:
        raise RuntimeError(eq.message)
    return eq


def _guess_problem(guess: Equilibrium) -> str:
    """Why ``guess`` cannot start Newton ("" if it can): checked before any kernel runs."""
    try:
        u = np.asarray(guess.unknowns, dtype=float)
        seg = guess.segments
        gst = float(guess.st)
    except (AttributeError, TypeError, ValueError) as exc:
        return f"the guess is not an Equilibrium ({exc})"
    if isinstance(seg, bool) or not isinstance(seg, (int, np.integer)) or not 1 <= seg <= 256:
        return f"the guess has an invalid segment count {seg!r}"
    if u.ndim != 1 or u.size != sh.n_unknowns(int(seg)):
        return (f"the guess has {u.size} unknowns, but {sh.n_unknowns(int(seg))} fit its {seg} "
                "segments")
    bad = ~np.isfinite(u)
    if np.any(bad):
        k = int(np.argmax(bad))
        return (f"the guess has {int(bad.sum())} non-finite unknown(s) (the first, u[{k}] = "
                f"{float(u[k])!r}, is {_unknown_name(k)})")
    if not (math.isfinite(gst) and 1.0 <= gst <= ST_MAX):
        return f"the guess has st = {gst!r}, outside [1, {ST_MAX:g}]"
    if seg > 1:
        with np.errstate(over="ignore"):
            q2 = np.sum(u[sh.N_CLAMP:].reshape(-1, N_STATE)[:, 6:10] ** 2, axis=1)
        if np.any(q2 < 1e-290) or not np.all(np.isfinite(q2)):
            j = int(np.argmax((q2 < 1e-290) | ~np.isfinite(q2)))
            return (f"the guess has a zero or overflowing quaternion (|q|^2 = {q2[j]:.3g}) at the "
                    f"start of segment {j + 2}")
    return ""


def _unknown_name(k: int) -> str:
    names = ("F1", "F2", "F3", "M1", "M2", "M3", "q0", "q1", "q2", "q3", "x", "y", "z")
    if k < sh.N_CLAMP:
        return f"{names[k]}(0) at the clamp"
    j, c = divmod(k - sh.N_CLAMP, N_STATE)
    return f"{names[c]} at the start of segment {j + 2}"


def _size_hint(u: np.ndarray) -> str:
    big = float(np.max(np.abs(u))) if u.size else 0.0
    if big > 1e6:
        return f" (it has entries up to {big:.1e}, far outside the range of any equilibrium)"
    return ""


def refused(st: float, phi: float, alpha: float, options: SolverOptions, status: Status,
            message: str, raise_on_failure: bool) -> Equilibrium:
    """The record of a solve refused before Newton (a bad guess)."""
    if raise_on_failure:
        raise RuntimeError(message)
    return Equilibrium(
        st=st, phi=phi, alpha=alpha, Q=math.nan, T=math.nan, status=status, message=message,
        residual=math.inf, unfolding=math.nan, iterations=0, segments=1,
        unknowns=np.full(sh.n_unknowns(1), math.nan), options=options,
    )


def _force_norm(u: np.ndarray) -> float:
    return float(np.linalg.norm(u[0:3]))


def planar_guess(st: float, segments: int, integration: sh.Integration | None = None) -> np.ndarray:
    """Shooting unknowns of the planar buckled shape (phi = 0): the closed-form clamp values
    of ``closed_form`` (computed without scipy, ``valrod.rod.planar``), integrated to the nodes."""
    from valrod.rod import planar

    return planar.planar_guess(st, segments, integration or sh.Integration())


def _solve_from(u0: np.ndarray, st: float, phi: float, alpha: float, segments: int,
                w: np.ndarray | None, options: SolverOptions) -> NewtonResult:
    return solve_problem(VAL, {"st": st, "phi": phi}, alpha, u0, segments, options, w)


def solve_problem(problem: Problem, params: Mapping[str, float], alpha: float = 1.0,
                  u0: np.ndarray | None = None, segments: int = 4, options: SolverOptions | None = None,
                  unfolding: np.ndarray | None = None) -> NewtonResult:
    """Equilibrium of ``problem`` at its controls ``params`` (alpha = EI/GJ), by Newton from
    the shooting unknowns u0 (default: the problem's guess) on ``segments`` equal segments:
    phase condition through u0, unfolding column ``unfolding`` or the left null vector of the
    Jacobian at u0. The raw result; its ``status`` says whether it converged, in the
    problem's own scaling (``problem.output(name, result.u)``)."""
    options = options or SolverOptions()
    missing = [c for c in problem.control_names if c not in params]
    if missing:
        raise ValueError(f"{problem.name}: no value for the control{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)}")
    bad = problem.inadmissible(params)
    if bad:
        raise ValueError(f"{problem.name}: {bad}")
    if u0 is None:
        u0 = problem.guess(params, segments, options.integration)
    elif u0.size != sh.n_unknowns(segments):
        raise ValueError(f"u0 has {u0.size} unknowns; {segments} segments need {sh.n_unknowns(segments)}")
    system = sh.Shooting(problem, alpha, segments, options.integration)
    g = sh.phase_direction(u0, problem.symmetry)
    w = unfolding
    if w is None or w.size != u0.size:
        ev = system.evaluate(u0, params, None)
        if not ev.ok or ev.jac_u is None:
            return NewtonResult(u0, 0.0, dict(params), math.inf, 0, Status.INTEGRATION_FAILED,
                                ev.message, segments, ev.nfev)
        w = left_null_vector(ev.jac_u)
    return solve_system(system, u0, params, Bordering(u_ref=u0, g=g, w=w), options)


# A residual that stops decreasing below this is at the round-off of the shooting
# residual (the end conditions are O(1), amplified by the conditioning of the segments).
_ROUNDOFF_RESIDUAL = 1e-11


# what a solve without a guess that Newton did not finish is told to try
TWIST_PATH_ADVICE = ("reach it along the twist path (valrod solve --path, valrod.solve, "
                     "valrod.studies.equilibria.first_on_twist_path) or pass a nearby solution as guess")


def _failure_advice(eq: Equilibrium, had_guess: bool) -> str:
    """The failure message: what happened (the real cause), then advice only where it applies."""
    base = f"{eq.status.value} at st = {eq.st:g}, phi = {eq.phi:g}"
    detail = eq.message if eq.message and eq.message != eq.status.value else ""
    if eq.status is Status.INTEGRATION_FAILED and detail:
        base += f": {detail}"
    if math.isfinite(eq.residual):
        it = "iteration" if eq.iterations == 1 else "iterations"
        base += f" (residual reached {eq.residual:.2e} after {eq.iterations} {it})"
    cause = tolerance_cause(eq)
    if cause is not None:
        return f"{base}; {cause}"
    if eq.status is Status.INTEGRATION_FAILED:
        where = "the guess" if eq.iterations == 0 and had_guess else "a Newton iterate"
        hint = (f"{where} cannot be integrated by the rod equations; "
                + ("try a guess closer to the target" if had_guess
                   else "reach the target along the twist path (valrod solve --path)"))
        return f"{base}; {hint}"
    if had_guess:
        return f"{base}; try a guess closer to the target"
    if eq.status is Status.MAX_ITERATIONS and eq.iterations <= 3:
        return f"{base}; allow more Newton iterations"
    return f"{base}; {TWIST_PATH_ADVICE}"


def tolerance_cause(eq: Equilibrium) -> str | None:
    """The tolerances, not the guess, as the cause of a failure (no path can help)."""
    tol = eq.options.tol
    stuck = eq.status in (Status.MAX_ITERATIONS, Status.STALLED)
    if stuck and math.isfinite(eq.residual) and eq.residual <= _ROUNDOFF_RESIDUAL:
        return (f"the residual is at the round-off level of this state, so tol = {tol:g} cannot be "
                f"reached here: use a larger tol (e.g. {max(10 * eq.residual, 1e-12):.0e})")
    if eq.status is Status.NOT_EQUILIBRIUM and eq.residual < 1e3 * eq.options.rtol:
        return (f"the integrator tolerance rtol = {eq.options.rtol:.0e} breaks the rotational symmetry "
                f"by more than the tolerance {tol:.0e}: tighten rtol or loosen tol")
    return None


# ---------------------------------------------------------------------------- the integration's error
_CHECK_RTOL = 1e-2  # a state is re-integrated at rtol times this (not below MIN_RTOL) ...
_CHECK_ATOL = 1e-6  # ... and atol = that rtol times this: small forces (1/st^2) are resolved too
_TIGHTEST_RTOL = 2 * MIN_RTOL  # rtol is tightened down to this, where its check is twice as fine


def integration_residual(eq: Equilibrium) -> tuple[float, float]:
    """(residual, rtol_check): the scaled residual max-norm of eq's shooting problem (as
    ``eq.residual``) re-integrated on fresh DOP853 steps at rtol_check = rtol / 100 (not
    below MIN_RTOL; atol 1e-6 of it): eq.residual plus the error of the integration at eq's
    own rtol, to within the error at rtol_check. One integration, no Jacobian; inf where it
    fails."""
    if eq.problem is not VAL or eq.status is not Status.CONVERGED:
        raise ValueError(f"the re-integrated residual needs a converged VAL state, got {eq.status.name}")
    o = eq.options
    rc = max(o.rtol * _CHECK_RTOL, MIN_RTOL)
    check = sh.Integration(rtol=rc, atol=rc * _CHECK_ATOL, max_steps=min(4 * o.max_steps, MAX_STEPS_LIMIT))
    ev = sh.evaluate(eq.unknowns, eq.st, eq.phi, eq.alpha, eq.segments, check, None, jacobian=False)
    if not ev.ok or not np.all(np.isfinite(ev.residual)):
        return math.inf, rc
    return sh.scaled_norm(ev.residual, eq.unknowns, eq.segments), rc


def reach_tolerance(eq: Equilibrium, again: Callable[[SolverOptions, Equilibrium], Equilibrium] | None = None,
                    rounds: int = 3) -> Equilibrium:
    """eq if its residual re-integrated (``integration_residual``) is within its tol, with
    the check's own error (taken as the residual's share rtol_check / rtol) added; else eq
    computed again by ``again(options, eq)`` (default: Newton from eq at its st and phi) with
    rtol tightened in proportion to the excess (atol 1e-6 of it), at most ``rounds`` times
    and not below 2 MIN_RTOL. The state returned has the re-integrated residual and its rtol
    in ``reached``; a failure of ``again`` is returned as it is. ValueError (one line) where
    tol is beyond what the integrator gives at this state."""
    if eq.status is not Status.CONVERGED or eq.problem is not VAL:
        return eq
    again = again or (lambda o, e: solve(e.st, e.phi, e.alpha, guess=e, options=o))
    tol, first, given = eq.options.tol, eq.options.rtol, eq
    for k in range(rounds + 1):
        rtol = eq.options.rtol
        r, rc = integration_residual(eq)
        bound = r * (1.0 + rc / rtol)
        if bound <= tol:
            if rtol != first:  # what was said of the state found, then why it was computed again
                eq.message = (f"{given.message}; rtol tightened from {first:.2g} to {rtol:.2g} so that the "
                              f"residual re-integrated (at rtol {rc:.1e}) is within tol = {tol:g}")
            eq.reached = {**given.reached, **eq.reached, "residual_reintegrated": r, "rtol_reintegrated": rc}
            return eq
        new = max(_TIGHTEST_RTOL, rtol * min(0.1, 0.25 * tol / bound))
        if k == rounds or new >= rtol:
            break
        eq = again(replace(eq.options, rtol=new, atol=new * _CHECK_ATOL), eq)
        if eq.status is not Status.CONVERGED:
            return eq
    raise ValueError(f"tol = {tol:g} is below what the integrator gives at this state (st = {eq.st:g}, "
                     f"phi = {eq.phi:g}, alpha = {eq.alpha:g}): with rtol = {rtol:.2g} its residual "
                     f"re-integrated at rtol {rc:.1e} is {r:.1e}; use tol >= {_round_up(2 * bound)}")


def _round_up(x: float) -> str:
    """x rounded up to one significant digit, as 2e-12."""
    if not math.isfinite(x) or x <= 0.0:
        return f"{x:g}"
    e = math.floor(math.log10(x))
    m = math.ceil(x / 10.0 ** e - 1e-9)
    return f"1e{e + 1:d}" if m >= 10 else f"{m:d}e{e:d}"
