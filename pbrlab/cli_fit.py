"""The fit command of ``pbrlab``: ``pbrlab fit DATA... --model M --params A,B,...``.

Thin like :mod:`pbrlab.cli`: parses, checks every value up front, reads the data (:mod:`pbrlab.fit.data`),
calls :func:`pbrlab.fit.estimate.fit`, prints the summary table on stdout (progress on stderr) and writes the
output folder through :func:`pbrlab.report.fit.write_fit`. A user's mistake prints one line,
``pbrlab: error: ...``, exits with status 2 and writes nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .registry import check_seed


class FitUsageError(ValueError):
    """A bad value of ``pbrlab fit``: one line, exit status 2."""


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def parse_params(text: str, model: str) -> tuple[str, ...]:
    """``--params A,B,...`` as the model's parameter names (FitUsageError naming an unknown one, with the model's).

    Parameters
    ----------
    text : str
        Comma-separated names of fields of PlantParams (``takache``) or SimplifiedParams (``simplified``).
    model : str
        ``"takache"`` or ``"simplified"``.
    """
    from .fit.predict import check_names

    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise FitUsageError(f"--params {text!r}: a name is empty; give names separated by commas, e.g. K,Phi")
    try:
        return check_names(model, names)
    except ValueError as exc:
        raise FitUsageError(f"--params: {exc}") from None


def parse_bounds(text: str | None, names: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """``--bounds A=LOW:HIGH,...`` as a mapping (FitUsageError for a malformed item, an unfitted or a repeated name).

    The values' rules (finite, LOW < HIGH, > 0 for a parameter fitted in log coordinates, the start inside) are
    :func:`pbrlab.fit.estimate.fit`'s, checked there before any work.

    Parameters
    ----------
    text : str or None
        The flag's value (None: the fit's default bounds).
    names : tuple of str
        The fitted parameters.

    Returns
    -------
    dict of str to (float, float)
        The bounds given, in the unit of each parameter's field.
    """
    out: dict[str, tuple[float, float]] = {}
    for item in [] if text is None else text.split(","):
        name, eq, rng = (s.strip() for s in item.partition("="))
        lo_hi = rng.split(":")
        if not eq or len(lo_hi) != 2:
            raise FitUsageError(f"--bounds: {item.strip()!r} is not NAME=LOW:HIGH (e.g. K=60:240)")
        if name not in names:
            raise FitUsageError(f"--bounds: {name!r} is not a fitted parameter; fitted: {', '.join(names)}")
        if name in out:
            raise FitUsageError(f"--bounds: {name!r} is bounded twice")
        try:
            out[name] = (float(lo_hi[0]), float(lo_hi[1]))
        except ValueError:
            raise FitUsageError(f"--bounds {item.strip()}: LOW and HIGH must be numbers") from None
    return out


def _cmd_fit(args: argparse.Namespace) -> int:
    try:
        return _fit(args)
    except FitUsageError as exc:
        print(f"pbrlab: error: {exc}", file=sys.stderr)
        return 2


def _fit(args: argparse.Namespace) -> int:
    from .fit.data import read_data
    from .io import check_output_dir

    names = parse_params(args.params, args.model)  # imports casadi first: a missing extra is the one line
    bounds = parse_bounds(args.bounds, names)
    from .fit.estimate import check_starts
    try:
        starts = None if args.starts is None else check_starts(args.starts, "--starts")  # fit's and design's rule
        seed = None if args.seed is None else check_seed(args.seed)
        if args.out is not None:
            _keep_data(args.out, args.data)
        out = None if args.out is None else check_output_dir(args.out)
        data = read_data(args.data)  # each file hashed as it is read, before the fit
    except ValueError as exc:  # FitDataError, the seed or the output folder
        raise FitUsageError(str(exc)) from None
    from .fit.estimate import fit
    from .report.fit import FILES, text_table, write_fit

    try:  # the values' rules (starts, bounds, data too short for the unknowns) are fit()'s, checked before any work
        result = fit([d.experiment for d in data], model=args.model, params=names, bounds=bounds or None,
                     starts=starts, seed=seed, profiles=not args.no_profiles, progress=_say)
    except (ValueError, RuntimeError) as exc:  # a bad value, or no start converged: one line, nothing written
        raise FitUsageError(f"fit: {exc}") from None
    if out is not None:  # before the table: a folder that cannot be written is the error, not a half output
        try:
            write_fit(out, result, data)
        except ValueError as exc:
            raise FitUsageError(str(exc)) from None
    print(text_table(result))
    if out is not None:
        _say(f"wrote {out}: {', '.join(f for f in FILES if (Path(out) / f).exists())}")
    return 0


def _keep_data(out: str | Path, data: list[str]) -> None:
    """Refuse an output folder that is or holds a data file: writing it replaces the folder whole."""
    root = Path(out).resolve()
    for d in data:
        p = Path(d).resolve()
        if p == root or root in p.parents:
            raise FitUsageError(f"--out {out}: it {'is' if p == root else 'holds'} the data file {d}, which the "
                                "output would replace; allowed: a folder that holds none of the data")


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``fit`` to the ``pbrlab`` parser's subcommands.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subcommands of the ``pbrlab`` parser.
    """
    p = sub.add_parser("fit", help="fit a model's parameters to a reactor's data (historians or CSVs)",
                       description="Maximum likelihood of the named parameters (and sigma, and each experiment's "
                       "initial state), standard errors, 95 % profile intervals, identifiability.")
    p.add_argument("data", nargs="+", metavar="DATA",
                   help="a historian (RUN.sqlite of `pbrlab control`) or a CSV with columns t, y, D, q0 (and X)")
    p.add_argument("--model", choices=("takache", "simplified"), default="takache",
                   help="takache (Table 1, default) or simplified (Table 2)")
    p.add_argument("--params", required=True, metavar="A,B,...", help="the parameters to fit, e.g. K,Phi")
    p.add_argument("--out", metavar="DIR", help="write summary.json, model.toml, the figures and fit.html here")
    p.add_argument("--starts", type=int, metavar="N", help="starting points (default: the fit's)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the starting points (default: the fit's)")
    p.add_argument("--bounds", metavar="A=LO:HI,...", help="bounds of fitted parameters, in their units "
                   "(default: the fit's); each must hold the start (the model's default value)")
    p.add_argument("--no-profiles", dest="no_profiles", action="store_true",
                   help="skip the profile likelihoods (no intervals; faster)")
    p.set_defaults(func=_cmd_fit)


__all__ = ["FitUsageError", "add_commands", "parse_bounds", "parse_params"]
