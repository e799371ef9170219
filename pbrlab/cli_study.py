"""The ``pbrlab study`` commands: the studies past the paper (economic, calibration, adaptive, light).

Thin like :mod:`pbrlab.cli`: parses, calls :mod:`pbrlab.report`, prints. A user's mistake prints one line
``pbrlab: error: ...`` and exits with status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from .cli_base import MAX_STUDY_SEEDS, MAX_WORKERS, Parser, UsageError, output_path
from .cli_live import model_flag


def _study_counts(args: argparse.Namespace) -> None:
    """The one rule for ``--seeds`` and ``--workers`` of ``pbrlab study economic``, ``calibration`` and ``adaptive``."""
    if not 1 <= args.seeds <= MAX_STUDY_SEEDS:
        raise UsageError(f"--seeds must be an integer from 1 to {MAX_STUDY_SEEDS}, got {args.seeds}")
    if not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f"--workers must be an integer from 1 to {MAX_WORKERS}, got {args.workers}")


def _run(args: argparse.Namespace, name: str, main: Callable[..., object], errors: tuple[type[Exception], ...],
         prefix: str, **kw: object) -> int:
    """Check the counts and --out, run the study ``name`` through ``main``, report where its page is.

    ``errors`` are the exceptions that are a user's mistake (one line with ``prefix``, exit status 2).
    """
    _study_counts(args)
    out = output_path(f"results/{name}" if args.out is None else args.out)
    try:
        main(out, seeds=args.seeds, say=lambda m: print(f"pbrlab study {name}: {m}", file=sys.stderr, flush=True),
             **kw)
    except errors as exc:
        raise UsageError(f"{prefix}{exc}") from None
    print(f"report: {out / (name + '.html')} (and {name}.md)")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from .report.economic import economic_main

    _study_counts(args)
    model_flag("--model", args.model)  # checked before any work
    return _run(args, "economic", economic_main, (ValueError,), "", tune=args.tune, workers=args.workers,
                model=args.model)


def _cmd_study_light(args: argparse.Namespace) -> int:
    from .report.light import light_main

    return _run(args, "light", light_main, (ValueError,), "", mpc=args.mpc)


def _cmd_study_calibration(args: argparse.Namespace) -> int:
    from .report.calibration import calibration_main

    # a bad folder or count; a fit or design that found no solution
    return _run(args, "calibration", calibration_main, (ValueError, RuntimeError), "study calibration: ",
                workers=args.workers)


def _cmd_study_adaptive(args: argparse.Namespace) -> int:
    from .report.adaptive import adaptive_main

    return _run(args, "adaptive", adaptive_main, (ValueError,), "study adaptive: ", workers=args.workers,
                fast=args.fast)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``study`` and its four studies to the ``pbrlab`` parser's subcommands."""
    p = sub.add_parser("study", help="studies past the paper (minutes; not part of reproduce)")
    st = p.add_subparsers(dest="study", metavar="economic|calibration|adaptive|light", required=True,
                          parser_class=Parser)
    q = st.add_parser("economic", help="the dynamic optimum, the economic MPC under noise, tuned designs (~15 min)")
    q.add_argument("--out", metavar="DIR", help="output folder (default results/economic)")
    q.add_argument("--tune", metavar="DIR|SPEC.toml", help="a finished tune's folder or a tune spec "
                   "(default examples/tune.toml)")
    q.add_argument("--seeds", type=int, default=20, help="noise seeds per MPC model (default 20)")
    q.add_argument("--workers", type=int, default=1, help="processes for the MPC runs (default 1)")
    q.add_argument("--model", metavar="MODEL.toml", help="a model file the MPC also runs with (beside the plant "
                   "and the three simplified models)")
    q.set_defaults(func=_cmd_study)
    q = st.add_parser("calibration", help="the economic MPC on a model fitted to a designed experiment (~5 min)")
    q.add_argument("--out", metavar="DIR", help="output folder (default results/calibration)")
    q.add_argument("--seeds", type=int, default=5, help="noise seeds per MPC model (default 5)")
    q.add_argument("--workers", type=int, default=1, help="processes for the MPC runs (default 1)")
    q.set_defaults(func=_cmd_study_calibration)
    q = st.add_parser("adaptive", help="every controller's share of the optimum, the adaptive MPC at each model "
                      "error (~70 CPU min at 20 seeds)")
    q.add_argument("--out", metavar="DIR", help="output folder (default results/adaptive)")
    q.add_argument("--seeds", type=int, default=20, help="noise seeds per controller (default 20)")
    q.add_argument("--workers", type=int, default=1, help="processes for the MPC runs (default 1)")
    q.add_argument("--fast", action="store_true", help="a small version for a smoke test (12 h, 4 days)")
    q.set_defaults(func=_cmd_study_adaptive)
    q = st.add_parser("light", help="the back-light rule (steady state and closed loop), the value of light, "
                      "mu tracking (~30 s)")
    q.add_argument("--out", metavar="DIR", help="output folder (default results/light)")
    q.add_argument("--seeds", type=int, default=5, help="noise seeds of the case-1 runs and of each back-light loop "
                   "(default 5)")
    q.add_argument("--mpc", action="store_true", help="also run the two-input economic MPC in closed loop (minutes)")
    q.set_defaults(func=_cmd_study_light, workers=1)
