"""The one runner of sweeps and tunes: tasks computed in this process, in local worker processes, or on Dask.

A task is ``fn(payload, arg)``: ``fn`` a module-level (picklable) function, ``payload`` what every task
shares (a spec as a plain dict), ``arg`` what this one computes (a sweep's chunk index, a tune's
candidates). Workers only compute; the caller writes every file, so Dask workers need no shared
filesystem. The engine is deterministic and its runs independent of one another, so a task gives the
same result wherever it runs.

Local workers (:class:`LocalPool`) are processes of this module's own
(:class:`multiprocessing.Process`, spawned) that live as long as the pool and are fed tasks through a
queue, so one pool serves a whole sweep, or every generation of a tune. Their handles are kept: they
are stopped with :meth:`~multiprocessing.Process.terminate` on Ctrl-C, on a failed task, or when the
caller stops, and a worker that dies (``kill -9``, out of memory) ends the run with :class:`WorkerDied`
instead of a wait for a result that never comes. A result goes back through a file (pickled, then
renamed into place) and only the file's name through the pipe: a message that small is written at
once, so a worker killed at any moment never leaves half a message that would block the parent.

Workers on a cold compile cache compile the same functions at once, each into the one cache; numba's
saves are made safe for that by :func:`pbrlab.numba_cache.lock_cache_writes`, which every process that
loads numba through pbrlab (:func:`pbrlab.jit.load`, as :func:`init_worker` does) installs.
"""

from __future__ import annotations

import os
import pickle
import queue
import shutil
import signal
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Hashable, Iterator, Sequence
from typing import Any, TypeVar

from .. import checks, registry

Task = Callable[[Any, Any], Any]
K = TypeVar("K", bound=Hashable)
"""The key of a task (a chunk index, a candidate's), given back with its result."""


class WorkerDied(ChildProcessError):
    """A local worker process ended before its task was done (killed, out of memory, crashed); one line."""


def init_worker(threads: int) -> None:
    """Set up a local worker process: share the cores among workers; leave Ctrl-C to the parent.

    A worker whose parent dies (``kill -9``) ends itself within a second instead of living on.

    Parameters
    ----------
    threads : int
        Numba threads of this worker (a count).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .. import jit

    jit.load().set_num_threads(threads)  # numba through pbrlab: its cache folder, and saves safe across workers
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="pbrlab-parent-watch", daemon=True).start()


def sendable(exc: BaseException, what: str) -> BaseException:
    """``exc`` with the worker's traceback as a note, or a RuntimeError of its text if it does not pickle.

    Parameters
    ----------
    exc : BaseException
        What a task raised.
    what : str
        Whose worker (``"sweep"``, ``"tune"``), for the note.
    """
    text = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 (any failure to pickle)
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    exc.add_note(f"raised in a {what} worker process:\n{text}")
    return exc


def _worker(fn: Task, payload: Any, threads: int, what: str, tasks, results, folder: str,
            laws: list[tuple[str, str]]) -> None:
    """Body of a local worker: compute the tasks ``(key, arg)`` read from ``tasks`` until None, hand each back."""
    init_worker(threads)
    registry.load_plugins(laws)  # the laws the parent registered beside the built-in ones
    for key, arg in iter(tasks.get, None):
        try:
            result = fn(payload, arg)
            path = os.path.join(folder, f"result-{os.getpid()}-{time.monotonic_ns()}.pickle")
            with open(path + ".tmp", "wb") as fh:
                pickle.dump(result, fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(path + ".tmp", path)
        except BaseException as exc:  # noqa: BLE001 (sent to the parent, which raises it)
            results.put((key, None, sendable(exc, what)))
            return
        results.put((key, path, None))


def _read(path: str) -> Any:
    with open(path, "rb") as fh:
        result = pickle.load(fh)  # noqa: S301 (a file our own worker wrote a moment ago)
    os.unlink(path)
    return result


class LocalPool:
    """``workers`` spawned processes computing ``fn(payload, arg)``; use it with ``with`` and :meth:`map`.

    Parameters
    ----------
    fn : callable
        ``fn(payload, arg)``, a module-level function.
    payload : object
        What every task shares (picklable), sent once to each worker.
    workers : int
        Worker processes (a count >= 1).
    what : str
        Whose workers (``"sweep"``, ``"tune"``): process names and messages.
    item, items : str
        What a task computes and what is kept of a run cut short, for the message of :class:`WorkerDied`
        (``"chunk"``, ``"chunks"``).
    """

    def __init__(self, fn: Task, payload: Any, workers: int, what: str, item: str = "task",
                 items: str = "results") -> None:
        import multiprocessing as mp

        self.workers = checks.integer("workers", workers, low=1, high=4096)
        self.what, self.item, self.items = what, item, items
        ctx = mp.get_context("spawn")
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        self._tasks, self._results = ctx.Queue(), ctx.Queue()
        self._folder = tempfile.mkdtemp(prefix=f"pbrlab-{what}-results-")
        laws = registry.plugins()
        self._procs = [ctx.Process(target=_worker, args=(fn, payload, threads, what, self._tasks, self._results,
                                                         self._folder, laws),
                                   daemon=True, name=f"pbrlab-{what}-worker-{k}") for k in range(self.workers)]
        self._started: list = []
        self._clean = True  # every task handed out came back: the workers may be ended gently

    def __enter__(self) -> LocalPool:
        try:
            for p in self._procs:
                p.start()
                self._started.append(p)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def map(self, tasks: Sequence[tuple[K, Any]]) -> Iterator[tuple[K, Any]]:
        """Compute every ``(key, arg)`` of ``tasks``; yield ``(key, result)`` as each finishes (any order).

        Parameters
        ----------
        tasks : sequence of (key, arg)
            The tasks.

        Raises
        ------
        WorkerDied
            A worker ended before its task was done.
        """
        self._clean = False
        for task in tasks:
            self._tasks.put(task)
        left, grace = len(tasks), 5  # grace: polls after every worker ended, for a result still in the pipe
        while left:
            try:
                key, path, exc = self._results.get(timeout=0.2)
            except queue.Empty:
                self._check()
                grace -= all(p.exitcode == 0 for p in self._procs)
                if grace < 0:
                    raise WorkerDied(f"the {self.what} workers ended with {self.item}s left undone; the "
                                     f"{self.items} finished so far are kept: continue with --resume") from None
                continue
            if exc is not None:
                raise exc
            left -= 1
            yield key, _read(path)
        self._clean = True

    def _check(self) -> None:
        """Raise WorkerDied if a worker process ended abnormally."""
        for p in self._procs:
            if p.exitcode not in (None, 0):
                how = f"was killed by signal {-p.exitcode}" if p.exitcode < 0 else f"exited with status {p.exitcode}"
                raise WorkerDied(f"{self.what} worker process {p.pid} {how} before its {self.item} was done; the "
                                 f"{self.items} finished so far are kept: continue with --resume")

    def close(self) -> None:
        """Stop the workers (terminated if tasks were left) and remove the results folder."""
        if self._clean:
            for _ in self._started:
                self._tasks.put(None)
        for p in self._started:
            if not self._clean:  # stopped early: the workers still have tasks; stop them now
                p.terminate()
        for p in self._started:
            p.join(timeout=10.0)
            if p.is_alive():
                p.kill()
                p.join()
        self._started = []
        self._tasks.cancel_join_thread()  # tasks nobody will read must not hold this process at exit
        self._tasks.close()
        self._results.close()
        shutil.rmtree(self._folder, ignore_errors=True)


def in_process(fn: Task, payload: Any, tasks: Sequence[tuple[K, Any]]) -> Iterator[tuple[K, Any]]:
    """Compute the tasks here, in order; yield ``(key, result)``.

    Parameters
    ----------
    fn : callable
        ``fn(payload, arg)``.
    payload : object
        What every task shares.
    tasks : sequence of (key, arg)
        The tasks.
    """
    for key, arg in tasks:
        yield key, fn(payload, arg)


def connect_dask(address: str, refused: type[ValueError]):
    """A ``dask.distributed.Client`` of the scheduler at ``address``; ``refused`` (one line) if it fails.

    Parameters
    ----------
    address : str
        The scheduler's address (``tcp://host:8786``).
    refused : type
        The exception raised (a ValueError subclass).
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise refused("--dask needs dask.distributed: pip install 'pbrlab[dask]'") from None
    try:
        return Client(address, timeout="10s")
    except Exception as exc:  # noqa: BLE001 (timeouts, bad addresses, refused connections alike)
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise refused(f"cannot connect to the Dask scheduler at {address!r}: {text}") from None


def _with_laws(fn: Task, laws: list[tuple[str, str]], payload: Any, arg: Any) -> Any:
    """``fn(payload, arg)`` on a Dask worker, after registering there the laws the client registered."""
    registry.load_plugins(laws)
    return fn(payload, arg)


def dask_map(client, fn: Task, payload: Any, tasks: Sequence[tuple[K, Any]],
             prefix: str) -> Iterator[tuple[K, Any]]:
    """Compute the tasks on the Dask cluster of ``client``; yield ``(key, result)`` as each finishes.

    Parameters
    ----------
    client : dask.distributed.Client
        The cluster.
    fn : callable
        ``fn(payload, arg)``, importable on the workers.
    payload : object
        What every task shares.
    tasks : sequence of (key, arg)
        The tasks.
    prefix : str
        Start of the Dask keys (the task's key follows), so that equal tasks of one run share a key.
    """
    from dask.distributed import as_completed

    laws = registry.plugins()
    futures = {client.submit(_with_laws, fn, laws, payload, arg, key=f"{prefix}-{key}"): key for key, arg in tasks}
    try:
        for fut in as_completed(list(futures)):
            result = fut.result()
            yield futures[fut], result
            fut.release()
    finally:
        client.cancel([f for f in futures if not f.done()])


__all__ = ["LocalPool", "WorkerDied", "connect_dask", "dask_map", "in_process", "init_worker", "sendable"]
