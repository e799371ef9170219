"""The dynamic optimum of productivity on ``daylight`` (50 h, Ts = 0.1 h, 500 intervals), and its solve times.

Run:  python benchmarks/bench_optimal.py [--scenario daylight] [--Ts 0.1]

Prints :func:`pbrlab.optimal.compare`: the optimum of each problem by multiple shooting (CasADi,
IPOPT, exact Hessian), the independent cross-check (single shooting, discrete adjoint, L-BFGS-B)
from constant first guesses D = 0.1, 0 and 0.25 h^-1 and from the greedy follower's D, their
agreement, the replay error through ``pbrlab.simulate`` (noise 0), the net production of every
policy beside the bound int P*(q0(t)) dt, the structure of the optimal policy, and the wall-clock
time of every solve (one process; the machine may be shared, so compare times from one run).
"""

from __future__ import annotations

import argparse
import time

from pbrlab.optimal import compare


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="daylight")
    ap.add_argument("--Ts", type=float, default=0.1, help="sampling period [h]")
    args = ap.parse_args()
    start = time.perf_counter()
    c = compare(args.scenario, Ts=args.Ts)
    total = time.perf_counter() - start
    print(f"scenario {c.scenario}, Ts = {args.Ts:g} h")
    print("\nproblem     value [kg m^-3]  per day [kg m^-3 d^-1]  X(0)    X(T)    IPOPT it  time [s]  "
          "adjoint/IPOPT - 1 (max of guesses)  replay error")
    for k, o in c.optima.items():
        print(f"{k:10s}  {o.value:.10f}     {o.per_day:.6f}               {o.X[0]:.4f}  {o.X[-1]:.4f}  "
              f"{o.iterations:8d}  {o.solve_time:8.2f}  {c.agreement[k]:.2e}                            "
              f"{c.replay_error[k]:.1e}")
        for i, chk in enumerate(c.checks[k]):
            print(f"    adjoint guess #{i}: {chk.value:.10f}  {chk.iterations:6d} it  {chk.solve_time:7.2f} s  "
                  f"{chk.status}")
    print("\nnet production over the horizon [kg m^-3] and share of the bound int P*(q0(t)) dt")
    for k, v in c.net.items():
        print(f"  {k:14s} {v:.6f}  {100 * c.share_of_bound[k]:6.2f} %")
    print(f"  best constant X = {c.best_constant_X:.4f} kg m^-3")
    s = c.structure
    print("\nstructure of the net optimum: hours at " + ", ".join(f"{k} {v:.1f} h" for k, v in s["hours"].items()))
    for a, b, kind in s["arcs"]:
        print(f"  {a:5.1f} - {b:5.1f} h  {kind}")
    print(f"  on the arc |X - X*(q0(t))| / X*: median {s['arc_gap'][0]:.1e}, max {s['arc_gap'][1]:.1e}")
    print(f"\ntotal {total:.1f} s (numba and CasADi set-up included)")


if __name__ == "__main__":
    main()
