"""A rod's states and paths as documents and rows: what ``valrod solve --problem --json``,
``valrod path --json`` and ``--out`` print or write, and what a path sweep (``valrod sweep
problem --control``) writes to DIR/branches/ per case. Numbers are in the problem's units.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from valrod.studies.rod_study import shape_facts


def state_dict(state: Any, stab: Any, shape: bool = True) -> dict[str, Any]:
    """A state as JSON: converged, residual, parameters and outputs by key, stability, and
    (``shape``) its twist, writhe, link and thickness (``rod_study.shape_facts``)."""
    doc = {"converged": bool(state.converged), "residual": state.residual,
           "parameters": state.parameters, "outputs": state.outputs() if state.converged else {},
           "stable": stab.stable, "stability": stab.reason, "unstable_directions": stab.index}
    if shape:
        doc["shape"] = shape_facts(state) if state.converged else {}
    return doc


SPECIAL = ("fold", "branch", "contact")


def path_dict(result: Any, problem_path: str, target: float, shape: bool = True) -> dict[str, Any]:
    """A path as JSON: its rows (``state_dict``, with their shape if ``shape``), special points
    (``SPECIAL``: folds, branch points, first contact), how it stopped."""
    rows = [{"kind": r.kind or "", **state_dict(r.state, r.stability, shape or r.kind == "contact")}
            for r in result.rows]
    special = [row for row in rows if row["kind"] in SPECIAL]
    for row in rows:
        if row["kind"] == "target":
            row["kind"] = "endpoint"
    return {"problem": problem_path, "control": result.control, "to": target,
            "stop": {"kind": result.stop.kind.value, "message": result.stop.message},
            "complete": bool(result.stop.kind.complete), "rows": rows, "special_points": special}


def path_csv(doc: dict[str, Any]) -> str:
    """The rows as CSV: kind, stable, the control, then every output by key and component."""
    rows = [{**r, "outputs": {**r["outputs"], **_shape_numbers(r.get("shape") or {})}} for r in doc["rows"]]
    out_keys: list[str] = []
    for row in rows:
        for k, v in row["outputs"].items():
            names = [f"{k}[{i}]" for i in range(len(v))] if isinstance(v, list) else [k]
            out_keys += [n for n in names if n not in out_keys]
    head = ["kind", "stable", doc["control"], *out_keys]
    lines = [",".join(head)]
    for row in rows:
        flat: dict[str, Any] = {}
        for k, v in row["outputs"].items():
            if isinstance(v, list):
                flat.update({f"{k}[{i}]": x for i, x in enumerate(v)})
            else:
                flat[k] = v
        stable = {True: "stable", False: "unstable", None: ""}[row["stable"]]
        cells = [row["kind"], stable, repr(row["parameters"][doc["control"]])]
        cells += [repr(float(flat[k])) if k in flat and flat[k] is not None else "" for k in out_keys]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _shape_numbers(shape: dict[str, Any]) -> dict[str, Any]:
    """The numbers of a row's shape for the CSV (penetrating as 0 or 1)."""
    out: dict[str, Any] = {k: shape[k] for k in ("Tw", "Wr", "Lk", "thickness", "thickness_at") if k in shape}
    if out.get("thickness_at") is None:
        out.pop("thickness_at", None)
    if "penetrating" in shape:
        out["penetrating"] = float(shape["penetrating"])
    return out


@dataclass(frozen=True)
class PathRows:
    """A path's rows as the CSV text of ``path_csv`` (``valrod path --out FILE.csv``): what a
    path sweep's case returns under "branch", written by the sweep to DIR/branches/."""

    text: str

    def to_csv(self, path: str | Path) -> Path:
        """Write the rows to path, atomically (``valrod.io.files.write_text``); returns it."""
        from valrod.io.files import write_text

        write_text(path, self.text)
        return Path(path)
