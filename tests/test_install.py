"""Issue 9: any install runs. A wheel installed into a fresh virtual environment runs
`valrod solve` where numba cannot cache next to the package nor in the home directory
(both mounted read-only in a private mount namespace), and even where no directory at
all is writable: at most a note on stderr, never a traceback."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _can_unshare() -> bool:
    if shutil.which("unshare") is None:
        return False
    p = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    return p.returncode == 0


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A new venv (system site-packages for numpy/numba/scipy) with valrod's wheel in it."""
    base = tmp_path_factory.mktemp("install")
    wheels = base / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--disable-pip-version-check", "-w", str(wheels), str(ROOT)], check=True)
    env_dir = base / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    wheel = next(wheels.glob("valrod-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps",
                    "--no-index", "--disable-pip-version-check", str(wheel)], check=True)
    return env_dir


def _package_dir(env_dir: Path) -> Path:
    found = list(env_dir.glob("lib/python*/site-packages/valrod"))
    assert found, "valrod not installed in the venv"
    return found[0]


def _run_read_only(env_dir: Path, read_only: list[Path],
                   env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    mounts = " && ".join(f"mount --bind -o ro {p} {p}" for p in read_only)
    exe = env_dir / "bin" / "valrod"
    script = f"{mounts} && {exe} solve --st 2 --phi 1 --json"
    return subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                          env=env, timeout=600, cwd="/")


@pytest.fixture()
def dirs(tmp_path: Path) -> tuple[Path, Path]:
    """A fresh home and temporary directory for one run."""
    home, tmp = tmp_path / "home", tmp_path / "tmp"
    home.mkdir()
    tmp.mkdir()
    return home, tmp


def _clean_env(home: Path, tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_", "PYTHON"))}
    env.update(HOME=str(home), TMPDIR=str(tmp))
    return env


@pytest.mark.skipif(not _can_unshare(), reason="needs unshare -m (private mount namespace)")
def test_wheel_install_runs_with_package_and_home_read_only(fresh_venv: Path,
        dirs: tuple[Path, Path]) -> None:
    home, tmp = dirs
    pkg = _package_dir(fresh_venv)
    p = _run_read_only(fresh_venv, [pkg, home], _clean_env(home, tmp))
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) <= 2, p.stderr
    assert '"converged": true' in p.stdout
    # the kernels were cached in the temporary directory, not next to the package
    assert any(tmp.rglob("*.nbi")), "no numba cache in the temporary directory"
    assert not any(pkg.rglob("*.nbi"))


@pytest.mark.skipif(not _can_unshare(), reason="needs unshare -m (private mount namespace)")
def test_wheel_install_runs_uncached_where_nothing_is_writable(fresh_venv: Path,
        dirs: tuple[Path, Path]) -> None:
    home, tmp = dirs
    pkg = _package_dir(fresh_venv)
    p = _run_read_only(fresh_venv, [pkg, home, tmp], _clean_env(home, tmp))
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr and 1 <= len(p.stderr.strip().splitlines()) <= 2, p.stderr
    assert '"converged": true' in p.stdout
