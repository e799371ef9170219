"""The plant between two samples: RK4 in ln X with D held, compiled (the one integrator of pbrlab).

With D held, the balance dX/dt = mu(X, q0(t)) X - D X reads d ln X/dt = mu - D in the
log coordinate: the pump's term is integrated exactly, the step error comes from mu alone,
and X stays positive by construction. Each interval is split into ``n_sub`` equal
substeps of length h; the light is read at the 2 n_sub + 1 half-substep instants
(``q_stage``, built by :func:`pbrlab.sampling.stage_light`).

:func:`advance` moves a group of runs in lockstep, one SIMD lane per run: each RK4 stage is one
call of :func:`pbrlab.models.kernels.rates` over the group and one loop of exps
(:func:`pbrlab.models.vmath.exp`), both vectorized. A run gets the same bits alone and in a group
of any size. The core of N reactors (pbrlab.core: the compiled loop, a Python controller's plant, the
Gymnasium envs), the attainable reference and the optimal control's shooting call it, with the scratch
of :func:`scratch`. :func:`advance_led` is the same step with an LED's light added, lane by lane, to the stage
light (q = q_stage[j] + ql[g]; ql = 0 gives the bits of :func:`advance`). Units: X [kg m^-3], D [h^-1], h [h],
q0 [µmol m^-2 s^-1].
"""

from __future__ import annotations

import math

import numpy as np

from .. import jit as nb
from .kernels import C_Q, NLC, NPACK, NSTAGE, put_rows, rates
from .vmath import JIT, exp

NWORK = 4 + NSTAGE
"""Rows of the scratch ``work`` of :func:`advance`: stage X, rate, RK4 sum, light, then the scratch of
:func:`pbrlab.models.kernels.rates`."""
_Y, _M, _ACC, _QV = range(4)


@nb.njit(**JIT)
def scratch(G):
    """(lc, work) for :func:`advance` of up to G runs: the light-constant cache (NLC, G), nan, and (NWORK, G).

    Parameters
    ----------
    G : int
        Runs of the group (a count).
    """
    return np.full((NLC, G), math.nan), np.empty((NWORK, G))


@nb.njit(**JIT)
def _refresh(q, ql, lit, P, lc, qv, gn):
    """Make lc's columns 0..gn-1 the constants at light q (+ ql[g] when ``lit``) unless they are (lc[C_Q] is the
    light they belong to)."""
    stale = False
    for g in range(gn):
        qv[g] = q + ql[g] if lit else q
        stale |= lc[C_Q, g] != qv[g]
    if stale:
        put_rows(lc, qv, P, gn, False)


@nb.njit(inline="always", **JIT)
def _rk4(x, D, ql, lit, q_stage, h, P, lc, work, gn):
    """:func:`advance` (``lit`` False: ql unread) and :func:`advance_led` (``lit`` True), the one RK4 step."""
    y, m, acc, qv, S = work[_Y], work[_M], work[_ACC], work[_QV], work[4:]
    for j in range((q_stage.size - 1) // 2):
        qa, qm, qb = q_stage[2 * j], q_stage[2 * j + 1], q_stage[2 * j + 2]
        _refresh(qa, ql, lit, P, lc, qv, gn)
        rates(x, lc, gn, m, P, False, S)
        for g in range(gn):
            k = m[g] - D[g]
            acc[g] = k
            y[g] = x[g] * exp(0.5 * h * k)
        _refresh(qm, ql, lit, P, lc, qv, gn)
        rates(y, lc, gn, m, P, False, S)
        for g in range(gn):
            k = m[g] - D[g]
            acc[g] = acc[g] + 2.0 * k
            y[g] = x[g] * exp(0.5 * h * k)
        rates(y, lc, gn, m, P, False, S)
        for g in range(gn):
            k = m[g] - D[g]
            acc[g] = acc[g] + 2.0 * k
            y[g] = x[g] * exp(h * k)
        _refresh(qb, ql, lit, P, lc, qv, gn)
        rates(y, lc, gn, m, P, False, S)
        for g in range(gn):
            x[g] = x[g] * exp(h / 6.0 * (acc[g] + (m[g] - D[g])))


@nb.njit(**JIT)
def advance(x, D, q_stage, h, P, lc, work, gn):
    """Integrate runs 0..gn-1 over one sample interval, in place.

    Parameters
    ----------
    x : ndarray, shape (G,)
        X [kg m^-3] at the interval's start; overwritten with X at its end.
    D : ndarray, shape (G,)
        Dilution rate held over the interval [h^-1].
    q_stage : ndarray, shape (2 n_sub + 1,)
        Light at the half-substep instants [µmol m^-2 s^-1].
    h : float
        Substep [h].
    P : ndarray, shape (G, NPACK)
        Packed plant of each run (:func:`pbrlab.models.kernels.pack`).
    lc : ndarray, shape (NLC, G)
        Cache of each run's constants (:func:`pbrlab.models.kernels.put_rows`), one column per run; row
        ``C_Q`` holds the light they belong to. Start it with nan (:func:`scratch`); keep it with its runs.
    work : ndarray, shape (NWORK, G)
        Scratch (:func:`scratch`).
    gn : int
        Number of runs to advance.
    """
    _rk4(x, D, D, False, q_stage, h, P, lc, work, gn)


@nb.njit(**JIT)
def advance_led(x, D, ql, q_stage, h, P, lc, work, gn):
    """:func:`advance` with each run's LED light added to the stage light: run g sees q_stage[j] + ql[g].

    Parameters
    ----------
    x, D, q_stage, h, P, lc, work, gn
        As :func:`advance`.
    ql : ndarray, shape (G,)
        LED light of each run held over the interval [µmol m^-2 s^-1], >= 0; 0 gives the bits of :func:`advance`.
    """
    _rk4(x, D, ql, True, q_stage, h, P, lc, work, gn)


@nb.njit(**JIT)
def flow(X0, D, q_stage, h, P):
    """X [kg m^-3] at the end of one interval from X0 [kg m^-3] under D [h^-1] (one run of :func:`advance`)."""
    x = np.array([X0])
    lc, work = scratch(1)
    advance(x, np.array([D]), q_stage, h, P.reshape(1, NPACK), lc, work, 1)
    return x[0]
