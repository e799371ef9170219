"""exp and log of at most 1 ulp, written for numba so that a loop over runs vectorizes (SIMD lanes).

``math.exp`` and ``math.log`` compile to calls into the C library, which stop LLVM's loop
vectorizer: a loop over 64 runs that evaluates the growth rate then runs one run at a time.
The two functions here are plain arithmetic and bit operations (a range reduction, a polynomial,
a scaling by a power of two, and selects for the special values), so the same loop runs 4 or 8
runs per instruction. They give the same bits in a vector lane and in scalar code, on every
x86-64 or ARM machine (no fused multiply-add is formed: numba compiles without ``fastmath``),
whether or not Intel's SVML is installed: the results of pbrlab do not depend on it.

Accuracy (tests/models/test_vmath.py holds both against numpy's extended-precision exp and log
over the whole double range): at most 1 ulp, normal and subnormal results alike;
``exp(x)`` is inf above 709.78 and 0 below -745.13, ``log(0)`` is -inf, ``log(x < 0)`` nan, and
nan and inf pass as the C library passes them.
"""

from __future__ import annotations

import struct

from .. import jit as nb

JIT = dict(cache=True, nogil=True, error_model="numpy")
"""Options of every compiled function of pbrlab (cached on disk; numpy semantics for 1/0)."""


@nb.intrinsic
def as_int(typingctx, x):
    """The bits of a float64 as an int64 (a bit cast, no conversion)."""
    from llvmlite import ir
    from numba import types

    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@nb.intrinsic
def as_float(typingctx, i):
    """The float64 whose bits are the int64 ``i`` (a bit cast, no conversion)."""
    from llvmlite import ir
    from numba import types

    if i != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


def _bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


# -- exp ---------------------------------------------------------------------------------------------------------
_SHIFT = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer held in the low bits
_SHIFT_BITS = _bits(_SHIFT)
_INV_LN2 = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # ln 2 with 32 trailing zero bits: k * _LN2_HI is exact for |k| < 2**11
_LN2_LO = 1.90821492927058770002e-10
# exp(r) - 1 - r = sum_{n >= 2} r^n / n! on |r| <= ln 2 / 2: Taylor to n = 13 leaves 4e-18 (0.04 ulp)
_E2, _E3, _E4, _E5, _E6, _E7 = 0.5, 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040
_E8, _E9, _E10, _E11, _E12, _E13 = 1 / 40320, 1 / 362880, 1 / 3628800, 1 / 39916800, 1 / 479001600, 1 / 6227020800
_X_HI, _X_LO = 710.0, -746.0  # beyond these exp is inf and 0; the scaling below gets them right inside


@nb.njit(inline="always", **JIT)
def _exp_parts(x):
    """(y, k) with e**x = y 2**k, y in [sqrt(1/2), sqrt(2)], for a finite x in [_X_LO, _X_HI]."""
    t = x * _INV_LN2 + _SHIFT
    kf = t - _SHIFT  # k = round(x / ln 2)
    k = as_int(t) - _SHIFT_BITS
    hi = x - kf * _LN2_HI  # exact
    lo = kf * _LN2_LO
    r = hi - lo
    dr = (hi - r) - lo  # r + dr = x - k ln 2 to about 2**-100
    p = r * r * (_E2 + r * (_E3 + r * (_E4 + r * (_E5 + r * (_E6 + r * (_E7 + r * (_E8 + r * (
        _E9 + r * (_E10 + r * (_E11 + r * (_E12 + r * _E13)))))))))))
    return 1.0 + (r + (p + dr)), k


@nb.njit(inline="always", **JIT)
def exp(x):
    """e**x for a float64 x, within 1 ulp (vectorizable: no call, no branch that LLVM cannot make a select)."""
    y, k = _exp_parts(min(max(x, _X_LO), _X_HI))
    k1 = k >> 1  # two powers of two, each a normal number, so that subnormal results round once
    k2 = k - k1
    y = y * as_float((k1 + 1023) << 52) * as_float((k2 + 1023) << 52)
    return y if x == x else x


EXP_NORMAL = 708.0
"""|x| up to which :func:`exp_normal` holds: e**x is a normal number there."""


@nb.njit(inline="always", **JIT)
def exp_normal(x):
    """The bits of :func:`exp` for -EXP_NORMAL <= x <= EXP_NORMAL (meaningless elsewhere, nan included).

    The same range reduction and polynomial, without the clamp, the nan test and the second power of
    two that :func:`exp` needs for the other arguments (a caller tests the range and redoes the rest).
    """
    y, k = _exp_parts(x)
    return y * as_float((k + 1023) << 52)


# -- log ---------------------------------------------------------------------------------------------------------
_SQRT_HALF_BITS = _bits(0.7071067811865476)
_TWO54 = 18014398509481984.0
_TINY = 2.2250738585072014e-308  # smallest normal
# fdlibm's e_log.c: log(1 + f) = f - f^2/2 + s (f^2/2 + R(s^2)), s = f / (2 + f), |f| <= sqrt(2) - 1
_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5, _LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_INF = float("inf")
_NAN = float("nan")


@nb.njit(inline="always", **JIT)
def _log_of(xs, sub):
    """log of x = xs (sub False) or of x = xs 2**-54 (sub True: xs = x 2**54, x subnormal), xs positive normal."""
    ix = as_int(xs)
    tmp = ix - _SQRT_HALF_BITS
    k = tmp >> 52  # x = 2**k z, z in [sqrt(1/2), sqrt(2))
    z = as_float(ix - (k << 52))
    dk = float(k - 54) if sub else float(k)
    f = z - 1.0  # exact
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z2 = s * s
    w = z2 * z2
    R = z2 * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7))) + w * (_LG2 + w * (_LG4 + w * _LG6))
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + R) + dk * _LN2_LO)) - f)


@nb.njit(inline="always", **JIT)
def log(x):
    """Natural logarithm of a float64 x, within 1 ulp (vectorizable, as :func:`exp`)."""
    sub = x < _TINY
    y = _log_of(x * _TWO54 if sub else x, sub)
    if not x > 0.0:
        y = -_INF if x == 0.0 else _NAN
    return x if x == _INF else y


@nb.njit(inline="always", **JIT)
def log_normal(x):
    """The bits of :func:`log` for a positive normal finite x (meaningless elsewhere: see :func:`is_normal`)."""
    return _log_of(x, False)


@nb.njit(inline="always", **JIT)
def is_normal(x):
    """Whether x is a positive normal finite float64, where :func:`log_normal` holds (nan: False; no branch)."""
    return (x >= _TINY) & (x < _INF)


__all__ = ["EXP_NORMAL", "JIT", "as_float", "as_int", "exp", "exp_normal", "is_normal", "log", "log_normal"]
