"""The Gymnasium environments: check_env, determinism, the match with simulate, the adapters, the vector env."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pbrlab import (
    LinearizingController,
    ModelFreeController,
    PIController,
    SimplifiedModel,
    TakacheModel,
    get_scenario,
    run_metrics,
    simulate,
)
from pbrlab.control import check_controller
from pbrlab.interop import ENV_ID
from pbrlab.interop.gym import ControllerPolicy, EnvRanges, PBREnv, PolicyController
from pbrlab.interop.gym_vector import PBRVectorEnv
from pbrlab.metrics import WASHOUT_X
from pbrlab.models import X_MAX
from pbrlab.models.kernels import P_K

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def run_episode(env, policy, **reset):
    """(X, y, D, rewards, last terminated, last truncated) of one episode."""
    obs, info = env.reset(**reset)
    X, y, D, R = [info["X"]], [obs[0]], [], []
    for _ in range(100_000):  # bounded: an episode is at most the horizon / Ts steps
        obs, r, term, trunc, info = env.step(policy(obs, info))
        X.append(info["X"]), y.append(obs[0]), D.append(info["D_applied"]), R.append(r)
        if term or trunc:
            break
    return np.array(X), np.array(y), np.array(D), np.array(R), term, trunc


@pytest.mark.parametrize("reward", ["tracking", "productivity"])
def test_check_env_passes(reward):
    check_env(PBREnv(reward=reward), skip_render_check=True)


def test_make_by_id_and_by_module_path():
    env = gymnasium.make(f"pbrlab.interop.gym:{ENV_ID}", reward="productivity")
    assert isinstance(env.unwrapped, PBREnv) and env.unwrapped.reward_kind == "productivity"
    venv = gymnasium.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv, PBRVectorEnv) and venv.observation_space.shape == (3, 4)


def test_same_seed_same_episode_and_other_seed_another():
    def episode(seed):
        env = PBREnv()
        env.action_space.seed(seed)
        out = run_episode(env, lambda obs, info: env.action_space.sample(), seed=seed)
        return env.episode, out
    (e1, a), (e2, b), (e3, c) = episode(11), episode(11), episode(12)
    assert e1 == e2
    for u, v in zip(a[:4], b[:4]):
        np.testing.assert_array_equal(u, v)
    assert e3 != e1 and not np.array_equal(a[1][:5], c[1][:5])


def test_reset_draws_within_the_ranges_and_options_fix_them():
    ranges = EnvRanges(scenarios=("light-step", "daylight"), noise=(0.005, 0.02), plant=(("K", 100.0, 140.0),),
                       X0=(0.1, 0.3))
    env = PBREnv(ranges=ranges)
    seen = set()
    for seed in range(30):
        env.reset(seed=seed)
        e = env.episode
        seen.add(e["scenario"])
        assert 0.005 <= e["noise"] <= 0.02 and 100.0 <= e["plant"]["K"] <= 140.0 and 0.1 <= e["X0"] <= 0.3
    assert seen == {"light-step/v1", "daylight/v1"}
    env.reset(seed=0)
    free = dict(env.episode)
    env.reset(seed=0, options={"noise": 0.0})
    assert env.episode["noise"] == 0.0 and env.episode["plant"] == free["plant"]  # the other draws unchanged
    assert env.episode["noise_seed"] == free["noise_seed"]


@pytest.mark.parametrize("options, match", [({"noise": 1.5}, "noise"), ({"plant": {"K": -1.0}}, "K"),
                                            ({"scenario": "nope"}, "scenario"), ({"speed": 1}, "speed"),
                                            ({"noise_seed": -1}, "seed"), ({"X0": 0.0}, "X0"),
                                            ({"X0": 1e5}, r"X0 must be .* in \(0, 10000\]"), ({"X0": True}, "X0"),
                                            ({"X0": "0.2"}, "X0"), ({"plant": {"Q": 1}}, "'Q'.*allowed: .*K"),
                                            ({"plant": 5}, "plant")])
def test_bad_reset_options_are_one_clear_error(options, match):
    with pytest.raises(ValueError, match=match):
        PBREnv().reset(seed=0, options=options)
    if "noise_seed" not in options:
        with pytest.raises(ValueError, match=match):
            PBRVectorEnv(2).reset(seed=0, options=options)


def test_reset_X0_up_to_X_MAX_keeps_the_observation_in_its_space():
    env = PBREnv()
    for X0 in (X_MAX, np.float64(0.2), np.float32(0.2), 1):
        obs, _ = env.reset(seed=0, options={"X0": X0, "noise": 0.0})
        assert env.observation_space.contains(obs) and obs[0] == float(X0)


@pytest.mark.parametrize("action", [None, "0.1", [True], np.array([0.1 + 0j]), [0.1, 0.2], [], [[0.1], [0.1]],
                                    np.array([[[0.1]]]), {"D": 0.1}])
def test_bad_actions_are_one_clear_error(action):
    env = PBREnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_good_actions_of_every_accepted_shape():
    env = PBREnv()
    for a in (0.1, np.float32(0.1), [0.1], np.array([0.1]), 0):
        env.reset(seed=0)
        assert env.step(a)[4]["D_applied"] == float(np.float64(np.squeeze(a)))


def test_an_infinite_action_is_the_bound_and_nan_an_error():
    # issue 16, item 16: step(inf) applied D = 0 (the non-finite fallback) and step(nan) D = 0 silently
    env = PBREnv()
    env.reset(seed=0)
    assert env.step(np.inf)[4]["D_applied"] == env.bounds.D_max
    assert env.step(-np.inf)[4]["D_applied"] == env.bounds.D_min
    with pytest.raises(ValueError, match="nan"):
        env.step(np.nan)
    venv = PBRVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="nan"):
        venv.step(np.array([0.1, np.nan]))


@pytest.mark.parametrize("num_envs", [2**63, 10**9])
def test_a_huge_vector_env_is_refused_naming_the_bound(num_envs):
    # issue 16, item 16: 2**63 gave an OverflowError, 10**9 a MemoryError
    with pytest.raises(ValueError, match=r"num_envs must be an integer >= 1 and <= 1000000"):
        PBRVectorEnv(num_envs)


@pytest.mark.parametrize("actions", [np.full((2, 2), 0.1), np.full(3, 0.1), np.full((4, 1, 1), 0.1),
                                     np.full(4, "0.1"), np.full(4, True), None, np.full((1, 4), 0.1)])
def test_vector_env_bad_actions_are_one_clear_error(actions):
    venv = PBRVectorEnv(4)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        venv.step(actions)
    for good in (np.full(4, 0.1), np.full((4, 1), 0.1), [0.1] * 4):
        assert venv.step(good)[1].shape == (4,)


def test_bad_arguments_are_one_clear_error():
    with pytest.raises(ValueError, match="reward"):
        PBREnv(reward="profit")
    with pytest.raises(ValueError, match="scenarios"):
        EnvRanges(scenarios=("no-such",))
    with pytest.raises(ValueError, match="not a PlantParams field"):
        EnvRanges(plant=(("KK", 1.0, 2.0),))
    with pytest.raises(ValueError, match="noise"):
        EnvRanges(noise=(0.1, 0.0))
    with pytest.raises(ValueError, match="num_envs"):
        PBRVectorEnv(0)
    with pytest.raises(ValueError, match=r"EnvRanges.X0 must satisfy 0 < low <= high <= 10000"):
        EnvRanges(X0=(0.1, 1e5))
    for make in (PBREnv, PBRVectorEnv):
        with pytest.raises(ValueError, match=r"bounds must be a pbrlab.control.Bounds, got \(0, 0.5\)"):
            make(bounds=(0, 0.5))


CONTROLLERS = [lambda: ModelFreeController(), lambda: LinearizingController(SimplifiedModel(mu0=0.07)),
               lambda: PIController()]


@pytest.mark.parametrize("make", CONTROLLERS, ids=["model-free", "model-based", "pi"])
@pytest.mark.parametrize("scenario", ["light-step", "daylight", "daylight-followed"])
def test_controller_as_policy_gives_the_simulate_trajectory(make, scenario):
    env = PBREnv(ranges=EnvRanges(scenarios=(scenario,)))
    opts = {"noise": 0.02, "plant": {"K": 110.0, "Phi": 1.1e-7}, "noise_seed": 7}
    X, y, D, _, term, trunc = run_episode(env, ControllerPolicy(make()), seed=3, options=opts)
    tr = simulate(get_scenario(scenario), make(), plant=TakacheModel(K=110.0, Phi=1.1e-7), noise=0.02, seed=7)
    assert trunc and not term and X.size == tr.X.size
    # one core (pbrlab.core) steps the env and simulate's compiled loop: the same bits
    np.testing.assert_array_equal(X, tr.X)
    np.testing.assert_array_equal(y, tr.y)
    np.testing.assert_array_equal(D, tr.D[:-1])  # the D of the last sample is never applied


def proportional(obs):
    """A policy of the observation: D = 0.05 + 0.5 (y - y_ref) / y_ref, h^-1 (the env clips it)."""
    with np.errstate(all="ignore"):  # check_controller feeds y_ref = 0, inf, nan: the adapter holds D then
        return np.array([0.05 + 0.5 * (obs[0] - obs[2]) / obs[2]])


def test_policy_as_controller_keeps_the_protocol_and_simulates_like_the_env():
    check_controller(PolicyController(proportional))
    check_controller(PolicyController(ControllerPolicy(ModelFreeController())))
    env = PBREnv(ranges=EnvRanges.fixed("daylight", noise=0.01))
    X, y, D, _, _, _ = run_episode(env, lambda obs, info: proportional(obs), seed=0, options={"noise_seed": 4})
    tr = simulate(get_scenario("daylight"), PolicyController(proportional), noise=0.01, seed=4)
    np.testing.assert_allclose(X, tr.X, rtol=1e-9, atol=0)
    np.testing.assert_allclose(D, tr.D[:-1], rtol=1e-9, atol=1e-15)


def test_productivity_rewards_sum_to_the_harvest_of_pbrlab_metrics():
    env = PBREnv(reward="productivity", ranges=EnvRanges.fixed("light-step", noise=0.01))
    _, _, _, R, _, _ = run_episode(env, ControllerPolicy(ModelFreeController()), seed=1, options={"noise_seed": 2})
    tr = simulate(get_scenario("light-step"), ModelFreeController(), noise=0.01, seed=2)
    harvested = run_metrics(tr, get_scenario("light-step").phases()).harvested
    assert R.sum() == pytest.approx(harvested, rel=1e-12) and harvested > 0


def test_tracking_reward_and_washout_penalty():
    env = PBREnv(ranges=EnvRanges.fixed("light-step", noise=0.0), washout_penalty=2.0)
    X, _, D, R, term, trunc = run_episode(env, lambda obs, info: np.array([0.5]), seed=0)
    n = env.episode["n"]
    k = X.size - 1  # samples reached
    assert term and not trunc and X[-1] < WASHOUT_X <= X[-2] and k < n
    np.testing.assert_allclose(R[:-1], -np.abs(X[1:-1] - 0.38) / 0.38, rtol=1e-14)  # y_ref = 0.38 before 30 h
    assert R[-1] == pytest.approx(-abs(X[-1] - 0.38) / 0.38 - 2.0 * (n - k + 1), rel=1e-14)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.1]))


def test_vector_env_steps_each_reactor_as_simulate_does():
    ranges = EnvRanges(scenarios=("light-step", "daylight"), noise=(0.0, 0.0), plant=(("K", 100.0, 140.0),))
    N = 6
    venv = PBRVectorEnv(N, ranges=ranges)
    obs, _ = venv.reset(seed=5)
    policies = [ControllerPolicy(LinearizingController(SimplifiedModel(mu0=0.07))) for _ in range(N)]
    for p in policies:
        p.reset()
    scen, K = venv.scenario_index, venv.packed_plants[:, P_K]
    X, D = [venv.true_X], []
    for _ in range(500):  # both scenarios: 50 h at Ts = 0.1 h
        a = np.array([p(o) for p, o in zip(policies, obs)])
        obs, r, term, trunc, _ = venv.step(a)
        X.append(venv.true_X), D.append(a[:, 0])
    assert trunc.all() and not term.any()
    X = np.array(X)
    for i in range(N):
        sc = get_scenario(venv.scenarios[scen[i]].split("/")[0])
        tr = simulate(sc, LinearizingController(SimplifiedModel(mu0=0.07)), plant=TakacheModel(K=K[i]), noise=0.0)
        np.testing.assert_array_equal(X[:, i], tr.X)  # one core: the same bits
    # next-step autoreset: the step after the end returns the first observation of a new episode, reward 0
    obs, r, term, trunc, _ = venv.step(np.zeros(N))
    assert not (term.any() or trunc.any()) and np.all(r == 0.0) and np.all(venv.t == 0.0)


def test_vector_env_same_seed_same_batch_and_washout_autoreset():
    def run(seed):
        venv = PBRVectorEnv(5)
        out = [venv.reset(seed=seed)[0]]
        for _ in range(80):  # D_max washes every culture out within about 7 h
            obs, r, term, trunc, _ = venv.step(np.full((5, 1), 0.5))
            out += [obs, r, term]
        return out
    a, b = run(3), run(3)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    terms = np.array(a[3::3])
    assert terms.any(axis=0).all()  # every reactor washed out at least once, and was reset the step after
    first = np.argmax(terms, axis=0)
    assert np.all(np.array(a[2::3])[first, np.arange(5)] < -1.0)  # the washout penalty


def test_benchmark_script_runs_small():
    spec = importlib.util.spec_from_file_location("bench_gym", BENCH / "bench_gym.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_gym"] = mod
    spec.loader.exec_module(mod)
    out = mod.main(["--envs", "16", "--steps", "3", "--sync-envs", "2", "--sync-steps", "3", "--repeat", "1",
                    "--json"])
    assert all(out[k] > 0 for k in ("vector_env_steps_per_s", "sync_env_steps_per_s", "engine_plant_steps_per_s"))


@pytest.mark.parametrize("kw,exc,match", [
    ({"washout_penalty": "1"}, TypeError, "washout_penalty must be a real number"),   # review: read as 1.0
    ({"washout_penalty": True}, TypeError, "washout_penalty must be a real number"),  # review: read as 1.0
    ({"washout_penalty": -1.0}, ValueError, "washout_penalty must be finite and >= 0"),
    ({"reward": "profit"}, ValueError, "reward must be one of"),
])
def test_bad_env_settings_name_the_argument(kw, exc, match):
    with pytest.raises(exc, match=match):
        PBREnv(**kw)
    with pytest.raises(exc, match=match):
        PBRVectorEnv(2, **kw)
