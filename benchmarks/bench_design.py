"""The D-optimal experiment against the constant-reference run: predicted half-widths beside the fit's profiles.

Run:  python benchmarks/bench_design.py [--params K,Phi,J_resp] [--hours 50] [--starts 2] [--seeds 1]

Designs the experiment (:func:`pbrlab.fit.design.design`, Table 1), prints its wall time and, per
parameter, the predicted relative 95 % half-width (from the Fisher information) under the designed and
the constant-reference D; then, for each noise seed, simulates data under each sequence (1 % noise) and
fits them (:func:`pbrlab.fit.fit`), printing the relative half-width of each profile interval (``open``
where the profile does not close: not identifiable) beside the prediction, and the fit's wall time.
One process; the machine may be shared, so compare times from one run only.
"""

from __future__ import annotations

import argparse
import time

from pbrlab.fit.design import design, simulate_design
from pbrlab.fit.estimate import fit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="K,Phi,J_resp")
    ap.add_argument("--hours", type=float, default=50.0, help="length of the experiment [h]")
    ap.add_argument("--starts", type=int, default=2, help="starts of the design")
    ap.add_argument("--seeds", type=int, default=1, help="noise seeds of the simulated data")
    a = ap.parse_args()
    t0 = time.perf_counter()
    d = design("takache", a.params.split(","), a.hours, starts=a.starts)
    print(f"design: {time.perf_counter() - t0:.1f} s, {d.segments} segments, starts {d.starts}")
    pred = {"designed": d.relative("designed"), "reference": d.relative("reference")}
    print(f"predicted widest-interval ratio (reference / designed): {d.ratio:.2f}")
    for seed in range(a.seeds):
        for which in ("designed", "reference"):
            t0 = time.perf_counter()
            res = fit([simulate_design(d, which, seed=seed)], model="takache", params=d.names, seed=seed)
            wall = time.perf_counter() - t0
            cells = []
            for k in d.names:
                iv = res.intervals[k]
                got = "open" if iv is None else f"{100 * (iv[1] - iv[0]) / 2 / d.values[k]:.2f} %"
                cells.append(f"{k} {got} (predicted {100 * pred[which][k]:.2f} %)")
            print(f"seed {seed}, {which:>9}: " + ", ".join(cells) + f"; fit {wall:.1f} s")


if __name__ == "__main__":
    main()
