"""The array front end of the kernels: a quantity of one packed model over broadcast (X, q0), in lanes, on threads.

:func:`evaluate` serves the array methods of :class:`~pbrlab.models.TakacheModel` and
:class:`~pbrlab.models.SimplifiedModel`. It flattens the broadcast of X and q0 and hands it to
:func:`fill`, which takes :data:`~pbrlab.models.kernels.W` entries at a time through the code of the
plant step: the columns of their lights (:func:`~pbrlab.models.kernels.put_rows_of`, the one model's
parameters read once, so that the loop over the lights runs in SIMD lanes) and the rate given them
(:func:`~pbrlab.models.kernels.rates`). Every entry gets the bits of the scalar
:func:`~pbrlab.models.kernels.mu` (or :func:`~pbrlab.models.kernels.mean_oxygen_rate`), whatever its
neighbours, the chunking or the threads.

Threads
-------
From :data:`PAR_MIN` entries the array is cut into pieces of at most :data:`PIECE` entries, shrinking to
:data:`PIECE_MIN` as the work runs out (so that the threads end together), claimed one
at a time by the calling thread and ``numba.get_num_threads() - 1`` helper threads as they come free (the
compiled :func:`fill` releases the GIL). A thread the machine deschedules delays only the piece it holds,
not a fixed half of the array; a helper that a busy machine starts late finds the work done, and the
call does not wait for it; a thread without work sleeps, so nothing spins on a CPU after the call.
The helpers are one pool of the process, shared by the Python threads that call (each with its own
numba thread count); where the pool takes no work (an ``atexit`` handler, after the interpreter began
to shut down), the calling thread fills every piece itself.
numba's OpenMP pool, which this replaces, split the array in fixed halves, waited for both, and kept its
threads spinning after every call (measured here: 5-12 ms of CPU after a call of 10^6 entries that costs
about 15 ms of CPU; ``benchmarks/bench_rate.py`` prints what is left of it, 0.0-0.1 ms).
"""

from __future__ import annotations

import math
import os
import threading
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .. import jit as nb
from .domain import as_state
from .kernels import C_Q, GBAR, JO2, NLC, NSTAGE, RATE, W, in_domain, mean_light, put_rows_of, rates
from .vmath import JIT, as_int

PAR_MIN = 8192
"""Entries from which :func:`evaluate` runs on all numba threads (fewer: the calling thread alone)."""
PIECE = 1 << 15
"""Most entries of one piece of work of a thread (about 0.5 ms of it)."""
PIECE_MIN = 1 << 12
"""Fewest entries of a piece, but for the last one: the pieces shrink as the work runs out (guided), so that the
threads end within about one such piece (60 µs) of each other."""


@nb.njit(**JIT)
def _same_lights(C, q, n):
    """Whether columns 0..n-1 of C hold the lights q[:n], bit for bit."""
    for g in range(n):
        if as_int(C[C_Q, g]) != as_int(q[g]):
            return False
    return True


@nb.njit(inline="always", **JIT)
def finish(X, q, r, n, times_x):
    """How many of the entries (X[g], q[g]), g < n, lie outside the model domain (:func:`~kernels.in_domain`);
    with ``times_x``, then r[g] *= X[g] (r_X = mu X). Two loops: a count alone vectorizes, a count beside a store
    to r (which might alias X) does not (measured: 2.7 ns an entry in one loop, under 1 in two)."""
    bad = 0
    for g in range(n):
        bad += 1 - int(in_domain(X[g], q[g]))
    if times_x:
        for g in range(n):
            r[g] *= X[g]
    return bad


@nb.njit(**JIT)
def fill(what, X, q0, P, out, lo, hi):
    """out[lo:hi] = ``what`` at (X, q0)[lo:hi] of the packed model P (flat float arrays), W entries at a time.

    Each chunk of W entries is one :func:`~pbrlab.models.kernels.put_rows_of` (skipped when the chunk has
    the lights of the chunk before, as a broadcast q0 has) and one :func:`~pbrlab.models.kernels.rates`.
    Returns how many of the entries lie outside the model domain (their out is then meaningless): the
    domain check of the array API, made on each chunk while it is in the cache.
    """
    bad = 0
    if what == GBAR:
        for i in range(lo, hi):
            out[i] = mean_light(X[i], q0[i], P)
        return finish(X[lo:hi], q0[lo:hi], out[lo:hi], hi - lo, False)
    jo2 = what == JO2
    C = np.empty((NLC, W))
    Pw = np.broadcast_to(P, (W, P.size))  # the one model of every lane, as rates reads it (no copy)
    S = np.empty((NSTAGE, W))
    made = 0  # the columns of C that hold the lights of the last chunk (and the model's rows: the first is widest)
    times_x = what == RATE
    for a in range(lo, hi, W):
        n = min(W, hi - a)
        q = q0[a:a + n]
        x = X[a:a + n]
        if n > made or not _same_lights(C, q, n):
            put_rows_of(C, q, P, n, jo2, made > 0)
            made = n
        r = out[a:a + n]
        rates(x, C, n, r, Pw, jo2, S)
        bad += finish(x, q, r, n, times_x)  # the domain check, and r_X = mu X
    return bad


_LOCK = threading.Lock()
_POOL: tuple[int, Any, int] | None = None  # (process id, its thread pool, the pool's threads)


def _executor() -> tuple[Any, int]:
    """The helper threads of this process and how many there are (made on first use, again after a fork).

    One pool serves every calling thread, whatever its ``numba.get_num_threads()`` (a count of each
    Python thread): it has ``numba.config.NUMBA_NUM_THREADS - 1`` threads, the most any call can ask for,
    started only as calls ask for them; a call hands work to at most its own count less one. A pool is
    never shut down here (a call of another thread may be handing it work); a forked child, which has
    its parent's pool but none of its threads, makes its own.
    """
    global _POOL
    from concurrent.futures import ThreadPoolExecutor  # at interpreter shutdown: RuntimeError, see evaluate

    pid = os.getpid()
    with _LOCK:
        if _POOL is None or _POOL[0] != pid:
            workers = max(1, int(nb.config.NUMBA_NUM_THREADS) - 1)
            _POOL = (pid, ThreadPoolExecutor(workers, thread_name_prefix="pbrlab-rate"), workers)
        return _POOL[1], _POOL[2]


class _Pieces:
    """The pieces of one call, claimed one at a time by whichever thread is free (the caller's among them).

    A piece is a share of what is left unclaimed, 1 / (2 threads) of it, in whole chunks of W, within
    [PIECE_MIN, piece] (guided scheduling): large while much is left, small at the end.
    """

    def __init__(self, args: tuple, n: int, piece: int, threads: int) -> None:
        self.args, self.n, self.piece, self.share = args, n, piece, 2 * threads
        self.lock = threading.Lock()
        self.next = 0
        self.left = n  # entries not filled yet
        self.done = threading.Event()
        self.error: BaseException | None = None
        self.bad = 0  # entries outside the model domain, summed over the pieces

    def work(self) -> None:
        """Fill pieces until none is left unclaimed (a thread that starts late finds none and returns)."""
        while True:
            with self.lock:
                lo = self.next
                if lo >= self.n:
                    return
                size = -(-(self.n - lo) // self.share)
                size = -(-min(self.piece, max(PIECE_MIN, size)) // W) * W
                hi = min(self.n, lo + size)
                self.next = hi
            bad = 0
            try:
                bad = fill(*self.args, lo, hi)
            except BaseException as e:  # handed to the caller; the count below still ends the wait
                self.error = e
            with self.lock:
                self.bad += bad
                self.left -= hi - lo
                if self.left == 0:
                    self.done.set()


def evaluate(what: int, X: ArrayLike, q0: ArrayLike, P: np.ndarray) -> np.ndarray:
    """``what`` (``MU``, ``RATE``, ``JO2`` or ``GBAR``) of the packed model P over broadcast(X, q0).

    Parameters
    ----------
    what : int
        Which quantity, a dimensionless code of :mod:`pbrlab.models.kernels`: ``MU`` (mu [h^-1]), ``RATE``
        (r_X [kg m^-3 h^-1]), ``JO2`` (<J_O2> [mol kg^-1 s^-1]) or ``GBAR`` (G_bar [µmol m^-2 s^-1]).
    X, q0 : array_like of float
        Biomass [kg m^-3] and incident light [µmol m^-2 s^-1], each inside the model domain
        (:func:`~pbrlab.models.domain.as_state`: 0 <= X <= X_MAX, 0 <= q0 <= Q0_MAX). The compiled loop checks
        each chunk as it evaluates it (no separate pass: as_state's min and max of each array cost 0.7 ms of a
        10 ms call of 10^6 entries); where an entry lies outside, :func:`~pbrlab.models.domain.as_state` then
        raises its ValueError, naming the first such entry.
    P : ndarray
        Packed model (:func:`~pbrlab.models.kernels.pack`; each entry in the unit given there), shape (NPACK,).

    Returns
    -------
    ndarray
        Shape ``broadcast(X, q0)`` (a numpy scalar for scalar inputs); the bits of
        :func:`~pbrlab.models.kernels.mu` (times X, or of ``mean_oxygen_rate``, ``mean_light``) at each entry.
    """
    X, q0 = np.asarray(X, dtype=float), np.asarray(q0, dtype=float)  # as as_state converts them
    shape = np.broadcast_shapes(X.shape, q0.shape)
    n = math.prod(shape)
    Xf = np.ascontiguousarray(np.broadcast_to(X, shape), dtype=np.float64).reshape(-1)
    qf = np.ascontiguousarray(np.broadcast_to(q0, shape), dtype=np.float64).reshape(-1)
    Pc = np.ascontiguousarray(P, dtype=np.float64)
    out = np.empty(n)
    threads = int(nb.get_num_threads()) if n >= PAR_MIN else 1
    if threads == 1:
        bad = fill(what, Xf, qf, Pc, out, 0, n)
    else:
        piece = -(-min(PIECE, -(-n // threads)) // W) * W  # whole chunks of W, at least one piece a thread
        job = _Pieces((what, Xf, qf, Pc, out), n, piece, threads)
        try:
            pool, workers = _executor()
            for _ in range(min(threads - 1, workers)):
                pool.submit(job.work)
        except RuntimeError:  # interpreter shutdown (an atexit handler) or a pool that takes no work
            pass  # the calling thread claims whatever pieces no helper was handed
        job.work()  # the calling thread works too: a helper the machine does not run at once costs nothing
        job.done.wait()  # the pieces still in the helpers' hands
        if job.error is not None:
            raise job.error
        bad = job.bad
    if bad or n == 0:  # an empty broadcast checks nothing in the loop: its inputs are checked here
        as_state(X, q0)  # raises, naming the first entry outside the domain
        if bad:  # not reached: as_state tests the rule of kernels.in_domain, with numpy
            raise ValueError(f"{bad} entries of (X, q0) lie outside the model domain")
    return out.reshape(shape)[()] if shape == () else out.reshape(shape)


__all__ = ["PAR_MIN", "PIECE", "PIECE_MIN", "evaluate", "fill", "finish"]
