"""The paper's cases: light profiles, references, initial state and horizon (named, versioned).

Profiles are functions of continuous time t [h], vectorized, and right-continuous:
a step at t_s takes its new value at t_s itself. The paper writes q0 = 600 for
0 < t <= 30 h; the two conventions differ only at the instant t = 30 h, which is a
sampling instant: the controller sampled at 30 h sees the new light and reference,
and the plant gets the new light over the interval that follows.

Scenarios
---------
``light-step`` (v1, case 1 of Section IV.A)
    q0 = 600 µmol m^-2 s^-1 for t < 30 h, 100 after; y_ref = 0.38 then 0.17 kg m^-3,
    the values the paper's text reads off its Fig. 1; X(0) = 0.17 kg m^-3; 50 h.
``light-step-model`` (v1)
    The same light, with y_ref = X*(600) then X*(100) from the plant's own
    setpoint map (:func:`pbrlab.optimal_setpoint` on :class:`pbrlab.TakacheModel`).
``daylight`` (v1, case 2 of Section IV.B)
    y_ref = 0.175 kg m^-3 and a 24 h day/night cycle. The paper does not give the
    profile beyond its night level of 100 µmol m^-2 s^-1; we use a clear-sky
    half-sine day between sunrise at 6 h and sunset at 18 h (12 h of daylight),
    rising from the night level to a noon peak of 1000 µmol m^-2 s^-1 (the top of
    the paper's Fig. 1 range, and of the range of the Ea/Es fits), starting at
    midnight. All of it is a parameter of :class:`DaylightProfile`.
``daylight-followed`` (v1, past the paper)
    The same light, with y_ref following the productivity-optimal setpoint
    X*(q0(t)) of the plant as closely as the culture can (the fastest growth with
    D = D_min, the fastest dilution with D = D_max); see :mod:`pbrlab.reference`.
    It depends on the settings of the runs: ``get_scenario("daylight-followed", Ts=...,
    bounds=..., plant=...)`` builds the reference for that sampling period, those pump
    bounds and that (nominal) plant; the defaults are Ts = 0.1 h, 0 <= D <= 0.5 and Table 1.
    A sweep that varies the plant's parameters keeps the reference of the nominal plant: the
    operator designs the reference with the model they have, not with the true plant.
``led`` (v1, past the paper: light as a second actuator)
    A reactor lit by its LEDs alone: the ambient light is 0, so the incident light is the LED's
    (``simulate(..., led=LightBounds(...))``; without an LED the culture gets no light and washes out);
    y_ref = 0.175 kg m^-3 (the daylight case's), X(0) = 0.17 kg m^-3; 50 h.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks
from .control.base import Bounds
from .models import Q0_MAX, TakacheModel
from .reference import attainable_reference, check_bounds, check_plant
from .sampling import MAX_SAMPLES, check_Ts
from .setpoint import optimal_setpoint

Array = NDArray[np.float64]


def _seq(name: str, v: object) -> object:
    """``v`` unless it is a string or a mapping (which numpy would read as one value or an object)."""
    if isinstance(v, str | bytes | dict) or not hasattr(v, "__len__"):
        raise TypeError(f"{name} must be a sequence of numbers, got {checks.show(v)}")
    return v


@dataclass(frozen=True)
class StepProfile:
    """Piecewise-constant, right-continuous signal: ``values[i]`` from ``times[i-1]`` on.

    Attributes
    ----------
    values : tuple of float
        Levels, one more than ``times``.
    times : tuple of float
        Switching instants [h], increasing.
    """

    values: tuple[float, ...]
    times: tuple[float, ...] = ()
    piecewise_constant: ClassVar[bool] = True  # constant on every sample interval (pbrlab.sampling)

    def __post_init__(self) -> None:
        values = checks.reals("StepProfile values", _seq("StepProfile values", self.values), max_size=MAX_SAMPLES)
        times = checks.reals("StepProfile times", _seq("StepProfile times", self.times), "h", max_size=MAX_SAMPLES)
        if values.ndim != 1 or times.ndim != 1 or values.size != times.size + 1:
            raise ValueError(f"StepProfile needs one more value than switching times, got {values.size} values "
                             f"and {times.size} times")
        if np.any(np.diff(times) <= 0):
            raise ValueError("StepProfile times must increase")
        object.__setattr__(self, "values", tuple(float(v) for v in values))
        object.__setattr__(self, "times", tuple(float(v) for v in times))

    def __call__(self, t: ArrayLike) -> Array:
        idx = np.searchsorted(np.asarray(self.times), np.asarray(t, dtype=float), side="right")
        return np.asarray(self.values, dtype=float)[idx]

    def derivative(self, t: ArrayLike) -> Array:
        """Zero between steps (steps carry no derivative to feed forward)."""
        return np.zeros_like(np.asarray(t, dtype=float))


@dataclass(frozen=True)
class TabulatedProfile:
    """Piecewise-linear signal through (knots[i], values[i]), held constant outside the knots.

    A smooth reference has no steps, so it makes one phase for the metrics
    (``times`` is empty); its derivative is the slope of the segment [knots[i],
    knots[i+1]) (right-continuous, like the values of :class:`StepProfile`), 0 outside.

    Attributes
    ----------
    knots : tuple of float
        Increasing instants [h], at least two.
    values : tuple of float
        Values at the knots (e.g. kg m^-3), finite.
    """

    knots: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        knots = checks.reals("TabulatedProfile knots", _seq("TabulatedProfile knots", self.knots), "h",
                             max_size=MAX_SAMPLES + 1)
        values = checks.reals("TabulatedProfile values", _seq("TabulatedProfile values", self.values),
                              max_size=MAX_SAMPLES + 1)
        if knots.ndim != 1 or values.shape != knots.shape or knots.size < 2:
            raise ValueError(f"TabulatedProfile needs as many values as knots, and at least two, got "
                             f"{values.size} values and {knots.size} knots")
        if np.any(np.diff(knots) <= 0):
            raise ValueError("TabulatedProfile knots must increase")
        object.__setattr__(self, "knots", tuple(float(v) for v in knots))
        object.__setattr__(self, "values", tuple(float(v) for v in values))

    @property
    def times(self) -> tuple[float, ...]:
        """Step instants: none (the signal is continuous)."""
        return ()

    def __call__(self, t: ArrayLike) -> Array:
        return np.interp(np.asarray(t, dtype=float), self.knots, self.values)

    def derivative(self, t: ArrayLike) -> Array:
        """Slope [unit h^-1] of the segment that starts at or before t; 0 outside the knots."""
        k, v = np.asarray(self.knots), np.asarray(self.values)
        slope = np.append(np.diff(v) / np.diff(k), 0.0)
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(k, t, side="right") - 1
        return np.where(idx < 0, 0.0, slope[np.clip(idx, 0, slope.size - 1)])


@dataclass(frozen=True)
class DaylightProfile:
    """Day/night light: night level, half-sine day between sunrise and sunset.

    q0(t) = q_night + (q_peak - q_night) sin(pi (h - sunrise)/(sunset - sunrise))
    for the hour of the day h = t mod period within [sunrise, sunset]; q_night otherwise.

    Attributes
    ----------
    q_night : float
        Night level [µmol m^-2 s^-1] (paper: 100).
    q_peak : float
        Noon level [µmol m^-2 s^-1] (our choice: 1000).
    sunrise, sunset : float
        Hours of the day [h] (6 and 18).
    period : float
        Length of a day [h] (24).
    """

    q_night: float = 100.0
    q_peak: float = 1000.0
    sunrise: float = 6.0
    sunset: float = 18.0
    period: float = 24.0

    def __post_init__(self) -> None:
        for name, unit in (("q_night", "µmol m^-2 s^-1"), ("q_peak", "µmol m^-2 s^-1"), ("sunrise", "h"),
                           ("sunset", "h"), ("period", "h")):
            object.__setattr__(self, name, checks.nonnegative(name, getattr(self, name), unit))
        if not self.q_night <= self.q_peak <= Q0_MAX:
            raise ValueError(f"need 0 <= q_night <= q_peak <= {Q0_MAX:g} µmol m^-2 s^-1, got {self.q_night!r}, "
                             f"{self.q_peak!r}")
        if not (0 <= self.sunrise < self.sunset <= self.period):
            raise ValueError(f"need 0 <= sunrise < sunset <= period (h), got {self.sunrise!r}, {self.sunset!r}, "
                             f"{self.period!r}")

    def __call__(self, t: ArrayLike) -> Array:
        h = np.mod(np.asarray(t, dtype=float), self.period)
        phase = (h - self.sunrise) / (self.sunset - self.sunrise)
        day = np.where((phase > 0.0) & (phase < 1.0), np.sin(np.pi * phase), 0.0)
        return self.q_night + (self.q_peak - self.q_night) * day


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment: what the plant sees and what the controller must track.

    Attributes
    ----------
    name : str
    version : int
        Bumped whenever the scenario's numbers change.
    light : callable
        q0(t) [µmol m^-2 s^-1], t [h], vectorized.
    reference : StepProfile or TabulatedProfile
        y_ref(t) [kg m^-3] with its ``derivative``; its switching times (``times``)
        split the run into phases for the metrics.
    X0 : float
        Initial biomass [kg m^-3].
    duration : float
        Horizon [h].
    description : str
    """

    name: str
    version: int
    light: Callable[[ArrayLike], Array]
    reference: StepProfile | TabulatedProfile
    X0: float = 0.17
    duration: float = 50.0
    description: str = ""

    def breakpoints(self) -> list[float]:
        """Instants [h] in (0, duration) where the light or the reference steps."""
        times = set(self.reference.times) | set(getattr(self.light, "times", ()))
        return sorted(t for t in times if 0.0 < t < self.duration)

    def phases(self) -> list[tuple[float, float]]:
        """Constant-reference phases [(start, end)] in h, covering [0, duration]."""
        edges = [0.0] + [t for t in self.reference.times if 0.0 < t < self.duration] + [self.duration]
        return list(zip(edges[:-1], edges[1:]))


def light_step(reference: tuple[float, float] = (0.38, 0.17)) -> Scenario:
    """Case 1: q0 600 -> 100 µmol m^-2 s^-1 at 30 h, y_ref switching with it.

    Parameters
    ----------
    reference : tuple of float
        y_ref before and after the step [kg m^-3], each finite and > 0.
    """
    ref = checks.reals("reference", _seq("reference", reference), "kg m^-3", low=0.0, low_open=True, shape=(2,))
    return Scenario("light-step", 1, StepProfile((600.0, 100.0), (30.0,)),
                    StepProfile(tuple(float(r) for r in ref), (30.0,)),
                    description="light step 600 -> 100 at 30 h; y_ref 0.38 -> 0.17 (paper's text)")


def light_step_model() -> Scenario:
    """Case 1 with y_ref from the plant's own setpoint map X*(600), X*(100)."""
    X = optimal_setpoint(TakacheModel(), [600.0, 100.0]).X
    sc = light_step((float(X[0]), float(X[1])))
    return Scenario("light-step-model", 1, sc.light, sc.reference,
                    description=f"light step 600 -> 100 at 30 h; y_ref = plant X* = {X[0]:.4f} -> "
                                f"{X[1]:.4f}")


def daylight(profile: DaylightProfile | None = None) -> Scenario:
    """Case 2: constant y_ref = 0.175 kg m^-3 under a day/night cycle.

    Parameters
    ----------
    profile : DaylightProfile, optional
        The light (default :class:`DaylightProfile`'s: night 100, noon 1000 µmol m^-2 s^-1).
    """
    if profile is not None:
        checks.instance("profile", profile, DaylightProfile, "a DaylightProfile")
    return Scenario("daylight", 1, profile or DaylightProfile(), StepProfile((0.175,)),
                    description="day/night cycle (night 100, noon 1000, sun 6-18 h); y_ref 0.175")


def led() -> Scenario:
    """A reactor lit by its LEDs alone: ambient light 0 µmol m^-2 s^-1, y_ref 0.175 kg m^-3, 50 h."""
    return Scenario("led", 1, StepProfile((0.0,)), StepProfile((0.175,)),
                    description="LED-lit reactor: ambient light 0 (the LED's light is all); y_ref 0.175")


@functools.lru_cache(maxsize=16)
def _followed(Ts: float, bounds: Bounds, plant: TakacheModel) -> Scenario:
    base = daylight()
    ref = attainable_reference(base, plant=plant, Ts=Ts, bounds=bounds)
    profile = TabulatedProfile(tuple(float(v) for v in ref.t), tuple(float(v) for v in ref.X))
    return Scenario("daylight-followed", 1, base.light, profile, base.X0, base.duration,
                    description=f"day/night cycle; y_ref follows X*(q0(t)) as fast as {bounds.D_min:g} <= D <= "
                                f"{bounds.D_max:g} allows (Ts = {Ts:g} h)")


def daylight_followed(Ts: float | None = None, bounds: Bounds | None = None,
                      plant: TakacheModel | None = None) -> Scenario:
    """Case 2 with y_ref following the optimal setpoint X*(q0(t)) as closely as the culture can.

    Parameters
    ----------
    Ts : float, optional
        Sampling period [h] the reference is built for (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min`` <= D <= ``loop.D_max``).
    plant : TakacheModel, optional
        The (nominal) plant whose X* and dynamics the reference follows (default Table 1).

    Returns
    -------
    Scenario
        See :func:`pbrlab.reference.attainable_reference`; built once per process and settings.
    """
    return _followed(check_Ts(Ts), check_bounds(bounds), cast(TakacheModel, check_plant(plant)[0]))


def _fixed(make: Callable[[], Scenario]) -> Callable[..., Scenario]:
    def build(Ts: float | None = None, bounds: Bounds | None = None, plant: TakacheModel | None = None) -> Scenario:
        return make()
    return build


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "light-step": _fixed(light_step),
    "light-step-model": _fixed(light_step_model),
    "daylight": _fixed(daylight),
    "daylight-followed": daylight_followed,
    "led": _fixed(led),
}
"""Named scenarios; each builder takes the run settings Ts [h], bounds and plant (most ignore them)."""


def get_scenario(name: str, *, Ts: float | None = None, bounds: Bounds | None = None,
                 plant: TakacheModel | None = None) -> Scenario:
    """The named scenario, built for the run settings it depends on.

    Parameters
    ----------
    name : str
        One of :data:`SCENARIOS`.
    Ts : float, optional
        Sampling period [h] (``daylight-followed`` builds its reference for it; default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (idem).
    plant : TakacheModel, optional
        Nominal plant (idem).

    Returns
    -------
    Scenario

    Examples
    --------
    >>> get_scenario("light-step").phases()
    [(0.0, 30.0), (30.0, 50.0)]
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a scenario's name, one of {', '.join(SCENARIOS)}, got {checks.show(name)}")
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {checks.show(name)}; choose from {', '.join(SCENARIOS)}")
    Ts, bounds, plant = check_Ts(Ts), check_bounds(bounds), cast(TakacheModel, check_plant(plant)[0])
    return SCENARIOS[name](Ts=Ts, bounds=bounds, plant=plant)
