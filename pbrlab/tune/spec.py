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
    plant = "model-k130.toml"                 # optional: the nominal plant, a model file (or a table of fields)
    [draws]                                   # optional: plant parameters drawn per run
    samples = 4                               # draws for tuning
    validation_samples = 6                    # fresh draws for validation (another random stream)
    "plant.K" = { uniform = [100.0, 140.0] }  # [µmol m^-2 s^-1]
    [led]                                     # optional: every run has an LED actuator (pbrlab.control.LightBounds)
    q_min = 100.0                             # [µmol m^-2 s^-1]; a list crosses the runs with each value
    q_max = 600.0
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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..control import Bounds
from ..control.model_free import MAX_WINDOW
from ..io import read_toml
from ..jobs.fields import LED_COLUMNS, SpecReader, draw, n_seeds, show
from ..models import PlantParams, SimplifiedParams
from ..registry import KINDS, TUNINGS, get_kind
from ..scenarios import SCENARIOS, get_scenario

OBJECTIVES = ("IAE", "lost_productivity")
"""``IAE``: mean over scenarios of mean IAE / the paper tuning's on the same runs (dimensionless, 1 = the paper).
``lost_productivity``: mean over scenarios of the paper tuning's mean net productivity minus the candidate's
[kg m^-3 h^-1] (0 = the paper; negative is better than the paper)."""
MAX_RUNS = 10**8
"""Most closed-loop runs of one tune (searches and validation together)."""
MAX_SAMPLES = 10**6
"""Most plant draws of the tuning or of the validation runs."""
_TOP_KEYS = ("tune", "draws", "led", "design")
_TUNE_KEYS = ("name", "scenario", "Ts", "noise", "objective", "seeds", "validation_seeds", "generations", "popsize",
              "sigma0", "seed", "D_min", "D_max", "plant", "model")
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

    def columns(self, u: Sequence[float] | np.ndarray) -> dict[str, float]:
        """Run columns of a point of the unit box.

        Parameters
        ----------
        u : sequence of float or numpy.ndarray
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
    nominal : dict
        ``"plant"`` / ``"model"`` -> every field of the nominal plant / controller model [the field's unit], of
        ``[tune] plant`` / ``model`` (:meth:`pbrlab.jobs.fields.SpecReader.nominal`); absent: Table 1 / 2.
    led : dict
        The LED's run columns (:data:`pbrlab.jobs.fields.LED_COLUMNS`) -> distinct values, of ``[led]``
        (:meth:`pbrlab.jobs.fields.SpecReader.led`); every candidate runs on each combination. Empty: no LED.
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
    nominal: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    led: dict[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The normalized spec, JSON-able; :func:`parse_tune_spec` rebuilds an equal spec from it."""
        tune = {"name": self.name, "scenario": list(self.scenarios), "Ts": self.Ts, "noise": self.noise,
                "objective": self.objective, "seeds": _range_dict(self.seeds),
                "validation_seeds": _range_dict(self.validation_seeds), "generations": self.generations,
                "sigma0": self.sigma0, "seed": self.seed, "D_min": self.bounds.D_min, "D_max": self.bounds.D_max}
        if self.popsize is not None:
            tune["popsize"] = self.popsize
        tune |= {k: dict(v) for k, v in self.nominal.items()}
        out: dict[str, Any] = {"tune": tune}
        if self.draws:
            out["draws"] = {"samples": self.samples, "validation_samples": self.validation_samples} | {
                k: {d: [lo, hi]} for k, (d, lo, hi) in self.draws.items()}
        if self.led:
            keys = {column: key for key, column in LED_COLUMNS.items()}
            out["led"] = {keys[column]: list(v) for column, v in self.led.items()}
        out["design"] = [{"kind": d.kind, "label": d.label, **d.fixed,
                          "search": {p.name: [p.lo, p.hi] for p in d.params}}
                         | ({"tv_budget": d.tv_budget} if d.tv_budget is not None else {})
                         | ({"pareto": list(d.pareto)} if d.pareto else {}) for d in self.designs]
        return out

    def plant_draws(self, validation: bool = False) -> dict[str, np.ndarray]:
        """The plant parameter draws: column -> array of ``samples`` (or ``validation_samples``) values.

        Tuning and validation draw from two streams of ``numpy.random.default_rng([seed, 0 or 1])``,
        one block of uniform numbers per parameter in file order. The fields of the nominal plant and
        controller model (:attr:`nominal`) that are not drawn are columns of their one value.

        Parameters
        ----------
        validation : bool
            The validation draws instead of the tuning draws.
        """
        n = self.validation_samples if validation else self.samples
        rng = np.random.default_rng([self.seed, int(validation)])
        fixed = {f"{key}.{k}": np.full(n, x) for key, values in self.nominal.items() for k, x in values.items()}
        return fixed | {k: draw(rng, dist, lo, hi, n) for k, (dist, lo, hi) in self.draws.items()}

    def led_columns(self) -> dict[str, np.ndarray]:
        """The LED's run columns, one entry per combination of the ``[led]`` values (the last key innermost);
        ``q_led_init`` is each combination's ``q_led_min`` where ``[led]`` gives no q_init. Empty without an LED."""
        if not self.led:
            return {}
        combos = np.array(list(itertools.product(*self.led.values())), dtype=float).reshape(-1, len(self.led))
        cols = {column: combos[:, j].copy() for j, column in enumerate(self.led)}
        if "q_led_init" not in cols:
            cols["q_led_init"] = cols["q_led_min"].copy()
        return cols

    def runs_per_candidate(self, validation: bool = False) -> int:
        """Closed-loop runs that evaluate one candidate (a count): scenarios x seeds x draws x LED combinations.

        Parameters
        ----------
        validation : bool
            Count the validation runs instead of the tuning runs.
        """
        seeds = self.validation_seeds if validation else self.seeds
        return len(self.scenarios) * n_seeds(seeds) * (self.validation_samples if validation else self.samples) \
            * math.prod(len(v) for v in self.led.values())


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


def uses_model(kind: str) -> bool:
    """Whether controllers of ``kind`` hold a growth model (whose ``model.<field>`` columns a tune may search).

    Read from the kind's own controller (:meth:`pbrlab.registry.ControllerKind.make`), not from a list.

    Parameters
    ----------
    kind : str
        A name of :data:`pbrlab.registry.KINDS`.
    """
    return hasattr(get_kind(kind).make(), "model")


class _Reader(SpecReader):
    """The checks of :func:`parse_tune_spec`, composed of the spec fields of :mod:`pbrlab.jobs.fields`; every
    failure is one TuneSpecError line."""

    error = TuneSpecError
    what = "tune"

    def spec(self, data: Any) -> TuneSpec:
        self.table("top level", data, _TOP_KEYS)
        t = self.table("[tune]", data.get("tune", {}), _TUNE_KEYS)
        name = self.name("[tune] name", t.get("name", Path(self.source).stem))
        if "scenario" not in t:
            self.fail("[tune]", f"scenario is required: a name or a list of names among {', '.join(SCENARIOS)}")
        scen = self.scenarios("[tune] scenario", t["scenario"])
        (Ts,) = self.sampling_periods("[tune] Ts", t.get("Ts"), scen, many=False)
        noise = self.noise("[tune] noise", t.get("noise"))
        objective = self.choice("[tune] objective", t.get("objective", "IAE"), OBJECTIVES)
        seeds = cast(range, self.seeds("[tune] seeds", t.get("seeds", 4), lists=False))  # bounded by MAX_RUNS, below
        val = cast(range, self.seeds("[tune] validation_seeds", t.get("validation_seeds", {"start": 10**6,
                                                                               "count": n_seeds(seeds)}), lists=False))
        if val.start < seeds.stop and seeds.start < val.stop:
            self.fail("[tune] validation_seeds", f"seeds {val.start}..{val.stop - 1} overlap the tuning seeds "
                                                 f"{seeds.start}..{seeds.stop - 1}; validation needs seeds it was "
                                                 "not tuned on")
        generations = self.integer("[tune] generations", t.get("generations", 20), 1, 10**4)
        popsize = None if "popsize" not in t else self.integer("[tune] popsize", t["popsize"], 2, 10**4)
        sigma0 = self.number("[tune] sigma0", t.get("sigma0", 0.3))
        if not 0 < sigma0 <= 0.5:
            self.fail("[tune] sigma0", f"must lie in (0, 0.5] (a step in the unit box), got {sigma0!r}")
        seed = self.seed("[tune] seed", t.get("seed", 0))
        bounds = self.bounds("[tune]", t)
        nominal = self.nominal("[tune]", t)
        draws, samples, vsamples = self.draws(data.get("draws"))
        led = self.led("[led]", data["led"]) if "led" in data else {}
        horizon = min(((s, float(get_scenario(s).duration)) for s in scen), key=lambda p: p[1])
        designs = self.designs(data.get("design"), Ts, horizon, objective)
        spec = TuneSpec(name, scen, Ts, noise, objective, seeds, val, generations, popsize, sigma0, seed,
                        bounds, draws, samples, vsamples, designs, nominal=nominal, led=led)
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
        flat = dict(self.flat("[draws]", v))
        if "samples" not in flat:
            self.fail("[draws]", "samples is required, an integer >= 1")
        samples = self.integer("[draws] samples", flat.pop("samples"), 1, MAX_SAMPLES)
        vsamples = self.integer("[draws] validation_samples", flat.pop("validation_samples", samples), 1, MAX_SAMPLES)
        fields = [f.name for f in dataclasses.fields(PlantParams)]
        out: dict[str, tuple[str, float, float]] = {}
        for k, w in flat.items():
            where = self.key("[draws]", k)
            if not k.startswith("plant.") or k[6:] not in fields:
                self.fail(where, f"unknown key; allowed: samples, validation_samples, "
                                 f"plant.<field> ({', '.join(fields)})")
            out[k] = self.distribution(where, w, k)
            for x in out[k][1:]:
                self.physical(where, k, x)
        if not out:
            self.fail("[draws]", "needs at least one plant.<field> besides samples")
        self.combinations("[draws]", {k: (lo, hi) for k, (_, lo, hi) in out.items()})
        return out, samples, vsamples

    def designs(self, v: Any, Ts: float, horizon: tuple[str, float], objective: str) -> tuple[Design, ...]:
        if not isinstance(v, list) or not v:
            self.fail("[[design]]", f"at least one [[design]] entry is required (an array of tables), got {show(v)}")
        out: list[Design] = []
        for i, entry in enumerate(v, 1):
            where = f"[[design]] #{i}"
            self.table(where, entry, None)
            kind = self.kind(f"{where} kind", entry.get("kind"))
            if KINDS[kind].regulates != "X" and objective == "IAE":  # IAE scores the tracking of the X reference
                self.fail(f"{where} kind", f"{kind!r} regulates {KINDS[kind].regulates}, not X, and the objective "
                          "'IAE' scores the tracking of the X reference: use objective = 'lost_productivity'")
            names = KINDS[kind].tunings
            searchable = names + (tuple(f"model.{f.name}" for f in dataclasses.fields(SimplifiedParams))
                                  if uses_model(kind) else ())
            for k in entry:
                if k not in _DESIGN_KEYS + names:
                    self.fail(where, f"unknown key {show(k)} for kind {kind!r}; allowed keys: "
                                     f"{', '.join(_DESIGN_KEYS + names)}")
            label = self.name(f"{where} label", entry.get("label", kind))  # it names the folder of its searches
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
                if k.startswith("model.") and "model" in self.bases:
                    self.fail(w, "[tune] model fixes the controller's model; search its fields without it")
                if not isinstance(box, list) or len(box) != 2:
                    self.fail(w, f"must be [lo, hi], got {show(box)}")
                lo, hi = (self.number(w, x) for x in box)
                if not (lo < hi and lo * hi > 0):
                    self.fail(w, f"needs lo < hi of one sign, neither 0 (a log-scale search), got {show(box)}")
                for x in (lo, hi):
                    self.value(w, kind, k, x, Ts, horizon)
                step = Ts if k == "tau" else 0.0
                if step and math.floor(hi / Ts + 1e-9) < math.ceil(lo / Ts - 1e-9):
                    self.fail(w, f"holds no whole multiple of Ts = {Ts:g} h")
                params.append(Param(k, lo, hi, step))
            fixed = {}
            for k in names:
                if k in entry:
                    fixed[k] = self.number(f"{where} {k}", entry[k])
                    self.value(f"{where} {k}", kind, k, fixed[k], Ts, horizon)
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

    def value(self, where: str, kind: str, name: str, x: float, Ts: float, horizon: tuple[str, float]) -> None:
        """Fail unless ``x`` is an allowed value of the column ``name`` of a design of ``kind``: a tuning by its
        rule and the kind's constructor (:meth:`~pbrlab.jobs.fields.SpecReader.tuning`; tau, which a search
        rounds to whole samples, rounded first and within the ``horizon``), a model column by its dataclass."""
        if name not in TUNINGS:
            self.physical(where, name, x)
            return
        try:
            TUNINGS[name].check(x)
        except ValueError as exc:
            self.fail(where, str(exc))
        if name == "tau":  # the iP's window: a search rounds it to a whole number of samples
            steps, (scen, T) = round(x / Ts), horizon
            top = min(MAX_WINDOW, math.floor(T / Ts + 1e-9))
            if not 2 <= steps <= top:
                why = f" (the {T:g} h horizon of {scen})" if top < MAX_WINDOW else ""
                self.fail(where, f"tau = {x!r} h rounds to {steps} samples of Ts = {Ts:g} h; allowed 2 to {top}{why}")
            x = steps * Ts
        self.tuning(where, kind, name, x, (Ts,))


__all__ = ["MAX_RUNS", "MAX_SAMPLES", "OBJECTIVES", "Design", "Param", "TuneSpec", "TuneSpecError", "load_tune_spec",
           "parse_tune_spec", "paper_value", "uses_model"]
