"""The on-disk store of a tune: a manifest and one JSON file per CMA-ES generation, each whole or absent.

A tune's store is a :class:`pbrlab.jobs.store.Store` (the lock, the manifest with the spec's digest
and the atomic parts, shared with the sweep). Layout of an output folder ``OUT``::

    OUT/.pbrlab.lock                         the lock of the one tune writing OUT (filelock), taken first
    OUT/.pbrlab                              marker: a pbrlab output
    OUT/manifest.json                        spec, digest, versions of pbrlab, cma and numpy
    OUT/searches/DESIGN/search-SS/gen-GGGG.json   candidates, scores and per-scenario figures
    OUT/result/                              summary.json, summary.md, CSVs; made whole by pbrlab.io.output_dir

A resumed tune reads the longest run of consecutive generations of each search and replays them
(see :mod:`pbrlab.tune.search`).
"""

from __future__ import annotations

import json
from pathlib import Path

import cma
import numpy as np

from ..jobs.store import LOCK, MANIFEST, Store
from .search import Generation
from .spec import TuneSpec

SCHEMA_VERSION = 1
"""Layout version of the generation files."""
SEARCHES = "searches"


class TuneRefused(ValueError):
    """The tune cannot start in that folder (not empty, another spec, locked by another tune); one line."""


class TuneStore(Store):
    """A tune's output folder, open under its lock; use :meth:`open` and :meth:`close` (or ``with``).

    Parameters
    ----------
    root : str or Path
        The output folder.
    spec : TuneSpec
        The tune it holds.
    lock : filelock.BaseFileLock, optional
        The held lock of the folder (set by :meth:`open`).
    """

    what = "tune"
    refused = TuneRefused
    parts = SEARCHES
    schema_version = SCHEMA_VERSION

    @classmethod
    def versions(cls) -> dict[str, str]:
        """Versions of cma and numpy: a resumed search replays CMA-ES, whose draws they decide."""
        return {"cma": cma.__version__, "numpy": np.__version__}

    def search_folder(self, design: str, search: int) -> Path:
        """Folder of the generations of one search.

        Parameters
        ----------
        design : str
            The design's label.
        search : int
            The search's index in ``Design.budgets()`` (a count from 0).
        """
        return self.folder / design / f"search-{search:02d}"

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
        text = json.dumps({"index": g.index, "u": g.u, "f": g.f, "info": g.info}, allow_nan=False) + "\n"
        return self.write_part(f"{design}/search-{search:02d}/gen-{g.index:04d}.json",
                               lambda p: Path(p).write_text(text))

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
        folder = self.search_folder(design, search)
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


def manifest_of(spec: TuneSpec) -> dict:
    """The manifest of a store (JSON-able).

    Parameters
    ----------
    spec : TuneSpec
        The tune.
    """
    return TuneStore.manifest_of(spec)


__all__ = ["LOCK", "MANIFEST", "SCHEMA_VERSION", "SEARCHES", "TuneRefused", "TuneStore", "manifest_of"]
