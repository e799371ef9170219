"""The compiled loop with its dispatch generated from the registered laws, against a base tree, side by side.

Run:  python benchmarks/bench_laws.py --base REV [--runs 4000] [--rounds 2]

REV is a git revision of this repository (e.g. the commit before the laws); its ``pbrlab/`` is exported
to a temporary folder and imported from there. Workload: ``--runs`` light-step runs (Ts 0.1 h), half
model-free, half model-based, 1 % noise, seed i for run i, metrics only (``simulate_batch``). Each tree
runs in a fresh process, ``--rounds`` times alternating; each process compiles (or loads) numba first and
keeps the best of 3 calls. Printed: the wall time per tree and whether both give the same IAE sum (the
engines must agree bit for bit). The machine may be shared and noisy: compare the figures of one run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = r"""
import sys, time
import numpy as np
from pbrlab.batch import simulate_batch
N = int(sys.argv[1])
runs = {"controller": np.array(["model-free"] * (N // 2) + ["model-based"] * (N - N // 2)),
        "seed": np.arange(N), "noise": np.full(N, 0.01)}
simulate_batch({k: v[:16] for k, v in runs.items()})
best = 1e9
for _ in range(3):
    w0 = time.perf_counter()
    r = simulate_batch(runs)
    best = min(best, time.perf_counter() - w0)
print(f"{best:.4f} {float(np.sum(r.metrics['IAE'])).hex()}")
"""


def _export(rev: str, folder: str) -> None:
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "pbrlab"], check=True,
                             capture_output=True).stdout
    path = os.path.join(folder, "base.tar")
    Path(path).write_bytes(archive)
    with tarfile.open(path) as tar:
        tar.extractall(folder, filter="data")


def _time(pythonpath: str | None, runs: int) -> tuple[float, str]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    out = subprocess.run([sys.executable, "-c", CHILD, str(runs)], env=env, check=True, capture_output=True,
                         text=True, cwd=tempfile.gettempdir()).stdout.split()
    return float(out[0]), out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="git revision of the base tree")
    ap.add_argument("--runs", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        _export(a.base, folder)
        times: dict[str, list[float]] = {"base": [], "this tree": []}
        sums: dict[str, str] = {}
        for _ in range(a.rounds):
            for name, path in (("base", folder), ("this tree", None)):
                t, s = _time(path, a.runs)
                times[name].append(t)
                sums[name] = s
        for name, ts in times.items():
            print(f"{name:>10}: best {min(ts):.3f} s for {a.runs} runs ({', '.join(f'{t:.3f}' for t in ts)})")
        print(f"ratio base / this tree: {min(times['base']) / min(times['this tree']):.2f}x; "
              f"same IAE sum bit for bit: {sums['base'] == sums['this tree']}")


if __name__ == "__main__":
    main()
