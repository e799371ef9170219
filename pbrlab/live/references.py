"""References the live runtime computes itself: a constant, a schedule, X*(q0), the attainable reference, an MPC.

``[reference]`` of RUNTIME.toml (:func:`pbrlab.live.config.load_runtime_config`) is a :class:`ReferenceSpec`;
:class:`ReferenceSource` is its state in the pure decision (:class:`pbrlab.live.tick.TickState`), checkpointed
with the controller (:class:`Checkpoint`) so that a resume goes on with it. The kinds:

``constant``
    y_ref = ``value`` [kg m^-3]. The plant's reference node, when mapped and Good, wins over it (the fallback
    of ``reference = 0.38`` at the top level, which means the same).
``schedule``
    ``times`` [h] (strictly increasing, >= 0) and ``values`` [kg m^-3] (each in (0, X_MAX]); ``shape = "steps"``
    holds ``values[i]`` from ``times[i]`` on (right-continuous, the first value before ``times[0]``), ``"ramps"``
    interpolates linearly between the points (held flat past the ends), with its slope as y_ref_dot.
``optimal``
    y_ref = X*(q0) of the measured light, the productivity-optimal setpoint map
    (:func:`pbrlab.setpoint.optimal_setpoint`) of ``model`` (a model file, :func:`pbrlab.modelfile.read_model`;
    default Table 1) within the safety bounds on D.
``attainable``
    The attainable reference (:func:`pbrlab.reference.attainable_reference`) computed online, one interval at a
    time: it starts at the first good biomass sample and moves each interval as close to X*(q0(t_k+1)) as the
    pump bounds let the culture follow, under the forecast light (below); y_ref_dot is its slope. After missed
    ticks it replays the intervals missed, at most :data:`CATCH_UP` of them (20) within one tick; after a longer
    gap it starts again from the culture's sample.
``mpc``
    The economic MPC (:class:`pbrlab.optimal.mpc.EconomicMPC`, ``model``, ``horizon``, ``every``, ``noise``)
    plans D itself: the runtime's controller is not stepped (an operator's reference takes over from the MPC:
    the controller is stepped on it again, from the state it had). y_ref is recorded as nan; the MPC's estimate
    and solve time are the tick's diagnostics.
    A failed solve holds the MPC's safe D (the last plan's move, else D_min) and raises an ``mpc-failed`` alarm.

The forecast light (:class:`~pbrlab.live.forecast.LightForecast`) of ``attainable`` and ``mpc`` is what the
runtime measured: the measured light up to the last tick, and beyond it the light measured a whole number of
days before (yesterday's light as tomorrow's forecast) once a full day (``period`` h, at most
:data:`~pbrlab.live.forecast.MAX_PERIOD` = 48 h and :data:`~pbrlab.live.forecast.MAX_DAY_TICKS` ticks) has been
measured; until then a clear-sky day (:class:`pbrlab.scenarios.DaylightProfile`, ``[reference.clear_sky]``:
``q_night`` 100, ``q_peak`` 1000 µmol m^-2 s^-1, ``sunrise`` 6 h, ``sunset`` 18 h, ``period`` 24 h by default), on
the plant's clock (t = 0 is midnight). A tick without a light reading leaves a hole that the clear-sky shape
fills. With ``forecast = "node"`` the plant's own forecast (its ``light_forecast`` node, read at every tick and
validated by :func:`~pbrlab.live.forecast.check_forecast`) replaces that memory over the future it covers; a
reading that is Bad or fails the check is not used (the measured-light forecast holds) and raises one
``forecast-bad`` alarm per streak.

The light is gated (:func:`~pbrlab.live.forecast.gate_light`) before it is used or remembered: a reading a
little below 0 (a PAR sensor in the dark reads slightly negative, down to
:data:`~pbrlab.live.forecast.LIGHT_DARK` = -10 µmol m^-2 s^-1) counts as 0; one that is not finite, lower, or
above :data:`~pbrlab.models.Q0_MAX` counts as no reading (a ``light-bad`` alarm, once per streak), so it never
enters the forecast's memory. A reference that cannot be computed at a tick holds like a controller error
(hold, then the safe D; one ``no-reference`` alarm per streak), it never stops the loop.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..control import Bounds, Controller
from ..modelfile import file_sha256, read_model
from ..models import X_MAX, GrowthModel, TakacheModel
from ..reference import attainable_reference
from ..scenarios import DaylightProfile, Scenario, StepProfile
from ..setpoint import optimal_setpoint
from .forecast import LIGHT_DARK, MAX_DAY_TICKS, MAX_PERIOD, LightForecast, day_ticks, gate_light
from .gate import Notice

__all__ = ["KINDS", "LIGHT_DARK", "MAX_DAY_TICKS", "MAX_PERIOD", "SHAPES", "Checkpoint", "LightForecast",
           "ReferenceSource", "ReferenceSpec", "day_ticks", "gate_light", "parse_reference"]

KINDS = ("constant", "schedule", "optimal", "attainable", "mpc")
"""The kinds of reference of ``[reference] kind``."""
SHAPES = ("steps", "ramps")
"""The shapes of a schedule."""
FORECASTS = ("measured", "node")
"""Where the light forecast of ``attainable`` and ``mpc`` comes from: the light measured, or the plant's forecast
node (``light_forecast``; the measured light where it is bad or does not reach)."""
MAX_POINTS = 100_000
"""Most points of a schedule (a count)."""
CATCH_UP = 20
"""Most intervals [count] the attainable reference replays at one tick after missed ticks (a clock gap); after a
longer gap it starts again from the culture's sample."""
_USES_MODEL = ("optimal", "attainable", "mpc")
_KEYS = {"constant": {"value"}, "schedule": {"times", "values", "shape"}, "optimal": {"model"},
         "attainable": {"model", "clear_sky", "forecast"},
         "mpc": {"model", "clear_sky", "horizon", "every", "noise", "forecast"}}


def _fail(where: str, exc: Exception) -> ValueError:
    return ValueError(f"{where}{exc}") if where else ValueError(str(exc))


def _model(path: str | Path | None) -> tuple[GrowthModel, str, str | None]:
    """The growth model of a model file (Table 1 for None), how to name it and the file's SHA-256 (None for
    Table 1); ValueError (one line) if unusable."""
    if path is None:
        return TakacheModel(), "Table 1", None
    if not isinstance(path, str | Path) or not str(path).strip():
        raise ValueError(f"reference.model must be the path of a model file, got {checks.show(path)}")
    try:
        return read_model(path).growth_model(), str(path), file_sha256(path)
    except (ValueError, OSError) as exc:  # ModelFileError: one line naming the file and the key
        raise ValueError(f"reference.model: not a usable model file: {exc}") from None


@dataclass(frozen=True)
class ReferenceSpec:
    """What ``[reference]`` of RUNTIME.toml says (checked up front; see the module docstring).

    Parameters
    ----------
    kind : {"constant", "schedule", "optimal", "attainable", "mpc"}
        The kind of reference.
    value : float, optional
        The constant y_ref [kg m^-3], > 0 (``constant`` only, required there).
    times : tuple of float
        Schedule times [h], strictly increasing, >= 0 (``schedule``).
    values : tuple of float
        Schedule values [kg m^-3], each in (0, X_MAX], one per time (``schedule``).
    shape : {"steps", "ramps"}
        How the schedule goes from one point to the next.
    model : str, optional
        Path of a model file (``optimal``, ``attainable``, ``mpc``); None: Table 1.
    clear_sky : DaylightProfile
        The forecast light until a day has been measured (``attainable``, ``mpc``).
    horizon : float
        The MPC's prediction horizon [h], > 0, a whole number of Ts.
    every : int
        The MPC re-solves every this many ticks [count], >= 1.
    noise : float, optional
        The measurement noise the MPC's estimator assumes (a fraction of X; default ``config`` ``loop.noise``).
    forecast : {"measured", "node"}
        The light forecast of ``attainable`` and ``mpc``: the light measured (default), or the plant's forecast
        node ``light_forecast`` where it is good (the measured light elsewhere).

    Raises
    ------
    ValueError
        One line naming the bad value and what is allowed (a wrong type too: the runtime config's contract).
    """

    kind: str
    value: float | None = None
    times: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    shape: str = "steps"
    model: str | None = None
    clear_sky: DaylightProfile = field(default_factory=DaylightProfile)
    horizon: float = 24.0
    every: int = 1
    noise: float | None = None
    forecast: str = "measured"
    growth: GrowthModel | None = field(default=None, repr=False, compare=False)
    """The model read from ``model`` (Table 1 for None), for the kinds that use one; set by the constructor."""
    model_sha256: str | None = field(default=None, repr=False)
    """The SHA-256 of the ``model`` file as it was read (None: Table 1); set by the constructor. Compared with the
    rest of the spec, so that a resume after the file changed starts the reference again on the new model."""

    def __post_init__(self) -> None:
        try:
            self._check()
        except TypeError as exc:
            raise ValueError(str(exc)) from None

    def _check(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in KINDS:
            raise ValueError(f"reference.kind must be one of {', '.join(KINDS)}, got {checks.show(self.kind)}")
        k = self.kind
        if k == "constant":
            if self.value is None:
                raise ValueError("reference.value must be given for kind = 'constant' (y_ref [kg m^-3], > 0)")
            checks.real("reference.value", self.value, "kg m^-3", low=0.0, low_open=True, high=X_MAX)
        if k == "schedule":
            self._check_schedule()
        checks.instance("reference.clear_sky", self.clear_sky, DaylightProfile, "a DaylightProfile")
        checks.real("reference.clear_sky.period", self.clear_sky.period, "h", low=0.0, low_open=True,
                    high=MAX_PERIOD)
        checks.real("reference.horizon", self.horizon, "h", low=0.0, low_open=True, high=24.0 * 365)
        checks.integer("reference.every", self.every, low=1, high=10**6)
        checks.choice("reference.forecast", self.forecast, FORECASTS)
        if self.forecast == "node" and k not in ("attainable", "mpc"):
            raise ValueError(f"reference.forecast = 'node' is for kind = 'attainable' or 'mpc' (they use a light "
                             f"forecast), not {k!r}")
        if self.noise is not None:
            checks.real("reference.noise", self.noise, low=0.0, high=1.0, high_open=True)
        if k == "mpc" and importlib.util.find_spec("casadi") is None:
            raise ValueError("reference.kind = 'mpc' needs casadi, which is not installed: "
                             "pip install 'pbrlab[optimal]'")
        if k in _USES_MODEL and self.growth is None:
            growth, name, sha = _model(self.model)
            object.__setattr__(self, "model_sha256", sha)
            probe = optimal_setpoint(growth, np.array([self.clear_sky.q_peak, 1000.0])).X
            if not np.any(probe > 0.0):
                raise ValueError(f"reference.model: {name} keeps no culture at q0 = {self.clear_sky.q_peak:g} or "
                                 "1000 µmol m^-2 s^-1 (X* = 0): not a usable model for an optimal reference")
            object.__setattr__(self, "growth", growth)

    def _check_schedule(self) -> None:
        rule = "a list of numbers"
        for name in ("times", "values"):
            v = getattr(self, name)
            if not isinstance(v, list | tuple) or not v or any(isinstance(e, bool) or not isinstance(e, int | float)
                                                              for e in v):
                raise ValueError(f"reference.{name} must be {rule} (at least one), got {checks.show(v)}")
        t = checks.reals("reference.times", self.times, "h", low=0.0, max_size=MAX_POINTS)
        x = checks.reals("reference.values", self.values, "kg m^-3", low=0.0, low_open=True, high=X_MAX,
                         max_size=MAX_POINTS)
        if t.shape != x.shape:
            raise ValueError(f"reference.times and reference.values must have one value per time, got {t.size} "
                             f"times and {x.size} values")
        bad = np.flatnonzero(np.diff(t) <= 0.0)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"reference.times must be strictly increasing [h], got {t[i]:g} then {t[i + 1]:g} "
                             f"(times[{i}], times[{i + 1}])")
        checks.choice("reference.shape", self.shape, SHAPES)
        object.__setattr__(self, "times", tuple(float(v) for v in t))
        object.__setattr__(self, "values", tuple(float(v) for v in x))

    def describe(self) -> str:
        """One line saying the reference, for the historian's metadata and the dashboard."""
        k = self.kind
        if k == "constant":
            return f"constant {self.value:g} kg m^-3"
        if k == "schedule":
            pts = ", ".join(f"{v:g} from {t:g} h" for t, v in zip(self.times[:6], self.values[:6], strict=True))
            return f"schedule ({self.shape}): {pts}{', ...' if len(self.times) > 6 else ''}"
        model = self.model or "Table 1"
        if k == "optimal":
            return f"optimal: X*(q0) of the measured light, model {model}"
        cs = self.clear_sky
        sky = (f"forecast: yesterday's measured light, until a day is seen a clear sky (night {cs.q_night:g}, noon "
               f"{cs.q_peak:g}, sun {cs.sunrise:g}-{cs.sunset:g} h)")
        if self.forecast == "node":
            sky = f"forecast: the plant's forecast node where good, else {sky[len('forecast: '):]}"
        if k == "attainable":
            return f"attainable: X*(q0) as closely as the culture can follow, model {model}; {sky}"
        return f"mpc: economic MPC plans D, horizon {self.horizon:g} h, model {model}; {sky}"


def parse_reference(table: Any, base: Path | None = None) -> ReferenceSpec:
    """The :class:`ReferenceSpec` of a ``[reference]`` table of RUNTIME.toml.

    Parameters
    ----------
    table : Mapping
        ``kind`` and that kind's keys (``clear_sky`` a table of :class:`~pbrlab.scenarios.DaylightProfile`).
    base : Path, optional
        The folder a relative ``model`` path is read from (the RUNTIME.toml's).

    Raises
    ------
    ValueError
        An unknown kind or key, or a bad value (one line naming it and what is allowed).
    """
    if not isinstance(table, dict):
        raise ValueError(f"reference must be a number [kg m^-3] or a table with a kind, got {checks.show(table)}")
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"reference.kind must be one of {', '.join(KINDS)}, got {checks.show(kind)}")
    allowed = _KEYS[kind] | {"kind"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ValueError(f"reference.{unknown[0]}: unknown key for kind = {kind!r}; allowed: "
                         f"{', '.join(sorted(allowed))}")
    kw = dict(table)
    if "clear_sky" in kw:
        sky = kw["clear_sky"]
        names = {f.name for f in fields(DaylightProfile)}
        if not isinstance(sky, dict) or set(sky) - names:
            raise ValueError(f"reference.clear_sky must be a table of {', '.join(sorted(names))}, got "
                             f"{checks.show(sky)}")
        try:
            kw["clear_sky"] = DaylightProfile(**sky)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"reference.clear_sky: {exc}") from None
    if isinstance(kw.get("model"), str) and base is not None and not Path(kw["model"]).is_absolute():
        kw["model"] = str(base / kw["model"])
    return ReferenceSpec(**kw)


@dataclass
class Checkpoint:
    """What a tick checkpoints when the reference has a state or the operator set one: the controller, the
    :class:`ReferenceSource` (None: a reference without state) and the operator's reference [kg m^-3] (None:
    none)."""

    controller: Controller
    reference: ReferenceSource | None
    ref_override: float | None = None


class ReferenceSource:
    """The state of a computed reference in the pure decision (see the module docstring).

    Parameters
    ----------
    spec : ReferenceSpec
        What the runtime config says.
    Ts : float
        Sampling period [h], > 0.
    bounds : Bounds
        The safety bounds on D [h^-1] (those of X*(q0), of the attainable reference and of the MPC).
    """

    def __init__(self, spec: ReferenceSpec, Ts: float, bounds: Bounds) -> None:
        self.spec = checks.instance("spec", spec, ReferenceSpec, "a ReferenceSpec")
        self.Ts = checks.positive("Ts", Ts, "h")
        self.bounds = checks.instance("bounds", bounds, Bounds, "a pbrlab.control.Bounds")
        self.kind = spec.kind
        self.forecast = LightForecast(self.Ts, spec.clear_sky) if spec.kind in ("attainable", "mpc") else None
        self.mpc: Any = None
        if spec.kind == "mpc":
            from ..optimal.mpc import EconomicMPC  # here: casadi costs a second to import

            self.mpc = EconomicMPC(self.forecast, spec.growth, Ts=self.Ts, horizon=spec.horizon, every=spec.every,
                                   bounds=bounds, noise=spec.noise)
        self._cache: tuple[float, float] = (math.nan, math.nan)
        self.reset()

    @property
    def follows_node(self) -> bool:
        """Whether the plant's reference node (when Good) wins over this reference (a constant only)."""
        return self.kind == "constant"

    @property
    def plans_D(self) -> bool:
        """Whether the reference is an MPC that plans D itself (the controller is not stepped)."""
        return self.mpc is not None

    @property
    def stateful(self) -> bool:
        """Whether the reference has a state to checkpoint."""
        return self.kind in ("attainable", "mpc")

    def reset(self) -> None:
        """Forget the measured light, the attainable trajectory and the MPC's estimate and plan."""
        if self.forecast is not None:
            self.forecast.reset()
        if self.mpc is not None:
            self.mpc.reset()
        self.X_att = math.nan  # the attainable reference at t_att [kg m^-3] (the next tick's)
        self.t_att = math.nan
        self.mpc_streak = False

    def mpc_notice(self, D: float) -> tuple[Notice, ...]:
        """An ``mpc-failed`` alarm at the first failed step of the MPC in a row (it holds its safe D [h^-1])."""
        mpc = self.mpc
        failed = bool(getattr(mpc, "solve_failed", 0.0))
        first, self.mpc_streak = failed and not self.mpc_streak, failed
        if not first:
            return ()
        return (Notice("mpc-failed", 600, f"the economic MPC failed (status {mpc.last_status}, {mpc.failures} "
                                          f"failures so far); it holds D = {D:.6g} h^-1"[:300]),)

    def observe(self, k: int, q0: float) -> None:
        """Record the light q0 [µmol m^-2 s^-1] measured at tick k [count]."""
        if self.forecast is not None:
            self.forecast.record(k, q0)

    def optimal(self, q0: float) -> float:
        """X*(q0) [kg m^-3] of the reference's model within the bounds (nan for a q0 that is not finite)."""
        if not math.isfinite(q0):
            return math.nan
        if self._cache[0] != q0:
            X = optimal_setpoint(self.spec.growth, np.array([q0]), D_min=self.bounds.D_min,
                                 D_max=self.bounds.D_max).X
            self._cache = (q0, float(X[0]))
        return self._cache[1]

    def _attain(self, t: float) -> float:
        """The attainable reference moved one interval from t [h] (``attainable_reference`` of that interval)."""
        light = self.forecast
        assert light is not None  # set for every kind that needs the light (attainable, mpc)

        def q(s: ArrayLike) -> NDArray[np.float64]:
            return light(np.asarray(s, dtype=float) + t)

        case = Scenario("live", 1, q, StepProfile((self.X_att,)), self.X_att, self.Ts)
        return float(attainable_reference(case, self.spec.growth, Ts=self.Ts, bounds=self.bounds).X[-1])

    def at(self, t: float, q0: float, y: float) -> tuple[float, float]:
        """(y_ref [kg m^-3], y_ref_dot [kg m^-3 h^-1]) at the tick t [h]; nan when it cannot be said yet.

        Parameters
        ----------
        t : float
            The tick's time [h].
        q0 : float
            The light measured at the tick [µmol m^-2 s^-1] (nan: none).
        y : float
            The tick's good biomass sample [kg m^-3] (nan: none); starts the attainable reference.
        """
        s, k = self.spec, self.kind
        if k == "constant":
            return float(s.value), 0.0
        if k == "schedule":
            tt, vv = np.asarray(s.times), np.asarray(s.values)
            if s.shape == "steps":
                i = int(np.searchsorted(tt, t + 1e-9 * self.Ts, side="right")) - 1
                return float(vv[max(i, 0)]), 0.0
            i = int(np.searchsorted(tt, t, side="right"))
            rate = 0.0 if i in (0, tt.size) else (vv[i] - vv[i - 1]) / (tt[i] - tt[i - 1])
            return float(np.interp(t, tt, vv)), float(rate)
        if k == "optimal":
            return self.optimal(q0), 0.0
        if k == "attainable":
            assert self.forecast is not None  # set for every kind that needs the light
            try:
                return self._attainable(t, y)
            except Exception:
                self.X_att = self.t_att = math.nan  # restarts from the culture at the next tick
                raise
        return math.nan, math.nan  # mpc: plans D, no reference

    def _attainable(self, t: float, y: float) -> tuple[float, float]:
        """(y_ref, y_ref_dot) of ``attainable`` at the tick t [h] from the good biomass sample y [kg m^-3]."""
        stale = not math.isfinite(self.X_att) or abs(t - self.t_att) > 1e-6 * self.Ts
        missed = round((t - self.t_att) / self.Ts) if math.isfinite(self.t_att) else -1
        if stale and math.isfinite(self.X_att) and 0 < missed <= CATCH_UP:
            for _ in range(missed):  # the ticks missed since, at most CATCH_UP of them
                self.X_att, self.t_att = self._attain(self.t_att), self.t_att + self.Ts
            stale = abs(t - self.t_att) > 1e-6 * self.Ts
        if stale:
            if not math.isfinite(y) or y <= 0.0:
                return math.nan, math.nan
            self.X_att, self.t_att = float(y), t  # (re)started from the culture
        X = self.X_att
        self.X_att, self.t_att = self._attain(t), t + self.Ts  # where it goes by the next tick
        return X, (self.X_att - X) / self.Ts
