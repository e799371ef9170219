"""N photobioreactors as one Gymnasium vector environment, stepped together in compiled code.

:class:`PBRVectorEnv` follows :class:`gymnasium.vector.VectorEnv`: ``reset`` and ``step`` take and
return batches (observations (N, 4), actions of shape (N, 1) or (N,) (real numbers), rewards, terminations and
truncations (N,); with an LED, actions (N, 2) of (D, q_led) and observations that gain ``q_led``; with sensors,
observations that gain their readings, as in :class:`~pbrlab.interop.gym.PBREnv`), and a sub-environment
whose episode ended is reset on the *next* step (``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``,
Gymnasium's default: that step ignores its action and returns its first observation with reward 0).

Each sub-environment is a :class:`pbrlab.interop.gym.PBREnv` (same spaces, rewards, washout and
horizon), on its own scenario, plant and time; one call of the compiled kernel of
:mod:`pbrlab.interop.gym` advances all of them by the core of :mod:`pbrlab.core` (the plant in SIMD
lanes, numba threads over the groups). Episodes are drawn with the vector env's own ``np_random``,
vectorized: the scenario, noise level, plant parameters and X0 as :class:`~pbrlab.interop.gym.EnvRanges`
says. The measurement noise is drawn each step for all N at once, ``np_random.standard_normal(N)`` (one stream for the
batch, not a per-episode ``noise_seed``): the same seed gives the same batch of episodes. The sensors' noise
(``sensors=``) comes from a stream of its own, ``default_rng(np_random.bit_generator.seed_seq.spawn(1)[0])``
made at each seeded reset, ``standard_normal((len(sensors), N))`` at each observation: so the episodes, the
biomass noise and the LED are those of the env without sensors, draw for draw.

Not the episodes of N single envs
---------------------------------
``PBRVectorEnv(N).reset(seed=s)`` does **not** reproduce ``SyncVectorEnv`` over N
:class:`~pbrlab.interop.gym.PBREnv` reset with seeds s, s+1, ...: the single env draws each
episode and its noise stream (``noise_seed``) from its own generator, the vector env draws all N
episodes and each step's noise from one batch generator. The plant step, the rewards and the
clipping are the same, so the two agree in distribution, not draw for draw. To compare with
single envs draw for draw, fix the episode in both (``options``) and drive the single envs.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from .. import checks
from ..control import Bounds, LightBounds
from ..light_value import Prices
from ..models import PlantParams
from ..sensors import check_sensor_noise, check_sensors, measured
from ._gym_kernel import true_readings
from .gym import (
    LED_SCENARIOS,
    EnvRanges,
    Reactors,
    Tables,
    action_space,
    check_action,
    check_led,
    check_options,
    check_prices,
    draw_episodes,
    env_settings,
    harvest_worth,
    make_tables,
    observation_space,
    packed_plant,
)

Array = NDArray[np.float64]
NUM_ENVS_MAX = 10**6
"""Most reactors of one vector env (each holds about 0.4 kB of state)."""
VECTOR_OPTIONS = ("scenario", "noise", "plant", "X0")
"""Keys ``reset(options=...)`` accepts (they fix that reset's episodes of every sub-environment)."""


class PBRVectorEnv(VectorEnv):
    """N reactors stepped at once; see the module docstring.

    Parameters
    ----------
    num_envs : int
        Number of reactors N, a count in [1, :data:`NUM_ENVS_MAX`].
    reward : {"tracking", "productivity"}
        As :class:`~pbrlab.interop.gym.PBREnv`.
    ranges : EnvRanges, optional
        What each reset draws from (default ``EnvRanges()``).
    Ts : float
        Sampling period [h] (one step).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5).
    washout_penalty : float
        Reward lost per remaining step on washout, >= 0.
    parallel : bool
        Spread the reactors over numba's threads (default True).
    render_mode : None
        No rendering.
    sensors : sequence of str, optional
        Sensors whose readings extend each observation (as :class:`~pbrlab.interop.gym.PBREnv`'s; default none).
    sensor_noise : mapping of str to float, optional
        Their noise sd, fractions of the value in [0, 1) (default ``config`` ``sensor.<name>``).
    led : LightBounds, optional
        Each reactor's LED (as :class:`~pbrlab.interop.gym.PBREnv`'s; the same bounds for all). Default none.
    prices : Prices, optional
        The prices of the ``"net_value"`` reward (default ``Prices()``); only with that reward.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, reward: str = "tracking", ranges: EnvRanges | None = None,
                 Ts: float = 0.1, bounds: Bounds | None = None, washout_penalty: float = 1.0,
                 parallel: bool = True, render_mode: str | None = None, sensors: Any = None,
                 sensor_noise: Any = None, led: LightBounds | None = None, prices: Prices | None = None) -> None:
        try:
            checks.integer("num_envs", num_envs, low=1, high=NUM_ENVS_MAX)
        except TypeError as exc:
            raise ValueError(str(exc)) from None
        self._productivity, self.washout_penalty, self.ranges, self.Ts, self.bounds = env_settings(
            "PBRVectorEnv", reward, washout_penalty, ranges, Ts, bounds, render_mode)
        self.sensors = check_sensors(sensors)
        self.sensor_noise = check_sensor_noise(self.sensors, sensor_noise)
        self.led = check_led(led)
        self.prices = check_prices(reward, prices)
        self.reward_kind = reward
        self.num_envs = int(num_envs)
        self.parallel = bool(parallel)
        self.render_mode = None
        self.single_observation_space = observation_space(self.bounds, self.sensors, self.led)
        self.single_action_space = action_space(self.bounds, self.led)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._names: list[Any] = list(self.ranges.scenarios)
        self._tables: Tables = make_tables(self._names, self.Ts, self.bounds)
        self._r = Reactors(self.num_envs, lit=self.led is not None)
        self._levels = np.array([[self.sensor_noise[s]] for s in self.sensors]).reshape(len(self.sensors), 1)
        self._sensor_rng: np.random.Generator | None = None
        self._all = np.arange(self.num_envs)
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = False

    @property
    def scenarios(self) -> tuple[str, ...]:
        """Labels of the scenario rows (``scenario_index`` points into them)."""
        return self._tables.names

    @property
    def scenario_index(self) -> NDArray[np.int64]:
        """Scenario row of each reactor's episode."""
        return self._r.scen.copy()

    @property
    def packed_plants(self) -> Array:
        """Packed plant of each reactor's episode (N, NPACK), as :func:`pbrlab.models.kernels.pack` lays it out."""
        return self._r.P.copy()

    @property
    def true_X(self) -> Array:
        """True biomass X of each reactor [kg m^-3] at its current sample."""
        return self._r.x.copy()

    @property
    def t(self) -> Array:
        """Time of each reactor's current sample since its episode began [h]."""
        return cast(Array, self._r.k * self.Ts)

    def _row(self, scenario: Any) -> int:
        if scenario not in self._names:
            self._tables = make_tables(self._names + [scenario], self.Ts, self.bounds)
            self._names.append(scenario)
        return self._names.index(scenario)

    def _start(self, idx: NDArray[np.int64], opts: dict[str, Any]) -> None:
        m = idx.size
        d = draw_episodes(self.np_random, m, self.ranges)
        scen = np.full(m, self._row(opts["scenario"])) if "scenario" in opts else d["scenario"]
        noise = np.full(m, opts["noise"]) if "noise" in opts else d["noise"]
        if "plant" in opts:
            P = np.tile(packed_plant(opts["plant"]), (m, 1))
            plants = [opts["plant"]] * m
        else:
            fields = d["plant"]
            plants = [{f: float(v[j]) for f, v in fields.items()} for j in range(m)]
            P = np.array([packed_plant(p) for p in plants]).reshape(m, -1)
        X0 = np.where(np.isfinite(d["X0"]), d["X0"], self._tables.X0[scen])
        if "X0" in opts:
            X0 = np.full(m, float(opts["X0"]))
        eps0 = self.np_random.standard_normal(m)
        self._r.start(idx, scen, X0, noise, P, eps0, self._tables, self.led.q_init if self.led is not None else 0.0)
        if self.prices is not None:  # net_value: the harvest [kg m^-3] at its value p_X L
            self._r.worth[idx] = [harvest_worth(self.prices, PlantParams(**p)) for p in plants]

    def _observations(self) -> Array:
        """The observations of every reactor at its current sample: the core's, then the sensors' readings (their
        noise drawn now, one row a sensor)."""
        if not self.sensors:
            return self._r.obs.copy()
        r, N = self._r, self.num_envs
        eps = cast(np.random.Generator, self._sensor_rng).standard_normal((len(self.sensors), N))
        true = np.empty((len(self.sensors), N))
        q = np.ascontiguousarray(r.obs[:, 1])  # the incident light (ambient + LED)
        for j, s in enumerate(self.sensors):
            true_readings(s == "oxygen_rate", r.x, q, r.P, true[j])
        return np.concatenate([r.obs, measured(true, self._levels, eps).T], axis=1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Array, dict]:
        """Start an episode in every reactor; (observations (N, 4), info {})."""
        super().reset(seed=seed)
        if self.sensors and (seed is not None or self._sensor_rng is None):  # the sensors' stream of its own
            seq = cast(np.random.SeedSequence, self.np_random.bit_generator.seed_seq)  # gymnasium's: a SeedSequence
            self._sensor_rng = np.random.default_rng(seq.spawn(1)[0])
        opts = check_options(options, VECTOR_OPTIONS)
        self._start(self._all, opts)
        self._autoreset[:] = False
        self._started = True
        return self._observations(), {}

    def step(self, actions: Any) -> tuple[Array, Array, NDArray[np.bool_], NDArray[np.bool_], dict]:
        """One interval for every running reactor (next-step autoreset for those that ended)."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        N = self.num_envs
        r = self._r
        if self.led is None:
            D = np.ascontiguousarray(check_action(actions, ((N,), (N, 1)), f"actions, one D per reactor ({N}),")
                                     .reshape(N))
        else:
            a = check_action(actions, ((N, 2),), f"actions, one (D, q_led) per reactor ({N}),",
                             "[h^-1, µmol m^-2 s^-1]")
            D, r.q_asked[:] = np.ascontiguousarray(a[:, 0]), a[:, 1]
        eps = self.np_random.standard_normal(self.num_envs)
        if self._autoreset.any():
            run = np.flatnonzero(~self._autoreset)
            self._start(np.flatnonzero(self._autoreset), {})
        else:
            run = self._all
        r.step(run, D, eps, self._tables, self.Ts, self.bounds, self._productivity, self.washout_penalty,
               self.parallel, led=self.led)
        if self.prices is not None and self.led is not None:  # the LED's electricity over the interval
            r.rew[run] -= self.Ts * self.prices.light_cost(r.q_led[run])
        self._autoreset = r.term | r.trunc
        return self._observations(), r.rew.copy(), r.term.copy(), r.trunc.copy(), {}


def led_vector_env(num_envs: int = 1, led: LightBounds | None = None, reward: str = "net_value",
                   ranges: EnvRanges | None = None, **kwargs: Any) -> PBRVectorEnv:
    """The vector env of ``pbrlab/PBR-LED-v0``: a :class:`PBRVectorEnv` with an LED in every reactor (the defaults
    of :func:`pbrlab.interop.gym.led_env`).

    Parameters
    ----------
    num_envs : int
        Number of reactors N, a count in [1, :data:`NUM_ENVS_MAX`].
    led : LightBounds, optional
        The LED of every reactor (default ``LightBounds()``).
    reward : {"tracking", "productivity", "net_value"}
        The reward (default the net value [cu m^-2]).
    ranges : EnvRanges, optional
        What each reset draws from (default :class:`EnvRanges` over :data:`pbrlab.interop.gym.LED_SCENARIOS`).
    **kwargs
        The other arguments of :class:`PBRVectorEnv`.
    """
    ranges = EnvRanges(scenarios=LED_SCENARIOS) if ranges is None else ranges
    return PBRVectorEnv(num_envs, reward=reward, ranges=ranges, led=LightBounds() if led is None else led, **kwargs)


__all__ = ["VECTOR_OPTIONS", "PBRVectorEnv", "led_vector_env"]
