"""Build valrod's ahead-of-time compiled kernel module (run in a child process by ``aot``).

The module exports thin wrappers of the four kernel entry points with explicit
signatures (every argument passed, no defaults), so it contains the very numba code of
``integrate``, ``stability`` and ``topology``: the wrappers call the @njit
functions, which are compiled with their own flags (error_model="numpy", fastmath) and linked in. The code is
generated for this machine's CPU name and features, as numba's JIT does.

    python -c "...; from valrod.kernels.aot_build import main; main()" OUT_DIR MODULE_NAME KEY

writes MODULE_NAME<extension suffix> into OUT_DIR (a private temporary directory; the
caller moves the file into place). Exit status 0 on success, else 1 with one line on
stderr saying why.
"""

from __future__ import annotations

import signal
import sys
import tempfile
from typing import Any

# argument and result types of the exported wrappers ("A" layout arrays: any strides);
# the caller (valrod.kernels.compiled) passes float64 arrays, floats and ints exactly so
INTEGRATE = ("Tuple((f8[::1], i8, i8, i8))"
             "(f8[:], f8, f8, f8, f8, i8, f8, f8, f8[:], i8, i8, i8)")
SAMPLE = "Tuple((f8[:, ::1], i8))(f8[:], f8[:], f8, f8, f8, f8, i8)"
CONJUGATE_SWEEP = ("Tuple((i8, i8, f8[:, ::1], f8[::1], i8, i8))"
                   "(f8[:, :], f8[:], f8, f8, f8[:, :], f8, f8, f8, f8, i8, f8[:], f8[:], f8[:])")
WRITHE_SUM = "Tuple((f8, f8))(f8[:, :], f8[:], i8)"
BUILD_KEY = "i8()"


def _use_host_features() -> None:
    """Make the AOT code generator target this CPU's features, not only its model name
    (numba's JIT does the same; a virtual machine may lack features its model implies)."""
    from numba.core import codegen

    def host_features(self: Any) -> str:
        return str(self._get_host_cpu_features())

    codegen.AOTCPUCodegen._customize_tm_features = host_features  # type: ignore[method-assign]


def compile_module(out_dir: str, name: str, key: int) -> None:
    """Compile the kernel module ``name`` into ``out_dir``; ``build_key()`` returns key."""
    from numba.pycc import CC

    from valrod.kernels import integrate as k
    from valrod.kernels import stability as sk
    from valrod.kernels import topology as tk

    _use_host_features()
    cc = CC(name)
    cc.output_dir = out_dir
    cc.target_cpu = "host"

    @cc.export("integrate", INTEGRATE)
    def integrate(z0, s0, s1, st, alpha, ncol, rtol, atol, grid, ngrid, max_steps,  # type: ignore[no-untyped-def]
                  stcol):
        return k.integrate(z0, s0, s1, st, alpha, ncol, rtol, atol, grid, ngrid, max_steps, stcol)

    @cc.export("sample", SAMPLE)
    def sample(y0, s_out, st, alpha, rtol, atol, max_steps):  # type: ignore[no-untyped-def]
        return k.sample(y0, s_out, st, alpha, rtol, atol, max_steps)

    @cc.export("conjugate_sweep", CONJUGATE_SWEEP)
    def conjugate_sweep(starts, nodes, st, alpha, fields0, hscale, rtol, atol,  # type: ignore[no-untyped-def]
                        hmax, max_steps, trace_s, trace_delta, conj):
        return sk.conjugate_sweep(starts, nodes, st, alpha, fields0, hscale, rtol, atol, hmax,
                                  max_steps, trace_s, trace_delta, conj)

    @cc.export("writhe_sum", WRITHE_SUM)
    def writhe_sum(P, e, closure):  # type: ignore[no-untyped-def]
        return tk.writhe_sum(P, e, closure)

    @cc.export("build_key", BUILD_KEY)
    def build_key():  # type: ignore[no-untyped-def]
        return key

    cc.compile()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the build process (see the module docstring)."""
    args = sys.argv[1:] if argv is None else argv
    # Ctrl-C at the terminal reaches this process too: the parent decides what to do
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        out_dir, name, key = args[0], args[1], int(args[2])
        from valrod.kernels import aot as _aot

        ident = _aot.identity()
        if ident is None or (ident.name, ident.key) != (name, key):
            raise RuntimeError("the kernel sources or numba changed while the build started")
        tempfile.tempdir = out_dir  # the C compiler's scratch files stay in our directory
        compile_module(out_dir, name, key)
    except Exception as exc:  # noqa: BLE001 - one line for the parent, which falls back to numba
        text = " ".join(str(exc).split())[:300]
        sys.stderr.write(f"{type(exc).__name__}: {text}\n")
        return 1
    return 0
