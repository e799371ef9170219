"""The compiled sampled-data closed loop: plant, controller, noise and figures, many runs at once.

One engine serves every front end: :func:`pbrlab.simulate.simulate` (a single run of a
built-in controller is a batch of one) and :func:`pbrlab.batch.simulate_batch`. Each run
walks its own time loop in compiled code (numba); :func:`run_loops` takes runs GROUP at a
time per thread (``prange``), their time loops in lockstep so that the independent
exp/log/sqrt chains of the group overlap in the CPU pipeline. Nothing here is a formula of
its own: the plant step is :func:`pbrlab.models.flow.advance`, the laws are
:func:`~pbrlab.control.linearizing.linearizing_step`, :func:`~pbrlab.control.model_free.ip_step`
and :func:`~pbrlab.control.pi.pi_step`, the figures are the accumulator of :mod:`pbrlab.metrics`.

At sample k run i measures y = X (1 + noise_i eps_ik), its controller returns u, the loop
applies D = u clipped to the loop's bounds (the controller's own bounds act first) and
holds it over [t_k, t_k+1); the iP is told the D applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import NDArray

from .control.base import clip
from .control.linearizing import linearizing_step
from .control.model_free import F_EST as IP_F_EST
from .control.model_free import buffer_size, ip_step, reset_state
from .control.pi import pi_step
from .metrics import NACC, NFIG, NRUN, Plan, plan_figures, plan_interval, plan_sample
from .models.flow import advance, scratch
from .models.kernels import JIT, NPACK
from .registry import KINDS

MODEL_BASED, MODEL_FREE, PI = (KINDS[k].code for k in ("model-based", "model-free", "pi"))
# float tuning columns and integer settings of a run
T_LAM, T_A, T_KP, T_TAUC, T_DMIN, T_DMAX, T_DINIT = range(7)
N_TUNE = 7
I_NWIN, I_TRAP, I_CLOSED = range(3)
N_INT = 3

GROUP = 64
"""Runs a thread advances side by side (the plant's SIMD lanes, :data:`pbrlab.models.kernels.W`)."""


@dataclass
class Runs:
    """N runs packed for the compiled loop (one row each).

    Attributes
    ----------
    kind : ndarray of int, shape (N,)
        Controller code (:data:`pbrlab.registry.KINDS`).
    plant, model : ndarray, shape (N, NPACK)
        Packed plant, packed model of the model-based law (:func:`pbrlab.models.kernels.pack`).
    tune : ndarray, shape (N, N_TUNE)
        lam [h^-1], a [kg m^-3], Kp [h^-1], tau_c [h], the controller's D_min, D_max and D_init [h^-1].
    ints : ndarray of int, shape (N, N_INT)
        iP window (intervals), trapezoid rule (0/1), closed-loop estimator (0/1).
    X0, noise : ndarray, shape (N,)
        Initial biomass [kg m^-3]; noise standard deviation (fraction of X).
    seed : ndarray of int, shape (N,)
        Noise seed of each run.
    """

    kind: NDArray[np.int64]
    plant: NDArray[np.float64]
    model: NDArray[np.float64]
    tune: NDArray[np.float64]
    ints: NDArray[np.int64]
    X0: NDArray[np.float64]
    noise: NDArray[np.float64]
    seed: NDArray[np.int64]

    @property
    def N(self) -> int:
        """Number of runs."""
        return int(self.kind.size)

    def rows(self, a: int, b: int) -> Runs:
        """Runs a..b-1."""
        return Runs(*(getattr(self, f)[a:b] for f in ("kind", "plant", "model", "tune", "ints", "X0", "noise",
                                                         "seed")))


def empty_runs(N: int) -> Runs:
    """N runs with every column zero (to be filled)."""
    return Runs(np.zeros(N, np.int64), np.zeros((N, NPACK)), np.zeros((N, NPACK)), np.zeros((N, N_TUNE)),
                np.zeros((N, N_INT), np.int64), np.zeros(N), np.zeros(N), np.zeros(N, np.int64))


def noise_stream(seed: int, noise: float, n: int) -> NDArray[np.float64]:
    """eps (n+1,) of one run: ``numpy.random.default_rng(seed).standard_normal(n + 1)``, zeros when noise is 0.

    Parameters
    ----------
    seed : int
        The run's noise seed.
    noise : float
        Relative measurement noise [-] (only whether it is > 0 matters here).
    n : int
        Samples of the run [count]; the stream has n + 1 values.
    """
    return np.random.default_rng(int(seed)).standard_normal(n + 1) if noise > 0 else np.zeros(n + 1)


def noise_draws(runs: Runs, n: int) -> NDArray[np.float64]:
    """eps (N, n+1): :func:`noise_stream` of each run."""
    eps = np.zeros((runs.N, n + 1))
    for j in np.nonzero(runs.noise > 0)[0]:
        eps[j] = noise_stream(runs.seed[j], runs.noise[j], n)
    return eps


@nb.njit(**JIT)
def _group(i0, kind, P, M, tune, ints, X0, noise, eps, t, q_samp, q_stage, y_ref, y_ref_dot, h, D_min, D_max,
           r, r_next, phase, first, closes, jump, tail, bounds, washout_x, record, X_out, Y_out, D_out, F_out, out,
           run_out):
    """Runs i0 .. i0 + GROUP - 1 (fewer at the end), their time loops in lockstep."""
    N = kind.size
    n = t.size - 1
    Ts = t[1] - t[0]
    G = GROUP
    gn = min(G, N - i0)
    cap = 2
    for g in range(gn):
        cap = max(cap, ints[i0 + g, I_NWIN])
    x = np.empty(G)
    xa = np.empty(G)
    D = np.empty(G)
    applied = np.full(G, math.nan)
    last = np.empty(G)
    ist = np.zeros((G, 5), np.int64)
    buf = np.zeros((G, buffer_size(cap)))
    st = np.zeros((G, 2))
    lc, work = scratch(G)
    A = np.zeros((G, bounds.shape[0], NACC))
    R = np.zeros((G, NRUN))
    for g in range(gn):
        i = i0 + g
        x[g] = X0[i]
        lo, hi = tune[i, T_DMIN], tune[i, T_DMAX]
        last[g] = lo
        init = clip(tune[i, T_DINIT], lo, lo, hi)
        reset_state(ist[g], buf[g], init)
        st[g, 0] = init
        st[g, 1] = init
    for k in range(n + 1):
        rk, rdot = y_ref[k], y_ref_dot[k]
        for g in range(gn):
            i = i0 + g
            y = x[g] * (1.0 + noise[i] * eps[i, k])
            kd = kind[i]
            lo, hi = tune[i, T_DMIN], tune[i, T_DMAX]
            if kd == MODEL_BASED:
                u = linearizing_step(y, q_samp[k], rk, rdot, tune[i, T_LAM], M[i], last[g], lo, hi)
                last[g] = u
            elif kd == MODEL_FREE:
                u = ip_step(ist[g], buf[g], cap, y, t[k], applied[g], rk, rdot, tune[i, T_A], tune[i, T_KP], Ts,
                            ints[i, I_NWIN], ints[i, I_TRAP] != 0, ints[i, I_CLOSED] != 0, lo, hi)
            else:
                u = pi_step(st[g], y, rk, tune[i, T_TAUC], Ts, lo, hi)
            d = clip(u, D_min, D_min, D_max)
            plan_sample(A[g], R[g], k, x[g], d, applied[g] if k > 0 else d, t, r, phase, first, closes, jump, tail,
                        D_min)
            D[g] = d
            applied[g] = d
            xa[g] = x[g]
            if record:
                X_out[i, k] = x[g]
                Y_out[i, k] = y
                D_out[i, k] = d
                F_out[i, k] = buf[g, IP_F_EST] if kd == MODEL_FREE else math.nan
        if k == n:
            break
        advance(x, D, q_stage[k], h, P[i0:i0 + gn], lc, work, gn)
        for g in range(gn):
            plan_interval(A[g], k, xa[g], x[g], D[g], t, r, r_next, phase, D_min, D_max)
    for g in range(gn):
        plan_figures(A[g], R[g], t, bounds, Ts, washout_x, out[i0 + g])
        run_out[i0 + g, :] = R[g]


@nb.njit(parallel=True, **JIT)
def _run(kind, P, M, tune, ints, X0, noise, eps, t, q_samp, q_stage, y_ref, y_ref_dot, h, D_min, D_max, r, r_next,
         phase, first, closes, jump, tail, bounds, washout_x, record, X_out, Y_out, D_out, F_out, out, run_out):
    for grp in nb.prange((kind.size + GROUP - 1) // GROUP):
        _group(grp * GROUP, kind, P, M, tune, ints, X0, noise, eps, t, q_samp, q_stage, y_ref, y_ref_dot, h, D_min,
               D_max, r, r_next, phase, first, closes, jump, tail, bounds, washout_x, record, X_out, Y_out, D_out,
               F_out, out, run_out)


@dataclass(frozen=True)
class Case:
    """What every run of one call shares: the sampling grid, the light, the reference and the figures' plan.

    Attributes
    ----------
    t, q0, y_ref, y_ref_dot : ndarray, shape (n+1,)
        Samples [h], light [µmol m^-2 s^-1], reference [kg m^-3] and its slope [kg m^-3 h^-1].
    q_stage : ndarray, shape (n, 2 n_sub + 1)
        Light at the RK4 half-substeps of each interval.
    h : float
        RK4 substep [h].
    D_min, D_max : float
        The loop's bounds on D [h^-1].
    plan : Plan
        Phases of the figures.
    washout_x : float
        Washout level [kg m^-3].
    """

    t: NDArray[np.float64]
    q0: NDArray[np.float64]
    y_ref: NDArray[np.float64]
    y_ref_dot: NDArray[np.float64]
    q_stage: NDArray[np.float64]
    h: float
    D_min: float
    D_max: float
    plan: Plan
    washout_x: float


def run_loops(runs: Runs, case: Case, eps: NDArray, record: bool, out: NDArray, run_out: NDArray,
              traj: tuple[NDArray, NDArray, NDArray, NDArray] | None = None) -> None:
    """Simulate ``runs`` on ``case``; fills ``out`` (N, P, NFIG), ``run_out`` (N, NRUN) and, if ``record``, ``traj``.

    ``traj`` is (X, y, D, F_est), each (N, n+1), written in place.
    """
    if traj is None:
        traj = tuple(np.empty((1, 1)) for _ in range(4))
    pl = case.plan
    _run(runs.kind, runs.plant, runs.model, runs.tune, runs.ints, runs.X0, runs.noise, eps, case.t, case.q0,
         case.q_stage, case.y_ref, case.y_ref_dot, case.h, case.D_min, case.D_max, pl.r, pl.r_next, pl.phase,
         pl.first, pl.closes, pl.jump, pl.tail, pl.bounds, case.washout_x, bool(record), *traj, out, run_out)


__all__ = ["GROUP", "MODEL_BASED", "MODEL_FREE", "NFIG", "NRUN", "PI", "Case", "Runs", "empty_runs", "noise_draws",
           "run_loops"]
