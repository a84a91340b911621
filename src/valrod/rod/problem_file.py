"""Problem files: a rod problem written in TOML (examples/*.toml), read and validated.

Tables ``[rod]``, ``[start]``, ``[end]`` (and ``[[rod.sections]]`` for a rod of several pieces);
every key is checked, an unknown or a missing one is one error line naming it and the file.
Required: ``rod.length``; each end's ``type`` (clamp, sleeve, pin, free); a clamp's and a
sleeve's ``position`` and ``tangent``, a pin's ``position``. Everything else has the default of
``valrod.rod.model`` (a straight, isotropic, weightless rod of unit stiffnesses; a free end
unloaded). ``assign`` applies ``KEY=VALUE`` settings (dotted keys of ``RodProblem.values``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from valrod.rod.model import END_TYPES, Clamp, Free, Pin, Rod, RodProblem, Section, Sleeve, with_values

MAX_BYTES = 1 << 20

_ROD_KEYS = {"length", "bending", "torsion", "curvature", "weight", "weight_direction", "radius", "sections"}
_SECTION_KEYS = {"share", "bending", "torsion", "curvature"}
_END_KEYS = {
    "clamp": ({"position", "tangent"}, {"normal", "twist"}),
    "sleeve": ({"position", "tangent"}, {"normal", "twist"}),
    "pin": ({"position"}, set()),
    "free": (set(), {"force", "moment"}),
}


class ProblemFileError(ValueError):
    """A problem file that cannot be read or does not describe a problem (one line)."""


def read_problem(path: str | Path) -> RodProblem:
    """The problem a TOML file describes (ProblemFileError naming the file and the fault)."""
    p = Path(path)
    try:
        if p.is_dir():
            raise ProblemFileError(f"{p}: is a directory, not a problem file")
        raw = p.read_bytes()[: MAX_BYTES + 1]
    except OSError as exc:
        raise ProblemFileError(f"cannot read the problem file {p}: {exc.strerror or exc}") from None
    if len(raw) > MAX_BYTES:
        raise ProblemFileError(f"{p}: larger than {MAX_BYTES} bytes; not a problem file")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ProblemFileError(f"{p}: not valid TOML ({exc})") from None
    try:
        return problem_of(data)
    except (ValueError, TypeError) as exc:
        raise ProblemFileError(f"{p}: {exc}") from None


def problem_of(data: Mapping[str, Any]) -> RodProblem:
    """The problem of a parsed TOML document (ValueError naming the key at fault)."""
    _only(data, {"rod", "start", "end"}, "")
    for table in ("rod", "start", "end"):
        if table not in data:
            raise ValueError(f"missing the table [{table}]")
        if not isinstance(data[table], Mapping):
            raise ValueError(f"{table} must be a table ([{table}])")
    return RodProblem(_rod(data["rod"]), _end(data["start"], "start"), _end(data["end"], "end"))


def _only(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            known = ", ".join(sorted(allowed))
            raise ValueError(f"unknown key {where}{key} (known here: {known})")


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{key} must be finite, got {value}")
    return float(value)


def _vector(value: Any, n: int, key: str) -> tuple[float, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != n:
        raise ValueError(f"{key} must be a list of {n} numbers, got {value!r}")
    return tuple(_number(x, f"{key}[{i}]") for i, x in enumerate(value))


def _rod(t: Mapping[str, Any]) -> Rod:
    _only(t, _ROD_KEYS, "rod.")
    if "length" not in t:
        raise ValueError("missing rod.length")
    kw: dict[str, Any] = {"length": _number(t["length"], "rod.length")}
    for key, n in (("bending", 2), ("curvature", 3), ("weight_direction", 3)):
        if key in t:
            kw[key] = _vector(t[key], n, f"rod.{key}")
    for key in ("torsion", "weight", "radius"):
        if key in t:
            kw[key] = _number(t[key], f"rod.{key}")
    if "sections" in t:
        kw["sections"] = _sections(t["sections"])
    return Rod(**kw)


def _sections(value: Any) -> tuple[Section, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(s, Mapping) for s in value):
        raise ValueError("rod.sections must be an array of tables ([[rod.sections]])")
    out = []
    for i, s in enumerate(value):
        where = f"rod.sections[{i}]."
        _only(s, _SECTION_KEYS, where)
        if "share" not in s:
            raise ValueError(f"missing {where}share")
        kw: dict[str, Any] = {"share": _number(s["share"], where + "share")}
        if "bending" in s:
            kw["bending"] = _vector(s["bending"], 2, where + "bending")
        if "curvature" in s:
            kw["curvature"] = _vector(s["curvature"], 3, where + "curvature")
        if "torsion" in s:
            kw["torsion"] = _number(s["torsion"], where + "torsion")
        out.append(Section(**kw))
    return tuple(out)


def _end(t: Mapping[str, Any], which: str) -> Clamp | Pin | Free:
    if "type" not in t:
        raise ValueError(f"missing {which}.type (one of {', '.join(END_TYPES)})")
    kind = t["type"]
    if kind not in END_TYPES:
        raise ValueError(f"{which}.type must be one of {', '.join(END_TYPES)}, got {kind!r}")
    required, optional = _END_KEYS[kind]
    _only(t, required | optional | {"type"}, f"{which}.")
    for key in sorted(required):
        if key not in t:
            raise ValueError(f"missing {which}.{key} (a {kind} needs {', '.join(sorted(required))})")
    kw: dict[str, Any] = {}
    for key in required | optional:
        if key in t:
            name = f"{which}.{key}"
            kw[key] = _number(t[key], name) if key == "twist" else _vector(t[key], 3, name)
    cls = {"clamp": Clamp, "sleeve": Sleeve, "pin": Pin, "free": Free}[kind]
    return cls(**kw)


def assign(problem: RodProblem, settings: Sequence[str]) -> RodProblem:
    """The problem with ``KEY=VALUE`` settings applied (ValueError naming a bad one)."""
    from valrod.io.numbers import parse_angle

    changes: dict[str, float] = {}
    keys = problem.values()
    for item in settings:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: write KEY=VALUE, e.g. rod.weight=2.5")
        if key not in keys:
            raise ValueError(f"--set {key}: no such number in the problem; its keys are {', '.join(keys)}")
        if key in changes:
            raise ValueError(f"--set {key} is given twice: give each number once")
        try:
            changes[key] = parse_angle(text.strip())
        except ValueError:
            raise ValueError(f"--set {key}={text}: {text!r} is not a number") from None
    try:
        return with_values(problem, changes)
    except (ValueError, KeyError) as exc:
        raise ValueError(f"--set: {exc}") from None
