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

The law is one compiled step, :func:`pi_step`, on the state [integral, last D]: the class
and the batch engine both call it.
"""

from __future__ import annotations

import math

import numpy as np

from .. import checks, config
from .. import jit as nb
from .base import JIT, Bounds, Sample, clip
from .law import Law, Packed, Tuning, one_run

INTEGRAL, LAST = 0, 1


@nb.njit(**JIT)
def pi_gain(y_ref, tau_c, Ts):
    """Kc = 1 / (y_ref (tau_c + Ts/2)) [h^-1 per kg m^-3] (SIMC on the integrating balance; inf at y_ref = 0)."""
    return 1.0 / (y_ref * (tau_c + 0.5 * Ts))


@nb.njit(**JIT)
def pi_step(st, y, y_ref, tau_c, Ts, D_min, D_max):
    """One sample of the PI: return D [h^-1] and update the state st = [integral, last D] in place.

    A non-finite y or y_ref, y_ref <= 0, or an integral update that overflows (y_ref so small that
    the gain is huge) holds the last D and freezes the integral.
    """
    last = st[LAST]
    if not (math.isfinite(y) and math.isfinite(y_ref)) or y_ref <= 0.0:
        return last
    e = y - y_ref
    Kc = pi_gain(y_ref, tau_c, Ts)
    trial = st[INTEGRAL] + Kc * Ts / (4.0 * (tau_c + 0.5 * Ts)) * e
    if not math.isfinite(trial):
        return last
    raw = Kc * e + trial
    if not ((raw > D_max and e > 0) or (raw < D_min and e < 0)):
        st[INTEGRAL] = min(max(trial, D_min), D_max)
    last = clip(Kc * e + st[INTEGRAL], last, D_min, D_max)
    st[LAST] = last
    return last


class PIController:
    """D = Kc(y_ref) e + I, e = y - y_ref, with conditional integration.

    Parameters
    ----------
    tau_c : float
        Desired closed-loop time constant [h], > 0 (default ``config`` ``pi.tau_c``, 1 h).
    Ts : float, optional
        Sampling period [h], > 0 (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Actuator bounds [h^-1] (default 0 <= D <= 0.5).
    D_init : float, optional
        Initial value of the integral term [h^-1] (default D_min).

    Notes
    -----
    A non-finite y holds the previous D and freezes the integral; y_ref <= 0 is
    rejected at the sample as it has no meaning for a turbidostat (the last D is held),
    and so is a y_ref so small that the integral update overflows.

    Examples
    --------
    >>> from pbrlab.control import Sample
    >>> c = PIController()
    >>> round(c.step(Sample(t=0.0, y=0.2, y_ref=0.17)), 4)  # h^-1
    0.1721
    """

    def __init__(self, tau_c: float | None = None, Ts: float | None = None, bounds: Bounds | None = None,
                 D_init: float | None = None) -> None:
        self.tau_c = checks.positive("tau_c", config.get("pi.tau_c", tau_c), "h")
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        if bounds is not None and not isinstance(bounds, Bounds):
            raise TypeError(f"bounds must be a pbrlab.control.Bounds, got {checks.show(bounds)}")
        self.bounds = bounds if bounds is not None else Bounds()
        self.D_init = self.bounds.D_min if D_init is None else checks.real("D_init", D_init, "h^-1")
        self.Ti = 4.0 * (self.tau_c + 0.5 * self.Ts)
        self._st = np.zeros(2)
        self.reset()

    @property
    def integral(self) -> float:
        """The integral term [h^-1]."""
        return float(self._st[INTEGRAL])

    def gain(self, y_ref: float) -> float:
        """Kc [h^-1 per kg m^-3] (SIMC on the integrating balance).

        Parameters
        ----------
        y_ref : float
            Reference [kg m^-3].
        """
        return float(pi_gain(float(y_ref), self.tau_c, self.Ts))

    def reset(self) -> None:
        """Reset the integral to D_init."""
        self._st[INTEGRAL] = self.bounds.clip(self.D_init, self.bounds.D_min)
        self._st[LAST] = self._st[INTEGRAL]

    def track(self, sample: Sample, D: float) -> None:
        """Follow D [h^-1] applied by someone else (manual mode): bumpless transfer back to automatic.

        The integral is set to D - Kc e (within the bounds: the anti-windup keeps it there) and the
        last D to D, so that the next step moves D only by the new error's terms.

        Parameters
        ----------
        sample : Sample
            The sample the controller was just stepped on (y, y_ref [kg m^-3]).
        D : float
            The dilution rate the operator applies [h^-1].
        """
        y, y_ref, b = float(sample.y), float(sample.y_ref), self.bounds
        if not (math.isfinite(y) and math.isfinite(y_ref) and math.isfinite(D)) or y_ref <= 0.0:
            return
        self._st[INTEGRAL] = b.clip(float(D) - self.gain(y_ref) * (y - y_ref), b.D_min)
        self._st[LAST] = b.clip(float(D), b.D_min)

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], ...).
        """
        b = self.bounds
        return pi_step(self._st, float(sample.y), float(sample.y_ref), self.tau_c, self.Ts, b.D_min, b.D_max)


# -- the law ---------------------------------------------------------------------------------------------
@nb.njit(**JIT)
def pi_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max):
    """:func:`pi_step` in the law signature (:mod:`pbrlab.control.law`): fs = [integral, last D], fp = [tau_c]."""
    return pi_step(fs, y, y_ref, fp[0], Ts, D_min, D_max)


@nb.njit(**JIT)
def pi_law_reset(fs, ist, fp, ip, D_init):
    """Start-up state: the integral and the last D at D_init [h^-1]."""
    fs[INTEGRAL] = D_init
    fs[LAST] = D_init


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not PIController:
        return None
    return one_run([c.tau_c], np.zeros(0, np.int64), 2, 0, c.D_init)


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    N = D_init.size
    return Packed(np.asarray(columns["tau_c"], float).reshape(N, 1), np.zeros((N, 0), np.int64),
                  np.full(N, 2, np.int64), np.zeros(N, np.int64), D_init)


def pi_linearization(q0: float, y_ref: float, Ts: float, plant_mu, tau_c: float | None = None):
    """(X = y_ref, num, den, tunings) of C(z) = Kc + (Kc Ts / Ti) z / (z - 1), the integral updated first.

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1] (unused: the PI knows no model).
    y_ref : float
        Reference [kg m^-3], > 0.
    Ts : float
        Sampling period [h].
    plant_mu : callable
        mu(X) of the plant at q0 [h^-1] (unused).
    tau_c : float, optional
        Closed-loop time constant [h].
    """
    c = PIController(tau_c=tau_c, Ts=Ts)
    Kc = c.gain(y_ref)
    b = Kc * Ts / c.Ti
    return y_ref, [Kc + b, -Kc], [1.0, -1.0], {"tau_c": c.tau_c}


LAW = Law(
    name="pi", description="PI tuned by SIMC on the integrating mass balance",
    params=(Tuning("tau_c", 1.0, "h", "positive", "--tau-c", "closed-loop time constant of the PI (SIMC)"),),
    cls=PIController, step=pi_law_step, reset=pi_law_reset, n_fp=1, n_ip=0,
    pack_controller=_pack_controller, pack_columns=_pack_columns,
    settings=lambda c: {"tau_c": c.tau_c}, linearization=pi_linearization)
"""The PI as a controller kind."""
