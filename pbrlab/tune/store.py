"""The on-disk store of a tune: a manifest and one JSON file per CMA-ES generation, each whole or absent.

Layout of an output folder ``OUT``::

    OUT/.pbrlab.lock                         the lock of the one tune writing OUT (filelock), taken first
    OUT/.pbrlab                              marker: a pbrlab output
    OUT/manifest.json                        spec, digest, versions of pbrlab, cma and numpy
    OUT/searches/DESIGN/search-SS/gen-GGGG.json   candidates, scores and per-scenario figures
    OUT/result/                              summary.json, summary.md, CSVs; made whole by pbrlab.io.output_dir

Every file is written by :func:`pbrlab.io.replace_atomically` (temporary name, fsync, rename), so a
tune killed at any instant (``kill -9`` too) leaves each generation whole or missing. A resumed
tune reads the longest run of consecutive generations of each search and replays them (see
:mod:`pbrlab.tune.search`).
"""

from __future__ import annotations

import json
from pathlib import Path

import cma
import numpy as np
from filelock import FileLock, Timeout

from ..io import MARKER, TMP_PREFIX, probe_writable, replace_atomically
from .search import Generation
from .spec import TuneSpec

SCHEMA_VERSION = 1
"""Layout version of the generation files."""
MANIFEST = "manifest.json"
LOCK = ".pbrlab.lock"
SEARCHES = "searches"


class TuneRefused(ValueError):
    """The tune cannot start in that folder (not empty, another spec, locked by another tune); one line."""


def _versions() -> dict[str, str]:
    from .. import __version__

    return {"pbrlab": __version__, "cma": cma.__version__, "numpy": np.__version__}


def manifest_of(spec: TuneSpec) -> dict:
    """The manifest of a store (JSON-able).

    Parameters
    ----------
    spec : TuneSpec
        The tune.
    """
    return {"kind": "pbrlab tune", "schema_version": SCHEMA_VERSION, "name": spec.name, "digest": spec.digest,
            "versions": _versions(), "spec": spec.to_dict()}


class TuneStore:
    """A tune's output folder, open under its lock; use :meth:`open` and :meth:`close` (or ``with``).

    Parameters
    ----------
    root : Path
        The output folder.
    spec : TuneSpec
        The tune it holds.
    lock : FileLock
        The held lock of the folder.
    """

    def __init__(self, root: Path, spec: TuneSpec, lock: FileLock) -> None:
        self.root, self.spec, self.lock = Path(root), spec, lock

    @classmethod
    def open(cls, root: str | Path, spec: TuneSpec, *, resume: bool = False) -> TuneStore:
        """Lock ``root`` and create its store, or (``resume``) reopen the store of the same spec.

        Parameters
        ----------
        root : str or Path
            The folder: absent, empty, or with ``resume`` a store of this spec.
        spec : TuneSpec
            The tune.
        resume : bool
            Accept an earlier store of the same spec and versions.

        Raises
        ------
        TuneRefused
            Before anything is written: a file, a folder of something else, another spec or another
            version's store, a store without ``resume``, or a store another tune holds.
        """
        root = Path(root)
        try:  # before anything is written: a folder no tune has claimed stays as it is
            cls._judge(root)
        except TuneRefused:
            if not (root / LOCK).exists():  # claimed by a tune, perhaps writing its manifest: judged under its lock
                raise
        if not root.exists():  # made with its missing parents, as a sweep's folder (results/ need not exist)
            parent = root.absolute().parent
            while not parent.exists() and parent != parent.parent:
                parent = parent.parent
            if not parent.is_dir():
                raise TuneRefused(f"cannot create {str(root)!r}: {str(parent)!r} is not a directory")
            try:
                probe_writable(parent)
            except OSError as exc:
                raise TuneRefused(f"cannot create a folder in {str(parent)!r}: {exc.strerror}") from None
        root.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(root / LOCK), timeout=0)
        try:
            lock.acquire()
        except Timeout:
            raise TuneRefused(f"another pbrlab tune is writing {str(root)!r}; wait for it or choose another "
                              "--out") from None
        try:
            cls._judge(root)  # what the lock's holder sees is final
            if (root / MANIFEST).is_file():
                cls._check(root, spec, resume)
            else:
                text = json.dumps(manifest_of(spec), indent=2) + "\n"
                replace_atomically(root / MANIFEST, lambda p: Path(p).write_text(text))
                (root / MARKER).write_text("written by pbrlab tune\n")
        except BaseException:
            lock.release()
            raise
        store = cls(root, spec, lock)
        for p in (root / SEARCHES).glob(f"*/*/{TMP_PREFIX}*"):
            p.unlink(missing_ok=True)
        return store

    @staticmethod
    def _judge(root: Path) -> None:
        """TuneRefused when ``root`` is a file, or a folder holding something but no tune (the lock aside)."""
        if root.exists() and not root.is_dir():
            raise TuneRefused(f"output path {str(root)!r} exists and is not a directory")
        if root.is_dir() and any(p.name != LOCK for p in root.iterdir()) and not (root / MANIFEST).is_file():
            raise TuneRefused(f"output directory {str(root)!r} is not empty and holds no pbrlab tune; "
                              "choose another --out")

    @staticmethod
    def _check(root: Path, spec: TuneSpec, resume: bool) -> None:
        try:
            manifest = json.loads((root / MANIFEST).read_text())
        except (OSError, ValueError) as exc:
            raise TuneRefused(f"cannot read {str(root / MANIFEST)!r}: {exc}") from None
        if not isinstance(manifest, dict) or manifest.get("kind") != "pbrlab tune":
            raise TuneRefused(f"{str(root)!r} holds pbrlab output that is not a tune; choose another --out")
        if manifest.get("digest") != spec.digest:
            raise TuneRefused(f"{str(root)!r} holds tune {manifest.get('name')!r} of another spec (digest "
                              f"{str(manifest.get('digest'))[:12]}, this one {spec.digest[:12]}); use that spec or "
                              "another --out")
        if manifest.get("schema_version") != SCHEMA_VERSION or manifest.get("versions") != _versions():
            raise TuneRefused(f"{str(root)!r} was written by {manifest.get('versions')}, this is {_versions()}: "
                              "its generations could not be replayed; use another --out")
        if not resume:
            raise TuneRefused(f"output directory {str(root)!r} already holds this tune; use --resume or another --out")

    def close(self) -> None:
        """Release the folder's lock."""
        self.lock.release()

    def __enter__(self) -> TuneStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def folder(self, design: str, search: int) -> Path:
        """Folder of the generations of one search.

        Parameters
        ----------
        design : str
            The design's label.
        search : int
            The search's index in ``Design.budgets()`` (a count from 0).
        """
        return self.root / SEARCHES / design / f"search-{search:02d}"

    def write(self, design: str, search: int, g: Generation) -> Path:
        """Write one generation atomically.

        Parameters
        ----------
        design : str
            The design's label.
        search : int
            The search's index (a count from 0).
        g : Generation
            The generation.
        """
        folder = self.folder(design, search)
        folder.mkdir(parents=True, exist_ok=True)
        text = json.dumps({"index": g.index, "u": g.u, "f": g.f, "info": g.info}, allow_nan=False) + "\n"
        return replace_atomically(folder / f"gen-{g.index:04d}.json", lambda p: Path(p).write_text(text))

    def read(self, design: str, search: int) -> list[Generation]:
        """The consecutive generations 0..k-1 of a search that read back whole.

        Parameters
        ----------
        design : str
            The design's label.
        search : int
            The search's index (a count from 0).
        """
        out: list[Generation] = []
        folder = self.folder(design, search)
        for k in range(self.spec.generations):
            path = folder / f"gen-{k:04d}.json"
            try:
                d = json.loads(path.read_text())
                g = Generation(int(d["index"]), [list(map(float, u)) for u in d["u"]], list(map(float, d["f"])),
                               list(d["info"]))
            except (OSError, ValueError, KeyError, TypeError):
                return out
            if g.index != len(out) or len(g.u) != len(g.f):
                return out
            out.append(g)
        return out


__all__ = ["LOCK", "MANIFEST", "SCHEMA_VERSION", "TuneRefused", "TuneStore", "manifest_of"]
