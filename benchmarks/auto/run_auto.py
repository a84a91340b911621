"""Speed baseline 2: AUTO-07p on the slackening-twist path of the VAL elastica.

The AUTO model (valrod.f90, c.valrod, c.valrod.qcr beside this file) solves the
same 13 equations and boundary conditions as the rest of valrod (scaled
variables of shared/DESIGN.md), with the rotational symmetry about the x axis
removed by an integral phase condition plus an unfolding parameter eps (which
must come out ~0; its largest value along the path is reported).

What this script does:

1. finds AUTO-07p (``$AUTO_DIR``, Debian's ``/usr/lib/auto-07p`` or
   ``~/auto/07p``) and gfortran; if either is missing it prints one line
   starting with ``SKIP`` and returns ``{"skipped": True, ...}``;
2. writes the planar buckled elastica at phi = 0 (closed form, integrated with
   scipy) to ``valrod.dat`` in a temporary directory, copies the model there
   and compiles it (not timed);
3. run 1 (timed): continuation in phi from 0 to ``phi_max`` (NTST, NCOL as
   given), folds in phi detected by AUTO (ILP=1, located to EPSS);
4. run 2 (timed separately): restart at the labelled point of run 1 with the
   largest torque and continue in the torque itself (a 14th boundary condition
   M1(0) = PAR(7)); the first fold in PAR(7) is Q_cr, located by AUTO;
5. prints wall time, points, points per second, Q_cr (AUTO fold of run 2 and
   the parabola estimate from the points of run 1), and the phi-folds.

Run:  python benchmarks/auto/run_auto.py [--st 2] [--ntst 50] [--ncol 4]
Import: ``from run_auto import run_auto_twist`` (with benchmarks/auto on the
path), ``run_auto_twist(st=2.0, phi_max=4*pi, ntst=50, ncol=4) -> dict``.
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
MODEL = "valrod"
NDIM = 13

# fort.7 type codes (AUTO-07p manual): 5 = fold (LP) of a BVP, -4 = user point
# (UZ), 9 = end point (EP), -9 = abnormal end (MX), 6 = branch point (BP)
TY_NAMES = {5: "LP", -4: "UZ", 9: "EP", -9: "MX", 6: "BP", 4: "RG", 0: ""}


# ---------------------------------------------------------------------------
# locating AUTO
# ---------------------------------------------------------------------------
def find_auto() -> dict:
    """Return {'ok': bool, 'reason': str, 'auto_dir', 'fc', 'fflags'}."""
    candidates = []
    if os.environ.get("AUTO_DIR"):
        candidates.append(os.environ["AUTO_DIR"])
    candidates += ["/usr/lib/auto-07p", os.path.expanduser("~/auto/07p")]
    auto_dir = None
    for d in candidates:
        objs = glob.glob(os.path.join(d, "lib", "*.o"))
        if any(os.path.basename(o) == "main.o" for o in objs):
            auto_dir = d
            break
    if auto_dir is None:
        return {"ok": False, "reason": "AUTO-07p not installed (no lib/main.o under "
                + ", ".join(candidates) + "; Debian: apt-get install auto-07p)"}
    fc = "gfortran"
    fflags = "-O2 -fopenmp -std=legacy -fPIC"
    make = os.path.join(auto_dir, "cmds", "cmds.make")
    if os.path.exists(make):  # use the compiler and flags AUTO itself uses
        var = {}
        with open(make) as f:
            for line in f:
                tok = line.split()
                if len(tok) >= 2 and tok[1] == "=" and tok[0] in ("FC", "FFLAGS", "OPT"):
                    var[tok[0]] = " ".join(tok[2:]).replace("$(AUTO_DIR)", auto_dir)
                if tok[:1] == ["SRC"]:
                    break
        fc = var.get("FC", fc) or fc
        if "FFLAGS" in var:
            fflags = (var["FFLAGS"] + " " + var.get("OPT", "")).strip()
    if shutil.which(fc) is None:
        return {"ok": False, "reason": "AUTO-07p found at %s but the Fortran compiler "
                "'%s' is not installed (apt-get install gfortran)" % (auto_dir, fc)}
    return {"ok": True, "reason": "", "auto_dir": auto_dir, "fc": fc, "fflags": fflags}


# ---------------------------------------------------------------------------
# starting solution: planar clamped-clamped elastica at phi = 0
# ---------------------------------------------------------------------------
def rhs(s, u, st, alpha=1.0):
    """The 13 scaled equations (DESIGN.md conventions), eps = 0."""
    F1, F2, F3, M1, M2, M3, q0, q1, q2, q3 = u[:10]
    w1, w2, w3 = alpha * M1, M2, M3
    return st * np.array([
        F2 * w3 - F3 * w2,
        F3 * w1 - F1 * w3,
        F1 * w2 - F2 * w1,
        M2 * w3 - M3 * w2,
        M3 * w1 - M1 * w3 + F3,
        M1 * w2 - M2 * w1 - F2,
        0.5 * (-q1 * w1 - q2 * w2 - q3 * w3),
        0.5 * (q0 * w1 + q2 * w3 - q3 * w2),
        0.5 * (q0 * w2 + q3 * w1 - q1 * w3),
        0.5 * (q0 * w3 + q1 * w2 - q2 * w1),
        q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3,
        2.0 * (q1 * q2 + q0 * q3),
        2.0 * (q1 * q3 - q0 * q2),
    ])


def planar_start(st: float, npts: int = 401):
    """Planar first clamped-clamped mode at phi = 0 for the given st > 1.

    m = k^2 solves st = K/(2E - K); T = -16 (2E - K)^2; M3(0) = 2 k sqrt(-T).
    Returns (s, Y[npts, 13], T, M3_0)."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq
    from scipy.special import ellipe, ellipk

    if st <= 1.0:
        raise ValueError("st must exceed 1")
    # st(m) = K/(2E-K) grows from 1 (m=0) to infinity where 2E = K
    g = lambda m: ellipk(m) / (2.0 * ellipe(m) - ellipk(m)) - st
    m_hi = brentq(lambda m: 2.0 * ellipe(m) - ellipk(m), 0.5, 0.99) * (1 - 1e-12)
    m = brentq(g, 1e-14, m_hi, xtol=1e-15, rtol=1e-15)
    K, E = ellipk(m), ellipe(m)
    T = -16.0 * (2.0 * E - K) ** 2
    M3_0 = 2.0 * math.sqrt(m) * math.sqrt(-T)
    y0 = np.zeros(NDIM)
    y0[0] = T
    y0[5] = M3_0
    y0[6] = 1.0
    s = np.linspace(0.0, 1.0, npts)
    sol = solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=1e-12, atol=1e-13,
                    t_eval=s, args=(st,))
    return s, sol.y.T.copy(), T, M3_0


# ---------------------------------------------------------------------------
# running and parsing
# ---------------------------------------------------------------------------
def parse_fort7(path: str) -> list[dict]:
    """Rows of an AUTO fort.7 (b-file) as dicts: BR, PT, TY, LAB and the
    printed columns by name ('PAR(1)', 'L2-NORM', 'MAX U(1)', ...)."""
    rows, names = [], None
    with open(path) as f:
        for line in f:
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "0":
                if len(tok) > 1 and tok[1] == "PT":
                    names = re.split(r"\s{2,}", line.strip())[4:]
                continue
            if names is None:
                continue
            vals = [float(v) for v in tok[4:]]
            row = {"BR": int(tok[0]), "PT": abs(int(tok[1])), "TY": int(tok[2]),
                   "LAB": int(tok[3])}
            row.update(dict(zip(names, vals)))
            rows.append(row)
    return rows


def _run_exe(workdir: str, cfile: str, threads: int) -> tuple[float, float | None, str]:
    """Run ./valrod.exe with the constants file on stdin; return
    (wall seconds, AUTO's own 'Total Time' or None, stdout)."""
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(threads)
    for name in ("fort.7", "fort.8", "fort.9"):
        p = os.path.join(workdir, name)
        if os.path.exists(p):
            os.remove(p)
    with open(os.path.join(workdir, cfile)) as fin:
        t0 = time.perf_counter()
        proc = subprocess.run(["./%s.exe" % MODEL], cwd=workdir, stdin=fin,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, env=env)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError("AUTO run failed (exit %d):\n%s" % (proc.returncode,
                                                             proc.stdout[-3000:]))
    mt = re.search(r"Total Time\s+([-0-9.E+]+)", proc.stdout)
    return wall, (float(mt.group(1)) if mt else None), proc.stdout


def _quadratic_vertex(t, v):
    """Vertex (t*, v*) of the parabola through three points (t_i, v_i)."""
    a, b, c = np.polyfit(np.asarray(t, float), np.asarray(v, float), 2)
    if a == 0.0:
        i = int(np.argmax(v))
        return t[i], v[i], (0.0, 0.0, v[i])
    ts = -b / (2.0 * a)
    return ts, c - b * b / (4.0 * a), (a, b, c)


def run_auto_twist(st: float = 2.0, phi_max: float = 4 * math.pi, ntst: int = 50,
                   ncol: int = 4, threads: int = 1, refine_qcr: bool = True,
                   keep_dir: str | None = None, verbose: bool = False) -> dict:
    """Continue the slackening-twist path with AUTO-07p; see module docstring.

    Returns a dict with 'skipped' (True when AUTO is not available, with
    'reason'), else: wall_time, auto_time, points, points_per_s, Q_cr (AUTO
    fold of run 2, or the parabola estimate if run 2 is off/failed), Q_cr_method,
    Q_cr_parabola, phi_at_Q_cr, T_at_Q_cr, folds (list of dicts phi, Q, T),
    eps_max, phi_end, run2 timing, and the path arrays phi, Q, T, eps."""
    info = find_auto()
    if not info["ok"]:
        return {"skipped": True, "reason": info["reason"]}

    workdir = keep_dir or tempfile.mkdtemp(prefix="valrod_auto_")
    os.makedirs(workdir, exist_ok=True)
    try:
        for name in (MODEL + ".f90", "c." + MODEL, "c." + MODEL + ".qcr"):
            shutil.copy(os.path.join(HERE, name), workdir)
        s, Y, T0, M30 = planar_start(st)
        np.savetxt(os.path.join(workdir, MODEL + ".dat"), np.column_stack([s, Y]),
                   fmt="%.16e")

        # compile (not timed); same compiler and flags as AUTO's own cmds.make
        t0 = time.perf_counter()
        objs = sorted(glob.glob(os.path.join(info["auto_dir"], "lib", "*.o")))
        flags = info["fflags"].split()
        subprocess.run([info["fc"], *flags, "-c", MODEL + ".f90", "-o", MODEL + ".o"],
                       cwd=workdir, check=True, capture_output=True, text=True)
        subprocess.run([info["fc"], *flags, MODEL + ".o", "-o", MODEL + ".exe", *objs],
                       cwd=workdir, check=True, capture_output=True, text=True)
        compile_time = time.perf_counter() - t0

        # ---- run 1: continuation in phi --------------------------------------
        uzr = [k * math.pi for k in range(1, 200) if k * math.pi < phi_max - 1e-9]
        over = ("\n# overrides written by run_auto.py\n"
                "NTST=%d, NCOL=%d\nPAR={2: %.17g}\nUZR={1: [%s], -1: [%.17g]}\n"
                % (ntst, ncol, st, ", ".join("%.17g" % u for u in uzr), phi_max))
        with open(os.path.join(workdir, "c.run1"), "w") as f:
            f.write(open(os.path.join(workdir, "c." + MODEL)).read() + over)
        wall, auto_time, out1 = _run_exe(workdir, "c.run1", threads)
        rows = [r for r in parse_fort7(os.path.join(workdir, "fort.7")) if r["BR"] == 1]
        shutil.copy(os.path.join(workdir, "fort.7"), os.path.join(workdir, "b.run1"))
        shutil.copy(os.path.join(workdir, "fort.8"), os.path.join(workdir, "s.run1"))
        shutil.copy(os.path.join(workdir, "fort.9"), os.path.join(workdir, "d.run1"))
        if verbose:
            print(out1)

        phi = np.array([r["PAR(1)"] for r in rows])
        eps = np.array([r["PAR(3)"] for r in rows])
        Q = np.array([r["PAR(4)"] for r in rows])
        T = np.array([r["PAR(5)"] for r in rows])
        points = rows[-1]["PT"] if rows else 0
        folds = [{"phi": r["PAR(1)"], "Q": r["PAR(4)"], "T": r["PAR(5)"],
                  "PT": r["PT"], "LAB": r["LAB"]} for r in rows if r["TY"] == 5]
        end = rows[-1]
        res = {
            "skipped": False, "tool": "AUTO-07p", "auto_dir": info["auto_dir"],
            "workdir": workdir, "st": st, "phi_max": phi_max, "ntst": ntst,
            "ncol": ncol, "threads": threads, "compile_time": compile_time,
            "wall_time": wall, "auto_time": auto_time, "points": points,
            "points_per_s": points / wall if wall > 0 else float("nan"),
            "folds": folds, "eps_max": float(np.max(np.abs(eps))),
            "phi_end": end["PAR(1)"], "end_type": TY_NAMES.get(end["TY"], str(end["TY"])),
            "T_start": T0, "M3_start": M30,
            "phi": phi, "Q": Q, "T": T, "eps": eps,
        }

        # Q_cr from the points of run 1: parabola through the 3 points around
        # the largest Q, parametrised by chord length in (phi, Q, T)
        i = int(np.argmax(Q))
        res["Q_cr_interior"] = 0 < i < len(Q) - 1
        i = min(max(i, 1), len(Q) - 2)
        chord = np.concatenate([[0.0], np.cumsum(np.sqrt(np.diff(phi) ** 2 + np.diff(Q) ** 2
                                                          + np.diff(T) ** 2))])
        tt = chord[i - 1:i + 2]
        ts, qv, _ = _quadratic_vertex(tt, Q[i - 1:i + 2])
        res["Q_cr_parabola"] = float(qv)
        res["phi_at_Q_cr_parabola"] = float(np.polyval(np.polyfit(tt, phi[i - 1:i + 2], 2), ts))
        res["T_at_Q_cr_parabola"] = float(np.polyval(np.polyfit(tt, T[i - 1:i + 2], 2), ts))
        if not res["Q_cr_interior"]:
            # the largest Q is an end point of the computed path: no maximum
            # inside [0, phi_max]; report the end value, do not extrapolate
            j = int(np.argmax(Q))
            res["Q_cr_parabola"] = float(Q[j])
            res["phi_at_Q_cr_parabola"] = float(phi[j])
            res["T_at_Q_cr_parabola"] = float(T[j])
            refine_qcr = False
            res["run2_note"] = ("max Q is at an end of the path (phi = %.6g): Q_cr lies "
                                "outside phi in [0, phi_max]; run 2 not done" % phi[j])
        res["Q_cr"] = res["Q_cr_parabola"]
        res["phi_at_Q_cr"] = res["phi_at_Q_cr_parabola"]
        res["T_at_Q_cr"] = res["T_at_Q_cr_parabola"]
        res["Q_cr_method"] = ("parabola through the 3 run-1 points around max Q"
                              if res["Q_cr_interior"] else
                              "NOT a maximum: largest Q is at an end of the path")

        # ---- run 2: torque as parameter, Q_cr as its fold -------------------
        if refine_qcr:
            labelled = [r for r in rows if r["LAB"] > 0]
            start = max(labelled, key=lambda r: r["PAR(4)"])
            over2 = ("\n# overrides written by run_auto.py\n"
                     "s='run1', IRS=%d\nNTST=%d, NCOL=%d\nPAR={7: %.17g}\n"
                     % (start["LAB"], ntst, ncol, start["PAR(4)"]))
            with open(os.path.join(workdir, "c.run2"), "w") as f:
                f.write(open(os.path.join(workdir, "c." + MODEL + ".qcr")).read() + over2)
            try:
                wall2, auto_time2, out2 = _run_exe(workdir, "c.run2", threads)
                rows2 = [r for r in parse_fort7(os.path.join(workdir, "fort.7"))
                         if r["BR"] == 1]
                shutil.copy(os.path.join(workdir, "fort.7"), os.path.join(workdir, "b.run2"))
                lp = [r for r in rows2 if r["TY"] == 5]
                res["run2_wall_time"] = wall2
                res["run2_points"] = rows2[-1]["PT"] if rows2 else 0
                res["run2_start_label"] = start["LAB"]
                if lp and not (0.0 <= lp[0]["PAR(1)"] <= phi_max):
                    res["run2_note"] = ("run 2 fold at phi = %.6g is outside the path; "
                                        "parabola value kept" % lp[0]["PAR(1)"])
                elif lp:
                    r = lp[0]
                    res["Q_cr"] = r["PAR(7)"]
                    res["phi_at_Q_cr"] = r["PAR(1)"]
                    res["T_at_Q_cr"] = r["PAR(5)"]
                    res["eps_at_Q_cr"] = r["PAR(3)"]
                    res["Q_cr_method"] = ("AUTO fold in the torque PAR(7) (run 2, located "
                                          "to EPSS; fort.7 prints 11 digits)")
                else:
                    res["run2_note"] = "run 2 ended without a fold; parabola value kept"
            except RuntimeError as exc:
                res["run2_note"] = "run 2 failed: %s" % str(exc).splitlines()[0]
        return res
    finally:
        if keep_dir is None:
            shutil.rmtree(workdir, ignore_errors=True)


def report(res: dict) -> str:
    if res.get("skipped"):
        return "SKIP AUTO-07p baseline: %s" % res["reason"]
    lines = [
        "AUTO-07p slackening-twist path: st = %g, phi 0 -> %.6f, NTST=%d NCOL=%d, "
        "%d thread(s)" % (res["st"], res["phi_max"], res["ntst"], res["ncol"], res["threads"]),
        "  wall time        %.3f s   (AUTO's own Total Time %s s; compile %.2f s, not counted)"
        % (res["wall_time"], res["auto_time"], res["compile_time"]),
        "  points           %d" % res["points"],
        "  points per s     %.1f" % res["points_per_s"],
        "  end              phi = %.10f (%s)" % (res["phi_end"], res["end_type"]),
        "  max |eps|        %.2e   (unfolding parameter, must be ~0)" % res["eps_max"],
        "  Q_cr             %.10f at phi = %.8f, T = %.8f   [%s]"
        % (res["Q_cr"], res["phi_at_Q_cr"], res["T_at_Q_cr"], res["Q_cr_method"]),
        "  Q_cr (parabola)  %.10f at phi = %.8f   (from run-1 points only)"
        % (res["Q_cr_parabola"], res["phi_at_Q_cr_parabola"]),
    ]
    if "run2_wall_time" in res:
        lines.append("  run 2 (Q_cr)     %.3f s, %d points, from label %d"
                     % (res["run2_wall_time"], res["run2_points"], res["run2_start_label"]))
    if "run2_note" in res:
        lines.append("  run 2 note       %s" % res["run2_note"])
    lines.append("  phi-folds (LP)   %d" % len(res["folds"]))
    for k, f in enumerate(res["folds"], 1):
        lines.append("    LP%d  phi = %.10f  Q = %.10f  T = %.10f" % (k, f["phi"], f["Q"], f["T"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--st", type=float, default=2.0)
    ap.add_argument("--phi-max", type=float, default=4 * math.pi)
    ap.add_argument("--ntst", type=int, default=50)
    ap.add_argument("--ncol", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-refine", action="store_true", help="skip run 2 (Q_cr as a fold)")
    ap.add_argument("--keep", metavar="DIR", help="run in DIR and keep the AUTO files")
    ap.add_argument("--verbose", action="store_true", help="print AUTO's screen output")
    a = ap.parse_args(argv)
    res = run_auto_twist(st=a.st, phi_max=a.phi_max, ntst=a.ntst, ncol=a.ncol,
                         threads=a.threads, refine_qcr=not a.no_refine,
                         keep_dir=a.keep, verbose=a.verbose)
    print(report(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
