"""The virtual plant's sensors besides y (issue 19, item 1): G(L) and the oxygen rate in simulate, batch and gym."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pbrlab import ModelFreeController, PIController, SimplifiedModel, TakacheModel, get_scenario, simulate
from pbrlab.batch import simulate_batch
from pbrlab.cli import main
from pbrlab.control import Sample
from pbrlab.io import write_trajectory_csv
from pbrlab.models.light import optical_properties
from pbrlab.models.params import SECONDS_PER_HOUR, PlantParams
from pbrlab.sensors import SENSORS, check_sensors, oxygen_conversion, sensor_draws, true_value

BOTH = ("light_back", "oxygen_rate")
SC = get_scenario("light-step")


def same(a, b):
    np.testing.assert_array_equal(a, b)  # nan == nan here


def two_flux_back(X, q0):
    """G(z = L) of the paper's eq. (5) as printed: 2 q0 ((1+alpha) - (1-alpha)) / ((1+alpha)^2 e^{delta L}
    - (1-alpha)^2 e^{-delta L}), delta = X sqrt(Ea (Ea + 2 b Es)), alpha = sqrt(Ea / (Ea + 2 b Es)), with Table 1's
    fits of Ea(q0), Es(q0) (:func:`pbrlab.models.light.optical_properties`)."""
    p = PlantParams()
    Ea, Es = optical_properties(q0, p)
    alpha = np.sqrt(Ea / (Ea + 2.0 * p.b * Es))
    dL = X * np.sqrt(Ea * (Ea + 2.0 * p.b * Es)) * p.L
    return 2.0 * q0 * 2.0 * alpha / ((1.0 + alpha) ** 2 * np.exp(dL) - (1.0 - alpha) ** 2 * np.exp(-dL))


class Recorder:
    """A user's controller: D = 0.05 h^-1, and every Sample kept."""

    def __init__(self):
        self.samples = []

    def reset(self):
        self.samples = []

    def step(self, sample):
        self.samples.append(sample)
        return 0.05


def test_without_sensors_every_result_is_as_before_and_no_column_is_added():
    a = simulate(SC, ModelFreeController(), seed=3)
    b = simulate(SC, ModelFreeController(), seed=3, sensors=())
    assert list(a.columns()) == ["t", "q0", "X", "y", "y_ref", "D", "F_est"] and a.sensors == {}
    assert a.light_back is None and a.oxygen_rate is None and "sensors" not in a.settings
    for k in ("X", "y", "D", "F_est"):
        same(getattr(a, k), getattr(b, k))
    rec = Recorder()
    simulate(SC, rec, seed=1)
    assert all(s.light_back is None and s.oxygen_rate is None for s in rec.samples)


@pytest.mark.parametrize("make", [ModelFreeController, PIController], ids=["model-free", "pi"])
def test_sensors_change_nothing_else_and_read_the_true_state(make):
    a = simulate(SC, make(), seed=3, noise=0.01)
    b = simulate(SC, make(), seed=3, noise=0.01, sensors=("oxygen_rate", "light_back"))  # any order
    for k in ("X", "y", "D"):  # the sensors draw from streams of their own; the controller runs from Python
        same(getattr(a, k), getattr(b, k))
    assert list(b.columns())[6:8] == list(BOTH) and b.settings["sensors"] == {"light_back": 0.02, "oxygen_rate": 0.05}
    quiet = simulate(SC, make(), seed=3, noise=0.01, sensors=BOTH, sensor_noise={"light_back": 0.0,
                                                                                    "oxygen_rate": 0.0})
    # noise-free: G(L) of the paper's eq. (5), and <J_O2> X with CONV <J_O2> = mu (eq. 2)
    np.testing.assert_allclose(quiet.light_back, two_flux_back(quiet.X, quiet.q0), rtol=1e-12)
    mu = TakacheModel().specific_growth_rate(quiet.X, quiet.q0)
    np.testing.assert_allclose(quiet.oxygen_rate * 0.024 / 1.183 * SECONDS_PER_HOUR / quiet.X, mu, rtol=1e-12)
    # with noise: value (1 + s eps), eps the sensor's own stream
    eps = sensor_draws(3, BOTH, {"light_back": 0.02, "oxygen_rate": 0.05}, b.t.size - 1)
    for s, lvl in (("light_back", 0.02), ("oxygen_rate", 0.05)):
        np.testing.assert_allclose(b.sensors[s], getattr(quiet, s) * (1.0 + lvl * eps[s]), rtol=1e-14)
        assert 0.5 * lvl < np.std(b.sensors[s] / getattr(quiet, s) - 1.0) < 2.0 * lvl


def test_a_python_controller_gets_the_readings_in_its_sample():
    rec = Recorder()
    tr = simulate(SC, rec, seed=2, sensors=("light_back",))
    assert [s.light_back for s in rec.samples] == list(tr.light_back)
    assert all(s.oxygen_rate is None for s in rec.samples) and tr.oxygen_rate is None
    alone = simulate(SC, Recorder(), seed=2, sensors=BOTH)
    same(alone.light_back, tr.light_back)  # one stream per sensor: asking for the other changes nothing


def test_the_batch_records_the_same_readings_and_nothing_else_changes():
    runs = {"controller": ["model-free", "pi", "growth-rate"], "seed": np.array([3, 4, 5]),
            "plant.K": [120.0, 110.0, 120.0]}
    r0 = simulate_batch(runs, record=True)
    r = simulate_batch({**runs, "sensor.oxygen_rate": [0.05, 0.1, 0.0]}, record=True, sensors=BOTH)
    for k in ("X", "y", "D", "F_est"):
        same(getattr(r0, k), getattr(r, k))
    for k in r0.metrics:
        same(r0.metrics[k], r.metrics[k])
    assert r0.sensors == {} and set(r.sensors) == set(BOTH) and r.sensors["light_back"].shape == r.X.shape
    tr = r.trajectory(1)
    one = simulate(SC, PIController(), seed=4, plant=TakacheModel(K=110.0), sensors=BOTH,
                   sensor_noise={"oxygen_rate": 0.1})
    same(tr.light_back, one.light_back)
    same(tr.oxygen_rate, one.oxygen_rate)
    assert tr.settings["sensors"] == {"light_back": 0.02, "oxygen_rate": 0.1} == one.settings["sensors"]
    np.testing.assert_allclose(r.sensors["oxygen_rate"][2], true_value("oxygen_rate", r.X[2], r.q0), rtol=1e-15)


@pytest.mark.parametrize("kw,exc,match", [
    ({"sensors": ("light_back", "ph")}, ValueError, r"unknown sensor 'ph'; allowed: light_back, oxygen_rate"),
    ({"sensors": "light_back,oxygen_rate"}, ValueError, "unknown sensor 'light_back,oxygen_rate'"),
    ({"sensors": ("light_back", "light_back")}, ValueError, "at most once"),
    ({"sensors": (1,)}, TypeError, "sensors must be a sequence of names"),
    ({"sensors": BOTH, "sensor_noise": {"light_back": -0.1}}, ValueError, "sensor_noise"),
    ({"sensors": BOTH, "sensor_noise": {"light_back": float("nan")}}, ValueError, "sensor_noise"),
    ({"sensors": BOTH, "sensor_noise": {"light_back": 1.0}}, ValueError, "sensor_noise"),
    ({"sensors": BOTH, "sensor_noise": {"light_back": True}}, TypeError, "sensor_noise"),
    ({"sensors": BOTH, "sensor_noise": {"light_back": "0.1"}}, TypeError, "sensor_noise"),
    ({"sensors": ("light_back",), "sensor_noise": {"oxygen_rate": 0.1}}, ValueError, "not a sensor asked for"),
    ({"sensors": BOTH, "sensor_noise": 0.1}, TypeError, "sensor_noise must be a mapping"),
    ({"sensors": BOTH, "plant": SimplifiedModel()}, ValueError, "read the Takache plant"),
])
def test_bad_sensor_arguments_are_one_clear_error(kw, exc, match):
    with pytest.raises(exc, match=match):
        simulate(SC, ModelFreeController(), **kw)


@pytest.mark.parametrize("runs,kw,exc,match", [
    ({"sensor.light_back": [0.1]}, {"record": True}, ValueError, "not a sensor asked for"),
    ({"sensor.ph": [0.1]}, {"record": True, "sensors": BOTH}, ValueError, "'sensor.ph' is not a sensor"),
    ({"sensor.light_back": [-1.0]}, {"record": True, "sensors": BOTH}, ValueError, "fraction of the value"),
    ({"sensor.light_back": [np.inf]}, {"record": True, "sensors": BOTH}, ValueError, "fraction of the value"),
    ({"sensor.light_back": [True]}, {"record": True, "sensors": BOTH}, TypeError, "sensor.light_back"),
    ({"sensor.light_back": [0.1, 0.2]}, {"record": True, "sensors": BOTH}, ValueError, "must have shape"),
    ({}, {"sensors": BOTH}, ValueError, "record=True"),
    ({}, {"record": True, "sensors": ("ph",)}, ValueError, "unknown sensor 'ph'"),
])
def test_bad_batch_sensor_options_are_one_clear_error(runs, kw, exc, match):
    with pytest.raises(exc, match=match):
        simulate_batch({"controller": ["pi"], **runs}, **kw)


def test_the_conversion_is_table_1s_and_the_file_keeps_the_columns(tmp_path):
    assert oxygen_conversion() == pytest.approx(0.024 / 1.183 * 3600.0, rel=1e-15)  # eq. (2), Table 1
    assert check_sensors(None) == () and check_sensors("oxygen_rate") == ("oxygen_rate",) and SENSORS == BOTH
    tr = simulate(SC, Recorder(), seed=0, sensors=BOTH)
    write_trajectory_csv(tr, tmp_path / "t.csv")
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "q0", "X", "y", "y_ref", "D", "light_back", "oxygen_rate"]
    assert tr.units["light_back"] == "umol m^-2 s^-1" and tr.units["oxygen_rate"] == "mol m^-3 s^-1"


def test_a_sample_with_a_bad_reading_is_nan_not_absent():
    s = Sample(t=0.0, y=0.2, y_ref=0.2, oxygen_rate=float("nan"))
    assert s.oxygen_rate != s.oxygen_rate and s.light_back is None


def test_the_cli_writes_the_sensor_columns(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "light-step", "--sensors", "oxygen_rate,light_back", "--out", str(out)]) == 0
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "q0", "X", "y", "y_ref", "D", "light_back", "oxygen_rate", "F_est"]
    assert json.loads((out / "metrics.json").read_text())["settings"]["sensors"] == {"light_back": 0.02,
                                                                                      "oxygen_rate": 0.05}


@pytest.mark.parametrize("names,needle", [("ph", "unknown sensor 'ph'; allowed: light_back, oxygen_rate"),
                                          ("light_back,", "unknown sensor ''"),
                                          ("light_back,light_back", "at most once")])
def test_the_cli_refuses_a_bad_sensor_in_one_line_exit_2_nothing_written(names, needle, tmp_path, capsys):
    assert main(["simulate", "light-step", "--sensors", names, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("pbrlab: error:") and needle in err
    assert list(tmp_path.iterdir()) == []


def test_readings_read_back_as_extras_are_still_the_trajectorys_readings():
    import dataclasses

    tr = simulate(SC, Recorder(), seed=0, sensors=("oxygen_rate",))
    back = dataclasses.replace(tr, sensors={}, extras={"oxygen_rate": tr.oxygen_rate})  # what a file reader builds
    same(back.oxygen_rate, tr.oxygen_rate)
    assert back.light_back is None and list(back.columns()) == list(tr.columns())
