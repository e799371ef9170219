"""The adapters between Gymnasium policies and pbrlab controllers (:mod:`pbrlab.interop.gym`).

:class:`ControllerPolicy` drives an env with a controller, :class:`PolicyController` makes a policy a
controller; both know the LED (an observation's ``q_led``, a :class:`~pbrlab.control.Move`). Nothing here imports
gymnasium; every name stays importable from :mod:`pbrlab.interop.gym`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control import Bounds, Controller, Move, Sample
from ..sampling import check_Ts
from ._gym_kernel import LED_OBSERVATION

DAY = 24.0
"""Length of a day [h]: the observation's time of day is t mod DAY."""

Array = NDArray[np.float64]


class ControllerPolicy:
    """A pbrlab controller as a policy: ``policy(obs, info=None) -> array([D])`` (with an LED ``array([D, q_led])``).

    The controller sees ``Sample(t, y, y_ref, y_ref_dot, q0, u_prev, light_back, oxygen_rate, q_led)``: y, q0,
    y_ref from the observation; t, y_ref_dot, the D applied, the sensors' readings (those the env
    measures, else None) and the LED light applied (an env with an LED, else None) from the env's ``info`` when
    it is passed (as :class:`PBREnv` returns it), otherwise t = (calls since reset) Ts, y_ref_dot = 0 and u_prev =
    None. A call with ``info["k"] == 0`` (the info of ``reset``) resets the controller.

    With an LED (``info`` holds ``q_led``) the action is ``[D, q_led]``: the controller's
    :class:`~pbrlab.control.Move`, or its plain D with the LED holding its light (a Move's nan q_led holds it
    too: the action repeats the light applied, which the LED's clip keeps). A Move where the env has no LED is a
    ValueError naming the controller.

    Parameters
    ----------
    controller : Controller
        Any object with ``reset()`` and ``step(sample) -> D`` [h^-1].
    Ts : float, optional
        Sampling period [h] of the clock kept without info (default the controller's ``Ts``, else 0.1).
    """

    def __init__(self, controller: Controller, Ts: float | None = None) -> None:
        if not (callable(getattr(controller, "reset", None)) and callable(getattr(controller, "step", None))):
            raise ValueError(f"a controller needs reset() and step(sample); {type(controller).__name__} lacks them")
        self.controller = controller
        self.Ts = check_Ts(Ts if Ts is not None else getattr(controller, "Ts", 0.1))
        self._k = 0

    def reset(self) -> None:
        """Reset the controller and the clock."""
        self.controller.reset()
        self._k = 0

    def __call__(self, obs: Any, info: Mapping[str, Any] | None = None) -> Array:
        o = np.asarray(obs, dtype=float).reshape(-1)
        if info is not None and info.get("k") == 0:
            self.reset()
        info = info or {}
        t = float(info.get("t", self._k * self.Ts))
        q_led = info.get(LED_OBSERVATION)
        u = self.controller.step(Sample(t, float(o[0]), float(o[2]), float(info.get("y_ref_dot", 0.0)), float(o[1]),
                                        info.get("D_applied"), info.get("light_back"), info.get("oxygen_rate"),
                                        q_led))
        self._k += 1
        if isinstance(u, Move):
            if info and LED_OBSERVATION not in info:  # the info of an env without an LED
                raise ValueError(f"{type(self.controller).__name__} returned a Move (D, q_led) but the env has no LED "
                                 "(pass led=LightBounds(...))")
            q = float(u.q_led)
            return np.array([float(u.D), q if math.isfinite(q) or q_led is None else float(q_led)])
        if q_led is not None:
            return np.array([float(u), float(q_led)])
        return np.array([float(u)])


class PolicyController:
    """A policy (a function of the observation) as a pbrlab controller, with ``reset()`` and ``step(sample)``.

    ``step`` builds the observation ``[y, q0, y_ref, t mod 24 h]`` of :class:`PBREnv` from the sample,
    calls ``policy(obs)`` and returns its first entry clipped to ``bounds``; a non-finite output
    holds the last D (D_min at start). ``reset()`` calls ``policy.reset()`` when the policy has one.
    So a policy trained in the environment can be simulated, swept and run live like any controller.
    In a run with an LED (the sample's ``q_led`` is not None) the observation gains ``q_led`` after the time of
    day, as the env's does, and ``step`` returns a :class:`~pbrlab.control.Move`: the clipped D and the policy's
    second entry as the LED light asked for [µmol m^-2 s^-1] (none or not finite: nan, the LED holds; the run
    clips it to the LED's range and rate).

    Parameters
    ----------
    policy : callable
        obs (ndarray of 4 float64) -> D [h^-1] (a number or an array whose first entry is D).
    bounds : Bounds, optional
        Bounds of the returned D [h^-1] (default 0 <= D <= 0.5).
    """

    def __init__(self, policy: Callable[[Array], Any], bounds: Bounds | None = None) -> None:
        if not callable(policy):
            raise ValueError(f"policy must be callable (obs -> D), got {policy!r}")
        self.policy: Any = policy  # a callable, perhaps with reset()
        self.bounds = bounds if bounds is not None else Bounds()
        self._last = self.bounds.D_min

    def reset(self) -> None:
        """Reset the policy (if it can be) and the held D."""
        if callable(getattr(self.policy, "reset", None)):
            self.policy.reset()
        self._last = self.bounds.D_min

    def step(self, sample: Sample) -> float | Move:
        """D [h^-1] for one measurement sample (with an LED, a Move: D and the LED light [µmol m^-2 s^-1]).

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], q0 [µmol m^-2 s^-1], ...).
        """
        t = float(sample.t)
        q_led = getattr(sample, "q_led", None)
        obs = [float(sample.y), float(sample.q0), float(sample.y_ref), t % DAY if math.isfinite(t) else t]
        a = np.asarray(self.policy(np.array(obs if q_led is None else obs + [float(q_led)])), dtype=float).reshape(-1)
        u = float(a[0]) if a.size else math.nan
        self._last = self.bounds.clip(u, self._last)
        if q_led is None:
            return self._last
        return Move(self._last, float(a[1]) if a.size > 1 and math.isfinite(a[1]) else math.nan)


__all__ = ["DAY", "ControllerPolicy", "PolicyController"]
