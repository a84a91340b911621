"""Where numba caches valrod's compiled kernels, so that any install runs.

``configure()`` (called by ``import valrod``, before numba is imported; cheap, numba is
not imported) keeps numba's default, ``__pycache__`` next to the kernels, when that is
writable; otherwise it sets NUMBA_CACHE_DIR to the user cache directory
(``$XDG_CACHE_HOME`` or ``~/.cache``, then ``valrod/numba``) or else to a directory in
the temporary directory; a NUMBA_CACHE_DIR set by the user is always respected. If no
directory is writable the kernels run uncached (compiled in every process), with one
line on stderr.

``harden()`` (called by the kernel modules after numba is imported, before any kernel
runs) makes a corrupt cache entry harmless: a load that raises removes the entry's files
and the kernel is compiled again; and it prints one line when the first kernel has to be
compiled (no cache yet), since that takes about 15 s.

``cache_dir()`` is the directory so chosen; ``valrod.kernels.aot`` keeps its ahead-of-time
compiled kernel module there too, and prints its first-build note through
``announce_compile``, so a process prints at most one such note.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

COMPILING = "valrod: compiling kernels, first run only, about 15 s"

_PACKAGE = Path(__file__).resolve().parent
_state: dict[str, Any] = {"uncached": False, "announced": False, "configured": False}


def _note(message: str) -> None:
    sys.stderr.write(message + "\n")
    sys.stderr.flush()


def _writable_dir(path: Path) -> bool:
    """True if path is (or can be made) a directory where files can be created: the test
    numba's own locators make (a temporary file), not os.access, which says yes to root
    on a read-only mount."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except (OSError, ValueError):
        return False
    return True


def _user_cache_dir() -> Path | None:
    base = os.environ.get("XDG_CACHE_HOME")
    if base:
        return Path(base) / "valrod" / "numba"
    home = os.path.expanduser("~")
    if not home or home == "~":
        return None
    return Path(home) / ".cache" / "valrod" / "numba"


def _uid() -> str:
    getuid = getattr(os, "getuid", None)
    return str(getuid()) if getuid is not None else "user"


def candidates() -> list[Path]:
    """Fallback cache directories in order of preference."""
    out = []
    user = _user_cache_dir()
    if user is not None:
        out.append(user)
    out.append(Path(tempfile.gettempdir()) / f"valrod-numba-{_uid()}")
    return out


def configure() -> str | None:
    """Choose the cache directory (see the module docstring); returns it, or None for
    numba's default or a user's NUMBA_CACHE_DIR (and when running uncached)."""
    if _state["configured"]:
        return os.environ.get("NUMBA_CACHE_DIR")
    _state["configured"] = True
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    if _writable_dir(_PACKAGE / "__pycache__"):
        return None
    for i, cand in enumerate(candidates()):
        if _writable_dir(cand):
            os.environ["NUMBA_CACHE_DIR"] = str(cand)
            if "numba" in sys.modules:  # imported before valrod: its config is already read
                import numba

                numba.config.CACHE_DIR = str(cand)  # type: ignore[attr-defined]
            if i == len(candidates()) - 1 and len(candidates()) > 1:
                _note(f"valrod: caching compiled kernels in {cand} (the package and home "
                      "directories are not writable; set NUMBA_CACHE_DIR to choose)")
            return str(cand)
    _state["uncached"] = True
    _note("valrod: no writable directory for numba's cache (set NUMBA_CACHE_DIR); kernels are "
          "compiled in every run, about 15 s")
    return None


def cache_dir() -> Path | None:
    """The directory numba caches valrod's kernels in (see ``configure``); None when no
    directory is writable and the kernels run uncached."""
    configure()
    if _state["uncached"]:
        return None
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    return Path(chosen) if chosen else _PACKAGE / "__pycache__"


def announce_compile(message: str) -> None:
    """Print a first-compile note, once per process and never in a worker process."""
    if _state["announced"] or os.environ.get("VALROD_WORKER"):
        return
    _state["announced"] = True
    _note(message)


def harden() -> None:
    """Install the corrupt-entry guard, the first-compile note and, where no directory is
    writable, uncached kernels. Call after numba is imported, before @njit(cache=True)."""
    if _state.get("hardened"):
        return
    _state["hardened"] = True
    configure()
    from numba.core import caching, dispatcher

    if _state["uncached"]:
        # cache=True would raise "no locator available": keep the dispatcher's null cache
        dispatcher.Dispatcher.enable_caching = lambda self: None  # type: ignore[method-assign]
        return
    original = caching.Cache.load_overload

    def load_overload(self: Any, sig: Any, target_context: Any) -> Any:
        try:
            data = original(self, sig, target_context)
        except Exception as exc:  # a corrupt or unreadable entry: remove it, compile again
            _remove_entry(self)
            _note(f"valrod: removed a corrupt kernel cache entry in {self._cache_path} "
                  f"({type(exc).__name__}); recompiling")
            data = None
        if data is None:
            announce_compile(COMPILING)
        return data

    caching.Cache.load_overload = load_overload  # type: ignore[method-assign]


def _remove_entry(cache: Any) -> None:
    """Delete the index and data files of one cached function."""
    cf = getattr(cache, "_cache_file", None)
    index = getattr(cf, "_index_name", None)
    path = getattr(cache, "_cache_path", None)
    if not index or not path:
        return
    stem = index[: -len(".nbi")]
    try:
        names = os.listdir(path)
    except OSError:
        return
    for name in names:
        if name == index or (name.startswith(stem + ".") and name.endswith(".nbc")):
            try:
                os.remove(os.path.join(path, name))
            except OSError:
                pass
