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

Chunks are spread by the one runner of sweeps and tunes (:mod:`pbrlab.jobs.runner`): local
workers (``workers > 1``) are spawned processes of a :class:`~pbrlab.jobs.runner.LocalPool`, fed
chunk indices through a queue and stopped on Ctrl-C, on a failed chunk, or when the caller stops; a
worker that dies (``kill -9``, out of memory) ends the sweep with :class:`WorkerDied` instead of a
wait for a chunk that never comes.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from filelock import BaseFileLock, FileLock

from ..jobs import runner as jobs_runner
from ..jobs.runner import LocalPool, WorkerDied, dask_map, in_process
from ..jobs.store import LOCK, take_lock
from .spec import SweepSpec, engine_columns, load_spec, parse_spec
from .store import SweepRefused, SweepStore, load_results

LOCK_CLASS: type[BaseFileLock] = FileLock
"""The lock of a store: filelock's best one for this platform (a test may put ``SoftFileLock``)."""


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


def _local_pool(spec_dict: dict, todo: list[int], workers: int) -> Iterator[tuple[int, pa.Table]]:
    """Compute the chunks ``todo`` in ``workers`` spawned processes (:class:`pbrlab.jobs.runner.LocalPool`);
    yield ``(index, table)`` as each finishes.

    On Ctrl-C, a failed chunk, a dead worker or a caller that stops iterating, every worker still
    running is terminated (SIGTERM) and joined.

    Parameters
    ----------
    spec_dict : dict
        ``SweepSpec.to_dict()`` of the sweep.
    todo : list of int
        Chunk indices.
    workers : int
        Most worker processes (a count).
    """
    with LocalPool(compute_chunk, spec_dict, min(workers, len(todo)), "sweep", "chunk", "chunks") as pool:
        yield from pool.map([(i, i) for i in todo])


def connect_dask(address: str):
    """A ``dask.distributed.Client`` of the scheduler at ``address``; SweepRefused (one line) if it fails.

    Parameters
    ----------
    address : str
        The scheduler's address (``tcp://host:8786``).
    """
    return jobs_runner.connect_dask(address, SweepRefused)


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
        results = dask_map(client, compute_chunk, spec_dict, [(i, i) for i in todo], f"pbrlab-chunk-{spec.digest[:12]}")
    elif workers > 1 and len(todo) > 1:
        results = _local_pool(spec_dict, todo, workers)
    else:
        results = in_process(compute_chunk, spec_dict, [(i, i) for i in todo])
    written = []
    with tqdm(total=spec.n_runs, initial=spec.n_runs - left, unit="run", desc=f"sweep {spec.name}",
              file=sys.stderr, disable=not progress, dynamic_ncols=True, smoothing=0.1) as bar:
        for index, table in results:
            store.write_chunk(index, table)
            written.append(index)
            bar.update(size[index])
    return written


__all__ = ["LOCK_CLASS", "SweepRefused", "SweepResult", "WorkerDied", "check_out", "compute_chunk", "connect_dask",
           "run_sweep"]
