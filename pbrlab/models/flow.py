"""The plant between two samples: RK4 in ln X with D held, compiled (the one integrator of pbrlab).

With D held, the balance dX/dt = mu(X, q0(t)) X - D X reads d ln X/dt = mu - D in the
log coordinate: the pump's term is integrated exactly, the step error comes from mu alone,
and X stays positive by construction. Each interval is split into ``n_sub`` equal
substeps of length h; the light is read at the 2 n_sub + 1 half-substep instants
(``q_stage``, built by :func:`pbrlab.sampling.stage_light`).

:func:`advance` moves a group of runs in lockstep (their independent exp/log/sqrt chains
overlap in the CPU pipeline); the simulator, the batch engine and the attainable
reference all call it. Units: X [kg m^-3], D [h^-1], h [h], q0 [µmol m^-2 s^-1].
"""

from __future__ import annotations

import math

import numpy as np

from .. import jit as nb
from .kernels import JIT, NPACK, light_constants, mu_with


@nb.njit(**JIT)
def _constants(q, P, lc, gn):
    """Refresh the light constants of runs 0..gn-1 whose cached light (lc[g, 0]) is not q."""
    for g in range(gn):
        if lc[g, 0] != q:
            lc[g, 1], lc[g, 2], lc[g, 3] = light_constants(q, P[g])
            lc[g, 0] = q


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
    lc : ndarray, shape (G, 4)
        Cache of the light constants: the light they belong to, then Ea, kappa, alpha.
        Start it with nan in column 0.
    work : ndarray, shape (4, G)
        Scratch.
    gn : int
        Number of runs to advance.
    """
    k1, k2, k3, k4 = work[0], work[1], work[2], work[3]
    for j in range((q_stage.size - 1) // 2):
        qa, qm, qb = q_stage[2 * j], q_stage[2 * j + 1], q_stage[2 * j + 2]
        _constants(qa, P, lc, gn)
        for g in range(gn):
            k1[g] = mu_with(x[g], qa, lc[g, 1], lc[g, 2], lc[g, 3], P[g]) - D[g]
        _constants(qm, P, lc, gn)
        for g in range(gn):
            k2[g] = mu_with(x[g] * math.exp(0.5 * h * k1[g]), qm, lc[g, 1], lc[g, 2], lc[g, 3], P[g]) - D[g]
        for g in range(gn):
            k3[g] = mu_with(x[g] * math.exp(0.5 * h * k2[g]), qm, lc[g, 1], lc[g, 2], lc[g, 3], P[g]) - D[g]
        _constants(qb, P, lc, gn)
        for g in range(gn):
            k4[g] = mu_with(x[g] * math.exp(h * k3[g]), qb, lc[g, 1], lc[g, 2], lc[g, 3], P[g]) - D[g]
        for g in range(gn):
            x[g] = x[g] * math.exp(h / 6.0 * (k1[g] + 2.0 * k2[g] + 2.0 * k3[g] + k4[g]))


@nb.njit(**JIT)
def flow(X0, D, q_stage, h, P):
    """X [kg m^-3] at the end of one interval from X0 [kg m^-3] under D [h^-1] (one run of :func:`advance`)."""
    x = np.array([X0])
    lc = np.full((1, 4), np.nan)
    advance(x, np.array([D]), q_stage, h, P.reshape(1, NPACK), lc, np.empty((4, 1)), 1)
    return x[0]
