"""Ahead-of-time compiled kernels: built once per machine, then loaded without numba.

Importing numba and loading its cached kernels costs about 0.45 s of every process, more
than a whole ``valrod solve``. So the kernels of ``integrate``, ``stability`` and
``topology`` are also compiled by ``numba.pycc`` into an ordinary extension module (``aot_build``),
which a later process imports by file path in a few milliseconds, numba not imported.

Where: the directory ``numba_cache`` chooses for numba's cache (the package's
``__pycache__``, else the user cache directory, else the temporary directory), as
``valrod_kernels_<key><extension suffix>``. The key is a hash of the kernel sources and of
everything the compiled code depends on: numba, llvmlite and numpy versions, the Python
version and ABI, the machine and the CPU (model and feature flags: the code is generated
for this CPU, as numba's JIT does, so a cache directory shared by several machines holds
one module per CPU). A module whose name carries the current key is
current by construction; it also returns its key from ``build_key()``, checked on load.
A prebuilt module in the package's ``__pycache__`` is used even when that directory is
read-only. A module file owned by another user (root excepted) or writable by others is
never loaded; ``numba_cache`` uses a fallback directory only if it is private to the user.

When: the first process that needs the kernels and finds no module builds it, in a child
process, with the one-line first-compile note. The build replaces numba's first JIT
compile: it compiles the same numba functions (filling numba's cache on the way) and then
the module, about 1.3 times the JIT compile (measured 51 s against 40 s of CPU on a
loaded 2-core machine; with the writhe kernel since, about 45 s of CPU on a 2 GHz Xeon). A JIT first run
followed by a build later would cost the same in total (the build then takes ~15 s of
CPU) in two slow runs instead of one. The build goes to a private temporary directory in the cache
directory and is moved into place with ``os.replace``; an exclusive lock on
``<name>.lock`` makes a second process wait for the first build instead of repeating it,
and even without the lock two builds would only replace one complete file with another.
Modules of other keys in that directory are then removed.

Fallback: with no writable cache directory, no C compiler, no setuptools (numba.pycc
needs it), or a build that fails (recorded in ``<name>.failed``, so later runs do not try
again; delete that file to retry), the kernels run under numba's JIT exactly as before,
with at most one line on stderr. A module that does not load or returns the wrong key is
removed and rebuilt (one line).

``VALROD_JIT=1`` forces numba's JIT (for developers editing the kernels, and for tests
that compare the two).
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.util
import os
import stat
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from valrod.kernels import numba_cache as _numba_cache

FORCE_JIT = "VALROD_JIT"
PREFIX = "valrod_kernels_"
BUILD_TIMEOUT = 900.0  # seconds; a build that takes longer is given up (and recorded)
BUILDING = "valrod: compiling kernels, first run only, under a minute"

try:  # CPython's own BLAKE2: importing hashlib loads OpenSSL, ~8 ms of every command
    from _blake2 import blake2b as _blake2b
except ImportError:  # pragma: no cover - other Pythons
    from hashlib import blake2b as _blake2b

_PACKAGE = Path(__file__).resolve().parent
# everything compiled into the module: a change in any of them means a new key
_SOURCES = ("defs.py", "dop853_tableau.py", "integrate.py", "stability.py", "topology.py", "aot_build.py")
_SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]
_STALE_BUILD_DIR = 3600.0  # seconds: a build directory this old was left by a killed build

_state: dict[str, Any] = {}


class BuildFailed(Exception):
    """The module could not be built here (the message says why, in one line)."""


@dataclass(frozen=True)
class Identity:
    """Name and check value of the kernel module for the current sources and machine."""

    name: str  # module name, also the file name without its extension suffix
    key: int  # what the module's build_key() returns (60 bits of the hash)


def forced_jit() -> bool:
    """True if ``VALROD_JIT`` asks for numba's JIT (set, and not "0" or empty)."""
    return os.environ.get(FORCE_JIT, "") not in ("", "0")


def _version_file(package: str) -> bytes | None:
    """The bytes of an installed package's ``_version.py`` (its version, found without
    importing the package), or None if the package is not installed."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin:
        return None
    try:
        return (Path(spec.origin).parent / "_version.py").read_bytes()
    except OSError:
        return spec.origin.encode()


def _cpu_identity() -> str:
    """CPU vendor, model and feature flags: Linux's /sys/devices/system/cpu/modalias (a
    cheap read), else the first block of /proc/cpuinfo, else the architecture name."""
    try:
        with open("/sys/devices/system/cpu/modalias", encoding="ascii", errors="replace") as fh:
            text = fh.read().strip()
        if text:
            return text
    except OSError:
        pass
    wanted = ("vendor_id", "cpu family", "model", "model name", "flags", "Features",
              "CPU implementer", "CPU architecture", "CPU variant", "CPU part")
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.strip():
                    break
                name, _, value = line.partition(":")
                fields[name.strip()] = value.strip()
    except OSError:
        pass
    if not fields:  # other systems: the architecture, and Windows' processor string
        return _machine() + "|" + os.environ.get("PROCESSOR_IDENTIFIER", "")
    return "|".join(fields.get(k, "") for k in wanted)


def _machine() -> str:
    """``platform.machine()`` without importing platform (~4 ms) where os.uname has it."""
    if hasattr(os, "uname"):
        return os.uname().machine
    import platform

    return platform.machine()


def identity() -> Identity | None:
    """The module identity for this install (None if numba or a kernel source is missing)."""
    if "identity" in _state:
        return _state["identity"]  # type: ignore[no-any-return]
    import numpy

    h = _blake2b(b"valrod aot kernels 1\0", digest_size=32)
    result: Identity | None = None
    try:
        for name in _SOURCES:
            h.update(name.encode() + b"\0" + (_PACKAGE / name).read_bytes() + b"\0")
        numba_v, llvmlite_v = _version_file("numba"), _version_file("llvmlite")
        if numba_v is not None and llvmlite_v is not None:
            for part in (numba_v, llvmlite_v, numpy.__version__.encode(), sys.version.encode(),
                         sys.implementation.cache_tag.encode(), _SUFFIX.encode(),
                         _machine().encode(), _cpu_identity().encode()):
                h.update(part + b"\0")
            digest = h.hexdigest()
            result = Identity(PREFIX + digest[:16], int(digest[16:31], 16))
    except OSError:
        result = None
    _state["identity"] = result
    return result


def _search_dirs() -> list[Path]:
    """Where a module may be found: the cache directory, then the package's __pycache__."""
    out: list[Path] = []
    for d in (_numba_cache.cache_dir(), _PACKAGE / "__pycache__"):
        if d is not None and d not in out:
            out.append(d)
    return out


def module_file(directory: Path, ident: Identity) -> Path:
    return directory / (ident.name + _SUFFIX)


def marker_file(directory: Path, ident: Identity) -> Path:
    """Records a failed build of this identity (its text says why)."""
    return directory / (ident.name + ".failed")


def import_module(path: Path, ident: Identity) -> ModuleType:
    """Import the extension module at path (numba is not imported); raise ImportError if it
    does not load or is not the module of ``ident``."""
    loaded = sys.modules.get(ident.name)
    if loaded is not None and getattr(loaded, "__file__", None) == str(path):
        return loaded
    loader = importlib.machinery.ExtensionFileLoader(ident.name, str(path))
    spec = importlib.util.spec_from_file_location(ident.name, str(path), loader=loader)
    if spec is None:
        raise ImportError(f"cannot import {path}")
    try:
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        key = module.build_key()
    except ImportError:
        raise
    except Exception as exc:  # noqa: BLE001 - anything else wrong with the file
        raise ImportError(f"{type(exc).__name__}: {exc}") from exc
    if key != ident.key:
        raise ImportError(f"it was built for other sources (key {key:x}, expected {ident.key:x})")
    sys.modules[ident.name] = module
    return module


def _reason(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _foreign(path: Path) -> str | None:
    """Why the module file at path must not be loaded (None if it may): it is code run in
    this process, so it must be a regular file owned by this user or root that other users
    cannot write (``numba_cache`` keeps its own directory private; this also guards a
    NUMBA_CACHE_DIR shared with others). Not POSIX: None."""
    getuid = getattr(os, "getuid", None)
    if getuid is None:
        return None
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"cannot be examined ({exc.strerror or exc})"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    if st.st_uid not in (getuid(), 0):
        return f"is owned by uid {st.st_uid}"
    if st.st_mode & stat.S_IWOTH:
        return "is writable by other users"
    if st.st_mode & stat.S_IWGRP and st.st_gid not in os.getgroups() + [os.getgid()]:
        return f"is writable by group {st.st_gid}, not one of this user's"
    return None


def _find(ident: Identity) -> tuple[ModuleType | None, str | None]:
    """A loadable module of this identity, or None and why the one found (if any) is not;
    a damaged module is removed where possible, one of another user left alone, unloaded."""
    damaged = None
    for d in _search_dirs():
        path = module_file(d, ident)
        if not path.exists():
            continue
        foreign = _foreign(path)
        if foreign is not None:
            damaged = f"{path} {foreign}, so it is not loaded"
            continue
        try:
            return import_module(path, ident), None
        except ImportError as exc:
            damaged = f"{path} did not load ({_reason(exc)})"
            with contextlib.suppress(OSError):
                path.unlink()
    return None, damaged


def cannot_build(directory: Path | None) -> str | None:
    """Why the module cannot be built into directory here, or None if it can be tried."""
    if directory is None:
        return "no writable cache directory"
    if importlib.util.find_spec("setuptools") is None:
        return "setuptools is not installed (numba.pycc needs it)"
    if os.name == "posix":
        import sysconfig

        compiler = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
        import shutil

        if shutil.which(compiler.split()[0]) is None:
            return f"no C compiler ({compiler.split()[0]} not found)"
    if not _numba_cache._writable_dir(directory):
        return f"{directory} is not writable"
    return None


def expects_native() -> bool:
    """True if this process will run the compiled module rather than numba's JIT: the
    module is there, or will be built now (cheap: no build, no numba import)."""
    if forced_jit():
        return False
    ident = identity()
    if ident is None:
        return False
    if any(module_file(d, ident).exists() for d in _search_dirs()):
        return True
    directory = _numba_cache.cache_dir()
    if directory is None or marker_file(directory, ident).exists():
        return False
    return cannot_build(directory) is None


def load() -> ModuleType | None:
    """The compiled kernel module (loading or first building it), or None: use numba's
    JIT. Prints at most one line (the first-build note, or why numba is used)."""
    if "module" not in _state:
        _state["module"] = _load_or_build()
    return _state["module"]  # type: ignore[no-any-return]


def _load_or_build() -> ModuleType | None:
    if forced_jit():
        return None
    ident = identity()
    if ident is None:
        return None
    module, damaged = _find(ident)
    if module is not None:
        return module
    directory = _numba_cache.cache_dir()
    if directory is None or marker_file(directory, ident).exists():
        return None
    if cannot_build(directory) is not None:
        return None  # as before this module existed: numba's JIT, its own note
    if damaged:
        _numba_cache.announce_compile(f"valrod: {damaged}: compiling the kernels again, under a minute")
    else:
        _numba_cache.announce_compile(BUILDING)
    try:
        path = build(directory, ident)
        return import_module(path, ident)
    except (BuildFailed, ImportError, OSError) as exc:
        marker = marker_file(directory, ident)
        with contextlib.suppress(OSError):
            from valrod.io.files import write_text

            write_text(marker, f"{type(exc).__name__}: {_reason(exc)}\n")
        _numba_cache._note(f"valrod: could not build the compiled kernels ({_reason(exc)}); "
                           f"using numba's compiler instead (delete {marker} to retry)")
        return None


@contextlib.contextmanager
def _exclusive(lock_path: Path) -> Iterator[None]:
    """Hold an exclusive lock on lock_path (POSIX flock; elsewhere no lock: concurrent
    builds are still safe, only repeated)."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with open(lock_path, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def build(directory: Path, ident: Identity, timeout: float = BUILD_TIMEOUT) -> Path:
    """Build the module of ``ident`` into directory (unless another process did while this
    one waited for the lock); returns its path. BuildFailed if the build fails."""
    import shutil
    import tempfile

    final = module_file(directory, ident)
    with _exclusive(directory / (ident.name + ".lock")):
        if final.exists() and _foreign(final) is None:
            return final
        work = Path(tempfile.mkdtemp(prefix=ident.name + "-build-", dir=directory))
        try:
            _run_build(work, ident, timeout)
            built = [p for p in work.glob(ident.name + ".*")
                     if p.suffix in (".so", ".pyd", ".dylib") and p.is_file()]
            if not built:
                raise BuildFailed("the build wrote no module")
            try:
                os.replace(built[0], final)
            except OSError:  # Windows, no lock: another process has its copy loaded there
                if not final.exists():
                    raise
        finally:
            shutil.rmtree(work, ignore_errors=True)
    remove_stale(directory, ident)
    return final


def _run_build(work: Path, ident: Identity, timeout: float) -> None:
    """Run ``aot_build`` in a child process with this valrod on its path."""
    import subprocess  # only when building: not in every process's import time

    code = ("import sys; sys.path.insert(0, sys.argv.pop(1)); "
            "from valrod.kernels.aot_build import main; sys.exit(main())")
    cmd = [sys.executable, "-c", code, str(_PACKAGE.parent), str(work), ident.name, str(ident.key)]
    env = dict(os.environ, VALROD_WORKER="1")  # no notes from the child
    env.pop(FORCE_JIT, None)
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise BuildFailed(f"the build took longer than {timeout:g} s") from None
    except BaseException:  # Ctrl-C or a signal: stop the build, leave no trace
        proc.kill()
        proc.communicate()
        raise
    if proc.returncode != 0:
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        raise BuildFailed(lines[-1] if lines else f"the build exited with status {proc.returncode}")


def remove_stale(directory: Path, ident: Identity) -> None:
    """Remove the modules, failure records and locks of other keys, and build directories
    left by killed builds (best effort: what cannot be removed now stays)."""
    import shutil

    now = time.time()
    for p in directory.glob(PREFIX + "*"):
        try:
            if p.is_dir():
                if "-build-" in p.name and now - p.stat().st_mtime > _STALE_BUILD_DIR:
                    shutil.rmtree(p, ignore_errors=True)
            elif not p.name.startswith(ident.name):
                p.unlink()  # a lock of another key too: at worst two builds of it, both safe
        except OSError:
            pass
