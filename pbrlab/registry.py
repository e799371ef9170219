"""Controller kinds, their default tunings with units, and the run-level rules: the one table.

The command line, the batch engine, the sweep specs, the studies and the benchmarks all
read this module; none of them writes a default, a unit or a range of its own.

* :data:`KINDS`: ``"model-based"`` (:class:`~pbrlab.control.LinearizingController` on a
  :class:`~pbrlab.models.SimplifiedModel`), ``"model-free"``
  (:class:`~pbrlab.control.ModelFreeController`), ``"pi"`` (:class:`~pbrlab.control.PIController`).
* :data:`TUNINGS`: each tuning's default, unit and rule.
* :func:`check_noise`, :func:`check_seed`: the one rule for the measurement noise and
  the noise seed of a run, wherever a run is described.
* :func:`unit`: the unit of any run column (tunings, ``plant.<field>``, ``model.<field>``,
  ``noise``, ``X0``), read from :data:`TUNINGS` and the parameter dataclasses' field metadata.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .control import Bounds, Controller, LinearizingController, ModelFreeController, PIController
from .control.base import check_nonzero, check_positive
from .models import PlantParams, SimplifiedModel, SimplifiedParams


@dataclass(frozen=True)
class Tuning:
    """One tuning parameter of a controller kind.

    Attributes
    ----------
    name : str
        Column and keyword name (``lam``, ``a``, ``Kp``, ``tau``, ``tau_c``).
    default : float
        The paper's value, in [unit] (``a``: its sign corrected, see :mod:`pbrlab.control.model_free`).
    unit : str
        Unit of the value.
    rule : {"positive", "nonzero"}
        What a value must be besides finite.
    flag : str
        Command-line flag.
    description : str
        What the tuning does.
    """

    name: str
    default: float
    unit: str
    rule: str
    flag: str
    description: str

    def check(self, value: Any) -> float:
        """Return ``value`` as a float; ValueError naming the tuning unless it obeys the rule.

        Parameters
        ----------
        value : float
            The value, in the tuning's unit [see ``unit``].
        """
        return (check_positive if self.rule == "positive" else check_nonzero)(self.name, value, self.unit)


TUNINGS: dict[str, Tuning] = {t.name: t for t in (
    Tuning("lam", 1.0, "h^-1", "positive", "--lambda", "error decay rate of the model-based law"),
    Tuning("a", -0.2, "kg m^-3", "nonzero", "--a",
           "input gain of the iP's ultra-local model, kg m^-3 h^-1 per h^-1 of D"),
    Tuning("Kp", 5.0, "h^-1", "positive", "--Kp", "proportional gain of the iP"),
    Tuning("tau", 1.5, "h", "positive", "--tau", "estimation window of the iP (a whole number >= 2 of Ts)"),
    Tuning("tau_c", 1.0, "h", "positive", "--tau-c", "closed-loop time constant of the PI (SIMC)"),
)}
"""Every tuning of every kind, with its default and unit."""


@dataclass(frozen=True)
class ControllerKind:
    """A built-in controller design.

    Attributes
    ----------
    name : str
        ``"model-based"``, ``"model-free"`` or ``"pi"``.
    code : int
        Its code in the compiled engine (dimensionless).
    tunings : tuple of str
        Names in :data:`TUNINGS`, in row order.
    cls : type
        The controller class.
    description : str
        What the design is.
    """

    name: str
    code: int
    tunings: tuple[str, ...]
    cls: type
    description: str

    def defaults(self) -> dict[str, float]:
        """Default tunings of this kind."""
        return {k: TUNINGS[k].default for k in self.tunings}

    def make(self, *, Ts: float = 0.1, bounds: Bounds | None = None, model: SimplifiedModel | None = None,
             **tunings: float) -> Controller:
        """A controller of this kind; tunings not given take their defaults.

        Parameters
        ----------
        Ts : float
            Sampling period [h] (model-free and PI).
        bounds : Bounds, optional
            Actuator bounds [h^-1].
        model : SimplifiedModel, optional
            Growth model of the model-based law (Table 2 by default).
        **tunings : float
            Values for names of :attr:`tunings`, each in its unit [see :data:`TUNINGS`].
        """
        unknown = sorted(set(tunings) - set(self.tunings))
        if unknown:
            raise ValueError(f"{unknown[0]} is not a tuning of {self.name} controllers; "
                             f"allowed: {', '.join(self.tunings)}")
        kw = self.defaults() | {k: v for k, v in tunings.items() if v is not None}
        return _MAKERS[self.name](kw, Ts, bounds, model)


_MAKERS: dict[str, Callable[[dict, float, Bounds | None, SimplifiedModel | None], Controller]] = {
    "model-based": lambda kw, Ts, b, m: LinearizingController(m, bounds=b, **kw),
    "model-free": lambda kw, Ts, b, m: ModelFreeController(Ts=Ts, bounds=b, **kw),
    "pi": lambda kw, Ts, b, m: PIController(Ts=Ts, bounds=b, **kw),
}

KINDS: dict[str, ControllerKind] = {k.name: k for k in (
    ControllerKind("model-based", 0, ("lam",), LinearizingController,
                   "input-output feedback linearization on the simplified model (eq. 11)"),
    ControllerKind("model-free", 1, ("a", "Kp", "tau"), ModelFreeController,
                   "intelligent proportional controller with the algebraic estimator of F (eq. 15)"),
    ControllerKind("pi", 2, ("tau_c",), PIController, "PI tuned by SIMC on the integrating mass balance"),
)}
"""The built-in controller kinds, by name."""


def get_kind(name: str) -> ControllerKind:
    """The kind called ``name``; ValueError naming the allowed kinds otherwise.

    Parameters
    ----------
    name : str
        ``"model-based"``, ``"model-free"`` or ``"pi"``.
    """
    try:
        return KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown controller {name!r}; choose from {', '.join(KINDS)}") from None


NOISE_DEFAULT = 0.01
"""Measurement noise of a run that does not say (standard deviation as a fraction of X)."""
NOISE_MAX = 1.0
"""Noise must stay below this fraction of X: at 1 a sixth of the samples would read y < 0."""
SEED_MAX = 2**63 - 1
"""Largest noise seed (seeds are stored as int64)."""


def check_noise(value: Any) -> float:
    """The measurement noise as a float; ValueError unless 0 <= noise < :data:`NOISE_MAX`.

    Parameters
    ----------
    value : float
        Standard deviation of the noise, a fraction of X.
    """
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if not (math.isfinite(v) and 0.0 <= v < NOISE_MAX):
        raise ValueError(f"noise must be a fraction of X in [0, {NOISE_MAX:g}), got {value!r}")
    return v


def check_seed(value: Any) -> int:
    """The noise seed as an int; ValueError unless it is an integer in [0, :data:`SEED_MAX`].

    Parameters
    ----------
    value : int
        The seed (dimensionless).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value <= SEED_MAX:
        raise ValueError(f"seed must be an integer in [0, 2**63 - 1], got {value!r}")
    return int(value)


def _field_units(cls: type) -> dict[str, str]:
    return {f.name: f.metadata["unit"] for f in dataclasses.fields(cls)}


RUN_UNITS: dict[str, str] = {
    "controller": "", "seed": "", "noise": "fraction of X", "X0": "kg m^-3", "quadrature": "",
    **{k: t.unit for k, t in TUNINGS.items()},
    **{f"plant.{k}": u for k, u in _field_units(PlantParams).items()},
    **{f"model.{k}": u for k, u in _field_units(SimplifiedParams).items()},
}
"""Unit of every run column (``""``: a name or a dimensionless count)."""


def unit(column: str) -> str:
    """Unit of a run column; ValueError for an unknown one.

    Parameters
    ----------
    column : str
        A run column, e.g. ``"plant.K"`` or ``"tau"``.
    """
    try:
        return RUN_UNITS[column]
    except KeyError:
        raise ValueError(f"unknown run column {column!r}") from None


__all__ = ["KINDS", "NOISE_DEFAULT", "NOISE_MAX", "RUN_UNITS", "SEED_MAX", "TUNINGS", "ControllerKind", "Tuning",
           "check_noise", "check_seed", "get_kind", "unit"]
