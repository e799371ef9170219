"""Running sweeps: the Parquet store, every execution mode, and resume after a real ``kill -9``."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pbrlab.batch import METRICS
from pbrlab.cli import main
from pbrlab.sweep.runner import run_sweep
from pbrlab.sweep.spec import load_spec, parse_spec
from pbrlab.sweep.store import SweepStore, load_results, read_manifest

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "examples" / "small.toml"

# Slow enough to be killed between its first and last chunk (20 chunks of 300 runs).
KILL_SPEC = """\
[sweep]
name = "kill"
scenario = "light-step"
Ts = 0.1
seeds = 2000
chunk = 300

[[controller]]
kind = "model-based"

[[controller]]
kind = "model-free"

[[controller]]
kind = "pi"
"""


@pytest.fixture(scope="module")
def small():
    return load_spec(SMALL)


@pytest.fixture(scope="module")
def reference(small, tmp_path_factory):
    """The small sweep, computed once in this process (this also compiles the engine)."""
    out = tmp_path_factory.mktemp("ref") / "small"
    res = run_sweep(small, out, progress=False)
    return res


def same(a: pa.Table, b: pa.Table) -> bool:
    """Bit-identical tables: ``Table.equals``, except that a NaN equals the same NaN (no-settling runs)."""
    if a.equals(b):
        return True
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = a.column(name), b.column(name)
        if x.null_count or y.null_count:
            return False
        x, y = x.to_numpy(), y.to_numpy()
        if x.dtype.kind == "f":
            x, y = x.view(np.uint64), y.view(np.uint64)
        if not np.array_equal(x, y):
            return False
    return True


def _stamps(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.glob("chunk-*.parquet")}


def test_in_process_sweep_has_every_run_once_with_its_metrics(small, reference):
    t = reference.table
    assert t.num_rows == small.n_runs == 36
    assert np.array_equal(t.column("run").to_numpy(), np.arange(small.n_runs))
    assert set(METRICS) <= set(t.column_names)
    assert set(small.rows(0, 1)) <= set(t.column_names)
    assert t.column("washout").type == "bool"
    assert sorted(reference.computed) == list(range(len(small.chunks())))
    man = read_manifest(reference.out)
    assert man["digest"] == small.digest and man["n_runs"] == 36 and man["n_chunks"] == 5
    assert parse_spec(man["spec"]).digest == small.digest
    assert sorted(p.name for p in (reference.out / "chunks").iterdir()) == [
        f"chunk-{i:06d}.parquet" for i in range(5)]
    assert same(load_results(reference.out), t)
    # rows and metrics match the spec's own decoding, run by run
    rows = small.rows(0, small.n_runs)
    assert t.column("label").to_pylist() == rows["label"].tolist()
    assert np.array_equal(t.column("model.mu0").to_numpy(), rows["model.mu0"])
    iae = t.column("IAE").to_numpy()
    assert np.isfinite(iae).all() and (iae > 0).all()


def test_two_worker_processes_give_the_identical_table(small, reference, tmp_path):
    res = run_sweep(small, tmp_path / "w2", workers=2, progress=False)
    assert same(res.table, reference.table)


def test_existing_output_is_refused_without_resume(small, reference):
    before = _stamps(reference.out / "chunks")
    with pytest.raises(ValueError, match="use --resume or another --out"):
        run_sweep(small, reference.out, progress=False)
    assert _stamps(reference.out / "chunks") == before


def test_resume_with_a_changed_spec_is_refused_and_touches_nothing(small, reference):
    data = small.to_dict()
    data["grid"]["noise"] = [0.0, 0.02]
    changed = parse_spec(data)
    assert changed.n_runs == small.n_runs and changed.digest != small.digest
    before = _stamps(reference.out / "chunks")
    with pytest.raises(ValueError, match="digest"):
        run_sweep(changed, reference.out, resume=True, progress=False)
    assert _stamps(reference.out / "chunks") == before


def test_resume_redoes_bad_and_missing_chunks_only(small, reference, tmp_path, capsys):
    out = tmp_path / "small"
    shutil.copytree(reference.out, out)
    chunks = out / "chunks"
    (chunks / "chunk-000001.parquet").unlink()
    shutil.copy(chunks / "chunk-000000.parquet", chunks / "chunk-000003.parquet")  # wrong run ids
    (chunks / ".tmp-chunk-000002.parquet.123.abcd").write_bytes(b"half a file")  # a write cut short
    assert SweepStore(out, small).done_chunks() == {0, 2, 4}
    with pytest.raises(ValueError, match="incomplete"):
        load_results(out)
    assert load_results(out, partial=True).num_rows == 8 * 2 + 4
    kept = {k: v for k, v in _stamps(chunks).items() if k != "chunk-000003.parquet"}
    capsys.readouterr()
    res = run_sweep(small, out, resume=True, progress=True)
    assert sorted(res.computed) == [1, 3] and res.runs_computed == 16
    assert same(res.table, reference.table)
    assert {k: _stamps(chunks)[k] for k in kept} == kept
    assert not list(chunks.glob(".tmp-*"))
    bar = capsys.readouterr().err
    assert "20/36" in bar and "36/36" in bar and "run/s" in bar  # resumed runs count as done
    again = run_sweep(small, out, resume=True, progress=False)  # nothing left to do
    assert again.computed == [] and same(again.table, reference.table)


def test_resume_after_kill_9_computes_only_the_missing_chunks(reference, tmp_path, capsys):
    spec_path = tmp_path / "kill.toml"
    spec_path.write_text(KILL_SPEC)
    spec = load_spec(spec_path)
    n_chunks = len(spec.chunks())
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "pbrlab", "sweep", str(spec_path), "--out", str(out),
                             "--no-progress"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    chunks = out / "chunks"
    deadline = time.monotonic() + 120
    try:
        while not (chunks.is_dir() and any(chunks.glob("chunk-*.parquet"))):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no chunk written in time"
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    survived = _stamps(chunks)
    assert 1 <= len(survived) < n_chunks
    for name in survived:  # a chunk file is complete or absent, never half-written
        index = int(name[6:12])
        c = spec.chunks()[index]
        assert np.array_equal(pq.read_table(chunks / name).column("run").to_numpy(), np.arange(c.start, c.stop))

    capsys.readouterr()
    assert main(["sweep", str(spec_path), "--out", str(out), "--resume", "--no-progress"]) == 0
    captured = capsys.readouterr()
    done = len(survived)
    assert f"{done} of {n_chunks} chunks done, computing {n_chunks - done}" in captured.err
    assert f"sweep kill: {spec.n_runs} runs in {out}" in captured.out
    after = _stamps(chunks)
    assert {k: after[k] for k in survived} == survived  # the survivors were not rewritten
    assert len(after) == n_chunks

    resumed = load_results(out)
    full = run_sweep(spec, tmp_path / "uninterrupted", progress=False).table
    assert np.array_equal(resumed.column("run").to_numpy(), np.arange(spec.n_runs))  # none lost, none twice
    assert same(resumed, full)


def test_dask_cluster_gives_the_rows_of_local_mode(small, reference, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        res = run_sweep(small, tmp_path / "dask", dask_address=cluster.scheduler_address, progress=False)
    assert same(res.table, reference.table)
    assert sorted(res.computed) == list(range(len(small.chunks())))


def test_a_second_sweep_on_the_same_folder_is_refused(small, tmp_path):
    from pbrlab.sweep.runner import SweepRefused, _lock

    out = tmp_path / "busy"
    run_sweep(small, out, progress=False)
    held = _lock(out)  # as a running sweep holds it
    try:
        with pytest.raises(SweepRefused, match="another pbrlab sweep is writing"):
            run_sweep(small, out, resume=True, progress=False)
    finally:
        held.release()
    assert run_sweep(small, out, resume=True, progress=False).computed == []


def test_summary_of_a_sweep_over_scenarios(tmp_path):
    spec = parse_spec({"sweep": {"name": "two", "scenario": ["light-step", "daylight"], "seeds": 2, "chunk": 4},
                       "grid": {"noise": [0.0, 0.01]}, "controller": [{"kind": "pi"}]})
    res = run_sweep(spec, tmp_path / "two", progress=False)
    assert res.table.num_rows == 8
    md = (tmp_path / "two" / "summary.md").read_text()
    assert "light-step" in md and "daylight" in md


def test_resume_refuses_a_store_of_another_pbrlab_version(small, tmp_path):
    import json

    from pbrlab.sweep.runner import SweepRefused

    out = tmp_path / "old"
    run_sweep(small, out, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["pbrlab_version"] = "0.0.1"
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SweepRefused, match="written by pbrlab '0.0.1'"):
        run_sweep(small, out, resume=True, progress=False)


# --- one sweep per store, from its first instant ---------------------------------------------------

TINY = """\
[sweep]
name = "race"
scenario = "light-step"
seeds = 1

[[controller]]
kind = "pi"
"""

# `python -m pbrlab sweep ...`, with a start line: each process imports first, says it is ready, waits
# for the other, then runs the command (pbrlab.cli.main, as `-m pbrlab` does), so that the two sweeps
# reach the folder within a millisecond of each other instead of a noisy second apart.
RACER = """\
import sys, time
from pathlib import Path
import pbrlab.sweep.runner  # noqa: F401 (imported before the start line)
from pbrlab.cli import main
ready, other = Path(sys.argv[1]), Path(sys.argv[2])
ready.touch()
deadline = time.monotonic() + 60
while not other.exists() and time.monotonic() < deadline:
    time.sleep(0.0002)
sys.exit(main(sys.argv[3:]))
"""


def test_two_sweeps_started_together_on_a_new_folder(reference, tmp_path):
    # Before, about one round in twelve ended in a traceback ("output directory ... is not empty", from
    # the store) and others in a refusal calling the sweep being created "not a pbrlab sweep". Now the
    # lock is taken before the folder is looked at: each round has one sweep that succeeds and one clean
    # refusal, "another pbrlab sweep is writing" while the first runs, or "already holds pbrlab results"
    # had the first finished before the second looked (without --resume a second success is impossible).
    spec = tmp_path / "race.toml"
    spec.write_text(TINY)
    seen = []
    for r in range(10):
        out = tmp_path / f"out{r}"
        flags = [tmp_path / f"ready-{r}-{k}" for k in range(2)]
        procs = [subprocess.Popen([sys.executable, "-c", RACER, str(flags[k]), str(flags[1 - k]), "sweep", str(spec),
                                   "--out", str(out), "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for k in range(2)]
        results = []
        try:
            for p in procs:
                stdout, stderr = p.communicate(timeout=300)
                results.append((p.returncode, stdout, stderr))
        finally:
            for p in procs:
                p.kill()
                p.wait()
        assert sorted(rc for rc, _, _ in results) == [0, 2], results
        ((_, won, won_err),) = [x for x in results if x[0] == 0]
        ((_, lost, lost_err),) = [x for x in results if x[0] == 2]
        assert won.startswith(f"sweep race: 1 runs in {out}, ") and "Traceback" not in won_err, results
        lines = lost_err.splitlines()
        assert lost == "" and len(lines) == 1, results
        busy = (f"pbrlab: error: another pbrlab sweep is writing {str(out)!r}; wait for it to end or choose "
                "another --out")
        done = (f"pbrlab: error: output directory {str(out)!r} already holds pbrlab results; use --resume",
                f"pbrlab: error: output directory {str(out)!r} already holds this sweep; use --resume")
        assert lines[0] == busy or lines[0].startswith(done), lines[0]
        seen.append(lines[0] == busy)
        assert load_results(out).num_rows == 1 and (out / "summary.md").is_file()
    assert any(seen)  # the two sweeps did overlap


def test_a_folder_holding_only_a_lock_file_counts_as_empty(small, reference, tmp_path):
    out = tmp_path / "claimed"
    out.mkdir()
    (out / ".pbrlab.lock").touch()  # a sweep killed right after it took the lock
    assert same(run_sweep(small, out, progress=False).table, reference.table)


def test_another_sweeps_writability_probe_does_not_make_a_claimed_folder_non_empty(small, reference, tmp_path,
                                                                                    monkeypatch):
    # The race the test above caught about one round in four: the second sweep judges the folder before
    # taking the lock and, the folder existing (made by the first one's lock), probed writability *inside* it,
    # while the first one, holding the lock, found it "not empty" (a traceback from SweepStore.create).
    import pbrlab.io as pio
    from pbrlab.sweep.runner import check_out
    from pbrlab.sweep.store import is_empty

    out = tmp_path / "claimed"
    out.mkdir()
    (out / ".pbrlab.lock").touch()
    seen = []
    mkdtemp = pio.tempfile.mkdtemp

    def probing(*args, **kwargs):  # what the lock holder sees while the other sweep's probe exists
        made = mkdtemp(*args, **kwargs)
        seen.append((Path(made).parent == out, is_empty(out)))
        return made

    monkeypatch.setattr(pio.tempfile, "mkdtemp", probing)
    assert check_out(small, out) is False
    assert seen == [(True, True)]
    monkeypatch.undo()
    (out / (pio.PROBE_PREFIX + "left")).mkdir()  # caught mid-probe: the sweep takes the folder
    assert same(run_sweep(small, out, progress=False).table, reference.table)
    mine = tmp_path / "mine"  # a user's folder or file that only looks like a probe is theirs
    (mine / (pio.PROBE_PREFIX + "data")).mkdir(parents=True)
    (mine / (pio.PROBE_PREFIX + "data") / "x.csv").write_text("1")
    (tmp_path / "mine2").mkdir()
    (tmp_path / "mine2" / (pio.PROBE_PREFIX + "notes.txt")).write_text("keep")
    assert not is_empty(mine) and not is_empty(tmp_path / "mine2")
    with pytest.raises(ValueError, match="is not empty and is not a pbrlab sweep"):
        run_sweep(small, mine, progress=False)


def test_where_fcntl_is_missing_the_lock_still_excludes(small, reference, tmp_path, monkeypatch):
    # filelock's FileLock is flock where fcntl exists and a lock by the file's existence where it does
    # not; the runner refuses the same way with either, and says how to clear a lock left by a kill.
    from filelock import SoftFileLock

    import pbrlab.sweep.runner as runner

    monkeypatch.setattr(runner, "LOCK_CLASS", SoftFileLock)
    out = tmp_path / "soft"
    run_sweep(small, out, progress=False)
    held = runner._lock(out)
    try:
        with pytest.raises(runner.SweepRefused, match=r"^another pbrlab sweep is writing .*; if none runs, a killed "
                                                      r"one left '.*\.pbrlab\.lock': remove it$"):
            run_sweep(small, out, resume=True, progress=False)
    finally:
        held.release()
    assert run_sweep(small, out, resume=True, progress=False).computed == []


# --- local workers: our own process handles --------------------------------------------------------

@pytest.fixture(scope="module")
def slow(tmp_path_factory):
    path = tmp_path_factory.mktemp("slow") / "kill.toml"
    path.write_text(KILL_SPEC)
    return load_spec(path)


def _workers_of(gen, before: set) -> list:
    import multiprocessing as mp

    next(gen)  # the workers have started and one chunk is done
    return [p for p in mp.active_children() if p not in before]


def test_workers_stop_when_the_caller_stops(slow, reference):
    import multiprocessing as mp

    from pbrlab.sweep.runner import _local_pool

    before = set(mp.active_children())
    gen = _local_pool(slow.to_dict(), [c.index for c in slow.chunks()], 2)
    workers = _workers_of(gen, before)
    assert len(workers) == 2 and all(p.is_alive() for p in workers)
    t0 = time.monotonic()
    gen.close()  # as the runner does on Ctrl-C or a failed write
    assert time.monotonic() - t0 < 10
    assert all(p.exitcode is not None for p in workers)
    assert set(mp.active_children()) <= before


def test_a_failed_chunk_stops_the_workers_and_raises_its_error(slow, reference):
    import multiprocessing as mp

    from pbrlab.sweep.runner import _local_pool

    before = set(mp.active_children())
    with pytest.raises(IndexError) as info:  # chunk 10**6 does not exist: compute_chunk fails in the worker
        list(_local_pool(slow.to_dict(), [0, 10**6, *range(1, 10)], 2))
    assert any("raised in a sweep worker process" in note for note in info.value.__notes__)
    assert set(mp.active_children()) <= before


def test_a_killed_worker_ends_the_sweep_with_one_line(slow, reference):
    import multiprocessing as mp

    from pbrlab.sweep.runner import WorkerDied, _local_pool

    before = set(mp.active_children())
    gen = _local_pool(slow.to_dict(), [c.index for c in slow.chunks()], 2)
    workers = sorted(_workers_of(gen, before), key=lambda p: p.name)  # the runner checks them in this order
    # Both are killed, as the out-of-memory killer would: one worker alone may still be importing pbrlab when
    # the other has done the first chunk, and a worker that dies holding no chunk loses nothing.
    for p in workers:
        os.kill(p.pid, signal.SIGKILL)
    t0 = time.monotonic()
    with pytest.raises(WorkerDied) as info:
        for _ in gen:  # chunks already in the pipe still arrive; then the loss is noticed
            assert time.monotonic() - t0 < 60
    assert str(info.value) == (f"sweep worker process {workers[0].pid} was killed by signal 9 before its chunk was "
                               "done; the chunks finished so far are kept: continue with --resume")
    assert isinstance(info.value, OSError)  # the CLI prints an OSError as one line, exit status 2
    assert set(mp.active_children()) <= before
