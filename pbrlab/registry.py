"""The list of controller laws, and the run-level rules: the one table.

The command line, the batch engine, the sweep specs, the studies and the benchmarks all
read this module; none of them writes a default, a unit or a range of its own.

* :data:`LAWS`: the registered :class:`~pbrlab.control.law.Law` objects, in code order: the
  built-in ``"model-based"`` (:mod:`pbrlab.control.linearizing`), ``"model-free"``
  (:mod:`pbrlab.control.model_free`) and ``"pi"`` (:mod:`pbrlab.control.pi`), then those added with
  :func:`register` (a law from outside pbrlab: one file and one call).
* :data:`KINDS`: the laws by name; :data:`TUNINGS`: every law's tunings by name (default, unit,
  rule); :data:`RUN_UNITS`: the unit of every run column. All three are live views of
  :data:`LAWS`: a registered law shows in them at once.
* :func:`check_noise`, :func:`check_seed`: the one rule for the measurement noise and
  the noise seed of a run, wherever a run is described.
* :func:`unit`: the unit of any run column (tunings, ``plant.<field>``, ``model.<field>``,
  ``noise``, ``X0``), read from the laws and the parameter dataclasses' field metadata.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Iterator, Mapping
from typing import Any

from . import checks, config
from .control import backlight, backlight_led, extremum_seeking, growth_rate, linearizing, model_free, pi
from .control.law import Law, Tuning
from .models import PlantParams, SimplifiedParams
from .models.kernels import JIT

ControllerKind = Law
"""The former name of a controller kind (a :class:`~pbrlab.control.law.Law`)."""

BUILT_IN: tuple[Law, ...] = (linearizing.LAW, model_free.LAW, pi.LAW, extremum_seeking.LAW, growth_rate.LAW,
                              backlight.LAW, backlight_led.LAW)
"""The laws of pbrlab itself."""
LAWS: list[Law] = list(BUILT_IN)
"""The registered laws; a law's code in the compiled engine is its index here."""

_version = [0]


def version() -> int:
    """A number that changes whenever a law is registered (the engine recompiles its dispatch on a change)."""
    return _version[0]


def register(law: Law) -> Law:
    """Add ``law`` to :data:`LAWS` (and so to :data:`KINDS`, :data:`TUNINGS`, every front end); return it.

    Registering the same object again is a no-op. ValueError if another law has its name, if one of
    its tunings shares a name with another law's tuning but not its default, unit and rule (a run
    column means one thing), or if its step is compiled with other arithmetic than the engine's
    (``fastmath`` or ``error_model`` unlike :data:`pbrlab.models.kernels.JIT`): the engine inlines the
    step into its loop, where the loop's options hold, so that copy could differ from ``law.step``.

    Parameters
    ----------
    law : Law
        The law (see :mod:`pbrlab.control.law`).
    """
    if not isinstance(law, Law):
        raise TypeError(f"register needs a pbrlab.control.law.Law, got {checks.show(law)}")
    if any(existing is law for existing in LAWS):
        return law
    if law.name in KINDS:
        raise ValueError(f"a controller kind {law.name!r} is already registered")
    own, loop = _arithmetic(law.step), _arithmetic(JIT)
    if own != loop:
        raise ValueError(f"the step of {law.name!r} is compiled with fastmath={own[0]!r}, error_model={own[1]!r}; "
                         f"the engine inlines it with fastmath={loop[0]!r}, error_model={loop[1]!r} "
                         "(compile it with **pbrlab.models.kernels.JIT)")
    reserved = set(_BASE_COLUMNS) | {"model"}
    for t in law.params:
        other = TUNINGS.get(t.name)
        if t.name in reserved or t.name.startswith(("plant.", "model.")):
            raise ValueError(f"tuning {t.name!r} of {law.name!r} is the name of a run column")
        if other is not None and (other.default, other.unit, other.rule) != (t.default, t.unit, t.rule):
            raise ValueError(f"tuning {t.name!r} of {law.name!r} differs from the tuning of that name already "
                             f"registered ({other.default!r} {other.unit}, {other.rule})")
    flags = {t.flag: t.name for other_law in LAWS for t in other_law.params}
    for t in law.params:
        if flags.get(t.flag, t.name) != t.name:
            raise ValueError(f"flag {t.flag!r} of {law.name!r}'s tuning {t.name!r} is the flag of the tuning "
                             f"{flags[t.flag]!r} already registered")
    for opt in law.options:
        if opt in reserved or opt in TUNINGS:
            raise ValueError(f"option {opt!r} of {law.name!r} is the name of a run column")
    config.register(law.name, {t.name: t.default for t in law.params})  # again after an unregister
    LAWS.append(law)
    _version[0] += 1
    return law


def _arithmetic(step: Any) -> tuple[Any, str]:
    """(fastmath, error_model) of a compiled step's options (numba's defaults where unset), or of an options dict;
    pbrlab.jit's stand-in is read without loading numba."""
    options = step if isinstance(step, dict) else getattr(step, "_options", None)
    if not isinstance(options, dict):
        options = getattr(step, "targetoptions", {})
    return options.get("fastmath", False), options.get("error_model", "python")


def unregister(name: str) -> None:
    """Remove the law called ``name`` that :func:`register` added (a test's or a session's; built-in laws stay).

    Parameters
    ----------
    name : str
        The kind's name.
    """
    law = get_kind(name)
    if any(law is b for b in BUILT_IN):
        raise ValueError(f"{name!r} is a built-in controller kind")
    LAWS.remove(law)
    config.unregister(law.name)
    _version[0] += 1


class _Kinds(Mapping):
    """The registered laws by name (a live view of :data:`LAWS`)."""

    def __getitem__(self, name: str) -> Law:
        for law in LAWS:
            if law.name == name:
                return law
        raise KeyError(name)

    def __iter__(self) -> Iterator[str]:
        return iter([law.name for law in LAWS])

    def __len__(self) -> int:
        return len(LAWS)

    def __repr__(self) -> str:
        return f"KINDS({', '.join(self)})"


class _Tunings(Mapping):
    """Every tuning of every registered law, by name (a live view of :data:`LAWS`)."""

    def _table(self) -> dict[str, Tuning]:
        out: dict[str, Tuning] = {}
        for law in LAWS:
            for t in law.params:
                out.setdefault(t.name, t)
        return out

    def __getitem__(self, name: str) -> Tuning:
        return self._table()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())

    def __repr__(self) -> str:
        return f"TUNINGS({', '.join(self)})"


KINDS: Mapping[str, Law] = _Kinds()
"""The controller kinds, by name (live)."""
TUNINGS: Mapping[str, Tuning] = _Tunings()
"""Every tuning of every kind, with its default and unit (live)."""


def plugins() -> list[tuple[str, str]]:
    """(module, name) of every law registered beside the built-in ones, for a worker process to register too.

    A sweep's or a tune's worker processes (local or Dask) start with the built-in laws only; they import
    each module and register the law found under that name. ValueError for a law that cannot be imported
    by name (defined in ``__main__``, a notebook or a closure): run it in one process (``workers=1``).
    """
    out = []
    for law in LAWS:
        if any(law is b for b in BUILT_IN):
            continue
        module = getattr(getattr(law.step, "py_func", law.step), "__module__", None)
        space = vars(sys.modules[module]) if module in sys.modules and module != "__main__" else {}
        name = next((k for k, v in space.items() if v is law), None)
        if name is None:
            raise ValueError(f"the controller kind {law.name!r} cannot be imported by worker processes (define its "
                             "Law at the top level of an importable module), or run with one worker")
        out.append((module, name))
    return out


def load_plugins(found: list[tuple[str, str]]) -> None:
    """Register, in this process, the laws that :func:`plugins` listed in another.

    Parameters
    ----------
    found : list of (str, str)
        (module, name) of each law.
    """
    import importlib

    for module, name in found:
        law = getattr(importlib.import_module(module), name)
        if law.name not in KINDS:
            register(law)


def get_kind(name: str) -> Law:
    """The kind called ``name``; ValueError naming the allowed kinds otherwise.

    Parameters
    ----------
    name : str
        ``"model-based"``, ``"model-free"``, ``"pi"`` or a registered kind.
    """
    try:
        return KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown controller {checks.show(name)}; choose from {', '.join(KINDS)}") from None


def code(name: str) -> int:
    """The engine's code of the kind ``name`` (its index in :data:`LAWS`).

    Parameters
    ----------
    name : str
        A kind of :data:`KINDS`.
    """
    law = get_kind(name)
    return next(i for i, x in enumerate(LAWS) if x is law)

NOISE_DEFAULT = config.get("loop.noise")
"""Measurement noise of a run that does not say (standard deviation as a fraction of X)."""
NOISE_MAX = checks.NOISE_MAX
"""Noise must stay below this fraction of X (:data:`pbrlab.checks.NOISE_MAX`, the rule of every measurement)."""
SEED_MAX = 2**63 - 1
"""Largest noise seed (seeds are stored as int64)."""


def check_noise(value: Any) -> float:
    """The measurement noise as a float; ValueError unless 0 <= noise < :data:`NOISE_MAX`.

    Parameters
    ----------
    value : float
        Standard deviation of the noise, a fraction of X.
    """
    try:
        return checks.noise_level("noise", value)
    except (TypeError, ValueError):
        raise ValueError(f"noise must be a fraction of X in [0, {NOISE_MAX:g}), got {checks.show(value)}") from None


def check_seed(value: Any) -> int:
    """The noise seed as an int; ValueError unless it is an integer in [0, :data:`SEED_MAX`].

    Parameters
    ----------
    value : int
        The seed (dimensionless).
    """
    try:
        return checks.integer("seed", value, low=0, high=SEED_MAX)
    except (TypeError, ValueError):
        raise ValueError(f"seed must be an integer in [0, 2**63 - 1], got {checks.show(value)}") from None


def _field_units(cls: type) -> dict[str, str]:
    return {f.name: f.metadata["unit"] for f in dataclasses.fields(cls)}


_BASE_COLUMNS = {"controller": "", "seed": "", "noise": "fraction of X", "X0": "kg m^-3"}


class _RunUnits(Mapping):
    """The unit of every run column (a live view of :data:`LAWS`)."""

    def _table(self) -> dict[str, str]:
        return {**_BASE_COLUMNS, **{opt: "" for law in LAWS for opt in law.options},
                **{k: t.unit for k, t in TUNINGS.items()},
                **{f"plant.{k}": u for k, u in _field_units(PlantParams).items()},
                **{f"model.{k}": u for k, u in _field_units(SimplifiedParams).items()}}

    def __getitem__(self, column: str) -> str:
        return self._table()[column]

    def __iter__(self) -> Iterator[str]:
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())


RUN_UNITS: Mapping[str, str] = _RunUnits()
"""Unit of every run column (``""``: a name or a dimensionless count)."""


def unit(column: str) -> str:
    """Unit of a run column; ValueError for an unknown one.

    Parameters
    ----------
    column : str
        A run column, e.g. ``"plant.K"`` or ``"tau"``.
    """
    try:
        return RUN_UNITS[column]
    except KeyError:
        raise ValueError(f"unknown run column {column!r}") from None


__all__ = ["BUILT_IN", "KINDS", "LAWS", "NOISE_DEFAULT", "NOISE_MAX", "RUN_UNITS", "SEED_MAX", "TUNINGS",
           "ControllerKind", "Law", "Tuning", "check_noise", "check_seed", "code", "get_kind", "load_plugins",
           "plugins", "register", "unit", "unregister", "version"]
