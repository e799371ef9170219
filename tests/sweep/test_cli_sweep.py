"""``pbrlab sweep``: one-line errors with exit status 2 and nothing created; a sweep that works."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pbrlab.sweep.runner as runner
from pbrlab.cli import main
from pbrlab.sweep.store import LOCK, load_results

SMALL = str(Path(__file__).resolve().parents[2] / "examples" / "small.toml")


def _error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pbrlab: error: "), captured.err
    return lines[0]


def test_bad_spec_key_is_one_line_and_creates_nothing(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('[sweep]\nname = "bad"\nchunks = 8\n\n[[controller]]\nkind = "pi"\n')
    out = tmp_path / "out"
    assert "'chunks'" in _error(capsys, ["sweep", str(spec), "--out", str(out)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_missing_spec_file(tmp_path, capsys):
    line = _error(capsys, ["sweep", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")])
    assert "nope.toml" in line
    assert list(tmp_path.iterdir()) == []


def test_foreign_non_empty_out_is_refused_and_left_alone(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert "not a pbrlab sweep" in _error(capsys, ["sweep", SMALL, "--out", str(out)])
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    assert (out / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize(("extra", "words"), [
    (["--workers", "0"], "--workers must be an integer from 1 to 4096"),
    (["--workers", "5000"], "--workers must be an integer from 1 to 4096"),
    (["--workers", "two"], "--workers"),
    (["--dask", "tcp://127.0.0.1:8786", "--workers", "2"], "--dask and --workers"),
    (["--dask", "nonsense"], "cannot connect to the Dask scheduler"),
    (["--out", " "], "--out"),
])
def test_bad_options_are_one_line_and_create_nothing(tmp_path, capsys, extra, words):
    argv = ["sweep", SMALL, "--out", str(tmp_path / "out"), *extra]
    assert words in _error(capsys, argv)
    assert list(tmp_path.iterdir()) == []


def test_sweep_writes_the_default_folder_then_refuses_to_overwrite_it(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", SMALL, "--no-progress"]) == 0
    captured = capsys.readouterr()
    out = Path("results") / "sweep-small"
    lines = captured.out.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sweep small: 36 runs in {out}, ") and lines[0].endswith(" s")
    assert captured.err == ""  # --no-progress
    assert sorted(p.name for p in out.iterdir()) == sorted([".pbrlab", LOCK, "chunks", "figures", "manifest.json",
                                                            "summary.json", "summary.md"])
    # the figures the command draws after the run, listed in the summary
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == ["IAE_model_mu0_noise.png", "abs_offset_model_mu0_noise.png", "distribution_offset_pct.png",
                       "offset_vs_model_mu0.png", "success_model_mu0_noise.png"]
    assert sorted(json.loads((out / "summary.json").read_text())["figures"]) == [f"figures/{f}" for f in figures]
    assert "## Figures" in (out / "summary.md").read_text()
    assert len(list((out / "chunks").glob("chunk-*.parquet"))) == 5
    assert np.array_equal(load_results(out).column("run").to_numpy(), np.arange(36))

    assert "use --resume or another --out" in _error(capsys, ["sweep", SMALL, "--no-progress"])
    assert main(["sweep", SMALL, "--resume", "--no-progress"]) == 0  # nothing left: computes nothing
    assert "(0 computed now)" in capsys.readouterr().out


def test_ctrl_c_exits_130_and_keeps_finished_chunks_for_resume(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    real = runner.compute_chunk

    def interrupted(spec_dict, index):
        if index == 2:
            raise KeyboardInterrupt
        return real(spec_dict, index)

    monkeypatch.setattr(runner, "compute_chunk", interrupted)
    assert main(["sweep", SMALL, "--out", str(out), "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "--resume" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk-000000.parquet", "chunk-000001.parquet"]

    monkeypatch.setattr(runner, "compute_chunk", real)
    assert main(["sweep", SMALL, "--out", str(out), "--resume", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "2 of 5 chunks done, computing 3" in captured.err
    assert "(20 computed now)" in captured.out
    assert np.array_equal(load_results(out).column("run").to_numpy(), np.arange(36))
