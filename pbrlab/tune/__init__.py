"""Robust auto-tuning: controller parameters chosen by CMA-ES over many runs of the batch engine.

``pbrlab tune SPEC.toml`` (see ``examples/tune.toml``): :func:`load_tune_spec` reads the spec,
:func:`run_tune` runs it (resumable from its store), :func:`tune_main` is the command.
"""

from .pareto import pareto_front
from .run import TuneResult, run_tune, tune_main
from .search import ResumeMismatch, minimize
from .spec import TuneSpec, TuneSpecError, load_tune_spec, parse_tune_spec
from .store import TuneRefused

__all__ = ["ResumeMismatch", "TuneRefused", "TuneResult", "TuneSpec", "TuneSpecError", "load_tune_spec", "minimize",
           "pareto_front", "parse_tune_spec", "run_tune", "tune_main"]
