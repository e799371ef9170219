"""Many closed loops at once: :func:`simulate_batch`.

Each run is one row of a column table (a mapping of names to equal-length arrays):
which controller, its tuning, the plant's and the controller model's parameters, the
noise level and the seed. All runs of a batch share the scenario, Ts and the actuator
bounds. The runs are simulated by the compiled closed loop of :mod:`pbrlab.loop` (the engine of
:func:`pbrlab.simulate.simulate` too), in chunks so that memory stays bounded; figures of
merit accumulate on the fly (the accumulator of :mod:`pbrlab.metrics`), and full
trajectories are kept only when asked for (``record=True``).

Same answers as the single-run simulator
----------------------------------------
One engine: a single run of a built-in controller is a batch of one. Run i draws
``numpy.random.default_rng(seed_i).standard_normal(n + 1)`` exactly as a single run with that
seed does. The metrics are those of :func:`pbrlab.metrics.run_metrics` for the whole run, plus
the offset, reach and settling times of the last constant-reference phase. Every
controller's bounds are the batch's.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks, config, loop
from ..control.base import Bounds
from ..metrics import NFIG, NRUN, RUN_FIGURES, whole_run
from ..models import X_MAX, PlantParams, SimplifiedParams
from ..models.kernels import pack
from ..registry import KINDS, LAWS, NOISE_MAX, SEED_MAX, TUNINGS
from ..sampling import check_Ts, sampling_grid
from ..scenarios import Scenario, get_scenario
from ..sensors import SENSORS, check_sensors, loop_draws
from ..simulate import case_of
from ..stepper import check_incident
from .led import split_led
from .measured import PREFIX, readings, split_columns
from .result import MODEL_FIELDS, PLANT_FIELDS, BatchResult

Array = NDArray[np.float64]



def _options() -> dict[str, tuple[str, ...]]:
    """The string columns of the registered laws and their allowed values (first: the default)."""
    out: dict[str, tuple[str, ...]] = {}
    for law in LAWS:
        out.update(law.options)
    return out


def _defaults() -> dict[str, object]:
    """The accepted run columns and their defaults now (one snapshot of the registered laws and the config)."""
    plant, model = PlantParams(), SimplifiedParams()
    return {"controller": None, "seed": config.get("loop.seed"), "noise": config.get("loop.noise"), "X0": None,
            **{k: v[0] for k, v in _options().items()},
            **{k: config.get(f"{law.name}.{k}") for law in LAWS for k in law.tunings},
            **{f"plant.{k}": getattr(plant, k) for k in PLANT_FIELDS},
            **{f"model.{k}": getattr(model, k) for k in MODEL_FIELDS}}


class _RunColumns(Mapping):
    """The accepted run columns and their defaults (a live view of the registered laws)."""

    def __getitem__(self, name: str) -> object:
        return _defaults()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(_defaults())

    def __len__(self) -> int:
        return len(_defaults())


RUN_COLUMNS: Mapping[str, object] = _RunColumns()
"""Accepted run columns and their defaults (``controller`` is required; X0 defaults to
the scenario's; tunings and options from the registered laws, :data:`pbrlab.registry.LAWS`).
``plant.<field>`` / ``model.<field>`` set a field of :class:`~pbrlab.models.PlantParams` /
:class:`~pbrlab.models.SimplifiedParams` (the growth model of a law that uses one)."""

METRICS = RUN_FIGURES
"""Per-run figures and their units (:data:`pbrlab.metrics.RUN_FIGURES`)."""

CHUNK = 4096
"""Runs per kernel call (fewer for long horizons, see NOISE_BUDGET)."""
NOISE_BUDGET = 1 << 23
"""Most noise draws held at once (64 MiB): a kernel call takes at most NOISE_BUDGET / (n + 1) runs."""


def _column(runs: Mapping[str, ArrayLike], name: str, N: int, dtype, defaults: Mapping[str, object]) -> np.ndarray:
    """The float column ``name`` (its default in ``defaults`` where absent, as a read-only broadcast view: no memory
    per run); TypeError for bools, strings or other non-numbers."""
    if name not in runs:
        return np.broadcast_to(np.asarray(defaults[name], dtype=dtype), (N,))
    return checks.numeric(f"run column {name!r}", runs[name]).astype(dtype).reshape(N)


def _check(name: str, v: np.ndarray, ok: np.ndarray, allowed: str) -> None:
    if not np.all(ok):
        bad = v[~ok][0]
        bad = bad.item() if isinstance(bad, np.generic) else bad
        raise ValueError(f"run column {name!r}: {bad!r} is not allowed; {allowed}")


def _names(runs: Mapping, name: str, allowed: tuple[str, ...], N: int,
           defaults: Mapping[str, object]) -> tuple[np.ndarray, np.ndarray]:
    if name not in runs:  # the default: a broadcast view
        return (np.broadcast_to(np.asarray(str(defaults[name])), (N,)),
                np.broadcast_to(np.int64(allowed.index(str(defaults[name]))), (N,)))
    raw = np.asarray(runs[name])
    # a copy (never a view of the caller's array: the result's columns must not change with it)
    vals = raw.reshape(-1).copy() if raw.dtype.kind == "U" else np.asarray(raw, dtype=object).reshape(-1)
    names = vals if vals.dtype.kind == "U" else vals.astype(str)
    # each distinct value looked up once (a column of N names holds a few)
    uniq, inverse = np.unique(names, return_inverse=True)
    codes = np.array([allowed.index(str(v)) if str(v) in allowed else -1 for v in uniq], dtype=np.int64)
    codes = codes[np.asarray(inverse, np.int64).reshape(-1)]
    _check(name, vals, codes >= 0, f"choose from {', '.join(allowed)}")
    return names, codes


def _packed(runs: Mapping, prefix: str, cls, fields: tuple[str, ...], N: int,
            defaults: Mapping[str, object]) -> tuple[np.ndarray, np.ndarray, dict]:
    """The distinct packed parameter sets (M, NPACK), the set of each run (N,) and the columns; every distinct set
    is checked by the dataclass."""
    cols = {k: _column(runs, f"{prefix}.{k}", N, float, defaults) for k in fields}
    given = [k for k in fields if f"{prefix}.{k}" in runs]  # only these can differ between runs
    base = {k: float(cols[k][0] if N else np.asarray(defaults[f"{prefix}.{k}"], dtype=float)) for k in fields}
    if not given or not N:
        sets, inverse = [base], np.zeros(N, np.int64)
    else:
        table = np.stack([cols[k] for k in given], axis=1)
        rows, inverse = np.unique(table, axis=0, return_inverse=True)
        sets = [base | dict(zip(given, row.tolist())) for row in rows]
    packs = []
    for values in sets:
        try:
            packs.append(pack(cls(**values)))
        except ValueError as exc:
            raise ValueError(f"run columns {prefix}.*: {exc}") from None
    return np.stack(packs), np.asarray(inverse, np.int64).reshape(N), {f"{prefix}.{k}": v for k, v in cols.items()}


@dataclass(frozen=True)
class _Table:
    """A checked run table: the filled-in columns and what packing any rows of it needs (:func:`_pack`)."""

    columns: dict[str, np.ndarray]
    codes: np.ndarray
    plants: np.ndarray
    plant_of: np.ndarray
    models: np.ndarray
    model_of: np.ndarray
    Ts: float
    n: int
    bounds: Bounds

    @property
    def N(self) -> int:
        return int(self.codes.size)


def _table(runs: Mapping[str, ArrayLike], Ts: float, n: int, X0_default: float, bounds: Bounds) -> _Table:
    """Check a run table (every column, every distinct parameter set) and fill in its defaults."""
    allowed = _defaults()  # one snapshot, not a table per column
    options = _options()
    unknown = sorted(set(runs) - set(allowed))
    if unknown:
        raise ValueError(f"unknown run column {unknown[0]!r}; allowed: controller, seed, noise, X0, "
                         f"{', '.join([*options, *TUNINGS])}, plant.<PlantParams field>, "
                         "model.<SimplifiedParams field>")
    if "controller" not in runs:
        raise ValueError(f"the run table needs a 'controller' column ({', '.join(KINDS)})")
    N = np.asarray(runs["controller"]).reshape(-1).size
    for name, col in runs.items():
        if np.ndim(col) != 1 or len(col) != N:
            raise ValueError(f"run column {name!r} must be 1-D with one entry per run ({N}), "
                             f"got shape {np.shape(col)}")
    ctrl, codes = _names(runs, "controller", tuple(KINDS), N, allowed)
    opt = {k: _names(runs, k, allowed_values, N, allowed)[0] for k, allowed_values in options.items()}
    if "seed" in runs:
        seed_raw = np.asarray(runs["seed"])
        if N and seed_raw.dtype.kind not in "iu":
            raise ValueError(f"run column 'seed' must hold integers in [0, 2**63 - 1], got dtype {seed_raw.dtype}")
        if N and seed_raw.dtype.kind == "u":
            _check("seed", seed_raw, seed_raw <= SEED_MAX, "seeds are integers in [0, 2**63 - 1]")
        seed = seed_raw.astype(np.int64)
    else:
        seed = np.broadcast_to(np.int64(config.get("loop.seed")), (N,))
    _check("seed", seed, seed >= 0, "seeds are integers in [0, 2**63 - 1]")
    noise = _column(runs, "noise", N, float, allowed)
    _check("noise", noise, np.isfinite(noise) & (noise >= 0) & (noise < NOISE_MAX),
           f"noise is a fraction of X in [0, {NOISE_MAX:g})")
    X0 = np.broadcast_to(np.float64(X0_default), (N,)) if "X0" not in runs else _column(runs, "X0", N, float, allowed)
    _check("X0", X0, np.isfinite(X0) & (X0 > 0) & (X0 <= X_MAX), f"X0 lies in (0, {X_MAX:g}] kg m^-3")
    tune = {k: _column(runs, k, N, float, allowed) for k in TUNINGS}
    for k, t in TUNINGS.items():
        ok = np.isfinite(tune[k]) & ((tune[k] > 0) if t.rule == "positive" else (tune[k] != 0))
        _check(k, tune[k], ok, f"must be finite and {'> 0' if t.rule == 'positive' else 'nonzero'} {t.unit}")
    plants, plant_of, plant_cols = _packed(runs, "plant", PlantParams, PLANT_FIELDS, N, allowed)
    models, model_of, model_cols = _packed(runs, "model", SimplifiedParams, MODEL_FIELDS, N, allowed)
    columns = {"controller": ctrl, "seed": seed, "noise": noise, "X0": X0, **opt, **tune, **plant_cols,
               **model_cols}
    return _Table(columns, np.asarray(codes), plants, plant_of, models, model_of, float(Ts), int(n), bounds)


def _pack(tab: _Table, a: int, b: int) -> loop.Runs:
    """Runs a..b-1 of a checked table, packed for :func:`pbrlab.loop.run_loops` (a ValueError names a run column
    whose value its law cannot take)."""
    N = b - a
    out = loop.empty_runs(N)
    c = tab.columns
    out.X0[:], out.noise[:], out.seed[:] = c["X0"][a:b], c["noise"][a:b], c["seed"][a:b]
    out.plant[:] = tab.plants[tab.plant_of[a:b]]
    out.lim[:, loop.L_DMIN], out.lim[:, loop.L_DMAX] = tab.bounds.D_min, tab.bounds.D_max
    for rows, code, packed in _law_packs(tab, a, b):
        out.put(rows, code, packed)
    return out


def _two_input(packed: loop.Runs, tab: _Table, a: int, b: int, led: np.ndarray | None,
               levels: Mapping[str, np.ndarray]) -> None:
    """Rows a..b-1's LED (``led`` (N, 4), None: none) and the noise levels of the sensors their laws read."""
    if led is not None:
        packed.led[:] = led[a:b]
    for j, name in enumerate(SENSORS):
        if name in levels:
            reads = np.array([name in law.sensors for law in LAWS])[tab.codes[a:b]]
            packed.sensor_noise[:, j] = np.where(reads, levels[name][a:b], 0.0)


def _law_packs(tab: _Table, a: int, b: int) -> Iterator[tuple[np.ndarray, int, Any]]:
    """For each law with runs in a..b-1: those rows (relative to a), its code and its
    :class:`~pbrlab.control.law.Packed` (``law.pack_columns``; a ValueError names a run column it refuses)."""
    codes = tab.codes[a:b]
    for code, law in enumerate(LAWS):
        rows = np.nonzero(codes == code)[0]
        if rows.size == 0:
            continue
        cols = {k: v[a:b][rows] for k, v in tab.columns.items()}
        if law.uses_model:
            cols["model"] = tab.models[tab.model_of[a:b][rows]]
        yield rows, code, law.pack_columns(cols, tab.Ts, tab.n, np.full(rows.size, tab.bounds.D_min))


def _validate(tab: _Table, block: int) -> None:
    """Every law's checks of its run columns (``law.pack_columns``) on all runs of a table, block by block, the
    packed rows thrown away (memory of one block): a refusal comes before any run is simulated."""
    for a in range(0, tab.N, block):
        for _ in _law_packs(tab, a, min(tab.N, a + block)):
            pass


def pack_runs(runs: Mapping[str, ArrayLike], Ts: float, n: int, X0_default: float,
              bounds: Bounds) -> tuple[loop.Runs, dict[str, np.ndarray]]:
    """Check a run table and pack it for :func:`pbrlab.loop.run_loops`; also return the filled-in columns.

    Parameters
    ----------
    runs : mapping of str to array_like
        The run table (see :func:`simulate_batch`).
    Ts : float
        Sampling period [h].
    n : int
        Sample intervals of a run (a count).
    X0_default : float
        Initial biomass of runs that do not set X0 [kg m^-3].
    bounds : Bounds
        The batch's bounds on D [h^-1].
    """
    tab = _table(runs, Ts, n, X0_default, bounds)
    return _pack(tab, 0, tab.N), tab.columns


PACK_BLOCK = 1 << 16
"""Runs packed at once by :func:`simulate_batch` (the packed rows and the phase figures of a block: about 1 KiB a
run); a table of more runs is packed block by block. Every block's law columns are checked (``law.pack_columns``,
its result thrown away) before the first run is simulated, so a law's refusal of a run column (a ValueError) comes
before any simulation, whichever row holds it; the memory stays that of one block."""


def simulate_batch(runs: Mapping[str, ArrayLike], scenario: str | Scenario = "light-step", Ts: float | None = None,
                   *, D_min: float | None = None, D_max: float | None = None, n_sub: int | None = None,
                   record: bool = False, chunk: int = CHUNK, sensors: Sequence[str] | None = None) -> BatchResult:
    """Simulate N sampled-data closed loops of one scenario at once.

    Parameters
    ----------
    runs : mapping of str to array_like
        The run table: 1-D columns of one length N, names from :data:`RUN_COLUMNS`.
        ``controller`` (any registered kind, :data:`pbrlab.registry.KINDS`: ``"model-based"``,
        ``"model-free"``, ``"pi"``, ``"extremum-seeking"``, ``"growth-rate"`` and any law registered
        since) is required; every other column has a default (Table 1, Table 2, the paper's tunings,
        1 % noise, seed 0). The columns are copied; those left to their default come back in
        :attr:`BatchResult.columns` as read-only broadcast views.
    scenario : str or Scenario
        E.g. ``"light-step"`` (see :data:`pbrlab.scenarios.SCENARIOS`); a name is built for
        this Ts and these bounds (:func:`pbrlab.scenarios.get_scenario`).
    Ts : float
        Sampling period [h]; the horizon and the scenario's steps must be whole multiples.
    D_min, D_max : float
        Actuator bounds [h^-1].
    n_sub : int, optional
        RK4 substeps per interval (a count; default as :func:`pbrlab.simulate.simulate`).
    record : bool
        Keep the trajectories X, y, D, F_est (memory 32 N (n + 1) bytes, and 8 N (n + 1) more per sensor).
    chunk : int
        Runs per kernel call (a count), >= 1.
    sensors : sequence of str, optional
        Measurements besides y to record (:data:`pbrlab.sensors.SENSORS`: ``"light_back"``, ``"oxygen_rate"``;
        needs ``record=True``): computed after the loop from each run's true X and q0, with noise streams of
        their own (:mod:`pbrlab.batch.measured`), so every other number is that of the batch without them.
        A run column ``sensor.<name>`` sets a sensor's noise level per run (a fraction, default ``config``
        ``sensor.<name>``). A law that reads a sensor (``Law.sensors``) gets its readings in the loop, from the
        same streams, whatever is recorded (``sensor.<name>`` sets its level too).

    Notes
    -----
    Light as a second actuator: the run columns ``q_led_init``, ``q_led_min``, ``q_led_max``
    [µmol m^-2 s^-1] and ``q_led_rate`` [µmol m^-2 s^-1 h^-1] give a run an LED (:mod:`pbrlab.batch.led`; all
    absent or nan: no LED), whose light adds to the scenario's; a two-input law moves it, any other law holds it
    at q_led_init. ``BatchResult.q_led`` (recorded runs) holds the LED light applied over each interval.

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
    Ts = check_Ts(config.get("loop.Ts", Ts))
    bounds = Bounds(config.get("loop.D_min", D_min), config.get("loop.D_max", D_max))
    record = checks.flag("record", record)
    if n_sub is not None:
        n_sub = checks.integer("n_sub", n_sub, low=1, high=10**5)
    sc = get_scenario(scenario, Ts=Ts, bounds=bounds) if isinstance(scenario, str) else scenario
    grid = sampling_grid(sc, Ts, n_sub)
    chunk = checks.integer("chunk", chunk, low=1)
    names = check_sensors(sensors)
    if names and not record:
        raise ValueError("sensors are measured on the recorded runs: pass record=True with sensors")
    n = grid.n
    N_rows = np.asarray(runs["controller"]).reshape(-1).size if "controller" in runs else 0
    kinds = set(np.asarray(runs["controller"]).astype(str).reshape(-1)) if "controller" in runs else set()
    read = {s for law in LAWS if law.name in kinds for s in law.sensors}  # the sensors the table's laws read
    runs, led, led_cols = split_led(runs, N_rows)
    runs, levels = split_columns(runs, check_sensors(tuple(read | set(names))), N_rows)
    tab = _table(runs, Ts, n, float(sc.X0), bounds)
    tab.columns.update({PREFIX + s: v for s, v in levels.items()})
    tab.columns.update(led_cols)
    N = tab.N
    case = case_of(sc, grid, bounds)
    if led is not None:
        on = ~np.isnan(led).all(axis=1)
        check_incident(case, float(np.max(led[on, loop.LED_COLUMNS.index("q_led_max")])), "run column 'q_led_max'")
    shape = (N, n + 1) if record else (1, 1)
    traj = tuple(np.full(shape, np.nan) for _ in range(4))
    QL = np.full((N, n + 1), np.nan) if record and led is not None else None
    led_int = np.full(N, np.nan)
    step = max(1, min(int(chunk), NOISE_BUDGET // (n + 1)))  # the noise array stays under NOISE_BUDGET doubles
    block = max(step, PACK_BLOCK // step * step)  # whole kernel chunks per packed block
    metrics: dict[str, np.ndarray] = {}
    if N > block:  # every block's law columns checked first, one block's memory at a time: no refusal after a run
        _validate(tab, block)
    packed = _pack(tab, 0, min(N, block))  # the first block packed before any run (all of a table up to a block)
    for a0 in range(0, max(N, 1), block):
        b0 = min(N, a0 + block)
        if a0:
            packed = _pack(tab, a0, b0)
        _two_input(packed, tab, a0, b0, led, levels)
        out = np.empty((b0 - a0, case.plan.n_phases, NFIG))
        run_out = np.empty((b0 - a0, NRUN))
        for a in range(a0, b0, step):
            b = min(b0, a + step)
            part = packed.rows(a - a0, b - a0)
            sl = slice(a, b) if record else slice(0, 1)
            draws = loop_draws(part.seed, part.sensor_noise, n) if read else None
            loop.run_loops(part, case, loop.noise_draws(part, n), record, out[a - a0:b - a0],
                           run_out[a - a0:b - a0], tuple(arr[sl] for arr in traj), draws=draws,
                           led_traj=None if QL is None else QL[a:b], led_out=led_int[a:b])
        for k, v in whole_run(out, run_out, case.t, case.washout_x, led_int[a0:b0]).items():
            if k not in metrics:
                metrics[k] = np.empty(N, dtype=v.dtype)
            metrics[k][a0:b0] = v
    q_in = case.q0  # the light at each sample: ambient + the LED's held over the interval before it (q_led_init)
    if QL is not None and led is not None:
        q_in = case.q0 + np.nan_to_num(np.concatenate([led[:, :1], QL[:, :-1]], axis=1), nan=0.0)
    measured = readings(names, traj[0], q_in, tab.columns, PLANT_FIELDS, tab.plant_of) if names else {}
    rec = (lambda arr: arr) if record else (lambda arr: None)
    return BatchResult(metrics=metrics, t=case.t, q0=case.q0, y_ref=case.y_ref, X=rec(traj[0]), y=rec(traj[1]),
                       D=rec(traj[2]), F_est=rec(traj[3]), scenario=f"{sc.name}/v{sc.version}", Ts=Ts,
                       n_sub=grid.n_sub, D_min=bounds.D_min, D_max=bounds.D_max, columns=tab.columns,
                       sensors=measured, q_led=QL)


__all__ = ["CHUNK", "METRICS", "RUN_COLUMNS", "BatchResult", "pack_runs", "simulate_batch"]
