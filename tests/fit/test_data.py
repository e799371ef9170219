"""pbrlab.fit.data: a historian of `pbrlab control` and a CSV of t, y, D, q0 read as an Experiment; one-line refusals.

The reference values are those the test writes into the files (the historian through the live package's own
writer, the CSV by hand), and the historian's export read back as a CSV (two paths to the same experiment).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pbrlab.fit.data import FitDataError, read_experiment, read_experiments
from pbrlab.live.export import export
from pbrlab.live.historian import Historian, TickRecord, utc_now

Ts = 0.1
N = 30


def tick(k: int, **kw) -> TickRecord:
    base = dict(k=k, t=Ts * k, wall=utc_now(), y=0.3 + 0.01 * k, y_status=0, q0=500.0 + k, y_ref=0.35,
                y_ref_dot=0.0, verdict="good", D_asked=0.05, D_applied=0.05 + 0.001 * k, D_written=0.05 + 0.001 * k)
    return TickRecord(**{**base, **kw})


def make_historian(path: Path, *, bad: dict[int, dict] | None = None, missed: tuple[int, ...] = (),
                   meta: dict | None = None) -> Path:
    """N ticks of y = 0.3 + 0.01 k, q0 = 500 + k, D_applied = 0.05 + 0.001 k; ``bad``: fields replaced at tick k;
    ``missed``: an outage (one record_missed)."""
    bad = bad or {}
    with Historian(path, meta={"controller": "pi", "Ts": repr(Ts)} if meta is None else meta) as h:
        for k in range(N):
            if k in missed:
                if k == missed[0]:
                    h.record_missed(list(missed), [Ts * j for j in missed], "runtime down")
                continue
            h.record(tick(k, **bad.get(k, {})), state=None)
    return path


def test_historian_good_ticks_only_and_the_applied_D(tmp_path):
    bad = {4: dict(y_status=0x80000000, verdict="bad-status", response="hold"),  # Bad quality: held
           5: dict(y_status=0x40000000),  # Uncertain status, though the gate let it through
           6: dict(verdict="stale", response="hold"),
           7: dict(D_written=0.3)}  # a refused write: the pump applied D_applied, not what was written
    e = read_experiment(make_historian(tmp_path / "run.sqlite", bad=bad, missed=(12, 13, 14)))
    k = np.arange(N)
    assert e.Ts == Ts and e.t0 == 0.0 and e.n == N - 1 and e.name == "run.sqlite"
    nan = [4, 5, 6, 12, 13, 14]
    assert np.all(np.isnan(e.y[nan]))
    keep = np.setdiff1d(k, nan)
    np.testing.assert_array_equal(e.y[keep], 0.3 + 0.01 * keep)
    D = 0.05 + 0.001 * k[:-1]
    D[12:15] = D[11]  # over the outage the pump held its last command
    np.testing.assert_array_equal(e.D, D)
    q0 = 500.0 + k[:-1]
    q0[12:15] = q0[11]
    np.testing.assert_array_equal(e.q0, q0)
    assert e.X is None


def test_historian_applied_before_corrects_the_interval(tmp_path):
    """What the pump reports at tick k+1 for [t_k, t_k+1) is the D of that interval (the writer's correction)."""
    db = tmp_path / "run.sqlite"
    with Historian(db, meta={"Ts": repr(Ts)}) as h:
        for k in range(5):
            h.record(tick(k, D_applied=0.1, D_written=0.1), state=None, applied_before=0.02 if k == 3 else None)
    e = read_experiment(db)
    np.testing.assert_array_equal(e.D, [0.1, 0.1, 0.02, 0.1])


def test_historian_runs_from_the_first_good_sample_to_the_last(tmp_path):
    bad = {0: dict(verdict="stale", response="hold"), 1: dict(y=math.nan, y_status=None, verdict="no-update",
                                                                response="hold"), N - 1: dict(verdict="outlier")}
    e = read_experiment(make_historian(tmp_path / "run.sqlite", bad=bad))
    assert e.t0 == pytest.approx(2 * Ts) and e.y.size == N - 3
    assert e.y[0] == pytest.approx(0.32) and e.D[0] == pytest.approx(0.052)


def test_export_read_as_a_csv_is_the_same_experiment(tmp_path):
    """`pbrlab log export`'s trajectory.csv (y, D = D_applied, missed ticks as rows with only t) reads the same."""
    db = make_historian(tmp_path / "run.sqlite", missed=(9, 10))
    e = read_experiment(db)
    c = read_experiment(export(db, tmp_path / "out") / "trajectory.csv")
    assert (c.t0, c.Ts, c.n) == (e.t0, e.Ts, e.n) and c.X is None
    for name in ("y", "D", "q0"):
        np.testing.assert_array_equal(getattr(c, name), getattr(e, name))


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_csv_gaps_are_missing_samples_and_inputs_hold(tmp_path):
    p = write(tmp_path / "a.csv", "t, y, D, q0, X, note\n0,0.30,0.05,600,0.31,a\n0.25,0.31,0.06,700,0.32,b\n"
                                  "0.5,,0.07,,0.33,\n\n1.25,0.33,0.08,800,0.34,c\n1.5,0.34,0.09,800,0.35,d\n")
    e = read_experiment(p)
    assert e.Ts == 0.25 and e.n == 6 and e.name == "a.csv"
    np.testing.assert_array_equal(e.y, [0.30, 0.31, np.nan, np.nan, np.nan, 0.33, 0.34])
    np.testing.assert_array_equal(e.D, [0.05, 0.06, 0.07, 0.07, 0.07, 0.08])  # a row's D until the next row
    np.testing.assert_array_equal(e.q0, [600, 700, 700, 700, 700, 800])  # an empty q0 cell: the one before holds
    assert e.X is None  # missing samples: X is not known on them


def test_csv_with_X_on_a_full_grid(tmp_path):
    t = Ts * np.arange(6)
    rows = "".join(f"{float(ti)!r},{0.3 + i / 100},{0.05},{600},{0.3 + i / 99}\n" for i, ti in enumerate(t))
    e = read_experiment(write(tmp_path / "x.csv", "t,y,D,q0,X\n" + rows))
    np.testing.assert_allclose(e.X, 0.3 + np.arange(6) / 99, rtol=0, atol=0)
    assert [x.name for x in read_experiments([tmp_path / "x.csv", str(tmp_path / "x.csv")])] == ["x.csv"] * 2


BAD_CSV = {  # file text -> what the one line must name
    "t,y,D\n0,1,0\n": ["column(s) q0 missing", "row 1"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.1,abc,0.1,600\n": ["row 3", "column y", "'abc'"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.1,0.3,-0.1,600\n": ["row 3", "column D", ">= 0"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.1,inf,0.1,600\n": ["row 3", "column y", "finite"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.1,0.3,nan,600\n": ["row 3", "column D"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.2,0.3,0.1,600\n0.1,0.3,0.1,600\n": ["row 4", "column t", "increasing"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.1,0.3,0.1,600\n0.25,0.3,0.1,600\n": ["row 4", "column t", "whole multiple"],
    "t,y,D,q0\n0,0.3,0.1,600\n0.1,,0.1,600\n": ["1 good sample", "at least 2"],
    "t,y,D,q0\n0,0.3,0.1,600\n": ["1 row(s)", "at least 2"],
    "t,y,D,q0\n0,0.3,,600\n0.1,0.3,0.1,600\n": ["row 2", "column D", "an empty cell"],
    "t,y,D,q0,X\n0,0.3,0.1,600,0.3\n0.1,0.3,0.1,600,\n": ["row 3", "column X"],
    "t,y,D,q0\n0,0.3,0.1,-6\n0.1,0.3,0.1,600\n": ["row 2", "column q0"],
    "t,y,y,D,q0\n0,0.3,0.3,0.1,600\n": ["column y appears twice"],
}


@pytest.mark.parametrize("text", list(BAD_CSV))
def test_bad_csv_is_one_line_naming_row_and_column(tmp_path, text):
    p = write(tmp_path / "bad.csv", text)
    with pytest.raises(FitDataError) as exc:
        read_experiment(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg, msg
    assert "allowed" in msg or "at least 2" in msg, msg
    for part in BAD_CSV[text]:
        assert part in msg, msg


def test_neither_historian_nor_csv(tmp_path):
    import sqlite3

    binary = tmp_path / "blob.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE x (a)")
    conn.close()
    for p, part in ((binary, "neither a pbrlab historian nor a CSV"), (other, "not a pbrlab historian"),
                    (tmp_path / "absent.csv", "cannot be read")):
        with pytest.raises(FitDataError, match=part) as exc:
            read_experiment(p)
        assert "\n" not in str(exc.value) and str(p) in str(exc.value)


def test_bad_historians(tmp_path):
    cases = {
        "neg.sqlite": (dict(bad={3: dict(D_applied=-0.01)}), ["tick k=3", "column D_applied", ">= 0"]),
        "nots.sqlite": (dict(meta={"controller": "pi"}), ["no sampling period"]),
        # meta Ts checked by pbrlab.checks: a list, text that is no number, a bool (not 1 h), a period too long
        "list.sqlite": (dict(meta={"Ts": [0.1]}), ["meta Ts", "[0.1]", "> 0 h"]),
        "text.sqlite": (dict(meta={"Ts": "abc"}), ["meta Ts", "'abc'", "> 0 h"]),
        "bool.sqlite": (dict(meta={"Ts": True}), ["meta Ts", "True", "> 0 h"]),
        "zero.sqlite": (dict(meta={"Ts": "0.0"}), ["meta Ts", "> 0 h"]),
        "long.sqlite": (dict(meta={"Ts": "1e6"}), ["meta Ts", "too long", "at most 100 h"]),
        "off.sqlite": (dict(bad={5: dict(t=0.9)}), ["tick k=5", "column t", "off the grid"]),
        "few.sqlite": (dict(bad={k: dict(verdict="stale", response="hold") for k in range(1, N)}),
                       ["1 good sample", "at least 2"]),
    }
    for name, (kw, parts) in cases.items():
        with pytest.raises(FitDataError) as exc:
            read_experiment(make_historian(tmp_path / name, **kw))
        msg = str(exc.value)
        assert "\n" not in msg and name in msg, msg
        for part in parts:
            assert part in msg, msg


def test_a_csv_period_longer_than_the_predictor_takes_is_refused(tmp_path):
    """Ts = 1e6 h: the file, column t and the longest period named, not the predictor's internal n_sub."""
    p = tmp_path / "slow.csv"
    p.write_text("t,y,D,q0\n0,0.3,0.1,600\n1e6,0.3,0.1,600\n2e6,0.31,0.1,600\n")
    with pytest.raises(FitDataError) as exc:
        read_experiment(p)
    msg = str(exc.value)
    assert "\n" not in msg and "slow.csv: column t" in msg and "at most 100 h" in msg and "n_sub" not in msg, msg


def test_read_data_hashes_each_file_as_it_is_read(tmp_path):
    """The sha256 is the file's bytes when read (hashlib of them), kept with the path as given."""
    import hashlib

    from pbrlab.fit.data import read_data

    p = tmp_path / "x.csv"
    p.write_text("t,y,D,q0\n0,0.3,0.1,600\n0.1,0.31,0.1,600\n0.2,0.32,0.1,600\n")
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    (d,) = read_data([str(p)])
    p.write_text(p.read_text() + "0.3,0.33,0.1,600\n")  # the file grows after the read: the record does not
    assert d.path == str(p) and d.sha256 == digest and d.experiment.n == 2 and d.experiment.name == "x.csv"


def test_arguments_are_checked():
    with pytest.raises(TypeError, match="path"):
        read_experiment(3)
    with pytest.raises(TypeError, match="sequence"):
        read_experiments("a.csv")
    with pytest.raises(ValueError, match="1 to"):
        read_experiments([])
