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
======================  ================================================================================

Every value is checked with :mod:`pbrlab.checks` (a bool or a string is no number); a failure is one
line, ``SOURCE: WHERE: MESSAGE``, its value shortened by :func:`pbrlab.checks.show` (a huge integer or a
deeply nested list still gives one short line). Kinds, tunings, units and rules are read from
:mod:`pbrlab.registry` at each call, so a law registered from outside pbrlab flows through.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from .. import checks, config
from ..checks import show
from ..control import Bounds
from ..modelfile import ModelFile, ModelFileError, read_model
from ..models import PlantParams, SimplifiedParams
from ..registry import KINDS, TUNINGS, check_noise, check_seed, get_kind
from ..sampling import sampling_grid
from ..scenarios import SCENARIOS, get_scenario

NAME_MAX = 200
"""Most characters of a spec's name or a design's label (it names a folder)."""
MAX_AXIS_VALUES = 10_000
"""Most values of one list of numbers ({linspace}, {geomspace}, a grid axis)."""
PARAMS = {"plant": PlantParams, "model": SimplifiedParams}
"""The parameter dataclasses whose fields a spec may set or draw (``plant.<field>``, ``model.<field>``)."""
NOMINAL = {"plant": "takache", "model": "simplified"}
"""The keys of a nominal parameter set (:meth:`SpecReader.nominal`) and the model of the model file each takes."""
DISTRIBUTIONS = ("uniform", "loguniform")
"""The distributions of a draw."""
INTERVAL = "interval"
"""The bounds of a draw that are the interval of its field in the nominal model file (``{uniform = "interval"}``)."""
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


def n_seeds(seeds: range | tuple[int, ...]) -> int:
    """Number of seeds, by arithmetic (``len`` of a range fails past ``sys.maxsize``).

    Parameters
    ----------
    seeds : range or tuple of int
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


class SpecReader:
    """The fields of a spec; a spec reader (sweep, tune) subclasses it and composes them.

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
        self.files: dict[str, ModelFile] = {}
        """The model files read by :meth:`nominal`, by key (``plant``, ``model``)."""
        self.bases: dict[str, PlantParams | SimplifiedParams] = {}
        """The nominal parameters by key, the base of :meth:`physical` and :meth:`combinations`."""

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

    # --- numbers ----------------------------------------------------------------------------------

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
        if len(set(vals)) != len(vals):
            seen: set[Any] = set()
            dup = next(x for x in vals if x in seen or seen.add(x))
            self.fail(where, f"values must be distinct, {show(dup)} appears twice")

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

    # --- the fields -------------------------------------------------------------------------------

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

    def flat(self, where: str, v: Any) -> list[tuple[str, Any]]:
        """Entries of a table of parameters; the dotted-key form plant.K = ... reads as "plant.K".

        Parameters
        ----------
        where : str
            The table.
        v : object
            Its value.
        """
        out: list[tuple[str, Any]] = []
        for k, w in self.table(where, v, None).items():
            if k in PARAMS and isinstance(w, Mapping):
                out += [(f"{k}.{name}", x) for name, x in w.items()]
            else:
                out.append((k, w))
        keys = [k for k, _ in out]
        for i, k in enumerate(keys):
            if k in keys[:i]:
                self.fail(self.key(where, k), "given twice")
        return out

    def nominal(self, where: str, table: Mapping[str, Any]) -> dict[str, dict[str, float]]:
        """The nominal plant and controller model of ``table``'s keys ``plant`` and ``model`` (those given).

        Each is the path of a model file (:func:`pbrlab.modelfile.read_model`; a relative path is read from the
        spec's folder), whose ``model`` must be that of the key (:data:`NOMINAL`), or a table of fields (the
        form a spec's ``to_dict`` writes); a field not given keeps Table 1 / Table 2's value. The files read are
        kept in :attr:`files` (for draws from their intervals), the parameters in :attr:`bases`.

        Parameters
        ----------
        where : str
            The table (``[sweep]``).
        table : Mapping
            The table.

        Returns
        -------
        dict
            Key -> every field of its parameters [the field's unit].
        """
        out: dict[str, dict[str, float]] = {}
        for key, model in NOMINAL.items():
            if key not in table:
                continue
            v, w, cls = table[key], self.key(where, key), PARAMS[key]
            allowed = f"the path of a {model!r} model file or a table of {cls.__name__} fields"
            if isinstance(v, str) and not v.strip():
                self.fail(w, f"must be {allowed}, got an empty string")
            if isinstance(v, str):
                path = Path(v) if Path(v).is_absolute() else Path(self.source).parent / v
                try:
                    mf = read_model(path)
                except ModelFileError as exc:
                    self.fail(w, str(exc))
                if mf.model != model:
                    self.fail(w, f"{path} holds a {mf.model!r} model; {key} takes a {model!r} model file "
                                 f"({cls.__name__})")
                self.files[key], params = mf, mf.params
            elif isinstance(v, Mapping):
                names = tuple(f.name for f in dataclasses.fields(cls))
                self.table(w, v, names)
                values = {k: self.number(f"{w}.{k}", x) for k, x in v.items()}  # each fails with its own key
                try:
                    params = cls(**values)
                except ValueError as exc:  # a joint rule of the fields
                    self.fail(w, str(exc))
            else:
                self.fail(w, f"must be {allowed}, got {show(v)}")
            self.bases[key] = params
            out[key] = dataclasses.asdict(params)
        return out

    def distribution(self, where: str, w: Any, column: str | None = None) -> tuple[str, float, float]:
        """``(dist, lo, hi)`` of ``{uniform = [lo, hi]}`` or ``{loguniform = [lo, hi]}`` (lo < hi; lo > 0 in log).

        ``{uniform = "interval"}`` (or loguniform) takes [lo, hi] from the ``[intervals]`` of the model file
        that :meth:`nominal` read for the column's key (``plant.K``: the file of ``plant``).

        Parameters
        ----------
        where : str
            The key.
        w : object
            The value.
        column : str, optional
            The column drawn (``plant.K``), for ``"interval"``.
        """
        if not isinstance(w, Mapping) or len(w) != 1 or next(iter(w)) not in DISTRIBUTIONS:
            self.fail(where, f"must be {{uniform = [lo, hi]}} or {{loguniform = [lo, hi]}}, got {show(w)}")
        ((dist, arg),) = w.items()
        if arg == INTERVAL and column is not None:
            arg = list(self.interval(where, column))
        if not isinstance(arg, list | tuple) or len(arg) != 2:
            self.fail(where, f"{dist} needs [lo, hi] or {INTERVAL!r} (a model file's), got {show(arg)}")
        lo, hi = (self.number(f"{where} {dist}", x) for x in arg)
        if dist == "loguniform" and lo <= 0:
            self.fail(where, f"loguniform needs lo > 0, got [{show(arg[0])}, {show(arg[1])}]")
        if lo >= hi:
            self.fail(where, f"{dist} needs lo < hi, got [{show(arg[0])}, {show(arg[1])}]")
        return dist, lo, hi

    def interval(self, where: str, column: str) -> tuple[float, float]:
        """The interval of ``column``'s field in the model file of its key (``plant.K``: ``[intervals] K`` of the
        file of ``plant``).

        Parameters
        ----------
        where : str
            The key.
        column : str
            ``plant.<field>`` or ``model.<field>``.
        """
        key, _, name = column.partition(".")
        mf = self.files.get(key)
        if mf is None:
            self.fail(where, f"{INTERVAL!r} draws from the [intervals] of the model file named by {key} = \"FILE\" "
                             f"in the spec's main table; no {key} model file is given")
        if name not in mf.intervals:
            has = ", ".join(mf.intervals) or "none"
            self.fail(where, f"the model file {mf.path} has no interval for {name} (intervals: {has})")
        return mf.intervals[name]

    def physical(self, where: str, column: str, v: float) -> None:
        """Fail unless ``v`` is an allowed value of a ``plant.<field>`` or ``model.<field>`` column (its
        dataclass's own check).

        Parameters
        ----------
        where : str
            The key.
        column : str
            The column.
        v : float
            The value [unit of the column].
        """
        prefix, name = column.split(".", 1)
        try:
            dataclasses.replace(self.bases.get(prefix) or PARAMS[prefix](), **{name: v})
        except ValueError as exc:
            self.fail(where, f"{v!r} is not allowed: {exc}")

    def combinations(self, where: str, box: Mapping[str, tuple[float, float]]) -> None:
        """Check the corners of a box of parameter columns: the joint checks (fit ranges) are bilinear, so the
        box is valid when its corners are. The fields outside the box are the nominal ones (:attr:`bases`).

        Parameters
        ----------
        where : str
            The tables, for the message.
        box : Mapping
            Column -> (least, largest value).
        """
        for prefix, cls in PARAMS.items():
            swept = {a.split(".", 1)[1]: sorted(set(r)) for a, r in box.items() if a.startswith(prefix + ".")}
            if len(swept) < 2:  # one column: its ends are checked by physical()
                continue
            for corner in itertools.product(*swept.values()):
                try:
                    dataclasses.replace(self.bases.get(prefix) or cls(), **dict(zip(swept, corner)))
                except ValueError as exc:
                    combo = ", ".join(f"{prefix}.{k} = {x!r}" for k, x in zip(swept, corner))
                    self.fail(where, f"the combination {combo} is not allowed: {exc}")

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


__all__ = ["DISTRIBUTIONS", "INTERVAL", "MAX_AXIS_VALUES", "NAME_MAX", "NOMINAL", "PARAMS", "SpecReader", "draw",
           "fmt", "n_seeds", "owner", "show"]
