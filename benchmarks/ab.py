"""A/B check of a design change: the same studies by this tree and by an earlier commit.

    python -m benchmarks.ab                  # against the commit before the design step
    python -m benchmarks.ab --base REF --cases solve,twist-contact

Each case is one ``valrod`` command as a user runs it, in a fresh process, once with this
tree's ``src`` and once with ``src`` of REF (checked out into a temporary git worktree). Every
number of its output (the JSON it prints, or the CSV files it writes) is compared: equal
where both are not finite, else |a - b| <= RTOL * max(1, |a|, |b|). Strings and keys must be
equal too, except the keys listed in IGNORED (timings, versions, the messages whose wording
the change may touch). Prints one line per case, with the wall time of each process as a
user runs it and their ratio (this tree / REF; run on a quiet machine), and exits 1 if any
differs.

Cases (issue 28): the Table-2 study (``critical``), the default chart, two small charts (a
fold curve's plane switch and mirror state; B1's halved steps and its stop), the contact path
``twist --st 2 --radius 0.02 --contact``, both loads imposed (``solve --P --Q``), one sweep;
for the continuation itself: the phi < 0 half at st = 1.1 through its tight loop back to
phi = 0 (``twist-loop``: a step that went back along the path, retried along the secant),
the path at st = 3 (``twist-st3``: milestones, folds, the degenerate return D) and the
slackening path at phi = 2 pi through the fold and branch point B2 (``slacken-b2``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BASE = "0b43c0f"  # main after issue 32 and step 1 of issue 28 (d2c8453: before the design step)
RTOL = 1e-10
IGNORED = {"seconds", "wall_seconds", "cpu_seconds", "valrod", "version", "created", "message",
           "worker", "platform", "python", "numpy", "host", "started", "finished", "elapsed",
           "command", "out", "file", "path", "dataset_seconds", "advice", "work_seconds",
           "work_cpu_seconds", "work_worker", "valrod_version",
           "format_version"}  # the branch file format (3 from issue 28: the same numbers, the problem named)

# name -> (arguments after ``valrod``, the files it writes in its directory, or () for stdout JSON)
CASES: dict[str, tuple[list[str], tuple[str, ...]]] = {
    "critical": (["critical", "--json"], ()),
    "chart": (["chart", "--json"], ()),
    # a P_fold curve that switches its plane and stalls at its mirror state (B1), and B1 leaving
    # the st range on both sides before its steps
    "chart-p-fold": (["chart", "--st-min", "2.5", "--st-max", "3.5", "--at", "3", "--seed-at", "3.2",
                      "--curves", "P_fold,B1", "--workers", "1", "--json"], ()),
    # B1 towards alpha = 1/2 (st -> infinity): failed steps halved again and again, then its stop
    "chart-b1": (["chart", "--curves", "B1", "--st-min", "1.01", "--st-max", "1000", "--alpha-min", "0.45",
                  "--alpha-max", "0.7", "--alpha-at", "0.5", "--json"], ()),
    "twist-contact": (["twist", "--st", "2", "--radius", "0.02", "--contact", "--out", "b.csv"],
                      ("b.csv",)),
    "solve": (["solve", "--P", "0.5", "--Q", "1", "--json"], ()),
    "sweep": (["sweep", "solve", "--st", "1.5", "2", "3", "--phi", "0.5", "2", "--out", "sw"],
              ("sw/results.csv",)),
    "twist-loop": (["twist", "--st", "1.1", "--phi-max", "0", "--json"], ()),
    "twist-st3": (["twist", "--st", "3", "--json"], ()),
    "slacken-b2": (["slacken", "--phi", "2pi", "--json"], ()),
}


def run(src: Path, args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m valrod ARGS`` with ``src`` first on the path, in ``cwd``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    return subprocess.run([sys.executable, "-m", "valrod", *args], cwd=cwd, env=env, text=True,
                          capture_output=True, timeout=3600)


def numbers_of(value: Any, where: str = "") -> Iterator[tuple[str, Any]]:
    """(path, leaf) of every leaf of a JSON value, keys in IGNORED left out."""
    if isinstance(value, dict):
        for k in sorted(value):
            if k not in IGNORED:
                yield from numbers_of(value[k], f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from numbers_of(v, f"{where}[{i}]")
    else:
        yield where, value


def csv_leaves(path: Path) -> Iterator[tuple[str, Any]]:
    """(row.column, value) of a CSV, numbers parsed; lines starting with '#' skipped."""
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    head = rows[0]
    for i, r in enumerate(rows[1:]):
        for name, cell in zip(head, r, strict=True):
            if name in IGNORED:
                continue
            try:
                v: Any = float(cell)
            except ValueError:
                v = cell
            yield f"row {i}.{name}", v


def differences(a: list[tuple[str, Any]], b: list[tuple[str, Any]]) -> list[str]:
    """What differs between two leaf lists (at most 5 lines), with the largest relative gap."""
    if [k for k, _ in a] != [k for k, _ in b]:
        only = sorted({k for k, _ in a} ^ {k for k, _ in b})
        return [f"the outputs have different entries: {', '.join(only[:5]) or 'order differs'}"]
    out = []
    for (k, x), (_, y) in zip(a, b, strict=True):
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool):
            fx, fy = float(x), float(y)
            if not (math.isfinite(fx) and math.isfinite(fy)):
                same = (math.isnan(fx) and math.isnan(fy)) or fx == fy
            else:
                same = abs(fx - fy) <= RTOL * max(1.0, abs(fx), abs(fy))
            if not same:
                out.append(f"{k}: {fx!r} vs {fy!r}")
        elif x != y:
            out.append(f"{k}: {x!r} vs {y!r}")
    return out[:5] + ([f"... {len(out) - 5} more"] if len(out) > 5 else [])


def leaves(src: Path, name: str, work: Path) -> tuple[list[tuple[str, Any]], str, float]:
    """The compared leaves of one case run by ``src``, its exit code and stderr's last line,
    and the process's wall time (s)."""
    args, files = CASES[name]
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = run(src, args, work)
    wall = time.perf_counter() - t0
    tail = (res.stderr.strip().splitlines() or [""])[-1]
    status = f"exit {res.returncode}" + (f" ({tail[:100]})" if res.returncode else "")
    if not files:
        try:
            return list(numbers_of(json.loads(res.stdout))), status, wall
        except json.JSONDecodeError:
            return [("stdout", res.stdout)], status, wall
    out: list[tuple[str, Any]] = []
    for f in files:
        p = work / f
        out += [(f"{f}:{k}", v) for k, v in csv_leaves(p)] if p.exists() else [(f, "missing")]
    return out, status, wall


def base_tree(ref: str, into: Path) -> Path:
    """A git worktree of ref (detached) under ``into``; its ``src``."""
    tree = into / "base"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), ref], check=True,
                   capture_output=True, text=True)
    return tree / "src"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.ab", description=__doc__.split("\n")[0])
    ap.add_argument("--base", default=BASE, help=f"the earlier commit (default {BASE})")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated: " + ", ".join(CASES))
    ns = ap.parse_args(argv)
    names = [c for c in ns.cases.split(",") if c]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        print(f"benchmarks.ab: error: unknown case {unknown[0]!r}; choose from {', '.join(CASES)}",
              file=sys.stderr)
        return 2
    failed = 0
    with tempfile.TemporaryDirectory(prefix="valrod-ab-") as tmp:
        base = base_tree(ns.base, Path(tmp))
        try:
            for src in (ROOT / "src", base):  # each tree's kernels built or loaded before any timing
                run(src, ["solve", "--st", "2", "--phi", "1"], Path(tmp))
            for name in names:
                new, s_new, t_new = leaves(ROOT / "src", name, Path(tmp) / "new" / name)
                old, s_old, t_old = leaves(base, name, Path(tmp) / "old" / name)
                diff = differences(new, old) if s_new.split()[:2] == s_old.split()[:2] else \
                    [f"this tree: {s_new}; {ns.base}: {s_old}"]
                failed += bool(diff)
                verdict = "same" if not diff else "DIFFERS"
                print(f"{name:14s} {verdict:8s} {len(new):6d} values to {RTOL:g} ({s_new}); wall "
                      f"{t_new:.2f} s vs {t_old:.2f} s, ratio {t_new / t_old:.3f}")
                for line in diff:
                    print(f"    {line}")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base.parent)],
                           capture_output=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
