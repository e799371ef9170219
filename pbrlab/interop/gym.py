"""A Gymnasium environment of the photobioreactor, and adapters between policies and controllers.

:class:`PBREnv` is one reactor under one of pbrlab's scenarios, sampled every Ts [h]:

* **action**: the dilution rate D [h^-1], a ``Box(D_min, D_max, (1,), float64)``, held over the
  sample interval (zero-order hold): a real number or numeric array of shape (1,) or () (anything
  else, bools and strings included, is a ValueError); a value outside the bounds is clipped to them
  (+inf reads D_max, -inf D_min); nan is a ValueError (a policy that emits nan has failed: no D is
  made up for it);
* **observation**: ``[y, q0, y_ref, time of day]``, a ``Box`` of float64 (the closed loop's own
  precision, so that an episode equals a :func:`pbrlab.simulate` run to the last bit): the measured
  biomass y = X (1 + noise eps) [kg m^-3], the incident light q0 [µmol m^-2 s^-1], the reference
  [kg m^-3] and t mod 24 h [h]; with ``sensors=("light_back", "oxygen_rate")`` (either or both, the env
  option of :mod:`pbrlab.sensors`) the readings of those sensors follow, in that order: G(L)
  [µmol m^-2 s^-1] and <J_O2> X [mol m^-3 s^-1], each with its noise (``sensor_noise``) and its stream
  of its own, the numbers of ``pbrlab.simulate(..., sensors=...)``; they are in ``info`` too (so
  :class:`ControllerPolicy` hands them to its controller's Sample). Without ``sensors`` the observation
  space is as it always was;
* **reward** (``reward=``): ``"tracking"``, -|X - y_ref| / y_ref at the new sample (true X, not the
  measurement), or ``"productivity"``, the biomass harvested over the interval, D Ts (X_k + X_k+1) / 2
  [kg m^-3] (the harvest of :mod:`pbrlab.metrics`); both minus a washout penalty;
* **termination**: washout, true X below :data:`pbrlab.metrics.WASHOUT_X` = 0.01 kg m^-3, with a
  reward of -``washout_penalty`` per step the episode had left (this one included), so that no
  policy gains by ending an episode early; **truncation** at the scenario's horizon.

``reset(seed=..., options=...)`` draws the episode from :class:`EnvRanges` through
``self.np_random`` only: the scenario, the noise level, the plant parameters (uniform within
their ranges), X0 if a range is given, and the seed of the noise stream. ``options`` fixes any
of them (``scenario``, ``noise``, ``plant``, ``X0`` in (0, X_MAX], ``noise_seed``); the draws are made all the
same, so fixing one leaves the others as they were. The noise of an episode is
``numpy.random.default_rng(noise_seed).standard_normal(n + 1)``, the stream of
``pbrlab.simulate(..., seed=noise_seed)``; with the same scenario, noise, plant and seed an
episode driven by :class:`ControllerPolicy` is the :func:`pbrlab.simulate` run of that controller,
and :meth:`PBREnv.run_settings` its record (:class:`~pbrlab.trajectory.RunSettings`), equal to
that run's ``Trajectory.settings``.

An interval is pbrlab's one step of N reactors, the core (:mod:`pbrlab.core`: the pump's clip, the plant
in SIMD lanes, the measurement), on the grid and stage light of :func:`pbrlab.simulate.case_of`; the compiled
kernel of :mod:`pbrlab.interop._gym_kernel` (:class:`Reactors`) drives it for any number of reactors, each on
its own scenario and time, in groups that share a scenario row and a sample
(:class:`pbrlab.interop.gym_vector.PBRVectorEnv` steps N at once). The checks of the envs' arguments and
options are in :mod:`pbrlab.interop._gym_checks`; every name of both modules' ``__all__`` stays importable from
here, as before the split (the kernel's ``LANES``, ``step_parallel`` and ``step_serial`` too, outside this
module's ``__all__``, as they were).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .. import checks
from ..control import Bounds, Controller, Sample
from ..loop import noise_stream
from ..models import Q0_MAX, X_MAX, PlantParams, TakacheModel
from ..registry import NOISE_MAX, SEED_MAX
from ..sampling import check_Ts
from ..scenarios import SCENARIOS
from ..sensors import check_sensor_noise, check_sensors, measured, sensor_draws, true_value
from ..simulate import run_settings
from ..trajectory import RunSettings
from . import register_envs
from ._gym_checks import (
    OPTIONS,
    PLANT_FIELDS,
    REWARDS,
    check_action,
    check_bounds,
    check_options,
    check_reward,
    check_X0,
    packed_plant,
)
from ._gym_kernel import LANES as LANES  # the kernel's names, module-level here before the split
from ._gym_kernel import OBSERVATION, Reactors, Tables, make_tables, plan_groups, scenario_case
from ._gym_kernel import step_parallel as step_parallel
from ._gym_kernel import step_serial as step_serial

DAY = 24.0
"""Length of a day [h]: the observation's time of day is t mod DAY."""

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EnvRanges:
    """What ``reset`` draws an episode from (uniform over each range; a range (v, v) fixes v).

    Attributes
    ----------
    scenarios : tuple of str
        Names of :data:`pbrlab.scenarios.SCENARIOS`, drawn with equal probability.
    noise : (float, float)
        Range of the measurement noise, a fraction of X in [0, 1).
    plant : tuple of (str, float, float)
        (field of :class:`~pbrlab.models.PlantParams`, low, high), in the field's unit; fields not
        listed keep Table 1. Default K in [100, 140] µmol m^-2 s^-1 and Phi in [1.0e-7, 1.25e-7]
        mol µmol^-1 (about +-17 % and +-11 % around Table 1).
    X0 : (float, float) or None
        Range of the initial biomass [kg m^-3], within (0, X_MAX]; None keeps the scenario's X0.
    """

    scenarios: tuple[str, ...] = ("light-step", "light-step-model", "daylight")
    noise: tuple[float, float] = (0.0, 0.02)
    plant: tuple[tuple[str, float, float], ...] = (("K", 100.0, 140.0), ("Phi", 1.0e-7, 1.25e-7))
    X0: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        scen = tuple(self.scenarios)
        if not scen or any(not isinstance(s, str) or s not in SCENARIOS for s in scen):
            bad = next((s for s in scen if s not in SCENARIOS), scen)
            raise ValueError(f"EnvRanges.scenarios: {bad!r} is not a scenario; choose from {', '.join(SCENARIOS)}")
        object.__setattr__(self, "scenarios", scen)
        object.__setattr__(self, "noise", _range("noise", self.noise, 0.0, NOISE_MAX, upper_open=True))
        plant = tuple((str(f), *_range(f"plant {f}", (lo, hi))) for f, lo, hi in self.plant)
        for f, _, _ in plant:
            if f not in PLANT_FIELDS:
                raise ValueError(f"EnvRanges.plant: {f!r} is not a PlantParams field; "
                                 f"allowed: {', '.join(PLANT_FIELDS)}")
        for corner in (1, 2):  # the dataclass checks each corner of the box
            PlantParams(**{p[0]: cast(float, p[corner]) for p in plant})
        object.__setattr__(self, "plant", plant)
        if self.X0 is not None:
            object.__setattr__(self, "X0", _range("X0", self.X0, 0.0, X_MAX, lower_open=True))

    @classmethod
    def fixed(cls, scenario: str = "light-step", noise: float = 0.01, plant: Mapping[str, float] | None = None,
              X0: float | None = None) -> EnvRanges:
        """Ranges of one point: every episode has this scenario, noise [fraction of X], plant and X0 [kg m^-3]."""
        return cls((scenario,), (noise, noise), tuple((k, v, v) for k, v in (plant or {}).items()),
                   None if X0 is None else (X0, X0))


def _range(name: str, r: Any, lo: float = -math.inf, hi: float = math.inf, *, lower_open: bool = False,
           upper_open: bool = False) -> tuple[float, float]:
    """(a, b) as floats with lo <= a <= b <= hi (open ends as flagged); ValueError naming ``name`` otherwise."""
    try:
        a, b = (float(v) for v in r)
    except (TypeError, ValueError):
        raise ValueError(f"EnvRanges.{name} must be a pair (low, high) of numbers, got {r!r}") from None
    ok = math.isfinite(a) and math.isfinite(b) and a <= b
    ok &= (a > lo if lower_open else a >= lo) and (b < hi if upper_open else b <= hi)
    if not ok:
        raise ValueError(f"EnvRanges.{name} must satisfy {lo:g} {'<' if lower_open else '<='} low <= high "
                         f"{'<' if upper_open else '<='} {hi:g}, got {r!r}")
    return a, b


SENSOR_LIMITS = {"light_back": 2.0 * Q0_MAX, "oxygen_rate": 1.0e3}
"""Bound of the absolute value of each sensor's entry of the observation: G(L) <= q0 <= Q0_MAX before its noise;
1e3 mol m^-3 s^-1 for the oxygen rate, some 10^6 times a culture's (2e-4 on Table 1's plant at 600 µmol m^-2 s^-1),
as y's bound is far beyond any culture."""


def observation_space(bounds: Bounds, sensors: Sequence[str] = ()) -> spaces.Box:
    """The Box of one observation ``[y, q0, y_ref, time of day, *sensors]`` (float64).

    y lies within +-2 X_MAX (X_MAX = 1e4 kg m^-3, far beyond any culture; it may read < 0 under
    noise), q0 within [0, Q0_MAX], y_ref within [0, X_MAX], the time of day within [0, 24] h; a sensor's
    reading within +-:data:`SENSOR_LIMITS` (2 Q0_MAX for light_back, 1e3 mol m^-3 s^-1 for oxygen_rate).

    Parameters
    ----------
    bounds : Bounds
        The actuator's bounds [h^-1].
    sensors : sequence of str, str or None
        The sensors of :data:`pbrlab.sensors.SENSORS` observed (:func:`pbrlab.sensors.check_sensors`; None: none).
    """
    checks.instance("bounds", bounds, Bounds, "a pbrlab.control.Bounds")
    names = check_sensors(sensors)
    lim = np.array([SENSOR_LIMITS[s] for s in names])
    return spaces.Box(low=np.concatenate([[-2.0 * X_MAX, 0.0, 0.0, 0.0], -lim]),
                      high=np.concatenate([[2.0 * X_MAX, Q0_MAX, X_MAX, DAY], lim]), dtype=np.float64)


def action_space(bounds: Bounds) -> spaces.Box:
    """The Box of one action, D in ``[D_min, D_max]`` [h^-1] (float64)."""
    return spaces.Box(low=bounds.D_min, high=bounds.D_max, shape=(1,), dtype=np.float64)


def env_settings(owner: str, reward: Any, washout_penalty: Any, ranges: Any, Ts: Any, bounds: Any,
                 render_mode: Any) -> tuple[bool, float, EnvRanges, float, Bounds]:
    """The settings both envs take, checked: (productivity?, penalty, ranges, Ts [h], bounds).

    ValueError naming the first bad one (``owner`` names the env in the render_mode message).
    """
    if render_mode is not None:
        raise ValueError(f"{owner} renders nothing: render_mode must be None, got {render_mode!r}")
    productivity, penalty = check_reward(reward, washout_penalty)
    ranges = ranges if ranges is not None else EnvRanges()
    if not isinstance(ranges, EnvRanges):
        raise ValueError(f"ranges must be an EnvRanges, got {ranges!r}")
    return productivity, penalty, ranges, check_Ts(Ts), check_bounds(bounds)


def draw_episodes(rng: np.random.Generator, m: int, ranges: EnvRanges) -> dict[str, Any]:
    """m episodes drawn from ``ranges`` with ``rng``: scenario row, noise, plant fields, X0 (nan: default), seed."""
    out: dict[str, Any] = {"scenario": rng.integers(0, len(ranges.scenarios), m),
                           "noise": rng.uniform(*ranges.noise, m),
                           "plant": {f: rng.uniform(lo, hi, m) for f, lo, hi in ranges.plant}}
    out["X0"] = rng.uniform(*ranges.X0, m) if ranges.X0 is not None else np.full(m, np.nan)
    out["noise_seed"] = rng.integers(0, SEED_MAX, m, endpoint=True)
    return out


class PBREnv(gymnasium.Env):
    """One photobioreactor as a Gymnasium environment; see the module docstring.

    Parameters
    ----------
    reward : {"tracking", "productivity"}
        -|X - y_ref| / y_ref per sample [-], or the biomass harvested per interval [kg m^-3].
    ranges : EnvRanges, optional
        What ``reset`` draws from (default ``EnvRanges()``).
    Ts : float
        Sampling period [h] (one step), > 0; every scenario's horizon and steps must be multiples.
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5): the action space.
    washout_penalty : float
        Reward lost per remaining step on washout (reward units), >= 0.
    render_mode : None
        No rendering.
    sensors : sequence of str, optional
        Sensors whose readings extend the observation (:data:`pbrlab.sensors.SENSORS`: ``"light_back"``,
        ``"oxygen_rate"``; they read the Takache plant of the episode). Default none.
    sensor_noise : mapping of str to float, optional
        Their noise sd, fractions of the value in [0, 1) (default ``config`` ``sensor.<name>``).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, reward: str = "tracking", ranges: EnvRanges | None = None, Ts: float = 0.1,
                 bounds: Bounds | None = None, washout_penalty: float = 1.0, render_mode: str | None = None,
                 sensors: Sequence[str] | None = None, sensor_noise: Mapping[str, float] | None = None) -> None:
        self._productivity, self.washout_penalty, self.ranges, self.Ts, self.bounds = env_settings(
            "PBREnv", reward, washout_penalty, ranges, Ts, bounds, render_mode)
        self.sensors = check_sensors(sensors)
        self.sensor_noise = check_sensor_noise(self.sensors, sensor_noise)
        self.reward_kind = reward
        self.render_mode = None
        self.action_space = action_space(self.bounds)
        self.observation_space = observation_space(self.bounds, self.sensors)
        self._r = Reactors(1)
        self._idx = np.zeros(1, np.int64)
        self._plan = (self._idx, self._idx, np.ones(1, np.int64))  # plan_groups of one reactor: one group of one
        self._tables: Tables | None = None
        self._eps = np.zeros(1)
        self._sensor_eps: dict[str, Array] = {}
        self._model: TakacheModel | None = None
        self.episode: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Array, dict]:
        """Start an episode: draw it (see the module docstring); return the first observation and the info."""
        super().reset(seed=seed)
        opts = check_options(options)
        d = draw_episodes(self.np_random, 1, self.ranges)
        scenario = opts.get("scenario", self.ranges.scenarios[int(d["scenario"][0])])
        noise = opts.get("noise", float(d["noise"][0]))
        plant = opts.get("plant", {f: float(v[0]) for f, v in d["plant"].items()})
        seed_n = opts.get("noise_seed", int(d["noise_seed"][0]))
        self._tables = make_tables([scenario], self.Ts, self.bounds)
        X0 = float(opts.get("X0", d["X0"][0] if math.isfinite(d["X0"][0]) else self._tables.X0[0]))
        n = int(self._tables.n[0])
        self._eps = noise_stream(seed_n, noise, n)
        self._r.start(self._idx, np.zeros(1, np.int64), np.array([X0]), np.array([noise]),
                      packed_plant(plant)[None, :], self._eps[:1], self._tables)
        self.episode = {"scenario": self._tables.names[0], "noise": noise, "noise_seed": seed_n, "plant": plant,
                        "X0": X0, "Ts": self.Ts, "n": n}
        if self.sensors:
            self._model = TakacheModel(PlantParams(**plant))
            self._sensor_eps = sensor_draws(seed_n, self.sensors, self.sensor_noise, n)
        obs, readings = self._observe()
        return obs, self._info(None) | readings | {"episode": dict(self.episode)}

    def _observe(self) -> tuple[Array, dict[str, float]]:
        """The observation at the current sample and the sensors' readings in it (by name)."""
        if not self.sensors:
            return self._r.obs[0].copy(), {}
        k = int(self._r.k[0])
        x, q = self._r.x[:1], float(cast(Tables, self._tables).q0[0, k])
        readings = {s: float(measured(true_value(s, x, q, self._model), self.sensor_noise[s],
                                      self._sensor_eps[s][k:k + 1])[0]) for s in self.sensors}
        return np.concatenate([self._r.obs[0], list(readings.values())]), readings

    def run_settings(self, controller: Controller | None = None) -> RunSettings:
        """What produces the current episode, as :class:`~pbrlab.trajectory.RunSettings`: with the controller
        driving it (through :class:`ControllerPolicy`) the record :func:`pbrlab.simulate` gives that run.

        Parameters
        ----------
        controller : Controller, optional
            The controller behind the policy; None records the controller as ``"policy"``.
        """
        if self._tables is None:
            raise RuntimeError("call reset() before run_settings()")
        ep = self.episode
        kw = dict(noise=ep["noise"], seed=ep["noise_seed"], Ts=self.Ts, n_sub=int(self._tables.n_stage[0] - 1) // 2,
                  bounds=self.bounds, X0=ep["X0"], plant=dataclasses.asdict(PlantParams(**ep["plant"])))
        if controller is not None:
            return run_settings(controller, **kw, sensors=self.sensor_noise)
        b = kw.pop("bounds")
        return RunSettings(controller="policy", D_min=b.D_min, D_max=b.D_max, **kw,
                           extra={"sensors": dict(self.sensor_noise)} if self.sensors else {})

    def _info(self, applied: float | None) -> dict[str, Any]:
        k = int(self._r.k[0])
        tables = cast(Tables, self._tables)  # set by reset(), which every caller has run
        info = {"t": k * self.Ts, "k": k, "X": float(self._r.x[0]), "y_ref_dot": float(tables.y_ref_dot[0, k])}
        if applied is not None:
            info["D_applied"] = applied
        return info

    def step(self, action: Any) -> tuple[Array, float, bool, bool, dict]:
        """Hold D = action over one interval; (observation, reward, terminated, truncated, info)."""
        if self._tables is None:
            raise RuntimeError("call reset() before step()")
        r = self._r
        if r.term[0] or r.trunc[0]:
            raise RuntimeError("the episode has ended: call reset()")
        D = check_action(action, ((1,), ()), "the action, one dilution rate D,").reshape(1)
        k = int(r.k[0])
        r.step(self._idx, D, self._eps[k + 1:k + 2], self._tables, self.Ts, self.bounds, self._productivity,
               self.washout_penalty, False, self._plan)
        obs, readings = self._observe()
        return obs, float(r.rew[0]), bool(r.term[0]), bool(r.trunc[0]), self._info(float(r.applied[0])) | readings


# -- adapters ----------------------------------------------------------------------------------------------
class ControllerPolicy:
    """A pbrlab controller as a policy: ``policy(obs, info=None) -> array([D])``.

    The controller sees ``Sample(t, y, y_ref, y_ref_dot, q0, u_prev, light_back, oxygen_rate)``: y, q0,
    y_ref from the observation; t, y_ref_dot, the D applied and the sensors' readings (those the env
    measures, else None) from the env's ``info`` when it is passed (as :class:`PBREnv` returns it),
    otherwise t = (calls since reset) Ts, y_ref_dot = 0 and u_prev = None. A call with ``info["k"] == 0`` (the
    info of ``reset``) resets the controller.

    Parameters
    ----------
    controller : Controller
        Any object with ``reset()`` and ``step(sample) -> D`` [h^-1].
    Ts : float, optional
        Sampling period [h] of the clock kept without info (default the controller's ``Ts``, else 0.1).
    """

    def __init__(self, controller: Controller, Ts: float | None = None) -> None:
        if not (callable(getattr(controller, "reset", None)) and callable(getattr(controller, "step", None))):
            raise ValueError(f"a controller needs reset() and step(sample); {type(controller).__name__} lacks them")
        self.controller = controller
        self.Ts = check_Ts(Ts if Ts is not None else getattr(controller, "Ts", 0.1))
        self._k = 0

    def reset(self) -> None:
        """Reset the controller and the clock."""
        self.controller.reset()
        self._k = 0

    def __call__(self, obs: Any, info: Mapping[str, Any] | None = None) -> Array:
        o = np.asarray(obs, dtype=float).reshape(-1)
        if info is not None and info.get("k") == 0:
            self.reset()
        info = info or {}
        t = float(info.get("t", self._k * self.Ts))
        D = self.controller.step(Sample(t, float(o[0]), float(o[2]), float(info.get("y_ref_dot", 0.0)), float(o[1]),
                                        info.get("D_applied"), info.get("light_back"), info.get("oxygen_rate")))
        self._k += 1
        return np.array([float(D)])


class PolicyController:
    """A policy (a function of the observation) as a pbrlab controller, with ``reset()`` and ``step(sample)``.

    ``step`` builds the observation ``[y, q0, y_ref, t mod 24 h]`` of :class:`PBREnv` from the sample,
    calls ``policy(obs)`` and returns its first entry clipped to ``bounds``; a non-finite output
    holds the last D (D_min at start). ``reset()`` calls ``policy.reset()`` when the policy has one.
    So a policy trained in the environment can be simulated, swept and run live like any controller.

    Parameters
    ----------
    policy : callable
        obs (ndarray of 4 float64) -> D [h^-1] (a number or an array whose first entry is D).
    bounds : Bounds, optional
        Bounds of the returned D [h^-1] (default 0 <= D <= 0.5).
    """

    def __init__(self, policy: Callable[[Array], Any], bounds: Bounds | None = None) -> None:
        if not callable(policy):
            raise ValueError(f"policy must be callable (obs -> D), got {policy!r}")
        self.policy: Any = policy  # a callable, perhaps with reset()
        self.bounds = bounds if bounds is not None else Bounds()
        self._last = self.bounds.D_min

    def reset(self) -> None:
        """Reset the policy (if it can be) and the held D."""
        if callable(getattr(self.policy, "reset", None)):
            self.policy.reset()
        self._last = self.bounds.D_min

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], q0 [µmol m^-2 s^-1], ...).
        """
        t = float(sample.t)
        obs = np.array([float(sample.y), float(sample.q0), float(sample.y_ref), t % DAY if math.isfinite(t) else t])
        a = np.asarray(self.policy(obs), dtype=float).reshape(-1)
        u = float(a[0]) if a.size else math.nan
        self._last = self.bounds.clip(u, self._last)
        return self._last


__all__ = ["DAY", "OBSERVATION", "OPTIONS", "PLANT_FIELDS", "REWARDS", "SENSOR_LIMITS", "ControllerPolicy", "EnvRanges",
           "PBREnv",
           "PolicyController", "Reactors", "Tables", "action_space", "check_X0", "check_action", "check_bounds",
           "check_options", "check_reward", "draw_episodes", "env_settings", "make_tables", "observation_space",
           "packed_plant", "plan_groups", "scenario_case"]

register_envs()  # so that gymnasium.make("pbrlab.interop.gym:pbrlab/PBR-v0") works without `import pbrlab`
