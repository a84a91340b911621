"""A computed path as a column store plus its special points, and its files.

One row per computed point (special points are rows too, located on the path); columns
are numpy arrays. The shooting unknowns of every row are kept, so any point can be
re-solved and its shape drawn (``Branch.equilibrium(i)``). Files: ``PATH.csv`` (one row
per point) and a ``PATH.json`` sidecar (inputs, settings, special points, stop reason).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from . import __version__
from .files import SIDECAR_SUFFIX, csv_lines, is_number, read_json, show, sidecar_of, write_files
from .output import to_json

COLUMNS = ("step", "arclength", "phi", "st", "Q", "T", "iterations", "step_size", "stable",
           "stable_fold_rule", "special", "segments")

# Written right after COLUMNS; files from before they existed load with them blank.
# stability_status: why a row is stable, unstable or unknown ("stable", "unstable",
# "marginal", "undecided", "not classified", or "failed: <reason>").
OPTIONAL_COLUMNS = ("stability_status",)
TEXT_COLUMNS = ("special", "stability_status")


@dataclass
class SpecialPoint:
    """A special point of a path; ``index`` is its row in the branch.

    kind: fold (of the continued parameter), branch_point, Q_max, Q_min, T_max, T_min,
    planar, endpoint. status: "converged" if located to tolerance, "bracketed" if only
    enclosed between two rows. bracket: the path arclengths that enclose it.
    """

    kind: str
    index: int
    st: float
    phi: float
    Q: float
    T: float
    stable: bool | None
    status: str
    arclength: float
    bracket: tuple[float, float] | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": self.kind, "index": self.index, "st": self.st, "phi": self.phi, "Q": self.Q,
            "T": self.T, "stable": self.stable, "status": self.status, "arclength": self.arclength,
            "bracket": list(self.bracket) if self.bracket is not None else None,
        }
        d.update(self.info)
        return d


@dataclass
class Branch:
    """Columns of a path (see COLUMNS), the unknowns per row, and the special points."""

    parameter: str
    alpha: float
    columns: dict[str, np.ndarray]
    unknowns: list[np.ndarray]
    special_points: list[SpecialPoint]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.columns["phi"].size)

    def __repr__(self) -> str:
        from collections import Counter

        kinds = Counter(p.kind for p in self.special_points)
        specials = ", ".join(f"{k} x{n}" if n > 1 else k for k, n in kinds.items())
        study = self.meta.get("study", "path")
        return (f"Branch({study}, parameter={self.parameter!r}, alpha={self.alpha:g}, {len(self)} points, "
                f"special points: {specials or 'none'})")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def stable(self) -> np.ndarray:
        """Per row: 1.0 stable, 0.0 unstable, nan unknown (``stability_status`` says why)."""
        return self.columns["stable"]

    @property
    def stability_status(self) -> np.ndarray:
        """Per row: the outcome of the stability test in words (blank if not recorded)."""
        if "stability_status" not in self.columns:
            return np.full(len(self), "", dtype=object)
        return self.columns["stability_status"]

    def specials(self, kind: str) -> list[SpecialPoint]:
        return [p for p in self.special_points if p.kind == kind]

    def equilibrium(self, i: int) -> Any:
        """Re-solve row i (from its stored unknowns) and return the Equilibrium.

        ValueError for a row index out of range or a row whose st, phi or segment count is
        not usable; a row with non-finite unknowns gives a failed Equilibrium (BAD_GUESS).
        """
        from .solver import Equilibrium, SolverOptions, Status, solve

        n = len(self)
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise ValueError(f"row must be an integer in [{-n}, {n}), got {i!r}")
        i = int(i) % n
        for name in ("st", "phi", "segments"):
            v = float(self.columns[name][i])
            if not math.isfinite(v):
                raise ValueError(f"row {i} of the branch has a non-finite {name} ({v!r}): it cannot "
                                 "be re-solved")
        seg_f = float(self.columns["segments"][i])
        if seg_f != int(seg_f) or not 1 <= seg_f <= 256:
            raise ValueError(f"row {i} of the branch has segments = {seg_f!r}, not an integer in "
                             "[1, 256]")
        seg = int(seg_f)
        # non-finite unknowns are caught by solve: a failed Equilibrium that says so
        guess = Equilibrium(
            st=float(self.columns["st"][i]), phi=float(self.columns["phi"][i]), alpha=self.alpha,
            Q=float(self.columns["Q"][i]), T=float(self.columns["T"][i]), status=Status.CONVERGED,
            message="stored", residual=0.0, unfolding=0.0, iterations=0, segments=seg,
            unknowns=self.unknowns[i].copy(),
        )
        return solve(guess.st, guess.phi, self.alpha, guess=guess,
                     options=SolverOptions(segments=seg))

    # ------------------------------------------------------------------ files
    def to_csv(self, path: str | Path) -> tuple[Path, Path]:
        """Write PATH.csv and the PATH.json sidecar; returns both paths.

        Both files are staged complete and fsync'ed before either replaces an earlier
        file, the sidecar last (valrod.files.write_files): a failure (disk full, ...)
        raises WriteError naming the file and leaves the earlier pair byte-identical.
        """
        path = Path(path)
        width = max((u.size for u in self.unknowns), default=0)
        fixed = (*COLUMNS, *OPTIONAL_COLUMNS)
        names = [*fixed, *(c for c in self.columns if c not in fixed)]
        side_text = to_json(self.sidecar())

        def write_rows(fh: IO[str]) -> None:
            w = csv.writer(fh)
            w.writerow([*names, *(f"u{k}" for k in range(width))])
            for i in range(len(self)):
                row = [_cell(self.columns[c][i]) if c in self.columns else "" for c in names]
                u = self.unknowns[i]
                row += [repr(float(v)) for v in u] + [""] * (width - u.size)
                w.writerow(row)

        side = sidecar_of(path)
        write_files([(path, write_rows), (side, lambda fh: fh.write(side_text))])
        return path, side

    def sidecar(self) -> dict[str, Any]:
        """Inputs, settings, stop reason and special points, as written next to the CSV."""
        # a branch built by hand (not by a study) is written as study "custom" with no inputs
        return {"study": "custom", "inputs": {}, **self.meta, "parameter": self.parameter,
                "alpha": self.alpha, "points": len(self),
                "special_points": [p.to_dict() for p in self.special_points]}

    @classmethod
    def read_csv(cls, path: str | Path) -> Branch:
        """Read a branch written by to_csv (the sidecar must be next to it).

        The pair is checked as a whole (see _read_sidecar, _read_rows, _check_pair); any
        problem is a ValueError of one line naming the file, the line and the problem.
        """
        path = Path(path)
        side = sidecar_of(path)
        if path.suffix.lower() == SIDECAR_SUFFIX:
            raise ValueError(f"{path} is a sidecar; give the branch CSV beside it "
                             f"({path.with_suffix('.csv').name})")
        if path.is_dir():
            raise ValueError(f"{path} is a directory, not a branch CSV")
        if not path.exists() and not side.exists():
            raise ValueError(f"cannot read branch {path}: no such file")
        if not side.exists():
            raise ValueError(f"{path}: its sidecar {side} is missing (a branch is written as "
                             f"PATH.csv with PATH.json beside it)")
        if not path.exists():
            raise ValueError(f"{path} is missing (its sidecar {side} is there)")
        meta = _read_sidecar(side)
        cols, unknowns = _read_rows(path, side, meta["points"])
        specials = _check_pair(path, side, meta, cols, unknowns)
        extra = {k: v for k, v in meta.items() if k not in ("parameter", "alpha", "points", "special_points")}
        return cls(parameter=meta["parameter"], alpha=float(meta["alpha"]), columns=cols,
                   unknowns=unknowns, special_points=specials, meta=extra)


_SP_KEYS = {"kind", "index", "st", "phi", "Q", "T", "stable", "status", "arclength", "bracket"}


def _f(v: Any) -> float:
    return math.nan if v is None else float(v)


def _cell(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, (float, np.floating)):
        return "" if math.isnan(v) else repr(float(v))
    return str(v)


def _parse(v: str) -> float:
    return math.nan if v == "" else float(v)


# ------------------------------------------------------------------ reading, checked
_FINITE = ("step", "arclength", "phi", "st", "Q", "T", "iterations", "step_size", "segments")
_FLAGS = ("stable", "stable_fold_rule")  # 1, 0 or empty (unknown)
_KINDS = {"fold", "branch_point", "Q_max", "Q_min", "T_max", "T_min", "planar", "endpoint"}
_STUDY_PARAMETER = {"twist": "phi", "slacken": "st", "clamped_rod": "st"}
MAX_SEGMENTS = 256


def unknowns_for(segments: int) -> int:
    """Shooting unknowns of a row with this many segments: 6 + 13 (segments - 1)."""
    return 6 + 13 * (segments - 1)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _major(version: str) -> int:
    head = version.split(".")[0]
    if not head.isdigit():
        raise ValueError(version)
    return int(head)


def _read_sidecar(side: Path) -> dict[str, Any]:
    """The sidecar as a dict with the required keys and types, or ValueError."""
    meta = read_json(side)
    bad = f"{side}: not a valrod branch sidecar:"
    if not isinstance(meta, dict):
        raise ValueError(f"{bad} a JSON object is expected, found {type(meta).__name__}")
    for key in ("parameter", "alpha", "points", "special_points"):
        if key not in meta:
            raise ValueError(f"{bad} key {key!r} is missing")
    if meta["parameter"] not in ("phi", "st"):
        raise ValueError(f"{side}: parameter must be 'phi' or 'st', not {show(meta['parameter'])}")
    a = meta["alpha"]
    if not (_is_num(a) and math.isfinite(a) and a > 0):
        raise ValueError(f"{side}: alpha must be a positive number, not {show(a)}")
    n = meta["points"]
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
        raise ValueError(f"{side}: points must be a whole number >= 0, not {show(n)}")
    if not isinstance(meta["special_points"], list):
        raise ValueError(f"{side}: special_points must be a list, not {show(meta['special_points'])}")
    for key, typ in (("study", str), ("valrod_version", str), ("inputs", dict), ("complete", bool),
                     ("stop", list)):
        if key in meta and not isinstance(meta[key], typ):
            raise ValueError(f"{side}: {key} must be a {typ.__name__}, not {show(meta[key])}")
    if "valrod_version" in meta:
        try:
            theirs = _major(meta["valrod_version"])
        except ValueError:
            raise ValueError(f"{side}: valrod_version {show(meta['valrod_version'])} is not a "
                             "version number") from None
        if theirs > _major(__version__):
            raise ValueError(f"{side}: written by valrod {meta['valrod_version']}, a newer major version "
                             f"than this valrod {__version__}; upgrade valrod to read it")
    for key in ("study", "inputs"):
        if key not in meta:
            raise ValueError(f"{side}: has no {key!r} (every valrod branch sidecar names its study "
                             "and inputs)")
    study = meta.get("study")
    if study in _STUDY_PARAMETER and meta["parameter"] != _STUDY_PARAMETER[study]:
        raise ValueError(f"{side}: a {study} path is continued in {_STUDY_PARAMETER[study]}, "
                         f"not {meta['parameter']}")
    inputs = meta.get("inputs", {})
    if "alpha" in inputs and inputs["alpha"] != a:
        raise ValueError(f"{side}: alpha = {show(a)} but inputs.alpha = {show(inputs['alpha'])}")
    for k, sp in enumerate(meta["special_points"]):
        _check_special(side, k, sp, n)
    return meta


def _check_special(side: Path, k: int, sp: Any, points: int) -> None:
    where = f"{side}: special point {k}"
    if not isinstance(sp, dict):
        raise ValueError(f"{where} must be an object, not {show(sp)}")
    for key in ("kind", "index", "status"):
        if key not in sp:
            raise ValueError(f"{where} has no {key!r}")
    if sp["kind"] not in _KINDS:
        raise ValueError(f"{where}: unknown kind {show(sp['kind'])}")
    where += f" ({sp['kind']})"
    i = sp["index"]
    if not (isinstance(i, int) and not isinstance(i, bool)):
        raise ValueError(f"{where}: index must be a whole number, not {show(i)}")
    if not 0 <= i < points:
        raise ValueError(f"{where}: index {i} is out of range 0..{points - 1} (points = {points})")
    for key in ("st", "phi", "Q", "T", "arclength"):
        v = sp.get(key)
        if v is not None and not _is_num(v):
            raise ValueError(f"{where}: {key} must be a number or null, not {show(v)}")
    if sp.get("stable") not in (True, False, None):
        raise ValueError(f"{where}: stable must be true, false or null, not {show(sp.get('stable'))}")
    if sp["status"] not in ("converged", "bracketed"):
        raise ValueError(f"{where}: status must be 'converged' or 'bracketed', not {show(sp['status'])}")
    b = sp.get("bracket")
    if b is not None and not (isinstance(b, list) and len(b) == 2 and all(_is_num(x) for x in b)):
        raise ValueError(f"{where}: bracket must be null or two numbers, not {show(b)}")


def _read_rows(path: Path, side: Path, points: int) -> tuple[dict[str, np.ndarray], list[np.ndarray]]:
    """Columns and unknowns of the CSV, streamed row by row, each row checked."""
    from array import array

    try:
        fh = path.open(encoding="utf-8", newline="")
    except OSError as exc:
        raise ValueError(f"cannot read branch {path}: {exc.strerror}") from None
    with fh:
        reader = csv.reader(csv_lines(fh, path))
        try:
            try:
                header = next(reader)
            except StopIteration:
                raise ValueError(f"{path} line 1: empty file, not a valrod branch file") from None
            names, width = _check_header(path, header)
            store = {c: array("d") for c in names if c not in TEXT_COLUMNS}
            texts: dict[str, list[str]] = {c: [] for c in names if c in TEXT_COLUMNS}
            unknowns: list[np.ndarray] = []
            for fields in reader:
                line = reader.line_num
                if len(unknowns) == points:
                    raise ValueError(f"{path} line {line}: more rows than the {points} points of {side.name}")
                if len(fields) != len(header):
                    raise ValueError(f"{path} line {line}: {len(fields)} fields, the header has "
                                     f"{len(header)}")
                row = _parse_row(path, line, names, fields)
                for c, v in row.items():
                    store[c].append(v)
                for c, values in texts.items():
                    values.append(fields[names.index(c)])
                unknowns.append(_parse_unknowns(path, line, fields[len(names):], int(row["segments"]), width))
        except csv.Error as exc:
            raise ValueError(f"{path} line {reader.line_num}: {exc}") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not UTF-8 text, not a valrod branch file") from None
    if len(unknowns) < points:
        raise ValueError(f"{path} line {reader.line_num + 1}: the file ends after {len(unknowns)} rows, "
                         f"{side.name} says points = {points} (cut short?)")
    cols: dict[str, np.ndarray] = {}
    for c in names:
        cols[c] = np.array(texts[c], dtype=object) if c in texts else np.frombuffer(store.pop(c), float)
    for c in OPTIONAL_COLUMNS:
        if c not in cols:  # files from before the column existed
            cols[c] = np.full(len(unknowns), "", dtype=object)
    return cols, unknowns


def _check_header(path: Path, header: list[str]) -> tuple[list[str], int]:
    if tuple(header[: len(COLUMNS)]) != COLUMNS:
        raise ValueError(f"{path} line 1: not a valrod branch file (header must start with "
                         f"{','.join(COLUMNS)})")
    first_u = next((j for j, c in enumerate(header) if c == "u0"), len(header))
    names = header[:first_u]
    if len(set(names)) != len(names):
        dup = next(c for c in names if names.count(c) > 1)
        raise ValueError(f"{path} line 1: column {show(dup)} appears twice")
    for c in names:
        if not c or (c[:1] == "u" and c[1:].isdigit()):
            raise ValueError(f"{path} line 1: column {show(c)} is out of place")
    width = len(header) - first_u
    for k, c in enumerate(header[first_u:]):
        if c != f"u{k}":
            raise ValueError(f"{path} line 1: column {first_u + k + 1} is {show(c)}, expected u{k}")
    return names, width


def _parse_row(path: Path, line: int, names: list[str], fields: list[str]) -> dict[str, float]:
    row: dict[str, float] = {}
    for c, v in zip(names, fields):
        if c in TEXT_COLUMNS:
            if c == "special" and v and v not in _KINDS:
                raise ValueError(f"{path} line {line}: special is {show(v)}, not a kind of special point")
            continue
        try:
            x = math.nan if v == "" else float(v)
        except ValueError:
            raise ValueError(f"{path} line {line}: {c} = {show(v)} is not a number") from None
        if c in _FINITE and not math.isfinite(x):
            raise ValueError(f"{path} line {line}: {c} = {show(v)} must be a finite number")
        if c in _FLAGS and not (math.isnan(x) or x in (0.0, 1.0)):
            raise ValueError(f"{path} line {line}: {c} = {show(v)} must be 1, 0 or empty")
        row[c] = x
    seg = row["segments"]
    if seg != int(seg) or not 1 <= seg <= MAX_SEGMENTS:
        raise ValueError(f"{path} line {line}: segments = {show(fields[names.index('segments')])} "
                         f"must be a whole number in 1..{MAX_SEGMENTS}")
    if row["iterations"] != int(row["iterations"]) or row["iterations"] < 0:
        raise ValueError(f"{path} line {line}: iterations must be a whole number >= 0")
    return row


def _parse_unknowns(path: Path, line: int, fields: list[str], segments: int, width: int) -> np.ndarray:
    n = unknowns_for(segments)
    if n > width:
        raise ValueError(f"{path} line {line}: {segments} segments need {n} unknowns, the header has "
                         f"u0..u{width - 1}")
    if any(fields[n:]):
        raise ValueError(f"{path} line {line}: more than the {n} unknowns of {segments} segments")
    try:
        u = np.array([float(v) for v in fields[:n]], dtype=float)
    except ValueError:
        k = next(k for k, v in enumerate(fields[:n]) if not is_number(v))
        what = "missing" if fields[k] == "" else f"{show(fields[k])} is not a number"
        raise ValueError(f"{path} line {line}: unknown u{k} {what} ({segments} segments need {n})") from None
    if not np.isfinite(u).all():
        k = int(np.flatnonzero(~np.isfinite(u))[0])
        raise ValueError(f"{path} line {line}: unknown u{k} = {fields[k]} must be finite")
    return u


def _same(a: Any, b: float) -> bool:
    if a is None:
        return math.isnan(b)
    return bool(a == b or abs(a - b) <= 1e-9 * max(1.0, abs(b)))


def _check_pair(path: Path, side: Path, meta: dict[str, Any], cols: dict[str, np.ndarray],
                unknowns: list[np.ndarray]) -> list[SpecialPoint]:
    """CSV and sidecar describe the same path; returns the special points."""
    step = cols["step"]
    if step.size > 1:
        bad = np.flatnonzero((np.diff(step) != 1.0) | (step[1:] != np.round(step[1:])))
        if bad.size or step[0] != round(step[0]):
            i = int(bad[0]) + 1 if bad.size else 0
            raise ValueError(f"{path} line {i + 2}: step = {float(step[i])!r}; the rows of a path are "
                             "numbered by consecutive whole steps (rows reordered, lost or added?)")
    for i, u in enumerate(unknowns):
        # Q = M1(0) and T = F1(0) are columns and also unknowns of the row: written alike
        if u.size >= 6 and not (_same(float(u[3]), float(cols["Q"][i]))
                                and _same(float(u[0]), float(cols["T"][i]))):
            raise ValueError(f"{path} line {i + 2}: Q = {float(cols['Q'][i])!r}, T = {float(cols['T'][i])!r} "
                             f"do not match the row's unknowns u3 = {float(u[3])!r}, u0 = {float(u[0])!r}")
    fixed = "st" if meta["parameter"] == "phi" else "phi"
    col = cols[fixed]
    if col.size:
        off = np.flatnonzero(col != col[0])
        if off.size:
            i = int(off[0])
            raise ValueError(f"{path} line {i + 2}: {fixed} = {float(col[i])!r} differs from {fixed} = "
                             f"{float(col[0])!r} "
                             f"of line 2; a path in {meta['parameter']} ({side.name}) keeps {fixed} fixed")
        given = meta.get("inputs", {}).get(fixed)
        if _is_num(given) and not _same(given, float(col[0])):
            raise ValueError(f"{path} line 2: {fixed} = {float(col[0])!r}, but {side.name} has "
                             f"inputs.{fixed} = {show(given)}")
    specials = []
    for k, d in enumerate(meta["special_points"]):
        i = d["index"]
        if cols["special"][i] != d["kind"]:
            raise ValueError(f"{path} line {i + 2}: row {i} is marked {show(cols['special'][i])}, but "
                             f"{side.name} has special point {k} ({d['kind']}) there")
        for key in ("st", "phi", "Q", "T", "arclength"):
            if not _same(d.get(key), float(cols[key][i])):
                raise ValueError(f"{path} line {i + 2}: {key} = {float(cols[key][i])!r}, but {side.name} "
                                 f"has {key} = {show(d.get(key))} for special point {k} ({d['kind']})")
        specials.append(SpecialPoint(
            kind=d["kind"], index=i, st=_f(d.get("st")), phi=_f(d.get("phi")), Q=_f(d.get("Q")),
            T=_f(d.get("T")), stable=d.get("stable"), status=d["status"], arclength=_f(d.get("arclength")),
            bracket=(float(d["bracket"][0]), float(d["bracket"][1])) if d.get("bracket") else None,
            info={k2: v for k2, v in d.items() if k2 not in _SP_KEYS}))
    return specials
