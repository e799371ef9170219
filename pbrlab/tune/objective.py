"""The tuning objective: candidates of a design scored over many runs of the batch engine.

A candidate is scored on the same runs as every other candidate (common random numbers):
each scenario x each noise seed x each plant draw of the spec. Per scenario the engine's
figures (:data:`pbrlab.metrics.RUN_FIGURES`) are averaged over the runs:

* ``IAE`` [kg m^-3 h], ``total_variation_D`` [h^-1] (the pump movement, sum of |D_k+1 - D_k|
  over the run, a figure the engine already computes);
* net productivity [kg m^-3 h^-1] = (harvested + X(T) - X(0)) / T, so that a controller cannot
  gain by draining the culture at the end of the horizon;
* the number of runs that wash out (the engine's ``washout``: X fell below the washout level).

The objective (:data:`pbrlab.tune.spec.OBJECTIVES`) compares these with the paper's tuning on
the same runs. Constraints (no washout in any run; mean pump movement within the budget) are
handled by a ranked penalty: an infeasible candidate scores ``PENALTY * (1 + violation)``, worse
than every feasible one, and less infeasible candidates rank first, which leads the search back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..batch import simulate_batch
from .spec import Design, TuneSpec, paper_value

PENALTY = 1e6
"""Score floor of an infeasible candidate (dimensionless or kg m^-3 h^-1, above any feasible objective)."""
STATS = ("IAE", "TV", "P_net", "washouts", "runs")
"""Per-scenario figures of a candidate: mean IAE [kg m^-3 h], mean TV of D [h^-1], mean net productivity
[kg m^-3 h^-1], runs washed out and runs (counts)."""


@dataclass(frozen=True)
class RunSet:
    """The runs that score a candidate: noise seeds crossed with plant draws, for each scenario.

    Attributes
    ----------
    spec : TuneSpec
        The tune.
    validation : bool
        The held-out seeds and draws instead of the tuning ones.
    """

    spec: TuneSpec
    validation: bool = False

    def table(self) -> dict[str, np.ndarray]:
        """Seed, plant and LED columns of one candidate's runs (seeds outer, then draws, then the LED's
        combinations, :meth:`pbrlab.tune.spec.TuneSpec.led_columns`), for one scenario."""
        s = self.spec
        seeds = np.asarray(s.validation_seeds if self.validation else s.seeds, dtype=np.int64)
        draws = s.plant_draws(self.validation)
        n = s.validation_samples if self.validation else s.samples
        cols = {"seed": np.repeat(seeds, n)}
        cols |= {k: np.tile(v, seeds.size) for k, v in draws.items()}
        led = s.led_columns()
        if led:
            K = next(iter(led.values())).size
            cols = {k: np.repeat(v, K) for k, v in cols.items()}
            cols |= {k: np.tile(v, seeds.size * n) for k, v in led.items()}
        return cols

    @property
    def size(self) -> int:
        """Runs per candidate and scenario (a count)."""
        return int(self.table()["seed"].size)


def evaluate(design: Design, candidates: list[dict[str, float]], runs: RunSet) -> list[dict[str, dict[str, float]]]:
    """Simulate every candidate on every run; per candidate, per scenario, the :data:`STATS`.

    Parameters
    ----------
    design : Design
        The controller design.
    candidates : list of dict
        Run columns of each candidate (``Design.columns``), in their units; a column another candidate
        sets and this one does not takes the paper's value (``{}`` is the paper's tuning).
    runs : RunSet
        The runs.

    Returns
    -------
    list of dict
        One entry per candidate: scenario -> {name of :data:`STATS`: value}.
    """
    s = runs.spec
    base = runs.table()
    m, P = int(base["seed"].size), len(candidates)
    table = {k: np.tile(v, P) for k, v in base.items()}
    table["controller"] = np.full(m * P, design.kind)
    table["noise"] = np.full(m * P, s.noise)
    for name in {k for c in candidates for k in c}:
        table[name] = np.repeat([c.get(name, paper_value(name)) for c in candidates], m)
    out: list[dict[str, dict[str, float]]] = [{} for _ in candidates]
    for sc in s.scenarios:
        res = simulate_batch(table, sc, s.Ts, D_min=s.bounds.D_min, D_max=s.bounds.D_max)
        T = float(res.t[-1] - res.t[0])
        met = res.metrics
        pnet = (met["harvested"] + met["X_final"] - res.columns["X0"]) / T
        for j in range(P):
            sl = slice(j * m, (j + 1) * m)
            wash = met["washout"][sl] | ~np.isfinite(met["IAE"][sl])
            out[j][sc] = {"IAE": float(np.mean(met["IAE"][sl])), "TV": float(np.mean(met["total_variation_D"][sl])),
                          "P_net": float(np.mean(pnet[sl])), "washouts": int(wash.sum()), "runs": m}
    return out


def objective(stats: dict[str, dict[str, float]], baseline: dict[str, dict[str, float]], kind: str) -> float:
    """The objective of a candidate's stats against the paper tuning's on the same runs.

    Parameters
    ----------
    stats, baseline : dict
        Scenario -> :data:`STATS` of the candidate and of the paper's tuning (:func:`evaluate`).
    kind : str
        ``"IAE"`` (dimensionless, 1 = the paper) or ``"lost_productivity"`` [kg m^-3 h^-1], 0 = the paper.
    """
    if kind == "IAE":
        vals = [stats[s]["IAE"] / baseline[s]["IAE"] for s in stats]
    else:
        vals = [baseline[s]["P_net"] - stats[s]["P_net"] for s in stats]
    return float(np.mean(vals))


def mean_tv(stats: dict[str, dict[str, float]]) -> float:
    """Mean total variation of D per run [h^-1], scenarios weighted equally.

    Parameters
    ----------
    stats : dict
        Scenario -> :data:`STATS` of a candidate (:func:`evaluate`).
    """
    return float(np.mean([v["TV"] for v in stats.values()]))


def score(stats: dict[str, dict[str, float]], baseline: dict[str, dict[str, float]], kind: str,
          budget: float | None) -> tuple[float, float, bool]:
    """(score given to CMA-ES, objective, feasible) of a candidate.

    Parameters
    ----------
    stats, baseline : dict
        As in :func:`objective`.
    kind : str
        The objective's name.
    budget : float or None
        Most mean total variation of D per run [h^-1]; None: no budget.

    Returns
    -------
    tuple
        The score (the objective if feasible, else ``PENALTY * (1 + violation)``, violation = share of runs
        washed out + relative excess over the budget), the objective and whether the candidate is feasible.
    """
    J = objective(stats, baseline, kind)
    runs = sum(v["runs"] for v in stats.values())
    violation = sum(v["washouts"] for v in stats.values()) / runs
    if budget is not None:
        violation += max(0.0, mean_tv(stats) / budget - 1.0)
    if not math.isfinite(J):
        violation += 1.0
    feasible = violation == 0.0
    return (J if feasible else PENALTY * (1.0 + violation)), J, feasible


__all__ = ["PENALTY", "STATS", "RunSet", "evaluate", "mean_tv", "objective", "score"]
