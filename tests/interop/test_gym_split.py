"""pbrlab.interop.gym after its split into _gym_kernel and _gym_checks: every name it had is still there."""

from __future__ import annotations

import pytest

pytest.importorskip("gymnasium")

from pbrlab.interop import _gym_adapters, _gym_checks, _gym_kernel, gym  # noqa: E402

# the module-level public names of pbrlab/interop/gym.py before the split (its source at commit 0a2d24c^)
BEFORE = ["Array", "ControllerPolicy", "DAY", "EnvRanges", "LANES", "OBSERVATION", "OPTIONS", "PBREnv", "PLANT_FIELDS",
          "PolicyController", "REWARDS", "Reactors", "Tables", "action_space", "check_X0", "check_action",
          "check_bounds", "check_options", "check_reward", "draw_episodes", "env_settings", "make_tables",
          "observation_space", "packed_plant", "plan_groups", "scenario_case", "step_parallel", "step_serial"]


def test_every_name_of_the_split_modules_is_the_same_object_in_gym() -> None:
    for module in (_gym_kernel, _gym_checks, _gym_adapters):
        missing = [name for name in module.__all__ if getattr(gym, name, None) is not getattr(module, name)]
        assert missing == [], f"{module.__name__}: {missing}"


def test_every_name_gym_had_before_the_split_is_still_there() -> None:
    assert [name for name in BEFORE if not hasattr(gym, name)] == []


def test_the_compiled_steps_stay_one_object_once_numba_is_loaded() -> None:
    from pbrlab import jit

    jit.load()  # each stand-in is swapped for its dispatcher in every module of pbrlab that holds it
    assert gym.step_parallel is _gym_kernel.step_parallel and gym.step_serial is _gym_kernel.step_serial
    assert type(gym.step_serial).__name__ != "LazyDispatcher"
