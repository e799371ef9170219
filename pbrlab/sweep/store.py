"""The on-disk store of a sweep: a manifest and one Parquet file per chunk, each complete or absent.

A sweep's store is a :class:`pbrlab.jobs.store.Store` (the lock, the manifest with the spec's
digest and the atomic parts, shared with the tune). Layout of an output folder ``OUT``::

    OUT/.pbrlab.lock               the lock of the one sweep writing OUT; made first, before anything is looked at
    OUT/.pbrlab                    marker: a pbrlab output (see :mod:`pbrlab.io`)
    OUT/manifest.json              spec, digest, run and chunk counts, versions; written first
    OUT/chunks/chunk-000000.parquet
    OUT/chunks/chunk-000001.parquet ...

A chunk file counts as done only if it reads back with exactly its chunk's run ids, in order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..jobs.store import LOCK, MANIFEST, Store, is_empty
from .spec import Chunk, SweepSpec

SCHEMA_VERSION = 1
"""Version of the chunk files' layout; a store written with another version is not resumed."""
CHUNKS = "chunks"


class SweepRefused(ValueError):
    """The sweep cannot start as asked (its folder, its Dask scheduler, another sweep on it); one line."""


def chunk_name(index: int) -> str:
    """File name of chunk ``index``: ``chunk-000042.parquet``.

    Parameters
    ----------
    index : int
        The chunk's index (a count from 0).
    """
    return f"chunk-{index:06d}.parquet"


class SweepStore(Store):
    """A sweep's output folder: open it for writing with :meth:`open`; ``SweepStore(root, spec)`` reads one.

    Parameters
    ----------
    root : str or Path
        The output folder.
    spec : SweepSpec
        The sweep it holds (its digest equals the manifest's).
    lock : filelock.BaseFileLock, optional
        The held lock (set by :meth:`open`).
    """

    what = "sweep"
    refused = SweepRefused
    parts = CHUNKS
    schema_version = SCHEMA_VERSION

    def __init__(self, root: str | Path, spec: SweepSpec, lock=None) -> None:
        super().__init__(root, spec, lock)
        self.chunks: list[Chunk] = spec.chunks()

    @classmethod
    def manifest_extra(cls, spec: SweepSpec) -> dict:
        """Run and chunk counts of the sweep and the model files its spec named (path, sha256, ...).

        Parameters
        ----------
        spec : SweepSpec
            The sweep.
        """
        return {"n_runs": spec.n_runs, "chunk_size": spec.chunk_size, "n_chunks": len(spec.chunks()),
                **spec.model_files}

    def path(self, index: int) -> Path:
        """Where chunk ``index`` lives.

        Parameters
        ----------
        index : int
            The chunk's index.
        """
        return self.folder / chunk_name(index)

    def is_done(self, index: int) -> bool:
        """Whether chunk ``index`` has a complete file holding exactly its runs.

        Parameters
        ----------
        index : int
            The chunk's index.
        """
        path = self.path(index)
        if not path.is_file():
            return False
        chunk = self.chunks[index]
        try:
            meta = pq.read_metadata(path)
            if meta.num_rows != chunk.stop - chunk.start:
                return False
            run = pq.read_table(path, columns=["run"]).column("run").to_numpy()
        except (OSError, pa.ArrowException, KeyError):
            return False
        return bool(np.array_equal(run, np.arange(chunk.start, chunk.stop)))

    def done_chunks(self) -> set[int]:
        """Indices of the chunks whose files are complete and valid."""
        return {c.index for c in self.chunks if self.is_done(c.index)}

    def write_chunk(self, index: int, table: pa.Table) -> Path:
        """Write chunk ``index`` atomically; ValueError if ``table`` does not hold exactly its runs.

        Parameters
        ----------
        index : int
            The chunk's index.
        table : pyarrow.Table
            Its rows, with a ``run`` column.
        """
        chunk = self.chunks[index]
        if "run" not in table.column_names:
            raise ValueError(f"chunk {index}: the table has no 'run' column")
        run = table.column("run").to_numpy()
        if not np.array_equal(run, np.arange(chunk.start, chunk.stop)):
            raise ValueError(f"chunk {index}: the table's runs are not {chunk.start}..{chunk.stop - 1}")
        table = table.replace_schema_metadata({"pbrlab.digest": self.spec.digest, "pbrlab.chunk": str(index)})
        return self.write_part(chunk_name(index), lambda p: pq.write_table(table, p, compression="zstd"))


def manifest_of(spec: SweepSpec) -> dict:
    """The manifest of a store of ``spec`` (JSON-able).

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    """
    return SweepStore.manifest_of(spec)


def read_manifest(out: str | Path) -> dict:
    """Read ``out/manifest.json``; ValueError (one line) if it is missing or unreadable.

    Parameters
    ----------
    out : str or Path
        The sweep's folder.
    """
    return SweepStore.read_manifest(out)


def check_manifest(manifest: dict, spec: SweepSpec, root: str | Path) -> None:
    """ValueError (one line) unless ``manifest`` is that of ``spec`` in a schema and version this pbrlab reads.

    Parameters
    ----------
    manifest : dict
        The manifest read.
    spec : SweepSpec
        The sweep.
    root : str or Path
        Its folder, for the message.
    """
    SweepStore.check_manifest(manifest, spec, root)


def is_sweep_store(out: str | Path) -> bool:
    """Whether ``out`` looks like a sweep output folder (it has a manifest or the pbrlab marker).

    Parameters
    ----------
    out : str or Path
        A folder.
    """
    return SweepStore.is_store(out)


def load_results(out: str | Path, *, partial: bool = False) -> pa.Table:
    """All chunks of the sweep in ``out`` as one table, sorted by run.

    Parameters
    ----------
    out : str or Path
        The sweep's output folder.
    partial : bool
        Return the chunks done so far instead of raising ValueError when some are missing.

    Returns
    -------
    pyarrow.Table
        One row per run: the spec's row columns and the metrics.
    """
    from .spec import parse_spec

    out = Path(out)
    manifest = read_manifest(out)
    spec = parse_spec(manifest["spec"], source=str(out / MANIFEST))
    store = SweepStore(out, spec)
    check_manifest(manifest, spec, out)
    done = sorted(store.done_chunks())
    missing = len(store.chunks) - len(done)
    if missing and not partial:
        raise ValueError(f"sweep in {str(out)!r} is incomplete: {missing} of {len(store.chunks)} chunks "
                         "missing; finish it with --resume")
    if not done:
        return pa.table({"run": pa.array([], pa.int64())})
    tables = [pq.read_table(store.path(i)).replace_schema_metadata(None) for i in done]
    return pa.concat_tables(tables, promote_options="default").sort_by("run").combine_chunks()


__all__ = ["CHUNKS", "LOCK", "MANIFEST", "SCHEMA_VERSION", "SweepRefused", "SweepStore", "check_manifest",
           "chunk_name", "is_empty", "is_sweep_store", "load_results", "manifest_of", "read_manifest"]
