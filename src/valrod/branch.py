"""A computed path as a column store plus its special points, and its files.

One row per computed point (special points are rows too, located on the path); columns
are numpy arrays. The shooting unknowns of every row are kept, so any point can be
re-solved and its shape drawn (``Branch.equilibrium(i)``). Files: ``PATH.csv`` (one row
per point) and a ``PATH.json`` sidecar (inputs, settings, special points, stop reason).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
        """Write PATH.csv and the PATH.json sidecar; returns both paths."""
        path = Path(path)
        width = max((u.size for u in self.unknowns), default=0)
        fixed = (*COLUMNS, *OPTIONAL_COLUMNS)
        names = [*fixed, *(c for c in self.columns if c not in fixed)]
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([*names, *(f"u{k}" for k in range(width))])
            for i in range(len(self)):
                row = [_cell(self.columns[c][i]) if c in self.columns else "" for c in names]
                u = self.unknowns[i]
                row += [repr(float(v)) for v in u] + [""] * (width - u.size)
                w.writerow(row)
        side = path.with_suffix(".json")
        side.write_text(to_json(self.sidecar()))
        return path, side

    def sidecar(self) -> dict[str, Any]:
        """Inputs, settings, stop reason and special points, as written next to the CSV."""
        return {**self.meta, "parameter": self.parameter, "alpha": self.alpha, "points": len(self),
                "special_points": [p.to_dict() for p in self.special_points]}

    @classmethod
    def read_csv(cls, path: str | Path) -> Branch:
        """Read a branch written by to_csv (the sidecar must be next to it)."""
        path = Path(path)
        side = path.with_suffix(".json")
        try:
            meta = json.loads(side.read_text())
            with path.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise ValueError(f"cannot read branch {path}: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{side} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
        if not rows or tuple(rows[0][: len(COLUMNS)]) != COLUMNS:
            raise ValueError(f"{path} is not a valrod branch file (header must start with "
                             f"{','.join(COLUMNS)})")
        body = rows[1:]
        header = rows[0]
        first_u = next((j for j, c in enumerate(header) if c == "u0"), len(header))
        try:
            cols: dict[str, np.ndarray] = {}
            for j, c in enumerate(header[:first_u]):
                if c in TEXT_COLUMNS:
                    cols[c] = np.array([r[j] for r in body], dtype=object)
                else:
                    cols[c] = np.array([_parse(r[j]) for r in body], dtype=float)
            unknowns = [np.array([float(v) for v in r[first_u:] if v != ""]) for r in body]
        except (ValueError, IndexError):
            raise ValueError(f"{path}: malformed row (non-numeric value or missing column)") from None
        for c in OPTIONAL_COLUMNS:
            if c not in cols:
                cols[c] = np.full(len(body), "", dtype=object)
        specials = [
            SpecialPoint(kind=d["kind"], index=int(d["index"]), st=_f(d["st"]), phi=_f(d["phi"]),
                         Q=_f(d["Q"]), T=_f(d["T"]), stable=d.get("stable"), status=d["status"],
                         arclength=_f(d["arclength"]),
                         bracket=tuple(d["bracket"]) if d.get("bracket") else None,  # type: ignore[arg-type]
                         info={k: v for k, v in d.items() if k not in _SP_KEYS})
            for d in meta.get("special_points", [])
        ]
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
