"""Compiled kernels of the batch engine (numba): the plant, the three controllers, the loop.

Everything here is the same arithmetic as the single-run path (``pbrlab.models.takache``,
``pbrlab.control``, ``pbrlab.simulate``), written for one run at a time in scalar form and
compiled; :func:`run_batch` loops over runs in parallel (``numba.prange``), each run
walking its own time loop, so no Python runs inside the time loop. The tests hold the
two paths to each other (noise-free X to 1e-9 relative, the same noise streams).

Packed parameter columns are listed by the ``P_*``, ``M_*`` and ``C_*`` indices below;
:mod:`pbrlab.batch.engine` fills them from the frozen parameter dataclasses.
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


@nb.njit(inline="always", **_jit)
def _mean_inverse(c, dL, E, s4ab, a2, a2E, G_L):
    """I(c) = <1/(c + G)>, the two branches of pbrlab.models.takache._mean_inverse."""
    s = math.sqrt(c * c + s4ab)
    m = c + s
    R = (a2E + m) / ((G_L + c) * (a2 + m))
    sR = s * R
    if dL > 1.0:
        return (math.log((1.0 - E) * sR + E) + dL) / (dL * s)
    x = (1.0 - E) * sR / E
    lr = 1.0 if x == 0.0 else math.log1p(x) / x
    ex = 1.0 if dL == 0.0 else math.expm1(-dL) / (-dL)
    return lr * ex * (sR / s) / E


@nb.njit(inline="always", **_jit)
def plant_mu(X, q0, Ea, kappa, alpha, P):
    """Specific growth rate mu(X, q0) of the plant [h^-1] from its optics at q0."""
    dL = X * (kappa * P[P_L])
    E = math.exp(-dL)
    E2 = E * E
    ap, am = 1.0 + alpha, 1.0 - alpha
    f = (2.0 * q0) / (ap * ap - (am * am) * E2)
    a2 = 2.0 * f * ap
    a2E = a2 * E
    G_L = 2.0 * alpha * f * E
    s4ab = a2 * a2 * (am / ap) * E2
    I_K = _mean_inverse(P[P_K], dL, E, s4ab, a2, a2E, G_L)
    I_R = _mean_inverse(P[P_KR], dL, E, s4ab, a2, a2E, G_L)
    return (P[P_C1] * Ea * (1.0 - P[P_K] * I_K) - P[P_C2] * I_R) * P[P_CONV]


@nb.njit(inline="always", **_jit)
def optics(q0, P):
    """(Ea, kappa, alpha) at incident light q0 (pbrlab.models.light.two_flux_constants)."""
    lq = math.log(min(max(q0, P[P_QMIN]), P[P_QMAX]))
    Ea = P[P_EAI] + P[P_EAS] * lq
    Es = P[P_ESI] + P[P_ESS] * lq
    kappa = math.sqrt(Ea * (Ea + (2.0 * P[P_B]) * Es))
    return Ea, kappa, Ea / kappa


@nb.njit(inline="always", **_jit)
def model_mu(y, q0, M):
    """Specific growth rate of the simplified model [h^-1] (pbrlab.models.SimplifiedModel)."""
    x = -M[M_K] * y * M[M_L]
    G = q0 * (1.0 if x == 0.0 else math.expm1(x) / x)
    return M[M_MU0] * G / (M[M_KI] + G + G * G / M[M_KII]) - M[M_MUR]


@nb.njit(inline="always", **_jit)
def _clip(u, fallback, lo, hi):
    if not math.isfinite(u):
        u = fallback
    return min(max(u, lo), hi)


@nb.njit(parallel=True, **_jit)
def run_batch(kind, plant, model, tune, nwin, quad, X0, noise, eps, t, q_samp, q_stage, y_ref, y_ref_dot,
              r_end, n_sub, D_min, D_max, k_tail, k_phase, Wy, Wu, record, X_out, Y_out, D_out, F_out, out):
    """Simulate runs i = 0..N-1 (see pbrlab.batch.engine.simulate_batch); fills ``out`` (N, N_METRICS).

    ``eps`` (N, n+1): standard normal draws; ``q_stage`` (n, 2 n_sub + 1): light at the
    half-substep times of each interval; ``r_end`` (n,): reference the error at the end
    of interval k is measured against; ``k_tail``/``k_phase``: first sample of the offset
    window and of the last phase; ``Wy``/``Wu`` (2, n_max+1, n_max+1): estimator weights
    by quadrature and window length. Trajectories go to the ``*_out`` arrays if ``record``.
    """
    N = kind.size
    n = t.size - 1
    Ts = t[1] - t[0]
    h = Ts / n_sub
    n_max = Wu.shape[2]
    for i in nb.prange(N):
        P = plant[i]
        M = model[i]
        kd = kind[i]
        lam, a, Kp, tau_c = tune[i, C_LAM], tune[i, C_A], tune[i, C_KP], tune[i, C_TAUC]
        nw, qd, s = nwin[i], quad[i], noise[i]
        Ti = 4.0 * (tau_c + 0.5 * Ts)
        yb = np.empty(n_max + 1)
        ub = np.empty(n_max)
        ny = 0
        nu = 0
        last = D_min
        integral = D_min
        F = math.nan
        x = X0[i]
        q_prev = -1.0
        Ea = kappa = alpha = 0.0
        iae = ise = harvested = tv = 0.0
        at_bound = 0
        x_min = x
        batch_t = t[n]
        active = False
        off_sum = off_pct = 0.0
        reach = math.nan
        last_out = -1
        D_prev = 0.0
        for k in range(n + 1):
            y = x * (1.0 + s * eps[i, k])
            r = y_ref[k]
            rdot = y_ref_dot[k]
            if kd == MODEL_BASED:
                q = q_samp[k]
                if math.isfinite(y) and math.isfinite(q):
                    q = max(q, 0.0)
                    if y <= 0.0:
                        last = D_min
                    elif y <= X_MAX and q <= Q0_MAX:
                        u = model_mu(y, q, M) + (lam * (y - r) - rdot) / y
                        last = _clip(u, last, D_min, D_max)
            elif kd == MODEL_FREE:
                if ny > 0:  # the input held since the last stored sample
                    if nu == nw:
                        for j in range(nu - 1):
                            ub[j] = ub[j + 1]
                        nu -= 1
                    ub[nu] = last
                    nu += 1
                if not math.isfinite(y):
                    ny = nu = 0
                else:
                    if ny == nw + 1:
                        for j in range(ny - 1):
                            yb[j] = yb[j + 1]
                        ny -= 1
                    yb[ny] = y
                    ny += 1
                    m = nu
                    if m < 2:
                        F = math.nan
                    else:
                        cy = 0.0
                        for j in range(m + 1):
                            cy += Wy[qd, m, j] * yb[j]
                        du = 0.0
                        for j in range(m):
                            du += Wu[qd, m, j] * ub[j]
                        F = -6.0 / (m * Ts) ** 3 * (cy + a * du)
                        raw = -(F - rdot + Kp * (y - r)) / a
                        last = _clip(raw, last, D_min, D_max)
            else:  # PI with conditional integration
                if math.isfinite(y) and math.isfinite(r) and r > 0.0:
                    e = y - r
                    Kc = 1.0 / (r * (tau_c + 0.5 * Ts))
                    trial = integral + Kc * Ts / Ti * e
                    raw = Kc * e + trial
                    if not ((raw > D_max and e > 0) or (raw < D_min and e < 0)):
                        integral = min(max(trial, D_min), D_max)
                    last = _clip(Kc * e + integral, last, D_min, D_max)
            D = last
            if record:
                X_out[i, k] = x
                Y_out[i, k] = y
                D_out[i, k] = D
                F_out[i, k] = F
            # -- metrics at the sample
            if not active and abs(D - D_min) > 1e-12:
                active = True
                batch_t = t[k]
            x_min = min(x_min, x)
            if k >= k_tail and k < n:
                off_sum += x - r
                off_pct += (x - r) / r
            if k >= k_phase:
                if abs(x - r) <= BAND * abs(r):
                    if math.isnan(reach):
                        reach = t[k] - t[k_phase]
                else:
                    last_out = k
            if k == n:
                break
            if k >= 1:
                tv += abs(D - D_prev)
            D_prev = D
            # -- the plant over [t_k, t_k+1): RK4 in ln X, D held
            xa = x
            for j in range(n_sub):
                qa, qm, qb = q_stage[k, 2 * j], q_stage[k, 2 * j + 1], q_stage[k, 2 * j + 2]
                if qa != q_prev:
                    Ea, kappa, alpha = optics(qa, P)
                    q_prev = qa
                k1 = plant_mu(x, qa, Ea, kappa, alpha, P) - D
                if qm != q_prev:
                    Ea, kappa, alpha = optics(qm, P)
                    q_prev = qm
                k2 = plant_mu(x * math.exp(0.5 * h * k1), qm, Ea, kappa, alpha, P) - D
                k3 = plant_mu(x * math.exp(0.5 * h * k2), qm, Ea, kappa, alpha, P) - D
                if qb != q_prev:
                    Ea, kappa, alpha = optics(qb, P)
                    q_prev = qb
                k4 = plant_mu(x * math.exp(h * k3), qb, Ea, kappa, alpha, P) - D
                x = x * math.exp(h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
            dt = t[k + 1] - t[k]
            ea, eb = xa - r, x - r_end[k]
            iae += 0.5 * (abs(ea) + abs(eb)) * dt
            ise += 0.5 * (ea * ea + eb * eb) * dt
            harvested += D * 0.5 * (xa + x) * dt
            if abs(D - D_min) < 1e-12 or abs(D - D_max) < 1e-12:
                at_bound += 1
        o = out[i]
        cnt = n - k_tail
        o[IAE], o[ISE], o[TV_D] = iae, ise, tv
        o[OFFSET] = off_sum / cnt if cnt > 0 else math.nan
        o[OFFSET_PCT] = 100.0 * off_pct / cnt if cnt > 0 else math.nan
        o[REACH] = reach
        inside_end = last_out != n
        o[SETTLE] = math.nan if not inside_end else (0.0 if last_out < 0 else t[last_out + 1] - t[k_phase])
        o[AT_BOUND] = at_bound * Ts
        o[HARVESTED] = harvested
        o[PRODUCTIVITY] = harvested / (t[n] - t[0])
        o[BATCH_TIME] = batch_t
        o[WASHOUT] = 1.0 if x_min < WASHOUT_X else 0.0
        o[X_MIN] = x_min
        o[X_FINAL] = x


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
