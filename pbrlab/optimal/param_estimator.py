"""A joint state and parameter estimator for the adaptive MPC: an extended Kalman filter on (ln X, ln theta).

The filter's state is z = (xi, b, b1, th_1..th_p): xi = ln X [ln kg m^-3], an additive growth bias b
[h^-1] as :class:`~pbrlab.optimal.estimator.BiasEKF`'s (by default only for the simplified model,
:data:`DEFAULT_BIAS`), the slope b1 [h^-1 (kg m^-3)^-1] of a first-order modifier in X (with the bias, by
default for the simplified model, :data:`DEFAULT_SLOPE`) and th_j = ln p_j, the logarithm of p of the
model's parameters (each in the unit of its field); b, b1 and th follow random walks:

    d xi / dt = mu(X, q0(t); p) + b + b1 (X - X_c) - D,    d b / dt = w_b,    d b1 / dt = w_1,    d th_j / dt = w_j.

The modifier b + b1 (X - X_c) is modifier adaptation's first-order correction (Marchetti, Chachuat and
Bonvin's output form) of the model's growth rate: b its level at X_c, b1 its X-slope. The economic plan
rests on the X-slope of productivity at the operating point, which fitting the parameters to the growth
level does not find for a model of the wrong structure (the simplified model); b1 is learned from X's
own movement over the day under the MPC's plan (no dither is added). Over one step of the prediction
the modifier is held at its value at the step's start X (the MPC's NLP holds it so over each interval).

The bias and b1 take the part of the model's error that no parameter explains: without the slope b walks
fast (``q_b`` :data:`Q_B` against ``q_theta`` 1e-4 h^-1 on ln p), with it slower (:data:`Q_B_SLOPE`).

The prediction over an interval is the simulator's own step (:func:`pbrlab.models.flow.flow`, RK4 in
ln X) on the model packed at the current p (:func:`pbrlab.models.kernels.pack`, the one reader of the
parameter dataclasses, derived products included); its Jacobian in z is a central difference of that
step (step :data:`~pbrlab.optimal.estimator.FD_STEP`), as :class:`~pbrlab.optimal.estimator.BiasEKF`'s.
The measurement update, the gate, re-acquisition and the clock are BiasEKF's (this class is one); a
re-acquisition restarts ln X from the measurement and keeps the parameters it has learned.

The parameters are held within a box of ``spread`` times their prior either way. An estimate that is
not finite, or that reaches the box (a divergence: the data ask for a model the box calls
implausible), is not used: the filter puts back the last good parameters with their prior
covariance and counts an ``alarm``; :attr:`ParamEKF.good` (what the MPC reads) is always finite.

:func:`packed_symbolic` is the packed layout with some fields as CasADi expressions: the MPC's NLP
takes the parameters as NLP parameters through it (and :mod:`pbrlab.fit.predict` builds its
predictor on it). Units: t [h], X and y [kg m^-3], D [h^-1].
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from .. import checks
from ..models import X_MAX, PlantParams, SimplifiedParams
from ..models import kernels as K
from ..models.flow import flow
from ..reference import check_plant
from .estimator import XI_MAX, XI_MIN, BiasEKF
from .problem import X_LOW

Params = PlantParams | SimplifiedParams

DEFAULT_ADAPT: dict[type, tuple[str, ...]] = {SimplifiedParams: ("mu0", "mu_r"), PlantParams: ("K", "Phi")}
"""The parameters adapted by default, by the model's parameter class."""
DEFAULT_BIAS: dict[type, bool] = {SimplifiedParams: True, PlantParams: False}
"""Whether the filter estimates an additive growth bias by default, by the model's parameter class: the
simplified model's structure is not the plant's (an error no parameter explains), the Takache model's is."""
DEFAULT_SLOPE: dict[type, bool] = {SimplifiedParams: True, PlantParams: False}
"""Whether the filter estimates the modifier's slope b1 in X by default (with the bias), by the model's parameter
class: the simplified model's X-slope of growth is not the plant's (the economic plan needs it right)."""
Q_B = 1e-3
"""Default process noise intensity on the bias b without the slope [h^-3]."""
Q_B_SLOPE = 1e-4
"""Default process noise intensity on the bias b with the slope [h^-3]: slower, so that b and b1 take what the
adapted parameters do not, and the parameters the light-dependent part (the simplified model at mu0 = 0.07:
96.2 % of the optimum at 1e-3, 99.4 % at 1e-4, 99.5 % at 2e-5, mean of 4 seeds of the benchmark)."""
PARAM_SETTINGS = ("bias", "q_theta", "sd_theta0", "spread", "slope", "q_slope", "sd_slope0", "slope_max", "X_c")
"""The keyword settings of :class:`ParamEKF` besides BiasEKF's (less its bias settings)."""
_LAYOUT = {PlantParams: (K.TAKACHE, K.PLANT_INDEX), SimplifiedParams: (K.SIMPLIFIED, K.SIMPLIFIED_INDEX)}


def log_field(cls: type, name: str) -> bool:
    """Whether field ``name`` of the parameter class ``cls`` is nonnegative by its rule (then estimated in ln p).

    Parameters
    ----------
    cls : type
        :class:`~pbrlab.models.PlantParams` or :class:`~pbrlab.models.SimplifiedParams`.
    name : str
        One of its fields.
    """
    field = next(f for f in dataclasses.fields(cls) if f.name == name)
    low = field.metadata["rule"].get("low")
    return low is not None and low >= 0.0


def packed_symbolic(base: Params, values: dict[str, Any]) -> ca.SX:
    """The packed layout of :func:`pbrlab.models.kernels.pack` with the fields of ``values`` as expressions.

    The derived products of :data:`pbrlab.models.kernels.DERIVED` are formed by the same functions, on
    the expressions.

    Parameters
    ----------
    base : PlantParams or SimplifiedParams
        The value of every field not in ``values``.
    values : dict of str to casadi.SX
        Field name -> its expression (in the unit of the field).

    Returns
    -------
    casadi.SX, shape (NPACK, 1)
    """
    kind, index = _LAYOUT[type(base)]
    fields: dict[str, object] = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    fields.update(values)
    view = types.SimpleNamespace(**fields)
    for name, fn in K.DERIVED[type(base)].items():
        fields[name] = fn(view)
    entries: list[Any] = [0.0] * K.NPACK
    entries[0] = kind
    for name, i in index.items():
        entries[i] = fields[name]
    return ca.vertcat(*entries)


def params_of(model: object) -> Params:
    """The parameters of a built-in model (TypeError for any other, :func:`pbrlab.reference.check_plant`).

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel, optional
        The model (None: Table 1).
    """
    return check_plant(model, "model")[0].params  # type: ignore[attr-defined]  # a PackedModel: it has params


#: The parameters it makes sense to estimate on line, per model: the kinetic and optical ones of Table 1
#: (b, K, K_R, Phi, J_resp, rho_m) and Table 2 (mu0, mu_r, alpha_hat, Ea_hat, K_I, K_II). Not the geometry (L),
#: the constants (M_x, a molar mass; nu_O2X, a stoichiometric coefficient), the fit's validity range
#: (q0_fit_min, q0_fit_max), nor the signed coefficients of the Ea/Es laws (ln p is undefined for them).
ESTIMABLE: dict[type, tuple[str, ...]] = {
    PlantParams: ("b", "K", "K_R", "Phi", "J_resp", "rho_m"),
    SimplifiedParams: ("mu0", "mu_r", "alpha_hat", "Ea_hat", "K_I", "K_II"),
}


def adaptable(params: Params) -> tuple[str, ...]:
    """The fields of ``params`` that may be adapted: in :data:`ESTIMABLE`, nonnegative by rule, > 0 here.

    Parameters
    ----------
    params : PlantParams or SimplifiedParams
        The model's parameters.
    """
    return tuple(n for n in ESTIMABLE[type(params)]
                 if log_field(type(params), n) and getattr(params, n) > 0.0)


def check_adapt(params: Params, adapt: object) -> tuple[str, ...]:
    """The names to adapt as a tuple of str (None: :data:`DEFAULT_ADAPT`); ValueError naming one not allowed.

    Parameters
    ----------
    params : PlantParams or SimplifiedParams
        The model's parameters.
    adapt : sequence of str or 1-d numpy array of str, optional
        Names among :func:`adaptable`, each once, at least one (not one str, not bytes).
    """
    allowed = adaptable(params)
    if adapt is None:
        return DEFAULT_ADAPT[type(params)]
    if isinstance(adapt, (bytes, bytearray)):
        raise TypeError(f"adapt must be a sequence of parameter names (str), not bytes; allowed: {', '.join(allowed)}")
    if isinstance(adapt, np.ndarray):
        if adapt.ndim != 1 or adapt.dtype.kind != "U":
            raise TypeError(f"adapt as an array must be 1-d of str, got dtype {adapt.dtype} and shape {adapt.shape}")
        adapt = adapt.tolist()
    if isinstance(adapt, str) or not isinstance(adapt, Sequence):
        raise TypeError(f"adapt must be a sequence of parameter names, got {checks.show(adapt)}")
    if not adapt:
        raise ValueError(f"adapt must name at least one parameter; allowed: {', '.join(allowed)}")
    out: list[str] = []
    for name in adapt:
        if not isinstance(name, str):
            raise TypeError(f"adapt must hold parameter names (strings), got {checks.show(name)}")
        name = str(name)  # np.str_ -> str
        if name not in allowed:
            raise ValueError(f"adapt: the {type(params).__name__} model has no adaptable parameter {name!r}; "
                             f"allowed: {', '.join(allowed)}")
        if name in out:
            raise ValueError(f"adapt names {name!r} twice")
        out.append(name)
    return tuple(out)


class ParamEKF(BiasEKF):
    """Extended Kalman filter on (ln X, ln p) of a model and a known light (module docstring).

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel
        The model it predicts with; its values of the adapted parameters are the prior.
    light : callable
        q0(t) [µmol m^-2 s^-1] of t [h], vectorized.
    adapt : sequence of str, optional
        The parameters to estimate (:func:`check_adapt`; default :data:`DEFAULT_ADAPT`).
    h_max, noise, q_xi, sd_xi0, sd_b0, b_max, X0, gate, max_rejects, max_gap
        As :class:`~pbrlab.optimal.estimator.BiasEKF`'s (sd_b0 and b_max [h^-1]).
    q_b : float, optional
        Process noise intensity on the bias [h^-3] (default :data:`Q_B_SLOPE` with the slope, else :data:`Q_B`).
    bias : bool, optional
        Estimate the additive growth bias b as well (default :data:`DEFAULT_BIAS`: for the simplified model).
    q_theta : float
        Process noise intensity on each ln p [h^-1] (variance per hour).
    sd_theta0 : float
        Prior standard deviation of each ln p (dimensionless).
    spread : float
        Each p is held within [prior / spread, prior spread] (dimensionless, > 1).
    slope : bool, optional
        Estimate the modifier's slope b1 in X as well (needs the bias): the model's growth rate reads
        mu + b + b1 (X - X_c) (module docstring; default :data:`DEFAULT_SLOPE` where the bias is estimated).
    q_slope : float
        Process noise intensity on b1 [h^-3 (kg m^-3)^-2] (variance of b1 per hour).
    sd_slope0 : float
        Prior standard deviation of b1 [h^-1 (kg m^-3)^-1].
    slope_max : float
        |b1| is held at most this [h^-1 (kg m^-3)^-1].
    X_c : float
        The centre of the modifier [kg m^-3]: b is the correction of the growth rate at X = X_c.
    """

    def __init__(self, model: Any, light: Callable, *, adapt: Sequence[str] | None = None, h_max: float | None = None,
                 noise: float | None = None, q_xi: float = 1e-6, q_b: float | None = None, sd_xi0: float = 0.1,
                 sd_b0: float = 0.02, b_max: float = 0.2, X0: float = 0.2, gate: float = 6.0, max_rejects: int = 5,
                 max_gap: float = 24.0, bias: bool | None = None, q_theta: float = 1e-4, sd_theta0: float = 0.5,
                 spread: float = 6.0, slope: bool | None = None, q_slope: float = 1e-4, sd_slope0: float = 0.2,
                 slope_max: float = 2.0, X_c: float = 0.3) -> None:
        self.params: Params = params_of(model)
        self.names = check_adapt(self.params, adapt)
        self.with_bias = DEFAULT_BIAS[type(self.params)] if bias is None else checks.flag("bias", bias)
        if slope is None:
            self.with_slope = DEFAULT_SLOPE[type(self.params)] and self.with_bias
        else:
            self.with_slope = checks.flag("slope", slope)
        if self.with_slope and not self.with_bias:
            raise ValueError("slope=True needs bias=True (the modifier is b + b1 (X - X_c))")
        if q_b is None:
            q_b = Q_B_SLOPE if self.with_slope else Q_B
        self.q_slope = checks.positive("q_slope", q_slope, "h^-3 (kg m^-3)^-2")
        self.sd_slope0 = checks.positive("sd_slope0", sd_slope0, "h^-1 (kg m^-3)^-1")
        self.slope_max = checks.positive("slope_max", slope_max, "h^-1 (kg m^-3)^-1")
        self.X_c = checks.real("X_c", X_c, "kg m^-3", low=X_LOW, high=X_MAX)
        self.q_theta = checks.positive("q_theta", q_theta, "h^-1")
        self.sd_theta0 = checks.positive("sd_theta0", sd_theta0)
        self.spread = checks.real("spread", spread, low=1.0, low_open=True)
        self.prior = np.log([getattr(self.params, n) for n in self.names])
        self._k = 1 + self.with_bias + self.with_slope  # where ln p starts in z
        super().__init__(model, light, h_max=h_max, noise=noise, q_xi=q_xi, q_b=q_b, sd_xi0=sd_xi0, sd_b0=sd_b0,
                         b_max=b_max, X0=X0, gate=gate, max_rejects=max_rejects, max_gap=max_gap)
        p = len(self.names)
        head = [self.P0[0, 0], self.P0[1, 1], self.sd_slope0 ** 2][: self._k]
        self.P0 = np.diag([*head, *([self.sd_theta0 ** 2] * p)])
        self._q = np.array([self.q_xi, self.q_b, self.q_slope][: self._k] + [self.q_theta] * p)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the prior parameters, no estimate of X until the next :meth:`update`."""
        super().reset()
        self.z = np.concatenate([[math.log(self.X0)], [0.0] * (self._k - 1), self.prior])
        self.cov = self.P0.copy()
        self.good = self.prior.copy()
        self.alarms = 0

    @property
    def bias(self) -> float:
        """Estimate of the additive growth bias b [h^-1] (0.0 without one: ``bias=False``)."""
        return float(self.z[1]) if self.with_bias else 0.0

    @property
    def slope(self) -> float:
        """Estimate of the modifier's slope b1 in X [h^-1 (kg m^-3)^-1] (0.0 without one: ``slope=False``)."""
        return float(self.z[2]) if self.with_slope else 0.0

    @property
    def estimates(self) -> dict[str, float]:
        """The last good estimate of each adapted parameter (in the unit of its field); at the prior, the model's
        exact value (not exp(ln p), which may differ in the last bit)."""
        return {n: getattr(self.params, n) if v == p0 else math.exp(v)
                for n, v, p0 in zip(self.names, self.good, self.prior, strict=True)}

    def packed(self, theta: np.ndarray) -> np.ndarray:
        """The packed model at ln p = ``theta`` (shape (p,)), every other field as the model's.

        Parameters
        ----------
        theta : ndarray, shape (p,)
            ln of the adapted parameters (each in the unit of its field).
        """
        values = {n: math.exp(float(v)) for n, v in zip(self.names, theta, strict=True)}
        return K.pack(dataclasses.replace(self.params, **values))  # type: ignore[arg-type]  # fields of params

    def _step_at(self, z: np.ndarray, D: float, q: np.ndarray, h: float) -> float:
        b = z[1] if self.with_bias else 0.0
        if self.with_slope:  # the modifier held at its value at the start of the step
            b += z[2] * (math.exp(z[0]) - self.X_c)
        return math.log(max(flow(math.exp(z[0]), D - b, q, h, self.packed(z[self._k:])), 1e-300))

    def _noise_rates(self) -> np.ndarray:
        return self._q

    def _start(self, xi: float) -> None:
        k = self._k
        finite = bool(np.all(np.isfinite(self.z[k:])))
        self.alarms += not finite  # a restart from a non-finite estimate: the last good one
        theta = self.z[k:] if finite else self.good
        cov = self.cov[k:, k:] if np.all(np.isfinite(self.cov)) else self.P0[k:, k:]
        self.z = np.concatenate([[xi], [0.0] * (k - 1), theta])
        self.cov = self.P0.copy()
        self.cov[k:, k:] = cov
        self.rejects = 0
        self.started = True

    def _bound(self, z: np.ndarray) -> np.ndarray:
        span = math.log(self.spread)
        out = np.array(z, dtype=float)
        out[0] = min(max(z[0], XI_MIN), XI_MAX)
        if self.with_bias:
            out[1] = min(max(z[1], -self.b_max), self.b_max)
        if self.with_slope:
            out[2] = min(max(z[2], -self.slope_max), self.slope_max)
        out[self._k:] = np.clip(z[self._k:], self.prior - span, self.prior + span)
        return out

    def update(self, t: float, y: float, D_prev: float) -> tuple[float, float]:
        """BiasEKF's update, then the check of the parameters (module docstring): the bias is 0.0.

        Parameters
        ----------
        t : float
            Time of the sample [h].
        y : float
            Measured biomass [kg m^-3].
        D_prev : float
            Dilution rate held since the previous update [h^-1].

        Returns
        -------
        tuple of float
            Estimates of X [kg m^-3] and the bias, 0.0 [h^-1].
        """
        super().update(t, y, D_prev)
        k = self._k
        th = self.z[k:]
        span = math.log(self.spread) * (1.0 - 1e-9)
        if np.all(np.isfinite(self.z)) and np.all(np.isfinite(self.cov)) and np.all(np.abs(th - self.prior) < span):
            self.good = th.copy()
        else:  # hold the last good parameters, restart their covariance (and the bias) from the prior
            self.alarms += 1
            xi = self.z[0] if math.isfinite(self.z[0]) else math.log(self.X0)
            cov_xi = self.cov[0, 0] if math.isfinite(self.cov[0, 0]) else self.P0[0, 0]
            self.z = np.concatenate([[xi], [0.0] * (k - 1), self.good])
            self.cov = self.P0.copy()
            self.cov[0, 0] = cov_xi
        return self.X, self.bias


__all__ = ["DEFAULT_ADAPT", "DEFAULT_BIAS", "DEFAULT_SLOPE", "PARAM_SETTINGS", "Q_B", "Q_B_SLOPE", "ParamEKF",
           "adaptable", "check_adapt", "log_field", "packed_symbolic", "params_of"]
