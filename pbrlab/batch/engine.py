"""Many closed loops at once: :func:`simulate_batch`.

Each run is one row of a column table (a mapping of names to equal-length arrays):
which controller, its tuning, the plant's and the controller model's parameters, the
noise level and the seed. All runs of a batch share the scenario, Ts and the actuator
bounds. The runs are simulated by the compiled kernel of :mod:`pbrlab.batch._kernel`,
in chunks so that memory stays bounded; figures of merit accumulate on the fly, and
full trajectories are kept only when asked for (``record=True``).

Same answers as the single-run simulator
----------------------------------------
The kernel repeats the arithmetic of :func:`pbrlab.simulate.simulate_many` and the
controllers of :mod:`pbrlab.control` (same RK4 in ln X, same substeps, same light at
the same instants); run i draws ``numpy.random.default_rng(seed_i).standard_normal(n + 1)``
exactly as a single run with that seed does. The metrics are those of
:func:`pbrlab.metrics.run_metrics` for the whole run, plus the offset, reach and
settling times of the last constant-reference phase.

Differences: the model-free controller uses the algebraic estimator (the paper's
closed-loop form is single-run only), and every controller's bounds are the batch's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.base import Bounds, check_positive
from ..control.model_free import MAX_WINDOW, estimator_weights
from ..metrics import LAST_HOURS
from ..models.params import SECONDS_PER_HOUR, PlantParams, SimplifiedParams
from ..scenarios import Scenario, get_scenario
from ..simulate import Trajectory, _sampling_grid, stage_light
from . import _kernel as K

Array = NDArray[np.float64]

KINDS = {"model-based": K.MODEL_BASED, "model-free": K.MODEL_FREE, "pi": K.PI}
"""Controller kinds: :class:`~pbrlab.control.LinearizingController` on a
:class:`~pbrlab.models.SimplifiedModel`, :class:`~pbrlab.control.ModelFreeController`,
:class:`~pbrlab.control.PIController`."""

TUNINGS = {"lam": 1.0, "a": -0.2, "Kp": 5.0, "tau": 1.5, "tau_c": 1.0}
"""Tuning columns and their defaults: lam [h^-1] (model-based); a, Kp [h^-1], tau [h]
(model-free); tau_c [h] (PI)."""

PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))
MODEL_FIELDS = tuple(f.name for f in dataclasses.fields(SimplifiedParams))

RUN_COLUMNS: dict[str, object] = {
    "controller": None, "seed": 0, "noise": 0.01, "X0": None, "quadrature": "simpson", **TUNINGS,
    **{f"plant.{k}": getattr(PlantParams(), k) for k in PLANT_FIELDS},
    **{f"model.{k}": getattr(SimplifiedParams(), k) for k in MODEL_FIELDS},
}
"""Accepted run columns and their defaults (``controller`` is required; X0 defaults to
the scenario's). ``plant.<field>`` / ``model.<field>`` set a field of
:class:`~pbrlab.models.PlantParams` / :class:`~pbrlab.models.SimplifiedParams` (the
model-based controller's growth model)."""

METRICS = {
    "IAE": "kg m^-3 h", "ISE": "kg^2 m^-6 h", "offset": "kg m^-3", "offset_pct": "%",
    "reach_time": "h", "settling_time": "h", "total_variation_D": "h^-1", "time_at_bound": "h",
    "harvested": "kg m^-3", "productivity": "kg m^-3 h^-1", "batch_time": "h", "washout": "",
    "X_min": "kg m^-3", "X_final": "kg m^-3",
}
"""Per-run figures and their units. IAE, ISE, pump movement, time at a bound, harvest,
productivity, batch time and washout are whole-run figures as in
:func:`pbrlab.metrics.run_metrics`; ``offset`` (mean of X - y_ref over the last 5 h),
``offset_pct`` (its mean relative value), ``reach_time`` and ``settling_time`` (2 % band,
from the start of the phase) belong to the last constant-reference phase."""

CHUNK = 4096
"""Runs per kernel call (fewer for long horizons, see NOISE_BUDGET)."""
NOISE_BUDGET = 1 << 23
"""Most noise draws held at once (64 MiB): a kernel call takes at most NOISE_BUDGET / (n + 1) runs."""
WINDOW_TABLE_MAX = 1000
"""Most samples of the iP window the weight tables hold (tau / Ts, after capping at the horizon)."""


@dataclass(frozen=True)
class BatchResult:
    """The figures of N runs, and their trajectories if recorded.

    Attributes
    ----------
    metrics : dict of ndarray
        One array of length N per name of :data:`METRICS` (``washout`` is bool).
    t, q0, y_ref : ndarray, shape (n+1,)
        Sampling instants [h], light [µmol m^-2 s^-1] and reference [kg m^-3].
    X, y, D, F_est : ndarray, shape (N, n+1), or None
        True and measured biomass [kg m^-3], applied D [h^-1], the iP's estimate of F
        [kg m^-3 h^-1] (nan for other controllers); None unless ``record=True``.
    scenario : str
        Name and version.
    Ts : float
        Sampling period [h].
    n_sub : int
        RK4 substeps per interval.
    D_min, D_max : float
        Actuator bounds [h^-1].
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

    @property
    def N(self) -> int:
        """Number of runs."""
        return int(self.metrics["IAE"].size)

    def trajectory(self, i: int) -> Trajectory:
        """Run i as a :class:`~pbrlab.simulate.Trajectory` (needs ``record=True``)."""
        if self.X is None:
            raise ValueError("trajectories were not recorded; call simulate_batch(..., record=True)")
        return Trajectory(t=self.t, q0=self.q0, X=self.X[i], y=self.y[i], y_ref=self.y_ref, D=self.D[i],
                          extras={"F_est": self.F_est[i]}, scenario=self.scenario, label=f"run {i}",
                          settings={"Ts": self.Ts, "n_sub": self.n_sub, "D_min": self.D_min, "D_max": self.D_max})


def _column(runs: Mapping[str, ArrayLike], name: str, N: int, dtype) -> np.ndarray:
    if name not in runs:
        return np.full(N, RUN_COLUMNS[name], dtype=dtype)
    try:
        return np.asarray(runs[name], dtype=dtype).reshape(N)
    except (TypeError, ValueError):
        raise ValueError(f"run column {name!r} must hold {np.dtype(dtype).name} values") from None


def _check(name: str, v: np.ndarray, ok: np.ndarray, allowed: str) -> None:
    if not np.all(ok):
        bad = v[~ok][0]
        bad = bad.item() if isinstance(bad, np.generic) else bad
        raise ValueError(f"run column {name!r}: {bad!r} is not allowed; {allowed}")


def _params(runs: Mapping, prefix: str, cls, fields: tuple[str, ...], N: int) -> np.ndarray:
    """(N, len(fields)) values; every distinct row is checked by the dataclass."""
    cols = np.stack([_column(runs, f"{prefix}.{k}", N, float) for k in fields], axis=1) if N else \
        np.zeros((0, len(fields)))
    for row in np.unique(cols, axis=0):
        try:
            cls(**dict(zip(fields, row.tolist())))
        except ValueError as exc:
            raise ValueError(f"run columns {prefix}.*: {exc}") from None
    return cols


def _pack(runs: Mapping[str, ArrayLike], Ts: float, n: int, X0_default: float) -> dict[str, np.ndarray]:
    unknown = sorted(set(runs) - set(RUN_COLUMNS))
    if unknown:
        raise ValueError(f"unknown run column {unknown[0]!r}; allowed: controller, seed, noise, X0, quadrature, "
                         f"{', '.join(TUNINGS)}, plant.<PlantParams field>, model.<SimplifiedParams field>")
    if "controller" not in runs:
        raise ValueError("the run table needs a 'controller' column (model-based, model-free or pi)")
    ctrl = np.asarray(runs["controller"]).reshape(-1)
    N = ctrl.size
    for name, col in runs.items():
        if np.ndim(col) != 1 or len(col) != N:
            raise ValueError(f"run column {name!r} must be 1-D with one entry per run ({N}), "
                             f"got shape {np.shape(col)}")
    kinds = np.array([KINDS.get(str(c), -1) for c in ctrl], dtype=np.int64)
    _check("controller", ctrl, kinds >= 0, f"choose from {', '.join(KINDS)}")
    quad_names = np.asarray(runs.get("quadrature", np.full(N, "simpson")))
    quad = np.array([{"simpson": 0, "trapezoid": 1}.get(str(q), -1) for q in quad_names], dtype=np.int64)
    _check("quadrature", quad_names, quad >= 0, "choose from simpson, trapezoid")
    seed_raw = np.asarray(runs.get("seed", np.zeros(N, dtype=np.int64)))
    if N and seed_raw.dtype.kind not in "iu":
        raise ValueError(f"run column 'seed' must hold integers >= 0, got dtype {seed_raw.dtype}")
    seed = seed_raw.astype(np.int64)
    _check("seed", seed, seed >= 0, "seeds are integers >= 0")
    noise = _column(runs, "noise", N, float)
    _check("noise", noise, np.isfinite(noise) & (noise >= 0), "noise is a fraction of X, finite and >= 0")
    X0 = np.full(N, X0_default) if "X0" not in runs else _column(runs, "X0", N, float)
    _check("X0", X0, np.isfinite(X0) & (X0 > 0) & (X0 <= K.X_MAX), f"X0 lies in (0, {K.X_MAX:g}] kg m^-3")
    tune = {k: _column(runs, k, N, float) for k in TUNINGS}
    for k in ("lam", "Kp", "tau_c"):
        _check(k, tune[k], np.isfinite(tune[k]) & (tune[k] > 0), "must be finite and > 0")
    _check("a", tune["a"], np.isfinite(tune["a"]) & (tune["a"] != 0), "must be finite and nonzero")
    steps = tune["tau"] / Ts
    nwin = np.rint(np.where(np.isfinite(steps), np.minimum(steps, MAX_WINDOW + 1), 0)).astype(np.int64)
    ok = (nwin >= 2) & (nwin <= MAX_WINDOW) & (np.abs(nwin * Ts - tune["tau"]) <= 1e-6 * np.abs(tune["tau"]))
    _check("tau", tune["tau"], ok | (kinds != K.MODEL_FREE),
           f"tau must be a whole number from 2 to {MAX_WINDOW} of Ts = {Ts:g} h")
    # a window longer than the run never evicts a sample: n intervals behave exactly as more
    nwin = np.where(kinds == K.MODEL_FREE, np.minimum(nwin, max(n, 2)), 2)

    pl = _params(runs, "plant", PlantParams, PLANT_FIELDS, N)
    g = {k: pl[:, j] for j, k in enumerate(PLANT_FIELDS)}
    P = np.empty((N, K.N_PLANT))
    P[:, K.P_L], P[:, K.P_B] = g["L"], g["b"]
    P[:, K.P_EAI], P[:, K.P_EAS], P[:, K.P_ESI], P[:, K.P_ESS] = (g["Ea_intercept"], g["Ea_slope"],
                                                                 g["Es_intercept"], g["Es_slope"])
    P[:, K.P_QMIN], P[:, K.P_QMAX], P[:, K.P_K], P[:, K.P_KR] = g["q0_fit_min"], g["q0_fit_max"], g["K"], g["K_R"]
    P[:, K.P_C1] = g["rho_m"] * g["Phi"] * g["K"]
    P[:, K.P_C2] = g["J_resp"] * g["K_R"]
    P[:, K.P_CONV] = g["M_x"] / g["nu_O2X"] * SECONDS_PER_HOUR

    mo = _params(runs, "model", SimplifiedParams, MODEL_FIELDS, N)
    s = {k: mo[:, j] for j, k in enumerate(MODEL_FIELDS)}
    M = np.empty((N, K.N_MODEL))
    M[:, K.M_MU0], M[:, K.M_MUR], M[:, K.M_L] = s["mu0"], s["mu_r"], s["L"]
    M[:, K.M_K] = (1.0 + s["alpha_hat"]) * s["Ea_hat"] / (2.0 * s["alpha_hat"])
    M[:, K.M_KI], M[:, K.M_KII] = s["K_I"], s["K_II"]

    T = np.empty((N, K.N_TUNE))
    T[:, K.C_LAM], T[:, K.C_A], T[:, K.C_KP], T[:, K.C_TAUC] = tune["lam"], tune["a"], tune["Kp"], tune["tau_c"]
    return {"kind": kinds, "plant": P, "model": M, "tune": T, "nwin": nwin, "quad": quad, "X0": X0,
            "noise": noise, "seed": seed}


def simulate_batch(runs: Mapping[str, ArrayLike], scenario: str | Scenario = "light-step", Ts: float = 0.1, *,
                   D_min: float = 0.0, D_max: float = 0.5, n_sub: int | None = None,
                   record: bool = False, chunk: int = CHUNK) -> BatchResult:
    """Simulate N sampled-data closed loops of one scenario at once.

    Parameters
    ----------
    runs : mapping of str to array_like
        The run table: 1-D columns of one length N, names from :data:`RUN_COLUMNS`.
        ``controller`` (``"model-based"``, ``"model-free"`` or ``"pi"``) is required;
        every other column has a default (Table 1, Table 2, the paper's tunings, 1 %
        noise, seed 0).
    scenario : str or Scenario
        E.g. ``"light-step"`` (see :data:`pbrlab.scenarios.SCENARIOS`).
    Ts : float
        Sampling period [h]; the horizon and the scenario's steps must be whole multiples.
    D_min, D_max : float
        Actuator bounds [h^-1].
    n_sub : int, optional
        RK4 substeps per interval (default as :func:`pbrlab.simulate.simulate`).
    record : bool
        Keep the trajectories X, y, D, F_est (memory 32 N (n + 1) bytes).
    chunk : int
        Runs per kernel call.

    Returns
    -------
    BatchResult

    Examples
    --------
    >>> import numpy as np
    >>> res = simulate_batch({"controller": ["model-free"] * 3, "seed": np.arange(3)})
    >>> res.metrics["offset_pct"].shape
    (3,)
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    Ts = check_positive("Ts", Ts, "h")
    n, n_sub = _sampling_grid(sc, Ts, n_sub)
    Bounds(D_min, D_max)  # checks
    if int(chunk) != chunk or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    p = _pack(runs, Ts, n, float(sc.X0))
    N = p["kind"].size

    t = Ts * np.arange(n + 1)
    q0 = np.asarray(sc.light(t), dtype=float)
    q_stage = stage_light(sc, t[:-1], Ts, n_sub)  # the light simulate_many gives RK4
    y_ref = np.asarray(sc.reference(t), dtype=float)
    y_ref_dot = np.asarray(sc.reference.derivative(t), dtype=float)
    r_end = y_ref[1:].copy()  # the error at an interval's end uses its phase's reference
    for tb in sc.reference.times:
        if 0.0 < tb < sc.duration:
            kb = int(round(tb / Ts))
            r_end[kb - 1] = y_ref[kb - 1]
    start = sc.phases()[-1][0]
    k_phase = int(round(start / Ts))
    k_tail = max(k_phase, int(np.searchsorted(t, sc.duration - LAST_HOURS - 1e-9 * Ts)))
    n_max = int(max(2, p["nwin"].max(initial=2)))
    if n_max > WINDOW_TABLE_MAX:
        raise ValueError(f"tau / Ts = {n_max} samples (on a horizon of {n}); the batch engine's iP windows "
                         f"hold at most {WINDOW_TABLE_MAX}: raise Ts or shorten tau")
    Wy, Wu = K.estimator_tables(n_max, Ts, estimator_weights)

    out = np.empty((N, K.N_METRICS))
    shape = (N, n + 1) if record else (1, 1)
    X_out, Y_out, D_out, F_out = (np.full(shape, np.nan) for _ in range(4))
    step = max(1, min(int(chunk), NOISE_BUDGET // (n + 1)))  # the noise array stays under NOISE_BUDGET doubles
    for a in range(0, N, step):
        b = min(N, a + step)
        eps = np.zeros((b - a, n + 1))
        for j in np.nonzero(p["noise"][a:b] > 0)[0]:
            eps[j] = np.random.default_rng(p["seed"][a + j]).standard_normal(n + 1)
        sl = slice(a, b) if record else slice(0, 1)
        K.run_batch(p["kind"][a:b], p["plant"][a:b], p["model"][a:b], p["tune"][a:b], p["nwin"][a:b],
                    p["quad"][a:b], p["X0"][a:b], p["noise"][a:b], eps, t, q0, q_stage, y_ref, y_ref_dot, r_end,
                    n_sub, float(D_min), float(D_max), k_tail, k_phase, Wy, Wu, bool(record),
                    X_out[sl], Y_out[sl], D_out[sl], F_out[sl], out[a:b])
    metrics = {name: out[:, j] for j, name in enumerate(METRICS)}
    metrics["washout"] = metrics["washout"] > 0.5
    rec = (lambda arr: arr) if record else (lambda arr: None)
    return BatchResult(metrics=metrics, t=t, q0=q0, y_ref=y_ref, X=rec(X_out), y=rec(Y_out), D=rec(D_out),
                       F_est=rec(F_out), scenario=f"{sc.name}/v{sc.version}", Ts=Ts, n_sub=n_sub,
                       D_min=float(D_min), D_max=float(D_max))


__all__ = ["CHUNK", "KINDS", "METRICS", "RUN_COLUMNS", "TUNINGS", "BatchResult", "simulate_batch"]
