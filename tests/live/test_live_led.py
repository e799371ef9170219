"""The LED as the live runtime's second actuator (issue 19 item 3): historian schema 3, the safety layer's LED
rules, the tick's decision and its writes, the memory plant's LED."""

from __future__ import annotations

import json
import math
import sqlite3
from contextlib import closing

from pbrlab.live.export import export
from pbrlab.live.historian import SCHEMA_VERSION, Historian, RunLog, TickRecord, utc_now

LED_COLUMNS = ("q_led_asked", "q_led_applied")


def _as_schema_2(path):
    """Rewrite a historian as pbrlab wrote it with schema 2 (before the LED columns)."""
    with closing(sqlite3.connect(path)) as conn:
        for c in LED_COLUMNS:
            conn.execute(f"ALTER TABLE ticks DROP COLUMN {c}")
        conn.execute("PRAGMA user_version = 2")
        conn.commit()


def test_a_historian_of_schema_2_is_read_exported_and_upgraded_on_resume(tmp_path):
    path = tmp_path / "v2.sqlite"
    with Historian(path, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.2, light_back=5.0), state=b"s0")
    _as_schema_2(path)
    with RunLog(path) as log:
        (row,) = log.ticks()
        assert log.schema_version == 2 and row.light_back == 5.0
        assert math.isnan(row.q_led_asked) and math.isnan(row.q_led_applied)
    out = export(path, tmp_path / "out")
    assert json.loads((out / "settings.json").read_text())["schema_version"] == 2
    assert not set(LED_COLUMNS) & set((out / "ticks.csv").read_text().splitlines()[0].split(","))
    with Historian(path, resume=True, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=1, t=0.1, wall=utc_now(), y=0.21, q_led_asked=420.0, q_led_applied=400.0),
                 state=b"s1")
        assert [(a.action, a.old, a.new) for a in h.audit()][-1:] == [("schema", 2, SCHEMA_VERSION)]
        rows = h.ticks()
    assert SCHEMA_VERSION == 3
    assert math.isnan(rows[0].q_led_applied) and (rows[1].q_led_asked, rows[1].q_led_applied) == (420.0, 400.0)
    header = (export(path, tmp_path / "out2") / "ticks.csv").read_text().splitlines()
    cols = header[0].split(",")
    assert [header[2].split(",")[cols.index(c)] for c in LED_COLUMNS] == ["420.0", "400.0"]


def test_the_led_light_is_corrected_by_the_next_tick_and_a_refused_write_settled(tmp_path):
    """Like D: the LED's readback at tick k+1 (led_before) corrects row k; a refused LED write settles row k to
    the light before; a run without an LED stores NULL."""
    with Historian(tmp_path / "run.sqlite") as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), q_led_asked=500.0, q_led_applied=500.0), state=None)
        h.record(TickRecord(k=1, t=0.1, wall=utc_now(), q_led_asked=550.0, q_led_applied=550.0), state=None,
                 led_before=498.0)
        h.settle(1, q_led_applied=498.0)
        h.record(TickRecord(k=2, t=0.2, wall=utc_now()), state=None)
        got = [(r.q_led_asked, r.q_led_applied) for r in h.ticks()]
        raw = h._conn.execute("SELECT q_led_asked, q_led_applied FROM ticks WHERE k = 2").fetchone()
    assert got[:2] == [(500.0, 498.0), (550.0, 498.0)] and all(math.isnan(v) for v in got[2])
    assert tuple(raw) == (None, None)
