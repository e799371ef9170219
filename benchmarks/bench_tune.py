"""How long ``pbrlab tune`` takes, and how many closed-loop runs per second it uses.

Run:  python benchmarks/bench_tune.py [--spec examples/tune.toml] [--out DIR] [--json]

Runs the whole tune of the spec (every design's CMA-ES searches, the Pareto sweep and the
held-out validation) into a fresh temporary folder (or ``--out``), after one warm-up batch that
compiles the engine (its time is reported on its own), and prints the wall time, the runs
simulated and runs per second, beside the raw throughput of the batch engine on the same
scenarios (one batch of runs per scenario with the paper's tunings), so that the tuner's
overhead (CMA-ES, the store, validation) can be read off. The machine may be shared: compare
ratios from one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pbrlab.batch import simulate_batch
from pbrlab.tune import load_tune_spec, run_tune

ROOT = Path(__file__).resolve().parents[1]


def engine_rate(spec, n: int = 2000) -> float:
    """Runs per second of the bare batch engine on the spec's scenarios (kinds alternating) [1/s]."""
    kinds = [d.kind for d in spec.designs]
    runs = {"controller": np.resize(kinds, n), "seed": np.arange(n), "noise": np.full(n, spec.noise)}
    t0 = time.perf_counter()
    for sc in spec.scenarios:
        simulate_batch(runs, sc, spec.Ts, D_min=spec.bounds.D_min, D_max=spec.bounds.D_max)
    return n * len(spec.scenarios) / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print one line per figure (or JSON with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "examples" / "tune.toml"))
    ap.add_argument("--out", help="store folder (default: a fresh temporary one)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    spec = load_tune_spec(args.spec)
    t0 = time.perf_counter()
    simulate_batch({"controller": [d.kind for d in spec.designs]}, spec.scenarios[0], spec.Ts)  # compile
    compile_s = time.perf_counter() - t0
    raw = engine_rate(spec)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "tune"
        res = run_tune(spec, out, say=lambda line: print(line, file=sys.stderr))
        summary = res.summary
    figures = {"spec": str(args.spec), "designs": len(spec.designs), "runs": res.runs, "seconds": round(res.seconds, 2),
               "runs_per_s": round(res.runs / res.seconds), "engine_runs_per_s": round(raw),
               "compile_s": round(compile_s, 2),
               "runs_per_design": {d["label"]: sum(s["evaluations"] for s in d["searches"]) * d["tuning_runs"]
                                   for d in summary["designs"]}}
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f"tune {spec.name}: {res.runs} runs in {res.seconds:.1f} s = {res.runs / res.seconds:.0f} runs/s "
              f"(bare engine {raw:.0f} runs/s on the same scenarios; warm-up batch, compile or cache load, "
              f"{compile_s:.1f} s)")
        for label, n in figures["runs_per_design"].items():
            print(f"  {label}: {n} tuning runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
