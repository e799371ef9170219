"""A controller kind from outside pbrlab: a proportional controller, one file and one registry line.

D = D0 + kc (y - y_ref), clipped to the bounds; a non-finite measurement holds the last D. Nothing
in ``pbrlab/`` knows this law: one registry line, ``pbrlab.registry.register(LAW)`` (the tests
make it in a fixture, and take the law away after them), brings it to ``simulate``,
``simulate_batch``, sweep and tune specs, the command line's kind list and ``interop.lti``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pbrlab import checks, config
from pbrlab.control import Bounds, Sample
from pbrlab.control.base import clip
from pbrlab.control.law import Law, Packed, Tuning, one_run

NAME = "toy-p"
JIT_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")
"""The engine's arithmetic (pbrlab.models.kernels.JIT): registry.register refuses a step compiled otherwise."""


@nb.njit(**JIT_OPTIONS)
def toy_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max):
    """One sample: fs = [last D], fp = [kc, D0]."""
    if not (math.isfinite(y) and math.isfinite(y_ref)):
        return fs[0]
    u = clip(fp[1] + fp[0] * (y - y_ref), fs[0], D_min, D_max)
    fs[0] = u
    return u


@nb.njit(**JIT_OPTIONS)
def toy_reset(fs, ist, fp, ip, D_init):
    """Start-up: D_init held."""
    fs[0] = D_init


class ProportionalController:
    """D = D0 + kc (y - y_ref) [h^-1], on the compiled step of the law."""

    def __init__(self, kc: float | None = None, D0: float | None = None, Ts: float | None = None,
                 bounds: Bounds | None = None) -> None:
        self.kc = checks.positive("kc", config.get(f"{NAME}.kc", kc), "m^3 kg^-1 h^-1")
        self.D0 = checks.positive("D0", config.get(f"{NAME}.D0", D0), "h^-1")
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        self.bounds = bounds if bounds is not None else Bounds()
        self._fs, self._is = np.zeros(1), np.zeros(1, np.int64)
        self._fp, self._ip = np.array([self.kc, self.D0]), np.zeros(1, np.int64)
        self.reset()

    def reset(self) -> None:
        toy_reset(self._fs, self._is, self._fp, self._ip, self.bounds.D_min)

    def step(self, sample: Sample) -> float:
        b = self.bounds
        return toy_step(self._fs, self._is, self._fp, self._ip, float(sample.y), float(sample.t), math.nan,
                        float(sample.q0), float(sample.y_ref), float(sample.y_ref_dot), self.Ts, b.D_min, b.D_max)


def _pack_controller(c):
    if type(c) is not ProportionalController:
        return None
    return one_run([c.kc, c.D0], np.zeros(0, np.int64), 1, 0, c.bounds.D_min)


def _pack_columns(columns, Ts, n, D_init):
    N = D_init.size
    fp = np.stack([np.asarray(columns["kc"], float), np.asarray(columns["D0"], float)], axis=1).reshape(N, 2)
    return Packed(fp, np.zeros((N, 0), np.int64), np.ones(N, np.int64), np.zeros(N, np.int64), D_init)


def _linearization(q0, y_ref, Ts, plant_mu, kc=None, D0=None):
    from scipy.optimize import brentq

    kc, D0 = config.get(f"{NAME}.kc", kc), config.get(f"{NAME}.D0", D0)
    X = brentq(lambda x: plant_mu(x) - (D0 + kc * (x - y_ref)), 1e-3 * y_ref, 1e2 * y_ref, xtol=1e-15)
    return X, [kc], [1.0], {"kc": kc, "D0": D0}


LAW = Law(
    name=NAME, description="a proportional controller (a test's law)",
    params=(Tuning("kc", 2.0, "m^3 kg^-1 h^-1", "positive", "--kc", "proportional gain"),
            Tuning("D0", 0.05, "h^-1", "positive", "--D0", "bias of D")),
    cls=ProportionalController, step=toy_step, reset=toy_reset, n_fp=2, n_ip=0,
    pack_controller=_pack_controller, pack_columns=_pack_columns,
    settings=lambda c: {"kc": c.kc, "D0": c.D0}, linearization=_linearization)

