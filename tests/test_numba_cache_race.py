"""Processes that compile into one cold numba cache at once (:func:`pbrlab.numba_cache.lock_cache_writes`).

Three fresh interpreters load numba through pbrlab, wait for each other, then each compiles the same
``cache=True`` function for its own signature into one empty ``NUMBA_CACHE_DIR``, as sweep or tune
workers on a cold cache do. numba's window between reading the index and writing it is microseconds; the
children widen it to :data:`WINDOW` (a sleep before each index write) so that, without the lock, all three
take data file number 1 and the index ends naming one signature, with another's machine code possibly
behind it (this test failed so before the lock: misses, a wrong value, or a segmentation fault). Then a
fourth interpreter must load all three signatures from the cache (hits, no compile) and get each one's
own answer.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from pbrlab import jit, numba_cache

N = 3
WINDOW = 1.5  # s, the sleep between reading numba's index and writing it
TIMEOUT = 120  # s, each child and the barrier
ARGS = ["3", "2.5", "complex(1.0, -2.0)"]  # one signature each: int64, float64, complex128
MODULE = textwrap.dedent("""
    import numba

    @numba.njit(cache=True)
    def affine(x):
        return 2 * x + 1
""")
CHILD = textwrap.dedent("""
    import json, os, sys, time
    from pbrlab import jit, numba_cache
    jit.load()
    from numba.core import caching

    folder, me, n, window, timeout, arg = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), \\
        float(sys.argv[5]), eval(sys.argv[6])
    write_index = caching.IndexDataCacheFile._save_index

    def slow_write(self, overloads):
        time.sleep(window)
        write_index(self, overloads)

    caching.IndexDataCacheFile._save_index = slow_write
    sys.path.insert(0, folder)
    import racy

    open(os.path.join(folder, f"ready-{me}"), "w").close()
    deadline = time.monotonic() + timeout
    while sum(os.path.exists(os.path.join(folder, f"ready-{i}")) for i in range(n)) < n:
        assert time.monotonic() < deadline, "the other children did not start"
        time.sleep(0.01)
    value = racy.affine(arg)
    print(json.dumps({"locked": caching.IndexDataCacheFile.save is numba_cache._locked_save, "value": repr(value)}))
""")
CHECK = textwrap.dedent("""
    import json, sys
    from pbrlab import jit
    jit.load()
    sys.path.insert(0, sys.argv[1])
    import racy
    values = [repr(racy.affine(eval(a))) for a in sys.argv[2:]]
    st = racy.affine.stats
    print(json.dumps({"values": values, "hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values())}))
""")


def _env(cache: Path) -> dict[str, str]:
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache)}


def test_processes_compiling_at_once_on_a_cold_cache_each_keep_their_own_signature(tmp_path: Path) -> None:
    (tmp_path / "racy.py").write_text(MODULE)
    cache = tmp_path / "cache"
    children = [subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path), str(i), str(N), str(WINDOW),
                                  str(TIMEOUT), ARGS[i]], env=_env(cache), stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for i in range(N)]
    for child in children:
        out, err = child.communicate(timeout=TIMEOUT + 60)
        assert child.returncode == 0, err[-3000:]
        assert json.loads(out.strip().splitlines()[-1])["locked"]
    expected = [repr(2 * eval(a) + 1) for a in ARGS]  # the Python function itself
    check = subprocess.run([sys.executable, "-c", CHECK, str(tmp_path), *ARGS], env=_env(cache),
                           capture_output=True, text=True, timeout=TIMEOUT)
    assert check.returncode == 0, f"exit {check.returncode}: {check.stderr[-3000:]}"
    got = json.loads(check.stdout.strip().splitlines()[-1])
    assert got == {"values": expected, "hits": N, "misses": 0}


def test_the_lock_is_in_place_once_pbrlab_loads_numba() -> None:
    jit.load()
    from numba.core import caching

    assert numba_cache.lock_cache_writes()  # idempotent
    assert caching.IndexDataCacheFile.save is numba_cache._locked_save
