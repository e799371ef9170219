"""When :func:`pbrlab.numba_cache.lock_cache_writes` is installed, and what happens where it is not.

The lock replaces numba-private methods, so it is installed only on a numba whose version is within
:data:`~pbrlab.numba_cache.NUMBA_CHECKED` and whose methods have the parameters of
:data:`~pbrlab.numba_cache.SIGNATURES`; each change of one is refused here (a stand-in of another
signature put in numba's place). Refused, :func:`pbrlab.jit.load` warns once and compiles into a cache
folder of the process (a child interpreter shows it for pbrlab's own functions). A lock file that cannot
be opened (another user's) gives numba's own save at once, where filelock would retry it for
:data:`~pbrlab.numba_cache.LOCK_TIMEOUT`; a lock another process holds is still waited for.
"""

import errno
import json
import os
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path
from typing import Any

import pytest

from pbrlab import jit, numba_cache

CHILD_TIMEOUT = 120  # s


@pytest.fixture
def numba_state(monkeypatch: pytest.MonkeyPatch) -> Any:
    """numba loaded through pbrlab; its config, pbrlab's warning flag and folder restored after the test."""
    jit.load()
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)
    monkeypatch.setattr(numba_cache, "_WARNED", False)
    monkeypatch.setattr(numba_cache, "_PRIVATE", None)
    for name in ("NUMBA_CACHE_DIR", numba_cache.PRIVATE_MARK):
        # set, then removed: monkeypatch restores a variable it found unset only if it recorded it (delenv of an
        # unset one records nothing), and private_cache() sets both in os.environ: left set, every later child
        # process of this worker got a fresh private cache (a cold compile of everything each)
        monkeypatch.setenv(name, "")
        monkeypatch.delenv(name)
    return config


def test_the_installed_numba_is_one_the_lock_was_checked_on(numba_state: Any) -> None:
    assert numba_cache.refusal() is None
    assert numba_cache.lock_cache_writes()


@pytest.mark.parametrize("version", ["0.59.1", "0.69.0", "0.69.0rc1", "1.0.0", "dev"])
def test_a_numba_version_outside_the_checked_range_is_refused(numba_state: Any, monkeypatch: pytest.MonkeyPatch,
                                                              version: str) -> None:
    import numba

    monkeypatch.setattr(numba, "__version__", version)
    why = numba_cache.refusal()
    assert why is not None and version in why and "0.60 to 0.68.x" in why


@pytest.mark.parametrize("version", ["0.60.0", "0.64.1", "0.68.9"])
def test_a_numba_version_inside_the_checked_range_is_taken(numba_state: Any, monkeypatch: pytest.MonkeyPatch,
                                                           version: str) -> None:
    import numba

    monkeypatch.setattr(numba, "__version__", version)
    assert numba_cache.refusal() is None


METHODS = [(where, method) for where, methods in numba_cache.SIGNATURES.items() for method in methods]


@pytest.mark.parametrize(("where", "method"), METHODS, ids=[f"{w.split(':')[1]}.{m}" for w, m in METHODS])
def test_each_checked_method_of_another_signature_is_refused(numba_state: Any, monkeypatch: pytest.MonkeyPatch,
                                                             where: str, method: str) -> None:
    import importlib

    module, name = where.split(":")
    cls = getattr(importlib.import_module(module), name)

    def changed(self: Any, *args: Any, extra: int = 0) -> None:  # a signature numba never had
        raise AssertionError("not to be called")

    if numba_cache.SIGNATURES[where][method] == ():  # a property: a method in its place
        monkeypatch.setattr(cls, method, changed)
    elif method == "save":  # replaced by pbrlab's: numba's own is the one checked
        monkeypatch.setattr(numba_cache, "_NUMBA_SAVE", changed)
    elif method == "_compile_wrapper":
        monkeypatch.setattr(numba_cache, "_NUMBA_COMPILE_WRAPPER", changed)
    else:
        monkeypatch.setattr(cls, method, changed)
    why = numba_cache.refusal()
    assert why is not None and method in why and name in why


def test_a_missing_method_is_refused(numba_state: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    from numba.core import caching

    monkeypatch.delattr(caching.IndexDataCacheFile, "_data_name")
    why = numba_cache.refusal()
    assert why is not None and "_data_name" in why


def test_a_refused_lock_installs_nothing_and_the_process_gets_a_cache_of_its_own(
        numba_state: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    import numba
    from numba.core import caching
    from numba.np.ufunc import wrappers

    config = numba_state
    cls, guf = caching.IndexDataCacheFile, wrappers._GufuncWrapper
    monkeypatch.setattr(cls, "save", numba_cache._NUMBA_SAVE)  # numba as it was before pbrlab patched it
    monkeypatch.setattr(guf, "_compile_wrapper", numba_cache._NUMBA_COMPILE_WRAPPER)
    monkeypatch.setattr(numba, "__version__", "0.69.0")
    assert not numba_cache.lock_cache_writes()
    assert cls.save is numba_cache._NUMBA_SAVE and guf._compile_wrapper is numba_cache._NUMBA_COMPILE_WRAPPER
    with pytest.warns(RuntimeWarning, match=r"numba 0\.69\.0 .*kept per process.*numba>=0\.60,<0\.69"):
        folder = numba_cache.private_cache()
    try:
        assert folder is not None and os.path.isdir(folder)
        assert config.CACHE_DIR == folder == os.environ["NUMBA_CACHE_DIR"] == os.environ[numba_cache.PRIVATE_MARK]
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # warned once: a second call neither warns nor makes another folder
            assert numba_cache.private_cache() == folder
    finally:
        shutil.rmtree(folder or "", ignore_errors=True)


def test_a_folder_inherited_from_a_parent_or_pbrlabs_fallback_is_replaced_the_users_is_kept(
        numba_state: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import numba

    config = numba_state
    monkeypatch.setattr(numba, "__version__", "0.69.0")
    for inherited in (str(tmp_path / "parent"), numba_cache.FALLBACK):
        monkeypatch.setattr(numba_cache, "_PRIVATE", None)
        monkeypatch.setenv("NUMBA_CACHE_DIR", inherited)
        monkeypatch.setenv(numba_cache.PRIVATE_MARK, str(tmp_path / "parent"))
        with pytest.warns(RuntimeWarning, match="kept per process"):
            folder = numba_cache.private_cache()
        assert folder is not None and folder != inherited and config.CACHE_DIR == folder
        shutil.rmtree(folder, ignore_errors=True)
        monkeypatch.setattr(numba_cache, "_WARNED", False)
    monkeypatch.setattr(numba_cache, "_PRIVATE", None)
    monkeypatch.delenv(numba_cache.PRIVATE_MARK)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "users"))
    config.CACHE_DIR = str(tmp_path / "users")
    with pytest.warns(RuntimeWarning, match=r"NUMBA_CACHE_DIR=.*users is used unlocked.*segmentation fault"):
        assert numba_cache.private_cache() is None
    assert config.CACHE_DIR == str(tmp_path / "users")


REFUSED_CHILD = textwrap.dedent("""
    import json, os, warnings
    import numba
    numba.__version__ = "0.70.0"  # a numba the lock was not checked on
    from numba.core import caching, config
    from pbrlab import jit, numba_cache
    from pbrlab.models import kernels
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        jit.load()
    print(json.dumps({"warnings": [str(w.message) for w in seen if w.category is RuntimeWarning],
                      "locked": caching.IndexDataCacheFile.save is numba_cache._locked_save,
                      "folder": config.CACHE_DIR, "kernel_cache": kernels.mu._cache._cache_path}))
""")


def test_jit_load_on_a_refused_numba_warns_once_and_caches_pbrlab_per_process(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", numba_cache.PRIVATE_MARK)}
    child = subprocess.run([sys.executable, "-c", REFUSED_CHILD], env=env, capture_output=True, text=True,
                           timeout=CHILD_TIMEOUT, cwd=tmp_path)
    assert child.returncode == 0, child.stderr[-3000:]
    got = json.loads(child.stdout.strip().splitlines()[-1])
    assert len(got["warnings"]) == 1 and "numba 0.70.0" in got["warnings"][0], got["warnings"]
    assert not got["locked"]
    assert Path(got["kernel_cache"]).is_relative_to(got["folder"])  # pbrlab's compiled functions cache there
    assert not os.path.exists(got["folder"])  # removed at the child's exit


def _index_file(folder: Path) -> Any:
    from numba.core import caching

    return caching.IndexDataCacheFile(cache_path=str(folder), filename_base="f", source_stamp=(0.0, 0))


@pytest.mark.parametrize("error", [FileNotFoundError(errno.ENOENT, "No such file or directory"),
                                   PermissionError(errno.EACCES, "Permission denied")], ids=["ENOENT", "EACCES"])
def test_a_lock_file_that_cannot_be_opened_gives_numbas_own_save_at_once(
        numba_state: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path, error: OSError) -> None:
    # ENOENT in a folder that exists (a filesystem that makes no such file): filelock 4 takes it for a lock file
    # removed by its holder and retries until its timeout; EACCES: another user's lock file, not writable here
    if os.name == "nt":
        pytest.skip("on Windows a PermissionError is taken for contention")
    lock = str(tmp_path / numba_cache.LOCK_NAME)
    real_open = os.open

    def refusing_open(path: Any, *args: Any, **kwargs: Any) -> int:
        if os.fspath(path) == lock:
            raise type(error)(error.errno, error.strerror, lock)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", refusing_open)
    monkeypatch.setattr(numba_cache, "LOCK_TIMEOUT", 1.0)  # were it waited for, the save would be skipped
    saved = []
    monkeypatch.setattr(numba_cache, "_NUMBA_SAVE", lambda self, key, data: saved.append((key, data)))
    numba_cache._locked_save(_index_file(tmp_path), "key", b"data")
    assert saved == [("key", b"data")]


def test_a_lock_held_by_another_is_waited_for_then_the_save_skipped(
        numba_state: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from filelock import FileLock

    monkeypatch.setattr(numba_cache, "LOCK_TIMEOUT", 0.2)
    saved = []
    monkeypatch.setattr(numba_cache, "_NUMBA_SAVE", lambda self, key, data: saved.append((key, data)))
    cache = _index_file(tmp_path)
    with FileLock(str(tmp_path / numba_cache.LOCK_NAME)):  # another holder (its own descriptor, flock conflicts)
        numba_cache._locked_save(cache, "key", b"data")
    assert saved == [] and cache._load_index() == {}  # neither numba's unlocked save nor a write
    numba_cache._locked_save(cache, "key", b"data")  # free again: saved under the lock
    assert saved == [] and list(cache._load_index()) == ["key"]


def test_the_test_workers_get_a_cache_each_only_where_the_lock_is_refused() -> None:
    from .conftest import worker_numba_cache

    assert worker_numba_cache({"PYTEST_XDIST_WORKER": "gw1"}, None) is None  # the lock: one shared cache
    first = worker_numba_cache({"PYTEST_XDIST_WORKER": "gw0"}, "numba 0.70.0 is not one of ...")
    second = worker_numba_cache({"PYTEST_XDIST_WORKER": "gw1"}, "numba 0.70.0 is not one of ...")
    assert first is not None and second is not None and first != second
    assert Path(first).name == "gw0" and Path(first).parent == Path(second).parent
    assert worker_numba_cache({"PYTEST_XDIST_WORKER": "gw1", "NUMBA_CACHE_DIR": "mine"}, "refused") is None
    assert worker_numba_cache({}, "refused") is None  # not a worker: each process gets pbrlab's own folder
