"""Reaching the optimum without the right model: every controller's share of it (drawn in :mod:`pbrlab.report`).

On ``daylight`` (50 h, Ts = 0.1 h; :data:`SCENARIO`) under 1 % measurement noise, one closed loop per noise
seed 0..seeds-1, the net production (harvest plus the biomass gained, the RK4 quadrature of the Table 1
plant under the D applied: :func:`pbrlab.optimal.evaluate`, as in :mod:`pbrlab.study.economic`) of

* the paper's model-based law with the simplified model at mu0 = 0.07, 0.14, 0.21 h^-1
  (:data:`pbrlab.study.paper.MU0_VALUES`), the iP at the paper's reference 0.175 kg m^-3 (``daylight``)
  and at the attainable reference (``daylight-followed``), all through the batch engine;
* the greedy follower of X*(q0(t)) (:func:`pbrlab.reference.attainable_reference`: perfect knowledge, no
  noise, one run) and the dynamic optimum itself;
* the economic MPC (:func:`pbrlab.study.economic.mpc_study`) with the plant's model and with each model
  error of :data:`MODEL_ERRORS` (the simplified model at the three mu0, Table 1 with K and Phi both off by
  +30 % and by -30 %);
* the adaptive economic MPC (:class:`pbrlab.optimal.adaptive.AdaptiveMPC`, its defaults: mu0 and mu_r of
  the simplified model with a first-order modifier of its growth rate in X, K and Phi of Table 1's) with
  each model error, on the same seeds,
  through the same :func:`~pbrlab.study.economic.mpc_study`; its per-seed gain over the MPC is paired
  (same model error, same seed);

each as a share of the **dynamic optimum** of net production on that case (:func:`pbrlab.optimal.solve` of
``make_problem(daylight, "net")``). The model-free optimizer (the ``extremum-seeking`` kind) learns over
days: it runs ``es_days`` = 10 days of ``daylight``, beside the iP at 0.175 kg m^-3 on the same seeds, and its
share is of the **periodic optimum per day** (the 24 h periodic regime, ``"periodic"``) over days
``es_first`` = 3 to 10, as ``benchmarks/bench_extremum_seeking.py`` counts it. Each row says its case and
its optimum.

Shares: mean and sample standard deviation over seeds (ddof = 1; 0 for one run). Pump movement: the total
variation of D, sum |D_k+1 - D_k| [h^-1] (:func:`pbrlab.metrics.run_metrics`, the batch engine's figure),
per run; of the optimum's and the greedy follower's D replayed through :func:`pbrlab.simulate`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .. import checks
from ..batch import simulate_batch
from ..metrics import run_metrics
from ..models import GrowthModel, SimplifiedModel, TakacheModel
from ..optimal import Optimum, Playback, evaluate, make_problem, solve
from ..reference import attainable_reference
from ..scenarios import Scenario, get_scenario
from ..simulate import simulate
from .economic import MODELS, MPCSettings, mpc_study
from .paper import MU0_VALUES

SCENARIO = "daylight"
ERROR = 0.3
"""The relative error of K and Phi of the Takache models of :data:`MODEL_ERRORS` (a fraction)."""
_T1 = TakacheModel().params
MODEL_ERRORS: dict[str, GrowthModel] = {
    **{f"simplified mu0={m:.2f}": SimplifiedModel(mu0=m) for m in sorted(MU0_VALUES)},
    **{f"Takache K, Phi {100 * f:+.0f} %": TakacheModel(K=_T1.K * (1 + f), Phi=_T1.Phi * (1 + f))
       for f in (ERROR, -ERROR)}}
"""The MPCs' wrong models by label: the simplified model (Table 2) at each mu0 [h^-1] (labels of
:data:`pbrlab.study.economic.MODELS`), and Table 1 with K [µmol m^-2 s^-1] and Phi [mol µmol^-1] both scaled
by 1 + :data:`ERROR` and by 1 - :data:`ERROR`."""
PLANT = "plant"
"""Label of the MPC with the plant's own model (Table 1), the MPC's best case."""
NOT_AVAILABLE = "not available: pbrlab.optimal.adaptive.AdaptiveMPC is not in this installation"
"""What the adaptive rows say when the adaptive MPC is missing."""
MAX_DAYS = 1000
"""Most days of the model-free optimizer's run (a count)."""
GOAL_ADAPTIVE = 0.97
"""Issue 18's goal for the adaptive MPC at each model error: its mean share of the dynamic optimum (a fraction),
with a mean gain over the MPC >= 0 and no seed more than :data:`GOAL_WORST_SEED` below it, no washout and its
own move within the bounds."""
GOAL_WORST_SEED = -1.0
"""The adaptive MPC's least gain over the MPC in any seed [points of %] (issue 18)."""
TIE = 0.01
"""A mean gain over the MPC above -TIE [points of %] counts as "never below": where both reach the optimum (D = 0
through the night), their plans differ by IPOPT's tolerance and bound relaxation, some 1e-4 points."""
GOAL_OPTIMIZER = 0.95
"""Issue 18's goal for the model-free optimizer: its mean share of the periodic optimum per day (a fraction)."""


@dataclass(frozen=True)
class AdaptiveSettings:
    """Settings of the study.

    Attributes
    ----------
    seeds : int
        Noise seeds per controller (a count, >= 1).
    noise : float
        Measurement noise (a fraction of X, in [0, 1)).
    Ts : float
        Sampling period [h].
    duration : float, optional
        Horizon of the ``daylight`` runs [h] (default the scenario's 50 h).
    horizon : float
        The MPCs' prediction horizon [h].
    every : int
        The MPCs re-solve every this many samples (a count).
    n_sub : int
        RK4 substeps per interval of the MPCs' prediction (a count).
    es_days : int
        Days of the model-free optimizer's run (a count, 1 to :data:`MAX_DAYS`).
    es_first : int
        First day counted (1 is the first day of the run; at most ``es_days``).
    smoke : bool
        A smoke run (:meth:`fast`): its case is too short to judge issue 18's goals, so every ``goal`` is None.
    """

    seeds: int = 20
    noise: float = 0.01
    Ts: float = 0.1
    duration: float | None = None
    horizon: float = 24.0
    every: int = 5
    n_sub: int = 1
    es_days: int = 10
    es_first: int = 3
    smoke: bool = False

    def __post_init__(self) -> None:
        checks.integer("seeds", self.seeds, low=1)
        checks.fraction("noise", self.noise, high_open=True)
        checks.positive("Ts", self.Ts, "h")
        if self.duration is not None:
            checks.positive("duration", self.duration, "h")
        checks.positive("horizon", self.horizon, "h")
        checks.integer("every", self.every, low=1)
        checks.integer("n_sub", self.n_sub, low=1)
        checks.integer("es_days", self.es_days, low=1, high=MAX_DAYS)
        checks.integer("es_first", self.es_first, low=1, high=self.es_days)
        checks.flag("smoke", self.smoke)

    @classmethod
    def fast(cls, seeds: int = 2) -> AdaptiveSettings:
        """A small version for a smoke test: 12 h of ``daylight`` (the night and the morning), a 6 h MPC horizon
        re-solved every 10 samples, the optimizer on 4 days counted from day 3; a smoke run (no goal judged:
        the 12 h case is degenerate, the optimum barely moves the pump).

        Parameters
        ----------
        seeds : int
            Noise seeds per controller (a count, >= 1).
        """
        return cls(seeds=seeds, duration=12.0, horizon=6.0, every=10, es_days=4, es_first=3, smoke=True)

    @property
    def mpc(self) -> MPCSettings:
        """The MPC runs' settings (:class:`pbrlab.study.economic.MPCSettings`)."""
        return MPCSettings(seeds=self.seeds, noise=self.noise, Ts=self.Ts, horizon=self.horizon, every=self.every,
                           n_sub=self.n_sub, duration=self.duration)


def adaptive_class() -> type | None:
    """:class:`pbrlab.optimal.adaptive.AdaptiveMPC`, or None where this installation has none."""
    try:
        from ..optimal.adaptive import AdaptiveMPC
    except ImportError as exc:
        if exc.name in (None, f"{__package__.rsplit('.', 1)[0]}.optimal.adaptive"):
            return None  # the module, or the class in it, is missing
        raise
    return AdaptiveMPC


def adaptive_mpc(scenario: Scenario, model: GrowthModel, s: MPCSettings):
    """The adaptive MPC of ``model`` (its default parameters to adapt) on ``scenario``'s light with the MPC
    settings ``s``: the ``make`` of :func:`pbrlab.study.economic.mpc_run` for the adaptive rows.

    Parameters
    ----------
    scenario : Scenario
        Its light is the forecast.
    model : TakacheModel or SimplifiedModel
        The model the MPC starts from.
    s : MPCSettings
        Ts [h], horizon [h], every and n_sub (counts) and noise (a fraction of X), as the MPC's.
    """
    cls = adaptive_class()
    if cls is None:
        raise RuntimeError(NOT_AVAILABLE)
    return cls(model, light=scenario, Ts=s.Ts, horizon=s.horizon, every=s.every, n_sub=s.n_sub, noise=s.noise)


def _sd(v: np.ndarray) -> float:
    return float(np.std(v, ddof=1)) if v.size > 1 else 0.0


def _row(controller: str, group: str, case: str, optimum: str, share, tv, washouts: int, X_min: float,
         **more) -> dict:
    share, tv = np.atleast_1d(np.asarray(share, float)), np.atleast_1d(np.asarray(tv, float))
    return {"controller": controller, "group": group, "case": case, "optimum": optimum, "runs": int(share.size),
            "share_mean": float(share.mean()), "share_sd": _sd(share), "share_min": float(share.min()),
            "share_max": float(share.max()), "TV_mean": float(tv.mean()), "TV_sd": _sd(tv),
            "washouts": int(washouts), "X_min": float(X_min), **more}


def _case(name: str, s: AdaptiveSettings, duration: float | None) -> Scenario:
    sc = get_scenario(name, Ts=s.Ts)
    return sc if duration is None else dataclasses.replace(sc, duration=float(duration))


def _batch(sc: Scenario, kind: str, s: AdaptiveSettings, **columns: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """``kind``'s closed loops on ``sc``, one per seed: (D applied (seeds, n), trajectory X (seeds, n+1), metrics)."""
    n = s.seeds
    res = simulate_batch({"controller": [kind] * n, "seed": np.arange(n), "noise": np.full(n, s.noise),
                          **{k: np.full(n, v) for k, v in columns.items()}}, sc, Ts=s.Ts, record=True)
    assert res.D is not None and res.X is not None  # record=True keeps them
    return res.D[:, :-1], res.X, res.metrics


def net_production(problem, D: np.ndarray) -> float:
    """Net production [kg m^-3] (harvest + X(T) - X(0)) of D (>= problem.n,) [h^-1] on an optimal-control problem."""
    X, H = evaluate(problem, D[:problem.n])
    return float(H + X[-1] - X[0])


def replayed_tv(sc: Scenario, D: np.ndarray, Ts: float) -> float:
    """Total variation [h^-1] of D (n,) [h^-1] replayed without noise on the scenario sc at Ts [h]."""
    tr = simulate(sc, Playback(D), noise=0.0, Ts=Ts)
    return run_metrics(tr, sc.phases()).total_variation_D


def daylight_rows(s: AdaptiveSettings, say: Callable[[str], None]) -> tuple[Optimum, list[dict], dict]:
    """The dynamic optimum of the ``daylight`` case and the rows of the batch-engine controllers, the greedy
    follower and the optimum; also seed 0's (t, X, D) of each for the figures.

    Parameters
    ----------
    s : AdaptiveSettings
        The settings.
    say : callable
        Progress, one line each.
    """
    sc = _case(SCENARIO, s, s.duration)
    case = f"{SCENARIO}, {sc.duration:g} h"
    say(f"dynamic optimum of {case} (IPOPT) ...")
    problem = make_problem(sc, "net", Ts=s.Ts)
    opt = solve(problem)
    rows, traj = [], {}
    runs = [(f"model-based, mu0={m:.2f}", "paper's model-based law", sc, "model-based", {"model.mu0": m})
            for m in sorted(MU0_VALUES)]
    runs += [("iP, paper's reference 0.175", "iP", sc, "model-free", {}),
             ("iP, attainable reference", "iP", _case("daylight-followed", s, s.duration), "model-free", {})]
    for label, group, case_sc, kind, cols in runs:
        say(f"{label}: {s.seeds} closed loops ...")
        D, X, m = _batch(case_sc, kind, s, **cols)
        share = [net_production(problem, d) / opt.net for d in D]
        rows.append(_row(label, group, case, "dynamic", share, m["total_variation_D"], int(np.sum(m["washout"])),
                         float(X[:, 1:].min())))
        traj[label] = (problem.t, X[0], D[0])
    ref = attainable_reference(sc, Ts=s.Ts)
    rows.append(_row("greedy follower of X*(q0(t)) (no noise)", "perfect knowledge", case, "dynamic",
                     net_production(problem, ref.D) / opt.net, replayed_tv(sc, ref.D, s.Ts), 0,
                     float(ref.X[1:].min())))
    rows.append(_row("dynamic optimum (no noise)", "perfect knowledge", case, "dynamic", 1.0,
                     replayed_tv(sc, opt.D, s.Ts), 0, float(opt.X[1:].min())))
    traj["greedy follower"] = (ref.t, ref.X, ref.D)
    traj["dynamic optimum"] = (opt.t, opt.X, opt.D)
    return opt, rows, traj


def mpc_rows(label: str, group: str, case: str, mpc: dict, optimum_net: float, paired: dict | None = None) -> list:
    """Rows of :func:`pbrlab.study.economic.mpc_study`'s runs (one per model), each share of ``optimum_net``
    [kg m^-3]; with ``paired`` (another such study on the same seeds and labels) the per-seed gain over it
    [points of %]: ``vs_mpc_mean`` and ``vs_mpc_min``.

    Parameters
    ----------
    label : str
        The controller's name, before the model's label.
    group : str
        Its group.
    case : str
        The case, in words.
    mpc : dict
        The study's ``rows`` and ``runs``.
    optimum_net : float
        Net production of the dynamic optimum [kg m^-3].
    paired : dict, optional
        The non-adaptive study to pair with.
    """
    out = []
    for r in mpc["rows"]:
        mine = sorted((x for x in mpc["runs"] if x["model"] == r["model"]), key=lambda x: x["seed"])
        share = np.array([x["net"] / optimum_net for x in mine])
        more = {k: r[k] for k in ("D_raw_outside", "failures", "retries", "solves", "solve_time_mean",
                                  "solve_time_max")}
        if paired is not None:
            base = {x["seed"]: x["net"] / optimum_net for x in paired["runs"] if x["model"] == r["model"]}
            gain = 100 * (share - np.array([base[x["seed"]] for x in mine]))
            more |= {"vs_mpc_mean": float(gain.mean()), "vs_mpc_min": float(gain.min()),
                     "goal": bool(share.mean() >= GOAL_ADAPTIVE and gain.mean() > -TIE and gain.min() >= GOAL_WORST_SEED
                                  and r["washouts"] == 0 and r["D_raw_outside"] == 0)}
            names = sorted({k for x in mine for k in x["estimates"]})
            more["alarms"] = sum(x["alarms"] for x in mine)
            more["estimates"] = {k: (float(np.mean([x["estimates"][k] for x in mine])),
                                     _sd(np.array([x["estimates"][k] for x in mine]))) for k in names}
        out.append(_row(f"{label}, {r['model']}", group, case, "dynamic", share,
                        [x["total_variation_D"] for x in mine], r["washouts"], r["X_min"], model=r["model"], **more))
    return out


def es_rows(s: AdaptiveSettings, say: Callable[[str], None]) -> tuple[float, list[dict], dict]:
    """The model-free optimizer and the iP at 0.175 kg m^-3 on ``es_days`` days of ``daylight``: their share of
    the periodic optimum per day over days ``es_first`` to ``es_days``; (periodic optimum [kg m^-3 d^-1], rows,
    the optimizer's mean share of each day).

    Parameters
    ----------
    s : AdaptiveSettings
        The settings.
    say : callable
        Progress, one line each.
    """
    base = get_scenario(SCENARIO, Ts=s.Ts)
    say("periodic 24 h optimum (IPOPT) ...")
    per_day = solve(make_problem(base, "periodic", Ts=s.Ts)).per_day
    sc = dataclasses.replace(base, duration=24.0 * s.es_days)
    ends = [make_problem(dataclasses.replace(sc, duration=24.0 * d), "net", Ts=s.Ts) for d in range(1, s.es_days + 1)]
    case = f"{SCENARIO}, {s.es_days} d, days {s.es_first}-{s.es_days}"
    counted = s.es_days - s.es_first + 1
    rows, daily = [], {}
    for label, group, kind in (("model-free optimizer (extremum seeking)", "model-free optimizer",
                                "extremum-seeking"), ("iP, paper's reference 0.175", "iP", "model-free")):
        say(f"{label}: {s.seeds} closed loops of {s.es_days} days ...")
        D, X, m = _batch(sc, kind, s)
        net = np.array([[0.0] + [net_production(p, d) for p in ends] for d in D])  # from t = 0 to each day's end
        share = (net[:, -1] - net[:, s.es_first - 1]) / (counted * per_day)
        goal = {"goal": bool(share.mean() >= GOAL_OPTIMIZER)} if kind == "extremum-seeking" else {}
        rows.append(_row(label, group, case, "periodic", share, m["total_variation_D"], int(np.sum(m["washout"])),
                         float(X[:, 1:].min()), **goal))
        daily[label] = (np.diff(net, axis=1) / per_day).mean(axis=0).tolist()
    return per_day, rows, daily


@dataclass(frozen=True)
class AdaptiveStudy:
    """The study's results (module docstring).

    Attributes
    ----------
    settings : AdaptiveSettings
        What was run.
    optimum : Optimum
        The dynamic optimum of net production on the ``daylight`` case.
    periodic_per_day : float
        The periodic optimum's net production per day [kg m^-3 d^-1].
    rows : list of dict
        One per controller: ``controller``, ``group``, ``case``, ``optimum`` ("dynamic" or "periodic"), ``runs``,
        ``share_mean``, ``share_sd`` (ddof = 1), ``share_min``, ``share_max`` (fractions of that optimum),
        ``TV_mean``, ``TV_sd`` (total variation of D [h^-1]), ``washouts`` (a count), ``X_min`` (lowest X over
        t > 0 [kg m^-3]); the MPC rows their solver counters, the adaptive rows ``vs_mpc_mean`` and
        ``vs_mpc_min`` (per-seed gain over the MPC of the same model [points]), ``alarms`` (the estimator's,
        summed over seeds: updates it refused, holding the last good parameters) and ``estimates`` (per
        parameter: mean and sd over seeds of its final estimate, model units); the adaptive rows and the
        optimizer's ``goal`` (issue 18's goal met: :data:`GOAL_ADAPTIVE`, :data:`GOAL_OPTIMIZER`; None in a smoke run).
    adaptive : str or None
        None if the adaptive MPC ran, else why its rows are missing.
    estimates : dict
        Per model error: seed 0's ``t`` [h] and ``est_<name>`` series of the adaptive MPC.
    runs : dict
        Every MPC run's figures: ``mpc`` and ``adaptive`` (:func:`pbrlab.study.economic.mpc_study`'s runs).
    trajectories : dict
        Seed 0's (t [h] shape (n+1,), X [kg m^-3] shape (n+1,), D [h^-1] shape (n,)) per controller of the
        ``daylight`` case (the MPCs' labelled "MPC, <model>" and "adaptive MPC, <model>").
    es_daily : dict
        Per controller of the optimizer's case: the mean share of each day of the periodic optimum.
    seconds : dict
        Wall-clock time of each part [s].
    """

    settings: AdaptiveSettings
    optimum: Optimum
    periodic_per_day: float
    rows: list[dict]
    adaptive: str | None
    estimates: dict
    runs: dict
    trajectories: dict
    es_daily: dict
    seconds: dict = field(default_factory=dict)


def run_adaptive(settings: AdaptiveSettings | None = None, *, workers: int = 1,
                 say: Callable[[str], None] | None = None) -> AdaptiveStudy:
    """Compute the study (module docstring).

    Parameters
    ----------
    settings : AdaptiveSettings, optional
        The settings (default 20 seeds, 1 % noise, 50 h of ``daylight``, a 24 h MPC horizon re-solved every
        5 samples, the optimizer on 10 days counted from day 3).
    workers : int
        Processes for the MPC runs (a count, 1 to 4096).
    say : callable, optional
        Progress, one line each.
    """
    s = AdaptiveSettings() if settings is None else checks.instance(
        "settings", settings, AdaptiveSettings, "an AdaptiveSettings of pbrlab.study.adaptive")
    workers = checks.integer("workers", workers, low=1, high=4096)
    note = say if say is not None else (lambda m: None)
    seconds = {}
    t0 = time.perf_counter()
    opt, rows, traj = daylight_rows(s, note)
    seconds["daylight"] = time.perf_counter() - t0
    case = f"{SCENARIO}, {opt.t[-1] - opt.t[0]:g} h"
    t0 = time.perf_counter()
    models: dict[str, GrowthModel | None] = {PLANT: None, **{k: (None if k in MODELS else m)
                                                              for k, m in MODEL_ERRORS.items()}}
    note(f"economic MPC: {len(models)} models x {s.seeds} seeds ...")
    mpc = mpc_study(s.mpc, opt.net, workers=workers, say=say, models=models)
    rows += mpc_rows("MPC", "economic MPC", case, mpc, opt.net)
    seconds["mpc"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    why, estimates, adapted = (None if adaptive_class() is not None else NOT_AVAILABLE), {}, None
    if why is None:
        note(f"adaptive MPC: {len(MODEL_ERRORS)} models x {s.seeds} seeds ...")
        adapted = mpc_study(s.mpc, opt.net, workers=workers, say=lambda m: note(f"adaptive {m}"),
                            models=dict(MODEL_ERRORS), make=adaptive_mpc)
        rows += mpc_rows("adaptive MPC", "adaptive MPC", case, adapted, opt.net, paired=mpc)
        estimates = {k: {n: v for n, v in tr.items() if n == "t" or n.startswith("est_")}
                     for k, tr in adapted["trajectories"].items() if tr is not None}
    seconds["adaptive"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    per_day, es, daily = es_rows(s, note)
    rows += es
    seconds["model-free optimizer"] = time.perf_counter() - t0
    if s.smoke:  # a smoke run judges no goal
        for r in rows:
            if "goal" in r:
                r["goal"] = None
    for name, study in (("MPC", mpc), ("adaptive MPC", adapted)):
        for label, tr in ({} if study is None else study["trajectories"]).items():
            if tr is not None:
                traj[f"{name}, {label}"] = (np.array(tr["t"]), np.array(tr["X"]), np.array(tr["D"][:-1]))
    return AdaptiveStudy(settings=s, optimum=opt, periodic_per_day=per_day, rows=rows, adaptive=why,
                         estimates=estimates, runs={"mpc": mpc["runs"], "adaptive": None if adapted is None
                                                    else adapted["runs"]},
                         trajectories=traj, es_daily=daily, seconds=seconds)


__all__ = ["ERROR", "GOAL_ADAPTIVE", "GOAL_OPTIMIZER", "GOAL_WORST_SEED", "MAX_DAYS", "MODEL_ERRORS", "NOT_AVAILABLE",
           "PLANT", "SCENARIO", "TIE", "AdaptiveSettings", "AdaptiveStudy", "adaptive_class", "adaptive_mpc",
           "daylight_rows", "es_rows", "mpc_rows", "net_production", "replayed_tv", "run_adaptive"]
