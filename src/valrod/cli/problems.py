"""What ``valrod solve --problem FILE`` and ``valrod path`` share: any rod problem written in a
problem file (``valrod.rod.problem_file``; examples/*.toml), read, solved, shown.

Results are in the file's units. ``--json`` prints the state's parameters and outputs by key
(vectors as lists), its stability, its ``shape`` (Tw, Wr, Lk, thickness; with a rod radius,
whether it overlaps itself), and for a path its rows and special points (the documents and
rows are built by ``valrod.studies.rod_rows``).
"""

from __future__ import annotations

from typing import Any

import click

from valrod.cli.common import EXIT_FAILED, EXIT_OK, fail_usage

SET_HELP = ("Set a number of the problem file, KEY=VALUE with KEY its dotted name (rod.weight, "
            "end.force[1], start.twist); repeat for several.")


def load_problem(command: str, path: str, settings: tuple[str, ...]) -> Any:
    """The problem of the file with the settings applied (a usage error: one line, exit 2)."""
    from valrod.rod.problem_file import ProblemFileError, assign, read_problem

    try:
        return assign(read_problem(path), settings)
    except ProblemFileError as exc:
        fail_usage(command, str(exc))
    except ValueError as exc:
        fail_usage(command, f"{path}: {exc}")
    return None


def run_solve(path: str, settings: tuple[str, ...], as_json: bool, segments: int) -> int:
    """``valrod solve --problem FILE``."""
    from valrod.io import output
    from valrod.studies.rod_rows import state_dict
    from valrod.studies.rod_study import solve

    problem = load_problem("solve", path, settings)
    try:
        state, stab = solve(problem, segments=segments)
    except (RuntimeError, ValueError) as exc:
        click.echo(f"valrod solve: {exc}", err=True)
        return EXIT_FAILED
    doc = {"problem": path, **state_dict(state, stab)}
    if as_json:
        click.echo(output.to_json(doc))
    else:
        click.echo(_describe(doc))
    if not state.converged:
        click.echo(f"valrod solve: no equilibrium found: {state.message}", err=True)
        return EXIT_FAILED
    return EXIT_OK


def _num(x: float, size: float) -> str:
    """x to 10 digits, round-off below 1e-12 of the vector's size shown as 0."""
    return "0" if abs(x) <= 1e-12 * max(1.0, size) else f"{x:.10g}"


def _vec(v: Any) -> str:
    if isinstance(v, list):
        size = max(abs(x) for x in v)
        return "(" + ", ".join(_num(x, size) for x in v) + ")"
    return _num(v, abs(v))


def _describe(doc: dict[str, Any]) -> str:
    lines = [f"problem {doc['problem']}: " + ("converged" if doc["converged"] else "NOT converged")
             + f", residual {doc['residual']:.2g}"]
    for key, value in doc["outputs"].items():
        lines.append(f"  {key:16s} {_vec(value)}")
    lines += _shape_lines(doc.get("shape") or {})
    word = {True: "stable", False: "unstable", None: "not assessed"}[doc["stable"]]
    lines.append(f"  {'stability':16s} {word} ({doc['stability']})")
    return "\n".join(lines)


def _shape_lines(shape: dict[str, Any]) -> list[str]:
    if not shape:
        return []
    def num(x: Any) -> str:
        return "undefined" if x is None else f"{x:.10g}"

    axis = ", ".join(f"{x:.6g}" for x in shape["closure"])
    lines = [f"  {'Tw, Wr, Lk':16s} {num(shape['Tw'])}, {num(shape['Wr'])}, {num(shape['Lk'])} (turns; "
             f"the centreline closed by rays along ({axis}))"]
    if shape["thickness"] is None:
        lines.append(f"  {'thickness':16s} unbounded (a straight rod)")
    else:
        at = ", ".join(f"{s:.6g}" for s in shape["thickness_at"])
        where = ("local radius of curvature" if shape["thickness_kind"] == "curvature"
                 else "half the closest approach")
        lines.append(f"  {'thickness':16s} {shape['thickness']:.10g} ({where}, at s = {at})")
    if "penetrating" in shape:
        lines.append(f"  {'self-contact':16s} " + ("the rod overlaps itself (thickness < radius)"
                                                   if shape["penetrating"] else "none (thickness >= radius)"))
    return lines


def describe_path(doc: dict[str, Any]) -> str:
    from valrod.studies.rod_rows import SPECIAL

    key = doc["control"]
    lines = [f"path of {doc['problem']} in {key} to {doc['to']:.10g}: {len(doc['rows'])} rows; "
             f"stopped: {doc['stop']['message']}"]
    rows = doc["rows"]
    for i, row in enumerate(rows):
        if row["kind"] not in SPECIAL:
            continue
        words = [_STABILITY[r["stable"]] for r in (rows[max(i - 1, 0)], rows[min(i + 1, len(rows) - 1)])]
        change = words[0] if words[0] == words[1] else f"{words[0]} before, {words[1]} after"
        where = ""
        if row["kind"] == "contact":
            at = ", ".join(f"{s:.6g}" for s in row["shape"]["thickness_at"])
            where = f", thickness {row['shape']['thickness']:.10g} at s = {at}"
        if key.split(".")[-1].split("[")[0] in ("position", "length") and row["outputs"]:
            where += f"; end.force {_vec(row['outputs']['end.force'])}"  # the load held there: critical
        lines.append(f"  {row['kind']:8s} {key} = {row['parameters'][key]:.12g} ({change}{where})")
    return "\n".join(lines)


_STABILITY = {True: "stable", False: "unstable", None: "stability not assessed"}


def write_path(out_path: str, doc: dict[str, Any]) -> None:
    from valrod.io import output
    from valrod.io.files import write_text
    from valrod.studies.rod_rows import path_csv

    if out_path.endswith(".json"):
        write_text(out_path, output.to_json(doc) + "\n")
        return
    write_text(out_path, path_csv(doc))
