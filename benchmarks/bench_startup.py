"""Start-up of pbrlab in fresh processes: ``import pbrlab``, ``pbrlab --help``, every ``pbrlab CMD --help``, and the
first ``pbrlab simulate light-step`` with a warm compile cache.

Run:  python benchmarks/bench_startup.py [--rounds R] [--json]

Each figure is the median (and the minimum) of R fresh processes (default 7), the commands taken in
turn within each round so that a burst of load on a shared machine spreads over all of them. The
wall time of a process counts the interpreter's own start-up (printed as ``python -c pass``); for
``import pbrlab`` the time of the import statement inside the process is printed too. The compile
cache and the bytecode caches (``__pycache__/*.pyc``, written even where ``PYTHONDONTWRITEBYTECODE``
is set, as any install has them after its first run) are warmed by one run of ``pbrlab simulate``
that is not counted. The goals of issue 15: import <= 0.3 s, every help <= 0.4 s, the first simulate
<= 1.5 s; the load average is printed beside them, as figures taken on a loaded machine are not the
machine's.

The floor of the first simulate is printed too: ``python -c "import numba"``, a process that only
imports numba and builds its registries (``numba ready``: what the first compiled call of any
function pays before its own code is loaded: numba's typing and lowering tables, and scipy.linalg,
which numba imports to find BLAS), and the stages of the command inside one process (:data:`STAGES`:
pbrlab's modules, numba, its registries, the command itself, whose compiled functions are loaded
from the cache, and the same command again in that process, which loads nothing). ``import numpy``
and ``import scipy.linalg`` are timed alone as well: numba's registries import the second.

**Why the floor is numba's** (printed as its parts, each a difference of two medians of fresh processes):
the interpreter; numpy; numba's import; its registries, of which two are imports numba makes whatever the
program: ``scipy.linalg`` (``numba.np.arraymath`` checks for BLAS through ``scipy.linalg.cython_blas``, and
scipy 1.17's ``scipy.linalg`` clones numpy's namespace, which imports ``numpy.f2py``, ``numpy.ma`` and
``numpy.testing``) and ``cffi.FFI()`` (numba's cffi support builds cffi's C parser, pycparser, whenever cffi
is installed); then the cache loads of the command's compiled functions and pbrlab's own share. No numba
setting (environment or ``numba.config``) skips a registry, and a registry cannot be loaded in part.
A core install (``pip install pbrlab``, no extra) has neither cffi (brought by the ``live`` extra's
cryptography) nor PyYAML (which numba's config imports when installed; brought by mkdocs and dask) nor
colorama: the same first simulate with those three blocked (:data:`CORE_BLOCKED`) is that install's figure.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMPORT_GOAL, HELP_GOAL, SIMULATE_GOAL = 0.3, 0.4, 1.5  # s (issue 15, item 5)
CHILD_IMPORT = "import time; t = time.perf_counter(); import pbrlab; print(time.perf_counter() - t)"
NUMBA_READY = ("from numba.core.registry import cpu_target; "
               "cpu_target.typing_context.refresh(); cpu_target.target_context.refresh()")
"""numba's registries, built by the first compiled call (or cache load) of a process."""
CORE_BLOCKED = ("cffi", "yaml", "colorama")
"""Modules numba imports when they are installed that no core install of pbrlab has (they come with extras)."""
BLOCK = f"import sys; sys.modules.update(dict.fromkeys({CORE_BLOCKED!r})); "
"""A child's prefix that makes those modules unimportable (numba then takes them as absent)."""
SIMULATE = "import sys; from pbrlab.cli import main; sys.exit(main(['simulate', 'light-step', '--out', sys.argv[1]]))"
"""The first simulate, run from ``python -c`` (so that a prefix can block modules first)."""
STAGES = """
import contextlib, io, json, os, resource, sys, time

def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime

marks = [("start", time.perf_counter(), cpu())]
def mark(name):
    marks.append((name, time.perf_counter(), cpu()))

from pbrlab.cli import main
import pbrlab.io, pbrlab.metrics, pbrlab.scenarios, pbrlab.simulate
mark("pbrlab's modules of the command (numpy, the parser, simulate, metrics, io)")
import numba
mark("import numba")
from numba.core.registry import cpu_target
cpu_target.typing_context.refresh(); cpu_target.target_context.refresh()
mark("numba's registries (scipy.linalg among them)")
from pbrlab import jit
jit.load()
mark("pbrlab's compiled functions declared to numba (no code loaded)")
os.makedirs(sys.argv[1], exist_ok=True)
for i in (1, 2):
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        status = main(["simulate", "light-step", "--out", os.path.join(sys.argv[1], f"stage{i}")])
    assert status == 0, err.getvalue()
    mark("the command: compiled functions loaded from the cache, the run, the files" if i == 1
         else "the same command again in this process (nothing to load)")
from numba.core.registry import CPUDispatcher
loaded = [d for m in list(sys.modules.values()) if getattr(m, "__name__", "").startswith("pbrlab")
          for d in vars(m).values() if isinstance(d, CPUDispatcher) and sum(d.stats.cache_hits.values())]
print(json.dumps({"stages": [[n, t - marks[k][1], c - marks[k][2]] for k, (n, t, c) in enumerate(marks[1:])],
                  "loaded": len({id(d) for d in loaded}),
                  "misses": sum(sum(d.stats.cache_misses.values()) for d in loaded)}))
"""
"""The first simulate's stages inside one process: (name, wall [s], CPU [s]) each, and the compiled functions loaded."""


def pbrlab_command() -> list[str]:
    """The ``pbrlab`` console script beside this interpreter, else ``python -m pbrlab``."""
    exe = Path(sys.executable).with_name("pbrlab")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "pbrlab"]


def help_commands() -> list[list[str]]:
    """``[]`` (the top level) and every command and sub-command path of the ``pbrlab`` parser."""
    import argparse as ap

    from pbrlab.cli import build_parser

    out: list[list[str]] = [[]]

    def walk(parser: ap.ArgumentParser, path: list[str]) -> None:
        for action in parser._actions:
            if isinstance(action, ap._SubParsersAction):
                for name, sub in action.choices.items():
                    out.append([*path, name])
                    walk(sub, [*path, name])

    walk(build_parser(), [])
    return out


def timed(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> tuple[float, float, str]:
    """Wall and CPU (user + system) time [s] of one fresh process, and its stdout; fails loudly if it fails."""
    u0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=600, env=env)
    dt = time.perf_counter() - t0
    u1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {r.returncode}:\n{r.stderr[-2000:]}")
    return dt, (u1.ru_utime - u0.ru_utime) + (u1.ru_stime - u0.ru_stime), r.stdout


def main() -> None:
    """Measure and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7, help="fresh processes per command (default 7)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    pbrlab = pbrlab_command()
    helps = help_commands()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        work = Path(tmp)
        warm = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        timed([*pbrlab, "simulate", "light-step", "--out", str(work / "warm")], work, warm)  # the caches, warm
        timed([*pbrlab, "--help"], work, warm)
        cases: dict[str, list[str]] = {"python -c pass": [sys.executable, "-c", "pass"],
                                       'python -c "import numpy"': [sys.executable, "-c", "import numpy"],
                                       'python -c "import scipy.linalg"': [sys.executable, "-c", "import scipy.linalg"],
                                       'python -c "import numba"': [sys.executable, "-c", "import numba"],
                                       "numba ready (import + registries)": [sys.executable, "-c", NUMBA_READY],
                                       'python -c "import cffi; cffi.FFI()"': [sys.executable, "-c",
                                                                               "import cffi; cffi.FFI()"],
                                       "numba ready, cffi, yaml, colorama blocked": [sys.executable, "-c",
                                                                                     BLOCK + NUMBA_READY],
                                       "import pbrlab": [sys.executable, "-c", CHILD_IMPORT]}
        for path in helps:
            cases[" ".join(["pbrlab", *path, "--help"])] = [*pbrlab, *path, "--help"]
        sim = "pbrlab simulate light-step (first, warm cache)"
        core = "the same, cffi, yaml, colorama blocked (a core install)"
        walls: dict[str, list[float]] = {k: [] for k in [*cases, sim, core]}
        cpus: dict[str, list[float]] = {k: [] for k in walls}
        inside: list[float] = []
        stages: list[dict] = []
        for i in range(args.rounds):
            run = [*pbrlab, "simulate", "light-step", "--out", str(work / f"r{i}")]
            run_core = [sys.executable, "-c", BLOCK + SIMULATE, str(work / f"c{i}")]
            staged = [sys.executable, "-c", STAGES, str(work / f"s{i}")]
            for name, argv in [*cases.items(), (sim, run), (core, run_core), ("stages", staged)]:
                dt, cpu, out = timed(argv, work)
                if name == "stages":
                    stages.append(json.loads(out.strip().splitlines()[-1]))
                    continue
                walls[name].append(dt)
                cpus[name].append(cpu)
                if name == "import pbrlab":
                    inside.append(float(out.strip().splitlines()[-1]))
    load1 = os.getloadavg()
    rows = []
    for name, values in walls.items():
        goal = (IMPORT_GOAL if name == "import pbrlab" else SIMULATE_GOAL if name in (sim, core)
                else HELP_GOAL if name.endswith("--help") else None)
        rows.append({"what": name, "median_s": statistics.median(values), "min_s": min(values),
                     "cpu_median_s": statistics.median(cpus[name]), "goal_s": goal})
    names = [n for n, _, _ in stages[0]["stages"]]
    stage_rows = [{"stage": n, "wall_median_s": statistics.median(s["stages"][k][1] for s in stages),
                   "cpu_median_s": statistics.median(s["stages"][k][2] for s in stages)} for k, n in enumerate(names)]
    med = {r["what"]: r["median_s"] for r in rows}
    ready = "numba ready (import + registries)"
    load_of_command = stage_rows[4]["wall_median_s"] - stage_rows[5]["wall_median_s"]
    floor = med[ready] + max(0.0, load_of_command)
    load_cpu = stage_rows[4]["cpu_median_s"] - stage_rows[5]["cpu_median_s"]
    cpu_med = {r["what"]: r["cpu_median_s"] for r in rows}
    floor_cpu = cpu_med[ready] + max(0.0, load_cpu)
    result = {"rounds": args.rounds, "import_statement_median_s": statistics.median(inside),
              "loadavg_1min_before_after": [load0[0], load1[0]], "cpus": os.cpu_count(), "rows": rows,
              "stages": stage_rows, "compiled_functions_loaded": stages[0]["loaded"],
              "cache_misses": max(s["misses"] for s in stages), "floor_s": floor, "floor_cpu_s": floor_cpu,
              "floor_parts": floor_parts(med, cpu_med, load_of_command, load_cpu, sim)}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"start-up, wall time median (min) of {args.rounds} fresh processes, and their median CPU time (user + "
          f"system); load average {load0[0]:.2f} before, {load1[0]:.2f} after, {os.cpu_count()} CPUs")
    width = max(len(r["what"]) for r in rows)
    for r in rows:
        goal = "" if r["goal_s"] is None else (f"  goal <= {r['goal_s']:g} s: "
                                                + ("met" if r["median_s"] <= r["goal_s"] else "NOT met"))
        print(f"  {r['what']:<{width}}  {r['median_s']:6.3f} s ({r['min_s']:.3f}), cpu {r['cpu_median_s']:.3f} s{goal}")
    print(f"  the `import pbrlab` statement itself: {result['import_statement_median_s']:.3f} s (median)")
    print(f"the first simulate inside one process, by stage (median of {args.rounds}; "
          f"{result['compiled_functions_loaded']} compiled functions loaded from the cache, "
          f"{result['cache_misses']} compiled afresh):")
    width = max(len(r["stage"]) for r in stage_rows)
    for r in stage_rows:
        print(f"  {r['stage']:<{width}}  {r['wall_median_s']:6.3f} s, cpu {r['cpu_median_s']:.3f} s")
    print(f"floor of the first simulate: numba ready in a fresh process {med[ready]:.3f} s (cpu {cpu_med[ready]:.3f}) "
          f"+ the cache loads of the command's compiled functions (its first call less its second) "
          f"{load_of_command:.3f} s (cpu {load_cpu:.3f}) = {floor:.3f} s (cpu {floor_cpu:.3f}), against the goal of "
          f"{SIMULATE_GOAL:g} s (wall, on an idle machine, where it is close to the CPU time)")
    print("the first simulate by part (differences of the medians above; wall, cpu):")
    width = max(len(k) for k in result["floor_parts"])
    for k, (w, c) in result["floor_parts"].items():
        print(f"  {k:<{width}}  {w:6.3f} s, cpu {c:.3f} s")


def floor_parts(wall: dict[str, float], cpu: dict[str, float], load_wall: float, load_cpu: float,
                sim: str) -> dict[str, tuple[float, float]]:
    """The first simulate's wall and CPU time [s] split into parts, each a difference of two medians."""
    ready = "numba ready (import + registries)"
    keys = {"python": "python -c pass", "numpy": 'python -c "import numpy"', "numba": 'python -c "import numba"',
            "linalg": 'python -c "import scipy.linalg"', "cffi": 'python -c "import cffi; cffi.FFI()"'}

    def part(a: str, b: str | None) -> tuple[float, float]:
        return (wall[a] - (wall[b] if b else 0.0), cpu[a] - (cpu[b] if b else 0.0))

    registries = part(ready, keys["numba"])
    linalg, cffi = part(keys["linalg"], keys["numpy"]), part(keys["cffi"], keys["python"])
    rest = (registries[0] - linalg[0] - cffi[0], registries[1] - linalg[1] - cffi[1])
    loads = (max(0.0, load_wall), max(0.0, load_cpu))
    own = (wall[sim] - wall[ready] - loads[0], cpu[sim] - cpu[ready] - loads[1])
    return {"the interpreter (python -c pass)": part(keys["python"], None),
            "numpy's import": part(keys["numpy"], keys["python"]),
            "numba's import, less numpy": part(keys["numba"], keys["numpy"]),
            "numba's registries": registries,
            "  of which scipy.linalg (imported alone, less numpy)": linalg,
            "  of which cffi.FFI() (alone, less the interpreter)": cffi,
            "  the rest of numba's registries": rest,
            "the cache loads of the command's compiled functions": loads,
            "pbrlab's own share (its modules, the run, the files)": own}


if __name__ == "__main__":
    main()
