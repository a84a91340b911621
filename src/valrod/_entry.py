"""The ``valrod`` command (and ``python -m valrod``): BLAS on one thread, then the CLI.

valrod's matrices are small (``valrod.kernels.blas``), so in its own process OpenBLAS's threads
buy nothing; started one per core when numpy loads, they cost ~0.1 s of CPU and some
wall time of every command on a loaded machine. Before numpy is imported the thread
counts can simply be set: the variables below are set to 1 unless the user has set one
of them (then the user's choice holds and ``valrod.kernels.blas`` limits the threads per solve).
Child processes (pool workers) inherit them.
"""

from __future__ import annotations

import os
import sys

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def pin_blas_threads() -> bool:
    """Set the BLAS thread counts to 1 if numpy is not loaded yet and the user set none;
    True if they were set (then every BLAS this process loads runs on one thread)."""
    if "numpy" in sys.modules or any(v in os.environ for v in BLAS_THREAD_VARIABLES):
        return False
    for v in BLAS_THREAD_VARIABLES:
        os.environ[v] = "1"
    return True


def fill_closed_std_fds() -> None:
    """Open /dev/null on each of fds 0, 1, 2 that is closed (``valrod solve >&-``), so that
    no file the command opens takes that number and receives what is meant for the
    terminal, its own or a worker's. Python's sys.stdout stays None: echo prints nothing."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            try:
                new = os.open(os.devnull, os.O_RDWR)
            except OSError:
                return
            if new != fd:
                os.dup2(new, fd)
                os.close(new)


def main() -> None:
    """Entry point of the ``valrod`` console script."""
    fill_closed_std_fds()
    from valrod.kernels import blas as _blas

    if pin_blas_threads():
        _blas.pinned_to_one_thread()
    from valrod.cli import main as cli_main

    cli_main(prog_name="valrod")
