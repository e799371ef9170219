"""Files of a run: trajectory CSV, metrics JSON, and output folders that are never half-written.

An output folder is assembled under a hidden temporary name beside its destination and
renamed into place only when complete; a failure (or Ctrl-C) leaves no folder that looks
finished. A destination that exists is replaced only if it is an earlier pbrlab output
(it holds the marker file ``.pbrlab``); any other existing, non-empty folder is refused.
"""

from __future__ import annotations

import csv
import json
import math
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .simulate import Trajectory

MARKER = ".pbrlab"


def check_output_dir(path: str | Path) -> Path:
    """Raise ValueError if ``path`` cannot receive a pbrlab output folder (before any work)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"output path {str(path)!r} exists and is not a directory")
        if any(path.iterdir()) and not (path / MARKER).exists():
            raise ValueError(f"output directory {str(path)!r} is not empty and is not a pbrlab "
                             "output; choose another --out")
    parent = path.resolve().parent
    if not parent.is_dir():
        raise ValueError(f"parent directory {str(parent)!r} of the output does not exist")
    try:  # the only sure test of writability (root ignores mode bits; some file systems refuse)
        Path(tempfile.mkdtemp(prefix=f".{path.name}.probe-", dir=parent)).rmdir()
    except OSError as exc:
        raise ValueError(f"cannot create a folder in {str(parent)!r}: {exc.strerror}") from None
    return path


@contextmanager
def output_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``path`` atomically (same filesystem)."""
    path = check_output_dir(path)
    parent = path.resolve().parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=parent))
    try:
        yield tmp
        (tmp / MARKER).write_text("written by pbrlab\n")
        old = None
        if path.exists():
            old = parent / f".{path.name}.old-{os.getpid()}"
            path.rename(old)
        tmp.rename(path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


TMP_PREFIX = ".tmp-"
"""Start of the name of a file being written by :func:`replace_atomically`."""


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # not supported everywhere (e.g. Windows); the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def replace_atomically(path: str | Path, write: Callable[[str], object]) -> Path:
    """Call ``write(tmp)`` on a fresh temporary file beside ``path``, flush it to disk, rename it to ``path``.

    ``path`` is never half-written: it is the old file or the complete new one. The
    temporary name starts with :data:`TMP_PREFIX`; it is removed if ``write`` fails.
    """
    path = Path(path)
    tmp = str(path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}.{secrets.token_hex(4)}"))
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # mode as umask allows, unlike mkstemp
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    _fsync_dir(path.parent)
    return path


def to_jsonable(obj):
    """JSON-ready copy: numpy scalars to Python, nan/inf to None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(obj: object, path: str | Path) -> None:
    """Write strict JSON (nan and inf become null)."""
    Path(path).write_text(json.dumps(to_jsonable(obj), indent=2) + "\n")


def write_trajectory_csv(tr: Trajectory, path: str | Path) -> None:
    """Write ``t, q0, X, y, y_ref, D`` [+ extras] with full precision.

    Units: t [h], q0 [µmol m^-2 s^-1], X, y, y_ref [kg m^-3], D [h^-1], F_est [kg m^-3 h^-1].
    """
    cols = tr.columns()
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(list(cols))
        for row in zip(*cols.values()):
            w.writerow(["" if not math.isfinite(v) else repr(float(v)) for v in row])


def write_run(tr: Trajectory, metrics: dict, folder: str | Path) -> None:
    """``folder/trajectory.csv`` and ``folder/metrics.json`` (label, scenario, settings, units, metrics)."""
    folder = Path(folder)
    write_trajectory_csv(tr, folder / "trajectory.csv")
    write_json({"label": tr.label, "scenario": tr.scenario, "settings": dict(tr.settings), "units": tr.units,
                "metrics": metrics}, folder / "metrics.json")
