"""Scenario profiles, and the import boundaries of DESIGN.md."""

import ast
import pathlib

import numpy as np
import pytest

from pbrlab.scenarios import DaylightProfile, StepProfile, get_scenario

PKG = pathlib.Path(__file__).resolve().parents[1] / "pbrlab"


def test_light_step_profile():
    sc = get_scenario("light-step")
    np.testing.assert_array_equal(sc.light([0.0, 29.99, 30.0, 50.0]), [600, 600, 100, 100])
    np.testing.assert_array_equal(sc.reference([0.0, 30.0]), [0.38, 0.17])
    assert sc.phases() == [(0.0, 30.0), (30.0, 50.0)] and sc.X0 == 0.17 and sc.duration == 50.0


def test_light_step_model_uses_plant_setpoints():
    from pbrlab import TakacheModel, optimal_setpoint

    sc = get_scenario("light-step-model")
    X = optimal_setpoint(TakacheModel(), [600.0, 100.0]).X
    np.testing.assert_allclose(sc.reference([0.0, 40.0]), X)


def test_daylight_profile():
    p = DaylightProfile()
    t = np.linspace(0, 48, 48 * 60 + 1)
    q = p(t)
    assert q.min() == 100.0 and q.max() == pytest.approx(1000.0)
    assert p(12.0) == pytest.approx(1000.0) and p(36.0) == pytest.approx(1000.0)
    assert p(3.0) == 100.0 and p(20.0) == 100.0
    np.testing.assert_allclose(p(t), p(t + 24.0))  # a 24 h cycle
    assert get_scenario("daylight").reference(10.0) == 0.175


def test_unknown_scenario():
    with pytest.raises(ValueError, match="light-step"):
        get_scenario("sunset")


def test_step_profile_checks():
    with pytest.raises(ValueError):
        StepProfile((1.0, 2.0), ())
    with pytest.raises(ValueError):
        StepProfile((1.0, 2.0, 3.0), (5.0, 4.0))


def imports(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            sep = "" if base.endswith(".") else "."
            out |= {base} | {f"{base}{sep}{a.name}" for a in node.names}
    return out


# -- bad inputs of the scenarios, the sampling grid, the setpoint map and the reference (issue 16 item 16) ----------
def _bad_table():
    import dataclasses

    from pbrlab import TakacheModel, optimal_setpoint
    from pbrlab.reference import attainable_reference
    from pbrlab.sampling import check_Ts, default_n_sub, sampling_grid
    from pbrlab.scenarios import DaylightProfile, TabulatedProfile, daylight, daylight_followed, light_step

    sc = get_scenario("light-step")
    short = dataclasses.replace(sc, duration=1.0)
    nan_light = dataclasses.replace(short, light=lambda t: np.full(np.shape(t), np.nan))
    return {
        "check_Ts string": (lambda: check_Ts("0.1"), TypeError, r"^Ts must be a real number > 0 h, got '0.1'$"),
        "check_Ts bool": (lambda: check_Ts(True), TypeError, r"^Ts must be a real number > 0 h, got True \(a bool\)$"),
        "check_Ts nan": (lambda: check_Ts(float("nan")), ValueError, r"^Ts must be finite and > 0 h, got nan$"),
        "check_Ts list": (lambda: check_Ts([0.1]), TypeError, r"^Ts must be a real number"),
        "default_n_sub Ts string": (lambda: default_n_sub(sc.light, "0.1"), TypeError, r"^Ts must be a real number"),
        "sampling_grid n_sub huge": (lambda: sampling_grid(sc, 0.1, 10**7), ValueError,
                                     r"^n_sub must be an integer >= 1 and <= 10000, got 10000000$"),
        "sampling_grid n_sub float": (lambda: sampling_grid(sc, 0.1, 2.5), TypeError, r"^n_sub must be an integer"),
        "sampling_grid n_sub bool": (lambda: sampling_grid(sc, 0.1, True), TypeError, r"^n_sub .*\(a bool\)$"),
        "sampling_grid stages": (lambda: sampling_grid(dataclasses.replace(sc, duration=10_000.0), 0.01, 10_000),
                                 ValueError, r"^n_sub must keep the run within 10000000 RK4 substeps"),
        "sampling_grid case": (lambda: sampling_grid("light-step", 0.1), TypeError, r"^case must be a scenario"),
        "sampling_grid duration string": (lambda: sampling_grid(dataclasses.replace(sc, duration="50"), 0.1),
                                          TypeError, r"^duration must be a real number"),
        "setpoint q0 string": (lambda: optimal_setpoint(TakacheModel(), "600"), TypeError, r"^q0 must hold numbers"),
        "setpoint q0 bools": (lambda: optimal_setpoint(TakacheModel(), [True, False]), TypeError,
                              r"^q0 must hold numbers, got booleans$"),
        "setpoint model": (lambda: optimal_setpoint("takache", 600.0), TypeError, r"^model must be a growth model"),
        "setpoint D_max string": (lambda: optimal_setpoint(TakacheModel(), 600.0, D_max="0.5"), TypeError,
                                  r"^D_max must be a real number >= 0 h\^-1, got '0.5'$"),
        "setpoint D_min bool": (lambda: optimal_setpoint(TakacheModel(), 600.0, D_min=False), TypeError,
                                r"^D_min must .*\(a bool\)$"),
        "reference Ts string": (lambda: attainable_reference(short, Ts="0.1"), TypeError, r"^Ts must be a real"),
        "reference bounds string": (lambda: attainable_reference(short, bounds="x"), TypeError,
                                    r"^bounds must be a pbrlab.control.Bounds.*got 'x'$"),
        "reference bounds tuple": (lambda: attainable_reference(short, bounds=(0.0, 0.5)), TypeError,
                                   r"^bounds must be a pbrlab.control.Bounds"),
        "reference plant": (lambda: attainable_reference(short, plant=object()), TypeError,
                            r"^plant must be a TakacheModel or a SimplifiedModel"),
        "reference light nan": (lambda: attainable_reference(nan_light), ValueError,
                                r"^every entry of the light q0\(t\) of case .* got nan"),
        "reference n_sub huge": (lambda: attainable_reference(short, n_sub=10**9), ValueError, r"^n_sub must be"),
        "reference case": (lambda: attainable_reference(None), TypeError, r"^case must be a scenario"),
        "get_scenario name": (lambda: get_scenario(3), TypeError, r"^name must be a scenario's name"),
        "get_scenario Ts string": (lambda: get_scenario("light-step", Ts="0.1"), TypeError, r"^Ts must be a real"),
        "get_scenario bounds tuple": (lambda: get_scenario("daylight-followed", bounds=(0, 0.5)), TypeError,
                                      r"^bounds must be a pbrlab.control.Bounds"),
        "daylight_followed Ts bool": (lambda: daylight_followed(Ts=True), TypeError, r"^Ts must .*\(a bool\)$"),
        "daylight profile": (lambda: daylight("sunny"), TypeError, r"^profile must be a DaylightProfile"),
        "light_step reference strings": (lambda: light_step(("0.38", "0.17")), TypeError, r"^reference must hold"),
        "light_step reference nan": (lambda: light_step((0.38, float("nan"))), ValueError, r"^every entry of "
                                                                                          r"reference"),
        "light_step reference length": (lambda: light_step((0.38,)), ValueError, r"^reference must have shape"),
        "StepProfile string values": (lambda: StepProfile("12"), TypeError, r"^StepProfile values must be a "
                                                                            r"sequence of numbers"),
        "StepProfile bool values": (lambda: StepProfile((True,)), TypeError, r"^StepProfile values must hold numbers"),
        "StepProfile nan time": (lambda: StepProfile((1.0, 2.0), (float("nan"),)), ValueError,
                                 r"^every entry of StepProfile times must be finite"),
        "TabulatedProfile strings": (lambda: TabulatedProfile(("0", "1"), (1.0, 2.0)), TypeError,
                                     r"^TabulatedProfile knots must hold numbers"),
        "DaylightProfile string": (lambda: DaylightProfile(q_peak="1000"), TypeError, r"^q_peak must be a real"),
        "DaylightProfile bool": (lambda: DaylightProfile(period=True), TypeError, r"^period must .*\(a bool\)$"),
        "DaylightProfile nan": (lambda: DaylightProfile(q_night=float("nan")), ValueError, r"^q_night must be finite"),
    }


BAD = _bad_table()


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_a_bad_argument_is_one_line_naming_it(case):
    call, exc, match = BAD[case]
    with pytest.raises(exc, match=match) as info:
        call()
    assert "\n" not in str(info.value)


def test_check_Ts_reads_the_default_from_the_config():
    from pbrlab import config
    from pbrlab.sampling import check_Ts

    assert check_Ts(None) == 0.1 and check_Ts(np.float64(0.2)) == 0.2 and check_Ts(1) == 1.0
    config.set_defaults(loop__Ts=0.05)
    try:
        assert check_Ts() == 0.05
        assert get_scenario("light-step").duration == 50.0
    finally:
        config.reset_defaults()


def test_stage_light_checks_its_arguments():
    from pbrlab.sampling import stage_light

    sc = get_scenario("light-step")
    assert stage_light(sc.light, [0.0, 30.0], 0.1, 2).tolist() == [[600.0] * 5, [100.0] * 5]  # the step at 30 h
    with pytest.raises(TypeError, match=r"^light must be a function"):
        stage_light(600.0, [0.0], 0.1, 2)
    with pytest.raises(TypeError, match=r"^n_sub must be an integer"):
        stage_light(sc.light, [0.0], 0.1, 2.0)
    with pytest.raises(ValueError, match=r"^n_sub must be an integer >= 1 and <= 10000, got 10000000$"):
        stage_light(sc.light, [0.0], 0.1, 10**7)
    with pytest.raises(TypeError, match=r"^t0 must hold numbers"):
        stage_light(sc.light, ["0"], 0.1, 2)
