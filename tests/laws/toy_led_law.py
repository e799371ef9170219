"""A two-input controller kind from outside pbrlab: the pump held, the LED on the back-light reading.

D = Dc (held); the LED asked for q_led + kq (G_set - G(L)) from the back-light photodiode (a non-finite reading
asks for nan: the LED holds). The law declares ``actuators=("D", "q_led")`` and ``sensors=("light_back",)``, so the
engine fills its ``z`` row (pbrlab.control.law) and applies its LED request. Its Python controller builds the same
``z`` from a Sample (the LED's range and step left nan: the law does not read them), so the Python loop and the
compiled one give the same bits. The tests register it in a fixture and take it away after them.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pbrlab import checks, config
from pbrlab.control import Bounds, Move, Sample
from pbrlab.control.base import clip
from pbrlab.control.law import NZ, Z_LIGHT_BACK, Z_QLED, Law, Packed, Tuning, one_run

NAME = "toy-led"
JIT_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")
"""The engine's arithmetic (pbrlab.models.kernels.JIT)."""


@nb.njit(**JIT_OPTIONS)
def toy_led_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max, z):
    """One sample: fs = [last back-light reading], fp = [Dc, kq, G_set]; returns (D, q_led asked for)."""
    g = z[Z_LIGHT_BACK]
    fs[0] = g
    q = z[Z_QLED] + fp[1] * (fp[2] - g) if math.isfinite(g) else math.nan
    return clip(fp[0], D_min, D_min, D_max), q


@nb.njit(**JIT_OPTIONS)
def toy_led_reset(fs, ist, fp, ip, D_init):
    """Start-up: no reading yet."""
    fs[0] = math.nan


class LedController:
    """D = Dc [h^-1]; the LED on the back light G(L) toward G_set [µmol m^-2 s^-1], on the compiled step."""

    def __init__(self, Dc: float | None = None, kq: float | None = None, G_set: float | None = None,
                 Ts: float | None = None, bounds: Bounds | None = None) -> None:
        self.Dc = checks.positive("Dc", config.get(f"{NAME}.Dc", Dc), "h^-1")
        self.kq = checks.positive("kq", config.get(f"{NAME}.kq", kq), "")
        self.G_set = checks.positive("G_set", config.get(f"{NAME}.G_set", G_set), "µmol m^-2 s^-1")
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        self.bounds = bounds if bounds is not None else Bounds()
        self._fs, self._is = np.zeros(1), np.zeros(1, np.int64)
        self._fp, self._ip = np.array([self.Dc, self.kq, self.G_set]), np.zeros(1, np.int64)
        self.reset()

    @property
    def G_read(self) -> float:
        """The last back-light reading [µmol m^-2 s^-1]."""
        return float(self._fs[0])

    def reset(self) -> None:
        toy_led_reset(self._fs, self._is, self._fp, self._ip, self.bounds.D_min)

    def step(self, sample: Sample) -> Move:
        z = np.full(NZ, math.nan)
        z[Z_LIGHT_BACK] = math.nan if sample.light_back is None else sample.light_back
        z[Z_QLED] = math.nan if sample.q_led is None else sample.q_led
        b = self.bounds
        D, q = toy_led_step(self._fs, self._is, self._fp, self._ip, float(sample.y), float(sample.t), math.nan,
                            float(sample.q0), float(sample.y_ref), float(sample.y_ref_dot), self.Ts, b.D_min, b.D_max,
                            z)
        return Move(D, q)


def _pack_controller(c):
    if type(c) is not LedController:
        return None
    return one_run([c.Dc, c.kq, c.G_set], np.zeros(0, np.int64), 1, 0, c.bounds.D_min)


def _pack_columns(columns, Ts, n, D_init):
    N = D_init.size
    fp = np.stack([np.asarray(columns[k], float) for k in ("Dc", "kq", "G_set")], axis=1).reshape(N, 3)
    return Packed(fp, np.zeros((N, 0), np.int64), np.ones(N, np.int64), np.zeros(N, np.int64), D_init)


LAW = Law(
    name=NAME, description="pump held, LED on the back light (a test's two-input law)",
    params=(Tuning("Dc", 0.05, "h^-1", "positive", "--Dc", "the dilution rate held"),
            Tuning("kq", 2.0, "", "positive", "--kq", "LED gain on the back-light error"),
            Tuning("G_set", 20.0, "µmol m^-2 s^-1", "positive", "--G-set", "back light to hold")),
    cls=LedController, step=toy_led_step, reset=toy_led_reset, n_fp=3, n_ip=0,
    pack_controller=_pack_controller, pack_columns=_pack_columns, diagnostic=("G_read", 0),
    settings=lambda c: {"Dc": c.Dc, "kq": c.kq, "G_set": c.G_set},
    actuators=("D", "q_led"), sensors=("light_back",))
