"""The back-light rule by the LED: hold the light at the back of the culture G(L) by the LED, D fixed.

The reactor has an LED (:class:`~pbrlab.control.base.LightBounds`): the incident light is
q0 = q_amb + q_led, the scenario's ambient light plus the LED's. The pump holds a fixed dilution rate
``D_fixed`` [h^-1]; the LED is moved so that the photodiode behind the reactor (``Sample.light_back``)
reads the target G_t: by default G_c of Table 1 at q_e, the light where a culture at gamma = 1 grows at
mu = D_fixed (:func:`led_schedule`), so that the loop settles at gamma = 1 at the light it settles at. (The
rule by D takes G_c at the first sample's light; here the first light is the LED's own ``q_init``, no
information, and D_fixed sets the light the culture settles at: G_c(q_e) is known when the controller is made,
from the model that gives the gain schedule, and packed as a number.)

The process, and why the loop is slow
-------------------------------------
With u = ln q0 and w = ln G(L) near a steady state (X_e, q_e) where mu(X_e, q_e) = D_fixed and
G(L) = G_t, the mass balance d ln X/dt = mu(X, q0) - D and the two-flux profile give

    d(dln X)/dt = -a dln X + k1 du,     dw = b du - c dln X,

a = X |dmu/dX| [h^-1] (the culture's own return to its steady state), k1 = dmu/dln q0 at X fixed [h^-1],
b = d ln G(L)/d ln q0 at X fixed (the light passing through: about 1.1-1.6) and c = -d ln G(L)/d ln X (about
the optical depth ln(q0/G), 2.5-4.6). So

    w(s) / u(s) = (b s + a b - c k1) / (s + a) = K (1 - s/z) / (1 + s/a),   K = b - c k1 / a,  z = (c k1 - a b) / b.

On Table 1 at gamma = 1, c k1 > a b: the steady-state gain K is *negative* (-1.26 at q0 = 100, -0.32 at 600:
more LED light grows a culture so much denser that less light reaches the back), while the first response is
positive (+b): an inverse response, a zero in the right half-plane at z (0.034 h^-1 at q0 = 100, 0.010 h^-1 at
600, 0.005 h^-1 at 800). No controller on G(L) alone can beat that zero: the loop must be slower than 1/z,
i.e. days. (A fast loop on the first response's sign holds G(L) = G_t for a while, but its zero dynamics are
that unstable mode: X drifts away until the LED saturates.)

The law
-------
The PI of SIMC (Skogestad 2003) for a first-order process with inverse response, the zero taken as a delay
T0 = 1/z, theta = T0 + Ts/2, on the error e = ln G - ln G_t (> 0: more light at the back than the target, so,
by the steady-state sign, more light):

    ln q0_des = Kc e + I,   Kc = tau_1 / (|K| (tau_c + theta)),   I += Kc Ts / Ti e,
    tau_1 = 1/a,  tau_c = tau_ratio theta,  Ti = min(tau_1, 4 (tau_c + theta)),

and q_led = q0_des - q_amb, with q_amb = q0 - q_led(last) the ambient light under the LED (the ambient's
changes are fed forward: the loop sets the incident light, the LED makes up what the sun does not give). With
tau_ratio = 1 (SIMC's choice tau_c = theta), Kc b = 1/(1 + tau_ratio) = 1/2 < 1: the first response, of the
other sign, cannot run away.

The gain schedule (a, b, c, k1, hence K, z, Kc and Ti) is the model's linearization at its steady state for
D_fixed (:func:`led_schedule`): the light q_e where a culture at gamma = 1 grows at mu = D_fixed, found by
brentq on mu(X_gamma(q), q) = D_fixed over the LED range of ``config`` (``light.q0_min`` .. ``q0_max``; an
end of it when D_fixed lies outside what the range can hold), each derivative by a 4th-order central difference
of Table 1's G(L) and mu. It is computed once, when the controller (or a run of the batch engine) is made, like
the default target: the step itself reads G(L), q0 and the LED's light only.

Anti-windup: the integral is kept within the logarithms of the incident light the LED's range allows this
sample (ambient + q_min .. ambient + q_max, from ``z``'s ``Z_QMIN``, ``Z_QMAX`` in the compiled engine) and is
not updated on a sample where the unsaturated output lies beyond what the LED can reach this sample (its rate
limit, ``Z_QSTEP``) and the error pushes it further. The LED light returned lies in the range; the core applies
the rate limit (:func:`~pbrlab.control.base.clip_light`). The integral starts at the first good sample's
ln q0 (bumpless).

Bad and absent samples: without an LED (``q_led`` None) the controller returns the plain D_fixed (the compiled
step: q_led nan); without the photodiode (``light_back`` None) every sample is a bad reading; each is said once
a run by a ``RuntimeWarning`` (the protocol: a controller returns a D whatever the sample holds). A reading
that is nan, inf or <= 0, a q0 not finite or <= 0, or an
LED light not known holds the LED (q_led nan: the core holds it) and freezes the integral; D is always
D_fixed within the pump's bounds.

Units: D [h^-1], G(L), G_t, q0 and q_led [µmol m^-2 s^-1], tau_c, theta, Ts [h].
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .. import checks, config
from .. import jit as nb
from .backlight import FP_PLANT, N_FS, TARGET, backlight_target, table1
from .base import JIT, Bounds, LightBounds, Move, Sample
from .law import Z_LIGHT_BACK, Z_QLED, Z_QMAX, Z_QMIN, Z_QSTEP, Law, Packed, Tuning, derivative, one_run, same_led

NAME = "backlight-led"
INTEGRAL, LAST_Q = 0, 1
"""Entries of the float state [integral ln q0_des, last q_led, target] (the target at backlight.TARGET)."""
FP_TARGET, FP_D = 0, 1
"""G_target [µmol m^-2 s^-1] (nan: default) and D_fixed [h^-1] in the packed parameters."""
FP_KC = FP_PLANT + table1().size
FP_TI = FP_KC + 1
N_FP = FP_TI + 1
"""Kc [per unit of ln G] and Ti [h] follow Table 1's packed plant; N_FP parameters in all."""
D_FIXED = 0.045
"""Default fixed dilution rate [h^-1] (a choice: the loop settles near q0 = 250 µmol m^-2 s^-1 in the ``led``
reactor, where its inverse response is about 40 h; higher D settle at more light, more slowly)."""
TAU_RATIO = 1.0
"""Default tau_c / theta [-] (SIMC's choice tau_c = theta)."""
LOW = 1e-6
"""Smallest incident light the integral is kept above [µmol m^-2 s^-1] (its logarithm must be finite)."""
NO_SENSOR = ("BacklightLEDController needs the back-light photodiode, but Sample.light_back is None (no such "
             "sensor); run it with simulate(..., sensors=('light_back',))")
NO_LED = ("BacklightLEDController moves the LED, but Sample.q_led is None (the run has no LED): it holds D_fixed "
          "alone; pass led=LightBounds(...)")


@dataclass(frozen=True)
class LedSchedule:
    """The LED loop's linearization at its steady state and the SIMC tuning from it (module docstring).

    Attributes
    ----------
    q_e, X_e, G_t : float
        Steady-state incident light [µmol m^-2 s^-1], biomass [kg m^-3] and back light [µmol m^-2 s^-1].
    a, k1 : float
        X |dmu/dX| and dmu/dln q0 [h^-1].
    b, c : float
        d ln G/d ln q0 and -d ln G/d ln X at the steady state [-].
    K, z : float
        Steady-state gain of ln G to ln q0 at D fixed [-] and the right-half-plane zero [h^-1].
    theta, tau_1, tau_c : float
        T0 + Ts/2, 1/a and tau_ratio theta [h].
    Kc, Ti : float
        Proportional gain [ln q0 per unit of ln G] and integral time [h].
    """

    q_e: float
    X_e: float
    G_t: float
    a: float
    k1: float
    b: float
    c: float
    K: float
    z: float
    theta: float
    tau_1: float
    tau_c: float
    Kc: float
    Ti: float


def led_schedule(D_fixed: float, Ts: float | None = None, tau_ratio: float = 1.0,
                 G_target: float | None = None) -> LedSchedule:
    """The gain schedule of the LED loop from Table 1 at its steady state for D_fixed (module docstring).

    Parameters
    ----------
    D_fixed : float
        The fixed dilution rate [h^-1], > 0.
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    tau_ratio : float
        tau_c / theta [-], > 0.
    G_target : float, optional
        Target back light [µmol m^-2 s^-1]; default G_c(q) at each light q (gamma = 1).

    Raises
    ------
    ValueError
        Where the linearization has no inverse response of the expected sign (K >= 0 or z <= 0): the schedule's
        assumptions fail (not met on Table 1 in the LED range).
    """
    from scipy.optimize import brentq  # here: scipy.optimize is slow to import

    from ..models import TakacheModel
    from ..models.backlight import back_irradiance, backlight_biomass, compensation_irradiance

    D = checks.positive("D_fixed", D_fixed, "h^-1")
    Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
    r = checks.positive("tau_ratio", tau_ratio)
    Gt = None if G_target is None else checks.positive("G_target", G_target, "µmol m^-2 s^-1")
    m = TakacheModel()

    def target(q: float) -> float:
        return float(compensation_irradiance(q)) if Gt is None else Gt

    def gap(q: float) -> float:
        return float(m.specific_growth_rate(backlight_biomass(q, G_back=target(q)), q)) - D

    lo, hi = float(config.get("light.q0_min")), float(config.get("light.q0_max"))
    lo = max(lo, 1.0)
    if gap(lo) >= 0.0:
        q = lo
    elif gap(hi) <= 0.0:
        q = hi
    else:
        q = float(brentq(gap, lo, hi, xtol=1e-9, rtol=1e-12))
    X = float(backlight_biomass(q, G_back=target(q)))

    def lnG_q(s: float) -> float:
        return math.log(float(back_irradiance(X, math.exp(s))))

    def lnG_X(s: float) -> float:
        return math.log(float(back_irradiance(math.exp(s), q)))

    def mu_q(s: float) -> float:
        return float(m.specific_growth_rate(X, math.exp(s)))

    a = -X * derivative(lambda x: float(m.specific_growth_rate(x, q)), X)
    k1 = derivative(mu_q, math.log(q), 1e-3 / math.log(q))
    b = derivative(lnG_q, math.log(q), 1e-3 / math.log(q))
    c = -derivative(lnG_X, math.log(X), 1e-3 / abs(math.log(X)))
    K = b - c * k1 / a
    z = (c * k1 - a * b) / b
    if not (K < 0.0 and z > 0.0 and a > 0.0):
        raise ValueError(f"the LED loop's linearization at D_fixed = {D:g} h^-1 (q0 = {q:g}) has no inverse "
                         f"response (K = {K:g}, z = {z:g} h^-1): its schedule does not apply")
    theta = 1.0 / z + 0.5 * Ts
    tau_1, tau_c = 1.0 / a, r * theta
    Kc = tau_1 / (-K * (tau_c + theta))
    Ti = min(tau_1, 4.0 * (tau_c + theta))
    return LedSchedule(q_e=q, X_e=X, G_t=target(q), a=a, k1=k1, b=b, c=c, K=K, z=z, theta=theta, tau_1=tau_1,
                       tau_c=tau_c, Kc=Kc, Ti=Ti)


@nb.njit(**JIT)
def led_step(st, fp, q0, G, q_prev, q_min, q_max, q_step, Ts, D_min, D_max):
    """One sample of the back-light rule by the LED: (D [h^-1], q_led [µmol m^-2 s^-1], nan: hold the LED).

    st = [integral ln q0_des (nan: not started), last q_led, target]; fp = [G_target (nan: default), D_fixed,
    Table 1 packed, Kc, Ti]; q0 the incident light, G the photodiode's reading, q_prev the LED light applied
    over the last interval, q_min, q_max the LED's range (nan: no LED) and q_step its most move this sample,
    all [µmol m^-2 s^-1]; Ts [h]; D_min, D_max the pump's bounds [h^-1].
    """
    D = min(max(fp[FP_D], D_min), D_max)
    target = backlight_target(st, fp, q0)
    if not (math.isfinite(q_min) and math.isfinite(q_max) and math.isfinite(q_prev)):
        return D, math.nan
    if math.isnan(target) or not (math.isfinite(G) and G > 0.0 and math.isfinite(q0) and q0 > 0.0):
        return D, math.nan
    amb = max(q0 - q_prev, 0.0)  # the ambient light under the LED
    lo = math.log(max(amb + q_min, LOW))
    hi = math.log(max(amb + q_max, LOW))
    reach_lo = math.log(max(amb + max(q_min, q_prev - q_step), LOW))
    reach_hi = math.log(max(amb + min(q_max, q_prev + q_step), LOW))
    if math.isnan(st[INTEGRAL]):
        st[INTEGRAL] = min(max(math.log(q0), lo), hi)
    e = math.log(G) - math.log(target)
    Kc = fp[FP_KC]
    trial = st[INTEGRAL] + Kc * Ts / fp[FP_TI] * e
    if not math.isfinite(trial):
        return D, math.nan
    raw = Kc * e + trial
    if not ((raw > reach_hi and e > 0.0) or (raw < reach_lo and e < 0.0)):
        st[INTEGRAL] = min(max(trial, lo), hi)
    u = Kc * e + st[INTEGRAL]
    if u >= hi:  # at a bound: the bound itself (exp(ln q) need not give q back to the last bit)
        q = q_max
    elif u <= lo:
        q = q_min
    else:
        q = min(max(math.exp(u) - amb, q_min), q_max)
    st[LAST_Q] = q
    return D, q


@nb.njit(**JIT)
def led_reset(st, fp, q_init):
    """Start-up: the integral not started, the last LED light q_init, the target fp's (nan: the default)."""
    st[INTEGRAL] = math.nan
    st[LAST_Q] = q_init
    st[TARGET] = fp[FP_TARGET]


def pack_params(G_target: float, D_fixed: float, sched: LedSchedule) -> np.ndarray:
    """The packed parameters of one run (length :data:`N_FP`).

    Parameters
    ----------
    G_target : float
        Target [µmol m^-2 s^-1], nan for the default.
    D_fixed : float
        Fixed dilution rate [h^-1].
    sched : LedSchedule
        The gain schedule (:func:`led_schedule`).
    """
    return np.concatenate([[G_target, D_fixed], table1(), [sched.Kc, sched.Ti]])


class BacklightLEDController:
    """Hold the back light G(L) at G_t by the LED, D fixed: SIMC's PI for the inverse response (module docstring).

    Parameters
    ----------
    D_fixed : float, optional
        The dilution rate held [h^-1], > 0 (default ``config`` ``backlight-led.D_fixed``, :data:`D_FIXED` = 0.045).
    tau_ratio : float, optional
        Closed-loop time constant as a multiple of the delay theta [-], > 0 (default ``config``
        ``backlight-led.tau_ratio``, :data:`TAU_RATIO` = 1).
    G_target : float, optional
        Target back light [µmol m^-2 s^-1], > 0. Default: G_c of Table 1 at q_e (module docstring).
    Ts : float, optional
        Sampling period [h], > 0 (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5); D_fixed is held within them.
    led : LightBounds, optional
        The LED's range and rate the law's anti-windup reads. Default None: the run's LED, which
        :func:`pbrlab.simulate` and the live runtime give it (:meth:`bind_led`); a controller stepped by hand,
        unbound, uses ``LightBounds()``. Given, it must be the run's LED (ValueError otherwise).

    Attributes
    ----------
    schedule : LedSchedule
        The gain schedule (:func:`led_schedule`).
    target : float
        The G_t in use [µmol m^-2 s^-1].

    Examples
    --------
    >>> c = BacklightLEDController(D_fixed=0.045)
    >>> m = c.step(Sample(t=0.0, y=0.2, y_ref=0.0, q0=300.0, light_back=30.0, q_led=300.0))
    >>> m.D, m.q_led > 300.0  # too much light at the back: at D fixed, more light (the steady-state sign)
    (0.045, True)
    """

    diagnostics = ("target",)

    def __init__(self, D_fixed: float | None = None, tau_ratio: float | None = None, G_target: float | None = None,
                 Ts: float | None = None, bounds: Bounds | None = None, led: LightBounds | None = None) -> None:
        self.D_fixed = checks.positive("D_fixed", config.get(f"{NAME}.D_fixed", D_fixed), "h^-1")
        self.tau_ratio = checks.positive("tau_ratio", config.get(f"{NAME}.tau_ratio", tau_ratio))
        self.G_target = None if G_target is None else checks.positive("G_target", G_target, "µmol m^-2 s^-1")
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        self.bounds = Bounds() if bounds is None else checks.instance("bounds", bounds, Bounds,
                                                                        "a pbrlab.control.Bounds")
        self.led = None if led is None else checks.instance("led", led, LightBounds, "a pbrlab.control.LightBounds")
        self._run_led: LightBounds | None = None
        self.schedule = led_schedule(self.D_fixed, self.Ts, self.tau_ratio, self.G_target)
        self._fp = pack_params(self.schedule.G_t, self.D_fixed, self.schedule)
        self._st = np.zeros(N_FS)
        self.reset()

    @property
    def target(self) -> float:
        """The G_t in use [µmol m^-2 s^-1]."""
        return float(self._st[TARGET])

    @property
    def integral(self) -> float:
        """The integral term, ln of the incident light asked for [ln µmol m^-2 s^-1] (nan before the first one)."""
        return float(self._st[INTEGRAL])

    @property
    def led_in_use(self) -> LightBounds:
        """The LED bounds the law reads: the run's (:meth:`bind_led`), else its own ``led``, else ``LightBounds()``."""
        return self._run_led or self.led or LightBounds()

    def bind_led(self, led: LightBounds | None) -> None:
        """Run with the run's LED ``led`` (None: the run has none); :func:`pbrlab.simulate` and the live runtime
        call it before the run.

        Parameters
        ----------
        led : LightBounds or None
            The run's LED.

        Raises
        ------
        ValueError
            When this controller was built with its own ``led`` and it is not ``led``.
        TypeError
            On a ``led`` that is neither a LightBounds nor None.
        """
        if led is not None:
            checks.instance("led", led, LightBounds, "a pbrlab.control.LightBounds or None")
        same_led(self, self.led, led)
        self._run_led = led

    def reset(self) -> None:
        """Forget the run: the integral not started."""
        led_reset(self._st, self._fp, self.led_in_use.q_init)
        self._warned: set[str] = set()

    def _warn(self, text: str) -> None:
        if text not in self._warned:
            warnings.warn(text, RuntimeWarning, stacklevel=3)
            self._warned.add(text)

    def step(self, sample: Sample) -> Move | float:
        """The move for one sample: D_fixed and the LED light (nan: hold) [h^-1, µmol m^-2 s^-1].

        Parameters
        ----------
        sample : Sample
            The measurement: ``light_back`` G(L), ``q0`` (incident) and ``q_led`` [µmol m^-2 s^-1].

        Returns
        -------
        Move or float
            The move; in a run without an LED (``q_led`` None) the plain D_fixed (within the bounds), with a
            ``RuntimeWarning`` once a run. Without the photodiode every sample is a bad reading (the LED held,
            a ``RuntimeWarning`` once a run).

        Raises
        ------
        TypeError
            On a ``light_back`` that is not a number; nan is a bad reading (the LED held).
        """
        b, led = self.bounds, self.led_in_use
        if sample.q_led is None:  # no LED: D_fixed alone (a plain D), said once a run
            self._warn(NO_LED)
            return min(max(self.D_fixed, b.D_min), b.D_max)
        if sample.light_back is None:  # no photodiode: a bad reading at every sample (the LED held)
            self._warn(NO_SENSOR)
            G = math.nan
        else:
            G = checks.reading("light_back", sample.light_back)
        q_prev = checks.reading("q_led", sample.q_led)
        D, q = led_step(self._st, self._fp, float(sample.q0), G, q_prev, led.q_min, led.q_max, led.rate * self.Ts,
                        self.Ts, b.D_min, b.D_max)
        return Move(float(D), float(q))


def _settings(c: BacklightLEDController) -> dict[str, object]:
    return {"D_fixed": c.D_fixed, "tau_ratio": c.tau_ratio, "G_target": c.G_target, "Kc": c.schedule.Kc,
            "Ti": c.schedule.Ti, "q_e": c.schedule.q_e}


# -- the law ---------------------------------------------------------------------------------------------
@nb.njit(**JIT)
def led_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max, z):
    """:func:`led_step` in the extended law signature (:mod:`pbrlab.control.law`): G(L), the LED's light, range and
    step from ``z``."""
    return led_step(fs, fp, q0, z[Z_LIGHT_BACK], z[Z_QLED], z[Z_QMIN], z[Z_QMAX], z[Z_QSTEP], Ts, D_min, D_max)


@nb.njit(**JIT)
def led_law_reset(fs, ist, fp, ip, D_init):
    """Start-up state (:func:`led_reset`; the LED's light is read from ``z`` at each step)."""
    led_reset(fs, fp, math.nan)


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not BacklightLEDController:
        return None
    return one_run(c._fp, np.zeros(0, np.int64), N_FS, 0, min(max(c.D_fixed, c.bounds.D_min), c.bounds.D_max))


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    D = np.asarray(columns["D_fixed"], float)
    r = np.asarray(columns["tau_ratio"], float)
    N = D.size
    fp = np.empty((N, N_FP))
    done: dict[tuple[float, float], np.ndarray] = {}
    for i in range(N):
        key = (float(D[i]), float(r[i]))
        if key not in done:
            sched = led_schedule(key[0], Ts, key[1])
            done[key] = pack_params(sched.G_t, key[0], sched)
        fp[i] = done[key]
    return Packed(fp, np.zeros((N, 0), np.int64), np.full(N, N_FS, np.int64), np.zeros(N, np.int64), D_init)


LAW = Law(
    name=NAME, description="the back-light rule by the LED: D fixed, the LED moved by SIMC's PI for the inverse "
                           "response of ln G(L) (the gain schedule from Table 1's steady state at D fixed)",
    params=(Tuning("D_fixed", D_FIXED, "h^-1", "positive", "--D-fixed", "the dilution rate held"),
            Tuning("tau_ratio", TAU_RATIO, "dimensionless", "positive", "--tau-ratio",
                   "closed-loop time constant of the LED loop over its inverse-response delay")),
    cls=BacklightLEDController, step=led_law_step, reset=led_law_reset, n_fp=N_FP, n_ip=0,
    pack_controller=_pack_controller, pack_columns=_pack_columns, diagnostic=("target", TARGET),
    settings=_settings, actuators=("D", "q_led"), sensors=("light_back",), regulates="light_back")
"""The back-light rule by the LED as a controller kind."""


__all__ = ["D_FIXED", "FP_KC", "FP_TI", "LAW", "LOW", "NAME", "NO_LED", "NO_SENSOR", "N_FP", "TAU_RATIO",
           "BacklightLEDController", "LedSchedule", "led_law_reset", "led_law_step", "led_reset", "led_schedule",
           "led_step", "pack_params"]
