"""The specific growth rate mu(X, q0) as a CasADi expression: the second standing of the closed form.

Exact derivatives for IPOPT need the rate as a CasADi graph. This module transcribes, term by
term and in the same order of operations, the compiled scalar functions of
:mod:`pbrlab.models.kernels` (``optics``, ``light_constants``, ``mean_oxygen_rate`` with its
thin-culture branch ``_thin``, ``mean_light`` and ``mu_with``) on a packed model
(:func:`pbrlab.models.kernels.pack`). A test holds the two to 1e-13 relative over the whole model
domain (0 <= X <= X_MAX, 0 <= q0 <= Q0_MAX), so that they cannot drift apart.

Branches are ``casadi.if_else``; each branch is evaluated on inputs made safe where it is not
selected (the "double where"), so that no nan or inf of the discarded branch reaches a
derivative. Units: X [kg m^-3], q0 [µmol m^-2 s^-1], mu [h^-1].
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..models import kernels as K


def optics(q0, P: Any):
    """(Ea, Es) [m^2 kg^-1] of the Table 1 fits at q0 [µmol m^-2 s^-1], held outside the fit range.

    Parameters
    ----------
    q0 : casadi.SX or casadi.MX or float
        Incident light [µmol m^-2 s^-1].
    P : ndarray or casadi.SX or casadi.MX
        Packed plant (:func:`pbrlab.models.kernels.pack`), dimensionless vector of parameters.
    """
    lq = ca.log(ca.fmin(ca.fmax(q0, P[K.P_QMIN]), P[K.P_QMAX]))
    return P[K.P_EAI] + P[K.P_EAS] * lq, P[K.P_ESI] + P[K.P_ESS] * lq


def light_constants(q0, P: Any):
    """(Ea [m^2 kg^-1], kappa [m^2 kg^-1], alpha [-]) of the plant at q0 [µmol m^-2 s^-1].

    Parameters
    ----------
    q0 : casadi.SX or casadi.MX or float
        Incident light [µmol m^-2 s^-1].
    P : ndarray
        Packed plant, dimensionless vector of parameters.
    """
    Ea, Es = optics(q0, P)
    kappa = ca.sqrt(Ea * (Ea + (2.0 * P[K.P_B]) * Es))
    return Ea, kappa, Ea / kappa


def _thin(s, sR, dL, E):
    """I(c) s on dL <= kernels.THIN (kernels._thin), with the 0/0 limits as branches."""
    x = (1.0 - E) * sR / E
    x_safe = ca.if_else(x == 0.0, 1.0, x)
    lr = ca.if_else(x == 0.0, 1.0, ca.log1p(x_safe) / x_safe)
    dL_safe = ca.if_else(dL == 0.0, 1.0, dL)
    ex = ca.if_else(dL == 0.0, 1.0, ca.expm1(-dL_safe) / (-dL_safe))
    return lr * ex * (sR / s) / E


def mean_oxygen_rate(X, q0, P: Any):
    """Exact depth average <J_O2> [mol kg^-1 s^-1] of the plant (kernels.mean_oxygen_rate).

    Parameters
    ----------
    X : casadi.SX or casadi.MX or float
        Biomass concentration [kg m^-3], >= 0.
    q0 : casadi.SX or casadi.MX or float
        Incident light [µmol m^-2 s^-1], >= 0.
    P : ndarray
        Packed plant, dimensionless vector of parameters.
    """
    Ea, kappa, alpha = light_constants(q0, P)
    dL = X * (kappa * P[K.P_L])
    usual = dL > K.THIN
    E = ca.exp(-dL)
    E2 = E * E
    ap, am = 1.0 + alpha, 1.0 - alpha
    a = 4.0 * q0 * ap  # the columns of kernels._plant_row: 2 a, G_L / E and 4 a b' / E^2, times den (or den^2)
    GL = 4.0 * alpha * q0
    S4 = (a * a) * (am / ap)
    den = ap * ap - (am * am) * E2
    Kc, KR = P[K.P_K], P[K.P_KR]
    Kd, KRd, s4 = Kc * den, KR * den, S4 * E2
    sK = ca.sqrt(Kd * Kd + s4)  # den sK, den sR
    sR = ca.sqrt(KRd * KRd + s4)
    aE, G_L = a * E, GL * E
    RK = sK * (aE + Kd + sK) / ((G_L + Kd) * (a + Kd + sK))
    RR = sR * (aE + KRd + sR) / ((G_L + KRd) * (a + KRd + sR))
    # usual branch (dL > THIN): evaluated at dL = 2 where not selected, so 1/dL stays finite
    dLu = ca.if_else(usual, dL, 2.0)
    Eu = ca.if_else(usual, E, np.exp(-2.0))
    ru = den / (dLu * sK * sR)
    IK_u = (ca.log((1.0 - Eu) * RK + Eu) + dLu) * sR * ru
    IR_u = (ca.log((1.0 - Eu) * RR + Eu) + dLu) * sK * ru
    # thin branch (dL <= THIN): evaluated at dL = THIN / 2 where not selected, so 1/E stays finite
    dLt = ca.if_else(usual, 0.5 * K.THIN, dL)
    Et = ca.if_else(usual, np.exp(-0.5 * K.THIN), E)
    IK_t = _thin(sK / den, RK, dLt, Et)
    IR_t = _thin(sR / den, RR, dLt, Et)
    I_K = ca.if_else(usual, IK_u, IK_t)
    I_R = ca.if_else(usual, IR_u, IR_t)
    return P[K.P_C1] * Ea * (1.0 - Kc * I_K) - P[K.P_C2] * I_R


def mean_light(X, q0, P: Any):
    """Beer-Lambert mean light G_bar [µmol m^-2 s^-1] of the simplified model (kernels.mean_light).

    Parameters
    ----------
    X : casadi.SX or casadi.MX or float
        Biomass concentration [kg m^-3], >= 0.
    q0 : casadi.SX or casadi.MX or float
        Incident light [µmol m^-2 s^-1], >= 0.
    P : ndarray
        Packed simplified model, dimensionless vector of parameters.
    """
    x = -P[K.M_K] * X * P[K.M_L]
    x_safe = ca.if_else(x == 0.0, -1.0, x)
    return q0 * ca.if_else(x == 0.0, 1.0, ca.expm1(x_safe) / x_safe)


def kind_of(P) -> tuple[float, np.ndarray | ca.SX | ca.MX]:
    """(kind code, P) of a packed model, numeric or symbolic; ValueError on a bad length or kind.

    Parameters
    ----------
    P : ndarray or casadi.SX or casadi.MX
        Packed model (:func:`pbrlab.models.kernels.pack`), dimensionless vector of length NPACK; a symbolic one
        (the parameters of a fit as CasADi expressions) must hold its kind in entry 0 as a constant.
    """
    if isinstance(P, ca.SX | ca.MX):
        if P.shape != (K.NPACK, 1):
            raise ValueError(f"P must be a packed model of length {K.NPACK}, got shape {P.shape}")
        if ca.symvar(P[0]):
            raise ValueError("P[0] (the kind code) of a symbolic packed model must be a constant")
        kind = float(ca.evalf(P[0]))
    else:
        P = np.asarray(P, dtype=float)
        if P.shape != (K.NPACK,):
            raise ValueError(f"P must be a packed model of length {K.NPACK}, got shape {P.shape}")
        kind = float(P[0])
    if kind not in (K.TAKACHE, K.SIMPLIFIED):
        raise ValueError(f"P[0] must be the kind code {K.TAKACHE:g} or {K.SIMPLIFIED:g}, got {kind!r}")
    return kind, P


def mu(X, q0, P: np.ndarray | ca.SX | ca.MX):
    """Specific growth rate mu [h^-1] of the packed model P at (X, q0), a CasADi expression.

    Parameters
    ----------
    X : casadi.SX or casadi.MX or float
        Biomass concentration [kg m^-3], >= 0.
    q0 : casadi.SX or casadi.MX or float
        Incident light [µmol m^-2 s^-1], >= 0.
    P : ndarray or casadi.SX or casadi.MX
        Packed model (:func:`pbrlab.models.kernels.pack`), dimensionless vector of parameters, or the same
        layout as CasADi expressions (a fit's parameters: :func:`kind_of`); its kind (entry 0) picks the
        formula in Python, not in the graph.

    Returns
    -------
    casadi.SX or casadi.MX
        mu [h^-1].
    """
    kind, P = kind_of(P)
    if kind == K.TAKACHE:
        return mean_oxygen_rate(X, q0, P) * P[K.P_CONV]
    G = mean_light(X, q0, P)
    return P[K.M_MU0] * G / (P[K.M_KI] + G + G * G / P[K.M_KII]) - P[K.M_MUR]


def mu_function(P: np.ndarray) -> ca.Function:
    """The CasADi Function ``mu(X, q0) -> mu`` [kg m^-3, µmol m^-2 s^-1 -> h^-1] of the packed model P (SX).

    Parameters
    ----------
    P : ndarray
        Packed model, dimensionless vector of parameters.
    """
    X, q = ca.SX.sym("X"), ca.SX.sym("q0")
    return ca.Function("mu", [X, q], [mu(X, q, P)], ["X", "q0"], ["mu"])
