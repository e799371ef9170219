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
