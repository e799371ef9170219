"""Files of a run: trajectory CSV, metrics JSON, and output folders that are never half-written.

Output folders (:func:`output_dir`)
-----------------------------------
An output folder is assembled under a hidden name beside its destination,
``.NAME.partial-HOST-PID-XXXXXXXX`` (HOST: a hash of the host name, PID: the writer's process),
and put in place only when complete:

* **No destination yet**: one rename that never replaces anything (Linux ``renameat2`` with
  ``RENAME_NOREPLACE``; elsewhere :func:`os.rename`). A folder that appeared meanwhile is judged
  as below.
* **An earlier pbrlab output** (it holds the marker file ``.pbrlab``) **or an empty folder**: on
  Linux, one ``renameat2(RENAME_EXCHANGE)`` swaps the two folders, so at every instant the
  destination is the whole old output or the whole new one; the old one, now under the hidden
  name, is then removed. Where that call is missing or refused (other systems, kernels before
  3.15, file systems without the flag) it falls back to two renames, the old folder to
  ``.NAME.old-HOST-PID-XXXXXXXX`` and the new one to NAME: between the two (microseconds) the
  destination does not exist, and a crash right there leaves the old output under the ``.old``
  name, where the next run to that destination removes it.
* **Anything else** (a file, a non-empty folder without the marker) is refused, before any work
  (:func:`check_output_dir`) and again just before the swap.

A failure or Ctrl-C removes the hidden folder. A writer killed outright (``kill -9``) leaves it;
the next :func:`output_dir` to the same destination removes every hidden folder of it whose
writer, on this host, is no longer running (POSIX; a live writer's folder is left alone).

A destination that is a symlink to a folder is written into its target, and the link is kept.
The current directory and the folders holding it (``.``, ``..``, ``/``) and mount points cannot
be replaced by a rename, and are refused before any work.
"""

from __future__ import annotations

import csv
import ctypes
import errno
import functools
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import socket
import stat
import sys
import tempfile
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .checks import show
from .trajectory import Trajectory

MARKER = ".pbrlab"
"""Name of the file that marks a folder as a pbrlab output (replaceable by the next one)."""

PROBE_PREFIX = ".pbrlab.probe-"
"""Start of the name of the folder :func:`probe_writable` makes and removes at once (never a user's file)."""


def probe_writable(folder: str | Path) -> None:
    """Make and remove a hidden folder in ``folder``: the only sure test that something can be created there.

    Mode bits do not tell (root ignores them; read-only mounts, ACLs and some file systems refuse anyway).
    The probe's name starts with :data:`PROBE_PREFIX`, so that a folder judged empty while another process
    probes it still counts as empty.

    Raises
    ------
    OSError
        Nothing can be created in ``folder``.
    """
    Path(tempfile.mkdtemp(prefix=PROBE_PREFIX, dir=folder)).rmdir()


def is_probe(path: str | Path) -> bool:
    """Whether ``path`` is a probe of :func:`probe_writable` (perhaps another process's, there for an instant).

    That is an empty folder whose name starts with :data:`PROBE_PREFIX`, or such a name already gone; a file
    or a folder holding anything is not one, whatever its name.
    """
    path = Path(path)
    if not path.name.startswith(PROBE_PREFIX):
        return False
    try:
        if not stat.S_ISDIR(path.lstat().st_mode):
            return False
        return next(path.iterdir(), None) is None
    except FileNotFoundError:  # removed between the caller's listing and this look
        return True


class TomlSyntaxError(ValueError):
    """A file that is not valid TOML: ``detail`` says why (one line); ``str()`` is ``PATH: invalid TOML: detail``."""

    def __init__(self, path: Path, detail: str) -> None:
        self.path, self.detail = path, detail
        super().__init__(f"{path}: invalid TOML: {detail}")


def read_toml(path: str | Path, what: str) -> dict:
    """The document of the TOML file ``path`` (a spec, a mapping, a settings file), every failure one line.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for the messages (e.g. ``"sweep spec"``).

    Returns
    -------
    dict
        The document.

    Raises
    ------
    ValueError
        The file cannot be read: a directory, a device or pipe (never read: it could block for ever), a missing
        or unreadable file (``PATH: cannot read the WHAT: reason``).
    TomlSyntaxError
        A ValueError: not UTF-8, not TOML, values nested too deeply (tomllib recurses once per level) or an
        integer too long for Python.
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a directory; name the {what}'s TOML file")
    if p.exists() and not p.is_file():
        raise ValueError(f"{p}: is not a regular file; name the {what}'s TOML file")
    try:
        with p.open("rb") as f:
            data = f.read()
        return tomllib.loads(data.decode("utf-8-sig"))  # a BOM is stripped, as the CSV readers do
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the {what}: {exc.strerror or exc}") from None
    except RecursionError:
        raise TomlSyntaxError(p, "values nested too deeply") from None
    except UnicodeDecodeError as exc:
        raise TomlSyntaxError(p, f"not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TomlSyntaxError(p, str(exc).replace("\n", " ")) from None
    except ValueError:  # int() past sys.get_int_max_str_digits(): tomllib lets it through
        raise TomlSyntaxError(p, f"an integer of more than {sys.get_int_max_str_digits()} digits") from None


def _destination(path: Path) -> Path:
    """The folder that an output to ``path`` replaces: ``path`` with every symlink resolved."""
    return Path(os.path.realpath(path))


def check_output_dir(path: str | Path) -> Path:
    """Check, before any work, that ``path`` can receive a pbrlab output folder; return it as given.

    Parameters
    ----------
    path : str or Path
        The destination: absent, an empty folder, an earlier pbrlab output, or a symlink to one
        of those (the output then goes into the link's target).

    Raises
    ------
    ValueError
        One line naming ``path``: it is a file, a non-empty folder that is not a pbrlab output,
        the current directory or a folder that holds it, a mount point, a symlink that resolves
        to nothing (a loop), or its parent does not exist or cannot be written.
    """
    path = Path(path)
    real = _destination(path)
    cwd = Path.cwd().resolve()
    if real == cwd or real in cwd.parents:
        raise ValueError(f"output folder {str(path)!r} is the current directory or holds it, and the output replaces "
                         "the whole folder; choose a folder of its own, such as --out out")
    if real.is_symlink():
        raise ValueError(f"output path {str(path)!r} is a symlink that resolves to nothing (a loop)")
    if real.exists():
        if not real.is_dir():
            raise ValueError(f"output path {str(path)!r} exists and is not a directory")
        if os.path.ismount(real):
            raise ValueError(f"output folder {str(path)!r} is a mount point, which a rename cannot replace; "
                             "choose a folder inside it")
        if any(not is_probe(p) for p in real.iterdir()) and not (real / MARKER).exists():
            raise ValueError(f"output directory {str(path)!r} is not empty and is not a pbrlab "
                             "output; choose another --out")
    parent = real.parent
    if not parent.is_dir():
        raise ValueError(f"parent directory {str(parent)!r} of the output does not exist")
    try:
        probe_writable(parent)
    except OSError as exc:
        raise ValueError(f"cannot create a folder in {str(parent)!r}: {exc.strerror}") from None
    return path


@functools.cache
def _host() -> str:
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]


def _writer() -> str:
    """``HOST-PID`` of this process, as written into the hidden names of :func:`output_dir`."""
    return f"{_host()}-{os.getpid()}"


def _running(pid: int) -> bool:
    """Whether process ``pid`` of this host may still run (True when it cannot be told)."""
    if os.name != "posix" or pid == os.getpid():
        return True  # no signal 0 on Windows (os.kill would end the process)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it runs, as another user
        return True
    return True


def remove_stale(path: str | Path) -> list[Path]:
    """Remove the hidden folders that killed writers left beside the destination ``path``; return them.

    Only the ``.NAME.partial-*`` and ``.NAME.old-*`` folders of :func:`output_dir` written on this
    host by a process that no longer runs are removed (a live writer's, another host's and those
    of pbrlab versions that wrote no process id are kept).

    Parameters
    ----------
    path : str or Path
        The destination (symlinks resolved, as :func:`output_dir` does).

    Returns
    -------
    list of Path
        The folders removed.
    """
    real = _destination(Path(path))
    pattern = re.compile(re.escape(f".{real.name}.") + r"(?:partial|old)-([0-9a-f]{8})-([0-9]+)-")
    removed: list[Path] = []
    try:
        entries = list(real.parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = pattern.match(p.name)
        if m and m[1] == _host() and not _running(int(m[2])) and p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


_AT_FDCWD = -100
_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2


@functools.cache
def _renameat2_function():
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2  # glibc >= 2.28, musl >= 1.2.5
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """Linux ``renameat2(src, dst, flags)``; False where it is unavailable here, OSError if it fails."""
    fn = _renameat2_function()
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):  # old kernel, or a file system without the flag
        return False
    raise OSError(err, os.strerror(err), os.fspath(src), None, os.fspath(dst))


def _check_replaceable(real: Path) -> None:
    if not real.is_dir() or (any(real.iterdir()) and not (real / MARKER).exists()):
        raise FileExistsError(errno.EEXIST, "appeared during the run and is not a pbrlab output; nothing was "
                              "replaced", str(real))


def _put_in_place(tmp: Path, real: Path) -> None:
    """Make the complete folder ``tmp`` the destination ``real`` (see the module doc)."""
    for _ in range(3):  # the destination may appear or vanish between a look and a rename
        if os.path.lexists(real):
            _check_replaceable(real)
            if _renameat2(tmp, real, _RENAME_EXCHANGE):
                return  # tmp now holds the old output; output_dir removes it
            old = real.with_name(f".{real.name}.old-{_writer()}-{secrets.token_hex(4)}")
            real.rename(old)  # the documented gap: no destination until the next rename
            tmp.rename(real)
            shutil.rmtree(old, ignore_errors=True)
            return
        try:
            if not _renameat2(tmp, real, _RENAME_NOREPLACE):
                tmp.rename(real)  # POSIX: replaces only an empty folder that appeared meanwhile
            return
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
    raise FileExistsError(errno.EEXIST, "kept changing during the swap; nothing was replaced", str(real))


@contextmanager
def output_dir(path: str | Path) -> Iterator[Path]:
    """Yield an empty hidden folder beside ``path``; when the block ends without error, it becomes ``path``.

    See the module doc for what is atomic where, and for the hidden folders of killed writers,
    which this removes first.

    Parameters
    ----------
    path : str or Path
        Checked by :func:`check_output_dir`; a symlink is written through (its target replaced).

    Yields
    ------
    Path
        The folder to write the output into.
    """
    path = check_output_dir(path)
    real = _destination(path)
    remove_stale(real)
    tmp = Path(tempfile.mkdtemp(prefix=f".{real.name}.partial-{_writer()}-", dir=real.parent))
    try:
        yield tmp
        (tmp / MARKER).write_text("written by pbrlab\n")
        _put_in_place(tmp, real)
        _fsync_dir(real.parent)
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


def replace_atomically(path: str | Path, write: Callable[[str], object], *, mode: int = 0o666) -> Path:
    """Call ``write(tmp)`` on a fresh temporary file beside ``path``, flush it to disk, rename it to ``path``.

    ``path`` is never half-written: it is the old file or the complete new one. The
    temporary name starts with :data:`TMP_PREFIX`; it is removed if ``write`` fails. The file is
    created with ``mode`` (as the umask allows; e.g. ``0o600`` for a private key) before anything is
    written to it.
    """
    path = Path(path)
    tmp = str(path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}.{secrets.token_hex(4)}"))
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode))  # mode as umask allows, unlike mkstemp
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


__all__ = ["MARKER", "PROBE_PREFIX", "TMP_PREFIX", "TomlSyntaxError", "check_output_dir", "is_probe", "output_dir",
           "probe_writable", "read_toml", "remove_stale", "replace_atomically", "show", "to_jsonable",
           "write_json", "write_run", "write_trajectory_csv"]
