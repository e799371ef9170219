"""The time of one fit, and the coverage of the 95 % profile intervals over simulated experiments.

Run:  python benchmarks/bench_fit.py [--samples 500] [--params K,Phi,J_resp,K_R] [--repeat 1]
                                     [--coverage 200] [--cover-params K,Phi,J_resp] [--workers 1] [--seed 0]
                                     [--json FILE]

The experiment (issue 17): a plant whose parameters differ from Table 1 (K x1.3, Phi x0.8, J_resp x1.2),
``--samples`` samples at Ts = 0.1 h (500: 50 h), D in steps of 5 h between 0.01 and 0.08 h^-1, the light of
the ``daylight`` case held over each interval (100..1000 µmol m^-2 s^-1), 1 % multiplicative noise
(the simulator's plant, :func:`pbrlab.fit.synthetic.simulated_experiment`), X0 = 0.3 kg m^-3.

* **time**: one :func:`pbrlab.fit.fit` of ``--params`` from Table 1 (the config's starts), without and with the
  profile likelihoods; wall and CPU seconds (the machine may be shared: the CPU time is the steadier figure),
  best of ``--repeat``.
* **coverage**: ``--coverage`` experiments of noise seeds seed, seed + 1, ...; each fitted (``--cover-params``)
  with profiles; the share whose 95 % interval holds the truth, per parameter and pooled, with its binomial
  95 % interval (Clopper-Pearson); an interval with no end (not identifiable) is counted apart. ``--workers``
  fits experiments in that many processes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import time

import numpy as np
from scipy.stats import beta

from pbrlab import config, get_scenario
from pbrlab.fit import estimate
from pbrlab.fit.synthetic import simulated_experiment
from pbrlab.models import PlantParams, TakacheModel

TS = 0.1
BASE = PlantParams()
TRUE = dataclasses.replace(BASE, K=1.3 * BASE.K, Phi=0.8 * BASE.Phi, J_resp=1.2 * BASE.J_resp)
LEVELS = (0.02, 0.06, 0.03, 0.08, 0.01, 0.05, 0.04, 0.07, 0.02, 0.05)


def experiment(n: int, seed: int):
    """The experiment of ``n`` intervals and noise seed ``seed`` (module docstring)."""
    t = TS * np.arange(n)
    D = np.array(LEVELS)[(t // 5.0).astype(int) % len(LEVELS)]
    q0 = get_scenario("daylight").light(t % 50.0)
    return simulated_experiment(D, q0, 0.3, plant=TakacheModel(TRUE), Ts=TS, noise=0.01, seed=seed,
                                name=f"seed{seed}")


def timed(fn):
    """(wall s, CPU s, result) of one call."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def cover_one(job: tuple[int, int, tuple[str, ...]]) -> dict:
    """Fit experiment ``seed``; which intervals hold the truth (None: an interval without an end)."""
    n, seed, names = job
    w, c, r = timed(lambda: estimate.fit(experiment(n, seed), "takache", names))
    return {"seed": seed, "wall": w, "cpu": c,
            "covers": {k: None if r.intervals[k] is None else bool(r.intervals[k][0] <= getattr(TRUE, k)
                                                                   <= r.intervals[k][1]) for k in names}}


def share(hits: int, total: int) -> tuple[float, float, float]:
    """hits / total and its Clopper-Pearson 95 % interval."""
    lo = beta.ppf(0.025, hits, total - hits + 1) if hits > 0 else 0.0
    hi = beta.ppf(0.975, hits + 1, total - hits) if hits < total else 1.0
    return hits / total, float(lo), float(hi)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=500, help="intervals of the timed experiment (Ts = 0.1 h)")
    ap.add_argument("--params", default="K,Phi,J_resp,K_R", help="parameters of the timed fit")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--coverage", type=int, default=200, help="simulated experiments (0: no coverage)")
    ap.add_argument("--cover-params", default="K,Phi,J_resp")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="noise seed of the first experiment")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    names = tuple(args.params.split(","))
    out: dict = {"samples": args.samples, "params": names}
    exp = experiment(args.samples, args.seed)  # numba compiled here, outside the timings
    estimate.fit(exp, "takache", names[:1], starts=1, profiles=False)  # and CasADi/IPOPT loaded
    print(f"one fit of {args.samples + 1} samples, {len(names)} parameters ({', '.join(names)}), "
          f"{config.get('fit.starts')} starts")
    for profiles in (False, True):
        runs = [timed(lambda p=profiles: estimate.fit(exp, "takache", names, profiles=p)) for _ in range(args.repeat)]
        wall, cpu, r = min(runs, key=lambda x: x[0])
        key = "with profiles" if profiles else "without profiles"
        out[key] = {"wall_s": wall, "cpu_s": cpu}
        print(f"  {key:17s}: {wall:6.2f} s wall, {cpu:6.2f} s CPU   (goal < 10 s)")
    shown = {k: "no interval" if v is None else f"{v[0]:.4g}..{v[1]:.4g}" for k, v in r.intervals.items()}
    print("  fit: " + ", ".join(f"{k} = {r.values[k]:.4g} [{shown[k]}]" for k in names) + f", sigma = {r.sigma:.4g}")
    if args.coverage > 0:
        cover = tuple(args.cover_params.split(","))
        jobs = [(args.samples, args.seed + i, cover) for i in range(args.coverage)]
        start = time.perf_counter()
        if args.workers > 1:
            with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
                res = pool.map(cover_one, jobs, chunksize=1)
        else:
            res = [cover_one(j) for j in jobs]
        total = time.perf_counter() - start
        print(f"\ncoverage of the 95 % profile intervals over {args.coverage} experiments "
              f"({total:.1f} s, {np.mean([x['wall'] for x in res]):.2f} s wall per fit, {args.workers} workers; "
              "goal 90-98 %)")
        pooled = [0, 0]
        out["coverage"] = {"experiments": args.coverage, "seconds": total, "per_fit_s": [x["wall"] for x in res]}
        for k in cover:
            got = [x["covers"][k] for x in res]
            closed = [g for g in got if g is not None]
            hits = sum(closed)
            pooled[0] += hits
            pooled[1] += len(closed)
            s, lo, hi = share(hits, len(closed)) if closed else (float("nan"),) * 3
            out["coverage"][k] = {"share": s, "ci": [lo, hi], "no_interval": len(got) - len(closed)}
            print(f"  {k:8s}: {100 * s:5.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %), "
                  f"{len(got) - len(closed)} without an interval")
        s, lo, hi = share(*pooled) if pooled[1] else (float("nan"),) * 3
        out["coverage"]["pooled"] = {"share": s, "ci": [lo, hi]}
        print(f"  pooled  : {100 * s:5.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
