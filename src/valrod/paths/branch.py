"""A computed path as a column store plus its special points, and its files.

One row per computed point (special points are rows too, located on the path); columns
are numpy arrays. The shooting unknowns of every row are kept, so any point can be
re-solved and its shape drawn (``Branch.equilibrium(i)``).

Files (format 3, docs/file-format.md): ``PATH.csv`` (one row per point, the columns an
engineer reads), ``PATH.unknowns.csv`` (the solver's unknowns of every row) and the
``PATH.json`` sidecar (format_version, inputs, settings, special points, stop reason).
Format 1 files (valrod 0.1.0: the unknowns as ``u0..uN`` columns of PATH.csv) still load.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from array import array
from collections.abc import Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from valrod import __version__
from valrod.io.files import (
    SIDECAR_SUFFIX,
    UNKNOWNS_SUFFIX,
    branch_files,
    csv_lines,
    is_number,
    read_json,
    show,
    write_files,
)
from valrod.io.output import to_json
from valrod.paths.kinds import Special, Stop
from valrod.rod.problem import PROBLEMS, VAL, Problem

FORMAT_VERSION = 3  # of the branch files; a sidecar without format_version is format 1

# The columns every branch has (Branch.columns), in the order format 1 wrote them.
COLUMNS = ("step", "arclength", "phi", "st", "Q", "T", "iterations", "step_size", "stable",
           "stable_fold_rule", "special", "segments")
# Written right after COLUMNS in format 1; files from before they existed load with them
# blank. stability_status: why a row is stable, unstable or unknown ("stable",
# "unstable", "marginal", "undecided", "not classified", or "failed: <reason>").
OPTIONAL_COLUMNS = ("stability_status",)
TEXT_COLUMNS = ("special", "stability_status")

# Formats 2 and 3: the CSV columns in the order written (any further columns of a study follow).
# phi_reduced is derived from phi (reduce_phi) when written, checked and dropped when read.
ROW_COLUMNS = ("step", "phi", "phi_reduced", "st", "Q", "T", "stable", "stability_status", "special",
               "arclength", "step_size", "iterations", "segments", "stable_fold_rule")
DERIVED_COLUMNS = ("phi_reduced",)
INTEGER_COLUMNS = ("step", "iterations", "segments")  # written as whole numbers: 3, not 3.0
FLAG_COLUMNS = ("stable", "stable_fold_rule", "penetrating")  # 1, 0 or empty (unknown)
UNKNOWNS_HEAD = ("step", "segments")  # the unknowns file: these, then u0, u1, ...

TWO_PI = 2.0 * math.pi
FOUR_PI = 4.0 * math.pi


def reduce_phi(phi: Any) -> Any:
    """phi (rad) reduced to (-2 pi, 2 pi] by whole periods of 4 pi: phi - 4 pi k.

    The twist is periodic in 4 pi, not 2 pi (a turn of 2 pi maps the Euler parameters q
    to -q), so the reduced angle names the same state as phi. Exact in floating point
    (fmod, then at most one period added or removed). Scalar in, float out; array in,
    array out; non-finite gives nan.
    """
    x = np.asarray(phi, dtype=float)
    with np.errstate(invalid="ignore"):
        r = np.fmod(x, FOUR_PI)
        r = np.where(r > TWO_PI, r - FOUR_PI, r)
        r = np.where(r <= -TWO_PI, r + FOUR_PI, r)
    return float(r) if r.ndim == 0 else r


@dataclass
class SpecialPoint:
    """A special point of a path; ``index`` is its row in the branch.

    kind: a ``kinds.Special`` (fold of the continued parameter, branch_point, Q_max, ...; a
    string given is converted, ValueError if it is not one). status: "converged" if located
    to tolerance, "bracketed" if only enclosed between two rows. bracket: the path
    arclengths that enclose it.
    """

    kind: Special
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

    def __post_init__(self) -> None:
        self.kind = Special(self.kind)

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

    def __post_init__(self) -> None:
        # a branch says which problem its rows solve (the sidecar's "problem"): the VAL
        # elastica's unless its study says otherwise
        self.meta.setdefault("problem", VAL.key)

    @property
    def problem(self) -> Problem:
        """The boundary-value problem whose states the rows are (``rod.problem.PROBLEMS``)."""
        return PROBLEMS[self.meta["problem"]]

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
        if name == "phi_reduced" and name not in self.columns:
            return self.phi_reduced
        return self.columns[name]

    @property
    def phi_reduced(self) -> np.ndarray:
        """Per row: phi reduced to (-2 pi, 2 pi] by whole periods of 4 pi (reduce_phi), rad."""
        return np.asarray(reduce_phi(self.columns["phi"]), dtype=float).reshape(-1)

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
        A row of a path continued past contact (s1 given) is re-solved as the contact state
        it is (``point_contact.ContactState``).
        """
        from valrod.equilibrium.solver import Equilibrium, Status, solve

        n = len(self)
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise ValueError(f"row must be an integer in [{-n}, {n}), got {i!r}")
        i = int(i) % n
        if is_contact_row(self.columns, i):
            return self._contact_state(i)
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
        return solve(guess.st, guess.phi, self.alpha, guess=guess, options=self.solver_options(seg))

    def _contact_state(self, i: int) -> Any:
        """Row i (a contact row) re-solved as the contact state it is
        (``valrod.equilibrium.contact_state.ContactState``)."""
        from valrod.equilibrium.contact_state import Mesh, solve_contact

        meshes = self.meta.get("contact_meshes", {})
        key = "1" if float(self.columns["step"][i]) > 0 else "-1"
        if key not in meshes:
            raise ValueError(f"row {i} is a contact row, but the branch has no contact mesh for its "
                             "direction")
        radius = self.meta.get("inputs", {}).get("radius")
        if radius is None:
            raise ValueError(f"row {i} is a contact row, but the branch has no radius in its inputs")
        mesh = Mesh(tuple(int(k) for k in meshes[key]))  # type: ignore[arg-type]
        return solve_contact(self.unknowns[i].copy(), float(self.columns["st"][i]),
                             float(self.columns["phi"][i]), self.alpha, float(radius), mesh,
                             self.solver_options())

    def solver_options(self, segments: int | None = None) -> Any:
        """The solver settings the branch was computed with (its sidecar's settings.solver:
        tol, rtol, atol, max_iter), the defaults for a branch that records none, on
        ``segments`` segments."""
        from valrod.equilibrium.solver import SolverOptions

        given = self.meta.get("settings", {}).get("solver", {})
        keep = {k: given[k] for k in ("tol", "rtol", "atol", "max_iter")
                if isinstance(given.get(k), (int, float)) and not isinstance(given.get(k), bool)}
        try:
            return SolverOptions(segments=segments, **keep)
        except ValueError as exc:
            raise ValueError(f"the branch's solver settings {keep} are not usable: {exc}") from None

    # ------------------------------------------------------------------ files
    def to_csv(self, path: str | Path) -> tuple[Path, Path]:
        """Write PATH.csv, PATH.unknowns.csv and the PATH.json sidecar (format 3);
        returns the CSV and sidecar paths (the unknowns file is files.unknowns_of(PATH)).

        All three are staged complete and fsync'ed before any replaces an earlier file,
        the sidecar last (valrod.io.files.write_files): a failure (disk full, ...) raises
        WriteError naming the file and leaves the earlier files byte-identical.
        """
        rows_path, unknowns_path, side = branch_files(path)
        names = [*ROW_COLUMNS, *self.extra_columns()]
        side_text = to_json(self.sidecar())
        write_files([(rows_path, lambda fh: _write_rows(fh, self, names)),
                     (unknowns_path, lambda fh: _write_unknowns(fh, self)),
                     (side, lambda fh: fh.write(side_text))])
        return rows_path, side

    def extra_columns(self) -> list[str]:
        """Columns beyond the standard ones (a study's own, e.g. the clamped rod's T_fixed)."""
        standard = {*COLUMNS, *OPTIONAL_COLUMNS, *DERIVED_COLUMNS}
        return [c for c in self.columns if c not in standard]

    def sidecar(self) -> dict[str, Any]:
        """format_version, inputs, settings, stop reason and special points, as written
        next to the CSV."""
        # a branch built by hand (not by a study) is written as study "custom" with no inputs
        meta = {k: v for k, v in self.meta.items() if k != "format_version"}
        return {"format_version": FORMAT_VERSION, "study": "custom", "inputs": {}, **meta,
                "parameter": self.parameter, "alpha": self.alpha, "points": len(self),
                "special_points": [p.to_dict() for p in self.special_points]}

    @classmethod
    def read_csv(cls, path: str | Path) -> Branch:
        """Read a branch written by to_csv (format 3, or formats 1 and 2 of valrod 0.1.0).

        The files are checked as a whole (see _read_sidecar, _read_rows, _read_unknowns,
        _check_pair), and so is what they say (_check_content: the identities between
        columns, the stability columns against each other and the sidecar, and a handful
        of rows re-integrated from their unknowns); any problem is a ValueError of one line
        naming the file, the line and the column.
        """
        path, unknowns_path, side = branch_files(path)
        _check_paths(path, side)
        meta = _read_sidecar(side)
        version = meta.get("format_version", 1)
        if version == 1:
            cols, unknowns = _read_rows_v1(path, side, meta["points"])
        else:
            cols = _read_rows(path, side, meta["points"])
            unknowns = _read_unknowns(unknowns_path, path, cols)
        specials = _check_pair(path, side, meta, cols, unknowns)
        _check_content(_Content(path, unknowns_path if version > 1 else path, side, meta, cols, unknowns))
        extra = {k: v for k, v in meta.items()
                 if k not in ("parameter", "alpha", "points", "special_points", "format_version")}
        return cls(parameter=meta["parameter"], alpha=float(meta["alpha"]), columns=cols,
                   unknowns=unknowns, special_points=specials, meta=extra)


_SP_KEYS = {"kind", "index", "st", "phi", "Q", "T", "stable", "status", "arclength", "bracket"}


def _f(v: Any) -> float:
    return math.nan if v is None else float(v)


def cell(name: str, v: Any) -> str:
    """The CSV text of value v in column ``name``: empty for nan, whole numbers without a
    decimal point in the integer and flag columns (3, -0, 1), repr otherwise (every float
    reads back bit for bit)."""
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    x = float(v)
    if math.isnan(x):
        return ""
    if (name in INTEGER_COLUMNS or name in FLAG_COLUMNS) and x.is_integer():
        return f"{x:.0f}"  # exact for every whole float, and keeps the sign of -0.0
    return repr(x)


# ------------------------------------------------------------------ writing
def _write_rows(fh: IO[str], br: Branch, names: Sequence[str]) -> None:
    """PATH.csv of formats 2 and 3: the header, then one row per point."""
    cols = {c: br.columns[c] for c in names if c in br.columns}
    cols["phi_reduced"] = br.phi_reduced  # always from phi, never a stored copy
    w = csv.writer(fh)
    w.writerow(names)
    for i in range(len(br)):
        w.writerow([cell(c, cols[c][i]) if c in cols else "" for c in names])


def _write_unknowns(fh: IO[str], br: Branch) -> None:
    """PATH.unknowns.csv: step and segments of each row (to match it to PATH.csv), then
    its 6 + 13 (segments - 1) unknowns, the rest of the row empty."""
    width = max((u.size for u in br.unknowns), default=0)
    w = csv.writer(fh)
    w.writerow([*UNKNOWNS_HEAD, *(f"u{k}" for k in range(width))])
    step, segments = br.columns["step"], br.columns["segments"]
    for i, u in enumerate(br.unknowns):
        w.writerow([cell("step", step[i]), cell("segments", segments[i]),
                    *(repr(float(v)) for v in u), *([""] * (width - u.size))])


# ------------------------------------------------------------------ reading, checked
def _check_paths(path: Path, side: Path) -> None:
    """The CSV and its sidecar are both there, and path names the CSV; else ValueError."""
    if path.suffix.lower() == SIDECAR_SUFFIX:
        raise ValueError(f"{path} is a sidecar; give the branch CSV beside it "
                         f"({path.with_suffix('.csv').name})")
    if path.name.lower().endswith(UNKNOWNS_SUFFIX) and not side.exists():
        csv_name = path.name[: -len(UNKNOWNS_SUFFIX)] + ".csv"
        raise ValueError(f"{path} is the unknowns file of a branch; give the branch CSV beside it "
                         f"({csv_name})")
    if path.is_dir():
        raise ValueError(f"{path} is a directory, not a branch CSV")
    if not path.exists() and not side.exists():
        raise ValueError(f"cannot read branch {path}: no such file")
    if not side.exists():
        raise ValueError(f"{path}: its sidecar {side} is missing (a branch is written as "
                         f"PATH.csv with PATH.json and PATH{UNKNOWNS_SUFFIX} beside it)")
    if not path.exists():
        raise ValueError(f"{path} is missing (its sidecar {side} is there)")


_FINITE = ("step", "arclength", "phi", "phi_reduced", "st", "Q", "T", "iterations", "step_size", "segments")
_FLAGS = FLAG_COLUMNS
_KINDS = set(Special) - {Special.MILESTONE}  # milestones are rows, not special points
_STOPS = tuple(str(k) for k in Stop)
_STUDY_PARAMETER = {"twist": "phi", "slacken": "st", "clamped_rod": "st"}
MAX_SEGMENTS = 256


def is_contact_row(cols: dict[str, np.ndarray], i: int) -> bool:
    """Row i is a state with a point contact (its s1 is given): its unknowns are the
    contact system's, three more than a free state's (s1, s2, f)."""
    return "s1" in cols and math.isfinite(float(cols["s1"][i]))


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
    _check_format_version(side, meta.get("format_version", 1))
    _check_problem(side, meta)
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
    _check_stops(side, meta)
    return meta


def _check_stops(side: Path, meta: dict[str, Any]) -> None:
    """Each stop is an object with a known kind (``kinds.Stop``) and a message; a path said
    to be complete has only stops that end a path (``Stop.complete``)."""
    for k, stop in enumerate(meta.get("stop", [])):
        if not (isinstance(stop, dict) and isinstance(stop.get("kind"), str)
                and isinstance(stop.get("message", ""), str)):
            raise ValueError(f"{side}: stop {k} must be an object with a kind and a message, not "
                             f"{show(stop)}")
        if stop["kind"] not in _STOPS:
            raise ValueError(f"{side}: stop {k}: unknown kind {show(stop['kind'])} (the kinds are "
                             f"{', '.join(_STOPS)})")
        if meta.get("complete") is True and meta.get("study") != "custom" and not Stop(stop["kind"]).complete:
            raise ValueError(f"{side}: complete is true, but stop {k} is {stop['kind']}, a path cut short")


def _check_problem(side: Path, meta: dict[str, Any]) -> None:
    """The problem whose states the rows are: named by a sidecar of format 3 (one of
    ``rod.problem.PROBLEMS``), the VAL elastica's in formats 1 and 2 (set in ``meta``). The
    rows of a branch file are states of the VAL elastica (``clamped_rod`` keeps its
    fixed-length columns beside them), so another problem is refused in one line."""
    if meta.get("format_version", 1) < 3:
        meta.setdefault("problem", VAL.key)
    elif "problem" not in meta:
        raise ValueError(f"{side}: has no 'problem' (a sidecar of format 3 names the problem its rows "
                         f"solve, {VAL.key!r} for the {VAL.name})")
    key = meta["problem"]
    if key not in PROBLEMS:
        raise ValueError(f"{side}: problem {show(key)} is not one this valrod knows ({', '.join(PROBLEMS)})")
    if key != VAL.key:
        raise ValueError(f"{side}: its rows are states of the {PROBLEMS[key].name}; branch files hold "
                         f"states of the {VAL.name} (problem {VAL.key!r})")


def _check_format_version(side: Path, v: Any) -> None:
    """format_version is a whole number this valrod reads (1 up to FORMAT_VERSION)."""
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
        raise ValueError(f"{side}: format_version must be a whole number >= 1, not {show(v)}")
    if v > FORMAT_VERSION:
        raise ValueError(f"{side}: written in branch file format {v}; this valrod {__version__} reads "
                         f"formats 1 to {FORMAT_VERSION}; upgrade valrod to read it")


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
    if sp["status"] not in ("converged", "bracketed", "at start"):
        raise ValueError(f"{where}: status must be 'converged', 'bracketed' or 'at start', not "
                         f"{show(sp['status'])}")
    b = sp.get("bracket")
    if b is not None and not (isinstance(b, list) and len(b) == 2 and all(_is_num(x) for x in b)):
        raise ValueError(f"{where}: bracket must be null or two numbers, not {show(b)}")


class _Store:
    """Columns gathered row by row: numbers in compact arrays (not one str per field)."""

    def __init__(self, names: Sequence[str], skip: Sequence[str] = ()) -> None:
        """names: the file's columns, in field order; skip: columns not kept."""
        kept = [c for c in names if c not in skip]
        self.numbers = {c: array("d") for c in kept if c not in TEXT_COLUMNS}
        self.texts: dict[str, list[str]] = {c: [] for c in kept if c in TEXT_COLUMNS}
        self.index = {c: j for j, c in enumerate(names) if c not in skip}
        self.rows = 0

    def add(self, row: dict[str, float], fields: list[str]) -> None:
        for c, values in self.numbers.items():
            values.append(row[c])
        for c, texts in self.texts.items():
            texts.append(fields[self.index[c]])
        self.rows += 1

    def columns(self) -> dict[str, np.ndarray]:
        """The columns, in file order, with OPTIONAL_COLUMNS blank if the file has none."""
        cols: dict[str, np.ndarray] = {}
        for c in self.index:
            if c in self.texts:
                cols[c] = np.array(self.texts[c], dtype=object)
            elif c in self.numbers:
                cols[c] = np.frombuffer(self.numbers.pop(c), float)
        for c in OPTIONAL_COLUMNS:
            if c not in cols:  # files from before the column existed
                cols[c] = np.full(self.rows, "", dtype=object)
        return cols


def _csv_rows(path: Path, what: str) -> Generator[tuple[int, list[str]], None, None]:
    """(line number, fields) of each CSV line, bounded (files.csv_lines); read or format
    problems as ValueError naming the file and line."""
    try:
        fh = path.open(encoding="utf-8-sig", newline="")  # a byte-order mark is dropped
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path}: {exc.strerror}") from None
    with fh:
        reader = csv.reader(csv_lines(fh, path))
        try:
            for fields in reader:
                yield reader.line_num, fields
        except csv.Error as exc:
            raise ValueError(f"{path} line {reader.line_num}: {exc}") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not UTF-8 text, not a valrod {what}") from None


def _header(path: Path, rows: Iterator[tuple[int, list[str]]], what: str = "branch file") -> list[str]:
    header = next(rows, None)
    if header is None:
        raise ValueError(f"{path} line 1: empty file, not a valrod {what}")
    return header[1]


def _too_many(path: Path, line: int, points: int, side: Path) -> ValueError:
    return ValueError(f"{path} line {line}: more rows than the {points} points of {side.name}")


def _too_few(path: Path, line: int, rows: int, points: int, side: Path) -> ValueError:
    return ValueError(f"{path} line {line + 1}: the file ends after {rows} rows, {side.name} says "
                      f"points = {points} (cut short?)")


def _read_rows(path: Path, side: Path, points: int) -> dict[str, np.ndarray]:
    """Formats 2 and 3: the columns of PATH.csv, streamed row by row, each row checked (and
    phi_reduced against phi, then dropped: Branch.phi_reduced recomputes it)."""
    with contextlib.closing(_csv_rows(path, "branch file")) as rows:
        return _rows_v2(path, side, points, rows)


def _rows_v2(path: Path, side: Path, points: int, rows: Iterator[tuple[int, list[str]]]
             ) -> dict[str, np.ndarray]:
    header = _header(path, rows)
    names = _check_header(path, header)
    store = _Store(names, skip=DERIVED_COLUMNS)
    for line, fields, row in _data_rows(path, side, points, rows, header, names):
        want = reduce_phi(row["phi"])
        if not _same(row["phi_reduced"], want):
            raise ValueError(f"{path} line {line}: phi_reduced = {show(fields[names.index('phi_reduced')])} "
                             f"is not phi = {row['phi']!r} reduced to (-2 pi, 2 pi] ({want!r})")
        store.add(row, fields)
    return store.columns()


def _data_rows(path: Path, side: Path, points: int, rows: Iterator[tuple[int, list[str]]],
               header: list[str], names: list[str]) -> Iterator[tuple[int, list[str], dict[str, float]]]:
    """(line, fields, parsed row) of each data row of a branch CSV; more or fewer rows than
    the sidecar's ``points`` and rows of the wrong width raise (one line)."""
    line, count = 1, 0
    for line, fields in rows:
        if count == points:
            raise _too_many(path, line, points, side)
        if len(fields) != len(header):
            raise ValueError(f"{path} line {line}: {len(fields)} fields, the header has {len(header)}")
        count += 1
        yield line, fields, _parse_row(path, line, names, fields)
    if count < points:
        raise _too_few(path, line, count, points, side)


def _check_header(path: Path, header: list[str]) -> list[str]:
    """Formats 2 and 3: the header names each column once; ROW_COLUMNS (less OPTIONAL_COLUMNS)
    are all there, found by name; no u0.. columns (the unknowns have their own file)."""
    _check_names(path, header)
    for c in header:
        if c[:1] == "u" and c[1:].isdigit():
            raise ValueError(f"{path} line 1: column {show(c)}: in branch file format {FORMAT_VERSION} the "
                             f"unknowns are in {path.stem}{UNKNOWNS_SUFFIX}, not in the CSV")
    missing = [c for c in ROW_COLUMNS if c not in header and c not in OPTIONAL_COLUMNS]
    if missing:
        raise ValueError(f"{path} line 1: not a valrod branch file: column {missing[0]} is missing "
                         f"(the header has {','.join(ROW_COLUMNS)}, ...)")
    return header


def _check_names(path: Path, names: list[str]) -> None:
    if len(set(names)) != len(names):
        dup = next(c for c in names if names.count(c) > 1)
        raise ValueError(f"{path} line 1: column {show(dup)} appears twice")
    if "" in names:
        raise ValueError(f"{path} line 1: column {names.index('') + 1} has no name")


def _read_unknowns(upath: Path, path: Path, cols: dict[str, np.ndarray]) -> list[np.ndarray]:
    """Formats 2 and 3: the unknowns of every row from PATH.unknowns.csv, which must have the
    rows of PATH.csv (the same step and segments, line by line) and no more."""
    if not upath.is_file():
        what = "a directory" if upath.is_dir() else "missing"
        raise ValueError(f"{path}: its unknowns file {upath} is {what} (a branch is written as "
                         f"PATH.csv, PATH{UNKNOWNS_SUFFIX} and PATH.json together)")
    with contextlib.closing(_csv_rows(upath, "unknowns file")) as rows:
        return _unknowns_rows(upath, path, cols, rows)


def _unknowns_rows(upath: Path, path: Path, cols: dict[str, np.ndarray],
                   rows: Iterator[tuple[int, list[str]]]) -> list[np.ndarray]:
    header = _header(upath, rows, "unknowns file")
    width = _check_unknowns_header(upath, header)
    step, segments = cols["step"], cols["segments"]
    n = step.size
    unknowns: list[np.ndarray] = []
    line = 1
    for line, fields in rows:
        i = len(unknowns)
        if i == n:
            raise ValueError(f"{upath} line {line}: more rows than the {n} rows of {path.name}")
        if len(fields) != len(header):
            raise ValueError(f"{upath} line {line}: {len(fields)} fields, the header has {len(header)}")
        for j, (name, col) in enumerate((("step", step), ("segments", segments))):
            if not (is_number(fields[j]) and float(fields[j]) == col[i]):
                raise ValueError(f"{upath} line {line}: {name} = {show(fields[j])}, but {path.name} line "
                                 f"{i + 2} has {name} = {cell(name, col[i])} (the files of two runs mixed?)")
        unknowns.append(_parse_unknowns(upath, line, fields[len(UNKNOWNS_HEAD):], int(segments[i]), width,
                                        3 if is_contact_row(cols, i) else 0))
    if len(unknowns) < n:
        raise ValueError(f"{upath} line {line + 1}: the file ends after {len(unknowns)} rows, "
                         f"{path.name} has {n} (cut short?)")
    return unknowns


def _check_unknowns_header(upath: Path, header: list[str]) -> int:
    k0 = len(UNKNOWNS_HEAD)
    if tuple(header[:k0]) != UNKNOWNS_HEAD:
        raise ValueError(f"{upath} line 1: not a valrod unknowns file (header must start with "
                         f"{','.join(UNKNOWNS_HEAD)},u0)")
    for k, c in enumerate(header[k0:]):
        if c != f"u{k}":
            raise ValueError(f"{upath} line 1: column {k0 + k + 1} is {show(c)}, expected u{k}")
    return len(header) - k0


def _read_rows_v1(path: Path, side: Path, points: int) -> tuple[dict[str, np.ndarray], list[np.ndarray]]:
    """Format 1 (valrod 0.1.0): the columns and, after them, the unknowns u0..uN of each
    row, streamed row by row, each row checked."""
    with contextlib.closing(_csv_rows(path, "branch file")) as rows:
        return _rows_v1(path, side, points, rows)


def _rows_v1(path: Path, side: Path, points: int, rows: Iterator[tuple[int, list[str]]]
             ) -> tuple[dict[str, np.ndarray], list[np.ndarray]]:
    header = _header(path, rows)
    names, width = _check_header_v1(path, header)
    store = _Store(names)
    unknowns: list[np.ndarray] = []
    for line, fields, row in _data_rows(path, side, points, rows, header, names):
        store.add(row, fields)
        unknowns.append(_parse_unknowns(path, line, fields[len(names):], int(row["segments"]), width))
    return store.columns(), unknowns


def _check_header_v1(path: Path, header: list[str]) -> tuple[list[str], int]:
    if tuple(header[: len(COLUMNS)]) != COLUMNS:
        raise ValueError(f"{path} line 1: not a valrod branch file (header must start with "
                         f"{','.join(COLUMNS)})")
    first_u = next((j for j, c in enumerate(header) if c == "u0"), len(header))
    names = header[:first_u]
    _check_names(path, names)
    for c in names:
        if c[:1] == "u" and c[1:].isdigit():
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


def _parse_unknowns(path: Path, line: int, fields: list[str], segments: int, width: int,
                    extra: int = 0) -> np.ndarray:
    n = unknowns_for(segments) + extra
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


def _check_fixed(path: Path, side: Path, meta: dict[str, Any], cols: dict[str, np.ndarray]) -> None:
    """The parameter not continued is the same on every row (the value most rows have:
    the row that differs is named, the first one too) and equals the one in inputs."""
    fixed = "st" if meta["parameter"] == "phi" else "phi"
    col = cols[fixed]
    if not col.size:
        return
    values, counts = np.unique(col, return_counts=True)
    ref = float(values[np.argmax(counts)]) if values.size > 1 else float(col[0])
    off = np.flatnonzero(col != ref)
    if off.size:
        i = int(off[0])
        j = int(np.flatnonzero(col == ref)[0])
        raise ValueError(f"{path} line {i + 2}: {fixed} = {float(col[i])!r} differs from {fixed} = {ref!r} "
                         f"of line {j + 2}; a path in {meta['parameter']} ({side.name}) keeps {fixed} fixed")
    given = meta.get("inputs", {}).get(fixed)
    if _is_num(given) and not _same(given, ref):
        raise ValueError(f"{path} line 2: {fixed} = {ref!r}, but {side.name} has inputs.{fixed} = "
                         f"{show(given)}")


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
    _check_fixed(path, side, meta, cols)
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
    marked = {sp.index for sp in specials}
    for row in np.flatnonzero(cols["special"] != "").tolist():
        if row not in marked:
            raise ValueError(f"{path} line {row + 2}: special = {show(cols['special'][row])}, but "
                             f"{side.name} has no special point at row {row}")
    return specials


# ------------------------------------------------------------------ reading, what the files say
SAMPLE_ROWS = 7  # rows re-integrated from their unknowns on every read (first, last, evenly between)
RECHECK_TOL = 1e-6  # re-integrated residual (and relative P) beyond which a row's cells are not its state
_STATUSES = ("stable", "unstable", "marginal", "undecided", "not classified", "fold rule")
_STATUS_FLAG = {"stable": 1.0, "unstable": 0.0, "not classified": math.nan, "undecided": math.nan}
# the clamped rod's columns from T, Q and st (studies.clamped_rod_path)
_CLAMPED = (("end_shortening", "1 - 1/st", lambda c: 1.0 - 1.0 / c["st"]),
            ("T_fixed", "T st^2", lambda c: c["T"] * c["st"] ** 2),
            ("Q_fixed", "Q st", lambda c: c["Q"] * c["st"]))


def sample_rows(n: int, k: int = SAMPLE_ROWS) -> list[int]:
    """The rows (0-based) of n that reading re-integrates: k evenly spaced, first and last
    included (all of them if n <= k)."""
    return sorted({int(round(x)) for x in np.linspace(0, n - 1, min(n, k))}) if n > 0 else []


@dataclass
class _Content:
    """A branch as read from its files, for the checks of what its columns say."""

    path: Path
    upath: Path  # where the unknowns are: PATH.unknowns.csv, or PATH.csv in format 1
    side: Path
    meta: dict[str, Any]
    cols: dict[str, np.ndarray]
    unknowns: list[np.ndarray]

    @property
    def computed(self) -> bool:
        """The rows are states valrod computed: any study but a branch built by hand ("custom")."""
        return self.meta.get("study") != "custom"

    def line(self, i: int) -> str:
        return f"{self.path} line {i + 2}"

    def flag(self, name: str, i: int) -> str:
        """A flag cell in words: 1, 0 or empty."""
        v = float(self.cols[name][i])
        return "empty" if math.isnan(v) else f"{v:.0f}"

    def state_problem(self, i: int) -> str | None:
        """What is wrong with row i's st, phi or P against its unknowns, integrated once
        (None if they agree, or for a row that is not re-integrated: a contact row, or a
        branch built by hand)."""
        if not self.computed or is_contact_row(self.cols, i):
            return None
        from valrod.equilibrium import shooting as sh
        from valrod.equilibrium.loads import energy_density

        st, phi, u = float(self.cols["st"][i]), float(self.cols["phi"][i]), self.unknowns[i]
        seg, alpha = int(self.cols["segments"][i]), float(self.meta["alpha"])
        opts = _solver_options(self.meta)
        tol = max(RECHECK_TOL, 100.0 * max(opts.tol, opts.rtol))
        uline = f"{self.upath.name} line {i + 2}"
        with np.errstate(all="ignore"):
            ev = sh.evaluate(u, st, phi, alpha, seg, opts.integration, jacobian=False)
            res = np.abs(ev.residual) * sh.residual_weights(u, seg)
        if not ev.ok or not np.all(np.isfinite(res)):
            return (f"{self.line(i)}: the row's unknowns ({uline}) cannot be integrated at st = {st!r}, "
                    f"phi = {phi!r} ({ev.message or 'not finite'}; st or the unknowns altered?)")
        end = ev.ends[-1]
        # phi is only in the last end condition (shooting.end_residual), and in which root it is
        if float(np.max(res[:-1])) <= tol and (float(res[-1]) > tol or sh.is_spurious_end(end, phi)):
            turned = 2.0 * math.atan2(float(end[7]), float(end[6]))
            return (f"{self.line(i)}: phi = {phi!r} is not the turn of the sleeve at the row's unknowns "
                    f"({uline}): they turn it by {turned!r} rad (mod 4 pi)")
        if float(np.max(res)) > tol and self.meta["parameter"] == "st":
            return (f"{self.line(i)}: st = {st!r}: the row's unknowns ({uline}) are not an equilibrium at "
                    f"this st and phi = {phi!r} (re-integrated residual {float(np.max(res)):.1e} > "
                    f"{tol:.0e}; st or the unknowns altered?)")
        if float(np.max(res)) > tol:  # st is the same on every row, and equals the inputs'
            return (f"{self.line(i)}: the row's unknowns ({uline}) are not an equilibrium at st = {st!r}, "
                    f"phi = {phi!r} (re-integrated residual {float(np.max(res)):.1e} > {tol:.0e}; the "
                    "unknowns altered?)")
        P = float(self.cols["P"][i]) if "P" in self.cols else math.nan
        want = float(end[0]) + energy_density(end, alpha)
        if math.isfinite(P) and not abs(P - want) <= RECHECK_TOL * max(1.0, abs(want)):
            return f"{self.line(i)}: P = {P!r}, but the row's state gives P = F1(1) + W(1) = {want!r}"
        return None

    def refuse(self, i: int, message: str) -> ValueError:
        """The error for row i: what its re-integrated state says is wrong, if anything (it
        names st or phi, which the identities between columns cannot tell apart), else
        ``message``."""
        return ValueError(self.state_problem(i) or f"{self.line(i)}: {message}")


def _solver_options(meta: dict[str, Any]) -> Any:
    """The sidecar's settings.solver as SolverOptions (the defaults where they are not usable)."""
    from valrod.equilibrium.solver import SolverOptions

    settings = meta.get("settings")
    given = settings.get("solver") if isinstance(settings, dict) else None
    keep = {k: given[k] for k in ("tol", "rtol", "atol", "max_iter")
            if isinstance(given, dict) and _is_num(given.get(k))}
    try:
        return SolverOptions(**keep)
    except ValueError:
        return SolverOptions()


def _check_content(c: _Content) -> None:
    """What the columns say adds up: the identities between them, the stability columns
    against each other and the sidecar, and a handful of rows (sample_rows) re-integrated
    from their unknowns; ValueError naming the line and the column otherwise."""
    _check_topology(c)
    if c.meta.get("study") == "clamped_rod":
        _check_clamped(c)
    if c.computed:
        _check_stability(c)
        _check_disagreements(c)
        free = [i for i in range(len(c.unknowns)) if not is_contact_row(c.cols, i)]
        for k in sample_rows(len(free)):
            problem = c.state_problem(free[k])
            if problem:
                raise ValueError(problem)


def _off(a: np.ndarray, b: np.ndarray, rel: float = 1e-9) -> np.ndarray:
    """Rows where finite a is not b to rel (relative to max(1, |b|))."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(a) & ~(np.abs(a - b) <= rel * np.maximum(1.0, np.abs(b)))


def _check_topology(c: _Content) -> None:
    """Tw = alpha Q st / (2 pi); Lk = Tw + Wr, empty exactly where Wr is, and Lk - phi / (2 pi)
    a whole number (docs/topology.md)."""
    cols = c.cols
    if "Tw" in cols:
        want = float(c.meta["alpha"]) * cols["Q"] * cols["st"] / TWO_PI
        bad = np.flatnonzero(_off(cols["Tw"], want))
        if bad.size:
            i = int(bad[0])
            swapped = "Wr" in cols and not _off(cols["Wr"], want).any()  # all of Wr is Tw
            raise c.refuse(i, f"Tw = {float(cols['Tw'][i])!r} is not alpha Q st / (2 pi) = {float(want[i])!r}"
                           + (" (the Tw and Wr columns swapped?)" if swapped else ""))
    if not {"Tw", "Wr", "Lk"} <= set(cols):
        return
    tw, wr, lk = cols["Tw"], cols["Wr"], cols["Lk"]
    gap = np.flatnonzero(np.isfinite(wr) != np.isfinite(lk))
    if gap.size:
        i = int(gap[0])
        a, b = ("Wr", "Lk") if np.isnan(wr[i]) else ("Lk", "Wr")
        raise c.refuse(i, f"{a} is empty but {b} = {float(cols[b][i])!r} (Lk is empty exactly where Wr is)")
    bad = np.flatnonzero(_off(lk, tw + wr))
    if bad.size:
        i = int(bad[0])
        raise c.refuse(i, f"Lk = {float(lk[i])!r} is not Tw + Wr = {float(tw[i] + wr[i])!r}")
    offset = lk - cols["phi"] / TWO_PI
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero(np.isfinite(offset) & ~(np.abs(offset - np.round(offset)) <= RECHECK_TOL))
    if bad.size:
        i = int(bad[0])
        raise c.refuse(i, f"Lk - phi / (2 pi) = {float(offset[i]):.10g} is not a whole number (Lk = "
                          f"{float(lk[i])!r}, phi = {float(cols['phi'][i])!r}: Lk, Wr or phi altered?)")


def _check_clamped(c: _Content) -> None:
    """The clamped rod's end_shortening, T_fixed and Q_fixed follow from st, T and Q."""
    for name, rule, of in _CLAMPED:
        if name in c.cols:
            want = of(c.cols)
            bad = np.flatnonzero(_off(c.cols[name], want) | ~np.isfinite(c.cols[name]))
            if bad.size:
                i = int(bad[0])
                raise c.refuse(i, f"{name} = {float(c.cols[name][i])!r} is not {rule} = {float(want[i])!r}")


def _check_stability(c: _Content) -> None:
    """stability_status is a known outcome and agrees with stable (stable: 1, unstable: 0,
    undecided and not classified: empty; on a contact row, "fold rule", stable is the fold
    rule's); each special point's stable is its row's."""
    status, stable = c.cols["stability_status"], c.cols["stable"]
    fold = c.cols["stable_fold_rule"]
    listed = c.meta.get("stability_disagreements")
    differ = set(listed) if isinstance(listed, list) else set()
    for i, text in enumerate(status):
        if text and text not in _STATUSES and not text.startswith("failed"):
            raise ValueError(f"{c.line(i)}: stability_status = {show(text)} is not one of "
                             f"{', '.join(_STATUSES)}, failed: <reason>")
        want = _STATUS_FLAG.get(text, float(fold[i]) if text == "fold rule" else None)
        if want is not None and not _same_flag(float(stable[i]), want):
            # a swap shows where the fold rule is silent or disagrees, and there the rule's cell is the test's
            swapped = (text in ("stable", "unstable") and _same_flag(float(fold[i]), want)
                       and (math.isnan(float(stable[i])) or i in differ))
            raise ValueError(f"{c.line(i)}: stable = {c.flag('stable', i)}, but stability_status is "
                             f"{show(text)}" + (f" with stable_fold_rule = {c.flag('stable_fold_rule', i)}"
                                                if text == "fold rule" else "")
                             + (" (the stable and stable_fold_rule columns swapped?)" if swapped else ""))
    for k, sp in enumerate(c.meta["special_points"]):
        i, flag = sp["index"], sp.get("stable")
        if not _same_flag(float(stable[i]), math.nan if flag is None else float(flag)):
            raise ValueError(f"{c.line(i)}: stable = {c.flag('stable', i)}, but {c.side.name} has stable = "
                             f"{json.dumps(flag)} for special point {k} ({sp['kind']})")


def _same_flag(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _check_disagreements(c: _Content) -> None:
    """The sidecar's stability_disagreements are the rows away from special points where
    stable and stable_fold_rule are both known and differ (studies.assemble)."""
    listed = c.meta.get("stability_disagreements")
    if listed is None:
        return
    n = len(c.unknowns)
    if not (isinstance(listed, list) and all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k < n
                                             for k in listed)):
        raise ValueError(f"{c.side}: stability_disagreements must be a list of rows 0..{n - 1}, not "
                         f"{show(listed)}")
    a, b = c.cols["stable"], c.cols["stable_fold_rule"]
    known = np.isfinite(a) & np.isfinite(b)
    found = set(np.flatnonzero(known & (a != b) & (c.cols["special"] == "")).tolist())
    odd = sorted(found ^ set(listed))
    if not odd:
        return
    i = odd[0]
    cells = f"stable = {c.flag('stable', i)}, stable_fold_rule = {c.flag('stable_fold_rule', i)}"
    if i in found:
        raise ValueError(f"{c.line(i)}: {cells.replace(',', ' and')} disagree, but {c.side.name} does not "
                         f"list row {i} in stability_disagreements")
    special = f", special = {show(c.cols['special'][i])}" if c.cols["special"][i] else ""
    raise ValueError(f"{c.line(i)}: {c.side.name}'s stability_disagreements lists row {i}, but "
                     f"{cells}{special}")
