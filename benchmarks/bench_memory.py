"""Peak memory of the batch engine on 10^6 runs without trajectories (issue 15, item 4: <= 1 GiB).

Run:  python benchmarks/bench_memory.py [--runs 1000000] [--chunk 100000] [--small 100000] [--no-single] [--json]

Workload: ``light-step`` (Ts = 0.1 h: 500 intervals), controllers alternating model-free and
model-based (the defaults of :data:`pbrlab.registry.KINDS`), 1 % noise, run i seeded i, metrics
only (``record=False``). Each measurement is one fresh child interpreter, which imports pbrlab,
warms up the engine on 2 runs (the compile cache is filled by that warm-up if it was cold) and
then computes the runs, in one of two ways:

* in ``simulate_batch`` calls of ``--chunk`` runs (default 10^5), only the IAE of each kept: how a
  sweep computes many runs (its chunks), and the goal's figure;
* in one ``simulate_batch`` call of all runs (unless ``--no-single``): the engine splits it into
  kernel calls itself but holds the packed run table, the filled-in columns and the figures of
  every run at once; a second child with ``--small`` runs (default 10^5) gives the memory per run
  of that path, (peak(runs) - peak(small)) / (runs - small).

The peak resident set size is read with ``resource.getrusage``: the child's own ``RUSAGE_SELF``
(and its ``VmHWM``, which starts afresh at exec), and, in this parent, which imports neither
pbrlab nor numpy, ``RUSAGE_CHILDREN`` after the child ended.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOAL_MIB = 1024.0  # issue 15, item 4
SCENARIO, TS, NOISE = "light-step", 0.1, 0.01


def _child(n_runs: int, chunk: int) -> dict:
    """In the child: the engine on ``n_runs`` runs, metrics only; its figures."""
    import numpy as np

    from pbrlab.batch import simulate_batch
    from pbrlab.registry import get_kind

    sys.path.insert(0, str(HERE))
    from procstats import peak_rss_mib

    kinds = np.array([get_kind(k).name for k in ("model-free", "model-based")])

    def table(start: int, count: int) -> dict:
        seed = np.arange(start, start + count, dtype=np.int64)
        return {"controller": kinds[seed % 2], "seed": seed, "noise": np.full(count, NOISE)}

    def self_maxrss_mib() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux

    t0 = time.perf_counter()
    simulate_batch(table(0, 2), SCENARIO, TS)
    warm = {"warmup_s": time.perf_counter() - t0, "rss_after_warmup_mib": peak_rss_mib(),
            "maxrss_after_warmup_mib": self_maxrss_mib()}
    t0, c0 = time.perf_counter(), time.process_time()
    if chunk == 0:
        iae = simulate_batch(table(0, n_runs), SCENARIO, TS).metrics["IAE"]
    else:
        iae = np.empty(n_runs)
        for a in range(0, n_runs, chunk):
            m = min(chunk, n_runs - a)
            iae[a:a + m] = simulate_batch(table(a, m), SCENARIO, TS).metrics["IAE"]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"runs": n_runs, "chunk": chunk, "wall_s": wall, "cpu_s": cpu, **warm, "vmhwm_mib": peak_rss_mib(),
            "maxrss_mib": self_maxrss_mib(), "finite_iae": int(np.isfinite(iae).sum())}


def measure(n_runs: int, chunk: int) -> dict:
    """:func:`_child` in a fresh interpreter; its figures and the parent's view (RUSAGE_CHILDREN) of its peak."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(n_runs), str(chunk)],
                       capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"the measuring child failed ({r.returncode}):\n{r.stderr[-4000:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    after = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out["children_maxrss_mib"] = after / 1024.0 if after > before else None  # None: an earlier child was larger
    return out


def line(r: dict) -> str:
    """One measurement as text."""
    how = "one simulate_batch call" if r["chunk"] == 0 else f"simulate_batch calls of {r['chunk']:,} runs"
    seen = "" if r["children_maxrss_mib"] is None else f", parent's RUSAGE_CHILDREN {r['children_maxrss_mib']:.0f}"
    return (f"{r['runs']:>9,} runs in {how}, no trajectories: peak RSS {r['maxrss_mib']:.0f} MiB (getrusage "
            f"RUSAGE_SELF; VmHWM {r['vmhwm_mib']:.0f}{seen}); after import and a 2-run warm-up "
            f"{r['maxrss_after_warmup_mib']:.0f} MiB; {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU; "
            f"{r['finite_iae']:,} finite IAE")


def main() -> None:
    """Measure and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1_000_000, help="runs of the measurement (default 10^6)")
    ap.add_argument("--chunk", type=int, default=100_000, help="runs per simulate_batch call (default 10^5)")
    ap.add_argument("--small", type=int, default=100_000, help="runs of the smaller one-call child, for the "
                    "memory per run (default 10^5; 0: none)")
    ap.add_argument("--no-single", action="store_true", help="skip the one-call measurements")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--child", nargs=2, type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(_child(*a.child)))
        return
    if a.runs < 2 or not 1 <= a.chunk <= a.runs or not 0 <= a.small < a.runs:
        ap.error("need --runs >= 2, 1 <= --chunk <= --runs and 0 <= --small < --runs")
    result: dict = {"goal_mib": GOAL_MIB, "chunked": measure(a.runs, a.chunk)}
    if not a.no_single:
        result["single"] = measure(a.runs, 0)
        if a.small:
            result["single_small"] = measure(a.small, 0)
            result["single_kib_per_run"] = ((result["single"]["maxrss_mib"] - result["single_small"]["maxrss_mib"])
                                            * 1024.0 / (a.runs - a.small))
    if a.json:
        print(json.dumps(result, indent=2))
        return
    print(f"load average {os.getloadavg()[0]:.2f} (1 min)")
    for key in ("chunked", "single", "single_small"):
        if key in result:
            print(line(result[key]))
    if "single_kib_per_run" in result:
        print(f"memory per run of one call: {result['single_kib_per_run']:.2f} KiB ({a.small:,} -> {a.runs:,} runs)")
    for key, what in (("chunked", f"in calls of {a.chunk:,} runs (as a sweep)"), ("single", "in one call")):
        if key in result:
            peak = result[key]["maxrss_mib"]
            print(f"goal: peak RSS of {a.runs:,} runs {what} <= {GOAL_MIB:.0f} MiB: "
                  f"{'met' if peak <= GOAL_MIB else 'NOT met'} ({peak:.0f} MiB)")


if __name__ == "__main__":
    main()
