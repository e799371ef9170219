"""Sweep specifications: many closed-loop runs described by one TOML file.

A spec names scenarios, sampling periods, controllers (whose tunings may be gridded),
a cartesian grid of plant, model, noise and X0 values, random draws combined with the
grid, and noise seeds. ``[sweep] plant = "FILE"`` (a model file, :mod:`pbrlab.modelfile`) is the
nominal plant and ``model = "FILE"`` the nominal model of the model-based law: their fields that
differ from Table 1 / 2 and are not swept become grid axes of one value; ``{uniform = "interval"}``
draws a field over the file's interval (:meth:`pbrlab.jobs.fields.SpecReader.nominal`).
:func:`load_spec` reads it and checks everything before anything runs; the :class:`SweepSpec` it returns
decodes any slice of run ids into columns (:meth:`SweepSpec.rows`) from the run id alone (mixed radix), so a
sweep of 10^7 runs is never materialized.

``[led]`` gives the runs an LED actuator (:class:`pbrlab.control.LightBounds`): its keys ``q_min``, ``q_max``
[µmol m^-2 s^-1], ``rate`` [µmol m^-2 s^-1 h^-1] and ``q_init`` [µmol m^-2 s^-1] take a value or a list to
sweep (:meth:`pbrlab.jobs.fields.SpecReader.led`), and become the run columns ``q_led_min``, ``q_led_max``,
``q_led_rate``, ``q_led_init`` of :func:`pbrlab.batch.simulate_batch` (``q_init`` not given: each run's
``q_led_min``). A spec without ``[led]`` runs without an LED, as before.

Row order, outermost to innermost: scenario, Ts, controller entry, that entry's tuning
grid (in the order lam; a, Kp, tau; tau_c), grid axes (file order), the [led] axes (q_min, q_max, rate,
q_init), random sample, seed.
The random draws are made once, at parse time, with ``numpy.random.default_rng(seed)``:
one block of ``samples`` uniform numbers per [random] axis, in file order.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io import read_toml
from ..jobs.fields import LED_COLUMNS, draw
from ..registry import KINDS, TUNINGS
from ._spec_checks import (
    DEFAULT_CHUNK,
    DEFAULT_NOISE,
    MAX_CHUNKS,
    MAX_RUNS,
    Checked,
    Reader,
    SpecError,
    Tunings,
    fmt,
    n_seeds,
)

_LABEL_COLUMNS = ("run", "scenario", "Ts", "label")


@dataclass(frozen=True)
class Chunk:
    """Contiguous runs of one scenario and one sampling period.

    Attributes
    ----------
    index : int
        Position in :meth:`SweepSpec.chunks`.
    start, stop : int
        Global run ids [start, stop).
    scenario : str
        Name in :data:`pbrlab.scenarios.SCENARIOS`.
    Ts : float
        Sampling period [h].
    """

    index: int
    start: int
    stop: int
    scenario: str
    Ts: float


def _digits(flat: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    """Mixed-radix digits of ``flat``, the first size outermost."""
    out = []
    for n in reversed(sizes):
        flat, d = np.divmod(flat, n)
        out.append(d)
    return out[::-1]


@dataclass(frozen=True)
class _Entry:
    """One [[controller]] entry: its kind, labels and tuning grid."""

    kind: str
    label: str | None  # as given, None for the default
    base: str  # the resolved label, before the gridded tunings of each row
    tunings: Tunings

    @property
    def size(self) -> int:
        return math.prod(len(v) for _, v in self.tunings)

    def decode(self, k: np.ndarray) -> dict[str, np.ndarray]:
        """Tuning values of the entry's flat tuning indices ``k``."""
        digits = _digits(k, [len(v) for _, v in self.tunings])
        return {name: np.asarray(v)[d] for (name, v), d in zip(self.tunings, digits)}

    @property
    def label_width(self) -> int:
        """Length of the longest label of the entry."""
        if self.label is not None:
            return len(self.base)
        return len(self.base) + sum(len(f" {n}=") + max(len(fmt(x)) for x in v) for n, v in self.tunings if len(v) > 1)

    def labels(self, k: np.ndarray) -> np.ndarray:
        """Row labels of the flat tuning indices ``k``: the base, plus the gridded tunings by default."""
        gridded = [name for name, v in self.tunings if len(v) > 1]
        if self.label is not None or not gridded:
            return np.full(k.shape, self.base, dtype=object)
        uk, inv = np.unique(k, return_inverse=True)
        vals = self.decode(uk)
        names = [" ".join([self.base] + [f"{n}={fmt(float(vals[n][j]))}" for n in gridded]) for j in range(uk.size)]
        return np.asarray(names, dtype=object)[inv.reshape(k.shape)]


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep: its size, chunks, canonical form and a decoder of run ids.

    Build it with :func:`parse_spec` or :func:`load_spec`. Two specs compare equal when
    their digests (and summary fields) do.

    Attributes
    ----------
    name : str
        Name of the sweep (default: the stem of the file name).
    n_runs : int
        Number of closed-loop runs (a count).
    chunk_size : int
        Most runs per :class:`Chunk` (a count).
    digest : str
        SHA-256 hex digest of the canonical JSON of :meth:`to_dict`.
    D_min, D_max : float
        Actuator bounds on the dilution rate [h^-1] of every run.
    model_files : Mapping
        ``plant_file`` / ``model_file`` -> path, sha256, model and changed fields of each model file the spec
        named (:func:`pbrlab.modelfile.describe`); empty for a spec rebuilt from its :meth:`to_dict`.
    """

    name: str
    n_runs: int
    chunk_size: int
    digest: str
    D_min: float
    D_max: float
    _canonical: str = field(repr=False, compare=False)
    _scenarios: tuple[str, ...] = field(repr=False, compare=False)
    _Ts: tuple[float, ...] = field(repr=False, compare=False)
    _entries: tuple[_Entry, ...] = field(repr=False, compare=False)
    _grid: tuple[tuple[str, np.ndarray], ...] = field(repr=False, compare=False)
    _random: tuple[str, ...] = field(repr=False, compare=False)
    _draws: np.ndarray = field(repr=False, compare=False)  # (len(_random), samples)
    _seeds: range | np.ndarray = field(repr=False, compare=False)
    model_files: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def _layout(self) -> tuple[np.ndarray, int, int, int]:
        """Cumulative entry sizes, runs per controller combination, per sample, per (scenario, Ts) block."""
        cum = np.cumsum([0] + [e.size for e in self._entries])
        per_sample = n_seeds(self._seeds)
        inner = math.prod(len(v) for _, v in self._grid) * self._draws.shape[1] * per_sample
        return cum, inner, per_sample, int(cum[-1]) * inner

    @property
    def axes(self) -> list[str]:
        """Swept columns, outermost first: scenario and Ts if several, varying tunings, grid axes with
        more than one value, random axes."""
        out = [name for name, vals in (("scenario", self._scenarios), ("Ts", self._Ts)) if len(vals) > 1]
        for t in TUNINGS:
            vals = {v for e in self._entries for name, vs in e.tunings if name == t for v in vs}
            if len(vals) > 1:
                out.append(t)
        return out + [a for a, v in self._grid if len(v) > 1] + list(self._random)

    def to_dict(self) -> dict[str, Any]:
        """The normalized spec (explicit lists, resolved defaults), JSON-able; ``parse_spec`` rebuilds it."""
        return json.loads(self._canonical)

    def chunks(self) -> list[Chunk]:
        """Contiguous chunks covering runs 0..n_runs, each of one (scenario, Ts) and at most chunk_size runs."""
        cached = self.__dict__.get("_chunk_cache")  # a frozen spec: its chunks are built once
        if cached is None:
            cached = self._chunk_list()
            object.__setattr__(self, "_chunk_cache", cached)
        return list(cached)

    def _chunk_list(self) -> tuple[Chunk, ...]:
        *_, block = self._layout
        out: list[Chunk] = []
        for b, (sc, Ts) in enumerate(itertools.product(self._scenarios, self._Ts)):
            for lo in range(b * block, (b + 1) * block, self.chunk_size):
                out.append(Chunk(len(out), lo, min(lo + self.chunk_size, (b + 1) * block), sc, Ts))
        return tuple(out)

    def rows(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """Columns of the runs with ids in [start, stop), decoded from the ids alone.

        Parameters
        ----------
        start, stop : int
            Run ids (a count from 0), 0 <= start <= stop <= n_runs.

        Returns
        -------
        dict of str to numpy.ndarray
            1-D arrays of length stop - start: ``run`` (int64), ``scenario`` (str), ``Ts`` [h],
            ``label`` (str), ``controller`` (kind, str), ``seed`` (int64), ``noise`` (fraction of X),
            the tunings of every kind in the sweep (the default on rows of other kinds: ``lam``
            [h^-1], ``a`` [kg m^-3], ``Kp`` [h^-1], ``tau`` [h], ``tau_c`` [h]; see
            :data:`pbrlab.registry.TUNINGS`), then each grid and random axis (``plant.<field>``,
            ``model.<field>``, ``X0`` [kg m^-3]; units in :data:`pbrlab.registry.RUN_UNITS`) and, with
            ``[led]``, the LED columns ``q_led_min``, ``q_led_max``, ``q_led_rate``, ``q_led_init``
            [µmol m^-2 s^-1, the rate per h].
        """
        if not (isinstance(start, int | np.integer) and isinstance(stop, int | np.integer)
                and 0 <= start <= stop <= self.n_runs):
            raise ValueError(f"need integers 0 <= start <= stop <= {self.n_runs}, got {start!r}, {stop!r}")
        cum, inner, per_sample, block = self._layout
        run = np.arange(start, stop, dtype=np.int64)
        b, offset = np.divmod(run, block)
        i_sc, i_ts = np.divmod(b, len(self._Ts))
        combo, rest = np.divmod(offset, inner)
        i_entry = np.searchsorted(cum, combo, side="right") - 1
        k = combo - cum[i_entry]
        rest, i_seed = np.divmod(rest, per_sample)
        i_grid, i_sample = np.divmod(rest, self._draws.shape[1])
        kinds = [e.kind for e in self._entries]
        cols: dict[str, np.ndarray] = {"run": run, "scenario": np.asarray(self._scenarios)[i_sc],
                                       "Ts": np.asarray(self._Ts, dtype=float)[i_ts]}
        label = np.empty(run.shape, dtype=object)
        tunings = {t: np.full(run.shape, TUNINGS[t].default) for kind in KINDS if kind in kinds
                   for t in KINDS[kind].tunings}
        for j, e in enumerate(self._entries):
            mask = i_entry == j
            if mask.any():
                label[mask] = e.labels(k[mask])
                for t, v in e.decode(k[mask]).items():
                    tunings[t][mask] = v
        cols["label"] = label.astype(f"<U{max(e.label_width for e in self._entries)}")
        cols["controller"] = np.asarray(kinds)[i_entry]
        seeds = self._seeds
        cols["seed"] = seeds.start + i_seed if isinstance(seeds, range) else seeds[i_seed]
        cols["noise"] = np.full(run.shape, DEFAULT_NOISE)
        axes = {a: v[d] for (a, v), d in
                zip(self._grid, _digits(i_grid, [len(v) for _, v in self._grid]))}
        axes.update({a: self._draws[j][i_sample] for j, a in enumerate(self._random)})
        cols["noise"] = axes.pop("noise", cols["noise"])
        if "q_led_min" in axes and "q_led_init" not in axes:  # an LED without q_init starts at its q_min
            axes["q_led_init"] = axes["q_led_min"]
        return cols | tunings | axes


def engine_columns(rows: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The columns of :meth:`SweepSpec.rows` that a simulation engine needs (drops run, scenario, Ts, label)."""
    return {k: v for k, v in rows.items() if k not in _LABEL_COLUMNS}


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a TOML sweep spec.

    Parameters
    ----------
    path : str or Path
        The spec's file.

    Raises
    ------
    SpecError
        One line: an empty path, a folder or a device, an unreadable file, invalid TOML (values
        nested too deeply or an integer too long for Python included), or any check of
        :func:`parse_spec`.
    """
    if not str(path).strip():
        raise SpecError("the sweep spec path is empty; name a TOML file such as examples/small.toml")
    p = Path(path)
    try:
        data = read_toml(p, "sweep spec")
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    return parse_spec(data, source=str(p))


def parse_spec(data: Mapping[str, Any], source: str = "spec") -> SweepSpec:
    """Check a sweep spec (the TOML document as a mapping) and build its :class:`SweepSpec`.

    Parameters
    ----------
    data : Mapping
        Tables ``sweep``, ``grid``, ``random`` and the array ``controller`` (see the module doc).
    source : str
        Prefix of error messages; its stem is the default name of the sweep.

    Raises
    ------
    SpecError
        On the first problem found, before anything runs.
    """
    return _build(Reader(source).spec(data))


def _frozen(values: Any, dtype: Any = float) -> np.ndarray:
    out = np.array(values, dtype=dtype)
    out.setflags(write=False)
    return out


def _build(c: Checked) -> SweepSpec:
    """Assemble a checked spec: canonical form, digest and random draws."""
    seeds = c.seeds
    seed_form: Any = {"start": seeds.start, "count": n_seeds(seeds)} if isinstance(seeds, range) else list(seeds)
    canon: dict[str, Any] = {"sweep": {"name": c.name, "scenario": list(c.scenarios), "Ts": list(c.Ts),
                                       "seeds": seed_form, "chunk": c.chunk, "seed": c.seed,
                                       "D_min": c.bounds.D_min, "D_max": c.bounds.D_max},
                             "grid": {a: list(v) for a, v in c.grid.items()}}
    if c.random:
        canon["random"] = {"samples": c.samples} | {a: {d: [lo, hi]} for a, (d, lo, hi) in c.random.items()}
    if c.led:
        keys = {column: key for key, column in LED_COLUMNS.items()}
        canon["led"] = {keys[column]: list(v) for column, v in c.led.items()}
    canon["controller"] = [{"kind": kind} | ({"label": label} if label is not None else {})
                           | {t: list(v) for t, v in tunings} for kind, label, _, tunings in c.entries]
    text = json.dumps(canon, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    rng = np.random.default_rng(c.seed)
    draws = np.empty((len(c.random), c.samples))
    for j, (dist, lo, hi) in enumerate(c.random.values()):
        draws[j] = draw(rng, dist, lo, hi, c.samples)
    draws.setflags(write=False)
    entries = tuple(_Entry(*e) for e in c.entries)
    grid = c.grid | c.led  # the LED's columns are axes of the grid, innermost (no [grid] key has their names)
    n_runs = len(c.scenarios) * len(c.Ts) * sum(e.size for e in entries) \
        * math.prod(len(v) for v in grid.values()) * c.samples * n_seeds(seeds)
    return SweepSpec(name=c.name, n_runs=n_runs, chunk_size=c.chunk, digest=hashlib.sha256(text.encode()).hexdigest(),
                     D_min=c.bounds.D_min, D_max=c.bounds.D_max, _canonical=text, _scenarios=c.scenarios, _Ts=c.Ts,
                     _entries=entries, _grid=tuple((a, _frozen(v)) for a, v in grid.items()),
                     _random=tuple(c.random), _draws=draws,
                     _seeds=seeds if isinstance(seeds, range) else _frozen(seeds, np.int64), model_files=c.files)


__all__ = ["DEFAULT_CHUNK", "DEFAULT_NOISE", "MAX_CHUNKS", "MAX_RUNS", "Chunk", "SpecError", "SweepSpec",
           "engine_columns", "load_spec", "parse_spec"]
