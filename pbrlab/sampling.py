"""The sampling grid of a closed loop: sample instants, RK4 substeps and the light they see.

Every front end (:func:`pbrlab.simulate.simulate`, :func:`pbrlab.batch.simulate_batch`,
:func:`pbrlab.reference.attainable_reference`) builds its grid here, so one rule decides
whether a horizon and its steps fit a sampling period, how many RK4 substeps an interval
gets, and at which instants the light is read.

A *case* is anything with ``duration`` [h], ``X0`` [kg m^-3], ``light`` (q0(t)
[µmol m^-2 s^-1], vectorized) and ``breakpoints()`` (step instants [h]), such as a
:class:`pbrlab.scenarios.Scenario`. A light with a true ``piecewise_constant`` attribute
(:class:`pbrlab.scenarios.StepProfile`) is constant on every sample interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

H_MAX = 0.05
"""Largest RK4 substep [h] when ``n_sub`` is not given and the light varies in time."""
H_MAX_STEP = 0.1
"""Largest RK4 substep [h] when ``n_sub`` is not given and the light is piecewise constant."""
MAX_SAMPLES = 1_000_000
"""Most sampling instants one run may have (horizon / Ts)."""
EDGE = 1e-9
"""Fraction of Ts inside the open interval at which its end points read the light."""


@dataclass(frozen=True)
class Grid:
    """The sampling grid of one case at one sampling period.

    Attributes
    ----------
    Ts : float
        Sampling period [h].
    n : int
        Number of sample intervals (samples t_k = k Ts, k = 0..n).
    n_sub : int
        RK4 substeps per interval.
    """

    Ts: float
    n: int
    n_sub: int

    @property
    def t(self) -> NDArray[np.float64]:
        """Sampling instants t_k = k Ts [h], shape (n+1,)."""
        return self.Ts * np.arange(self.n + 1)

    @property
    def h(self) -> float:
        """RK4 substep [h]."""
        return self.Ts / self.n_sub


def check_Ts(Ts: Any) -> float:
    """Return Ts [h] as a float; ValueError unless it is finite and > 0."""
    try:
        v = float(Ts)
    except (TypeError, ValueError):
        raise ValueError(f"Ts must be a number > 0 h, got {Ts!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"Ts must be finite and > 0 h, got {Ts!r}")
    return v


def default_n_sub(light: object, Ts: float) -> int:
    """RK4 sub-steps per sample interval when none is given: steps of at most H_MAX_STEP h under piecewise-constant
    light (``light.piecewise_constant``), else H_MAX h.

    Parameters
    ----------
    light : callable
        The light q0(t) [µmol m^-2 s^-1] of the case.
    Ts : float
        Sampling period [h], > 0.

    Returns
    -------
    int
        Sub-steps per interval [count], >= 1.
    """
    h_max = H_MAX_STEP if getattr(light, "piecewise_constant", False) else H_MAX
    return max(1, math.ceil(Ts / h_max - 1e-9))


def sampling_grid(case: Any, Ts: float, n_sub: int | None = None) -> Grid:
    """The grid of ``case`` at period ``Ts`` [h]; ValueError on a grid that does not fit.

    Parameters
    ----------
    case : Scenario
        See the module docstring.
    Ts : float
        Sampling period [h]; the horizon and every step must be whole multiples of it.
    n_sub : int, optional
        RK4 substeps per interval, >= 1; default ceil(Ts / H_MAX_STEP) under piecewise-constant
        light, ceil(Ts / H_MAX) otherwise.

    Returns
    -------
    Grid
    """
    Ts = check_Ts(Ts)
    steps = case.duration / Ts
    if steps > MAX_SAMPLES:
        raise ValueError(f"horizon / Ts = {steps:.3g} samples; at most {MAX_SAMPLES} (raise Ts)")
    n = round(steps)
    if n < 1 or abs(n * Ts - case.duration) > 1e-9 * case.duration:
        raise ValueError(f"the horizon {case.duration:g} h must be a whole number of Ts = {Ts:g} h")
    for tb in case.breakpoints():
        if abs(tb / Ts - round(tb / Ts)) > 1e-9 * max(1.0, tb / Ts):
            raise ValueError(f"a step of the scenario at t = {tb:g} h is not a sampling instant of Ts = {Ts:g} h")
    if n_sub is None:
        n_sub = default_n_sub(case.light, Ts)
    if isinstance(n_sub, bool) or int(n_sub) != n_sub or n_sub < 1:
        raise ValueError(f"n_sub must be an integer >= 1, got {n_sub!r}")
    if not (math.isfinite(case.X0) and case.X0 > 0):
        raise ValueError(f"X0 must be finite and > 0 kg m^-3, got {case.X0!r}")
    return Grid(Ts, n, int(n_sub))


def stage_light(light: Any, t0: ArrayLike, Ts: float, n_sub: int) -> NDArray[np.float64]:
    """Light [µmol m^-2 s^-1] at the 2 n_sub + 1 half-substep times of the intervals starting at t0 [h].

    The end points are taken just inside the open interval (t0, t0 + Ts) (:data:`EDGE`), so a
    light step at a sampling instant acts on the interval after it. Shape
    ``shape(t0) + (2 n_sub + 1,)``.
    """
    frac = np.linspace(0.0, 1.0, 2 * n_sub + 1)
    frac[0], frac[-1] = EDGE, 1.0 - EDGE
    return np.asarray(light(np.asarray(t0, dtype=float)[..., None] + Ts * frac), dtype=float)
