"""The economic MPC with the LED as its second input: net value over (D, q_led) on a receding horizon.

:class:`LightMPC` (made by ``EconomicMPC(..., led=LightBounds(...), prices=Prices(...))``) is the
:class:`~pbrlab.optimal.mpc.EconomicMPC` whose NLP also chooses the LED's light q_led,k [µmol m^-2 s^-1] of
each interval of the horizon, the culture seeing q_amb(t) + q_led,k at every RK4 stage (``light`` is the
forecast of the *ambient* light). It maximises the value of :mod:`pbrlab.optimal.light` over the horizon,
divided by p_X L (so in kg m^-3, like the D-only MPC's objective):

    int D X dt + X(t + horizon) - kappa sum_k q_led,k,   kappa = light_cost(1) Ts / (p_X L)

within the LED's range and its rate limit |q_led,k - q_led,k-1| <= rate Ts, q_led,-1 being the light the
LED applied over the last interval (``Sample.q_led``). Intervals past a known ``end`` weigh their light
:data:`TAIL_WEIGHT` (the LED is then dimmed there, a move that no longer counts). The estimator predicts
with the incident light q_amb + the LED's held light. Its step returns :class:`pbrlab.control.Move`;
the LED's move is :meth:`pbrlab.control.LightBounds.clip`'d (the plan's, the last good plan's on a failed
step, else the LED held). Everything else -- estimator, warm starts, retries, time limits, counters,
pickling -- is the D-only MPC's.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..control import LightBounds, Move, Sample
from ..control.law import same_led
from ..light_value import Prices
from ..models import GrowthModel
from .estimator import BiasEKF, as_float
from .light import check_led, check_prices, depth_of
from .mpc import EconomicMPC

TAIL_WEIGHT = 1e-6
"""Weight of the light cost on intervals past a known end [-]: enough to pin the LED's plan there."""


class Incident:
    """The light the estimator predicts with: q_amb(t) + q, q the LED's light held over the interval.

    Parameters
    ----------
    ambient : callable
        q_amb(t) [µmol m^-2 s^-1] of t [h], vectorized.
    """

    def __init__(self, ambient: Callable) -> None:
        self.ambient = ambient
        self.q = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """q_amb(t) + q [µmol m^-2 s^-1] at the times t [h]."""
        return np.asarray(self.ambient(t), dtype=float) + self.q


class LightMPC(EconomicMPC, two_input=True):
    """The economic MPC over (D, q_led) (module docstring); built by ``EconomicMPC(..., led=...)``.

    Parameters
    ----------
    light : callable or Scenario
        The forecast of the *ambient* light q_amb(t) [µmol m^-2 s^-1], or a scenario (its ``light``).
    model : TakacheModel or SimplifiedModel, optional
        The model it predicts with (default Table 1).
    led : LightBounds
        The LED's range, rate limit and first light.
    prices : Prices, optional
        Biomass and electricity prices, the LEDs' efficiency (default ``Prices()``); the biomass price > 0.
    **settings
        Those of :class:`~pbrlab.optimal.mpc.EconomicMPC`.

    Raises
    ------
    TypeError, ValueError
        As :class:`~pbrlab.optimal.mpc.EconomicMPC`; a led or prices of the wrong type; a biomass price of 0.
    """

    diagnostics: tuple[str, ...] = (*EconomicMPC.diagnostics, "q_led_raw")
    """Attributes :func:`pbrlab.simulate` records at every sample (``q_led_raw``: the plan's LED move
    [µmol m^-2 s^-1] before the clip)."""

    def __init__(self, light: Callable | object, model: GrowthModel | None = None, *, led: LightBounds,
                 prices: Prices | None = None, **settings: object) -> None:
        self.led = check_led(led)
        self.prices = check_prices(prices)
        if not self.prices.biomass > 0.0:
            raise ValueError(f"the two-input MPC values biomass: prices.biomass must be > 0 cu kg^-1, got "
                             f"{self.prices.biomass!r}")
        super().__init__(light, model, **settings)  # type: ignore[arg-type]

    def _estimator(self, settings: dict) -> BiasEKF:
        self._incident = Incident(self.light)  # the estimator's light (one object: copies and pickles keep it so)
        return BiasEKF(self.model, self._incident, h_max=self.Ts / self.n_sub, noise=self.noise, **settings)

    def _build(self) -> None:
        N, ns = self.N, self.n_sub
        self._nq = 2 * ns + 1
        xi0, b, q_prev = ca.MX.sym("xi0"), ca.MX.sym("b"), ca.MX.sym("q_prev")
        Q = ca.MX.sym("q", self._nq, N)
        w, e = ca.MX.sym("w", N), ca.MX.sym("e", N)
        xi, D, u = ca.MX.sym("xi", N), ca.MX.sym("D", N), ca.MX.sym("u", N)
        ends, area, theta = self._intervals(ca.vertcat(xi0, xi[: N - 1]).T, (D - b).T, Q + ca.repmat(u.T, self._nq, 1))
        kappa = float(self.prices.light_cost(1.0)) * self.Ts / (self.prices.biomass * depth_of(self.P_model))
        J = ca.dot(w * D, area.T) + ca.dot(e, ca.exp(xi)) - kappa * ca.dot(ca.fmax(w, TAIL_WEIGHT), u)
        g = ca.vertcat(xi - ends.T, u - ca.vertcat(q_prev, u[: N - 1]))
        step = self.led.rate * self.Ts
        self._lbg = np.concatenate([np.zeros(N), np.full(N, -step)])
        self._ubg = np.concatenate([np.zeros(N), np.full(N, step)])
        self._solvers({"x": ca.vertcat(xi, D, u), "f": -J, "g": g,
                       "p": ca.vertcat(xi0, b, ca.vec(Q), w, e, theta, q_prev)})

    def _extra_values(self) -> np.ndarray:
        return np.array([self._q_applied])

    def _weights(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        w, e, lo, hi = super()._weights(t)
        N = self.N
        return w, e, np.concatenate([lo, np.full(N, self.led.q_min)]), np.concatenate([hi, np.full(N, self.led.q_max)])

    def _guess(self, t: float, xi0: float, b: float, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               warm: bool = True):
        N = self.N
        if warm and self._plan is not None:
            t0, U, xi, lx, lg = self._plan
            s = round((t - t0) / self.Ts)
            if 0 < s < N and abs(t - t0 - s * self.Ts) <= 1e-6 * self.Ts:
                def shift(a: np.ndarray) -> np.ndarray:  # each block of N entries moved on by s samples
                    blocks = np.split(a, a.size // N)
                    return np.concatenate([np.concatenate([c[s:], np.repeat(c[-1:], s)]) for c in blocks])
                return np.concatenate([shift(xi), np.clip(shift(U), lo, hi)]), (shift(lx), shift(lg))
        u0 = np.full(N, min(max(self._q_applied, self.led.q_min), self.led.q_max))  # the LED held
        x0, _ = super()._guess(t, xi0, b, q + u0[:, None], lo[:N], hi[:N], warm=False)
        return np.concatenate([x0, u0]), None

    def bind_led(self, led: LightBounds | None) -> None:
        """Check the run's LED ``led`` (:func:`pbrlab.simulate` and the live runtime call it before the run).

        Parameters
        ----------
        led : LightBounds or None
            The run's LED.

        Raises
        ------
        ValueError
            When ``led`` is not None and not this MPC's ``led`` (the LED has one set of bounds, the run's).
        """
        same_led(self, self.led, led)

    def reset(self) -> None:
        """Forget the estimate, the plan and the counters (as at t = 0); the LED at its ``q_init``."""
        super().reset()
        self._q_applied = self._last_q = self.led.q_init
        self._incident.q = self.led.q_init
        self.q_led_raw = math.nan

    def step(self, sample: Sample) -> Move:  # type: ignore[override]
        """Estimate, re-solve if due, and return the Move (D [h^-1], q_led [µmol m^-2 s^-1]) for [t, t + Ts).

        Parameters
        ----------
        sample : Sample
            As :meth:`EconomicMPC.step`; ``q_led`` the LED's light over the last interval (not a finite
            number: the LED's last move is taken as applied).
        """
        applied = as_float(getattr(sample, "q_led", None))
        self._q_applied = applied if math.isfinite(applied) else self._last_q
        self._incident.q = self._q_applied
        D = super().step(sample)
        t = as_float(sample.t)
        q = self._planned(t, self.N) if math.isfinite(t) else None
        self.q_led_raw = self._q_applied if q is None else q
        self._last_q = float(self.led.clip(self.q_led_raw, self._q_applied, self.Ts))
        return Move(D, self._last_q)


__all__ = ["TAIL_WEIGHT", "Incident", "LightMPC"]
