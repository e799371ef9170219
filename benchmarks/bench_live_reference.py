"""The live runtime's own references on ``daylight`` over OPC UA: the MPC reference's share of the periodic optimum.

Run:  python benchmarks/bench_live_reference.py [--days 5] [--first 2] [--kinds mpc,attainable,optimal]
                                                [--every 1] [--seed 1] [--forecast measured,node]

For each kind of ``[reference]`` (:mod:`pbrlab.live.references`) a virtual reactor (:mod:`pbrlab.live.server`, what
``pbrlab serve-plant --scenario daylight --lockstep`` serves; 1 % measurement noise, its default) plays ``--days``
days of ``daylight`` on loopback, in lockstep, and one :func:`pbrlab.live.runtime.run` drives it through
:class:`~pbrlab.live.opcua.OpcUaTransport` with the model-free iP as the runtime's controller (the MPC kind plans D
itself). The D the pump applied over each interval (the historian's ``D_applied``) is replayed through the plant
(Table 1, :func:`pbrlab.optimal.evaluate`) from the start to the end of each day; each day's net production,
harvest plus the biomass gained [kg m^-3], is set beside the periodic 24 h optimum's harvest per day
(:func:`pbrlab.optimal.solve` of the ``"periodic"`` problem), as in ``bench_extremum_seeking.py``. Printed per kind:
the share over days ``--first`` to the last, each day's share, the wall time per tick, the alarms, and (MPC) the
solve time per tick (median and max). ``--forecast node``: the reactor publishes the scenario's light over the
next horizon + 1 h as its forecast node (``serve-plant --forecast``) and the reference uses it
(``forecast = "node"``); a comma-separated list runs each, side by side. ``--peak Q``: the plant's days peak at Q
µmol m^-2 s^-1 instead of 1000, so that the runtime's default clear sky (noon 1000) is wrong until a day was seen.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pbrlab import get_scenario
from pbrlab.live.config import RuntimeConfig
from pbrlab.live.historian import Historian, RunLog
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.references import ReferenceSpec
from pbrlab.live.runtime import run
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.optimal import evaluate, make_problem, solve
from pbrlab.registry import get_kind
from pbrlab.scenarios import DaylightProfile, daylight

TS = 0.1


async def live(sc, spec: ReferenceSpec, db: Path, seed: int) -> tuple[float, object]:
    """One lockstep run of the whole scenario; (wall time [s], RunSummary)."""
    cfg = ServerConfig(endpoint="opc.tcp://127.0.0.1:0", scenario=sc, lockstep=True, deadline=60.0, seed=seed,
                       forecast=spec.horizon + 1.0 if spec.forecast == "node" else None)
    rcfg = RuntimeConfig(Ts=TS, reference=spec, wait_timeout=120.0)
    async with VirtualReactor(cfg) as reactor:
        t0 = time.perf_counter()
        h = Historian(db, meta={"bench": "live-reference"})
        try:
            s = await run(OpcUaTransport(reactor.endpoint), get_kind("model-free").make(), h, rcfg,
                          until=sc.duration - TS)
        finally:
            h.close()
        return time.perf_counter() - t0, s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=5)
    ap.add_argument("--first", type=int, default=2, help="first day counted (1 is the first day of the run)")
    ap.add_argument("--kinds", default="mpc", help="comma-separated kinds of reference")
    ap.add_argument("--every", type=int, default=1, help="the MPC re-solves every this many ticks")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--forecast", default="measured", help="comma-separated: measured (the runtime's own) or node")
    ap.add_argument("--peak", type=float, help="the plant's noon light [µmol m^-2 s^-1] (default 1000, daylight's)")
    a = ap.parse_args(argv)
    if not 1 <= a.first <= a.days:
        ap.error("need 1 <= --first <= --days")
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger("asyncua").setLevel(logging.CRITICAL)
    print("command:", shlex.join([Path(sys.executable).name, *sys.argv]))
    base = get_scenario("daylight") if a.peak is None else daylight(DaylightProfile(q_peak=a.peak))
    sc = dataclasses.replace(base, duration=24.0 * a.days)
    start = time.perf_counter()
    per_day = solve(make_problem(base, "periodic")).per_day
    ends = [make_problem(dataclasses.replace(sc, duration=24.0 * d), "net") for d in range(1, a.days + 1)]
    noon = "" if a.peak is None else f" (noon {a.peak:g})"
    print(f"daylight{noon}, {a.days} days, Ts = {TS:g} h, seed {a.seed}; periodic optimum {per_day:.6f} kg m^-3 "
          f"per day (IPOPT, {time.perf_counter() - start:.1f} s); counted: days {a.first} to {a.days}")
    runs = [(k.strip(), f.strip()) for k in a.kinds.split(",") for f in a.forecast.split(",")]
    for kind, fc in runs:
        extra = {"forecast": fc} if kind in ("attainable", "mpc") else {}
        spec = ReferenceSpec(kind, every=a.every, **extra) if kind == "mpc" else ReferenceSpec(kind, **extra)
        with tempfile.TemporaryDirectory() as tmp:
            db = Path(tmp) / "run.sqlite"
            wall, s = asyncio.run(live(sc, spec, db, a.seed))
            with RunLog(db) as log:
                rows = log.ticks()
        D = np.array([r.D_applied for r in rows])
        if len(D) < ends[-1].n or not np.all(np.isfinite(D[:ends[-1].n])):
            print(f"{kind}: only {len(D)} ticks with a known D of {ends[-1].n} ({s})")
            continue
        net = np.concatenate([[0.0], [float(H + X[-1] - X[0]) for X, H in (evaluate(p, D[:p.n]) for p in ends)]])
        daily = np.diff(net) / per_day
        share = (net[-1] - net[a.first - 1]) / ((a.days - a.first + 1) * per_day)
        print(f"\n{spec.describe()}")
        print(f"  {s.ticks} ticks, {s.missed} missed, {s.alarms} alarms, {wall:.0f} s = {1e3 * wall / s.ticks:.0f} "
              f"ms per tick")
        print(f"  share of the periodic optimum over days {a.first}-{a.days}: {100 * share:.2f} %")
        print("  each day [%]: " + ", ".join(f"day {d + 1}: {100 * v:.2f}" for d, v in enumerate(daily)))
        st = [r.diag.get("solve_time", float("nan")) for r in rows]
        st = [v for v in st if v == v]
        if st:
            print(f"  MPC solve time per tick: median {1e3 * statistics.median(st):.0f} ms, max {1e3 * max(st):.0f} "
                  f"ms (Ts = {3600 * TS:.0f} s); failed solves: {sum(r.diag.get('solve_failed', 0) > 0 for r in rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
