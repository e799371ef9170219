"""The paper's study, computed: setpoint map, both cases, all controllers, and its claims checked.

Nothing here draws or writes files; :mod:`pbrlab.report` renders the result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .. import checks
from ..control import Bounds, Controller
from ..metrics import RunMetrics, run_metrics
from ..models import SimplifiedModel, TakacheModel
from ..reference import check_bounds
from ..registry import TUNINGS, get_kind
from ..sampling import check_Ts
from ..scenarios import Scenario, get_scenario
from ..setpoint import Setpoint, optimal_setpoint
from ..simulate import Trajectory, simulate_many
from .claims import Claim, check_claims

MU0_VALUES = (0.14, 0.21, 0.07)
"""mu0 of the model-based controller [h^-1]: nominal, and the two ends of the paper's interval."""

PAPER_TEXT_SETPOINTS = {100.0: 0.17, 600.0: 0.38}
"""X* [kg m^-3] the paper's text reads off its Fig. 1, at q0 [µmol m^-2 s^-1]."""

NOISE = 0.01
"""Measurement noise of the paper's runs (standard deviation as a fraction of X)."""
SEED = 0
"""Noise seed of every run (the same noise stream for every controller)."""
A_AS_PRINTED = 0.2
"""The iP's input gain as the paper prints it [kg m^-3]; the default of :data:`pbrlab.registry.TUNINGS` has its
sign corrected (see :mod:`pbrlab.control.model_free`)."""
SETPOINT_GRID = np.linspace(100.0, 1000.0, 91)
"""q0 [µmol m^-2 s^-1] of the setpoint map (Fig. 1)."""


@dataclass(frozen=True)
class RunSpec:
    """One closed loop of the study."""

    key: str
    label: str
    make: Callable[[], Controller]
    noise: float = NOISE


def controller_specs(Ts: float | None = None, bounds: Bounds | None = None) -> list[RunSpec]:
    """The paper's controllers at the default tunings of :mod:`pbrlab.registry`, the PI baseline, and
    the variants the report discusses.

    Parameters
    ----------
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min`` <= D <= ``loop.D_max``).
    """
    Ts, b = check_Ts(Ts), check_bounds(bounds)
    mb, mf, pi = get_kind("model-based"), get_kind("model-free"), get_kind("pi")
    a, tau_c = TUNINGS["a"].default, TUNINGS["tau_c"].default
    def model_based(m: float) -> Callable[[], Controller]:
        return lambda: mb.make(model=SimplifiedModel(mu0=m), bounds=b)

    specs = [RunSpec(f"model-based-mu0-{m:.2f}", f"model-based, mu0={m:.2f}", model_based(m)) for m in MU0_VALUES]
    specs += [
        RunSpec("model-free", f"model-free iP, a={a:g}", lambda: mf.make(Ts=Ts, bounds=b)),
        RunSpec("pi", f"PI (SIMC, tau_c={tau_c:g} {TUNINGS['tau_c'].unit})", lambda: pi.make(Ts=Ts, bounds=b)),
        RunSpec(f"model-free-a{A_AS_PRINTED:+g}", f"model-free iP, a={A_AS_PRINTED:+g} (as printed)",
                lambda: mf.make(Ts=Ts, bounds=b, a=A_AS_PRINTED)),
        RunSpec("model-free-closed-loop", "model-free iP, closed-loop estimator",
                lambda: mf.cls(estimator="closed-loop", Ts=Ts, bounds=b, **mf.defaults())),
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


def setpoint_maps(q0: ArrayLike = SETPOINT_GRID) -> dict[str, Setpoint]:
    """Fig. 1: the productivity-optimal setpoints of the plant (Table 1) and the simplified model (Table 2).

    Parameters
    ----------
    q0 : array_like
        Incident light [µmol m^-2 s^-1]; :data:`SETPOINT_GRID` by default.
    """
    return {"plant": optimal_setpoint(TakacheModel(), q0), "simplified": optimal_setpoint(SimplifiedModel(), q0)}


def run_study(progress: Callable[[str], None] | None = None, Ts: float | None = None) -> PaperStudy:
    """Compute the whole study (about a second per scenario on a laptop core).

    Parameters
    ----------
    progress : callable, optional
        Progress messages, one line each.
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    """
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be a function of one message, got {checks.show(progress)}")
    Ts = check_Ts(Ts)
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    maps = setpoint_maps()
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
    study.claims = check_claims(study.metrics)
    seconds["total"] = time.perf_counter() - t0
    study.seconds = seconds
    return study
