"""The core: N reactors advanced over one sample interval (the pump, the plant in SIMD lanes, the noise, the figures).

Between two decisions of their controllers, what happens to a set of reactors is always the same:

1. :func:`actuate` (lane by lane, :func:`pump`), at sample k: the D each controller asked for is clipped
   to the loop's bounds (the one saturation, :func:`pbrlab.control.base.clip`; a non-finite D gives D_min)
   and, if figures are kept, sample k is fed to the accumulator of :mod:`pbrlab.metrics` (with the D
   applied before it);
2. :func:`interval`, over [t_k, t_k+1): the plant, one SIMD lane per reactor
   (:func:`pbrlab.models.flow.advance`, D held), the interval fed to the figures, and the measurement
   at the new sample, y = X (1 + noise eps) (:func:`measure`, the one noise model).

With an LED (light as a second actuator), each lane also holds ``ql``, its LED light [µmol m^-2 s^-1]: at
sample k the light asked for goes through :func:`light_at` (:func:`pbrlab.control.base.clip_light`: a
non-finite request holds, then the rate limit, then the range), and :func:`interval_led` adds it to the stage
(ambient) light over the interval; a lane without an LED has ql = 0, the bits of :func:`interval`.

Three drivers call these two, and nothing else steps a plant:

* the compiled loop of :mod:`pbrlab.loop` (``simulate`` of a registered law, ``simulate_batch``), on each
  group of :data:`pbrlab.loop.GROUP` runs: the lanes' law steps, then per lane the figures of the interval
  that ends there (:func:`pbrlab.metrics.lane_interval`) and :func:`pump_at`; :func:`interval` without
  figures (the same accumulators in the same order per lane as :func:`interval` with them, hence the same bits);
* :class:`Core`, the same two steps from Python: the plant of a user's own controller in
  :func:`pbrlab.simulate.simulate` (:class:`pbrlab.simulate.PlantStepper`) and of the live virtual reactor;
* the compiled kernel of the Gymnasium envs (:mod:`pbrlab.interop.gym`, ``gym_vector``), on each group
  of reactors at one scenario row and sample; their rewards are their own figures, formed from what the
  core leaves in the lanes (X at both ends, D applied).

A lane is entry g of the group's arrays: ``x`` (X [kg m^-3]), ``xa`` (X at the interval's start), ``D``
(the D applied [h^-1], nan before the first), ``y`` (the last measurement [kg m^-3]), a row of the packed
plant ``P`` and a column of the plant step's scratch (``lc``, ``work``: :func:`pbrlab.models.flow.scratch`).
The figures are the accumulators and the plan's arrays (:func:`no_figures` gives stand-ins to a driver
that keeps none). The steps are inlined into their drivers (numba's IR inliner), so a driver pays no call
per sample; the arithmetic is the same in every driver, hence the same bits. :func:`row` hands a lane's
row of a table to a compiled call without the reference counting of numba's own view (the compiled loop
gives each law its state and parameters so, two atomic operations fewer per array and call).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from . import checks
from . import jit as nb
from .control.base import LightBounds, clip, clip_light
from .metrics import lane_sample, plan_interval, sample_at
from .models.flow import advance, advance_led, scratch
from .models.kernels import JIT, NPACK

Array = NDArray[np.float64]


@nb.intrinsic
def row(typingctx, a, i):
    """Row i of a C-contiguous 2-D array as a 1-D view that is not reference-counted (no meminfo).

    For a row handed to a compiled call at every sample (a law's state and parameters): numba's own view
    ``a[i]`` takes and drops a reference to ``a`` (two atomic operations) at each call. The view is valid while
    ``a`` lives; i is not checked (0 <= i < a.shape[0]).
    """
    from numba import types
    from numba.core import cgutils
    from numba.np.arrayobj import make_array, populate_array

    if not (isinstance(a, types.Array) and a.ndim == 2 and a.layout == "C" and isinstance(i, types.Integer)):
        return None
    rt = types.Array(a.dtype, 1, "C")

    def codegen(context, builder, signature, args):
        src = make_array(a)(context, builder, args[0])
        shape = cgutils.unpack_tuple(builder, src.shape)
        strides = cgutils.unpack_tuple(builder, src.strides)
        idx = context.cast(builder, args[1], i, types.intp)
        ptr = cgutils.get_item_pointer2(context, builder, src.data, shape, strides, "C",
                                        [idx, context.get_constant(types.intp, 0)])
        out = make_array(rt)(context, builder)
        populate_array(out, data=ptr, shape=cgutils.pack_array(builder, [shape[1]]),
                       strides=cgutils.pack_array(builder, [strides[1]]), itemsize=src.itemsize, meminfo=None)
        return out._getvalue()

    return rt(a, i), codegen


@nb.intrinsic
def bare(typingctx, a):
    """The array ``a`` without its reference count (the same data, shape and strides; no meminfo).

    For the arrays a compiled time loop touches at every step: numba's IR inliner binds each array argument of an
    inlined step to a variable of its own, with an atomic incref and decref per array and call; on a view without
    meminfo both vanish. The view is valid while ``a`` lives (the caller keeps ``a`` itself, :func:`alive`).
    """
    from numba import types
    from numba.np.arrayobj import make_array, populate_array

    if not isinstance(a, types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = make_array(a)(context, builder, args[0])
        out = make_array(a)(context, builder)
        populate_array(out, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                       meminfo=None)
        return out._getvalue()

    return a(a), codegen


@nb.intrinsic
def alive(typingctx, a):
    """Nothing; a use of ``a`` (any value), so that it lives (is not released) up to this point."""
    from numba import types

    def codegen(context, builder, signature, args):
        return context.get_dummy_value()

    return types.none(a), codegen


@nb.njit(inline="always", **JIT)
def measure(x, noise, eps):
    """The measurement y = X (1 + noise eps) [kg m^-3] of X [kg m^-3], noise a fraction of X, eps a standard normal
    draw (scalars, or arrays of one shape)."""
    return x * (1.0 + noise * eps)


@nb.njit(**JIT)
def no_figures():
    """Stand-ins ``(A, R, n_phases, t, r, r_next, phase, first, closes, jump, tail)`` for the figures' arguments of
    :func:`actuate` and :func:`interval`, for a driver that keeps none (told by ``figures=False``, never read)."""
    A = np.zeros((1, 1))
    f = np.zeros(1)
    i = np.zeros(1, np.int64)
    b = np.zeros(1, np.bool_)
    return A, A, 0, f, f, f, i, b, i, b, b


@nb.njit(inline="always", **JIT)
def pump_at(k, g, u, D, x, D_min, D_max, A, R, nph, at):
    """:func:`pump` with the figures kept, the plan's entries of sample k read beforehand (``at``:
    :func:`pbrlab.metrics.sample_at` k, once for all lanes)."""
    d = clip(u, D_min, D_min, D_max)
    lane_sample(A, R, nph, g, k, x[g], d, D[g] if k > 0 else d, at, D_min)
    D[g] = d


@nb.njit(inline="always", **JIT)
def pump(k, g, u, D, x, D_min, D_max, figures, A, R, nph, t, r, phase, first, closes, jump, tail):
    """Lane g of :func:`actuate`: D[g] = u clipped to D_min..D_max [h^-1] (and sample k fed to the figures)."""
    if figures:
        pump_at(k, g, u, D, x, D_min, D_max, A, R, nph, sample_at(k, t, r, phase, first, closes, jump, tail))
    else:
        D[g] = clip(u, D_min, D_min, D_max)


@nb.njit(inline="always", **JIT)
def actuate(k, u, D, x, gn, D_min, D_max, figures, A, R, nph, t, r, phase, first, closes, jump, tail):
    """The pump at sample k: D[g] = u[g] clipped to D_min..D_max [h^-1], lanes 0..gn-1 (:func:`pump` each).

    Parameters
    ----------
    k : int
        The sample (a count from 0).
    u : ndarray, shape (>= gn,)
        D each controller asked for [h^-1].
    D : ndarray, shape (>= gn,)
        In: the D applied over the last interval (read only by the figures, at k > 0); out: the D applied now.
    x : ndarray, shape (>= gn,)
        X at sample k [kg m^-3].
    gn : int
        Lanes (a count).
    D_min, D_max : float
        The loop's bounds [h^-1].
    figures : bool
        Feed sample k to the accumulators of :mod:`pbrlab.metrics` (the arguments that follow; unread otherwise).
    A, R, nph, t, r, phase, first, closes, jump, tail
        The accumulators (lane g owns rows g nph .. g nph + nph - 1 of A and row g of R), the number of phases
        and the arrays of the :class:`~pbrlab.metrics.Plan`.
    """
    for g in range(gn):
        pump(k, g, u[g], D, x, D_min, D_max, figures, A, R, nph, t, r, phase, first, closes, jump, tail)


@nb.njit(inline="always", **JIT)
def interval(k, D, x, xa, y, eps, e0, ke, noise, q_stage, h, P, lc, work, gn, D_min, D_max, figures, A, nph, t, r,
             r_next, phase):
    """The plant of lanes 0..gn-1 over interval k with D held, then their measurement at sample k+1.

    Parameters
    ----------
    k : int
        The interval [t_k, t_k+1) (a count from 0).
    D : ndarray, shape (>= gn,)
        D held [h^-1] (from :func:`actuate`).
    x : ndarray, shape (>= gn,)
        X [kg m^-3] at t_k; overwritten with X at t_k+1.
    xa : ndarray, shape (>= gn,)
        Out: X at t_k [kg m^-3].
    y : ndarray, shape (>= gn,)
        Out: the measurement at t_k+1 [kg m^-3].
    eps : ndarray, shape (>= e0 + gn, > ke)
        Standard normal draws: lane g reads ``eps[e0 + g, ke]``.
    e0, ke : int
        Row of lane 0 and column in ``eps``.
    noise : ndarray, shape (>= gn,)
        Noise level of each lane (a fraction of X).
    q_stage : ndarray, shape (2 n_sub + 1,)
        Light at the interval's RK4 half-substeps [µmol m^-2 s^-1].
    h : float
        RK4 substep [h].
    P, lc, work : ndarray
        Packed plant (G, NPACK) and the plant step's scratch (:func:`pbrlab.models.flow.advance`).
    gn : int
        Lanes (a count).
    D_min, D_max : float
        The loop's bounds [h^-1] (for the time-at-bound figure).
    figures : bool
        Feed the interval to the accumulators (the arguments that follow; unread otherwise).
    A, nph, t, r, r_next, phase
        The accumulators, the number of phases and the arrays of the plan (see :func:`actuate`).
    """
    _interval(k, D, D, False, x, xa, y, eps, e0, ke, noise, q_stage, h, P, lc, work, gn, D_min, D_max, figures, A,
              nph, t, r, r_next, phase)


@nb.njit(inline="always", **JIT)
def interval_led(k, D, ql, x, xa, y, eps, e0, ke, noise, q_stage, h, P, lc, work, gn, D_min, D_max, figures, A, nph,
                 t, r, r_next, phase):
    """:func:`interval` of lanes with an LED: lane g sees the stage light + ql[g], its LED light in µmol m^-2 s^-1
    (held over the interval; 0 for a lane without an LED, which then has the bits of :func:`interval`)."""
    _interval(k, D, ql, True, x, xa, y, eps, e0, ke, noise, q_stage, h, P, lc, work, gn, D_min, D_max, figures, A,
              nph, t, r, r_next, phase)


@nb.njit(inline="always", **JIT)
def _interval(k, D, ql, lit, x, xa, y, eps, e0, ke, noise, q_stage, h, P, lc, work, gn, D_min, D_max, figures, A, nph,
              t, r, r_next, phase):
    """The body of :func:`interval` (``lit`` False: ql unread) and :func:`interval_led` (``lit`` True)."""
    for g in range(gn):
        xa[g] = x[g]
    if lit:
        advance_led(x, D, ql, q_stage, h, P, lc, work, gn)
    else:
        advance(x, D, q_stage, h, P, lc, work, gn)
    for g in range(gn):
        if figures:
            plan_interval(A, nph, g, k, xa[g], x[g], D[g], t, r, r_next, phase, D_min, D_max)
        y[g] = measure(x[g], noise[g], eps[e0 + g, ke])


@nb.njit(**JIT)
def _start(x, y, X0, noise, eps):
    for g in range(x.size):
        x[g] = X0[g]
        y[g] = measure(X0[g], noise[g], eps[g, 0])


@nb.njit(inline="always", **JIT)
def light_at(g, q, ql, q_lo, q_hi, q_step):
    """Lane g's LED at a sample: ql[g] = q asked for [µmol m^-2 s^-1] through :func:`pbrlab.control.base.clip_light`
    (a non-finite q holds ql[g]; then within ql[g] -/+ q_step, then within [q_lo, q_hi])."""
    ql[g] = clip_light(q, ql[g], q_lo, q_hi, q_step)


@nb.njit(**JIT)
def _step(k, more, u, D, x, xa, y, eps, noise, q_stage, h, P, lc, work, D_min, D_max, lit, qu, ql, q_lo, q_hi, q_step,
          A, R, nph, t, r, r_next, phase, first, closes, jump, tail):
    """:func:`actuate` at sample k (and, if ``lit``, each lane's LED, :func:`light_at`), then, if ``more``,
    :func:`interval` k (:func:`interval_led` if ``lit``), for every lane (figures not kept: the stand-ins of
    :func:`no_figures`)."""
    gn = x.size
    actuate(k, u, D, x, gn, D_min, D_max, False, A, R, nph, t, r, phase, first, closes, jump, tail)
    if lit:
        for g in range(gn):
            light_at(g, qu[g], ql, q_lo, q_hi, q_step)
    if more:
        if lit:
            interval_led(k, D, ql, x, xa, y, eps, 0, k + 1, noise, q_stage[k], h, P, lc, work, gn, D_min, D_max,
                         False, A, nph, t, r, r_next, phase)
        else:
            interval(k, D, x, xa, y, eps, 0, k + 1, noise, q_stage[k], h, P, lc, work, gn, D_min, D_max, False, A,
                     nph, t, r, r_next, phase)


class Core:
    """N reactors stepped from Python, one sample interval per :meth:`step` (the driver of a Python controller).

    Parameters
    ----------
    X0 : ndarray, shape (N,)
        Initial biomass [kg m^-3].
    noise : ndarray, shape (N,)
        Measurement noise of each reactor, a fraction of X.
    eps : ndarray, shape (N, n+1)
        Each reactor's standard normal draws, one per sample (:func:`pbrlab.loop.noise_draws`).
    P : ndarray, shape (N, NPACK)
        Packed plant of each reactor (:func:`pbrlab.models.kernels.pack`).
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    q_stage : ndarray, shape (n, 2 n_sub + 1)
        Light at the RK4 half-substeps of each interval [µmol m^-2 s^-1] (the ambient light when there is an LED).
    h : float
        RK4 substep [h].
    D_min, D_max : float
        The loop's pump bounds [h^-1].
    led : LightBounds, optional
        Each reactor's LED (the same bounds for all); None: no LED (the light is ``q_stage`` alone).
    """

    def __init__(self, X0: Array, noise: Array, eps: Array, P: Array, t: Array, q_stage: Array, h: float,
                 D_min: float, D_max: float, led: LightBounds | None = None) -> None:
        X0 = checks.reals("X0", X0, "[kg m^-3]", low=0.0, low_open=True)
        if X0.ndim != 1:
            raise ValueError(f"X0 must be 1-D, one entry per reactor, got shape {X0.shape}")
        N = X0.size
        t = checks.reals("t", t, "[h]")
        if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0):
            raise ValueError(f"t must be increasing sampling instants [h], at least two, got shape {t.shape}")
        n = t.size - 1
        self.noise = np.ascontiguousarray(checks.reals("noise", noise, "(a fraction of X)", low=0.0, high=1.0,
                                                       high_open=True, shape=(N,)))
        self.eps = np.ascontiguousarray(checks.numeric("eps", eps, shape=(N, n + 1)))
        self.P = np.ascontiguousarray(checks.reals("P", P, shape=(N, NPACK)))
        q_stage = np.ascontiguousarray(checks.reals("q_stage", q_stage, "[µmol m^-2 s^-1]", low=0.0))
        if q_stage.ndim != 2 or q_stage.shape[0] != n or q_stage.shape[1] % 2 != 1 or q_stage.shape[1] < 3:
            raise ValueError(f"q_stage must have shape ({n}, 2 n_sub + 1) with n_sub >= 1, got {q_stage.shape}")
        self.times, self.q_stage, self.h = t, q_stage, checks.positive("h", h, "[h]")
        self.D_min = checks.real("D_min", D_min, "[h^-1]")
        self.D_max = checks.real("D_max", D_max, "[h^-1]", low=self.D_min)
        if led is not None:
            checks.instance("led", led, LightBounds, "a LightBounds (the LED) or None")
        self.led = led
        self.n = n
        self.k = 0
        self.x, self.xa, self.y = np.empty(N), np.empty(N), np.empty(N)
        self.D = np.full(N, math.nan)
        self.q_led = np.full(N, led.q_init if led is not None else 0.0)
        """The LED light of each reactor [µmol m^-2 s^-1]: held over the last interval (q_init before the first);
        0 without an LED."""
        self._lc, self._work = scratch(N)
        self._nofig = no_figures()
        _start(self.x, self.y, X0, self.noise, self.eps)

    @property
    def N(self) -> int:
        """Number of reactors."""
        return int(self.x.size)

    @property
    def done(self) -> bool:
        """True at the horizon (no interval left)."""
        return self.k >= self.n

    def clip(self, u: float | Array) -> Array:
        """D [h^-1] of each reactor as the pump applies it: u clipped to the bounds (a non-finite u gives D_min).

        Parameters
        ----------
        u : float or ndarray, shape (N,)
            D each controller asked for [h^-1].
        """
        return self._move(False, u, None)[0]

    def clip_led(self, q_led: float | Array | None) -> Array:
        """The LED light [µmol m^-2 s^-1] each reactor would apply now for ``q_led`` (:meth:`step`), nothing moved.

        Parameters
        ----------
        q_led : float or ndarray, shape (N,), or None
            LED light asked for [µmol m^-2 s^-1] (None or nan: hold).

        Returns
        -------
        ndarray, shape (N,)
            The LED light applied [µmol m^-2 s^-1]; zeros for a plant without an LED and ``q_led`` None.

        Raises
        ------
        ValueError
            On a ``q_led`` given (not None) to a plant without an LED, or of another shape than () or (N,).
        """
        return self._move(False, self.D_min, q_led)[1]

    def step(self, u: float | Array, q_led: float | Array | None = None) -> Array:
        """Apply u [h^-1] (clipped, :meth:`clip`) over [t_k, t_k+1] and move to sample k+1; the D applied (N,).

        Parameters
        ----------
        u : float or ndarray, shape (N,)
            D each controller asked for [h^-1].
        q_led : float or ndarray, shape (N,), optional
            LED light asked for [µmol m^-2 s^-1] (None or a non-finite entry: hold the LED's light), applied
            through :func:`pbrlab.control.base.clip_light` (rate limit over this interval, then range) and held
            over it (:attr:`q_led`); the LED moves at most rate * Ts per sample (Ts = t[1] - t[0]). Only with an LED
            (``led``); ValueError otherwise.
        """
        if self.done:
            raise RuntimeError(f"the plant is at its horizon t = {float(self.times[self.k]):g} h")
        d = self._move(True, u, q_led)[0]
        self.k += 1
        return d

    def _move(self, more: bool, u: float | Array, q_led: float | Array | None) -> tuple[Array, Array]:
        """The core's step at sample k (``more``: and the interval; otherwise on copies): (D, LED light) applied."""
        lanes = self._lanes("u", u)
        led = self.led
        if led is None and q_led is not None:
            raise ValueError("q_led: this plant has no LED (pass led=LightBounds(...))")
        qu = self._lanes("q_led", math.nan if q_led is None else q_led)
        D, ql = (self.D, self.q_led) if more else (np.array(self.D), np.array(self.q_led))
        q_step = led.rate * float(self.times[1] - self.times[0]) if led is not None else 0.0  # rate * Ts
        lo, hi = (led.q_min, led.q_max) if led is not None else (0.0, 0.0)
        _step(self.k, more, lanes, D, self.x, self.xa, self.y, self.eps, self.noise, self.q_stage, self.h, self.P,
              self._lc, self._work, self.D_min, self.D_max, led is not None, qu, ql, lo, hi, q_step, *self._nofig)
        return D.copy(), ql.copy()

    def _lanes(self, name: str, u: float | Array) -> Array:
        """u as N lanes (TypeError for a non-number, ValueError for another shape)."""
        a = checks.numeric(name, u)
        if a.shape not in ((), (self.N,)):
            what = "one D [h^-1]" if name == "u" else "one light [µmol m^-2 s^-1]"
            raise ValueError(f"{name} must be {what} or one per reactor ({self.N}), got shape {a.shape}")
        return np.ascontiguousarray(np.broadcast_to(a, (self.N,)))


__all__ = ["Core", "actuate", "alive", "bare", "interval", "interval_led", "light_at", "measure", "no_figures", "pump",
           "pump_at", "row"]
