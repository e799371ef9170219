"""The controller protocol: ``reset()`` and ``step(sample) -> D``; no clock inside.

A controller sees one :class:`Sample` per sampling instant and returns the dilution
rate D [h^-1] to hold until the next one (zero-order hold). Every controller of
pbrlab returns a finite D within its bounds, whatever the sample holds (nan and
inf included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .. import checks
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
    """

    t: float
    y: float
    y_ref: float
    y_ref_dot: float = 0.0
    q0: float = math.nan
    u_prev: float | None = None
    light_back: float | None = None
    oxygen_rate: float | None = None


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


@nb.njit(**JIT)
def clip(u, fallback, lo, hi):
    """u clipped to [lo, hi]; a non-finite u gives ``fallback`` (clipped too). The one saturation of D."""
    if not math.isfinite(u):
        u = fallback
    return min(max(u, lo), hi)
