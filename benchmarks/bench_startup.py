"""Start-up of pbrlab in fresh processes: ``import pbrlab``, ``pbrlab --help``, every ``pbrlab CMD --help``, and the
first ``pbrlab simulate light-step`` with a warm compile cache.

Run:  python benchmarks/bench_startup.py [--rounds R] [--json]

Each figure is the median (and the minimum) of R fresh processes (default 7), the commands taken in
turn within each round so that a burst of load on a shared machine spreads over all of them. The
wall time of a process counts the interpreter's own start-up (printed as ``python -c pass``); for
``import pbrlab`` the time of the import statement inside the process is printed too. The compile
cache is warmed by one run of ``pbrlab simulate`` that is not counted. The goals of issue 15: import
<= 0.3 s, every help <= 0.4 s, the first simulate <= 1.5 s; the load average is printed beside them,
as figures taken on a loaded machine are not the machine's.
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


def timed(argv: list[str], cwd: Path) -> tuple[float, float, str]:
    """Wall and CPU (user + system) time [s] of one fresh process, and its stdout; fails loudly if it fails."""
    u0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=600)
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
        timed([*pbrlab, "simulate", "light-step", "--out", str(work / "warm")], work)  # the compile cache, warm
        cases: dict[str, list[str]] = {"python -c pass": [sys.executable, "-c", "pass"],
                                       "import pbrlab": [sys.executable, "-c", CHILD_IMPORT]}
        for path in helps:
            cases[" ".join(["pbrlab", *path, "--help"])] = [*pbrlab, *path, "--help"]
        sim = "pbrlab simulate light-step (first, warm cache)"
        walls: dict[str, list[float]] = {k: [] for k in [*cases, sim]}
        cpus: dict[str, list[float]] = {k: [] for k in walls}
        inside: list[float] = []
        for i in range(args.rounds):
            run = [*pbrlab, "simulate", "light-step", "--out", str(work / f"r{i}")]
            for name, argv in [*cases.items(), (sim, run)]:
                dt, cpu, out = timed(argv, work)
                walls[name].append(dt)
                cpus[name].append(cpu)
                if name == "import pbrlab":
                    inside.append(float(out.strip().splitlines()[-1]))
    load1 = os.getloadavg()
    rows = []
    for name, values in walls.items():
        goal = (IMPORT_GOAL if name == "import pbrlab" else SIMULATE_GOAL if name.startswith("pbrlab simulate light")
                else HELP_GOAL if name.endswith("--help") else None)
        rows.append({"what": name, "median_s": statistics.median(values), "min_s": min(values),
                     "cpu_median_s": statistics.median(cpus[name]), "goal_s": goal})
    result = {"rounds": args.rounds, "import_statement_median_s": statistics.median(inside),
              "loadavg_1min_before_after": [load0[0], load1[0]], "cpus": os.cpu_count(), "rows": rows}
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


if __name__ == "__main__":
    main()
