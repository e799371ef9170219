"""One closed-loop run as a result object: arrays with units, plus what produced it.

Everything after a simulation reads a :class:`Trajectory` (the metrics, the files, the
report); a live run's historian exports the same columns.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

UNITS = {"t": "h", "q0": "umol m^-2 s^-1", "X": "kg m^-3", "y": "kg m^-3", "y_ref": "kg m^-3",
         "D": "h^-1", "F_est": "kg m^-3 h^-1", "light_back": "umol m^-2 s^-1", "oxygen_rate": "mol m^-3 s^-1",
         "q_led": "umol m^-2 s^-1"}
"""Unit of each trajectory column (``light_back`` and ``oxygen_rate``: the sensors of :mod:`pbrlab.sensors`;
``q_led``: the LED light of a run with an LED)."""


@dataclass(frozen=True)
class RunSettings(Mapping):
    """What produced a run: the one record, identical from ``simulate``, ``simulate_batch``, a sweep row,
    a Gymnasium episode and a live run's export.

    It reads as the mapping of its :meth:`to_dict` form (``settings["controller"]["kind"]``), so a
    :class:`Trajectory`'s ``settings`` and the JSON written beside it keep their shape.

    Attributes
    ----------
    controller : str
        The controller's kind (a name of :data:`pbrlab.registry.KINDS`), or the class name of a
        controller that is not a registered law.
    tunings : mapping
        The controller's settings: its tunings in their units, its options (the iP's quadrature and
        estimator), its model's name and fields (``model.<field>``).
    noise : float
        Measurement noise, a fraction of X.
    seed : int
        Seed of the noise stream (dimensionless).
    Ts : float
        Sampling period [h].
    n_sub : int
        RK4 substeps per interval (a count).
    D_min, D_max : float
        The loop's pump bounds [h^-1].
    X0 : float
        Initial biomass [kg m^-3].
    plant : mapping of str to float
        The plant's parameters (fields of :class:`~pbrlab.models.PlantParams`), in their units.
    extra : mapping
        Anything else the producer records (a live run's endpoint, ...).
    led : LightBounds, mapping or None
        The run's LED (:class:`pbrlab.control.LightBounds`, or the mapping of its fields read back from a file:
        q_min, q_max [µmol m^-2 s^-1], rate [µmol m^-2 s^-1 h^-1], q_init [µmol m^-2 s^-1]), recorded as ``led``
        in :meth:`to_dict`; None: no LED (and no ``led`` entry).
    """

    controller: str
    tunings: Mapping[str, Any] = field(default_factory=dict)
    noise: float = float("nan")
    seed: int | None = None
    Ts: float = float("nan")
    n_sub: int | None = None
    D_min: float = float("nan")
    D_max: float = float("nan")
    X0: float = float("nan")
    plant: Mapping[str, float] = field(default_factory=dict)
    extra: Mapping[str, Any] = field(default_factory=dict)
    led: Any = None

    def to_dict(self) -> dict[str, Any]:
        """The plain-dict form (JSON-ready): noise, seed, Ts, n_sub, D_min, D_max, X0, controller, plant, extras
        (and ``led``, the LED's bounds, for a run with an LED)."""
        led = {} if self.led is None else {"led": dict(self.led) if isinstance(self.led, Mapping) else asdict(self.led)}
        return {"noise": self.noise, "seed": self.seed, "Ts": self.Ts, "n_sub": self.n_sub, "D_min": self.D_min,
                "D_max": self.D_max, "X0": self.X0, "controller": {"kind": self.controller, **self.tunings},
                "plant": dict(self.plant), **led, **self.extra}

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())

    __hash__ = None  # type: ignore[assignment]  # mutable mappings inside


@dataclass(frozen=True)
class Trajectory:
    """One closed-loop run. Arrays have one entry per sampling instant t_k = k Ts, k = 0..n.

    Attributes
    ----------
    t : ndarray
        Time [h].
    q0 : ndarray
        Incident light at t_k [µmol m^-2 s^-1], the light over [t_k, t_k+1): with an LED, the ambient light at t_k +
        ``q_led[k]`` (the LED's light from t_k on, after the controller's move at t_k). Not the controller's
        ``Sample.q0`` at t_k, which adds the LED's light over the interval before (``q_led[k-1]``, at k = 0 the
        LED's ``q_init``): what the sensors saw at t_k. :attr:`pbrlab.batch.BatchResult.q0` is the ambient light
        alone, and ``BatchResult.trajectory(i).q0`` is this one.
    X : ndarray
        True biomass concentration [kg m^-3].
    y : ndarray
        Measured biomass concentration [kg m^-3].
    y_ref : ndarray
        Reference [kg m^-3].
    D : ndarray
        Dilution rate applied over [t_k, t_k+1) [h^-1] (the last entry is what the
        controller chose at the horizon).
    extras : dict of ndarray
        Controller diagnostics, e.g. ``F_est`` [kg m^-3 h^-1] for the model-free iP.
    scenario : str
        Name and version, e.g. ``"light-step/v1"``.
    label : str
        What produced the run, e.g. ``"model-based mu0=0.07"``.
    settings : RunSettings or dict
        What produced the run (:class:`RunSettings`; a mapping of noise, seed, Ts, controller, ...).
    sensors : dict of ndarray
        The readings of the sensors the run asked for besides y, by name (:data:`pbrlab.sensors.SENSORS`):
        ``light_back``, G(L) [µmol m^-2 s^-1], and ``oxygen_rate``, <J_O2> X [mol m^-3 s^-1]; empty when none
        was asked for (a column is present only when measured).
    q_led : ndarray or None
        LED light applied over [t_k, t_k+1) [µmol m^-2 s^-1], like D (the last entry is what the LED would apply
        for the controller's last request); None for a run without an LED.
    """

    t: Array
    q0: Array
    X: Array
    y: Array
    y_ref: Array
    D: Array
    extras: Mapping[str, Array] = field(default_factory=dict)
    scenario: str = ""
    label: str = ""
    settings: Mapping[str, object] = field(default_factory=dict)
    sensors: Mapping[str, Array] = field(default_factory=dict)
    q_led: Array | None = None

    @property
    def light_back(self) -> Array | None:
        """The back-light readings G(L) [µmol m^-2 s^-1], None when not measured (read back from a file: an extra)."""
        return self.sensors.get("light_back", self.extras.get("light_back"))

    @property
    def oxygen_rate(self) -> Array | None:
        """The oxygen-rate readings <J_O2> X [mol m^-3 s^-1], None when not measured (from a file: an extra)."""
        return self.sensors.get("oxygen_rate", self.extras.get("oxygen_rate"))

    @property
    def F_est(self) -> Array | None:
        """Estimate of F [kg m^-3 h^-1] of the model-free controller, else None."""
        return self.extras.get("F_est")

    @property
    def Ts(self) -> float:
        """Sampling period [h]."""
        return float(self.t[1] - self.t[0])

    @property
    def units(self) -> dict[str, str]:
        """Unit of each column of :meth:`columns`."""
        return {k: UNITS.get(k, "") for k in self.columns()}

    def columns(self) -> dict[str, Array]:
        """The arrays by column name, in file order: t, q0, X, y, y_ref, D, q_led (with an LED), then the sensors
        measured, then extras."""
        led = {} if self.q_led is None else {"q_led": self.q_led}
        return {"t": self.t, "q0": self.q0, "X": self.X, "y": self.y, "y_ref": self.y_ref,
                "D": self.D, **led, **self.sensors, **self.extras}
