"""valrod's solves run BLAS on one thread and leave the caller's thread count as it was."""

from __future__ import annotations

from threadpoolctl import threadpool_info

from valrod._entry import BLAS_THREAD_VARIABLES
from valrod.kernels.blas import single_threaded_blas


def _blas_threads() -> list[int]:
    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]


def test_blas_is_single_threaded_inside_and_restored_after() -> None:
    before = _blas_threads()
    assert before, "no BLAS library found (numpy ships OpenBLAS)"
    with single_threaded_blas():
        assert _blas_threads() == [1] * len(before)
        with single_threaded_blas():  # nested: still one
            assert _blas_threads() == [1] * len(before)
        assert _blas_threads() == [1] * len(before)
    assert _blas_threads() == before


def _in_fresh_python(code: str, env: dict[str, str]) -> str:
    import os
    import subprocess
    import sys

    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**clean, **env})
    return res.stdout.strip()


_PIN_THEN_COUNT = ("from valrod._entry import pin_blas_threads; p = pin_blas_threads(); import numpy; "
                   "from threadpoolctl import threadpool_info; "
                   "print(p, sorted({i['num_threads'] for i in threadpool_info() "
                   "if i['user_api'] == 'blas'}))")


def test_the_command_pins_blas_to_one_thread_before_numpy_loads() -> None:
    assert _in_fresh_python(_PIN_THEN_COUNT, {}) == "True [1]"


def test_a_users_thread_count_is_kept() -> None:
    assert _in_fresh_python(_PIN_THEN_COUNT, {"OPENBLAS_NUM_THREADS": "2"}) == "False [2]"


def test_nothing_is_pinned_once_numpy_is_loaded() -> None:
    import numpy  # noqa: F401

    from valrod._entry import pin_blas_threads

    assert pin_blas_threads() is False
