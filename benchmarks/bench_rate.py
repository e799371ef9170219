"""Rate evaluations per second: closed form vs 64-point Gauss-Legendre vs scipy quad.

Run:  python benchmarks/bench_rate.py [N]     (default N = 10^6 pairs)

All three are timed in one run on the same random (X, q0) pairs, X in [0.01, 5] kg m^-3,
q0 in [50, 1500] µmol m^-2 s^-1; accuracy is measured against quad (epsrel 1e-13) on a
subset, and separately on 100 dense cultures, X in [5, 50] kg m^-3. The figures are
ratios measured side by side: the machine is shared and noisy.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

from pbrlab import TakacheModel


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(n: int = 1_000_000) -> None:
    m = TakacheModel()
    rng = np.random.default_rng(0)
    X = rng.uniform(0.01, 5.0, n)
    q0 = rng.uniform(50.0, 1500.0, n)

    t_cf, cf = best_of(lambda: m.mean_oxygen_rate(X, q0))

    def gauss_chunked():
        out = np.empty(n)
        for i in range(0, n, 20_000):
            out[i:i + 20_000] = m.mean_oxygen_rate_quadrature(X[i:i + 20_000], q0[i:i + 20_000], "gauss", 64)
        return out

    t_gl, gl = best_of(gauss_chunked, repeat=1)
    k = 300
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_q, ref = best_of(lambda: m.mean_oxygen_rate_quadrature(X[:k], q0[:k], "quad"), repeat=1)
    err_cf = np.max(np.abs(cf[:k] / ref - 1))
    err_gl = np.max(np.abs(gl[:k] / ref - 1))
    # dense cultures, where the light is confined to a thin layer and fixed nodes miss it
    Xd, qd = rng.uniform(5.0, 50.0, 100), rng.uniform(50.0, 1500.0, 100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_d = m.mean_oxygen_rate_quadrature(Xd, qd, "quad")
    dense = {"closed form": np.max(np.abs(m.mean_oxygen_rate(Xd, qd) / ref_d - 1)),
             "Gauss-Legendre 64": np.max(np.abs(m.mean_oxygen_rate_quadrature(Xd, qd, "gauss", 64) / ref_d - 1))}
    rows = [("closed form", n / t_cf, err_cf), ("Gauss-Legendre 64", n / t_gl, err_gl),
            ("scipy quad", k / t_q, 0.0)]
    print(f"{n} (X, q0) pairs; accuracy vs quad (epsrel 1e-13) on {k} of them")
    print(f"{'method':<20}{'evals/s':>14}{'max rel err':>14}{'  (X in 5..50)':>15}{'speed vs GL64':>15}")
    for name, rate, err in rows:
        d = f"{dense[name]:15.1e}" if name in dense else f"{'':15}"
        print(f"{name:<20}{rate:14.3e}{err:14.1e}{d}{rate / rows[1][1]:14.3g}x")


if __name__ == "__main__":
    main(int(float(sys.argv[1])) if len(sys.argv) > 1 else 1_000_000)
