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
without locks), the save is numba's own. This is done rather than a cache folder per process (each
process of every sweep would compile everything again, minutes of CPU, and a folder per worker number
still races between two sweeps) or compiling in the parent before spawning workers (the parent does not
know every signature its workers meet, and it would not cover two independent commands).
"""

from __future__ import annotations

import os
import sys
import tempfile
from typing import Any

FALLBACK = os.path.join(tempfile.gettempdir(), f"pbrlab-numba-cache-{os.getuid() if hasattr(os, 'getuid') else 0}")
"""The compile cache used when neither numba's in-tree nor its user-wide cache is writable."""

LOCK_NAME = "pbrlab-numba-index.lock"
"""The lock file, one per cache folder, held while a process saves a compiled function there."""

LOCK_TIMEOUT = 120.0
"""The longest wait (s) for the lock of a cache folder; past it the save is skipped."""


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


def _locked_save(self: Any, key: Any, data: Any) -> None:
    """``IndexDataCacheFile.save`` as one step under the folder's lock: data written before the index."""
    from filelock import FileLock, Timeout

    try:
        lock = FileLock(os.path.join(self._cache_path, LOCK_NAME), timeout=LOCK_TIMEOUT)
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
        Whether both are in place (False: this numba lacks the private helpers they use; nothing changed).
    """
    global _NUMBA_SAVE, _NUMBA_COMPILE_WRAPPER
    from numba.core import caching
    from numba.np.ufunc import wrappers

    cls, guf = caching.IndexDataCacheFile, wrappers._GufuncWrapper
    if cls.save is _locked_save and guf._compile_wrapper is _keyed_wrapper:
        return True
    if not (all(hasattr(cls, name) for name in ("_load_index", "_save_index", "_save_data", "_data_name"))
            and all(hasattr(guf, name) for name in ("_compile_wrapper", "_build_wrapper", "fndesc", "context"))):
        return False
    _NUMBA_SAVE, cls.save = cls.save, _locked_save
    _NUMBA_COMPILE_WRAPPER = guf._compile_wrapper
    guf._compile_wrapper = _keyed_wrapper
    return True
