"""The adaptive economic MPC against the non-adaptive one, on the same seeds, as shares of the dynamic optimum.

Run:  python benchmarks/bench_adaptive.py [--seeds 20] [--workers 2] [--models simplified:0.07,takache:+30]

Case: ``daylight`` (50 h, Ts = 0.1 h = 360 s), 1 % measurement noise, the settings of ``pbrlab study economic``
(24 h horizon, re-solved every 5 samples, one RK4 substep per interval of the prediction). Models the MPCs
predict with (the plant is always Table 1): the simplified model of Table 2 at mu0 = 0.07, 0.14, 0.21 h^-1
(``simplified:MU0``), and the Takache model with K and Phi both off by +-30 % (``takache:+30``,
``takache:-30``). For each model and seed, one closed loop of :class:`pbrlab.optimal.mpc.EconomicMPC`
(growth bias) and one of :class:`pbrlab.optimal.adaptive.AdaptiveMPC` (its defaults: mu0, mu_r and the
first-order modifier b + b1 (X - X_c) of the growth rate for the simplified model, K, Phi for the Takache
model) on the same noise.

Printed per run: net production as a share of the dynamic optimum (:func:`pbrlab.optimal.solve` on the
same grid) [%], the pump movement (total variation of D [h^-1]), the lowest X after t = 0 [kg m^-3],
the samples whose move before the clip (IPOPT's own value, within its bound relaxation) left the
bounds, solve time per solving step mean / max [s], failed steps, the estimator's alarms and the
final estimates. Then, per model over the seeds: mean +- sd (ddof 1) and min of both shares, the mean
and the worst seed of the difference (adaptive - non-adaptive) [points], and the goals (>= 97 %, never
below on average, no seed more than 1 point below, no washout, D within bounds, solve time < Ts / 4).
No dither is added: the MPC's own moves are the only excitation, and their pump movement is printed beside
the non-adaptive MPC's. With the modifier, its final slope b1 is printed with the estimates.
The machine may be shared: compare times from one run only.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import NoReturn

import numpy as np

from pbrlab import SimplifiedModel, TakacheModel, get_scenario, simulate
from pbrlab.metrics import WASHOUT_X
from pbrlab.models import PlantParams
from pbrlab.optimal import evaluate, make_problem, solve
from pbrlab.optimal.adaptive import AdaptiveMPC
from pbrlab.optimal.mpc import EconomicMPC

TS, HORIZON, EVERY, N_SUB, NOISE = 0.1, 24.0, 5, 1, 0.01
DEFAULT_MODELS = "simplified:0.07,simplified:0.14,simplified:0.21,takache:+30,takache:-30"


def fail(message: str) -> NoReturn:
    """A user's mistake: one line on stderr, exit status 2."""
    print(f"bench_adaptive: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def make_model(spec: str):
    """``simplified:MU0`` (Table 2 at mu0 [h^-1]) or ``takache:+P`` / ``takache:-P`` (K and Phi off by P %)."""
    kind, _, value = spec.partition(":")
    try:
        if kind == "simplified":
            return f"simplified mu0={float(value):g}", SimplifiedModel(mu0=float(value))
        if kind == "takache":
            f = 1.0 + float(value) / 100.0
            p = PlantParams()
            return f"takache K,Phi {float(value):+g} %", TakacheModel(K=p.K * f, Phi=p.Phi * f)
    except (TypeError, ValueError) as exc:
        fail(f"bad model {spec!r} ({exc}); use simplified:MU0 or takache:+-P")
    fail(f"unknown model {spec!r} (simplified:MU0 or takache:+-P)")


def slope_of(c) -> dict:
    """The adaptive MPC's modifier slope b1 [h^-1 (kg m^-3)^-1] as an estimate, if it has one."""
    est = getattr(c, "estimator", None)
    return {"b1": est.slope} if getattr(est, "with_slope", False) else {}


def run(args: tuple[str, int, str]) -> dict:
    """One closed loop: (model spec, seed, 'plain' or 'adaptive') -> its figures."""
    spec, seed, which = args
    label, model = make_model(spec)
    sc = get_scenario("daylight")
    if which == "plain":
        c = EconomicMPC(sc, model, Ts=TS, horizon=HORIZON, every=EVERY, n_sub=N_SUB, noise=NOISE)
    else:
        c = AdaptiveMPC(model, light=sc, Ts=TS, horizon=HORIZON, every=EVERY, n_sub=N_SUB, noise=NOISE)
    t0 = time.perf_counter()
    tr = simulate(sc, c, noise=NOISE, Ts=TS, seed=seed)
    wall = time.perf_counter() - t0
    X, H = evaluate(make_problem(sc, "net", Ts=TS), tr.D[:-1])
    raw = np.asarray(tr.extras["D_raw"], dtype=float)
    outside = int(np.sum((raw < c.bounds.D_min) | (raw > c.bounds.D_max) | ~np.isfinite(raw)))
    excess = float(np.nanmax(np.maximum(c.bounds.D_min - raw, raw - c.bounds.D_max), initial=0.0))
    return {"label": label, "seed": seed, "which": which, "net": float(H + X[-1] - X[0]),
            "tv": float(np.abs(np.diff(tr.D)).sum()), "X_min": float(tr.X[1:].min()), "outside": outside,
            "excess": max(excess, 0.0),
            "t_mean": float(np.mean(c.solve_times)), "t_max": float(np.max(c.solve_times)), "failures": c.failures,
            "alarms": getattr(c, "alarms", 0), "estimates": getattr(c, "estimates", {}) | slope_of(c), "wall": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--workers", type=int, default=1, help="processes")
    ap.add_argument("--models", default=DEFAULT_MODELS, help="comma-separated simplified:MU0 and takache:+-P")
    args = ap.parse_args()
    if args.seeds < 1 or args.workers < 1:
        fail("--seeds and --workers must be >= 1")
    specs = args.models.split(",")
    for s in specs:
        make_model(s)
    opt = solve(make_problem(get_scenario("daylight"), "net", Ts=TS)).value
    print(f"daylight 50 h, Ts = {TS:g} h = {3600 * TS:g} s, noise {NOISE:.0%}; horizon {HORIZON:g} h, re-solve every "
          f"{EVERY} samples, n_sub {N_SUB}; optimum net {opt:.6f} kg m^-3; {args.seeds} seed(s), "
          f"{args.workers} worker(s)")
    jobs = [(s, seed, w) for s in specs for seed in range(args.seeds) for w in ("plain", "adaptive")]
    t0 = time.perf_counter()
    print(f"{'model':22s} {'seed':>4s} {'MPC':>8s} {'share %':>8s} {'TV(D)':>6s} {'X_min':>6s} {'out':>3s} "
          f"{'solve mean/max [s]':>18s} {'fail':>4s} {'alarm':>5s}  estimates", flush=True)
    runs = []
    with ProcessPoolExecutor(args.workers) if args.workers > 1 else contextlib.nullcontext() as ex:
        for r in (ex.map(run, jobs) if ex is not None else map(run, jobs)):
            runs.append(r)
            est = " ".join(f"{k}={v:.4g}" for k, v in r["estimates"].items())
            print(f"{r['label']:22s} {r['seed']:4d} {r['which']:>8s} {100 * r['net'] / opt:8.2f} {r['tv']:6.2f} "
                  f"{r['X_min']:6.3f} {r['outside']:3d} {r['t_mean']:8.3f} / {r['t_max']:7.3f} {r['failures']:4d} "
                  f"{r['alarms']:5d}  {est}", flush=True)
    print(f"{len(runs)} closed loops in {time.perf_counter() - t0:.0f} s")
    print(f"\nper model over {args.seeds} seed(s); goals: adaptive >= 97 %, mean >= non-adaptive, no seed more than "
          f"1 point below it, no washout (X > {WASHOUT_X:g}), D within bounds, solve time < Ts / 4 = {900 * TS:g} s")
    ok_all = True
    for label in dict.fromkeys(r["label"] for r in runs):
        a = [r for r in runs if r["label"] == label and r["which"] == "adaptive"]
        p = [r for r in runs if r["label"] == label and r["which"] == "plain"]
        sa, sp = (np.array([100 * r["net"] / opt for r in x]) for x in (a, p))
        d = sa - sp
        sd = (lambda s: float(s.std(ddof=1)) if s.size > 1 else 0.0)
        washout = any(r["X_min"] < WASHOUT_X for r in a)
        outside = sum(r["outside"] for r in a)
        excess = max(r["excess"] for r in a)
        t_max = max(r["t_max"] for r in a)
        goals = {">=97%": sa.min() >= 97.0, "mean>=plain": d.mean() >= 0.0, "seed>-1pt": d.min() >= -1.0,
                 "no washout": not washout, "D in bounds": outside == 0, "solve<Ts/4": t_max < 900 * TS}
        ok_all &= all(goals.values())
        print(f"  {label:22s} adaptive {sa.mean():6.2f} +- {sd(sa):4.2f} (min {sa.min():6.2f}) | non-adaptive "
              f"{sp.mean():6.2f} +- {sd(sp):4.2f} (min {sp.min():6.2f}) | diff mean {d.mean():+5.2f}, worst seed "
              f"{d.min():+5.2f} points | TV(D) {np.mean([r['tv'] for r in a]):.2f} vs "
              f"{np.mean([r['tv'] for r in p]):.2f} | solve mean/max {np.mean([r['t_mean'] for r in a]):.3f} / "
              f"{t_max:.3f} s vs {np.mean([r['t_mean'] for r in p]):.3f} / {max(r['t_max'] for r in p):.3f} s | "
              f"alarms {sum(r['alarms'] for r in a)} | move before the clip outside the bounds: {outside} samples, "
              f"by at most {excess:.1e} h^-1")
        print("    goals: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in goals.items()))
    print("all goals met" if ok_all else "some goals missed")


if __name__ == "__main__":
    main()
