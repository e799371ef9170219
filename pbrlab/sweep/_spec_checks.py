"""The checks behind :func:`pbrlab.sweep.spec.parse_spec`: every failure is one :class:`SpecError` line.

Each check names the key, the bad value and what is allowed, and runs before anything is
simulated: types, ranges, the physical checks of :class:`~pbrlab.models.PlantParams`
and :class:`~pbrlab.models.SimplifiedParams`, the sampling grid of each scenario
(:func:`pbrlab.sampling.sampling_grid`) and the window of the model-free controller.

The controller kinds, their tunings, defaults, units and rules, and the rules of the noise
and of the seeds are those of :mod:`pbrlab.registry`, the one table that ``simulate``, the
engine and the CLI read too. Sizes are checked by arithmetic alone (a range of 10^12 seeds
is never iterated), and a value is quoted in a message shortened (:func:`show`), so a huge
integer or a deeply nested list still gives one short line.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..control import Bounds, ModelFreeController
from ..io import SpecReader, show
from ..models import X_MAX, PlantParams, SimplifiedParams
from ..registry import KINDS, NOISE_DEFAULT, TUNINGS, check_noise, check_seed, unit
from ..sampling import sampling_grid
from ..scenarios import SCENARIOS, get_scenario

MAX_RUNS = 10**8
"""Most runs in one sweep."""
MAX_CHUNKS = 100_000
"""Most chunk files in one sweep (raise ``[sweep] chunk`` for more runs)."""
MAX_AXIS_VALUES = 10_000
"""Most values of one grid axis (a denser sampling is what [random] is for)."""
DEFAULT_CHUNK = 4096
"""Runs per chunk unless [sweep] chunk says otherwise."""
DEFAULT_NOISE = NOISE_DEFAULT
"""Measurement noise (fraction of X) of a sweep that does not sweep ``noise`` (the registry's default)."""
PARAMS = {"plant": PlantParams, "model": SimplifiedParams}
_SWEEP_KEYS = ("name", "scenario", "Ts", "seeds", "chunk", "seed", "D_min", "D_max")
_TOP_KEYS = ("sweep", "grid", "random", "controller")


class SpecError(ValueError):
    """An invalid sweep spec: one line naming the key, the bad value and what is allowed."""


def fmt(v: float) -> str:
    """Short text of a number: ``%g`` when exact, the full repr otherwise."""
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


Tunings = tuple[tuple[str, tuple[float, ...]], ...]


@dataclass(frozen=True)
class Checked:
    """A spec that passed every check, with its values normalized.

    Attributes
    ----------
    name : str
    scenarios : tuple of str
    Ts : tuple of float
        Sampling periods [h].
    seeds : range or tuple of int
        Noise seeds (each obeys :func:`pbrlab.registry.check_seed`).
    chunk, seed : int
        Runs per chunk; seed of the random draws.
    bounds : Bounds
        D_min, D_max [h^-1].
    grid : dict
        Axis name -> distinct values, file order.
    random : dict
        Axis name -> (distribution, lo, hi), file order.
    samples : int
        Random samples (1 without [random]).
    entries : list of (kind, label or None, resolved label, tunings)
    """

    name: str
    scenarios: tuple[str, ...]
    Ts: tuple[float, ...]
    seeds: range | tuple[int, ...]
    chunk: int
    seed: int
    bounds: Bounds
    grid: dict[str, tuple[float, ...]]
    random: dict[str, tuple[str, float, float]]
    samples: int
    entries: list[tuple[str, str | None, str, Tunings]]


def n_seeds(seeds: range | tuple[int, ...]) -> int:
    """Number of seeds, by arithmetic (``len`` of a range fails past ``sys.maxsize``)."""
    return seeds.stop - seeds.start if isinstance(seeds, range) else len(seeds)


def owner(key: str) -> str | None:
    """The controller kind that has the tuning ``key``, if any."""
    return next((k.name for k in KINDS.values() if key in k.tunings), None)


class Reader(SpecReader):
    """The checks of :func:`parse_spec`: each failure is one SpecError line prefixed by the source."""

    error = SpecError

    @staticmethod
    def key(table: str, key: str) -> str:
        return f'{table} "{key}"' if "." in key else f"{table} {key}"

    def number(self, where: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(where, f"must be a number, got {show(v)}")
        if not math.isfinite(float(v) if abs(v) < 1e300 else math.inf):
            self.fail(where, f"must be finite, got {show(v)}")
        return float(v)

    def integer(self, where: str, v: Any, low: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            self.fail(where, f"must be an integer >= {low}, got {show(v)}")
        return int(v)

    def items(self, where: str, v: Any) -> list[Any]:
        if isinstance(v, list | tuple):
            if not v:
                self.fail(where, "must not be an empty list")
            return list(v)
        return [v]

    def distinct(self, where: str, vals: list[Any]) -> None:
        if len(set(vals)) != len(vals):
            seen: set[Any] = set()
            dup = next(x for x in vals if x in seen or seen.add(x))
            self.fail(where, f"values must be distinct, {show(dup)} appears twice")

    def values(self, where: str, v: Any) -> tuple[float, ...]:
        """A number, a list of numbers, {linspace = [lo, hi, n]} or {geomspace = [lo, hi, n]}."""
        if isinstance(v, Mapping):
            if len(v) != 1 or next(iter(v)) not in ("linspace", "geomspace"):
                self.fail(where, f"a table value must be {{linspace = [lo, hi, n]}} or {{geomspace = [lo, hi, n]}}, "
                                 f"got {show(dict(v))}")
            ((form, arg),) = v.items()
            if not isinstance(arg, list | tuple) or len(arg) != 3:
                self.fail(where, f"{form} needs [lo, hi, n], got {show(arg)}")
            lo, hi = (self.number(f"{where} {form}", x) for x in arg[:2])
            n = arg[2]
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_AXIS_VALUES:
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

    def axis(self, table: str, key: str, extra: str = "") -> None:
        """Fail unless ``key`` names a sweepable axis."""
        if key in ("noise", "X0"):
            return
        prefix, _, name = key.partition(".")
        if prefix in PARAMS and name in {f.name for f in dataclasses.fields(PARAMS[prefix])}:
            return
        kind = owner(key)
        if kind is not None:
            self.fail(self.key(table, key), f"{key} is a tuning of {kind} controllers; set it in a "
                                            f"[[controller]] entry with kind = {kind!r}")
        fields = {p: ", ".join(f.name for f in dataclasses.fields(c)) for p, c in PARAMS.items()}
        self.fail(self.key(table, key), f"unknown key; allowed keys: {extra}noise, X0, plant.<field> "
                                        f"({fields['plant']}), model.<field> ({fields['model']})")

    def physical(self, where: str, axis: str, v: float) -> None:
        """Fail unless ``v`` is an allowed value of the axis (noise: :func:`pbrlab.registry.check_noise`)."""
        if axis == "noise":
            try:
                check_noise(v)
            except ValueError as exc:
                self.fail(where, str(exc))
        if axis == "X0" and not 0 < v <= X_MAX:
            self.fail(where, f"X0 must lie in (0, {X_MAX:g}] {unit('X0')}, got {v!r}")
        if "." in axis:
            prefix, name = axis.split(".", 1)
            try:
                dataclasses.replace(PARAMS[prefix](), **{name: v})
            except ValueError as exc:
                self.fail(where, f"{v!r} is not allowed: {exc}")

    def flat(self, where: str, v: Any) -> list[tuple[str, Any]]:
        """Entries of [grid]/[random]; the dotted-key form plant.K = ... reads as "plant.K"."""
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

    def grid(self, v: Any) -> dict[str, tuple[float, ...]]:
        grid: dict[str, tuple[float, ...]] = {}
        for key, w in self.flat("[grid]", v):
            self.axis("[grid]", key)
            grid[key] = self.values(self.key("[grid]", key), w)
            for x in grid[key]:
                self.physical(self.key("[grid]", key), key, x)
        return grid

    def random(self, v: Any, grid: Mapping[str, Any]) -> tuple[dict[str, tuple[str, float, float]], int]:
        if v is None:
            return {}, 1
        entries = self.flat("[random]", v)
        if "samples" not in dict(entries):
            self.fail("[random]", "samples is required, an integer >= 1")
        samples = self.integer("[random] samples", dict(entries)["samples"], 1)
        out: dict[str, tuple[str, float, float]] = {}
        for key, w in entries:
            if key == "samples":
                continue
            where = self.key("[random]", key)
            self.axis("[random]", key, extra="samples, ")
            if key in grid:
                self.fail(where, "is a [grid] axis too; an axis is either gridded or random")
            if not isinstance(w, Mapping) or len(w) != 1 or next(iter(w)) not in ("uniform", "loguniform"):
                self.fail(where, f"must be {{uniform = [lo, hi]}} or {{loguniform = [lo, hi]}}, got {show(w)}")
            ((dist, arg),) = w.items()
            if not isinstance(arg, list | tuple) or len(arg) != 2:
                self.fail(where, f"{dist} needs [lo, hi], got {show(arg)}")
            lo, hi = (self.number(f"{where} {dist}", x) for x in arg)
            if dist == "loguniform" and lo <= 0:
                self.fail(where, f"loguniform needs lo > 0, got [{show(arg[0])}, {show(arg[1])}]")
            if lo >= hi:
                self.fail(where, f"{dist} needs lo < hi, got [{show(arg[0])}, {show(arg[1])}]")
            for x in (lo, hi):
                self.physical(where, key, x)
            out[key] = (dist, lo, hi)
        if not out:
            self.fail("[random]", "needs at least one axis besides samples")
        return out, samples

    def combinations(self, grid: Mapping[str, tuple[float, ...]],
                     random: Mapping[str, tuple[str, float, float]]) -> None:
        """Check the corners of the box of swept parameters: the joint checks (fit ranges) are
        bilinear, so the box is valid when its corners are."""
        box = {a: (min(v), max(v)) for a, v in grid.items()} | {a: (lo, hi) for a, (_, lo, hi) in random.items()}
        for prefix, cls in PARAMS.items():
            swept = {a.split(".", 1)[1]: sorted(set(r)) for a, r in box.items() if a.startswith(prefix + ".")}
            if len(swept) < 2:
                continue
            for corner in itertools.product(*swept.values()):
                try:
                    cls(**dict(zip(swept, corner)))
                except ValueError as exc:
                    combo = ", ".join(f"{prefix}.{k} = {x!r}" for k, x in zip(swept, corner))
                    self.fail("[grid]/[random]", f"the combination {combo} is not allowed: {exc}")

    def tuning(self, where: str, name: str, x: float, Ts: tuple[float, ...]) -> None:
        """Check one tuning value by its rule in :data:`pbrlab.registry.TUNINGS`; tau against every Ts by
        the controller's own window rule, which the batch engine applies too."""
        try:
            TUNINGS[name].check(x)
        except ValueError as exc:
            self.fail(where, str(exc))
        for ts in Ts if name == "tau" else ():
            try:
                ModelFreeController(tau=x, Ts=ts)
            except ValueError as exc:
                self.fail(where, str(exc))

    def controllers(self, v: Any, Ts: tuple[float, ...]) -> list[tuple[str, str | None, str, Tunings]]:
        if v is None or isinstance(v, Mapping) or not isinstance(v, list | tuple) or not v:
            self.fail("[[controller]]", f"at least one [[controller]] entry is required (an array of tables), "
                                        f"got {show(v)}")
        raw = []
        for i, entry in enumerate(v, 1):
            where = f"[[controller]] #{i}"
            self.table(where, entry, None)
            kind = entry.get("kind")
            if not isinstance(kind, str) or kind not in KINDS:
                self.fail(f"{where} kind", f"must be one of {', '.join(map(repr, KINDS))}, got {show(kind)}")
            names = KINDS[kind].tunings
            allowed = ("kind", "label") + names
            for k in entry:
                if k not in allowed:
                    other = owner(k)
                    hint = f"{k} is a tuning of {other} controllers; " if other else ""
                    self.fail(where, f"unknown key {show(k)} for kind {kind!r}; {hint}allowed keys: "
                                     f"{', '.join(allowed)}")
            label = entry.get("label")
            if label is not None and not (isinstance(label, str) and label.strip()):
                self.fail(f"{where} label", f"must be a non-empty string, got {show(label)}")
            tunings = []
            for t in names:
                vals = self.values(f"{where} {t}", entry.get(t, TUNINGS[t].default))
                for x in vals:
                    self.tuning(f"{where} {t}", t, x, Ts)
                tunings.append((t, vals))
            raw.append((kind, label, tuple(tunings)))
        unlabelled = [kind for kind, label, _ in raw if label is None]
        entries, seen = [], {}
        for i, (kind, label, tunings) in enumerate(raw, 1):
            base = label
            if base is None:  # the kind, and the fixed non-default tunings when the kind is not alone
                fixed = [f"{t}={fmt(vs[0])}" for t, vs in tunings if len(vs) == 1 and vs[0] != TUNINGS[t].default]
                base = " ".join([kind] + (fixed if unlabelled.count(kind) > 1 else []))
            if base in seen:
                self.fail(f"[[controller]] #{i} label", f"{base!r} is also the label of entry #{seen[base]}; "
                                                        "give each entry a distinct label")
            seen[base] = i
            entries.append((kind, label, base, tunings))
        return entries

    def spec(self, data: Any) -> Checked:
        self.table("top level", data, _TOP_KEYS)
        sw = self.table("[sweep]", data.get("sweep", {}), _SWEEP_KEYS)
        name = sw.get("name", Path(self.source).stem)
        if not (isinstance(name, str) and name.strip()):
            self.fail("[sweep] name", f"must be a non-empty string, got {show(name)}")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,199}", name) or ".." in name:
            self.fail("[sweep] name", f"must be at most 200 letters, digits, '.', '_' or '-' (it names the default "
                                      f"folder results/sweep-NAME), got {show(name)}")
        if "scenario" not in sw:
            self.fail("[sweep]", f"scenario is required: a name or a list of names among {', '.join(SCENARIOS)}")
        scenarios = self.items("[sweep] scenario", sw["scenario"])
        for s in scenarios:
            if not isinstance(s, str) or s not in SCENARIOS:
                self.fail("[sweep] scenario", f"unknown scenario {show(s)}; allowed: {', '.join(SCENARIOS)}")
        self.distinct("[sweep] scenario", scenarios)
        Ts = [self.number("[sweep] Ts", x) for x in self.items("[sweep] Ts", sw.get("Ts", 0.1))]
        self.distinct("[sweep] Ts", Ts)
        for ts in Ts:
            if ts <= 0:
                self.fail("[sweep] Ts", f"must be > 0 h, got {ts!r}")
        for s in scenarios:
            scenario = get_scenario(s)
            for ts in Ts:
                try:
                    sampling_grid(scenario, ts)
                except ValueError as exc:
                    self.fail("[sweep] Ts", f"Ts = {ts!r} h does not fit scenario {s!r}: {exc}")
        seeds = self.seeds(sw.get("seeds", 1))
        chunk = self.integer("[sweep] chunk", sw.get("chunk", DEFAULT_CHUNK), 1)
        seed = self.integer("[sweep] seed", sw.get("seed", 0), 0)
        self.seed_rule("[sweep] seed", seed)
        D = {k: self.number(f"[sweep] {k}", sw.get(k, d)) for k, d in (("D_min", 0.0), ("D_max", 0.5))}
        try:
            bounds = Bounds(**D)
        except ValueError as exc:
            self.fail("[sweep] D_min/D_max", str(exc))
        grid = self.grid(data.get("grid", {}))
        random, samples = self.random(data.get("random"), grid)
        self.combinations(grid, random)
        entries = self.controllers(data.get("controller"), tuple(Ts))
        n_combos = sum(math.prod(len(v) for _, v in e[3]) for e in entries)
        sizes = [len(scenarios), len(Ts), n_combos, math.prod(len(v) for v in grid.values()), samples, n_seeds(seeds)]
        n_runs = math.prod(sizes)
        if n_runs > MAX_RUNS:
            self.fail("sweep", f"{n_runs} runs (scenarios x Ts x controllers x grid x samples x seeds = "
                               f"{' x '.join(map(str, sizes))}); at most {MAX_RUNS}")
        blocks = len(scenarios) * len(Ts)  # a chunk holds runs of one (scenario, Ts) block
        n_chunks = blocks * -(-(n_runs // blocks) // chunk)
        if n_chunks > MAX_CHUNKS:
            self.fail("[sweep] chunk", f"chunk = {chunk} cuts the {n_runs} runs into {n_chunks} chunk files; at most "
                                       f"{MAX_CHUNKS} (raise chunk)")
        return Checked(name, tuple(scenarios), tuple(Ts), seeds, chunk, seed, bounds, grid, random, samples, entries)

    def seeds(self, v: Any) -> range | tuple[int, ...]:
        """An int n (seeds 0..n-1), a list of distinct ints, or {start, count}; each seed obeys
        :func:`pbrlab.registry.check_seed`. A range is checked at its ends, never iterated."""
        where = "[sweep] seeds"
        if isinstance(v, Mapping):
            self.table(where, v, ("start", "count"))
            if "count" not in v:
                self.fail(where, "needs count, as in {start = 0, count = 100}")
            start = self.integer(f"{where} start", v.get("start", 0), 0)
            seeds: range | tuple[int, ...] = range(start, start + self.integer(f"{where} count", v["count"], 1))
        elif isinstance(v, list | tuple):
            vals = [self.integer(where, x, 0) for x in self.items(where, v)]
            self.distinct(where, vals)
            contiguous = all(b == a + 1 for a, b in zip(vals, vals[1:]))
            seeds = range(vals[0], vals[0] + len(vals)) if contiguous else tuple(vals)
        else:
            seeds = range(self.integer(where, v, 1))
        for s in (seeds.start, seeds.stop - 1) if isinstance(seeds, range) else seeds:
            self.seed_rule(where, s)
        return seeds

    def seed_rule(self, where: str, s: int) -> None:
        """Fail unless ``s`` passes :func:`pbrlab.registry.check_seed`."""
        try:
            check_seed(s)
        except ValueError as exc:  # the registry quotes the value in full: too long past 128 bits
            self.fail(where, str(exc) if s.bit_length() <= 128 else
                      f"seed must be an integer in [0, 2**63 - 1], got {show(s)}")
