"""The loop closed: an economic MPC on a model fitted to a designed experiment (drawn in :mod:`pbrlab.report`).

1. The experiment: :func:`pbrlab.fit.design.design` of the simplified model (Table 2) for ``params``
   over ``hours`` h under the ``daylight`` light (held per interval), D-optimal at Table 2's values.
2. Its data: the designed D replayed open loop on the Table 1 plant with 1 % noise
   (:func:`pbrlab.fit.design.simulate_design`).
3. The fit: the simplified model's ``params`` by maximum likelihood (:func:`pbrlab.fit.fit`); a parameter
   whose profile does not close within its bounds (a side open: not identifiable) is dropped and the rest
   refitted (``mu0`` always stays). One whose estimate sits on a bound (``FitResult.at_bound``, e.g. mu_r on its
   default lower bound, a tenth of Table 2's, where the data want less respiration) is kept there, and the report
   says the fit is conditional on it: that is the best model the bounds allow, where dropping it reset it to
   Table 2's value, ten times farther from what the data want; widening the bound would move the estimate onto
   the new one where the data want mu_r = 0 (on a light-step run of the plant it goes to 1e-7 h^-1 with a bound
   there).
4. The MPC: :func:`pbrlab.study.economic.mpc_study` on ``daylight`` with the fitted model beside the unfitted
   models of :data:`pbrlab.study.economic.MODELS` (the plant, the simplified model at mu0 = 0.07, 0.14,
   0.21 h^-1), the same seeds and settings; each share is of the dynamic optimum of net production on the
   same case (:func:`pbrlab.optimal.solve` of ``make_problem(daylight, "net")``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .. import checks
from ..fit.design import Design, design, simulate_design
from ..fit.estimate import fit as fit_experiments
from ..fit.experiment import Experiment
from ..fit.predict import check_names
from ..fit.result import FitResult
from ..models import SimplifiedModel, TakacheModel
from ..optimal import make_problem, solve
from .economic import MODELS, MPCSettings, _scenario, mpc_study

PARAMS = ("mu0", "mu_r", "Ea_hat")
"""The simplified model's parameters fitted by default (h^-1, h^-1, m^2 kg^-1)."""
FITTED = "simplified, fitted"
"""Label of the MPC on the fitted model."""


@dataclass(frozen=True)
class CalibrationSettings:
    """Settings of the calibration study.

    Attributes
    ----------
    params : tuple of str
        The simplified model's parameters to design for and fit (``mu0`` among them).
    hours : float
        Length of the designed experiment [h].
    Ts : float
        Its sampling period [h].
    noise : float
        Its measurement noise (a fraction of X).
    seed : int
        Seed of its noise and of the design's and the fit's starts (dimensionless).
    starts : int
        Starts of the design and of the fit (a count).
    mpc : MPCSettings
        The closed-loop MPC runs (default 5 seeds, the economic study's other settings).
    """

    params: tuple[str, ...] = PARAMS
    hours: float = 50.0
    Ts: float = 0.1
    noise: float = 0.01
    seed: int = 0
    starts: int = 2
    mpc: MPCSettings = field(default_factory=lambda: MPCSettings(seeds=5))

    def __post_init__(self) -> None:
        names = check_names("simplified", self.params)
        if "mu0" not in names:
            raise ValueError(f"params must include mu0, got {', '.join(names) or 'none'}")
        object.__setattr__(self, "params", names)
        checks.positive("hours", self.hours, "h")
        checks.positive("Ts", self.Ts, "h")
        checks.fraction("noise", self.noise, high_open=True)
        checks.integer("seed", self.seed, low=0)
        checks.integer("starts", self.starts, low=1, high=100)
        checks.instance("mpc", self.mpc, MPCSettings, "an MPCSettings of pbrlab.study.economic")


@dataclass(frozen=True, eq=False)
class CalibrationStudy:
    """The calibration study's results (module docstring).

    Attributes
    ----------
    settings : CalibrationSettings
        What was run.
    design : Design
        The designed experiment (and the constant-reference run beside it).
    experiment : Experiment
        Its data on the Table 1 plant.
    fit : FitResult
        The fit of the simplified model to it (the parameters kept).
    dropped : tuple of str
        Parameters dropped as not identifiable from the data.
    model : SimplifiedModel
        The fitted model.
    optimum_net : float
        Net production of the dynamic optimum of the MPC's case [kg m^-3].
    mpc : dict
        :func:`pbrlab.study.economic.mpc_study`'s rows, runs and seed-0 trajectories, the fitted model first.
    seconds : dict
        Wall-clock time of each part [s].
    """

    settings: CalibrationSettings
    design: Design
    experiment: Experiment
    fit: FitResult
    dropped: tuple[str, ...]
    model: SimplifiedModel
    optimum_net: float
    mpc: dict
    seconds: dict

    def share(self, label: str) -> float:
        """Mean share of the optimum of the MPC on model ``label`` (dimensionless).

        Parameters
        ----------
        label : str
            A model of the MPC runs (their ``model`` column).
        """
        return next(r["share_mean"] for r in self.mpc["rows"] if r["model"] == label)


def fit_identifiable(experiment: Experiment, params: tuple[str, ...], *, starts: int, seed: int,
                     say: Callable[[str], None] | None = None) -> tuple[FitResult, tuple[str, ...]]:
    """The simplified model's ``params`` fitted to ``experiment``, less those not identifiable from it: a
    parameter whose profile is open on a side is dropped (at its Table 2 value) and the rest refitted, ``mu0``
    always kept; one whose estimate sits on a bound is kept there (the module docstring says why) and ``say``
    gets the fit's note.

    Parameters
    ----------
    experiment : Experiment
        The data (X in kg m^-3, D in h^-1, q0 in µmol m^-2 s^-1).
    params : tuple of str
        The simplified model's parameters to fit (checked by :func:`pbrlab.fit.fit`).
    starts : int
        Starts of each fit (a count).
    seed : int
        Seed of their Latin hypercube (dimensionless).
    say : callable, optional
        Progress, one line each.

    Returns
    -------
    tuple of (FitResult, tuple of str)
        The last fit and the parameters dropped, in order.
    """
    checks.instance("experiment", experiment, Experiment, "an Experiment (pbrlab.fit.experiment)")
    note = say if say is not None else (lambda m: None)
    names, dropped = list(params), []
    while True:
        res = fit_experiments([experiment], model="simplified", params=tuple(names), starts=starts, seed=seed)
        lost = [k for k in names if res.identifiable[k] is False and k != "mu0"]  # a side open, not on a bound
        if not lost:
            break
        dropped += lost
        names = [k for k in names if k not in lost]
        note(f"not identifiable from these data: {', '.join(lost)}; refitting {', '.join(names)}")
    if res.note:
        note(f"kept on its bound: {res.note}")
    return res, tuple(dropped)


def run_calibration(settings: CalibrationSettings | None = None, *, workers: int = 1,
                    say: Callable[[str], None] | None = None) -> CalibrationStudy:
    """Compute the calibration study.

    Parameters
    ----------
    settings : CalibrationSettings, optional
        The settings (default :class:`CalibrationSettings`'s).
    workers : int
        Processes for the MPC runs (a count).
    say : callable, optional
        Progress, one line each.
    """
    s = CalibrationSettings() if settings is None else checks.instance(
        "settings", settings, CalibrationSettings, "a CalibrationSettings")
    workers = checks.integer("workers", workers, low=1, high=4096)
    note = say if say is not None else (lambda m: None)
    seconds = {}
    t0 = time.perf_counter()
    note(f"designing a {s.hours:g} h experiment for {', '.join(s.params)} of the simplified model ...")
    d = design("simplified", s.params, s.hours, Ts=s.Ts, starts=s.starts, seed=s.seed, sigma=s.noise)
    ex = simulate_design(d, plant=TakacheModel(), noise=s.noise, seed=s.seed)
    seconds["design"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    note(f"fitting {', '.join(s.params)} to the Table 1 plant's data ...")
    res, dropped = fit_identifiable(ex, s.params, starts=s.starts, seed=s.seed, say=note)
    seconds["fit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    note("dynamic optimum of the MPC's case (IPOPT) ...")
    opt = solve(make_problem(_scenario(s.mpc), "net", Ts=s.mpc.Ts))
    seconds["optimum"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = SimplifiedModel(res.params)  # type: ignore[arg-type]  # a fit of the simplified model
    models = {FITTED: model, **dict.fromkeys(MODELS)}
    note(f"economic MPC: {len(models)} models x {s.mpc.seeds} seeds ...")
    mpc = mpc_study(s.mpc, opt.net, workers=workers, say=say, models=models)
    seconds["mpc"] = time.perf_counter() - t0
    return CalibrationStudy(settings=s, design=d, experiment=ex, fit=res, dropped=dropped, model=model,
                            optimum_net=float(opt.net), mpc=mpc, seconds=seconds)


__all__ = ["FITTED", "PARAMS", "CalibrationSettings", "CalibrationStudy", "fit_identifiable", "run_calibration"]
