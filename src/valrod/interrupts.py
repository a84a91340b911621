"""Interrupts that keep data: SIGINT, SIGTERM and SIGHUP stop a study at a safe point.

The signal handlers installed by ``handling()`` only record the signal; ``check()`` is
called between Newton iterations and continuation steps (in Python, never inside a
compiled kernel) and raises ``Interrupted`` there. Studies catch it, keep the points
computed so far and report a stop of kind "interrupted"; the CLI writes them and exits
with 128 + the signal number (130, 143, 129).

``Interrupted`` is a BaseException (like KeyboardInterrupt), so the ``except Exception``
of a solver fallback never swallows it.

Worker processes (the local pool of ``valrod.studies.runner``) ignore SIGINT themselves, die
with their parent (PR_SET_PDEATHSIG where available, and a watcher thread on the parent
pid), and are terminated when the parent stops for any reason. A parent may first pass its
stop on through a shared flag (``drain``), so that workers whose calls return partial
results (a chart's curves) stop at their next safe point and hand them back.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

SIGNALS: tuple[str, ...] = ("SIGINT", "SIGTERM", "SIGHUP")

_pending: int | None = None
_shared: Any = None  # in a pool worker: the parent's stop request, a shared int (0: none)
_last_acts: list[Callable[[], None]] = []  # run before a hard stop (os._exit skips finally)
_held = 0  # depth of held() blocks: a second signal's hard stop waits for the outermost end
_held_lock = threading.Lock()  # the handler never takes it (it may run while the lock is held)
_due: int | None = None  # a hard stop asked for within held()


class Interrupted(BaseException):  # noqa: N818 (a stop request, like KeyboardInterrupt)
    """A study was asked to stop by a signal; ``partial`` holds what finished, if anything."""

    def __init__(self, signum: int, partial: Any = None) -> None:
        self.signum = signum
        self.partial = partial
        super().__init__(f"interrupted by {signal_name(signum)}")

    @property
    def name(self) -> str:
        return signal_name(self.signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def pending() -> int | None:
    """The number of the signal received and not yet cleared, or None; in a pool worker
    also the signal its parent passed on (``drain``)."""
    global _pending
    if _pending is None and _shared is not None and _shared.value:
        _pending = int(_shared.value)
    return _pending


def check() -> None:
    """Raise ``Interrupted`` if a stop signal was received (a safe point: call it only
    from Python code between steps)."""
    if _pending is not None or (_shared is not None and pending() is not None):
        raise Interrupted(_pending or 0)


def clear() -> None:
    global _pending
    _pending = None


def request(signum: int) -> None:
    """Record a stop request as the handler does (tests, embedding applications)."""
    global _pending
    if _pending is None:
        _pending = signum


def before_hard_stop(act: Callable[[], None]) -> None:
    """Run ``act`` when a second signal stops the process at once (``os._exit`` runs no
    ``finally``): valrod.io.files removes its temporary files so."""
    if act not in _last_acts:
        _last_acts.append(act)


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Within the block a second signal's stop at once waits for the block's end: steps
    that must go together (making a temporary file and noting it, renaming a CSV and its
    sidecar) are never split. The first signal only sets the flag, as always."""
    global _held, _due
    with _held_lock:
        _held += 1
    try:
        yield
    finally:
        with _held_lock:
            _held -= 1
            due = _due if _held == 0 else None
            if due is not None:
                _due = None
        if due is not None:
            _hard_stop(due)


def _hard_stop(signum: int) -> None:
    """The last acts (before_hard_stop), one line, and exit 128 + signum at once."""
    for act in _last_acts:
        with contextlib.suppress(Exception):
            act()
    with contextlib.suppress(Exception):  # a closed stderr must not stop the exit
        note(f"valrod: {signal_name(signum)} again; stopped at once, nothing more is written")
    os._exit(128 + signum)


def _handler(signum: int, frame: Any) -> None:
    global _due
    if _pending is not None and _pending == signum:
        # asked twice: stop now (workers die with this process), or at the end of held()
        if _held:
            _due = signum
            return
        _hard_stop(signum)
    request(signum)


@contextlib.contextmanager
def handling(names: Sequence[str] = SIGNALS) -> Iterator[None]:
    """Within the block, SIGINT/SIGTERM/SIGHUP only set the stop flag; on exit the
    previous handlers are restored. Only the main thread can install handlers; elsewhere
    this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}
    for name in names:
        sig = getattr(signal, name, None)
        if sig is None:
            continue
        previous[sig] = signal.signal(sig, _handler)
    clear()
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


# ------------------------------------------------------------------------- workers
_WORKER_ENV = "VALROD_WORKER"


def in_worker() -> bool:
    return os.environ.get(_WORKER_ENV) == "1"


def _die_with_parent(parent: int) -> None:
    """In a worker: terminate as soon as the parent process is gone."""
    try:  # Linux: the kernel sends SIGKILL when the parent thread exits
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="valrod-parent-watch", daemon=True).start()


def shared_flag() -> Any:
    """A stop flag a parent shares with the pool workers it starts (``worker_init``)."""
    import multiprocessing

    return multiprocessing.RawValue("i", 0)


def drain(flag: Any, signum: int) -> None:
    """Ask the workers sharing ``flag`` to stop at their next safe point, as if they had
    received ``signum`` themselves (their studies then return the points so far)."""
    flag.value = signum


def worker_init(parent: int, flag: Any = None) -> None:
    """Initializer of valrod's worker processes: SIGINT is the parent's business (a Ctrl-C
    reaches the whole process group), SIGTERM/SIGHUP end the worker, and the worker dies
    with its parent. ``flag`` (``shared_flag``): the parent's stop request, seen by
    ``pending`` and ``check`` here."""
    global _shared
    os.environ[_WORKER_ENV] = "1"
    _shared = flag
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            signal.signal(sig, signal.SIG_DFL)
    clear()
    _die_with_parent(parent)


def stop_pool(pool: Any, futures: Sequence[Any] = ()) -> None:
    """Cancel what has not started, do not wait for what runs, and terminate the workers."""
    for f in futures:
        f.cancel()
    procs = list(getattr(pool, "_processes", None) or {})
    processes = [pool._processes[p] for p in procs] if procs else []
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + 2.0
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
    # The pool's manager thread closes its wake-up pipe once it sees the workers gone; if
    # the interpreter exits meanwhile, concurrent.futures' exit hook writes to the closing
    # pipe and prints "OSError: Bad file descriptor" (a CPython race). Let the thread finish.
    if manager is not None:
        with contextlib.suppress(Exception):
            manager.join(max(0.5, deadline + 1.0 - time.monotonic()))


def note(message: str) -> None:
    """One line on stderr (flushed)."""
    sys.stderr.write(message.rstrip("\n") + "\n")
    sys.stderr.flush()
