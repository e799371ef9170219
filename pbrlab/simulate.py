"""The sampled-data closed loop: plant between samples, ZOH, measurement noise, bounds.

At each sampling instant t_k = k Ts the controller receives y_k = X(t_k) (1 + s eps_k),
eps_k standard normal (s = ``noise``, the standard deviation as a fraction of X), the
measured light q0(t_k) and the reference; the D it returns is clipped to the actuator
bounds and held over [t_k, t_k+1), while the plant dX/dt = r_X(X, q0(t)) - D X is
integrated with the light a known function of continuous time.

Accuracy
--------
Between samples the plant is integrated with the classical 4th-order Runge-Kutta
scheme in the log coordinate xi = ln X, on ``n_sub`` equal substeps of each interval
(default: substeps of at most H_MAX_STEP = 0.1 h under piecewise-constant light, and
H_MAX = 0.05 h under light that varies within an interval). In xi the balance reads
dxi/dt = mu(X, q0) - D: the held D is a constant term that RK4 integrates exactly, so
the step error comes from mu(X) alone, whose stiffness |X dmu/dX| is about 0.1 h^-1
whatever the pump does; X also stays positive by construction. The global error on X
is below 1e-10 relative for the paper's cases; a test holds it to
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11) at 1e-8. The default substeps are
sized for growth rates of the Table 1 plant's order (mu up to ~0.2 h^-1); for much
faster kinetics (e.g. Phi five times larger) pass a larger ``n_sub``. Steps of the
light or of the reference must fall on sampling instants (checked): the light is
evaluated on the open sample interval, so such a step is seen exactly, and RK4 never
straddles a discontinuity.

Randomness
----------
Run i draws its whole noise sequence up front, ``numpy.random.default_rng(seed_i)
.standard_normal(n + 1)``: one seed always means one noise stream, whatever else runs
beside it, and the same seed gives identical arrays.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .control.base import Bounds, Controller, Sample, check_positive
from .models import GrowthModel, TakacheModel
from .sampling import sampling_grid
from .scenarios import Scenario

Array = NDArray[np.float64]

H_MAX = 0.05
"""Largest RK4 substep [h] when ``n_sub`` is not given and the light varies in time."""
H_MAX_STEP = 0.1
"""Largest RK4 substep [h] when ``n_sub`` is not given and the light is piecewise constant."""
MAX_SAMPLES = 1_000_000
"""Most sampling instants one run may have (horizon / Ts)."""

UNITS = {"t": "h", "q0": "umol m^-2 s^-1", "X": "kg m^-3", "y": "kg m^-3", "y_ref": "kg m^-3",
         "D": "h^-1", "F_est": "kg m^-3 h^-1"}


@dataclass(frozen=True)
class Trajectory:
    """One closed-loop run. Arrays have one entry per sampling instant t_k = k Ts, k = 0..n.

    Attributes
    ----------
    t : ndarray
        Time [h].
    q0 : ndarray
        Incident light at t_k [µmol m^-2 s^-1].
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
    settings : dict
        Simulation and controller settings (noise, seed, Ts, tunings).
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
        """The arrays by column name, in file order: t, q0, X, y, y_ref, D, then extras."""
        return {"t": self.t, "q0": self.q0, "X": self.X, "y": self.y, "y_ref": self.y_ref,
                "D": self.D, **self.extras}


def _rk4_interval(plant: GrowthModel, X: Array, D: Array, q_stage: Array, h: float) -> Array:
    """Integrate dX/dt = mu(X, q0) X - D X over one sample interval (RK4 in ln X).

    ``q_stage`` holds the light at the 2 n_sub + 1 half-substep times of the interval.
    """
    mu = plant.specific_growth_rate
    for j in range(0, q_stage.size - 1, 2):  # RK4 on dxi/dt = mu - D, xi = ln X
        q_a, q_m, q_b = q_stage[j], q_stage[j + 1], q_stage[j + 2]
        k1 = mu(X, q_a) - D
        k2 = mu(X * np.exp(0.5 * h * k1), q_m) - D
        k3 = mu(X * np.exp(0.5 * h * k2), q_m) - D
        k4 = mu(X * np.exp(h * k3), q_b) - D
        X = X * np.exp(h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
    return X


def stage_light(scenario: Scenario, t0: ArrayLike, Ts: float, n_sub: int) -> Array:
    """Light [µmol m^-2 s^-1] at the 2 n_sub + 1 half-substep times of the intervals starting at t0 [h].

    The end points are taken just inside the open interval (t0, t0 + Ts), so a light step
    at a sampling instant acts on the interval after it. Shape ``shape(t0) + (2 n_sub + 1,)``.
    """
    frac = np.linspace(0.0, 1.0, 2 * n_sub + 1)
    frac[0], frac[-1] = 1e-9, 1.0 - 1e-9
    return np.asarray(scenario.light(np.asarray(t0, dtype=float)[..., None] + Ts * frac), dtype=float)


def _per_run(value, n: int, name: str) -> list:
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(f"{name} must have one entry per controller ({n}), got {len(value)}")
        return list(value)
    return [value] * n


def _sampling_grid(scenario: Scenario, Ts: float, n_sub: int | None) -> tuple[int, int]:
    g = sampling_grid(scenario, Ts, n_sub)
    return g.n, g.n_sub


def simulate_many(scenario: Scenario, controllers: Sequence[Controller], *,
                  plant: GrowthModel | None = None, noise: float | Sequence[float] = 0.01,
                  seed: int | Sequence[int] = 0, Ts: float = 0.1, bounds: Bounds | None = None,
                  n_sub: int | None = None, labels: Sequence[str] | None = None) -> list[Trajectory]:
    """Run several closed loops of one scenario side by side (the plant is vectorized over them).

    Parameters
    ----------
    scenario : Scenario
        Light, reference, X0 and horizon.
    controllers : sequence of Controller
        One per run; each is ``reset()`` first.
    plant : GrowthModel, optional
        Default :class:`~pbrlab.TakacheModel` (Table 1).
    noise : float or sequence of float
        Standard deviation of the measurement noise as a fraction of X (0.01 = 1 %), >= 0.
    seed : int or sequence of int
        Seed of each run's noise stream.
    Ts : float
        Sampling period [h] (paper: 0.1 h = 6 min); the horizon must be a whole number of Ts.
    bounds : Bounds
        Actuator bounds on D [h^-1] (default 0 <= D <= 0.5).
    n_sub : int, optional
        RK4 substeps per sample interval, >= 1; default ceil(Ts / H_MAX_STEP) under
        piecewise-constant light, ceil(Ts / H_MAX) otherwise.
    labels : sequence of str, optional
        Names of the runs.

    Returns
    -------
    list of Trajectory
    """
    Ts = check_positive("Ts", Ts, "h")
    n, n_sub = _sampling_grid(scenario, Ts, n_sub)
    N = len(controllers)
    noises = [float(s) for s in _per_run(noise, N, "noise")]
    for s in noises:
        if not (math.isfinite(s) and s >= 0):
            raise ValueError(f"noise must be finite and >= 0 (a fraction of X), got {s!r}")
    seeds = _per_run(seed, N, "seed")
    labels = list(labels) if labels is not None else [type(c).__name__ for c in controllers]
    for c in controllers:
        cTs = getattr(c, "Ts", None)
        if cTs is not None and abs(cTs - Ts) > 1e-12 * Ts:
            raise ValueError(f"{type(c).__name__} was built for Ts = {cTs:g} h, the loop samples at {Ts:g} h")
    plant = plant if plant is not None else TakacheModel()
    bounds = bounds if bounds is not None else Bounds()

    t = Ts * np.arange(n + 1)
    q0 = np.asarray(scenario.light(t), dtype=float)
    y_ref = scenario.reference(t)
    y_ref_dot = scenario.reference.derivative(t)
    eps = np.stack([np.random.default_rng(s).standard_normal(n + 1) for s in seeds]) if N else np.zeros((0, n + 1))
    gain = 1.0 + np.asarray(noises)[:, None] * eps  # y = X (1 + noise eps)
    X = np.empty((N, n + 1))
    Y = np.empty((N, n + 1))
    D = np.empty((N, n + 1))
    diag = [{name: np.full(n + 1, np.nan) for name in getattr(c, "diagnostics", ())} for c in controllers]
    for c in controllers:
        c.reset()
    h = Ts / n_sub
    x = np.full(N, float(scenario.X0))
    applied: list[float | None] = [None] * N
    for k in range(n + 1):
        X[:, k] = x
        Y[:, k] = x * gain[:, k]
        for i, c in enumerate(controllers):
            u = c.step(Sample(t[k], float(Y[i, k]), float(y_ref[k]), float(y_ref_dot[k]), float(q0[k]),
                              applied[i]))
            D[i, k] = applied[i] = bounds.clip(float(u), bounds.D_min)
            for name, arr in diag[i].items():
                arr[k] = getattr(c, name)
        if k < n:
            x = _rk4_interval(plant, x, D[:, k], stage_light(scenario, t[k], Ts, n_sub), h)
    name = f"{scenario.name}/v{scenario.version}"
    return [Trajectory(t=t, q0=q0, X=X[i], y=Y[i], y_ref=y_ref, D=D[i], extras=diag[i], scenario=name,
                       label=labels[i],
                       settings={"noise": noises[i], "seed": seeds[i], "Ts": Ts, "n_sub": int(n_sub),
                                 "D_min": bounds.D_min, "D_max": bounds.D_max, "X0": scenario.X0,
                                 "controller": describe(controllers[i])})
            for i in range(N)]


def simulate(scenario: Scenario, controller: Controller, *, plant: GrowthModel | None = None,
             noise: float = 0.01, seed: int = 0, Ts: float = 0.1, bounds: Bounds | None = None,
             n_sub: int | None = None, label: str | None = None) -> Trajectory:
    """Run one closed loop; see :func:`simulate_many` for the parameters.

    Returns
    -------
    Trajectory
    """
    return simulate_many(scenario, [controller], plant=plant, noise=noise, seed=seed, Ts=Ts,
                         bounds=bounds, n_sub=n_sub, labels=None if label is None else [label])[0]


def describe(controller: Controller) -> dict[str, object]:
    """The controller's kind and its scalar settings, for the record."""
    out: dict[str, object] = {"kind": type(controller).__name__}
    for key, value in vars(controller).items():
        if key.startswith("_") or key in ("F_est", "integral"):
            continue
        if isinstance(value, bool | int | float | str):
            out[key] = value
        elif isinstance(value, Bounds):
            out.update(D_min=value.D_min, D_max=value.D_max)
        elif hasattr(value, "params"):
            out["model"] = type(value).__name__
            out.update({f"model.{k}": v for k, v in vars(value.params).items()})
    return out
