"""Run a sweep chunk by chunk: in this process, in local worker processes, or on a Dask cluster.

Workers only compute (:func:`compute_chunk` takes the spec as a plain dict and returns an
Arrow table); this process writes every file, so Dask workers need no shared filesystem.
Each finished chunk is written atomically as soon as it arrives, so an interrupted sweep
(Ctrl-C, ``kill -9``, a lost node) keeps its finished chunks and ``resume=True`` computes
only the rest. The engine is deterministic, so a spec gives the same rows in every mode.

One sweep at a time writes a store. :func:`run_sweep` takes the store's lock
(``OUT/.pbrlab.lock``, a :class:`filelock.FileLock`: ``flock`` on POSIX, the Windows lock on
Windows, a lock by the file's existence where neither exists) before it creates or inspects
the store, and holds it until the summary is written; a second sweep on the same folder is
refused at once (:class:`SweepRefused`), whether the first is creating, computing or
summarizing. A folder that no sweep has claimed (no lock file: a user's folder, an older
store) is judged before anything is written in it.

Local workers (``workers > 1``) are processes of this module's own
(:class:`multiprocessing.Process`, spawned), fed chunk indices through a queue: their handles
are kept, so they are stopped with :meth:`~multiprocessing.Process.terminate` on Ctrl-C, on a
failed chunk, or when the caller stops, and a worker that dies (``kill -9``, out of memory)
ends the sweep with :class:`WorkerDied` instead of a wait for a chunk that never comes.
"""

from __future__ import annotations

import json
import os
import pickle
import queue
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from filelock import BaseFileLock, FileLock

from ..jobs.store import LOCK, take_lock
from .spec import SweepSpec, engine_columns, load_spec, parse_spec
from .store import SweepRefused, SweepStore, load_results

LOCK_CLASS: type[BaseFileLock] = FileLock
"""The lock of a store: filelock's best one for this platform (a test may put ``SoftFileLock``)."""


class WorkerDied(ChildProcessError):
    """A local worker process ended before its chunk was done (killed, out of memory, crashed); one line."""


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    table : pyarrow.Table
        All runs (row columns and metrics), sorted by run.
    out : Path
        The output folder.
    computed : list of int
        Indices of the chunks computed by this call (the others were already done).
    runs_computed : int
        Runs in those chunks.
    seconds : float
        Wall-clock time of the call [s].
    """

    table: pa.Table
    out: Path
    computed: list[int] = field(default_factory=list)
    runs_computed: int = 0
    seconds: float = 0.0


_LAST: dict[str, SweepSpec] = {}


def _parsed(spec_dict: dict) -> SweepSpec:
    """parse_spec, once per spec in a worker process (validation and chunk list are not free)."""
    key = json.dumps(spec_dict, sort_keys=True)
    if key not in _LAST:
        _LAST.clear()
        _LAST[key] = parse_spec(spec_dict)
    return _LAST[key]


def compute_chunk(spec_dict: dict, index: int) -> pa.Table:
    """Simulate chunk ``index`` of the sweep ``spec_dict``; picklable, for process pools and Dask workers.

    Parameters
    ----------
    spec_dict : dict
        ``SweepSpec.to_dict()`` of the sweep.
    index : int
        The chunk's index in ``spec.chunks()``.

    Returns
    -------
    pyarrow.Table
        One row per run of the chunk: all row columns of the spec, then all metric columns.
    """
    from ..batch import simulate_batch

    spec = _parsed(spec_dict)
    chunk = spec.chunks()[index]
    rows = spec.rows(chunk.start, chunk.stop)
    res = simulate_batch(engine_columns(rows), chunk.scenario, chunk.Ts, D_min=spec.D_min, D_max=spec.D_max)
    columns = {name: np.asarray(v) for name, v in rows.items()}
    for name, v in res.metrics.items():
        if name in columns:
            raise ValueError(f"metric {name!r} has the name of a row column")
        columns[name] = np.ascontiguousarray(v)
    return pa.table(columns)


def check_out(spec: SweepSpec, out: str | Path, *, resume: bool = False) -> bool:
    """Check, before any work, that ``out`` can receive this sweep; return whether it resumes one.

    The store's own judgement (:meth:`pbrlab.jobs.store.Store.check`): without ``resume`` the folder
    must be absent or empty (the lock file aside); with ``resume`` it may also hold an earlier store of
    the same spec (same digest). Raises :class:`SweepRefused` (a ValueError, one line) otherwise.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    out : str or Path
        The folder.
    resume : bool
        Accept an earlier store of the same spec.
    """
    return SweepStore.check(out, spec, resume=resume)


def _init_worker(threads: int) -> None:
    """Set up a local worker process: share the cores among workers; leave Ctrl-C to the parent.

    A worker whose parent dies (``kill -9``) ends itself within a second instead of living on.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import threading

    import numba

    numba.set_num_threads(threads)
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="pbrlab-parent-watch", daemon=True).start()


def _in_process(spec_dict: dict, todo: list[int]) -> Iterator[tuple[int, pa.Table]]:
    for index in todo:
        yield index, compute_chunk(spec_dict, index)


def _sendable(exc: BaseException) -> BaseException:
    """``exc`` with the worker's traceback as a note, or a RuntimeError of its text if it does not pickle."""
    text = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 (any failure to pickle)
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    exc.add_note(f"raised in a sweep worker process:\n{text}")
    return exc


def _pool_worker(spec_dict: dict, threads: int, tasks, results, folder: str) -> None:
    """Body of a local worker: compute the chunk indices read from ``tasks`` until None, hand each table back.

    A table goes through an Arrow file in ``folder`` and only its name through the ``results`` pipe: a message
    that small is written to the pipe at once, so a worker killed at any moment never leaves half a message
    that would block the parent's read for ever.
    """
    _init_worker(threads)
    for index in iter(tasks.get, None):
        try:
            table = compute_chunk(spec_dict, index)
            path = os.path.join(folder, f"chunk-{index}.arrow")
            with pa.OSFile(path + ".tmp", "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)
            os.replace(path + ".tmp", path)
        except BaseException as exc:  # noqa: BLE001 (sent to the parent, which raises it)
            results.put((index, None, _sendable(exc)))
            return
        results.put((index, path, None))


def _read_chunk(path: str) -> pa.Table:
    """The table a worker left in ``path`` (the file is removed)."""
    with pa.OSFile(path, "rb") as source:
        table = pa.ipc.open_file(source).read_all()
    os.unlink(path)
    return table


def _local_pool(spec_dict: dict, todo: list[int], workers: int) -> Iterator[tuple[int, pa.Table]]:
    """Compute the chunks ``todo`` in ``workers`` spawned processes; yield ``(index, table)`` as each finishes.

    The worker processes are kept as :class:`multiprocessing.Process` handles (no pool object),
    so they are stopped by public API alone: on Ctrl-C, a failed chunk, a dead worker or a caller
    that stops iterating, every worker still running is terminated (SIGTERM) and joined.
    """
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    n = min(workers, len(todo))
    threads = max(1, (os.cpu_count() or 1) // n)
    tasks, results = ctx.Queue(), ctx.Queue()
    for index in [*todo, *[None] * n]:
        tasks.put(index)
    folder = tempfile.mkdtemp(prefix="pbrlab-sweep-chunks-")
    procs = [ctx.Process(target=_pool_worker, args=(spec_dict, threads, tasks, results, folder), daemon=True,
                         name=f"pbrlab-sweep-worker-{k}") for k in range(n)]
    started: list = []
    left, grace = len(todo), 5  # grace: polls after every worker ended, for a result still in the pipe
    try:
        for p in procs:
            p.start()
            started.append(p)
        while left:
            try:
                index, path, exc = results.get(timeout=0.2)
            except queue.Empty:
                _check_workers(procs)
                grace -= all(p.exitcode == 0 for p in procs)
                if grace < 0:
                    raise WorkerDied("the sweep workers ended with chunks left undone; the chunks finished so far "
                                     "are kept: continue with --resume") from None
                continue
            if exc is not None:
                raise exc
            left -= 1
            yield index, _read_chunk(path)
    finally:
        for p in started:
            if left:  # stopped early: the workers still have chunks; stop them now
                p.terminate()
        for p in started:
            p.join(timeout=10.0)
            if p.is_alive():
                p.kill()
                p.join()
        tasks.cancel_join_thread()  # indices nobody will read must not hold this process at exit
        tasks.close()
        results.close()
        shutil.rmtree(folder, ignore_errors=True)


def _check_workers(procs: list) -> None:
    """Raise WorkerDied if a worker process ended abnormally."""
    for p in procs:
        if p.exitcode not in (None, 0):
            how = f"was killed by signal {-p.exitcode}" if p.exitcode < 0 else f"exited with status {p.exitcode}"
            raise WorkerDied(f"sweep worker process {p.pid} {how} before its chunk was done; the chunks finished "
                             "so far are kept: continue with --resume")


def connect_dask(address: str):
    """A ``dask.distributed.Client`` of the scheduler at ``address``; ValueError (one line) if it fails."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise SweepRefused("--dask needs dask.distributed: pip install 'pbrlab[dask]'") from None
    try:
        return Client(address, timeout="10s")
    except Exception as exc:  # noqa: BLE001 (timeouts, bad addresses, refused connections alike)
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SweepRefused(f"cannot connect to the Dask scheduler at {address!r}: {text}") from None


def _dask(client, spec_dict: dict, todo: list[int], digest: str) -> Iterator[tuple[int, pa.Table]]:
    from dask.distributed import as_completed

    futures = {client.submit(compute_chunk, spec_dict, i, key=f"pbrlab-chunk-{digest[:12]}-{i}"): i
               for i in todo}
    try:
        for fut in as_completed(list(futures)):
            table = fut.result()
            yield futures[fut], table
            fut.release()
    finally:
        client.cancel([f for f in futures if not f.done()])


def run_sweep(spec: SweepSpec | str | Path, out: str | Path, *, workers: int = 1, dask_address: str | None = None,
              resume: bool = False, progress: bool = True,
              on_start: Callable[[int, int], None] | None = None) -> SweepResult:
    """Run every missing chunk of ``spec``, writing ``out``; return all results.

    Parameters
    ----------
    spec : SweepSpec, str or Path
        The sweep, or the path of its TOML file.
    out : str or Path
        Output folder: absent or empty, or (with ``resume``) an earlier store of the same spec.
    workers : int
        Local worker processes (1: compute in this process). Ignored with ``dask_address``.
    dask_address : str, optional
        Address of a Dask scheduler (``tcp://host:8786``) to compute the chunks on.
    resume : bool
        Continue the sweep already in ``out``: compute only the chunks it lacks (an absent or empty
        ``out`` starts afresh).
    progress : bool
        Show a progress bar (runs) on stderr.
    on_start : callable, optional
        Called as ``on_start(done_chunks, total_chunks)`` once the store is open, before computing.

    Returns
    -------
    SweepResult
        The table of all runs (sorted by run), the folder and what this call computed.

    Raises
    ------
    SweepRefused
        Before any work, one line: ``out`` is a file, a folder that is not this sweep's, a store
        another sweep is writing (its lock is held), or the Dask scheduler cannot be reached.
    WorkerDied
        A local worker process ended before its chunk was done; the chunks written stay.
    """
    t0 = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if dask_address is not None and workers > 1:
        raise ValueError("use either Dask or local worker processes, not both")
    out = Path(out)
    if not (out / LOCK).exists():  # a folder no sweep has claimed is judged before Dask and any write
        SweepStore.check(out, spec, resume=resume)
    client = connect_dask(dask_address) if dask_address is not None else None  # before creating anything
    store = None
    try:
        store = SweepStore.open(out, spec, resume=resume, lock_class=LOCK_CLASS)  # one sweep at a time
        done = store.done_chunks()
        todo = [c.index for c in store.chunks if c.index not in done]
        if on_start is not None:
            on_start(len(done), len(store.chunks))
        computed = _compute(store, todo, workers, client, progress)
        if client is not None:
            client.close()
            client = None
        table = load_results(out)
        from .summary import write_summary  # summary.md, summary.json and the figures

        write_summary(table, spec, out)
    finally:
        if client is not None:
            client.close()
        if store is not None:
            store.close()
    runs = sum(store.chunks[i].stop - store.chunks[i].start for i in computed)
    return SweepResult(table, out, computed, runs, time.perf_counter() - t0)


def _lock(out: Path) -> BaseFileLock:
    """Make the folder ``out`` if needed and take its store's lock (:data:`LOCK_CLASS`); SweepRefused at once if
    another holds it. Release the returned lock with ``release()``.

    Parameters
    ----------
    out : Path
        The sweep's folder.
    """
    return take_lock(out, "sweep", SweepRefused, LOCK_CLASS)


def _compute(store: SweepStore, todo: list[int], workers: int, client, progress: bool) -> list[int]:
    """Compute the chunks ``todo`` and write each as it arrives; return them in the order written."""
    from tqdm import tqdm

    spec = store.spec
    spec_dict = spec.to_dict()
    size = {c.index: c.stop - c.start for c in store.chunks}
    left = sum(size[i] for i in todo)
    results: Iterable[tuple[int, pa.Table]]
    if not todo:
        results = ()
    elif client is not None:
        results = _dask(client, spec_dict, todo, spec.digest)
    elif workers > 1 and len(todo) > 1:
        results = _local_pool(spec_dict, todo, workers)
    else:
        results = _in_process(spec_dict, todo)
    written = []
    with tqdm(total=spec.n_runs, initial=spec.n_runs - left, unit="run", desc=f"sweep {spec.name}",
              file=sys.stderr, disable=not progress, dynamic_ncols=True, smoothing=0.1) as bar:
        for index, table in results:
            store.write_chunk(index, table)
            written.append(index)
            bar.update(size[index])
    return written
