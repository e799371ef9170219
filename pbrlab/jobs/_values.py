"""The frame of a spec reader and its rules of plain values (numbers, lists, choices); :mod:`pbrlab.jobs.fields`.

:class:`ValueReader` is the base of :class:`pbrlab.jobs.fields.SpecReader`: its one-line failure
(:meth:`ValueReader.fail`), tables, numbers, integers, lists and choices, each checked with
:mod:`pbrlab.checks`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NoReturn

import numpy as np

from .. import checks
from ..checks import show

MAX_AXIS_VALUES = 10_000
"""Most values of one list of numbers ({linspace}, {geomspace}, a grid axis)."""


class ValueReader:
    """The frame of a spec reader: one-line failures and the rules of plain values.

    Each failure is one :attr:`error` line prefixed by the source, ``SOURCE: WHERE: MESSAGE``.

    Parameters
    ----------
    source : str
        What the spec was read from (a file name), first in every message.
    """

    error: type[ValueError] = ValueError
    """The exception raised (a subclass sets its own)."""
    what: str = "spec"
    """What the spec describes (``"sweep"``, ``"tune"``), in messages."""

    def __init__(self, source: str) -> None:
        self.source = source

    # --- the frame --------------------------------------------------------------------------------

    def fail(self, where: str, msg: str) -> NoReturn:
        """Raise :attr:`error` naming ``where`` and ``msg`` on one line.

        Parameters
        ----------
        where : str
            The key (``[sweep] Ts``).
        msg : str
            What is wrong and what is allowed.
        """
        raise self.error(f"{self.source}: {where}: {msg}".replace("\n", " ")) from None

    def table(self, where: str, v: object, allowed: tuple[str, ...] | None) -> Mapping[str, Any]:
        """``v`` if it is a table whose keys are all in ``allowed`` (None: any key).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        allowed : tuple of str, optional
            The keys allowed.
        """
        if not isinstance(v, Mapping):
            self.fail(where, f"must be a table, got {show(v)}")
        for k in v:
            if allowed is not None and k not in allowed:
                self.fail(where, f"unknown key {show(k)}; allowed keys: {', '.join(allowed)}")
        return v

    @staticmethod
    def key(table: str, key: str) -> str:
        """How a message names ``key`` of ``table`` (a dotted key quoted, as TOML writes it).

        Parameters
        ----------
        table : str
            The table (``[grid]``).
        key : str
            The key.
        """
        return f'{table} "{key}"' if "." in key else f"{table} {key}"

    # --- numbers, lists and choices --------------------------------------------------------------

    def number(self, where: str, v: Any) -> float:
        """``v`` as a finite float (:func:`pbrlab.checks.real`).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        try:
            return checks.real(where, v)
        except TypeError:
            self.fail(where, f"must be a number, got {show(v)}")
        except ValueError:
            self.fail(where, f"must be finite, got {show(v)}")

    def integer(self, where: str, v: Any, low: int, high: int | None = None) -> int:
        """``v`` as an int in [low, high] (:func:`pbrlab.checks.integer`; no bound above with ``high`` None).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        low : int
            Least value.
        high : int, optional
            Largest value.
        """
        try:
            return checks.integer(where, v, low=low, high=high)
        except (TypeError, ValueError):
            rule = f">= {low}" if high is None else f"in [{low}, {high}]"
            self.fail(where, f"must be an integer {rule}, got {show(v)}")

    def positive(self, where: str, v: Any, unit: str) -> float:
        """``v`` as a finite float > 0 [``unit``].

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        unit : str
            Its unit.
        """
        x = self.number(where, v)
        if x <= 0:
            self.fail(where, f"must be > 0 {unit}, got {show(v)}")
        return x

    def items(self, where: str, v: Any) -> list[Any]:
        """``v`` as a list: a non-empty list as given, anything else as a list of one.

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        if isinstance(v, list | tuple):
            if not v:
                self.fail(where, "must not be an empty list")
            return list(v)
        return [v]

    def distinct(self, where: str, vals: list[Any]) -> None:
        """Fail if a value of ``vals`` appears twice (compared as values: 10 and 10.0 are one).

        Parameters
        ----------
        where : str
            The key.
        vals : list
            The values.
        """
        seen: set[Any] = set()
        for x in vals:  # the first value seen twice
            if x in seen:
                self.fail(where, f"values must be distinct, {show(x)} appears twice")
            seen.add(x)

    def values(self, where: str, v: Any) -> tuple[float, ...]:
        """A number, a list of numbers, {linspace = [lo, hi, n]} or {geomspace = [lo, hi, n]}; distinct.

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        if isinstance(v, Mapping):
            if len(v) != 1 or next(iter(v)) not in ("linspace", "geomspace"):
                self.fail(where, f"a table value must be {{linspace = [lo, hi, n]}} or {{geomspace = [lo, hi, n]}}, "
                                 f"got {show(dict(v))}")
            ((form, arg),) = v.items()
            if not isinstance(arg, list | tuple) or len(arg) != 3:
                self.fail(where, f"{form} needs [lo, hi, n], got {show(arg)}")
            lo, hi = (self.number(f"{where} {form}", x) for x in arg[:2])
            n = arg[2]
            try:
                checks.integer("n", n, low=1, high=MAX_AXIS_VALUES)
            except (TypeError, ValueError):
                self.fail(where, f"{form} needs an integer n in [1, {MAX_AXIS_VALUES}], got n = {show(n)}")
            if lo > hi:
                self.fail(where, f"{form} needs lo <= hi, got [{show(arg[0])}, {show(arg[1])}]")
            if lo == hi and n > 1:
                self.fail(where, f"{form} with lo == hi needs n = 1, got n = {n}")
            if form == "geomspace" and lo <= 0:
                self.fail(where, f"geomspace needs lo > 0, got [{show(arg[0])}, {show(arg[1])}]")
            vals = (np.linspace if form == "linspace" else np.geomspace)(lo, hi, n).tolist()
        else:
            vals = [self.number(where, x) for x in self.items(where, v)]
        self.distinct(where, vals)
        return tuple(vals)

    def choice(self, where: str, v: Any, allowed: tuple[str, ...]) -> str:
        """``v`` if it is one of the strings ``allowed`` (:func:`pbrlab.checks.choice`).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        allowed : tuple of str
            The values allowed.
        """
        try:
            return checks.choice(where, v, allowed)
        except (TypeError, ValueError):
            self.fail(where, f"must be one of {', '.join(map(repr, allowed))}, got {show(v)}")


__all__ = ["MAX_AXIS_VALUES", "ValueReader"]
