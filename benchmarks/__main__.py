"""valrod benchmark suite (issue 5): valrod side by side with its baselines, in one run.

    python -m benchmarks                       # all cases, AUTO-07p and the shooting baseline
    python -m benchmarks --cases a,b --no-baseline --json bench.json

Cases: (a) one solve at st = 2 and st = 1.2 (phi = 1 from the planar guess, and phi = 0);
(b) the twist path at st = 2, phi 0 -> 4 pi, with Q_cr and the phi-folds located;
(c) ``critical`` for the ten st of Table 2; (d) ``valrod reproduce`` (wall time, peak memory);
(rods, issue 29) any rod problem: the heavy column's post-buckling path in process against its
1 s target, one solve and its stability test, and the ``valrod path --problem`` process;
plus the import time of ``import valrod`` and ``valrod --help``, and (solve-cmd) the whole-process
wall time of ``valrod solve --st 2 --phi 1`` against its 0.4 s target; (sweep, issue 13) a sweep of 20
critical cases on 1 and 2 local workers and on a 2-worker Dask LocalCluster, with the per-task
overhead of each measured on 200 trivial cases.

Baselines measured in the same run: the plain scipy shooting code
(benchmarks/baseline_shooting.py) and AUTO-07p (benchmarks/auto/, skipped with one line when
not installed). Accuracy is measured against a tight-tolerance valrod run. Every ratio is
valrod / baseline (wall < 1 means valrod is faster). Numba is warmed up before timing.
"""

from __future__ import annotations

import argparse
import cProfile
import glob
import io
import json
import math
import os
import platform
import pstats
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any

FOUR_PI = 4 * math.pi
TABLE2_ST = [1.2, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
A_POINTS = [(2.0, 1.0), (2.0, 0.0), (1.2, 1.0), (1.2, 0.0)]
ACC_LABELS = {"a": ("|dQ|", "|dT|"), "b": ("rel dQ_cr", "|d phi_fold|"),
              "c": ("max rel dQ_cr", "max |d phi_fold|"), "d": ("-", "-")}
NAN = float("nan")


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def row(case: str, group: str, tool: str, wall: float, points: float = NAN, newton: float = NAN,
        rhs: float = NAN, err1: float = NAN, err2: float = NAN, baseline: bool = False,
        note: str = "", **extra: Any) -> dict[str, Any]:
    pps = points / wall if wall and wall > 0 and math.isfinite(points) else NAN
    return dict(case=case, group=group, tool=tool, wall=wall, points=points, pps=pps,
                newton=newton, rhs=rhs, err1=err1, err2=err2, baseline=baseline, note=note, **extra)


def timed(fn: Callable[[], Any], repeat: int) -> tuple[float, Any, dict[str, int]]:
    """Median wall time of `repeat` calls; result and work counters of the last call."""
    walls, res, cnt = [], None, {}
    from valrod.equilibrium import shooting

    for _ in range(max(1, repeat)):
        with shooting.counting() as work:
            t0 = time.perf_counter()
            res = fn()
            walls.append(time.perf_counter() - t0)
        cnt = work.to_dict()
    return statistics.median(walls), res, cnt


def fold_error(folds: list[float], ref: list[float]) -> float:
    """Largest |phi - phi_ref| over the folds paired in order of phi (inf if counts differ)."""
    if len(folds) != len(ref):
        return math.inf
    if not ref:
        return 0.0
    return max(abs(a - b) for a, b in zip(sorted(folds), sorted(ref)))


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def tight_options():
    from valrod.equilibrium.solver import SolverOptions
    from valrod.paths.continuation import ContinuationOptions
    return ContinuationOptions(solver=SolverOptions(rtol=1e-12, atol=1e-14, tol=1e-11),
                               locate_tol=1e-12)


def warm_up() -> float:
    """Load (or compile) the numba kernels: one small solve and one short path."""
    from valrod.studies import twist_path
    from valrod.studies.equilibria import solve  # Newton, then the twist path
    t0 = time.perf_counter()
    solve(2.0, 0.5)
    twist_path(2.0, phi_max=1.0, phi_limit=1.0, both=False, classify=True)
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------
# case (a): one solve
# ---------------------------------------------------------------------------
def case_a(args) -> list[dict]:
    from valrod.equilibrium.solver import SolverOptions
    from valrod.studies.equilibria import solve  # Newton, then the twist path
    tight = SolverOptions(rtol=1e-12, atol=1e-14, tol=1e-11)
    rows = []
    for st, phi in A_POINTS:
        g = "a st=%g phi=%g" % (st, phi)
        ref = solve(st, phi, options=tight)
        wall, eq, cnt = timed(lambda st=st, phi=phi: solve(st, phi), args.repeat)
        rows.append(row("a", g, "valrod solve", wall, 1, eq.iterations, cnt["rhs"],
                        abs(eq.Q - ref.Q), abs(eq.T - ref.T),
                        note="residual %.1e, converged %s" % (eq.residual, eq.converged)))
        if args.baseline:
            from benchmarks.baseline_shooting import run_baseline_solve
            wall, b, _ = timed(lambda st=st, phi=phi: run_baseline_solve(st, phi), args.repeat)
            rows.append(row("a", g, "baseline shooting", wall, 1, b["newton_iterations"],
                            b["rhs_evaluations"], abs(b["Q"] - ref.Q), abs(b["T"] - ref.T),
                            baseline=True, note="residual %.1e, converged %s"
                            % (b["residual"], b["converged"])))
    return rows


# ---------------------------------------------------------------------------
# case (b): the twist path at st = 2
# ---------------------------------------------------------------------------
def _ref_b(state: dict) -> dict:
    if "ref_b" not in state:
        from valrod.studies import critical_values, twist_path
        wall, br, cnt = timed(lambda: twist_path(2.0, both=False, classify=False, topology=False,
                                                 options=tight_options()), 1)
        cv = critical_values(br)
        state["ref_b"] = dict(Q_cr=cv["Q_cr"], folds=[f["phi"] for f in cv["phi_folds"]],
                              wall=wall, points=len(br), newton=float(sum(br["iterations"])),
                              rhs=cnt["rhs"])
    return state["ref_b"]


def _auto_iterations(workdir: str, run2: bool) -> float:
    """Newton iterations of the accepted AUTO steps ('Iterations :' lines of the d-files)."""
    files = [os.path.join(workdir, "d.run1")] + ([os.path.join(workdir, "fort.9")] if run2 else [])
    total = 0
    for f in files:
        if not os.path.exists(f):
            return NAN
        total += sum(int(m) for m in re.findall(r"Iterations\s*:\s*(\d+)", open(f).read()))
    return float(total)


def case_b(args, state: dict) -> list[dict]:
    from valrod.studies import critical_values, twist_path
    ref = _ref_b(state)
    rows = []
    for classify in (False, True):
        # the path, its special points and stability, as AUTO computes it (and as `valrod twist`
        # without --out does): no topology columns
        wall, br, cnt = timed(lambda c=classify: twist_path(2.0, both=False, classify=c, topology=False),
                              args.repeat)
        cv = critical_values(br)
        rows.append(row("b", "b", "valrod classify=%s" % classify, wall, len(br),
                        float(sum(br["iterations"])), cnt["rhs"], rel(cv["Q_cr"], ref["Q_cr"]),
                        fold_error([f["phi"] for f in cv["phi_folds"]], ref["folds"]),
                        note="Q_cr %.10f, %d folds, %d shooting evaluations"
                        % (cv["Q_cr"], len(cv["phi_folds"]), cnt["evaluations"])))
    rows += _twist_process_and_auto(args, ref)
    rows.append(row("b", "b", "valrod tight (reference)", ref["wall"], ref["points"], ref["newton"],
                    ref["rhs"], 0.0, 0.0, reference=True,
                    note="Q_cr %.12f; rtol 1e-12, atol 1e-14, tol 1e-11, locate_tol 1e-12"
                    % ref["Q_cr"]))
    if args.baseline:
        from benchmarks.baseline_shooting import run_baseline_twist
        try:
            b = run_baseline_twist(2.0, FOUR_PI, hmax=args.baseline_hmax,
                                   max_points=args.baseline_max_points)
            rows.append(row("b", "b", "baseline shooting", b["wall_time"], b["points"],
                            b["newton_iterations"], b["rhs_evaluations"],
                            rel(b["Q_cr"], ref["Q_cr"]),
                            fold_error([f["phi"] for f in b["folds"]], ref["folds"]), baseline=True,
                            note="hmax %g, Q_cr %.10f (parabola), %d folds, run once"
                            % (args.baseline_hmax, b["Q_cr"], len(b["folds"]))))
        except RuntimeError as exc:
            print("baseline shooting (b) failed: %s" % exc)
    return rows


TWIST_CLI = ["twist", "--st", "2", "--phi-min", "0", "--phi-max", "4pi", "--json"]


def _twist_process_once(cmd: list[str]) -> tuple[float, float, str]:
    """(wall, CPU, stdout) of one fresh `valrod twist` process."""
    before = os.times()
    t0 = time.perf_counter()
    p = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    return wall, _child_cpu(before, os.times()), p.stdout


def _auto_once() -> tuple[float, dict | None, float]:
    """(wall, result, Newton iterations) of one AUTO-07p run of the twist path (run 1 and
    run 2); result None if AUTO-07p is not installed (its report is printed)."""
    from benchmarks.auto.run_auto import report, run_auto_twist
    workdir = tempfile.mkdtemp(prefix="valrod_bench_auto_")
    try:
        res = run_auto_twist(st=2.0, phi_max=FOUR_PI, ntst=50, ncol=4, keep_dir=workdir)
        if res.get("skipped"):
            print(report(res))
            return NAN, None, NAN
        run2 = "run2_wall_time" in res
        return res["wall_time"] + res.get("run2_wall_time", 0.0), res, _auto_iterations(workdir, run2)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _twist_process_and_auto(args, ref: dict) -> list[dict]:
    """The whole `valrod twist --st 2 --phi-min 0 --phi-max 4pi --json` process as a user runs
    it (imports, kernel cache load, path, stability of every row, JSON) and AUTO-07p's run of
    the same path, alternated run by run (the machine's speed drifts by up to 2x within
    minutes, which a block of one and then a block of the other turns into a ratio); medians
    of repeat, and the median of the ratios of each pair."""
    cmd = valrod_script() + TWIST_CLI
    walls, cpus, out, auto_walls, res, newton = [], [], "", [], None, NAN
    for _ in range(max(1, args.repeat)):
        wall, cpu, out = _twist_process_once(cmd)
        walls.append(wall)
        cpus.append(cpu)
        if args.auto:
            a_wall, a_res, a_newton = _auto_once()
            if a_res is None:
                args.auto = False
            else:
                auto_walls.append(a_wall)
                res, newton = a_res, a_newton
    side = json.loads(out)
    q = max((sp for sp in side["special_points"] if sp["kind"] == "Q_max"), key=lambda sp: sp["Q"])
    folds = [sp["phi"] for sp in side["special_points"] if sp["kind"] == "fold"]
    pairs = [a / v for a, v in zip(auto_walls, walls)]
    rows = [row("b", "b", "valrod twist process", statistics.median(walls), side["points"],
                err1=rel(q["Q"], ref["Q_cr"]), err2=fold_error(folds, ref["folds"]),
                note="fresh process, median of %d (CPU median %.3f s, kernels %s): valrod %s "
                "(with stability of every row)%s" % (
                    max(1, args.repeat), statistics.median(cpus), kernel_backend(), " ".join(TWIST_CLI),
                    "; alternated with AUTO-07p, ratio of each pair %s" % " ".join("%.2f" % r for r in pairs)
                    if pairs else ""),
                cpu=statistics.median(cpus),
                pair_ratio=statistics.median(pairs) if pairs else NAN)]
    if res is not None:
        points = res["points"] + res.get("run2_points", 0)
        rows.append(row("b", "b", "AUTO-07p", statistics.median(auto_walls), points, newton, NAN,
                        rel(res["Q_cr"], ref["Q_cr"]),
                        fold_error([f["phi"] for f in res["folds"]], ref["folds"]), baseline=True,
                        note="NTST 50 NCOL 4, 1 thread; run 1 (path, %d pts) + run 2 (Q_cr fold, %d pts); "
                             "compile not timed; rhs n/a" % (res["points"], res.get("run2_points", 0))))
    return rows


# ---------------------------------------------------------------------------
# case (c): critical for the ten st of Table 2
# ---------------------------------------------------------------------------
def case_c(args, state: dict) -> list[dict]:
    from valrod.studies import critical
    t0 = time.perf_counter()
    ref = {r["st"]: r for r in critical(TABLE2_ST, options=tight_options())}
    t_ref = time.perf_counter() - t0
    rows = []
    for jobs in (None, 1):
        wall, res, cnt = timed(lambda j=jobs: critical(TABLE2_ST, jobs=j), 1)
        e1 = max(rel(r["Q_cr"], ref[r["st"]]["Q_cr"]) for r in res)
        fe = {r["st"]: fold_error([f["phi"] for f in r["phi_folds"]],
                                  [f["phi"] for f in ref[r["st"]]["phi_folds"]]) for r in res}
        e2 = max([e for e in fe.values() if math.isfinite(e)], default=NAN)
        label = "jobs=default (%d)" % min(os.cpu_count() or 1, len(TABLE2_ST)) if jobs is None \
            else "jobs=1"
        note = "per path s: " + ", ".join("%g: %.2f" % (r["st"], r.get("seconds") or NAN)
                                          for r in res)
        bad = ["st=%g (%d vs %d in the reference)" % (r["st"], len(r["phi_folds"]),
                                                       len(ref[r["st"]]["phi_folds"]))
               for r in res if not math.isfinite(fe[r["st"]])]
        if bad:
            note += "; fold count differs at " + ", ".join(bad) + " (fold error over the others)"
        if jobs == 1:
            note += "; %d shooting evaluations" % cnt["evaluations"]
        rows.append(row("c", "c", "valrod critical " + label, wall,
                        float(sum(r["points"] for r in res)), NAN,
                        cnt["rhs"] if jobs == 1 else NAN, e1, e2, note=note))
    rows.append(row("c", "c", "valrod tight (reference)", t_ref,
                    float(sum(r["points"] for r in ref.values())), reference=True,
                    err1=0.0, err2=0.0, note="same tight options as (b), default jobs"))
    return rows


# ---------------------------------------------------------------------------
# case (d): valrod reproduce in a child process
# ---------------------------------------------------------------------------
def _tree_rss(root: int) -> int:
    """Summed RSS (bytes) of `root` and all its descendants, from /proc."""
    parent: dict[int, int] = {}
    for d in glob.glob("/proc/[0-9]*/stat"):
        try:
            txt = open(d).read()
            parent[int(d.split("/")[2])] = int(txt[txt.rindex(")") + 2:].split()[1])
        except (OSError, ValueError):
            pass
    tree, todo = set(), [root]
    while todo:
        p = todo.pop()
        tree.add(p)
        todo += [c for c, pp in parent.items() if pp == p and c not in tree]
    page, total = os.sysconf("SC_PAGE_SIZE"), 0
    for p in tree:
        try:
            total += int(open("/proc/%d/statm" % p).read().split()[1]) * page
        except (OSError, ValueError, IndexError):
            pass
    return total


def case_d(args) -> list[dict]:
    out = tempfile.mkdtemp(prefix="valrod_bench_reproduce_")
    cmd = [sys.executable, "-m", "valrod.cli", "reproduce", "--out", out]
    peak = [0]
    try:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        done = threading.Event()

        def sample() -> None:
            while not done.is_set():
                if os.path.isdir("/proc/%d" % proc.pid):
                    peak[0] = max(peak[0], _tree_rss(proc.pid))
                done.wait(0.2)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        output = proc.stdout.read().decode(errors="replace")  # type: ignore[union-attr]
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        done.set()
        th.join()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    maxrss_mb = usage.ru_maxrss / 1024.0  # kB on Linux
    note = "exit %d; peak RSS largest process %.0f MB (wait4 ru_maxrss), whole process tree " \
           "%.0f MB (sampled 5/s)" % (proc.returncode, maxrss_mb, peak[0] / 2**20)
    if proc.returncode != 0:
        note += "; output: " + output.strip()[-300:]
    return [row("d", "d", "valrod reproduce", wall, note=note, maxrss_mb=maxrss_mb,
                tree_peak_mb=peak[0] / 2**20, exit=proc.returncode)]


# ---------------------------------------------------------------------------
# case (sweep): issue 13, 20 critical cases on 1 and 2 local workers and a 2-worker LocalCluster
# ---------------------------------------------------------------------------
SWEEP_ST = [round(2.05 + 0.1 * k, 2) for k in range(20)]  # 2.05 ... 3.95, about 2-8 s each
OVERHEAD_CASES = 200  # trivial cases (the straight rod at st = 1: a solve of ~0.2 ms)


def _sweep_wall(grid: dict, task: str, **where: Any) -> tuple[float, Any]:
    import valrod
    out = tempfile.mkdtemp(prefix="valrod-bench-sweep-")
    try:
        t0 = time.perf_counter()
        res = valrod.sweep(task, grid, out=out, progress=False, **where)
        wall = time.perf_counter() - t0
        df = valrod.sweep.load(out)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if res.failed:
        raise RuntimeError("%d cases of the benchmark sweep failed" % res.failed)
    return wall, df


def _overhead(**where: Any) -> tuple[float, float]:
    """Per-task overhead (s) of the sweep machinery on trivial tasks: the wall time per case
    beyond a sweep of 2 cases (pool or cluster set-up) less the task's own time per worker;
    and the tasks' own mean time."""
    n_workers = where.get("workers") or 2
    small, _ = _sweep_wall({"st": 1.0, "phi": [1e-3, 2e-3]}, "solve", **where)
    wall, df = _sweep_wall({"st": 1.0, "phi": [1e-3 * k for k in range(OVERHEAD_CASES)]}, "solve", **where)
    own = float(df["work_seconds"].mean())
    return ((wall - small) / (OVERHEAD_CASES - 2) - own / n_workers), own


POLL_CALLS = 8000  # futures that finish one by one while the runner waits for them


def _poll_wall(wait_for: Callable[[dict], Any]) -> float:
    """Wall time for `wait_for` (a generator over finished futures) to see POLL_CALLS futures
    that finish one at a time, each as the previous one is seen: the runner's bookkeeping
    alone, as in a sweep of many short cases."""
    from concurrent.futures import Future
    futs = {Future(): i for i in range(POLL_CALLS)}
    order = list(futs)
    order[0].set_result(0)
    t0 = time.perf_counter()
    for k, _ in enumerate(wait_for(futs), start=1):
        if k < POLL_CALLS:
            order[k].set_result(k)
    return time.perf_counter() - t0


def _rescanning_wait(futures: dict) -> Any:
    """The baseline: concurrent.futures.wait over every pending future at each poll (the
    runner until commit c48f159)."""
    from concurrent.futures import FIRST_COMPLETED, wait
    seen: set = set()
    while len(seen) < len(futures):
        finished, _ = wait([f for f in futures if f not in seen], timeout=1.0, return_when=FIRST_COMPLETED)
        for f in finished:
            seen.add(f)
            yield f


def _poll_rows() -> list[dict]:
    from valrod.studies import runner
    base = _poll_wall(_rescanning_wait)
    ours = _poll_wall(lambda futs: runner._wait(futs, 1.0, {}))
    note = "%d calls finishing one by one" % POLL_CALLS
    return [row("sweep", "poll", "valrod runner (done-callbacks)", ours,
                note="%s; %.0fx faster than rescanning" % (note, base / ours)),
            row("sweep", "poll", "baseline: concurrent.futures.wait rescanning", base, baseline=True,
                note=note)]


def case_sweep(args) -> list[dict]:
    from valrod.studies import runner
    grid = {"st": SWEEP_ST}
    print("sweep: load average before %.2f (a task's wall time above its CPU time is time it waited "
          "for a core: other processes on the machine)" % os.getloadavg()[0], flush=True)
    rows = []
    res = {}
    for n in (1, 2):
        wall, df = _sweep_wall(grid, "critical", workers=n)
        res[n] = df
        ov, own = _overhead(workers=n)
        rows.append(row("sweep", "sweep", "valrod sweep %d worker%s" % (n, "s" if n > 1 else ""), wall,
                        float(df["points"].sum()), rhs=float(df["work_rhs"].sum()),
                        note="%d critical cases, st = %g ... %g; sum of task times %.1f s (CPU %.1f s); "
                             "per-task overhead %.1f ms (trivial task of %.2f ms)"
                             % (len(df), SWEEP_ST[0], SWEEP_ST[-1], df["work_seconds"].sum(),
                                df["work_cpu_seconds"].sum(), 1e3 * ov, 1e3 * own),
                        overhead_ms=1e3 * ov, workers=n))
    t0 = time.perf_counter()
    client, cluster = runner.local_cluster(2)
    start = time.perf_counter() - t0
    try:
        wall, df = _sweep_wall(grid, "critical", executor=client)
        ov, own = _overhead(executor=client)
    finally:
        client.close()
        cluster.close()
    same = all((df[c].tolist() == res[1][c].tolist()) for c in ("st", "Q_cr", "T_max", "phi_at_Q_cr"))
    rows.append(row("sweep", "sweep", "valrod sweep dask LocalCluster(2)", wall, float(df["points"].sum()),
                    rhs=float(df["work_rhs"].sum()),
                    note="cluster start %.1f s not included (%.1f s with it); sum of task times %.1f s "
                         "(CPU %.1f s); per-task overhead %.1f ms; results identical to 1 worker: %s"
                         % (start, wall + start, df["work_seconds"].sum(), df["work_cpu_seconds"].sum(),
                            1e3 * ov, same),
                    overhead_ms=1e3 * ov, cluster_start=start, identical=same))
    return rows + _poll_rows()


# ---------------------------------------------------------------------------
# import time
# ---------------------------------------------------------------------------
def valrod_script() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "valrod")
    if os.path.exists(exe):
        return [exe]
    return [shutil.which("valrod") or "valrod"]


def case_import(args) -> list[dict]:
    rows = []
    cmds = [("python -c pass", [sys.executable, "-c", "pass"]),
            ("import valrod", [sys.executable, "-c", "import valrod"]),
            ("valrod --help", valrod_script() + ["--help"])]
    for name, cmd in cmds:
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
        rows.append(row("import", "import", name, statistics.median(walls),
                        note="fresh subprocess, median of 5: " + " ".join(cmd)))
    return rows


SOLVE_CMD_TARGET = 0.4  # seconds, whole process, warm numba cache (issue 8)


def _child_cpu(before: os.times_result, after: os.times_result) -> float:
    """User + system CPU seconds of the child processes waited for between two os.times()."""
    return (after.children_user - before.children_user
            + after.children_system - before.children_system)


def kernel_backend() -> str:
    """Which kernels valrod runs here: "aot" (compiled module, no numba import) or "jit"."""
    from valrod.kernels import compiled as _compiled
    return _compiled.backend()


def _user_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a user's shell: bytecode caches on (a PYTHONDONTWRITEBYTECODE of
    this machine would make every process recompile every module, ~0.1 s, which no default
    Python install does)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(extra or {})
    return env


def _solve_cmd_row(args, tool: str, env: dict[str, str] | None,
                   cmd: list[str] | None = None) -> dict:
    cmd = cmd or valrod_script() + ["solve", "--st", "2", "--phi", "1"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env)  # warm
    n = max(5, args.repeat)
    walls, cpus = [], []
    for _ in range(n):
        before = os.times()
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       env=env)
        walls.append(time.perf_counter() - t0)
        cpus.append(_child_cpu(before, os.times()))
    wall = statistics.median(walls)
    return row("solve-cmd", "solve-cmd", tool, wall,
               note="fresh process, median of %d (min %.3f s), CPU median %.3f s; target %.1f s"
               % (n, min(walls), statistics.median(cpus), SOLVE_CMD_TARGET),
               cpu=statistics.median(cpus), min_wall=min(walls))


def case_solve_cmd(args) -> list[dict]:
    """Whole-process wall time of `valrod solve --st 2 --phi 1` (warm kernel cache), with the
    kernels valrod picks (the compiled module when there is one) and, for scale, with
    numba's JIT forced (VALROD_JIT=1: imports numba and loads its cache)."""
    rows = [_solve_cmd_row(args, "valrod solve --st 2 --phi 1 (kernels %s)" % kernel_backend(),
                           _user_env())]
    rows.append(_solve_cmd_row(args, "numba JIT: valrod solve --st 2 --phi 1",
                               _user_env({"VALROD_JIT": "1"})))
    # the floor under any command: the interpreter and numpy, measured the same way
    rows.append(_solve_cmd_row(args, "floor: python -c 'import numpy'", _user_env(),
                               [sys.executable, "-c", "import numpy"]))
    return rows


# ---------------------------------------------------------------------------
# case (chart): issue 11, the Q_cr curve against critical at as many st as the curve has
# ---------------------------------------------------------------------------
CHART_ST = (1.1, 20.0)  # the range of the Q_cr curve (the issue's)
CHART_SAMPLE_ST = (1.1, 1.2, 1.5, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0)  # critical's paths, timed
CHART_TARGET = 30.0  # seconds, the whole default `valrod chart`


def _run_json(cmd: list[str]) -> tuple[float, Any, int]:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=_user_env())
    wall = time.perf_counter() - t0
    try:
        data = json.loads(p.stdout) if p.stdout.strip() else None
    except ValueError:
        data = None
    return wall, data, p.returncode


def case_chart(args) -> list[dict]:
    """The Q_cr curve over st in CHART_ST (whole `valrod chart --curves Q_cr` process) against
    `valrod critical` (whole process) at CHART_SAMPLE_ST, scaled to as many st values as the
    curve has computed points; and the whole default `valrod chart`."""
    lo, hi = CHART_ST
    exe = valrod_script()
    wall_c, data, rc = _run_json(exe + ["chart", "--st-min", str(lo), "--st-max", str(hi),
                                        "--curves", "Q_cr,Q_fold", "--json"])
    if data is None:
        raise RuntimeError("valrod chart --curves Q_cr failed (exit %d)" % rc)
    fold = [c for c in data["curves"] if c["kind"] == "Q_fold" and c.get("image_of") is None]
    computed = sorted({p["st"] for c in fold for p in c["points"] if not p["image"]})
    q_cr = {p["st"]: p["Q"] for p in data["curves"][0]["points"]}
    wall_k, rows, rc_k = _run_json(exe + ["critical", "--st", *map(str, CHART_SAMPLE_ST), "--json"])
    if rows is None:
        raise RuntimeError("valrod critical failed (exit %d)" % rc_k)
    per_path = wall_k / len(CHART_SAMPLE_ST)
    agree = max((rel(q_cr[r["st"]], r["Q_cr"]) for r in rows if r["st"] in q_cr), default=NAN)
    out = [row("chart", "chart", "valrod chart --curves Q_cr,Q_fold", wall_c, len(computed),
               note="st in [%g, %g]: %d computed curve points (distinct st), whole process; exit %d; "
                    "Q_cr against critical where both have it: max rel. difference %.1e"
                    % (lo, hi, len(computed), rc, agree),
               n_st=len(computed), agree=agree),
           row("chart", "chart", "valrod critical (scaled)", per_path * len(computed), len(computed),
               note="%d paths timed, whole process %.1f s (%.2f s a path), scaled to %d st"
                    % (len(CHART_SAMPLE_ST), wall_k, per_path, len(computed)), per_path=per_path)]
    wall_d, data_d, rc_d = _run_json(exe + ["chart", "--json"])
    curves = [] if data_d is None else data_d["curves"]
    out.append(row("chart", "chart-default", "valrod chart (default)", wall_d,
                   sum(len(c["points"]) for c in curves),
                   note="whole process; %d curves, exit %d; target %.0f s"
                        % (len(curves), rc_d, CHART_TARGET),
                   exit=rc_d))
    return out


# ---------------------------------------------------------------------------
# output: table, ratios, targets
# ---------------------------------------------------------------------------
def fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float) and math.isinf(v):
        return "mismatch"
    return format(v, spec)


def print_table(rows: list[dict]) -> None:
    head = "%-16s %-34s %9s %7s %9s %8s %11s  %-24s" % (
        "case", "tool", "wall s", "points", "points/s", "Newton", "rhs evals", "accuracy")
    print(head)
    print("-" * len(head))
    for r in rows:
        l1, l2 = ACC_LABELS.get(r["case"], ("-", "-"))
        acc = "-" if l1 == "-" else "%s %s, %s %s" % (l1, fmt(r["err1"], ".1e"), l2,
                                                    fmt(r["err2"], ".1e"))
        print("%-16s %-34s %9s %7s %9s %8s %11s  %s" % (
            r["group"], r["tool"], fmt(r["wall"], ".3f"), fmt(r["points"], ".0f"),
            fmt(r["pps"], ".1f"), fmt(r["newton"], ".0f"), fmt(r["rhs"], ".0f"), acc))
        if r["note"]:
            print("%-16s   %s" % ("", r["note"]))


def ratio(a: float, b: float) -> float:
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return NAN
    return a / b


def print_ratios(rows: list[dict]) -> None:
    pairs = [(v, b) for v in rows for b in rows
             if v["group"] == b["group"] and b["baseline"] and not v["baseline"]
             and not v.get("reference")]
    if not pairs:
        return
    print("\nRatios valrod / baseline (same run; wall < 1 and points/s > 1 mean valrod is faster)")
    head = "%-16s %-22s %-18s %8s %7s %9s %7s %7s %9s %9s" % (
        "case", "valrod", "vs", "wall", "points", "points/s", "Newton", "rhs", "err1", "err2")
    print(head)
    print("-" * len(head))
    for v, b in pairs:
        print("%-16s %-22s %-18s %8s %7s %9s %7s %7s %9s %9s" % (
            v["group"], v["tool"].replace("valrod ", ""), b["tool"],
            fmt(ratio(v["wall"], b["wall"]), ".3f"), fmt(ratio(v["points"], b["points"]), ".2f"),
            fmt(ratio(v["pps"], b["pps"]), ".2f"), fmt(ratio(v["newton"], b["newton"]), ".2f"),
            fmt(ratio(v["rhs"], b["rhs"]), ".3f"), fmt(ratio(v["err1"], b["err1"]), ".1e"),
            fmt(ratio(v["err2"], b["err2"]), ".1e")))


def targets(rows: list[dict]) -> list[tuple[str, str, str]]:
    def find(case: str, tool: str) -> dict | None:
        return next((r for r in rows if r["case"] == case and r["tool"].startswith(tool)), None)

    out = []
    v, a = find("b", "valrod classify=False"), find("b", "AUTO")
    if v and a:
        sp = a["wall"] / v["wall"]
        ok = sp >= 5 and v["err1"] <= 1e-6 and v["err1"] <= max(a["err1"], 1e-10)
        vt = find("b", "valrod classify=True")
        out.append(("(b) >= 5x less wall time than AUTO-07p, Q_cr error <= 1e-6 and <= AUTO's",
                    "PASS" if ok else "FAIL",
                    "speedup %.1fx (with classify=True %.1fx); Q_cr rel error valrod %.1e, AUTO %.1e"
                    % (sp, a["wall"] / vt["wall"] if vt else NAN, v["err1"], a["err1"])))
    elif v:
        out.append(("(b) >= 5x less wall time than AUTO-07p", "SKIP", "AUTO-07p not measured"))
    vp = find("b", "valrod twist process")
    if vp and a:
        sp = vp["pair_ratio"]  # alternated runs: the machine's drift cancels in each pair
        out.append(("(b) whole `valrod twist` process >= 5x less wall time than AUTO-07p",
                    "PASS" if sp >= 5 else "FAIL",
                    "speedup %.1fx (median of the alternated pairs; medians %.3f s vs %.3f s, %.1fx)"
                    % (sp, vp["wall"], a["wall"], a["wall"] / vp["wall"])))
    c = find("c", "valrod critical jobs=default")
    if c:
        out.append(("(c) critical, ten st of Table 2, < 10 s", "PASS" if c["wall"] < 10 else "FAIL",
                    "%.2f s (default jobs)" % c["wall"]))
    d = find("d", "valrod reproduce")
    if d:
        mem = max(d["tree_peak_mb"], d["maxrss_mb"])
        out.append(("(d) reproduce < 60 s", "PASS" if d["wall"] < 60 and d["exit"] == 0 else "FAIL",
                    "%.1f s, exit %d" % (d["wall"], d["exit"])))
        out.append(("(d) reproduce peak memory < 1 GB", "PASS" if mem < 1024 else "FAIL",
                    "%.0f MB (process tree), %.0f MB (largest process)"
                    % (d["tree_peak_mb"], d["maxrss_mb"])))
    r = find("solve-cmd", "valrod solve")
    if r:
        fl = find("solve-cmd", "floor")
        floor = "; floor python + numpy %.3f s" % fl["wall"] if fl else ""
        out.append(("valrod solve --st 2 --phi 1 (whole process) < %.1f s" % SOLVE_CMD_TARGET,
                    "PASS" if r["wall"] < SOLVE_CMD_TARGET else "FAIL",
                    "%.3f s median wall (min %.3f s, CPU %.3f s)%s"
                    % (r["wall"], r["min_wall"], r["cpu"], floor)))
    s1, s2, sd = find("sweep", "valrod sweep 1 worker"), find("sweep", "valrod sweep 2 workers"), \
        find("sweep", "valrod sweep dask")
    if s1 and s2:
        out.append(("(sweep) 20 critical cases: 2 workers >= 1.8x faster than 1",
                    "PASS" if s1["wall"] / s2["wall"] >= 1.8 else "FAIL",
                    "speed-up %.2fx (%.1f s vs %.1f s)" % (s1["wall"] / s2["wall"], s1["wall"], s2["wall"])))
    if s2 and sd:
        out.append(("(sweep) Dask LocalCluster(2) within 10% of the 2-worker pool",
                    "PASS" if sd["wall"] <= 1.1 * s2["wall"] else "FAIL",
                    "%.1f s vs %.1f s (%+.0f%%; cluster start %.1f s not included)"
                    % (sd["wall"], s2["wall"], 100 * (sd["wall"] / s2["wall"] - 1), sd["cluster_start"])))
    for r in (s1, s2, sd):
        if r:
            out.append(("(sweep) per-task overhead < 50 ms, %s" % r["tool"].replace("valrod sweep ", ""),
                        "PASS" if r["overhead_ms"] < 50 else "FAIL", "%.1f ms" % r["overhead_ms"]))
    for name in ("import valrod", "valrod --help"):
        r = find("import", name)  # "python -c pass" is shown for scale only
        if r:
            out.append(("%s < 0.5 s" % name, "PASS" if r["wall"] < 0.5 else "FAIL",
                        "%.3f s" % r["wall"]))
    cq, ck = find("chart", "valrod chart --curves"), find("chart", "valrod critical (scaled)")
    if cq and ck:
        sp = ck["wall"] / cq["wall"]
        out.append(("(chart) Q_cr curve >= 10x faster than critical at as many st",
                    "PASS" if sp >= 10 else "FAIL", "%.1fx (%.1f s vs %.1f s for %d st)"
                    % (sp, cq["wall"], ck["wall"], cq["n_st"])))
    cd = find("chart", "valrod chart (default)")
    if cd:
        out.append(("(chart) whole default valrod chart < %.0f s" % CHART_TARGET,
                    "PASS" if cd["wall"] < CHART_TARGET else "FAIL",
                    "%.1f s, exit %d" % (cd["wall"], cd["exit"])))
    return out


def profile(args) -> None:
    """cProfile of one run of (b) (classify=False) and of (c) single-process: top 10 by tottime."""
    from valrod.studies import critical, twist_path
    for name, fn in [("(b) twist_path(2.0, both=False, classify=False)",
                      lambda: twist_path(2.0, both=False, classify=False, topology=False)),
                     ("(c) critical(Table 2 st, jobs=1)", lambda: critical(TABLE2_ST, jobs=1))]:
        pr = cProfile.Profile()
        pr.enable()
        fn()
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(10)
        print("\nprofile %s, top 10 by tottime" % name)
        print("\n".join(line for line in s.getvalue().splitlines()[4:] if line.strip()))


# ---------------------------------------------------------------------------
def environment() -> dict[str, Any]:
    import numba
    import numpy
    import scipy

    import valrod
    env = {"python": platform.python_version(), "machine": platform.machine(),
           "cpus": os.cpu_count(), "valrod": valrod.__version__, "numpy": numpy.__version__,
           "scipy": scipy.__version__, "numba": numba.__version__, "kernels": kernel_backend()}
    try:  # read-only
        here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["commit"] = subprocess.run(["git", "-C", here, "rev-parse", "--short", "HEAD"],
                                       capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--", "src"],
                               capture_output=True, text=True).stdout.strip()
        env["src_modified"] = bool(dirty)
    except OSError:
        pass
    try:
        env["cpu"] = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                          if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return env


def clean(o: Any) -> Any:
    """JSON-safe copy: nan/inf -> None, numpy scalars -> Python numbers."""
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean(v) for v in o]
    if hasattr(o, "item"):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="a,b,c,d,import,solve-cmd,sweep,chart,rods",
                    help="comma-separated subset of a,b,c,d,import,solve-cmd,sweep,chart,rods (default: all)")
    ap.add_argument("--no-auto", dest="auto", action="store_false", help="skip AUTO-07p")
    ap.add_argument("--no-baseline", dest="baseline", action="store_false",
                    help="skip the scipy shooting baseline")
    ap.add_argument("--baseline-hmax", type=float, default=0.5,
                    help="largest step of the shooting baseline in case b (default 0.5)")
    ap.add_argument("--baseline-max-points", type=int, default=400,
                    help="bound on the points of the shooting baseline in case b (default 400)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="median of N runs for the short cases a, b (default 3)")
    ap.add_argument("--json", metavar="FILE", help="write all rows, targets and environment")
    ap.add_argument("--profile", action="store_true",
                    help="also print cProfile top 10 (tottime) of one run of b and c (jobs=1)")
    args = ap.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in ("a", "b", "c", "d", "import", "solve-cmd", "sweep", "chart", "rods")]
    if bad:
        ap.error("unknown case %r" % bad[0])

    env = environment()
    print("valrod benchmarks: valrod %s (commit %s%s), Python %s, numba %s, kernels %s, %s, "
          "%d cores" % (env["valrod"], env.get("commit", "?"), ", src modified"
                        if env.get("src_modified") else "", env["python"], env["numba"],
                        env["kernels"], env.get("cpu", env["machine"]), env["cpus"]))
    t_warm = warm_up()
    print("numba warm-up before timing (not timed in any case): solve(2, 0.5) and a short path "
          "with classify=True took %.2f s" % t_warm)
    print("repeat: median of %d for case a, b (valrod and AUTO); baseline b, c, d once\n"
          % args.repeat)

    state: dict = {}
    rows: list[dict] = []
    t0 = time.perf_counter()
    for c in cases:
        t_case = time.perf_counter()
        if c == "a":
            rows += case_a(args)
        elif c == "b":
            rows += case_b(args, state)
        elif c == "c":
            rows += case_c(args, state)
        elif c == "d":
            rows += case_d(args)
        elif c == "import":
            rows += case_import(args)
        elif c == "solve-cmd":
            rows += case_solve_cmd(args)
        elif c == "sweep":
            rows += case_sweep(args)
        elif c == "chart":
            rows += case_chart(args)
        elif c == "rods":
            from benchmarks import rods

            rows += rods.rows(row)
        print("case %s done in %.1f s" % (c, time.perf_counter() - t_case), flush=True)
    print("\nall cases in %.1f s\n" % (time.perf_counter() - t0))
    print_table(rows)
    print_ratios(rows)
    tg = targets(rows)
    if tg:
        print("\nTargets (issues 5, 8, 11 and 13)")
        for name, verdict, detail in tg:
            print("  %-4s %-72s %s" % (verdict, name, detail))
    if args.profile:
        profile(args)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(clean({"environment": env, "rows": rows,
                             "targets": [dict(target=n, verdict=v, detail=d) for n, v, d in tg]}),
                      f, indent=1)
        print("\nwrote %s" % args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
