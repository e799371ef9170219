"""The growth models as compiled functions (numba): the one implementation of each formula.

Every path of pbrlab evaluates the kinetics here: the array methods of
:class:`~pbrlab.models.TakacheModel` and :class:`~pbrlab.models.SimplifiedModel` (through
:func:`pbrlab.models.fill.evaluate`), the RK4 flow of :mod:`pbrlab.models.flow`, the model-based law and the batch
engine. The rate of many runs (or many array entries) is evaluated in SIMD lanes by
:func:`rates`: a loop over lanes of plain arithmetic, with the exp and log of
:mod:`pbrlab.models.vmath` (at most 1 ulp, vectorizable), so that LLVM runs 4 or 8 lanes per
instruction. A lane gives the same bits whatever the number of lanes beside it, and the same
bits as the scalar :func:`mu`: the arithmetic is the same IEEE operations in the same order.

Packed parameters
-----------------
A growth model travels into compiled code as one float vector of length :data:`NPACK`
made by :func:`pack` (the only place that reads the parameter dataclasses); its first
entry is the model's kind, :data:`TAKACHE` or :data:`SIMPLIFIED`. The layout is derived from the
dataclass: entry 1 + i is the i-th field of :class:`~pbrlab.models.PlantParams` (or of
:class:`~pbrlab.models.SimplifiedParams`), in the order of :func:`dataclasses.fields`, then the
derived products of :data:`DERIVED` (the plant's ``C1`` = rho_m Phi K [mol kg^-1 s^-1 per
m^2 kg^-1 ...], ``C2`` = J_resp K_R and ``CONV`` = M_x / nu_O2X * 3600, which turns
<J_O2> [mol kg^-1 s^-1] into mu [h^-1]; the simplified model's ``k`` = (1 + alpha_hat) Ea_hat /
(2 alpha_hat) [m^2 kg^-1]). :data:`PLANT_INDEX` and :data:`SIMPLIFIED_INDEX` map each name to its
entry; adding a parameter is adding its field (with its unit and check in the metadata).

Rows of constants
-----------------
The optics of the plant depend on q0 only; :func:`light_constants` returns them
(Ea [m^2 kg^-1], kappa [m^2 kg^-1], alpha [-]). What the rate needs of (q0, plant) is one column
of :data:`NLC` values (:func:`put_rows`; rows ``C_*``), computed once per light, so that the
per-X part (:func:`rates`) is an exp, two logs, two square roots and three divisions (besides the logs' own): the
depth average is written times den = (1+alpha)^2 - (1-alpha)^2 E^2, which cancels from every ratio.

The closed form of the depth average is derived in :mod:`pbrlab.models.takache`. The usual branch
(delta L > THIN) runs in lanes with the exp and log of :mod:`pbrlab.models.vmath`; the thin-culture branch
(delta L <= THIN) takes the same column of its light, then the C library's exp, log1p and expm1, one lane at a
time (:func:`rates` redoes the few such lanes; its formula divides by E and by 1 - E, so an ulp of E would
cost several of mu: with the C library's exp it stays as the branch was before the lanes, within 1e-13 of
:mod:`pbrlab.optimal.rate`). The simplified model is scalar, with the C library's expm1.
Units: X [kg m^-3], q0 [µmol m^-2 s^-1], mu [h^-1], <J_O2> [mol kg^-1 s^-1].
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import jit as nb
from .domain import Q0_MAX, X_MAX
from .params import SECONDS_PER_HOUR, PlantParams, SimplifiedParams
from .vmath import EXP_NORMAL, JIT, exp, exp_normal, is_normal, log, log_normal

TAKACHE, SIMPLIFIED = 0.0, 1.0
"""Kind codes in entry 0 of a packed model."""

DERIVED = {
    PlantParams: {"C1": lambda p: p.rho_m * p.Phi * p.K,
                  "C2": lambda p: p.J_resp * p.K_R,
                  "CONV": lambda p: p.M_x / p.nu_O2X * SECONDS_PER_HOUR},
    SimplifiedParams: {"k": lambda s: (1.0 + s.alpha_hat) * s.Ea_hat / (2.0 * s.alpha_hat)},
}
"""The derived products packed after the fields of each parameter class: name -> function of the dataclass."""


def _layout(cls: type) -> dict[str, int]:
    names = [f.name for f in dataclasses.fields(cls)] + list(DERIVED[cls])
    return {name: 1 + i for i, name in enumerate(names)}


PLANT_INDEX = _layout(PlantParams)
"""Entry of each field (and derived product) of :class:`PlantParams` in a packed plant."""
SIMPLIFIED_INDEX = _layout(SimplifiedParams)
"""Entry of each field (and derived product) of :class:`SimplifiedParams` in a packed simplified model."""
_KIND = {PlantParams: (TAKACHE, PLANT_INDEX), SimplifiedParams: (SIMPLIFIED, SIMPLIFIED_INDEX)}
NPACK = 1 + max(len(PLANT_INDEX), len(SIMPLIFIED_INDEX))
"""Length of a packed model."""

# the entries the kernels read (names of the layout above)
P_L, P_B, P_EAI, P_EAS, P_ESI, P_ESS, P_QMIN, P_QMAX, P_K, P_KR, P_C1, P_C2, P_CONV = (
    PLANT_INDEX[n] for n in ("L", "b", "Ea_intercept", "Ea_slope", "Es_intercept", "Es_slope", "q0_fit_min",
                             "q0_fit_max", "K", "K_R", "C1", "C2", "CONV"))
M_MU0, M_MUR, M_K, M_L, M_KI, M_KII = (SIMPLIFIED_INDEX[n] for n in ("mu0", "mu_r", "k", "L", "K_I", "K_II"))


def pack(params: PlantParams | SimplifiedParams) -> np.ndarray:
    """The packed vector (length :data:`NPACK`) of a model's parameters; the one reader of the dataclasses.

    Parameters
    ----------
    params : PlantParams or SimplifiedParams
        The parameters, each field in the unit of its metadata.
    """
    try:
        kind, index = _KIND[type(params)]
    except KeyError:
        raise TypeError(f"cannot pack {type(params).__name__}: PlantParams or SimplifiedParams expected") from None
    P = np.zeros(NPACK)
    P[0] = kind
    for f in dataclasses.fields(params):
        P[index[f.name]] = getattr(params, f.name)
    for name, fn in DERIVED[type(params)].items():
        P[index[name]] = fn(params)
    return P


# -- the rows of constants of (q0, model) -------------------------------------------------------------------------
C_Q, C_KIND, C_KL, C_AP2, C_AM2, C_A2, C_GL, C_S4, C_K, C_KR, C_A, C_B, C_S = range(13)
"""Rows of a column of constants: the light q0 they belong to, the kind, then for the plant kappa L [m^2 kg^-1 m],
(1 + alpha)^2, (1 - alpha)^2, 4 q0 (1 + alpha), 4 alpha q0, 16 q0^2 (1 + alpha) (1 - alpha) [µmol m^-2 s^-1 and
its square], K, K_R [µmol m^-2 s^-1], rho_m Phi K Ea, J_resp K_R [mol kg^-1 s^-1] and the scale s (CONV for mu
[h^-1], 1 for <J_O2>): the depth average's a, G_L and 4 a b' of pbrlab.models.takache, each times den (or den^2)."""
NLC = 13
"""Rows of a column of constants."""
MU, RATE, JO2, GBAR = range(4)
"""What :func:`pbrlab.models.fill.evaluate` computes: mu [h^-1], r_X = mu X [kg m^-3 h^-1], <J_O2> [mol kg^-1 s^-1],
G_bar [µmol m^-2 s^-1]."""
W = 64
"""Lanes: the array entries that :func:`pbrlab.models.fill.evaluate` takes side by side (the runs of a group:
pbrlab.loop.GROUP)."""
THIN = 0.1
"""delta L = X kappa L [-] at and below which the plant's rate takes the thin-culture form of
:mod:`pbrlab.models.takache` (log1p, expm1); above it the usual form, which holds within 3.5e-16 of the scale of
the rate's terms from delta L 0.1 up (the thin form: 2.5e-16), against the closed form in 60 digits (mpmath, itself
checked against a quadrature); below, its dL + log(...) cancels (4.9e-16 at 0.05-0.1, 2e-15 at 0.01-0.05)."""


@nb.njit(inline="always", **JIT)
def _clip(q0, qmin, qmax):
    """q0 clipped to the fits' range [qmin, qmax] [µmol m^-2 s^-1]."""
    return min(max(q0, qmin), qmax)


@nb.njit(inline="always", **JIT)
def _fit(q0, qmin, qmax, eai, eas, esi, ess):
    """(Ea, Es) of the Table 1 fits at q0 clipped to [qmin, qmax]."""
    lq = log(_clip(q0, qmin, qmax))
    return eai + eas * lq, esi + ess * lq


@nb.njit(inline="always", **JIT)
def _light_lq(lq, eai, eas, esi, ess, b):
    """(Ea, kappa, alpha) from lq = log of the clipped light: kappa = sqrt(Ea (Ea + 2 b Es)), alpha = Ea / kappa."""
    Ea, Es = eai + eas * lq, esi + ess * lq
    kappa = math.sqrt(Ea * (Ea + (2.0 * b) * Es))
    return Ea, kappa, Ea / kappa


@nb.njit(inline="always", **JIT)
def _light(q0, qmin, qmax, eai, eas, esi, ess, b):
    """(Ea, kappa, alpha) at q0 (the fits of :func:`_fit`)."""
    return _light_lq(log(_clip(q0, qmin, qmax)), eai, eas, esi, ess, b)


@nb.njit(inline="always", **JIT)
def _light_of(q0, P):
    return _light(q0, P[P_QMIN], P[P_QMAX], P[P_EAI], P[P_EAS], P[P_ESI], P[P_ESS], P[P_B])


@nb.njit(**JIT)
def optics(q0, P):
    """(Ea, Es) [m^2 kg^-1] of the Table 1 fits at q0, held outside [q0_fit_min, q0_fit_max]."""
    return _fit(q0, P[P_QMIN], P[P_QMAX], P[P_EAI], P[P_EAS], P[P_ESI], P[P_ESS])


@nb.njit(inline="always", **JIT)
def light_constants(q0, P):
    """(Ea, kappa, alpha) at q0 for the plant (kappa = sqrt(Ea (Ea + 2 b Es)), alpha = Ea / kappa)."""
    if P[0] != TAKACHE:
        return 0.0, 0.0, 0.0
    return _light_of(q0, P)


@nb.njit(inline="always", **JIT)
def _plant_row(q0, Ea, kappa, alpha, L, K, KR, C1, C2, scale):
    """The plant's constants C_KL .. C_S of one light."""
    ap, am = 1.0 + alpha, 1.0 - alpha
    a = 4.0 * q0 * ap
    return kappa * L, ap * ap, am * am, a, 4.0 * alpha * q0, (a * a) * (am / ap), K, KR, C1 * Ea, C2, scale


@nb.njit(inline="always", **JIT)
def _row_of(q0, Ea, kappa, alpha, P, jo2):
    return _plant_row(q0, Ea, kappa, alpha, P[P_L], P[P_K], P[P_KR], P[P_C1], P[P_C2], 1.0 if jo2 else P[P_CONV])


@nb.njit(inline="always", **JIT)
def _put(C, g, q0, kind, row, model=True):
    """Column g of C: the light q0, the kind and the plant's constants ``row`` (:func:`_plant_row`); with ``model``
    False, only the rows that depend on the light (C_Q, C_KL .. C_S4, C_A)."""
    C[C_Q, g] = q0
    C[C_KL, g], C[C_AP2, g], C[C_AM2, g], C[C_A2, g], C[C_GL, g] = row[0], row[1], row[2], row[3], row[4]
    C[C_S4, g], C[C_A, g] = row[5], row[8]
    if model:
        C[C_KIND, g], C[C_K, g], C[C_KR, g], C[C_B, g], C[C_S, g] = kind, row[6], row[7], row[9], row[10]


@nb.njit(**JIT)
def put_rows(C, q, P, n, jo2):
    """Columns 0..n-1 of C (NLC, m): run g's packed model P[g] at its light q[g] (µmol m^-2 s^-1), in lanes.

    The columns give mu [h^-1], or <J_O2> [mol kg^-1 s^-1] when ``jo2``. A column of the simplified model
    holds its light and kind only (its rate is scalar: :func:`rates`).
    """
    for g in range(n):
        Ea, kappa, alpha = _light_of(q[g], P[g])
        _put(C, g, q[g], P[g, 0], _row_of(q[g], Ea, kappa, alpha, P[g], jo2))


@nb.njit(**JIT)
def put_rows_of(C, q, P, n, jo2, light_only=False):
    """:func:`put_rows` for one packed model P (1-D) shared by all n columns: the same bits, in SIMD lanes.

    With ``light_only``, the rows of the model alone (C_KIND, C_K, C_KR, C_B, C_S) are taken as already made
    in these columns by an earlier call with the same P and ``jo2``, and only the rows of the light are written.

    The parameters are read once, outside the loop over the lights, so that the loop is plain
    arithmetic on q[g] (a log, a square root, two divisions) that LLVM vectorizes. The log is
    :func:`~pbrlab.models.vmath.log_normal`; a column whose clipped light is not a positive normal number
    (nan, or a subnormal q0_fit_min) is made again with the full log.
    """
    qmin, qmax, eai, eas, esi, ess, b = P[P_QMIN], P[P_QMAX], P[P_EAI], P[P_EAS], P[P_ESI], P[P_ESS], P[P_B]
    L, K, KR, C1, C2, kind = P[P_L], P[P_K], P[P_KR], P[P_C1], P[P_C2], P[0]
    scale = 1.0 if jo2 else P[P_CONV]
    odd = 0
    for g in range(n):  # in lanes, with log_normal
        qc = _clip(q[g], qmin, qmax)
        odd += 0 if is_normal(qc) else 1
        Ea, kappa, alpha = _light_lq(log_normal(qc), eai, eas, esi, ess, b)
        _put(C, g, q[g], kind, _plant_row(q[g], Ea, kappa, alpha, L, K, KR, C1, C2, scale), not light_only)
    if odd:  # the columns of an odd light again, with log
        for g in range(n):
            qc = _clip(q[g], qmin, qmax)
            if not is_normal(qc):
                Ea, kappa, alpha = _light_lq(log(qc), eai, eas, esi, ess, b)
                _put(C, g, q[g], kind, _plant_row(q[g], Ea, kappa, alpha, L, K, KR, C1, C2, scale), not light_only)


# -- the rate of one X, given its column ----------------------------------------------------------------------------
@nb.njit(inline="always", **JIT)
def _depth(E, AP2, AM2, A2, GL, S4, K, KR):
    """den, den sK, den sR, RK, RR of the depth average from E = exp(-delta L) (see pbrlab.models.takache).

    With den = (1+alpha)^2 - (1-alpha)^2 E^2, the columns hold 2 a, G_L / E and 4 a b' / E^2 times den (or den^2),
    so den cancels from RK and RR and no division by den is made. (One reciprocal of the product of both
    denominators would save a division, but that product, about (K K_R)^2 den^4, overflows for K near 1e147.)
    """
    E2 = E * E
    den = AP2 - AM2 * E2
    Kd, KRd, s4 = K * den, KR * den, S4 * E2
    sK = math.sqrt(Kd * Kd + s4)
    sR = math.sqrt(KRd * KRd + s4)
    aE, G_L = A2 * E, GL * E
    RK = sK * (aE + Kd + sK) / ((G_L + Kd) * (A2 + Kd + sK))
    RR = sR * (aE + KRd + sR) / ((G_L + KRd) * (A2 + KRd + sR))
    return den, sK, sR, RK, RR


@nb.njit(inline="always", **JIT)
def _parts(X, KL, AP2, AM2, A2, GL, S4, K, KR, libm):
    """The shared quantities of the depth average (see pbrlab.models.takache); ``libm``: the C library's exp."""
    dL = X * KL
    E = math.exp(-dL) if libm else exp(-dL)
    den, sK, sR, RK, RR = _depth(E, AP2, AM2, A2, GL, S4, K, KR)
    return dL, E, den, sK, sR, RK, RR


@nb.njit(inline="always", **JIT)
def _combine(lK, lR, dL, den, sK, sR, K, A, B, S):
    """<J_O2> s on the usual branch from lK = log((1 - E) RK + E), lR = log((1 - E) RR + E) and den sK, den sR."""
    r = den / (dL * sK * sR)
    I_K = (lK + dL) * sR * r
    I_R = (lR + dL) * sK * r
    return (A * (1.0 - K * I_K) - B * I_R) * S


@nb.njit(inline="always", **JIT)
def _thick(X, KL, AP2, AM2, A2, GL, S4, K, KR, A, B, S):
    """<J_O2> s on the usual branch dL > THIN (any X: E may underflow to 0), vectorizable."""
    dL, E, den, sK, sR, RK, RR = _parts(X, KL, AP2, AM2, A2, GL, S4, K, KR, False)
    return _combine(log((1.0 - E) * RK + E), log((1.0 - E) * RR + E), dL, den, sK, sR, K, A, B, S)


@nb.njit(inline="always", **JIT)
def _thin(s, R, ex, E):
    """I(c) on the thin-culture branch dL <= THIN, free of 0/0, given ex = expm1(-dL) / (-dL) (see models.takache)."""
    x = (1.0 - E) * R / E
    lr = 1.0 if x == 0.0 else math.log1p(x) / x
    return lr * ex * (R / s) / E


@nb.njit(**JIT)
def _thin_rate(X, KL, AP2, AM2, A2, GL, S4, K, KR, A, B, S):
    """<J_O2> s of the plant on the thin-culture branch dL <= THIN from the column of its light (:func:`_plant_row`).

    Called by a lane of :func:`rates` and by the scalar :func:`mu` with the same column (same bits), with the C
    library's exp, log1p and expm1.
    """
    dL, E, den, sK, sR, RK, RR = _parts(X, KL, AP2, AM2, A2, GL, S4, K, KR, True)
    ex = 1.0 if dL == 0.0 else math.expm1(-dL) / (-dL)  # shared by I(K) and I(K_R)
    return (A * (1.0 - K * _thin(sK / den, RK, ex, E)) - B * _thin(sR / den, RR, ex, E)) * S


@nb.njit(inline="always", **JIT)
def _haldane(X, q0, P):
    """mu [h^-1] of the simplified model (eqs. 12-13), scalar."""
    G = mean_light(X, q0, P)
    return P[M_MU0] * G / (P[M_KI] + G + G * G / P[M_KII]) - P[M_MUR]


@nb.njit(inline="always", **JIT)
def mean_light(X, q0, P):
    """Beer-Lambert mean light G_bar = q0 (1 - exp(-k X L)) / (k X L) [µmol m^-2 s^-1] (eq. 13)."""
    x = -P[M_K] * X * P[M_L]
    return q0 * (1.0 if x == 0.0 else math.expm1(x) / x)


NSTAGE = 6
"""Rows of the scratch of :func:`rates` (one column per lane)."""


@nb.njit(**JIT)
def rates(X, C, n, out, P, jo2, S):
    """out[g] = mu (or <J_O2> when ``jo2``, as the columns were made) at X[g] from column g of C and P[g], g < n.

    Every lane takes the usual branch first (branch-free arithmetic that LLVM vectorizes). The usual branch is
    :func:`_thick` cut into four loops over the lanes (the exp; the square roots and divisions; the two logs; the
    combination), their intermediates in the scratch S (NSTAGE, >= n), with the exp and log of
    :func:`~pbrlab.models.vmath.exp_normal` and :func:`~pbrlab.models.vmath.log_normal`: where their arguments are
    ordinary ones these are the bits of ``exp`` and ``log``, so the same operations in the same order give the bits
    of :func:`_thick`, but each loop's chain is short, so the CPU overlaps many lanes instead of waiting on one long
    chain of dependent operations. The lanes are counted as they go; when none is special this is all. Otherwise a
    scalar pass redoes, lane by lane, a thin culture (X kappa L <= THIN) with :func:`_thin_rate`, the simplified
    model with :func:`_haldane`, and (when some lane's exp or log argument was not an ordinary one: delta L > 708,
    a nan) the usual branch with :func:`_thick`, so each lane's result depends on its own column, model and X only.
    """
    special = 0  # lanes of a thin culture or of the simplified model, counted in lanes
    odd = 0  # lanes where exp_normal or log_normal does not hold
    for g in range(n):
        dL = X[g] * C[C_KL, g]
        S[0, g] = exp_normal(-dL)
        plant = C[C_KIND, g] == TAKACHE
        special += 0 if (dL > THIN) & plant else 1
        odd += 0 if (dL <= EXP_NORMAL) | (not plant) else 1  # a simplified lane's column is no plant's: no redo
    for g in range(n):
        E = S[0, g]
        den, sK, sR, RK, RR = _depth(E, C[C_AP2, g], C[C_AM2, g], C[C_A2, g], C[C_GL, g], C[C_S4, g], C[C_K, g],
                                     C[C_KR, g])
        S[1, g] = (1.0 - E) * RK + E
        S[2, g] = (1.0 - E) * RR + E
        S[3, g] = sK
        S[4, g] = sR
        S[5, g] = den
    for g in range(n):
        yK, yR = S[1, g], S[2, g]
        odd += 0 if (is_normal(yK) & is_normal(yR)) | (C[C_KIND, g] != TAKACHE) else 1
        S[1, g] = log_normal(yK)
        S[2, g] = log_normal(yR)
    for g in range(n):
        out[g] = _combine(S[1, g], S[2, g], X[g] * C[C_KL, g], S[5, g], S[3, g], S[4, g], C[C_K, g], C[C_A, g],
                          C[C_B, g], C[C_S, g])
    if special == 0 and odd == 0:
        return
    for g in range(n):
        if C[C_KIND, g] != TAKACHE:
            out[g] = _haldane(X[g], C[C_Q, g], P[g])
        elif not X[g] * C[C_KL, g] > THIN:
            out[g] = _thin_rate(X[g], C[C_KL, g], C[C_AP2, g], C[C_AM2, g], C[C_A2, g], C[C_GL, g], C[C_S4, g],
                                C[C_K, g], C[C_KR, g], C[C_A, g], C[C_B, g], C[C_S, g])
        elif odd:  # the usual branch with exp and log for every argument (a dense culture: E may underflow)
            out[g] = _thick(X[g], C[C_KL, g], C[C_AP2, g], C[C_AM2, g], C[C_A2, g], C[C_GL, g], C[C_S4, g],
                            C[C_K, g], C[C_KR, g], C[C_A, g], C[C_B, g], C[C_S, g])


# -- scalar front ends (one light, one X) --------------------------------------------------------------------------
@nb.njit(inline="always", **JIT)
def _jo2(X, q0, Ea, kappa, alpha, P, jo2):
    KL, AP2, AM2, A2, GL, S4, K, KR, A, B, S = _row_of(q0, Ea, kappa, alpha, P, jo2)
    if X * KL > THIN:
        return _thick(X, KL, AP2, AM2, A2, GL, S4, K, KR, A, B, S)
    return _thin_rate(X, KL, AP2, AM2, A2, GL, S4, K, KR, A, B, S)


@nb.njit(**JIT)
def mean_oxygen_rate(X, q0, Ea, kappa, alpha, P):
    """Exact depth average <J_O2> [mol kg^-1 s^-1] of the plant at X, q0 with its light constants."""
    return _jo2(X, q0, Ea, kappa, alpha, P, True)


@nb.njit(inline="always", **JIT)
def mu_with(X, q0, Ea, kappa, alpha, P):
    """Specific growth rate mu [h^-1] of the packed model P, given its light constants at q0."""
    if P[0] == TAKACHE:
        return _jo2(X, q0, Ea, kappa, alpha, P, False)
    return _haldane(X, q0, P)


@nb.njit(inline="always", **JIT)
def mu(X, q0, P):
    """Specific growth rate mu(X, q0) [h^-1] of the packed model P (X, q0 >= 0, not checked)."""
    Ea, kappa, alpha = light_constants(q0, P)
    return mu_with(X, q0, Ea, kappa, alpha, P)


@nb.njit(inline="always", **JIT)
def in_domain(X, q0):
    """Whether 0 <= X <= X_MAX [kg m^-3] and 0 <= q0 <= Q0_MAX [µmol m^-2 s^-1] (nan is outside; no branch)."""
    return (X >= 0.0) & (X <= X_MAX) & (q0 >= 0.0) & (q0 <= Q0_MAX)


@nb.njit(inline="always", **JIT)
def mu_checked(X, q0, P):
    """mu [h^-1] inside the domain (:func:`in_domain`); nan outside."""
    if in_domain(X, q0):
        return mu(X, q0, P)
    return math.nan


# -- ufuncs (numpy broadcasting over X and q0, the parameters as the core dimension) -------------------------------
@nb.guvectorize(["void(float64, float64, float64[:], float64[:])"], "(),(),(n)->()", cache=True)
def mu_ufunc(X, q0, P, out):
    """mu [h^-1] elementwise (ufunc)."""
    out[0] = mu(X, q0, P)


@nb.guvectorize(["void(float64, float64[:], float64[:], float64[:])"], "(),(n)->(),()", cache=True)
def optics_ufunc(q0, P, Ea, Es):
    """(Ea, Es) [m^2 kg^-1] elementwise (ufunc)."""
    Ea[0], Es[0] = optics(q0, P)


@nb.guvectorize(["void(float64, float64[:], float64[:], float64[:], float64[:])"], "(),(n)->(),(),()", cache=True)
def light_constants_ufunc(q0, P, Ea, kappa, alpha):
    """(Ea [m^2 kg^-1], kappa [m^2 kg^-1], alpha [-]) of the plant elementwise (ufunc)."""
    Ea[0], kappa[0], alpha[0] = light_constants(q0, P)
