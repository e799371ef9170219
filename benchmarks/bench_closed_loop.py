"""Wall time of one 50 h closed loop, and of the whole `pbrlab reproduce` (compute vs plotting).

Run:  python benchmarks/bench_closed_loop.py

Goal (issue 3): the paper's part of reproduce under 10 s on a 2-core machine.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def timed(fn, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    t0 = time.perf_counter()
    from pbrlab import get_scenario, simulate
    from pbrlab.registry import KINDS

    t_import = time.perf_counter() - t0
    sc = get_scenario("light-step")
    print(f"import pbrlab: {t_import:.2f} s")
    print("one 50 h closed loop (light-step, 500 samples, 1 % noise, default tunings of pbrlab.registry), best of 3:")
    for name, kind in KINDS.items():
        print(f"  {name:<12} {timed(lambda kind=kind: simulate(sc, kind.make())):.3f} s")

    from pbrlab.report.reproduce import SWEEP_DIR, write_reproduction
    from pbrlab.study.beyond import run_beyond
    from pbrlab.study.paper import run_study

    t0 = time.perf_counter()
    study = run_study()
    t_compute = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "out"
        root.mkdir()
        t0 = time.perf_counter()
        import matplotlib  # noqa: F401  (counted with plotting)

        write_reproduction(study, root, beyond=run_beyond(root / SWEEP_DIR))
        t_plot = time.perf_counter() - t0
    n_runs = sum(len(r) for r in study.runs.values())
    print(f"pbrlab reproduce: paper study {t_compute:.2f} s ({n_runs} closed loops + setpoint map); "
          f"figures, data, report and the studies past the paper (69,300-run robustness sweep with its "
          f"Parquet store, followed setpoint) {t_plot:.2f} s; total {t_compute + t_plot:.2f} s")


if __name__ == "__main__":
    main()
