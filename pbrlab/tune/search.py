"""The search: CMA-ES (``cma``) in the unit box, resumable from its stored generations.

Resume rebuilds the optimizer deterministically instead of unpickling it: a fresh
``cma.CMAEvolutionStrategy`` with the same x0, sigma0, options and seed is asked for each stored
generation in turn, the candidates it proposes are checked to equal the stored ones bit for bit,
and the stored scores are told back. CMA-ES draws from NumPy's global random state, which it
seeds itself; the evaluations run with that state saved and restored around them, so an
uninterrupted search and a resumed one ask for the same candidates. A mismatch (another version
of ``cma`` or of NumPy) is refused with one line instead of mixing two searches.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cma
import numpy as np


class ResumeMismatch(ValueError):
    """The stored generations are not those this optimizer would ask for; one line."""


@dataclass(frozen=True)
class Generation:
    """One generation of a search.

    Attributes
    ----------
    index : int
        Generation number from 0 (a count).
    u : list of list of float
        The candidates in the unit box (dimensionless).
    f : list of float
        Their scores (what CMA-ES minimises).
    info : list of dict
        Whatever the objective returned alongside each score (JSON-able).
    """

    index: int
    u: list[list[float]]
    f: list[float]
    info: list[dict] = field(default_factory=list)


@dataclass(frozen=True)
class SearchResult:
    """The outcome of :func:`minimize`.

    Attributes
    ----------
    generations : list of Generation
        All generations, the resumed ones included.
    best_u : list of float
        The best candidate evaluated (unit box, dimensionless).
    best_f : float
        Its score [unit of the objective].
    resumed : int
        Generations read from the store instead of computed (a count).
    stop : dict
        CMA-ES's termination conditions met (empty if the generation limit ended it).
    """

    generations: list[Generation]
    best_u: list[float]
    best_f: float
    resumed: int
    stop: dict


def cma_seed(*key: int) -> int:
    """A positive 31-bit CMA-ES seed derived by ``numpy.random.SeedSequence``.

    Parameters
    ----------
    *key : int
        Integers >= 0 (dimensionless): the spec's seed, the design's and the search's index.
    """
    return int(np.random.SeedSequence(list(key)).generate_state(1)[0] % (2**31 - 2)) + 1


def minimize(objective: Callable[[list[list[float]]], tuple[list[float], list[dict]]], x0: Sequence[float],
             sigma0: float, *, generations: int, seed: int, popsize: int | None = None,
             stored: Sequence[Generation] = (), on_generation: Callable[[Generation], None] | None = None,
             ) -> SearchResult:
    """Minimise ``objective`` over the unit box [0, 1]^n with CMA-ES, continuing the ``stored`` generations.

    Parameters
    ----------
    objective : callable
        ``objective(U) -> (scores, infos)`` for a list of candidates ``U`` in the unit box.
    x0 : sequence of float
        Start (dimensionless, in [0, 1]^n).
    sigma0 : float
        Initial step (dimensionless).
    generations : int
        Most generations (a count).
    seed : int
        CMA-ES's seed (dimensionless, > 0).
    popsize : int, optional
        Candidates per generation (a count; default CMA's 4 + 3 ln n).
    stored : sequence of Generation
        Generations 0..k-1 already evaluated (from a store); they are replayed, not recomputed.
    on_generation : callable, optional
        Called with each newly computed generation (to persist it) before the next is asked.

    Raises
    ------
    ResumeMismatch
        A stored generation is not the one this optimizer asks for.
    """
    opts = {"bounds": [0.0, 1.0], "seed": int(seed), "verbose": -9, "maxiter": int(generations),
            "tolflatfitness": 10**9}
    if popsize is not None:
        opts["popsize"] = int(popsize)
    if len(x0) == 1:  # cma 4.6 fails to cap the step of a 1-D search to its box (pycma issues 86, 302): no cap
        opts["maxstd"] = math.inf
    state = np.random.get_state()  # noqa: NPY002 (cma draws from the global state)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma warns about 1-D problems and its own defaults
            es = cma.CMAEvolutionStrategy(list(map(float, x0)), float(sigma0), opts)
            done: list[Generation] = []
            for g in stored:
                U = [list(map(float, x)) for x in es.ask()]
                if g.index != len(done) or U != g.u:
                    raise ResumeMismatch(f"stored generation {g.index} is not the one CMA-ES {cma.__version__} asks "
                                         "for now (another version of cma or numpy wrote it); use another --out")
                es.tell([np.asarray(x) for x in U], list(g.f))
                done.append(g)
            resumed = len(done)
            while len(done) < generations and not es.stop():
                U = [list(map(float, x)) for x in es.ask()]
                inner = np.random.get_state()  # noqa: NPY002
                f, info = objective(U)
                np.random.set_state(inner)  # noqa: NPY002
                g = Generation(len(done), U, [float(v) for v in f], list(info))
                if on_generation is not None:
                    on_generation(g)
                es.tell([np.asarray(x) for x in U], g.f)
                done.append(g)
            stop = {k: v for k, v in es.stop().items() if k != "maxiter"}
    finally:
        np.random.set_state(state)  # noqa: NPY002
    best = min(((f, u) for g in done for f, u in zip(g.f, g.u)), key=lambda p: p[0],
               default=(math.inf, list(map(float, x0))))
    return SearchResult(done, list(best[1]), float(best[0]), resumed, stop)


__all__ = ["Generation", "ResumeMismatch", "SearchResult", "cma_seed", "minimize"]
