"""A conformance check of the controller protocol, in the spirit of Gymnasium's ``check_env``.

:func:`check_controller` feeds a controller ordinary and hostile samples and raises
:class:`ControllerCheckError`, naming the sample, at the first breach of the protocol of
:mod:`pbrlab.control.base`: ``step`` returns a finite D within the bounds for any sample,
``reset()`` returns to start-up, and the same samples give the same D.
"""

from __future__ import annotations

import copy
import math
import numbers
from collections.abc import Iterator, Sequence
from dataclasses import replace
from typing import Any

from .. import checks
from .base import Bounds, Controller, Sample

__all__ = ["ControllerCheckError", "check_controller"]

NOMINAL = "nominal"
WARM_UP = 30
"""Good samples before a hostile one: more than the iP's window of 15 (the paper's tau / Ts)."""
AFTER = 10
"""Good samples after a hostile one (recovery must stay finite and within bounds too)."""
BURST = 20
"""Length of a run of lost measurements (y = nan), after which good samples return."""
N_SAMPLES_MAX = 10**6
"""Most nominal samples :func:`check_controller` feeds (a count)."""
IRREGULAR = (1.0, 0.5, 1.7, 1.0, 3.0, 0.01, 1.0, 25.0, 1.0, 0.999999)
"""Gaps between samples [multiples of Ts] of the irregular-time sequence."""


class ControllerCheckError(AssertionError):
    """A controller broke the protocol; the message names the sample and what was wrong."""


def _hostile(y_ref: float, q0: float, D_max: float) -> list[tuple[str, dict[str, Any]]]:
    """(label, fields of Sample to replace) for every hostile sample."""
    big, tiny = 1e300, 1e-323
    cases: list[tuple[str, dict[str, Any]]] = []
    for v in (math.nan, math.inf, -math.inf, 0.0, -y_ref, -big, big, tiny):
        cases.append((f"y = {v!r}", {"y": v}))
    for v in (0.0, tiny, -y_ref, big, math.inf, math.nan):
        cases.append((f"y_ref = {v!r}", {"y_ref": v}))
    for v in (math.nan, math.inf, -big, big):
        cases.append((f"y_ref_dot = {v!r}", {"y_ref_dot": v}))
    for v in (math.nan, math.inf, -q0, 0.0, big):
        cases.append((f"q0 = {v!r}", {"q0": v}))
    for v in (math.nan, math.inf, -1.0, 10.0 * D_max + 1.0, big):
        cases.append((f"u_prev = {v!r}", {"u_prev": v}))
    cases.append(("every field nan", dict.fromkeys(("t", "y", "y_ref", "y_ref_dot", "q0", "u_prev"), math.nan)))
    cases.append(("y = 1e300 with y_ref = 1e-323", {"y": big, "y_ref": tiny}))
    cases.append(("y = 1e-323 with y_ref = 1e300", {"y": tiny, "y_ref": big}))
    return cases


def _nominal(n: int, Ts: float, y_ref: float, q0: float) -> list[Sample]:
    """A plausible run: y settling on a reference that halves half-way, under a light that drops."""
    out, half = [], n // 2
    for k in range(n):
        r, light, j = (y_ref, q0, k) if k < half else (0.5 * y_ref, q0 / 6.0, k - half)
        y = r * (1.0 + 0.3 * math.cos(0.7 * k) * math.exp(-0.05 * j))  # a decaying oscillation about r
        out.append(Sample(t=k * Ts, y=y, y_ref=r, q0=light))
    return out


def _time_cases(nominal: Sequence[Sample], Ts: float) -> Iterator[tuple[str, list[Sample]]]:
    """Sequences whose clock misbehaves: repeated, backward, jumping, non-finite, irregular."""
    w = WARM_UP
    head, tail = list(nominal[:w]), nominal[w:w + AFTER]
    t_last = head[-1].t

    def shifted(dt: float) -> list[Sample]:  # the tail moved so that it starts dt after the last head sample
        return [replace(s, t=t_last + dt + (s.t - tail[0].t)) for s in tail]

    yield "repeated time", head + [replace(tail[0], t=t_last)] + shifted(Ts)
    yield "backward time", head + [replace(tail[0], t=t_last - 3.0 * Ts)] + shifted(Ts)
    yield "a gap of 2.5 Ts", head + shifted(2.5 * Ts)
    yield "a gap of 1e6 h", head + shifted(1e6)
    for v in (math.nan, math.inf, -math.inf):
        yield f"t = {v!r}", head + [replace(tail[0], t=v)] + shifted(2.0 * Ts)
    t, seq = 0.0, []
    for k, s in enumerate(nominal[:w + AFTER]):
        seq.append(replace(s, t=t))
        t += IRREGULAR[k % len(IRREGULAR)] * Ts
    yield "irregular gaps", seq


def _sequences(nominal: Sequence[Sample], Ts: float, y_ref: float, q0: float,
               D_max: float) -> Iterator[tuple[str, list[Sample]]]:
    """Every hostile sequence, each run from reset(): at start-up, and after a warm-up."""
    w = WARM_UP
    for label, fields in _hostile(y_ref, q0, D_max):
        yield f"{label} at start-up", [replace(nominal[0], **fields)] + list(nominal[1:1 + AFTER])
        yield f"{label} after {w} samples", list(nominal[:w]) + [replace(nominal[w], **fields)] + list(
            nominal[w + 1:w + 1 + AFTER])
    burst = [replace(x, y=math.nan) for x in nominal[w:w + BURST]]
    yield f"y = nan for {BURST} samples", list(nominal[:w]) + burst + list(nominal[w + BURST:w + BURST + AFTER])
    yield from _time_cases(nominal, Ts)


def _name(controller: object) -> str:
    return type(controller).__name__


def _run(controller: Controller, samples: Sequence[Sample], label: str, bounds: Bounds) -> list[float]:
    """D for each sample, checked: a real number, finite, within the bounds."""
    out = []
    for i, s in enumerate(samples):
        where = f"sample {i} of the sequence '{label}': {s!r}"
        try:
            D = controller.step(s)
        except Exception as exc:  # any exception breaks the protocol: report it with the sample
            raise ControllerCheckError(f"{_name(controller)}.step raised {type(exc).__name__}: {exc} at {where}; "
                                       "the protocol promises a finite D for any sample") from exc
        try:
            x = float(D) if isinstance(D, numbers.Real) and not isinstance(D, bool) else math.nan
        except OverflowError:  # an int past the float range (10**400)
            x = math.inf
        if not math.isfinite(x):
            raise ControllerCheckError(f"{_name(controller)}.step returned D = {checks.show(D)} at {where}; D must "
                                       "be a finite number [h^-1]")
        if not bounds.D_min <= x <= bounds.D_max:
            raise ControllerCheckError(f"{_name(controller)}.step returned D = {D!r} h^-1 at {where}; D must lie "
                                       f"within [{bounds.D_min:g}, {bounds.D_max:g}] h^-1")
        out.append(x)
    return out


def _reset(controller: Controller, after: str) -> None:
    try:
        controller.reset()
    except Exception as exc:
        raise ControllerCheckError(f"{_name(controller)}.reset() raised {type(exc).__name__}: {exc} "
                                   f"(after {after})") from exc


def _compare(got: list[float], want: list[float], samples: Sequence[Sample], what: str) -> None:
    for i, (a, b) in enumerate(zip(got, want, strict=True)):
        if a != b:
            raise ControllerCheckError(f"{what}: sample {i} of the nominal sequence, {samples[i]!r}, gave "
                                       f"D = {b!r} first and D = {a!r} now")


def check_controller(controller: Controller, *, Ts: float = 0.1, bounds: Bounds | None = None,
                     y_ref: float = 0.38, q0: float = 600.0, n_samples: int = 80) -> None:
    """Check that a controller keeps the protocol of :mod:`pbrlab.control.base`; raise at the first breach.

    Feeds ``controller`` a nominal run (``n_samples`` samples, a reference step and a light step
    half-way), then, each from ``reset()``, every hostile sample at start-up and after a warm-up of
    30 samples: y nan, +-inf, 0, negative, +-1e300 and 1e-323; y_ref 0, 1e-323, negative, 1e300, inf
    and nan; y_ref_dot and q0 non-finite, negative or huge; u_prev nan, inf, below or far above the
    bounds; every field nan at once; 20 lost measurements (y nan) in a row; and a clock that repeats,
    runs backward, jumps 2.5 Ts or 1e6 h, is non-finite, or ticks at irregular gaps. It checks that

    * every D returned is a finite number within ``bounds`` and no sample makes ``step`` raise;
    * the same samples give the same D: a deep copy of the new controller repeats its D exactly;
    * ``reset()`` restores start-up behaviour: after it, and again after all the hostile
      samples, the nominal run gives exactly the D it gave from new.

    To check your own controller, pass it freshly constructed (the nominal run from new is the
    reference for the reset checks), with its sampling period, and call this in your tests::

        def test_my_controller_keeps_the_protocol():
            check_controller(MyController(Ts=0.05), Ts=0.05)

    :class:`ControllerCheckError` is an :class:`AssertionError`, so pytest reports a breach as a
    failed assertion with the message. The check takes well under a second for the controllers of
    pbrlab (about 2,300 samples).

    Parameters
    ----------
    controller : Controller
        A new controller: an object with ``reset()`` and ``step(sample) -> D`` [h^-1].
    Ts : float
        Sampling period of the samples fed [h], > 0; give the controller's own.
    bounds : Bounds, optional
        Bounds D must lie within [h^-1]; default ``controller.bounds`` if it is a
        :class:`~pbrlab.control.Bounds`, else ``Bounds()`` (0 to 0.5 h^-1).
    y_ref : float
        Reference of the first half of the nominal run [kg m^-3], > 0 (halved in the second half).
    q0 : float
        Incident light of the first half of the nominal run [µmol m^-2 s^-1], > 0 (a sixth of it in
        the second half).
    n_samples : int
        Length of the nominal run [count], at least 60 (a warm-up of 30, 20 hostile samples, 10 after).

    Raises
    ------
    ControllerCheckError
        At the first breach, naming the sample (all its fields), the sequence it belongs to and
        what was wrong; an exception raised by the controller is chained to it.
    TypeError
        If ``controller`` has no ``reset()`` or ``step()``.
    ValueError
        If an argument of the check itself is out of range.

    Examples
    --------
    A constant pump passes; a law that divides by y does not:

    >>> from pbrlab.control import Bounds, check_controller
    >>> class Constant:
    ...     bounds = Bounds(0.0, 0.5)
    ...     def reset(self):
    ...         pass
    ...     def step(self, sample):
    ...         return 0.1
    >>> check_controller(Constant())
    >>> class Naive(Constant):
    ...     def step(self, sample):
    ...         return min(max(0.1 * sample.y_ref / sample.y, 0.0), 0.5)
    >>> check_controller(Naive())
    Traceback (most recent call last):
    ...
    pbrlab.control.check.ControllerCheckError: Naive.step returned D = nan at sample 0 of the sequence
    'y = nan at start-up': Sample(t=0.0, y=nan, ...); D must be a finite number [h^-1]
    """
    if not (callable(getattr(controller, "reset", None)) and callable(getattr(controller, "step", None))):
        raise TypeError(f"a controller needs reset() and step(sample) -> D; {_name(controller)} lacks them")
    Ts = checks.positive("Ts", Ts, "h")
    y_ref = checks.positive("y_ref", y_ref, "kg m^-3")
    q0 = checks.positive("q0", q0, "µmol m^-2 s^-1")
    n_min = WARM_UP + BURST + AFTER
    if isinstance(n_samples, bool) or not isinstance(n_samples, numbers.Integral) or n_samples < n_min:
        raise ValueError(f"n_samples must be an integer >= {n_min}, got {checks.show(n_samples)}")
    if n_samples > N_SAMPLES_MAX:  # issue 16: unbounded sizes
        raise ValueError(f"n_samples must be an integer <= {N_SAMPLES_MAX}, got {checks.show(n_samples)}")
    if bounds is None:
        own = getattr(controller, "bounds", None)
        bounds = own if isinstance(own, Bounds) else Bounds()
    elif not isinstance(bounds, Bounds):
        raise TypeError(f"bounds must be a pbrlab.control.Bounds, got {bounds!r}")

    nominal = _nominal(n_samples, Ts, y_ref, q0)
    try:
        twin = copy.deepcopy(controller)
    except Exception:  # a controller that cannot be copied is checked without its twin
        twin = None
    first = _run(controller, nominal, NOMINAL + " (from new)", bounds)
    name = _name(controller)
    if twin is not None:
        again = _run(twin, nominal, NOMINAL + " (a deep copy of the new controller)", bounds)
        _compare(again, first, nominal, f"{name} is not deterministic: a deep copy of the new "
                                                  "controller, fed the same samples, gave another D")
    _reset(controller, "the nominal sequence")
    _compare(_run(controller, nominal, NOMINAL + " (after reset())", bounds), first, nominal,
             f"{name}.reset() does not restore start-up behaviour (or D is not deterministic)")
    for label, samples in _sequences(nominal, Ts, y_ref, q0, bounds.D_max):
        _reset(controller, f"the sequence '{label}'")
        _run(controller, samples, label, bounds)
    _reset(controller, "the hostile sequences")
    _compare(_run(controller, nominal, NOMINAL + " (after the hostile sequences and reset())", bounds), first,
             nominal, f"{name} keeps state across reset(): after the hostile sequences and reset()")
