"""Specific-growth-rate control without a model: mu estimated from y and D, D set to track a mu reference.

Like the iP (:mod:`pbrlab.control.model_free`) this module knows no growth model: it sees y, the D
applied and time.

The estimator
-------------
The mass balance dX/dt = mu X - D X reads, in ln X,

    d ln X / dt = mu - D,

an ultra-local model y' = F + a u of the iP with y = ln X, F = mu, a = -1 and u = D. The estimate of
mu is the iP's algebraic estimator of F (:func:`~pbrlab.control.model_free.ip_step`, Simpson's rule)
on ln y over a window of ``tau_mu`` hours: the continuous least-squares slope of ln y + int D dt over
the window, i.e. mu_hat = d ln y/dt + D filtered by a moving least-squares line (a finite-impulse-response
differentiator, delay tau_mu / 2, exact for mu constant over the window and D held between samples).
Under a relative measurement noise s (y = X (1 + s eps)) its standard deviation is about
s sqrt(12 / (n^3 Ts^2)) for n = tau_mu / Ts intervals: 0.0021 h^-1 at s = 1 %, Ts = 0.1 h and the
default tau_mu = 3 h, against mu ~ 0.05 h^-1 on the plant.

The law
-------
    D = mu_ref + K_mu (mu_ref - mu_hat),

the chemostat's feed-forward (at a steady state D = mu, so D = mu_ref holds the culture wherever
mu = mu_ref) plus a proportional correction on the mu error. It is offset-free without an integrator:
at any steady state D = mu, hence mu = mu_ref + K_mu (mu_ref - mu), i.e. mu = mu_ref. Near the
equilibrium the error decays at (1 + K_mu) X |dmu/dX| (X |dmu/dX| ~ 0.04-0.1 h^-1 on the plant: the
chemostat alone, K_mu = 0, takes a day), under the estimator's delay tau_mu / 2. A culture can only be
held where mu_ref lies below the largest mu (that of a thin culture at the light); above it, it
washes out, as any chemostat at D > mu_max.

Robustness: the estimator adds the D the law commands, so a pump that delivers g times that D biases mu_hat
by (1 - g) D and closes an algebraic loop of gain K_mu (g - 1). Alone, that loop would give a gain margin of
1 + 1/K_mu (the static approximation: the estimator's filter and the culture's own response neglected). The
sampled loop's margin, its linearization (:func:`mu_linearization`) closed by
:func:`pbrlab.interop.lti.law_loop`, is a little different: 2.015, 1.229 and 1.098 at K_mu = 1, 4 and 8
(q0 = 600, mu_ref = 0.045 h^-1, tau_mu = 3 h, Ts = 0.1 h); behind a simulated pump 2 % weaker than that the
loop rings down, 2 % stronger it settles into a limit cycle. A larger K_mu tracks faster (8 halves the lag
after the paper's light step) with less margin; feed the measured flow as ``Sample.u_prev`` where there is a
flow meter.

Start-up and bad samples
------------------------
Until the window holds ``tau_mu`` of valid samples (at start-up, after a non-finite y or a gap in the
sampling), D = mu_ref: the chemostat at the reference, which drifts towards mu = mu_ref by itself. A
non-finite mu_ref holds the last D. The D returned is clipped to the bounds; the estimator is fed the
D applied (``Sample.u_prev`` when the actuator reports it, else the D returned).

The oxygen route
----------------
Where the reactor measures its oxygen production rate (``Sample.oxygen_rate`` = <J_O2> X
[mol m^-3 s^-1], :mod:`pbrlab.sensors`) and the controller is given the conversion of eq. (2),
``oxygen_conversion`` = M_x / nu_O2-X x 3600 [kg mol^-1 s h^-1] (:func:`pbrlab.sensors.oxygen_conversion`
of the plant; this module knows no model), each sample gives a second, undelayed reading of mu,

    mu_O2 = oxygen_conversion x oxygen_rate / y,

with the measured y as the X estimate. The two are fused by a scalar Kalman filter on mu, a random walk of
``mu_drift`` [h^-1 h^-1/2] between samples: the y/D estimate is one measurement (variance
s_y^2 12 / (n^3 Ts^2), s_y = ``y_noise``), mu_O2 the other (variance (s_O2^2 + s_y^2) mu_O2^2,
s_O2 = ``oxygen_noise``: the two relative noises of its ratio), plus a floor (c a / y)^2 from the sensor's
absolute noise a = ``oxygen_floor`` [mol m^-3 s^-1] (c the conversion), so that no reading is ever taken as exact
and none can pin the filter (P = 0), even with both relative noises 0; the law then runs on the fused estimate,
D = mu_ref + K_mu (mu_ref - mu_hat). A sample whose oxygen reading is not finite or not above the floor a (zero,
negative, or within one sd of zero: a dead sensor cannot be told from it, and a culture in the light
produces oxygen; in the dark this route has only the y/D estimate) is a bad reading: it updates the filter with
the y/D estimate alone. A reading that is not a number (a bool, a string) is a TypeError. Where the oxygen rate
is absent (None: no sensor) the law is the y/D law above, bit for bit. The route is stepped from Python (the
compiled engine's laws see y, D and q0 only): ``simulate(..., sensors=("oxygen_rate",))``.

The reference
-------------
In the compiled engine (``simulate_batch``, sweeps, tune) mu_ref is a constant tuning [h^-1]. The
Python controller also takes a function of time (a :class:`~pbrlab.scenarios.StepProfile`, for
instance): it is then stepped from Python over the same compiled step, with mu_ref(t) at each sample.

The IAE of mu tracking is computed after the run from the trajectory and the plant's mu(X, q0)
(:func:`pbrlab.light_value` has no part in it; see :mod:`pbrlab.study.light`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import checks, config
from .. import jit as nb
from .base import JIT, Bounds, Sample, clip
from .law import Law, Packed, Tuning, one_run
from .model_free import F_EST, MAX_WINDOW, N_INT, NU, buffer_size, estimator_weights, ip_step, reset_state, window

NAME = "growth-rate"
MU_DRIFT = 0.01
"""Default ``mu_drift`` [h^-1 h^-1/2], the random walk of mu in the oxygen route's filter (a choice: see the test
of the route on the paper's case 1)."""
OXYGEN_FLOOR = 1e-6
"""Default ``oxygen_floor`` [mol m^-3 s^-1], the oxygen sensor's absolute noise sd in the route's filter (a choice:
a twentieth of the relative noise of 5 % at the plant's ~2e-4 mol m^-3 s^-1, mu = 0.03 h^-1 at X = 0.5 kg m^-3)."""


@nb.njit(inline="always", **JIT)
def mu_law(mu_ref, K, mu_hat, known, last, D_min, D_max):
    """The law on an estimate: D = mu_ref + K (mu_ref - mu_hat) [h^-1] where ``known``, else mu_ref; clipped to
    [D_min, D_max]; a non-finite mu_ref holds the last D. Both routes (y/D alone, and fused with the oxygen rate)."""
    if not math.isfinite(mu_ref):
        return last
    u = mu_ref + K * (mu_ref - mu_hat) if known else mu_ref
    return clip(u, last, D_min, D_max)


@nb.njit(**JIT)
def mu_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max):
    """One sample of the mu law in the law signature (:mod:`pbrlab.control.law`).

    fs = [the iP's estimator state for a window of ip[0] intervals (:func:`~pbrlab.control.model_free.buffer_size`),
    then the last D returned]; ist the estimator's int state; fp = [mu_ref [h^-1], K_mu [-]]; ip = [window].
    y [kg m^-3]; y_ref and q0 are not read. Returns D [h^-1].
    """
    n = ip[0]
    last_at = buffer_size(n)
    last = fs[last_at]
    applied = u_prev if math.isfinite(u_prev) else last
    ly = math.log(y) if y > 0.0 else math.nan  # non-finite: the estimator restarts its window
    # the iP's step on d ln y/dt = mu - D (F = mu, a = -1, Kp = 0, unbounded): it returns its estimate of mu
    ip_step(ist, fs, n, ly, t, applied, 0.0, 0.0, -1.0, 0.0, Ts, n, False, False, -math.inf, math.inf)
    # the window not full yet: the chemostat at the reference
    last = mu_law(fp[0], fp[1], fs[F_EST], ist[NU] >= n, last, D_min, D_max)
    fs[last_at] = last
    return last


@nb.njit(**JIT)
def mu_law_reset(fs, ist, fp, ip, D_init):
    """Start-up: an empty window, D_init [h^-1] held."""
    reset_state(ist, fs, D_init)
    fs[buffer_size(ip[0])] = D_init


class GrowthRateController:
    """D = mu_ref + K_mu (mu_ref - mu_hat), mu_hat the algebraic estimate of d ln y/dt + D (module docstring).

    Parameters
    ----------
    mu_ref : float or callable, optional
        Reference of the specific growth rate [h^-1], > 0 (default ``config`` ``growth-rate.mu_ref``,
        0.05), or a function of time t [h] -> mu_ref [h^-1] (such a controller runs from Python).
    K_mu : float, optional
        Proportional gain on the mu error [-], > 0 (default ``growth-rate.K_mu``, 4).
    tau_mu : float, optional
        Estimation window [h], a whole number >= 2 of Ts (default ``growth-rate.tau_mu``, 3 h).
    Ts : float, optional
        Sampling period [h], > 0 (default ``loop.Ts``).
    bounds : Bounds, optional
        Actuator bounds [h^-1] (default 0 <= D <= 0.5).
    oxygen_conversion : float, optional
        M_x / nu_O2-X x 3600 [kg mol^-1 s h^-1], > 0 (:func:`pbrlab.sensors.oxygen_conversion`): turns on the
        oxygen route (module docstring) when samples carry ``oxygen_rate``. None (default): no oxygen route.
    oxygen_noise : float, optional
        Noise sd of the oxygen sensor, a fraction of its value in [0, 1) (default ``sensor.oxygen_rate``, 0.05).
    y_noise : float, optional
        Noise sd of y, a fraction of X in [0, 1) (default ``loop.noise``, 0.01).
    mu_drift : float, optional
        Random walk of mu in the filter [h^-1 h^-1/2], > 0 (default :data:`MU_DRIFT`).
    oxygen_floor : float, optional
        Absolute noise sd of the oxygen sensor [mol m^-3 s^-1], > 0 (default :data:`OXYGEN_FLOOR`): the floor of
        a reading's variance in the filter; a reading not above it is a bad one (module docstring).

    Attributes
    ----------
    mu_est : float
        The last estimate of mu [h^-1] (nan before the first one): the fused one in the oxygen route.

    Examples
    --------
    >>> c = GrowthRateController(mu_ref=0.05)
    >>> c.step(Sample(t=0.0, y=0.2, y_ref=0.0))  # start-up: the chemostat at mu_ref [h^-1]
    0.05
    """

    diagnostics = ("mu_est",)

    def __init__(self, mu_ref: float | Callable[[Any], Any] | None = None, K_mu: float | None = None,
                 tau_mu: float | None = None, Ts: float | None = None, bounds: Bounds | None = None,
                 oxygen_conversion: float | None = None, oxygen_noise: float | None = None,
                 y_noise: float | None = None, mu_drift: float | None = None,
                 oxygen_floor: float | None = None) -> None:
        mu_ref = config.get(f"{NAME}.mu_ref", mu_ref)
        self._profile = mu_ref if callable(mu_ref) else None
        self.mu_ref = mu_ref if callable(mu_ref) else checks.positive("mu_ref", mu_ref, "h^-1")
        self.K_mu = checks.positive("K_mu", config.get(f"{NAME}.K_mu", K_mu))
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        tau = checks.positive("tau_mu", config.get(f"{NAME}.tau_mu", tau_mu), "h")
        try:
            self.n = window(tau, self.Ts)
        except ValueError:  # the iP's rule of the window, said of this argument
            raise ValueError(f"tau_mu must be a whole number from 2 to {MAX_WINDOW} of sampling periods Ts = "
                             f"{self.Ts:g} h, got tau_mu = {tau:g} h") from None
        self.tau_mu = self.n * self.Ts
        self.bounds = Bounds() if bounds is None else checks.instance("bounds", bounds, Bounds,
                                                                        "a pbrlab.control.Bounds")
        self._fs = np.zeros(buffer_size(self.n) + 1)
        self._is = np.zeros(N_INT, np.int64)
        self._fp = np.array([math.nan if self._profile else self.mu_ref, self.K_mu])
        self._ip = np.array([self.n], np.int64)
        self.oxygen_conversion = None if oxygen_conversion is None else checks.positive(
            "oxygen_conversion", oxygen_conversion, "kg mol^-1 s h^-1")
        self.oxygen_noise = checks.noise_level("oxygen_noise", config.get("sensor.oxygen_rate", oxygen_noise))
        self.y_noise = checks.noise_level("y_noise", config.get("loop.noise", y_noise))
        self.mu_drift = checks.positive("mu_drift", MU_DRIFT if mu_drift is None else mu_drift, "h^-1 h^-1/2")
        self.oxygen_floor = checks.positive("oxygen_floor", OXYGEN_FLOOR if oxygen_floor is None else oxygen_floor,
                                            "mol m^-3 s^-1")
        self._fused = math.nan
        self.reset()

    @property
    def mu_est(self) -> float:
        """The last estimate of mu [h^-1] (nan before the first one)."""
        return self._fused if self._kf_on else float(self._fs[F_EST])

    def reset(self) -> None:
        """Empty the window and return to start-up."""
        mu_law_reset(self._fs, self._is, self._fp, self._ip, self.bounds.D_min)
        self._kf_on, self._fused, self._P = False, math.nan, math.inf

    def _kalman(self, z: float, R: float) -> None:
        """One measurement z [h^-1] of variance R [h^-2] of the filter on mu."""
        if not math.isfinite(z):
            return
        if not math.isfinite(self._fused):
            self._fused, self._P = z, R
            return
        gain = self._P / (self._P + R) if self._P + R > 0.0 else 1.0
        self._fused += gain * (z - self._fused)
        self._P *= 1.0 - gain

    def _oxygen_step(self, sample: Sample, u_prev: float) -> float:
        """The oxygen route (module docstring): the y/D estimator's step, the filter, the law on the fused mu."""
        b, n, last_at = self.bounds, self.n, buffer_size(self.n)
        prev = float(self._fs[last_at])
        mu_law_step(self._fs, self._is, self._fp, self._ip, float(sample.y), float(sample.t), u_prev,
                    float(sample.q0), float(sample.y_ref), float(sample.y_ref_dot), self.Ts, b.D_min, b.D_max)
        self._kf_on = True
        self._P += self.mu_drift ** 2 * self.Ts
        if self._is[NU] >= n:
            self._kalman(float(self._fs[F_EST]), self.y_noise ** 2 * 12.0 / (n ** 3 * self.Ts ** 2))
        y, o2 = float(sample.y), checks.reading("oxygen_rate", sample.oxygen_rate)
        if y > 0.0 and math.isfinite(y) and self.oxygen_floor < o2 < math.inf:  # else a bad reading: y/D alone
            c = float(self.oxygen_conversion)  # type: ignore[arg-type]  # set in this route
            z = c * o2 / y
            floor = (c * self.oxygen_floor / y) ** 2
            self._kalman(z, (self.oxygen_noise ** 2 + self.y_noise ** 2) * z * z + floor)
        last = mu_law(float(self._fp[0]), float(self._fp[1]), self._fused, math.isfinite(self._fused), prev,
                      b.D_min, b.D_max)
        self._fs[last_at] = last
        return last

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3]; y_ref is not read).
        """
        if self._profile is not None:
            self._fp[0] = float(self._profile(float(sample.t)))
        u_prev = math.nan if sample.u_prev is None else float(sample.u_prev)
        if self.oxygen_conversion is not None and sample.oxygen_rate is not None:
            return self._oxygen_step(sample, u_prev)
        self._kf_on = False
        b = self.bounds
        return mu_law_step(self._fs, self._is, self._fp, self._ip, float(sample.y), float(sample.t), u_prev,
                           float(sample.q0), float(sample.y_ref), float(sample.y_ref_dot), self.Ts, b.D_min, b.D_max)


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not GrowthRateController or c._profile is not None:
        return None
    return one_run([c.mu_ref, c.K_mu], [c.n], buffer_size(c.n) + 1, N_INT, c.bounds.D_min)


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    tau = np.asarray(columns["tau_mu"], float)
    nwin = np.rint(np.minimum(tau / Ts, MAX_WINDOW + 1)).astype(np.int64)
    ok = (nwin >= 2) & (nwin <= MAX_WINDOW) & (np.abs(nwin * Ts - tau) <= 1e-6 * np.abs(tau))
    if not ok.all():
        raise ValueError(f"run column 'tau_mu': {checks.show(tau[~ok][0])} is not allowed; tau_mu must be a whole "
                         f"number from 2 to {MAX_WINDOW} of Ts = {Ts:g} h")
    N = tau.size
    fp = np.stack([np.asarray(columns["mu_ref"], float), np.asarray(columns["K_mu"], float)], axis=1).reshape(N, 2)
    return Packed(fp, nwin.reshape(N, 1), buffer_size(nwin) + 1, np.full(N, N_INT, np.int64), D_init)


def mu_linearization(q0: float, y_ref: float, Ts: float, plant_mu, mu_ref: float | None = None,
                     K_mu: float | None = None, tau_mu: float | None = None):
    """(X, num, den, tunings) of the law's C(z) from y to D with a full window, at the X where mu(X) = mu_ref.

    With F = -(6/tau^3) (c . ln y - d . D) (the iP's estimator, a = -1) and D = mu_ref + K_mu (mu_ref - F),
    dD (1 + K_mu g d(z)) = K_mu g c(z) dy / X with g = 6/tau^3 and d ln y = dy / X, the newest sample first
    (the iP's alignment: :func:`~pbrlab.control.model_free.ip_controller_tf`).

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1] (unused: the law knows no model).
    y_ref : float
        X reference [kg m^-3] (unused: the law regulates mu).
    Ts : float
        Sampling period [h].
    plant_mu : callable
        mu(X) of the plant at q0 [h^-1]; its root mu(X) = mu_ref is the equilibrium.
    mu_ref, K_mu, tau_mu : float, optional
        Tunings [h^-1], [-], [h].
    """
    from scipy.optimize import brentq  # here: scipy.optimize is slow to import

    c0 = GrowthRateController(mu_ref=mu_ref, K_mu=K_mu, tau_mu=tau_mu, Ts=Ts)
    if not plant_mu(1e-9) > c0.mu_ref:
        raise ValueError(f"mu_ref = {c0.mu_ref:g} h^-1 is above the plant's largest mu at this light: no equilibrium")
    hi = 1.0
    while plant_mu(hi) > c0.mu_ref and hi < 1e3:
        hi *= 2.0
    X = brentq(lambda x: plant_mu(x) - c0.mu_ref, 1e-9, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    c, d = estimator_weights(c0.n, Ts)
    kg = c0.K_mu * 6.0 / (c0.n * Ts) ** 3
    return X, kg * c[::-1] / X, np.concatenate([[1.0], kg * d[::-1]]), _settings(c0)


def _settings(c: GrowthRateController) -> dict[str, object]:
    ref = c.mu_ref if c._profile is None else type(c._profile).__name__
    out: dict[str, object] = {"mu_ref": ref, "K_mu": c.K_mu, "tau_mu": c.tau_mu}
    if c.oxygen_conversion is not None:
        out.update(oxygen_conversion=c.oxygen_conversion, oxygen_noise=c.oxygen_noise, y_noise=c.y_noise,
                   mu_drift=c.mu_drift, oxygen_floor=c.oxygen_floor)
    return out


LAW = Law(
    name=NAME, description="model-free specific-growth-rate control: D = mu_ref + K_mu (mu_ref - mu_hat), "
                           "mu_hat the algebraic estimate of d ln y/dt + D",
    params=(Tuning("mu_ref", 0.05, "h^-1", "positive", "--mu-ref", "reference of the specific growth rate"),
            Tuning("K_mu", 4.0, "dimensionless", "positive", "--K-mu", "gain on the error of the specific growth rate"),
            Tuning("tau_mu", 3.0, "h", "positive", "--tau-mu",
                   "estimation window of mu (a whole number >= 2 of Ts)")),
    cls=GrowthRateController, step=mu_law_step, reset=mu_law_reset, n_fp=2, n_ip=1,
    pack_controller=_pack_controller, pack_columns=_pack_columns, diagnostic=("mu_est", F_EST),
    settings=_settings, linearization=mu_linearization, regulates="mu")
"""Specific-growth-rate control as a controller kind."""

__all__ = ["LAW", "MU_DRIFT", "NAME", "OXYGEN_FLOOR", "GrowthRateController", "mu_law_reset", "mu_law_step",
           "mu_linearization"]
