"""The ``pbrlab design`` command: the D-optimal experiment for chosen parameters (:mod:`pbrlab.fit.design`).

Thin like :mod:`pbrlab.cli`: parses, calls, prints. A user's mistake prints one line
``pbrlab: error: ...`` and returns exit status 2, with nothing written (the output folder is assembled
aside and renamed into place).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

DEFAULT_OUT = "results/design"
"""Output folder of ``pbrlab design`` when ``--out`` is not given."""


class _Refused(Exception):
    """A bad value of the user's: one line, exit status 2."""


def _out(text: str) -> Path:
    from .io import check_output_dir

    if not text.strip():
        raise _Refused("--out must name a directory, got an empty string")
    try:
        return check_output_dir(text)
    except ValueError as exc:
        raise _Refused(str(exc)) from None


def write_sequence(path: Path, t, D, q0) -> None:
    """A CSV of ``t, D, q0`` [h, h^-1, µmol m^-2 s^-1], one row per sample; the last row holds the last inputs.

    Parameters
    ----------
    path : Path
        The file.
    t : ndarray, shape (n + 1,)
        Sample times [h].
    D, q0 : ndarray, shape (n,)
        Dilution rate and light held over each interval.
    """
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["t", "D", "q0"])
        for k, tk in enumerate(t):
            j = min(k, len(D) - 1)
            w.writerow([repr(float(tk)), repr(float(D[j])), repr(float(q0[j]))])


def _table(d) -> str:
    lines = [f"design for {', '.join(d.names)} of the {d.model} model: {d.t[-1]:g} h, Ts {d.Ts:g} h, "
             f"{d.segments} segments of constant D, X >= {d.X_min:g} kg m^-3, noise {d.sigma:g}",
             f"{'param':>10} {'value':>11} {'95% half-width: designed':>25} {'constant-ref':>13} {'ratio':>7}"]
    for r in d.rows():
        lines.append(f"{r['param']:>10} {r['value']:11.4g} {r['designed']:25.4g} {r['reference']:13.4g} "
                     f"{r['ratio']:7.2f}")
    rel, ref = d.relative("designed"), d.relative("reference")
    lines.append(f"widest interval, relative: designed {100 * max(rel.values()):.3g} % ({max(rel, key=rel.get)}), "
                 f"constant reference {100 * max(ref.values()):.3g} % ({max(ref, key=ref.get)}): "
                 f"{d.ratio:.2f}x narrower")
    lines.append(f"baseline: {d.baseline}")
    return "\n".join(lines)


def _cmd_design(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except _Refused as exc:
        print(f"pbrlab: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    import math

    from .fit.design import design
    from .fit.estimate import check_starts
    from .fit.predict import check_names
    from .io import output_dir, write_json
    from .registry import check_seed
    from .report.calibration import design_figure
    from .report.figures import save

    names = [p.strip() for p in args.params.split(",")]
    for flag, v in (("--hours", args.hours), ("--Ts", args.Ts), ("--X-min", args.X_min)):
        if v is not None and not math.isfinite(v):
            raise _Refused(f"{flag} must be a finite number, got {v!r}")
    try:
        check_names(args.model, names)
        out = _out(DEFAULT_OUT if args.out is None else args.out)
        starts = None if args.starts is None else check_starts(args.starts, "--starts")  # the fit's rules
        seed = None if args.seed is None else check_seed(args.seed)
        kw: dict[str, Any] = {k: v for k, v in (("X_min", args.X_min), ("starts", starts)) if v is not None}
        say = (lambda m: None) if args.quiet else (lambda m: print(f"pbrlab design: {m}", file=sys.stderr, flush=True))
        d = design(args.model, names, args.hours, Ts=args.Ts, segments=args.segments, seed=seed, progress=say,
                   **kw)
    except (TypeError, ValueError) as exc:
        raise _Refused(str(exc)) from None
    except RuntimeError as exc:
        raise _Refused(f"no design: {exc}") from None
    with output_dir(out) as tmp:
        write_sequence(tmp / "design.csv", d.t, d.D, d.q0)
        write_sequence(tmp / "reference.csv", d.t, d.D_ref, d.q0)
        write_json(d.to_dict(), tmp / "summary.json")
        save(design_figure(d), tmp / "design.png")
    print(_table(d))
    print(f"wrote {out}/design.csv (t, D, q0: run it, then `pbrlab fit` the run), reference.csv, summary.json, "
          "design.png", file=sys.stderr)
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``design`` to the ``pbrlab`` parser's subcommands."""
    p = sub.add_parser("design", help="the experiment that makes chosen parameters knowable (D-optimal pump sequence)")
    p.add_argument("--params", required=True, help="comma-separated parameters, e.g. K,Phi,J_resp")
    p.add_argument("--hours", type=float, required=True, help="length of the experiment [h], a whole number of Ts")
    p.add_argument("--model", choices=["takache", "simplified"], default="takache",
                   help="the model (default takache, Table 1)")
    p.add_argument("--Ts", type=float, help="sampling period [h] (default 0.1)")
    p.add_argument("--segments", type=int, help="segments of constant D (default one per 2 h)")
    p.add_argument("--starts", type=int, help="starts of the optimizer (default 4)")
    p.add_argument("--seed", type=int, help="seed of the random starts (default 0)")
    p.add_argument("--X-min", dest="X_min", type=float, help="lowest X at a sample [kg m^-3] (default 0.05)")
    p.add_argument("--out", metavar="DIR", help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_design)
