"""The checks behind :func:`pbrlab.sweep.spec.parse_spec`: every failure is one :class:`SpecError` line.

The fields a sweep shares with a tune (name, scenarios, Ts, seeds, bounds, noise, draws, tunings, [led])
are those of :mod:`pbrlab.jobs.fields`, the one vocabulary of spec fields; this module composes them
into a sweep's tables and adds what only a sweep has (the [grid] axes, the [[controller]] entries, the
run and chunk counts). Each check names the key, the bad value and what is allowed, and runs before
anything is simulated. Sizes are checked by arithmetic alone (a range of 10^12 seeds is never
iterated).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import config
from ..control import Bounds
from ..jobs.fields import MAX_AXIS_VALUES, PARAMS, SpecReader, fmt, n_seeds, owner, show
from ..modelfile import describe
from ..models import X_MAX
from ..registry import KINDS, TUNINGS, unit
from ..scenarios import SCENARIOS

MAX_RUNS = 10**8
"""Most runs in one sweep."""
MAX_CHUNKS = 100_000
"""Most chunk files in one sweep (raise ``[sweep] chunk`` for more runs)."""
DEFAULT_CHUNK = 4096
"""Runs per chunk unless [sweep] chunk says otherwise."""
DEFAULT_NOISE = config.get("loop.noise")
"""Measurement noise (fraction of X) of a sweep that does not sweep ``noise`` (the table of defaults')."""
_SWEEP_KEYS = ("name", "scenario", "Ts", "seeds", "chunk", "seed", "D_min", "D_max", "plant", "model")
_TOP_KEYS = ("sweep", "grid", "random", "led", "controller")


class SpecError(ValueError):
    """An invalid sweep spec: one line naming the key, the bad value and what is allowed."""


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
    led : dict
        The LED's run columns (:data:`pbrlab.jobs.fields.LED_COLUMNS`) -> distinct values, of ``[led]``
        (:meth:`pbrlab.jobs.fields.SpecReader.led`); empty: the runs have no LED.
    files : dict
        ``plant_file`` / ``model_file`` -> :func:`pbrlab.modelfile.describe` of the model file read (path,
        sha256, model, changed fields), for the model files the spec names.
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
    files: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    led: dict[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)


class Reader(SpecReader):
    """The checks of :func:`parse_spec`: each failure is one SpecError line prefixed by the source."""

    error = SpecError
    what = "sweep"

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
        """Fail unless ``v`` is an allowed value of the axis (noise: :func:`pbrlab.registry.check_noise`; X0; a
        parameter column: its dataclass's check)."""
        if axis == "noise":
            self.noise(where, v)
        if axis == "X0" and not 0 < v <= X_MAX:
            self.fail(where, f"X0 must lie in (0, {X_MAX:g}] {unit('X0')}, got {v!r}")
        if "." in axis:
            super().physical(where, axis, v)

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
            dist, lo, hi = self.distribution(where, w, key)
            for x in (lo, hi):
                self.physical(where, key, x)
            out[key] = (dist, lo, hi)
        if not out:
            self.fail("[random]", "needs at least one axis besides samples")
        return out, samples

    def controllers(self, v: Any, Ts: tuple[float, ...]) -> list[tuple[str, str | None, str, Tunings]]:
        if v is None or isinstance(v, Mapping) or not isinstance(v, list | tuple) or not v:
            self.fail("[[controller]]", f"at least one [[controller]] entry is required (an array of tables), "
                                        f"got {show(v)}")
        raw = []
        for i, entry in enumerate(v, 1):
            where = f"[[controller]] #{i}"
            self.table(where, entry, None)
            kind = self.kind(f"{where} kind", entry.get("kind"))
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
                    self.tuning(f"{where} {t}", kind, t, x, Ts)
                tunings.append((t, vals))
            raw.append((kind, label, tuple(tunings)))
        unlabelled = [kind for kind, label, _ in raw if label is None]
        entries: list[tuple[str, str | None, str, tuple[tuple[str, tuple[float, ...]], ...]]] = []
        seen: dict[str, int] = {}
        for i, (kind, label, tuned) in enumerate(raw, 1):
            base = label
            if base is None:  # the kind, and the fixed non-default tunings when the kind is not alone
                fixed = [f"{t}={fmt(vs[0])}" for t, vs in tuned if len(vs) == 1 and vs[0] != TUNINGS[t].default]
                base = " ".join([kind] + (fixed if unlabelled.count(kind) > 1 else []))
            if base in seen:
                self.fail(f"[[controller]] #{i} label", f"{base!r} is also the label of entry #{seen[base]}; "
                                                        "give each entry a distinct label")
            seen[base] = i
            entries.append((kind, label, base, tuned))
        return entries

    def spec(self, data: Any) -> Checked:
        self.table("top level", data, _TOP_KEYS)
        sw = self.table("[sweep]", data.get("sweep", {}), _SWEEP_KEYS)
        name = self.name("[sweep] name", sw.get("name", Path(self.source).stem))
        if "scenario" not in sw:
            self.fail("[sweep]", f"scenario is required: a name or a list of names among {', '.join(SCENARIOS)}")
        scenarios = self.scenarios("[sweep] scenario", sw["scenario"])
        Ts = self.sampling_periods("[sweep] Ts", sw.get("Ts"), scenarios)
        seeds = self.seeds("[sweep] seeds", sw.get("seeds", 1))
        chunk = self.integer("[sweep] chunk", sw.get("chunk", DEFAULT_CHUNK), 1)
        seed = self.seed("[sweep] seed", sw.get("seed", 0))
        bounds = self.bounds("[sweep]", sw)
        nominal = self.nominal("[sweep]", sw)
        grid = self.grid(data.get("grid", {}))
        random, samples = self.random(data.get("random"), grid)
        self.combinations("[grid]/[random]", {a: (min(v), max(v)) for a, v in grid.items()}
                          | {a: (lo, hi) for a, (_, lo, hi) in random.items()})
        for key, values in nominal.items():  # a field of the nominal plant or model that differs from Table 1 / 2
            table = dataclasses.asdict(PARAMS[key]())  # and is not swept: an axis of one value, like any other
            grid |= {f"{key}.{k}": (x,) for k, x in values.items()
                     if x != table[k] and f"{key}.{k}" not in grid and f"{key}.{k}" not in random}
        led = self.led("[led]", data["led"]) if "led" in data else {}
        entries = self.controllers(data.get("controller"), Ts)
        n_combos = sum(math.prod(len(v) for _, v in e[3]) for e in entries)
        sizes = [len(scenarios), len(Ts), n_combos, math.prod(len(v) for v in grid.values()),
                 math.prod(len(v) for v in led.values()), samples, n_seeds(seeds)]
        n_runs = math.prod(sizes)
        if n_runs > MAX_RUNS:
            self.fail("sweep", f"{n_runs} runs (scenarios x Ts x controllers x grid x led x samples x seeds = "
                               f"{' x '.join(map(str, sizes))}); at most {MAX_RUNS}")
        blocks = len(scenarios) * len(Ts)  # a chunk holds runs of one (scenario, Ts) block
        n_chunks = blocks * -(-(n_runs // blocks) // chunk)
        if n_chunks > MAX_CHUNKS:
            self.fail("[sweep] chunk", f"chunk = {chunk} cuts the {n_runs} runs into {n_chunks} chunk files; at most "
                                       f"{MAX_CHUNKS} (raise chunk)")
        files = {f"{key}_file": describe(mf) for key, mf in self.files.items()}  # as simulate records them
        return Checked(name, scenarios, Ts, seeds, chunk, seed, bounds, grid, random, samples, entries, files, led)


__all__ = ["DEFAULT_CHUNK", "DEFAULT_NOISE", "MAX_AXIS_VALUES", "MAX_CHUNKS", "MAX_RUNS", "Checked", "Reader",
           "SpecError", "Tunings", "fmt", "n_seeds", "owner", "show"]
