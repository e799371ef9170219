"""The one vocabulary of spec fields, composed by the sweep and the tune readers.

A spec (``pbrlab sweep``'s, ``pbrlab tune``'s) is read by a subclass of :class:`SpecReader`, which
takes each field it has from here, so a field reads the same in both: its name, its rule, its
default and its message.

======================  ================================================================================
field                   rule
======================  ================================================================================
name                    :meth:`SpecReader.name`: 1 to :data:`NAME_MAX` letters, digits, '.', '_', '-'
                        (it names a folder: ``results/sweep-NAME``, ``results/tune-NAME``, a design's)
scenario                :meth:`SpecReader.scenarios`: distinct names of :data:`pbrlab.scenarios.SCENARIOS`
Ts                      :meth:`SpecReader.sampling_periods`: distinct periods > 0 h, each fitting every
                        scenario (:func:`pbrlab.sampling.sampling_grid`); default ``config "loop.Ts"``
seeds                   :meth:`SpecReader.seeds`: an int n (0..n-1), {start, count} (or, where allowed,
                        a list of distinct ints); each obeys :func:`pbrlab.registry.check_seed`
seed                    :meth:`SpecReader.seed`: the seed of the draws, an integer in [0, 2**63 - 1]
D_min, D_max            :meth:`SpecReader.bounds`: a :class:`~pbrlab.control.Bounds`, defaults from
                        ``config "loop.D_min"``, ``"loop.D_max"``
noise                   :meth:`SpecReader.noise`: :func:`pbrlab.registry.check_noise`; default
                        ``config "loop.noise"``
plant, model            :meth:`SpecReader.nominal`: the nominal plant (``plant``) or controller model
                        (``model``): the path of a model file (:mod:`pbrlab.modelfile`; relative to the
                        spec's folder) or a table of fields; each field not given keeps Table 1 / 2's value
draws                   :meth:`SpecReader.distribution` (``{uniform = [lo, hi]}``, ``{loguniform = ...}``,
                        ``{uniform = "interval"}``: the interval of that field in the nominal model file),
                        :meth:`SpecReader.physical` and :meth:`SpecReader.combinations` (the parameter
                        dataclasses' own checks, on the nominal parameters), :func:`draw` (the one formula
                        of a draw)
tunings                 :meth:`SpecReader.tuning`: the rule of :data:`pbrlab.registry.TUNINGS`, then the
                        kind's own constructor at every Ts (a window rule, say)
[led]                   :meth:`SpecReader.led`: the LED actuator (``q_min``, ``q_max``, ``rate``,
                        ``q_init``; each a value or a list of values), the rules of
                        :class:`~pbrlab.control.LightBounds` on every combination; the run columns
                        :data:`LED_COLUMNS` (``q_led_min`` ...); defaults ``config "light.q0_min"``,
                        ``"light.q0_max"``, ``"light.q0_rate"``; ``q_init`` absent: each run's q_min
======================  ================================================================================

Every value is checked with :mod:`pbrlab.checks` (a bool or a string is no number); a failure is one
line, ``SOURCE: WHERE: MESSAGE``, its value shortened by :func:`pbrlab.checks.show` (a huge integer or a
deeply nested list still gives one short line). Kinds, tunings, units and rules are read from
:mod:`pbrlab.registry` at each call, so a law registered from outside pbrlab flows through.

:class:`SpecReader` is composed of its frame and plain values (:class:`pbrlab.jobs._values.ValueReader`:
the failure line, numbers, lists, choices), its parameter fields (:class:`pbrlab.jobs._params.ParamFields`:
plant, model, draws) and the run fields here (name, scenarios, Ts, seeds, bounds, noise, kinds, tunings);
each name stays importable from here.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from .. import config
from ..checks import show
from ..control import Bounds, LightBounds
from ..registry import KINDS, TUNINGS, check_noise, check_seed, get_kind
from ..sampling import sampling_grid
from ..scenarios import SCENARIOS, get_scenario
from ._params import DISTRIBUTIONS, INTERVAL, NOMINAL, PARAMS, ParamFields
from ._values import MAX_AXIS_VALUES, ValueReader

LED_COLUMNS = {"q_min": "q_led_min", "q_max": "q_led_max", "rate": "q_led_rate", "q_init": "q_led_init"}
"""The keys of a spec's ``[led]`` table (the fields of :class:`~pbrlab.control.LightBounds`) and the run column of
each (:func:`pbrlab.batch.simulate_batch`'s: q_led_min, q_led_max, q_led_init [µmol m^-2 s^-1], q_led_rate
[µmol m^-2 s^-1 h^-1])."""
LED_UNITS = {"q_led_min": "µmol m^-2 s^-1", "q_led_max": "µmol m^-2 s^-1", "q_led_rate": "µmol m^-2 s^-1 h^-1",
             "q_led_init": "µmol m^-2 s^-1"}
"""The unit of each LED run column."""
_LED_DEFAULTS = {"q_min": "light.q0_min", "q_max": "light.q0_max", "rate": "light.q0_rate"}

NAME_MAX = 200
"""Most characters of a spec's name or a design's label (it names a folder)."""
_NAME = re.compile(rf"[A-Za-z0-9][A-Za-z0-9._-]{{0,{NAME_MAX - 1}}}")


def fmt(v: float) -> str:
    """Short text of a number: ``%g`` when exact, the full repr otherwise.

    Parameters
    ----------
    v : float
        The number.
    """
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


def n_seeds(seeds: range | tuple[int, ...] | np.ndarray) -> int:
    """Number of seeds, by arithmetic (``len`` of a range fails past ``sys.maxsize``).

    Parameters
    ----------
    seeds : range, tuple of int or numpy.ndarray of int
        The seeds.
    """
    return seeds.stop - seeds.start if isinstance(seeds, range) else len(seeds)


def owner(key: str) -> str | None:
    """The controller kind that has the tuning ``key``, if any (read from the registry).

    Parameters
    ----------
    key : str
        A column name.
    """
    return next((k.name for k in KINDS.values() if key in k.tunings), None)


def draw(rng: np.random.Generator, dist: str, lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` draws of one parameter: uniform in [lo, hi], or loguniform (uniform in log), clipped to [lo, hi].

    One block of ``rng.random(n)``: the draws of a spec are those of its file order.

    Parameters
    ----------
    rng : numpy.random.Generator
        The stream.
    dist : {"uniform", "loguniform"}
        The distribution.
    lo, hi : float
        The bounds [unit of the parameter], lo < hi (lo > 0 for loguniform).
    n : int
        Draws (a count).
    """
    u = rng.random(n)
    x = lo + (hi - lo) * u if dist == "uniform" else np.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u)
    return np.clip(x, lo, hi)


class SpecReader(ParamFields):
    """The fields of a spec; a spec reader (sweep, tune) subclasses it and composes them.

    Each failure is one :attr:`error` line prefixed by the source, ``SOURCE: WHERE: MESSAGE``. The frame and
    the plain values come from :class:`~pbrlab.jobs._values.ValueReader`, the parameter fields (``plant``,
    ``model``, draws) from :class:`~pbrlab.jobs._params.ParamFields`; the run fields are here.

    Parameters
    ----------
    source : str
        What the spec was read from (a file name), first in every message.
    """

    # --- the run fields ---------------------------------------------------------------------------

    def name(self, where: str, v: Any) -> str:
        """A name that names a folder: 1 to :data:`NAME_MAX` letters, digits, '.', '_' or '-', no '..'.

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        if not (isinstance(v, str) and v.strip()):
            self.fail(where, f"must be a non-empty string, got {show(v)}")
        if not _NAME.fullmatch(v) or ".." in v:
            self.fail(where, f"must be at most {NAME_MAX} letters, digits, '.', '_' or '-' (it names a folder, as "
                             f"in results/sweep-NAME or results/tune-NAME), got {show(v)}")
        return v

    def scenarios(self, where: str, v: Any) -> tuple[str, ...]:
        """A scenario name or a list of distinct ones, each of :data:`pbrlab.scenarios.SCENARIOS`.

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        names = self.items(where, v)
        for s in names:
            if not isinstance(s, str) or s not in SCENARIOS:
                self.fail(where, f"unknown scenario {show(s)}; allowed: {', '.join(SCENARIOS)}")
        self.distinct(where, names)
        return tuple(names)

    def sampling_periods(self, where: str, v: Any, scenarios: tuple[str, ...], *,
                         many: bool = True) -> tuple[float, ...]:
        """Distinct sampling periods [h], each > 0 and fitting every scenario (default ``config "loop.Ts"``).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value (None: the default).
        scenarios : tuple of str
            The scenarios each period must fit (:func:`pbrlab.sampling.sampling_grid`).
        many : bool
            Allow a list; else one number.
        """
        v = config.get("loop.Ts", v)
        Ts = [self.number(where, x) for x in (self.items(where, v) if many else [v])]
        self.distinct(where, Ts)
        for ts in Ts:
            if ts <= 0:
                self.fail(where, f"must be > 0 h, got {ts!r}")
        for s in scenarios:
            scenario = get_scenario(s)
            for ts in Ts:
                try:
                    sampling_grid(scenario, ts)
                except ValueError as exc:
                    self.fail(where, f"Ts = {ts!r} h does not fit scenario {s!r}: {exc}")
        return tuple(Ts)

    def seeds(self, where: str, v: Any, *, lists: bool = True,
              max_count: int | None = None) -> range | tuple[int, ...]:
        """Noise seeds: an int n (seeds 0..n-1), {start, count}, or (``lists``) a list of distinct ints.

        Each seed obeys :func:`pbrlab.registry.check_seed`; a range is checked at its ends, never
        iterated, and a contiguous list is a range.

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        lists : bool
            Allow a list of seeds.
        max_count : int, optional
            Most seeds (None: no bound here; the spec's run count bounds them).
        """
        if isinstance(v, Mapping):
            self.table(where, v, ("start", "count"))
            if "count" not in v:
                self.fail(where, "needs count, as in {start = 0, count = 100}")
            start = self.integer(f"{where} start", v.get("start", 0), 0)
            seeds: range | tuple[int, ...] = range(start, start + self.integer(f"{where} count", v["count"], 1,
                                                                               max_count))
        elif lists and isinstance(v, list | tuple):
            vals = [self.integer(where, x, 0) for x in self.items(where, v)]
            self.distinct(where, vals)
            contiguous = all(b == a + 1 for a, b in zip(vals, vals[1:]))
            seeds = range(vals[0], vals[0] + len(vals)) if contiguous else tuple(vals)
            if max_count is not None and len(vals) > max_count:
                self.fail(where, f"must hold at most {max_count} seeds, got {len(vals)}")
        else:
            seeds = range(self.integer(where, v, 1, max_count))
        for s in (seeds.start, seeds.stop - 1) if isinstance(seeds, range) else seeds:
            self.seed_rule(where, s)
        return seeds

    def seed_rule(self, where: str, s: int) -> None:
        """Fail unless ``s`` passes :func:`pbrlab.registry.check_seed`.

        Parameters
        ----------
        where : str
            The key.
        s : int
            A seed.
        """
        try:
            check_seed(s)
        except ValueError as exc:  # the registry may quote the value in full: too long past 128 bits
            self.fail(where, str(exc) if s.bit_length() <= 128 else
                      f"seed must be an integer in [0, 2**63 - 1], got {show(s)}")

    def seed(self, where: str, v: Any) -> int:
        """The seed of a spec's random draws: an integer in [0, 2**63 - 1] (:func:`pbrlab.registry.check_seed`).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        s = self.integer(where, v, 0)
        self.seed_rule(where, s)
        return s

    def bounds(self, where: str, table: Mapping[str, Any]) -> Bounds:
        """The D bounds [h^-1] of ``table``'s ``D_min`` and ``D_max`` (defaults ``config "loop.D_min"``, ...).

        Parameters
        ----------
        where : str
            The table (``[sweep]``).
        table : Mapping
            The table.
        """
        D = {k: self.number(f"{where} {k}", config.get(f"loop.{k}", table.get(k))) for k in ("D_min", "D_max")}
        try:
            return Bounds(**D)
        except ValueError as exc:
            self.fail(f"{where} D_min/D_max", str(exc))

    def noise(self, where: str, v: Any) -> float:
        """Measurement noise, a fraction of X (:func:`pbrlab.registry.check_noise`; default ``config "loop.noise"``).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value (None: the default).
        """
        x = self.number(where, config.get("loop.noise", v))
        try:
            return check_noise(x)
        except ValueError as exc:
            self.fail(where, str(exc))

    def led(self, where: str, v: Any, *, many: bool = True) -> dict[str, tuple[float, ...]]:
        """The LED actuator of a ``[led]`` table: run column (:data:`LED_COLUMNS`) -> its distinct values.

        Each key is a number or (``many``) a list of numbers, ``{linspace = ...}`` or ``{geomspace = ...}``
        (:meth:`~pbrlab.jobs._values.ValueReader.values`); a key not given takes ``config "light.q0_min"``,
        ``"light.q0_max"``, ``"light.q0_rate"``, and ``q_init`` not given is left out (each run starts at its
        q_min). Every combination of the values must be a :class:`~pbrlab.control.LightBounds` (its rules are
        linear in the fields, so the corners of the box are checked).

        Parameters
        ----------
        where : str
            The table (``[led]``).
        v : object
            Its value.
        many : bool
            Allow lists; else one number a key.
        """
        t = self.table(where, v, tuple(LED_COLUMNS))
        out: dict[str, tuple[float, ...]] = {}
        for key, column in LED_COLUMNS.items():
            if key not in t and key not in _LED_DEFAULTS:
                continue
            w = self.key(where, key)
            value = config.get(_LED_DEFAULTS[key], t.get(key)) if key in _LED_DEFAULTS else t[key]
            out[column] = self.values(w, value) if many else (self.number(w, value),)
        fields = {column: key for key, column in LED_COLUMNS.items()}
        for corner in itertools.product(*(sorted({min(vals), max(vals)}) for vals in out.values())):
            values = {fields[c]: x for c, x in zip(out, corner)}
            try:
                LightBounds(**values)
            except (TypeError, ValueError) as exc:
                combo = ", ".join(f"{k} = {fmt(x)}" for k, x in values.items())
                self.fail(where, f"{combo} is not allowed: {exc}" if any(len(x) > 1 for x in out.values())
                          else str(exc))
        return out

    def kind(self, where: str, v: Any) -> str:
        """A controller kind of :data:`pbrlab.registry.KINDS` (read at each call: a registered law is one).

        Parameters
        ----------
        where : str
            The key.
        v : object
            The value.
        """
        return self.choice(where, v, tuple(KINDS))

    def tuning(self, where: str, kind: str, name: str, x: float, Ts: tuple[float, ...]) -> None:
        """Check one tuning value by its rule in :data:`pbrlab.registry.TUNINGS`, then by the kind's own
        constructor at every sampling period (a window that must be a whole number of Ts, say).

        Parameters
        ----------
        where : str
            The key.
        kind : str
            The controller kind.
        name : str
            The tuning.
        x : float
            Its value [unit of the tuning].
        Ts : tuple of float
            The sampling periods [h].
        """
        try:
            TUNINGS[name].check(x)
            for ts in Ts:
                get_kind(kind).make(Ts=ts, **{name: x})
        except ValueError as exc:
            self.fail(where, str(exc))


__all__ = ["DISTRIBUTIONS", "INTERVAL", "LED_COLUMNS", "LED_UNITS", "MAX_AXIS_VALUES", "NAME_MAX", "NOMINAL", "PARAMS",
           "ParamFields", "SpecReader", "ValueReader", "draw", "fmt", "n_seeds", "owner", "show"]
