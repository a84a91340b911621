"""Sweeps: one task over a grid of inputs, each case's result in its own file, resumable.

``valrod.sweep(task, grid, *, executor=None, workers=None, out=DIR, progress=True)`` runs a
task of ``valrod.studies.tasks`` (``"critical"``, ``"twist"``, ``"slacken"``, ``"solve"``, ... or a
:class:`~valrod.studies.tasks.Task` of your own) for every point of the grid, through
``valrod.studies.runner.run``: here, in a local process pool (``workers=N``), or on any executor,
a ``dask.distributed.Client`` included. ``valrod.sweep.load(DIR)`` returns the results as a
pandas DataFrame.

The directory::

    DIR/sweep.json                      the task (a directory holds one task's cases; the
                                        first sweep to write it claims the directory)
    DIR/cases/TASK-KEY.json             one file per case, written as soon as it finishes
    DIR/branches/TASK-KEY.csv (.unknowns.csv, .json)   the path of a path task's case (of a
                                        problem path sweep: the CSV alone, as valrod path --out)
    DIR/results.csv (results.parquet)   every case of DIR/cases, one row each

KEY is a hash of the task's name, the case's inputs (all of them, defaults filled) and the
valrod version (and of the task's ``identity`` if it has one: a problem sweep's problem,
``tasks.problem_task``, which also claims the directory), so the same case always has the
same file, and a case computed elsewhere (another machine's DIR/cases) merges by copying its
file in. Every file is written
atomically (``valrod.io.files``): a case file exists only complete, so a sweep killed at any
moment resumes where it stopped: run it again and only the cases without a file run.
A case whose task raised has a file too, with the error and its traceback; it is not run
again unless ``retry_failed``.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from valrod import __version__
from valrod.io.numbers import parse_angle, parse_real
from valrod.studies.tasks import Task

CASE_FORMAT = "valrod-sweep-case"
SWEEP_FORMAT = "valrod-sweep"
FORMAT_VERSION = 1
MANIFEST = "sweep.json"
CASES = "cases"
BRANCHES = "branches"
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
MAX_CASES = 1_000_000
STATS = ("seconds", "cpu_seconds", "evaluations", "rhs", "worker")
META = ("case", "case_status", "error", "valrod_version", *(f"work_{s}" for s in STATS))  # sweep columns


# ---------------------------------------------------------------------------- grid
def _task(task: str | Task) -> Task:
    if isinstance(task, Task):
        return task
    from valrod.studies.tasks import get

    return get(task)


def expand(task: str | Task, grid: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The cases of a grid, each with every input of the task (defaults filled), checked.

    ``grid`` is a mapping input -> value or list of values (the cases are their product,
    the task's first input varying slowest), or a list of cases (mappings). ValueError
    (one line) for an empty list, an unknown input, a value the task refuses (st < 1,
    NaN, ...).
    """
    t = _task(task)
    if isinstance(grid, Mapping):
        axes: dict[str, list[Any]] = {}
        known = [i.name for i in t.inputs]
        for name in grid:
            if name not in known:
                raise ValueError(f"task {t.name} has no input {name!r}; its inputs are {', '.join(known)}")
        for name in [n for n in known if n in grid]:
            v = grid[name]
            values = list(v) if isinstance(v, (list, tuple, range)) or _is_array(v) else [v]
            if not values:
                raise ValueError(f"{name}: the list of values is empty")
            axes[name] = values
        total = math.prod(len(v) for v in axes.values())
        if total > MAX_CASES:
            raise ValueError(f"the grid has {total} cases, more than {MAX_CASES}")
        raw = [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())]
    else:
        raw = [dict(c) for c in grid]
        if not raw:
            raise ValueError("the grid has no cases")
    cases = [t.normalize(c) for c in raw]
    for c in cases:  # a case file holds JSON numbers
        bad = [k for k, v in c.items() if not math.isfinite(v)]
        if bad:
            raise ValueError(f"{bad[0]} = {c[bad[0]]:g}: the inputs of a sweep must be finite numbers")
    unique: dict[str, dict[str, Any]] = {}
    for c in cases:  # a value given twice is one case
        unique.setdefault(case_key(t, c), c)
    return list(unique.values())


def _is_array(v: Any) -> bool:
    return hasattr(v, "__len__") and hasattr(v, "dtype") and getattr(v, "ndim", 0) == 1


def parse_values(text: str, kind: str) -> list[float | int]:
    """One command-line value of a sweep axis of that kind ("real", "angle", "count", or
    "number": a real that may also be written as an angle): a number (an angle may be written
    4pi, pi/2) or a range START:STOP:STEP, STOP included when the steps reach it to round-off.
    ValueError (one line) for NaN, infinities, a step <= 0, an empty range."""
    parts = text.split(":")
    if len(parts) not in (1, 3):
        raise ValueError(f"{text!r} is neither a number nor a range START:STOP:STEP")
    nums = [_scalar(p, kind, text) for p in parts]
    if len(nums) == 1:
        return nums
    start, stop, step = nums
    if not step > 0:
        raise ValueError(f"{text!r}: the step must be > 0, got {parts[2]}")
    if stop < start:
        raise ValueError(f"{text!r}: the range is empty (STOP {parts[1]} is below START {parts[0]})")
    n = math.floor((stop - start) / step * (1 + 1e-12) + 1e-9)
    if n + 1 > MAX_CASES:
        raise ValueError(f"{text!r}: {n + 1} values, more than {MAX_CASES}")
    values: list[float | int] = [start + k * step for k in range(n + 1)]
    if kind == "count":
        return [int(v) for v in values]
    if abs(values[-1] - stop) <= 1e-9 * max(abs(stop), step):
        values[-1] = stop  # the stop itself, not stop minus round-off
    return values


def _scalar(part: str, kind: str, text: str) -> float | int:
    p = part.strip()
    try:
        if kind == "count":
            if not p.lstrip("+-").isdigit() or not p.isascii():
                raise ValueError
            return int(p)
        v = parse_angle(p) if kind in ("angle", "number") else parse_real(p)
    except Exception:  # noqa: BLE001 - click's failure or a ValueError: one message
        what = {"count": "a whole number", "angle": "an angle (e.g. 2, 4pi, pi/2)",
                "number": "a number (e.g. 2, 1e-3, or an angle 4pi, pi/2)"}.get(kind, "a number")
        where = f" in {text!r}" if part != text else ""
        raise ValueError(f"{part!r}{where} is not {what}") from None
    if math.isnan(v):
        raise ValueError(f"{text!r}: NaN is not a value of a sweep")
    if math.isinf(v):
        raise ValueError(f"{text!r}: infinite values are not values of a sweep")
    return v


def case_key(task: Task, inputs: Mapping[str, Any]) -> str:
    """The hash that names a case's files: task name, inputs (sorted) and valrod version, and
    the task's identity if it has one (a problem sweep's problem)."""
    what: dict[str, Any] = {"task": task.name, "inputs": dict(sorted(inputs.items())), "valrod": __version__}
    if task.identity:
        what["identity"] = task.identity
    text = json.dumps(what, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


# ---------------------------------------------------------------------------- files
def _read_manifest(out: Path) -> dict[str, Any] | None:
    from valrod.io.files import read_json

    path = out / MANIFEST
    if not path.exists():
        return None
    data = read_json(path)
    if not (isinstance(data, dict) and data.get("format") == SWEEP_FORMAT
            and isinstance(data.get("task"), str)):
        raise ValueError(f"{path} is not a valrod sweep manifest (remove it, or choose another directory)")
    return data


def check_dir(out: str | Path, task: str | Task) -> Path:
    """The sweep directory for the task, checked (not created): ValueError (one line) for a
    file, a directory that holds other files, another task's sweep, or a directory in which
    (or, if new, in whose parent) no file can be made."""
    from valrod.io.files import check_directory

    out = Path(out)
    t = _task(task)
    if not str(out).strip():
        raise ValueError("the output directory is empty")
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is not a directory")
    if not out.exists():
        parent = out.resolve().parent
        if not parent.is_dir():
            raise ValueError(f"directory {parent} does not exist")
        check_directory(out / MANIFEST, created=True)  # a probe file in the parent
        return out
    man = _read_manifest(out)
    if man is None:
        if any(not _transient(p) for p in out.iterdir()):
            raise ValueError(f"{out} already holds files that valrod sweep did not write; choose a new "
                             "directory")
    elif man["task"] != t.name:
        raise ValueError(f"{out} holds a sweep of task {man['task']!r}, not {t.name!r}; choose another "
                         "directory")
    else:
        _check_identity(out, man, t)
    for d in (out, out / CASES):  # a probe file in each, before any case runs
        if d.is_dir():
            check_directory(d / MANIFEST)
    return out


def _check_identity(out: Path, man: Mapping[str, Any], t: Task) -> None:
    """ValueError (one line) if the directory holds a sweep of the same task about other data
    (a problem sweep of another file, other --set values or other keys)."""
    if man.get("identity", "") != t.identity:
        about = man.get("about") or "other data"
        raise ValueError(f"{out} holds a sweep of {about}, not of {t.summary} (another problem file, "
                         "other --set values, other --vary keys or another path: --control, --to, --switch, "
                         "--max-points, --step); choose another directory")


def _transient(p: Path) -> bool:
    """A file that a sweep makes and removes at once: the manifest it stages to claim the
    directory (``claim``), or a probe of ``check_directory``."""
    name = p.name
    if name.startswith(".valrod-probe-"):
        return True
    return name.startswith(".") and name.lstrip(".").startswith(f"{MANIFEST}.") and name.endswith(".tmp")


def claim(p: Plan) -> None:
    """Create the plan's directory (and DIR/cases) and claim it for its task, atomically:
    the manifest is staged complete, then linked to DIR/sweep.json, which fails if that
    exists. Of two sweeps started at once on a new directory, one claims it; the other (of
    another task, or of another problem) gets ValueError, one line, before it runs anything.
    Claiming again for the same task changes nothing."""
    from valrod.io.output import to_json

    out, task = p.out, p.task
    try:
        out.mkdir(exist_ok=True)
        if not (out / MANIFEST).exists():
            new: dict[str, Any] = {"format": SWEEP_FORMAT, "format_version": FORMAT_VERSION,
                                   "task": task.name, "inputs": [i.name for i in task.inputs],
                                   "valrod_version": __version__}
            if task.identity:
                new.update(identity=task.identity, about=task.summary)
            _link_new(out / MANIFEST, to_json(new))
        (out / CASES).mkdir(exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot write in directory {out}: {exc.strerror or exc}") from None
    man = _read_manifest(out)
    if man is None or man["task"] != task.name:
        owner = man["task"] if man else None
        raise ValueError(f"{out} holds a sweep of task {owner!r}, not {task.name!r} (it was claimed "
                         "meanwhile); choose another directory")
    _check_identity(out, man, task)


def _link_new(path: Path, text: str) -> None:
    """Write ``text`` to a staged file beside ``path`` (complete, fsync'ed), then link it to
    ``path`` unless that exists (a sweep that claimed it first); the staged file goes."""
    import os

    from valrod.io.files import write_text

    staged = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    try:
        write_text(staged, text)
        try:
            os.link(staged, path)
        except FileExistsError:
            pass
        except OSError:  # no hard links here (FAT, some network file systems): an exclusive create
            with contextlib.suppress(FileExistsError), open(path, "x", encoding="utf-8") as fh:
                fh.write(text)
    finally:
        staged.unlink(missing_ok=True)


def case_path(out: Path, task: Task, key: str) -> Path:
    return out / CASES / f"{task.name}-{key}.json"


def read_case(path: Path) -> dict[str, Any]:
    """A case file, checked: ValueError (one line naming the file) if it is not one."""
    from valrod.io.files import read_json

    data = read_json(path)

    def bad(why: str) -> ValueError:
        return ValueError(f"{path} is not a valrod sweep case file: {why} (delete it to run that case again)")

    if not isinstance(data, dict) or data.get("format") != CASE_FORMAT:
        raise bad("no format marker")
    if data.get("format_version") != FORMAT_VERSION:
        raise bad(f"format_version {data.get('format_version')!r}, this valrod reads {FORMAT_VERSION}")
    for k, typ in (("task", str), ("key", str), ("inputs", dict), ("status", str), ("stats", dict)):
        if not isinstance(data.get(k), typ):
            raise bad(f"{k!r} missing or of the wrong type")
    if path.name != f"{data['task']}-{data['key']}.json":
        raise bad(f"its name does not match its task and key {data['task']}-{data['key']}")
    if data["status"] == "done":
        if not isinstance(data.get("outputs"), dict):
            raise bad("a finished case without outputs")
    elif data["status"] == "failed":
        if not isinstance(data.get("error"), str):
            raise bad("a failed case without its error")
    else:
        raise bad(f"status {data['status']!r} (done or failed)")
    for name, v in data["inputs"].items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad(f"input {name} = {v!r} is not a number")
    return data


def _case_files(out: Path, task: str) -> list[Path]:
    d = out / CASES
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob(f"{task}-*.json") if not p.name.startswith("."))


def _write_case(out: Path, task: Task, key: str, inputs: dict[str, Any], oc: Any) -> dict[str, Any]:
    """The case's branch files (if any), then its case file (last: it marks the case done)."""
    from valrod.io.files import write_text
    from valrod.io.output import to_json
    from valrod.paths.branch import Branch
    from valrod.studies.rod_rows import PathRows

    record: dict[str, Any] = {"format": CASE_FORMAT, "format_version": FORMAT_VERSION, "task": task.name,
                              "key": key, "valrod_version": __version__, "inputs": inputs,
                              "status": oc.status, "stats": oc.stats}
    if oc.ok:
        outputs = dict(oc.outputs) if isinstance(oc.outputs, Mapping) else {"value": oc.outputs}
        for name, v in list(outputs.items()):
            if isinstance(v, Branch | PathRows):  # a rod path's rows: one CSV, as valrod path --out
                (out / BRANCHES).mkdir(exist_ok=True)
                suffix = "" if name == "branch" else f"-{name}"
                rel = f"{BRANCHES}/{task.name}-{key}{suffix}.csv"
                v.to_csv(out / rel)
                outputs[name] = rel
        record["outputs"] = outputs
    else:
        record.update(error=oc.error, error_type=oc.error_type, traceback=oc.traceback)
    text = to_json(record)
    write_text(case_path(out, task, key), text)
    return json.loads(text)


# ---------------------------------------------------------------------------- tables
def _columns(task_inputs: Sequence[str], outputs: Sequence[str], records: Sequence[dict[str, Any]]
             ) -> list[str]:
    inputs = list(task_inputs)
    for r in records:
        inputs += [k for k in r["inputs"] if k not in inputs]
    outs = [k for k in outputs if k not in inputs]
    for r in records:
        outs += [k for k in (r.get("outputs") or {}) if k not in outs and k not in inputs]
    outs = [k for k in outs if k not in META]
    return ["case", *inputs, "case_status", *outs, "error", *(f"work_{s}" for s in STATS), "valrod_version"]


def _row(r: dict[str, Any], cols: Sequence[str]) -> dict[str, Any]:
    row: dict[str, Any] = {"case": r["key"], "case_status": r["status"], "error": r.get("error"),
                           "valrod_version": r.get("valrod_version")}
    row.update(r["inputs"])
    for k, v in (r.get("outputs") or {}).items():
        row.setdefault(k, v)
    for s in STATS:
        row[f"work_{s}"] = r["stats"].get(s)
    return {c: row.get(c) for c in cols}


def records(out: str | Path, task: str | None = None) -> tuple[str, list[dict[str, Any]]]:
    """(task name, every case file of DIR checked, in input order)."""
    out = Path(out)
    man = _read_manifest(out)
    if man is None:
        raise ValueError(f"{out} is not a valrod sweep directory (no {MANIFEST})")
    name = task or man["task"]
    recs = [read_case(p) for p in _case_files(out, name)]
    recs.sort(key=lambda r: tuple(sorted(r["inputs"].items())) if not man.get("inputs") else
              tuple(r["inputs"].get(k, math.inf) for k in man["inputs"]))
    return name, recs


def table(out: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """(columns, rows) of the results: one row per case file of DIR (see ``load``)."""
    out = Path(out)
    name, recs = records(out)
    man = _read_manifest(out) or {}
    from valrod.studies.tasks import TASKS

    t = TASKS.get(name)
    cols = _columns(man.get("inputs") or [], t.outputs if t else (), recs)
    return cols, [_row(r, cols) for r in recs]


def load(out: str | Path) -> Any:
    """The results of the sweep in DIR as a pandas DataFrame, one row per case file:
    ``case`` (its key), the inputs, ``case_status`` (done / failed), the task's outputs under the
    names of its ``--json`` (lists and mappings such as ``phi_folds`` as Python objects, a
    path task's ``branch`` as the file name under DIR), ``error``, the work of the case
    (``work_seconds``, ``work_cpu_seconds``, ``work_evaluations``, ``work_rhs``, ``work_worker``) and
    ``valrod_version``. Every file is checked; ValueError (one line naming the file) for one
    that is not a case file."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("valrod.sweep.load needs pandas: pip install 'valrod[dask]' (or pandas); "
                          "DIR/results.csv has the same table") from None
    cols, rows = table(out)
    return pd.DataFrame(rows, columns=cols)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def write_results(out: str | Path) -> list[Path]:
    """Assemble DIR/results.csv (and results.parquet with pyarrow) from the case files of
    DIR, atomically; returns the files written. Also the way to merge sweeps: copy the
    case files of several directories into one DIR/cases, then call this (or ``load``)."""
    import csv

    from valrod.io.files import write_files

    out = Path(out)
    cols, rows = table(out)

    def write(fh: Any) -> None:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r[c]) for c in cols])

    written = write_files([(out / RESULTS_CSV, write)])
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return written
    import pandas as pd

    df = pd.DataFrame([{c: (json.dumps(v) if isinstance(v, (list, dict)) else v) for c, v in r.items()}
                       for r in rows], columns=cols)
    written += write_files([(out / RESULTS_PARQUET, lambda fh: df.to_parquet(fh, index=False))], binary=True)
    return written


# ---------------------------------------------------------------------------- running
@dataclass
class Plan:
    """A sweep before it runs: its cases, those finished before (done or failed) and
    those to run now."""

    task: Task
    out: Path
    cases: list[dict[str, Any]]
    keys: list[str]
    done: list[str]
    failed: list[str]
    todo: list[int]

    @property
    def message(self) -> str:
        """'12 of 30 done, running 18' (with the failures not retried, if any)."""
        kept = (f" and {len(self.failed)} failed (not retried; --retry-failed reruns them)"
                if self.failed else "")
        return f"{len(self.done)} of {len(self.cases)} done{kept}, running {len(self.todo)}"


@dataclass
class SweepResult:
    """What a sweep did: ``cases`` in the grid, ``done_before`` (finished in an earlier run,
    failures not retried included), ``ran`` now, ``failed`` (cases of the grid whose file
    holds an error after this run), ``out``, ``seconds``; ``interrupted`` names the
    signal that stopped it; ``incomplete`` counts the finished cases whose output says
    ``complete`` False (a path cut short, critical values not reached)."""

    task: str
    out: Path
    cases: int
    done_before: int
    ran: int
    failed: int
    seconds: float
    errors: list[tuple[dict[str, Any], str]] = field(default_factory=list)
    interrupted: str | None = None
    incomplete: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"task": self.task, "cases": self.cases, "done_before": self.done_before, "ran": self.ran,
                "failed": self.failed, "incomplete": self.incomplete, "out": str(self.out),
                "results": str(self.out / RESULTS_CSV),
                "seconds": self.seconds, "interrupted": self.interrupted}

    def load(self) -> Any:
        return load(self.out)


def plan(task: str | Task, grid: Mapping[str, Any] | Sequence[Mapping[str, Any]], out: str | Path,
         retry_failed: bool = False) -> Plan:
    """Expand and check the grid and the directory, and read which cases have a file
    (nothing is written or run; a probe file shows that the directory can be written)."""
    t = _task(task)
    cases = expand(t, grid)
    d = check_dir(out, t)
    keys = [case_key(t, c) for c in cases]
    done: list[str] = []
    failed: list[str] = []
    todo: list[int] = []
    for i, k in enumerate(keys):
        p = case_path(d, t, k)
        if not p.exists():
            todo.append(i)
            continue
        rec = read_case(p)
        if rec["status"] == "done":
            done.append(k)
        elif retry_failed:
            todo.append(i)
        else:
            failed.append(k)
    return Plan(t, d, cases, keys, done, failed, todo)


def run(p: Plan, *, executor: Any = None, workers: int | None = None, progress: bool = True,
        on_case: Callable[[dict[str, Any], dict[str, Any]], None] | None = None) -> SweepResult:
    """Run the cases of a plan that have no file yet; write each case file as it finishes
    and results.csv at the end (also when a stop signal ends the run early)."""
    from valrod import interrupts
    from valrod.studies import runner

    t0 = time.perf_counter()
    t = p.task
    claim(p)
    calls = [(t.function, dict(p.cases[i])) for i in p.todo]
    from tqdm import tqdm

    bar = tqdm(total=len(calls), desc=f"sweep {t.name}", unit=" cases", file=sys.stderr,
               disable=None if progress else True, leave=False)
    counts = {"done": 0, "failed": 0}
    errors: list[tuple[dict[str, Any], str]] = []

    def done(j: int, oc: Any) -> None:
        i = p.todo[j]
        rec = _write_case(p.out, t, p.keys[i], p.cases[i], oc)
        counts["done" if oc.ok else "failed"] += 1
        if not oc.ok:
            errors.append((p.cases[i], oc.error or ""))
        bar.update(1)
        bar.set_postfix(done=counts["done"], failed=counts["failed"],
                        remaining=len(calls) - counts["done"] - counts["failed"], refresh=False)
        if on_case is not None:
            on_case(p.cases[i], rec)

    stopped: str | None = None
    try:
        if calls:
            runner.run(calls, executor=executor, workers=workers, done=done)
    except interrupts.Interrupted as exc:
        stopped = exc.name
    finally:
        bar.close()
    write_results(p.out)
    recs = [read_case(path) for path in (case_path(p.out, t, k) for k in p.keys) if path.exists()]
    failed_now = sum(1 for r in recs if r["status"] == "failed")
    incomplete = sum(1 for r in recs if r["status"] == "done" and r["outputs"].get(t.complete) is False)
    return SweepResult(t.name, p.out, len(p.cases), len(p.done) + len(p.failed),
                       counts["done"] + counts["failed"], failed_now, time.perf_counter() - t0, errors,
                       stopped, incomplete)


def sweep(task: str | Task, grid: Mapping[str, Any] | Sequence[Mapping[str, Any]], *, executor: Any = None,
          workers: int | None = None, out: str | Path = "sweep", progress: bool = True,
          retry_failed: bool = False, problem: Any = None, settings: Sequence[str] = (),
          control: str | None = None, to: float | None = None, switch: bool = False,
          max_points: int | None = None, step: float | None = None) -> SweepResult:
    """Run ``task`` for every case of ``grid``, one result file per case in ``out``.

    task: a name of ``valrod.studies.tasks.TASKS`` ("critical", "twist", "slacken", "solve", "chart",
    "clamped") or a :class:`~valrod.studies.tasks.Task`; or "problem" with ``problem`` a problem
    file (its path, its TOML text or a RodProblem; ``settings`` KEY=VALUE applied first) and
    the grid's inputs its dotted keys (``{"rod.weight": [1, 2, 3]}``; see
    ``valrod.studies.tasks.problem_task``); with ``control=KEY, to=VALUE`` (and optionally
    ``switch``, ``max_points``, ``step``, as ``valrod path``) each case follows the path from its
    state to KEY = VALUE instead (its rows in DIR/branches/). grid: input -> value or list of values
    (their product), or a list of cases. executor: a ``concurrent.futures.Executor`` or a
    ``dask.distributed.Client``; without one, a pool of ``workers`` local processes (default:
    the number of cores; 1 runs the cases in this process). Cases with a file from an
    earlier run are skipped (failed ones too, unless ``retry_failed``). progress: a bar on
    stderr (done, failed, remaining) when it is a terminal. Returns a :class:`SweepResult`;
    ``valrod.sweep.load(out)`` gives the table. A stop signal ends the sweep early with
    ``interrupted`` set (the finished cases are kept; run it again to finish).
    """
    import os

    if executor is None and workers is None:
        workers = os.cpu_count() or 1
    given = {"control": control, "to": to, "switch": switch or None, "max_points": max_points, "step": step}
    path = {k: v for k, v in given.items() if v is not None}
    if problem is not None or task == "problem" or path:
        task = _problem_task(task, grid, problem, settings, path)
    return run(plan(task, grid, out, retry_failed), executor=executor, workers=workers, progress=progress)


def _problem_task(task: str | Task, grid: Mapping[str, Any] | Sequence[Mapping[str, Any]], problem: Any,
                  settings: Sequence[str], path: Mapping[str, Any]) -> Task:
    """The task of ``sweep("problem", grid, problem=FILE)``: its inputs are the grid's keys; with
    ``path`` (control=, to=, switch=, max_points=, step=), a path per case."""
    from valrod.studies.tasks import PROBLEM, problem_task

    if task != PROBLEM:
        raise ValueError(f"problem= (and control=, to=) are for the task 'problem', not "
                         f"{getattr(task, 'name', task)!r}")
    if problem is None:
        raise ValueError("the task 'problem' needs problem=FILE (a problem file, its text or a RodProblem)")
    cases = [grid] if isinstance(grid, Mapping) else list(grid)
    keys = list(dict.fromkeys(k for c in cases for k in c))
    return problem_task(problem, keys, settings=settings, **path)


class _Sweep:
    """``valrod.sweep(task, grid, ...)`` runs a sweep (``valrod.studies.sweeps.sweep``);
    ``valrod.sweep.load(DIR)`` reads its results (``valrod.studies.sweeps.load``)."""

    __doc__ = sweep.__doc__
    load = staticmethod(load)
    plan = staticmethod(plan)
    run = staticmethod(run)
    write_results = staticmethod(write_results)

    def __call__(self, task: str | Task, grid: Mapping[str, Any] | Sequence[Mapping[str, Any]], **kwargs: Any
                 ) -> SweepResult:
        return sweep(task, grid, **kwargs)

    def __repr__(self) -> str:
        return "<valrod.sweep: call it to run a sweep; valrod.sweep.load(DIR) reads one>"


#: the public entry point, ``valrod.sweep``
sweep_entry = _Sweep()
