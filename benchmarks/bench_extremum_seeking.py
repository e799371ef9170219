"""The model-free productivity optimizer on 10 days of ``daylight``: its share of the periodic optimum per day.

Run:  python benchmarks/bench_extremum_seeking.py [--seeds 20] [--days 10] [--first 3] [--noise 0.01]
                                                  [--reference 0.175] [--plant FIELD=VALUE] [--q-scale 1000]

On ``daylight`` run for ``--days`` days (Ts = 0.1 h) the net production of days ``--first`` to the last,
harvest plus the biomass gained, [kg m^-3], is set beside that many days of the periodic 24 h optimum
(:func:`pbrlab.optimal.solve` of the ``"periodic"`` problem: its harvest per day). Each policy's net
production is the RK4 quadrature of the plant (Table 1) under the D it applied
(:func:`pbrlab.optimal.evaluate`, as in :mod:`pbrlab.study.economic`), from the start of the run to the
end of each day, so that a day's share is the difference of two of them. Printed, on the same run:

``--reference`` is the reference [kg m^-3] of the scenario, the optimizer's starting point (the iP holds it);
``--plant K=84`` runs a plant of Table 1 with one parameter changed (the optimum, the constant X held and
the closed loops all on that plant); ``--q-scale`` the optimizer's light scale [µmol m^-2 s^-1].

* the extremum-seeking optimizer (:mod:`pbrlab.control.extremum_seeking`, default tunings), closed loop
  under the noise, one run per seed: mean and min over the seeds of the share over the days, then each
  day's mean and min, and the optimizer's setpoint at the end of each day (midnight, mean over the seeds);
* the iP at the paper's constant reference 0.175 kg m^-3, closed loop, the same seeds;
* holding the best constant X (the one of the most production over the days, found by
  ``scipy.optimize.minimize_scalar`` over :func:`pbrlab.optimal.hold`) and holding X = 0.175 kg m^-3
  (the paper's setpoint), both noise-free with perfect knowledge of the plant.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from scipy.optimize import minimize_scalar

from pbrlab import TakacheModel, get_scenario
from pbrlab.batch import simulate_batch
from pbrlab.optimal import evaluate, hold, make_problem, solve
from pbrlab.scenarios import StepProfile

NAME = "extremum-seeking"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--days", type=int, default=10)
    ap.add_argument("--first", type=int, default=3, help="first day counted (1 is the first day of the run)")
    ap.add_argument("--noise", type=float, default=0.01, help="measurement noise, a fraction of X")
    ap.add_argument("--reference", type=float, default=0.175, help="the scenario's reference [kg m^-3]")
    ap.add_argument("--plant", default=None, help="FIELD=VALUE: one parameter of Table 1 changed")
    ap.add_argument("--q-scale", type=float, default=None, help="the optimizer's q_scale [µmol m^-2 s^-1]")
    args = ap.parse_args()
    if not 1 <= args.first <= args.days:
        ap.error("need 1 <= --first <= --days")
    changed = {}
    if args.plant:
        field, _, value = args.plant.partition("=")
        changed = {field: float(value)}
    plant = TakacheModel(**changed)
    base = dataclasses.replace(get_scenario("daylight"), reference=StepProfile((args.reference,)))
    sc = dataclasses.replace(base, duration=24.0 * args.days)
    start = time.perf_counter()
    periodic = solve(make_problem(base, "periodic", plant=plant))
    per_day = periodic.per_day
    ends = [make_problem(dataclasses.replace(sc, duration=24.0 * d), "net", plant=plant)
            for d in range(1, args.days + 1)]
    pr = ends[-1]
    print(f"daylight, {args.days} days, reference {args.reference:g} kg m^-3, plant {changed or 'Table 1'}, "
          f"q_scale {args.q_scale or 'default'}")
    print(f"Ts = {pr.Ts:g} h, noise {args.noise:g}, {args.seeds} seeds; periodic optimum "
          f"{per_day:.6f} kg m^-3 per day (IPOPT, {time.perf_counter() - start:.1f} s); counted: days {args.first} "
          f"to {args.days}")

    def produced(D: np.ndarray) -> np.ndarray:
        """Net production from t = 0 to the end of each day [kg m^-3] under D [h^-1]."""
        out = []
        for p in ends:
            X, H = evaluate(p, D[:p.n])
            out.append(H + X[-1] - X[0])
        return np.array(out)

    def shares(D: np.ndarray) -> tuple[float, np.ndarray]:
        """Share of the optimum over the counted days, and of each day."""
        net = np.concatenate([[0.0], produced(D)])
        daily = np.diff(net) / per_day
        return float((net[-1] - net[args.first - 1]) / ((args.days - args.first + 1) * per_day)), daily

    start = time.perf_counter()
    n = args.seeds
    res = simulate_batch({"controller": [NAME] * n + ["model-free"] * n, "seed": np.tile(np.arange(n), 2),
                          "noise": np.full(2 * n, args.noise),
                          **{f"plant.{k}": np.full(2 * n, v) for k, v in changed.items()},
                          **({"q_scale": np.full(2 * n, args.q_scale)} if args.q_scale else {})}, sc, record=True)
    wall = time.perf_counter() - start
    es = [shares(res.D[i][:-1]) for i in range(n)]
    ip = [shares(res.D[n + i][:-1]) for i in range(n)]
    es_total = np.array([s for s, _ in es])
    ip_total = np.array([s for s, _ in ip])
    best = minimize_scalar(lambda x: -shares(hold(pr, x))[0], bounds=(0.05, 0.8), method="bounded",
                           options={"xatol": 1e-7})
    paper = shares(hold(pr, 0.175))[0]
    print(f"\n{2 * n} closed loops of {pr.n} samples in {wall:.1f} s (batch engine)")
    print(f"\nshare of the periodic optimum per day over days {args.first}-{args.days} [%]      mean     min")
    for label, v in (("extremum seeking (model-free), closed loop", es_total),
                     (f"iP at {args.reference:g} kg m^-3, closed loop", ip_total)):
        print(f"  {label:50s}  {100 * v.mean():7.2f} {100 * v.min():7.2f}")
    print(f"  best constant X = {best.x:.4f} kg m^-3, held exactly     {100 * -best.fun:7.2f}")
    print(f"  X = 0.175 kg m^-3 (the paper's), held exactly       {100 * paper:7.2f}")
    if args.reference != 0.175:
        print("  (the iP holds the scenario's reference, not 0.175)")
    daily = np.array([d for _, d in es])
    print("\nextremum seeking, each day:  day  share mean [%]  min [%]  setpoint at its end [kg m^-3] (mean)")
    for d in range(args.days):
        k = min(int(round(24.0 * (d + 1) / pr.Ts)), pr.n)
        sp = np.mean([res.trajectory(i).extras["setpoint"][k] for i in range(n)])
        print(f"{'':29s}{d + 1:3d}  {100 * daily[:, d].mean():14.2f}  {100 * daily[:, d].min():7.2f}  {sp:.4f}")


if __name__ == "__main__":
    main()
