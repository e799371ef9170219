"""A known run in a historian, and a dashboard served from it on loopback."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pbrlab.dashboard import hash_password, start_dashboard
from pbrlab.live.historian import Alarm, Audit, Historian, TickRecord, utc_now

N = 30
Ts = 0.1
PASSWORD = "correct horse battery"
ENDPOINT = "opc.tcp://127.0.0.1:4840"


def tick(k: int) -> TickRecord:
    """Tick k of the known run: y = 0.3 + 0.01 sin k, y_ref 0.32, D asked 0.03 + 0.001 k, applied 0.001 less, q0 600.

    Every 7th sample is an outlier for the gate (verdict "outlier", response "hold").
    """
    bad = k % 7 == 3
    return TickRecord(k=k, t=Ts * k, wall=utc_now(), y=0.3 + 0.01 * math.sin(k), y_status=0, q0=600.0, y_ref=0.32,
                      y_ref_dot=0.0, verdict="outlier" if bad else "good", D_asked=0.03 + 0.001 * k,
                      D_applied=0.029 + 0.001 * k, D_written=0.03 + 0.001 * k, mode="auto",
                      response="hold" if bad else "control", diag={"F_est": -0.01 * k})


def alarms_of(k: int) -> list[Alarm]:
    """One alarm at each outlier sample."""
    t = tick(k)
    if t.verdict == "good":
        return []
    return [Alarm(k, t.t, t.wall, "outlier", 600, f"y = {t.y:.4f} kg m^-3 refused by the gate")]


def make_run(path: Path, n: int = N) -> Historian:
    """A historian holding ticks 0..n-1 of the known run, a start audit row and one operator change at k = 10."""
    h = Historian(path, meta={"scenario": "light-step", "controller": "model-free", "Ts": Ts, "endpoint": ENDPOINT})
    h.add_events(audit=[Audit(None, math.nan, utc_now(), "pbrlab", "start", None, "model-free")])
    for k in range(n):
        audit = [Audit(k, Ts * k, utc_now(), "ann", "reference", 0.30, 0.32)] if k == 10 else []
        h.record(tick(k), state=None, alarms=alarms_of(k), audit=audit)
    return h


@pytest.fixture
def run(tmp_path):
    """The path of the known run's historian, the historian still open for writing (as by a runtime)."""
    h = make_run(tmp_path / "run.sqlite")
    yield h
    h.close()


@pytest.fixture
def password_hash() -> str:
    return hash_password(PASSWORD)


@pytest.fixture
def dashboard(run, password_hash):
    """The dashboard of the known run, writes allowed with PASSWORD, polling the file every 0.1 s."""
    with start_dashboard(run.path, allow_writes=True, password_hash=password_hash, endpoint=ENDPOINT,
                         poll=0.1) as dash:
        yield dash


@pytest.fixture
def readonly_dashboard(run):
    """The dashboard of the known run, read-only (the default)."""
    with start_dashboard(run.path, poll=0.1) as dash:
        yield dash
