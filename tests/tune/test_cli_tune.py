"""``pbrlab tune``: the default output folder, and a tune that spreads its candidates over workers."""

from __future__ import annotations

import json
from pathlib import Path

from pbrlab.cli import main

ROOT = Path(__file__).resolve().parents[2]

TINY = """\
[tune]
name = "tiny"
scenario = "light-step"
seeds = 1
validation_seeds = { start = 100, count = 1 }
generations = 1
popsize = 2
seed = 3

[[design]]
kind = "pi"
[design.search]
tau_c = [0.5, 2.0]
"""


def test_the_default_folder_is_made_when_results_does_not_exist(tmp_path, monkeypatch, capsys):
    # issue 16 item 15: with no results/ yet, `pbrlab tune SPEC` failed ("is not a directory"); sweep makes it
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["tune", str(spec)]) == 0, capsys.readouterr().err
    summary = json.loads((work / "results" / "tune-tiny" / "result" / "summary.json").read_text())
    assert summary["name"] == "tiny" and [d["label"] for d in summary["designs"]] == ["pi"]
