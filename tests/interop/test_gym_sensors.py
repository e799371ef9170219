"""The Gymnasium env's sensors option: the observation gains G(L) and the oxygen rate, the default space unchanged."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pbrlab import ModelFreeController, TakacheModel, get_scenario, simulate
from pbrlab.control import Bounds
from pbrlab.control.growth_rate import GrowthRateController
from pbrlab.interop import ENV_ID
from pbrlab.interop.gym import ControllerPolicy, EnvRanges, PBREnv, observation_space
from pbrlab.sensors import oxygen_conversion

BOTH = ("light_back", "oxygen_rate")


def test_the_default_observation_space_is_unchanged():
    space = PBREnv().observation_space
    assert space.shape == (4,) and space == observation_space(Bounds())
    assert PBREnv(sensors=()).observation_space == space


@pytest.mark.parametrize("sensors", [BOTH, ("oxygen_rate",)])
def test_check_env_passes_with_sensors(sensors):
    check_env(PBREnv(sensors=sensors), skip_render_check=True)
    env = gymnasium.make(ENV_ID, sensors=sensors)
    assert env.observation_space.shape == (4 + len(sensors),)


@pytest.mark.parametrize("make", [ModelFreeController,
                                  lambda: GrowthRateController(mu_ref=0.05, oxygen_conversion=oxygen_conversion())],
                         ids=["model-free", "growth-rate-oxygen"])
def test_an_episode_with_sensors_is_the_simulate_run_with_them(make):
    env = PBREnv(ranges=EnvRanges(scenarios=("daylight",)), sensors=BOTH)
    opts = {"noise": 0.02, "plant": {"K": 110.0, "Phi": 1.1e-7}, "noise_seed": 7}
    policy = ControllerPolicy(make())
    obs, info = env.reset(seed=3, options=opts)
    seen, D = [obs], []
    for _ in range(10_000):  # bounded: the horizon is 500 steps
        obs, _, term, trunc, info = env.step(policy(obs, info))
        seen.append(obs), D.append(info["D_applied"])
        if term or trunc:
            break
    obs_all = np.array(seen)
    tr = simulate(get_scenario("daylight"), make(), plant=TakacheModel(K=110.0, Phi=1.1e-7), noise=0.02, seed=7,
                  sensors=BOTH)
    np.testing.assert_array_equal(obs_all[:, 0], tr.y)
    np.testing.assert_array_equal(obs_all[:, 4], tr.light_back)
    np.testing.assert_array_equal(obs_all[:, 5], tr.oxygen_rate)
    np.testing.assert_array_equal(D, tr.D[:-1])
    assert env.run_settings(make()) == tr.settings and info["oxygen_rate"] == obs_all[-1, 5]


@pytest.mark.parametrize("kw,exc,match", [
    ({"sensors": ("ph",)}, ValueError, "unknown sensor 'ph'; allowed: light_back, oxygen_rate"),
    ({"sensors": BOTH, "sensor_noise": {"oxygen_rate": -0.01}}, ValueError, "sensor_noise"),
    ({"sensors": BOTH, "sensor_noise": {"oxygen_rate": False}}, TypeError, "sensor_noise"),
])
def test_bad_sensor_options_are_one_clear_error(kw, exc, match):
    with pytest.raises(exc, match=match):
        PBREnv(**kw)


def test_observation_space_takes_a_single_name_and_none():
    # review 3, finding 10: a str was split into its letters ("unknown sensor 'l'"), None a TypeError
    assert observation_space(Bounds(), "light_back") == observation_space(Bounds(), ("light_back",))
    assert observation_space(Bounds(), None) == observation_space(Bounds())
    assert observation_space(Bounds(), "light_back").shape == (5,)
    with pytest.raises(TypeError, match="bounds"):
        observation_space(None, ())
