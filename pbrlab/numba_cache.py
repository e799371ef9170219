"""Where numba keeps pbrlab's compiled functions; :func:`numba_cache_dir` runs before pbrlab imports numba.

numba's ``cache=True`` writes next to the package (``__pycache__``), else to the user-wide
cache (``$XDG_CACHE_HOME/numba``, by default ``~/.cache/numba``): a read-only install works
through the second. Where neither can be written (a read-only install run without a writable
home) numba refuses to decorate, and pbrlab's first compiled function would fail; then, and only if
``NUMBA_CACHE_DIR`` is unset, the cache goes to ``<tempdir>/pbrlab-numba-cache-<uid>``
(:data:`FALLBACK`). :func:`pbrlab.jit.load` calls it before it imports numba and builds pbrlab's
compiled functions (``import pbrlab`` itself loads neither numba nor this check).

**Processes that compile at once** (``pbrlab sweep --workers N``, ``pbrlab tune --workers N``, dask workers
on one host, two commands started together, test workers) meet two races of numba's cache:

* numba keeps, per compiled function, an index (``NAME.nbi``: signature -> data file) and one data file
  per signature (``NAME.N.nbc``). Saving a new signature reads the index, takes the first free number,
  writes the index, then the data, each write atomic but the whole not: two processes on a cold cache
  that save different signatures at once both take number 1; one signature is lost, or the index of one
  names the machine code of the other (a segmentation fault in every later process that loads it).
* a gufunc is two cached entries, its kernel and its wrapper, which numba keys by the signature alone,
  although the wrapper calls the kernel by a symbol numbered per process (by how many functions that
  process compiled before): two processes may leave the kernel of one and the wrapper of the other, and
  every later process that loads the pair dies of a segmentation fault (seen in ``optics_ufunc``, in a
  fresh-clone run of the test suite).

:func:`lock_cache_writes`, called by :func:`pbrlab.jit.load` right after it imports numba, mends both:
each save is one step under a lock of the cache folder (:data:`LOCK_NAME`, a :class:`filelock.FileLock`:
``flock`` on POSIX, so a killed process releases it) that reads the index again under the lock and writes
the data before the index (a process that reads the index without the lock never finds a number whose
data is not yet written; loads take no lock, each file being replaced atomically); and a gufunc's
wrapper is keyed by its kernel's symbol too, so that it is only ever loaded beside the kernel it was
built for. A save that waits more than :data:`LOCK_TIMEOUT` is skipped (the function stays compiled in
memory; a later process compiles and saves it); where the folder cannot be locked at all (a filesystem
without locks, or a lock file that cannot be opened for writing: another user's, or a folder that makes
none), the save is numba's own, at once (:func:`_lock_opens`; on Windows, where filelock reads a refused
access as contention, not tested). This is done rather than a cache folder per process (each process of
every sweep would compile everything again, minutes of CPU, and a folder per worker number still races
between two sweeps) or compiling in the parent before spawning workers (the parent does not know every
signature its workers meet, and it would not cover two independent commands).

Both replace numba-private methods, so they are installed only on the numba their code was checked
against (:func:`refusal`): a version within :data:`NUMBA_CHECKED`, and each method they call or
replace there, with the parameters it had (:data:`SIGNATURES`). On any other numba,
:func:`pbrlab.jit.load` calls :func:`private_cache` instead, which warns once (a
:class:`RuntimeWarning`) and gives the process a cache folder of its own (removed at exit: every
process compiles again, slower but without a race), unless ``NUMBA_CACHE_DIR`` was set by the user,
whose folder is kept (the warning names the risk of processes that compile into it at once).
"""

from __future__ import annotations

import atexit
import inspect
import os
import re
import shutil
import sys
import tempfile
import warnings
from typing import Any

FALLBACK = os.path.join(tempfile.gettempdir(), f"pbrlab-numba-cache-{os.getuid() if hasattr(os, 'getuid') else 0}")
"""The compile cache used when neither numba's in-tree nor its user-wide cache is writable."""

LOCK_NAME = "pbrlab-numba-index.lock"
"""The lock file, one per cache folder, held while a process saves a compiled function there."""

LOCK_TIMEOUT = 120.0
"""The longest wait (s) for the lock of a cache folder held by another process; past it the save is skipped."""

NUMBA_CHECKED = ((0, 60), (0, 68))
"""The numba versions (major, minor), first and last, whose code :func:`lock_cache_writes` was checked against.

Checked on numba 0.60.0 and 0.68.1 (the newest release when written): ``IndexDataCacheFile.__init__``,
``save``, ``_load_index``, ``_save_index``, ``_save_data``, ``_data_name``, ``Cache.load_overload``,
``save_overload`` and ``_GufuncWrapper.__init__``, ``_compile_wrapper``, ``build``, ``_build_wrapper`` have the
same source in both; :func:`_keyed_wrapper` is ``_compile_wrapper``'s body there, with another key. A numba
after the last is refused until its code is read again (and this bound moved)."""

SIGNATURES: dict[str, dict[str, tuple[str, ...]]] = {
    "numba.core.caching:IndexDataCacheFile": {
        "__init__": ("self", "cache_path", "filename_base", "source_stamp"),  # sets _cache_path, read by the save
        "save": ("self", "key", "data"), "_load_index": ("self",), "_save_index": ("self", "overloads"),
        "_save_data": ("self", "name", "data"), "_data_name": ("self", "number"),
    },
    "numba.np.ufunc.wrappers:_GufuncWrapper": {
        "__init__": ("self", "py_func", "cres", "sin", "sout", "cache", "is_parfors"),  # cres, cache, is_parfors
        "_compile_wrapper": ("self", "wrapper_name"), "_build_wrapper": ("self", "library", "name"),
        "fndesc": (), "context": (),  # properties
    },
    "numba.np.ufunc.wrappers:GufWrapperCache": {
        "load_overload": ("self", "sig", "target_context"), "save_overload": ("self", "sig", "data"),
    },
}
"""``"module:class"`` -> method -> its parameters, as in the numbas of :data:`NUMBA_CHECKED` (``()``: a property)."""

PRIVATE_MARK = "PBRLAB_NUMBA_PRIVATE_CACHE"
"""The environment variable that names the folder :func:`private_cache` made (so a child process, which
inherits ``NUMBA_CACHE_DIR``, knows the folder is its parent's, not the user's, and makes its own)."""


def _writable(folder: str) -> bool:
    """Whether a file can be made in ``folder`` (created if missing), as numba checks it."""
    try:
        os.makedirs(folder, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


def numba_cache_dir() -> str | None:
    """Set and return :data:`FALLBACK` as numba's cache folder where it needs one, else None (nothing set)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    tree = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
    user = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "numba")
    if _writable(tree) or _writable(user):
        return None
    os.environ["NUMBA_CACHE_DIR"] = FALLBACK
    if "numba" in sys.modules:  # numba read the variable when it was imported (by the user, before pbrlab)
        from numba.core import config

        config.CACHE_DIR = FALLBACK
    return FALLBACK


def _lock_opens(path: str) -> bool:
    """Whether the lock file ``path`` can be opened for writing (made if missing) now.

    filelock retries some failures to open its file as if the lock were held (4.x on POSIX: ENOENT in a
    folder that exists, read as a file its holder just removed; on Windows: any refused access), so a
    folder where the file cannot be made would hold every save :data:`LOCK_TIMEOUT` before skipping it
    (others, such as EACCES on another user's file, it raises, depending on its version). Opened here
    first, such a folder is known at once. On Windows a lock file that another process holds or is
    deleting may refuse access (EACCES) for a moment: there a PermissionError is taken for contention and
    left to filelock's retries (not tested on Windows).
    """
    try:
        os.close(os.open(path, os.O_RDWR | os.O_CREAT, 0o666))
    except PermissionError:
        return os.name == "nt"
    except OSError:
        return False
    return True


def _locked_save(self: Any, key: Any, data: Any) -> None:
    """``IndexDataCacheFile.save`` as one step under the folder's lock: data written before the index."""
    from filelock import FileLock, Timeout

    path = os.path.join(self._cache_path, LOCK_NAME)
    if not _lock_opens(path):
        return _NUMBA_SAVE(self, key, data)  # the lock file cannot be made here: numba's own save
    try:
        lock = FileLock(path, timeout=LOCK_TIMEOUT)
        lock.acquire()
    except Timeout:
        return  # another process holds the folder for minutes: keep the compiled function in memory only
    except OSError:
        return _NUMBA_SAVE(self, key, data)  # no lock on this filesystem: numba's own save
    try:
        overloads = self._load_index()
        data_name = overloads.get(key)
        if data_name is None:
            taken = set(overloads.values())
            data_name = next(name for name in map(self._data_name, range(1, len(taken) + 2)) if name not in taken)
        self._save_data(data_name, data)
        if overloads.get(key) != data_name:
            overloads[key] = data_name
            self._save_index(overloads)
    finally:
        lock.release()


def _keyed_wrapper(self: Any, wrapper_name: str) -> Any:
    """numba's ``_GufuncWrapper._compile_wrapper``, the cached wrapper keyed by its kernel's symbol too."""
    if self.is_parfors:  # numba caches no parfors wrapper on its own
        return _NUMBA_COMPILE_WRAPPER(self, wrapper_name)
    key = (self.cres.signature, self.fndesc.mangled_name)
    wrapperlib = self.cache.load_overload(key, self.cres.target_context)
    if wrapperlib is None:
        wrapperlib = self.context.codegen().create_library(str(self))
        wrapperlib.enable_object_caching()
        self._build_wrapper(wrapperlib, wrapper_name)
        self.cache.save_overload(key, wrapperlib)
    return wrapperlib


_NUMBA_SAVE: Any = None
_NUMBA_COMPILE_WRAPPER: Any = None
_WARNED = False
_PRIVATE: str | None = None  # the folder private_cache made for this process


def _version(text: str) -> tuple[int, int] | None:
    """(major, minor) of a version string such as ``"0.68.1"`` or ``"0.69.0rc1"``, else None."""
    found = re.match(r"(\d+)\.(\d+)", text)
    return (int(found[1]), int(found[2])) if found else None


def refusal() -> str | None:
    """Why :func:`lock_cache_writes` cannot be installed on the numba imported here, else None.

    Returns
    -------
    str or None
        None where numba's version is within :data:`NUMBA_CHECKED` and every method of
        :data:`SIGNATURES` is there with those parameters (those :func:`lock_cache_writes` replaced are
        looked at as numba had them); else what differs, in one line.
    """
    import importlib

    import numba

    version = _version(numba.__version__)
    if version is None or not NUMBA_CHECKED[0] <= version <= NUMBA_CHECKED[1]:
        first, last = (".".join(map(str, v)) for v in NUMBA_CHECKED)
        return f"numba {numba.__version__} is not one of {first} to {last}.x, whose cache code the lock was checked on"
    replaced = {"save": _NUMBA_SAVE, "_compile_wrapper": _NUMBA_COMPILE_WRAPPER}
    for where, methods in SIGNATURES.items():
        module, name = where.split(":")
        cls = getattr(importlib.import_module(module), name, None)
        if cls is None:
            return f"numba {numba.__version__} has no {module}.{name}"
        for method, params in methods.items():
            found = inspect.getattr_static(cls, method, None)
            if found is _locked_save or found is _keyed_wrapper:
                found = replaced[method]
            if found is None or isinstance(found, property) != (params == ()):
                return f"numba {numba.__version__}'s {name} has no {method} as pbrlab's lock knows it"
            if params and tuple(inspect.signature(found).parameters) != params:
                return (f"numba {numba.__version__}'s {name}.{method} takes {inspect.signature(found)}, "
                        f"not ({', '.join(params)})")
    return None


def lock_cache_writes() -> bool:
    """Make numba's compile cache safe for processes that compile at once (see the module's text).

    Called by :func:`pbrlab.jit.load` once numba is imported; idempotent. It replaces, for every
    ``cache=True`` function of the process (pbrlab's or not):

    * numba's ``IndexDataCacheFile.save`` by one step under the cache folder's lock (:func:`_locked_save`);
    * the key of a cached gufunc wrapper (``_GufuncWrapper._compile_wrapper``): numba keys it by the
      signature alone, but the wrapper calls its kernel by the kernel's symbol, whose number depends on
      how many functions the compiling process compiled before. Two processes that compile the same
      gufunc on a cold cache may then leave the kernel of one and the wrapper of the other, and every
      later process that loads the pair dies of a segmentation fault (seen in ``optics_ufunc``); keyed
      by the kernel's symbol too, a wrapper is only ever loaded beside the kernel it was built for.

    Returns
    -------
    bool
        Whether both are in place (False: :func:`refusal` names what this numba lacks; nothing changed,
        and the caller is to use :func:`private_cache`).
    """
    global _NUMBA_SAVE, _NUMBA_COMPILE_WRAPPER
    from numba.core import caching
    from numba.np.ufunc import wrappers

    cls, guf = caching.IndexDataCacheFile, wrappers._GufuncWrapper
    if cls.save is _locked_save and guf._compile_wrapper is _keyed_wrapper:
        return True
    if refusal() is not None:
        return False
    _NUMBA_SAVE, cls.save = cls.save, _locked_save
    _NUMBA_COMPILE_WRAPPER = guf._compile_wrapper
    guf._compile_wrapper = _keyed_wrapper
    return True


def _remove(folder: str, pid: int) -> None:
    """Remove ``folder`` at the exit of the process ``pid`` (not of a forked child that inherited the hook)."""
    if os.getpid() == pid:
        shutil.rmtree(folder, ignore_errors=True)


def private_cache() -> str | None:
    """Where :func:`lock_cache_writes` is refused: warn once, and give this process a cache folder of its own.

    Idempotent (one folder per process).

    The folder (``<tempdir>/pbrlab-numba-<pid>-*``) becomes numba's ``CACHE_DIR`` and
    ``NUMBA_CACHE_DIR`` (so that numba, which reads its environment again when a ``NUMBA_`` variable
    changes, keeps it), and is removed when the process exits; a child process, which inherits the
    variable, makes its own (:data:`PRIVATE_MARK`; a child forked after numba was loaded shares it, but
    pbrlab's workers are spawned). A ``NUMBA_CACHE_DIR`` set by the user is kept (only
    :data:`FALLBACK`, pbrlab's own choice, is replaced), with the risk the warning names.

    Returns
    -------
    str or None
        The folder made, or None (the user's ``NUMBA_CACHE_DIR`` kept).
    """
    global _WARNED, _PRIVATE
    from numba.core import config

    if _PRIVATE is not None:
        return _PRIVATE
    why = refusal() or "the lock was not installed"
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env and env not in (FALLBACK, os.environ.get(PRIVATE_MARK)):
        if not _WARNED:
            warnings.warn(f"pbrlab: {why}: numba's cache NUMBA_CACHE_DIR={env} is used unlocked, and processes "
                          "that compile into it at once may corrupt it (a segmentation fault in later processes); "
                          "give each process its own NUMBA_CACHE_DIR", RuntimeWarning, stacklevel=2)
            _WARNED = True
        return None
    _PRIVATE = tempfile.mkdtemp(prefix=f"pbrlab-numba-{os.getpid()}-")
    atexit.register(_remove, _PRIVATE, os.getpid())
    os.environ["NUMBA_CACHE_DIR"] = os.environ[PRIVATE_MARK] = _PRIVATE
    config.CACHE_DIR = _PRIVATE
    if not _WARNED:
        (major, minor), last = NUMBA_CHECKED
        warnings.warn(f"pbrlab: {why}: numba's cache is kept per process (every process compiles again); "
                      f"numba>={major}.{minor},<{last[0]}.{last[1] + 1} (the versions the lock was checked on) "
                      "shares one", RuntimeWarning, stacklevel=2)
        _WARNED = True
    return _PRIVATE
