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

SHAPE_COLUMNS = ("s", "x", "y", "z", "q0", "q1", "q2", "q3", "F1", "F2", "F3", "M1", "M2", "M3")
_STATE_INDEX = {"F1": 0, "F2": 1, "F3": 2, "M1": 3, "M2": 4, "M3": 5, "q0": 6, "q1": 7,
                "q2": 8, "q3": 9, "x": 10, "y": 11, "z": 12}


def shape_table(s: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(n, 14) array in SHAPE_COLUMNS order from arc lengths and rod states (n, 13)."""
    cols = [s] + [states[:, _STATE_INDEX[c]] for c in SHAPE_COLUMNS[1:]]
    return np.column_stack(cols)


def write_shape_csv(path: str | Path, s: np.ndarray, states: np.ndarray) -> Path:
    """Write a shape as CSV with a header row; returns the path."""
    path = Path(path)
    table = shape_table(s, states)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(SHAPE_COLUMNS)
        for row in table:
            w.writerow([_fmt(v) for v in row])
    return path


def read_shape_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a shape CSV written by write_shape_csv: (s, states (n, 13))."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ValueError(f"cannot read shape file {path}: {exc.strerror}") from None
    if not rows or tuple(rows[0]) != SHAPE_COLUMNS:
        raise ValueError(f"{path} is not a valrod shape file: expected header {','.join(SHAPE_COLUMNS)}")
    try:
        table = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float)
    except ValueError:
        raise ValueError(f"{path}: non-numeric entry in the shape table") from None
    if table.ndim != 2 or table.shape[1] != len(SHAPE_COLUMNS):
        raise ValueError(f"{path}: every row must have {len(SHAPE_COLUMNS)} columns")
    states = np.empty((table.shape[0], 13))
    for j, c in enumerate(SHAPE_COLUMNS[1:], start=1):
        states[:, _STATE_INDEX[c]] = table[:, j]
    return table[:, 0], states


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
