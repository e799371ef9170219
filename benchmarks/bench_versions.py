"""Two source trees side by side: a base (``--base REV`` or ``--base DIR``) against the tree that holds this script.

Run:  python benchmarks/bench_versions.py --base fbf2313 [--rounds 5] [--pairs 1e6] [--runs 10000] [--json]

The base is a commit of this repository (``git archive`` of it is unpacked once into the temporary
folder, ``pbrlab-bench-base-<commit>``, and reused by later runs with its compile cache) or a
checkout DIR of the commit to compare with (issue 15: fbf2313, before the redesign). Every
measurement runs in a fresh interpreter (this one, ``sys.executable``) with ``PYTHONPATH=<tree>``,
which checks that ``pbrlab`` was imported from that tree. One warm-up process per tree and
measurement fills numba's compile cache and the bytecode caches first (its figures are printed
apart, as "first process"); then ``--rounds`` rounds alternate the trees (base first in even
rounds, current first in odd ones), and the table gives each figure's median over the rounds,
its range, and the ratio current/base of the medians, called better or worse only where the
two ranges do not overlap. Measured, each in its own process:

* ``simulate``: ``import pbrlab`` [s]; the first ``simulate(get_scenario("light-step"),
  ModelFreeController(), seed=0)`` of the process (compile cache warm) [s], and the CPU time of
  the process up to its end; the same call repeated (best of 3) [s];
* ``rate``: ``TakacheModel().growth_rate(X, q0)`` on ``--pairs`` random pairs (as
  ``bench_rate.py``: X in [0.01, 5] kg m^-3, q0 in [50, 1500] µmol m^-2 s^-1), evaluations/s
  (best of 3) and CPU time per evaluation;
* ``batch``: ``pbrlab.batch.simulate_batch`` on ``--runs`` runs of ``light-step`` (model-free
  and model-based alternating, 1 % noise, seed i, metrics only; one call after a 2-run
  warm-up), runs/s (wall), the CPU time of the call (user + system of all numba's threads) and
  the peak RSS of the process [MiB].

The import time is the median over all processes. ``import + first simulate`` is the figure to
compare for the start-up of a process: fbf2313 loads numba and its compiled functions at import,
the current tree when a compiled function is first needed. The answers are compared too: the largest
relative difference between the trees of the growth rates, of the simulated X and of the batch
IAE and final X (0 when nothing changed). Only public names that both trees have are used.
The machine may be shared and noisy: the ratios, measured alternately, are the figures to quote, and
the CPU times where the wall times' ranges overlap (a loaded machine stretches wall time, much less
the CPU time of a single-threaded process).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
"""The current tree: the one that holds this script."""
MEASURES = ("simulate", "rate", "batch")
SAMPLE = 1000
"""Growth rates returned per process for the comparison of answers."""


# -- inside a measuring process (PYTHONPATH=<tree>; no numpy imported before pbrlab) ---------------------------
def _child(what: str, n: int, tree: Path, kinds: Sequence[str]) -> dict:
    t0 = time.perf_counter()
    import pbrlab

    t_import = time.perf_counter() - t0
    if Path(pbrlab.__file__).resolve().parent != (tree / "pbrlab").resolve():
        raise SystemExit(f"pbrlab was imported from {pbrlab.__file__}, not from {tree}")
    sys.path.insert(0, str(HERE))
    import numpy as np
    from procstats import best_of, peak_rss_mib

    out: dict = {"import_s": t_import}
    if what == "simulate":
        from pbrlab import ModelFreeController, get_scenario, simulate

        def call():
            return simulate(get_scenario("light-step"), ModelFreeController(), seed=0)

        t0 = time.perf_counter()
        tr = call()
        out["simulate_first_s"] = time.perf_counter() - t0
        out["startup_s"] = t_import + out["simulate_first_s"]
        out["startup_cpu_s"] = time.process_time()  # CPU of the process from its start (the interpreter's too)
        out["simulate_repeat_s"] = best_of(call, 3)[0]
        out["answer"] = np.asarray(tr.X, dtype=float).tolist()
    elif what == "rate":
        m = pbrlab.TakacheModel()
        pairs = np.random.default_rng(0).uniform((0.01, 50.0), (5.0, 1500.0), (n, 2))
        X, q0 = pairs[:, 0].copy(), pairs[:, 1].copy()
        m.growth_rate(X[:8], q0[:8])
        c0 = time.process_time()
        t, r = best_of(lambda: m.growth_rate(X, q0), 3)
        out["rate_evals_per_s"] = n / t
        out["rate_cpu_ns"] = (time.process_time() - c0) / 3 / n * 1e9
        out["answer"] = np.asarray(r, dtype=float)[:SAMPLE].tolist()
    elif what == "batch":
        from pbrlab.batch import simulate_batch

        def table(N: int) -> dict:
            seed = np.arange(N)
            return {"controller": np.where(seed % 2 == 0, kinds[0], kinds[1]), "seed": seed,
                    "noise": np.full(N, 0.01)}

        simulate_batch(table(2), "light-step", 0.1)
        out["rss_after_warmup_mib"] = peak_rss_mib()
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate_batch(table(n), "light-step", 0.1)
        out["batch_runs_per_s"] = n / (time.perf_counter() - t0)
        out["batch_cpu_s"] = time.process_time() - c0
        out["batch_peak_rss_mib"] = peak_rss_mib()
        out["answer"] = np.concatenate([res.metrics["IAE"][:SAMPLE], res.metrics["X_final"][:SAMPLE]]).tolist()
    else:
        raise SystemExit(f"unknown measurement {what!r}")
    return out


# -- the comparing process -----------------------------------------------------------------------------------------
def measure(tree: Path, what: str, n: int, kinds: Sequence[str]) -> dict:
    """One measurement in a fresh interpreter with ``PYTHONPATH=tree``; its figures."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", what, str(n), str(tree), *kinds]
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(f"{what} under {tree} failed ({out.returncode}):\n{out.stderr[-4000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def max_rel_diff(a: Sequence[float], b: Sequence[float]) -> float:
    """max |a - b| / |b| over paired entries (0 where both are 0; nan where the lengths differ)."""
    if len(a) != len(b):
        return float("nan")
    worst = 0.0
    for x, y in zip(a, b):
        if x != y:
            worst = max(worst, abs(x - y) / abs(y) if y else float("inf"))
    return worst


FIGURES = (  # key, label, higher is better
    ("import_s", "import pbrlab [s]", False),
    ("simulate_first_s", "first simulate(light-step, ModelFreeController(), seed=0) of a process [s]", False),
    ("startup_s", "  import + first simulate [s]", False),
    ("startup_cpu_s", "  CPU time of the process up to the end of its first simulate [s]", False),
    ("simulate_repeat_s", "same call, repeated (best of 3) [s]", False),
    ("rate_evals_per_s", "growth_rate evaluations/s", True),
    ("rate_cpu_ns", "growth_rate CPU time per evaluation (all threads, mean of 3 calls) [ns]", False),
    ("batch_runs_per_s", "simulate_batch runs/s", True),
    ("batch_cpu_s", "simulate_batch CPU time of the call (all threads) [s]", False),
    ("batch_peak_rss_mib", "simulate_batch peak RSS [MiB]", False),
    ("rss_after_warmup_mib", "  of which after import and a 2-run warm-up [MiB]", False),
)


def summarize(rounds: dict[str, list[dict]]) -> dict[str, dict]:
    """Per figure and tree: all values, the median; and the ratio current/base of the medians."""
    out: dict[str, dict] = {}
    for key, label, better_high in FIGURES:
        vals = {tree: [r[key] for r in rs if key in r] for tree, rs in rounds.items()}
        if not all(vals.values()):
            continue
        med = {tree: statistics.median(v) for tree, v in vals.items()}
        out[key] = {"label": label, "values": vals, "median": med, "ratio": med["current"] / med["base"],
                    "higher_is_better": better_high}
    return out


def report(summary: dict[str, dict], first: dict[str, dict[str, dict]], same: dict[str, float],
           base: Path, n_rounds: int) -> str:
    """The figures as markdown."""
    lines = [f"base: {base}; current: {ROOT}; {n_rounds} alternating rounds, medians (range)", "",
             "| figure | base | current | current / base |", "|---|---|---|---|"]
    for s in summary.values():
        cells = [f"{s['median'][t]:.4g} ({min(s['values'][t]):.3g}..{max(s['values'][t]):.3g})"
                 for t in ("base", "current")]
        r, vb, vc = s["ratio"], s["values"]["base"], s["values"]["current"]
        apart = min(vc) > max(vb) if r > 1 else max(vc) < min(vb)  # the ranges do not overlap
        verdict = " (ranges overlap)" if not apart else (" (better)" if (r > 1) == s["higher_is_better"]
                                                         else " (worse)")
        lines.append(f"| {s['label']} | {cells[0]} | {cells[1]} | {r:.3g}{verdict} |")
    fp = {t: {**first[t]["simulate"], **first[t]["rate"], **first[t]["batch"]} for t in ("base", "current")}
    lines += ["", "first process of each tree (caches as found: a cold numba cache compiles here): "
              + "; ".join(f"{t}: import {fp[t]['import_s']:.2f} s, first simulate {fp[t]['simulate_first_s']:.2f} s"
                          for t in ("base", "current"))]
    lines += ["same answers (max relative difference current vs base): "
              + ", ".join(f"{k} {v:.1e}" for k, v in same.items())]
    return "\n".join(lines)


def base_tree(rev: str) -> Path:
    """The source tree of commit ``rev`` of this repository, unpacked once (``git archive``) and reused.

    Parameters
    ----------
    rev : str
        A revision git resolves to a commit (``fbf2313``, a branch, a tag).
    """
    r = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"], cwd=ROOT,
                       capture_output=True, text=True)
    if r.returncode:
        raise ValueError(f"--base {rev!r}: neither a folder nor a commit of {ROOT}")
    sha = r.stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"pbrlab-bench-base-{sha[:12]}"
    if (tree / "pbrlab" / "__init__.py").is_file():
        return tree
    archive = subprocess.run(["git", "archive", "--format=tar", sha], cwd=ROOT, capture_output=True, check=True)
    part = Path(tempfile.mkdtemp(prefix=f"{tree.name}-part-"))
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(part, filter="data")
    try:
        part.rename(tree)  # whole or not at all: a run stopped while unpacking leaves only the -part folder
    except OSError:  # another run unpacked it meanwhile
        if not (tree / "pbrlab" / "__init__.py").is_file():
            raise
    return tree


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", help="the commit to compare with (a revision of this repository, e.g. fbf2313) or a "
                   "checkout of it (required)")
    p.add_argument("--rounds", type=int, default=5, help="alternating rounds (default 5)")
    p.add_argument("--pairs", type=float, default=1e6, help="growth_rate pairs (default 10^6)")
    p.add_argument("--runs", type=int, default=10_000, help="simulate_batch runs (default 10^4)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON too")
    p.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        return a
    if a.base is None:
        p.error("--base REV|DIR is required (the commit to compare with, or a checkout of it)")
    if Path(a.base).is_dir():
        if not (Path(a.base) / "pbrlab" / "__init__.py").is_file():
            p.error(f"--base {a.base}: not a pbrlab source tree (no pbrlab/__init__.py in it)")
        a.base = Path(a.base).resolve()
    else:
        try:
            a.base = base_tree(a.base)
        except ValueError as exc:
            p.error(str(exc))
    a.pairs = int(a.pairs)
    if min(a.rounds, a.pairs, a.runs) < 1 or a.runs < 2:
        p.error("--rounds and --pairs must be >= 1, --runs >= 2")
    return a


def main(argv: Sequence[str] | None = None) -> dict:
    """Run the comparison, print the table and return the figures.

    Returns
    -------
    dict
        ``summary`` (per figure: label, values and median per tree, ratio current/base),
        ``first`` (the warm-up processes' figures per tree and measurement), ``same`` (max relative
        difference of the answers per measurement), ``rounds`` (every process's figures per tree).
    """
    a = parse(argv)
    if a.child:
        what, n, tree, *kinds = a.child
        print(json.dumps(_child(what, int(n), Path(tree), kinds)))
        return {}
    sys.path.insert(0, str(ROOT))  # the current tree's registry, whatever pbrlab is installed
    from pbrlab.registry import get_kind

    kinds = [get_kind(k).name for k in ("model-free", "model-based")]
    trees = {"base": a.base, "current": ROOT}
    sizes = {"simulate": 0, "rate": a.pairs, "batch": a.runs}
    first = {t: {w: measure(tree, w, min(sizes[w], 1000), kinds) for w in MEASURES} for t, tree in trees.items()}
    for figs in first.values():
        for fig in figs.values():
            fig.pop("answer")
    rounds: dict[str, list[dict]] = {"base": [], "current": []}
    answers: dict[str, dict[str, list]] = {"base": {}, "current": {}}
    for r in range(a.rounds):
        order = ("base", "current") if r % 2 == 0 else ("current", "base")
        for w in MEASURES:
            for t in order:
                fig = measure(trees[t], w, sizes[w], kinds)
                answers[t][w] = fig.pop("answer")
                rounds[t].append(fig)
    summary = summarize(rounds)
    same = {w: max_rel_diff(answers["current"][w], answers["base"][w]) for w in MEASURES}
    print(report(summary, first, same, a.base, a.rounds))
    out = {"summary": summary, "first": first, "same": same, "rounds": rounds}
    if a.json:
        print(json.dumps(out, default=str))
    return out


if __name__ == "__main__":
    main()
