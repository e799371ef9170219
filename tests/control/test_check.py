"""check_controller: every controller of pbrlab keeps the protocol, and broken ones are caught by name."""

from __future__ import annotations

import copy
import math
import random

import pytest

from pbrlab.control import Bounds, LinearizingController, ModelFreeController, PIController, Sample
from pbrlab.control.check import ControllerCheckError, check_controller
from pbrlab.models import SimplifiedModel, TakacheModel
from pbrlab.registry import KINDS

PBRLAB_CONTROLLERS = {
    **{f"registry {name}": (lambda k=kind: k.make()) for name, kind in KINDS.items()},
    "linearizing, simplified model": lambda: LinearizingController(SimplifiedModel()),
    "linearizing, simplified mu0 = 0.07, lam 2": lambda: LinearizingController(SimplifiedModel(mu0=0.07), lam=2.0),
    "linearizing, Takache plant as model": lambda: LinearizingController(TakacheModel()),
    "linearizing, Takache K = 100, bounds 0.05..0.3": lambda: LinearizingController(
        TakacheModel(K=100.0), bounds=Bounds(0.05, 0.3)),
    **{f"model-free, {est}, {quad}": (lambda e=est, q=quad: ModelFreeController(estimator=e, quadrature=q))
       for est in ("algebraic", "closed-loop") for quad in ("simpson", "trapezoid")},
    "model-free, paper's a = +0.2": lambda: ModelFreeController(a=0.2),
    "model-free, tau = 2 Ts, D_init 0.1": lambda: ModelFreeController(tau=0.2, D_init=0.1),
    "PI, default": lambda: PIController(),
    "PI, bounds 0.05..0.3, D_init 0.2": lambda: PIController(bounds=Bounds(0.05, 0.3), D_init=0.2),
    # issue 8: step(Sample(t=0, y=0.2, y_ref=1e-323)) raised ZeroDivisionError (the SIMC gain underflows)
    "PI, tau_c = 0.1 h": lambda: PIController(tau_c=0.1, Ts=0.1),
}


@pytest.mark.parametrize("name", list(PBRLAB_CONTROLLERS))
def test_every_pbrlab_controller_keeps_the_protocol(name):
    check_controller(PBRLAB_CONTROLLERS[name](), Ts=0.1)


@pytest.mark.parametrize("Ts", [0.05, 0.25])
def test_other_sampling_periods(Ts):
    check_controller(ModelFreeController(Ts=Ts, tau=15 * Ts), Ts=Ts)
    check_controller(PIController(Ts=Ts), Ts=Ts)


# -- broken controllers: each is caught, and the message names the sample ---------------------------------


class Clipped:
    """A correct user controller: a proportional law, clipped, holding D on a bad sample."""

    def __init__(self, bounds: Bounds | None = None) -> None:
        self.bounds = bounds or Bounds()
        self.reset()

    def reset(self) -> None:
        self.last = self.bounds.D_min

    def law(self, s: Sample) -> float:
        return 0.2 + 2.0 * (s.y - s.y_ref)

    def step(self, s: Sample) -> float:
        self.last = self.bounds.clip(self.law(s), self.last)
        return self.last


class ReturnsNan(Clipped):
    def step(self, s):
        return self.law(s) if math.isnan(s.y) else super().step(s)  # nan passes straight through


class Unclipped(Clipped):
    def step(self, s):
        u = self.law(s)
        return u if math.isfinite(u) else self.last  # finite, but not clipped to the bounds


class NotReset(Clipped):
    """Counts samples for ever: reset() forgets the held D but not the count."""

    n = 0

    def step(self, s):
        self.n += 1
        return self.bounds.clip(0.01 * min(self.n, 40), 0.0)


class RandomGlobal(Clipped):
    def step(self, s):
        return random.uniform(0.0, 0.5)  # the module's shared generator: a deep copy does not repeat it


class RandomOwnStream(Clipped):
    """A seeded stream of its own that reset() does not rewind."""

    def __init__(self):
        super().__init__()
        self.rng = random.Random(0)

    def step(self, s):
        return self.rng.uniform(0.0, 0.5)


class UnguardedPI(Clipped):
    """The SIMC gain 1 / (y_ref (tau_c + Ts/2)) with tau_c = 0.1 h, without a guard: y_ref = 1e-323 divides by 0."""

    def law(self, s):
        if not s.y_ref > 0.0:  # the guard the PI has: y_ref <= 0 holds D
            return self.last
        return 0.2 + (s.y - s.y_ref) / (s.y_ref * (0.1 + 0.05))


class DividesByTimeStep(Clipped):
    def reset(self):
        super().reset()
        self.t = None

    def step(self, s):
        dt, self.t = (None if self.t is None else s.t - self.t), s.t
        return self.bounds.clip(0.2 + 0.0 * math.log(dt) if dt is not None else 0.2, self.last)


class ReturnsText(Clipped):
    def step(self, s):
        return "0.1"


class ReturnsNone(Clipped):
    def step(self, s):
        super().step(s)


class ReturnsHugeInt(Clipped):
    def step(self, s):
        super().step(s)
        return 10**400  # issue 16, item 16: float(10**400) escaped as an OverflowError


class ResetRaises(Clipped):
    def reset(self):
        if hasattr(self, "last"):
            raise RuntimeError("cannot reset")
        super().reset()


BROKEN = {
    "returns nan": (ReturnsNan, r"ReturnsNan\.step returned D = nan .*'y = nan at start-up'.*y=nan"),
    # 0.2 + 2 (0 - 0.38) = -0.56 at y = 0
    "out of bounds": (Unclipped, r"Unclipped\.step returned D = -0\.56 h\^-1 at sample 0 of the sequence 'y = 0\.0 "
                                 r"at start-up'.*must lie within \[0, 0\.5\] h\^-1"),
    "keeps state across reset": (NotReset, r"NotReset\.reset\(\) does not restore start-up behaviour.*sample 0 of "
                                           r"the nominal sequence, Sample\(t=0\.0, .*gave D = 0\.01 first and "
                                           r"D = 0\.4 now"),
    "random output": (RandomGlobal, r"RandomGlobal is not deterministic: a deep copy.*sample 0 of the nominal"),
    "random stream not rewound": (RandomOwnStream, r"RandomOwnStream\.reset\(\) does not restore start-up"),
    "raises at a tiny y_ref": (UnguardedPI, r"UnguardedPI\.step raised ZeroDivisionError: .* 'y_ref = 1e-323 at "
                                            r"start-up'.*y_ref=1e-323"),
    "raises on a repeated time": (DividesByTimeStep, r"raised ValueError: math domain error at sample 30 of the "
                                                     r"sequence 'repeated time'"),
    "returns text": (ReturnsText, r"returned D = '0\.1' at sample 0 .*must be a finite number"),
    "returns None": (ReturnsNone, r"returned D = None at sample 0 "),
    "returns 10**400": (ReturnsHugeInt, r"returned D = <an integer of about 400 digits> at sample 0 .*must be a "
                                         r"finite number"),
    "reset raises": (ResetRaises, r"ResetRaises\.reset\(\) raised RuntimeError: cannot reset"),
}


@pytest.mark.parametrize("name", list(BROKEN))
def test_broken_controller_is_caught(name):
    cls, message = BROKEN[name]
    with pytest.raises(ControllerCheckError, match=message):
        check_controller(cls())


def test_a_correct_user_controller_passes():
    check_controller(Clipped())
    check_controller(Clipped(Bounds(0.1, 0.2)))


def test_the_exception_of_the_controller_is_chained():
    with pytest.raises(ControllerCheckError) as info:
        check_controller(UnguardedPI())
    assert isinstance(info.value.__cause__, ZeroDivisionError)


def test_bounds_default_to_the_controllers_own():
    narrow = Clipped(Bounds(0.1, 0.2))
    check_controller(narrow)  # its own bounds
    with pytest.raises(ControllerCheckError, match=r"within \[0\.3, 0\.5\]"):
        check_controller(copy.deepcopy(narrow), bounds=Bounds(0.3, 0.5))


class NoBounds:
    def reset(self):
        pass

    def step(self, s):
        return 0.45


def test_without_bounds_attribute_the_paper_bounds_apply():
    check_controller(NoBounds())  # 0.45 within 0..0.5
    with pytest.raises(ControllerCheckError, match=r"within \[0, 0\.4\]"):
        check_controller(NoBounds(), bounds=Bounds(0.0, 0.4))


@pytest.mark.parametrize("kwargs, error, match", [
    ({"Ts": 0.0}, ValueError, "Ts must be finite and > 0 h"),
    ({"Ts": math.nan}, ValueError, "Ts must be finite and > 0 h"),
    ({"y_ref": -1.0}, ValueError, "y_ref must be finite and > 0 kg m"),
    ({"q0": math.inf}, ValueError, "q0 must be finite and > 0"),
    ({"n_samples": 10}, ValueError, "n_samples must be an integer >= 60, got 10"),
    ({"n_samples": 50.0}, ValueError, "n_samples must be an integer"),
    ({"n_samples": 10**12}, ValueError, "n_samples must be an integer <= 1000000"),  # was a hang (10**12 samples)
    ({"bounds": (0.0, 0.5)}, TypeError, "bounds must be a pbrlab.control.Bounds"),
])
def test_bad_arguments_of_the_check(kwargs, error, match):
    with pytest.raises(error, match=match):
        check_controller(Clipped(), **kwargs)


def test_not_a_controller():
    with pytest.raises(TypeError, match="needs reset\\(\\) and step\\(sample\\) -> D; object lacks them"):
        check_controller(object())
