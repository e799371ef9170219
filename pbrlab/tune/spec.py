"""Tuning specifications: which controllers to tune, over which runs, to minimise what.

A spec is a TOML file (``pbrlab tune SPEC.toml``; see ``examples/tune.toml``)::

    [tune]
    name = "paper-designs"
    scenario = ["light-step", "daylight"]
    Ts = 0.1                                  # [h]
    noise = 0.01                              # fraction of X
    objective = "IAE"                         # or "lost_productivity"
    seeds = 6                                 # tuning noise seeds 0..5 (or {start, count})
    validation_seeds = {start = 1000, count = 12}   # disjoint from the tuning seeds
    generations = 12                          # CMA-ES generations per search (a count)
    popsize = 8                               # candidates per generation (a count; default CMA's 4 + 3 ln n)
    sigma0 = 0.3                              # initial step, in the unit box of the search
    seed = 2024                               # seeds CMA-ES and the plant draws
    [draws]                                   # optional: plant parameters drawn per run
    samples = 4                               # draws for tuning
    validation_samples = 6                    # fresh draws for validation (another random stream)
    "plant.K" = { uniform = [100.0, 140.0] }  # [µmol m^-2 s^-1]
    [[design]]
    kind = "model-free"                       # tunings not searched keep their given or paper value
    tv_budget = 20.0                          # optional [h^-1]: mean total variation of D per run
    pareto = [6.0, 10.0]                      # optional [h^-1]: budgets of the Pareto sweep
    [design.search]                           # name = [lo, hi]; searched on a log scale
    a = [-0.6, -0.05]
    Kp = [1.0, 20.0]
    tau = [0.5, 3.0]                          # rounded to a whole number of Ts, within the horizon

:func:`load_tune_spec` checks everything before anything runs; a mistake is one
:class:`TuneSpecError` line naming the key, the bad value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..control import Bounds, ModelFreeController
from ..control.model_free import MAX_WINDOW
from ..io import SpecReader, read_toml, show
from ..models import PlantParams, SimplifiedParams
from ..registry import KINDS, NOISE_DEFAULT, SEED_MAX, TUNINGS, check_noise
from ..sampling import sampling_grid
from ..scenarios import SCENARIOS, get_scenario

OBJECTIVES = ("IAE", "lost_productivity")
"""``IAE``: mean over scenarios of mean IAE / the paper tuning's on the same runs (dimensionless, 1 = the paper).
``lost_productivity``: mean over scenarios of the paper tuning's mean net productivity minus the candidate's
[kg m^-3 h^-1] (0 = the paper; negative is better than the paper)."""
MAX_RUNS = 10**8
"""Most closed-loop runs of one tune (searches and validation together)."""
_TUNE_KEYS = ("name", "scenario", "Ts", "noise", "objective", "seeds", "validation_seeds", "generations", "popsize",
              "sigma0", "seed", "D_min", "D_max")
_DESIGN_KEYS = ("kind", "label", "search", "tv_budget", "pareto")


class TuneSpecError(ValueError):
    """An invalid tune spec: one line naming the key, the bad value and what is allowed."""


@dataclass(frozen=True)
class Param:
    """One searched parameter: a run column, its box, searched on a log scale of its magnitude.

    Attributes
    ----------
    name : str
        Run column (a tuning of :data:`pbrlab.registry.TUNINGS` or ``model.<field>``).
    lo, hi : float
        Box [unit of the column], same sign, lo < hi.
    step : float
        Grid the value is rounded to [unit of the column] (Ts for ``tau``; 0: none).
    """

    name: str
    lo: float
    hi: float
    step: float = 0.0

    def value(self, u: float) -> float:
        """The column's value [its unit] at a unit-box coordinate.

        Parameters
        ----------
        u : float
            The coordinate (dimensionless, in [0, 1]; clipped).
        """
        m0, m1 = sorted((abs(self.lo), abs(self.hi)))
        v = math.copysign(math.exp(math.log(m0) + min(max(u, 0.0), 1.0) * (math.log(m1) - math.log(m0))), self.lo)
        if self.step:
            v = min(max(round(v / self.step), round(self.lo / self.step)), round(self.hi / self.step)) * self.step
        return v

    def coordinate(self, v: float) -> float | None:
        """The unit-box coordinate of a value; None outside the box.

        Parameters
        ----------
        v : float
            The value [unit of the column].
        """
        if not (self.lo <= v <= self.hi):
            return None
        m0, m1 = sorted((abs(self.lo), abs(self.hi)))
        return (math.log(abs(v)) - math.log(m0)) / (math.log(m1) - math.log(m0))


@dataclass(frozen=True)
class Design:
    """One controller design to tune.

    Attributes
    ----------
    kind : str
        A name of :data:`pbrlab.registry.KINDS`.
    label : str
        Name of the design in the outputs (default: the kind).
    fixed : dict
        Run columns held fixed (tunings not searched, at the spec's or the paper's value).
    params : tuple of Param
        The searched parameters.
    tv_budget : float or None
        Budget on the mean total variation of D per run [h^-1] of the main search.
    pareto : tuple of float
        Budgets [h^-1] of the Pareto sweep, one search each.
    """

    kind: str
    label: str
    fixed: dict[str, float]
    params: tuple[Param, ...]
    tv_budget: float | None
    pareto: tuple[float, ...]

    def columns(self, u: np.ndarray) -> dict[str, float]:
        """Run columns of a point of the unit box.

        Parameters
        ----------
        u : numpy.ndarray
            The point, one entry per parameter (dimensionless, in [0, 1]).
        """
        return dict(self.fixed) | {p.name: p.value(float(x)) for p, x in zip(self.params, u)}

    def paper(self) -> dict[str, float]:
        """The paper's tuning of this design's searched columns (:data:`TUNINGS` and Table 2 defaults)."""
        return {p.name: paper_value(p.name) for p in self.params}

    def x0(self) -> list[float]:
        """Start of the search: the paper's tuning in the unit box (dimensionless), the box centre where outside."""
        out = []
        for p in self.params:
            u = p.coordinate(paper_value(p.name))
            out.append(0.5 if u is None else u)
        return out

    def budgets(self) -> tuple[float | None, ...]:
        """The budget of each search [h^-1] (None: unconstrained): the main search, then the Pareto sweep."""
        return (self.tv_budget,) + self.pareto


def paper_value(column: str) -> float:
    """The paper's value of a tuning or controller-model column [its unit].

    Parameters
    ----------
    column : str
        A name of :data:`pbrlab.registry.TUNINGS` or ``model.<SimplifiedParams field>``.
    """
    if column in TUNINGS:
        return TUNINGS[column].default
    return float(getattr(SimplifiedParams(), column.split(".", 1)[1]))


@dataclass(frozen=True)
class TuneSpec:
    """A checked tune spec; build it with :func:`parse_tune_spec` or :func:`load_tune_spec`.

    Attributes
    ----------
    name : str
        Name of the tune.
    scenarios : tuple of str
        Scenario names.
    Ts : float
        Sampling period [h].
    noise : float
        Measurement noise, a fraction of X.
    objective : str
        One of :data:`OBJECTIVES`.
    seeds, validation_seeds : range
        Noise seeds of tuning and of validation (disjoint).
    generations : int
        CMA-ES generations per search (a count).
    popsize : int or None
        Candidates per generation (a count; None: CMA's default).
    sigma0 : float
        Initial step in the unit box (dimensionless).
    seed : int
        Seed of CMA-ES and of the plant draws (dimensionless).
    bounds : Bounds
        D_min, D_max [h^-1].
    draws : dict
        ``plant.<field>`` -> (distribution, lo, hi).
    samples, validation_samples : int
        Plant draws for tuning and for validation (a count).
    designs : tuple of Design
        The controllers to tune, in file order.
    digest : str
        SHA-256 of the canonical JSON (:meth:`to_dict`).
    """

    name: str
    scenarios: tuple[str, ...]
    Ts: float
    noise: float
    objective: str
    seeds: range
    validation_seeds: range
    generations: int
    popsize: int | None
    sigma0: float
    seed: int
    bounds: Bounds
    draws: dict[str, tuple[str, float, float]]
    samples: int
    validation_samples: int
    designs: tuple[Design, ...]
    digest: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The normalized spec, JSON-able; :func:`parse_tune_spec` rebuilds an equal spec from it."""
        tune = {"name": self.name, "scenario": list(self.scenarios), "Ts": self.Ts, "noise": self.noise,
                "objective": self.objective, "seeds": _range_dict(self.seeds),
                "validation_seeds": _range_dict(self.validation_seeds), "generations": self.generations,
                "sigma0": self.sigma0, "seed": self.seed, "D_min": self.bounds.D_min, "D_max": self.bounds.D_max}
        if self.popsize is not None:
            tune["popsize"] = self.popsize
        out: dict[str, Any] = {"tune": tune}
        if self.draws:
            out["draws"] = {"samples": self.samples, "validation_samples": self.validation_samples} | {
                k: {d: [lo, hi]} for k, (d, lo, hi) in self.draws.items()}
        out["design"] = [{"kind": d.kind, "label": d.label, **d.fixed,
                          "search": {p.name: [p.lo, p.hi] for p in d.params}}
                         | ({"tv_budget": d.tv_budget} if d.tv_budget is not None else {})
                         | ({"pareto": list(d.pareto)} if d.pareto else {}) for d in self.designs]
        return out

    def plant_draws(self, validation: bool = False) -> dict[str, np.ndarray]:
        """The plant parameter draws: column -> array of ``samples`` (or ``validation_samples``) values.

        Tuning and validation draw from two streams of ``numpy.random.default_rng([seed, 0 or 1])``,
        one block of uniform numbers per parameter in file order.

        Parameters
        ----------
        validation : bool
            The validation draws instead of the tuning draws.
        """
        n = self.validation_samples if validation else self.samples
        rng = np.random.default_rng([self.seed, int(validation)])
        out = {}
        for k, (dist, lo, hi) in self.draws.items():
            u = rng.random(n)
            x = lo + (hi - lo) * u if dist == "uniform" else np.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u)
            out[k] = np.clip(x, lo, hi)
        return out

    def runs_per_candidate(self, validation: bool = False) -> int:
        """Closed-loop runs that evaluate one candidate (a count): scenarios x seeds x draws.

        Parameters
        ----------
        validation : bool
            Count the validation runs instead of the tuning runs.
        """
        seeds = self.validation_seeds if validation else self.seeds
        return len(self.scenarios) * len(seeds) * (self.validation_samples if validation else self.samples)


def _range_dict(r: range) -> dict[str, int]:
    return {"start": r.start, "count": len(r)}


def load_tune_spec(path: str | Path) -> TuneSpec:
    """Read and check a TOML tune spec.

    Parameters
    ----------
    path : str or Path
        The spec's file.

    Raises
    ------
    TuneSpecError
        One line: an unreadable file, invalid TOML, or any check of :func:`parse_tune_spec`.
    """
    p = Path(path)
    if not str(path).strip() or not p.is_file():
        raise TuneSpecError(f"{p}: is not a readable TOML file; name a tune spec such as examples/tune.toml")
    try:
        data = read_toml(p, "tune spec")
    except ValueError as exc:
        raise TuneSpecError(str(exc)) from None
    return parse_tune_spec(data, source=str(p))


def parse_tune_spec(data: Mapping[str, Any], source: str = "spec") -> TuneSpec:
    """Check a tune spec (the TOML document as a mapping) and build its :class:`TuneSpec`.

    Parameters
    ----------
    data : Mapping
        Tables ``tune``, ``draws`` and the array ``design`` (see the module doc).
    source : str
        Prefix of error messages; its stem is the default name.

    Raises
    ------
    TuneSpecError
        On the first problem found, before anything runs.
    """
    spec = _Reader(source).spec(data)
    text = json.dumps(spec.to_dict(), separators=(",", ":"), sort_keys=True, allow_nan=False)
    return dataclasses.replace(spec, digest=hashlib.sha256(text.encode()).hexdigest())


class _Reader(SpecReader):
    """The checks of :func:`parse_tune_spec`; every failure is one TuneSpecError line."""

    error = TuneSpecError

    def number(self, where: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v) if abs(v) < 1e300
                                                                                           else math.inf):
            self.fail(where, f"must be a finite number, got {show(v)}")
        return float(v)

    def integer(self, where: str, v: Any, low: int, high: int = SEED_MAX) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
            self.fail(where, f"must be an integer in [{low}, {high}], got {show(v)}")
        return int(v)

    def seeds(self, where: str, v: Any) -> range:
        if isinstance(v, Mapping):
            self.table(where, v, ("start", "count"))
            if "count" not in v:
                self.fail(where, "needs count, as in {start = 1000, count = 12}")
            start = self.integer(f"{where} start", v.get("start", 0), 0)
            count = self.integer(f"{where} count", v["count"], 1, 10**6)
        else:
            start, count = 0, self.integer(where, v, 1, 10**6)
        if start + count - 1 > SEED_MAX:
            self.fail(where, f"the last seed {start + count - 1} exceeds 2**63 - 1")
        return range(start, start + count)

    def spec(self, data: Any) -> TuneSpec:
        self.table("top level", data, ("tune", "draws", "design"))
        t = self.table("[tune]", data.get("tune", {}), _TUNE_KEYS)
        name = t.get("name", Path(self.source).stem)
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}", name) or ".." in name:
            self.fail("[tune] name", f"must be 1 to 100 letters, digits, '.', '_' or '-', got {show(name)}")
        if "scenario" not in t:
            self.fail("[tune]", f"scenario is required: a name or a list of names among {', '.join(SCENARIOS)}")
        scen = t["scenario"] if isinstance(t["scenario"], list) else [t["scenario"]]
        if not scen or any(not isinstance(s, str) or s not in SCENARIOS for s in scen) or len(set(scen)) < len(scen):
            self.fail("[tune] scenario", f"must be distinct names among {', '.join(SCENARIOS)}, "
                                         f"got {show(t['scenario'])}")
        Ts = self.number("[tune] Ts", t.get("Ts", 0.1))
        if Ts <= 0:
            self.fail("[tune] Ts", f"must be > 0 h, got {Ts!r}")
        for s in scen:
            try:
                sampling_grid(get_scenario(s), Ts)
            except ValueError as exc:
                self.fail("[tune] Ts", f"Ts = {Ts!r} h does not fit scenario {s!r}: {exc}")
        try:
            noise = check_noise(self.number("[tune] noise", t.get("noise", NOISE_DEFAULT)))
        except ValueError as exc:
            self.fail("[tune] noise", str(exc))
        objective = t.get("objective", "IAE")
        if objective not in OBJECTIVES:
            self.fail("[tune] objective", f"must be one of {', '.join(map(repr, OBJECTIVES))}, got {show(objective)}")
        seeds = self.seeds("[tune] seeds", t.get("seeds", 4))
        val = self.seeds("[tune] validation_seeds", t.get("validation_seeds", {"start": 10**6, "count": len(seeds)}))
        if val.start < seeds.stop and seeds.start < val.stop:
            self.fail("[tune] validation_seeds", f"seeds {val.start}..{val.stop - 1} overlap the tuning seeds "
                                                 f"{seeds.start}..{seeds.stop - 1}; validation needs seeds it was "
                                                 "not tuned on")
        generations = self.integer("[tune] generations", t.get("generations", 20), 1, 10**4)
        popsize = None if "popsize" not in t else self.integer("[tune] popsize", t["popsize"], 2, 10**4)
        sigma0 = self.number("[tune] sigma0", t.get("sigma0", 0.3))
        if not 0 < sigma0 <= 0.5:
            self.fail("[tune] sigma0", f"must lie in (0, 0.5] (a step in the unit box), got {sigma0!r}")
        seed = self.integer("[tune] seed", t.get("seed", 0), 0, 2**32 - 1)
        try:
            bounds = Bounds(self.number("[tune] D_min", t.get("D_min", 0.0)),
                            self.number("[tune] D_max", t.get("D_max", 0.5)))
        except ValueError as exc:
            self.fail("[tune] D_min/D_max", str(exc))
        draws, samples, vsamples = self.draws(data.get("draws"))
        horizon = min(((s, float(get_scenario(s).duration)) for s in scen), key=lambda p: p[1])
        designs = self.designs(data.get("design"), Ts, horizon)
        spec = TuneSpec(name, tuple(scen), Ts, noise, objective, seeds, val, generations, popsize, sigma0, seed,
                        bounds, draws, samples, vsamples, designs)
        pop = popsize or max(4 + int(3 * math.log(max(len(d.params) for d in designs))), 2)
        total = sum(len(d.budgets()) * (generations * pop * spec.runs_per_candidate()
                                        + spec.runs_per_candidate(True)) for d in designs)
        if total > MAX_RUNS:
            self.fail("tune", f"about {total} runs (designs x searches x generations x popsize x runs per candidate); "
                              f"at most {MAX_RUNS}")
        return spec

    def draws(self, v: Any) -> tuple[dict[str, tuple[str, float, float]], int, int]:
        if v is None:
            return {}, 1, 1
        flat: dict[str, Any] = {}
        for k, w in self.table("[draws]", v, None).items():
            if k == "plant" and isinstance(w, Mapping):
                flat.update({f"plant.{n}": x for n, x in w.items()})
            else:
                flat[k] = w
        if "samples" not in flat:
            self.fail("[draws]", "samples is required, an integer >= 1")
        samples = self.integer("[draws] samples", flat.pop("samples"), 1, 10**6)
        vsamples = self.integer("[draws] validation_samples", flat.pop("validation_samples", samples), 1, 10**6)
        fields = [f.name for f in dataclasses.fields(PlantParams)]
        out: dict[str, tuple[str, float, float]] = {}
        for k, w in flat.items():
            where = f'[draws] "{k}"'
            if not k.startswith("plant.") or k[6:] not in fields:
                self.fail(where, f"unknown key; allowed: samples, validation_samples, "
                                 f"plant.<field> ({', '.join(fields)})")
            if not isinstance(w, Mapping) or len(w) != 1 or next(iter(w)) not in ("uniform", "loguniform"):
                self.fail(where, f"must be {{uniform = [lo, hi]}} or {{loguniform = [lo, hi]}}, got {show(w)}")
            ((dist, arg),) = w.items()
            if not isinstance(arg, list) or len(arg) != 2:
                self.fail(where, f"{dist} needs [lo, hi], got {show(arg)}")
            lo, hi = (self.number(where, x) for x in arg)
            if not lo < hi or (dist == "loguniform" and lo <= 0):
                self.fail(where, f"{dist} needs {'0 < ' if dist == 'loguniform' else ''}lo < hi, got {show(arg)}")
            out[k] = (dist, lo, hi)
        if not out:
            self.fail("[draws]", "needs at least one plant.<field> besides samples")
        names = [k[6:] for k in out]
        for corner in itertools.product(*[(lo, hi) for _, lo, hi in out.values()]):
            try:
                PlantParams(**dict(zip(names, corner)))
            except ValueError as exc:
                combo = ", ".join(f"plant.{n} = {x!r}" for n, x in zip(names, corner))
                self.fail("[draws]", f"the corner {combo} is not allowed: {exc}")
        return out, samples, vsamples

    def designs(self, v: Any, Ts: float, horizon: tuple[str, float]) -> tuple[Design, ...]:
        if not isinstance(v, list) or not v:
            self.fail("[[design]]", f"at least one [[design]] entry is required (an array of tables), got {show(v)}")
        out: list[Design] = []
        for i, entry in enumerate(v, 1):
            where = f"[[design]] #{i}"
            self.table(where, entry, None)
            kind = entry.get("kind")
            if kind not in KINDS:
                self.fail(f"{where} kind", f"must be one of {', '.join(map(repr, KINDS))}, got {show(kind)}")
            names = KINDS[kind].tunings
            searchable = names + (tuple(f"model.{f.name}" for f in dataclasses.fields(SimplifiedParams))
                                  if kind == "model-based" else ())
            for k in entry:
                if k not in _DESIGN_KEYS + names:
                    self.fail(where, f"unknown key {show(k)} for kind {kind!r}; allowed keys: "
                                     f"{', '.join(_DESIGN_KEYS + names)}")
            label = entry.get("label", kind)
            if not isinstance(label, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,59}", label):
                self.fail(f"{where} label", f"must be 1 to 60 letters, digits, '.', '_' or '-', got {show(label)}")
            if label in [d.label for d in out]:
                self.fail(f"{where} label", f"{label!r} is the label of another design; give each a distinct label")
            search = entry.get("search")
            self.table(f"{where} search", search, None)
            if not search:
                self.fail(f"{where} search", f"needs at least one parameter = [lo, hi] among {', '.join(searchable)}")
            params = []
            for k, box in search.items():
                w = f"{where} search {k}"
                if k not in searchable:
                    self.fail(w, f"cannot be searched for kind {kind!r}; allowed: {', '.join(searchable)}")
                if k in entry:
                    self.fail(w, f"{k} is also fixed in the entry; either fix it or search it")
                if not isinstance(box, list) or len(box) != 2:
                    self.fail(w, f"must be [lo, hi], got {show(box)}")
                lo, hi = (self.number(w, x) for x in box)
                if not (lo < hi and lo * hi > 0):
                    self.fail(w, f"needs lo < hi of one sign, neither 0 (a log-scale search), got {show(box)}")
                for x in (lo, hi):
                    self.value(w, k, x, Ts, horizon)
                step = Ts if k == "tau" else 0.0
                if step and math.floor(hi / Ts + 1e-9) < math.ceil(lo / Ts - 1e-9):
                    self.fail(w, f"holds no whole multiple of Ts = {Ts:g} h")
                params.append(Param(k, lo, hi, step))
            fixed = {}
            for k in names:
                if k in entry:
                    fixed[k] = self.number(f"{where} {k}", entry[k])
                    self.value(f"{where} {k}", k, fixed[k], Ts, horizon)
            budget = None
            if "tv_budget" in entry:
                budget = self.number(f"{where} tv_budget", entry["tv_budget"])
                if budget <= 0:
                    self.fail(f"{where} tv_budget", f"must be > 0 h^-1, got {budget!r}")
            pareto = entry.get("pareto", [])
            if not isinstance(pareto, list) or len(pareto) > 100:
                self.fail(f"{where} pareto", f"must be a list of at most 100 distinct budgets [h^-1], "
                                             f"got {show(pareto)}")
            shown, pareto = show(pareto), [self.number(f"{where} pareto", x) for x in pareto]
            if len(set(pareto)) < len(pareto):  # compared as numbers: 10 and 10.0 are one budget
                self.fail(f"{where} pareto", f"must be a list of at most 100 distinct budgets [h^-1], got {shown}")
            if any(x <= 0 for x in pareto):
                self.fail(f"{where} pareto", f"budgets must be > 0 h^-1, got {show(pareto)}")
            out.append(Design(kind, label, fixed, tuple(params), budget, tuple(pareto)))
        return tuple(out)

    def value(self, where: str, name: str, x: float, Ts: float, horizon: tuple[str, float]) -> None:
        """Fail unless ``x`` is an allowed value of the column ``name`` (tau: a window within the ``horizon``)."""
        try:
            if name in TUNINGS:
                TUNINGS[name].check(x)
                if name == "tau":
                    steps, (scen, T) = round(x / Ts), horizon
                    top = min(MAX_WINDOW, math.floor(T / Ts + 1e-9))
                    if not 2 <= steps <= top:
                        why = f" (the {T:g} h horizon of {scen})" if top < MAX_WINDOW else ""
                        raise ValueError(f"tau = {x!r} h rounds to {steps} samples of Ts = {Ts:g} h; "
                                         f"allowed 2 to {top}{why}")
                    ModelFreeController(tau=steps * Ts, Ts=Ts)
            else:
                dataclasses.replace(SimplifiedParams(), **{name.split(".", 1)[1]: x})
        except ValueError as exc:
            self.fail(where, str(exc))


__all__ = ["MAX_RUNS", "OBJECTIVES", "Design", "Param", "TuneSpec", "TuneSpecError", "load_tune_spec",
           "parse_tune_spec", "paper_value"]
