"""The back-light rule as a controller: hold the light at the back of the culture G(L) by the dilution rate.

A photodiode behind the reactor reads G(L) [µmol m^-2 s^-1] (``Sample.light_back``,
:mod:`pbrlab.sensors`); the light q0 is fixed (not an actuator here). The controller holds G(L) at a
target G_t by D, with no kinetic model in its law: at G_t = the compensation irradiance G_c the culture
is at gamma = 1 (no dark zone, no light wasted; :mod:`pbrlab.models.backlight`), whose productivity
is within 0.3 % of the setpoint map's (:func:`pbrlab.light_value.backlight_setpoint`).

The law
-------
The light falls off exponentially through the culture, G(L) ~ q0 exp(-kappa X L), so the *optical
depth* y = ln(q0 / G(L)) is close to kappa L X, and the mass balance dX/dt = (growth) - D X gives

    dy/dt = kappa L (growth) - D y:

the integrating process of :mod:`pbrlab.control.pi` with y in place of X. The controller is that PI
(:func:`~pbrlab.control.pi.pi_step`, SIMC with conditional integration) on y, with the reference
y_t = ln(q0 / G_t):

    e = y - y_t = ln G_t - ln G_meas,    D = Kc e + I,    Kc = 1 / (y_t (tau_c + Ts/2)),
    I += Kc Ts / (4 (tau_c + Ts/2)) e

(e > 0: too little light at the back, a culture too dense, more dilution). The error reads the
photodiode only (q0 cancels); q0 enters the gain schedule Kc alone. On Table 1 the loop gain
X |d ln G(L)/dX| at gamma = 1 is 2.53, 4.13 and 4.57 at q0 = 100, 600 and 1000, and y_t is 2.54, 4.15
and 4.60: the schedule is the SIMC rule of the true process within 1 %. The anti-windup is the PI's: the
integral stops on a sample where the unsaturated D lies beyond a pump bound and the error pushes it
further, and is kept within the bounds.

The target
----------
``G_target`` is a number the operator gives [µmol m^-2 s^-1]. Its default (None) is the compensation
irradiance of Table 1's kinetics (:func:`pbrlab.models.backlight.compensation_irradiance`) at the q0 of the
first sample after :meth:`BacklightController.reset` with a finite q0 > 0 (D is held until then), computed
once and held for the run. Why once: G_c is a
property of the strain's kinetics, which the operator takes from the literature (Table 1); it depends on
q0 only through the acclimated absorption Ea(q0) (7.9 to 10.0 µmol m^-2 s^-1 over 100..1000), and
recomputing it at each sample would put the kinetic model into the law. The law itself reads G(L) and q0
only.

The default is computed *in the compiled step* (:func:`backlight_target`), from Table 1's packed plant
carried in the law's parameters, by :func:`pbrlab.models.backlight.compensation` (the one closed form of G_c,
which :func:`~pbrlab.models.backlight.compensation_irradiance` also calls): the first light is known only
when the run starts (a batch run or a sweep row has no controller object to ask, and a scenario's light may
start at night), so it cannot be packed as a number beforehand. The Python controller steps that same
compiled function on its own state, so both give the same bits.

The compiled kind
-----------------
:data:`LAW` (``backlight``, tuning ``tau_c``) declares the sensor ``light_back``: the engine computes the
photodiode's reading with simulate's noise stream and passes it in ``z[Z_LIGHT_BACK]``
(:mod:`pbrlab.control.law`), so ``simulate``, ``simulate_batch``, sweeps and ``pbrlab simulate --controller
backlight`` run it compiled. The operator's ``G_target`` travels from the controller object only (a batch run
takes the default). It regulates G(L), not X: the X-tracking figures (and ``pbrlab tune``) do not apply.

Bad and absent samples
----------------------
* No photodiode (``Sample.light_back`` is None, a controller stepped from Python without the sensor; the
  registered kind ``backlight`` reads its own in the compiled loop): every sample is a bad reading (D held,
  D_init before any good one), and a ``RuntimeWarning`` says so once per run (the protocol: a controller
  returns a D whatever the sample holds).
* A reading that is nan, inf or <= 0, or a q0 that is not finite or lies at or below G_t (no culture can
  transmit that much: the target cannot be held): the last D is held and the integral frozen (before any
  good sample, D_init).
* ``Sample.u_prev`` is not read: the integral is kept within the pump bounds instead.

Units: D [h^-1], G(L), G_t and q0 [µmol m^-2 s^-1], tau_c and Ts [h].
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import checks, config
from .. import jit as nb
from ..models import TakacheModel
from ..models.backlight import compensation
from ..models.kernels import NPACK, pack
from .base import JIT, Bounds, Sample
from .law import Z_LIGHT_BACK, Law, Packed, Tuning, one_run
from .pi import INTEGRAL, LAST, pi_gain, pi_step

TAU_C = 1.0
"""Default closed-loop time constant [h] (that of the PI's default, ``pi.tau_c``: a choice)."""
NO_SENSOR = ("BacklightController needs the back-light photodiode, but Sample.light_back is None (no such "
             "sensor); run it with simulate(..., sensors=('light_back',))")
"""The warning of a run stepped without the back-light sensor (D held)."""


TARGET = 2
"""Entry of the target G_t [µmol m^-2 s^-1] in the float state [integral, last D, target] (nan: not known yet)."""
FP_TARGET, FP_TAU, FP_PLANT = 0, 1, 2
"""Entries of the packed parameters: G_target [µmol m^-2 s^-1] (nan: the default), tau_c [h], then Table 1's
packed plant (:func:`pbrlab.models.kernels.pack`, :data:`~pbrlab.models.kernels.NPACK` entries), whose kinetics
give the default target (:func:`pbrlab.models.backlight.compensation`)."""
N_FP = FP_PLANT + NPACK
"""Packed float parameters of a run [count]."""
N_FS = 3
"""Float state of a run [count]."""


def table1() -> np.ndarray:
    """Table 1's packed plant, the kinetics the default target is taken from (shape (NPACK,))."""
    return pack(TakacheModel().params)


@nb.njit(**JIT)
def backlight_target(st, fp, q0):
    """The target G_t in use [µmol m^-2 s^-1]: st[TARGET], or, while it is nan (the default) and q0 is finite and
    > 0, the compensation irradiance of the packed plant fp[FP_PLANT:] at q0, stored there once; nan before."""
    if math.isnan(st[TARGET]) and math.isfinite(q0) and q0 > 0.0:
        st[TARGET] = compensation(q0, fp[FP_PLANT:])
    return st[TARGET]


@nb.njit(**JIT)
def backlight_step(st, fp, q0, G, Ts, D_min, D_max):
    """One sample of the back-light rule by D: D [h^-1], the state st = [integral, last D, target] updated.

    q0 the incident light and G the photodiode's G(L) [µmol m^-2 s^-1]; fp = [G_target (nan: default), tau_c [h],
    Table 1 packed]; Ts [h]; D_min, D_max [h^-1]. A bad G or q0 (not finite, <= 0), or no target yet, holds the
    last D and freezes the integral; q0 <= G_t too (:func:`~pbrlab.control.pi.pi_step` refuses y_t <= 0).
    """
    target = backlight_target(st, fp, q0)
    if math.isnan(target) or not (math.isfinite(G) and G > 0.0 and math.isfinite(q0) and q0 > 0.0):
        return st[LAST]
    # the PI on the optical depth y = ln(q0/G)
    return pi_step(st, math.log(q0 / G), math.log(q0 / target), fp[FP_TAU], Ts, D_min, D_max)


@nb.njit(**JIT)
def backlight_reset(st, fp, D_init):
    """Start-up: the integral and the last D at D_init [h^-1] (within the bounds), the target fp's (nan: default)."""
    st[INTEGRAL] = D_init
    st[LAST] = D_init
    st[TARGET] = fp[FP_TARGET]


def default_target(q0: float) -> float:
    """The default target: the compensation irradiance of Table 1 at q0 [µmol m^-2 s^-1].

    Parameters
    ----------
    q0 : float
        Incident light [µmol m^-2 s^-1], > 0 and finite.

    Examples
    --------
    >>> round(default_target(600.0), 3)  # µmol m^-2 s^-1
    9.448
    """
    from ..models.backlight import compensation_irradiance  # the one use of the model: a number, once

    q0 = checks.positive("q0", q0, "µmol m^-2 s^-1")
    return float(compensation_irradiance(q0))


class BacklightController:
    """Hold the back light G(L) at G_t by D: the PI of :mod:`pbrlab.control.pi` on ln(q0 / G(L)) (module docstring).

    Parameters
    ----------
    G_target : float, optional
        Target back light G_t [µmol m^-2 s^-1], > 0. Default: the compensation irradiance of Table 1 at
        the first sample's q0 (:func:`default_target`), computed once per run.
    tau_c : float, optional
        Closed-loop time constant [h], > 0 (default ``config`` ``backlight.tau_c``, :data:`TAU_C` = 1 h).
    Ts : float, optional
        Sampling period [h], > 0 (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5).
    D_init : float, optional
        Initial integral and D held before the first good sample [h^-1] (default D_min; clipped to the bounds).

    Attributes
    ----------
    target : float
        The G_t in use [µmol m^-2 s^-1]; nan before the first step when it is the default.

    Raises
    ------
    TypeError, ValueError
        On a tuning that is not a number (bools included) or out of its range, bounds not a Bounds.

    Examples
    --------
    >>> from pbrlab.control import Sample
    >>> c = BacklightController(G_target=9.448)
    >>> c.step(Sample(t=0.0, y=0.17, y_ref=0.0, q0=600.0, light_back=30.0))  # too much light: no dilution
    0.0
    >>> c.step(Sample(t=0.1, y=0.17, y_ref=0.0, q0=600.0, light_back=float("nan")))  # a bad reading: D held
    0.0
    """

    diagnostics = ("target",)

    def __init__(self, G_target: float | None = None, tau_c: float | None = None, Ts: float | None = None,
                 bounds: Bounds | None = None, D_init: float | None = None) -> None:
        self.G_target = None if G_target is None else checks.positive("G_target", G_target, "µmol m^-2 s^-1")
        self.tau_c = checks.positive("tau_c", config.get("backlight.tau_c", tau_c), "h")
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        self.bounds = Bounds() if bounds is None else checks.instance("bounds", bounds, Bounds,
                                                                        "a pbrlab.control.Bounds")
        self.D_init = self.bounds.D_min if D_init is None else checks.real("D_init", D_init, "h^-1")
        self._st = np.zeros(N_FS)
        self._fp = np.concatenate([[math.nan if self.G_target is None else self.G_target, self.tau_c], table1()])
        self.reset()

    @property
    def target(self) -> float:
        """The G_t in use [µmol m^-2 s^-1]; nan before the first step when it is the default."""
        return float(self._st[TARGET])

    @property
    def integral(self) -> float:
        """The integral term [h^-1]."""
        return float(self._st[INTEGRAL])

    def gain(self, q0: float) -> float:
        """Kc [h^-1 per unit of ln G] at the light q0 [µmol m^-2 s^-1] (nan before the target is known).

        Parameters
        ----------
        q0 : float
            Incident light [µmol m^-2 s^-1], > 0 and, once the target is known, > the target.

        Raises
        ------
        TypeError
            On a q0 that is not a real number (bools included).
        ValueError
            On a q0 <= 0 or not finite, or <= the target (the law holds D there: no gain).
        """
        q0 = checks.positive("q0", q0, "µmol m^-2 s^-1")
        if math.isnan(self.target):
            return math.nan
        if not q0 > self.target:
            raise ValueError(f"q0 must be above the target G_target = {self.target:g} µmol m^-2 s^-1 (the law holds "
                             f"D at q0 <= G_target), got {checks.show(q0)}")
        return float(pi_gain(math.log(q0 / self.target), self.tau_c, self.Ts))

    def reset(self) -> None:
        """Forget the run: the integral and the last D at D_init, the default target not yet computed."""
        backlight_reset(self._st, self._fp, self.bounds.clip(self.D_init, self.bounds.D_min))
        self._warned = False

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one sample (its ``light_back`` and ``q0`` are read; module docstring for bad ones).

        Parameters
        ----------
        sample : Sample
            The measurement: ``light_back`` G(L) and ``q0`` [µmol m^-2 s^-1].

        Raises
        ------
        RuntimeWarning
            On the first sample of a run without the sensor (``light_back`` None; D is held). With the default
            target, samples before the first finite q0 > 0 hold D (the target is taken from that first good light).
        TypeError
            On a ``light_back`` that is not a number (a bool, a string); nan is a bad reading (D held).
        """
        if sample.light_back is None:  # no such sensor: a bad reading at every sample (D held), said once a run
            if not self._warned:
                warnings.warn(NO_SENSOR, RuntimeWarning, stacklevel=2)
                self._warned = True
            G = math.nan
        else:
            G = checks.reading("light_back", sample.light_back)
        b = self.bounds
        return float(backlight_step(self._st, self._fp, float(sample.q0), G, self.Ts, b.D_min, b.D_max))


# -- the law ---------------------------------------------------------------------------------------------
@nb.njit(**JIT)
def backlight_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max, z):
    """:func:`backlight_step` in the extended law signature (:mod:`pbrlab.control.law`): G(L) from
    ``z[Z_LIGHT_BACK]``; the LED is not moved (nan)."""
    return backlight_step(fs, fp, q0, z[Z_LIGHT_BACK], Ts, D_min, D_max), math.nan


@nb.njit(**JIT)
def backlight_law_reset(fs, ist, fp, ip, D_init):
    """Start-up state (:func:`backlight_reset`)."""
    backlight_reset(fs, fp, D_init)


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not BacklightController:
        return None
    return one_run(c._fp, np.zeros(0, np.int64), N_FS, 0, c.D_init)


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    N = D_init.size
    fp = np.empty((N, N_FP))
    fp[:, FP_TARGET] = math.nan
    fp[:, FP_TAU] = np.asarray(columns["tau_c"], float)
    fp[:, FP_PLANT:] = table1()
    return Packed(fp, np.zeros((N, 0), np.int64), np.full(N, N_FS, np.int64), np.zeros(N, np.int64), D_init)


LAW = Law(
    name="backlight", description="the back-light rule by D: the PI on ln(q0/G(L)) holding G(L) at G_c of Table 1 "
                                  "(light fixed; the photodiode behind the reactor)",
    params=(Tuning("tau_c", TAU_C, "h", "positive", "--tau-c", "closed-loop time constant of the PI (SIMC)"),),
    cls=BacklightController, step=backlight_law_step, reset=backlight_law_reset, n_fp=N_FP, n_ip=0,
    pack_controller=_pack_controller, pack_columns=_pack_columns, diagnostic=("target", TARGET),
    settings=lambda c: {"tau_c": c.tau_c, "G_target": c.G_target}, sensors=("light_back",), regulates="light_back")
"""The back-light rule by D as a controller kind."""


__all__ = ["FP_PLANT", "FP_TARGET", "FP_TAU", "LAW", "NO_SENSOR", "N_FP", "N_FS", "TARGET", "TAU_C",
           "BacklightController", "backlight_law_reset", "backlight_law_step", "backlight_reset", "backlight_step",
           "backlight_target", "default_target", "table1"]
