"""CPU cost of a vector env-step with an LED and with sensors, side by side with the plain env.

Run:  python benchmarks/bench_gym_led.py [--envs 2000] [--steps 100] [--repeat 5]

Workload: :class:`pbrlab.interop.gym_vector.PBRVectorEnv` of ``--envs`` reactors on ``light-step`` (1 % noise),
stepped in this thread (``parallel=False``, numba's threads set to 1), a constant action (D = 0.03 h^-1, and
300 µmol m^-2 s^-1 of LED light where there is an LED): ``plain`` (the env as it always was), ``led``
(``led=LightBounds()``: the LED's lanes, its clip and the incident light) and ``led+sensors`` (both sensors as
well: the compiled G(L) and oxygen rate on each reactor's packed plant, their noise). Each mode is timed
``--repeat`` times in turn, CPU time (``time.process_time``) of ``--steps`` steps after a warm-up, the best kept;
the ratios to ``plain`` are those of one run (a shared machine is noisy).
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from pbrlab.control import LightBounds
from pbrlab.interop.gym import EnvRanges
from pbrlab.interop.gym_vector import PBRVectorEnv

MODES = ("plain", "led", "led+sensors")


def _env(mode: str, N: int) -> tuple[PBRVectorEnv, np.ndarray]:
    kw: dict = {"led": LightBounds()} if "led" in mode else {}
    if "sensors" in mode:
        kw["sensors"] = ("light_back", "oxygen_rate")
    env = PBRVectorEnv(num_envs=N, ranges=EnvRanges(scenarios=("light-step",), noise=(0.01, 0.01)), parallel=False,
                       **kw)
    env.reset(seed=0)
    action = np.tile([0.03, 300.0], (N, 1)) if "led" in mode else np.full((N, 1), 0.03)
    return env, action


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    numba.set_num_threads(1)
    envs = {m: _env(m, args.envs) for m in MODES}
    for env, a in envs.values():  # compile and warm up
        for _ in range(20):
            env.step(a)
    best = dict.fromkeys(MODES, float("inf"))
    for _ in range(args.repeat):
        for m, (env, a) in envs.items():
            t = time.process_time()
            for _ in range(args.steps):
                env.step(a)
            best[m] = min(best[m], time.process_time() - t)
    print(f"N = {args.envs} reactors, {args.steps} steps, best of {args.repeat}, 1 thread")
    print(f"{'mode':<14}{'ns CPU / env-step':>20}{'/ plain':>10}")
    for m in MODES:
        ns = best[m] / (args.steps * args.envs) * 1e9
        print(f"{m:<14}{ns:>20.1f}{best[m] / best['plain']:>10.2f}")


if __name__ == "__main__":
    main()
