"""``valrod solve``: one equilibrium at (st, phi), or at an imposed torque or pull, with its
loads, topology, thickness and stability."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click

from valrod.cli.common import (
    ALPHA_HELP,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    FORCE_HELP,
    PHI_HELP,
    RADIUS_HELP,
    ST_HELP,
    check_out_path,
    fail_usage,
    plural,
    refuse_foreign,
    write_error,
)
from valrod.cli.params import ANGLE, REAL, Command, Count
from valrod.cli.problems import SET_HELP, run_solve


def _solver_options(segments: int | None, tol: float, rtol: float, max_iter: int = 40) -> Any:
    from valrod.equilibrium.solver import SolverOptions

    return SolverOptions(segments=segments, tol=tol, rtol=rtol, max_iter=max_iter)


@click.command(cls=Command)
@click.option("--st", type=REAL, default=None,
              help=ST_HELP + " [default: required, unless --P leaves st free]")
@click.option("--phi", type=ANGLE, default=None, help=PHI_HELP + " [default: 0, or free with --Q]")
@click.option("--P", "pull", type=REAL, default=None,
              help="Pull imposed at the sleeve, P = F1(1) + W(1) in L^2/EI, the force conjugate to st "
                   "(pull control: st is free and found; not with --st). The state returned is the one "
                   "of the slackening path at phi that is stable under pull control; with --Q too, the "
                   "crossing of Q nearest the entry of the equilibria at this pull, stable under both "
                   "loads if one is (docs/controls.md) [default: st imposed].")
@click.option("--Q", "torque", type=REAL, default=None,
              help="Torque imposed by the sleeve, M1 L/EI (torque control: phi is free and found; not "
                   "with --phi). The state returned is the one of the twist path that is stable under "
                   "torque control [default: phi imposed].")
@click.option("--alpha", type=REAL, default=1.0, help=ALPHA_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--shape", "shape_path", type=str, default=None, metavar="PATH",
              help="Write the shape to this CSV file: s (fraction of the rod length, 0..1), x, y, z "
                   "(/L), q0..q3 (Euler parameters), F1..F3 (L^2/EI), M1..M3 (L/EI), forces and "
                   "moments in the body frame. PATH.csv is used as given, any other name gets .csv "
                   "added; a directory (existing, or ending in /) gets shape.csv; not .json, not a "
                   "device; checked before solving; replaced whole or not at all [default: not "
                   "written].")
@click.option("--points", type=Count(2, 1_000_000), default=201,
              help="Number of points along the rod in the --shape file (a count).")
@click.option("--force", is_flag=True, help=FORCE_HELP)
@click.option("--segments", type=Count(1, 256), default=None,
              help="Shooting segments (a count) [default: chosen from the axial force].")
@click.option("--tol", type=REAL, default=1e-10,
              help="Newton tolerance on the end conditions and the unfolding term (scaled max-norm, "
                   "dimensionless, at most 1e-4).")
@click.option("--rtol", type=REAL, default=1e-10,
              help="Relative tolerance of the DOP853 integrator (dimensionless, at most 1e-4; atol is "
                   "1e-2 of it). The state found is re-integrated at rtol/100: where that residual is "
                   "above --tol, rtol is tightened (down to 4.4e-14, the output says so), and a --tol the "
                   "integrator cannot give at the state is refused.")
@click.option("--max-iter", type=Count(1, 1000), default=40,
              help="Newton iterations allowed per solve (a count).")
@click.option("--path", "along_path", is_flag=True,
              help="Reach phi along the slackening-twist path from phi = 0 directly (solve falls "
                   "back on it anyway when Newton from the planar shape fails).")
@click.option("--all", "list_all", is_flag=True,
              help="List every equilibrium at (st, phi) on the whole twist path (one 4 pi period of "
                   "configurations), each with its stability and where the path meets it.")
@click.option("--radius", type=REAL, default=None, help=RADIUS_HELP)
@click.option("--problem", "problem_path", default=None, metavar="FILE",
              help="Solve the rod problem of this file (TOML: any rod, any ends; docs/problems.md, "
                   "examples/) instead of the VAL elastica; with --set, --json and --segments only "
                   "[default: the VAL elastica at --st, --phi].")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help=SET_HELP + " With --problem [default: the file's values].")
def solve(st: float | None, phi: float | None, pull: float | None, torque: float | None, alpha: float,
          as_json: bool,
          shape_path: str | None, points: int, force: bool, segments: int | None, tol: float, rtol: float,
          max_iter: int, along_path: bool, list_all: bool, radius: float | None, problem_path: str | None,
          settings: tuple[str, ...]) -> int:
    """One equilibrium at (st, phi), or at (st, Q) with --Q: prints the torque Q, the axial
    force T, the pull P, the strain energy U and its stability.

    Newton starts from the planar buckled shape; if that fails, the equilibrium that a
    quasi-static twist from phi = 0 reaches first is found along the twist path (the
    output says so)."""
    from valrod.io import output
    from valrod.stability import summary

    if problem_path is not None or settings:
        _problem_only(problem_path, st, phi, pull, torque, shape_path, along_path, list_all, radius)
        return run_solve(str(problem_path), settings, as_json, segments or 8)
    shape_path = check_out_path("solve", shape_path, "shape.csv", sidecar=False)
    if shape_path is not None:
        refuse_foreign("solve", "--shape", [Path(shape_path)], force)
    control = "angle" if torque is None else "torque"
    feed = "length" if pull is None else "pull"
    _check_controls(st, phi, pull, torque, along_path, list_all)
    phi = 0.0 if phi is None else phi
    st = math.nan if st is None else st  # free under pull control (checked above)
    try:
        if radius is not None:
            from valrod.geometry.contact import check_radius

            check_radius(radius)
        options = _solver_options(segments, tol, rtol, max_iter)
        if list_all:
            found = _solve_all(st, phi, alpha, options, shape_path)
        else:
            eq = _solve_one(st, phi, pull, torque, alpha, along_path, options)
    except ValueError as exc:
        fail_usage("solve", str(exc))
        return EXIT_USAGE
    except RuntimeError as exc:
        click.echo(f"valrod solve: {exc}", err=True)
        return EXIT_FAILED
    if list_all:
        if as_json:
            click.echo(output.to_json({"st": st, "phi": phi, "alpha": alpha,
                                       "equilibria": [{**pe.to_dict(), **_topology_keys(pe.eq),
                                                       **_contact_keys(pe.eq, radius)}
                                                      for pe in found]}))
        else:
            click.echo(_describe_all(st, phi, alpha, found))
        return EXIT_OK
    if eq.success and shape_path:
        shape = eq.shape(points)
        try:
            output.write_shape_csv(shape_path, shape.s, shape.states)
        except OSError as exc:  # the disk, not the input: exit 1, earlier file unchanged
            click.echo(f"valrod solve: error: {write_error(exc, shape_path)}", err=True)
            return EXIT_FAILED
    if as_json:
        click.echo(output.to_json({**summary(eq), **_load_keys(eq, control, feed),
                                   **_topology_keys(eq),
                                   **_contact_keys(eq, radius)}))
    elif eq.success:
        click.echo(describe(eq, control, feed, radius))
        if shape_path:
            click.echo(f"shape written to {shape_path} ({plural(points, 'point')})")
    if not eq.success:
        click.echo(f"valrod solve: {eq.message}", err=True)
        return EXIT_FAILED
    return EXIT_OK


def _problem_only(problem_path: str | None, st: float | None, phi: float | None, pull: float | None,
                  torque: float | None, shape_path: str | None, along_path: bool, list_all: bool,
                  radius: float | None) -> None:
    """--problem takes the problem's own numbers: refuse the VAL controls with it."""
    if problem_path is None:
        fail_usage("solve", "--set needs --problem FILE")
    given = [name for name, v in (("--st", st), ("--phi", phi), ("--P", pull), ("--Q", torque),
                                  ("--shape", shape_path), ("--radius", radius)) if v is not None]
    given += [name for name, v in (("--path", along_path), ("--all", list_all)) if v]
    if given:
        fail_usage("solve", f"{', '.join(given)} cannot go with --problem (set the file's numbers with "
                            "--set KEY=VALUE)")


def _check_controls(st: float | None, phi: float | None, pull: float | None, torque: float | None,
                    along_path: bool, list_all: bool) -> None:
    """Exit 2 with one line if the controls given exclude each other, or st is missing."""
    if torque is not None and (phi is not None or along_path or list_all):
        given = "--phi" if phi is not None else ("--path" if along_path else "--all")
        fail_usage("solve", "--Q imposes the torque and leaves phi free: it cannot be combined "
                            f"with {given}")
    if pull is not None and (st is not None or along_path or list_all):
        given = {st is not None: "--st", along_path: "--path", list_all: "--all"}[True]
        fail_usage("solve", f"--P imposes the pull and leaves st free: it cannot be combined with {given}")
    if st is None and pull is None:
        fail_usage("solve", "--st is required (or --P, the pull, to leave st free)")


def _solve_one(st: float, phi: float, pull: float | None, torque: float | None, alpha: float,
               along_path: bool, options: Any) -> Any:
    """The one equilibrium of the controls given (st nan under pull control), within tol."""
    from valrod.studies.equilibria import solve as solve_equilibrium

    if pull is not None and torque is not None:
        from valrod.studies.controls import solve_at_loads

        eq = solve_at_loads(pull, torque, alpha, options=options)
    elif pull is not None:
        from valrod.studies.controls import solve_at_pull

        eq = solve_at_pull(pull, phi, alpha, options=options)
    elif torque is not None:
        from valrod.studies.controls import solve_at_torque

        eq = solve_at_torque(st, torque, alpha, options=options)
    elif along_path:
        from valrod.studies.equilibria import first_on_twist_path

        eq = first_on_twist_path(st, phi, alpha, options=options).eq
    else:
        eq = solve_equilibrium(st, phi, alpha, options=options)
    return _within_tol(eq, pull, torque, st, phi, alpha)


def _solve_all(st: float, phi: float, alpha: float, options: Any, shape_path: str | None) -> list[Any]:
    """Every equilibrium at (st, phi) on the twist path (--all), each within tol."""
    from dataclasses import replace

    from valrod.studies.equilibria import solve_all

    found = solve_all(st, phi, alpha, options=options)
    if shape_path:
        raise ValueError("--shape writes one state; it cannot be combined with --all")
    return [replace(pe, eq=_within_tol(pe.eq)) for pe in found]

def _within_tol(eq: Any, pull: float | None = None, torque: float | None = None, st: float = math.nan,
               phi: float = 0.0, alpha: float = 1.0) -> Any:
    """eq, or eq computed again with a tighter rtol, whose residual re-integrated is within
    tol (``solver.reach_tolerance``); under load control the whole solve is repeated, so
    that the loads stay imposed. ValueError where the integrator cannot give tol."""
    from valrod.equilibrium.solver import reach_tolerance
    from valrod.studies import controls

    if pull is not None and torque is not None:
        return reach_tolerance(eq, lambda o, _: controls.solve_at_loads(pull, torque, alpha, options=o))
    if pull is not None:
        return reach_tolerance(eq, lambda o, _: controls.solve_at_pull(pull, phi, alpha, options=o))
    if torque is not None:
        return reach_tolerance(eq, lambda o, _: controls.solve_at_torque(st, torque, alpha, options=o))
    return reach_tolerance(eq)


def _load_keys(eq: Any, control: str, feed: str) -> dict[str, Any]:
    """P and U of a state for --json (null where undefined), and under torque or pull
    control the controls and the stability under them."""
    from valrod.equilibrium.loads import pull, strain_energy
    from valrod.stability import stability_under

    ok = eq.success and eq.T == eq.T
    keys: dict[str, Any] = {"P": pull(eq) if ok else None, "U": strain_energy(eq) if eq.success else None}
    if (control, feed) != ("angle", "length"):
        cs = stability_under(eq, control, feed) if ok else None
        keys.update({"control": control, "feed": feed, "stable_under_control": cs.stable if cs else None,
                     "stability_under_control": cs.message if cs else None})
    return keys


def _topology_keys(eq: Any) -> dict[str, float | None]:
    """Tw, Wr, Lk of a state for --json (null where undefined: not an equilibrium, or a
    centreline that passes through itself)."""
    from valrod.geometry.topology import topology

    if not eq.success:
        return {"Tw": None, "Wr": None, "Lk": None}
    return topology(eq).to_dict()


def _contact_keys(eq: Any, radius: float | None) -> dict[str, Any]:
    """thickness (and with a radius, whether the rod overlaps itself) for --json; null
    where undefined (not an equilibrium)."""
    from valrod.geometry.contact import thickness

    keys: dict[str, Any] = {"thickness": None, "thickness_kind": None, "thickness_s1": None,
                            "thickness_s2": None}
    th = thickness(eq) if eq.success else None
    if th is not None:
        keys.update(th.to_dict())
    if radius is not None:
        keys["radius"] = radius
        keys["penetrating"] = None if th is None else bool(th.value < radius)
    return keys


def _contact_line(eq: Any, radius: float | None) -> str:
    from valrod.geometry.contact import thickness

    th = thickness(eq)
    if not math.isfinite(th.value):
        return "  thickness: unbounded (the straight rod)" + (
            f"\n  a rod of radius {radius:g} L does not touch itself" if radius is not None else "")
    if th.kind == "pair":
        where = (f"half the distance of the closest points s = {th.s1:.10g} and {th.s2:.10g} "
                 f"(fractions of the rod's length), whose chord is normal to the rod at both")
    else:
        where = f"the local radius of curvature at s = {th.s1:.10g} (a fraction of the rod's length)"
    line = f"  thickness (/L) = {th.value:.10g}: {where}"
    if radius is not None:
        touch = ("overlaps itself" if th.value < radius else
                 "does not touch itself" if th.value > radius else "touches itself")
        line += f"\n  a rod of radius {radius:g} L {touch}"
    return line


def _topology_line(eq: Any) -> str:
    from valrod.geometry.topology import topology

    t = topology(eq)
    if t.crossing:
        wr = "undefined (the centreline passes through itself)"
        return f"  Tw (twist, turns) = {t.Tw:.10g}, Wr (writhe) {wr}"
    note = "" if t.converged else f" (Wr to {t.Wr_error:.1e} only)"
    return (f"  Tw (twist, turns) = {t.Tw:.10g}, Wr (writhe) = {t.Wr:.10g}, "
            f"Lk = Tw + Wr = {t.Lk:.10g}{note}")


def _load_lines(eq: Any) -> list[str]:
    from valrod.equilibrium.loads import pull, strain_energy

    return [f"  P (pull, -dU/dst, L^2/EI)  = {pull(eq):.12g}",
            f"  U (strain energy, L/EI)    = {strain_energy(eq):.12g}"]


def describe(eq: Any, control: str = "angle", feed: str = "length", radius: float | None = None) -> str:
    from valrod.stability import stability_of, stability_under

    if control == "torque" and feed == "pull":
        lines = [f"VAL elastica at P = {eq.reached.get('P_imposed', math.nan):g} and Q = "
                 f"{eq.reached.get('Q_imposed', eq.Q):g} imposed (pull and torque control), alpha = "
                 f"{eq.alpha:g}: st = {eq.st:.12g}, phi = {eq.phi:.12g} rad"]
    elif control == "torque":
        lines = [f"VAL elastica at st = {eq.st:g}, Q = {eq.reached.get('Q_imposed', eq.Q):g} imposed "
                 f"(torque control), alpha = {eq.alpha:g}: phi = {eq.phi:.12g} rad"]
    elif feed == "pull":
        lines = [f"VAL elastica at P = {eq.reached.get('P_imposed', math.nan):g} imposed (pull control), "
                 f"phi = {eq.phi:g} rad, alpha = {eq.alpha:g}: st = {eq.st:.12g}"]
    else:
        lines = [f"VAL elastica at st = {eq.st:g}, phi = {eq.phi:g} rad, alpha = {eq.alpha:g}"]
    lines.append(f"  Q (torque, M1 L/EI)        = {eq.Q:.12g}")
    if eq.T == eq.T:
        lines.append(f"  T (axial force, F1 L^2/EI) = {eq.T:.12g}")
        lines += _load_lines(eq)
        lines.append(_topology_line(eq))
        lines.append(_contact_line(eq, radius))
        if (control, feed) != ("angle", "length"):
            cs = stability_under(eq, control, feed)
            word, detail = _stable_word(cs.stable), cs.message
            if detail.startswith(word + ": "):
                detail = detail[len(word) + 2:]
            how = ("pull and torque control (P and Q imposed)" if control == "torque" and feed == "pull"
                   else "torque control (st and Q imposed)" if control == "torque"
                   else "pull control (P and phi imposed)")
            lines.append(f"  {word} under {how}: {detail}")
        word, detail = _stable_word(stability_of(eq).stable), stability_of(eq).message
        if detail.startswith(word + ": "):  # the word once: "stable (...): no conjugate point"
            detail = detail[len(word) + 2:]
        lines.append(f"  {word} (st and phi imposed): {detail}")
        lines.append(f"  residual {eq.residual:.1e}, unfolding {eq.unfolding:.1e}, "
                     f"{plural(eq.iterations, 'Newton iteration')}, {plural(eq.segments, 'segment')}")
        if eq.message != "converged":
            lines.append(f"  note: {eq.message}")
    else:
        lines.append("  T (axial force)            = not determined")
        lines.append(_topology_line(eq))
        lines.append(_contact_line(eq, radius))
        lines.append(f"  {eq.message}")
    return "\n".join(lines)


def _stable_word(stable: bool | None) -> str:
    return {True: "stable", False: "unstable", None: "stability undecided"}[stable]


def _describe_all(st: float, phi: float, alpha: float, found: list[Any]) -> str:
    lines = [f"VAL elastica at st = {st:g}, phi = {phi:g} rad, alpha = {alpha:g}: "
             f"{plural(len(found), 'equilibrium', 'equilibria')} on the twist path (one 4 pi period, "
             "in path order)"]
    lines.append(f"  {'Q':>18}{'T':>18}  {'stability':<12}{'path phi':>12}{'arclength':>11}")
    for pe in found:
        T = f"{pe.eq.T:>18.12g}" if pe.eq.T == pe.eq.T else f"{'not determined':>18}"
        lines.append(f"  {pe.eq.Q:>18.12g}{T}  {_stable_word(pe.stable):<12}"
                     f"{pe.path_phi:>12.6f}{pe.arclength:>11.4f}")
    lines.append("  path phi: the twist (phi + 4 pi k) at which the path from the planar shape "
                 "meets the state; arclength: where along the path (dimensionless)")
    return "\n".join(lines)
