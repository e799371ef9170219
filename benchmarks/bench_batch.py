"""Throughput of the batch engine against three per-run baselines, measured side by side.

Run:  python benchmarks/bench_batch.py [--runs 10000] [--subset 4] [--subset-single 20] [--memory] [--million]

Workload (issue 4): runs of ``light-step`` (50 h, Ts = 0.1 h: 500 intervals, 501 samples),
alternately model-free (``ModelFreeController()``) and model-based
(``LinearizingController()``), 1 % measurement noise; run i has seed i, so that
``eps = default_rng(i).standard_normal(501)`` and y_k = X_k (1 + 0.01 eps_k), exactly as
:func:`pbrlab.simulate.simulate` draws it. Plant ``TakacheModel()``, 0 <= D <= 0.5.

Methods, all timed in this one process on the same runs:

* the engine, ``pbrlab.batch.simulate_batch`` on all ``--runs`` runs, with trajectories
  (``record=True``) and metrics only; numba is compiled (warmed up) first and the compile
  time is reported on its own;
* (i) the single-run simulator ``pbrlab.simulate.simulate`` called in a loop;
* (ii) a per-run loop a user would write: the pbrlab controller objects fed one
  :class:`~pbrlab.Sample` per sampling instant, D held (ZOH) and the plant
  dX/dt = r_X(X, q0) - D X integrated over each sample interval by
  ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8, atol 1e-12) on the project's scalar rate
  ``TakacheModel().growth_rate(x, q0)``;
* (iii) the same loop with the plant a continuous-time python-control ``nlsys`` and one
  ``control.input_output_response`` call per sample interval (see :func:`python_control_loop`).

The slow baselines run on the first runs of the set (``--subset``, ``--subset-single``)
and are scaled per run. Accuracy: max |X - X_ii| / X_ii over all samples of the runs that
(ii) simulated, the same seeds for every method. ``--memory`` and ``--million`` run the
engine in a fresh subprocess (no trajectories, chunks of ``--chunk`` runs) and report its
peak RSS (see :func:`peak_rss_mib`), and the peak after import and compilation alone.
The machine may be shared and noisy: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from pbrlab import Bounds, LinearizingController, ModelFreeController, Sample, TakacheModel, get_scenario, simulate

SCENARIO = "light-step"
TS = 0.1
NOISE = 0.01
KINDS = ("model-free", "model-based")
RTOL, ATOL = 1e-8, 1e-12

Array = NDArray[np.float64]


def make_controller(kind: str):
    """The default controller of a kind: ``ModelFreeController()`` or ``LinearizingController()``."""
    return ModelFreeController(Ts=TS) if kind == "model-free" else LinearizingController()


def run_set(n_runs: int, start: int = 0, noise: float = NOISE) -> dict[str, np.ndarray]:
    """The engine's parameter table of runs start..start+n_runs-1: run i is KINDS[i % 2] with seed i."""
    seed = np.arange(start, start + n_runs)
    return {"controller": np.where(seed % 2 == 0, KINDS[0], KINDS[1]), "seed": seed,
            "noise": np.full(n_runs, float(noise))}


# -- baselines ---------------------------------------------------------------------------------------------------
def user_loop(kind: str, seed: int, noise: float,
              advance: Callable[[float, float, float, float, float], float]) -> Array:
    """One closed loop as a user writes it; ``advance(x, D, q0, t0, t1)`` integrates one interval.

    The light of ``light-step`` is constant on each sample interval (its step falls on a
    sampling instant), so the plant gets the interval's value q0(t_k + Ts/2) as a constant input.
    """
    sc = get_scenario(SCENARIO)
    n = round(sc.duration / TS)
    t = TS * np.arange(n + 1)
    q0 = sc.light(t)
    y_ref = sc.reference(t)
    eps = np.random.default_rng(seed).standard_normal(n + 1)
    bounds = Bounds()
    ctrl = make_controller(kind)
    ctrl.reset()
    X = np.empty(n + 1)
    x, applied = float(sc.X0), None
    for k in range(n + 1):
        X[k] = x
        u = ctrl.step(Sample(float(t[k]), x * (1.0 + noise * eps[k]), float(y_ref[k]), 0.0, float(q0[k]), applied))
        applied = bounds.clip(float(u), bounds.D_min)
        if k < n:
            x = advance(x, applied, float(sc.light(t[k] + TS / 2)), float(t[k]), float(t[k + 1]))
    return X


def solve_ivp_loop(kind: str, seed: int, noise: float = NOISE) -> Array:
    """Baseline (ii): ``solve_ivp`` (RK45, rtol 1e-8, atol 1e-12) per sample interval."""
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


def best_of(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    """Best wall time [s] of ``repeat`` calls and the last result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def max_rel_dev(X: Array | None, ref: Array | None) -> float:
    """max |X - ref| / ref over the runs both hold (the first rows)."""
    if X is None or ref is None:
        return float("nan")
    k = min(len(X), len(ref))
    return float(np.max(np.abs(X[:k] / ref[:k] - 1.0))) if k else float("nan")


def peak_rss_mib() -> float:
    """Peak resident set size of this process [MiB].

    Linux keeps ``ru_maxrss`` across ``exec``: a child started by a process that already
    held 500 MiB reports at least that. The high-water mark of the process's own address
    space, ``VmHWM`` in /proc/self/status, starts afresh at exec; it is used where it
    exists, ``getrusage(RUSAGE_SELF).ru_maxrss`` (KiB on Linux) elsewhere.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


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


# -- report ------------------------------------------------------------------------------------------------------
def _fmt(v: float | None, spec: str) -> str:
    if v is None:
        return "ref"
    return "—" if v != v else format(v, spec)


def table(rows: Sequence[dict]) -> str:
    """The figures as a markdown table."""
    head = ("| method | runs measured | runs/s | time per run | speed-up vs (ii) | max rel dev X vs (ii) "
            "| max rel dev X vs (i) | peak RSS |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        spr = r["s_per_run"]
        per = "—" if spr != spr else (f"{spr * 1e6:.1f} µs" if spr < 1e-3 else f"{spr * 1e3:.1f} ms"
                                      if spr < 1 else f"{spr:.2f} s")
        rss = r.get("peak_rss")
        lines.append(f"| {r['method']} | {r['runs']} | {_fmt(r['runs_per_s'], '.3g')} | {per} "
                     f"| {_fmt(r['speedup'], '.3g')}x | {_fmt(r['dev_ii'], '.1e')} | {_fmt(r['dev_i'], '.1e')} "
                     f"| {rss or '—'} |")
    return "\n".join(lines)


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=None, help="engine runs (default 10000; 8 with --quick)")
    p.add_argument("--subset", type=int, default=None, help="runs for (ii) and (iii) (default 4; 1 with --quick)")
    p.add_argument("--subset-single", type=int, default=None,
                   help="runs for (i), the single-run simulator (default 20; 2 with --quick)")
    p.add_argument("--repeat", type=int, default=None, help="engine timings: best of (default 3; 1 with --quick)")
    p.add_argument("--memory", action="store_true", help="peak RSS of 10^5 runs (no trajectories), fresh process")
    p.add_argument("--memory-runs", type=int, default=100_000, help=argparse.SUPPRESS)  # smaller in the smoke test
    p.add_argument("--million", action="store_true", help="also 10^6 runs in chunks, fresh process")
    p.add_argument("--chunk", type=int, default=100_000, help="chunk size for --memory/--million (default 10^5)")
    p.add_argument("--quick", action="store_true", help="tiny sizes, for the smoke test")
    p.add_argument("--child", nargs=2, type=int, metavar=("RUNS", "CHUNK"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    quick = a.quick
    a.runs = a.runs if a.runs is not None else (8 if quick else 10_000)
    a.subset = a.subset if a.subset is not None else (1 if quick else 4)
    a.subset_single = a.subset_single if a.subset_single is not None else (2 if quick else 20)
    a.repeat = a.repeat if a.repeat is not None else (1 if quick else 3)
    if min(a.runs, a.subset, a.subset_single, a.repeat, a.chunk, a.memory_runs) < 1:
        p.error("sizes must be >= 1")
    if a.runs < max(a.subset, a.subset_single):
        p.error("--runs must be at least --subset and --subset-single (the baselines rerun the first runs)")
    return a


def main(argv: Sequence[str] | None = None) -> dict:
    """Run the benchmark, print the table and return the figures.

    Returns
    -------
    dict
        ``rows`` (one dict per method: method, runs, runs_per_s, s_per_run, speedup,
        dev_ii, dev_i, peak_rss), ``compile_s``, the accuracy figures ``engine_vs_ii``,
        ``engine_vs_i``, ``single_vs_ii``, ``control_vs_ii`` (nan where not run),
        the X of the baselines' runs (``X_engine``, ``X_i``, ``X_ii``), and ``memory`` / ``million``
        (the subprocess figures, or None). The reference of a deviation column has None there.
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
    t_met, _ = best_of(lambda: engine_call(a.runs, False), a.repeat)
    X_eng = np.asarray(res.X)
    rss_engine = peak_rss_mib()  # import, compile and the engine's timings so far (trajectories kept)

    # baselines on the first runs of the same set
    t_ii, X_ii = time_baseline(solve_ivp_loop, a.subset)
    t_iii, X_iii = time_baseline(python_control_loop, a.subset)
    t_i, X_i = time_baseline(single_run_loop, a.subset_single)

    rate_ii = a.subset / t_ii
    figures = {"engine_vs_ii": max_rel_dev(X_eng, X_ii), "engine_vs_i": max_rel_dev(X_eng, X_i),
               "single_vs_ii": max_rel_dev(X_i, X_ii), "control_vs_ii": max_rel_dev(X_iii, X_ii)}

    def row(method: str, runs: int, wall: float, dev_ii: float | None, dev_i: float | None,
            peak: str | None = None) -> dict:
        rate = runs / wall
        return {"method": method, "runs": runs, "runs_per_s": rate, "s_per_run": wall / runs,
                "speedup": rate / rate_ii, "dev_ii": dev_ii, "dev_i": dev_i, "peak_rss": peak}

    rows = [row("engine, record=True", a.runs, t_rec, figures["engine_vs_ii"], figures["engine_vs_i"],
                f"{rss_engine:.0f} MiB (this process so far)"),
            row("engine, metrics only", a.runs, t_met, float("nan"), float("nan")),
            row("(i) pbrlab.simulate loop", a.subset_single, t_i, figures["single_vs_ii"], None),
            row("(ii) solve_ivp RK45 loop", a.subset, t_ii, None, figures["single_vs_ii"]),
            row("(iii) python-control loop", a.subset, t_iii, figures["control_vs_ii"],
                max_rel_dev(X_iii, X_i))]
    if X_iii is None:
        rows.pop()
    memory = million = None
    if a.memory:
        memory = run_child(a.memory_runs, a.chunk)
        rows.append(row(f"engine, {a.memory_runs:,} runs, metrics only, fresh process", memory["runs"],
                        memory["wall_s"],
                        float("nan"), float("nan"),
                        f"{memory['rss_peak_mib']:.0f} MiB (after import+compile {memory['rss_base_mib']:.0f})"))
    if a.million:
        million = run_child(1_000_000, a.chunk)
        rows.append(row(f"engine, 1,000,000 runs in chunks of {a.chunk:,}, fresh process", million["runs"],
                        million["wall_s"], float("nan"), float("nan"),
                        f"{million['rss_peak_mib']:.0f} MiB (after import+compile {million['rss_base_mib']:.0f})"))

    print(f"{SCENARIO}, Ts {TS} h, 501 samples per run, {NOISE:.0%} noise, model-free/model-based alternating; "
          f"engine compile (first calls; less when numba's cache holds it) {t_compile:.2f} s, "
          f"engine best of {a.repeat}")
    print(table(rows))
    print(f"accuracy on the same seeds: engine vs (ii) {figures['engine_vs_ii']:.1e}, engine vs (i) "
          f"{figures['engine_vs_i']:.1e}, (i) vs (ii) {figures['single_vs_ii']:.1e}, (iii) vs (ii) "
          f"{figures['control_vs_ii']:.1e}  (max |X - X_ref| / X_ref)")
    return {"rows": rows, "compile_s": t_compile, **figures, "memory": memory, "million": million,
            "X_engine": X_eng[:max(a.subset, a.subset_single)], "X_ii": X_ii, "X_i": X_i}


if __name__ == "__main__":
    main()
