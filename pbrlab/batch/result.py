"""The result of :func:`pbrlab.batch.simulate_batch`: the figures of N runs, and their trajectories if recorded."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import checks
from ..control.base import Bounds, LightBounds
from ..loop import LED_COLUMNS
from ..models import PlantParams, SimplifiedModel, SimplifiedParams
from ..registry import KINDS
from ..simulate import run_settings
from ..trajectory import RunSettings, Trajectory
from .measured import PREFIX

Array = NDArray[np.float64]

PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))
"""The run columns ``plant.<field>``: the fields of :class:`~pbrlab.models.PlantParams`."""
MODEL_FIELDS = tuple(f.name for f in dataclasses.fields(SimplifiedParams))
"""The run columns ``model.<field>``: the fields of :class:`~pbrlab.models.SimplifiedParams`."""


@dataclass(frozen=True)
class BatchResult:
    """The figures of N runs, and their trajectories if recorded.

    Attributes
    ----------
    metrics : dict of ndarray
        One array of length N per name of :data:`pbrlab.batch.engine.METRICS` (``washout`` is bool).
    t, q0, y_ref : ndarray, shape (n+1,)
        Sampling instants [h], the scenario's light at t_k [µmol m^-2 s^-1] and reference [kg m^-3]. ``q0`` is
        the same for all runs: with an LED, the ambient light alone (without ``q_led``); a run's incident light
        is ``trajectory(i).q0`` = q0 + q_led[i], that of :attr:`pbrlab.Trajectory.q0` (what
        :func:`pbrlab.simulate` gives).
    X, y, D, F_est : ndarray, shape (N, n+1), or None
        True and measured biomass [kg m^-3], applied D [h^-1], the iP's estimate of F
        [kg m^-3 h^-1] (nan for other controllers); None unless ``record=True``.
    scenario : str
        Name and version.
    Ts : float
        Sampling period [h].
    n_sub : int
        RK4 substeps per interval (a count).
    D_min, D_max : float
        Actuator bounds [h^-1].
    columns : dict of ndarray
        The run table with every column filled in (defaults included), one entry per run. A column the
        table gave is a copy of it (changing the input afterwards changes nothing here); a defaulted column
        is a read-only broadcast view of its one value (no memory per run): ``np.array(res.columns[k])``
        gives a writeable copy. ``sensor.<name>`` holds a measured sensor's noise level.
    sensors : dict of ndarray, shape (N, n+1)
        The readings of the sensors asked for (``light_back`` [µmol m^-2 s^-1], ``oxygen_rate``
        [mol m^-3 s^-1], :mod:`pbrlab.sensors`), recorded runs only; empty when none was asked for.
    q_led : ndarray, shape (N, n+1), or None
        The LED light applied over each interval [µmol m^-2 s^-1] (nan for a run without an LED); None unless
        recorded with a run that has an LED (the ``q_led_*`` run columns).
    """

    metrics: dict[str, np.ndarray]
    t: Array
    q0: Array
    y_ref: Array
    X: Array | None
    y: Array | None
    D: Array | None
    F_est: Array | None
    scenario: str
    Ts: float
    n_sub: int
    D_min: float = 0.0
    D_max: float = 0.5
    columns: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    sensors: Mapping[str, Array] = dataclasses.field(default_factory=dict)
    q_led: Array | None = None

    @property
    def N(self) -> int:
        """Number of runs."""
        return int(self.metrics["IAE"].size)

    def settings(self, i: int) -> dict[str, object]:
        """What produced run i: controller and its tuning, seed, noise, X0, plant and model parameters, grid.

        Parameters
        ----------
        i : int
            Index of the run (a count from 0).
        """
        return self.run_settings(i).to_dict()

    def run_settings(self, i: int) -> RunSettings:
        """What produced run i, as a :class:`~pbrlab.trajectory.RunSettings` (that of ``simulate`` for that run).

        Parameters
        ----------
        i : int
            Index of the run (a count from 0).
        """
        i = checks.integer("i", i, low=0, high=self.N - 1)
        c = {k: v[i].item() if isinstance(v[i], np.generic) else v[i] for k, v in self.columns.items()}
        law = KINDS[str(c["controller"])]
        values = {k: c[k] for k in (*law.tunings, *law.options)}
        model = SimplifiedModel(SimplifiedParams(**{k: c[f"model.{k}"] for k in MODEL_FIELDS})) if law.uses_model \
            else None
        controller = law.make(Ts=self.Ts, bounds=Bounds(self.D_min, self.D_max), model=model, **values)
        return run_settings(controller, noise=c["noise"], seed=c["seed"], Ts=self.Ts, n_sub=self.n_sub,
                            bounds=Bounds(self.D_min, self.D_max), X0=c["X0"],
                            plant={k: c[f"plant.{k}"] for k in PLANT_FIELDS},
                            sensors={s: float(c[PREFIX + s]) for s in self.sensors}, led=self._led(c))

    @staticmethod
    def _led(c: Mapping[str, object]) -> LightBounds | None:
        """The LED of a run from its filled-in columns (None: no LED)."""
        vals = [c.get(k, math.nan) for k in LED_COLUMNS]
        if not any(math.isfinite(float(v)) for v in vals):  # type: ignore[arg-type]
            return None
        q_init, q_min, q_max, rate = (float(v) for v in vals)  # type: ignore[arg-type]
        return LightBounds(q_min=q_min, q_max=q_max, rate=rate, q_init=q_init)

    def trajectory(self, i: int) -> Trajectory:
        """Run i as a :class:`~pbrlab.trajectory.Trajectory`, with its settings (needs ``record=True``).

        Parameters
        ----------
        i : int
            Index of the run (a count from 0).
        """
        if self.X is None or self.y is None or self.D is None or self.F_est is None:
            raise ValueError("trajectories were not recorded; call simulate_batch(..., record=True)")
        i = checks.integer("i", i, low=0, high=self.N - 1)
        law = KINDS[str(self.columns["controller"][i])]
        extras = {law.diagnostic[0]: self.F_est[i]} if law.diagnostic is not None else {}
        lit = self.q_led is not None and bool(np.isfinite(self.q_led[i, 0]))
        q_led = self.q_led[i] if lit else None  # type: ignore[index]
        return Trajectory(t=self.t, q0=self.q0 if q_led is None else self.q0 + q_led, X=self.X[i], y=self.y[i],
                          y_ref=self.y_ref, D=self.D[i], extras=extras, scenario=self.scenario, label=f"run {i}",
                          settings=self.settings(i), sensors={s: v[i] for s, v in self.sensors.items()},
                          q_led=q_led)


__all__ = ["MODEL_FIELDS", "PLANT_FIELDS", "BatchResult"]
