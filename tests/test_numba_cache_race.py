"""Processes that compile into one cold numba cache at once (:func:`pbrlab.numba_cache.lock_cache_writes`).

Two races, each made certain by delays the child processes put into numba's saves (the machine's load
could give the same orders):

Three fresh interpreters load numba through pbrlab, wait for each other, then each compiles the same
``cache=True`` function for its own signature into one empty ``NUMBA_CACHE_DIR``, as sweep or tune
workers on a cold cache do. numba's window between reading the index and writing it is microseconds; the
children widen it to :data:`WINDOW` (a sleep before each index write) so that, without the lock, all three
take data file number 1 and the index ends naming one signature, with another's machine code possibly
behind it (this test failed so before the lock: misses, a wrong value, or a segmentation fault). Then a
fourth interpreter must load all three signatures from the cache (hits, no compile) and get each one's
own answer.

The second: two processes compile one cached gufunc on a cold cache, the second after compiling three other
functions (so its kernel's symbol has another number, as in a process that compiled other things first);
its kernel is saved after the first's, and the first's wrapper after the second's. numba keyed the wrapper by the
signature alone, so the cache was left with the kernel of one and the wrapper of the other, and the process
that loaded them died of a segmentation fault (this test failed so before the wrapper was keyed by its
kernel's symbol). A third process must load the pair and get the gufunc's answer.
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


GUFUNC = textwrap.dedent("""
    import numba

    @numba.guvectorize(["void(float64[:], float64[:])"], "(n)->()", cache=True)
    def total(x, out):
        s = 0.0
        for v in x:
            s += v
        out[0] = 2.0 * s + 1.0
""")
GUFUNC_CHILD = textwrap.dedent("""
    import os, sys, time
    from pbrlab import jit
    numba = jit.load()
    from numba.core import caching

    folder, me, n = sys.argv[1], int(sys.argv[2]), 2
    kernel_delay, wrapper_delay, bump = float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
    open(os.path.join(folder, f"ready-{me}"), "w").close()
    deadline = time.monotonic() + float(sys.argv[6])
    while sum(os.path.exists(os.path.join(folder, f"ready-{i}")) for i in range(n)) < n:
        assert time.monotonic() < deadline, "the other child did not start"
        time.sleep(0.01)
    for i in range(bump):  # other compiles first: this process's kernel gets another symbol number
        numba.njit(lambda x, i=i: x + i)(1.0)
    save = caching.IndexDataCacheFile.save

    def delayed(self, key, data):
        time.sleep(wrapper_delay if self._index_name.startswith("guf-") else kernel_delay)
        save(self, key, data)

    caching.IndexDataCacheFile.save = delayed
    sys.path.insert(0, folder)
    import gufunc_mod
    print(float(gufunc_mod.total([1.0, 2.0, 3.0])))
""")
GUFUNC_CHECK = textwrap.dedent("""
    import sys
    from pbrlab import jit
    jit.load()
    sys.path.insert(0, sys.argv[1])
    import gufunc_mod
    print(float(gufunc_mod.total([1.0, 2.0, 3.0])))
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


def test_a_gufunc_compiled_by_two_processes_loads_its_own_wrapper(tmp_path: Path) -> None:
    (tmp_path / "gufunc_mod.py").write_text(GUFUNC)
    cache = tmp_path / "cache"
    expected = repr(2.0 * (1.0 + 2.0 + 3.0) + 1.0)  # the Python function itself
    # (which, delay of the kernel's save, of the wrapper's [s], other compiles first): both compile the kernel
    # (neither finds it), the first saves its kernel at 2.5 s, the second its own at 3.5 s and its wrapper
    # then, the first its wrapper at 5.5 s
    args = [("0", "2.5", "3.0", "0"), ("1", "3.5", "0.0", "3")]
    children = [subprocess.Popen([sys.executable, "-c", GUFUNC_CHILD, str(tmp_path), *a, str(TIMEOUT)], env=_env(cache),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for a in args]
    for child in children:
        out, err = child.communicate(timeout=TIMEOUT)
        assert child.returncode == 0, err[-3000:]
        assert out.strip().splitlines()[-1] == expected
    check = subprocess.run([sys.executable, "-c", GUFUNC_CHECK, str(tmp_path)], env=_env(cache),
                           capture_output=True, text=True, timeout=TIMEOUT)
    assert check.returncode == 0, f"exit {check.returncode}: {check.stderr[-3000:]}"
    assert check.stdout.strip().splitlines()[-1] == expected


def test_the_lock_is_in_place_once_pbrlab_loads_numba() -> None:
    jit.load()
    from numba.core import caching

    assert numba_cache.lock_cache_writes()  # idempotent
    assert caching.IndexDataCacheFile.save is numba_cache._locked_save
    from numba.np.ufunc import wrappers

    assert wrappers._GufuncWrapper._compile_wrapper is numba_cache._keyed_wrapper
