"""A state and growth-bias estimator for the economic MPC: an extended Kalman filter on ln X.

The filter's state is z = (xi, b): xi = ln X [ln kg m^-3] and an additive bias b [h^-1] on the
model's specific growth rate, so that the model it predicts with reads

    d xi / dt = mu_model(X, q0(t)) + b - D,        d b / dt = w_b (a random walk).

With D and b held over an interval the pair (D, b) enters only through D - b, so the prediction is
the simulator's own step (:func:`pbrlab.models.flow.flow`, RK4 in ln X) run with D - b; its
Jacobian in (xi, b) is a central difference of that step (step 1e-5: error ~1e-10). The
measurement y = X (1 + s eps) is linear in ln y: ln y = xi + s eps to first order, so the update is
that of a linear Kalman filter (Joseph form). A measurement that is not a finite positive number,
or whose innovation lies beyond ``gate`` standard deviations, is not used; after ``max_rejects``
gated measurements in a row the filter takes the next valid one as its new start (re-acquisition).
The filter's clock never runs backward: a sample at or before the latest time seen skips the
prediction (its measurement is still used) and leaves that time as it is, so the next prediction
starts from the latest time; a gap longer than ``max_gap`` re-acquires as well. A prediction that is
not finite (a gap of nan in the light forecast) keeps z and inflates its covariance by
(:data:`HOLD_RATE` dt)^2 on ln X; a z that is not finite (however it came to be) is restarted from the
next valid measurement. Units: t [h], X and y [kg m^-3], D and b [h^-1].
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import checks, config
from ..models import X_MAX, GrowthModel
from ..models.flow import flow
from ..reference import check_plant
from ..sampling import stage_light
from .problem import X_LOW

XI_MIN = math.log(X_LOW)
"""Lowest ln X the filter holds [ln kg m^-3]."""
XI_MAX = math.log(X_MAX)
"""Highest ln X the filter holds [ln kg m^-3]."""
FD_STEP = 1e-5
"""Step of the central differences of the prediction in xi [-] and b [h^-1]."""
HOLD_RATE = 0.5
"""Growth rate [h^-1] of unknown sign assumed while a prediction is not finite: ln X's variance grows by
(HOLD_RATE dt)^2 over such an interval of dt [h]."""
SETTINGS = ("q_xi", "q_b", "sd_xi0", "sd_b0", "b_max", "X0", "gate", "max_rejects", "max_gap")
"""The keyword settings of :class:`BiasEKF` besides h_max and noise."""


def check_noise_fraction(noise: object = None) -> float:
    """``noise`` as a float (None: ``config`` ``loop.noise``); TypeError unless a real number, ValueError
    unless finite and >= 0.

    Parameters
    ----------
    noise : float, optional
        Measurement noise, a fraction of X (dimensionless).
    """
    return checks.nonnegative("noise", config.get("loop.noise", noise), "(a fraction of X)")


def packed_of(model: GrowthModel) -> np.ndarray:
    """The packed parameters of a built-in model (TypeError for any other), dimensionless vector.

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel, optional
        The model (None: Table 1).
    """
    return check_plant(model, "model")[1]


class BiasEKF:
    """Extended Kalman filter on (ln X, growth bias) over a model and a known light (module docstring).

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel
        The model it predicts with (need not be the plant).
    light : callable
        q0(t) [µmol m^-2 s^-1] of t [h], vectorized (e.g. ``scenario.light``).
    h_max : float, optional
        Largest RK4 substep of the prediction [h] (default ``config`` ``sampling.h_max``).
    noise : float, optional
        Standard deviation of the measurement noise, a fraction of X (floored at 1e-4; default ``config``
        ``loop.noise``).
    q_xi : float
        Process noise intensity on ln X [h^-1] (variance per hour).
    q_b : float
        Process noise intensity on the bias [h^-3] (variance of b [h^-2] per hour).
    sd_xi0, sd_b0 : float
        Initial standard deviations of ln X [-] and of b [h^-1].
    b_max : float
        |b| is held at most this [h^-1].
    X0 : float
        Start [kg m^-3] when the first samples carry no valid measurement.
    gate : float
        Innovations beyond this many standard deviations are not used (dimensionless).
    max_rejects : int
        Gated measurements in a row after which the filter re-acquires (a count).
    max_gap : float
        A gap between samples longer than this [h] re-acquires.
    """

    def __init__(self, model: GrowthModel, light: Callable, *, h_max: float | None = None, noise: float | None = None,
                 q_xi: float = 1e-6, q_b: float = 1e-4, sd_xi0: float = 0.1, sd_b0: float = 0.02,
                 b_max: float = 0.2, X0: float = 0.2, gate: float = 6.0, max_rejects: int = 5,
                 max_gap: float = 24.0) -> None:
        if not callable(light):
            raise TypeError(f"light must be a function q0(t) [µmol m^-2 s^-1], got {checks.show(light)}")
        self.P_model = packed_of(model)
        self.light = light
        self.h_max = checks.positive("h_max", config.get("sampling.h_max", h_max), "h")
        self.R = max(check_noise_fraction(noise), 1e-4) ** 2
        self.q_xi, self.q_b = checks.positive("q_xi", q_xi, "h^-1"), checks.positive("q_b", q_b, "h^-3")
        self.P0 = np.diag([checks.positive("sd_xi0", sd_xi0) ** 2, checks.positive("sd_b0", sd_b0, "h^-1") ** 2])
        self.b_max = checks.positive("b_max", b_max, "h^-1")
        self.X0 = checks.real("X0", X0, "kg m^-3", low=X_LOW, high=X_MAX)
        self.gate = checks.positive("gate", gate, "standard deviations")
        self.max_rejects = checks.integer("max_rejects", max_rejects, low=1)
        self.max_gap = checks.positive("max_gap", max_gap, "h")
        self.reset()

    def reset(self) -> None:
        """Forget everything: no estimate until the next :meth:`update`."""
        self.z = np.array([math.log(self.X0), 0.0])
        self.cov = self.P0.copy()
        self.t: float | None = None
        self.rejects = 0
        self.started = False
        self.used = 0
        self.rejected = 0

    @property
    def X(self) -> float:
        """Estimate of X [kg m^-3]."""
        return math.exp(self.z[0])

    @property
    def bias(self) -> float:
        """Estimate of the growth bias b [h^-1]."""
        return float(self.z[1])

    def _step_at(self, z: np.ndarray, D: float, q: np.ndarray, h: float) -> float:
        """ln X at the end of the interval from the state z = (xi, b) [ln kg m^-3, h^-1]."""
        return math.log(max(flow(math.exp(z[0]), D - z[1], q, h, self.P_model), 1e-300))

    def _noise_rates(self) -> np.ndarray:
        """The process noise per hour of each state (the diagonal of Q / dt)."""
        return np.array([self.q_xi, self.q_b])

    def predict(self, t0: float, dt: float, D: float) -> None:
        """Move the estimate from t0 to t0 + dt [h] under the held D [h^-1] (RK4 in ln X).

        Only ln X moves; every other state (the bias, and a subclass's parameters) is a random walk, so the
        Jacobian is the identity but for its first row (central differences of the step in each state).

        Parameters
        ----------
        t0 : float
            Start of the interval [h].
        dt : float
            Its length [h], > 0.
        D : float
            Dilution rate held over it [h^-1].
        """
        n = max(1, math.ceil(dt / self.h_max - 1e-9))
        q = stage_light(self.light, np.array([t0]), dt, n)[0]
        h = dt / n
        m = self.z.size
        Q = np.diag(self._noise_rates()) * dt
        hold = np.zeros((m, m))
        hold[0, 0] = (HOLD_RATE * dt) ** 2
        z = self.z.copy()
        if not (np.all(np.isfinite(q)) and math.isfinite(D) and np.all(np.isfinite(z))):
            self.cov = self.cov + Q + hold  # no prediction: z kept
            return
        try:
            f = self._step_at(z, D, q, h)
            F = np.eye(m)
            for j in range(m):
                dj = np.zeros(m)
                dj[j] = FD_STEP
                F[0, j] = (self._step_at(z + dj, D, q, h) - self._step_at(z - dj, D, q, h)) / (2 * FD_STEP)
        except ValueError:  # a parameter a subclass's dataclass refuses (overflow of exp): no prediction
            self.cov = self.cov + Q + hold
            return
        if not (math.isfinite(f) and np.all(np.isfinite(F))):
            self.cov = self.cov + Q + hold
            return
        z[0] = min(max(f, XI_MIN), XI_MAX)
        self.z = z
        self.cov = F @ self.cov @ F.T + Q

    def _start(self, xi: float) -> None:
        self.z = np.array([xi, 0.0])
        self.cov = self.P0.copy()
        self.rejects = 0
        self.started = True

    def correct(self, y: float) -> bool:
        """Use the measurement y [kg m^-3]; False if it was not used (invalid or gated).

        Parameters
        ----------
        y : float
            Measured biomass [kg m^-3].
        """
        ly = math.log(y) if (isinstance(y, float) and math.isfinite(y) and y > 0.0) else math.nan
        if not XI_MIN <= ly <= XI_MAX:
            return False
        sane = np.all(np.isfinite(self.z)) and np.all(np.isfinite(self.cov))
        if not self.started or self.rejects >= self.max_rejects or not sane:
            self._start(ly)
            self.used += 1
            return True
        nu = ly - self.z[0]
        S = self.cov[0, 0] + self.R
        if nu * nu > self.gate * self.gate * S:
            self.rejects += 1
            self.rejected += 1
            return False
        K = self.cov[:, 0] / S
        IKH = np.eye(K.size) - np.outer(K, np.eye(K.size)[0])
        self.cov = IKH @ self.cov @ IKH.T + self.R * np.outer(K, K)
        self.z = self._bound(self.z + K * nu)
        self.rejects = 0
        self.used += 1
        return True

    def _bound(self, z: np.ndarray) -> np.ndarray:
        """The state z held in its box: ln X within [XI_MIN, XI_MAX], |b| <= b_max."""
        return np.array([min(max(z[0], XI_MIN), XI_MAX), min(max(z[1], -self.b_max), self.b_max)])

    def update(self, t: float, y: float, D_prev: float) -> tuple[float, float]:
        """Predict to t [h] under the D held since the last update [h^-1], then use y [kg m^-3].

        Parameters
        ----------
        t : float
            Time of the sample [h]; a non-finite t changes nothing; one at or before the latest time seen
            skips the prediction and leaves the filter's clock where it was.
        y : float
            Measured biomass [kg m^-3] (nan, inf, <= 0 or not a number: not used).
        D_prev : float
            Dilution rate held since the previous update [h^-1].

        Returns
        -------
        tuple of float
            Estimates of X [kg m^-3] and of the bias b [h^-1].
        """
        t, y = as_float(t), as_float(y)
        if not math.isfinite(t):
            return self.X, self.bias
        if self.t is not None and self.started:
            dt = t - self.t
            if dt > self.max_gap:
                self.started = False  # too long without a sample: start again from the next valid one
                self.cov = self.P0.copy()
            elif dt > 0.0:
                self.predict(self.t, dt, as_float(D_prev))
        self._see(t)
        self.correct(y)
        return self.X, self.bias

    def _see(self, t: float) -> None:
        """The estimator's clock moves to t [h], never back."""
        if self.t is None or t > self.t:
            self.t = t

    def snapshot(self) -> dict:
        """A copy of the estimator's whole state, for :meth:`restore`."""
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}

    def restore(self, saved: dict, t: float) -> None:
        """Put back the state of :meth:`snapshot` after a failed update at t (the clock still moves to t).

        Parameters
        ----------
        saved : dict
            What :meth:`snapshot` returned before the update.
        t : float
            Time of the failed update [h]; its interval is not predicted again.
        """
        vars(self).update(saved)
        self._see(t)


def as_float(v: object) -> float:
    """``float(v)``, or nan where v is not a number (a bad reading, not an error).

    Parameters
    ----------
    v : object
        A reading.
    """
    try:
        return float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return math.nan


__all__ = ["FD_STEP", "HOLD_RATE", "SETTINGS", "XI_MAX", "XI_MIN", "BiasEKF", "as_float", "check_noise_fraction",
           "packed_of"]
