"""The economic study past the paper (computed here, drawn in :mod:`pbrlab.report.economic`).

* The dynamic optimum of net production on ``daylight`` (50 h, Ts = 0.1 h) beside the bound
  int P*(q0(t)) dt, the greedy follower of X*(q0(t)) and constant setpoints
  (:func:`pbrlab.optimal.compare`, cross-checked from one first guess).
* The economic MPC (:class:`pbrlab.optimal.mpc.EconomicMPC`, 24 h receding horizon, re-solved every
  5 samples) in closed loop on ``daylight`` under 1 % noise, 20 seeds, with each model: the plant
  (Table 1) and the simplified model of Table 2 at mu0 = 0.07, 0.14 and 0.21 h^-1. Net production is
  the RK4 quadrature of the plant's X under the D applied (as the optimum's), as a share of the optimum
  (mean and sample standard deviation over seeds, ddof = 1; 0 for a single seed). The applied D lies
  in its bounds by construction (the MPC and :func:`pbrlab.simulate` clip it), so what is reported is
  the MPC's move before the clip (``D_raw``): how many samples it left the bounds. The lowest X is
  taken over t > 0 (X(0) is the scenario's X0, not a result).
* The tuned designs against the paper's tunings: read from a finished tune (``pbrlab tune``), or
  run here from a spec.

:func:`run_economic` computes all three into a folder it is given (the tune's store goes there); the
tune is loaded (:func:`load_tune`) before anything is computed, so a bad spec is one line at once.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from ..metrics import WASHOUT_X, run_metrics
from ..modelfile import read_model
from ..models import GrowthModel, SimplifiedModel, TakacheModel
from ..optimal import Comparison, compare, evaluate, make_problem
from ..optimal.mpc import EconomicMPC
from ..reference import attainable_reference
from ..scenarios import get_scenario
from ..setpoint import optimal_setpoint
from ..simulate import simulate
from ..tune import TuneSpec, load_tune_spec, run_tune

SCENARIO = "daylight"
MODELS: dict[str, tuple[str, float | None]] = {"plant": ("plant", None), "simplified mu0=0.07": ("simplified", 0.07),
                                                "simplified mu0=0.14": ("simplified", 0.14),
                                                "simplified mu0=0.21": ("simplified", 0.21)}
"""The MPC's models by label: the plant (Table 1) or the simplified model (Table 2) at mu0 [h^-1]."""
DEFAULT_TUNE_SPEC = Path(__file__).resolve().parents[2] / "examples" / "tune.toml"
"""The tune spec run when no tune is given (present in a source checkout)."""


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the closed-loop MPC runs.

    Attributes
    ----------
    seeds : int
        Noise seeds per model (a count), 0..seeds-1.
    noise : float
        Measurement noise (fraction of X).
    Ts : float
        Sampling period [h].
    horizon : float
        MPC horizon [h].
    every : int
        Re-solve every this many samples (a count).
    n_sub : int
        RK4 substeps per interval of the MPC's prediction (a count).
    duration : float, optional
        Horizon of the run [h] (default the scenario's 50 h).
    model_file : str, optional
        A model file (:mod:`pbrlab.modelfile`) whose model the MPC also runs with, beside :data:`MODELS`,
        as the model labelled :data:`FILE_LABEL`.
    """

    seeds: int = 20
    noise: float = 0.01
    Ts: float = 0.1
    horizon: float = 24.0
    every: int = 5
    n_sub: int = 1
    duration: float | None = None
    model_file: str | None = None


FILE_LABEL = "model file"
"""Label of the MPC's model read from ``MPCSettings.model_file``."""


def model_labels(s: MPCSettings) -> list[str]:
    """The MPC's models of a study, by label: :data:`MODELS`, then :data:`FILE_LABEL` with a model file.

    Parameters
    ----------
    s : MPCSettings
        The settings.
    """
    return list(MODELS) + ([FILE_LABEL] if s.model_file is not None else [])


def _scenario(s: MPCSettings):
    sc = get_scenario(SCENARIO)
    if s.duration is not None:
        sc = dataclasses.replace(sc, duration=float(s.duration))
    return sc


def _model(label: str, s: MPCSettings):
    if label == FILE_LABEL:
        return read_model(cast(str, s.model_file)).growth_model()  # a label of the file only when it is given
    kind, mu0 = MODELS[label]
    return TakacheModel() if kind == "plant" else SimplifiedModel(mu0=cast(float, mu0))  # a float for "simplified"


def economic_mpc(scenario, model: GrowthModel, s: MPCSettings) -> EconomicMPC:
    """The :class:`~pbrlab.optimal.mpc.EconomicMPC` of ``model`` on ``scenario``'s light with the settings ``s``
    (the default ``make`` of :func:`mpc_run`).

    Parameters
    ----------
    scenario : Scenario
        Its light is the forecast.
    model : TakacheModel or SimplifiedModel
        The model it predicts with.
    s : MPCSettings
        Ts [h], horizon [h], every and n_sub (counts), noise (a fraction of X).
    """
    return EconomicMPC(scenario, model, Ts=s.Ts, horizon=s.horizon, every=s.every, n_sub=s.n_sub, noise=s.noise)


def mpc_run(label: str, seed: int, s: MPCSettings, model: GrowthModel | None = None,
            make: Callable | None = None) -> dict:
    """One closed loop of the MPC with model ``label`` and noise seed ``seed``; its figures (a dict).

    Parameters
    ----------
    label : str
        A label of :func:`model_labels`, or the name of ``model``.
    seed : int
        Noise seed (dimensionless).
    s : MPCSettings
        The settings.
    model : TakacheModel or SimplifiedModel, optional
        The MPC's model (default the one of :data:`MODELS` named ``label``).
    make : callable, optional
        ``make(scenario, model, s)`` -> the controller, an MPC with ``bounds``, the counters and diagnostics of
        :class:`~pbrlab.optimal.mpc.EconomicMPC` (default :func:`economic_mpc`); its ``estimates`` (a dict of
        parameter estimates) and ``alarms`` (a count), if it has them, are kept at the end of the run.
    """
    sc = _scenario(s)
    c = (economic_mpc if make is None else make)(sc, _model(label, s) if model is None else model, s)
    t0 = time.perf_counter()
    tr = simulate(sc, c, noise=s.noise, Ts=s.Ts, seed=seed)
    wall = time.perf_counter() - t0
    X, H = evaluate(make_problem(sc, "net", Ts=s.Ts), tr.D[:-1])
    raw = np.asarray(tr.extras["D_raw"], dtype=float)
    outside = (raw < c.bounds.D_min) | (raw > c.bounds.D_max)
    excess = np.maximum(c.bounds.D_min - raw, raw - c.bounds.D_max)
    X_min = float(tr.X[1:].min())
    return {"model": label, "seed": seed, "net": float(H + X[-1] - X[0]), "harvested": float(H),
            "D_min": float(tr.D.min()), "D_max": float(tr.D.max()),
            "D_raw_outside": int(np.sum(outside | ~np.isfinite(raw))),
            "D_raw_excess": float(max(0.0, np.nanmax(excess))) if np.any(np.isfinite(excess)) else 0.0,
            "X_min": X_min, "washout": bool(X_min < WASHOUT_X), "solves": c.solves, "retries": c.retries,
            "failures": c.failures, "timeouts": c.timeouts, "solve_time_mean": float(np.mean(c.solve_times)),
            "solve_time_max": float(np.max(c.solve_times)), "wall": wall,
            "total_variation_D": run_metrics(tr, sc.phases()).total_variation_D,
            "estimates": {k: float(v) for k, v in getattr(c, "estimates", {}).items()},
            "alarms": int(getattr(c, "alarms", 0)),
            "trajectory": {"t": tr.t.tolist(), "X": tr.X.tolist(), "D": tr.D.tolist(),
                           **{k: list(map(float, v)) for k, v in tr.extras.items()}} if seed == 0 else None}


def _job(args: tuple[str, int, MPCSettings, GrowthModel | None, Callable | None]) -> dict:
    return mpc_run(*args)


def mpc_study(s: MPCSettings, optimum_net: float, workers: int = 1, say: Callable[[str], None] | None = None,
              models: dict[str, GrowthModel | None] | None = None, make: Callable | None = None) -> dict:
    """Closed loops of every model of ``models`` (default :func:`model_labels`) over ``s.seeds`` seeds; per-model rows.

    A row's ``share_sd`` is the sample standard deviation over seeds (ddof = 1; 0 for one seed);
    ``X_min`` the lowest X over t > 0 [kg m^-3]; ``D_raw_outside`` the samples whose move before the
    clip left the bounds (a count) and ``D_raw_excess`` by how much at most [h^-1].

    Parameters
    ----------
    s : MPCSettings
        The settings.
    optimum_net : float
        Net production of the dynamic optimum on the same case [kg m^-3] (the reference of the share).
    workers : int
        Processes (a count); 1 runs in this process.
    say : callable, optional
        Progress, one line each.
    models : dict of str to GrowthModel or None, optional
        The MPC's models by label, None for the one of :data:`MODELS` of that label (default :func:`model_labels`).
    make : callable, optional
        The controller of each run (:func:`mpc_run`'s; picklable where ``workers`` > 1).
    """
    models = dict.fromkeys(model_labels(s)) if models is None else models
    labels = list(models)
    jobs = [(label, seed, s, models[label], make) for label in labels for seed in range(s.seeds)]
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            runs = list(ex.map(_job, jobs))
    else:
        runs = []
        for j in jobs:
            runs.append(_job(j))
            if say is not None and j[1] == s.seeds - 1:
                say(f"economic MPC, model {j[0]}: {s.seeds} seeds done")
    rows, trajectories = [], {}
    for label in labels:
        mine = [r for r in runs if r["model"] == label]
        share = np.array([r["net"] / optimum_net for r in mine])
        rows.append({"model": label, "runs": len(mine), "share_mean": float(share.mean()),
                     "share_sd": float(share.std(ddof=1)) if share.size > 1 else 0.0,
                     "share_min": float(share.min()), "share_max": float(share.max()),
                     "net_mean": float(np.mean([r["net"] for r in mine])),
                     "D_raw_outside": sum(r["D_raw_outside"] for r in mine),
                     "D_raw_excess": max(r["D_raw_excess"] for r in mine), "washouts": sum(r["washout"] for r in mine),
                     "X_min": min(r["X_min"] for r in mine), "solves": sum(r["solves"] for r in mine),
                     "retries": sum(r["retries"] for r in mine),
                     "failures": sum(r["failures"] for r in mine), "timeouts": sum(r["timeouts"] for r in mine),
                     "solve_time_mean": float(np.average([r["solve_time_mean"] for r in mine],
                                                         weights=[r["solves"] for r in mine])),
                     "solve_time_max": max(r["solve_time_max"] for r in mine)})
        trajectories[label] = next((r["trajectory"] for r in mine if r["trajectory"] is not None), None)
    return {"rows": rows, "runs": [{k: v for k, v in r.items() if k != "trajectory"} for r in runs],
            "trajectories": trajectories}


def read_tune(result: str | Path) -> dict:
    """A finished tune's ``summary.json`` and ``pareto.csv`` (its ``result`` folder, or the store above it).

    Parameters
    ----------
    result : str or Path
        The tune's result folder (``OUT/result``) or its store ``OUT``.

    Raises
    ------
    ValueError
        One line if the folder holds no finished tune.
    """
    folder = Path(result)
    if not (folder / "summary.json").is_file() and (folder / "result" / "summary.json").is_file():
        folder = folder / "result"
    if not ((folder / "summary.json").is_file() and (folder / "pareto.csv").is_file()):
        raise ValueError(f"tune folder {str(result)!r} holds no summary.json and pareto.csv of a finished tune")
    summary = json.loads((folder / "summary.json").read_text())
    with open(folder / "pareto.csv", newline="") as fh:
        pareto = list(csv.DictReader(fh))
    fronts: dict[str, list[tuple[float, float]]] = {}
    for row in pareto:
        fronts.setdefault(row["design"], []).append((float(row["TV"]), float(row["J"])))
    designs = [{"label": d["label"], "kind": d["kind"], "paper": d["paper"], "validation": d["validation"]}
               for d in summary["designs"]]
    return {"name": summary["name"], "objective": summary["objective"], "scenarios": summary["scenarios"],
            "folder": str(folder), "designs": designs, "pareto": {k: sorted(v) for k, v in fronts.items()}}


@dataclass(frozen=True)
class EconomicStudy:
    """The three parts of the economic study (module docstring).

    Attributes
    ----------
    comparison : Comparison
        The dynamic optimum beside the bound and the simpler policies.
    greedy : dict
        ``t`` [h], ``X`` [kg m^-3], ``D`` [h^-1] of the greedy follower and ``X_star`` = X*(q0(t)) [kg m^-3].
    mpc : dict
        :func:`mpc_study`'s rows, runs and seed-0 trajectories.
    settings : MPCSettings
        The settings of the closed-loop runs.
    tune : dict or None
        :func:`read_tune` of the tune (None when none was given or found).
    seconds : dict
        Wall-clock time of each part [s].
    """

    comparison: Comparison
    greedy: dict
    mpc: dict
    settings: MPCSettings
    tune: dict | None
    seconds: dict = field(default_factory=dict)

    @property
    def optimum_net(self) -> float:
        """Net production of the dynamic optimum [kg m^-3]."""
        return float(self.comparison.net["optimum"])


def load_tune(tune: str | Path | TuneSpec | dict | None) -> TuneSpec | dict | None:
    """The tune of the study, checked before any work: a spec (``.toml``: :func:`pbrlab.tune.load_tune_spec`),
    a finished tune (a folder: :func:`read_tune`), or None; default ``examples/tune.toml`` if present.

    Parameters
    ----------
    tune : str, Path, TuneSpec, dict or None
        A spec's file, a finished tune's folder, an already loaded spec or :func:`read_tune` dict.

    Raises
    ------
    ValueError
        One line: a path that does not exist, a spec that does not load, a folder with no finished tune.
    """
    if isinstance(tune, TuneSpec | dict):
        return tune
    spec = Path(tune) if tune is not None else (DEFAULT_TUNE_SPEC if DEFAULT_TUNE_SPEC.is_file() else None)
    if spec is None:
        return None
    if not spec.exists():
        raise ValueError(f"tune {str(spec)!r} does not exist (give a tune's result folder or a .toml spec)")
    return load_tune_spec(spec) if spec.suffix == ".toml" else read_tune(spec)


def run_economic(folder: str | Path, *, settings: MPCSettings | None = None,
                 tune: str | Path | TuneSpec | dict | None = None, workers: int = 1,
                 say: Callable[[str], None] | None = None) -> EconomicStudy:
    """Compute the economic study; a tune spec is run into ``folder/tune``.

    Parameters
    ----------
    folder : str or Path
        An existing folder that receives the tune's store when a spec is run.
    settings : MPCSettings, optional
        The closed-loop runs (default 20 seeds, 1 % noise, 24 h horizon, every 5 samples).
    tune : str, Path, TuneSpec or dict, optional
        A finished tune's folder, a tune spec to run, or either loaded (:func:`load_tune`, checked
        first); default ``examples/tune.toml`` if present.
    workers : int
        Processes for the MPC runs (a count).
    say : callable, optional
        Progress, one line each.
    """
    s = settings if settings is not None else MPCSettings()
    loaded = load_tune(tune)
    seconds = {}
    t0 = time.perf_counter()
    if say:
        say("dynamic optimum of daylight (IPOPT, one adjoint cross-check per problem) ...")
    sc = _scenario(s)
    comp = compare(SCENARIO, Ts=s.Ts, guesses=(0.1,), greedy_guess=False) if s.duration is None else None
    if comp is None:
        raise ValueError("the economic study compares on the whole daylight case; duration must be None")
    ref = attainable_reference(sc, Ts=s.Ts)
    greedy = {"t": ref.t, "X": ref.X, "D": ref.D, "X_star": optimal_setpoint(TakacheModel(), sc.light(ref.t)).X}
    seconds["optimum"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if say:
        say(f"economic MPC: {len(model_labels(s))} models x {s.seeds} seeds on daylight ...")
    mpc = mpc_study(s, comp.net["optimum"], workers=workers, say=say)
    seconds["mpc"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tuned: dict | None
    if isinstance(loaded, TuneSpec):
        if say:
            say(f"tune {loaded.name} ...")
        tuned = read_tune(run_tune(loaded, Path(folder) / "tune", say=say).result)
    else:
        tuned = loaded
    seconds["tune"] = time.perf_counter() - t0
    return EconomicStudy(comparison=comp, greedy=greedy, mpc=mpc, settings=s, tune=tuned, seconds=seconds)


__all__ = ["DEFAULT_TUNE_SPEC", "FILE_LABEL", "MODELS", "EconomicStudy", "MPCSettings", "economic_mpc", "load_tune",
           "model_labels", "mpc_run", "mpc_study", "read_tune", "run_economic"]
