"""A Gymnasium environment of the photobioreactor, and adapters between policies and controllers.

:class:`PBREnv` is one reactor under one of pbrlab's scenarios, sampled every Ts [h]:

* **action**: the dilution rate D [h^-1], a ``Box(D_min, D_max, (1,), float64)``, held over the
  sample interval (zero-order hold): a real number or numeric array of shape (1,) or () (anything
  else, bools and strings included, is a ValueError); a value outside the bounds is clipped to them
  (+inf reads D_max, -inf D_min); nan is a ValueError (a policy that emits nan has failed: no D is
  made up for it);
  with an LED (``led=LightBounds(...)``, :class:`pbrlab.control.LightBounds`; the id ``pbrlab/PBR-LED-v0``) the
  action is ``(D, q_led)``, a ``Box([D_min, q_min], [D_max, q_max], (2,), float64)`` (h^-1, µmol m^-2 s^-1):
  the LED light q_led is added to the scenario's (ambient) light and held over the interval, after the LED's
  one saturation :func:`pbrlab.control.base.clip_light` (within the last q_led -/+ rate Ts, then within
  [q_min, q_max]); an action of another shape or with a nan is a ValueError, +-inf reads the bound;
* **observation**: ``[y, q0, y_ref, time of day]``, a ``Box`` of float64 (the closed loop's own
  precision, so that an episode equals a :func:`pbrlab.simulate` run to the last bit): the measured
  biomass y = X (1 + noise eps) [kg m^-3], the incident light q0 [µmol m^-2 s^-1], the reference
  [kg m^-3] and t mod 24 h [h]; with ``sensors=("light_back", "oxygen_rate")`` (either or both, the env
  option of :mod:`pbrlab.sensors`) the readings of those sensors follow, in that order: G(L)
  [µmol m^-2 s^-1] and <J_O2> X [mol m^-3 s^-1], each with its noise (``sensor_noise``) and its stream
  of its own, the numbers of ``pbrlab.simulate(..., sensors=...)``; they are in ``info`` too (so
  :class:`ControllerPolicy` hands them to its controller's Sample). With an LED, q0 is the incident light
  (ambient + LED, what the sensors read) and the entry ``q_led``, the LED light applied over the last interval
  [µmol m^-2 s^-1] (``q_init`` at reset; in ``info`` too), follows the time of day, before the sensors. Without
  ``sensors`` and ``led`` the observation space is as it always was;
* **reward** (``reward=``): ``"tracking"``, -|X - y_ref| / y_ref at the new sample (true X, not the
  measurement), or ``"productivity"``, the biomass harvested over the interval, D Ts (X_k + X_k+1) / 2
  [kg m^-3] (the harvest of :mod:`pbrlab.metrics`), or ``"net_value"``, the biomass value of that harvest minus
  the electricity of the LED over the interval, p_X L D Ts (X_k + X_k+1) / 2 - Ts light_cost(q_led) [cu m^-2 of
  lit face] (:class:`pbrlab.light_value.Prices`: the biomass price p_X, and ``Prices.light_cost``, the one formula
  of the LED's cost; L the episode plant's depth; only the LED's light costs, the ambient light is free: without
  an LED it is the biomass value alone); each minus a washout penalty;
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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .. import checks
from ..control import Bounds, Controller, LightBounds
from ..light_value import Prices
from ..loop import noise_stream
from ..models import Q0_MAX, X_MAX, PlantParams, TakacheModel
from ..registry import NOISE_MAX, SEED_MAX
from ..sampling import check_Ts
from ..scenarios import SCENARIOS
from ..sensors import check_sensor_noise, check_sensors, measured, sensor_draws, true_value
from ..simulate import run_settings
from ..trajectory import RunSettings
from . import register_envs
from ._gym_adapters import DAY, ControllerPolicy, PolicyController
from ._gym_checks import (
    OPTIONS,
    PLANT_FIELDS,
    REWARDS,
    check_action,
    check_bounds,
    check_led,
    check_options,
    check_prices,
    check_reward,
    check_X0,
    packed_plant,
)
from ._gym_kernel import LANES as LANES  # the kernel's names, module-level here before the split
from ._gym_kernel import LED_OBSERVATION, OBSERVATION, Reactors, Tables, make_tables, plan_groups, scenario_case
from ._gym_kernel import step_parallel as step_parallel
from ._gym_kernel import step_serial as step_serial
from ._gym_kernel import true_readings as true_readings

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


def observation_space(bounds: Bounds, sensors: Sequence[str] = (), led: LightBounds | None = None) -> spaces.Box:
    """The Box of one observation ``[y, q0, y_ref, time of day, (q_led,) *sensors]`` (float64).

    y lies within +-2 X_MAX (X_MAX = 1e4 kg m^-3, far beyond any culture; it may read < 0 under
    noise), q0 within [0, Q0_MAX] (with an LED, the incident light, within [0, Q0_MAX + q_max]), y_ref within
    [0, X_MAX], the time of day within [0, 24] h, the LED light q_led within [q_min, q_max]; a sensor's
    reading within +-:data:`SENSOR_LIMITS` (2 Q0_MAX for light_back, 1e3 mol m^-3 s^-1 for oxygen_rate; with an
    LED 2 (Q0_MAX + q_max) for light_back).

    Parameters
    ----------
    bounds : Bounds
        The actuator's bounds [h^-1].
    sensors : sequence of str, str or None
        The sensors of :data:`pbrlab.sensors.SENSORS` observed (:func:`pbrlab.sensors.check_sensors`; None: none).
    led : LightBounds, optional
        The LED (:class:`pbrlab.control.LightBounds`); None: no LED.
    """
    checks.instance("bounds", bounds, Bounds, "a pbrlab.control.Bounds")
    names = check_sensors(sensors)
    led = check_led(led)
    q_top = Q0_MAX if led is None else Q0_MAX + led.q_max
    limits = SENSOR_LIMITS | {"light_back": 2.0 * q_top}  # G(L) <= q0, the incident light
    lim = np.array([limits[s] for s in names])
    lo, hi = [-2.0 * X_MAX, 0.0, 0.0, 0.0], [2.0 * X_MAX, q_top, X_MAX, DAY]
    if led is not None:
        lo, hi = lo + [led.q_min], hi + [led.q_max]
    return spaces.Box(low=np.concatenate([lo, -lim]), high=np.concatenate([hi, lim]), dtype=np.float64)


def action_space(bounds: Bounds, led: LightBounds | None = None) -> spaces.Box:
    """The Box of one action: D in ``[D_min, D_max]`` [h^-1], or with an LED (D, q_led) in
    ``[D_min, q_min] .. [D_max, q_max]`` [h^-1, µmol m^-2 s^-1] (float64).

    Parameters
    ----------
    bounds : Bounds
        The pump's bounds [h^-1].
    led : LightBounds, optional
        The LED (:class:`pbrlab.control.LightBounds`); None: no LED, a 1-D action.
    """
    checks.instance("bounds", bounds, Bounds, "a pbrlab.control.Bounds")
    led = check_led(led)
    if led is None:
        return spaces.Box(low=bounds.D_min, high=bounds.D_max, shape=(1,), dtype=np.float64)
    return spaces.Box(low=np.array([bounds.D_min, led.q_min]), high=np.array([bounds.D_max, led.q_max]),
                      dtype=np.float64)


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


def harvest_worth(prices: Prices, plant: PlantParams) -> float:
    """What the ``net_value`` reward pays for a harvest of 1 kg m^-3: p_X L [cu m^-2 of lit face per kg m^-3].

    Parameters
    ----------
    prices : Prices
        The biomass price p_X [cu kg^-1] (:class:`pbrlab.light_value.Prices`).
    plant : PlantParams
        The episode's plant (its depth L [m]).
    """
    return float(prices.biomass) * float(plant.L)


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
    led : LightBounds, optional
        The LED (:class:`pbrlab.control.LightBounds`: range [µmol m^-2 s^-1], rate limit
        [µmol m^-2 s^-1 h^-1], q_init): the action becomes (D, q_led) and the observation gains ``q_led``.
        Default none (the env as it always was).
    prices : Prices, optional
        The prices of the ``"net_value"`` reward (:class:`pbrlab.light_value.Prices`; default ``Prices()``, the
        config's); only with that reward.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, reward: str = "tracking", ranges: EnvRanges | None = None, Ts: float = 0.1,
                 bounds: Bounds | None = None, washout_penalty: float = 1.0, render_mode: str | None = None,
                 sensors: Sequence[str] | None = None, sensor_noise: Mapping[str, float] | None = None,
                 led: LightBounds | None = None, prices: Prices | None = None) -> None:
        self._productivity, self.washout_penalty, self.ranges, self.Ts, self.bounds = env_settings(
            "PBREnv", reward, washout_penalty, ranges, Ts, bounds, render_mode)
        self.sensors = check_sensors(sensors)
        self.sensor_noise = check_sensor_noise(self.sensors, sensor_noise)
        self.led = check_led(led)
        self.prices = check_prices(reward, prices)
        self.reward_kind = reward
        self.render_mode = None
        self.action_space = action_space(self.bounds, self.led)
        self.observation_space = observation_space(self.bounds, self.sensors, self.led)
        self._r = Reactors(1, lit=self.led is not None)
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
                      packed_plant(plant)[None, :], self._eps[:1], self._tables,
                      self.led.q_init if self.led is not None else 0.0)
        if self.prices is not None:  # net_value: the harvest [kg m^-3] at its value p_X L [cu m^-2 per kg m^-3]
            self._r.worth[0] = harvest_worth(self.prices, PlantParams(**plant))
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
        x, q = self._r.x[:1], float(self._r.obs[0, 1])  # the incident light (ambient + LED)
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
            return run_settings(controller, **kw, sensors=self.sensor_noise, led=self.led)
        b = kw.pop("bounds")
        return RunSettings(controller="policy", D_min=b.D_min, D_max=b.D_max, **kw, led=self.led,
                           extra={"sensors": dict(self.sensor_noise)} if self.sensors else {})

    def _info(self, applied: float | None) -> dict[str, Any]:
        k = int(self._r.k[0])
        tables = cast(Tables, self._tables)  # set by reset(), which every caller has run
        info = {"t": k * self.Ts, "k": k, "X": float(self._r.x[0]), "y_ref_dot": float(tables.y_ref_dot[0, k])}
        if applied is not None:
            info["D_applied"] = applied
        if self.led is not None:
            info[LED_OBSERVATION] = float(self._r.q_led[0])
        return info

    def step(self, action: Any) -> tuple[Array, float, bool, bool, dict]:
        """Hold D = action (with an LED: (D, q_led) = action) over one interval; (observation, reward, terminated,
        truncated, info)."""
        if self._tables is None:
            raise RuntimeError("call reset() before step()")
        r = self._r
        if r.term[0] or r.trunc[0]:
            raise RuntimeError("the episode has ended: call reset()")
        if self.led is None:
            D = check_action(action, ((1,), ()), "the action, one dilution rate D,").reshape(1)
        else:
            a = check_action(action, ((2,),), "the action, (D, q_led),", "[h^-1, µmol m^-2 s^-1]")
            D, r.q_asked[0] = a[:1], a[1]
        k = int(r.k[0])
        r.step(self._idx, D, self._eps[k + 1:k + 2], self._tables, self.Ts, self.bounds, self._productivity,
               self.washout_penalty, False, self._plan, self.led)
        if self.prices is not None and self.led is not None:
            r.rew[0] -= self.Ts * float(self.prices.light_cost(r.q_led[0]))
        obs, readings = self._observe()
        return obs, float(r.rew[0]), bool(r.term[0]), bool(r.trunc[0]), self._info(float(r.applied[0])) | readings


LED_SCENARIOS = ("led", "daylight")
"""The scenarios of ``pbrlab/PBR-LED-v0``'s episodes: the reactor lit by its LEDs alone (ambient light 0) and the
day/night cycle with the LED as a supplement."""


def led_env(led: LightBounds | None = None, reward: str = "net_value", ranges: EnvRanges | None = None,
            **kwargs: Any) -> PBREnv:
    """The env of ``pbrlab/PBR-LED-v0``: a :class:`PBREnv` with an LED, a two-dimensional action (D, q_led).

    Parameters
    ----------
    led : LightBounds, optional
        The LED (default ``LightBounds()``: the range and rate of ``config`` ``light.*``).
    reward : {"tracking", "productivity", "net_value"}
        The reward (default the net value: biomass value minus the LED's electricity [cu m^-2]).
    ranges : EnvRanges, optional
        What ``reset`` draws from (default :class:`EnvRanges` over :data:`LED_SCENARIOS`).
    **kwargs
        The other arguments of :class:`PBREnv` (Ts, bounds, sensors, prices, ...).
    """
    return PBREnv(reward=reward, ranges=EnvRanges(scenarios=LED_SCENARIOS) if ranges is None else ranges,
                  led=LightBounds() if led is None else led, **kwargs)


__all__ = ["ControllerPolicy", "DAY", "EnvRanges", "LED_OBSERVATION", "LED_SCENARIOS", "OBSERVATION", "OPTIONS",
           "PBREnv",
           "PLANT_FIELDS", "PolicyController", "REWARDS", "Reactors", "SENSOR_LIMITS", "Tables", "action_space",
           "check_X0", "check_action", "check_bounds", "check_led", "check_options", "check_prices", "check_reward",
           "draw_episodes", "env_settings", "harvest_worth", "led_env", "make_tables", "observation_space",
           "packed_plant", "plan_groups", "scenario_case"]

register_envs()  # so that gymnasium.make("pbrlab.interop.gym:pbrlab/PBR-v0") works without `import pbrlab`
