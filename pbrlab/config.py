"""The one table of defaults (in the manner of python-control's ``control.config.defaults``).

A public signature takes ``None`` for a value that has a default and reads it here with
:func:`get`, so a default is written once: ``Ts`` is 0.1 h (6 min, the paper's sampling
period) in this table and nowhere else.

Keys are ``"group.name"``:

========================  ===========  ==========================================================
key                       value        meaning
========================  ===========  ==========================================================
``loop.Ts``               0.1 h        sampling period (the paper's 6 min)
``loop.noise``            0.01         measurement noise, standard deviation as a fraction of X
``loop.seed``             0            noise seed
``loop.D_min``            0.0 h^-1     lower pump bound (the paper's 0)
``loop.D_max``            0.5 h^-1     upper pump bound (the paper's 0.5)
``sensor.light_back``     0.02         back-light photodiode G(L): noise sd as a fraction of G(L) (a choice)
``sensor.oxygen_rate``    0.05         oxygen production rate <J_O2> X: noise sd as a fraction (a choice)
``sampling.h_max``        0.05 h       longest RK4 sub-step under light that varies in an interval
``sampling.h_max_step``   0.1 h        longest RK4 sub-step under piecewise-constant light
``live.start_wait``       600 s        virtual reactor at a speed: longest hold of t = 0 for a first command
``live.linger``           60 s         virtual reactor: how long it goes on serving after its horizon
``light.q0_min``          100          LED range, lowest incident light [µmol m^-2 s^-1] (Table 1's fit range)
``light.q0_max``          1000         LED range, highest incident light [µmol m^-2 s^-1] (Table 1's fit range)
``light.q0_rate``         500          LED rate limit [µmol m^-2 s^-1 h^-1] (a choice: slower than acclimation)
``light.efficiency``      2.5          LED photon efficiency [µmol J^-1] (a good horticultural LED panel)
``price.electricity``     0.15         electricity price [cu kWh^-1] (cu: any currency unit)
``price.biomass``         100          dry biomass price [cu kg^-1] (a high-value microalga's order)
========================  ===========  ==========================================================

The tunings of the controller kinds (``"model-free.Kp"``, ...) are registered by their laws
(:func:`register`), so a law added from outside pbrlab brings its defaults with it.

:func:`set_defaults` changes values for the process (a study that wants Ts = 0.05 h
everywhere), :func:`reset_defaults` restores the table.

Examples
--------
>>> get("loop.Ts")
0.1
>>> get("loop.Ts", 0.05)
0.05
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

_BUILT_IN: dict[str, Any] = {
    "loop.Ts": 0.1,
    "loop.noise": 0.01,
    "loop.seed": 0,
    "loop.D_min": 0.0,
    "loop.D_max": 0.5,
    "sensor.light_back": 0.02,
    "sensor.oxygen_rate": 0.05,
    "sampling.h_max": 0.05,
    "sampling.h_max_step": 0.1,
    "live.start_wait": 600.0,
    "live.linger": 60.0,
    "light.q0_min": 100.0,
    "light.q0_max": 1000.0,
    "light.q0_rate": 500.0,
    "light.efficiency": 2.5,
    "price.electricity": 0.15,
    "price.biomass": 100.0,
}

_registered: dict[str, Any] = {}
_table: dict[str, Any] = dict(_BUILT_IN)

defaults: Mapping[str, Any] = MappingProxyType(_table)
"""The table, read-only (change it with :func:`set_defaults`)."""


def get(key: str, value: Any = None) -> Any:
    """``value`` if it is not None, else the default of ``key``.

    Parameters
    ----------
    key : str
        ``"group.name"``, a key of :data:`defaults`.
    value : object, optional
        The caller's value.
    """
    if value is not None:
        return value
    try:
        return _table[key]
    except KeyError:
        raise KeyError(f"no default {key!r}; known: {', '.join(sorted(_table))}") from None


def register(group: str, values: Mapping[str, Any]) -> None:
    """Add the defaults of ``group`` (a controller kind's tunings, say) to the table.

    Registering the same values again is a no-op; other values for a known key raise ValueError.

    Parameters
    ----------
    group : str
        The group, e.g. ``"model-free"``.
    values : mapping of str to object
        Name -> default value.
    """
    for name, v in values.items():
        key = f"{group}.{name}"
        if key in _registered and _registered[key] != v:
            raise ValueError(f"default {key!r} is already registered as {_registered[key]!r}, not {v!r}")
        if key in _BUILT_IN:
            raise ValueError(f"default {key!r} is a built-in one")
        _registered[key] = v
        _table.setdefault(key, v)


def unregister(group: str) -> None:
    """Forget the registered defaults of ``group`` (a controller kind taken out of the registry).

    Parameters
    ----------
    group : str
        The group, e.g. ``"toy-p"``.
    """
    for key in [k for k in _registered if k.split(".", 1)[0] == group]:
        del _registered[key]
        _table.pop(key, None)


def set_defaults(**values: Any) -> None:
    """Change defaults for this process; keys are given with ``__`` for the dot (``loop__Ts=0.05``).

    Parameters
    ----------
    **values : object
        ``group__name=value`` for keys of :data:`defaults`.
    """
    keys = {k.replace("__", "."): v for k, v in values.items()}
    unknown = sorted(set(keys) - set(_table))
    if unknown:
        raise ValueError(f"no default {unknown[0]!r}; known: {', '.join(sorted(_table))}")
    _table.update(keys)


def reset_defaults() -> None:
    """Restore every default to its built-in or registered value."""
    _table.clear()
    _table.update(_BUILT_IN)
    _table.update(_registered)


__all__ = ["defaults", "get", "register", "reset_defaults", "set_defaults", "unregister"]
