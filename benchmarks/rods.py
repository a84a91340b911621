"""Benchmark case ``rods`` (issue 29): any rod problem, in process and as a user runs it.

- the heavy column's post-buckling path (B3 = 1.5 B2) of 100 points in rod.weight, from q = 7
  through the branch point (11 straight points) and along the buckled branch (target: under
  1 s in process), with the branch point's error against Greenhill's (9/4) j^2;
- one solve and its stability test, in process (the straight column at q = 7);
- the whole ``valrod path --problem examples/heavy_column.toml ... --switch`` process.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from scipy.optimize import brentq
from scipy.special import jv

ROOT = Path(__file__).resolve().parents[1]
TARGET_PATH = 1.0  # seconds, a 100-point heavy-column path in process (issue 29)


def greenhill() -> float:
    j = brentq(lambda x: jv(-1.0 / 3.0, x), 1.0, 2.5)
    return 2.25 * j * j


def _column(q: float) -> Any:
    from valrod.rod.model import Clamp, Free, Rod, RodProblem

    return RodProblem(Rod(bending=(1.0, 1.5), weight=q), Clamp(tangent=(0, 0, 1), normal=(1, 0, 0)), Free())


def path_case(repeat: int = 3) -> dict[str, Any]:
    """(wall, points, branch error) of the post-buckling path, median of ``repeat`` runs."""
    from valrod.studies.rod_study import follow

    follow(_column(7.0), "rod.weight", 7.2)  # warm
    walls, points, err = [], 0, float("nan")
    for _ in range(repeat):
        t0 = time.perf_counter()
        path = follow(_column(7.0), "rod.weight", 40.0, switch=True, max_points=100)
        walls.append(time.perf_counter() - t0)
        points = len(path.rows)
        bp = [r.state.parameters["rod.weight"] for r in path.special if r.kind == "branch"]
        err = abs(bp[0] - greenhill()) if bp else float("nan")
    return {"wall": statistics.median(walls), "points": points, "branch_error": err}


def solve_case(repeat: int = 5) -> dict[str, float]:
    from valrod.analysis.rod_stability import stability
    from valrod.equilibrium.rod_state import solve_problem

    problem = _column(7.0)
    solve_problem(problem)
    solves, tests = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        state = solve_problem(problem)
        t1 = time.perf_counter()
        stability(state)
        solves.append(t1 - t0)
        tests.append(time.perf_counter() - t1)
    return {"solve": statistics.median(solves), "stability": statistics.median(tests)}


def command_case() -> float:
    cmd = [sys.executable, "-m", "valrod", "path", "--problem", "examples/heavy_column.toml", "--set",
           "rod.weight=7", "--control", "rod.weight", "--to", "11", "--switch", "--json"]
    subprocess.run(cmd, capture_output=True, cwd=ROOT)  # warm the kernel cache
    t0 = time.perf_counter()
    subprocess.run(cmd, capture_output=True, cwd=ROOT, check=True)
    return time.perf_counter() - t0


def rows(row: Any) -> list[dict[str, Any]]:
    """The case's rows for the suite's table (``row`` is its row builder)."""
    p = path_case()
    s = solve_case()
    wall_cmd = command_case()
    note = "target < %.1f s: %s" % (TARGET_PATH, "met" if p["wall"] < TARGET_PATH else "NOT met")
    return [
        row("rods", "heavy column path", "valrod", p["wall"], points=p["points"], err1=p["branch_error"],
            note=note),
        row("rods", "heavy column solve", "valrod", s["solve"], points=1, note="one Newton solve"),
        row("rods", "heavy column stability", "valrod", s["stability"], points=1, note="direct test"),
        row("rods", "valrod path --problem (process)", "valrod", wall_cmd, note="whole process"),
    ]


if __name__ == "__main__":
    for key, value in {**path_case(), **solve_case(), "command": command_case()}.items():
        print(f"{key:14s} {value:.6g}")
