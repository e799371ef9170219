"""The argument and option checks of the Gymnasium envs (:mod:`pbrlab.interop.gym`, ``gym_vector``).

Each check returns the value in the form the envs use or raises a ValueError naming the argument and
what is allowed. Nothing here imports gymnasium.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import checks
from ..control import Bounds, LightBounds
from ..light_value import Prices
from ..models import X_MAX, PlantParams
from ..models.kernels import pack
from ..registry import check_noise, check_seed

REWARDS = ("tracking", "productivity", "net_value")
"""The rewards of an episode (see :mod:`pbrlab.interop.gym`)."""
OPTIONS = ("scenario", "noise", "plant", "X0", "noise_seed")
"""Keys ``reset(options=...)`` accepts."""
PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))
"""The fields of :class:`~pbrlab.models.PlantParams`, those an episode may draw or fix."""

Array = NDArray[np.float64]


def check_reward(reward: Any, washout_penalty: Any) -> tuple[bool, float]:
    """(a harvest reward?, penalty) from the env arguments (``productivity`` and ``net_value`` reward the harvest);
    ValueError naming a bad one."""
    checks.choice("reward", reward, REWARDS)
    return reward != "tracking", checks.nonnegative("washout_penalty", washout_penalty, "(reward units per step)")


def check_led(led: Any) -> LightBounds | None:
    """``led`` (None: no LED); TypeError unless it is a :class:`~pbrlab.control.LightBounds`."""
    if led is None:
        return None
    return checks.instance("led", led, LightBounds, "a pbrlab.control.LightBounds (the LED) or None")


def check_prices(reward: str, prices: Any) -> Prices | None:
    """The prices of the ``net_value`` reward (None: ``Prices()``, the config's); None for the other rewards, which
    take none (ValueError if ``prices`` is given with them, TypeError unless it is a Prices)."""
    if reward != "net_value":
        if prices is not None:
            raise ValueError(f"prices: only the net_value reward has prices; reward is {reward!r}")
        return None
    return Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")


def check_bounds(bounds: Any) -> Bounds:
    """``bounds`` (None: the paper's 0 <= D <= 0.5 h^-1); ValueError unless it is a :class:`~pbrlab.control.Bounds`."""
    if bounds is None:
        return Bounds()
    if not isinstance(bounds, Bounds):
        raise ValueError(f"bounds must be a pbrlab.control.Bounds, got {bounds!r}")
    return bounds


def check_X0(X0: Any) -> float:
    """The initial biomass as a float; ValueError unless it is a real number with 0 < X0 <= X_MAX [kg m^-3]."""
    if isinstance(X0, bool | np.bool_) or not isinstance(X0, numbers.Real) or not 0.0 < float(X0) <= X_MAX:
        raise ValueError(f"option X0 must be a number in (0, {X_MAX:g}] kg m^-3, got {X0!r}")
    return float(X0)


def check_action(action: Any, shapes: tuple[tuple[int, ...], ...], what: str, unit: str = "[h^-1]") -> Array:
    """``action`` as a float64 array; ValueError unless it is a real (not bool) numeric array of one of ``shapes``
    with no nan (an infinity is kept as the largest float of its sign: the step clips it to the bound)."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):
        a = np.asarray(None)
    if a.dtype.kind not in "iuf" or a.shape not in shapes:
        raise ValueError(f"{what} must be a real numeric array of shape {' or '.join(map(str, shapes))} {unit}, "
                         f"got {action!r}")
    a = a.astype(float)
    if np.isnan(a).any():
        raise ValueError(f"{what} must not be nan {unit} (+-inf read as the bounds), got {action!r}")
    return np.where(np.isinf(a), np.copysign(np.finfo(float).max, a), a)  # the kernel clips it to the bound


def check_options(options: Mapping[str, Any] | None, allowed: tuple[str, ...] = OPTIONS) -> dict[str, Any]:
    """The reset options, checked: scenario (name or Scenario), noise, plant (mapping, PlantParams), X0, noise_seed."""
    opts = dict(options or {})
    unknown = sorted(set(opts) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}; allowed: {', '.join(allowed)}")
    if "noise" in opts:
        opts["noise"] = check_noise(opts["noise"])
    if "plant" in opts:
        p = opts["plant"]
        if isinstance(p, PlantParams):
            p = dataclasses.asdict(p)
        if not isinstance(p, Mapping):
            raise ValueError(f"option plant must map PlantParams fields to values, got {p!r}")
        bad = [f for f in p if f not in PLANT_FIELDS]
        if bad:
            raise ValueError(f"option plant: {bad[0]!r} is not a PlantParams field; allowed: {', '.join(PLANT_FIELDS)}")
        PlantParams(**p)
        opts["plant"] = dict(p)
    if "X0" in opts:
        opts["X0"] = check_X0(opts["X0"])
    if "noise_seed" in opts:
        opts["noise_seed"] = check_seed(opts["noise_seed"])
    return opts


def packed_plant(fields: Mapping[str, float]) -> Array:
    """The packed plant (:func:`pbrlab.models.kernels.pack`) of Table 1 with ``fields`` changed."""
    return pack(PlantParams(**fields))


__all__ = ["OPTIONS", "PLANT_FIELDS", "REWARDS", "check_X0", "check_action", "check_bounds", "check_led",
           "check_options", "check_prices", "check_reward", "packed_plant"]
