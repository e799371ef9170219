"""The one module of value checks: each rule once, in a scalar and an array form.

Every public function of pbrlab checks its arguments up front with these, so a bad value
gives one line that names the argument, the value and what is allowed, and the same rule
reads the same everywhere (parameter dataclasses, controllers, spec readers, the live
configuration, faults, the Gymnasium environments):

* :func:`real` (and :func:`reals` for arrays): a real number, finite unless told otherwise,
  inside an interval whose ends may be open or closed. A ``bool`` is not a number
  (``TypeError``), nor is a string (``TypeError``: ``Ts="0.1"`` is refused, not read).
* :func:`positive`, :func:`nonnegative`, :func:`nonzero`, :func:`fraction`: the common
  intervals, spelled once.
* :func:`integer` (and :func:`integers`): an integer (a float with an integral value is
  refused: a count is a count), inside bounds; sizes are always bounded from above.
* :func:`choice`: one of a fixed set of strings.
* :func:`flag`: a ``bool`` and nothing else.
* :func:`instance`: an object of a given class (a ``Bounds``, a model), TypeError otherwise.
* :func:`numeric`: an array of real numbers whatever their values (the type half of :func:`reals`,
  for a caller that words its own rule on the values).

Failures raise :class:`TypeError` for a value of the wrong type and :class:`ValueError` for
a value of the right type outside what is allowed, both with the message
``"NAME must be RULE [UNIT], got VALUE"``. Values are quoted shortened (:func:`show`): a
huge integer or a deeply nested list still gives one short line.

This module imports nothing of pbrlab (it sits below every layer, the models included).

Examples
--------
>>> positive("Ts", 0.1, "h")
0.1
>>> positive("Ts", True, "h")
Traceback (most recent call last):
...
TypeError: Ts must be a real number > 0 h, got True (a bool)
>>> real("q0", -1.0, "µmol m^-2 s^-1", low=0.0)
Traceback (most recent call last):
...
ValueError: q0 must be finite and >= 0 µmol m^-2 s^-1, got -1.0
"""

from __future__ import annotations

import math
import numbers
import reprlib
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

SIZE_MAX = 10**8
"""Default upper bound of a size or count argument (runs, samples, environments, sub-steps)."""
NOISE_MAX = 1.0
"""A measurement's noise sd must stay below this fraction of its value: at 1 a sixth of the readings would be < 0
(the rule of :func:`noise_level`, for y and every sensor)."""
Q0_MAX = 1e6
"""Largest incident light accepted [µmol m^-2 s^-1]: some 500 times full sunlight (:data:`pbrlab.models.Q0_MAX`;
here so that the layers under the models, the LED's bounds among them, check it too)."""


class _Short(reprlib.Repr):
    """``repr`` cut short: a few items and levels of a container, no integer spelled out past 40 digits."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel, self.maxstring, self.maxother = 3, 60, 60

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() <= 128:
            return repr(x)
        digits = math.floor((x.bit_length() - 1) * math.log10(2)) + 1  # of |x|, within one
        return f"{'-' if x < 0 else ''}<an integer of about {digits} digits>"


_SHORT = _Short()


def show(v: object) -> str:
    """``repr(v)`` shortened for a message: safe for huge integers and deeply nested lists.

    Parameters
    ----------
    v : object
        Any value.
    """
    if isinstance(v, np.generic):
        v = v.item()
    return _SHORT.repr(v)


def _num(v: float) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


def _interval(low: float | None, low_open: bool, high: float | None, high_open: bool) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {_num(low)}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {_num(high)}")
    return " and ".join(parts)


def _rule(kind: str, low: float | None, low_open: bool, high: float | None, high_open: bool,
          finite: bool, unit: str) -> str:
    text = _interval(low, low_open, high, high_open)
    if finite:
        text = f"finite and {text}" if text else "finite"
    if kind:
        text = f"{kind} {text}" if text else kind
    return f"{text} {unit}".rstrip() if unit else text


def _fail(exc: type[Exception], name: str, rule: str, value: object, note: str = "") -> Exception:
    return exc(f"{name} must be {rule}, got {show(value)}{note}")


def real(name: str, value: Any, unit: str = "", *, low: float | None = None, low_open: bool = False,
         high: float | None = None, high_open: bool = False, finite: bool = True) -> float:
    """``value`` as a float, or TypeError / ValueError naming ``name``.

    Parameters
    ----------
    name : str
        The argument's name, first in the message.
    value : object
        A real number (int, float or a numpy scalar; not a bool, not a string).
    unit : str
        Its unit, quoted in the message.
    low, high : float, optional
        Bounds, closed unless ``low_open`` / ``high_open``.
    finite : bool
        Refuse nan and inf (default). With False, nan is refused still and an infinity passes
        the bounds' test like any number.
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        note = " (a bool)" if isinstance(value, bool | np.bool_) else ""
        rule = _rule("a real number", low, low_open, high, high_open, False, unit)
        raise _fail(TypeError, name, rule, value, note) from None
    try:
        x = float(value)
    except OverflowError:  # an int beyond the float range
        x = -math.inf if value < 0 else math.inf
    ok = math.isfinite(x) if finite else not math.isnan(x)
    if ok and low is not None:
        ok = x > low if low_open else x >= low
    if ok and high is not None:
        ok = x < high if high_open else x <= high
    if not ok:
        raise _fail(ValueError, name, _rule("", low, low_open, high, high_open, finite, unit), value)
    return x


def positive(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float, finite and > 0; TypeError / ValueError naming ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : float
        The value, in ``unit``.
    unit : str
        Its unit.
    """
    return real(name, value, unit, low=0.0, low_open=True)


def nonnegative(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float, finite and >= 0; TypeError / ValueError naming ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : float
        The value, in ``unit``.
    unit : str
        Its unit.
    """
    return real(name, value, unit, low=0.0)


def nonzero(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float, finite and != 0; TypeError / ValueError naming ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : float
        The value, in ``unit``.
    unit : str
        Its unit.
    """
    x = real(name, value, unit)
    if x == 0.0:
        raise _fail(ValueError, name, f"finite and nonzero {unit}".rstrip(), value)
    return x


def fraction(name: str, value: Any, *, high_open: bool = False) -> float:
    """``value`` as a float in [0, 1] (or [0, 1) with ``high_open``); TypeError / ValueError otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : float
        A dimensionless fraction.
    high_open : bool
        Refuse 1.
    """
    return real(name, value, low=0.0, high=1.0, high_open=high_open)


def noise_level(name: str, value: Any) -> float:
    """A measurement's relative noise sd, a fraction of the value in [0, :data:`NOISE_MAX`); else a Type/ValueError.

    Parameters
    ----------
    name : str
        The argument's name.
    value : float
        The noise sd as a fraction of the measured value (dimensionless).
    """
    return real(name, value, "(a fraction of the value)", low=0.0, high=NOISE_MAX, high_open=True)


def noise_levels(name: str, values: Any, *, shape: tuple[int, ...] | None = None) -> NDArray[np.float64]:
    """The array form of :func:`noise_level` (one level per run, say).

    Parameters
    ----------
    name : str
        The argument's name.
    values : array_like
        Noise sds as fractions of the value (dimensionless).
    shape : tuple of int, optional
        The shape required.
    """
    return reals(name, values, "(a fraction of the value)", low=0.0, high=NOISE_MAX, high_open=True, shape=shape)


def reading(name: str, value: Any) -> float:
    """A measured value as a float, nan and inf allowed (a bad reading); a bool or a non-number is a TypeError.

    Parameters
    ----------
    name : str
        The argument's name.
    value : float
        The reading (its sensor's unit).
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise _fail(TypeError, name, "a real number (nan for a bad reading)", value,
                    " (a bool)" if isinstance(value, bool | np.bool_) else "")
    try:
        return float(value)
    except OverflowError:  # an int beyond the float range
        return -math.inf if value < 0 else math.inf


def integer(name: str, value: Any, *, low: int | None = None, high: int | None = SIZE_MAX) -> int:
    """``value`` as an int inside [low, high]; TypeError / ValueError naming ``name`` otherwise.

    A bool or a float (even 3.0) is refused: a count is an integer.

    Parameters
    ----------
    name : str
        The argument's name.
    value : int
        An integer (Python or numpy).
    low, high : int, optional
        Closed bounds; ``high`` defaults to :data:`SIZE_MAX` (pass None for none).
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        note = " (a bool)" if isinstance(value, bool | np.bool_) else ""
        raise _fail(TypeError, name, _rule("an integer", low, False, high, False, False, ""), value, note)
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise _fail(ValueError, name, _rule("an integer", low, False, high, False, False, ""), value)
    return v


def choice(name: str, value: Any, allowed: Iterable[str]) -> str:
    """``value`` if it is one of ``allowed`` (strings); TypeError / ValueError naming ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : str
        The value.
    allowed : iterable of str
        The allowed values, in the order the message lists them.
    """
    allowed = tuple(allowed)
    if not isinstance(value, str):
        raise _fail(TypeError, name, f"one of {', '.join(allowed)}", value)
    if value not in allowed:
        raise _fail(ValueError, name, f"one of {', '.join(allowed)}", value)
    return value


def flag(name: str, value: Any) -> bool:
    """``value`` if it is a bool (numpy's included); TypeError naming ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : bool
        The value.
    """
    if not isinstance(value, bool | np.bool_):
        raise _fail(TypeError, name, "True or False", value)
    return bool(value)


def instance(name: str, value: Any, types: type | tuple[type, ...], what: str) -> Any:
    """``value`` if it is an instance of ``types``; TypeError naming ``name`` and ``what`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name.
    value : object
        The value.
    types : type or tuple of type
        The classes allowed.
    what : str
        What is allowed, in words (e.g. ``"a pbrlab.control.Bounds"``).
    """
    if not isinstance(value, types):
        raise _fail(TypeError, name, what, value)
    return value


def numeric(name: str, values: Any, *, shape: tuple[int, ...] | None = None,
            max_size: int = SIZE_MAX) -> NDArray[np.float64]:
    """``values`` as a float array of real numbers (no bools, no strings), nan and inf included.

    The type half of :func:`reals`, for a caller that states its own rule on the values.

    Parameters
    ----------
    name : str
        The argument's name.
    values : array_like
        Real numbers.
    shape : tuple of int, optional
        The shape required.
    max_size : int
        Most entries allowed.
    """
    return _array(name, values, shape, max_size).astype(float, copy=False)


def _array(name: str, values: Any, shape: tuple[int, ...] | None, max_size: int) -> np.ndarray:
    """``values`` as a numeric ndarray (bool, string and other entries refused), of ``shape``, at most max_size."""
    try:
        arr = np.asarray(values)
    except ValueError:  # ragged nesting
        raise TypeError(f"{name} must be an array of numbers, got {show(values)}") from None
    if not isinstance(values, np.ndarray) and arr.dtype.kind in "iuf" and arr.size <= 100_000 and any(
            isinstance(v, bool | np.bool_) for v in np.asarray(values, dtype=object).reshape(-1)):
        raise TypeError(f"{name} must hold numbers only, got {show(values)}")  # [0, True] is not [0, 1]
    if arr.dtype.kind == "O":
        flat = arr.reshape(-1)
        if any(isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real) for v in flat):
            raise TypeError(f"{name} must hold numbers only, got {show(values)}")
        try:
            arr = arr.astype(float)
        except (TypeError, ValueError, OverflowError):
            raise TypeError(f"{name} must hold numbers only, got {show(values)}") from None
    if arr.dtype.kind not in "iuf":
        what = "booleans" if arr.dtype.kind == "b" else f"dtype {arr.dtype}"
        raise TypeError(f"{name} must hold numbers, got {what}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if arr.size > max_size:
        raise ValueError(f"{name} must have at most {max_size} values, got {arr.size}")
    return arr


def reals(name: str, values: Any, unit: str = "", *, low: float | None = None, low_open: bool = False,
          high: float | None = None, high_open: bool = False, finite: bool = True,
          shape: tuple[int, ...] | None = None, max_size: int = SIZE_MAX) -> NDArray[np.float64]:
    """The array form of :func:`real`: ``values`` as a float array whose every entry obeys the rule.

    The message quotes the first bad entry and its index.

    Parameters
    ----------
    name : str
        The argument's name.
    values : array_like
        Real numbers (no bools, no strings).
    unit : str
        Their unit.
    low, high, low_open, high_open, finite
        As :func:`real`.
    shape : tuple of int, optional
        The shape required.
    max_size : int
        Most entries allowed.
    """
    arr = _array(name, values, shape, max_size).astype(float, copy=False)
    ok = np.isfinite(arr) if finite else ~np.isnan(arr)
    if low is not None:
        ok &= (arr > low) if low_open else (arr >= low)
    if high is not None:
        ok &= (arr < high) if high_open else (arr <= high)
    if not ok.all():
        idx = tuple(int(i) for i in np.unravel_index(int(np.argmin(ok)), arr.shape)) if arr.ndim else ()
        at = f" at index {idx[0] if len(idx) == 1 else idx}" if arr.ndim else ""
        raise ValueError(f"every entry of {name} must be {_rule('', low, low_open, high, high_open, finite, unit)}, "
                         f"got {show(arr[idx])}{at}")
    return arr


def integers(name: str, values: Any, *, low: int | None = None, high: int | None = None,
             shape: tuple[int, ...] | None = None, max_size: int = SIZE_MAX) -> NDArray[np.int64]:
    """The array form of :func:`integer`: ``values`` as an int64 array, each entry inside [low, high].

    Parameters
    ----------
    name : str
        The argument's name.
    values : array_like
        Integers (no bools, no floats).
    low, high : int, optional
        Closed bounds.
    shape : tuple of int, optional
        The shape required.
    max_size : int
        Most entries allowed.
    """
    raw = _array(name, values, shape, max_size)
    if raw.size and raw.dtype.kind not in "iu":
        raise TypeError(f"{name} must hold integers, got dtype {raw.dtype}")
    if raw.dtype.kind == "u" and raw.size and int(raw.max()) > np.iinfo(np.int64).max:
        raise ValueError(f"every entry of {name} must be <= {np.iinfo(np.int64).max}, got {show(raw.max())}")
    arr = raw.astype(np.int64)
    ok = np.ones(arr.shape, bool)
    if low is not None:
        ok &= arr >= low
    if high is not None:
        ok &= arr <= high
    if not ok.all():
        bad = arr.reshape(-1)[int(np.argmin(ok.reshape(-1)))]
        raise ValueError(f"every entry of {name} must be {_rule('an integer', low, False, high, False, False, '')}, "
                         f"got {show(bad)}")
    return arr


__all__ = ["NOISE_MAX", "Q0_MAX", "SIZE_MAX", "choice", "flag", "fraction", "instance", "integer", "integers",
           "noise_level", "noise_levels", "nonnegative", "nonzero", "numeric", "positive", "reading", "real", "reals",
           "show"]
