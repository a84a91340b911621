"""Where tasks run: this process, a local process pool, or any executor (a Dask cluster).

``run(calls, executor=..., workers=...)`` is the one runner behind ``valrod critical``,
``valrod reproduce`` and ``valrod sweep``. Each call is ``(task, inputs)``: a picklable
top-level function (a task of ``valrod.studies.tasks``, or any) and its keyword inputs. In
the worker, :func:`execute` runs it and returns an :class:`Outcome`: the outputs, or the
error and traceback of a task that raised (the other calls go on), with the work done (wall
time, shooting evaluations, right-hand sides) counted for that call alone
(``valrod.equilibrium.shooting.counting``), never read from a global.

Where: ``executor`` is any ``concurrent.futures.Executor`` (used as given, not shut down),
or a ``dask.distributed.Client`` (its executor; the kernels are loaded on every worker as
it starts, by a worker plugin); without one, ``workers`` > 1 starts a local process pool
whose workers load the kernels once as they start, die with this process and ignore
SIGINT (``valrod.interrupts``); a pool worker that dies (killed, out of memory) is
replaced and its calls run again, up to ``RETRIES`` times each. ``workers`` = 1 runs the
calls here, one after the other.

``then(i, outcome)``, called as each call finishes, may return more calls, run by the same
workers as soon as they are free (``valrod reproduce`` draws each figure once its datasets
are in, while others still compute).

A stop signal (``valrod.interrupts``) stops the run at once: what has not started is
cancelled, the pool is terminated, and ``Interrupted`` is raised with ``partial`` =
{index: outcome} of the calls that finished.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from valrod import interrupts

Call = tuple[Callable[..., Any], dict[str, Any]]  # (task function, keyword inputs)
RETRIES = 2  # reruns of a call whose pool worker died


@dataclass
class Outcome:
    """What one call gave: ``status`` "done" with ``outputs``, or "failed" with ``error``
    ("Type: message"), ``error_type``, ``message`` and the ``traceback`` text; ``stats``:
    seconds (wall), cpu_seconds (of the worker process), evaluations, rhs, worker
    (host:pid)."""

    status: str
    outputs: Any = None
    error: str | None = None
    error_type: str | None = None
    message: str | None = None
    traceback: str | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "done"


def execute(task: Callable[..., Any], inputs: dict[str, Any]) -> Outcome:
    """Run one call (in a worker or here) and return its Outcome; an exception raised by
    the task is its failed outcome, never raised (stop requests, BaseExceptions, are)."""
    import traceback

    from valrod.equilibrium.shooting import counting

    t0, c0 = time.perf_counter(), time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    with counting() as work:
        try:
            out = task(**inputs)
        except Exception as exc:  # the case failed: record it, the sweep goes on
            stats = {"seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
                     **work.to_dict(), "worker": worker}
            return Outcome("failed", error=f"{type(exc).__name__}: {exc}", error_type=type(exc).__name__,
                           message=str(exc), traceback=traceback.format_exc(), stats=stats)
    return Outcome("done", outputs=out, stats={"seconds": time.perf_counter() - t0,
                                               "cpu_seconds": time.process_time() - c0, **work.to_dict(),
                                               "worker": worker})


def _worker_died(exc: BaseException) -> Outcome:
    return Outcome("failed", error=f"the worker process died running this case ({exc}); it was "
                                   f"tried {RETRIES + 1} times", error_type="WorkerDied",
                   message=str(exc))


# ---------------------------------------------------------------------------- warm-up
def warm_up() -> None:
    """Load (or, the first time, compile into the shared cache) the numba kernels in this
    process: a small solve and its stability test. Worker processes call it once at start,
    so that no task pays for it; the first process on a machine with an empty cache
    compiles while the others wait for it and then load the result (``_compile_lock``)."""
    with _compile_lock():
        from valrod.equilibrium.solver import solve
        from valrod.stability import stability_of

        stability_of(solve(2.0, 0.5))  # Newton alone reaches it: no twist path needed


def _kernels_cached() -> bool:
    """True if numba's cache holds entries of both kernel modules (where
    ``_numba_cache.configure`` put it: beside the package, or under NUMBA_CACHE_DIR)."""
    import os
    from pathlib import Path

    pkg = Path(__file__).resolve().parent
    dirs = [pkg / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        dirs.insert(0, Path(os.environ["NUMBA_CACHE_DIR"]) / str(pkg).lstrip(os.sep))
    for d in dirs:
        try:
            names = os.listdir(d)
        except OSError:
            continue
        if any(n.startswith("_kernels.") and n.endswith(".nbi") for n in names) and \
                any(n.startswith("_stability_kernels.") and n.endswith(".nbi") for n in names):
            return True
    return False


def _compile_lock() -> Any:
    """An exclusive lock (a file in the temporary directory, per user) held while the
    kernels load when the cache is empty, so that one process compiles and the others
    then load; nothing when the cache has the kernels (they load in parallel) or where
    file locks are not available."""
    import contextlib
    import os
    import tempfile

    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return contextlib.nullcontext()
    if _kernels_cached():
        return contextlib.nullcontext()

    @contextlib.contextmanager
    def held() -> Any:
        uid = getattr(os, "getuid", lambda: "user")()
        path = os.path.join(tempfile.gettempdir(), f"valrod-kernels-{uid}.lock")
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        except OSError:
            yield
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # releases the lock

    return held()


# ---------------------------------------------------------------------------- pools
def pool_init(parent: int, warm: bool, flag: Any = None) -> None:
    """Initializer of valrod's pool workers: interrupt rules (``flag``: the parent's shared
    stop request), then the kernels loaded once."""
    interrupts.worker_init(parent, flag)
    if warm:
        try:
            warm_up()
        except Exception:  # noqa: BLE001 - a failed warm-up shows again in the first task
            pass


def local_pool(workers: int, warm: bool = True, flag: Any = None) -> Any:
    """A process pool of valrod workers (see ``pool_init``)."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, initializer=pool_init,
                               initargs=(os.getpid(), warm, flag))


def is_dask_client(obj: Any) -> bool:
    return type(obj).__name__ == "Client" and hasattr(obj, "get_executor") and hasattr(obj, "scheduler_info")


class _WarmUp:
    """Dask worker plugin: when a worker starts (also one that joins later) stop its
    statistical profiler (see WORKER_CONFIG) and load the kernels, in a thread beside the
    worker's event loop, so that no task compiles or loads them."""

    name = "valrod-warm-up"
    idempotent = True

    def setup(self, worker: Any) -> Any:
        import asyncio

        for name in ("profile", "profile-cycle"):
            pc = getattr(worker, "periodic_callbacks", {}).get(name)
            if pc is not None:
                pc.stop()
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            warm_up()
            return None
        return loop.run_in_executor(None, warm_up)

    def teardown(self, worker: Any) -> None:
        pass

    def transition(self, key: Any, start: Any, finish: Any, **kwargs: Any) -> None:
        pass


def dask_executor(client: Any, warm: bool = True) -> Any:
    """The concurrent.futures executor of a Dask client, with the warm-up plugin registered."""
    if warm:
        plugin: Any = _WarmUp()
        try:
            from distributed.diagnostics.plugin import WorkerPlugin

            class _Plugin(_WarmUp, WorkerPlugin):
                pass

            plugin = _Plugin()
        except ImportError:  # pragma: no cover
            pass
        register = getattr(client, "register_plugin", None) or client.register_worker_plugin
        register(plugin, name=_WarmUp.name)
    return client.get_executor(pure=False)


def connect(address: str, timeout: float = 5.0) -> Any:
    """A Dask client of the scheduler at address; ValueError (one line) if there is none
    within ``timeout`` seconds or distributed is not installed."""
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs dask's distributed: pip install 'valrod[dask]'") from None
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    try:  # a malformed address before a Client exists (a half-made one complains at exit)
        scheme, location = parse_address(address)
        try:
            from distributed.comm.registry import backends
            known = sorted(backends)
        except ImportError:  # pragma: no cover
            known = ["inproc", "tcp", "tls", "ucx", "ws", "wss"]
        if scheme not in known:
            raise ValueError(f"unknown scheme {scheme!r} (known: {', '.join(known)})")
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{address!r} is not a scheduler address (write tcp://HOST:PORT): {exc}") from None
    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"cannot reach the Dask scheduler at {address} within {timeout:g} s: "
                         f"{msg}") from None


#: Dask worker settings for valrod's tasks: no statistical profiler (a thread that samples
#: the task's stack every 10 ms, which slows valrod's Python-heavy continuation by ~30 %)
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}


def local_cluster(workers: int) -> Any:
    """A Dask LocalCluster of ``workers`` single-threaded processes and its client (the
    caller closes both: ``close_cluster``). distributed logs its warnings (memory, lost
    workers), but not the noise of a shutdown (``_ClosingNoise``, ``_stopping_quiet``);
    a stop signal sent to the whole process group (a Ctrl-C, a closed terminal) reaches
    this process alone (``_group_signals_blocked``)."""
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError("--dask-local needs dask's distributed: pip install 'valrod[dask]'") from None
    from multiprocessing import resource_tracker

    import dask

    with _group_signals_blocked():
        resource_tracker.ensure_running()  # it unblocks SIGINT and SIGTERM here as it starts
    with _group_signals_blocked(), dask.config.set(WORKER_CONFIG):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.WARNING)
    _stopping_quiet()
    client = Client(cluster, set_as_default=False)
    try:
        _register_quiet_shutdown(client)
    except BaseException:
        close_cluster(client, cluster)
        raise
    return client, cluster


#: seconds a worker is given to close when a stop signal ends the run: its task is dropped
STOP_GRACE = 0.5


def close_cluster(client: Any, cluster: Any) -> None:
    """Shut a local cluster down in order, each step also if the one before failed: the
    client, then the cluster (which retires and closes its workers before its scheduler).
    After a stop signal, each worker is first given ``STOP_GRACE`` seconds to close before
    it is killed (a running task does not finish: as a local pool is terminated)."""
    import asyncio

    with contextlib.suppress(Exception):
        client.close()
    if interrupts.pending() is not None:
        async def stop() -> None:
            nannies = list(getattr(cluster, "workers", {}).values())
            # a nanny waits 0.8 timeout for its worker to close, then kills it
            await asyncio.gather(*(n.close(timeout=STOP_GRACE / 0.8, reason="valrod-stop") for n in nannies),
                                 return_exceptions=True)

        with contextlib.suppress(Exception):
            cluster.sync(stop)
    with contextlib.suppress(Exception):
        cluster.close()


@contextlib.contextmanager
def _group_signals_blocked() -> Iterator[None]:
    """The stop signals (SIGINT, SIGTERM, SIGHUP) blocked in this thread within the block
    (one arriving meanwhile is handled after it).

    What starts within keeps the mask: the cluster's event loop thread, the workers its
    nannies start (also later, in place of a dead one; a nanny stops its worker through a
    queue, else with SIGKILL) and multiprocessing's resource tracker. A stop signal sent to
    the whole process group (Ctrl-C, a closed terminal) then reaches valrod alone, which
    stops the sweep and closes the cluster (``close_cluster``). Before, a SIGHUP killed the
    resource tracker (its successor printed a KeyError traceback per semaphore), a SIGINT
    printed a KeyboardInterrupt traceback per worker."""
    import signal
    import threading

    sigs = {getattr(signal, n) for n in interrupts.SIGNALS if hasattr(signal, n)}
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class _Stopping:
    """Logging filter of this process: below ERROR, nothing of distributed's once a stop
    signal is being handled (workers killed by the signal or by ``close_cluster``, their
    tasks lost: what the stop asked for)."""

    def filter(self, record: Any) -> bool:
        return record.levelno >= 40 or interrupts.pending() is None  # 40: logging.ERROR


_STOPPING = _Stopping()


def _stopping_quiet() -> None:
    """``_Stopping`` on the handlers of distributed's logger (a logger's own filters do not
    see the records of its children: distributed.nanny, distributed.scheduler, ...)."""
    import logging

    for h in logging.getLogger("distributed").handlers:
        h.addFilter(_STOPPING)


#: what a worker logs when its own shutdown cuts off its heartbeat (an ERROR with two chained
#: tracebacks: the connection to the scheduler closed under it) or the task it was running
#: (a sweep stopped by a signal): (logger, start, end) of the message
CLOSING_NOISE = (("distributed.worker", "Failed to communicate with scheduler during heartbeat", ""),
                 ("distributed.worker", "Unexpected exception during heartbeat", ""),
                 ("distributed.worker.state_machine", "Async instruction for", "ended with CancelledError"))


class _ClosingNoise:
    """Logging filter of a worker: drops CLOSING_NOISE once the worker is closing (or
    gone); the same messages while it runs are logged as before."""

    def __init__(self, worker: Any) -> None:
        import weakref

        self._worker = weakref.ref(worker)

    def filter(self, record: Any) -> bool:
        msg = str(record.msg)
        if not any(record.name == name and msg.startswith(a) and msg.endswith(b)
                   for name, a, b in CLOSING_NOISE):
            return True
        w = self._worker()
        return w is not None and getattr(getattr(w, "status", None), "name", "") in ("running", "paused")


class _QuietShutdown:
    """Dask worker plugin: the filter ``_ClosingNoise`` on the worker's loggers. It stays
    when the plugin is removed, since a worker removes its plugins before its last
    heartbeat is cut off."""

    name = "valrod-quiet-shutdown"
    idempotent = True

    def setup(self, worker: Any) -> None:
        import logging

        noise = _ClosingNoise(worker)
        for name in dict.fromkeys(name for name, _, _ in CLOSING_NOISE):
            logging.getLogger(name).addFilter(noise)

    def teardown(self, worker: Any) -> None:
        pass


def _register_quiet_shutdown(client: Any) -> None:
    from distributed.diagnostics.plugin import WorkerPlugin

    class _Plugin(_QuietShutdown, WorkerPlugin):
        pass

    client.register_plugin(_Plugin(), name=_QuietShutdown.name)


# ---------------------------------------------------------------------------- runner
def run(calls: Sequence[Call], *, executor: Any = None, workers: int | None = None,
        done: Callable[[int, Outcome], None] | None = None,
        then: Callable[[int, Outcome], Sequence[Call]] | None = None,
        warm: bool = True, poll: float = 0.1, drain: float = 0.0) -> list[Outcome]:
    """Outcomes of the calls, in order (see the module docstring); ``done(i, outcome)`` is
    called here as each finishes, in the order they finish, then ``then(i, outcome)``: the
    calls it returns are run too, as calls ``len(calls)``, ... of the outcomes.

    ``drain`` > 0 (local pool only): on a stop signal the running calls are asked to stop
    too (``interrupts.drain``) and given that many seconds to return; those that do are in
    ``Interrupted.partial`` with the finished ones. For calls that return what they have
    when interrupted (a chart's curves); others are simply cut, as without it."""
    results: dict[int, Outcome] = {}
    calls = list(calls)

    def finish(i: int, oc: Outcome) -> list[int]:
        """Record an outcome; the indices of the calls it adds."""
        results[i] = oc
        if done is not None:
            done(i, oc)
        first = len(calls)
        if then is not None:
            calls.extend(then(i, oc))
        return list(range(first, len(calls)))

    n = min(int(workers or 1), len(calls))
    if executor is None and n <= 1:
        _run_here(calls, results, finish, drain > 0)
    elif executor is None:
        _run_pool(calls, n, results, finish, warm, poll, drain)
    else:
        if is_dask_client(executor):
            executor = dask_executor(executor, warm)
        _run_executor(calls, executor, results, finish, poll)
    return [results[i] for i in range(len(calls))]


Finish = Callable[[int, Outcome], list[int]]


def _run_here(calls: list[Call], results: dict[int, Outcome], finish: Finish, drain: bool = False) -> None:
    """The calls one after the other here; with ``drain`` a call that returns after a stop
    signal (what it had) is kept in ``Interrupted.partial``, as from a drained pool."""
    i = 0
    while i < len(calls):  # finish may add calls
        task, inputs = calls[i]
        if interrupts.pending() is not None:
            raise interrupts.Interrupted(interrupts.pending() or 0, partial=dict(results))
        try:
            oc = execute(task, inputs)
        except interrupts.Interrupted as exc:
            raise interrupts.Interrupted(exc.signum, partial=dict(results)) from None
        if interrupts.pending() is not None:  # stopped inside the call: not a finished one
            if drain:
                results[i] = oc
            raise interrupts.Interrupted(interrupts.pending() or 0, partial=dict(results))
        finish(i, oc)
        i += 1


def _wait(futures: dict[Any, int], poll: float, results: dict[int, Outcome]) -> Iterator[Any]:
    """Futures as they finish, also those added to ``futures`` meanwhile; Interrupted on a
    stop signal. Each future reports itself once, through a done-callback into a queue, so
    a poll costs O(1) however many are pending (``concurrent.futures.wait`` rescans them all:
    8000 calls finishing one by one took 16 s of polling)."""
    import queue
    from itertools import islice

    done: queue.SimpleQueue[Any] = queue.SimpleQueue()
    known = 0  # futures[:known] have their callback (a dict keeps its insertion order)
    outstanding = 0
    while True:
        if len(futures) > known:  # added meanwhile (a rerun, an added call)
            for f in islice(futures, known, None):
                outstanding += 1
                f.add_done_callback(done.put)  # at once if already done
            known = len(futures)
        if not outstanding:
            return
        if interrupts.pending() is not None:
            raise interrupts.Interrupted(interrupts.pending() or 0, partial=dict(results))
        try:
            f = done.get(timeout=poll)
        except queue.Empty:
            continue
        outstanding -= 1
        yield f


def _run_pool(calls: list[Call], workers: int, results: dict[int, Outcome], finish: Finish,
              warm: bool, poll: float, drain: float = 0.0) -> None:
    from collections import defaultdict
    from concurrent.futures.process import BrokenProcessPool

    tries: dict[int, int] = defaultdict(int)
    todo = list(range(len(calls)))
    flag = interrupts.shared_flag() if drain > 0 else None
    while todo:
        pool = local_pool(workers, warm, flag)
        futs: dict[Any, int] = {}
        clean = False
        broken: list[int] = []
        submit = partial(_submit, pool, calls, futs, broken)
        try:
            submit(todo)
            for f in _wait(futs, poll, results):
                i = futs[f]
                try:
                    oc = f.result()
                except BrokenProcessPool as exc:  # a worker died: this call runs again
                    if interrupts.pending() is not None:
                        continue  # killed by the same signal as this process
                    tries[i] += 1
                    if tries[i] > RETRIES:
                        submit(finish(i, _worker_died(exc)))
                    else:
                        broken.append(i)
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. an input that cannot be pickled
                    oc = Outcome("failed", error=f"{type(exc).__name__}: {exc}",
                                 error_type=type(exc).__name__, message=str(exc))
                submit(finish(i, oc))
            if interrupts.pending() is not None:
                raise interrupts.Interrupted(interrupts.pending() or 0, partial=dict(results))
            clean = True
        except interrupts.Interrupted as exc:
            if flag is None:
                raise
            _drained(flag, exc.signum, futs, results, drain)
            raise interrupts.Interrupted(exc.signum, partial=dict(results)) from None
        finally:
            if clean and not broken:
                pool.shutdown(wait=True)
            else:
                interrupts.stop_pool(pool, list(futs))
        todo = sorted(broken)


def _drained(flag: Any, signum: int, futs: dict[Any, int], results: dict[int, Outcome],
             seconds: float) -> None:
    """Pass the stop on to the workers and record the outcomes of the running calls that
    return within ``seconds`` (those not started are cancelled)."""
    from concurrent.futures import wait

    running = [f for f in futs if not f.cancel() and futs[f] not in results]
    interrupts.drain(flag, signum)
    finished, _ = wait(running, timeout=seconds)
    for f in finished:
        try:
            oc = f.result()
        except BaseException:  # noqa: BLE001 - cut without a result: nothing to keep
            continue
        results[futs[f]] = oc


def _submit(pool: Any, calls: list[Call], futs: dict[Any, int], broken: list[int] | None,
            indices: list[int]) -> None:
    """Submit calls to the pool; with ``broken``, a call the pool refuses because a worker
    died meanwhile goes there (it runs in the next pool)."""
    from concurrent.futures.process import BrokenProcessPool

    for j in indices:
        try:
            futs[pool.submit(execute, *calls[j])] = j
        except BrokenProcessPool:
            if broken is None:
                raise
            broken.append(j)


def _run_executor(calls: list[Call], executor: Any, results: dict[int, Outcome], finish: Finish,
                  poll: float) -> None:
    """On a caller's executor (Dask's retries a task whose worker died on another worker)."""
    futs: dict[Any, int] = {}
    submit = partial(_submit, executor, calls, futs, None)
    try:
        submit(list(range(len(calls))))
        for f in _wait(futs, poll, results):
            i = futs[f]
            try:
                oc = f.result()
            except Exception as exc:  # noqa: BLE001 - lost by the executor (a Dask KilledWorker)
                oc = Outcome("failed", error=f"{type(exc).__name__}: {exc}", error_type=type(exc).__name__,
                             message=str(exc))
            submit(finish(i, oc))
    except BaseException:
        for f in futs:
            f.cancel()
        raise
