"""pbrlab's models and loops in python-control: ``nlsys``, linearization, sampled-data loops and margins.

* :func:`nonlinear_system`: the plant (:class:`~pbrlab.TakacheModel`) or the simplified model as a
  ``control.nlsys``: state X [kg m^-3], inputs D [h^-1] and q0 [µmol m^-2 s^-1], output X, with
  dX/dt = mu(X, q0) X - D X from the compiled kernel :func:`pbrlab.models.kernels.mu`; time in h.
* :func:`linearize`: the linearization at a steady state (X, D = mu(X, q0), q0), by default the
  productivity optimum X*(q0) of Fig. 1 (:func:`pbrlab.optimal_setpoint`); :func:`transfer_function`
  its D -> X transfer function, -X / (s - a) with a = dr_X/dX - D (at X*, dr_X/dX = 0: a = -D*).
  python-control differentiates forward with one absolute step for all variables, which loses A
  where it is small (thin cultures: A = X dmu/dX -> 0 with X). Here A is taken in that form,
  X dmu/dX (exact at the steady state, where D = mu: no cancellation), dmu/dX by a 4th-order central
  difference with a step :data:`EPS_X` times X: about 1e-12 / X relative (rounding), so 1e-9 at X = 0.01
  and 1e-7 at X = 1e-5 (against 4th-order central differences of r_X, tests/interop); the output
  is the state, C = 1 and D = 0 exactly; the D column of B is -X exactly (D enters linearly); the q0
  column is python-control's forward difference with a step :data:`EPS_U` (the curvature in q0 is
  tiny: about 1e-7 relative). At the ends of the Ea/Es fit range (q0 = 100 and 1000 µmol m^-2 s^-1)
  r_X has a kink in q0; the q0 column is the derivative on the side inside the range (the left one at
  the upper end, a backward difference of the same step). The steady state must be one a
  chemostat can hold: 0 < X <= X_MAX and D = mu(X, q0) >= 0 (within the actuator bounds where given).
* The sampled-data loops, linearized at their closed-loop equilibrium (:class:`Loop`): the plant
  discretized with a zero-order hold over Ts (``control.c2d``), the controller as a discrete-time
  transfer function C(z) from the measured y to D (dD = C dy), and the loop gain L = -C G (so
  that 1 + L = 0 gives the closed-loop poles, the convention of ``control.stability_margins``):

  - :func:`model_based_loop`: eq. (11) on the simplified model, a static gain C = dD/dy (the law's
    derivative, by the central difference used for A), at the equilibrium the law's model mismatch leaves
    (mu_plant(X) = mu_model(X) + lam (X - y_ref) / X);
  - :func:`pi_loop`: C(z) = Kc + (Kc Ts / Ti) z / (z - 1) (the integral is updated before the output,
    :func:`pbrlab.control.pi.pi_step`), at X = y_ref;
  - :func:`ip_loop`: the iP with its full estimation window of n = tau / Ts intervals,
    a D_k = (6/tau^3)(c . y_window + a d . D_window) - Kp (y_k - y_ref), with the weights of
    :func:`pbrlab.control.estimator_weights`: a discrete-time system of order n, at X = y_ref.

  Their margins come from ``control.stability_margins``; :func:`margins_table` gives them for the
  paper's tunings at the paper's setpoints, :func:`ip_margins` over a grid of windows and Kp.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import control
import numpy as np

from .. import checks, config
from ..control import Bounds
from ..control.law import EPS_X, derivative
from ..control.model_free import ip_controller_tf
from ..models import X_MAX, GrowthModel, SimplifiedModel, TakacheModel
from ..models.kernels import mu
from ..registry import get_kind
from ..sampling import check_Ts
from ..setpoint import optimal_setpoint

N_FREQ = 2001
"""Frequencies of the response on which :meth:`Loop.margins` finds the crossovers (log-spaced)."""
EPS_U = 1e-4
"""Forward-difference step of the inputs (D [h^-1], q0 [µmol m^-2 s^-1]) in :func:`linearize`."""

SETPOINTS: tuple[tuple[str, float, float], ...] = (
    ("light-step, 0-30 h", 600.0, 0.38),
    ("light-step, 30-50 h", 100.0, 0.17),
    ("daylight, night", 100.0, 0.175),
    ("daylight, noon", 1000.0, 0.175),
)
"""(label, q0 [µmol m^-2 s^-1], y_ref [kg m^-3]) of the paper's cases (the daylight reference at both day ends)."""
MODEL_MU0 = (0.07, 0.14, 0.21)
"""mu0 [h^-1] of the model-based law's model in the paper's robustness study (Table 2: 0.14)."""


def _packed(model: GrowthModel | None) -> np.ndarray:
    model = model if model is not None else TakacheModel()
    if type(model) not in (TakacheModel, SimplifiedModel):
        raise ValueError(f"model must be a TakacheModel or a SimplifiedModel, got {type(model).__name__}")
    return cast(TakacheModel | SimplifiedModel, model).packed


def nonlinear_system(model: GrowthModel | None = None, name: str = "pbr") -> control.NonlinearIOSystem:
    """dX/dt = mu(X, q0) X - D X as a ``control.nlsys`` (state X, inputs D and q0, output X; time in h).

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel, optional
        Default the plant of Table 1.
    name : str
        System name.
    """
    P = _packed(model)

    def rhs(t, x, u, params):
        X = float(x[0])
        return np.array([(mu(X, float(u[1]), P) - float(u[0])) * X])

    return control.nlsys(rhs, lambda t, x, u, params: x, inputs=["D", "q0"], outputs=["X"], states=["X"], name=name)


def steady_state(model: GrowthModel | None, q0: float, X: float | None = None,
                 bounds: Bounds | None = None) -> tuple[float, float]:
    """(X [kg m^-3], D = mu(X, q0) [h^-1]): X given, or the model's productivity optimum X*(q0) of Fig. 1.

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel, optional
        Default the plant of Table 1.
    q0 : float
        Light [µmol m^-2 s^-1], > 0.
    X : float, optional
        Biomass [kg m^-3], 0 < X <= X_MAX; default X*(q0) (within ``bounds``).
    bounds : Bounds, optional
        Actuator bounds D must respect; default only D >= 0.

    Raises
    ------
    ValueError
        On a bad q0 or X, where no productive setpoint exists at q0 (X not given), or where
        D = mu(X, q0) is negative (X above the compensation point) or outside ``bounds``.
    """
    q0 = checks.positive("q0", q0, "µmol m^-2 s^-1")
    P = _packed(model)
    model = model if model is not None else TakacheModel()
    if bounds is not None and not isinstance(bounds, Bounds):
        raise ValueError(f"bounds must be a pbrlab.control.Bounds, got {type(bounds).__name__}")
    lo, hi = (bounds.D_min, bounds.D_max) if bounds is not None else (0.0, math.inf)
    if X is None:
        X = float(optimal_setpoint(model, q0, **({"D_min": lo, "D_max": hi} if bounds is not None else {})).X)
        if not X > 0.0:
            raise ValueError(f"no productive setpoint at q0 = {q0:g} µmol m^-2 s^-1 (X*(q0) = 0: the light does "
                             f"not beat respiration); give X")
    else:
        try:
            x = checks.positive("X", X, "kg m^-3")
        except ValueError:
            x = math.nan
        if not x <= X_MAX:
            raise ValueError(f"X must be finite and in (0, {X_MAX:g}] kg m^-3, got {X!r}")
        X = x
    D = float(mu(X, q0, P))
    if not lo <= D <= hi:
        where = "< 0: X is above the compensation point" if D < 0.0 else f"outside [{lo:g}, {hi:g}] h^-1"
        raise ValueError(f"no steady state a chemostat can hold at X = {X:g} kg m^-3, q0 = {q0:g} µmol m^-2 s^-1: "
                         f"D = mu(X, q0) = {D:.6g} h^-1 {where}")
    return X, D


def linearize(model: GrowthModel | None = None, q0: float = 600.0, X: float | None = None,
              bounds: Bounds | None = None) -> control.StateSpace:
    """The model linearized at the steady state (X, D = mu(X, q0), q0): A = dr_X/dX - D, B = [-X, dr_X/dq0].

    Parameters
    ----------
    model : TakacheModel or SimplifiedModel, optional
        Default the plant of Table 1.
    q0 : float
        Light [µmol m^-2 s^-1], > 0.
    X : float, optional
        Biomass [kg m^-3], 0 < X <= X_MAX; default the model's X*(q0).
    bounds : Bounds, optional
        Actuator bounds the steady state's D must respect (:func:`steady_state`); default D >= 0.

    Returns
    -------
    control.StateSpace
        Continuous time (h), state X, inputs D and q0, output X (deviations).
    """
    X, D = steady_state(model, q0, X, bounds)
    q0 = float(q0)
    P = _packed(model)
    sys_ = nonlinear_system(model)
    A = X * derivative(lambda x: mu(x, q0, P), X)  # dr_X/dX - D = X dmu/dX where D = mu(X)
    built = cast(TakacheModel | SimplifiedModel, model if model is not None else TakacheModel())
    q_max = built.params.__dict__.get("q0_fit_max", math.inf)
    if q0 <= q_max < q0 + EPS_U:  # the optics are held flat above the fit range: the side inside it
        f = sys_.updfcn
        Bq = float((f(0.0, [X], [D, q0], None)[0] - f(0.0, [X], [D, q0 - EPS_U], None)[0]) / EPS_U)
    else:
        Bq = float(control.linearize(sys_, [X], [D, q0], eps=EPS_U).B[0, 1])
    return control.ss([[A]], [[-X, Bq]], [[1.0]], [[0.0, 0.0]], inputs=["D", "q0"], outputs=["X"], states=["X"],
                      name=f"{sys_.name}_lin")


def transfer_function(model: GrowthModel | None = None, q0: float = 600.0,
                      X: float | None = None) -> control.TransferFunction:
    """dX/dD of :func:`linearize`: -X / (s - A) [kg m^-3 per h^-1], time in h."""
    lin = linearize(model, q0, X)
    return control.ss2tf(control.ss(lin.A, lin.B[:, :1], lin.C, lin.D[:, :1], inputs=["D"], outputs=["X"]),
                         name="D->X")


@dataclass(frozen=True)
class Loop:
    """A sampled-data loop linearized at its equilibrium.

    Attributes
    ----------
    name : str
        ``"model-based"``, ``"pi"`` or ``"model-free"``.
    q0, y_ref : float
        Light [µmol m^-2 s^-1] and reference [kg m^-3].
    X, D : float
        Closed-loop equilibrium [kg m^-3], [h^-1].
    plant : control.TransferFunction
        ZOH discretization of dX/dD at the equilibrium (dt = Ts h).
    controller : control.TransferFunction
        C(z): dD = C dy (dt = Ts).
    tuning : dict
        The controller's settings.
    """

    name: str
    q0: float
    y_ref: float
    X: float
    D: float
    plant: control.TransferFunction
    controller: control.TransferFunction
    tuning: dict

    @property
    def loop_gain(self) -> control.TransferFunction:
        """L(z) = -C(z) G(z): the closed loop's poles are the roots of 1 + L."""
        return -self.controller * self.plant

    @property
    def closed_loop_poles(self) -> np.ndarray:
        """Poles of the closed loop (z plane); stable when all lie inside the unit circle."""
        return np.asarray(control.feedback(self.loop_gain, 1).poles())

    def stable_with_gain(self, k: float) -> bool:
        """Whether the loop with its gain multiplied by k (> 0) is stable (all closed-loop poles inside |z| = 1)."""
        return bool(np.max(np.abs(control.feedback(k * self.loop_gain, 1).poles())) < 1.0)

    def margins(self) -> dict[str, float | bool]:
        """Gain margin (ratio and dB), phase margin [deg], their crossovers [rad/h], stability, spectral radius.

        ``control.stability_margins(..., returnall=True)`` on the frequency response of L over
        :data:`N_FREQ` frequencies from 1e-4 rad/h to the Nyquist frequency pi/Ts (its root-finding
        method on the polynomials of L reports spurious crossovers for the iP's loop of order n + 1 with
        a pole at z = 1; on the response it interpolates each crossover, |L| = 1 within 1e-6) lists
        every crossover. The gain margin is the smallest crossover gain g > 1 past which the closed
        loop is unstable (:meth:`stable_with_gain` at g (1 + 1e-6)): a high-order loop may cross the
        negative real axis at gains that do not destabilize it; inf if none does. The phase margin is
        the least over the gain crossovers. nan where the loop itself is unstable.
        """
        L = self.loop_gain
        w = np.logspace(-4.0, math.log10(math.pi / L.dt), N_FREQ)
        with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            gms, pms, _, wpcs, wgcs, _ = control.stability_margins(control.frd(L, w), returnall=True)
        cands = sorted(zip(np.atleast_1d(gms).tolist(), np.atleast_1d(wpcs).tolist()))
        rho = float(np.max(np.abs(self.closed_loop_poles)))
        stable = rho < 1.0
        gm, wpc = math.inf, math.nan
        for g, w in cands:
            if g > 1.0 and not self.stable_with_gain(g * (1.0 + 1e-6)):
                gm, wpc = g, w
                break
        pms, wgcs = np.atleast_1d(pms), np.atleast_1d(wgcs)
        pm, wgc = (float(pms.min()), float(wgcs[np.argmin(pms)])) if pms.size else (math.inf, math.nan)
        if not stable:
            gm, pm = math.nan, math.nan
        return {"gain_margin": gm, "gain_margin_dB": 20.0 * math.log10(gm) if 0 < gm < math.inf else gm,
                "phase_margin_deg": pm, "w_phase_crossover": wpc, "w_gain_crossover": wgc, "stable": stable,
                "spectral_radius": rho}


def _plant(plant: GrowthModel | None, q0: float, X: float, Ts: float,
           bounds: Bounds | None) -> tuple[float, control.TransferFunction]:
    Xe, De = steady_state(plant, q0, X, bounds if bounds is not None else Bounds())
    return De, control.c2d(transfer_function(plant, q0, Xe), Ts, method="zoh")


def law_loop(kind: str, q0: float, y_ref: float, plant: GrowthModel | None = None, Ts: float | None = None,
             bounds: Bounds | None = None, **settings: object) -> Loop:
    """The loop of the controller kind ``kind`` at its equilibrium, from its law's linearization.

    Parameters
    ----------
    kind : str
        A kind of :data:`pbrlab.registry.KINDS` whose law offers a linearization.
    q0 : float
        Light [µmol m^-2 s^-1], > 0.
    y_ref : float
        Reference [kg m^-3], > 0.
    plant : TakacheModel or SimplifiedModel, optional
        Table 1 by default.
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Actuator bounds the equilibrium's D must lie in (default the paper's, 0 and 0.5 h^-1); a
        ValueError names X, q0 and D otherwise.
    **settings : object
        The law's tunings and options (defaults from :mod:`pbrlab.config`).
    """
    law = get_kind(kind)
    if law.linearization is None:
        raise ValueError(f"the {law.name} law offers no linearization")
    Ts, y_ref = check_Ts(config.get("loop.Ts", Ts)), checks.positive("y_ref", y_ref, "kg m^-3")
    q0 = checks.positive("q0", q0, "µmol m^-2 s^-1")
    Pp = _packed(plant)
    X, num, den, record = law.linearization(q0, y_ref, Ts, lambda x: mu(x, q0, Pp), **settings)
    for name, coeffs in (("numerator", num), ("denominator", den)):
        checks.reals(f"the {law.name} controller's {name}", coeffs)
    De, G = _plant(plant, q0, X, Ts, bounds)
    return Loop(law.name, q0, y_ref, X, De, G, control.tf(list(num), list(den), Ts), record)


def model_based_loop(q0: float, y_ref: float, model: GrowthModel | None = None, lam: float | None = None,
                     plant: GrowthModel | None = None, Ts: float | None = None, bounds: Bounds | None = None) -> Loop:
    """The model-based law's loop (eq. 11, y_ref' = 0) at its equilibrium; see the module docstring.

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1].
    y_ref : float
        Reference [kg m^-3].
    model : SimplifiedModel or TakacheModel, optional
        The law's model (Table 2 by default; the plant itself gives the perfect-model law).
    lam : float, optional
        lambda [h^-1] (default ``config`` ``model-based.lam``).
    plant : TakacheModel, optional
        Table 1 by default.
    Ts : float, optional
        Sampling period [h].
    bounds : Bounds, optional
        Actuator bounds the equilibrium's D must lie in (default the paper's, 0 and 0.5 h^-1); a
        ValueError names X, q0 and D otherwise (for every loop).
    """
    return law_loop("model-based", q0, y_ref, plant, Ts, bounds, lam=lam, model=model)


def pi_loop(q0: float, y_ref: float, tau_c: float | None = None, plant: GrowthModel | None = None,
            Ts: float | None = None, bounds: Bounds | None = None) -> Loop:
    """The PI's loop (SIMC gain Kc(y_ref), Ti = 4 (tau_c + Ts/2)) at X = y_ref; see the module docstring.

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1].
    y_ref : float
        Reference [kg m^-3].
    tau_c : float, optional
        Closed-loop time constant [h].
    plant : TakacheModel, optional
        Table 1 by default.
    Ts : float, optional
        Sampling period [h].
    bounds : Bounds, optional
        Actuator bounds [h^-1].
    """
    return law_loop("pi", q0, y_ref, plant, Ts, bounds, tau_c=tau_c)


def ip_controller(a: float, Kp: float, n: int, Ts: float, quadrature: str = "simpson") -> control.TransferFunction:
    """C(z) of the iP with a full window of n intervals (dD = C dy), a [kg m^-3], Kp [h^-1], Ts [h].

    Parameters
    ----------
    a : float
        Input gain [kg m^-3], != 0.
    Kp : float
        Gain [h^-1], > 0.
    n : int
        Window (intervals), >= 1.
    Ts : float
        Sampling period [h], > 0.
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral.
    """
    num, den = ip_controller_tf(a, Kp, n, Ts, quadrature)
    return control.tf(num, den, float(Ts))


def ip_loop(q0: float, y_ref: float, a: float | None = None, Kp: float | None = None, tau: float | None = None,
            plant: GrowthModel | None = None, Ts: float | None = None, quadrature: str = "simpson",
            bounds: Bounds | None = None) -> Loop:
    """The iP's loop with its estimator window (tau / Ts intervals) at X = y_ref; see the module docstring.

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1].
    y_ref : float
        Reference [kg m^-3].
    a, Kp, tau : float, optional
        Tunings [kg m^-3], [h^-1], [h].
    plant : TakacheModel, optional
        Table 1 by default.
    Ts : float, optional
        Sampling period [h].
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral.
    bounds : Bounds, optional
        Actuator bounds [h^-1].
    """
    return law_loop("model-free", q0, y_ref, plant, Ts, bounds, a=a, Kp=Kp, tau=tau, quadrature=quadrature)


def margins_table(plant: GrowthModel | None = None, Ts: float | None = None,
                  setpoints: Sequence[tuple[str, float, float]] = SETPOINTS) -> list[dict[str, object]]:
    """Margins of the three loops at the paper's tunings and setpoints: one row per (setpoint, loop).

    The model-based law is taken on the simplified model with each mu0 of :data:`MODEL_MU0`; the
    PI and the iP at the defaults of :data:`pbrlab.registry.TUNINGS`. Each row holds the setpoint
    label, q0 [µmol m^-2 s^-1], y_ref [kg m^-3], the loop and its tuning, the equilibrium X
    [kg m^-3] and D [h^-1], and the entries of :meth:`Loop.margins`.
    """
    rows: list[dict[str, object]] = []
    for label, q0, y_ref in setpoints:
        loops = [model_based_loop(q0, y_ref, SimplifiedModel(mu0=m), plant=plant, Ts=Ts) for m in MODEL_MU0]
        loops += [pi_loop(q0, y_ref, plant=plant, Ts=Ts), ip_loop(q0, y_ref, plant=plant, Ts=Ts)]
        for lp in loops:
            rows.append({"setpoint": label, "q0": q0, "y_ref": y_ref, "loop": lp.name, "tuning": dict(lp.tuning),
                         "X": lp.X, "D": lp.D, **lp.margins()})
    return rows


def ip_margins(q0: float = 600.0, y_ref: float = 0.38, windows: Sequence[int] = (2, 3, 5, 10, 15, 20, 30),
               Kps: Sequence[float] = (1.0, 2.0, 5.0, 10.0, 20.0), a: float | None = None,
               plant: GrowthModel | None = None, Ts: float | None = None) -> dict[str, np.ndarray]:
    """The iP's margins over windows n (intervals; tau = n Ts) x Kp [h^-1]: arrays of shape (len(windows), len(Kps))."""
    Ts = check_Ts(config.get("loop.Ts", Ts))
    keys = ("gain_margin", "phase_margin_deg", "spectral_radius", "stable")
    out = {k: np.zeros((len(windows), len(Kps)), dtype=bool if k == "stable" else float) for k in keys}
    for i, n in enumerate(windows):
        for j, Kp in enumerate(Kps):
            m = ip_loop(q0, y_ref, a=a, Kp=Kp, tau=n * Ts, plant=plant, Ts=Ts).margins()
            for k in keys:
                out[k][i, j] = m[k]
    return {"windows": np.asarray(windows), "Kp": np.asarray(Kps, float), **out}


__all__ = ["EPS_U", "EPS_X", "MODEL_MU0", "SETPOINTS", "Loop", "ip_controller", "ip_loop", "ip_margins", "law_loop",
           "linearize", "margins_table", "model_based_loop", "nonlinear_system", "pi_loop", "steady_state",
           "transfer_function"]
