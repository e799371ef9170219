"""Soak of the live stack: lockstep virtual reactor + OPC UA transport + runtime + historian, faults every 100 ticks.

Runs ``--ticks`` (default 10^4) ticks of the light-step plant (horizon stretched to fit) as fast as lockstep allows,
with a fault every ``--every`` ticks cycling through the kinds of :mod:`pbrlab.live.faults`; then the same run with
an in-memory no-op historian. Reports ticks per second of both, the historian's cost per tick (Historian.record
timed on the same rows, in the run), the resident memory sampled every 1000 ticks and its growth, and whether
every k is present exactly once (a tick or a missed row).

    python benchmarks/bench_live.py [--ticks N] [--every N] [--controller KIND] [--no-baseline]
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import shlex
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from pbrlab import get_scenario
from pbrlab.live import faults as F
from pbrlab.live.config import GateConfig, RuntimeConfig
from pbrlab.live.historian import Historian, RunLog
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.runtime import run
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.registry import get_kind

TS = 0.1
PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mib() -> float:
    """Resident set size of this process now [MiB] (/proc/self/statm)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE / 2**20


def fault_cycle(ticks: int, every: int) -> list[F.Fault]:
    """One fault every ``every`` ticks, cycling through the kinds; each lasts 5 ticks (restart: 1 s of wall)."""
    makers = [lambda t: F.Dropout(t, 0.5), lambda t: F.BadStatus(t, 0.5), lambda t: F.Uncertain(t, 0.5),
              lambda t: F.Stuck(t, 0.5), lambda t: F.Spike(t, 0.1, magnitude=0.5), lambda t: F.Drift(t, 0.5),
              lambda t: F.Pump(t, 0.5, D=0.3), lambda t: F.Pump(t, 0.5, factor=0.0), lambda t: F.Delay(t, 0.5),
              lambda t: F.Restart(t, wall=1.0)]
    return [makers[i % len(makers)](round(k * TS, 9)) for i, k in enumerate(range(every, ticks - 10, every))]


class Timed:
    """The real historian, with each record / record_missed call timed and RSS sampled every 1000 ticks."""

    def __init__(self, inner, rss_every: int = 1000) -> None:
        self.inner, self.rss_every = inner, rss_every
        self.record_s: list[float] = []
        self.rss: list[tuple[int, float]] = []
        self.n = 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _tick(self) -> None:
        self.n += 1
        if self.n % self.rss_every == 0:
            self.rss.append((self.n, rss_mib()))

    def record(self, tick, *, state, alarms=(), audit=(), applied_before=None) -> None:
        t0 = time.perf_counter()
        self.inner.record(tick, state=state, alarms=alarms, audit=audit, applied_before=applied_before)
        self.record_s.append(time.perf_counter() - t0)
        self._tick()

    def record_missed(self, ks, t, reason, **kw) -> None:
        self.inner.record_missed(ks, t, reason, **kw)
        for _ in ks:
            self._tick()


class NoOp:
    """An in-memory historian that keeps nothing but the count (the baseline)."""

    def __init__(self) -> None:
        self.n, self.missed, self.rss = 0, 0, []

    def last(self):
        return None

    def checkpoint(self):
        return None

    def record(self, tick, *, state, alarms=(), audit=(), applied_before=None) -> None:
        self.n += 1
        if (self.n + self.missed) % 1000 == 0:
            self.rss.append((self.n + self.missed, rss_mib()))

    def record_missed(self, ks, t, reason, **kw) -> None:
        self.missed += len(ks)

    def add_events(self, **kw) -> None:
        pass


async def soak(historian, ticks: int, every: int, kind: str) -> tuple[float, object]:
    sc = replace(get_scenario("light-step"), duration=round((ticks + 500) * TS, 9))  # room for the missed ticks
    cfg = ServerConfig(endpoint="opc.tcp://127.0.0.1:0", scenario=sc, lockstep=True, deadline=0.5, seed=1,
                       faults=fault_cycle(ticks, every))
    rcfg = RuntimeConfig(gate=GateConfig(stuck_n=3, hampel_window=10, hampel_k=8.0), wait_timeout=10.0,
                         backoff=0.2, backoff_max=1.0)
    async with VirtualReactor(cfg) as reactor:
        t0 = time.perf_counter()
        summary = await run(OpcUaTransport(reactor.endpoint), get_kind(kind).make(), historian, rcfg, ticks=ticks)
        return time.perf_counter() - t0, summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=10_000)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--controller", default="model-free")
    ap.add_argument("--no-baseline", action="store_true", help="skip the run with the no-op historian")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger("asyncua").setLevel(logging.CRITICAL)  # its publish loop logs a traceback at each restart
    print("command:", shlex.join([Path(sys.executable).name, *sys.argv]))
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "soak.sqlite"
        h = Timed(Historian(db, meta={"bench": "soak"}))
        try:
            wall, s = asyncio.run(soak(h, a.ticks, a.every, a.controller))
        finally:
            h.inner.close()
        with RunLog(db) as log:
            rows = log.ticks()
        size = sum(f.stat().st_size for f in Path(tmp).glob("soak.sqlite*"))
    ks = [r.k for r in rows]
    complete = ks == list(range(ks[0], ks[-1] + 1))
    missed = sum(r.verdict == "missed" for r in rows)
    verdicts = {v: sum(r.verdict == v for r in rows) for v in sorted({r.verdict for r in rows})}
    rec = sorted(h.record_s)
    print(f"soak: {s.ticks} ticks run + {missed} missed in {wall:.1f} s = {s.ticks / wall:.1f} ticks/s "
          f"({a.controller}, faults every {a.every} ticks, {s.reconnects} reconnects)")
    print(f"rows: k {ks[0]}..{ks[-1]}, {len(rows)} rows, every k exactly once: {complete}; verdicts {verdicts}")
    print(f"Historian.record: median {1e3 * statistics.median(rec):.3f} ms, p99 {1e3 * rec[int(0.99 * len(rec))]:.3f}"
          f" ms, total {sum(rec):.2f} s = {100 * sum(rec) / wall:.1f} % of the run; file {size / 2**20:.1f} MiB")
    print("RSS [MiB] every 1000 rows:", ", ".join(f"{n}: {m:.1f}" for n, m in h.rss))
    if len(h.rss) >= 3:
        print(f"RSS growth from row {h.rss[1][0]} to {h.rss[-1][0]}: {h.rss[-1][1] - h.rss[1][1]:+.1f} MiB")
    if not a.no_baseline:
        noop = NoOp()
        wall0, s0 = asyncio.run(soak(noop, a.ticks, a.every, a.controller))
        print(f"no-op historian: {s0.ticks} ticks in {wall0:.1f} s = {s0.ticks / wall0:.1f} ticks/s; the historian "
              f"costs {1e3 * (wall - wall0) / max(s.ticks, 1):+.3f} ms per tick end to end")
        print("RSS [MiB] (no-op) every 1000 rows:", ", ".join(f"{n}: {m:.1f}" for n, m in noop.rss))
    return 0 if complete else 1


if __name__ == "__main__":
    sys.exit(main())
