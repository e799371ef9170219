"""The array front end (pbrlab.models.fill): every entry gets the bits of the scalar kernels, whatever the threads.

Reference: the guvectorized scalar kernels of pbrlab.models.kernels (``mu_ufunc``, ``mean_oxygen_rate``,
``mean_light``), one entry at a time: the array path must give their bits at every entry, with its lights'
constants made by ``put_rows_of`` (one model, in lanes) or reused from the chunk before, on one thread or
several, in pieces of any size.
"""

import multiprocessing
import os
import subprocess
import sys

import numpy as np
import pytest

from pbrlab import jit
from pbrlab.models import PlantParams, SimplifiedParams, TakacheModel, fill, kernels
from pbrlab.models.domain import as_state

MODELS = [PlantParams(), PlantParams(b=0.3, L=0.1), PlantParams(q0_fit_min=50.0, q0_fit_max=2000.0, J_resp=1e-3),
          SimplifiedParams(),
          PlantParams(q0_fit_min=5e-324, Es_slope=0.5)]  # a subnormal clipped light: put_rows_of's redo with log


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _want(what: int, X: np.ndarray, q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The scalar kernels at each entry of broadcast(X, q)."""
    X, q = np.broadcast_arrays(np.asarray(X, float), np.asarray(q, float))
    if what == kernels.MU:
        return kernels.mu_ufunc(X, q, P)
    if what == kernels.RATE:
        return kernels.mu_ufunc(X, q, P) * X
    if what == kernels.GBAR:
        return np.array([kernels.mean_light(x, y, P) for x, y in zip(X.ravel(), q.ravel())]).reshape(X.shape)
    Ea, kappa, alpha = kernels.light_constants_ufunc(q, P)
    flat = zip(X.ravel(), q.ravel(), Ea.ravel(), kappa.ravel(), alpha.ravel())
    return np.array([kernels.mean_oxygen_rate(x, y, a, b, c, P) for x, y, a, b, c in flat]).reshape(X.shape)


@pytest.mark.parametrize("p", MODELS, ids=range(len(MODELS)))
def test_put_rows_of_gives_the_columns_of_put_rows(p):
    P = kernels.pack(p)
    q = np.concatenate([[0.0, -0.0, 1e-310, 1e-3, 50.0, 2000.0, 1e6], np.geomspace(1.0, 3000.0, 57)])
    other = q[::-1].copy()  # the lights of an earlier chunk
    for jo2 in (False, True):
        for n in (1, 17, kernels.W):
            one, many = np.zeros((kernels.NLC, kernels.W)), np.zeros((kernels.NLC, kernels.W))
            kernels.put_rows_of(one, q[:n], P, n, jo2)
            kernels.put_rows(many, q[:n], np.tile(P, (n, 1)), n, jo2)
            np.testing.assert_array_equal(_bits(one), _bits(many))
            # light_only: the model's rows kept from an earlier call, the light's rows written anew
            again = np.zeros((kernels.NLC, kernels.W))
            kernels.put_rows_of(again, other[:n], P, n, jo2)
            kernels.put_rows_of(again, q[:n], P, n, jo2, True)
            np.testing.assert_array_equal(_bits(again), _bits(many))


@pytest.mark.parametrize("what", [kernels.MU, kernels.RATE, kernels.JO2])
def test_many_pieces_on_threads_give_the_bits_of_the_scalar_kernel(what, monkeypatch):
    rng = np.random.default_rng(11)
    monkeypatch.setattr(fill, "PIECE", 5 * kernels.W)
    n = fill.PAR_MIN + 3 * kernels.W + 5  # 27 pieces, the last one ragged
    X, q = 10.0 ** rng.uniform(-4, 2, n), 10.0 ** rng.uniform(-1, 4, n)
    P = kernels.pack(PlantParams())
    want = _want(what, X, q, P)
    np.testing.assert_array_equal(_bits(fill.evaluate(what, X, q, P)), _bits(want))
    old = jit.get_num_threads()
    jit.set_num_threads(1)
    try:
        np.testing.assert_array_equal(_bits(fill.evaluate(what, X, q, P)), _bits(want))
    finally:
        jit.set_num_threads(old)


@pytest.mark.parametrize("p", MODELS, ids=range(len(MODELS)))
def test_repeated_lights_reuse_their_columns_with_the_same_bits(p):
    P = kernels.pack(p)
    rng = np.random.default_rng(5)
    X = 10.0 ** rng.uniform(-4, 2, 5 * kernels.W + 9)
    q = np.repeat(rng.uniform(0.0, 2000.0, 3), X.size // 3 + 1)[:X.size]  # runs of one light across chunks
    q[2 * kernels.W + 7] = 333.0  # one lane of a chunk differs from the chunk before
    q[3 * kernels.W:3 * kernels.W + 5] = -0.0  # the same value as 0.0, not the same bits
    q[4 * kernels.W:4 * kernels.W + 5] = 0.0
    cases = [(X, q), (X, 600.0), (X, 0.0), (X[:, None], np.array([0.0, 450.0, 1200.0])), (0.7, q)]
    for what in (kernels.MU, kernels.RATE, kernels.JO2, kernels.GBAR):
        if p.__class__ is SimplifiedParams and what == kernels.JO2:
            continue
        for Xc, qc in cases:
            np.testing.assert_array_equal(_bits(fill.evaluate(what, Xc, qc, P)), _bits(_want(what, Xc, qc, P)))


def test_a_large_broadcast_on_threads_reuses_the_columns_bit_for_bit():
    P = kernels.pack(PlantParams())
    X = np.geomspace(1e-3, 30.0, fill.PAR_MIN + 1000)
    got = TakacheModel().growth_rate(X, 700.0)
    np.testing.assert_array_equal(_bits(got), _bits(_want(kernels.RATE, X, np.full(X.size, 700.0), P)))


def _child(n: int) -> bool:
    X = np.linspace(0.01, 5.0, n)
    P = kernels.pack(PlantParams())
    return bool(np.array_equal(fill.evaluate(kernels.MU, X, 500.0, P), kernels.mu_ufunc(X, 500.0, P)))


def test_a_forked_child_makes_its_own_threads():
    n = 4 * fill.PAR_MIN
    assert _child(n)  # the parent's pool exists before the fork
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        assert pool.apply_async(_child, (n,)).get(timeout=120)


_SETUP = """
import sys, threading
import numpy as np
from pbrlab import jit
from pbrlab.models import PlantParams, fill, kernels
assert jit.config.NUMBA_NUM_THREADS == 3, jit.config.NUMBA_NUM_THREADS
P = kernels.pack(PlantParams())
X = np.geomspace(1e-3, 30.0, 4 * fill.PAR_MIN)
want = kernels.mu_ufunc(X, 600.0, P).view(np.int64)  # the scalar kernel at each entry

def check(k):
    got = fill.evaluate(kernels.MU, X, 600.0, P)
    return "ok" if np.array_equal(got.view(np.int64), want) else f"bits differ on {k} threads"
"""

_RACE = _SETUP + """
said = {}

def calls(k):
    jit.set_num_threads(k)  # numba's count is one of this Python thread
    for _ in range(30):
        try:
            said[k] = check(jit.get_num_threads())
        except Exception as e:
            said[k] = repr(e)
        if said[k] != "ok":
            return

threads = [threading.Thread(target=calls, args=(k,), daemon=True) for k in (2, 3)]
for t in threads:
    t.start()
for t in threads:
    t.join(timeout=60)
print("hung" if any(t.is_alive() for t in threads) else sorted(said.items()))
"""

_AT_EXIT = _SETUP + """
import atexit
if sys.argv[1] == "pool":
    print(check(3))  # the helper threads exist before the interpreter shuts down
else:
    fill.evaluate(kernels.MU, X[:10], 600.0, P)  # numba loaded, the helpers never asked for

def at_exit():
    try:
        print("at exit", check(3))
    except Exception as e:
        print("at exit", repr(e))

atexit.register(at_exit)
"""


def _run(code: str, *args: str) -> str:
    """The output of ``code`` in a fresh interpreter with 3 numba threads (bounded: 180 s)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="3")
    done = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True,
                          timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


def test_threads_with_different_numba_thread_counts_share_the_helpers():
    # each count once shut the other's pool down: "cannot schedule new futures after shutdown"
    assert _run(_RACE) == "[(2, 'ok'), (3, 'ok')]"


@pytest.mark.parametrize("before", ["pool", "no-pool"])
def test_a_call_at_interpreter_shutdown_fills_on_the_calling_thread(before):
    # the pool takes no work once the interpreter shuts down (or cannot be made: concurrent.futures
    # registers its own exit hook on import); the call used to raise RuntimeError
    want = "ok\nat exit ok" if before == "pool" else "at exit ok"
    assert _run(_AT_EXIT, before) == want


def _message(X, q):
    with pytest.raises(ValueError) as e:
        as_state(X, q)
    return str(e.value)


@pytest.mark.parametrize("at", [0, 70, fill.PAR_MIN + 2 * kernels.W + 3])  # first chunk, a later one, the ragged tail
@pytest.mark.parametrize("bad", [-1e-300, np.nan, np.inf, 2e4, 2e6])
def test_an_entry_outside_the_domain_raises_as_state_s_error_wherever_it_lies(at, bad, monkeypatch):
    monkeypatch.setattr(fill, "PIECE", 5 * kernels.W)  # the tail is a helper thread's piece
    n = fill.PAR_MIN + 2 * kernels.W + 5
    P = kernels.pack(PlantParams())
    for which in (0, 1):
        if which == 1 and bad == 2e4:
            continue  # 2e4 lies inside the domain of q0
        X, q = np.linspace(0.01, 5.0, n), np.linspace(50.0, 1500.0, n)
        (X, q)[which][at] = bad
        for what in (kernels.MU, kernels.RATE, kernels.JO2, kernels.GBAR):
            with pytest.raises(ValueError) as e:
                fill.evaluate(what, X, q, P)
            assert str(e.value) == _message(X, q)
        with pytest.raises(ValueError, match="must lie in"):
            TakacheModel().growth_rate(X[:at + 1], q[:at + 1])  # one thread


def test_an_empty_broadcast_still_checks_its_inputs():
    P = kernels.pack(PlantParams())
    assert fill.evaluate(kernels.RATE, np.ones(0), 500.0, P).shape == (0,)
    with pytest.raises(ValueError) as e:
        fill.evaluate(kernels.RATE, np.ones(0), -1.0, P)
    assert str(e.value) == _message(np.ones(0), -1.0)
