"""A controller kind as one object, a :class:`Law`: everything pbrlab needs to know of it.

A law names its kind, its tunings (:class:`Tuning`: default, unit, rule, command-line flag),
the class of its Python controller, its compiled step and reset on an explicit state, how a
controller object and how the columns of a run table pack into the rows of the compiled
engine (:class:`Packed`), the diagnostic its state exposes, and the discrete-time
linearization of the law that :mod:`pbrlab.interop.lti` closes a loop with. The registry
(:mod:`pbrlab.registry`) is the list of laws; the engine (:mod:`pbrlab.loop`), ``simulate``,
the batch engine, the sweep and tune readers, the command line and ``interop.lti`` derive
every kind-dependent thing from it.

The compiled step
-----------------
Every law's step has one signature, so that the engine dispatches on the kind statically::

    step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max) -> D
    reset(fs, ist, fp, ip, D_init)

``fs`` (float) and ``ist`` (int) are the law's state, of the sizes :attr:`Packed.n_fs` and
:attr:`Packed.n_is` of its run; ``fp`` (float) and ``ip`` (int) its packed parameters, in the
law's own layout (:attr:`Law.n_fp`, :attr:`Law.n_ip` entries). y [kg m^-3] is the measurement,
t [h] the sample time, u_prev [h^-1] the D applied over the last interval (nan at start), q0
[µmol m^-2 s^-1] the measured light, y_ref [kg m^-3] and y_ref_dot [kg m^-3 h^-1] the
reference, Ts [h] the sampling period and D_min, D_max [h^-1] the controller's bounds. Both
are numba functions defined at the top level of an importable module (the engine's dispatch
imports them by name, so that it can be compiled once and cached on disk).

Two-input laws (light as a second actuator) and laws that read sensors
---------------------------------------------------------------------
A law that declares ``actuators=("D", "q_led")`` or a sensor (``sensors``, a subset of :data:`LAW_SENSORS`)
has the *extended* step::

    step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max, z) -> (D, q_led)

q0 is then the incident light (ambient + LED) and ``z`` a float array of :data:`NZ` entries: ``z[Z_LIGHT_BACK]``
the back-light reading G(L) [µmol m^-2 s^-1] and ``z[Z_OXYGEN]`` the oxygen-rate reading <J_O2> X
[mol m^-3 s^-1] (nan when bad; filled only for a sensor the law declares), ``z[Z_QLED]`` the LED light applied
over the last interval [µmol m^-2 s^-1], ``z[Z_QMIN]``, ``z[Z_QMAX]`` the LED's range and ``z[Z_QSTEP]`` the most
it may move this sample (rate x Ts) [µmol m^-2 s^-1], all nan in a run without an LED. A returned q_led of nan
holds the LED (and is all a run without an LED reads); the D returned is finite, within D_min..D_max, whatever
z holds. The reset is unchanged.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import checks

RULES = ("positive", "nonzero")
ACTUATORS = ("D", "q_led")
"""What a law may move: the pump's D and the LED's light."""
LAW_SENSORS = ("light_back", "oxygen_rate")
"""The sensors a law may read (those of :data:`pbrlab.sensors.SENSORS`, in their order)."""
Z_LIGHT_BACK, Z_OXYGEN, Z_QLED, Z_QMIN, Z_QMAX, Z_QSTEP = range(6)
"""Entries of the extended step's ``z`` (see the module docstring)."""
NZ = 6
"""Entries of ``z``."""


@dataclass(frozen=True)
class Tuning:
    """One tuning parameter of a controller kind.

    Attributes
    ----------
    name : str
        Column and keyword name (``lam``, ``a``, ``Kp``, ``tau``, ``tau_c``).
    default : float
        The default value, in [unit].
    unit : str
        Unit of the value.
    rule : {"positive", "nonzero"}
        What a value must be besides finite (:mod:`pbrlab.checks`).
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

    def __post_init__(self) -> None:
        checks.choice("Tuning.rule", self.rule, RULES)
        if not (isinstance(self.flag, str) and re.fullmatch(r"--[A-Za-z][A-Za-z0-9-]*", self.flag)):
            raise ValueError(f"Tuning.flag must look like --name (letters, digits, '-'), got {checks.show(self.flag)}")
        object.__setattr__(self, "default", self.check(self.default))

    def check(self, value: Any) -> float:
        """``value`` as a float; TypeError / ValueError naming the tuning unless it obeys the rule.

        Parameters
        ----------
        value : float
            The value, in the tuning's unit [see ``unit``].
        """
        return (checks.positive if self.rule == "positive" else checks.nonzero)(self.name, value, self.unit)

    def check_array(self, values: Any) -> NDArray[np.float64]:
        """The array form of :meth:`check`: every entry finite and obeying the rule.

        Parameters
        ----------
        values : array_like
            The values, in the tuning's unit [see ``unit``].
        """
        arr = checks.reals(self.name, values, self.unit, low=0.0 if self.rule == "positive" else None,
                           low_open=True)
        if self.rule == "nonzero" and np.any(arr == 0.0):
            raise ValueError(f"every entry of {self.name} must be finite and nonzero {self.unit}, got 0.0")
        return arr


@dataclass
class Packed:
    """The engine's rows of N runs of one law.

    Attributes
    ----------
    fp : ndarray, shape (N, n_fp)
        Float parameters (the law's layout).
    ip : ndarray of int, shape (N, n_ip)
        Integer parameters.
    n_fs, n_is : ndarray of int, shape (N,)
        Sizes of each run's float and int state.
    D_init : ndarray, shape (N,)
        D [h^-1] the state starts from.
    """

    fp: NDArray[np.float64]
    ip: NDArray[np.int64]
    n_fs: NDArray[np.int64]
    n_is: NDArray[np.int64]
    D_init: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Law:
    """One controller kind; see the module docstring.

    Attributes
    ----------
    name : str
        The kind's name (``"model-based"``, ``"model-free"``, ``"pi"``, ...).
    description : str
        What the design is.
    params : tuple of Tuning
        Its tunings, in row order (their defaults go into :mod:`pbrlab.config` as ``"<name>.<tuning>"``
        when the law is made).
    cls : type
        The class of its Python controller; ``cls(Ts=..., bounds=..., **tunings)`` builds one (a law whose
        class takes other arguments gives :attr:`make_controller`).
    step, reset : numba function
        The compiled step and reset (the signatures of the module docstring).
    n_fp, n_ip : int
        Float and int parameters per run [count].
    pack_controller : callable
        ``controller -> Packed`` of one run, or None when that controller cannot run compiled.
    pack_columns : callable
        ``(columns, Ts, n, D_init) -> Packed`` of N runs: columns maps every run column (tunings
        checked, defaults filled) to an array of N, and, for a law that ``uses_model``, ``"model"`` to the
        packed models (N, NPACK) of the ``model.<field>`` columns; Ts [h]; n sample intervals per run;
        D_init (N,) [h^-1]. A ValueError names a run column whose value the law cannot take.
    options : mapping of str to tuple of str
        String run columns of the law and their allowed values, the first the default
        (``quadrature``, ``estimator`` of the iP).
    uses_model : bool
        The law computes with the simplified growth model (``model.<field>`` run columns).
    diagnostic : (str, int) or None
        Name and index in the float state of a value recorded with the trajectory (the iP's ``F_est``).
    settings : callable or None
        ``controller -> dict`` of its settings beyond the tunings (for :class:`~pbrlab.trajectory.RunSettings`).
    linearization : callable or None
        ``(q0, y_ref, Ts, plant_mu, **settings) -> (X, num, den, record)``: the closed loop's equilibrium
        X [kg m^-3] under the plant's mu(X) at q0 (a callable), and the law's C(z) from y to D there
        (dD = C dy) as coefficients of descending powers of z, with the record of the settings used
        (for :mod:`pbrlab.interop.lti`); None: not offered.
    make_controller : callable or None
        ``(Ts, bounds, model, tunings) -> controller``; None: ``cls(Ts=Ts, bounds=bounds, **tunings)``.
    regulates : str
        The variable the law regulates: ``"X"`` (on the scenario's X reference: the X-tracking figures of
        :mod:`pbrlab.metrics` score it) or another name (``"mu"``: those figures do not apply).
    actuators : tuple of str
        What the law moves: ``("D",)`` (default) or ``("D", "q_led")`` (the LED too, :data:`ACTUATORS`).
    sensors : tuple of str
        The sensors the law reads besides y and q0, a subset of :data:`LAW_SENSORS` (default none). A law with
        either non-default has the extended step (module docstring).
    """

    name: str
    description: str
    params: tuple[Tuning, ...]
    cls: type
    step: Any
    reset: Any
    n_fp: int
    n_ip: int
    pack_controller: Callable[[Any], Packed | None]
    pack_columns: Callable[[Mapping[str, Any], float, int, NDArray[np.float64]], Packed]
    options: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    uses_model: bool = False
    diagnostic: tuple[str, int] | None = None
    settings: Callable[[Any], dict[str, object]] | None = None
    linearization: Callable[..., tuple[Any, Any, Any, Any]] | None = None
    make_controller: Callable[..., Any] | None = None
    regulates: str = "X"
    actuators: tuple[str, ...] = ("D",)
    sensors: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.actuators, tuple) or self.actuators not in (("D",), ACTUATORS):
            raise ValueError(f"Law.actuators of {self.name!r} must be ('D',) or ('D', 'q_led'), "
                             f"got {checks.show(self.actuators)}")
        if (not isinstance(self.sensors, tuple) or any(s not in LAW_SENSORS for s in self.sensors)
                or len(set(self.sensors)) != len(self.sensors)):
            raise ValueError(f"Law.sensors of {self.name!r} must be a tuple of distinct names of "
                             f"{', '.join(LAW_SENSORS)}, got {checks.show(self.sensors)}")
        object.__setattr__(self, "sensors", tuple(s for s in LAW_SENSORS if s in self.sensors))
        if not isinstance(self.name, str) or not self.name or any(c.isspace() for c in self.name):
            raise ValueError(f"Law.name must be a non-empty string without spaces, got {checks.show(self.name)}")
        checks.integer("Law.n_fp", self.n_fp, low=0, high=10**6)
        checks.integer("Law.n_ip", self.n_ip, low=0, high=10**6)
        for t in self.params:
            if not isinstance(t, Tuning):
                raise TypeError(f"Law.params must hold Tuning objects, got {checks.show(t)}")
        for fn in ("step", "reset"):
            f = getattr(self, fn)
            if not hasattr(f, "py_func"):
                raise TypeError(f"Law.{fn} of {self.name!r} must be a numba function (numba.njit), got {f!r}")
        from .. import config

        config.register(self.name, {t.name: t.default for t in self.params})

    @property
    def extended(self) -> bool:
        """True for a law with the extended step (it moves the LED or reads a sensor)."""
        return self.actuators != ("D",) or bool(self.sensors)

    @property
    def tunings(self) -> tuple[str, ...]:
        """Names of the tunings, in row order."""
        return tuple(t.name for t in self.params)

    def defaults(self) -> dict[str, float]:
        """Default tunings of this kind (from :mod:`pbrlab.config`, ``"<kind>.<tuning>"``)."""
        from .. import config

        return {t.name: config.get(f"{self.name}.{t.name}") for t in self.params}

    def make(self, *, Ts: float | None = None, bounds: Any = None, model: Any = None, **tunings: float | None) -> Any:
        """A controller of this kind; tunings not given (or None) take their defaults.

        Parameters
        ----------
        Ts : float, optional
            Sampling period [h] (default ``config`` ``loop.Ts``).
        bounds : Bounds, optional
            Actuator bounds [h^-1].
        model : SimplifiedModel, optional
            Growth model of a law that uses one (Table 2 by default).
        **tunings : float or str
            Values for names of :attr:`tunings`, each in its unit [see :class:`Tuning`], or of :attr:`options`.
        """
        from .. import config

        unknown = sorted(set(tunings) - set(self.tunings) - set(self.options))
        if unknown:
            raise ValueError(f"{unknown[0]} is not a tuning of {self.name} controllers; "
                             f"allowed: {', '.join([*self.tunings, *self.options])}")
        kw = self.defaults() | {k: v for k, v in tunings.items() if v is not None}
        Ts = config.get("loop.Ts", Ts)
        if self.make_controller is not None:
            return self.make_controller(Ts, bounds, model, kw)
        return self.cls(Ts=Ts, bounds=bounds, **kw)


def one_run(law_fp: Any, law_ip: Any, n_fs: int, n_is: int, D_init: float) -> Packed:
    """A :class:`Packed` of one run from its parameter rows and state sizes (for ``pack_controller``).

    Parameters
    ----------
    law_fp, law_ip : array_like
        Float and int parameters of the run.
    n_fs, n_is : int
        Sizes of its float and int state (counts).
    D_init : float
        D the state starts from [h^-1].
    """
    return Packed(np.asarray(law_fp, float).reshape(1, -1), np.asarray(law_ip, np.int64).reshape(1, -1),
                  np.array([n_fs], np.int64), np.array([n_is], np.int64), np.array([float(D_init)]))




EPS_X = 1e-3
"""Central-difference step in X, relative to X, of the linearizations (:func:`derivative`)."""


def derivative(f: Callable[[float], float], x: float, rel_step: float = EPS_X) -> float:
    """df/dx at x > 0 by the 4th-order central difference with the step ``rel_step`` x (error ~ h^4 f^(5) / 30).

    Parameters
    ----------
    f : callable
        A smooth function of one float.
    x : float
        Where, > 0 (in f's unit of x).
    rel_step : float
        Step relative to x (dimensionless).
    """
    h = rel_step * x
    return (8.0 * (f(x + h) - f(x - h)) - (f(x + 2.0 * h) - f(x - 2.0 * h))) / (12.0 * h)


def same_led(controller: object, own: Any, run: Any) -> None:
    """ValueError when a controller built with its own LED ``own`` runs with another LED ``run`` (the run's).

    The LED's bounds have one source, the run's (``simulate(..., led=...)``, the live runtime's ``[safety]``
    LED): a controller that reads them (``bind_led``) may have been built with its own only when it is the same.

    Parameters
    ----------
    controller : object
        The controller (named in the message).
    own, run : LightBounds or None
        The controller's own LED and the run's (None: not given / no LED).
    """
    if own is not None and run is not None and own != run:
        raise ValueError(f"{type(controller).__name__} was built with led={own!r}, but the run's LED is {run!r}: "
                         f"the LED has one set of bounds, the run's (build the controller with led=None)")


def bind_led(controllers: Sequence[Any], led: Any) -> None:
    """Give each controller that reads the LED's bounds (a ``bind_led`` method) the run's LED ``led``: the one
    source of those bounds, in the compiled and the Python loop alike; ValueError (from the controller) where
    one was built with another LED.

    Parameters
    ----------
    controllers : sequence of Controller
        The runs' controllers.
    led : LightBounds or None
        The run's LED (None: no LED).
    """
    for c in controllers:
        bind = getattr(c, "bind_led", None)
        if callable(bind):
            bind(led)


__all__ = ["ACTUATORS", "EPS_X", "LAW_SENSORS", "NZ", "RULES", "Z_LIGHT_BACK", "Z_OXYGEN", "Z_QLED", "Z_QMAX",
           "Z_QMIN", "Z_QSTEP", "Law", "Packed", "Tuning", "bind_led", "derivative", "one_run",
           "same_led"]
