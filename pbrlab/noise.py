"""The measurement-noise draws of many runs at once, compiled: numpy's streams, bit for bit.

Run i's stream is ``numpy.random.default_rng(seed_i).standard_normal(n + 1)`` (zeros when its
noise is 0), the stream :func:`pbrlab.simulate.simulate` has always drawn. Building one
``Generator`` per run costs some 20 µs of Python (the ``SeedSequence`` hash), so :func:`noise_draws`
does the same arithmetic in compiled code, the runs spread over numba's threads:

* ``SeedSequence(seed)``: the seed's 32-bit words hashed into a pool of four words and mixed
  (numpy's ``hashmix`` and ``mix``), then ``generate_state(4, uint64)``;
* ``PCG64``: the 128-bit LCG seeded from those four words (state and increment), stepped with
  numpy's multiplier, its output the XSL-RR permutation;
* ``standard_normal``: numpy's 256-layer ziggurat (``random_standard_normal``) on that stream,
  with the tables numba ports from numpy's ``ziggurat_constants.h``.

tests/test_noise.py holds every step to numpy, bit for bit (the PCG64 state of many seeds, seeds
beyond 2**32 and 2**63 - 1 included, and the draws, tail samples included).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r
from numpy.typing import ArrayLike, NDArray

from . import checks

JIT = dict(cache=True, nogil=True, error_model="numpy")
"""Compile options (as :data:`pbrlab.models.kernels.JIT`)."""

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_INIT_A, _MULT_A, _INIT_B, _MULT_B = _U(0x43B0D7E5), _U(0x931E8875), _U(0x8B51F9DD), _U(0x58F38DED)
_MIX_L, _MIX_R = _U(0xCA01F9DD), _U(0x4973F715)
_S16, _S32, _S58, _S11, _S8, _S1 = _U(16), _U(32), _U(58), _U(11), _U(8), _U(1)
_MUL_HI, _MUL_LO = _U(2549297995355413924), _U(4865540595714422341)  # PCG_DEFAULT_MULTIPLIER_128
_KI, _WI, _FI = ki_double.astype(np.uint64), wi_double.astype(np.float64), fi_double.astype(np.float64)
_NOR_R, _NOR_INV_R = float(ziggurat_nor_r), float(ziggurat_nor_inv_r)
_TO_DOUBLE = 1.0 / 9007199254740992.0


@nb.njit(**JIT)
def _hashmix(value, h):
    """numpy's SeedSequence hashmix on 32-bit words held in uint64; h is the hash constant, returned updated."""
    value = (value ^ h) & _M32
    h = (h * _MULT_A) & _M32
    value = (value * h) & _M32
    return value ^ (value >> _S16), h


@nb.njit(**JIT)
def _mix(x, y):
    r = (_MIX_L * x - _MIX_R * y) & _M32
    return r ^ (r >> _S16)


@nb.njit(**JIT)
def seed_state(seed):
    """(state_hi, state_lo, inc_hi, inc_lo): numpy's PCG64(SeedSequence(seed)) after seeding, as uint64 words.

    Parameters
    ----------
    seed : int
        A seed in [0, 2**63 - 1] (dimensionless).
    """
    s = _U(seed)
    words = np.zeros(2, np.uint64)
    nw = 1
    words[0] = s & _M32
    if s >> _S32:
        words[1] = s >> _S32
        nw = 2
    pool = np.zeros(4, np.uint64)
    h = _INIT_A
    for i in range(4):
        pool[i], h = _hashmix(words[i] if i < nw else _U(0), h)
    for i_src in range(4):
        for i_dst in range(4):
            if i_src != i_dst:
                v, h = _hashmix(pool[i_src], h)
                pool[i_dst] = _mix(pool[i_dst], v)
    st = np.zeros(8, np.uint64)
    h = _INIT_B
    for i in range(8):
        v = (pool[i % 4] ^ h) & _M32
        h = (h * _MULT_B) & _M32
        v = (v * h) & _M32
        st[i] = v ^ (v >> _S16)
    v0, v1, v2, v3 = (st[0] | (st[1] << _S32), st[2] | (st[3] << _S32), st[4] | (st[5] << _S32),
                      st[6] | (st[7] << _S32))
    # pcg64_set_seed: initstate = (v0, v1), initseq = (v2, v3); inc = initseq << 1 | 1
    inc_hi, inc_lo = (v2 << _S1) | (v3 >> _U(63)), (v3 << _S1) | _S1
    sh, sl = _step(_U(0), _U(0), inc_hi, inc_lo)
    lo = sl + v1
    sh, sl = sh + v0 + (_S1 if lo < sl else _U(0)), lo
    sh, sl = _step(sh, sl, inc_hi, inc_lo)
    return sh, sl, inc_hi, inc_lo


@intrinsic
def _mulhi(typingctx, a, b):
    """High 64 bits of the 128-bit product of two uint64 (one native multiply)."""
    if a != types.uint64 or b != types.uint64:
        return None

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        return builder.trunc(builder.lshr(p, ir.Constant(i128, 64)), ir.IntType(64))

    return types.uint64(types.uint64, types.uint64), codegen


@nb.njit(**JIT)
def _step(sh, sl, ih, il):
    """state * MULT + inc, mod 2**128, on (high, low) uint64 words."""
    hi = _mulhi(sl, _MUL_LO) + sl * _MUL_HI + sh * _MUL_LO
    lo = sl * _MUL_LO
    out_lo = lo + il
    return hi + ih + (_S1 if out_lo < lo else _U(0)), out_lo


@nb.njit(**JIT)
def _output(sh, sl):
    """PCG's XSL-RR output of a 128-bit state."""
    v = sh ^ sl
    rot = sh >> _S58
    return (v >> rot) | (v << ((_U(64) - rot) & _U(63)))


@nb.njit(**JIT)
def _fill_normal(seed, out):
    """out[:] = numpy.random.default_rng(seed).standard_normal(out.size), bit for bit."""
    sh, sl, ih, il = seed_state(seed)
    j = 0
    while j < out.size:
        sh, sl = _step(sh, sl, ih, il)
        r = _output(sh, sl)
        idx = r & _U(0xFF)
        r = r >> _S8
        rabs = (r >> _S1) & _U(0x000FFFFFFFFFFFFF)
        x = float(rabs) * _WI[idx]
        if r & _S1:
            x = -x
        if rabs < _KI[idx]:
            out[j] = x
            j += 1
            continue
        if idx == 0:
            while True:
                sh, sl = _step(sh, sl, ih, il)
                u1 = float(_output(sh, sl) >> _S11) * _TO_DOUBLE
                sh, sl = _step(sh, sl, ih, il)
                u2 = float(_output(sh, sl) >> _S11) * _TO_DOUBLE
                xx = -_NOR_INV_R * math.log1p(-u1)
                yy = -math.log1p(-u2)
                if yy + yy > xx * xx:
                    out[j] = -(_NOR_R + xx) if (rabs >> _S8) & _S1 else _NOR_R + xx
                    j += 1
                    break
        else:
            sh, sl = _step(sh, sl, ih, il)
            u = float(_output(sh, sl) >> _S11) * _TO_DOUBLE
            if (_FI[idx - 1] - _FI[idx]) * u + _FI[idx] < math.exp(-0.5 * x * x):
                out[j] = x
                j += 1


@nb.njit(parallel=True, **JIT)
def _draws(seeds, noise, out):
    for i in nb.prange(seeds.size):
        if noise[i] > 0.0:
            _fill_normal(seeds[i], out[i])
        else:
            out[i, :] = 0.0


def noise_draws(seeds: ArrayLike, noise: ArrayLike, n: int,
                out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """eps (N, n+1): row i is ``numpy.random.default_rng(seeds[i]).standard_normal(n + 1)``, zeros where noise is 0.

    Parameters
    ----------
    seeds : array_like of int, shape (N,)
        Seed of each run's stream, in [0, 2**63 - 1] (dimensionless).
    noise : float or array_like, shape (N,)
        Relative measurement noise of each run [-], >= 0 (only whether it is > 0 matters here).
    n : int
        Samples per run [count]; each stream has n + 1 values.
    out : ndarray, shape (N, n + 1), optional
        Where to write (C-contiguous float64); a new array when None.

    Returns
    -------
    ndarray, shape (N, n + 1)
        ``out``, filled.
    """
    s = checks.integers("seeds", seeds, low=0, high=2**63 - 1)
    if s.ndim != 1:
        raise ValueError(f"seeds must be one-dimensional, got shape {s.shape}")
    z = checks.reals("noise", noise, low=0.0)
    if z.ndim > 1 or (z.ndim == 1 and z.size != s.size):
        raise ValueError(f"noise must be a number or one value per seed ({s.size}), got shape {z.shape}")
    z = np.ascontiguousarray(np.broadcast_to(z, s.shape), dtype=np.float64)
    m = checks.integer("n", n, low=0) + 1
    if out is None:
        out = np.empty((s.size, m))
    elif not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.shape == (s.size, m)
              and out.flags.c_contiguous and out.flags.writeable):
        raise ValueError(f"out must be a writeable C-contiguous float64 array of shape {(s.size, m)}")
    if s.size:
        _draws(np.ascontiguousarray(s), z, out)
    return out


__all__ = ["noise_draws", "seed_state"]
