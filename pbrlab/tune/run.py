"""Run a tune: for each design, CMA-ES searches (no budget, then each Pareto budget), validation, outputs.

For each design of the spec, in order:

1. the paper's tuning (the defaults of :data:`pbrlab.registry.TUNINGS` and Table 2) is scored on the
   tuning runs: it is the reference of the objective;
2. one CMA-ES search per budget of :meth:`pbrlab.tune.spec.Design.budgets` (the main search, then the
   Pareto sweep), each generation persisted as it completes (:mod:`pbrlab.tune.store`);
3. the best feasible candidate of every search, and the paper's tuning, are run again on the
   validation runs (seeds and plant draws that no search saw); the share of the gain over the paper
   that survives is gain on validation / gain on tuning. CMA-ES never evaluates its start, so where
   the paper's tuning is a point of the design (fixed columns at the paper's values, each searched
   one inside its box) and within the search's budget, it is a candidate too: a search reports it
   (``"candidate": "paper"``) where nothing it evaluated does better, never a worse tuning;
4. the Pareto front (mean pump movement, objective) is the non-dominated set of all feasible
   candidates the design's searches evaluated (the budget sweep and everything it passed through).

Outputs go to ``OUT/result`` through :func:`pbrlab.io.output_dir` (whole or absent):
``summary.json``, ``summary.md``, ``evaluations.csv``, ``pareto.csv`` and ``validation.csv``.

The candidates of a generation (and the tunings of a validation) are spread by the one runner of
sweeps and tunes (:mod:`pbrlab.jobs.runner`) as a sweep spreads its chunks: ``workers`` local
processes, or a Dask cluster (``dask_address``); each task is :func:`evaluate_task` on a share of the
candidates. The engine's runs are independent of one another, so the stored generations and the
summary are those of the in-process run, bit for bit.
"""

from __future__ import annotations

import csv
import json
import secrets
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import checks
from ..io import output_dir, to_jsonable
from ..jobs.runner import LocalPool, connect_dask, dask_map
from .objective import RunSet, evaluate, mean_tv, objective, score
from .pareto import pareto_front
from .search import Generation, cma_seed, minimize
from .spec import Design, TuneSpec, load_tune_spec, paper_value, parse_tune_spec
from .store import LOCK, TuneRefused, TuneStore

Evaluator = Callable[[Design, list[dict[str, float]], RunSet], list[dict[str, dict[str, float]]]]
RESULT = "result"


@dataclass(frozen=True)
class TuneResult:
    """What :func:`run_tune` did.

    Attributes
    ----------
    out : Path
        The store's folder.
    result : Path
        The folder of the outputs (``out/result``).
    summary : dict
        The content of ``summary.json``.
    runs : int
        Closed-loop runs simulated by this call (a count).
    resumed : int
        Generations read from the store instead of computed (a count).
    seconds : float
        Wall-clock time of the call [s].
    """

    out: Path
    result: Path
    summary: dict
    runs: int
    resumed: int
    seconds: float


_PARSED: dict[str, TuneSpec] = {}


def evaluate_task(spec_dict: dict, arg: tuple[str, bool, list[dict[str, float]]]) -> list[dict[str, dict[str, float]]]:
    """One task of a spread evaluation: :func:`pbrlab.tune.objective.evaluate` of some candidates of a design.

    Picklable, for local worker processes and Dask workers.

    Parameters
    ----------
    spec_dict : dict
        ``TuneSpec.to_dict()`` of the tune (parsed once per process).
    arg : (str, bool, list of dict)
        The design's label, whether these are the validation runs, and the candidates' run columns.

    Returns
    -------
    list of dict
        The stats of each candidate, as :func:`~pbrlab.tune.objective.evaluate` returns them.
    """
    key = json.dumps(spec_dict, sort_keys=True)
    if key not in _PARSED:
        _PARSED.clear()
        _PARSED[key] = parse_tune_spec(spec_dict)
    spec = _PARSED[key]
    label, validation, candidates = arg
    design = next(d for d in spec.designs if d.label == label)
    return evaluate(design, candidates, RunSet(spec, validation=validation))


@contextmanager
def _spread(spec: TuneSpec, workers: int, client) -> Iterator[Evaluator]:
    """An evaluator that spreads the candidates over ``workers`` local processes or the Dask ``client``."""
    payload = spec.to_dict()
    calls = iter(range(1 << 62))
    token = f"pbrlab-tune-{spec.digest[:12]}-{secrets.token_hex(4)}"

    def split(candidates: list[dict[str, float]], parts: int) -> list[list[dict[str, float]]]:
        n = min(parts, len(candidates))
        bounds = [len(candidates) * k // n for k in range(n + 1)]
        return [candidates[bounds[k]:bounds[k + 1]] for k in range(n)]

    def gather(results: Iterator[tuple[Any, list]], n: int) -> list[dict[str, dict[str, float]]]:
        got = dict(results)
        return [stats for k in range(n) for stats in got[k]]

    if client is not None:
        def ev(d: Design, candidates: list[dict[str, float]], runs: RunSet) -> list[dict[str, dict[str, float]]]:
            tasks = [(k, (d.label, runs.validation, [c])) for k, c in enumerate(candidates)]
            return gather(dask_map(client, evaluate_task, payload, tasks, f"{token}-{next(calls)}"), len(tasks))

        yield ev
        return
    with LocalPool(evaluate_task, payload, workers, "tune", "candidate", "generations") as pool:
        def ev(d: Design, candidates: list[dict[str, float]], runs: RunSet) -> list[dict[str, dict[str, float]]]:
            tasks = [(k, (d.label, runs.validation, part)) for k, part in enumerate(split(candidates, workers))]
            return gather(pool.map(tasks), len(tasks))

        yield ev


def run_tune(spec: TuneSpec | str | Path, out: str | Path, *, resume: bool = False,
             say: Callable[[str], None] | None = None, evaluator: Evaluator | None = None,
             on_generation: Callable[[str, int, Generation], None] | None = None, workers: int = 1,
             dask_address: str | None = None) -> TuneResult:
    """Tune every design of ``spec``, storing each generation in ``out``; return the summary.

    Parameters
    ----------
    spec : TuneSpec, str or Path
        The tune, or its TOML file.
    out : str or Path
        Output folder: absent (made with its parents) or empty, or (with ``resume``) an earlier store of
        this spec.
    resume : bool
        Continue the tune in ``out``: its stored generations are replayed, not recomputed.
    say : callable, optional
        Receives one line of progress per search.
    evaluator : callable, optional
        ``evaluator(design, candidates, runs)`` -> stats per candidate (default :func:`pbrlab.tune.objective.evaluate`,
        the batch engine; a test may pass a synthetic one, which runs in this process).
    on_generation : callable, optional
        Called as ``on_generation(design_label, search, generation)`` after each new generation is stored.
    workers : int
        Local worker processes that share the candidates of each generation (a count; 1: this process).
    dask_address : str, optional
        Address of a Dask scheduler (``tcp://host:8786``) to evaluate the candidates on instead.

    Raises
    ------
    TuneSpecError, TuneRefused, ResumeMismatch
        One line each (all ValueError): a bad spec, an unusable folder or Dask scheduler, a store that
        cannot be replayed.
    """
    t0 = time.perf_counter()
    workers = checks.integer("workers", workers, low=1, high=4096)
    if dask_address is not None and workers > 1:
        raise ValueError("use either Dask or local worker processes, not both")
    spread = workers > 1 or dask_address is not None
    if evaluator is not None and spread:
        raise ValueError("a custom evaluator runs in this process only: give workers = 1 and no dask_address")
    if not isinstance(spec, TuneSpec):
        spec = load_tune_spec(spec)
    out = Path(out)
    counts = {"runs": 0, "resumed": 0}
    if not (out / LOCK).exists():  # a folder no tune has claimed is judged before Dask and any write
        TuneStore.check(out, spec, resume=resume)
    client = connect_dask(dask_address, TuneRefused) if dask_address is not None else None
    try:
        with TuneStore.open(out, spec, resume=resume) as store, \
                (_spread(spec, workers, client) if spread else _here(evaluator or evaluate)) as ev:
            designs = [_tune_design(spec, store, d, i, ev, counts, say, on_generation)
                       for i, d in enumerate(spec.designs)]
            summary = {"name": spec.name, "digest": spec.digest, "objective": spec.objective,
                       "scenarios": list(spec.scenarios), "runs_per_candidate": spec.runs_per_candidate(),
                       "validation_runs_per_candidate": spec.runs_per_candidate(True),
                       "tuning_seeds": [spec.seeds.start, spec.seeds.stop - 1],
                       "validation_seeds": [spec.validation_seeds.start, spec.validation_seeds.stop - 1],
                       "designs": designs}
            summary = to_jsonable(summary)
            with output_dir(out / RESULT) as tmp:
                _write_outputs(tmp, summary)
    finally:
        if client is not None:
            client.close()
    return TuneResult(out, out / RESULT, summary, counts["runs"], counts["resumed"], time.perf_counter() - t0)


@contextmanager
def _here(evaluator: Evaluator) -> Iterator[Evaluator]:
    yield evaluator


def _tune_design(spec: TuneSpec, store: TuneStore, d: Design, di: int, evaluator: Evaluator, counts: dict,
                 say: Callable[[str], None] | None, on_generation) -> dict:
    tuning, held_out = RunSet(spec), RunSet(spec, validation=True)
    per = spec.runs_per_candidate()
    base = evaluator(d, [{}], tuning)[0]
    counts["runs"] += per
    paper = _paper_candidate(spec, d, base)
    searches = []
    for si, budget in enumerate(d.budgets()):
        def f(U: list[list[float]], budget: float | None = budget) -> tuple[list[float], list[dict]]:
            cands = [d.columns(u) for u in U]
            stats = evaluator(d, cands, tuning)
            counts["runs"] += per * len(U)
            scored = [score(s, base, spec.objective, budget) for s in stats]
            infos = [{"params": c, "J": J, "TV": mean_tv(s), "feasible": ok, "stats": s}
                     for c, s, (_, J, ok) in zip(cands, stats, scored)]
            return [sc for sc, _, _ in scored], to_jsonable(infos)

        def persist(g: Generation, si: int = si) -> None:
            store.write(d.label, si, g)
            if on_generation is not None:
                on_generation(d.label, si, g)

        res = minimize(f, d.x0(), spec.sigma0, generations=spec.generations, popsize=spec.popsize,
                       seed=cma_seed(spec.seed, di, si), stored=store.read(d.label, si), on_generation=persist)
        counts["resumed"] += res.resumed
        evals = [(g.index, k, info) for g in res.generations for k, info in enumerate(g.info)]
        feasible = [e for e in evals if e[2]["feasible"]]
        best: tuple[int | None, int | str, dict] | None = min(feasible, key=lambda e: e[2]["J"], default=None)
        if paper is not None and score(base, base, spec.objective, budget)[2] and (
                best is None or not best[2]["J"] < paper["J"]):
            best = (None, "paper", paper)  # CMA-ES never evaluates x0: the paper, when no candidate beats it
        stop = {k: str(v) for k, v in res.stop.items()}
        searches.append({"budget": budget, "generations": len(res.generations), "evaluations": len(evals),
                         "stop": stop, "feasible_evaluations": len(feasible),
                         "best": None if best is None else {"generation": best[0], "candidate": best[1]} | best[2],
                         "all": evals})
        if say is not None:
            what = "no feasible candidate" if best is None else (
                f"best {spec.objective} {best[2]['J']:.4g} at TV {best[2]['TV']:.3g} h^-1, "
                + ", ".join(f"{k}={v:.4g}" for k, v in best[2]["params"].items())
                + (f" (the paper's tuning (J {best[2]['J']:.4g}): no candidate beat it)" if best[1] == "paper" else ""))
            why = ", ".join(f"{k}={v}" for k, v in stop.items()) or "generation limit"
            say(f"tune {spec.name}: {d.label} search {si} (budget {budget if budget is not None else 'none'}): "
                f"{len(res.generations)} generations ({res.resumed} resumed, stop: {why}), {what}")
    return _validate(spec, d, base, searches, tuning, held_out, evaluator, counts)


def _paper_candidate(spec: TuneSpec, d: Design, base: dict) -> dict | None:
    """The paper's tuning as an evaluated candidate of design ``d`` (its stats ``base``), None outside its space.

    It is a point of the design when every fixed column holds the paper's value and every searched
    one's box holds it; a search then reports it where no candidate it evaluated does better.
    """
    params = {k: paper_value(k) for k in d.fixed} | d.paper()
    if any(d.fixed[k] != params[k] for k in d.fixed) or any(p.coordinate(params[p.name]) is None for p in d.params):
        return None
    return to_jsonable({"params": params, "J": objective(base, base, spec.objective), "TV": mean_tv(base),
                   "feasible": True, "stats": base})


def _validate(spec: TuneSpec, d: Design, base: dict, searches: list[dict], tuning: RunSet, held_out: RunSet,
              evaluator: Evaluator, counts: dict) -> dict:
    tuned = [s["best"]["params"] for s in searches if s["best"] is not None]
    stats = evaluator(d, [{}] + tuned, held_out)
    counts["runs"] += spec.runs_per_candidate(True) * len(stats)
    vbase = stats[0]
    ref = objective(base, base, spec.objective)  # 1 (IAE) or 0 (lost productivity): the paper by construction
    validation = [{"tuning": "paper", "J": objective(vbase, vbase, spec.objective), "TV": mean_tv(vbase),
                   "washouts": sum(v["washouts"] for v in vbase.values()), "stats": vbase}]
    for s, vs in zip((s for s in searches if s["best"] is not None), stats[1:]):
        J_t, J_v = s["best"]["J"], objective(vs, vbase, spec.objective)
        gain_t, gain_v = ref - J_t, ref - J_v
        validation.append({"tuning": f"budget {s['budget']}" if s["budget"] is not None else "no budget",
                           "budget": s["budget"], "params": s["best"]["params"], "J_tuning": J_t, "J": J_v,
                           "TV_tuning": s["best"]["TV"], "TV": mean_tv(vs),
                           "washouts": sum(v["washouts"] for v in vs.values()), "gain_tuning": gain_t,
                           "gain_validation": gain_v, "survived": gain_v / gain_t if gain_t > 0 else None,
                           "stats": vs})
    points = [(e[2], si, e[0], e[1]) for si, s in enumerate(searches) for e in s["all"] if e[2]["feasible"]]
    front = [points[i] for i in pareto_front([(p[0]["TV"], p[0]["J"]) for p in points])]
    pareto = [{"TV": p[0]["TV"], "J": p[0]["J"], "IAE": sum(v["IAE"] for v in p[0]["stats"].values())
               / len(p[0]["stats"]), "params": p[0]["params"], "search": p[1], "generation": p[2], "candidate": p[3]}
              for p in front]
    return {"label": d.label, "kind": d.kind, "paper": d.paper(), "fixed": d.fixed,
            "search_box": {p.name: [p.lo, p.hi] for p in d.params}, "baseline": base,
            "searches": searches, "validation": validation, "pareto": pareto,
            "validation_runs": spec.runs_per_candidate(True), "tuning_runs": spec.runs_per_candidate()}


def _write_outputs(folder: Path, summary: dict) -> None:
    slim = summary | {"designs": [d | {"searches": [{k: v for k, v in s.items() if k != "all"} for s in d["searches"]]}
                                  for d in summary["designs"]]}
    (folder / "summary.json").write_text(json.dumps(slim, indent=2, allow_nan=False) + "\n")
    names = sorted({k for d in summary["designs"] for s in d["searches"] for _, _, e in s["all"] for k in e["params"]})
    with open(folder / "evaluations.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["design", "search", "budget", "generation", "candidate", *names, "J", "TV", "feasible"])
        for d in summary["designs"]:
            for si, s in enumerate(d["searches"]):
                for g, k, e in s["all"]:
                    w.writerow([d["label"], si, s["budget"], g, k, *[e["params"].get(n, "") for n in names], e["J"],
                                e["TV"], e["feasible"]])
    with open(folder / "pareto.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["design", "TV", "J", "IAE", *names])
        for d in summary["designs"]:
            for p in d["pareto"]:
                w.writerow([d["label"], p["TV"], p["J"], p["IAE"], *[p["params"].get(n, "") for n in names]])
    with open(folder / "validation.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["design", "tuning", "J_tuning", "J_validation", "TV_tuning", "TV_validation", "washouts",
                    "gain_tuning", "gain_validation", "survived", *names])
        for d in summary["designs"]:
            for v in d["validation"]:
                w.writerow([d["label"], v["tuning"], v.get("J_tuning", ""), v["J"], v.get("TV_tuning", ""), v["TV"],
                            v["washouts"], v.get("gain_tuning", ""), v.get("gain_validation", ""),
                            v.get("survived", ""), *[v.get("params", {}).get(n, "") for n in names]])
    (folder / "summary.md").write_text(summary_markdown(slim))


def summary_markdown(summary: dict) -> str:
    """A short Markdown report of a tune's ``summary.json`` content.

    Parameters
    ----------
    summary : dict
        What :func:`run_tune` wrote to ``summary.json``.
    """
    obj = summary["objective"]
    unit = "(1 = the paper's tuning)" if obj == "IAE" else "[kg m^-3 h^-1] (0 = the paper's tuning)"
    lines = [f"# Tune {summary['name']}", "",
             f"Objective {obj} {unit} over {', '.join(summary['scenarios'])}; "
             f"{summary['runs_per_candidate']} runs per candidate (tuning seeds {summary['tuning_seeds'][0]}.."
             f"{summary['tuning_seeds'][1]}), validation on {summary['validation_runs_per_candidate']} runs (seeds "
             f"{summary['validation_seeds'][0]}..{summary['validation_seeds'][1]}, fresh plant draws).", ""]
    for d in summary["designs"]:
        lines += [f"## {d['label']} ({d['kind']})", "",
                  "| tuning | parameters | J tuning | J validation | TV validation [h^-1] | washouts | gain kept |",
                  "|---|---|---|---|---|---|---|"]
        for v in d["validation"]:
            params = ", ".join(f"{k}={x:.4g}" for k, x in v.get("params", d["paper"]).items())
            kept = "" if v.get("survived") is None else f"{100 * v['survived']:.0f} %"
            jt = "" if "J_tuning" not in v else f"{v['J_tuning']:.4g}"
            lines.append(f"| {v['tuning']} | {params} | {jt} | {v['J']:.4g} | {v['TV']:.3g} | {v['washouts']} | "
                         f"{kept} |")
        front = d["pareto"]
        shown = [front[i] for i in sorted({round(k * (len(front) - 1) / 14) for k in range(15)})] if front else []
        some = ", some shown" if len(shown) < len(front) else ""
        lines += ["", f"Pareto front, {len(front)} points (mean TV [h^-1], J){some} (all in pareto.csv): "
                  + ", ".join(f"({p['TV']:.3g}, {p['J']:.4g})" for p in shown), ""]
    return "\n".join(lines)


def tune_main(spec_path: str | Path, out: str | Path | None = None, *, resume: bool = False,
              say: Callable[[str], None] = print, workers: int = 1, dask_address: str | None = None) -> Path:
    """The ``pbrlab tune`` command: run the tune of ``spec_path`` into ``out``; return the result folder.

    Parameters
    ----------
    spec_path : str or Path
        The TOML spec.
    out : str or Path, optional
        The store's folder (default ``results/tune-NAME``).
    resume : bool
        Continue the tune already in ``out``.
    say : callable
        Receives the progress and summary lines.
    workers : int
        Local worker processes that share each generation's candidates (a count; 1: this process).
    dask_address : str, optional
        A Dask scheduler to evaluate the candidates on instead.

    Raises
    ------
    ValueError
        One line (TuneSpecError, TuneRefused, ResumeMismatch): the CLI prints it and exits with status 2.
    """
    spec = load_tune_spec(spec_path)
    if out is not None and not str(out).strip():
        raise ValueError("--out must name a directory, got an empty string")
    folder = Path(f"results/tune-{spec.name}" if out is None else out)
    res = run_tune(spec, folder, resume=resume, say=say, workers=workers, dask_address=dask_address)
    for d in res.summary["designs"]:
        for v in d["validation"][1:]:
            kept = "n/a (no gain on tuning)" if v["survived"] is None else f"{100 * v['survived']:.0f} %"
            say(f"{d['label']} {v['tuning']}: {spec.objective} {v['J_tuning']:.4g} on tuning, {v['J']:.4g} on "
                f"validation (paper {d['validation'][0]['J']:.4g}), TV {v['TV']:.3g} h^-1, {v['washouts']} "
                f"washouts; gain kept {kept}")
    say(f"tune {spec.name}: {res.runs} runs in {res.seconds:.1f} s ({res.runs / max(res.seconds, 1e-9):.0f} runs/s, "
        f"{res.resumed} generations resumed); results in {res.result}")
    return res.result


__all__ = ["RESULT", "TuneResult", "evaluate_task", "run_tune", "summary_markdown", "tune_main"]
