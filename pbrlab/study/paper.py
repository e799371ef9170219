"""The paper's study, computed: setpoint map, both cases, all controllers, and its claims checked.

Nothing here draws or writes files; :mod:`pbrlab.report` renders the result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..control import Bounds, Controller, LinearizingController, ModelFreeController, PIController
from ..metrics import RunMetrics, run_metrics
from ..models import SimplifiedModel, TakacheModel
from ..scenarios import Scenario, get_scenario
from ..setpoint import Setpoint, optimal_setpoint
from ..simulate import Trajectory, simulate_many
from .claims import Claim, check_claims

MU0_VALUES = (0.14, 0.21, 0.07)
"""mu0 of the model-based controller [h^-1]: nominal, and the two ends of the paper's interval."""

PAPER_TEXT_SETPOINTS = {100.0: 0.17, 600.0: 0.38}
"""X* [kg m^-3] the paper's text reads off its Fig. 1, at q0 [µmol m^-2 s^-1]."""

NOISE = 0.01
SEED = 0


@dataclass(frozen=True)
class RunSpec:
    """One closed loop of the study."""

    key: str
    label: str
    make: Callable[[], Controller]
    noise: float = NOISE


def controller_specs(Ts: float = 0.1, bounds: Bounds | None = None) -> list[RunSpec]:
    """The paper's controllers, the PI baseline, and the variants the report discusses."""
    b = bounds or Bounds()
    specs = [RunSpec(f"model-based-mu0-{m:.2f}", f"model-based, mu0={m:.2f}",
                     lambda m=m: LinearizingController(SimplifiedModel(mu0=m), lam=1.0, bounds=b))
             for m in MU0_VALUES]
    specs += [
        RunSpec("model-free", "model-free iP, a=-0.2", lambda: ModelFreeController(Ts=Ts, bounds=b)),
        RunSpec("pi", "PI (SIMC, tau_c=1 h)", lambda: PIController(Ts=Ts, bounds=b)),
        RunSpec("model-free-a+0.2", "model-free iP, a=+0.2 (as printed)",
                lambda: ModelFreeController(a=0.2, Ts=Ts, bounds=b)),
        RunSpec("model-free-closed-loop", "model-free iP, closed-loop estimator",
                lambda: ModelFreeController(estimator="closed-loop", Ts=Ts, bounds=b)),
    ]
    quiet = [RunSpec(f"{s.key}-noise-free", f"{s.label}, no noise", s.make, 0.0)
             for s in specs if s.key in ("model-based-mu0-0.14", "model-free", "pi")]
    return specs + quiet


@dataclass
class PaperStudy:
    """Everything ``pbrlab reproduce`` computes."""

    setpoints: dict[str, Setpoint]
    setpoint_table: list[dict]
    scenarios: dict[str, Scenario]
    runs: dict[str, dict[str, Trajectory]]
    metrics: dict[str, dict[str, RunMetrics]]
    claims: list[Claim] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


def setpoint_table() -> list[dict]:
    """Stated vs computed X* at the two lights the paper's text quotes."""
    q = np.array(list(PAPER_TEXT_SETPOINTS))
    ln10 = math.log(10.0)
    models = {"plant (ln, as implemented)": TakacheModel(),
              "plant with log10 in the Ea/Es fits": TakacheModel(Ea_slope=-28 / ln10, Es_slope=28.9 / ln10),
              "simplified model (Table 2)": SimplifiedModel()}
    rows = []
    for name, m in models.items():
        sp = optimal_setpoint(m, q)
        for qi, xi, di in zip(q, sp.X, sp.D):
            rows.append({"model": name, "q0": float(qi), "X_paper": PAPER_TEXT_SETPOINTS[float(qi)],
                         "X": float(xi), "D": float(di)})
    return rows


def run_study(progress: Callable[[str], None] | None = None, Ts: float = 0.1) -> PaperStudy:
    """Compute the whole study (about a second per scenario on a laptop core)."""
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    grid = np.linspace(100.0, 1000.0, 91)
    maps = {"plant": optimal_setpoint(TakacheModel(), grid),
            "simplified": optimal_setpoint(SimplifiedModel(), grid)}
    table = setpoint_table()
    seconds = {"setpoints": time.perf_counter() - t0}
    say("setpoint map done")
    specs = controller_specs(Ts)
    runs: dict[str, dict[str, Trajectory]] = {}
    metrics: dict[str, dict[str, RunMetrics]] = {}
    scenarios = {}
    names = ("light-step", "light-step-model", "daylight")
    for i, name in enumerate(names, 1):
        t1 = time.perf_counter()
        sc = get_scenario(name)
        scenarios[name] = sc
        say(f"[{i}/{len(names)}] {name}: {len(specs)} closed loops ...")
        trs = simulate_many(sc, [s.make() for s in specs], noise=[s.noise for s in specs], seed=SEED,
                            Ts=Ts, labels=[s.label for s in specs])
        runs[name] = {s.key: tr for s, tr in zip(specs, trs)}
        metrics[name] = {s.key: run_metrics(tr, sc.phases()) for s, tr in zip(specs, trs)}
        seconds[name] = time.perf_counter() - t1
        say(f"[{i}/{len(names)}] {name}: done in {seconds[name]:.1f} s")
    study = PaperStudy(maps, table, scenarios, runs, metrics)
    study.claims = check_claims(study)
    seconds["total"] = time.perf_counter() - t0
    study.seconds = seconds
    return study
