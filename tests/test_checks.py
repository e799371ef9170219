"""pbrlab.checks, the one module of value checks: each rule's scalar and array forms agree, and every failure is
one line naming the argument, the value and what is allowed (TypeError for a wrong type, ValueError for a value)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbrlab import checks


@pytest.mark.parametrize("value", [True, False, np.bool_(True), "0.1", None, [0.1], 1j])
def test_a_bool_a_string_or_a_container_is_not_a_number(value):
    with pytest.raises(TypeError, match=r"^Ts must be a real number > 0 h, got "):
        checks.positive("Ts", value, "h")


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, -math.inf, 10**400])
def test_positive_refuses_what_is_not_finite_and_positive(value):
    with pytest.raises(ValueError, match=r"^Ts must be finite and > 0 h, got ") as exc:
        checks.positive("Ts", value, "h")
    assert "\n" not in str(exc.value) and len(str(exc.value)) < 200  # a huge integer is shown short


@pytest.mark.parametrize("value", [np.float32(0.25), np.int64(3), 7, 0.5])
def test_numpy_scalars_and_ints_are_numbers(value):
    assert checks.positive("Ts", value, "h") == float(value)


def test_interval_ends_open_and_closed():
    assert checks.real("x", 1.0, low=1.0) == 1.0
    with pytest.raises(ValueError, match=r"x must be finite and > 1 and < 2, got 1.0"):
        checks.real("x", 1.0, low=1.0, low_open=True, high=2.0, high_open=True)
    assert checks.fraction("noise", 0.0) == 0.0
    with pytest.raises(ValueError, match=r"noise must be finite and >= 0 and < 1"):
        checks.fraction("noise", 1.0, high_open=True)
    assert checks.real("D", math.inf, finite=False, low=0.0) == math.inf
    with pytest.raises(ValueError):
        checks.real("D", math.nan, finite=False)
    with pytest.raises(ValueError, match="nonzero"):
        checks.nonzero("a", 0.0, "kg m^-3")


@pytest.mark.parametrize("value,exc", [(3.0, TypeError), (True, TypeError), ("3", TypeError), (0, ValueError),
                                       (2**63, ValueError), (10**8 + 1, ValueError)])
def test_integer_refuses_floats_bools_and_sizes_out_of_bounds(value, exc):
    with pytest.raises(exc, match=r"^n_sub must be an integer >= 1 and <= 100000000, got "):
        checks.integer("n_sub", value, low=1)


def test_choice_and_flag():
    assert checks.choice("reward", "tracking", ("tracking", "productivity")) == "tracking"
    with pytest.raises(ValueError, match="reward must be one of tracking, productivity, got 'x'"):
        checks.choice("reward", "x", ("tracking", "productivity"))
    with pytest.raises(TypeError):
        checks.choice("reward", 1, ("tracking",))
    assert checks.flag("record", np.bool_(False)) is False
    with pytest.raises(TypeError, match="record must be True or False, got 1"):
        checks.flag("record", 1)


@pytest.mark.parametrize("values,exc,match", [
    ([0.1, math.nan], ValueError, r"every entry of D must be finite and >= 0 h\^-1, got nan at index 1"),
    ([0.1, -1.0, 2.0], ValueError, "got -1.0 at index 1"),
    (["0.1"], TypeError, "D must hold numbers"),
    ([True, False], TypeError, "D must hold numbers"),
    ([0.0, True], TypeError, "D must hold numbers only"),   # np.asarray would make it [0.0, 1.0]
    ([[0.1], [0.2, 0.3]], TypeError, "D must be an array of numbers"),
])
def test_reals_names_the_first_bad_entry(values, exc, match):
    with pytest.raises(exc, match=match):
        checks.reals("D", values, "h^-1", low=0.0)


def test_reals_shape_and_size():
    with pytest.raises(ValueError, match=r"D must have shape \(3,\), got \(2,\)"):
        checks.reals("D", [0.1, 0.2], shape=(3,))
    with pytest.raises(ValueError, match="at most 2 values"):
        checks.reals("D", [0.1, 0.2, 0.3], max_size=2)


def test_integers_refuse_floats_and_out_of_range_entries():
    np.testing.assert_array_equal(checks.integers("seed", np.arange(3, dtype=np.uint8), low=0), [0, 1, 2])
    with pytest.raises(TypeError, match="seed must hold integers"):
        checks.integers("seed", [1.5])
    with pytest.raises(ValueError, match="every entry of seed must be an integer >= 0, got -1"):
        checks.integers("seed", [1, -1], low=0)
    with pytest.raises(ValueError, match="<= 9223372036854775807"):
        checks.integers("seed", np.array([2**64 - 1], dtype=np.uint64))


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1, max_size=20),
       st.floats(-10, 10), st.booleans())
def test_the_array_form_accepts_exactly_what_the_scalar_form_accepts(xs, low, low_open):
    def scalar_ok(x):
        try:
            checks.real("x", x, low=low, low_open=low_open)
            return True
        except ValueError:
            return False

    want = all(scalar_ok(x) for x in xs)
    try:
        checks.reals("x", xs, low=low, low_open=low_open)
        got = True
    except ValueError:
        got = False
    assert got == want
