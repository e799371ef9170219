"""The experiment that makes the parameters knowable: a D-optimal pump sequence (CasADi, IPOPT).

:func:`design` chooses the dilution rate of an experiment of ``hours`` h, piecewise constant over
``segments`` equal segments (the decision variables), to maximise log det of the Fisher information
of the chosen parameters and the nuisance ln X(0) (:func:`pbrlab.fit.uncertainty.fisher_information`,
at the noise level ``loop.noise`` of :mod:`pbrlab.config`), at the parameters of ``base`` (a local
design), within the pump bounds (``loop.D_min`` <= D <= ``loop.D_max``) and without washout
(X >= ``X_min`` at every sample, one constraint each). The Fisher information is a quadratic form
J^T M J of the sensitivities J = d ln X / d(theta, ln X0); the NLP reads M off the one formula as
``fisher_information(I, sigma)`` (I the identity of the samples), so it is that formula, symbolic in D.
The prediction is the simulator's RK4 in ln X
(:func:`pbrlab.fit.predict.predictor`); its jacobian with respect to the parameters is a CasADi
expression of D, so IPOPT gets the exact gradient of the objective and the exact jacobian of the
constraints (the Hessian of the Lagrangian, a third derivative of the simulator, by IPOPT's
limited-memory quasi-Newton update). The design starts from several points (the reference run's D
averaged per segment, then draws of a seeded :class:`numpy.random.Generator`) and keeps the best.

The light is the experiment's, held over each sample interval (q0_k = light(t_k), as the runtime
holds it and as an :class:`~pbrlab.fit.experiment.Experiment` records it); default the ``daylight``
scenario's day/night cycle. The baseline is the paper's constant-reference run of the same length
(case 2, ``daylight``: y_ref = 0.175 kg m^-3): the model-based controller
(:class:`pbrlab.control.LinearizingController`, the simplified model of Table 2) in closed loop on the
model at ``base`` under the same held light, with the default measurement noise and seed, simulated by
:func:`pbrlab.simulate`; its applied D is the reference sequence.

Both sequences are scored the same way: the predicted 95 % half-width of each parameter, 1.96 standard
errors from the inverse Fisher information (in fit coordinates; times the value for a log parameter,
the delta method, in natural units), and the ratio of the widest relative half-width
(reference / designed). Units: t [h], D [h^-1], q0 [µmol m^-2 s^-1], X [kg m^-3].
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .. import checks, config
from ..control import Bounds, LinearizingController
from ..models import Q0_MAX, X_MAX, PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel
from ..registry import check_seed
from ..sampling import MAX_SAMPLES, check_Ts
from ..scenarios import Scenario, StepProfile, get_scenario
from ..simulate import simulate
from .estimate import check_starts
from .experiment import Experiment
from .predict import check_base, check_model, check_names, predictor, sensitivities, to_fit, transform
from .synthetic import held_light, simulated_experiment
from .uncertainty import THRESHOLD, fisher_information

Array = NDArray[np.float64]

X_MIN = 0.05
"""Default lowest biomass of a designed experiment at every sample [kg m^-3]: five times the washout threshold
of :mod:`pbrlab.metrics` (0.01), so that a model error of a few per cent cannot wash the culture out."""
SEGMENT_HOURS = 2.0
"""Default length of a segment of constant D [h] (a 50 h experiment: 25 decision variables)."""
MAX_SEGMENTS = 1000
"""Most segments of a design (a count)."""
STARTS = 4
"""Default number of starts of the design (a count)."""
Z95 = math.sqrt(2.0 * THRESHOLD)
"""The 97.5 % quantile of the standard normal, sqrt(chi2(1, 0.95)) = 1.96 (the profile's :data:`THRESHOLD` is
chi2(1, 0.95)/2): a 95 % interval is +- Z95 standard errors."""
Y_REF = 0.175
"""Reference of the paper's constant-reference run (case 2, ``daylight``) [kg m^-3]."""
MAX_ITER = 300
"""Most IPOPT iterations of one start (a count)."""


@dataclass(frozen=True, eq=False)
class Design:
    """A designed experiment beside the constant-reference run of the same length.

    Attributes
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    names : tuple of str
        The parameters designed for.
    base : PlantParams or SimplifiedParams
        The parameters at which the design is computed.
    values : dict of str to float
        The values of ``names`` in ``base`` (natural units).
    t : ndarray, shape (n + 1,)
        Sample times [h].
    q0 : ndarray, shape (n,)
        Light held over each interval [µmol m^-2 s^-1].
    D : ndarray, shape (n,)
        Designed dilution rate held over each interval [h^-1].
    X : ndarray, shape (n + 1,)
        X predicted under ``D`` from ``X0`` [kg m^-3].
    D_ref : ndarray, shape (n,)
        The constant-reference run's applied D [h^-1].
    X_ref : ndarray, shape (n + 1,)
        X predicted under ``D_ref`` [kg m^-3].
    half_width, half_width_ref : dict of str to float
        Predicted 95 % half-width of each parameter under ``D`` and under ``D_ref`` (natural units).
    logdet, logdet_ref : float
        log det of the Fisher information (parameters in fit coordinates and ln X(0)) under each, dimensionless
        (the log of a determinant in those coordinates' units).
    sigma : float
        Noise level of the Fisher information (a fraction of X).
    X0 : float
        Initial biomass [kg m^-3].
    X_min : float
        Lowest X allowed at a sample [kg m^-3].
    segments : int
        Segments of constant D (a count).
    starts : list of tuple
        (log det, IPOPT status) of every start, in the order run.
    baseline : str
        What the reference run is.
    seconds : float
        Wall-clock time of the design [s].
    """

    model: str
    names: tuple[str, ...]
    base: PlantParams | SimplifiedParams
    values: dict[str, float]
    t: Array
    q0: Array
    D: Array
    X: Array
    D_ref: Array
    X_ref: Array
    half_width: dict[str, float]
    half_width_ref: dict[str, float]
    logdet: float
    logdet_ref: float
    sigma: float
    X0: float
    X_min: float
    segments: int
    starts: list[tuple[float, str]] = field(default_factory=list)
    baseline: str = ""
    seconds: float = 0.0

    @property
    def Ts(self) -> float:
        """Sampling period [h]."""
        return float(self.t[1] - self.t[0])

    def relative(self, which: str = "designed") -> dict[str, float]:
        """Half-width over |value| of each parameter (dimensionless) under ``"designed"`` or ``"reference"``.

        Parameters
        ----------
        which : str
            ``"designed"`` or ``"reference"``.
        """
        hw = self.half_width if checks.choice("which", which, ("designed", "reference")) == "designed" \
            else self.half_width_ref
        return {k: hw[k] / abs(self.values[k]) if self.values[k] != 0.0 else hw[k] for k in self.names}

    @property
    def ratio(self) -> float:
        """Widest relative half-width of the reference run over the designed one's (dimensionless)."""
        return max(self.relative("reference").values()) / max(self.relative("designed").values())

    def rows(self) -> list[dict[str, float | str]]:
        """One row per parameter: name, value, half-widths under both and their ratio (reference / designed)."""
        return [{"param": k, "value": self.values[k], "designed": self.half_width[k],
                 "reference": self.half_width_ref[k], "ratio": self.half_width_ref[k] / self.half_width[k]}
                for k in self.names]

    def to_dict(self) -> dict:
        """JSON-able summary (the rows, the ratio, the settings), without the sequences."""
        return {"model": self.model, "names": list(self.names), "values": self.values, "rows": self.rows(),
                "ratio_widest": self.ratio, "logdet": self.logdet, "logdet_ref": self.logdet_ref,
                "sigma": self.sigma, "X0": self.X0, "X_min": self.X_min, "segments": self.segments,
                "Ts": self.Ts, "hours": float(self.t[-1] - self.t[0]), "baseline": self.baseline,
                "starts": [list(s) for s in self.starts], "seconds": self.seconds}


def growth_model(model: str, base: PlantParams | SimplifiedParams) -> TakacheModel | SimplifiedModel:
    """The growth model of ``model`` at the parameters ``base``.

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    base : PlantParams or SimplifiedParams
        Its parameters (of that model: TypeError otherwise).
    """
    kind = check_model(model)
    if kind == "takache" and isinstance(base, PlantParams):
        return TakacheModel(base)
    if kind == "simplified" and isinstance(base, SimplifiedParams):
        return SimplifiedModel(base)
    raise TypeError(f"base must be the parameters of the {kind} model, got {checks.show(base)}")


def sampled_light(light: Callable | None, t: Array) -> Array:
    """q0 held over each interval: light(t_k) for k = 0..n-1 [µmol m^-2 s^-1] (default the daylight cycle).

    Parameters
    ----------
    light : callable or None
        q0(t) [µmol m^-2 s^-1] of t [h], vectorized; None for the ``daylight`` scenario's.
    t : ndarray, shape (n + 1,)
        Sample times [h].
    """
    light = get_scenario("daylight").light if light is None else light
    if not callable(light):
        raise TypeError(f"light must be a function q0(t) [µmol m^-2 s^-1] of t [h], got {checks.show(light)}")
    q = np.broadcast_to(np.asarray(light(t[:-1]), dtype=float), t[:-1].shape).copy()
    return checks.reals("light(t)", q, "µmol m^-2 s^-1", low=0.0, high=Q0_MAX)


def reference_run(model: str, base: PlantParams | SimplifiedParams, q0: Array, Ts: float, X0: float,
                  bounds: Bounds) -> Array:
    """D [h^-1] of the paper's constant-reference run (module docstring), shape (n,).

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``: the plant of the closed loop, at ``base``.
    base : PlantParams or SimplifiedParams
        Its parameters.
    q0 : ndarray, shape (n,)
        Light held over each interval [µmol m^-2 s^-1].
    Ts : float
        Sampling period [h].
    X0 : float
        Initial biomass [kg m^-3].
    bounds : Bounds
        Pump bounds [h^-1].
    """
    sc = Scenario("constant reference", 1, held_light(q0, Ts), StepProfile((Y_REF,)), X0=X0, duration=q0.size * Ts)
    tr = simulate(sc, LinearizingController(bounds=bounds), plant=growth_model(model, base), Ts=Ts, bounds=bounds)
    return np.asarray(tr.D[:-1], dtype=float)


def half_widths(model: str, names: tuple[str, ...], values: dict[str, float], F: Array) -> dict[str, float]:
    """Predicted 95 % half-width of each parameter [natural units] from the Fisher information F.

    Parameters
    ----------
    model : str
        The model (its :func:`~pbrlab.fit.predict.transform` of each name).
    names : tuple of str
        The parameters, in the order of F's first rows.
    values : dict of str to float
        Their values (natural units).
    F : ndarray, shape (p + 1, p + 1)
        Fisher information of the parameters in fit coordinates and ln X(0), per squared unit of them
        (dimensionless for a log parameter); inf where F is singular.
    """
    try:
        cov = np.linalg.inv(F)
    except np.linalg.LinAlgError:
        return {k: math.inf for k in names}
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out = {}
    for i, k in enumerate(names):
        scale = abs(values[k]) if transform(model, k) == "log" else 1.0
        out[k] = float(Z95 * se[i] * scale) if np.all(np.isfinite(cov)) and cov[i, i] > 0 else math.inf
    return out


def _information(f: ca.Function, theta: Array, lnX0: float, D: Array, q0: Array, sigma: float) -> tuple[Array, Array]:
    lnX, J = sensitivities(f, theta, lnX0, D, q0)
    return np.exp(np.asarray(lnX, dtype=float)), np.asarray(fisher_information(J, sigma), dtype=float)


def _logdet(F: Array) -> float:
    sign, value = np.linalg.slogdet(F)
    return float(value) if sign > 0 else -math.inf


def design(model: str, params: Sequence[str], hours: float, *, Ts: float | None = None,
           base: PlantParams | SimplifiedParams | None = None, light: Callable | None = None,
           D_bounds: Bounds | None = None, X_min: float = X_MIN, X0: float | None = None,
           segments: int | None = None, starts: int = STARTS, seed: int | None = None,
           sigma: float | None = None, progress: Callable[[str], None] | None = None) -> Design:
    """The D-optimal experiment of ``hours`` h for ``params`` of ``model`` (module docstring).

    Parameters
    ----------
    model : str
        ``"takache"`` (Table 1) or ``"simplified"`` (Table 2).
    params : sequence of str
        The parameters to learn (names that :data:`pbrlab.fit.predict.FITTABLE` lists for the model).
    hours : float
        Length of the experiment [h]: a whole number of sampling periods, at most
        :data:`pbrlab.sampling.MAX_SAMPLES` of them.
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``, 0.1).
    base : PlantParams or SimplifiedParams, optional
        The parameters at which the design is computed (default Table 1 or Table 2).
    light : callable, optional
        q0(t) [µmol m^-2 s^-1] of t [h], held over each interval (default the ``daylight`` cycle).
    D_bounds : Bounds, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min`` and ``loop.D_max``).
    X_min : float
        Lowest X at every sample [kg m^-3], in (0, X0) (default :data:`X_MIN`).
    X0 : float, optional
        Initial biomass [kg m^-3] (default the ``daylight`` scenario's, 0.17).
    segments : int, optional
        Segments of constant D (a count, 1 to min(n, :data:`MAX_SEGMENTS`); default one per
        :data:`SEGMENT_HOURS` h).
    starts : int
        Starts of IPOPT (a count, 1 to :data:`pbrlab.fit.estimate.MAX_STARTS`, the fit's rule): the reference
        run's D, then random draws.
    seed : int, optional
        Seed of the draws, dimensionless, 0 to 2**63 - 1 (:func:`pbrlab.registry.check_seed`; default ``config``
        ``loop.seed``).
    sigma : float, optional
        Noise level of the Fisher information, a fraction of X in (0, 1) (default ``config`` ``loop.noise``).
    progress : callable, optional
        Gets one short line when the arguments are checked and after each start.

    Returns
    -------
    Design

    Raises
    ------
    TypeError, ValueError
        One line naming the argument: an unknown model or parameter, a length that is not a whole number
        of Ts, X_min outside (0, X0), a bad count.
    RuntimeError
        When no start of IPOPT ends on a feasible design.
    """
    names = check_names(model, params)
    if not names:
        raise ValueError("params must name at least one parameter")
    base = check_base(model, base)
    Ts = check_Ts(Ts)
    hours = checks.positive("hours", hours, "h")
    n = round(hours / Ts)
    if n > MAX_SAMPLES:
        raise ValueError(f"hours = {hours!r} is {n} samples of Ts = {Ts:g} h; at most {MAX_SAMPLES} samples, "
                         f"i.e. hours <= {MAX_SAMPLES * Ts:g} at this Ts")
    if n < 1 or abs(n * Ts - hours) > 1e-9 * max(hours, 1.0):
        raise ValueError(f"hours must be a whole number of sampling periods Ts = {Ts:g} h, got {hours!r}")
    bounds = Bounds(config.get("loop.D_min"), config.get("loop.D_max")) if D_bounds is None else \
        checks.instance("D_bounds", D_bounds, Bounds, "a pbrlab.control.Bounds")
    X0 = checks.real("X0", get_scenario("daylight").X0 if X0 is None else X0, "kg m^-3", low=0.0, low_open=True,
                     high=X_MAX)
    X_min = checks.real("X_min", X_min, "kg m^-3", low=0.0, low_open=True, high=X0, high_open=True)
    segments = max(1, round(hours / SEGMENT_HOURS)) if segments is None else segments
    segments = checks.integer("segments", segments, low=1, high=min(n, MAX_SEGMENTS))
    starts = check_starts(starts)
    rng = np.random.default_rng(check_seed(config.get("loop.seed", seed)))
    sigma = checks.real("sigma", config.get("loop.noise", sigma), low=0.0, low_open=True, high=1.0, high_open=True)
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be a callable of one line (str), got {checks.show(progress)}")
    say = progress if progress is not None else (lambda line: None)
    t = np.asarray(Ts * np.arange(n + 1), dtype=np.float64)
    q0 = sampled_light(light, t)
    say(f"{n} intervals, {segments} segments, {starts} starts (IPOPT) ...")
    t_start = time.perf_counter()
    values = {k: float(getattr(base, k)) for k in names}
    theta = to_fit(model, names, list(values.values()))
    lnX0 = math.log(X0)
    f = predictor(model, names, base, Ts, n)
    D_ref = np.clip(reference_run(model, base, q0, Ts, X0, bounds), bounds.D_min, bounds.D_max)
    X_ref, F_ref = _information(f, theta, lnX0, D_ref, q0, sigma)
    # the NLP: D = S u, u the segments' rates; objective -log det of W F(D) W, W the reference's scaling
    seg = np.minimum((np.arange(n) * segments) // n, segments - 1)
    S = ca.DM(np.eye(segments)[seg])
    u = ca.MX.sym("u", segments)
    th, l0 = ca.MX.sym("theta", len(names)), ca.MX.sym("lnX0")
    lnX = f(th, l0, ca.mtimes(S, u), ca.DM(q0))
    Jf = ca.Function("J", [th, l0, u], [lnX, ca.jacobian(lnX, ca.vertcat(th, l0))])
    lnX_u, J_u = Jf(ca.DM(theta), lnX0, u)
    d = np.sqrt(np.maximum(np.diag(F_ref), 1e-300))
    W = ca.DM(np.diag(1.0 / d))
    # the Fisher information is a quadratic form J^T M J of the sensitivities: M read off the one formula
    M = ca.DM(fisher_information(np.eye(n + 1), sigma))
    F_u = ca.mtimes([J_u.T, M, J_u])
    obj = -ca.log(ca.det(ca.mtimes([W, F_u, W])))
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": MAX_ITER,
            "ipopt.tol": 1e-8, "ipopt.hessian_approximation": "limited-memory"}
    solver = ca.nlpsol("design", "ipopt", {"x": u, "f": obj, "g": lnX_u}, opts)  # type: ignore[dict-item, arg-type]
    guesses = [np.array([D_ref[seg == s].mean() for s in range(segments)])]
    high = min(bounds.D_max, bounds.D_min + 2.0 * max(float(D_ref.mean()), 1e-3))
    guesses += [rng.uniform(bounds.D_min, high, segments) for _ in range(starts - 1)]
    best, tried = None, []
    lo_g, hi_g = math.log(X_min), math.log(X_MAX)
    for g0 in guesses:
        sol = solver(x0=g0, lbx=bounds.D_min, ubx=bounds.D_max, lbg=lo_g, ubg=hi_g)
        status = str(solver.stats().get("return_status", "unknown"))
        us = np.clip(np.array(sol["x"]).ravel(), bounds.D_min, bounds.D_max)
        X_d, F_d = _information(f, theta, lnX0, np.asarray(S @ us).ravel(), q0, sigma)
        ok = bool(np.all(X_d >= X_min * (1.0 - 1e-6)))
        value = _logdet(F_d) if ok else -math.inf
        tried.append((value, status))
        say(f"start {len(tried)} of {starts}: log det {value:.4g} ({status})")
        if ok and (best is None or value > best[0]):
            best = (value, us, X_d, F_d)
    if best is None:
        raise RuntimeError(f"no start of the design ended without washout (X >= {X_min:g} kg m^-3): "
                           + ", ".join(s for _, s in tried))
    logdet, us, X_d, F_d = best
    return Design(model=model, names=names, base=base, values=values, t=t, q0=q0, D=np.asarray(S @ us).ravel(), X=X_d,
                  D_ref=D_ref, X_ref=X_ref, half_width=half_widths(model, names, values, F_d),
                  half_width_ref=half_widths(model, names, values, F_ref), logdet=logdet,
                  logdet_ref=_logdet(F_ref), sigma=sigma, X0=X0, X_min=X_min, segments=segments, starts=tried,
                  baseline=f"model-based controller (simplified model, Table 2) on the constant reference "
                           f"{Y_REF:g} kg m^-3 under the same light, {config.get('loop.noise'):g} noise, "
                           f"seed {config.get('loop.seed')}", seconds=time.perf_counter() - t_start)


def simulate_design(d: Design, which: str = "designed", *, plant: TakacheModel | SimplifiedModel | None = None,
                    noise: float | None = None, seed: int | None = None) -> Experiment:
    """The experiment of ``d``'s designed (or reference) D sequence on ``plant``, open loop, as a fit reads it.

    The light is held over each interval, as the design assumed (:func:`pbrlab.fit.synthetic.simulated_experiment`:
    the simulator's plant and noise, y = X (1 + noise eps)).

    Parameters
    ----------
    d : Design
        The design.
    which : str
        ``"designed"`` or ``"reference"`` (also the experiment's name).
    plant : TakacheModel or SimplifiedModel, optional
        The simulated plant (default the model of the design at its parameters).
    noise : float, optional
        Measurement noise, a fraction of X (default ``config`` ``loop.noise``).
    seed : int, optional
        Noise seed, dimensionless (default ``config`` ``loop.seed``).
    """
    checks.instance("d", d, Design, "a Design of pbrlab.fit.design.design")
    D = d.D if checks.choice("which", which, ("designed", "reference")) == "designed" else d.D_ref
    plant = growth_model(d.model, d.base) if plant is None else plant
    return simulated_experiment(D, d.q0, d.X0, plant=plant, Ts=d.Ts, noise=noise, seed=seed, name=which)


__all__ = ["SEGMENT_HOURS", "STARTS", "X_MIN", "Design", "design", "growth_model", "half_widths", "reference_run",
           "sampled_light", "simulate_design"]
