"""Growth-rate evaluations per second: the public closed form against a lean 64-point Gauss-Legendre.

Run:  python benchmarks/bench_rate.py [--pairs N] [--repeat R] [--quad-pairs K] [--chunk C] [--json]

All methods are timed in one run, alternating (R rounds; the best round of each is kept),
on the same N random pairs (default 10^6), X in [0.01, 5] kg m^-3, q0 in [50, 1500]
µmol m^-2 s^-1. The headline ratio is the public ``TakacheModel().growth_rate(X, q0)``
(closed form, argument checks included) against :func:`gl64_growth_rate`, the lean
baseline: the two-flux G(z) of eq. (5) and the local rate J_O2 of eq. (4) at the 64
Gauss-Legendre nodes, for chunks of pairs at once, averaged over the depth (eq. 3) as one
matrix product with the weights, numpy only, no argument checks. Also timed: the public
``mean_oxygen_rate`` and ``mean_oxygen_rate_quadrature(..., "gauss", 64)``.

Accuracy: max relative error of each method against ``scipy.integrate.quad`` (epsrel 1e-13,
through ``mean_oxygen_rate_quadrature(..., "quad")``) on the first K pairs, and on 100 dense
cultures, X in [5, 50] kg m^-3, where the light is confined to a thin layer that fixed nodes
miss. The machine may be shared and noisy: compare the ratios of one run, not absolute rates.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from pbrlab import TakacheModel
from pbrlab.models import SECONDS_PER_HOUR, PlantParams
from pbrlab.models.domain import as_state
from pbrlab.models.kernels import W as W_LANES

Array = NDArray[np.float64]

X_RANGE = (0.01, 5.0)
"""Biomass of the random pairs [kg m^-3]."""
Q0_RANGE = (50.0, 1500.0)
"""Incident light of the random pairs [µmol m^-2 s^-1]."""
DENSE_RANGE = (5.0, 50.0)
"""Biomass of the dense-culture accuracy check [kg m^-3]."""
GL_CHUNK = 1024
"""Pairs per matrix product of the lean GL-64 (the fastest of 256..16384 measured here)."""
GOAL = 50.0
"""Speed of the public growth_rate over the lean GL-64 asked by issue 15."""
MIN_REPEAT = 3  # one round on a loaded machine once gave 0.0x: the headline is the best of at least three
ONE_Q0 = 700.0
"""The light of the second case, an X array at one q0 (a row of a setpoint map) [µmol m^-2 s^-1]."""
ONE_THREAD = "the same compiled work, one thread (fill)"
LEAN_ONE = "lean GL-64 (numpy, one thread)"
FLOOR_PAIRS = 1 << 18
"""Pairs of the floor's table (:func:`kernel_floor`)."""
"""The row of the public call's kernels on the calling thread alone: the thread scaling, side by side."""


def gl64_growth_rate(X: Array, q0: Array, p: PlantParams, chunk: int = GL_CHUNK) -> Array:
    """r_X [kg m^-3 h^-1] by 64-point Gauss-Legendre over the depth: the lean baseline.

    Per chunk of pairs: the optics Ea, Es (Table 1 fits at q0 clipped to the fit range),
    kappa, alpha and delta = X kappa; G at the nodes z_i as
    2 q0 [(1+alpha) e^{-delta z} - (1-alpha) e^{-2 delta L} / e^{-delta z}] / den (eq. 5; the
    second exponential is the first one's reciprocal times e^{-2 delta L}, one exp per node);
    J_O2 of eq. (4); then <J_O2> = J @ (w / 2) and r_X = <J_O2> X M_x / nu_O2-X x 3600.

    Parameters
    ----------
    X, q0 : ndarray
        1-D float arrays of equal length [kg m^-3], [µmol m^-2 s^-1], not checked.
        Valid while delta L < 700 (X below about 50 kg m^-3 with Table 1 optics), where
        e^{-delta z} stays a normal float.
    p : PlantParams
    chunk : int
        Pairs per matrix product.

    Returns
    -------
    ndarray
        r_X, shape of X.
    """
    nodes, weights = np.polynomial.legendre.leggauss(64)
    z = 0.5 * p.L * (nodes + 1.0)
    w = 0.5 * weights
    A0, B = p.rho_m * p.K * p.Phi, p.J_resp * p.K_R
    conv = p.M_x / p.nu_O2X * SECONDS_PER_HOUR
    out = np.empty(X.size)
    for i in range(0, X.size, chunk):
        x, q = X[i:i + chunk], q0[i:i + chunk]
        lq = np.log(np.clip(q, p.q0_fit_min, p.q0_fit_max))
        Ea = p.Ea_intercept + p.Ea_slope * lq
        Es = p.Es_intercept + p.Es_slope * lq
        kappa = np.sqrt(Ea * (Ea + 2.0 * p.b * Es))
        alpha = Ea / kappa
        d = x * kappa
        ap, am = 1.0 + alpha, 1.0 - alpha
        E2 = np.exp(-2.0 * p.L * d)
        f = 2.0 * q / (ap * ap - am * am * E2)
        G = np.exp(np.multiply.outer(-d, z))             # e^{-delta z}, (m, 64)
        back = np.reciprocal(G)
        back *= (f * am * E2)[:, None]                   # (1-alpha) f e^{-delta (2L - z)}
        G *= (f * ap)[:, None]
        G -= back                                        # G(z) of eq. (5)
        J = G + p.K
        np.divide(G, J, out=J)
        J *= (A0 * Ea)[:, None]                          # rho_m K Phi Ea G / (K + G)
        G += p.K_R
        np.divide(B, G, out=G)
        J -= G                                           # - J_resp K_R / (K_R + G): eq. (4)
        out[i:i + chunk] = (J @ w) * (conv * x)
    return out


def quad_growth_rate(m: TakacheModel, X: Array, q0: Array) -> Array:
    """r_X [kg m^-3 h^-1] from ``scipy.integrate.quad`` (epsrel 1e-13): the accuracy reference."""
    p = m.params
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        J = m.mean_oxygen_rate_quadrature(X, q0, "quad")
    return J * (p.M_x / p.nu_O2X * SECONDS_PER_HOUR) * X


def max_rel_err(r: Array, ref: Array) -> float:
    """max |r / ref - 1|."""
    return float(np.max(np.abs(r / ref - 1.0)))


def methods(m: TakacheModel, chunk: int) -> dict[str, Callable[[Array, Array], Array]]:
    """The timed methods, by name; each maps (X, q0) to r_X [kg m^-3 h^-1]."""
    p = m.params
    conv = p.M_x / p.nu_O2X * SECONDS_PER_HOUR

    def gl_public(X: Array, q0: Array) -> Array:
        out = np.empty(X.size)
        for i in range(0, X.size, 20_000):  # the public path holds 64 nodes per pair at once
            s = slice(i, i + 20_000)
            out[s] = m.mean_oxygen_rate_quadrature(X[s], q0[s], "gauss", 64) * (conv * X[s])
        return out

    return {"growth_rate (public, closed form)": m.growth_rate,
            ONE_THREAD: one_thread(m),
            "mean_oxygen_rate (public) x X": lambda X, q0: m.mean_oxygen_rate(X, q0) * (conv * X),
            "lean GL-64": lambda X, q0: gl64_growth_rate(X, q0, p, chunk),
            "GL-64 via mean_oxygen_rate_quadrature": gl_public}


def numba_threads() -> int:
    """The threads numba runs a parallel kernel on (the public growth_rate uses them from 8192 values)."""
    from pbrlab import jit

    return int(jit.get_num_threads())


def kernel_floor(X: Array, q0: Array, repeat: int, chunk: int) -> dict[str, float]:
    """CPU ns per evaluation of the compiled kernels behind ``growth_rate`` and of the lean GL-64, each on one thread
    (its own CPU time), alternating, best of ``repeat``, on the first :data:`FLOOR_PAIRS` pairs.

    The kernels: the domain check of each entry (0 <= X <= X_MAX, 0 <= q0 <= Q0_MAX, made by ``fill`` on each
    chunk, then r_X = mu X), the light constants of each entry (``put_rows_of``: a log, a square root
    and two divisions of q0, in SIMD lanes), the rate given them (``rates``: an exp, two logs, two square roots, three
    divisions, in SIMD lanes; the thin cultures, X kappa L <= kernels.THIN, scalar with the C library's functions),
    the same without thin
    cultures, and both together as one thread of the array call runs them (``fill``). The rate with its
    constants free is the floor of any array front end. The lean GL-64 runs on the calling thread too (numpy's
    exp and its product of 64 columns stay on one thread here: its process and thread CPU times agree), so the
    ratios of this table hardly depend on the load.
    """
    from pbrlab import jit

    jit.load()
    import numba

    from pbrlab.models import fill
    from pbrlab.models import kernels as K

    P = TakacheModel().packed
    W = K.W

    @numba.njit(cache=False, nogil=True, error_model="numpy")
    def constants(q0, P, C):  # pragma: no cover - compiled
        K.put_rows_of(C, q0[:W], P, W, False)  # as fill: the model's rows once, then each chunk's light rows
        for a in range(0, q0.size - W + 1, W):
            K.put_rows_of(C, q0[a:a + W], P, W, False, True)

    @numba.njit(cache=False, nogil=True, error_model="numpy")
    def check(X, q0, out):  # pragma: no cover - compiled
        bad = 0
        for a in range(0, X.size - W + 1, W):  # fill's pass after the rate of each chunk
            bad += fill.finish(X[a:a + W], q0[a:a + W], out[a:a + W], W, True)
        return bad

    @numba.njit(cache=False, nogil=True, error_model="numpy")
    def rate_only(X, q0, P, C, out):  # pragma: no cover - compiled
        Pw = np.broadcast_to(P, (W, P.size))
        S = np.empty((K.NSTAGE, W))
        K.put_rows_of(C, q0[:W], P, W, False)  # one chunk's constants, kept
        for a in range(0, X.size - W + 1, W):
            K.rates(X[a:a + W], C, W, out[a:a + W], Pw, False, S)

    n = min(X.size, FLOOR_PAIRS) // W * W
    C = np.empty((K.NLC, W))
    out = np.empty(n)
    thick = np.maximum(X[:n], 2.0 / (K.light_constants_ufunc(q0[:W], P)[1].min() * P[K.P_L]))
    calls = {"domain check and r_X = mu X (in the loop, chunk by chunk)": lambda: check(X[:n], q0[:n], out),
             "light constants (put_rows_of)": lambda: constants(q0[:n], P, C),
             "rate, constants given (rates)": lambda: rate_only(X[:n], q0[:n], P, C, out),
             "same, no thin culture": lambda: rate_only(thick, q0[:n], P, C, out),
             "both, as one thread of the array call (fill)": lambda: fill.fill(K.RATE, X[:n], q0[:n], P, out, 0, n),
             LEAN_ONE: lambda: gl64_growth_rate(X[:n], q0[:n], TakacheModel().params, chunk)}
    best = dict.fromkeys(calls, float("inf"))
    for fn in calls.values():
        fn()
    for _ in range(repeat):
        for name, fn in calls.items():
            c0 = time.thread_time()
            fn()
            best[name] = min(best[name], time.thread_time() - c0)
    return {name: v / n * 1e9 for name, v in best.items()}


AFTER_S = 0.05
"""Sleep after a call during which :func:`cpu_after` reads the process's CPU time [s]."""


def cpu_after(call: Callable[[], object], repeat: int) -> float:
    """Least CPU ms the process burns while it sleeps :data:`AFTER_S` right after ``call`` (spinning threads)."""
    least = float("inf")
    for _ in range(repeat):
        call()
        c0 = time.process_time()
        time.sleep(AFTER_S)
        least = min(least, (time.process_time() - c0) * 1e3)
    return least


SHARE_S = 0.5
"""Seconds of each measure of :func:`cpus_obtained`."""


def cpus_obtained(busy: int, X: Array, q0: Array) -> float:
    """CPUs the scheduler gives this process while ``busy`` threads run the compiled rate for :data:`SHARE_S` s.

    With the kernel's autogroup scheduling (Linux, ``/proc/sys/kernel/sched_autogroup_enabled``), the threads of
    a process share its group's fair share of a busy machine: a second thread then adds no CPU, whatever the code.
    """
    import threading

    from pbrlab.models import fill
    from pbrlab.models import kernels as K

    P = TakacheModel().packed
    outs = [np.empty(X.size) for _ in range(busy)]

    def spin(i: int) -> None:
        end = time.perf_counter() + SHARE_S
        while time.perf_counter() < end:
            fill.fill(K.RATE, X, q0, P, outs[i], 0, X.size)

    threads = [threading.Thread(target=spin, args=(i,)) for i in range(busy)]
    t0, c0 = time.perf_counter(), time.process_time()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return (time.process_time() - c0) / (time.perf_counter() - t0)


def autogroup() -> str:
    """The kernel's autogroup setting, as the file says it ("1", "0"), or "unknown"."""
    try:
        with open("/proc/sys/kernel/sched_autogroup_enabled") as f:
            return f.read().strip()
    except OSError:
        return "unknown"


def one_thread(m: TakacheModel) -> Callable[[Array, Array], Array]:
    """The public call's compiled work on the calling thread alone (what the threads share): r_X of (X, q0)."""
    from pbrlab.models import fill
    from pbrlab.models import kernels as K

    def run(X: Array, q0: Array) -> Array:
        out = np.empty(X.size)
        fill.fill(K.RATE, X, q0, m.packed, out, 0, X.size)
        return out

    return run


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=float, default=1e6, help="random (X, q0) pairs (default 10^6)")
    ap.add_argument("--repeat", type=int, default=MIN_REPEAT,
                    help=f"alternating rounds, best kept (default and least {MIN_REPEAT})")
    ap.add_argument("--quad-pairs", type=int, default=300, help="pairs checked against quad (default 300)")
    ap.add_argument("--dense-pairs", type=int, default=100, help="dense cultures checked against quad (default 100)")
    ap.add_argument("--chunk", type=int, default=GL_CHUNK, help=f"pairs per GL-64 product (default {GL_CHUNK})")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON too")
    a = ap.parse_args(argv)
    a.pairs = int(a.pairs)
    if min(a.pairs, a.repeat, a.quad_pairs, a.dense_pairs, a.chunk) < 1 or a.quad_pairs > a.pairs:
        ap.error("sizes must be >= 1, and --quad-pairs at most --pairs")
    if a.repeat < MIN_REPEAT:
        ap.error(f"--repeat must be >= {MIN_REPEAT} (the headline is the best of at least {MIN_REPEAT} rounds)")
    return a


def main(argv: Sequence[str] | None = None) -> dict:
    """Run the benchmark, print the table and return the figures.

    Returns
    -------
    dict
        ``rows``: per method its name, ``evals_per_s``, ``err`` (vs quad, X in [0.01, 5]),
        ``err_dense`` (X in [5, 50]) and ``vs_gl`` (speed over the lean GL-64); ``quad_evals_per_s``;
        ``headline``: growth_rate's speed over the lean GL-64; ``goal_met``: headline >= :data:`GOAL`;
        ``pairs``, ``quad_pairs``.
    """
    a = parse(argv)
    m = TakacheModel()
    rng = np.random.default_rng(0)
    pairs = rng.uniform((X_RANGE[0], Q0_RANGE[0]), (X_RANGE[1], Q0_RANGE[1]), (a.pairs, 2))
    X, q0 = pairs[:, 0].copy(), pairs[:, 1].copy()  # row by row: the first K pairs do not depend on N
    fns = methods(m, a.chunk)
    best = dict.fromkeys(fns, float("inf"))
    cpu = dict.fromkeys(fns, float("inf"))
    out: dict[str, Array] = {}
    q_one = np.full(a.pairs, ONE_Q0)
    second = {"growth_rate(X, one q0)": lambda: m.growth_rate(X, ONE_Q0),
              "lean GL-64 (X, one q0)": lambda: gl64_growth_rate(X, q_one, m.params, a.chunk)}
    best2 = dict.fromkeys(second, float("inf"))
    w = min(a.pairs, 20_000)  # warm-up (first-call costs: a compile cache load, the threads' start), untimed
    for fn in fns.values():
        fn(X[:w], q0[:w])
    for fn2 in second.values():
        fn2()
    load0 = os.getloadavg()[0]
    for _ in range(a.repeat):
        for name, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            out[name] = fn(X, q0)
            best[name] = min(best[name], time.perf_counter() - t0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
        for name, fn2 in second.items():
            t0 = time.perf_counter()
            fn2()
            best2[name] = min(best2[name], time.perf_counter() - t0)
    load1 = os.getloadavg()[0]
    front = sep = float("inf")
    for _ in range(a.repeat):  # what the public call does besides the compiled loop: conversion, broadcast, allocation
        t0 = time.perf_counter()
        Xc, qc = np.asarray(X, dtype=float), np.asarray(q0, dtype=float)
        shape = np.broadcast_shapes(Xc.shape, qc.shape)
        np.ascontiguousarray(np.broadcast_to(Xc, shape)), np.ascontiguousarray(np.broadcast_to(qc, shape))
        np.empty(shape)
        front = min(front, time.perf_counter() - t0)
        t0 = time.perf_counter()
        as_state(X, q0)  # the domain check as a separate numpy pass, as the call made it before
        sep = min(sep, time.perf_counter() - t0)
    k = a.quad_pairs
    t0 = time.perf_counter()
    ref = quad_growth_rate(m, X[:k], q0[:k])
    t_quad = time.perf_counter() - t0
    Xd, qd = rng.uniform(*DENSE_RANGE, a.dense_pairs), rng.uniform(*Q0_RANGE, a.dense_pairs)
    ref_d = quad_growth_rate(m, Xd, qd)
    gl_rate = a.pairs / best["lean GL-64"]
    rows = [{"method": name, "evals_per_s": a.pairs / best[name], "err": max_rel_err(out[name][:k], ref),
             "err_dense": max_rel_err(fn(Xd, qd), ref_d), "vs_gl": a.pairs / best[name] / gl_rate,
             "cpu_ns_per_eval": cpu[name] / a.pairs * 1e9, "cpu_vs_gl": cpu["lean GL-64"] / cpu[name]}
            for name, fn in fns.items()]
    fig = {"pairs": a.pairs, "quad_pairs": k, "rows": rows, "quad_evals_per_s": k / t_quad,
           "headline": rows[0]["vs_gl"], "goal_met": bool(rows[0]["vs_gl"] >= GOAL),
           "front_end_s": front, "separate_check_s": sep, "public_s": best[rows[0]["method"]],
           "threads": numba_threads(), "loadavg": (load0, load1),
           "one_q0_vs_gl": best2["lean GL-64 (X, one q0)"] / best2["growth_rate(X, one q0)"],
           "thread_speedup": best[ONE_THREAD] / best[rows[0]["method"]]}

    print(f"{a.pairs:,} (X, q0) pairs, X in {X_RANGE} kg m^-3, q0 in {Q0_RANGE} µmol m^-2 s^-1; best of "
          f"{a.repeat} alternating rounds; error vs quad (epsrel 1e-13) on {k} pairs and on {a.dense_pairs} "
          f"dense cultures, X in {DENSE_RANGE}")
    print(f"load average (1 min) {load0:.2f} before the rounds, {load1:.2f} after; {os.cpu_count()} CPUs, numba "
          f"threads {fig['threads']} (the machine may be shared: a load above the CPUs leaves the threads less)")
    print("| method | evaluations/s | max rel err vs quad | same, X in [5, 50] | speed vs lean GL-64 "
          "| CPU ns per evaluation (all threads) | CPU time vs lean GL-64 |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['method']} | {r['evals_per_s']:.3g} | {r['err']:.1e} | {r['err_dense']:.1e} | {r['vs_gl']:.3g}x "
              f"| {r['cpu_ns_per_eval']:.3g} | {r['cpu_vs_gl']:.3g}x |")
    print(f"| scipy quad (reference) | {k / t_quad:.3g} | — | — | {k / t_quad / gl_rate:.1e}x | — | — |")
    print(f"the public call's front end (conversion, broadcasting, the output's allocation): {front * 1e3:.2f} ms "
          f"of its {fig['public_s'] * 1e3:.1f} ms; the rest is the compiled loop, whose domain check is in the floor "
          f"below (the same check as a separate numpy pass, as_state: {sep * 1e3:.2f} ms)")
    print(f"headline: public growth_rate = {fig['headline']:.1f}x the lean GL-64, best of {a.repeat} rounds "
          f"(goal >= {GOAL:g}x, issue 15: {'met' if fig['goal_met'] else 'MISSED'})")
    print(f"second case (not the headline), an X array at one q0 = {ONE_Q0:g} µmol m^-2 s^-1 (a setpoint map's row; "
          f"its light's constants made once per piece of work and reused by each chunk of {W_LANES} after): "
          f"growth_rate(X, {ONE_Q0:g}) = "
          f"{fig['one_q0_vs_gl']:.1f}x the lean GL-64 on the same pairs, best of {a.repeat} rounds")
    one = next(r for r in rows if r["method"] == ONE_THREAD)
    fig["cpu_after_ms"] = cpu_after(lambda: m.growth_rate(X, q0), a.repeat)
    print(f"thread scaling, side by side: the public call on {fig['threads']} threads is {fig['thread_speedup']:.2f}x "
          f"(wall) its compiled work on one thread (ideal {fig['threads']} on an idle machine); CPU ns per evaluation "
          f"{rows[0]['cpu_ns_per_eval']:.1f} (all threads) against {one['cpu_ns_per_eval']:.1f} (one); CPU the "
          f"process burns while it sleeps {AFTER_S * 1e3:.0f} ms right after a public call (threads spinning): "
          f"{fig['cpu_after_ms']:.1f} ms")
    floor = kernel_floor(X, q0, a.repeat, a.chunk)
    fig["kernel_cpu_ns"] = floor
    gl_ns = floor[LEAN_ONE]
    both = floor["both, as one thread of the array call (fill)"]
    fig["ceiling_one"] = gl_ns / both
    fig["ceiling_idle"] = fig["threads"] * fig["ceiling_one"]
    print(f"the floor, CPU ns per evaluation on one thread (its own CPU time), alternating, best of {a.repeat}, "
          f"{min(a.pairs, FLOOR_PAIRS):,} pairs: " + "; ".join(f"{k} {v:.1f}" for k, v in floor.items()))
    print(f"ceiling of the headline with these kernels: {fig['ceiling_one']:.1f}x on one thread, "
          f"{fig['ceiling_idle']:.1f}x on {fig['threads']} threads of an idle machine (perfect scaling); "
          f"{gl_ns / (both - floor['light constants (put_rows_of)']):.0f}x a thread were the light constants free "
          f"(fill less put_rows_of); "
          f"goal {GOAL:g}x")
    k = min(a.pairs, 1 << 16)
    share = {b: cpus_obtained(b, X[:k], q0[:k]) for b in (1, fig["threads"])}
    fig["cpus_obtained"] = share
    print(f"CPUs the scheduler gives this process with 1 busy thread: {share[1]:.2f}; with {fig['threads']}: "
          f"{share[fig['threads']]:.2f} (one after the other, {SHARE_S:g} s each; "
          f"sched_autogroup_enabled = {autogroup()}: a process's threads share one group's fair share, so on a "
          f"busy machine a second thread adds no CPU; idle, {fig['threads']} threads get {fig['threads']} CPUs)")
    if not fig["goal_met"]:
        print(f"why missed: one thread of these kernels is {fig['ceiling_one']:.1f}x the lean GL-64, so {GOAL:g}x "
              "needs "
              f"{GOAL / fig['ceiling_one']:.2f} threads' worth of CPU at perfect scaling; this run's call got "
              f"{fig['thread_speedup']:.2f}x of one thread with the load at {load0:.1f}-{load1:.1f} on "
              f"{os.cpu_count()} CPUs")
    if a.json:
        print(json.dumps(fig))
    return fig


if __name__ == "__main__":
    main()
