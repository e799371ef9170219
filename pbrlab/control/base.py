"""The controller protocol: ``reset()`` and ``step(sample) -> D``; no clock inside.

A controller sees one :class:`Sample` per sampling instant and returns the dilution
rate D [h^-1] to hold until the next one (zero-order hold). Every controller of
pbrlab returns a finite D within its bounds, whatever the sample holds (nan and
inf included).

Light as a second actuator: a run with an LED (:class:`LightBounds`) adds the LED's light q_led
[µmol m^-2 s^-1] to the scenario's (ambient) light, held over each sample interval like D. Its
controller may return a :class:`Move` (D and q_led) instead of a plain D (the LED then holds its light);
:func:`clip_light` is the one saturation of the LED (rate limit, then range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

from .. import checks, config
from .. import jit as nb

JIT = dict(cache=True, nogil=True, error_model="numpy")
"""Compile options of the control laws (as pbrlab.models.kernels.JIT; control/ may not import a model)."""


@dataclass(frozen=True)
class Sample:
    """What a controller sees at one sampling instant.

    Attributes
    ----------
    t : float
        Time [h].
    y : float
        Measured biomass concentration [kg m^-3] (may be noisy, nan or inf).
    y_ref : float
        Reference [kg m^-3].
    y_ref_dot : float
        Known time derivative of the reference [kg m^-3 h^-1]; 0 between steps.
    q0 : float
        Measured incident light [µmol m^-2 s^-1]; nan if not measured.
    u_prev : float or None
        Dilution rate actually applied over the previous interval [h^-1], when the
        actuator reports it; None means "what the controller itself returned".
    light_back : float or None
        Measured light transmitted at the back of the culture, G(L) [µmol m^-2 s^-1] (a
        photodiode behind the reactor); None when the reactor has no such sensor, nan when it
        has one and this sample is missing or bad.
    oxygen_rate : float or None
        Measured oxygen production rate of the culture, <J_O2> X [mol m^-3 s^-1] (an off-gas or
        dissolved-oxygen balance); None when not measured, nan when this sample is missing or bad.
    q_led : float or None
        The LED light applied over the last interval [µmol m^-2 s^-1] (at the first sample, the LED's
        ``q_init``); None when the run has no LED. ``q0`` is then the incident light the sensors saw at t_k:
        the ambient light at t_k + this ``q_led`` (the LED's light before the controller's move; the
        trajectory's ``q0[k]`` adds the LED's light applied from t_k on instead, :class:`pbrlab.Trajectory`).
    """

    t: float
    y: float
    y_ref: float
    y_ref_dot: float = 0.0
    q0: float = math.nan
    u_prev: float | None = None
    light_back: float | None = None
    oxygen_rate: float | None = None
    q_led: float | None = None


class Move(NamedTuple):
    """What a controller of a run with an LED may return: the dilution rate and the LED light to hold.

    Attributes
    ----------
    D : float
        Dilution rate [h^-1].
    q_led : float
        LED light [µmol m^-2 s^-1] (nan: hold the LED's light); the LED applies it through
        :meth:`LightBounds.clip` (rate limit, then range).
    """

    D: float
    q_led: float


@runtime_checkable
class Controller(Protocol):
    """A sampled-data controller of the dilution rate."""

    def reset(self) -> None:
        """Forget all history (as at t = 0)."""

    def step(self, sample: Sample) -> float:
        """Return D [h^-1], within the controller's bounds, to apply until the next sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], ...).
        """


@dataclass(frozen=True)
class Bounds:
    """Actuator bounds on the dilution rate, D_min <= D <= D_max (paper: 0 and 0.5).

    Parameters
    ----------
    D_min : float
        Lower bound [h^-1], >= 0.
    D_max : float
        Upper bound [h^-1], > D_min.
    """

    D_min: float = 0.0
    D_max: float = 0.5

    def __post_init__(self) -> None:
        for name in ("D_min", "D_max"):
            object.__setattr__(self, name, checks.nonnegative(name, getattr(self, name), "h^-1"))
        if not self.D_min < self.D_max:
            raise ValueError(f"D bounds reversed: need D_min < D_max, got D_min={self.D_min!r}, "
                             f"D_max={self.D_max!r} h^-1")

    def clip(self, u: float, fallback: float) -> float:
        """u clipped to the bounds; a non-finite u gives ``fallback`` (clipped too).

        Parameters
        ----------
        u : float
            Dilution rate asked for [h^-1].
        fallback : float
            Dilution rate [h^-1] used when u is not finite.
        """
        return clip(float(u), float(fallback), self.D_min, self.D_max)


@dataclass(frozen=True)
class LightBounds:
    """The LED actuator: its range, its rate limit and its light before the first sample.

    The incident light of a run with an LED is q0(t) = q_amb(t) + q_led(t): the scenario's light is the
    ambient one, and the LED adds q_led, held over each sample interval (zero-order hold, like D).

    Parameters
    ----------
    q_min, q_max : float, optional
        The LED's range [µmol m^-2 s^-1], 0 <= q_min < q_max <= :data:`pbrlab.checks.Q0_MAX` (the largest light
        the models accept; default ``config`` ``light.q0_min``, 100, and ``light.q0_max``, 1000).
    rate : float, optional
        Rate limit [µmol m^-2 s^-1 h^-1], > 0: the LED moves at most ``rate * Ts`` per sample (default ``config``
        ``light.q0_rate``, 500).
    q_init : float, optional
        LED light before the first sample [µmol m^-2 s^-1], q_min <= q_init <= q_max (default q_min).
    """

    q_min: float = None  # type: ignore[assignment]  # None: the config's default, set in __post_init__
    q_max: float = None  # type: ignore[assignment]
    rate: float = None  # type: ignore[assignment]
    q_init: float = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        for name, v in zip(self.FIELDS, self.check(self.q_min, self.q_max, self.rate, self.q_init), strict=True):
            object.__setattr__(self, name, v)

    FIELDS = ("q_min", "q_max", "rate", "q_init")
    """The fields, in the order of :meth:`check`'s arguments."""

    @staticmethod
    def check(q_min: float | None, q_max: float | None, rate: float | None, q_init: float | None,
              names: tuple[str, str, str, str] | None = None) -> tuple[float, float, float, float]:
        """The LED's (q_min, q_max, rate, q_init), checked, None filled in: the one place of the LED's rules.

        Parameters
        ----------
        q_min, q_max, rate, q_init : float or None
            As the class's fields [µmol m^-2 s^-1; rate µmol m^-2 s^-1 h^-1]; None takes the default.
        names : tuple of 4 str, optional
            The name of each in an error's message (default :attr:`FIELDS`; a run table or a settings file
            names its columns or keys).

        Returns
        -------
        tuple of 4 float
            (q_min, q_max, rate, q_init), defaults filled in.

        Raises
        ------
        TypeError
            On a value that is not a real number (a bool included).
        ValueError
            On a value that breaks the rules (0 <= q_min < q_max <= Q0_MAX, rate > 0, q_min <= q_init <= q_max,
            all finite).
        """
        n_min, n_max, n_rate, n_init = LightBounds.FIELDS if names is None else names
        unit = "µmol m^-2 s^-1"
        lo = checks.nonnegative(n_min, config.get("light.q0_min", q_min), unit)
        hi = checks.real(n_max, config.get("light.q0_max", q_max), unit, low=lo, low_open=True, high=checks.Q0_MAX)
        step = checks.positive(n_rate, config.get("light.q0_rate", rate), "µmol m^-2 s^-1 h^-1")
        q0 = lo if q_init is None else checks.real(n_init, q_init, unit, low=lo, high=hi)
        return lo, hi, step, q0

    def clip(self, q: float, prev: float, Ts: float) -> float:
        """The LED light applied [µmol m^-2 s^-1] when q is asked for after ``prev`` (:func:`clip_light`).

        Parameters
        ----------
        q : float
            LED light asked for [µmol m^-2 s^-1]; a non-finite q holds ``prev``.
        prev : float
            LED light applied over the last interval [µmol m^-2 s^-1].
        Ts : float
            Sampling period [h], > 0 (the LED moves at most ``rate * Ts``).
        """
        q = checks.reading("q", q)
        prev = checks.real("prev", prev, "µmol m^-2 s^-1")
        step = self.rate * checks.positive("Ts", Ts, "h")
        return float(clip_light(q, prev, self.q_min, self.q_max, step))


@nb.njit(**JIT)
def clip_light(q, prev, lo, hi, step):
    """The LED light applied: a non-finite q holds ``prev``, then q within prev -/+ step (the rate limit),
    then within [lo, hi]; all [µmol m^-2 s^-1]. The one saturation of the LED."""
    if not math.isfinite(q):
        q = prev
    q = min(max(q, prev - step), prev + step)
    return min(max(q, lo), hi)


@nb.njit(**JIT)
def clip(u, fallback, lo, hi):
    """u clipped to [lo, hi]; a non-finite u gives ``fallback`` (clipped too). The one saturation of D."""
    if not math.isfinite(u):
        u = fallback
    return min(max(u, lo), hi)
