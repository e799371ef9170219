"""Throughput of the vector environment against Gymnasium's SyncVectorEnv and the batch engine, side by side.

Run:  python benchmarks/bench_gym.py [--envs 10000] [--steps 1000] [--sync-envs 100] [--sync-steps 100]
                                     [--repeat 3] [--threads N] [--json]

Workload: reactors of ``light-step`` (50 h at Ts = 0.1 h: 500 steps an episode), 1 % noise, K drawn
uniformly in [100, 140] µmol m^-2 s^-1 per episode (``EnvRanges`` below), a constant action D = 0.03 h^-1
(no policy cost on either side; the culture never washes out, so every episode runs its 500 steps).

* **vector env**: :class:`pbrlab.interop.gym_vector.PBRVectorEnv` with ``--envs`` reactors, ``--steps``
  steps after a warm-up (the autoresets at the end of each episode included);
* **SyncVectorEnv**: ``gymnasium.vector.SyncVectorEnv`` over ``--sync-envs`` copies of
  :class:`pbrlab.interop.gym.PBREnv` (the same plant step and draws, one reactor per call), ``--sync-steps``
  steps; its rate per env-step does not depend on the number of copies, so fewer are timed;
* **batch engine**: :func:`pbrlab.batch.simulate_batch` on ``--envs`` model-free runs of the same scenario
  and the same K draws (controller, noise and figures in the compiled loop), counted as plant steps =
  runs x sample intervals (500 per run).

Each is timed ``--repeat`` times, alternating, and the best kept; numba is compiled first. Goal (issue
11): vector env within 3x of the engine's plant steps per second; the ratio to the SyncVectorEnv is
printed as measured (no goal is claimed for it). The machine may be shared and noisy: compare the ratios
of one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium
import numba
import numpy as np

from pbrlab.batch import simulate_batch
from pbrlab.interop.gym import EnvRanges, PBREnv
from pbrlab.interop.gym_vector import PBRVectorEnv

if str(Path(__file__).resolve().parent) not in sys.path:  # also when loaded by path (the smoke test)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from procstats import best_of  # noqa: E402  (next to this script)

SCENARIO = "light-step"
RANGES = EnvRanges(scenarios=(SCENARIO,), noise=(0.01, 0.01), plant=(("K", 100.0, 140.0),))
ACTION = 0.03
"""Constant dilution rate of the workload [h^-1]."""
GOAL_ENGINE, GOAL_SYNC = 3.0, 100.0


def vector_rate(n_envs: int, steps: int) -> float:
    """Env-steps per second of PBRVectorEnv (after a reset and one warm-up step)."""
    env = PBRVectorEnv(n_envs, ranges=RANGES)
    env.reset(seed=0)
    a = np.full((n_envs, 1), ACTION)
    env.step(a)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return n_envs * steps / (time.perf_counter() - t0)


def sync_rate(n_envs: int, steps: int) -> float:
    """Env-steps per second of gymnasium's SyncVectorEnv over n_envs PBREnv."""
    env = gymnasium.vector.SyncVectorEnv([lambda: PBREnv(ranges=RANGES) for _ in range(n_envs)])
    env.reset(seed=0)
    a = np.full((n_envs, 1), ACTION)
    env.step(a)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    env.close()
    return n_envs * steps / (time.perf_counter() - t0)


def engine_rate(n_runs: int) -> float:
    """Plant steps per second of simulate_batch (runs x sample intervals)."""
    K = np.random.default_rng(0).uniform(100.0, 140.0, n_runs)
    runs = {"controller": np.full(n_runs, "model-free"), "seed": np.arange(n_runs), "noise": np.full(n_runs, 0.01),
            "plant.K": K}
    t0 = time.perf_counter()
    res = simulate_batch(runs, SCENARIO, Ts=0.1)
    dt = time.perf_counter() - t0
    return n_runs * (res.t.size - 1) / dt


def main(argv: list[str] | None = None) -> dict[str, float]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--sync-envs", type=int, default=100)
    ap.add_argument("--sync-steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: numba's)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.threads:
        numba.set_num_threads(a.threads)
    t0 = time.perf_counter()
    vector_rate(8, 2), sync_rate(2, 2), engine_rate(8)  # compile (or load the cache)
    warm = time.perf_counter() - t0
    best = {"vector": 0.0, "sync": 0.0, "engine": 0.0}
    for _ in range(max(1, a.repeat)):  # alternate, keep the best of each
        best["vector"] = max(best["vector"], best_of(lambda: vector_rate(a.envs, a.steps), 1)[1])
        best["sync"] = max(best["sync"], best_of(lambda: sync_rate(a.sync_envs, a.sync_steps), 1)[1])
        best["engine"] = max(best["engine"], best_of(lambda: engine_rate(a.envs), 1)[1])
    out = {"envs": a.envs, "threads": numba.get_num_threads(), "warm_up_s": warm,
           "vector_env_steps_per_s": best["vector"], "sync_env_steps_per_s": best["sync"],
           "engine_plant_steps_per_s": best["engine"], "engine_over_vector": best["engine"] / best["vector"],
           "vector_over_sync": best["vector"] / best["sync"]}
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"N = {a.envs} reactors, {SCENARIO}, numba threads = {out['threads']} (warm-up {warm:.1f} s)")
        print(f"{'method':<34}{'steps/s':>14}")
        print(f"{'PBRVectorEnv (env-steps)':<34}{best['vector']:>14.3e}")
        print(f"{'SyncVectorEnv x PBREnv (env-steps)':<34}{best['sync']:>14.3e}")
        print(f"{'simulate_batch (plant steps)':<34}{best['engine']:>14.3e}")
        print(f"engine / vector env = {out['engine_over_vector']:.2f} (goal <= {GOAL_ENGINE:g}); "
              f"vector env / SyncVectorEnv = {out['vector_over_sync']:.0f} (goal >= {GOAL_SYNC:g})")
    return out


if __name__ == "__main__":
    main()
