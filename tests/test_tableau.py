"""The DOP853 tableau kept as data in the package is scipy's, to the last bit."""

from __future__ import annotations

import numpy as np
import pytest

from valrod.kernels import dop853_tableau as tab
from valrod.kernels import integrate as kern


def test_tableau_equals_scipy_bit_for_bit() -> None:
    dop = pytest.importorskip("scipy.integrate._ivp.dop853_coefficients")
    s = dop.N_STAGES
    assert tab.N_STAGES == s == kern.STAGES
    # the stages beyond the 12th (dense output) are not used: A has no entries there
    assert not np.any(dop.A[:s, s:])
    pairs = [(tab.A, dop.A[:s, :s]), (tab.B, dop.B), (tab.C, dop.C[:s]), (tab.E3, dop.E3),
             (tab.E5, dop.E5)]
    for ours, theirs in pairs:
        assert ours.dtype == np.float64 and ours.shape == theirs.shape
        # bit-for-bit: compare the raw IEEE representations, not values to a tolerance
        assert np.array_equal(ours.view(np.uint64), np.ascontiguousarray(theirs, float).view(np.uint64))


def test_kernels_use_the_tableau() -> None:
    assert np.array_equal(kern._A, tab.A) and np.array_equal(kern._B, tab.B)
    assert np.array_equal(kern._E3, tab.E3) and np.array_equal(kern._E5, tab.E5)


def test_kernels_import_without_scipy() -> None:
    import subprocess
    import sys

    code = ("import sys; import valrod.kernels.integrate, valrod.kernels.dop853_tableau; "
            "print(any(m == 'scipy.integrate' or m.startswith('scipy.integrate.') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env=_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def _env() -> dict[str, str]:
    import os

    import valrod

    env = dict(os.environ)
    src = os.path.dirname(os.path.dirname(os.path.abspath(valrod.__file__)))
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env
