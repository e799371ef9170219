"""The on-disk store of a sweep: a manifest and one Parquet file per chunk, each complete or absent.

Layout of an output folder ``OUT``::

    OUT/.pbrlab.lock               the lock of the one sweep writing OUT; made first, before anything is looked at
    OUT/.pbrlab                    marker: a pbrlab output (see :mod:`pbrlab.io`)
    OUT/manifest.json              spec, digest, run and chunk counts, versions; written first
    OUT/chunks/chunk-000000.parquet
    OUT/chunks/chunk-000001.parquet ...

Every file is written under a temporary name in its final folder, flushed to disk and
renamed into place with :func:`os.replace`, so a process killed at any instant (even
``kill -9``) leaves each chunk file either whole or missing. A chunk file counts as done
only if it reads back with exactly its chunk's run ids, in order; leftover temporary files
are removed when the store is opened.

Only the process holding the lock file :data:`LOCK` (see :mod:`pbrlab.sweep.runner`) looks
at, creates or writes a store. With ``flock`` (Linux, macOS) the lock file stays after the
sweep, as every flock-based lock must (removing it would let two processes lock two different
files of the same name); the lock itself ends with its process, even under ``kill -9``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..io import MARKER, TMP_PREFIX, is_probe, replace_atomically
from .spec import Chunk, SweepSpec

SCHEMA_VERSION = 1
"""Version of the chunk files' layout; a store written with another version is not resumed."""
MANIFEST = "manifest.json"
CHUNKS = "chunks"
LOCK = ".pbrlab.lock"
"""The lock file of a store; a folder that holds only it counts as empty."""


def _version() -> str:
    from .. import __version__

    return __version__


def chunk_name(index: int) -> str:
    """File name of chunk ``index``: ``chunk-000042.parquet``."""
    return f"chunk-{index:06d}.parquet"


def manifest_of(spec: SweepSpec) -> dict:
    """The manifest of a store of ``spec`` (JSON-able)."""
    return {"pbrlab_version": _version(), "schema_version": SCHEMA_VERSION, "name": spec.name,
            "digest": spec.digest, "n_runs": spec.n_runs, "chunk_size": spec.chunk_size,
            "n_chunks": len(spec.chunks()), "spec": spec.to_dict()}


def read_manifest(out: str | Path) -> dict:
    """Read ``out/manifest.json``; ValueError (one line) if it is missing or unreadable."""
    path = Path(out) / MANIFEST
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{str(out)!r} holds no sweep (no {MANIFEST})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from None
    if not isinstance(data, dict) or not {"digest", "schema_version", "spec"} <= set(data):
        raise ValueError(f"{str(path)!r} is not a pbrlab sweep manifest")
    return data


def is_empty(out: str | Path) -> bool:
    """Whether the folder ``out`` holds nothing but, perhaps, the lock file :data:`LOCK` (and another process's
    writability probe, :func:`pbrlab.io.is_probe`, there for an instant)."""
    return all(p.name == LOCK or is_probe(p) for p in Path(out).iterdir())


def is_sweep_store(out: str | Path) -> bool:
    """Whether ``out`` looks like a sweep output folder (it has a manifest or the pbrlab marker)."""
    out = Path(out)
    return (out / MANIFEST).is_file() or (out / MARKER).exists()


class SweepStore:
    """A sweep's output folder; create it with :meth:`create`, reopen it with :meth:`open`.

    Parameters
    ----------
    root : Path
        The output folder.
    spec : SweepSpec
        The sweep it holds (its digest equals the manifest's).
    """

    def __init__(self, root: Path, spec: SweepSpec) -> None:
        self.root = Path(root)
        self.spec = spec
        self.chunks: list[Chunk] = spec.chunks()
        self.folder = self.root / CHUNKS

    @classmethod
    def create(cls, root: str | Path, spec: SweepSpec) -> SweepStore:
        """Make the folder (it must be absent or empty but for :data:`LOCK`), write the manifest, then the marker."""
        root = Path(root)
        if root.exists() and not is_empty(root):
            raise ValueError(f"output directory {str(root)!r} is not empty")
        root.mkdir(parents=True, exist_ok=True)
        text = json.dumps(manifest_of(spec), indent=2) + "\n"
        replace_atomically(root / MANIFEST, lambda p: Path(p).write_text(text))
        (root / CHUNKS).mkdir(exist_ok=True)
        (root / MARKER).write_text("written by pbrlab sweep\n")
        return cls(root, spec)

    @classmethod
    def open(cls, root: str | Path, spec: SweepSpec) -> SweepStore:
        """Reopen an existing store of ``spec``; ValueError if it holds another sweep."""
        root = Path(root)
        check_manifest(read_manifest(root), spec, root)
        (root / CHUNKS).mkdir(exist_ok=True)
        if not (root / MARKER).exists():
            (root / MARKER).write_text("written by pbrlab sweep\n")
        return cls(root, spec)

    def path(self, index: int) -> Path:
        """Where chunk ``index`` lives."""
        return self.folder / chunk_name(index)

    def clean(self) -> None:
        """Remove temporary files left by an interrupted write (only while holding the store's lock)."""
        for p in self.folder.glob(f"{TMP_PREFIX}*"):
            try:
                p.unlink()
            except FileNotFoundError:
                pass

    def is_done(self, index: int) -> bool:
        """Whether chunk ``index`` has a complete file holding exactly its runs."""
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
        """Write chunk ``index`` atomically; ValueError if ``table`` does not hold exactly its runs."""
        chunk = self.chunks[index]
        if "run" not in table.column_names:
            raise ValueError(f"chunk {index}: the table has no 'run' column")
        run = table.column("run").to_numpy()
        if not np.array_equal(run, np.arange(chunk.start, chunk.stop)):
            raise ValueError(f"chunk {index}: the table's runs are not {chunk.start}..{chunk.stop - 1}")
        table = table.replace_schema_metadata({"pbrlab.digest": self.spec.digest, "pbrlab.chunk": str(index)})
        return replace_atomically(self.folder / chunk_name(index),
                                   lambda p: pq.write_table(table, p, compression="zstd"))


def check_manifest(manifest: dict, spec: SweepSpec, root: str | Path) -> None:
    """ValueError (one line) unless ``manifest`` is that of ``spec`` in a schema this version reads."""
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{str(root)!r} was written with chunk schema {manifest.get('schema_version')!r}, "
                         f"this pbrlab reads {SCHEMA_VERSION}; use another --out")
    if manifest.get("pbrlab_version") != _version():
        raise ValueError(f"{str(root)!r} was written by pbrlab {manifest.get('pbrlab_version')!r}, this is "
                         f"{_version()}: its rows and new ones could differ; use another --out")
    if manifest.get("digest") != spec.digest:
        raise ValueError(f"{str(root)!r} holds sweep {manifest.get('name')!r} with digest "
                         f"{str(manifest.get('digest'))[:12]}, not this spec ({spec.digest[:12]}); "
                         "use the spec it was started with or another --out")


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
