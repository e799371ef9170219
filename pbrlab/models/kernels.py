"""The growth models as compiled scalar functions (numba): the one implementation of each formula.

Every path of pbrlab evaluates the kinetics here: the array methods of
:class:`~pbrlab.models.TakacheModel` and :class:`~pbrlab.models.SimplifiedModel` (through
:func:`evaluate`: the ufuncs at the end of this module, or parallel chunks for large inputs),
the RK4 flow of :mod:`pbrlab.models.flow`, the model-based law and the batch engine.

Packed parameters
-----------------
A growth model travels into compiled code as one float vector of length :data:`NPACK`
made by :func:`pack` (the only place that reads the parameter dataclasses); its first
entry is the model's kind, :data:`TAKACHE` or :data:`SIMPLIFIED`:

* Takache plant (Table 1): ``L, b, Ea_intercept, Ea_slope, Es_intercept, Es_slope,
  q0_fit_min, q0_fit_max, K, K_R``, then the products ``rho_m Phi K``, ``J_resp K_R`` and
  the conversion ``M_x / nu_O2X * 3600`` from <J_O2> [mol kg^-1 s^-1] to mu [h^-1];
* simplified model (Table 2): ``mu0, mu_r, k, L, K_I, K_II`` with
  k = (1 + alpha_hat) Ea_hat / (2 alpha_hat) [m^2 kg^-1].

Light constants
---------------
The optics of the plant depend on q0 only; :func:`light_constants` returns them
(Ea [m^2 kg^-1], kappa [m^2 kg^-1], alpha [-]) so that a caller that evaluates mu at many X
under one light computes them once. For the simplified model they are unused zeros.

The closed form of the depth average is derived in :mod:`pbrlab.models.takache`.
Units: X [kg m^-3], q0 [µmol m^-2 s^-1], mu [h^-1], <J_O2> [mol kg^-1 s^-1].
"""

from __future__ import annotations

import math

import numpy as np

from .. import jit as nb
from .domain import Q0_MAX, X_MAX
from .params import SECONDS_PER_HOUR, PlantParams, SimplifiedParams

TAKACHE, SIMPLIFIED = 0.0, 1.0
"""Kind codes in entry 0 of a packed model."""
NPACK = 14
"""Length of a packed model."""
# Takache entries
P_L, P_B, P_EAI, P_EAS, P_ESI, P_ESS, P_QMIN, P_QMAX, P_K, P_KR, P_C1, P_C2, P_CONV = range(1, 14)
# simplified-model entries
M_MU0, M_MUR, M_K, M_L, M_KI, M_KII = range(1, 7)

JIT = dict(cache=True, nogil=True, error_model="numpy")
"""Options of every compiled function of pbrlab (cached on disk; numpy semantics for 1/0)."""


def pack(params: PlantParams | SimplifiedParams) -> np.ndarray:
    """The packed vector (length :data:`NPACK`) of a model's parameters; the one reader of the dataclasses."""
    P = np.zeros(NPACK)
    if isinstance(params, PlantParams):
        p = params
        P[0] = TAKACHE
        P[1:11] = (p.L, p.b, p.Ea_intercept, p.Ea_slope, p.Es_intercept, p.Es_slope, p.q0_fit_min, p.q0_fit_max,
                   p.K, p.K_R)
        P[P_C1] = p.rho_m * p.Phi * p.K
        P[P_C2] = p.J_resp * p.K_R
        P[P_CONV] = p.M_x / p.nu_O2X * SECONDS_PER_HOUR
    elif isinstance(params, SimplifiedParams):
        s = params
        P[0] = SIMPLIFIED
        P[1:7] = (s.mu0, s.mu_r, (1.0 + s.alpha_hat) * s.Ea_hat / (2.0 * s.alpha_hat), s.L, s.K_I, s.K_II)
    else:
        raise TypeError(f"cannot pack {type(params).__name__}: PlantParams or SimplifiedParams expected")
    return P


@nb.njit(**JIT)
def optics(q0, P):
    """(Ea, Es) [m^2 kg^-1] of the Table 1 fits at q0, held outside [q0_fit_min, q0_fit_max]."""
    lq = math.log(min(max(q0, P[P_QMIN]), P[P_QMAX]))
    return P[P_EAI] + P[P_EAS] * lq, P[P_ESI] + P[P_ESS] * lq


@nb.njit(**JIT)
def light_constants(q0, P):
    """(Ea, kappa, alpha) at q0 for the plant (kappa = sqrt(Ea (Ea + 2 b Es)), alpha = Ea / kappa)."""
    if P[0] != TAKACHE:
        return 0.0, 0.0, 0.0
    Ea, Es = optics(q0, P)
    kappa = math.sqrt(Ea * (Ea + (2.0 * P[P_B]) * Es))
    return Ea, kappa, Ea / kappa


@nb.njit(**JIT)
def _thin(s, sR, dL, E):
    """I(c) s on the thin-culture branch dL <= 1, free of 0/0 (see pbrlab.models.takache)."""
    x = (1.0 - E) * sR / E
    lr = 1.0 if x == 0.0 else math.log1p(x) / x
    ex = 1.0 if dL == 0.0 else math.expm1(-dL) / (-dL)
    return lr * ex * (sR / s) / E


@nb.njit(**JIT)
def mean_oxygen_rate(X, q0, Ea, kappa, alpha, P):
    """Exact depth average <J_O2> [mol kg^-1 s^-1] of the plant at X, q0 with its light constants.

    I(c) = <1/(c + G)> for c = K and K_R; on the usual branch (dL > 1) one division serves both.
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
        I_K = _thin(sK, RK, dL, E)
        I_R = _thin(sR, RR, dL, E)
    return P[P_C1] * Ea * (1.0 - K * I_K) - P[P_C2] * I_R


@nb.njit(**JIT)
def mean_light(X, q0, P):
    """Beer-Lambert mean light G_bar = q0 (1 - exp(-k X L)) / (k X L) [µmol m^-2 s^-1] (eq. 13)."""
    x = -P[M_K] * X * P[M_L]
    return q0 * (1.0 if x == 0.0 else math.expm1(x) / x)


@nb.njit(**JIT)
def mu_with(X, q0, Ea, kappa, alpha, P):
    """Specific growth rate mu [h^-1] of the packed model P, given its light constants at q0."""
    if P[0] == TAKACHE:
        return mean_oxygen_rate(X, q0, Ea, kappa, alpha, P) * P[P_CONV]
    G = mean_light(X, q0, P)
    return P[M_MU0] * G / (P[M_KI] + G + G * G / P[M_KII]) - P[M_MUR]


@nb.njit(**JIT)
def mu(X, q0, P):
    """Specific growth rate mu(X, q0) [h^-1] of the packed model P (X, q0 >= 0, not checked)."""
    Ea, kappa, alpha = light_constants(q0, P)
    return mu_with(X, q0, Ea, kappa, alpha, P)


@nb.njit(**JIT)
def mu_checked(X, q0, P):
    """mu [h^-1] inside the domain 0 <= X <= X_MAX [kg m^-3], 0 <= q0 <= Q0_MAX [µmol m^-2 s^-1]; nan outside."""
    if 0.0 <= X <= X_MAX and 0.0 <= q0 <= Q0_MAX:
        return mu(X, q0, P)
    return math.nan


# -- array front ends --------------------------------------------------------------------------------------
# Small inputs go through the ufuncs below (numpy broadcasting over X and q0, the parameters as the core
# dimension); from PAR_MIN values on, :func:`evaluate` fills the flattened broadcast in parallel chunks.
# Both call the same scalar functions above, so they give the same bits.
MU, RATE, JO2, GBAR = range(4)
"""What :func:`evaluate` computes: mu [h^-1], r_X = mu X [kg m^-3 h^-1], <J_O2> [mol kg^-1 s^-1], G_bar."""
PAR_MIN = 8192
"""Values from which :func:`evaluate` runs on all numba threads (fewer: the serial ufuncs)."""
_PAR_CHUNK = 4096


@nb.njit(**JIT)
def _fill(what, X, q0, P, out, lo, hi):
    """out[lo:hi] = ``what`` at (X, q0)[lo:hi], flat arrays; the light constants are reused while q0 repeats."""
    q_last = math.nan
    Ea = kappa = alpha = 0.0
    for i in range(lo, hi):
        x, q = X[i], q0[i]
        if what == GBAR:
            out[i] = mean_light(x, q, P)
            continue
        if q != q_last:
            Ea, kappa, alpha = light_constants(q, P)
            q_last = q
        if what == JO2:
            out[i] = mean_oxygen_rate(x, q, Ea, kappa, alpha, P)
        elif what == RATE:
            out[i] = mu_with(x, q, Ea, kappa, alpha, P) * x
        else:
            out[i] = mu_with(x, q, Ea, kappa, alpha, P)


@nb.njit(parallel=True, **JIT)
def _fill_parallel(what, X, q0, P, out):
    n = X.size
    for c in nb.prange((n + _PAR_CHUNK - 1) // _PAR_CHUNK):
        _fill(what, X, q0, P, out, c * _PAR_CHUNK, min(n, (c + 1) * _PAR_CHUNK))


def evaluate(what: int, X: np.ndarray, q0: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``what`` (:data:`MU`, :data:`RATE`, :data:`JO2` or :data:`GBAR`) of the packed model P over broadcast(X, q0).

    Parameters
    ----------
    what : int
        Which quantity, a dimensionless code: :data:`MU`, :data:`RATE`, :data:`JO2` or :data:`GBAR`.
    X, q0 : ndarray of float
        Biomass [kg m^-3] and incident light [µmol m^-2 s^-1], inside the model domain (not checked).
    P : ndarray
        Packed model (:func:`pack`; each entry in the unit given there).

    Returns
    -------
    ndarray
        Shape ``broadcast(X, q0)``; as the ufuncs give it below :data:`PAR_MIN` values.
    """
    shape = np.broadcast_shapes(np.shape(X), np.shape(q0))
    n = math.prod(shape)
    if n < PAR_MIN:
        return _UFUNCS[what](X, q0, P)
    Xf = np.ascontiguousarray(np.broadcast_to(X, shape), dtype=np.float64).reshape(-1)
    qf = np.ascontiguousarray(np.broadcast_to(q0, shape), dtype=np.float64).reshape(-1)
    out = np.empty(n)
    _fill_parallel(what, Xf, qf, np.ascontiguousarray(P, dtype=np.float64), out)
    return out.reshape(shape)


@nb.guvectorize(["void(float64, float64, float64[:], float64[:])"], "(),(),(n)->()", cache=True)
def mu_ufunc(X, q0, P, out):
    """mu [h^-1] elementwise (ufunc)."""
    out[0] = mu(X, q0, P)


@nb.guvectorize(["void(float64, float64, float64[:], float64[:])"], "(),(),(n)->()", cache=True)
def rate_ufunc(X, q0, P, out):
    """r_X = mu X [kg m^-3 h^-1] elementwise (ufunc)."""
    out[0] = mu(X, q0, P) * X


@nb.guvectorize(["void(float64, float64, float64[:], float64[:])"], "(),(),(n)->()", cache=True)
def mean_oxygen_rate_ufunc(X, q0, P, out):
    """<J_O2> [mol kg^-1 s^-1] of the plant elementwise (ufunc)."""
    Ea, kappa, alpha = light_constants(q0, P)
    out[0] = mean_oxygen_rate(X, q0, Ea, kappa, alpha, P)


@nb.guvectorize(["void(float64, float64, float64[:], float64[:])"], "(),(),(n)->()", cache=True)
def mean_light_ufunc(X, q0, P, out):
    """G_bar [µmol m^-2 s^-1] of the simplified model elementwise (ufunc)."""
    out[0] = mean_light(X, q0, P)


@nb.guvectorize(["void(float64, float64[:], float64[:], float64[:])"], "(),(n)->(),()", cache=True)
def optics_ufunc(q0, P, Ea, Es):
    """(Ea, Es) [m^2 kg^-1] elementwise (ufunc)."""
    Ea[0], Es[0] = optics(q0, P)


@nb.guvectorize(["void(float64, float64[:], float64[:], float64[:], float64[:])"], "(),(n)->(),(),()", cache=True)
def light_constants_ufunc(q0, P, Ea, kappa, alpha):
    """(Ea [m^2 kg^-1], kappa [m^2 kg^-1], alpha [-]) of the plant elementwise (ufunc)."""
    Ea[0], kappa[0], alpha[0] = light_constants(q0, P)


_UFUNCS = {MU: mu_ufunc, RATE: rate_ufunc, JO2: mean_oxygen_rate_ufunc, GBAR: mean_light_ufunc}
