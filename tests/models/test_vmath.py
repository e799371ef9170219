"""The vectorizable exp and log of pbrlab.models.vmath: at most 1 ulp over the whole double range.

The reference is numpy's exp and log in extended precision (x86's 80-bit long double, 11 more bits than a
double: its own error is below 1/1000 ulp of a double), so the measured error is the functions' own. The error
is counted in ulps of the exact value's double neighbourhood (numpy.spacing of the reference rounded to double).
"""

import numba as nb
import numpy as np
import pytest

from pbrlab import jit
from pbrlab.models import vmath

# numba code outside pbrlab that calls an inline="always" function of pbrlab must find numba loaded: typing a
# lazy stand-in inside such a caller (jit.LazyDispatcher._numba_type_) inlines the callee's IR with its globals
# unresolved (NameError: as_int), so this file, run alone, loads numba before compiling its loops
jit.load()

LONG = np.finfo(np.longdouble).nmant >= 63
needs_long = pytest.mark.skipif(not LONG, reason="needs an extended-precision long double (x86)")


@nb.njit
def _exp(a):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = vmath.exp(a[i])
    return out


@nb.njit
def _log(a):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = vmath.log(a[i])
    return out


def _ulps(y: np.ndarray, x: np.ndarray, fn) -> np.ndarray:
    ref = fn(x.astype(np.longdouble))
    ulp = np.spacing(np.abs(ref.astype(np.float64))).astype(np.longdouble)
    return np.abs((y.astype(np.longdouble) - ref) / ulp).astype(float)


@needs_long
def test_exp_within_one_ulp():
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-745.1, 709.78, 400_000),  # every binade of the result, subnormal ones too
                        rng.uniform(-1.0, 1.0, 200_000), rng.uniform(-1e-8, 1e-8, 50_000),
                        np.linspace(-0.3466, 0.3466, 50_001),  # the reduced range end to end
                        np.arange(-1074, 1024) * np.log(2.0)])  # near the reduction's switch points
    err = _ulps(_exp(x), x, np.exp)
    assert err.max() <= 1.0, x[np.argmax(err)]


@needs_long
def test_log_within_one_ulp():
    rng = np.random.default_rng(8)
    x = np.concatenate([10.0 ** rng.uniform(-307.5, 308.2, 400_000), rng.uniform(0.5, 2.0, 200_000),
                        1.0 + rng.uniform(-1e-6, 1e-6, 50_000), 10.0 ** rng.uniform(-323.3, -307.7, 50_000),
                        np.sqrt(0.5) * (1.0 + np.linspace(-1e-12, 1e-12, 1001))])  # the reduction's switch point
    err = _ulps(_log(x), x, np.log)
    assert err.max() <= 1.0, x[np.argmax(err)]


def test_special_values_as_the_c_library():
    x = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 800.0, -800.0, 709.79, -745.14, 5e-324])
    y = np.array([0.0, -0.0, 1.0, np.inf, -np.inf, np.nan, -1.0, -5e-324])
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(_exp(x), np.exp(x))
        np.testing.assert_array_equal(_log(y), np.log(y))


@nb.njit
def _normal_forms(x, y):
    e, lg, ok = np.empty_like(x), np.empty_like(y), np.empty(y.size, dtype=np.bool_)
    for i in range(x.size):
        e[i] = vmath.exp_normal(x[i])
    for i in range(y.size):
        lg[i], ok[i] = vmath.log_normal(y[i]), vmath.is_normal(y[i])
    return e, lg, ok


def test_the_normal_forms_give_the_bits_of_exp_and_log_where_they_hold():
    """exp_normal on [-EXP_NORMAL, EXP_NORMAL] and log_normal on the positive normal numbers are exp and log, bit
    for bit (the lanes of kernels.rates use them there and redo every other lane with exp and log)."""
    rng = np.random.default_rng(9)
    E = vmath.EXP_NORMAL
    x = np.concatenate([rng.uniform(-E, E, 300_000), [-E, E, 0.0, -0.0], np.arange(-1021, 1022) * np.log(2.0)])
    y = np.concatenate([10.0 ** rng.uniform(-307.6, 308.2, 300_000), [np.finfo(float).tiny, np.finfo(float).max,
                                                                     1.0, np.sqrt(0.5)]])
    e, lg, ok = _normal_forms(x, y)
    assert np.all(np.exp(-E) >= np.finfo(float).tiny) and np.isfinite(np.exp(E))  # e**x is normal on the range
    np.testing.assert_array_equal(e, _exp(x))
    np.testing.assert_array_equal(lg, _log(y))
    assert ok.all()
    odd = np.array([0.0, -0.0, -1.0, 5e-324, np.finfo(float).tiny * (1 - 2**-52), np.inf, -np.inf, np.nan])
    assert not _normal_forms(x[:1], odd)[2].any()
