"""Speed baseline 1: straightforward single shooting + pseudo-arclength continuation.

Written once for the benchmark suite, deliberately plain (not tuned), but
correct.  It computes the slackening-twist path of the VAL elastica at fixed st
(continuation in the twist angle phi from the planar buckled state at phi = 0
up to phi_max) and reports its cost and the critical torque Q_cr.

Problem (scaled, shared/DESIGN.md conventions): state
y = [F1 F2 F3 M1 M2 M3 q0 q1 q2 q3 x y z], s in [0, 1], F, M body frame,
omega = (alpha M1, M2, M3), y' = st f(y):
    F' = st F x omega + eps R^T (e_x x r)      (eps: unfolding parameter)
    M' = st (M x omega + F x e1)
    q' = (st/2) q (x) (0, omega)
    r' = st R e1
BCs: q(0) = (1,0,0,0), r(0) = 0 (initial values); at s = 1: r = (1,0,0),
q2 = q3 = 0, q1 cos(phi/2) - q0 sin(phi/2) = 0.

The rotational symmetry about x is removed exactly as in the AUTO model
(benchmarks/auto/valrod.f90): a phase condition G(u_old).(u - u_old) = 0 on the
six unknowns u = (F(0), M(0)) (G rotates the pairs (F2,F3), (M2,M3) by 90
degrees) plus the unfolding parameter eps, which multiplies the term
R^T(e_x x r) in F'.  Along any solution the x-torque N = e_x.(R M + r x R F)
then obeys N' = eps |e_x x r|^2 while M1' = 0, and the boundary conditions
force N(1) - N(0) = M1(1) - M1(0) = 0, so eps = 0 on every non-straight
solution; the computed eps is a check.

Method: unknowns X = (F(0), M(0), phi, eps) (8), equations: 6 boundary
residuals + phase condition + pseudo-arclength condition (8).  Each residual
evaluation integrates the 13 ODEs with scipy solve_ivp(DOP853, rtol=1e-10,
atol=1e-12).  Newton with a forward-difference Jacobian (recomputed at every
iteration: 7 extra integrations; the phi column needs none), tangent from the
null vector of the 7x8 Jacobian, step size in the Euclidean norm of X, grown
after fast convergence and halved after failure.

Outputs (run_baseline_twist): wall time, points, points per second, Newton
iterations, integrations and rhs evaluations, Q_cr (largest Q = M1 along the
path, refined by a parabola through the 3 points around the maximum, in the
arclength parameter) and the phi-folds (sign change of dphi/ds, refined by a
parabola through the 3 points around the extremum of phi).

Run:  python benchmarks/baseline_shooting.py [--st 2] [--hmax 0.5]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

RTOL, ATOL = 1e-10, 1e-12


# ---------------------------------------------------------------------------
# the ODE, shooting and the residuals
# ---------------------------------------------------------------------------
def rhs(s, u, st, eps, alpha):
    F1, F2, F3, M1, M2, M3, q0, q1, q2, q3, x, y, z = u
    w1, w2, w3 = alpha * M1, M2, M3
    r21 = 2.0 * (q1 * q2 + q0 * q3)
    r22 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    r23 = 2.0 * (q2 * q3 - q0 * q1)
    r31 = 2.0 * (q1 * q3 - q0 * q2)
    r32 = 2.0 * (q2 * q3 + q0 * q1)
    r33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    h = 0.5 * st
    return [
        st * (F2 * w3 - F3 * w2) + eps * (r31 * y - r21 * z),
        st * (F3 * w1 - F1 * w3) + eps * (r32 * y - r22 * z),
        st * (F1 * w2 - F2 * w1) + eps * (r33 * y - r23 * z),
        st * (M2 * w3 - M3 * w2),
        st * (M3 * w1 - M1 * w3 + F3),
        st * (M1 * w2 - M2 * w1 - F2),
        h * (-q1 * w1 - q2 * w2 - q3 * w3),
        h * (q0 * w1 + q2 * w3 - q3 * w2),
        h * (q0 * w2 + q3 * w1 - q1 * w3),
        h * (q0 * w3 + q1 * w2 - q2 * w1),
        st * (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3),
        st * r21,
        st * r31,
    ]


class Shooter:
    """Counts integrations and rhs evaluations."""

    def __init__(self, st, alpha=1.0):
        self.st, self.alpha = st, alpha
        self.n_int = 0
        self.n_rhs = 0

    def end_state(self, u0, eps, dense=False):
        y0 = np.concatenate([u0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
        sol = solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=RTOL, atol=ATOL,
                        args=(self.st, eps, self.alpha), dense_output=dense)
        self.n_int += 1
        self.n_rhs += sol.nfev
        if not sol.success:
            raise FloatingPointError(sol.message)
        return (sol.y[:, -1], sol) if dense else sol.y[:, -1]

    @staticmethod
    def bc(y1, phi):
        c, s = math.cos(0.5 * phi), math.sin(0.5 * phi)
        return np.array([y1[10] - 1.0, y1[11], y1[12], y1[8], y1[9],
                         y1[7] * c - y1[6] * s])

    def residual_and_jacobian(self, X):
        """6 boundary residuals R(X) and their forward-difference Jacobian (6x8)."""
        u0, phi, eps = X[:6], X[6], X[7]
        y1 = self.end_state(u0, eps)
        R = self.bc(y1, phi)
        J = np.empty((6, 8))
        for j in range(8):
            h = 1e-7 * max(1.0, abs(X[j]))
            if j == 6:  # phi enters the boundary conditions only
                J[:, j] = (self.bc(y1, phi + h) - R) / h
                continue
            Xp = X.copy()
            Xp[j] += h
            J[:, j] = (self.bc(self.end_state(Xp[:6], Xp[7]), phi) - R) / h
        return R, J


def phase_row(Xold):
    """G(u_old) on the unknowns (F(0), M(0)): pairs (F2,F3), (M2,M3)."""
    g = np.zeros(8)
    g[1], g[2] = -Xold[2], Xold[1]
    g[4], g[5] = -Xold[5], Xold[4]
    return g


def null_vector(A):
    """Unit null vector of a 7x8 matrix."""
    _, _, vt = np.linalg.svd(A)
    return vt[-1]


# ---------------------------------------------------------------------------
# Newton corrector
# ---------------------------------------------------------------------------
def newton(sh, X, extra_row, extra_rhs, Xold, maxit=10, tol=1e-9):
    """Solve R(X) = 0, G(Xold).(X - Xold) = 0, extra_row.X = extra_rhs.

    Returns (X, converged, iterations, J_R)."""
    g = phase_row(Xold)
    J = None
    for it in range(1, maxit + 1):
        R, J = sh.residual_and_jacobian(X)
        H = np.concatenate([R, [g @ (X - Xold)], [extra_row @ X - extra_rhs]])
        A = np.vstack([J, g, extra_row])
        dX = np.linalg.solve(A, -H)
        X = X + dX
        if not np.all(np.isfinite(X)) or np.max(np.abs(dX)) > 1e3:
            return X, False, it, J
        if np.max(np.abs(dX)) < tol * (1.0 + np.max(np.abs(X[:7]))):
            return X, True, it, J
    return X, False, maxit, J


# ---------------------------------------------------------------------------
# planar start at phi = 0
# ---------------------------------------------------------------------------
def planar_start(st):
    from scipy.optimize import brentq
    from scipy.special import ellipe, ellipk

    m_hi = brentq(lambda m: 2.0 * ellipe(m) - ellipk(m), 0.5, 0.99) * (1 - 1e-12)
    m = brentq(lambda m: ellipk(m) / (2.0 * ellipe(m) - ellipk(m)) - st, 1e-14, m_hi,
               xtol=1e-15, rtol=1e-15)
    K, E = ellipk(m), ellipe(m)
    T = -16.0 * (2.0 * E - K) ** 2
    return T, 2.0 * math.sqrt(m) * math.sqrt(-T)


def _parabola(t, v):
    return np.polyfit(np.asarray(t, float), np.asarray(v, float), 2)


def run_baseline_solve(st: float = 2.0, phi: float = 0.0, alpha: float = 1.0,
                       maxit: int = 20) -> dict:
    """One equilibrium at (st, phi) by the same plain shooting, from the planar guess.

    Newton at fixed phi (forward-difference Jacobian, 7 extra integrations per
    iteration) from the planar buckled state of phi = 0; the phase condition is
    taken at that guess (it fixes M2(0) = 0, fine away from the straight rod)."""
    t_start = time.perf_counter()
    sh = Shooter(st, alpha)
    T0, M30 = planar_start(st)
    X0 = np.array([T0, 0.0, 0.0, 0.0, 0.0, M30, phi, 0.0])
    e_phi = np.zeros(8)
    e_phi[6] = 1.0
    X, ok, it, _ = newton(sh, X0.copy(), e_phi, phi, X0, maxit=maxit)
    R = sh.bc(sh.end_state(X[:6], X[7]), phi)
    wall = time.perf_counter() - t_start
    return {"tool": "shooting (solve_ivp DOP853, FD Jacobian)", "st": st, "phi": phi,
            "converged": ok, "wall_time": wall, "newton_iterations": it,
            "integrations": sh.n_int, "rhs_evaluations": sh.n_rhs,
            "Q": float(X[3]), "T": float(X[0]), "eps": float(X[7]),
            "residual": float(np.max(np.abs(R))), "X": X}


# ---------------------------------------------------------------------------
# continuation
# ---------------------------------------------------------------------------
def run_baseline_twist(st: float = 2.0, phi_max: float = 4 * math.pi, h0: float = 0.05,
                       hmax: float = 0.5, hmin: float = 1e-6, max_points: int = 5000,
                       alpha: float = 1.0, verbose: bool = False) -> dict:
    """Continue the slackening-twist path by shooting; see module docstring."""
    t_start = time.perf_counter()
    sh = Shooter(st, alpha)
    T0, M30 = planar_start(st)
    X = np.array([T0, 0.0, 0.0, 0.0, 0.0, M30, 0.0, 0.0])
    n_newton = 0

    # correct the start at fixed phi = 0
    e_phi = np.zeros(8)
    e_phi[6] = 1.0
    X, ok, it, J = newton(sh, X, e_phi, 0.0, X.copy())
    n_newton += it
    if not ok:
        raise RuntimeError("start point did not converge")
    tan = null_vector(np.vstack([J, phase_row(X)]))
    if tan[6] < 0:
        tan = -tan

    pts, tans, arc = [X.copy()], [tan.copy()], [0.0]
    h = h0
    n_fail = 0
    while len(pts) < max_points:
        Xp = X + h * tan
        Xn, ok, it, J = newton(sh, Xp, tan, tan @ Xp, X)
        n_newton += it
        if not ok:
            n_fail += 1
            h *= 0.5
            if h < hmin:
                raise RuntimeError("step size underflow at phi = %.6f" % X[6])
            continue
        tn = null_vector(np.vstack([J, phase_row(Xn)]))
        if tn @ tan < 0:
            tn = -tn
        if Xn[6] >= phi_max and X[6] < phi_max:
            # last point: land exactly on phi = phi_max
            f = (phi_max - X[6]) / (Xn[6] - X[6])
            Xe = X + f * (Xn - X)
            Xe, ok, it, J = newton(sh, Xe, e_phi, phi_max, X)
            n_newton += it
            te = null_vector(np.vstack([J, phase_row(Xe)]))
            if te @ tan < 0:
                te = -te
            pts.append(Xe)
            tans.append(te)
            arc.append(arc[-1] + float(np.linalg.norm(Xe - X)))
            break
        pts.append(Xn)
        tans.append(tn)
        arc.append(arc[-1] + h)
        X, tan = Xn, tn
        if verbose and len(pts) % 20 == 0:
            print("  pt %4d  phi %9.5f  Q %9.5f  T %9.5f  h %.3g  it %d"
                  % (len(pts), X[6], X[3], X[0], h, it))
        if it <= 3:
            h = min(1.5 * h, hmax)
        elif it >= 6:
            h *= 0.7
    wall = time.perf_counter() - t_start

    P = np.array(pts)
    D = np.array(tans)
    s = np.array(arc)
    phi, Q, eps = P[:, 6], P[:, 3], P[:, 7]
    # T = F1(1) = F1(0): F1 is not constant along s, but |F| and F.e_x(space)
    # are; at both ends the tangent is e_x, so F1(1) = F1(0)
    T = P[:, 0]

    # Q_cr: parabola through the 3 points around max Q (in arclength)
    i = int(np.argmax(Q))
    qcr_interior = 0 < i < len(Q) - 1
    if qcr_interior:
        cq = _parabola(s[i - 1:i + 2], Q[i - 1:i + 2])
        s_star = -cq[1] / (2 * cq[0])
        q_cr = float(np.polyval(cq, s_star))
        phi_qcr = float(np.polyval(_parabola(s[i - 1:i + 2], phi[i - 1:i + 2]), s_star))
        T_qcr = float(np.polyval(_parabola(s[i - 1:i + 2], T[i - 1:i + 2]), s_star))
    else:  # largest Q at an end of the path: no maximum inside, no extrapolation
        q_cr, phi_qcr, T_qcr = float(Q[i]), float(phi[i]), float(T[i])

    # folds in phi: sign change of dphi/ds
    folds = []
    for k in range(len(P) - 1):
        if D[k, 6] * D[k + 1, 6] < 0:
            # the point of the pair nearer the extremum of phi
            is_max = D[k, 6] > 0
            j = k if (phi[k] > phi[k + 1]) == is_max else k + 1
            j = min(max(j, 1), len(P) - 2)
            ss = s[j - 1:j + 2]
            cp = _parabola(ss, phi[j - 1:j + 2])
            sf = -cp[1] / (2 * cp[0])
            folds.append({"phi": float(np.polyval(cp, sf)),
                          "Q": float(np.polyval(_parabola(ss, Q[j - 1:j + 2]), sf)),
                          "T": float(np.polyval(_parabola(ss, T[j - 1:j + 2]), sf)),
                          "index": k})

    npts = len(P)
    return {
        "tool": "shooting (solve_ivp DOP853, FD Jacobian)", "st": st, "phi_max": phi_max,
        "wall_time": wall, "points": npts, "points_per_s": npts / wall,
        "newton_iterations": n_newton, "failed_steps": n_fail,
        "integrations": sh.n_int, "rhs_evaluations": sh.n_rhs,
        "Q_cr": q_cr, "phi_at_Q_cr": phi_qcr, "T_at_Q_cr": T_qcr,
        "Q_cr_interior": qcr_interior,
        "folds": folds, "eps_max": float(np.max(np.abs(eps))), "phi_end": float(phi[-1]),
        "Q_end": float(Q[-1]), "T_end": float(T[-1]), "hmax": hmax,
        "phi": phi, "Q": Q, "T": T, "eps": eps, "arclength": s,
        "X": P, "tangents": D,
    }


def report(res: dict) -> str:
    lines = [
        "Shooting baseline, slackening-twist path: st = %g, phi 0 -> %.6f, hmax = %g"
        % (res["st"], res["phi_max"], res["hmax"]),
        "  wall time        %.2f s" % res["wall_time"],
        "  points           %d  (failed steps %d)" % (res["points"], res["failed_steps"]),
        "  points per s     %.2f" % res["points_per_s"],
        "  Newton iters     %d" % res["newton_iterations"],
        "  integrations     %d" % res["integrations"],
        "  rhs evaluations  %d" % res["rhs_evaluations"],
        "  end              phi = %.10f  Q = %.3e  T = %.8f"
        % (res["phi_end"], res["Q_end"], res["T_end"]),
        "  max |eps|        %.2e   (unfolding parameter, must be ~0)" % res["eps_max"],
        "  Q_cr             %.10f at phi = %.8f, T = %.8f   [%s]"
        % (res["Q_cr"], res["phi_at_Q_cr"], res["T_at_Q_cr"],
           "parabola through 3 points" if res["Q_cr_interior"]
           else "NOT a maximum: largest Q is at an end of the path"),
        "  phi-folds        %d" % len(res["folds"]),
    ]
    for k, f in enumerate(res["folds"], 1):
        lines.append("    fold %d  phi = %.10f  Q = %.10f  T = %.10f" % (k, f["phi"], f["Q"], f["T"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--st", type=float, default=2.0)
    ap.add_argument("--phi-max", type=float, default=4 * math.pi)
    ap.add_argument("--hmax", type=float, default=0.5)
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args(argv)
    res = run_baseline_twist(st=a.st, phi_max=a.phi_max, hmax=a.hmax, verbose=a.verbose)
    print(report(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
