"""``pbrlab study light``: the report written whole, a user's mistake one line and exit status 2."""

from __future__ import annotations

import json

import pytest

from pbrlab import cli


@pytest.mark.slow
def test_study_light_writes_the_report(tmp_path, capsys):
    out = tmp_path / "light"
    assert cli.main(["study", "light", "--out", str(out), "--seeds", "2"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "figures", "light.html", "light.json", "light.md"]
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "actuator.png", "backlight.png", "led.png", "loop.png", "mu.png", "value.png"]
    data = json.loads((out / "light.json").read_text())
    assert data["backlight"]["q0"] == [100.0, 600.0, 1000.0] and data["seeds"] == 2
    assert [r["electricity"] for r in data["value"]] == [0.05, 0.15, 0.3]
    assert "P_gamma / P*" in (out / "light.md").read_text()
    assert [(r["case"], r["electricity"]) for r in data["actuator"]["periodic"]] == [
        (c, e) for c in ("daylight", "led") for e in (0.05, 0.15, 0.3)]
    assert [r["D"] for r in data["led_loop"]["constant"]] == [0.035, 0.045, 0.05]
    assert "The back-light rule by the LED" in (out / "light.md").read_text()
    assert [r["design"] for r in data["mu_case2"]] == [r["design"] for r in data["mu"]]
    assert "light.html" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0"], "--seeds must be an integer from 1"),
    (["--out", ""], "--out must name a directory"),
])
def test_study_light_mistakes_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["study", "light", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pbrlab: error: ") and message in err[0]
    assert list(tmp_path.iterdir()) == []  # nothing written
