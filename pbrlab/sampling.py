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
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks, config

H_MAX = config.get("sampling.h_max")
"""Largest RK4 substep [h] when ``n_sub`` is not given and the light varies in time (``config`` ``sampling.h_max``)."""
H_MAX_STEP = config.get("sampling.h_max_step")
"""Largest RK4 substep [h] when ``n_sub`` is not given and the light is piecewise constant
(``config`` ``sampling.h_max_step``)."""
MAX_SAMPLES = 1_000_000
"""Most sampling instants one run may have (horizon / Ts)."""
MAX_N_SUB = 10_000
"""Most RK4 substeps per sample interval (a count)."""
MAX_STAGES = 10_000_000
"""Most RK4 substeps of one run, intervals times substeps (a count): its stage lights fill 2 x 8 bytes each."""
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
        return cast(NDArray[np.float64], self.Ts * np.arange(self.n + 1))

    @property
    def h(self) -> float:
        """RK4 substep [h]."""
        return self.Ts / self.n_sub


def check_Ts(Ts: Any = None) -> float:
    """Ts [h] as a float (None: the default ``config`` ``loop.Ts``); TypeError unless a real number, ValueError
    unless finite and > 0.

    A bool or a string is refused (:func:`pbrlab.checks.positive`): ``Ts="0.1"`` is not read as 0.1.

    Parameters
    ----------
    Ts : float, optional
        Sampling period [h].
    """
    return checks.positive("Ts", config.get("loop.Ts", Ts), "h")


def check_n_sub(n_sub: Any) -> int:
    """``n_sub`` as an int; TypeError unless an integer, ValueError unless 1 <= n_sub <= :data:`MAX_N_SUB`.

    Parameters
    ----------
    n_sub : int
        RK4 substeps per sample interval (a count).
    """
    return checks.integer("n_sub", n_sub, low=1, high=MAX_N_SUB)


def check_case(case: Any) -> Any:
    """``case`` itself; TypeError unless it has what a case needs, ValueError on a bad horizon or X0.

    Parameters
    ----------
    case : Scenario
        See the module docstring: ``duration`` [h] finite and > 0, ``X0`` [kg m^-3] finite and > 0,
        ``light`` callable, ``breakpoints()``.
    """
    for attr in ("duration", "X0", "light", "breakpoints"):
        if not hasattr(case, attr):
            raise TypeError(f"case must be a scenario (duration, X0, light, breakpoints), got {checks.show(case)}: "
                            f"it has no {attr}")
    if not callable(case.light) or not callable(case.breakpoints):
        raise TypeError(f"case.light and case.breakpoints must be callable, got {checks.show(case.light)}")
    checks.positive("duration", case.duration, "h")
    checks.positive("X0", case.X0, "kg m^-3")
    return case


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
    Ts = check_Ts(Ts)
    h_max = H_MAX_STEP if getattr(light, "piecewise_constant", False) else H_MAX
    return max(1, math.ceil(Ts / h_max - 1e-9))


def sampling_grid(case: Any, Ts: float | None = None, n_sub: int | None = None) -> Grid:
    """The grid of ``case`` at period ``Ts`` [h]; ValueError on a grid that does not fit.

    Parameters
    ----------
    case : Scenario
        See the module docstring.
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``); the horizon and every step must be whole
        multiples of it.
    n_sub : int, optional
        RK4 substeps per interval, 1 to :data:`MAX_N_SUB`; default ceil(Ts / H_MAX_STEP) under
        piecewise-constant light, ceil(Ts / H_MAX) otherwise. At most :data:`MAX_STAGES` substeps in all.

    Returns
    -------
    Grid
    """
    Ts = check_Ts(Ts)
    if n_sub is not None:
        n_sub = check_n_sub(n_sub)
    check_case(case)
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
    if n * n_sub > MAX_STAGES:
        raise ValueError(f"n_sub must keep the run within {MAX_STAGES} RK4 substeps, got n_sub = {n_sub} on "
                         f"{n} intervals = {n * n_sub} (lower n_sub or raise Ts)")
    return Grid(Ts, n, int(n_sub))


def stage_light(light: Any, t0: ArrayLike, Ts: float, n_sub: int) -> NDArray[np.float64]:
    """Light [µmol m^-2 s^-1] at the 2 n_sub + 1 half-substep times of the intervals starting at t0 [h].

    The end points are taken just inside the open interval (t0, t0 + Ts) (:data:`EDGE`), so a
    light step at a sampling instant acts on the interval after it. Shape
    ``shape(t0) + (2 n_sub + 1,)``.

    Parameters
    ----------
    light : callable
        q0(t) [µmol m^-2 s^-1] of t [h], vectorized.
    t0 : array_like
        Starts of the intervals [h].
    Ts : float
        Sampling period [h], finite and > 0.
    n_sub : int
        RK4 substeps per interval (a count, 1 to :data:`MAX_N_SUB`).
    """
    if not callable(light):
        raise TypeError(f"light must be a function q0(t) [µmol m^-2 s^-1] of t [h], got {checks.show(light)}")
    Ts, n_sub = check_Ts(Ts), check_n_sub(n_sub)
    t0 = checks.numeric("t0", t0, max_size=MAX_STAGES)
    frac = np.linspace(0.0, 1.0, 2 * n_sub + 1)
    frac[0], frac[-1] = EDGE, 1.0 - EDGE
    return np.asarray(light(t0[..., None] + Ts * frac), dtype=float)
