"""The Gymnasium envs with an LED (a two-dimensional action) and the vector env's sensors."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pbrlab import TakacheModel, get_scenario, simulate
from pbrlab.control import LightBounds, Move
from pbrlab.interop import ENV_ID, LED_ENV_ID
from pbrlab.interop.gym import ControllerPolicy, EnvRanges, PBREnv, PolicyController, action_space
from pbrlab.interop.gym_vector import PBRVectorEnv
from pbrlab.light_value import Prices
from pbrlab.models import PlantParams

LED = LightBounds(q_min=50.0, q_max=700.0, rate=400.0, q_init=120.0)
BOTH = ("light_back", "oxygen_rate")
EPISODE = {"noise": 0.01, "plant": {"K": 110.0, "Phi": 1.1e-7}, "noise_seed": 5}


class Ramp:
    """A controller of D and the LED: D fixed, the LED asked to climb past its top, with nan (hold) now and then."""

    def __init__(self) -> None:
        self._k = 0

    def reset(self) -> None:
        self._k = 0

    def step(self, sample) -> Move:
        self._k += 1
        q = math.nan if self._k % 7 == 0 else 100.0 + 90.0 * self._k
        return Move(0.06, q)


def _episode(env, policy, options, seed=0):
    obs, info = env.reset(seed=seed, options=options)
    seen, infos, rewards = [obs], [info], []
    for _ in range(10_000):  # bounded: the horizon is 500 steps
        obs, reward, term, trunc, info = env.step(policy(obs, info))
        seen.append(obs), infos.append(info), rewards.append(reward)
        if term or trunc:
            break
    return np.array(seen), infos, np.array(rewards)


def test_the_spaces_of_an_env_with_an_led():
    env = PBREnv(led=LED)
    assert env.action_space == action_space(env.bounds, LED)
    np.testing.assert_array_equal(env.action_space.low, [0.0, 50.0])
    np.testing.assert_array_equal(env.action_space.high, [0.5, 700.0])
    assert env.observation_space.shape == (5,) and env.observation_space.low[4] == 50.0
    assert PBREnv(led=LED, sensors=BOTH).observation_space.shape == (7,)
    assert PBREnv().action_space.shape == (1,) and PBREnv().observation_space.shape == (4,)


@pytest.mark.parametrize("reward", ["tracking", "net_value"])
def test_check_env_passes_with_an_led(reward):
    check_env(PBREnv(led=LED, reward=reward, sensors=("light_back",)), skip_render_check=True)
    env = gymnasium.make(LED_ENV_ID)
    assert env.action_space.shape == (2,) and env.unwrapped.reward_kind == "net_value"
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("scenario", ["daylight", "led"])
def test_an_led_episode_is_the_simulate_run_of_its_controller(scenario):
    env = PBREnv(ranges=EnvRanges(scenarios=(scenario,)), led=LED, sensors=BOTH)
    obs, infos, _ = _episode(env, ControllerPolicy(Ramp()), EPISODE)
    tr = simulate(get_scenario(scenario), Ramp(), plant=TakacheModel(K=110.0, Phi=1.1e-7), noise=0.01, seed=5,
                  led=LED, sensors=BOTH)
    q_led = np.array([i["q_led"] for i in infos])  # the light applied over the last interval (q_init at reset)
    np.testing.assert_array_equal(obs[:, 0], tr.y)
    np.testing.assert_array_equal([i["X"] for i in infos], tr.X)
    np.testing.assert_array_equal([i["D_applied"] for i in infos[1:]], tr.D[:-1])
    np.testing.assert_array_equal(q_led[1:], tr.q_led[:-1])
    np.testing.assert_array_equal(obs[:, 4], q_led)
    np.testing.assert_array_equal(obs[:, 5], tr.light_back)
    np.testing.assert_array_equal(obs[:, 6], tr.oxygen_rate)
    ambient = tr.q0 - tr.q_led
    np.testing.assert_array_equal(obs[1:, 1], ambient[1:] + q_led[1:])  # the incident light at each sample
    assert q_led[0] == LED.q_init and env.run_settings(Ramp()) == tr.settings
    # the LED's range and rate limit held at every sample, and the rate limit bound on the way up
    assert q_led.min() >= LED.q_min and q_led.max() == LED.q_max
    assert np.all(np.abs(np.diff(q_led)) <= LED.rate * 0.1 * (1 + 1e-12))
    assert np.isclose(q_led[1] - q_led[0], LED.rate * 0.1, rtol=1e-12)


def test_the_net_value_is_the_harvest_at_its_price_minus_the_leds_electricity():
    prices = Prices(electricity=0.3, biomass=80.0)
    runs = {}
    for reward in ("productivity", "net_value"):
        env = PBREnv(reward=reward, led=LED, prices=prices if reward == "net_value" else None,
                     ranges=EnvRanges(scenarios=("led",)))
        _, infos, runs[reward] = _episode(env, ControllerPolicy(Ramp()), EPISODE)
    q_led = np.array([i["q_led"] for i in infos[1:]])
    L = PlantParams(K=110.0, Phi=1.1e-7).L
    # p_X L [cu m^-2 per kg m^-3] times the harvest, minus p_E q_led / (1000 eta) over Ts = 0.1 h
    expected = prices.biomass * L * runs["productivity"] - 0.1 * prices.electricity * q_led / (1000.0 * 2.5)
    np.testing.assert_allclose(runs["net_value"], expected, rtol=1e-12, atol=1e-15)
    assert np.all(runs["net_value"] < prices.biomass * L * runs["productivity"])


def test_bad_led_arguments_and_actions_are_one_clear_error():
    with pytest.raises(TypeError, match="led"):
        PBREnv(led="100..1000")
    with pytest.raises(ValueError, match="prices"):
        PBREnv(reward="tracking", prices=Prices())
    env = PBREnv(led=LED)
    env.reset(seed=0)
    for bad in ([0.1], [0.1, math.nan], [[0.1, 200.0]], ["0.1", "200"], [True, False]):
        with pytest.raises(ValueError, match=r"\(D, q_led\)"):
            env.step(np.array(bad))
    with pytest.raises(ValueError, match="no LED"):
        plain = PBREnv()
        obs, info = plain.reset(seed=0)
        ControllerPolicy(Ramp())(obs, info)


def test_a_policy_of_the_led_env_is_a_controller_that_returns_moves():
    seen = []

    def policy(obs):
        seen.append(obs)
        return np.array([0.05, 400.0])

    tr = simulate(get_scenario("led"), PolicyController(policy), led=LED, noise=0.0)
    assert seen[0].shape == (5,) and seen[0][4] == LED.q_init
    assert tr.q_led.max() == 400.0 and np.all(tr.D == 0.05)


def test_the_vector_env_with_led_and_sensors_steps_as_the_single_env():
    # no noise: the vector env's batch stream and the single env's own draw nothing that matters
    opts = {"scenario": "daylight", "noise": 0.0, "plant": {"K": 120.0}}
    zero = {s: 0.0 for s in BOTH}
    venv = PBRVectorEnv(num_envs=3, led=LED, sensors=BOTH, sensor_noise=zero, reward="net_value")
    env = PBREnv(led=LED, sensors=BOTH, sensor_noise=zero, reward="net_value")
    vobs, _ = venv.reset(seed=1, options=opts)
    obs, _ = env.reset(seed=1, options=opts | {"noise_seed": 0})
    assert vobs.shape == (3, 7) and venv.single_observation_space.shape == (7,)
    np.testing.assert_array_equal(vobs, np.tile(obs, (3, 1)))
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = np.array([rng.uniform(0.0, 0.2), rng.uniform(0.0, 900.0)])
        vobs, vrew, *_ = venv.step(np.tile(a, (3, 1)))
        obs, rew, *_ = env.step(a)
        np.testing.assert_array_equal(vobs, np.tile(obs, (3, 1)))
        np.testing.assert_array_equal(vrew, np.full(3, rew))
        assert venv.observation_space.contains(vobs)


def test_the_default_vector_env_draws_as_before_sensors_or_not():
    a, b = PBRVectorEnv(num_envs=4), PBRVectorEnv(num_envs=4, sensors=("light_back",))
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    np.testing.assert_array_equal(ob[:, :4], oa)
    oa, *_ = a.step(np.full(4, 0.1))
    ob, *_ = b.step(np.full(4, 0.1))
    np.testing.assert_array_equal(ob[:, :4], oa)  # the sensors' draws come after the batch's own
    assert gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                              sensors=BOTH).single_observation_space.shape == (6,)
