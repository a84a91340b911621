"""Where numba caches valrod's compiled kernels, so that any install runs.

``configure()`` (called by ``import valrod``, before numba is imported; cheap, numba is
not imported) keeps numba's default, ``__pycache__`` next to the kernels, when that is
writable; otherwise it sets NUMBA_CACHE_DIR to the user cache directory
(``$XDG_CACHE_HOME`` or ``~/.cache``, then ``valrod/numba``) or else to a directory in
the temporary directory; a NUMBA_CACHE_DIR set by the user is always respected. A
fallback directory is used only if it is private: owned by this user, not a symlink of
someone else, not writable by group or others and not in a directory where others could
rename it (what is cached there is code that valrod runs: numba's pickles, the compiled
module). It is created with mode 0700; one that is not private is left alone and a new
private one made with ``mkdtemp`` (``valrod-numba-UID-XXXX``, found again by later runs),
with one line on stderr naming it. If no directory is writable the kernels run uncached
(compiled in every process), with one line on stderr.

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
import stat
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


def _not_private(path: Path, ancestors: bool = True) -> str | None:
    """Why path may not hold valrod's compiled code (None if it may): it must be a
    directory owned by this user, not writable by group or others, not a symlink of another
    user, and (``ancestors``) no directory above it may let another user rename it: each is
    owned by this user or root and, if others may write to it, sticky. Not POSIX: None."""
    getuid = getattr(os, "getuid", None)
    if getuid is None:
        return None
    uid = getuid()
    try:
        link, st = os.lstat(path), os.stat(path)
        real = path.resolve()
    except (OSError, RuntimeError) as exc:
        return f"cannot be examined ({getattr(exc, 'strerror', None) or exc})"
    if stat.S_ISLNK(link.st_mode) and link.st_uid != uid:
        return f"is a symlink owned by uid {link.st_uid}"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a directory"
    if st.st_uid != uid:
        return f"is owned by uid {st.st_uid}, not {uid}"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is writable by other users (mode {stat.S_IMODE(st.st_mode):o})"
    for up in real.parents if ancestors else ():
        try:
            ust = os.stat(up)
        except OSError as exc:
            return f"cannot be examined ({exc.strerror or exc})"
        if ust.st_uid not in (uid, 0) or (ust.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
                                          and not ust.st_mode & stat.S_ISVTX):
            return f"is inside {up}, where another user can replace it"
    return None


def _make_private(path: Path) -> str | None:
    """Create path (mode 0700; its parents as usual) unless it exists; then why it may not
    be used (None if it is private and writable)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.mkdir(mode=0o700)
        os.chmod(path, 0o700)  # whatever the umask: it is new and ours
    except (OSError, ValueError) as exc:
        if not path.is_dir():
            return f"cannot be created ({getattr(exc, 'strerror', None) or exc})"
    why = _not_private(path)
    if why is None and not _writable_dir(path):
        why = "is not writable"
    return why


def _private_temp_dir(prefix: str) -> Path | None:
    """A private directory of this user in the temporary directory: one that ``mkdtemp``
    made before (the first by name that is still private), else a new one; None if none
    can be made. Only the directory itself is checked: a new one would be no safer."""
    base = Path(tempfile.gettempdir())
    try:
        earlier = sorted(base.glob(prefix + "*"))
    except OSError:
        earlier = []
    for d in earlier:
        if _not_private(d, ancestors=False) is None and _writable_dir(d):
            return d
    try:
        return Path(tempfile.mkdtemp(prefix=prefix, dir=base))
    except OSError:
        return None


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
    chosen, note = _fallback()
    if chosen is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(chosen)
        if "numba" in sys.modules:  # imported before valrod: its config is already read
            import numba

            numba.config.CACHE_DIR = str(chosen)  # type: ignore[attr-defined]
        if note:
            _note(f"valrod: caching compiled kernels in {chosen} ({note}; set NUMBA_CACHE_DIR "
                  "to choose)")
        return str(chosen)
    _state["uncached"] = True
    _note("valrod: no writable directory for numba's cache (set NUMBA_CACHE_DIR); kernels are "
          "compiled in every run, about 15 s")
    return None


def _fallback() -> tuple[Path | None, str]:
    """The first private fallback directory (``candidates``), else a new private one in the
    temporary directory; and why, when it is not the first choice ("" when it is)."""
    cands = candidates()
    refused = ""
    for i, cand in enumerate(cands):
        why = _make_private(cand)
        if why is None:
            last = i == len(cands) - 1 and len(cands) > 1
            return cand, refused or ("the package and home directories are not writable" if last else "")
        if cand.exists() and not refused and why != "is not writable":
            refused = f"{cand} {why}, so it is not used"
    made = _private_temp_dir(f"valrod-numba-{_uid()}-")
    if made is None:
        return None, ""
    return made, refused or "the package, home and temporary cache directories are not writable"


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
