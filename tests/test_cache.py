"""Any install runs (issue 9): numba's cache goes where it can be written, a corrupt cache
entry is removed and recompiled, and the first compile says so in one line."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")
PKG = str(Path(SRC) / "valrod")

# run before valrod is imported: the package directory and HOME cannot be written (as
# numba sees it too: its locators test with tempfile.TemporaryFile, as valrod does)
_UNWRITABLE = """
import os, tempfile
_blocked = tuple(p for p in os.environ["BLOCKED"].split(os.pathsep) if p)
_real_tf, _real_mkdir = tempfile.TemporaryFile, os.mkdir
def _tf(*a, dir=None, **k):
    if dir is not None and os.path.abspath(str(dir)).startswith(_blocked):
        raise PermissionError(13, "Permission denied", str(dir))
    return _real_tf(*a, dir=dir, **k)
def _mkdir(path, *a, **k):
    if os.path.abspath(str(path)).startswith(_blocked):
        raise PermissionError(13, "Permission denied", str(path))
    return _real_mkdir(path, *a, **k)
tempfile.TemporaryFile, os.mkdir = _tf, _mkdir
"""


def _run(code: str, env_extra: dict[str, str], timeout: float = 240) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = SRC
    env.update(env_extra)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_fallback_directory_when_package_and_home_unwritable(tmp_path: Path) -> None:
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    res = _run(_UNWRITABLE + "import valrod, os; print(os.environ['NUMBA_CACHE_DIR'])",
               {"HOME": "/nonexistent", "BLOCKED": os.pathsep.join([PKG, "/nonexistent"]),
                "TMPDIR": str(tmp), "XDG_CACHE_HOME": ""})
    assert res.returncode == 0, res.stderr
    chosen = res.stdout.strip()
    assert chosen.startswith(str(tmp)) and os.path.isdir(chosen)
    assert len(res.stderr.strip().splitlines()) == 1 and "NUMBA_CACHE_DIR" in res.stderr


def test_user_cache_dir_preferred_and_user_setting_respected(tmp_path: Path) -> None:
    res = _run(_UNWRITABLE + "import valrod, os; print(os.environ['NUMBA_CACHE_DIR'])",
               {"HOME": str(tmp_path), "BLOCKED": PKG, "XDG_CACHE_HOME": ""})
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == str(tmp_path / ".cache" / "valrod" / "numba")
    assert res.stderr == ""
    res = _run(_UNWRITABLE + "import valrod, os; print(os.environ['NUMBA_CACHE_DIR'])",
               {"HOME": "/nonexistent", "BLOCKED": PKG, "NUMBA_CACHE_DIR": str(tmp_path / "mine")})
    assert res.stdout.strip() == str(tmp_path / "mine")


_TINY = textwrap.dedent("""
    from numba import njit
    @njit(cache=True)
    def twice(x):
        return 2.0 * x
""")


def test_uncached_when_nothing_is_writable(tmp_path: Path) -> None:
    mod = tmp_path / "tiny.py"
    mod.write_text(_TINY)
    res = _run(_UNWRITABLE + f"import sys; sys.path.insert(0, {str(tmp_path)!r})\n"
               + "from valrod.kernels import integrate\nimport tiny\nprint(tiny.twice(2.0))",
               {"HOME": "/nonexistent", "TMPDIR": "/nonexistent/tmp", "XDG_CACHE_HOME": "",
                "BLOCKED": os.pathsep.join([PKG, "/nonexistent", str(tmp_path), "/tmp", "/var/tmp",
                                            "/usr/tmp", os.getcwd()])})
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "4.0"
    lines = res.stderr.strip().splitlines()
    assert "no writable directory" in lines[0] and "Traceback" not in res.stderr


@pytest.mark.slow  # long (over 10 s on 2 cores): kept out of the fast tier
def test_corrupt_cache_entry_is_removed_and_recompiled(tmp_path: Path) -> None:
    mod = tmp_path / "tiny.py"
    mod.write_text(_TINY)
    cache = tmp_path / "cache"
    code = (f"import sys; sys.path.insert(0, {str(tmp_path)!r})\nfrom valrod.kernels import integrate\n"
            "import tiny\nprint(tiny.twice(2.0))")
    env = {"NUMBA_CACHE_DIR": str(cache)}
    first = _run(code, env)
    assert first.returncode == 0 and first.stdout.strip() == "4.0", first.stderr
    assert "compiling kernels" in first.stderr  # no cache yet: one line says so
    files = [p for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc") and "tiny" in p.name]
    assert files
    for p in files:
        p.write_bytes(b"\x80\x04garbage")
    again = _run(code, env)
    assert again.returncode == 0 and again.stdout.strip() == "4.0", again.stderr
    assert "corrupt" in again.stderr and "Traceback" not in again.stderr
    third = _run(code, env)  # the entry was written anew
    assert third.returncode == 0 and "corrupt" not in third.stderr


@pytest.mark.slow
def test_solve_runs_with_package_and_home_unwritable(tmp_path: Path) -> None:
    """The whole command with its kernels in the fallback directory (compiles there once)."""
    res = _run(_UNWRITABLE + "import sys\nfrom valrod.cli import main\n"
               "sys.argv = ['valrod', 'solve', '--st', '2', '--phi', '1']\nmain()",
               {"HOME": "/nonexistent", "BLOCKED": os.pathsep.join([PKG, "/nonexistent"]),
                "TMPDIR": str(tmp_path), "XDG_CACHE_HOME": ""}, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "Q (torque" in res.stdout
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) <= 2


# A planted "kernel module": a shared library that writes MARKER as soon as it is loaded
# (dlopen runs its constructor, before Python looks for the module's init function).
_PLANTED_C = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen(MARKER, "w");
    if (f) { fputs("planted module imported\n", f); fclose(f); }
}
"""

_LOAD = ("import os\nfrom valrod.kernels import aot\n"
         "aot.cannot_build = lambda d: 'no build in this test'\n"
         "print(os.environ.get('NUMBA_CACHE_DIR', ''))\nm = aot.load()\n"
         "print(getattr(m, '__file__', None) or 'none')")  # where the module loaded came from


def _plant(directory: Path, tmp_path: Path) -> Path:
    """Put a planted module under the current kernel module's name in directory; return the
    marker file it writes when loaded."""
    from valrod.kernels import aot

    cc = shutil.which("cc") or shutil.which("gcc")
    ident = aot.identity()
    if cc is None or ident is None or not hasattr(os, "getuid"):
        pytest.skip("needs a C compiler, POSIX and the kernel sources")
    marker, src = tmp_path / "IMPORTED", tmp_path / "planted.c"
    src.write_text(_PLANTED_C)
    target = aot.module_file(directory, ident)
    subprocess.run([cc, "-shared", "-fPIC", f'-DMARKER="{marker}"', "-o", str(target), str(src)],
                   check=True, capture_output=True)
    return marker


def _as_other_user(path: Path, how: str) -> None:
    if how == "owner":
        if os.getuid() != 0:
            pytest.skip("giving a file to another user needs root")
        os.chown(path, 12345, 12345)
    elif how == "group-writable":  # ours (or root's), but a group we are not in may write it
        if os.getuid() != 0:
            pytest.skip("giving a file to another group needs root")
        os.chown(path, os.getuid(), 12345)
        os.chmod(path, 0o664)
    else:
        os.chmod(path, 0o777)


@pytest.mark.parametrize("how", ["owner", "world-writable"])
def test_fallback_dir_of_another_user_is_not_trusted(tmp_path: Path, how: str) -> None:
    """Issue 32 item 9: $TMPDIR/valrod-numba-UID made by someone else (or writable by
    anyone) holding a planted kernel module: the module is never loaded, a new private
    directory (0700) is used, one line names it, and a later run uses it again."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    planted_dir = tmp / f"valrod-numba-{os.getuid()}"
    planted_dir.mkdir()
    marker = _plant(planted_dir, tmp_path)
    _as_other_user(planted_dir, how)
    env = {"HOME": "/nonexistent", "BLOCKED": os.pathsep.join([PKG, "/nonexistent"]),
           "TMPDIR": str(tmp), "XDG_CACHE_HOME": ""}
    res = _run(_UNWRITABLE + _LOAD, env)
    assert res.returncode == 0, res.stderr
    assert not marker.exists()
    chosen = Path(res.stdout.split()[0])
    assert chosen.parent == tmp and chosen.name.startswith(planted_dir.name + "-")
    st = os.stat(chosen)
    assert st.st_uid == os.getuid() and (st.st_mode & 0o777) == 0o700
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(chosen) in lines[0] and str(planted_dir) in lines[0], res.stderr
    again = _run(_UNWRITABLE + _LOAD, env)
    assert again.stdout.split()[0] == str(chosen) and not marker.exists()


def test_fresh_fallback_dir_is_private_whatever_the_umask(tmp_path: Path) -> None:
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    res = _run("import os; os.umask(0)\n" + _UNWRITABLE
               + "import valrod; print(os.environ['NUMBA_CACHE_DIR'])",
               {"HOME": "/nonexistent", "BLOCKED": os.pathsep.join([PKG, "/nonexistent"]),
                "TMPDIR": str(tmp), "XDG_CACHE_HOME": ""})
    assert res.returncode == 0, res.stderr
    chosen = Path(res.stdout.strip())
    assert chosen == tmp / f"valrod-numba-{os.getuid()}"
    assert (os.stat(chosen).st_mode & 0o777) == 0o700
    assert str(chosen) in res.stderr  # the one note names it


@pytest.mark.parametrize("how", ["owner", "world-writable", "group-writable"])
def test_module_of_another_user_in_numba_cache_dir_is_not_loaded(tmp_path: Path, how: str) -> None:
    """A NUMBA_CACHE_DIR the user set is respected, but a module file in it that another
    user owns or anyone may write is not loaded."""
    cache = tmp_path / "cache"
    cache.mkdir()
    marker = _plant(cache, tmp_path)
    from valrod.kernels import aot

    ident = aot.identity()
    assert ident is not None
    _as_other_user(aot.module_file(cache, ident), how)
    res = _run(_LOAD, {"NUMBA_CACHE_DIR": str(cache)})
    assert res.returncode == 0, res.stderr
    where, loaded = res.stdout.split()
    # the planted module is not run; a module found elsewhere (the package's own) may load
    assert not marker.exists() and where == str(cache) and not loaded.startswith(str(cache))
    assert aot.module_file(cache, ident).exists()  # another user's file is left alone
