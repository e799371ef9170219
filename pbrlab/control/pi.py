"""Classic PI with anti-windup: the practitioner's baseline, tuned without either model.

Tuning rule
-----------
The only plant knowledge used is the mass balance every turbidostat operator knows:
dX/dt = (growth) - D X, so the gain from D to dy/dt is -X. Near the setpoint the
growth term changes slowly, and the loop looks like an integrating process
k' e^{-theta s}/s with k' = -y_ref and a delay theta = Ts/2 from the zero-order
hold. The SIMC rule (Skogestad 2003) for that process with closed-loop time
constant tau_c gives

    Kc = 1 / (y_ref (tau_c + theta)),    Ti = 4 (tau_c + theta).

The gain is scheduled on y_ref (known), so a reference step keeps the designed
speed; tau_c = 1 h matches lambda = 1 h^-1 of the model-based law.

Anti-windup
-----------
Conditional integration (clamping): the integral is not updated on a sample where
the unsaturated output lies beyond a bound and the error would push it further.
The integral is kept in units of D, so a change of Kc never bumps the output.
"""

from __future__ import annotations

import math

from .base import Bounds, Sample, check_positive


class PIController:
    """D = Kc(y_ref) e + I, e = y - y_ref, with conditional integration.

    Parameters
    ----------
    tau_c : float
        Desired closed-loop time constant [h], > 0 (default 1).
    Ts : float
        Sampling period [h], > 0.
    bounds : Bounds
        Actuator bounds [h^-1].
    D_init : float
        Initial value of the integral term [h^-1] (default D_min).

    Notes
    -----
    A non-finite y holds the previous D and freezes the integral; y_ref <= 0 is
    rejected at the sample as it has no meaning for a turbidostat (D_min is held),
    and so is a y_ref so small that the integral update overflows.
    """

    def __init__(self, tau_c: float = 1.0, Ts: float = 0.1, bounds: Bounds | None = None,
                 D_init: float | None = None) -> None:
        self.tau_c = check_positive("tau_c", tau_c, "h")
        self.Ts = check_positive("Ts", Ts, "h")
        self.bounds = bounds if bounds is not None else Bounds()
        self.D_init = self.bounds.D_min if D_init is None else float(D_init)
        self.Ti = 4.0 * (self.tau_c + 0.5 * self.Ts)
        self.reset()

    def gain(self, y_ref: float) -> float:
        """Kc [h^-1 per kg m^-3] at reference y_ref [kg m^-3] (SIMC on the integrating balance)."""
        return 1.0 / (y_ref * (self.tau_c + 0.5 * self.Ts))

    def reset(self) -> None:
        """Reset the integral to D_init."""
        self.integral = self.bounds.clip(self.D_init, self.bounds.D_min)
        self._last = self.integral

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample."""
        y, r = sample.y, sample.y_ref
        if not (math.isfinite(y) and math.isfinite(r)) or r <= 0.0:
            return self._last
        e = y - r
        Kc = self.gain(r)
        trial = self.integral + Kc * self.Ts / self.Ti * e
        if not math.isfinite(trial):  # y_ref so small (or e so large) that the gain overflows
            return self._last
        raw = Kc * e + trial
        lo, hi = self.bounds.D_min, self.bounds.D_max
        if not ((raw > hi and e > 0) or (raw < lo and e < 0)):
            self.integral = min(max(trial, lo), hi)
        self._last = self.bounds.clip(Kc * e + self.integral, self._last)
        return self._last
