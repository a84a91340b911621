"""Public task functions: one study for one set of inputs, pure and picklable.

A task is a top-level function of plain keyword inputs (numbers) that returns a dict of
outputs named as its command's ``--json`` names them. The same functions run ``valrod
critical``, ``valrod reproduce`` and ``valrod sweep``, in this process, in a local process
pool or on a Dask cluster (``valrod.studies.runner``); they read no global state and write no
files. Path tasks also return their :class:`~valrod.paths.branch.Branch` under ``"branch"``
(a sweep writes it to ``DIR/branches/`` and keeps the file name).

``TASKS`` is the registry that ``valrod sweep TASK`` and ``valrod.sweep("TASK", ...)``
read: per task its function, its inputs (name, kind, default, help) and a check of the
inputs that runs before any work.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from valrod.studies.loading import critical_task  # the loading study's own: critical() runs it per st

REQUIRED: Any = object()  # default of an input that every case must give


@dataclass(frozen=True)
class Input:
    """One input of a task: its keyword (also the JSON key and CSV column), its kind
    ("real", "angle" in rad, "count" a whole number, "number" a real that the command line
    also takes as an angle, 4pi), default and help text."""

    name: str
    kind: str
    default: Any = REQUIRED
    help: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class Task:
    """A sweepable task: ``function(**inputs) -> dict of outputs``.

    ``check(inputs)`` raises ValueError (one line, naming the input) for a case that
    cannot run; ``outputs`` lists the output keys in the order of the results table
    (other keys the function returns follow them). ``identity`` (if not empty) enters every
    case key and the directory's claim: a task built around data (``problem_task``) has
    other cases, and another directory, when the data change. A finished case whose output
    ``complete`` is False is counted incomplete; ``incomplete`` says so after the count.
    """

    name: str
    function: Callable[..., dict[str, Any]]
    inputs: tuple[Input, ...]
    summary: str
    outputs: tuple[str, ...] = ()
    check: Callable[[Mapping[str, Any]], None] | None = None
    extra: tuple[str, ...] = field(default=())  # keyword-only arguments not swept (library use)
    identity: str = ""  # a hash of what the function holds beyond its inputs (a problem sweep's problem)
    complete: str = "complete"  # the output that is False for a result cut short (SweepResult.incomplete)
    incomplete: str = "did not complete (complete = False in results.csv; the reason or stop column says why)"

    def normalize(self, case: Mapping[str, Any]) -> dict[str, Any]:
        """The case with every input present (defaults filled), as float or int, checked."""
        known = {i.name for i in self.inputs}
        unknown = [k for k in case if k not in known]
        if unknown:
            raise ValueError(f"task {self.name} has no input {unknown[0]!r}; its inputs are "
                             f"{', '.join(sorted(known))}")
        out: dict[str, Any] = {}
        for inp in self.inputs:
            if inp.name in case:
                out[inp.name] = _number(self.name, inp, case[inp.name])
            elif inp.required:
                raise ValueError(f"task {self.name} needs {inp.name} in every case")
            elif inp.default is not None:  # an optional input not given stays out of the case
                out[inp.name] = inp.default
        if self.check is not None:
            self.check(out)
        return out


def _number(task: str, inp: Input, value: Any) -> float | int:
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{task}: {inp.name} must be a number, got {value!r}")
    if inp.kind == "count":
        f = float(value)
        if isinstance(value, numbers.Integral) or f.is_integer():
            return int(f) if abs(f) < 2**53 else int(str(value))
        raise ValueError(f"{task}: {inp.name} must be a whole number, got {value!r}")
    v = float(value)
    if math.isnan(v):
        raise ValueError(f"{task}: {inp.name} is NaN")
    return v


# ---------------------------------------------------------------------------- tasks
def _options(max_points: int, step: float, milestones: Sequence[float] = ()) -> Any:
    from valrod.paths.continuation import ContinuationOptions

    return ContinuationOptions(max_points=int(max_points), step=float(step),
                               milestones=tuple(float(m) for m in milestones))


_PATH_KEYS = ("study", "parameter", "complete", "points", "stop", "special_points",
              "stability_disagreements", "seconds")


def path_outputs(br: Any) -> dict[str, Any]:
    """The outputs of a path task: the sidecar keys of its ``--json`` that are not inputs
    or settings, and the branch itself under "branch"."""
    side = br.sidecar()
    return {**{k: side.get(k) for k in _PATH_KEYS}, "branch": br}


def twist_task(st: float, alpha: float = 1.0, *, max_points: int = 20_000, step: float = 0.05,
               radius: float | None = None, direction: str | int = "both", milestones: Sequence[float] = (),
               classify: bool = True, topology: bool = True, options: Any = None) -> dict[str, Any]:
    """The slackening-twist path at st (``valrod twist --st ST``): its sidecar keys (complete,
    points, stop, special_points, ...) and the branch.

    direction: "both" (the default, as the command), "paper" (the paper's one direction
    O-A-B-C-D) or +1 / -1. radius: a rod radius (``twist --radius``: the first contact and
    the penetrating rows). topology False: without the columns Tw, Wr, Lk and P.
    """
    from valrod.studies.loading import paper_direction, twist_path

    st, alpha = float(st), float(alpha)
    opts = options if options is not None else _options(max_points, step, milestones)
    if direction == "both":
        br = twist_path(st, alpha, options=opts, classify=classify, topology=topology, radius=radius)
    else:
        d = paper_direction(st) if direction == "paper" else int(direction)
        br = twist_path(st, alpha, both=False, direction=d, options=opts, classify=classify,
                        topology=topology, radius=radius)
    return path_outputs(br)


def slacken_task(phi: float, alpha: float = 1.0, *, st_start: float = 1.01, st_max: float = 10.0,
                 st_min: float = 1.001, max_force: float = 600.0, max_points: int = 20_000,
                 step: float = 0.05, radius: float | None = None, milestones: Sequence[float] = (),
                 classify: bool = True, topology: bool = True, options: Any = None) -> dict[str, Any]:
    """The twist-slackening path at phi (``valrod slacken --phi PHI``, with ``--radius``
    where given): sidecar keys and branch (topology False: without Tw, Wr, Lk and P)."""
    from valrod.studies.loading import slacken_path

    opts = options if options is not None else _options(max_points, step, milestones)
    br = slacken_path(float(phi), float(alpha), float(st_start), float(st_max), st_min=float(st_min),
                      max_force=float(max_force), options=opts, classify=classify, topology=topology,
                      radius=radius)
    return path_outputs(br)


def chart_task(alpha: float = 1.0, st_min: float = 1.2, st_max: float = 20.0) -> dict[str, Any]:
    """The critical curves Q_cr, Q_fold and phi_fold over [st_min, st_max] at alpha (``valrod
    chart --curves Q_cr,Q_fold,phi_fold --json`` with its default marks and seeds): keys
    ``curves``, ``codim2``, ``seeds``, ``seconds`` and ``complete`` (every curve reached the
    ends of its range or a physical end)."""
    from valrod.studies import chart as charts

    kinds = ("Q_cr", "Q_fold", "phi_fold")
    st_min, st_max, alpha = float(st_min), float(st_max), float(alpha)
    ch = charts.chart(st_min, st_max, alpha, at=charts.default_marks(st_min, st_max),
                      seed_at=charts.default_seeds(st_min, st_max), kinds=("Q_fold", "phi_fold"))
    out = ch.only(kinds).to_dict()
    out["complete"] = all(c.complete for c in ch.curves)
    return out


def clamped_task(st_max: float = 10.0, phi: float = 0.0, alpha: float = 1.0) -> dict[str, Any]:
    """The fixed-length clamped rod (``valrod clamped``): sidecar keys and branch."""
    from valrod.studies.clamped import clamped_rod_path

    return path_outputs(clamped_rod_path(float(st_max), float(phi), float(alpha)))


def solve_task(st: float, phi: float = 0.0, alpha: float = 1.0) -> dict[str, Any]:
    """One equilibrium at (st, phi) (``valrod solve --json``: Q, T, converged, stable, ...)."""
    from valrod.stability import summary
    from valrod.studies.equilibria import solve

    eq = solve(float(st), float(phi), float(alpha))
    return summary(eq)


# ---------------------------------------------------------------------------- checks
def _check_twist(c: Mapping[str, Any]) -> None:
    from valrod.equilibrium.solver import validate_inputs

    validate_inputs(c["st"], 0.0, c["alpha"])
    if c["st"] == 1.0:
        raise ValueError("st must be > 1 for a twist path: at st = 1 the rod is straight")
    _options(c["max_points"], c["step"])
    _check_radius(c)


def _check_radius(c: Mapping[str, Any]) -> None:
    if c.get("radius") is not None:
        from valrod.geometry.contact import check_radius

        check_radius(c["radius"])


def _check_slacken(c: Mapping[str, Any]) -> None:
    from valrod.equilibrium.solver import validate_inputs

    validate_inputs(c["st_start"], c["phi"], c["alpha"])
    if not 1.0 < c["st_min"] <= c["st_start"] < c["st_max"]:
        raise ValueError(f"need 1 < st_min <= st_start < st_max, got {c['st_min']:g}, "
                         f"{c['st_start']:g}, {c['st_max']:g}")
    validate_inputs(c["st_max"], c["phi"], c["alpha"])
    if not c["max_force"] > 0:
        raise ValueError(f"max_force must be > 0, got {c['max_force']:g}")
    _options(c["max_points"], c["step"])
    _check_radius(c)


def _check_solve(c: Mapping[str, Any]) -> None:
    from valrod.equilibrium.solver import validate_inputs

    validate_inputs(c["st"], c["phi"], c["alpha"])


def _check_chart(c: Mapping[str, Any]) -> None:
    from valrod.equilibrium.solver import validate_inputs

    for name in ("st_min", "st_max"):
        validate_inputs(c[name], 0.0, c["alpha"])
        if c[name] == 1.0:
            raise ValueError(f"{name} must be > 1: at st = 1 the rod is straight")
    if not c["st_min"] < c["st_max"]:
        raise ValueError(f"st_min {c['st_min']:g} must be below st_max {c['st_max']:g}")


def _check_clamped(c: Mapping[str, Any]) -> None:
    from valrod.equilibrium.solver import validate_inputs

    validate_inputs(1.01, c["phi"], c["alpha"])
    if not c["st_max"] > 1.01:
        raise ValueError(f"st_max must be > 1.01 (the path starts at st = 1.01, nearly straight), "
                         f"got {c['st_max']:g}")


_ST = "Arc-length ratio st = s_t/L (dimensionless, > 1)."
_ALPHA = "Stiffness ratio alpha = EI/GJ (dimensionless, > 0)."
_PHI = "Twist angle in rad; multiples of pi may be written 2pi, pi/2."
_MAX_POINTS = "Point budget of each path (a count)."
_STEP = "First continuation step (pseudo-arclength, dimensionless)."
_RADIUS = Input("radius", "real", None, "Rod radius r, in units of the span L (0 < r < 0.5): where the "
                                       "rod first touches itself along the path.")
_CRITICAL_OUT = ("Q_cr", "phi_at_Q_cr", "T_at_Q_cr", "Q_cr_status", "T_max", "phi_at_T_max",
                 "phi_folds", "points", "complete", "reason", "note", "seconds")
_PATH_OUT = tuple(k for k in _PATH_KEYS) + ("branch",)

TASKS: dict[str, Task] = {
    "critical": Task("critical", critical_task, (
        Input("st", "real", help=_ST), Input("alpha", "real", 1.0, _ALPHA),
        Input("max_points", "count", 20_000, _MAX_POINTS), Input("step", "real", 0.05, _STEP),
        Input("radius", "real", None, "Rod radius r, in units of the span L (0 < r < 0.5): where the "
                                      "rod first touches itself, and which critical values come before.")),
        "Q_cr, T_max and the phi-folds of the twist path (valrod critical)", _CRITICAL_OUT, _check_twist,
        extra=("options",)),
    "twist": Task("twist", twist_task, (
        Input("st", "real", help=_ST), Input("alpha", "real", 1.0, _ALPHA),
        Input("max_points", "count", 20_000, _MAX_POINTS), Input("step", "real", 0.05, _STEP), _RADIUS),
        "the slackening-twist path, both directions (valrod twist)", _PATH_OUT, _check_twist,
        extra=("direction", "milestones", "classify", "topology", "options")),
    "slacken": Task("slacken", slacken_task, (
        Input("phi", "angle", help=_PHI), Input("alpha", "real", 1.0, _ALPHA),
        Input("st_start", "real", 1.01, "Nearly straight st at which the rod is twisted to phi first."),
        Input("st_max", "real", 10.0, "Largest st: the path stops there."),
        Input("st_min", "real", 1.001, "Stop below this st on the upper branch after a fold."),
        Input("max_force", "real", 600.0, "Stop when |F| exceeds this (EI/L^2)."),
        Input("max_points", "count", 20_000, _MAX_POINTS), Input("step", "real", 0.05, _STEP), _RADIUS),
        "the twist-slackening path (valrod slacken)", _PATH_OUT, _check_slacken,
        extra=("milestones", "classify", "topology", "options")),
    "solve": Task("solve", solve_task, (
        Input("st", "real", help="Arc-length ratio st = s_t/L (dimensionless, >= 1)."),
        Input("phi", "angle", 0.0, _PHI), Input("alpha", "real", 1.0, _ALPHA)),
        "one equilibrium at (st, phi) (valrod solve)",
        ("Q", "T", "converged", "status", "stable", "residual", "unfolding", "iterations", "segments"),
        _check_solve),
    "clamped": Task("clamped", clamped_task, (
        Input("st_max", "real", 10.0, "Largest rod length over span st = l/L."),
        Input("phi", "angle", 0.0, _PHI), Input("alpha", "real", 1.0, _ALPHA)),
        "the fixed-length clamped rod (valrod clamped)", _PATH_OUT, _check_clamped),
    "chart": Task("chart", chart_task, (
        Input("alpha", "real", 1.0, _ALPHA),
        Input("st_min", "real", 1.2, "Smallest st of the curves (> 1)."),
        Input("st_max", "real", 20.0, "Largest st of the curves.")),
        "the critical curves Q_cr, Q_fold and phi_fold over st (valrod chart)",
        ("complete", "curves", "codim2", "seeds", "seconds"), _check_chart),
}

#: the tasks ``valrod sweep`` offers on the command line (clamped runs from Python and reproduce)
CLI_TASKS = ("critical", "twist", "slacken", "solve", "chart")


def get(name: str) -> Task:
    """The registered task of that name; ValueError naming the known ones."""
    if name == PROBLEM:
        raise ValueError("task 'problem' sweeps the numbers of a problem file: give the file, as in "
                         "valrod.sweep('problem', grid, problem=FILE), or a Task of problem_task(FILE, keys)")
    try:
        return TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown task {name!r}; choose from {', '.join(TASKS)}") from None


# ---------------------------------------------------------------------------- problem files
PROBLEM = "problem"  # the task that sweeps any numbers of a problem file (``problem_task``)
PROBLEM_OUTPUTS = ("converged", "residual", "stable", "stability")  # then the state's outputs, flattened
PROBLEM_PATH_OUTPUTS = ("complete", "stop", "points", "first_branch", "first_fold", "first_contact",
                        "special_points", "stable_at_start", "branch")  # a path sweep's (control=)
PATH_MAX_POINTS, PATH_STEP = 2000, 0.1  # as valrod path: points at most, largest step (scaled arclength)


def problem_task(problem: Any, keys: Sequence[str], *, settings: Sequence[str] = (),
                 source: str | None = None, control: str | None = None, to: float | None = None,
                 switch: bool = False, max_points: int = PATH_MAX_POINTS, step: float = PATH_STEP) -> Task:
    """The task that solves a rod problem at each case's values of ``keys`` (dotted keys of
    ``RodProblem.values``: "rod.weight", "end.force[1]").

    problem: a :class:`~valrod.rod.model.RodProblem`, a problem file's path, or its TOML text
    (several lines); ``settings`` (``KEY=VALUE``, as ``--set``) are applied first. Each case
    gives ``converged``, ``residual``, ``stable`` (True, False, None: not assessed),
    ``stability`` (the reason) and, when converged, every output of the state flattened
    (``end.position[0]``, ..., ``energy``) and its shape (Tw, Wr, Lk, thickness, ...:
    ``rod_study.shape_facts``). The task's ``identity`` hashes the problem (its
    end types and every value) and the keys: a changed file has new case keys. ValueError
    (one line naming the problem) for a file that does not parse, an unknown key, a bad
    setting; each case is checked before any runs (``Task.normalize``).

    control (with ``to``): each case follows the path from its state to ``control = to``
    instead (``rod_study.follow`` with ``switch``, ``max_points`` and ``step``, as ``valrod
    path``; ``problem_path_case``): the control is a key of the problem, not one of ``keys``
    and not rod.radius (ValueError otherwise), and the path's settings enter the identity.
    """
    import hashlib
    import json
    from functools import partial

    from valrod.rod.problem_file import assign

    base, label = _problem_of(problem, source)
    try:
        base = assign(base, tuple(settings))
    except ValueError as exc:
        raise ValueError(f"{label}: {exc}") from None
    values = base.values()
    names = list(dict.fromkeys(keys))
    if not names:
        raise ValueError(f"{label}: no key to vary; its keys are {', '.join(values)}")
    for key in names:
        if key not in values:
            raise ValueError(f"{label}: no number {key!r} in the problem; its keys are {', '.join(values)}")
    what: dict[str, Any] = {"start": base.start.kind, "end": base.end.kind, "values": values,
                            "vary": sorted(names)}
    path = None if control is None and to is None else _path_settings(label, values, names, control, to,
                                                                       switch, max_points, step)
    if path is not None:
        what["path"] = path
    digest = hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:20]
    inputs = tuple(Input(k, "number", help=f"The number {k} of the problem.") for k in names)
    check = partial(_check_problem, base, label)
    if path is None:
        return Task(PROBLEM, partial(problem_case, base), inputs, f"the problem {label} ({digest[:8]})",
                    PROBLEM_OUTPUTS, check, identity=digest, complete="converged",
                    incomplete="did not converge (converged = False in results.csv)")
    about = f"the path of the problem {label} in {path['control']} to {path['to']:.10g} ({digest[:8]})"
    return Task(PROBLEM, partial(problem_path_case, base, **path), inputs, about, PROBLEM_PATH_OUTPUTS,
                check, identity=digest)


def _path_settings(label: str, values: Mapping[str, float], names: Sequence[str], control: str | None,
                   to: float | None, switch: bool, max_points: int, step: float) -> dict[str, Any]:
    """The path options of a problem sweep, checked (ValueError, one line naming the problem)."""
    if control is None or to is None:
        raise ValueError(f"{label}: a path sweep needs both control (the key continued) and to (its "
                         "final value)")
    if control not in values:
        raise ValueError(f"{label}: control {control}: no such number in the problem; its keys are "
                         f"{', '.join(values)}")
    if control in names:
        raise ValueError(f"{label}: control {control} is also a varied key: a case's path moves its control "
                         "from the file's value (or --set's); continue a number that is not varied")
    if control == "rod.radius":
        raise ValueError(f"{label}: control rod.radius: the radius does not change the equilibrium (it "
                         "says only where the rod touches itself); continue another number")
    target, stride = float(to), float(step)
    if not math.isfinite(target):
        raise ValueError(f"{label}: to must be a finite number, got {to!r}")
    if not (math.isfinite(stride) and stride > 0):
        raise ValueError(f"{label}: step must be a positive number, got {step!r}")
    if isinstance(max_points, bool) or int(max_points) != max_points or max_points < 2:
        raise ValueError(f"{label}: max_points must be a whole number >= 2, got {max_points!r}")
    return {"control": control, "to": target, "switch": bool(switch), "max_points": int(max_points),
            "step": stride}


def _problem_of(problem: Any, source: str | None) -> tuple[Any, str]:
    """(the RodProblem, the label that names it in messages) of a problem, path or TOML text."""
    from pathlib import Path

    from valrod.rod.model import RodProblem
    from valrod.rod.problem_file import ProblemFileError, problem_of, read_problem

    if isinstance(problem, RodProblem):
        return problem, source or "the problem"
    if isinstance(problem, str) and "\n" in problem:
        import tomllib

        label = source or "the problem text"
        try:
            return problem_of(tomllib.loads(problem)), label
        except (tomllib.TOMLDecodeError, ValueError, TypeError) as exc:
            raise ValueError(f"{label}: {exc}") from None
    if not isinstance(problem, str | Path):
        raise ValueError(f"a problem sweep needs a problem file, its text or a RodProblem, got {problem!r}")
    try:
        return read_problem(problem), source or str(problem)
    except ProblemFileError as exc:
        raise ValueError(str(exc)) from None


def _check_problem(problem: Any, label: str, case: Mapping[str, Any]) -> None:
    from valrod.rod.model import with_values

    try:
        with_values(problem, case)
    except (ValueError, KeyError) as exc:
        at = ", ".join(f"{k} = {v:g}" for k, v in case.items())
        raise ValueError(f"{label}: at {at}: {exc}") from None


def problem_case(problem: Any, **values: float) -> dict[str, Any]:
    """One case of a problem sweep: the problem solved at the values (``rod_study.solve``), its
    stability, and its outputs flattened (``problem_task``)."""
    from valrod.rod.model import with_values
    from valrod.studies.rod_study import shape_facts, solve

    state, stab = solve(with_values(problem, values))
    out: dict[str, Any] = {"converged": bool(state.converged), "residual": float(state.residual),
                           "stable": stab.stable, "stability": stab.reason}
    if state.converged:
        out.update(flat_outputs(state.outputs()))
        out.update(flat_outputs(shape_facts(state)))
    return out


def problem_path_case(problem: Any, *, control: str, to: float, switch: bool, max_points: int, step: float,
                      **values: float) -> dict[str, Any]:
    """One case of a path sweep: the path from the problem's state at the values to ``control =
    to`` (``rod_study.follow``), summed up (``path_summary``), its rows as ``valrod path --out``
    writes them under "branch" (``rod_rows.PathRows``). ValueError from a taut straight rod."""
    from valrod.rod.model import with_values
    from valrod.studies.rod_rows import PathRows, path_csv, path_dict
    from valrod.studies.rod_study import follow

    result = follow(with_values(problem, values), control, to, switch=switch, max_points=max_points,
                    step=step)
    doc = path_dict(result, "", to)
    return {**path_summary(doc), "branch": PathRows(path_csv(doc))}


def path_summary(doc: Mapping[str, Any]) -> dict[str, Any]:
    """A path (``rod_rows.path_dict``) in a row: complete, stop (its message), points, the
    control's value at the first branch point, fold and contact (None if none), the special
    points in path order as "kind=value" separated by spaces, and whether its first row is stable."""
    key, rows = doc["control"], doc["rows"]
    special = [(r["kind"], float(r["parameters"][key])) for r in doc["special_points"]]
    first = {kind: next((v for k, v in special if k == kind), None) for kind in ("branch", "fold", "contact")}
    return {"complete": bool(doc["complete"] and rows), "stop": doc["stop"]["message"], "points": len(rows),
            "first_branch": first["branch"], "first_fold": first["fold"], "first_contact": first["contact"],
            "special_points": " ".join(f"{k}={v!r}" for k, v in special),
            "stable_at_start": rows[0]["stable"] if rows else None}


def flat_outputs(outputs: Mapping[str, Any]) -> dict[str, Any]:
    """Outputs by key, each vector component its own key (``end.position[0]``), a mapping's
    entries ``key.name``; numbers as float (whole numbers as int), booleans as bool."""
    out: dict[str, Any] = {}
    for key, value in outputs.items():
        _flatten(str(key), value, out)
    return out


def _flatten(name: str, value: Any, out: dict[str, Any]) -> None:
    import numbers

    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{name}.{k}", v, out)
    elif isinstance(value, list | tuple) or getattr(value, "ndim", 0) >= 1:
        for i, v in enumerate(value):
            _flatten(f"{name}[{i}]", v, out)
    elif isinstance(value, bool) or type(value).__name__ == "bool_":
        out[name] = bool(value)
    elif isinstance(value, numbers.Integral):
        out[name] = int(value)
    elif isinstance(value, numbers.Real):
        out[name] = float(value)
    else:
        out[name] = value
