"""Compiled kernels of the batch engine (numba): the plant, the three controllers, the loop.

Everything here is the same arithmetic as the single-run path (``pbrlab.models.takache``,
``pbrlab.control``, ``pbrlab.simulate``), written for one run at a time in scalar form and
compiled; :func:`run_batch` loops over runs in parallel (``numba.prange``), each run
walking its own time loop, so no Python runs inside the time loop. The tests hold the
two paths to each other (noise-free X to 1e-9 relative, the same noise streams).

Packed parameter columns are listed by the ``P_*``, ``M_*`` and ``C_*`` indices below;
:mod:`pbrlab.batch.engine` fills them from the frozen parameter dataclasses.

Units as everywhere in pbrlab: X, y in kg m^-3, q0 in µmol m^-2 s^-1, t and Ts in h,
D and mu in h^-1; Ea in m^2 kg^-1, kappa in m^2 kg^-1, alpha dimensionless.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# plant columns (PlantParams, with the products the closed form uses)
P_L, P_B, P_EAI, P_EAS, P_ESI, P_ESS, P_QMIN, P_QMAX, P_K, P_KR, P_C1, P_C2, P_CONV = range(13)
N_PLANT = 13
# controller-model columns (SimplifiedParams): mu0, mu_r, k = (1+alpha)Ea/(2 alpha), L, K_I, K_II
M_MU0, M_MUR, M_K, M_L, M_KI, M_KII = range(6)
N_MODEL = 6
# controller kinds and tuning columns
MODEL_BASED, MODEL_FREE, PI = 0, 1, 2
C_LAM, C_A, C_KP, C_TAUC = range(4)
N_TUNE = 4
# metric columns
(IAE, ISE, OFFSET, OFFSET_PCT, REACH, SETTLE, TV_D, AT_BOUND, HARVESTED, PRODUCTIVITY, BATCH_TIME,
 WASHOUT, X_MIN, X_FINAL) = range(14)
N_METRICS = 14

X_MAX, Q0_MAX = 1e4, 1e6  # the growth models' domain (pbrlab.models._state)
BAND = 0.02               # reach / settling band, fraction of y_ref (pbrlab.metrics.BAND)
WASHOUT_X = 0.01          # kg m^-3 (pbrlab.metrics default)

_jit = dict(cache=True, nogil=True, error_model="numpy")


@nb.njit(**_jit)
def _near(s, sR, dL, E):
    """I(c) on the thin-culture branch (dL <= 1) of pbrlab.models.takache._mean_inverse."""
    x = (1.0 - E) * sR / E
    lr = 1.0 if x == 0.0 else math.log1p(x) / x
    ex = 1.0 if dL == 0.0 else math.expm1(-dL) / (-dL)
    return lr * ex * (sR / s) / E


@nb.njit(**_jit)
def plant_mu(X, q0, Ea, kappa, alpha, P):
    """Specific growth rate mu(X, q0) of the plant [h^-1] from its optics at q0.

    The closed form of pbrlab.models.takache, I(c) = <1/(c + G)> for c = K and K_R; on
    the usual branch (dL > 1) one division serves both means.
    """
    dL = X * (kappa * P[P_L])
    E = math.exp(-dL)
    E2 = E * E
    ap, am = 1.0 + alpha, 1.0 - alpha
    f = (2.0 * q0) / (ap * ap - (am * am) * E2)
    a2 = 2.0 * f * ap
    a2E = a2 * E
    G_L = 2.0 * alpha * f * E
    s4ab = a2 * a2 * (am / ap) * E2
    K, KR = P[P_K], P[P_KR]
    sK = math.sqrt(K * K + s4ab)
    sR = math.sqrt(KR * KR + s4ab)
    RK = sK * (a2E + K + sK) / ((G_L + K) * (a2 + K + sK))
    RR = sR * (a2E + KR + sR) / ((G_L + KR) * (a2 + KR + sR))
    if dL > 1.0:
        inv = 1.0 / (dL * sK * sR)
        I_K = (math.log((1.0 - E) * RK + E) + dL) * sR * inv
        I_R = (math.log((1.0 - E) * RR + E) + dL) * sK * inv
    else:
        I_K = _near(sK, RK, dL, E)
        I_R = _near(sR, RR, dL, E)
    return (P[P_C1] * Ea * (1.0 - K * I_K) - P[P_C2] * I_R) * P[P_CONV]


@nb.njit(**_jit)
def optics(q0, P):
    """(Ea, kappa, alpha) at incident light q0 (pbrlab.models.light.two_flux_constants)."""
    lq = math.log(min(max(q0, P[P_QMIN]), P[P_QMAX]))
    Ea = P[P_EAI] + P[P_EAS] * lq
    Es = P[P_ESI] + P[P_ESS] * lq
    kappa = math.sqrt(Ea * (Ea + (2.0 * P[P_B]) * Es))
    return Ea, kappa, Ea / kappa


@nb.njit(**_jit)
def model_mu(y, q0, M):
    """Specific growth rate of the simplified model [h^-1] (pbrlab.models.SimplifiedModel)."""
    x = -M[M_K] * y * M[M_L]
    G = q0 * (1.0 if x == 0.0 else math.expm1(x) / x)
    return M[M_MU0] * G / (M[M_KI] + G + G * G / M[M_KII]) - M[M_MUR]


@nb.njit(**_jit)
def _clip(u, fallback, lo, hi):
    if not math.isfinite(u):
        u = fallback
    return min(max(u, lo), hi)


@nb.njit(fastmath={"reassoc", "contract"}, **_jit)
def _dot(w, v, start, m):
    """sum_j w[j] v[start + j], j < m (reassociated, so it vectorizes)."""
    acc = 0.0
    for j in range(m):
        acc += w[j] * v[start + j]
    return acc


GROUP = 8
"""Runs a thread advances side by side: their independent chains of exp/log/sqrt/division
overlap in the CPU pipeline, where one run alone waits on each result in turn."""


@nb.njit(**_jit)
def _group(i0, kind, plant, model, tune, nwin, quad, X0, noise, eps, t, q_samp, q_stage, y_ref, y_ref_dot, r_end,
           n_sub, D_min, D_max, k_tail, k_phase, Wy, Wu, record, X_out, Y_out, D_out, F_out, out):
    """Runs i0 .. i0 + GROUP - 1 (fewer at the end), their time loops in lockstep."""
    N = kind.size
    n = t.size - 1
    Ts = t[1] - t[0]
    h = Ts / n_sub
    n_max = Wu.shape[2]
    G = GROUP
    gn = min(G, N - i0)
    x = np.empty(G)
    xa = np.empty(G)
    D = np.empty(G)
    last = np.full(G, D_min)
    integral = np.full(G, D_min)
    F = np.full(G, math.nan)
    Ti = np.empty(G)
    yb = np.empty((G, 2 * n_max + 2))
    ub = np.empty((G, 2 * n_max))
    ny = np.zeros(G, np.int64)
    nu = np.zeros(G, np.int64)
    wy = np.zeros(G, np.int64)
    wu = np.zeros(G, np.int64)
    Ea = np.empty(G)
    kap = np.empty(G)
    alp = np.empty(G)
    k1 = np.empty(G)
    k2 = np.empty(G)
    k3 = np.empty(G)
    k4 = np.empty(G)
    acc = np.zeros((G, 8))  # iae, ise, harvested, tv, at_bound, off_sum, off_pct, D_prev
    x_min = np.empty(G)
    batch_t = np.full(G, t[n])
    active = np.zeros(G, np.bool_)
    reach = np.full(G, math.nan)
    last_out = np.full(G, -1, np.int64)
    for g in range(gn):
        x[g] = X0[i0 + g]
        x_min[g] = x[g]
        Ti[g] = 4.0 * (tune[i0 + g, C_TAUC] + 0.5 * Ts)
    q_prev = -1.0
    for k in range(n + 1):
        r = y_ref[k]
        rdot = y_ref_dot[k]
        for g in range(gn):
            i = i0 + g
            y = x[g] * (1.0 + noise[i] * eps[i, k])
            kd = kind[i]
            if kd == MODEL_BASED:
                q = q_samp[k]
                if math.isfinite(y) and math.isfinite(q):
                    q = max(q, 0.0)
                    if y <= 0.0:
                        last[g] = D_min
                    elif y <= X_MAX and q <= Q0_MAX:
                        u = model_mu(y, q, model[i]) + (tune[i, C_LAM] * (y - r) - rdot) / y
                        last[g] = _clip(u, last[g], D_min, D_max)
            elif kd == MODEL_FREE:
                # windows in doubled rings: value j sits at j and j + size, so the
                # oldest-first window is one contiguous slice
                nw = nwin[i]
                if ny[g] > 0:  # the input held since the last stored sample
                    ub[g, wu[g]] = last[g]
                    ub[g, wu[g] + nw] = last[g]
                    wu[g] = (wu[g] + 1) % nw
                    nu[g] = min(nu[g] + 1, nw)
                if not math.isfinite(y):
                    ny[g] = 0
                    nu[g] = 0
                else:
                    yb[g, wy[g]] = y
                    yb[g, wy[g] + nw + 1] = y
                    wy[g] = (wy[g] + 1) % (nw + 1)
                    ny[g] = min(ny[g] + 1, nw + 1)
                    m = nu[g]
                    if m < 2:
                        F[g] = math.nan
                    else:
                        qd = quad[i]
                        sy = (wy[g] - ny[g]) % (nw + 1)
                        su = (wu[g] - m) % nw
                        a = tune[i, C_A]
                        F[g] = -6.0 / (m * Ts) ** 3 * (_dot(Wy[qd, m], yb[g], sy, m + 1)
                                                       + a * _dot(Wu[qd, m], ub[g], su, m))
                        raw = -(F[g] - rdot + tune[i, C_KP] * (y - r)) / a
                        last[g] = _clip(raw, last[g], D_min, D_max)
            elif math.isfinite(y) and math.isfinite(r) and r > 0.0:  # PI, conditional integration
                e = y - r
                Kc = 1.0 / (r * (tune[i, C_TAUC] + 0.5 * Ts))
                trial = integral[g] + Kc * Ts / Ti[g] * e
                if math.isfinite(trial):  # else the gain overflowed (y_ref ~ 0): hold
                    raw = Kc * e + trial
                    if not ((raw > D_max and e > 0) or (raw < D_min and e < 0)):
                        integral[g] = min(max(trial, D_min), D_max)
                    last[g] = _clip(Kc * e + integral[g], last[g], D_min, D_max)
            d = last[g]
            D[g] = d
            if record:
                X_out[i, k] = x[g]
                Y_out[i, k] = y
                D_out[i, k] = d
                F_out[i, k] = F[g]
            # -- figures at the sample
            xg = x[g]
            if not active[g] and abs(d - D_min) > 1e-12:
                active[g] = True
                batch_t[g] = t[k]
            x_min[g] = min(x_min[g], xg)
            if k >= k_tail and k < n:
                acc[g, 5] += xg - r
                acc[g, 6] += (xg - r) / r
            if k >= k_phase:
                if abs(xg - r) <= BAND * abs(r):
                    if math.isnan(reach[g]):
                        reach[g] = t[k] - t[k_phase]
                else:
                    last_out[g] = k
            if k >= 1 and k < n:
                acc[g, 3] += abs(d - acc[g, 7])
            acc[g, 7] = d
            xa[g] = xg
        if k == n:
            break
        # -- the plant over [t_k, t_k+1): RK4 in ln X, D held
        for j in range(n_sub):
            qa, qm, qb = q_stage[k, 2 * j], q_stage[k, 2 * j + 1], q_stage[k, 2 * j + 2]
            if qa != q_prev:
                for g in range(gn):
                    Ea[g], kap[g], alp[g] = optics(qa, plant[i0 + g])
                q_prev = qa
            for g in range(gn):
                k1[g] = plant_mu(x[g], qa, Ea[g], kap[g], alp[g], plant[i0 + g]) - D[g]
            if qm != q_prev:
                for g in range(gn):
                    Ea[g], kap[g], alp[g] = optics(qm, plant[i0 + g])
                q_prev = qm
            for g in range(gn):
                k2[g] = plant_mu(x[g] * math.exp(0.5 * h * k1[g]), qm, Ea[g], kap[g], alp[g], plant[i0 + g]) - D[g]
            for g in range(gn):
                k3[g] = plant_mu(x[g] * math.exp(0.5 * h * k2[g]), qm, Ea[g], kap[g], alp[g], plant[i0 + g]) - D[g]
            if qb != q_prev:
                for g in range(gn):
                    Ea[g], kap[g], alp[g] = optics(qb, plant[i0 + g])
                q_prev = qb
            for g in range(gn):
                k4[g] = plant_mu(x[g] * math.exp(h * k3[g]), qb, Ea[g], kap[g], alp[g], plant[i0 + g]) - D[g]
            for g in range(gn):
                x[g] = x[g] * math.exp(h / 6.0 * (k1[g] + 2.0 * k2[g] + 2.0 * k3[g] + k4[g]))
        dt = t[k + 1] - t[k]
        for g in range(gn):
            ea, eb = xa[g] - r, x[g] - r_end[k]
            acc[g, 0] += 0.5 * (abs(ea) + abs(eb)) * dt
            acc[g, 1] += 0.5 * (ea * ea + eb * eb) * dt
            acc[g, 2] += D[g] * 0.5 * (xa[g] + x[g]) * dt
            if abs(D[g] - D_min) < 1e-12 or abs(D[g] - D_max) < 1e-12:
                acc[g, 4] += 1.0
    cnt = n - k_tail
    for g in range(gn):
        o = out[i0 + g]
        o[IAE], o[ISE], o[TV_D] = acc[g, 0], acc[g, 1], acc[g, 3]
        o[OFFSET] = acc[g, 5] / cnt if cnt > 0 else math.nan
        o[OFFSET_PCT] = 100.0 * acc[g, 6] / cnt if cnt > 0 else math.nan
        o[REACH] = reach[g]
        lo = last_out[g]
        o[SETTLE] = math.nan if lo == n else (0.0 if lo < 0 else t[lo + 1] - t[k_phase])
        o[AT_BOUND] = acc[g, 4] * Ts
        o[HARVESTED] = acc[g, 2]
        o[PRODUCTIVITY] = acc[g, 2] / (t[n] - t[0])
        o[BATCH_TIME] = batch_t[g]
        o[WASHOUT] = 1.0 if x_min[g] < WASHOUT_X else 0.0
        o[X_MIN] = x_min[g]
        o[X_FINAL] = x[g]


@nb.njit(parallel=True, **_jit)
def run_batch(kind, plant, model, tune, nwin, quad, X0, noise, eps, t, q_samp, q_stage, y_ref, y_ref_dot,
              r_end, n_sub, D_min, D_max, k_tail, k_phase, Wy, Wu, record, X_out, Y_out, D_out, F_out, out):
    """Simulate runs i = 0..N-1 (see pbrlab.batch.engine.simulate_batch); fills ``out`` (N, N_METRICS).

    ``eps`` (N, n+1): standard normal draws; ``q_stage`` (n, 2 n_sub + 1): light at the
    half-substep times of each interval; ``r_end`` (n,): reference the error at the end
    of interval k is measured against; ``k_tail``/``k_phase``: first sample of the offset
    window and of the last phase; ``Wy``/``Wu`` (2, n_max+1, n_max+1): estimator weights
    by quadrature and window length. Trajectories go to the ``*_out`` arrays if ``record``.
    Each thread takes GROUP runs at a time and walks their time loops in lockstep.
    """
    G = GROUP
    for grp in nb.prange((kind.size + G - 1) // G):
        _group(grp * G, kind, plant, model, tune, nwin, quad, X0, noise, eps, t, q_samp, q_stage, y_ref,
               y_ref_dot, r_end, n_sub, D_min, D_max, k_tail, k_phase, Wy, Wu, record, X_out, Y_out, D_out,
               F_out, out)


def estimator_tables(n_max: int, Ts: float, weights) -> tuple[np.ndarray, np.ndarray]:
    """Wy, Wu (2, n_max+1, n_max+1): weights c, d of the algebraic estimator for m = 2..n_max.

    ``weights(m, Ts, quadrature)`` is :func:`pbrlab.control.model_free.estimator_weights`;
    index 0 is Simpson, 1 the trapezoid rule.
    """
    Wy = np.zeros((2, n_max + 1, n_max + 1))
    Wu = np.zeros((2, n_max + 1, n_max))
    for qi, name in enumerate(("simpson", "trapezoid")):
        for m in range(2, n_max + 1):
            c, d = weights(m, Ts, name)
            Wy[qi, m, :m + 1] = c
            Wu[qi, m, :m] = d
    return Wy, Wu
