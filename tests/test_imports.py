"""`valrod solve` loads what it uses: no matplotlib, no scipy submodule (issue 8, item B).

A check of what is imported, not of time (timing is the benchmark's job: python -m benchmarks
--cases solve-cmd)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import valrod

HEAVY = ("matplotlib", "scipy.linalg", "scipy.special", "scipy.optimize", "scipy.integrate",
         "scipy.sparse", "valrod.rod.closed_form", "valrod.plots", "tqdm")

CODE = """
import json, sys
from valrod import cli
sys.argv = ["valrod", *ARGS]
try:
    cli.main()
except SystemExit as exc:
    code = exc.code
print(json.dumps({"exit": code, "modules": sorted(sys.modules)}))
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(valrod.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _heavy(modules: list[str], allowed: tuple[str, ...] = ()) -> list[str]:
    heavy = [h for h in HEAVY if h not in allowed]
    return [m for m in modules if any(m == h or m.startswith(h + ".") for h in heavy)]


@pytest.mark.parametrize("args", [["solve", "--st", "2", "--phi", "1"],
                                  ["twist", "--st", "2", "--phi-min", "0", "--phi-max", "1", "--json"]])
def test_commands_import_no_scipy_submodule_nor_matplotlib(args: list[str]) -> None:
    code = CODE.replace("*ARGS", ", ".join(repr(a) for a in args))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env=_env())
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["exit"] == 0
    # a study shows a progress bar (tqdm); nothing needs scipy or matplotlib
    assert _heavy(out["modules"], allowed=("tqdm",) if args[0] == "twist" else ()) == []
    assert "valrod.kernels.compiled" in out["modules"]  # the test does exercise the command


def test_stability_kernels_load_without_scipy():
    code = "import json, sys; import valrod.stability; print(json.dumps(sorted(sys.modules)))"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env=_env())
    assert p.returncode == 0, p.stderr
    assert _heavy(json.loads(p.stdout)) == []
