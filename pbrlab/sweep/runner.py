"""Run a sweep chunk by chunk: in this process, in local worker processes, or on a Dask cluster.

Workers only compute (:func:`compute_chunk` takes the spec as a plain dict and returns an
Arrow table); this process writes every file, so Dask workers need no shared filesystem.
Each finished chunk is written atomically as soon as it arrives, so an interrupted sweep
(Ctrl-C, ``kill -9``, a lost node) keeps its finished chunks and ``resume=True`` computes
only the rest. The engine is deterministic, so a spec gives the same rows in every mode.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from .spec import SweepSpec, engine_columns, load_spec, parse_spec
from .store import MANIFEST, SweepStore, check_manifest, is_sweep_store, load_results, read_manifest


class SweepRefused(ValueError):
    """The sweep cannot start as asked (its folder, its Dask scheduler, another sweep on it); one line."""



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


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_out(spec: SweepSpec, out: str | Path, *, resume: bool = False) -> bool:
    """Check, before any work, that ``out`` can receive this sweep; return whether it resumes one.

    Without ``resume`` the folder must be absent or empty. With ``resume`` it may also hold
    an earlier store of the same spec (same digest). Raises :class:`SweepRefused` (a
    ValueError, one line) otherwise.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SweepRefused(f"output path {str(out)!r} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not is_sweep_store(out):
            raise SweepRefused(f"output directory {str(out)!r} is not empty and is not a pbrlab sweep; "
                               "choose another --out")
        if not resume:
            raise SweepRefused(f"output directory {str(out)!r} already holds pbrlab results; "
                               "use --resume or another --out")
        if not (out / MANIFEST).is_file():
            raise SweepRefused(f"{str(out)!r} is a pbrlab output but not a sweep (no {MANIFEST}); "
                               "use another --out")
        try:
            check_manifest(read_manifest(out), spec, out)
        except ValueError as exc:  # another spec, schema or version; an unreadable manifest
            raise SweepRefused(str(exc)) from None
        if not os.access(out, os.W_OK):
            raise SweepRefused(f"cannot write in {str(out)!r}")
        return True
    base = _nearest_existing(out)
    if not base.is_dir():
        raise SweepRefused(f"{str(base)!r} is not a directory; cannot create {str(out)!r} there")
    try:  # the only sure test of writability
        Path(tempfile.mkdtemp(prefix=f".{out.name}.probe-", dir=base)).rmdir()
    except OSError as exc:
        raise SweepRefused(f"cannot create a folder in {str(base)!r}: {exc.strerror}") from None
    return False


def _init_worker(threads: int) -> None:
    """Process-pool initializer: share the cores among workers; leave Ctrl-C to the parent.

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


def _local_pool(spec_dict: dict, todo: list[int], workers: int) -> Iterator[tuple[int, pa.Table]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    threads = max(1, (os.cpu_count() or 1) // workers)
    pool = ProcessPoolExecutor(min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                               initializer=_init_worker, initargs=(threads,))
    try:
        futures = {pool.submit(compute_chunk, spec_dict, i): i for i in todo}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    except BaseException:  # Ctrl-C, a failed chunk, or the caller stopped: stop the workers now
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
    """
    t0 = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if dask_address is not None and workers > 1:
        raise ValueError("use either Dask or local worker processes, not both")
    out = Path(out)
    resuming = check_out(spec, out, resume=resume)
    client = connect_dask(dask_address) if dask_address is not None else None  # before creating anything
    lock = None
    try:
        store = SweepStore.open(out, spec) if resuming else SweepStore.create(out, spec)
        lock = _lock(out)  # one sweep at a time writes a store
        store.clean()  # temporary files of an interrupted writer: no writer runs now
        done = store.done_chunks()
        todo = [c.index for c in store.chunks if c.index not in done]
        if on_start is not None:
            on_start(len(done), len(store.chunks))
        computed = _compute(store, todo, workers, client, progress)
    finally:
        if client is not None:
            client.close()
        if lock is not None:
            lock.close()
    table = load_results(out)
    from .summary import write_summary  # summary.md, summary.json and the figures

    write_summary(table, spec, out)
    runs = sum(store.chunks[i].stop - store.chunks[i].start for i in computed)
    return SweepResult(table, out, computed, runs, time.perf_counter() - t0)


def _lock(out: Path):
    """An exclusive lock on the store's manifest, held until the returned file is closed."""
    fh = open(out / MANIFEST, "rb")  # noqa: SIM115 (held open: the lock lives as long as it)
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return fh
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise SweepRefused(f"another pbrlab sweep is writing {str(out)!r}; wait for it to end or choose "
                           "another --out") from None
    return fh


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
