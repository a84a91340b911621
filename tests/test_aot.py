"""Ahead-of-time compiled kernels (issue 8 item 5): the same results as numba's JIT, a warm
``valrod solve`` process that never imports numba, and a clean fallback to the JIT when the
module is damaged, stale or cannot be built.

Equivalence is to 1e-14 relative (normwise, per output array); the integer outputs (grid
length, rhs evaluations, status, sign changes, trace length) are equal. The two are not
bit-identical: the AOT code generator optimises the linked module once more, which under
fastmath reassociation changes a few sensitivity entries by ~4e-16 relative.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from valrod.equilibrium import shooting as sh
from valrod.kernels import aot as _aot
from valrod.kernels import compiled as _compiled
from valrod.kernels import integrate as jit
from valrod.kernels import stability as jit_sk
from valrod.studies.equilibria import solve  # Newton, then the twist path

SRC = str(Path(__file__).resolve().parents[1] / "src")
RTOL = 1e-14


@pytest.fixture(scope="module")
def native() -> Any:
    """The compiled module of this checkout (built here if missing)."""
    if _aot.forced_jit():
        pytest.skip("VALROD_JIT is set")
    reason = _aot.cannot_build(_aot._numba_cache.cache_dir())
    module = _aot.load()
    if module is None:
        pytest.skip(f"no compiled kernel module here: {reason or 'its build failed'}")
    return module


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != _aot.FORCE_JIT}
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


# The conjugate points are where Delta (a 6x6 determinant of Jacobi fields) changes sign,
# interpolated linearly between two steps: Delta is small there, so the rounding of the two
# compilations (their vectorisation differs by CPU: 7e-13 seen on an AVX-512 EPYC) is
# magnified by the cancellation. The interpolation's own error is O(h^2), far larger.
CONJUGATE_RTOL = 1e-11


def _close(a: np.ndarray, b: np.ndarray, rtol: float = RTOL) -> None:
    assert a.shape == b.shape
    if a.size == 0:
        return
    scale = max(float(np.max(np.abs(a))), 1e-300)
    assert float(np.max(np.abs(a - b))) <= rtol * scale, float(np.max(np.abs(a - b))) / scale


# real states: stable twisted shapes at st = 2 and 1.2, the planar shape at st = 4 (one
# conjugate point) and an unstable twisted one at st = 5
STATES = [(2.0, 1.0), (1.2, 2.5), (4.0, 0.0), (5.0, 0.3)]


@pytest.fixture(scope="module")
def equilibria() -> list[Any]:
    out = []
    for st, phi in STATES:
        eq = solve(st, 0.0)
        for p in np.linspace(phi / 6, phi, 6) if phi else []:
            eq = solve(st, float(p), guess=eq)
        assert eq.converged, eq.message
        out.append(eq)
    return out


def test_integrate_same_as_jit(native: Any, equilibria: list[Any]) -> None:
    for eq in equilibria:
        starts, nodes, o = np.ascontiguousarray(eq.node_states()), sh.uniform_nodes(eq.segments), eq.options
        for j in range(eq.segments):
            for ncol in (0, 7, 14):
                z0 = np.zeros(13 * (1 + ncol))
                z0[:13] = starts[j]
                for c in range(max(ncol - 1, 0)):
                    z0[13 + 13 * c + c] = 1.0
                g_jit, g_aot = np.empty(o.max_steps + 2), np.empty(o.max_steps + 2)
                args = (nodes[j], nodes[j + 1], eq.st, eq.alpha, ncol, o.rtol, o.atol)
                a = jit.integrate(z0, *args, g_jit, 0, o.max_steps, ncol - 1)
                b = native.integrate(z0, *args, g_aot, 0, o.max_steps, ncol - 1)
                assert a[1:] == b[1:] and a[3] == jit.STATUS_OK
                _close(a[0], b[0])
                _close(g_jit[:a[1]], g_aot[:b[1]])
                # replay mode on the adaptive grid
                ra = jit.integrate(z0, *args, g_jit[:a[1]].copy(), a[1], o.max_steps, ncol - 1)
                rb = native.integrate(z0, *args, g_jit[:a[1]].copy(), a[1], o.max_steps, ncol - 1)
                assert ra[1:] == rb[1:]
                _close(ra[0], rb[0])


def test_sample_same_as_jit(native: Any, equilibria: list[Any]) -> None:
    for eq in equilibria:
        o = eq.options
        s = np.linspace(0.0, 1.0, 41)
        y0 = eq.node_states()[0]
        a = jit.sample(y0, s, eq.st, eq.alpha, o.rtol, o.atol, o.max_steps)
        b = native.sample(y0, s, eq.st, eq.alpha, o.rtol, o.atol, o.max_steps)
        assert a[1] == b[1] == jit.STATUS_OK
        _close(a[0], b[0])


def test_conjugate_sweep_same_as_jit(native: Any, equilibria: list[Any],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweeps valrod.stability makes, run by both (one state has a conjugate point)."""
    from valrod import stability

    seen: list[int] = []

    def both(*args: Any) -> Any:
        outs = [np.empty_like(a) for a in args[10:]]
        a = jit_sk.conjugate_sweep(*args)
        b = native.conjugate_sweep(*args[:10], *outs)
        assert (a[0], a[1], a[4], a[5]) == (b[0], b[1], b[4], b[5])
        _close(a[2], b[2])
        _close(a[3], b[3])
        n = a[1]
        _close(args[10][:n], outs[0][:n])
        _close(args[11][:n], outs[1][:n])
        _close(args[12][:a[0]], outs[2][:a[0]], CONJUGATE_RTOL)
        seen.append(int(a[0]))
        return a

    monkeypatch.setattr(stability.kern, "conjugate_sweep", both)
    for eq in equilibria:
        stability.stability(eq)
    assert len(seen) == len(equilibria) and max(seen) >= 1  # a conjugate point was located


def test_writhe_sum_same_as_jit(native: Any, equilibria: list[Any]) -> None:
    from valrod.geometry.topology import E_X, sampling
    from valrod.kernels import topology as jit_tk

    for eq in equilibria:
        P = np.ascontiguousarray(eq.shape(sampling(128)).position)
        for closure in (0, 1, 2):
            a = jit_tk.writhe_sum(P, E_X, closure)
            b = native.writhe_sum(P, E_X, closure)
            assert abs(a[0] - b[0]) <= 1e-14 and abs(a[1] - b[1]) <= 1e-14
    assert np.isnan(native.writhe_sum(np.full((4, 3), np.nan), E_X, 1)[0])


def test_facade_converts_inputs_and_refuses_foreign_buffers(native: Any) -> None:
    if _compiled.backend() != "aot":
        pytest.skip("this process runs numba's JIT")
    y0 = [-12.0, 0.0, 0.0, 0.0, 0.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # a list
    states, status = _compiled.sample(y0, [0.0, 0.5], 2, 1, 1e-9, 1e-12, 1000)
    ref, _ = jit.sample(np.array(y0), np.array([0.0, 0.5]), 2.0, 1.0, 1e-9, 1e-12, 1000)
    assert status == 0 and np.array_equal(np.isnan(states), np.isnan(ref))
    _close(states, ref)
    with pytest.raises(TypeError, match="grid"):
        _compiled.integrate(np.array(y0), 0.0, 0.5, 2.0, 1.0, 0, 1e-9, 1e-12,
                            np.empty(10, dtype=np.float32), 0, 9)
    with pytest.raises(ValueError, match="z0"):
        _compiled.integrate(np.zeros((2, 13)), 0.0, 0.5, 2.0, 1.0, 0, 1e-9, 1e-12, np.empty(10), 0, 9)


_MODULES = """
import json, sys
from valrod.kernels import compiled as _compiled
from valrod import cli
sys.argv = ["valrod", "solve", "--st", "2", "--phi", "1"]
try:
    cli.main()
except SystemExit as exc:
    assert not exc.code, exc.code
print(json.dumps({"backend": _compiled.backend(), "modules": sorted(sys.modules)}))
"""


def _solve_process(**env: str) -> tuple[dict[str, Any], str]:
    p = subprocess.run([sys.executable, "-c", _MODULES], capture_output=True, text=True,
                       timeout=600, env=_env(**env))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1]), p.stderr


def test_warm_solve_process_never_imports_numba(native: Any) -> None:
    out, err = _solve_process()
    assert out["backend"] == "aot" and err == ""
    assert [m for m in out["modules"] if m.split(".")[0] in ("numba", "llvmlite")] == []
    assert "valrod.kernels.integrate" not in out["modules"]


def test_valrod_jit_forces_numba(native: Any) -> None:
    out, _ = _solve_process(VALROD_JIT="1")
    assert out["backend"] == "jit" and "numba" in out["modules"]


# ------------------------------------------------------------ damaged, stale, failed builds
@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private cache directory for _aot (no module in it yet), fresh load state."""
    d = tmp_path / "cache"
    d.mkdir()
    monkeypatch.setattr(_aot._numba_cache, "cache_dir", lambda: d)
    monkeypatch.setattr(_aot, "_search_dirs", lambda: [d])
    monkeypatch.setattr(_aot, "_state", {})
    monkeypatch.delenv(_aot.FORCE_JIT, raising=False)
    monkeypatch.setitem(_aot._numba_cache._state, "announced", False)
    monkeypatch.delenv("VALROD_WORKER", raising=False)
    return d


def test_damaged_module_is_removed_and_numba_used_when_no_build(cache: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    ident = _aot.identity()
    assert ident is not None
    bad = _aot.module_file(cache, ident)
    bad.write_bytes(b"\x7fELF garbage, not a shared library")
    monkeypatch.setattr(_aot, "cannot_build", lambda d: "no C compiler (test)")
    assert _aot.load() is None
    assert not bad.exists()  # removed, so a later run can build it
    assert capsys.readouterr().err == ""  # numba's JIT as before: its own note, if any


def test_stale_module_does_not_load(native: Any, tmp_path: Path) -> None:
    """A module built for other sources, put under the current name, is refused."""
    ident = _aot.identity()
    assert ident is not None
    stale = _aot.Identity(_aot.PREFIX + "0" * 16, ident.key + 1)
    path = tmp_path / (stale.name + ".so")
    shutil.copy(native.__file__, path)
    with pytest.raises(ImportError):
        _aot.import_module(path, stale)


def test_failed_build_is_recorded_once(cache: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    calls: list[int] = []

    def failing(work: Path, ident: _aot.Identity, timeout: float) -> None:
        calls.append(1)
        raise _aot.BuildFailed("linker exploded (test)")

    monkeypatch.setattr(_aot, "cannot_build", lambda d: None)
    monkeypatch.setattr(_aot, "_run_build", failing)
    assert _aot.load() is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "compiling kernels" in err[0] and "linker exploded" in err[1]
    ident = _aot.identity()
    assert ident is not None and _aot.marker_file(cache, ident).exists()
    assert not _aot.expects_native()
    monkeypatch.setattr(_aot, "_state", {})
    assert _aot.load() is None and calls == [1]  # not tried again
    assert list(cache.glob("*-build-*")) == []


def test_build_child_refuses_a_foreign_identity(tmp_path: Path) -> None:
    """The real build process checks that it compiles the sources it was asked for."""
    ident = _aot.Identity(_aot.PREFIX + "f" * 16, 1)
    with pytest.raises(_aot.BuildFailed, match="changed"):
        _aot._run_build(tmp_path, ident, timeout=300)


_CONCURRENT = textwrap.dedent("""
    import shutil, sys, time
    from pathlib import Path
    from valrod.kernels import aot as _aot
    cache, good, log, lock = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), sys.argv[4]
    ident = _aot.identity()
    def fake_compiler(work, ident, timeout):
        with open(log, "a") as fh:
            fh.write("build\\n")
        time.sleep(1.0)  # both processes are inside build() at once
        shutil.copy(good, work / (ident.name + ".so"))
    _aot._run_build = fake_compiler
    if lock == "nolock":
        import contextlib
        _aot._exclusive = lambda path: contextlib.nullcontext()
    path = _aot.build(cache, ident)
    print(_aot.import_module(path, ident).build_key() == ident.key)
""")


@pytest.mark.parametrize("lock", ["lock", "nolock"])
def test_concurrent_builds_are_safe(native: Any, tmp_path: Path, lock: str) -> None:
    """Two processes build at once (the compiler replaced by a copy of the real module):
    with the lock the second waits and builds nothing; without it both build and the
    file in place is still one whole module."""
    cache, log = tmp_path / "cache", tmp_path / "log"
    cache.mkdir()
    ident = _aot.identity()
    assert ident is not None
    (cache / (_aot.PREFIX + "0123456789abcdef.so")).write_bytes(b"an old key")
    cmd = [sys.executable, "-c", _CONCURRENT, str(cache), native.__file__, str(log), lock]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=_env()) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert [o.strip() for o, _ in outs] == ["True", "True"]
    builds = log.read_text().splitlines()
    assert len(builds) == (1 if lock == "lock" else 2)
    names = sorted(p.name for p in cache.iterdir())
    assert names == sorted([_aot.module_file(cache, ident).name]
                           + ([ident.name + ".lock"] if lock == "lock" else []))
