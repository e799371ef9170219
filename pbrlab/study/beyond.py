"""Two studies past the paper, computed with the batch engine (no plotting here).

* The robustness map: mu0 of the model-based law from 0.05 to 0.25 h^-1 (21 values),
  noise from 0 to 5 % (11 values), 100 seeds each, for the three controllers, on the
  light step (69,300 runs). The same spec ships as ``examples/robustness.toml``.
* Following X*(q0(t)) on the day/night cycle: the productivity of a reference that
  follows the optimal setpoint as closely as the culture can
  (:mod:`pbrlab.reference`), against the paper's constant 0.175 kg m^-3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..batch import simulate_batch
from ..reference import AttainableReference, attainable_reference
from ..scenarios import get_scenario
from ..sweep.spec import SweepSpec, parse_spec

CONTROLLERS = ({"kind": "model-based", "lam": 1.0}, {"kind": "model-free", "a": -0.2, "Kp": 5.0, "tau": 1.5},
               {"kind": "pi", "tau_c": 1.0})
KINDS = tuple(c["kind"] for c in CONTROLLERS)
OFFSET_TOL_PCT = 1.0
"""|offset| below which a run keeps the culture on target [%]."""


def robustness_spec(mu0_points: int = 21, noise_points: int = 11, seeds: int = 100) -> SweepSpec:
    """The robustness map's sweep (defaults: that of ``examples/robustness.toml``)."""
    return parse_spec({
        "sweep": {"name": "robustness", "scenario": "light-step", "Ts": 0.1, "seeds": seeds, "chunk": 4096},
        "grid": {"model.mu0": {"linspace": [0.05, 0.25, mu0_points]},
                 "noise": {"linspace": [0.0, 0.05, noise_points]}},
        "controller": [dict(c) for c in CONTROLLERS],
    }, source="robustness")


@dataclass(frozen=True)
class FollowedStudy:
    """Productivity on the day/night cycle, constant reference vs the followed X*(q0(t)).

    Attributes
    ----------
    reference : AttainableReference
        The followed reference and the perfect-knowledge pump sequence that makes it.
    rows : list of dict
        One per (scenario, controller): means and standard deviations over the seeds of
        the harvested biomass and the net production [kg m^-3 over the horizon], the
        productivity [kg m^-3 h^-1], IAE [kg m^-3 h] and pump movement [h^-1].
    trajectories : dict
        (scenario, controller) -> (t, X, D) of seed 0, for the figure.
    noise : float
        Measurement noise (fraction of X).
    seeds : int
    """

    reference: AttainableReference
    rows: list[dict]
    trajectories: dict
    noise: float
    seeds: int

    def gain_pct(self, kind: str, what: str = "harvested") -> float:
        """Relative gain [%] of following X*(q0(t)) over the constant reference, for one controller."""
        by = {(r["scenario"], r["controller"]): r for r in self.rows}
        a, b = by["daylight", kind][what], by["daylight-followed", kind][what]
        return 100.0 * (b - a) / a


def followed_setpoint_study(seeds: int = 20, noise: float = 0.01) -> FollowedStudy:
    """Run the three controllers on ``daylight`` and ``daylight-followed``, ``seeds`` noise streams each."""
    ref = attainable_reference(get_scenario("daylight"))
    kinds = np.repeat(KINDS, seeds)
    runs = {"controller": kinds, "seed": np.tile(np.arange(seeds), len(KINDS)), "noise": np.full(kinds.size, noise)}
    rows, trajectories = [], {}
    for name in ("daylight", "daylight-followed"):
        res = simulate_batch(runs, name, record=True)
        m = res.metrics
        net = m["harvested"] + res.X[:, -1] - res.X[:, 0]
        for kind in KINDS:
            sel = kinds == kind
            row = {"scenario": name, "controller": kind, "runs": int(sel.sum())}
            for key, v in (("harvested", m["harvested"]), ("net", net), ("productivity", m["productivity"]),
                           ("IAE", m["IAE"]), ("total_variation_D", m["total_variation_D"])):
                row[key], row[f"{key}_sd"] = float(np.mean(v[sel])), float(np.std(v[sel]))
            row["washout"] = int(np.sum(m["washout"][sel]))
            rows.append(row)
            i = int(np.argmax(sel))
            trajectories[name, kind] = (res.t, res.X[i], res.D[i])
    return FollowedStudy(reference=ref, rows=rows, trajectories=trajectories, noise=noise, seeds=seeds)
