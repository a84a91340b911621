"""valrod's solves run BLAS on one thread and leave the caller's thread count as it was."""

from __future__ import annotations

from threadpoolctl import threadpool_info

from valrod._blas import single_threaded_blas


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
