"""Throughput of the batch engine against per-run baselines, measured side by side.

Run:  python benchmarks/bench_batch.py [--runs 10000] [--subset-lean 10] [--subset 4] [--subset-single 20]
                                       [--no-slow] [--memory] [--million]

Workload (issue 4): runs of ``light-step`` (50 h, Ts = 0.1 h: 500 intervals, 501 samples),
alternately model-free and model-based, built with the defaults of :data:`pbrlab.registry.KINDS`
(the engine gets the same :data:`pbrlab.registry.TUNINGS` defaults as explicit columns), 1 %
measurement noise; run i has seed i, so that ``eps = default_rng(i).standard_normal(501)`` and
y_k = X_k (1 + 0.01 eps_k), exactly as :func:`pbrlab.simulate.simulate` draws it. Plant
``TakacheModel()``, 0 <= D <= 0.5.

Methods, all timed in this one process on the same runs:

* the engine, ``pbrlab.batch.simulate_batch`` on all ``--runs`` runs, with trajectories
  (``record=True``) and metrics only (the headline, timed alternately with the lean loop, best
  of ``--repeat`` each); numba is compiled (warmed up) first and the compile time is reported
  on its own;
* **lean** (the reference of the speed-up and deviation columns): a Python loop over the
  sample intervals, the same controllers fed one :class:`~pbrlab.Sample` per sampling instant
  through their public ``step()``, D held (ZOH), and dX/dt = r_X(X, q0) - D X integrated over
  each interval by ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8, atol 1e-12) on
  :func:`lean_rate`, the closed form of :mod:`pbrlab.models.takache` transcribed for one float
  with :mod:`math` (no numpy, no argument checks);
* (i) the single-run simulator ``pbrlab.simulate.simulate`` called in a loop;
* (ii) the lean loop with the public ``TakacheModel().growth_rate(x, q0)`` as the rate (each
  call pays the public API's argument checks and array handling);
* (iii) the same loop with the plant a continuous-time python-control ``nlsys`` and one
  ``control.input_output_response`` call per sample interval (see :func:`python_control_loop`).

The baselines run on the first runs of the set (``--subset-lean``, ``--subset``,
``--subset-single``) and are scaled per run. Accuracy: max |X - X_lean| / X_lean over all
samples of the runs both simulated, the same seeds for every method. ``--memory`` and
``--million`` run the engine in a fresh subprocess (no trajectories, chunks of ``--chunk`` runs)
and report its peak RSS (see ``procstats.peak_rss_mib``), and the peak after import and compilation
alone. The last line splits the engine's metrics-only call (:func:`breakdown`): the compiled loop, of which
the plant step alone (:func:`plant_only`, the engine's applied D replayed), the laws' steps alone
(:func:`laws_only`, the engine's y and D replayed) and the rest (figures and bookkeeping), the noise draws,
and the Python around them; the floor line (:func:`floor`) gives the same parts in ns of wall time per
run-sample, beside what the 3000x goal allows per run-sample at the lean loop's measured speed. The
machine may be shared and noisy: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from pbrlab import Bounds, Sample, TakacheModel, get_scenario, simulate
from pbrlab.models import SECONDS_PER_HOUR, PlantParams
from pbrlab.registry import TUNINGS, get_kind

if str(Path(__file__).resolve().parent) not in sys.path:  # also when loaded by path (the smoke test)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from procstats import best_of, peak_rss_mib  # noqa: E402  (next to this script)

SCENARIO = "light-step"
TS = 0.1
NOISE = 0.01
KINDS = tuple(get_kind(k).name for k in ("model-free", "model-based"))
"""Controller kinds of the workload, alternating (names checked against :data:`pbrlab.registry.KINDS`)."""
RTOL, ATOL = 1e-8, 1e-12
GOAL_SPEEDUP, GOAL_WALL_10K, GOAL_MEMORY_MIB = 3000.0, 0.35, 1024.0
"""Issue 15 goals: engine runs/s over the lean loop's; wall time [s] of 10^4 runs; peak RSS [MiB] of 10^6 runs."""

Array = NDArray[np.float64]


def make_controller(kind: str):
    """The default controller of a kind, from :data:`pbrlab.registry.KINDS`, sampled at TS."""
    return get_kind(kind).make(Ts=TS)


def run_set(n_runs: int, start: int = 0, noise: float = NOISE) -> dict[str, np.ndarray]:
    """The engine's run table of runs start..start+n_runs-1: run i is KINDS[i % 2] with seed i.

    Every tuning column holds its :data:`pbrlab.registry.TUNINGS` default, the values
    :func:`make_controller` builds the baselines' controllers with.
    """
    seed = np.arange(start, start + n_runs)
    return {"controller": np.where(seed % 2 == 0, KINDS[0], KINDS[1]), "seed": seed,
            "noise": np.full(n_runs, float(noise)), **{k: np.full(n_runs, t.default) for k, t in TUNINGS.items()}}


# -- the lean scalar rate ----------------------------------------------------------------------------------------
def lean_rate(p: PlantParams) -> Callable[[float, float], float]:
    """r_X(x, q0) [kg m^-3 h^-1] for one float each: :mod:`pbrlab.models.takache`'s closed form with ``math``.

    The same formulas as ``mean_oxygen_rate_kernel`` (see that module's docstring): I(c) = <1/(c + G)>
    from the shared light quantities, the thin-culture form for delta L <= 1, then
    <J_O2> = rho_m Phi Ea K (1 - K I(K)) - J_resp K_R I(K_R) and r_X = <J_O2> x M_x / nu_O2-X x 3600.
    Arguments are not checked (x, q0 >= 0 assumed).
    """
    L, b2, K, KR = p.L, 2.0 * p.b, p.K, p.K_R
    qmin, qmax = p.q0_fit_min, p.q0_fit_max
    eai, eas, esi, ess = p.Ea_intercept, p.Ea_slope, p.Es_intercept, p.Es_slope
    c1, c2 = p.rho_m * p.Phi * K, p.J_resp * KR
    conv = p.M_x / p.nu_O2X * SECONDS_PER_HOUR
    log, log1p, sqrt, exp, expm1 = math.log, math.log1p, math.sqrt, math.exp, math.expm1

    def mean_inverse(c: float, dL: float, E: float, s4ab: float, a2: float, a2E: float, G_L: float) -> float:
        s = sqrt(c * c + s4ab)
        m = c + s
        sR = s * (a2E + m) / ((G_L + c) * (a2 + m))
        if dL > 1.0:
            return (log((1.0 - E) * sR + E) + dL) / (dL * s)
        x = (1.0 - E) * sR / E
        logrel = log1p(x) / x if x != 0.0 else 1.0
        exprel = expm1(-dL) / -dL if dL != 0.0 else 1.0
        return logrel * exprel * (sR / s) / E

    def rate(x: float, q0: float) -> float:
        lq = log(min(max(q0, qmin), qmax))
        Ea = eai + eas * lq
        tot = Ea + b2 * (esi + ess * lq)
        kappa = sqrt(Ea * tot)
        alpha = Ea / kappa
        dL = x * kappa * L
        E = exp(-dL)
        E2 = E * E
        ap, am = 1.0 + alpha, 1.0 - alpha
        f = 2.0 * q0 / (ap * ap - am * am * E2)
        a2 = 2.0 * f * ap
        a2E, G_L, s4ab = a2 * E, 2.0 * alpha * f * E, a2 * a2 * (am / ap) * E2
        J = (c1 * Ea * (1.0 - K * mean_inverse(K, dL, E, s4ab, a2, a2E, G_L))
             - c2 * mean_inverse(KR, dL, E, s4ab, a2, a2E, G_L))
        return J * conv * x

    return rate


# -- baselines ---------------------------------------------------------------------------------------------------
def user_loop(kind: str, seed: int, noise: float,
              advance: Callable[[float, float, float, float, float], float]) -> Array:
    """One closed loop as a user writes it; ``advance(x, D, q0, t0, t1)`` integrates one interval.

    The light of ``light-step`` is constant on each sample interval (its step falls on a
    sampling instant), so the plant gets the interval's value q0(t_k + Ts/2) as a constant input.
    The scenario's signals and the noise are drawn up front, as floats.
    """
    sc = get_scenario(SCENARIO)
    n = round(sc.duration / TS)
    t_arr = TS * np.arange(n + 1)
    t, q0, q_mid = t_arr.tolist(), sc.light(t_arr).tolist(), sc.light(t_arr + TS / 2).tolist()
    y_ref, y_ref_dot = sc.reference(t_arr).tolist(), sc.reference.derivative(t_arr).tolist()
    gain = (1.0 + noise * np.random.default_rng(seed).standard_normal(n + 1)).tolist()
    bounds = Bounds()
    ctrl = make_controller(kind)
    ctrl.reset()
    X = [0.0] * (n + 1)
    x, applied = float(sc.X0), None
    for k in range(n + 1):
        X[k] = x
        u = ctrl.step(Sample(t[k], x * gain[k], y_ref[k], y_ref_dot[k], q0[k], applied))
        applied = bounds.clip(float(u), bounds.D_min)
        if k < n:
            x = advance(x, applied, q_mid[k], t[k], t[k + 1])
    return np.array(X)


def lean_loop(kind: str, seed: int, noise: float = NOISE) -> Array:
    """The lean baseline: ``solve_ivp`` (RK45, rtol 1e-8, atol 1e-12) per interval on :func:`lean_rate`."""
    rate = lean_rate(PlantParams())

    def advance(x: float, D: float, q: float, t0: float, t1: float) -> float:
        def rhs(t: float, y: Array) -> list[float]:
            v = float(y[0])
            return [rate(v, q) - D * v]

        return float(solve_ivp(rhs, (t0, t1), [x], method="RK45", rtol=RTOL, atol=ATOL).y[0, -1])

    return user_loop(kind, seed, noise, advance)


def solve_ivp_loop(kind: str, seed: int, noise: float = NOISE) -> Array:
    """Baseline (ii): the lean loop with the public ``TakacheModel().growth_rate`` as the rate."""
    plant = TakacheModel()

    def advance(x: float, D: float, q: float, t0: float, t1: float) -> float:
        sol = solve_ivp(lambda t, X: plant.growth_rate(X, q) - D * X, (t0, t1), [x], method="RK45",
                        rtol=RTOL, atol=ATOL)
        return float(sol.y[0, -1])

    return user_loop(kind, seed, noise, advance)


def python_control_loop(kind: str, seed: int, noise: float = NOISE) -> Array | None:
    """Baseline (iii): the plant as ``control.nlsys``, one ``input_output_response`` per interval.

    python-control cannot connect a continuous-time plant to a discrete-time controller in
    one ``interconnect``, and the pbrlab controllers keep their own state; so the loop is
    closed by hand, as for (ii): per sample interval, ``input_output_response`` over
    [t_k, t_k + Ts] with constant inputs (D, q0), RK45 at the same tolerances as (ii).
    Returns None when python-control is not installed.
    """
    try:
        import control
    except ImportError:
        return None
    plant = TakacheModel()
    sys_ = control.nlsys(lambda t, x, u, params: plant.growth_rate(x, u[1]) - u[0] * x, None,
                         inputs=["D", "q0"], outputs=["X"], states=["X"], name="pbr")
    kw = {"solve_ivp_method": "RK45", "solve_ivp_kwargs": {"rtol": RTOL, "atol": ATOL}}

    def advance(x: float, D: float, q: float, t0: float, t1: float) -> float:
        resp = control.input_output_response(sys_, [t0, t1], [[D, D], [q, q]], [x], **kw)
        return float(resp.states[0, -1])

    return user_loop(kind, seed, noise, advance)


def single_run_loop(kind: str, seed: int, noise: float = NOISE) -> Array:
    """Baseline (i): the project's single-run simulator."""
    return simulate(get_scenario(SCENARIO), make_controller(kind), noise=noise, seed=seed, Ts=TS).X


def time_baseline(fn: Callable[[str, int, float], Array | None], n_runs: int) -> tuple[float, Array | None]:
    """Wall time [s] of runs 0..n_runs-1 (kinds alternating) and their X, shape (n_runs, 501)."""
    out = []
    t0 = time.perf_counter()
    for i in range(n_runs):
        X = fn(KINDS[i % 2], i, NOISE)
        if X is None:
            return float("nan"), None
        out.append(X)
    return time.perf_counter() - t0, np.array(out)


# -- engine ------------------------------------------------------------------------------------------------------
def engine_call(n_runs: int, record: bool, start: int = 0):
    """One ``simulate_batch`` call on ``run_set(n_runs, start)``."""
    from pbrlab.batch import simulate_batch

    return simulate_batch(run_set(n_runs, start), SCENARIO, TS, record=record)


def max_rel_dev(X: Array | None, ref: Array | None) -> float:
    """max |X - ref| / ref over the runs both hold (the first rows)."""
    if X is None or ref is None:
        return float("nan")
    k = min(len(X), len(ref))
    return float(np.max(np.abs(X[:k] / ref[:k] - 1.0))) if k else float("nan")


def child(n_runs: int, chunk: int) -> dict:
    """Engine on n_runs runs in chunks, metrics only; time and peak RSS of this process."""
    t0 = time.perf_counter()
    engine_call(2, record=False)  # compile
    t_compile = time.perf_counter() - t0
    rss_base = peak_rss_mib()
    iae = np.empty(n_runs)
    t0 = time.perf_counter()
    for start in range(0, n_runs, chunk):
        m = min(chunk, n_runs - start)
        iae[start:start + m] = engine_call(m, record=False, start=start).metrics["IAE"]
    wall = time.perf_counter() - t0
    return {"runs": n_runs, "chunk": chunk, "wall_s": wall, "compile_s": t_compile, "rss_base_mib": rss_base,
            "rss_peak_mib": peak_rss_mib(), "mean_metric": float(np.nanmean(iae))}


def run_child(n_runs: int, chunk: int) -> dict:
    """:func:`child` in a fresh interpreter, so that its peak RSS is its own."""
    out = subprocess.run([sys.executable, __file__, "--child", str(n_runs), str(chunk)], capture_output=True,
                         text=True)
    if out.returncode:
        raise RuntimeError(f"benchmark subprocess failed ({out.returncode}):\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def noise_figures(n_runs: int, repeat: int) -> dict:
    """The noise draws of the workload (seeds 0..n_runs-1, 501 samples): compiled against numpy's loop, best of each."""
    from pbrlab.noise import noise_draws

    sc = get_scenario(SCENARIO)
    n = round(sc.duration / TS)
    seeds = np.arange(n_runs)
    noise_draws(seeds[:2], NOISE, n)  # compile (or load the cache)
    t_c = t_l = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        eps = noise_draws(seeds, NOISE, n)
        t_c = min(t_c, time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = np.zeros((n_runs, n + 1))
        for i in range(n_runs):
            ref[i] = np.random.default_rng(i).standard_normal(n + 1)
        t_l = min(t_l, time.perf_counter() - t0)
    return {"samples": n + 1, "compiled_s": t_c, "loop_s": t_l, "speedup": t_l / t_c,
            "equal": bool(np.array_equal(eps, ref))}


def plant_only(n_runs: int) -> Callable[[], float]:
    """A compiled driver of the plant step alone over the workload's grid: ``n_runs`` runs in groups of
    :data:`pbrlab.loop.GROUP` (threads as the engine) under the D the engine applied to them (replayed from its
    trajectories, so the plant does the engine's work), no controller, noise or figures. Returns the call that
    runs it once (compiled on the first call) and gives the sum of the final X [kg m^-3]."""
    from pbrlab import jit, loop
    from pbrlab.sampling import sampling_grid
    from pbrlab.simulate import case_of, packed_plant

    jit.load()
    import numba

    from pbrlab.models.flow import advance, scratch

    @numba.njit(cache=False, nogil=True, error_model="numpy")
    def group(i0, P, q_stage, h, n, X0, Dk, out):  # pragma: no cover - compiled; shaped as the engine's group
        G = loop.GROUP
        gn = min(G, P.shape[0] - i0)
        x = np.full(G, X0)
        D = np.zeros(G)
        lc, work = scratch(G)
        Pg = P[i0:i0 + gn].copy()
        for k in range(n):
            for g in range(gn):
                D[g] = Dk[i0 + g, k]
            advance(x, D, q_stage[k], h, Pg, lc, work, gn)
        for g in range(gn):
            out[i0 + g] = x[g]

    @numba.njit(parallel=True, cache=False, nogil=True, error_model="numpy")
    def drive(P, q_stage, h, n, X0, Dk, out):  # pragma: no cover - compiled
        G = loop.GROUP
        for grp in numba.prange((P.shape[0] + G - 1) // G):
            group(grp * G, P, q_stage, h, n, X0, Dk, out)

    sc = get_scenario(SCENARIO, Ts=TS, bounds=Bounds())
    case = case_of(sc, sampling_grid(sc, TS), Bounds())
    P = np.repeat(packed_plant(None)[None], n_runs, axis=0)
    out = np.empty(n_runs)
    n = case.t.size - 1
    Dk = np.ascontiguousarray(engine_call(n_runs, True).D)

    def call() -> float:
        drive(P, case.q_stage, case.h, n, float(sc.X0), Dk, out)
        return float(out.sum())

    return call


def laws_only(n_runs: int) -> Callable[[], float]:
    """A compiled driver of the two laws' steps alone (inlined, as the engine inlines them), in groups of
    :data:`pbrlab.loop.GROUP` runs on the engine's threads, fed the y and D the engine recorded for these runs: no
    plant, noise or figures (but reads of the recorded arrays, which the engine does not do: an upper bound of the
    laws' share). Returns the call that runs it once (compiled on the first call); it gives the sum of
    the D [h^-1] the laws return."""
    from pbrlab import jit, loop
    from pbrlab.batch import pack_runs
    from pbrlab.core import row
    from pbrlab.registry import LAWS

    jit.load()
    import numba

    codes = [[law.name for law in LAWS].index(k) for k in KINDS]
    opts = dict(cache=False, nogil=True, error_model="numpy")
    step_a, step_b = (numba.njit(inline="always", **opts)(LAWS[c].step.py_func) for c in codes)
    reset_a, reset_b = (LAWS[c].reset for c in codes)
    code_a = codes[0]

    @numba.njit(**opts)
    def group(i0, kind, FP, IP, NFS, NIS, LIM, Y, Dk, t, q, yr, yrd, out):  # pragma: no cover - compiled
        G = loop.GROUP
        gn = min(G, kind.size - i0)
        FS = np.zeros((G, NFS[i0:i0 + gn].max()))
        IS = np.zeros((G, max(1, NIS[i0:i0 + gn].max())), np.int64)
        FPg, IPg = FP[i0:i0 + gn].copy(), IP[i0:i0 + gn].copy()
        for g in range(gn):
            init = min(max(LIM[i0 + g, 2], LIM[i0 + g, 0]), LIM[i0 + g, 1])
            if kind[i0 + g] == code_a:
                reset_a(FS[g], IS[g], FPg[g], IPg[g], init)
            else:
                reset_b(FS[g], IS[g], FPg[g], IPg[g], init)
        Ts, acc = t[1] - t[0], 0.0
        for k in range(t.size):  # law by law, as the engine steps them
            for g in range(gn):
                i = i0 + g
                if kind[i] == code_a:
                    u_prev = Dk[i, k - 1] if k > 0 else math.nan
                    acc += step_a(row(FS, g), row(IS, g), row(FPg, g), row(IPg, g), Y[i, k], t[k], u_prev, q[k],
                                  yr[k], yrd[k], Ts, LIM[i, 0], LIM[i, 1])
            for g in range(gn):
                i = i0 + g
                if kind[i] != code_a:
                    u_prev = Dk[i, k - 1] if k > 0 else math.nan
                    acc += step_b(row(FS, g), row(IS, g), row(FPg, g), row(IPg, g), Y[i, k], t[k], u_prev, q[k],
                                  yr[k], yrd[k], Ts, LIM[i, 0], LIM[i, 1])
        out[i0 // G] = acc

    @numba.njit(parallel=True, **opts)
    def drive(kind, FP, IP, NFS, NIS, LIM, Y, Dk, t, q, yr, yrd, out):  # pragma: no cover - compiled
        for grp in numba.prange((kind.size + loop.GROUP - 1) // loop.GROUP):
            group(grp * loop.GROUP, kind, FP, IP, NFS, NIS, LIM, Y, Dk, t, q, yr, yrd, out)

    from pbrlab.sampling import sampling_grid
    from pbrlab.simulate import case_of

    rec = engine_call(n_runs, True)
    sc = get_scenario(SCENARIO, Ts=TS, bounds=Bounds())
    case = case_of(sc, sampling_grid(sc, TS), Bounds())
    r, _ = pack_runs(run_set(n_runs), TS, case.t.size - 1, float(sc.X0), Bounds())
    Y, Dk = np.ascontiguousarray(rec.y), np.ascontiguousarray(rec.D)
    out = np.zeros((n_runs + loop.GROUP - 1) // loop.GROUP)

    def call() -> float:
        drive(r.kind, r.fp, r.ip, r.n_fs, r.n_is, r.lim, Y, Dk, case.t, case.q0, case.y_ref, case.y_ref_dot, out)
        return float(out.sum())

    return call


def breakdown(n_runs: int, repeat: int) -> dict:
    """Where the engine's metrics-only time goes, best of ``repeat``: the whole ``simulate_batch`` call, the
    compiled loop (:func:`pbrlab.loop.run_loops`), the noise draws (:func:`pbrlab.loop.noise_draws`), the
    plant step alone (:func:`plant_only`), the laws' steps alone (:func:`laws_only`); laws + figures = loop -
    plant, figures = laws + figures - laws; Python = call - loop - noise [s]."""
    from pbrlab import loop

    spent = {"loop": 0.0, "noise": 0.0}
    run_loops, noise_draws = loop.run_loops, loop.noise_draws

    def timed(name: str, fn: Callable) -> Callable:
        def wrapped(*args, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                spent[name] += time.perf_counter() - t0
        return wrapped

    best = {"call": math.inf, "loop": math.inf, "noise": math.inf, "plant": math.inf, "laws": math.inf}
    plant, laws = plant_only(n_runs), laws_only(n_runs)
    plant()  # compile
    laws()
    loop.run_loops, loop.noise_draws = timed("loop", run_loops), timed("noise", noise_draws)
    try:
        for _ in range(repeat):
            spent["loop"] = spent["noise"] = 0.0
            t0 = time.perf_counter()
            engine_call(n_runs, False)
            call = time.perf_counter() - t0
            if call < best["call"]:
                best.update(call=call, loop=spent["loop"], noise=spent["noise"])
            t0 = time.perf_counter()
            plant()
            best["plant"] = min(best["plant"], time.perf_counter() - t0)
            t0 = time.perf_counter()
            laws()
            best["laws"] = min(best["laws"], time.perf_counter() - t0)
    finally:
        loop.run_loops, loop.noise_draws = run_loops, noise_draws
    best["laws_figures"] = best["loop"] - best["plant"]
    best["figures"] = best["laws_figures"] - best["laws"]
    best["python"] = best["call"] - best["loop"] - best["noise"]
    return best


def floor(parts: dict, n_runs: int, lean_per_run: float, wall: float) -> str:
    """The line that says where each ns of a run-sample goes (wall time of the :func:`breakdown` parts over
    ``n_runs`` x 501 samples) and what the headline goal asks of it, from the lean loop's time per run [s]."""
    import numba

    samples = n_runs * (round(get_scenario(SCENARIO).duration / TS) + 1)
    ns = {k: parts[k] / samples * 1e9 for k in ("call", "plant", "laws", "figures", "noise", "python")}
    goal = lean_per_run / GOAL_SPEEDUP * n_runs  # [s] for n_runs runs at the goal
    return (f"floor (wall per run-sample, {numba.get_num_threads()} threads): call {ns['call']:.1f} ns = plant step "
            f"{ns['plant']:.1f} + laws {ns['laws']:.1f} + figures and bookkeeping {ns['figures']:.1f} + noise "
            f"{ns['noise']:.1f} + Python {ns['python']:.1f}; the goal {GOAL_SPEEDUP:.0f}x asks <= "
            f"{goal / samples * 1e9:.1f} ns ({goal:.3f} s for {n_runs:,} runs; measured {wall:.3f} s)")


# -- report ------------------------------------------------------------------------------------------------------
def _fmt(v: float | None, spec: str) -> str:
    if v is None:
        return "ref"
    return "—" if v != v else format(v, spec)


def table(rows: Sequence[dict]) -> str:
    """The figures as a markdown table."""
    head = ("| method | runs measured | runs/s | time per run | speed-up vs lean | max rel dev X vs lean "
            "| max rel dev X vs (i) | peak RSS |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        spr = r["s_per_run"]
        per = "—" if spr != spr else (f"{spr * 1e6:.1f} µs" if spr < 1e-3 else f"{spr * 1e3:.1f} ms"
                                      if spr < 1 else f"{spr:.2f} s")
        rss = r.get("peak_rss")
        lines.append(f"| {r['method']} | {r['runs']} | {_fmt(r['runs_per_s'], '.3g')} | {per} "
                     f"| {_fmt(r['speedup'], '.3g')}x | {_fmt(r['dev_lean'], '.1e')} | {_fmt(r['dev_i'], '.1e')} "
                     f"| {rss or '—'} |")
    return "\n".join(lines)


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=None, help="engine runs (default 10000; 8 with --quick)")
    p.add_argument("--subset-lean", type=int, default=None,
                   help="runs for the lean solve_ivp loop (default 10; 2 with --quick)")
    p.add_argument("--subset", type=int, default=None, help="runs for (ii) and (iii) (default 4; 1 with --quick)")
    p.add_argument("--subset-single", type=int, default=None,
                   help="runs for (i), the single-run simulator (default 20; 2 with --quick)")
    p.add_argument("--repeat", type=int, default=None, help="engine timings: best of (default 3; 1 with --quick)")
    p.add_argument("--no-slow", action="store_true", help="skip (ii) and (iii), the baselines through the public rate")
    p.add_argument("--memory", action="store_true", help="peak RSS of 10^6 runs (no trajectories), fresh process")
    p.add_argument("--memory-runs", type=int, default=1_000_000, help=argparse.SUPPRESS)  # smaller in the smoke test
    p.add_argument("--million", action="store_true", help="also 10^6 runs in chunks, fresh process")
    p.add_argument("--chunk", type=int, default=100_000, help="chunk size for --memory/--million (default 10^5)")
    p.add_argument("--quick", action="store_true", help="tiny sizes, for the smoke test")
    p.add_argument("--child", nargs=2, type=int, metavar=("RUNS", "CHUNK"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    quick = a.quick
    a.runs = a.runs if a.runs is not None else (8 if quick else 10_000)
    a.subset_lean = a.subset_lean if a.subset_lean is not None else (2 if quick else 10)
    a.subset = a.subset if a.subset is not None else (1 if quick else 4)
    a.subset_single = a.subset_single if a.subset_single is not None else (2 if quick else 20)
    a.repeat = a.repeat if a.repeat is not None else (1 if quick else 3)
    if min(a.runs, a.subset_lean, a.subset, a.subset_single, a.repeat, a.chunk, a.memory_runs) < 1:
        p.error("sizes must be >= 1")
    if a.runs < max(a.subset_lean, a.subset, a.subset_single):
        p.error("--runs must be at least --subset-lean, --subset and --subset-single (the baselines rerun the "
                "first runs)")
    return a


def main(argv: Sequence[str] | None = None) -> dict:
    """Run the benchmark, print the table and return the figures.

    Returns
    -------
    dict
        ``rows`` (one dict per method: method, runs, runs_per_s, s_per_run, speedup (over the lean
        loop), dev_lean, dev_i, peak_rss), ``compile_s``, ``headline`` (engine runs/s, metrics only,
        over the lean loop's), ``wall_s`` (the engine's best wall time [s] for ``--runs`` runs, metrics
        only), the accuracy figures ``engine_vs_lean``, ``engine_vs_i``, ``single_vs_lean``,
        ``ii_vs_lean``, ``control_vs_lean`` (nan where not run), the X of the baselines' runs
        (``X_engine``, ``X_lean``, ``X_i``, ``X_ii``), and ``memory`` / ``million`` (the subprocess
        figures, or None). The reference of a deviation column has None there.
    """
    a = parse(argv)
    if a.child:
        out = child(*a.child)
        print(json.dumps(out))
        return out

    # engine: compile, then time with and without trajectories
    t0 = time.perf_counter()
    engine_call(2, record=True)
    engine_call(2, record=False)
    t_compile = time.perf_counter() - t0
    t_rec, res = best_of(lambda: engine_call(a.runs, True), a.repeat)
    X_eng = np.asarray(res.X)
    rss_engine = peak_rss_mib()  # import, compile and the engine's timing so far (trajectories kept)
    # the headline pair, alternating (best of each): the engine's metrics-only call and the lean loop
    t_met = t_lean = float("inf")
    for _ in range(a.repeat):
        t_met = min(t_met, best_of(lambda: engine_call(a.runs, False), 1)[0])
        t, X_lean = time_baseline(lean_loop, a.subset_lean)
        t_lean = min(t_lean, t)

    # the other baselines on the first runs of the same set
    t_i, X_i = time_baseline(single_run_loop, a.subset_single)
    nan = (float("nan"), None)
    t_ii, X_ii = nan if a.no_slow else time_baseline(solve_ivp_loop, a.subset)
    t_iii, X_iii = nan if a.no_slow else time_baseline(python_control_loop, a.subset)

    rate_lean = a.subset_lean / t_lean
    figures = {"engine_vs_lean": max_rel_dev(X_eng, X_lean), "engine_vs_i": max_rel_dev(X_eng, X_i),
               "single_vs_lean": max_rel_dev(X_i, X_lean), "ii_vs_lean": max_rel_dev(X_ii, X_lean),
               "control_vs_lean": max_rel_dev(X_iii, X_lean)}

    def row(method: str, runs: int, wall: float, dev_lean: float | None, dev_i: float | None,
            peak: str | None = None) -> dict:
        rate = runs / wall
        return {"method": method, "runs": runs, "runs_per_s": rate, "s_per_run": wall / runs,
                "speedup": rate / rate_lean, "dev_lean": dev_lean, "dev_i": dev_i, "peak_rss": peak}

    rows = [row("engine, record=True", a.runs, t_rec, figures["engine_vs_lean"], figures["engine_vs_i"],
                f"{rss_engine:.0f} MiB (this process so far)"),
            row("engine, metrics only", a.runs, t_met, float("nan"), float("nan")),
            row("lean: solve_ivp RK45 loop, scalar math rate", a.subset_lean, t_lean, None, figures["single_vs_lean"]),
            row("(i) pbrlab.simulate loop", a.subset_single, t_i, figures["single_vs_lean"], None)]
    if X_ii is not None:
        rows.append(row("(ii) solve_ivp RK45 loop, public growth_rate", a.subset, t_ii, figures["ii_vs_lean"],
                        max_rel_dev(X_ii, X_i)))
    if X_iii is not None:
        rows.append(row("(iii) python-control loop", a.subset, t_iii, figures["control_vs_lean"],
                        max_rel_dev(X_iii, X_i)))
    memory = million = None
    if a.memory:
        memory = run_child(a.memory_runs, a.chunk)
        rows.append(row(f"engine, {a.memory_runs:,} runs, metrics only, fresh process", memory["runs"],
                        memory["wall_s"], float("nan"), float("nan"),
                        f"{memory['rss_peak_mib']:.0f} MiB (after import+compile {memory['rss_base_mib']:.0f})"))
    if a.million:
        million = run_child(1_000_000, a.chunk)
        rows.append(row(f"engine, 1,000,000 runs in chunks of {a.chunk:,}, fresh process", million["runs"],
                        million["wall_s"], float("nan"), float("nan"),
                        f"{million['rss_peak_mib']:.0f} MiB (after import+compile {million['rss_base_mib']:.0f})"))

    noise = noise_figures(a.runs, a.repeat)
    parts = breakdown(a.runs, a.repeat)
    headline = rows[1]["speedup"]
    print(f"{SCENARIO}, Ts {TS} h, 501 samples per run, {NOISE:.0%} noise, {'/'.join(KINDS)} alternating; "
          f"engine compile (first calls; less when numba's cache holds it) {t_compile:.2f} s, "
          f"engine best of {a.repeat}")
    print(table(rows))
    print(f"accuracy on the same seeds (max |X - X_ref| / X_ref): engine vs lean {figures['engine_vs_lean']:.1e}, "
          f"engine vs (i) {figures['engine_vs_i']:.1e}, (i) vs lean {figures['single_vs_lean']:.1e}, "
          f"(ii) vs lean {figures['ii_vs_lean']:.1e}, (iii) vs lean {figures['control_vs_lean']:.1e}")
    print(f"headline: engine (metrics only) {headline:.0f}x the lean solve_ivp loop (goal >= {GOAL_SPEEDUP:.0f}x); "
          f"{a.runs:,} runs in {t_met:.3f} s" + (f" (goal < {GOAL_WALL_10K} s)" if a.runs == 10_000 else
                                                  " (the goal is for 10,000 runs)"))
    print(f"noise draws of {a.runs:,} runs x {noise['samples']} samples: compiled (pbrlab.noise) "
          f"{noise['compiled_s']:.3f} s, numpy default_rng loop {noise['loop_s']:.3f} s, {noise['speedup']:.1f}x; "
          f"bit-identical: {noise['equal']}")
    print(f"where the time goes ({a.runs:,} runs, metrics only, best call of {a.repeat}): call {parts['call']:.3f} s ="
          f" compiled loop {parts['loop']:.3f} s (plant step alone {parts['plant']:.3f} s, laws + figures "
          f"{parts['laws_figures']:.3f} s, of which the laws' steps alone {parts['laws']:.3f} s, the figures and the "
          f"loop's bookkeeping {parts['figures']:.3f} s) + noise draws {parts['noise']:.3f} s + Python "
          f"{parts['python']:.3f} s")
    print(floor(parts, a.runs, t_lean / a.subset_lean, t_met))
    if memory is not None:
        print(f"memory: {memory['runs']:,} runs without trajectories, peak RSS {memory['rss_peak_mib']:.0f} MiB "
              f"(goal <= {GOAL_MEMORY_MIB:.0f} MiB for 10^6 runs)")
    k = max(a.subset_lean, a.subset, a.subset_single)
    return {"rows": rows, "noise": noise, "breakdown": parts, "compile_s": t_compile,
            "headline": headline, "wall_s": t_met, **figures,
            "memory": memory, "million": million, "X_engine": X_eng[:k], "X_lean": X_lean, "X_ii": X_ii, "X_i": X_i}


if __name__ == "__main__":
    main()
