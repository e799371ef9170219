"""The batch engine against the single-run path, one parameter at a time.

Every field of :class:`~pbrlab.models.PlantParams` and :class:`~pbrlab.models.SimplifiedParams`,
every tuning of :data:`pbrlab.registry.TUNINGS` and the iP's quadrature are perturbed one at a
time, at Ts = 0.05, 0.1 and 0.25 h, with and without measurement noise. Each perturbed run goes
through :func:`pbrlab.batch.simulate_batch` and through :func:`pbrlab.simulate.simulate` with the
same plant and controller, the controller wrapped in a user's own class so that the single run
takes the Python loop (a built-in controller may itself be served as a batch of one). X and y
must agree to 1e-9 relative, D to 1e-9 relative or 1e-9 of D_max (the iP's F_est likewise, of its
scale), and each perturbation must move X far more than that, so a field or tuning that one path
ignored would fail.

Both cases are short (6 h) with light outside the fit range [100, 1000] µmol m^-2 s^-1 of the
optics, where ``q0_fit_min`` and ``q0_fit_max`` act: a piecewise-constant light and a day/night
light that varies within sample intervals.
"""

import dataclasses

import numpy as np
import pytest

from pbrlab import TakacheModel
from pbrlab.batch import simulate_batch
from pbrlab.control import LinearizingController, ModelFreeController, PIController, Sample
from pbrlab.control.extremum_seeking import ExtremumSeekingController
from pbrlab.control.growth_rate import GrowthRateController
from pbrlab.models import PlantParams, SimplifiedModel, SimplifiedParams
from pbrlab.registry import TUNINGS, get_kind
from pbrlab.scenarios import DaylightProfile, Scenario, StepProfile
from pbrlab.simulate import simulate

REFERENCE = StepProfile((0.25, 0.2, 0.23), (2.0, 4.0))  # kg m^-3: a dilution, then a growth phase
CASES = {
    "steps": Scenario("steps", 1, StepProfile((1500.0, 600.0, 50.0), (1.5, 3.5)), REFERENCE, X0=0.24,
                      duration=6.0),
    "day": Scenario("day", 1, DaylightProfile(q_night=50.0, q_peak=1500.0, sunrise=1.0, sunset=7.0), REFERENCE,
                    X0=0.24, duration=6.0),
}

PLANT_STEP = {  # field -> its perturbed value, in the units of PlantParams (Table 1 values are the defaults)
    "L": 0.06, "b": 0.12, "Ea_intercept": 360.0, "Ea_slope": -25.0, "Es_intercept": 650.0, "Es_slope": 35.0,
    "q0_fit_min": 60.0, "q0_fit_max": 1300.0,  # outward: they act only on light below 100 / above 1000
    "K": 150.0, "K_R": 12.0, "Phi": 1.3e-7, "J_resp": 4.5e-4, "nu_O2X": 1.3, "M_x": 0.027, "rho_m": 0.7,
}
MODEL_STEP = {"mu0": 0.18, "mu_r": 0.03, "alpha_hat": 0.6, "Ea_hat": 180.0, "K_I": 150.0, "K_II": 350.0,
              "L": 0.06}  # field -> its perturbed value, in the units of SimplifiedParams (defaults: Table 2)
TUNING_STEP = {"lam": 2.0, "a": -0.3, "Kp": 3.0, "tau": 1.0, "tau_c": 0.5,  # h^-1, kg m^-3, h^-1, h, h
               "q_scale": 400.0, "es_period": 2.4, "es_step": 0.5,  # µmol m^-2 s^-1, h, fraction
               "mu_ref": 0.03, "K_mu": 2.0, "tau_mu": 2.0,  # h^-1, -, h
               "D_fixed": 0.03}  # h^-1 (backlight-led: on light-step, no LED, D_fixed alone)
TUNING_KIND = {"lam": "model-based", "a": "model-free", "Kp": "model-free", "tau": "model-free", "tau_c": "pi",
               **{k: "extremum-seeking" for k in ("q_scale", "es_period", "es_step")},
               **{k: "growth-rate" for k in ("mu_ref", "K_mu", "tau_mu")}, "D_fixed": "backlight-led"}
KINDS = ("model-based", "model-free", "pi", "extremum-seeking", "growth-rate")
# The optimizer's trials made short enough for three within the 6 h cases (es_period [h]), its setpoint nearly flat in
# the light (q_scale [µmol m^-2 s^-1]) and its step small (es_step, a fraction), so that its iP regulates (D > 0)
# after each trial. Its gain and least step act only on a secant that falls between the step bounds, which these
# cases do not give: tests/control/test_extremum_seeking.py holds them to the single run on days of light.
BASE = {"es_period": 2.0, "q_scale": 1e4, "es_step": 0.1}
ELSEWHERE = {"es_gain", "es_min_step", "tau_ratio"}  # tau_ratio moves the LED only: tests/control/test_backlight_kinds
NOISE = 0.02
RTOL = 1e-9      # engine versus single run
MOVES = 1e-5     # least max |X / X_nominal - 1| of a perturbation: 10^4 times RTOL


def _perturbations() -> list[tuple[str, str, str | None, object]]:
    """(label, controller kind, run column or None, value): the nominal runs, then one change each."""
    out = [(f"nominal {k}", k, None, None) for k in (*KINDS, "backlight-led")]  # the last for D_fixed's move
    out += [(f"plant.{f} {k}", k, f"plant.{f}", v) for f, v in PLANT_STEP.items() for k in KINDS]
    out += [(f"model.{f}", "model-based", f"model.{f}", v) for f, v in MODEL_STEP.items()]
    out += [(f"{t}", TUNING_KIND[t], t, v) for t, v in TUNING_STEP.items()]
    out.append(("quadrature", "model-free", "quadrature", "trapezoid"))
    return out


PERTURBATIONS = _perturbations()


class UserController:
    """A user's own controller (not a pbrlab class) forwarding to a built-in one: the Python-loop path."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.diagnostics = ("F_est",) if isinstance(inner, ModelFreeController) else ()

    def reset(self) -> None:
        self.inner.reset()

    def step(self, sample: Sample) -> float:
        return self.inner.step(sample)

    @property
    def F_est(self) -> float:
        return self.inner.F_est


def _single_run(sc: Scenario, kind: str, column: str | None, value, Ts: float, noise: float, seed: int):
    plant = TakacheModel(**({column[6:]: value} if column and column.startswith("plant.") else {}))
    model = SimplifiedModel(**({column[6:]: value} if column and column.startswith("model.") else {}))
    tune = {column: value} if column in TUNINGS or column == "quadrature" else {}
    if kind == "model-based":
        c = LinearizingController(model, **tune)
    elif kind == "model-free":
        c = ModelFreeController(Ts=Ts, **tune)
    elif kind == "extremum-seeking":
        c = ExtremumSeekingController(Ts=Ts, **{**BASE, **tune})
    elif kind == "growth-rate":
        c = GrowthRateController(Ts=Ts, **tune)
    elif kind == "backlight-led":
        c = get_kind(kind).make(Ts=Ts, **tune)
    else:
        c = PIController(Ts=Ts, **tune)
    return simulate(sc, UserController(c), plant=plant, noise=noise, seed=seed, Ts=Ts)


def _run_table(noise: float) -> dict[str, list]:
    """All perturbations as one run table; a row takes the default of every column it does not perturb."""
    defaults = {**{f"plant.{f.name}": f.default for f in dataclasses.fields(PlantParams)},
                **{f"model.{f.name}": f.default for f in dataclasses.fields(SimplifiedParams)},
                **{k: t.default for k, t in TUNINGS.items()}, **BASE, "quadrature": "simpson"}
    columns = [c for _, _, c, _ in PERTURBATIONS if c is not None]
    table: dict[str, list] = {"controller": [k for _, k, _, _ in PERTURBATIONS],
                              "seed": [100 + i for i in range(len(PERTURBATIONS))],
                              "noise": [noise] * len(PERTURBATIONS)}
    for name in columns:
        table[name] = [v if c == name else defaults[name] for _, _, c, v in PERTURBATIONS]
    return table


def test_every_field_and_tuning_is_perturbed():
    # a field added to a dataclass, or a tuning to the registry, fails here until it gets a perturbation
    assert set(PLANT_STEP) == {f.name for f in dataclasses.fields(PlantParams)}
    assert set(MODEL_STEP) == {f.name for f in dataclasses.fields(SimplifiedParams)}
    assert set(TUNING_STEP) | ELSEWHERE == set(TUNINGS) and not ELSEWHERE & set(TUNING_STEP)
    for steps, cls in ((PLANT_STEP, PlantParams), (MODEL_STEP, SimplifiedParams)):
        for name, value in steps.items():
            assert getattr(cls(), name) != value
            cls(**{name: value})  # valid
    assert all(TUNINGS[k].default != v for k, v in TUNING_STEP.items())
    assert all(BASE[k] != v for k, v in TUNING_STEP.items() if k in BASE)


@pytest.mark.parametrize("Ts", [0.05, 0.1, 0.25])
@pytest.mark.parametrize("case", list(CASES))
def test_engine_equals_single_run_for_every_parameter(case, Ts):
    # D = mu + (lam e - y_ref')/y (and the iP's, the PI's sums) adds terms of order 0.1 h^-1 that
    # cancel near D = 0, so its rounding error is relative to the actuator range, not to D itself;
    # F_est is a weighted difference of the window's samples, so likewise relative to its scale.
    sc = CASES[case]
    nominal = {}
    for noise in (0.0, NOISE):
        table = _run_table(noise)
        res = simulate_batch(table, sc, Ts, record=True)
        for i, (label, kind, column, value) in enumerate(PERTURBATIONS):
            tr = _single_run(sc, kind, column, value, Ts, noise, table["seed"][i])
            msg = f"{case}, Ts = {Ts} h, noise {noise}: {label}"
            np.testing.assert_allclose(res.X[i], tr.X, rtol=RTOL, atol=0, err_msg=msg)
            np.testing.assert_allclose(res.y[i], tr.y, rtol=RTOL, atol=0, err_msg=msg)
            np.testing.assert_allclose(res.D[i], tr.D, rtol=RTOL, atol=RTOL * res.D_max, err_msg=msg)
            if kind == "model-free":
                scale = np.nanmax(np.abs(tr.F_est))
                np.testing.assert_allclose(res.F_est[i], tr.F_est, rtol=RTOL, atol=RTOL * scale, err_msg=msg)
            if noise == 0.0:
                if column is None:
                    nominal[kind] = tr.X
                else:
                    moved = np.max(np.abs(tr.X / nominal[kind] - 1.0))
                    assert moved > MOVES, f"{msg} moves X by only {moved:.2g}"
