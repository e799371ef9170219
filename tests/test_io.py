"""Output folders (:func:`pbrlab.io.output_dir`): atomic replacement, symlinks, refused places, killed writers."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import pbrlab.io as pio
from pbrlab.io import MARKER, check_output_dir, output_dir

ROOT = Path(__file__).resolve().parents[1]


def _write(dest: Path, text: str) -> None:
    with output_dir(dest) as tmp:
        (tmp / "ok").write_text(text)


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _exchange_works_here(folder: Path) -> bool:
    """Whether this system and file system swap two folders with renameat2(RENAME_EXCHANGE) (asked directly)."""
    import ctypes

    if not sys.platform.startswith("linux") or not hasattr(ctypes.CDLL(None), "renameat2"):
        return False
    a, b = folder / "probe-a", folder / "probe-b"
    a.mkdir()
    b.mkdir()
    try:
        return ctypes.CDLL(None).renameat2(-100, os.fsencode(a), -100, os.fsencode(b), 2) == 0
    finally:
        a.rmdir()
        b.rmdir()


# --- atomic replacement ----------------------------------------------------------------------------

READER = """\
import os, sys, time
path, stop = sys.argv[1], sys.argv[2]
print("ready", flush=True)
misses = polls = 0
deadline = time.monotonic() + 60
while not os.path.exists(stop) and time.monotonic() < deadline:
    for _ in range(200):
        polls += 1
        misses += not os.path.exists(path)
print(misses, polls, flush=True)
"""


def test_a_reader_never_sees_the_destination_missing(tmp_path):
    # Before, the old folder was renamed away and the new one renamed in: two renames with a gap in
    # which the destination did not exist. On Linux it is now one renameat2(RENAME_EXCHANGE).
    if not _exchange_works_here(tmp_path):
        pytest.skip("renameat2(RENAME_EXCHANGE) is not available here: the documented two-rename gap applies")
    dest = tmp_path / "R"
    _write(dest, "0")
    stop = tmp_path / "stop"
    reader = subprocess.Popen([sys.executable, "-c", READER, str(dest / "ok"), str(stop)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert select.select([reader.stdout], [], [], 60)[0] and reader.stdout.readline() == "ready\n"
        for i in range(300):
            _write(dest, str(i))
        stop.touch()
        misses, polls = map(int, reader.communicate(timeout=60)[0].split())
    finally:
        reader.kill()
        reader.wait()
    assert polls > 0 and misses == 0
    assert (dest / "ok").read_text() == "299" and _hidden(tmp_path) == []


def test_without_renameat2_two_renames_replace_the_output(tmp_path, monkeypatch):
    monkeypatch.setattr(pio, "_renameat2_function", lambda: None)  # other systems, old kernels
    dest = tmp_path / "R"
    _write(dest, "old")
    renames = []
    real_rename = Path.rename
    monkeypatch.setattr(Path, "rename", lambda self, target: renames.append(Path(target).name.split("-")[0])
                        or real_rename(self, target))
    _write(dest, "new")
    assert renames == [".R.old", "R"]  # the documented gap: the old folder aside, then the new one in
    assert (dest / "ok").read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["R"]


def test_a_failed_block_leaves_the_old_output_and_nothing_else(tmp_path):
    dest = tmp_path / "R"
    _write(dest, "old")
    with pytest.raises(RuntimeError, match="boom"), output_dir(dest) as tmp:
        (tmp / "ok").write_text("half")
        raise RuntimeError("boom")
    assert (dest / "ok").read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["R"]


def test_a_folder_that_appears_during_the_run_is_never_replaced(tmp_path):
    dest = tmp_path / "R"
    with pytest.raises(FileExistsError, match="appeared during the run and is not a pbrlab output"), \
            output_dir(dest) as tmp:
        (tmp / "ok").write_text("new")
        dest.mkdir()
        (dest / "thesis.tex").write_text("precious")  # written by someone else meanwhile
    assert sorted(p.name for p in dest.iterdir()) == ["thesis.tex"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]
    dest.joinpath("thesis.tex").unlink()
    with output_dir(dest) as tmp:  # an empty folder that appeared is fine to replace
        (tmp / "ok").write_text("new")
    assert sorted(p.name for p in dest.iterdir()) == [MARKER, "ok"]


# --- symlinks ----------------------------------------------------------------------------------------

def test_a_symlink_is_written_through_and_kept(tmp_path):
    # Before, the link was replaced by a real folder and a `.link.old-*` symlink was left behind.
    disk = tmp_path / "disk"
    disk.mkdir()
    target = disk / "results"
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)  # dangling: the target is created
    _write(link, "first")
    _write(link, "second")  # an earlier output in the target is replaced
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert (target / "ok").read_text() == "second" and (target / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["disk", "link"]
    assert sorted(p.name for p in disk.iterdir()) == ["results"]


def test_a_symlink_to_a_foreign_folder_is_refused(tmp_path):
    target = tmp_path / "mine"
    target.mkdir()
    (target / "thesis.tex").write_text("precious")
    link = tmp_path / "link"
    link.symlink_to(target)
    with pytest.raises(ValueError, match="'.*link' is not empty and is not a pbrlab output"):
        check_output_dir(link)
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    with pytest.raises(ValueError, match="is a symlink that resolves to nothing"):
        check_output_dir(loop)


def test_simulate_into_a_symlinked_folder(tmp_path, capsys):
    from pbrlab.cli import main

    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "out"
    link.symlink_to(target)
    assert main(["simulate", "light-step", "--controller", "pi", "--out", str(link)]) == 0
    assert link.is_symlink() and sorted(p.name for p in target.iterdir()) == [MARKER, "metrics.json",
                                                                             "trajectory.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "target"]


# --- places a rename cannot replace ----------------------------------------------------------------

@pytest.mark.parametrize("where", [".", "..", "sub/..", "/"])
def test_the_current_folder_and_its_parents_are_refused(where, tmp_path, monkeypatch):
    # Before, `simulate --out .` ran the whole simulation, then failed: "Device or resource busy: .".
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    monkeypatch.chdir(work)
    with pytest.raises(ValueError, match=f"^output folder '{where}' is the current directory or holds it"):
        check_output_dir(where)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"] and [p.name for p in work.iterdir()] == ["sub"]


def test_a_mount_point_is_refused(tmp_path, monkeypatch):
    mount = tmp_path / "mnt"
    mount.mkdir()
    monkeypatch.setattr(os.path, "ismount", lambda p: Path(p) == mount)
    with pytest.raises(ValueError, match="is a mount point, which a rename cannot replace"):
        check_output_dir(mount)


# --- killed writers ----------------------------------------------------------------------------------

WRITER = """\
import sys, time
from pbrlab.io import output_dir
with output_dir(sys.argv[1]) as tmp:
    (tmp / "data.bin").write_bytes(bytes(100_000))
    print(tmp, flush=True)
    time.sleep(120)
"""


def _writer(dest: Path) -> tuple[subprocess.Popen, Path]:
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(dest)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    ready = select.select([proc.stdout], [], [], 60)[0]
    assert ready, "the writer did not start in time"
    return proc, Path(proc.stdout.readline().strip())


def test_a_rerun_removes_the_partial_folder_of_a_killed_writer(tmp_path):
    # Before, a `pbrlab reproduce` killed with kill -9 left its hidden .R.partial-* folder for ever.
    dest = tmp_path / "R"
    killed, partial = _writer(dest)
    live, kept = _writer(dest)
    try:
        os.kill(killed.pid, signal.SIGKILL)
        killed.wait(timeout=60)
        assert partial.is_dir() and partial.name.startswith(".R.partial-")
        foreign = tmp_path / ".R.partial-00000000-1-abcdefgh"  # another host's writer: not judged here
        foreign.mkdir()
        _write(dest, "rerun")
        assert not partial.exists()
        assert kept.is_dir() and foreign.is_dir()  # a live writer's folder is left alone
        assert (dest / "ok").read_text() == "rerun"
    finally:
        for proc in (killed, live):
            proc.kill()
            proc.wait()
