"""Solve time per step of the economic MPC on ``daylight`` (50 h, Ts = 0.1 h), next to the sampling period.

Run:  python benchmarks/bench_mpc.py [--seeds 1] [--horizon 24] [--every 5] [--n-sub 1] [--models plant,0.14]

For each model (the plant, Table 1, or the simplified model of Table 2 at mu0 [h^-1]) and seed, one
closed loop of :class:`pbrlab.optimal.mpc.EconomicMPC` under 1 % noise; prints the solving steps, the
cold retries of failed warm starts, the failures and time-outs, the wall-clock solve time per solving
step (mean, max; a retry counts in its step) [s] beside Ts [s] and the time limit of one IPOPT call [s],
and the net production as a share of the dynamic optimum (:func:`pbrlab.optimal.solve`); then one
line per model over all its seeds. One process; the machine may be shared, so compare times from one
run only.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pbrlab import SimplifiedModel, TakacheModel, get_scenario, simulate
from pbrlab.optimal import evaluate, make_problem, solve
from pbrlab.optimal.mpc import EconomicMPC


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--horizon", type=float, default=24.0, help="MPC horizon [h]")
    ap.add_argument("--every", type=int, default=5, help="re-solve every this many samples")
    ap.add_argument("--n-sub", type=int, default=1, help="RK4 substeps per interval of the prediction")
    ap.add_argument("--Ts", type=float, default=0.1, help="sampling period [h]")
    ap.add_argument("--models", default="plant,0.07,0.14,0.21", help="plant and/or mu0 values of the simplified model")
    args = ap.parse_args()
    sc = get_scenario("daylight")
    pr = make_problem(sc, "net", Ts=args.Ts)
    opt = solve(pr)
    print(f"daylight 50 h, Ts = {args.Ts:g} h = {3600 * args.Ts:g} s; horizon {args.horizon:g} h, re-solve every "
          f"{args.every} samples, n_sub {args.n_sub}; optimum net {opt.value:.6f} kg m^-3 ({opt.solve_time:.1f} s)")
    head = ("model                 seed  solves  retries  failures  timeouts  solve/step mean [s]  max [s]  Ts [s]"
            "  limit [s]  share [%]  run [s]")
    print(head)
    summary = []
    for m in args.models.split(","):
        model = TakacheModel() if m == "plant" else SimplifiedModel(mu0=float(m))
        label = "plant" if m == "plant" else f"simplified mu0={float(m):g}"
        times, counts = [], np.zeros(4, dtype=int)
        for seed in range(args.seeds):
            c = EconomicMPC(sc, model, Ts=args.Ts, horizon=args.horizon, every=args.every, n_sub=args.n_sub)
            t0 = time.perf_counter()
            tr = simulate(sc, c, noise=0.01, seed=seed, Ts=args.Ts)
            wall = time.perf_counter() - t0
            X, H = evaluate(pr, tr.D[:-1])
            times += c.solve_times
            counts += (c.solves, c.retries, c.failures, c.timeouts)
            print(f"{label:20s}  {seed:4d}  {c.solves:6d}  {c.retries:7d}  {c.failures:8d}  {c.timeouts:8d}  "
                  f"{np.mean(c.solve_times):19.3f}  {np.max(c.solve_times):7.3f}  {3600 * args.Ts:6g}  "
                  f"{c.time_limit:9g}  {100 * (H + X[-1] - X[0]) / opt.value:9.2f}  {wall:7.1f}")
        summary.append((label, counts, float(np.mean(times)), float(np.max(times))))
    print(f"per model over {args.seeds} seed(s): solve time per solving step, mean / max, next to Ts = "
          f"{3600 * args.Ts:g} s")
    for label, (n, r, f, to), mean, mx in summary:
        print(f"  {label:20s}  {mean:.3f} / {mx:.3f} s  (Ts {3600 * args.Ts:g} s; {n} solves, {r} cold retries, "
              f"{f} failures, {to} time-outs)")


if __name__ == "__main__":
    main()
