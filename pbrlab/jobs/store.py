"""The one store under sweeps and tunes: a folder claimed under a lock, a manifest, parts written whole.

Layout of an output folder ``OUT``::

    OUT/.pbrlab.lock      the lock of the one process writing OUT; taken before anything is looked at for good
    OUT/.pbrlab           marker: a pbrlab output (see :mod:`pbrlab.io`)
    OUT/manifest.json     kind, schema, versions, name, the spec's digest and canonical form; written first
    OUT/PARTS/...         the parts (a sweep's chunk files, a tune's generations), each whole or absent

A store is opened by :meth:`Store.open`: the folder is judged before anything is written (a folder no
process has claimed stays as it is), made with its missing parents, locked (:data:`LOCK`, a
:class:`filelock.FileLock`: ``flock`` on POSIX, so the lock ends with its process even under ``kill -9``;
the file stays, as every flock-based lock's must), judged again under the lock (what the holder sees is
final), then created (manifest, parts folder, marker) or reopened (a resume of the same spec, digest and
versions). Every part is written by :func:`pbrlab.io.replace_atomically` (temporary name, fsync,
rename); temporary files left by a killed writer are removed when the store is opened.

A subclass names what it stores (:attr:`Store.what`, ``"sweep"`` or ``"tune"``), the exception of its
refusals, its parts folder and the package versions its parts depend on.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, Self

from filelock import BaseFileLock, FileLock, SoftFileLock, Timeout

from ..io import MARKER, TMP_PREFIX, is_probe, probe_writable, replace_atomically

LOCK = ".pbrlab.lock"
"""The lock file of a store; a folder that holds only it counts as empty."""
MANIFEST = "manifest.json"
"""The manifest's file name."""


def is_empty(out: str | Path) -> bool:
    """Whether the folder ``out`` holds nothing but, perhaps, the lock file :data:`LOCK` (and another process's
    writability probe, :func:`pbrlab.io.is_probe`, there for an instant).

    Parameters
    ----------
    out : str or Path
        An existing folder.
    """
    return all(p.name == LOCK or is_probe(p) for p in Path(out).iterdir())


def nearest_existing(path: str | Path) -> Path:
    """``path`` made absolute, or its nearest ancestor that exists (where a missing folder would be made).

    Parameters
    ----------
    path : str or Path
        A path.
    """
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _pbrlab_version() -> str:
    from .. import __version__

    return __version__


def take_lock(out: Path, what: str, refused: type[ValueError],
              lock_class: type[BaseFileLock] = FileLock) -> BaseFileLock:
    """Make the folder ``out`` (and its missing parents) and take its lock; ``refused`` at once if another holds it.

    Parameters
    ----------
    out : Path
        The store's folder.
    what : str
        What the store holds (``"sweep"``, ``"tune"``), for the message.
    refused : type
        The exception raised (a ValueError subclass), one line.
    lock_class : type
        The lock (filelock's best one for this platform; a test may put ``SoftFileLock``).

    Returns
    -------
    filelock.BaseFileLock
        The held lock; release it with ``release()``.
    """
    path = out / LOCK
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = lock_class(str(path), timeout=0)
        lock.acquire()
    except Timeout:
        stale = (f"; if none runs, a killed one left {str(path)!r}: remove it" if issubclass(lock_class, SoftFileLock)
                 else "")
        raise refused(f"another pbrlab {what} is writing {str(out)!r}; wait for it to end or choose another "
                      f"--out{stale}") from None
    except OSError as exc:
        raise refused(f"cannot lock {str(path)!r}: {exc.strerror or exc}") from None
    return lock


class Store:
    """An output folder of a spec (a sweep's, a tune's): its manifest and its parts.

    Open one for writing with :meth:`open` (it then holds the lock until :meth:`close`); the
    constructor alone reads a store without locking it.

    Parameters
    ----------
    root : str or Path
        The output folder.
    spec : object
        The spec it holds: it has ``name``, ``digest`` and ``to_dict()``.
    lock : filelock.BaseFileLock, optional
        The held lock of the folder (None: opened for reading).
    """

    what: ClassVar[str] = "store"
    """What the store holds, in messages and in the manifest's ``kind`` (``"pbrlab WHAT"``)."""
    refused: ClassVar[type[ValueError]] = ValueError
    """The exception of a refusal (one line)."""
    parts: ClassVar[str] = "parts"
    """The folder of the parts, under the root."""
    schema_version: ClassVar[int] = 1
    """Layout version of the parts; a store of another version is not resumed."""
    lock_class: ClassVar[type[BaseFileLock]] = FileLock
    """The lock (filelock's best one for this platform)."""

    def __init__(self, root: str | Path, spec: Any, lock: BaseFileLock | None = None) -> None:
        self.root, self.spec, self.lock = Path(root), spec, lock

    # --- the manifest ---------------------------------------------------------------------------------

    @classmethod
    def versions(cls) -> dict[str, str]:
        """Versions of the packages besides pbrlab whose change would change the parts (none by default)."""
        return {}

    @classmethod
    def manifest_extra(cls, spec: Any) -> dict[str, Any]:
        """Fields a subclass adds to the manifest (none by default).

        Parameters
        ----------
        spec : object
            The spec.
        """
        return {}

    @classmethod
    def manifest_of(cls, spec: Any) -> dict[str, Any]:
        """The manifest of a store of ``spec`` (JSON-able).

        Parameters
        ----------
        spec : object
            The spec.
        """
        return {"kind": f"pbrlab {cls.what}", "pbrlab_version": _pbrlab_version(), "versions": cls.versions(),
                "schema_version": cls.schema_version, "name": spec.name, "digest": spec.digest,
                **cls.manifest_extra(spec), "spec": spec.to_dict()}

    @classmethod
    def read_manifest(cls, out: str | Path) -> dict[str, Any]:
        """Read ``out/manifest.json``; ValueError (one line) if it is missing, unreadable or not a manifest.

        Parameters
        ----------
        out : str or Path
            The store's folder.
        """
        path = Path(out) / MANIFEST
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"{str(out)!r} holds no {cls.what} (no {MANIFEST})") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {str(path)!r}: {exc}") from None
        if not isinstance(data, dict) or not {"digest", "schema_version", "spec"} <= set(data):
            raise ValueError(f"{str(path)!r} is not a pbrlab {cls.what} manifest")
        return data

    @classmethod
    def check_manifest(cls, manifest: dict[str, Any], spec: Any, root: str | Path) -> None:
        """ValueError (one line) unless ``manifest`` is that of ``spec``, in this schema and these versions.

        Parameters
        ----------
        manifest : dict
            What :meth:`read_manifest` read.
        spec : object
            The spec.
        root : str or Path
            The folder, for the message.
        """
        where = repr(str(root))
        kind = manifest.get("kind", "pbrlab sweep")  # the sweeps of pbrlab before this store wrote no kind
        if kind != f"pbrlab {cls.what}":
            raise ValueError(f"{where} holds pbrlab output that is not a {cls.what} ({kind!r}); choose another --out")
        if manifest.get("schema_version") != cls.schema_version:
            raise ValueError(f"{where} was written with {cls.what} schema {manifest.get('schema_version')!r}, this "
                             f"pbrlab reads {cls.schema_version}; use another --out")
        then = {"pbrlab": manifest.get("pbrlab_version")} | dict(manifest.get("versions") or {})
        now = {"pbrlab": _pbrlab_version()} | cls.versions()
        for pkg, v in now.items():
            if then.get(pkg) != v:
                raise ValueError(f"{where} was written by {pkg} {then.get(pkg)!r}, this is {v}: its parts and new "
                                 "ones could differ; use another --out")
        if manifest.get("digest") != spec.digest:
            raise ValueError(f"{where} holds {cls.what} {manifest.get('name')!r} of another spec (digest "
                             f"{str(manifest.get('digest'))[:12]}, this one {spec.digest[:12]}); use the spec it "
                             "was started with or another --out")

    @classmethod
    def is_store(cls, out: str | Path) -> bool:
        """Whether ``out`` looks like a pbrlab output (it has a manifest or the pbrlab marker).

        Parameters
        ----------
        out : str or Path
            A folder.
        """
        out = Path(out)
        return (out / MANIFEST).is_file() or (out / MARKER).exists()

    # --- claiming the folder --------------------------------------------------------------------------

    @classmethod
    def check(cls, out: str | Path, spec: Any, *, resume: bool = False) -> bool:
        """Check, before any work, that ``out`` can receive this store; return whether it resumes one.

        Without ``resume`` the folder must be absent or empty (the lock file aside); its nearest
        existing ancestor must let a folder be made. With ``resume`` it may also hold an earlier store
        of the same spec (same digest, schema and versions). What this sees is final only under the
        store's lock (:meth:`open` calls it again once it holds the lock).

        Parameters
        ----------
        out : str or Path
            The folder.
        spec : object
            The spec.
        resume : bool
            Accept an earlier store of the same spec.

        Raises
        ------
        ValueError
            :attr:`refused`, one line.
        """
        out, what = Path(out), cls.what
        if out.exists() and not out.is_dir():
            raise cls.refused(f"output path {str(out)!r} exists and is not a directory")
        if out.is_dir() and not is_empty(out):
            if not cls.is_store(out):
                raise cls.refused(f"output directory {str(out)!r} is not empty and is not a pbrlab {what} (it holds "
                                  f"no pbrlab {what}); choose another --out")
            if not (out / MANIFEST).is_file():
                raise cls.refused(f"{str(out)!r} is a pbrlab output but not a {what} (no {MANIFEST}); "
                                  "use another --out")
            try:
                cls.check_manifest(cls.read_manifest(out), spec, out)
            except ValueError as exc:  # another spec, kind, schema or version; an unreadable manifest
                raise cls.refused(str(exc)) from None
            if not resume:
                raise cls.refused(f"output directory {str(out)!r} already holds this {what}; use --resume or "
                                  "another --out")
            if not os.access(out, os.W_OK):
                raise cls.refused(f"cannot write in {str(out)!r}")
            return True
        base = nearest_existing(out)
        if not base.is_dir():
            raise cls.refused(f"{str(base)!r} is not a directory; cannot create {str(out)!r} there")
        try:  # base may be out itself, judged empty by another process meanwhile: the probe's name does not count
            probe_writable(base)
        except OSError as exc:
            raise cls.refused(f"cannot create a folder in {str(base)!r}: {exc.strerror}") from None
        return False

    @classmethod
    def open(cls, out: str | Path, spec: Any, *, resume: bool = False,
             lock_class: type[BaseFileLock] | None = None) -> Self:
        """Claim ``out`` under its lock and create its store, or (``resume``) reopen the store of the same spec.

        Parameters
        ----------
        out : str or Path
            The folder: absent (made with its parents), empty, or with ``resume`` a store of this spec.
        spec : object
            The spec.
        resume : bool
            Accept an earlier store of the same spec and versions.
        lock_class : type, optional
            The lock (default :attr:`lock_class`).

        Raises
        ------
        ValueError
            :attr:`refused`, one line, before anything is written in a folder no store claimed: a file, a
            folder of something else, another spec's or version's store, a store without ``resume``, or a
            store another process holds.
        """
        out = Path(out)
        try:  # before anything is written: a folder that no store has claimed stays as it is
            cls.check(out, spec, resume=resume)
        except cls.refused:
            if not (out / LOCK).exists():  # claimed, perhaps mid-manifest: judged again under its lock
                raise
        lock = take_lock(out, cls.what, cls.refused, lock_class or cls.lock_class)
        try:
            if cls.check(out, spec, resume=resume):  # what the lock's holder sees is final
                (out / cls.parts).mkdir(exist_ok=True)
                if not (out / MARKER).exists():
                    (out / MARKER).write_text(f"written by pbrlab {cls.what}\n")
            else:
                text = json.dumps(cls.manifest_of(spec), indent=2) + "\n"
                replace_atomically(out / MANIFEST, lambda p: Path(p).write_text(text))
                (out / cls.parts).mkdir(exist_ok=True)
                (out / MARKER).write_text(f"written by pbrlab {cls.what}\n")
            store = cls(out, spec, lock)
            store.clean()  # no other writer runs now
        except BaseException:
            lock.release()
            raise
        return store

    def close(self) -> None:
        """Release the folder's lock (if this store holds it)."""
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the parts ------------------------------------------------------------------------------------

    @property
    def folder(self) -> Path:
        """The folder of the parts."""
        return self.root / self.parts

    def clean(self) -> None:
        """Remove temporary files left by an interrupted write (only while holding the store's lock)."""
        for p in self.folder.rglob(f"{TMP_PREFIX}*"):
            try:
                p.unlink()
            except (FileNotFoundError, IsADirectoryError):
                pass

    def write_part(self, name: str, write: Callable[[str], object]) -> Path:
        """Write the part ``name`` (a path under the parts folder) whole: ``write(tmp)``, fsync, rename.

        Parameters
        ----------
        name : str
            Its path relative to :attr:`folder` (missing folders are made).
        write : callable
            ``write(path)`` writes the part's content to a temporary file ``path``.
        """
        path = self.folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        return replace_atomically(path, write)


__all__ = ["LOCK", "MANIFEST", "Store", "is_empty", "nearest_existing", "take_lock"]
