"""Issue 8, "no silent wrong answers": non-finite numbers never reach a kernel, and every
kernel failure is a status that its caller reports.

A NaN guess used to make the integrator's step NaN and loop for ever inside compiled code
(deaf to Ctrl-C, so no in-process alarm can stop it). Every case that could hang therefore
runs in one child process, each call under ``faulthandler.dump_traceback_later``: a C
watchdog thread that ends the child even while it is stuck in numba. The child reports one
JSON line per case; a case that hangs (or never ran) fails its test here.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import valrod
from valrod.equilibrium.solver import Equilibrium, SolverOptions, Status, _failure_advice
from valrod.kernels import integrate as kern
from valrod.paths.branch import Branch
from valrod.paths.continuation import ContinuationOptions
from valrod.studies.equilibria import solve  # Newton, then the twist path

BAD = {"nan": math.nan, "+inf": math.inf, "-inf": -math.inf, "1e150": 1e150}
# positions in the st = 2, phi = 1 unknowns (3 segments): F1(0), M2(0), q0 and x of node 2,
# F3 of node 3
POSITIONS = {"F1(0)": 0, "M2(0)": 4, "q0@2": 12, "x@2": 16, "F3@3": 21}
CASE_LIMIT = 5.0  # seconds per case in the child (milliseconds, one ~0.3 s; a hang is for ever)

CHILD = textwrap.dedent(r'''
    import faulthandler, json, math, sys, time
    import numpy as np
    from dataclasses import replace
    from valrod.kernels import compiled as kern, integrate as jit
    from valrod.equilibrium import shooting as sh
    from valrod.paths.branch import Branch
    from valrod.equilibrium.solver import SolverOptions
    from valrod.studies.equilibria import solve  # Newton, then the twist path
    from valrod.stability import stability
    from valrod.studies.loading import _stability_of

    LIMIT = float(sys.argv[1])
    BAD = {"nan": math.nan, "+inf": math.inf, "-inf": -math.inf, "1e150": 1e150}
    POS = json.loads(sys.argv[2])

    # warm-up, not timed: load (or compile) every kernel the cases use
    eq = solve(2.0, 1.0)
    assert eq.converged and eq.segments == 3, eq.message
    solve(2.0, 1.05, guess=eq, options=SolverOptions(segments=4))
    eq.shape(5)
    stability(eq)

    def report(name, fn):
        print(json.dumps({"start": name}), flush=True)
        faulthandler.dump_traceback_later(LIMIT, exit=True)
        t0 = time.perf_counter()
        try:
            out = fn()
        except Exception as exc:
            out = {"exception": type(exc).__name__, "message": str(exc)}
        faulthandler.cancel_dump_traceback_later()
        out["seconds"] = time.perf_counter() - t0
        print(json.dumps({"case": name, **out}), flush=True)

    def eq_out(e):
        return {"status": e.status.name, "success": e.success, "message": e.message}

    def corrupt(v, k):
        u = eq.unknowns.copy()
        u[k] = v
        return replace(eq, unknowns=u)

    for vname, v in BAD.items():
        for pname, k in POS.items():
            report(f"guess {vname} {pname}", lambda: eq_out(solve(2.0, 1.0, guess=corrupt(v, k))))
            report(f"guess-remesh {vname} {pname}", lambda: eq_out(
                solve(2.0, 1.0, guess=corrupt(v, k), options=SolverOptions(segments=5))))

    def branch_with(column, v):
        cols = {c: np.array([x]) for c, x in [("step", 0.0), ("arclength", 0.0), ("phi", 1.0),
                ("st", 2.0), ("Q", eq.Q), ("T", eq.T), ("iterations", 5.0), ("step_size", 0.1),
                ("stable", 1.0), ("stable_fold_rule", 1.0), ("segments", 3.0)]}
        cols["special"] = np.array([""], dtype=object)
        u = eq.unknowns.copy()
        if column == "unknowns":
            u[4] = v
        else:
            cols[column] = np.array([v])
        return Branch(parameter="phi", alpha=1.0, columns=cols, unknowns=[u], special_points=[])

    for vname, v in BAD.items():
        for column in ("unknowns", "st", "phi", "segments"):
            report(f"row {vname} {column}", lambda: eq_out(branch_with(column, v).equilibrium(0)))

    def shape_of(v, k):
        e = corrupt(v, k)
        s = e.shape(11)
        return {"finite": bool(np.all(np.isfinite(s.states)))}

    def stability_of(v, k):
        value, status = _stability_of(corrupt(v, k))
        return {"stable": None if math.isnan(value) else value, "status": status}

    def remesh(v, k):
        u = sh.remesh(corrupt(v, k).unknowns, 2.0, 1.0, 3, 5, SolverOptions().integration)
        return {"finite": bool(np.all(np.isfinite(u)))}

    for vname, v in BAD.items():
        for pname, k in POS.items():
            report(f"shape {vname} {pname}", lambda: shape_of(v, k))
            report(f"stability {vname} {pname}", lambda: stability_of(v, k))
            report(f"remesh {vname} {pname}", lambda: remesh(v, k))

    # the kernels themselves (as valrod runs them: _compiled), no boundary check in front
    def z_planar(ncol=0):
        z = np.zeros(kern.N * (1 + ncol))
        z[:kern.N] = eq.node_states()[0]
        return z

    def integrate(z, st=2.0, alpha=1.0, ncol=0, grid=None, ngrid=0):
        g = np.empty(50_002) if grid is None else grid
        _, _, _, status = kern.integrate(z, 0.0, 1.0 / 3, st, alpha, ncol, 1e-10, 1e-12, g, ngrid,
                                         50_000, ncol - 1)
        return {"status": int(status)}

    for vname, v in BAD.items():
        for i in (0, 4, 6, 10):
            z = z_planar(); z[i] = v
            report(f"integrate {vname} state[{i}]", lambda: integrate(z))
        z = z_planar(7); z[kern.N + 3] = v
        report(f"integrate {vname} sensitivity", lambda: integrate(z, ncol=7))
        report(f"integrate {vname} st", lambda: integrate(z_planar(), st=v))
        report(f"integrate {vname} alpha", lambda: integrate(z_planar(), alpha=v))
        grid = np.linspace(0.0, 1.0 / 3, 9); grid[4] = v
        report(f"replay {vname} grid", lambda: integrate(z_planar(), grid=grid, ngrid=9))
        y0 = eq.node_states()[0].copy(); y0[4] = v
        report(f"sample {vname}", lambda: {"status": int(kern.sample(
            y0, np.array([0.0, 0.1, 0.2]), 2.0, 1.0, 1e-10, 1e-12, 1000)[1])})
        starts = np.ascontiguousarray(eq.node_states()); starts[1, 3] = v
        report(f"sweep {vname}", lambda: {"status": int(kern.conjugate_sweep(
            starts, sh.uniform_nodes(3), 2.0, 1.0, np.eye(13, 5), 1.0, 1e-10, 1e-12, 0.03, 50_000,
            np.empty(50_001), np.empty(50_001), np.empty(kern.MAX_CONJUGATE))[5])})

    z = z_planar(); z[6:10] = 0.0
    report("integrate zero quaternion", lambda: integrate(z))
    report("integrate st = 0", lambda: integrate(z_planar(7), st=0.0, ncol=7))
    z = z_planar(); z[0:6] = 1e200
    report("integrate overflowing derivatives", lambda: integrate(z))

    def step(h, z=None):
        z = z_planar() if z is None else z
        nz = kern.N
        K = np.empty((13, nz)); ztmp = np.empty(nz); znew = np.empty(nz)
        e5 = np.empty(kern.N); e3 = np.empty(kern.N); sc = np.empty(kern.N)
        jit.aug_rhs(z, 2.0, 1.0, 0, K[0], -1)
        s, hnext, nfev, status = jit.accepted_step(z, 0.0, 1.0, h, 2.0, 1.0, 0, nz, K, ztmp, znew,
                                                    1e-10, 1e-12, e5, e3, sc, 1e-14, -1)
        return {"status": int(status)}

    step(0.1)  # warm-up, not timed: these two are numba's (the kernels above may not be)
    for hname, h in {"nan": math.nan, "+inf": math.inf, "zero": 0.0, "negative": -1e-3,
                     "subnormal": 5e-324, "below min_step": 1e-15}.items():
        report(f"step {hname}", lambda: step(h))
    z = z_planar(); z[0:6] = 1e153  # finite derivatives whose stages overflow
    report("step error norm non-finite", lambda: step(0.1, z))
    print(json.dumps({"done": True}), flush=True)
''')


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(valrod.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(scope="module")
def child() -> dict[str, dict]:
    """Run every hang-prone case in one child process; results by case name."""
    try:
        p = subprocess.run([sys.executable, "-c", CHILD, str(CASE_LIMIT), json.dumps(POSITIONS)],
                           capture_output=True, text=True, timeout=600, env=_env())
        stdout, stderr = p.stdout, p.stderr
    except subprocess.TimeoutExpired as exc:  # the warm-up itself hung
        stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        stderr = "child timed out"
    results: dict[str, dict] = {}
    last = None
    for line in stdout.splitlines():
        d = json.loads(line)
        if "start" in d:
            last = d["start"]
        elif "case" in d:
            results[d["case"]] = d
    if last is not None and last not in results:
        results[last] = {"hung": True, "stderr": stderr[-2000:]}
    results["_stderr"] = {"text": stderr[-3000:]}
    return results


def _case(child: dict[str, dict], name: str) -> dict:
    assert name in child, f"case {name!r} never ran; child stderr:\n{child['_stderr']['text']}"
    r = child[name]
    assert not r.get("hung"), f"case {name!r} hung (> {CASE_LIMIT} s):\n{r['stderr']}"
    return r


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("where", POSITIONS)
@pytest.mark.parametrize("kind", ["guess", "guess-remesh"])
def test_bad_guess_is_a_failure_status(child, kind, value, where):
    r = _case(child, f"{kind} {value} {where}")
    assert "exception" not in r, r
    assert not r["success"], r
    if value != "1e150":
        assert r["status"] == "BAD_GUESS" and "non-finite" in r["message"], r
    assert "planar start" not in r["message"]


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("column", ["unknowns", "st", "phi", "segments"])
def test_bad_branch_row_is_a_failure_or_value_error(child, value, column):
    r = _case(child, f"row {value} {column}")
    if column == "unknowns":
        assert "exception" not in r and not r["success"], r
    elif value == "1e150":  # finite, but out of range for each of them
        assert r.get("exception") == "ValueError" and column in r["message"], r
    else:
        assert r.get("exception") == "ValueError" and column in r["message"], r
        assert "non-finite" in r["message"] or "finite" in r["message"]


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("where", POSITIONS)
def test_shape_of_a_corrupted_equilibrium_reports_failure(child, value, where):
    r = _case(child, f"shape {value} {where}")
    # a NaN/inf anywhere, or 1e150 in a force or moment, is an error; 1e150 in q0 is a
    # legitimate (unnormalised) quaternion and 1e150 in x is a finite (absurd) position
    if value == "1e150" and where in ("q0@2", "x@2"):
        assert r.get("exception") == "IntegrationError" or r.get("finite") is True, r
    else:
        assert r.get("exception") == "IntegrationError", r
        assert "cannot compute the shape" in r["message"], r


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("where", POSITIONS)
def test_stability_of_a_corrupted_equilibrium_says_why(child, value, where):
    r = _case(child, f"stability {value} {where}")
    assert "exception" not in r, r
    if r["status"] not in ("stable", "unstable", "marginal", "undecided"):
        assert r["status"].startswith("failed: ") and len(r["status"]) > 20, r
        assert r["stable"] is None
    if value != "1e150":
        assert r["status"].startswith("failed: ") and r["stable"] is None, r


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("where", POSITIONS)
def test_remesh_propagates_failure(child, value, where):
    r = _case(child, f"remesh {value} {where}")
    if value != "1e150" or where not in ("q0@2", "x@2"):
        assert r.get("exception") == "IntegrationError", r
    else:
        assert r.get("exception") == "IntegrationError" or r.get("finite") is True, r


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("what", ["state[0]", "state[4]", "state[6]", "state[10]", "sensitivity",
                                  "st", "alpha"])
def test_integrate_refuses_non_finite_input(child, value, what):
    r = _case(child, f"integrate {value} {what}")
    assert "exception" not in r, r
    if value == "1e150" and what in ("state[6]", "state[10]", "sensitivity"):
        pass  # an unnormalised quaternion, a far-away x, a scaled linear field: all legitimate
    else:
        assert r["status"] != kern.STATUS_OK, r
    if value != "1e150":
        assert r["status"] == kern.STATUS_BAD_INPUT, r


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("what", ["replay", "sample", "sweep"])
def test_other_kernels_refuse_non_finite_input(child, value, what):
    name = {"replay": f"replay {value} grid", "sample": f"sample {value}", "sweep": f"sweep {value}"}[what]
    r = _case(child, name)
    assert "exception" not in r, r
    if value != "1e150" or what != "replay":
        assert r["status"] != kern.STATUS_OK, r
    if value != "1e150" and what != "replay":
        assert r["status"] == kern.STATUS_BAD_INPUT, r


@pytest.mark.parametrize("name, expected", [
    ("integrate zero quaternion", {kern.STATUS_BAD_INPUT}),
    ("integrate st = 0", {kern.STATUS_NOT_FINITE}),  # was a ZeroDivisionError (1 / st)
    ("integrate overflowing derivatives", {kern.STATUS_NOT_FINITE}),
    ("step nan", {kern.STATUS_BAD_STEP}),
    ("step +inf", {kern.STATUS_BAD_STEP}),
    ("step zero", {kern.STATUS_STEP_TOO_SMALL}),
    ("step negative", {kern.STATUS_STEP_TOO_SMALL}),
    ("step subnormal", {kern.STATUS_STEP_TOO_SMALL}),
    ("step below min_step", {kern.STATUS_STEP_TOO_SMALL}),
    ("step error norm non-finite", {kern.STATUS_NOT_FINITE}),
])
def test_kernels_return_a_status_for_bad_states_and_steps(child, name, expected):
    r = _case(child, name)
    assert "exception" not in r, r
    assert r["status"] in expected, (r, kern.status_message(r["status"]))


def test_child_ran_to_the_end(child):
    assert "done" not in child  # results are keyed by case; the sentinel is not a case
    assert all(not r.get("hung") for r in child.values()), child["_stderr"]["text"]


# ----------------------------------------------------------------- options: bad input


SOLVER_FIELDS = ["tol", "rtol", "atol", "freeze_below", "max_iter", "max_steps", "segments"]
CONT_FIELDS = ["step", "min_step", "max_step", "max_dlam", "max_turn", "locate_tol", "max_points",
               "target_iterations"]


@pytest.mark.parametrize("value", BAD.values(), ids=list(BAD))
@pytest.mark.parametrize("name", SOLVER_FIELDS)
def test_solver_options_refuse_non_finite_or_absurd_values(name, value):
    if value == 1e150 and name == "freeze_below":
        # a huge freeze_below only freezes the grid at once: harmless, accepted
        assert SolverOptions(freeze_below=value).freeze_below == value
        return
    with pytest.raises(ValueError, match=name):
        SolverOptions(**{name: value})


@pytest.mark.parametrize("value", BAD.values(), ids=list(BAD))
@pytest.mark.parametrize("name", CONT_FIELDS)
def test_continuation_options_refuse_non_finite_or_absurd_values(name, value):
    if value == 1e150 and name in ("max_step", "max_dlam", "max_turn", "locate_tol"):
        # a huge cap is only no cap: accepted
        assert getattr(ContinuationOptions(**{name: value}), name) == value
        return
    with pytest.raises(ValueError, match=name):
        ContinuationOptions(**{name: value})


@pytest.mark.parametrize("name", ["max_iter", "max_steps", "segments", "max_points"])
@pytest.mark.parametrize("value", [True, 3.0, 2.5, "3"])
def test_integer_options_are_integers_not_bools_or_floats(name, value):
    cls = ContinuationOptions if name == "max_points" else SolverOptions
    with pytest.raises(ValueError, match=name):
        cls(**{name: value})


def test_numpy_integers_and_floats_are_accepted_and_normalised():
    o = SolverOptions(max_iter=np.int64(12), segments=np.int32(4), max_steps=np.int16(1000),
                      tol=np.float32(1e-8), rtol=np.float64(1e-10))
    assert type(o.max_iter) is int and o.max_iter == 12 and type(o.segments) is int
    assert type(o.max_steps) is int and type(o.tol) is float
    c = ContinuationOptions(max_points=np.int64(5), step=np.float32(0.1))
    assert type(c.max_points) is int and c.max_points == 5 and type(c.step) is float


@pytest.mark.parametrize("name", ["tol", "rtol", "atol"])
def test_bool_tolerances_are_refused(name):
    with pytest.raises(ValueError, match=name):
        SolverOptions(**{name: True})


@pytest.mark.parametrize("kwargs, word", [
    ({"bounds": (math.nan, 1.0)}, "bounds"),
    ({"bounds": (0.0, math.nan)}, "bounds"),
    ({"milestones": (1.0, math.nan)}, "milestones"),
    ({"stop_at_planar": (math.inf,)}, "stop_at_planar"),
    ({"max_force": math.nan}, "max_force"),
    ({"max_force": -1.0}, "max_force"),
])
def test_continuation_bounds_and_marks_are_checked(kwargs, word):
    with pytest.raises(ValueError, match=word):
        ContinuationOptions(**kwargs)


def test_infinite_bounds_and_force_are_still_allowed():
    c = ContinuationOptions(bounds=(-math.inf, math.inf), max_force=math.inf)
    assert c.bounds == (-math.inf, math.inf)


# ----------------------------------------------------------------- messages


def test_tolerance_below_round_off_is_bad_input_that_says_so():
    with pytest.raises(ValueError, match="round-off"):
        SolverOptions(tol=1e-30)
    with pytest.raises(ValueError, match="round-off"):
        SolverOptions(rtol=1e-30)


def test_tolerance_below_round_off_on_the_command_line():
    p = subprocess.run([sys.executable, "-m", "valrod.cli", "solve", "--st", "2", "--phi", "1",
                        "--tol", "1e-30"], capture_output=True, text=True, timeout=120, env=_env())
    assert p.returncode == 2, p.stderr
    assert "round-off" in p.stderr and "planar start" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("st", [1e300, 1e5])
def test_huge_st_is_bad_input_with_its_range(st):
    with pytest.raises(ValueError, match=r"st .*<= 10000") as exc:
        solve(st, 1.0)
    assert "straight" not in str(exc.value)


@pytest.mark.parametrize("phi", [1e150, -1e5])
def test_huge_phi_is_bad_input_with_its_range(phi):
    with pytest.raises(ValueError, match=r"phi .*10000"):
        solve(2.0, phi)


def _failed(status: Status, residual: float, tol: float = 1e-10, message: str = "") -> Equilibrium:
    return Equilibrium(st=2.0, phi=1.0, alpha=1.0, Q=0.0, T=0.0, status=status,
                       message=message or status.value, residual=residual, unfolding=0.0,
                       iterations=7, segments=3, unknowns=np.zeros(32),
                       options=SolverOptions(tol=tol))


@pytest.mark.parametrize("status", [Status.STALLED, Status.MAX_ITERATIONS])
def test_a_residual_stuck_at_round_off_says_so_not_planar_start(status):
    msg = _failure_advice(_failed(status, 3e-14, tol=1e-15), had_guess=False)
    assert "round-off" in msg and "planar start" not in msg and "1e-15" in msg


def test_a_residual_far_from_zero_keeps_the_path_advice():
    msg = _failure_advice(_failed(Status.STALLED, 0.3), had_guess=False)
    assert "twist path" in msg and "round-off" not in msg


def test_integration_failure_names_the_kernel_cause():
    detail = f"{kern.status_message(kern.STATUS_TOO_MANY_STEPS)} on segment 2 of 3"
    msg = _failure_advice(_failed(Status.INTEGRATION_FAILED, math.inf, message=detail), had_guess=True)
    assert detail in msg and "planar start" not in msg


def test_one_table_of_kernel_statuses():
    names = [n for n in dir(kern) if n.startswith("STATUS_") and n != "STATUS_MESSAGES"]
    codes = {getattr(kern, n) for n in names}
    assert len(codes) == len(names)  # distinct
    assert codes == set(kern.STATUS_MESSAGES)
    assert all(kern.status_message(c) for c in codes)
    assert "unknown" in kern.status_message(99)
    import valrod.equilibrium.shooting
    import valrod.stability

    for mod in (valrod.equilibrium.shooting, valrod.stability):  # no private tables of their own
        src = Path(mod.__file__).read_text()
        assert "too many integration steps" not in src and "step size underflow" not in src


# ----------------------------------------------------------------- branch files


def _branch(stability_status: bool = True) -> Branch:
    cols = {c: np.array([0.0, 1.0]) for c in ("step", "arclength", "phi", "Q", "T", "iterations",
                                              "step_size", "stable_fold_rule")}
    cols["st"] = np.array([2.0, 2.0])
    cols["segments"] = np.array([1.0, 1.0])
    cols["stable"] = np.array([1.0, math.nan])
    cols["special"] = np.array(["", ""], dtype=object)  # a marked row needs its special point
    if stability_status:
        cols["stability_status"] = np.array(["stable", "failed: the sweep, with a comma"], dtype=object)
    return Branch(parameter="phi", alpha=1.0, columns=cols, unknowns=[np.zeros(6), np.ones(6)],
                  special_points=[])


def test_stability_status_round_trips_through_csv(tmp_path):
    path, _ = _branch().to_csv(tmp_path / "b.csv")
    back = Branch.read_csv(path)
    assert list(back.stability_status) == ["stable", "failed: the sweep, with a comma"]
    assert back.stable[0] == 1.0 and math.isnan(back.stable[1])


def test_branch_files_without_stability_status_still_load(tmp_path):
    path, _ = _branch(stability_status=False).to_csv(tmp_path / "old.csv")
    # an old file: drop the column entirely, as files written before it existed
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    j = header.index("stability_status")
    path.write_text("\n".join(",".join(c for k, c in enumerate(line.split(",")) if k != j)
                              for line in lines) + "\n")
    back = Branch.read_csv(path)
    assert "stability_status" in back.columns and list(back.stability_status) == ["", ""]
    np.testing.assert_array_equal(back.unknowns[1], np.ones(6))


def test_branch_equilibrium_refuses_a_bad_row_index():
    with pytest.raises(ValueError, match="row"):
        _branch().equilibrium(5)
