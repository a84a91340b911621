"""Tables and files: shapes and equilibria as CSV and JSON.

Columns use the paper's scaled quantities (eq. 12): lengths / L, forces * L^2/EI,
moments * L/EI, forces and moments in the body frame.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from valrod.io.files import SHAPE_COLUMNS  # defined with the readers that recognise a shape file

_STATE_INDEX = {"F1": 0, "F2": 1, "F3": 2, "M1": 3, "M2": 4, "M3": 5, "q0": 6, "q1": 7,
                "q2": 8, "q3": 9, "x": 10, "y": 11, "z": 12}


def shape_table(s: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(n, 14) array in SHAPE_COLUMNS order from arc lengths and rod states (n, 13)."""
    cols = [s] + [states[:, _STATE_INDEX[c]] for c in SHAPE_COLUMNS[1:]]
    return np.column_stack(cols)


def write_shape_csv(path: str | Path, s: np.ndarray, states: np.ndarray) -> Path:
    """Write a shape as CSV with a header row, atomically (valrod.io.files); returns the path."""
    from valrod.io.files import write_files

    path = Path(path)
    table = shape_table(s, states)

    def rows(fh: Any) -> None:
        w = csv.writer(fh)
        w.writerow(SHAPE_COLUMNS)
        for row in table:
            w.writerow([_fmt(v) for v in row])

    write_files([(path, rows)])
    return path


def special_shapes(br: Any, points: int = 201) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(KIND_ROW, s, states) of each special point of the branch ``br``, each re-solved from
    its row (its row in the branch file; a contact row as the contact state it is)."""
    out = []
    for sp in br.special_points:
        shape = br.equilibrium(sp.index).shape(points)
        out.append((f"{sp.kind}_{sp.index}", shape.s, shape.states))
    return out


def write_shapes(folder: str | Path, shapes: list[tuple[str, np.ndarray, np.ndarray]],
                 prefix: str = "", force: bool = True) -> int:
    """Write each (name, s, states) of ``shapes`` to folder/PREFIXname.csv (created if need
    be); returns how many. Without ``force``, ValueError before any is written if one would
    replace a file valrod did not write (valrod.io.files.check_replaceable)."""
    from valrod.io.files import check_replaceable

    folder = Path(folder)
    check_replaceable([folder / f"{prefix}{name}.csv" for name, _, _ in shapes], force)
    folder.mkdir(parents=True, exist_ok=True)
    for name, s, states in shapes:
        write_shape_csv(folder / f"{prefix}{name}.csv", s, states)
    return len(shapes)


def read_shape_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a shape CSV written by write_shape_csv: (s, states (n, 13)).

    Checked line by line: the header, 14 finite numbers per row, s non-decreasing, unit
    quaternions, at least one row, complete last line; ValueError naming file and line.
    """
    from array import array

    from valrod.io.files import csv_lines, is_number, show

    path = Path(path)
    try:
        fh = path.open(encoding="utf-8", newline="")
    except OSError as exc:
        raise ValueError(f"cannot read shape file {path}: {exc.strerror}") from None
    values = array("d")
    with fh:
        reader = csv.reader(csv_lines(fh, path))
        try:
            header = next(reader, None)
            if header is None or tuple(header) != SHAPE_COLUMNS:
                raise ValueError(f"{path} line 1: not a valrod shape file: expected header "
                                 f"{','.join(SHAPE_COLUMNS)}")
            last_s = -math.inf
            for fields in reader:
                line = reader.line_num
                if len(fields) != len(SHAPE_COLUMNS):
                    raise ValueError(f"{path} line {line}: {len(fields)} fields, every row must have "
                                     f"{len(SHAPE_COLUMNS)}")
                try:
                    row = [float(v) for v in fields]
                except ValueError:
                    j = next(j for j, v in enumerate(fields) if not is_number(v))
                    raise ValueError(f"{path} line {line}: {SHAPE_COLUMNS[j]} = {show(fields[j])} is not "
                                     "a number") from None
                bad = [c for c, v in zip(SHAPE_COLUMNS, row) if not math.isfinite(v)]
                if bad:
                    raise ValueError(f"{path} line {line}: {bad[0]} must be a finite number")
                if row[0] < last_s:
                    raise ValueError(f"{path} line {line}: s = {row[0]!r} decreases (previous {last_s!r})")
                last_s = row[0]
                qn = math.sqrt(sum(v * v for v in row[4:8]))
                if abs(qn - 1.0) > 1e-6:
                    raise ValueError(f"{path} line {line}: |q| = {qn:.9g}, the quaternion must be a unit one")
                values.extend(row)
        except csv.Error as exc:
            raise ValueError(f"{path} line {reader.line_num}: {exc}") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not UTF-8 text, not a valrod shape file") from None
    if not values:
        raise ValueError(f"{path} line 2: no rows after the header")
    table = np.frombuffer(values, dtype=float).reshape(-1, len(SHAPE_COLUMNS))
    states = np.empty((table.shape[0], 13))
    for j, c in enumerate(SHAPE_COLUMNS[1:], start=1):
        states[:, _STATE_INDEX[c]] = table[:, j]
    return table[:, 0].copy(), states


def _fmt(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "nan"


def to_json(obj: Any) -> str:
    """JSON text with non-finite floats written as null (strict JSON)."""
    return json.dumps(_clean(obj), indent=2)


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
