"""An adaptive economic MPC: the model's parameters estimated online with the state, and used by the NLP.

:class:`AdaptiveMPC` is :class:`pbrlab.optimal.mpc.EconomicMPC` (the same receding-horizon problem of
net production, multiple shooting with IPOPT, warm starts, safe holds, counters and pickling) whose
model is corrected online: the estimator (:class:`pbrlab.optimal.param_estimator.ParamEKF`, an
extended Kalman filter on (ln X, b, ln p), the growth bias b by default only for the simplified model)
estimates some of the model's parameters p with the state, and the NLP takes ln p as NLP parameters (the packed
model as CasADi expressions of them, :func:`~pbrlab.optimal.param_estimator.packed_symbolic`, in the
simulator's step :func:`~pbrlab.optimal.shooting.interval_function`): it is built once, and each solve
uses the latest good estimate. By default the simplified model (Table 2) adapts ``mu0`` and ``mu_r``,
the Takache model (Table 1) ``K`` and ``Phi``.

For the simplified model the growth rate is corrected as well by a first-order modifier in X (modifier
adaptation's output form): mu_model(X, q0; p) + b + b1 (X - X_c), the level b and the slope b1 states of
the estimator (random walks), X_c fixed (``estimator={"X_c": ...}``, default 0.3 kg m^-3). b1 enters the
NLP as a parameter beside ln p (and X_c), and the term b1 (X - X_c) is held over each interval at its
value at the interval's start X. The economic plan rests on the model's X-slope of productivity at the
operating point, which the parameters fitted to the growth level do not give for a model of the wrong
structure; b1 supplies it (``estimator={"slope": False}`` turns it off).

An estimate that is not finite or that leaves its box (``spread`` times the model's value either
way) is never used: the estimator puts back the last good parameters and counts an alarm
(:attr:`AdaptiveMPC.alarms`); the NLP never sees nan. No excitation is added: the light's day and
night and the MPC's own moves are what the parameters and b1 are learned from (the benchmark reports the
pump movement beside the non-adaptive MPC's).

Per sample :func:`pbrlab.simulate` records EconomicMPC's diagnostics, ``slope_est`` (b1 [h^-1
(kg m^-3)^-1], 0.0 without the modifier) and ``est_<name>`` per adapted parameter (in the unit of its
field). Units: t [h], X [kg m^-3], D [h^-1].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from ..control import Bounds, Sample
from ..models import GrowthModel
from ..reference import check_plant
from .estimator import SETTINGS
from .mpc import EconomicMPC
from .param_estimator import PARAM_SETTINGS, ParamEKF, check_adapt, packed_symbolic, params_of
from .shooting import interval_function

HORIZON = 24.0
"""Default prediction horizon [h] (the day/night light: a whole day)."""
EVERY = 5
"""Default re-solve period (a count of samples)."""
ESTIMATOR_SETTINGS = SETTINGS + PARAM_SETTINGS
"""The keyword settings of :class:`~pbrlab.optimal.param_estimator.ParamEKF` the ``estimator`` dict may give."""


class AdaptiveMPC(EconomicMPC):
    """Economic MPC whose model's parameters are estimated online with the state (module docstring).

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel
        The model it predicts with; its values of the adapted parameters are the estimator's prior.
    adapt : sequence of str, optional
        The parameters to estimate (default ``("mu0", "mu_r")`` for the simplified model, ``("K", "Phi")``
        for the Takache model); each a field of the model's parameters that is > 0 and nonnegative by
        its rule.
    light : callable or Scenario
        The light forecast q0(t) [µmol m^-2 s^-1] of t [h], vectorized, or a scenario (its ``light``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5).
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    horizon : float, optional
        Prediction horizon [h], a whole number of Ts (default :data:`HORIZON`).
    every : int, optional
        Re-solve every this many samples (default :data:`EVERY`).
    noise : float, optional
        Measurement noise the estimator assumes (a fraction of X; default ``config`` ``loop.noise``).
    end : float, optional
        Known end of the run [h] (default: always receding).
    n_sub, safe_D, max_iter, tol, time_limit
        As :class:`~pbrlab.optimal.mpc.EconomicMPC`'s.
    estimator : dict, optional
        Keyword settings of :class:`~pbrlab.optimal.param_estimator.ParamEKF` (:data:`ESTIMATOR_SETTINGS`;
        the modifier's: ``slope``, ``q_slope``, ``sd_slope0``, ``slope_max``, ``X_c``).

    Raises
    ------
    TypeError
        One line naming an argument of the wrong type.
    ValueError
        One line naming a bad argument, e.g. a parameter to adapt that the model lacks (with the
        names allowed).
    """

    estimator_settings = ESTIMATOR_SETTINGS
    ipopt_options = {"ipopt.honor_original_bounds": "yes"}  # IPOPT's moves within the bounds, not its relaxed ones
    estimator: ParamEKF

    def __init__(self, model: GrowthModel | None, *, adapt: Sequence[str] | None = None, light: Callable | object,
                 bounds: Bounds | None = None, Ts: float | None = None, horizon: float | None = None,
                 every: int | None = None, noise: float | None = None, end: float | None = None,
                 n_sub: int | None = None, safe_D: float | None = None, max_iter: int = 200, tol: float = 1e-8,
                 time_limit: float | None = None, estimator: dict | None = None) -> None:
        model, _ = check_plant(model, "model")
        self.base = params_of(model)
        self.names = check_adapt(self.base, adapt)
        self.diagnostics = EconomicMPC.diagnostics + ("slope_est",) + tuple(f"est_{n}" for n in self.names)
        super().__init__(light, model, Ts=Ts, horizon=HORIZON if horizon is None else horizon,
                         every=EVERY if every is None else every, bounds=bounds, n_sub=n_sub, end=end, noise=noise,
                         safe_D=safe_D, max_iter=max_iter, tol=tol, time_limit=time_limit, estimator=estimator)

    def _estimator(self, settings: dict) -> ParamEKF:
        return ParamEKF(self.model, self.light, adapt=self.names, h_max=self.Ts / self.n_sub, noise=self.noise,
                        **settings)

    def _intervals(self, xi: ca.MX, D: ca.MX, Q: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX]:
        """The intervals on the packed model whose adapted entries are exp of the NLP parameters ln p.

        With the modifier's slope the NLP parameters are (ln p, b1, X_c): b1 (X - X_c) is held over each
        interval at its value at the interval's start X, as the estimator holds it over its steps.
        """
        p = len(self.names)
        th = ca.SX.sym("theta", p)
        P = packed_symbolic(self.base, {n: ca.exp(th[i]) for i, n in enumerate(self.names)})
        Phi = interval_function(P, self.n_sub, self.Ts / self.n_sub, theta=th).map(self.N)
        slope = self.estimator.with_slope
        theta = ca.MX.sym("theta", p + 2 * slope)
        if slope:
            D = D - theta[p] * (ca.exp(xi) - theta[p + 1])
        ends, area = Phi(xi, D, Q, ca.repmat(theta[:p], 1, self.N))
        return ends, area, theta

    def _extra_values(self) -> np.ndarray:
        if self.estimator.with_slope:
            return np.concatenate([self._theta, [self._slope, self.estimator.X_c]])
        return self._theta

    def reset(self) -> None:
        """Forget the estimates (back to the model's parameters), the plan and the counters (as at t = 0)."""
        super().reset()
        self._theta = self.estimator.good.copy()
        self._slope = 0.0
        self.slope_est = math.nan
        self.P_model = self.estimator.packed(self._theta)
        for n in self.names:
            setattr(self, f"est_{n}", math.nan)

    @property
    def estimates(self) -> dict[str, float]:
        """The current estimate of each adapted parameter (in the unit of its field)."""
        return self.estimator.estimates

    @property
    def alarms(self) -> int:
        """Updates whose parameter estimate was not finite or left its box (the last good one was kept)."""
        return self.estimator.alarms

    def _solve(self, t: float, xi0: float, b: float) -> float | None:
        good = self.estimator.good
        if np.all(np.isfinite(good)):  # always so (ParamEKF keeps its last good estimate); a guard
            self._theta = good.copy()
            self.P_model = self.estimator.packed(self._theta)
        self._slope = self.estimator.slope if math.isfinite(self.estimator.slope) else 0.0
        return super()._solve(t, xi0, b)

    def step(self, sample: Sample) -> float:
        """Estimate state and parameters, re-solve if due, and return D [h^-1] for [t, t + Ts) (never raises).

        Parameters
        ----------
        sample : Sample
            The measurement: t [h], y [kg m^-3]; ``u_prev`` [h^-1] if the pump reports it.
        """
        D = super().step(sample)
        self.slope_est = self.estimator.slope
        for n, v in self.estimator.estimates.items():
            setattr(self, f"est_{n}", v)
        return D


__all__ = ["ESTIMATOR_SETTINGS", "EVERY", "HORIZON", "AdaptiveMPC"]
