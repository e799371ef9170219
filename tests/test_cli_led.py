"""``pbrlab simulate --led``: the run's LED from the flags, written as trajectory.csv's q_led; bad flags one line."""

from __future__ import annotations

import numpy as np
import pytest

from pbrlab import cli, get_scenario, simulate
from pbrlab.control import LightBounds
from pbrlab.registry import get_kind


def test_led_flags_give_simulate_s_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "led", "--controller", "pi", "--led-init", "300", "--led-rate", "200",
                     "--out", str(out)]) == 0
    data = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    ref = simulate(get_scenario("led"), get_kind("pi").make(), led=LightBounds(q_init=300.0, rate=200.0))
    assert np.array_equal(data["q_led"], ref.q_led) and np.array_equal(data["X"], ref.X)
    assert np.all(data["q_led"] == 300.0)  # pi asks for no light: the LED holds its first light


def test_without_led_flags_there_is_no_led_column(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "light-step", "--controller", "pi", "--out", str(out)]) == 0
    assert "q_led" not in (out / "trajectory.csv").read_text().splitlines()[0].split(",")


@pytest.mark.parametrize("argv, message", [
    (["--led-min", "500", "--led-max", "400"], "--led: q_max must be finite and > 500"),
    (["--led-rate", "0"], "--led: rate"),
    (["--led-init", "5000"], "--led: q_init"),
])
def test_bad_led_flags_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["simulate", "led", "--controller", "pi", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pbrlab: error: ") and message in err[0]
    assert list(tmp_path.iterdir()) == []
