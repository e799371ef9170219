"""The model's prediction of an experiment as a CasADi function of the fitted parameters.

:func:`predictor` writes ln X at the samples of one experiment as a function of the named parameters
(in fit coordinates), the initial state and the inputs held over each interval: the simulator's step
(:func:`pbrlab.optimal.shooting.interval_function`, the RK4-in-ln-X stages and substeps of
:func:`pbrlab.models.flow.advance`) on a packed plant whose named entries are symbols. The packed
layout is :func:`pbrlab.models.kernels.pack`'s: each field at its entry, the derived products of
:data:`pbrlab.models.kernels.DERIVED` formed from the same functions, on the symbols. CasADi then gives
exact derivatives: :func:`sensitivities` returns d ln X / d(theta, ln X0).

Fit coordinates: ln p for a parameter whose field is nonnegative (:func:`transform` ``"log"``), p itself
otherwise (the optics fit coefficients, which may be negative). Units: X [kg m^-3], D [h^-1],
q0 [µmol m^-2 s^-1], Ts [h]; each parameter in the unit of its field.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Sequence

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..models import PlantParams, SimplifiedParams
from ..optimal.param_estimator import log_field
from ..optimal.param_estimator import packed_symbolic as symbolic_pack
from ..optimal.shooting import MAX_NLP_SUBSTEPS, interval_function
from ..sampling import default_n_sub
from .experiment import MAX_SAMPLES

Params = PlantParams | SimplifiedParams

MODELS: dict[str, type] = {"takache": PlantParams, "simplified": SimplifiedParams}
"""Model name -> its parameter dataclass."""
FITTABLE: dict[str, tuple[str, ...]] = {m: tuple(f.name for f in dataclasses.fields(cls)) for m, cls in MODELS.items()}
"""Model name -> the fields of its parameter dataclass a fit may estimate (every field, in the dataclass' order)."""
HELD = types.SimpleNamespace(piecewise_constant=True)
"""The light of a fit as :func:`pbrlab.sampling.default_n_sub` reads it: held over each interval."""


def check_model(model: object) -> str:
    """``model`` as a model name; TypeError unless a string, ValueError unless a key of :data:`FITTABLE`.

    Parameters
    ----------
    model : str
        ``"takache"`` (Table 1) or ``"simplified"`` (Table 2).
    """
    if not isinstance(model, str):
        raise TypeError(f"model must be one of {', '.join(FITTABLE)}, got {checks.show(model)}")
    if model not in FITTABLE:
        raise ValueError(f"unknown model {model!r}; choose from {', '.join(FITTABLE)}")
    return model


def check_names(model: str, names: object) -> tuple[str, ...]:
    """The parameter names as a tuple; ValueError naming an unknown (with the model's names) or a repeated one.

    Parameters
    ----------
    model : str
        A key of :data:`FITTABLE`.
    names : sequence of str
        Fields of the model's parameter dataclass.
    """
    model = check_model(model)
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise TypeError(f"params must be a sequence of parameter names, got {checks.show(names)}")
    out = []
    for name in names:
        if not isinstance(name, str):
            raise TypeError(f"params must be parameter names (strings), got {checks.show(name)}")
        if name not in FITTABLE[model]:
            raise ValueError(f"unknown parameter {name!r} of the {model} model; it has {', '.join(FITTABLE[model])}")
        if name in out:
            raise ValueError(f"parameter {name!r} is named twice in params")
        out.append(name)
    return tuple(out)


def check_base(model: str, base: object) -> Params:
    """``base`` (default Table 1 / Table 2) if it is the model's parameter dataclass; TypeError otherwise.

    Parameters
    ----------
    model : str
        A key of :data:`FITTABLE`.
    base : PlantParams or SimplifiedParams, optional
        The values of every parameter not fitted.
    """
    cls = MODELS[check_model(model)]
    if base is None:
        return cls()
    if type(base) is not cls:
        raise TypeError(f"base must be a {cls.__name__} for the {model} model, got {checks.show(base)}")
    return base  # type: ignore[return-value]  # type(base) is cls, one of the two parameter classes


def transform(model: str, name: str) -> str:
    """The fit coordinate of a parameter: ``"log"`` (ln p) where its field is nonnegative, else ``"identity"``.

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    name : str
        A field of the model's parameter dataclass (:data:`FITTABLE`).
    """
    check_names(model, [name])
    return "log" if log_field(MODELS[model], name) else "identity"


def to_fit(model: str, names: Sequence[str], values: Sequence[float]) -> NDArray[np.float64]:
    """Natural values (each in its field's unit) -> fit coordinates, shape (p,); ValueError for a log one <= 0.

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    names : sequence of str
        The parameters.
    values : sequence of float
        Their values, each in the unit of its field.
    """
    out = []
    for name, v in zip(names, values, strict=True):
        if transform(model, name) == "log":
            v = checks.positive(name, v)
            out.append(math.log(v))
        else:
            out.append(checks.real(name, v))
    return np.array(out, dtype=float)


def to_natural(model: str, names: Sequence[str], theta: ArrayLike) -> NDArray[np.float64]:
    """Fit coordinates -> natural values (each in its field's unit), shape (p,).

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    names : sequence of str
        The parameters.
    theta : array_like, shape (p,)
        Their fit coordinates (dimensionless for a log one, the field's unit otherwise).
    """
    theta = np.asarray(theta, dtype=float).reshape(-1)
    return np.array([math.exp(t) if transform(model, n) == "log" else float(t) for n, t in zip(names, theta,
                                                                                               strict=True)])


def packed_symbolic(model: str, names: Sequence[str], base: Params, theta: ca.SX) -> ca.SX:
    """The packed layout of :func:`pbrlab.models.kernels.pack` with the named fields as functions of ``theta``.

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    names : sequence of str
        The parameters that ``theta`` holds, in fit coordinates (:func:`transform`).
    base : PlantParams or SimplifiedParams
        The value of every other field.
    theta : casadi.SX, shape (p, 1)
        The symbols (dimensionless or in the field's unit, :func:`transform`).

    Returns
    -------
    casadi.SX, shape (NPACK, 1)
    """
    return symbolic_pack(base, {name: ca.exp(theta[i]) if transform(model, name) == "log" else theta[i]
                                for i, name in enumerate(names)})


def substeps(Ts: float, n_sub: int | None = None) -> int:
    """RK4 substeps per interval: ``n_sub`` checked, or the simulator's default under light held over each interval.

    Parameters
    ----------
    Ts : float
        Sampling period [h], > 0.
    n_sub : int, optional
        A count, 1 to :data:`~pbrlab.optimal.shooting.MAX_NLP_SUBSTEPS` (default
        :func:`pbrlab.sampling.default_n_sub`: substeps of at most ``sampling.h_max_step``).
    """
    if n_sub is None:
        n_sub = default_n_sub(HELD, Ts)
    return checks.integer("n_sub", n_sub, low=1, high=MAX_NLP_SUBSTEPS)


def step_function(model: str, names: Sequence[str], base: Params, Ts: float, n_sub: int) -> ca.Function:
    """One sample interval of the simulator's step, ``step(xi, D, q0, theta) -> xi_next`` (SX), light held.

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    names : sequence of str
        The parameters ``theta`` holds, p of them (fit coordinates, :func:`transform`).
    base : PlantParams or SimplifiedParams
        Every other parameter.
    Ts : float
        Sampling period [h], > 0.
    n_sub : int
        RK4 substeps per interval (a count).

    Returns
    -------
    casadi.Function
        xi = ln X [ln kg m^-3] at the interval's start, D [h^-1] and q0 [µmol m^-2 s^-1] held over it,
        theta (p,) -> ln X at its end: :func:`pbrlab.optimal.shooting.interval_function` on the symbolic plant.
    """
    th = ca.SX.sym("theta", len(names))
    Phi = interval_function(packed_symbolic(model, names, base, th), n_sub, Ts / n_sub, theta=th)
    xi, D, q = ca.SX.sym("xi"), ca.SX.sym("D"), ca.SX.sym("q0")
    out = ca.cse(Phi(xi, D, ca.repmat(q, 2 * n_sub + 1, 1), th)[0])  # the light's terms once per stage light
    return ca.Function("step", [xi, D, q, th], [out], ["xi", "D", "q0", "theta"], ["xi_next"])


def predictor(model: str, names: Sequence[str], base: Params, Ts: float, n: int,
              n_sub: int | None = None) -> ca.Function:
    """ln X at the n + 1 samples of an experiment as a CasADi Function ``predict`` of the parameters.

    Parameters
    ----------
    model : str
        ``"takache"`` (Table 1) or ``"simplified"`` (Table 2).
    names : sequence of str
        The parameters ``theta`` holds (:data:`FITTABLE`), p of them, each once.
    base : PlantParams or SimplifiedParams
        The value of every parameter not named (each in its field's unit).
    Ts : float
        Sampling period [h], finite and > 0.
    n : int
        Intervals (a count, 1 to :data:`pbrlab.fit.experiment.MAX_SAMPLES`).
    n_sub : int, optional
        RK4 substeps per interval (a count, 1 to :data:`~pbrlab.optimal.shooting.MAX_NLP_SUBSTEPS`); default
        the simulator's under light held over each interval (:func:`pbrlab.sampling.default_n_sub`:
        substeps of at most ``sampling.h_max_step``).

    Returns
    -------
    casadi.Function
        ``predict(theta, lnX0, D, q0) -> lnX``: theta (p,) in fit coordinates (:func:`transform`), lnX0 (1,)
        [ln kg m^-3], D (n,) [h^-1] and q0 (n,) [µmol m^-2 s^-1] held over each interval; lnX (n+1,)
        [ln kg m^-3], lnX[0] = lnX0.
    """
    names = check_names(model, names)
    base = check_base(model, base)
    Ts = checks.positive("Ts", Ts, "h")
    n = checks.integer("n", n, low=1, high=MAX_SAMPLES)
    n_sub = substeps(Ts, n_sub)
    p = len(names)
    roll = step_function(model, names, base, Ts, n_sub).mapaccum("roll", n)
    theta, lnX0 = ca.MX.sym("theta", p), ca.MX.sym("lnX0")
    Dm, qm = ca.MX.sym("D", n), ca.MX.sym("q0", n)
    ends = roll(lnX0, Dm.T, qm.T, ca.repmat(theta, 1, n))
    return ca.Function("predict", [theta, lnX0, Dm, qm], [ca.vertcat(lnX0, ends.T)],
                       ["theta", "lnX0", "D", "q0"], ["lnX"])


def _inputs(f: ca.Function, theta: ArrayLike, lnX0: float, D: ArrayLike, q0: ArrayLike) -> list[np.ndarray]:
    if not isinstance(f, ca.Function) or f.name_in() != ["theta", "lnX0", "D", "q0"]:
        raise TypeError(f"f must be a predictor (pbrlab.fit.predictor), got {checks.show(f)}")
    p, n = f.size1_in(0), f.size1_in(2)
    theta = checks.reals("theta", np.reshape(theta, -1) if np.ndim(theta) else [theta], shape=(p,))
    lnX0 = checks.real("lnX0", lnX0, "ln kg m^-3")
    D = checks.reals("D", D, "h^-1", low=0.0, shape=(n,))
    q0 = checks.reals("q0", q0, "µmol m^-2 s^-1", low=0.0, shape=(n,))
    return [theta, np.array([lnX0]), D, q0]


def sensitivities(f: ca.Function, theta: ArrayLike, lnX0: float, D: ArrayLike,
                  q0: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ln X and its exact derivatives d ln X / d(theta, ln X0) at one point, numeric.

    Parameters
    ----------
    f : casadi.Function
        A :func:`predictor`.
    theta : array_like, shape (p,)
        Parameters in fit coordinates (dimensionless for a log one, else the field's unit).
    lnX0 : float
        ln of the initial biomass [ln kg m^-3].
    D : array_like, shape (n,)
        Dilution rate held over each interval [h^-1].
    q0 : array_like, shape (n,)
        Incident light held over each interval [µmol m^-2 s^-1].

    Returns
    -------
    lnX : ndarray, shape (n + 1,)
        [ln kg m^-3].
    J : ndarray, shape (n + 1, p + 1)
        d lnX / d theta (columns 0..p-1) and d lnX / d lnX0 (column p), dimensionless (per unit of a
        non-log parameter).
    """
    args = _inputs(f, theta, lnX0, D, q0)
    jac = f.factory("sens", ["theta", "lnX0", "D", "q0"], ["lnX", "jac:lnX:theta", "jac:lnX:lnX0"])
    lnX, Jt, J0 = jac(*args)
    return np.array(lnX).ravel(), np.hstack([np.array(Jt), np.array(J0)])


__all__ = ["FITTABLE", "MODELS", "check_base", "check_model", "check_names", "packed_symbolic", "predictor",
           "sensitivities", "step_function", "substeps", "to_fit", "to_natural", "transform"]
