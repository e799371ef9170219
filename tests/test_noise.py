"""pbrlab.noise: numpy's noise streams, bit for bit, from compiled code.

The reference is numpy itself: ``numpy.random.PCG64(seed).state`` for the seeding (SeedSequence and the
PCG64 initialisation) and ``numpy.random.default_rng(seed).standard_normal(n + 1)`` for the draws.
"""

import numpy as np
import pytest

from pbrlab import noise

SEEDS = [0, 1, 2, 7, 12345, 2**31, 2**32 - 1, 2**32, 2**32 + 1, 2**40 + 7, 2**62, 2**63 - 1]


@pytest.mark.parametrize("seed", SEEDS)
def test_seeding_is_numpys(seed):
    st = np.random.PCG64(seed).state["state"]
    sh, sl, ih, il = noise.seed_state(seed)
    assert (int(sh) << 64 | int(sl), int(ih) << 64 | int(il)) == (st["state"], st["inc"])


def test_draws_are_numpys_bit_for_bit():
    seeds = np.array(SEEDS + list(range(100, 400)))
    n = 700  # 701 draws a run, 2e5 in all: the ziggurat's wedges and its tail (about 1 in 4000) are both met
    eps = noise.noise_draws(seeds, 0.01, n)
    want = np.array([np.random.default_rng(int(s)).standard_normal(n + 1) for s in seeds])
    np.testing.assert_array_equal(eps, want)
    assert (np.abs(want) > 3.6541528853610087).any()  # the tail was drawn


def test_zero_noise_gives_zeros_and_out_is_filled():
    out = np.full((3, 6), np.nan)
    eps = noise.noise_draws([4, 5, 6], [0.01, 0.0, 0.02], 5, out=out)
    assert eps is out
    np.testing.assert_array_equal(out[1], 0.0)
    np.testing.assert_array_equal(out[2], np.random.default_rng(6).standard_normal(6))
    assert noise.noise_draws([], 0.01, 3).shape == (0, 4)


@pytest.mark.parametrize("args,exc", [(([-1], 0.01, 5), ValueError), (([1.5], 0.01, 5), TypeError),
                                      (([1], -0.1, 5), ValueError), (([1], 0.01, -1), ValueError),
                                      (([1, 2], [0.01] * 3, 5), ValueError), (([[1]], 0.01, 5), ValueError),
                                      (([1], 0.01, True), TypeError)])
def test_bad_arguments_raise(args, exc):
    with pytest.raises(exc):
        noise.noise_draws(*args)


def test_bad_out_raises():
    with pytest.raises(ValueError, match="out"):
        noise.noise_draws([1, 2], 0.01, 5, out=np.empty((2, 5)))
