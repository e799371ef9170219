"""The ``pbrlab`` command: parses, calls the library, prints. No science lives here.

A user's mistake prints one line, ``pbrlab: error: ...``, and exits with status 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np


class UsageError(Exception):
    """A bad command-line value: reported on one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not the usage block
        raise UsageError(message)


def _floats(text: str, what: str, sep: str = ",") -> list[float]:
    out = []
    for item in text.split(sep):
        try:
            v = float(item)
        except ValueError:
            raise UsageError(f"{what}: {item.strip()!r} is not a number") from None
        out.append(v)
    return out


def _q0_values(args: argparse.Namespace) -> np.ndarray:
    if args.q0 is not None:
        q = np.array(_floats(args.q0, "--q0"))
    else:
        parts = _floats(args.range, "--range", sep=":")
        if len(parts) != 3:
            raise UsageError(f"--range must be START:STOP:STEP, got {args.range!r}")
        start, stop, step = parts
        if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)):
            raise UsageError(f"--range values must be finite, got {args.range!r}")
        if step <= 0 or stop < start:
            raise UsageError(f"--range needs STEP > 0 and STOP >= START, got {args.range!r}")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        q = start + step * np.arange(n)
    bad = [v for v in q if not (math.isfinite(v) and v >= 0)]
    if bad:
        raise UsageError(f"q0 must be finite and >= 0 µmol m^-2 s^-1, got {bad[0]!r}")
    return q


def _cmd_setpoints(args: argparse.Namespace) -> int:
    from .models import SimplifiedModel, TakacheModel
    from .setpoint import optimal_setpoint

    q0 = _q0_values(args)
    if args.plot is not None:
        plot = Path(args.plot)
        if plot.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise UsageError(f"--plot must name a .png, .svg or .pdf file, got {args.plot!r}")
        if not plot.parent.is_dir():
            raise UsageError(f"--plot: directory {str(plot.parent)!r} does not exist")
    models = {"plant": TakacheModel(), "simplified": SimplifiedModel()}
    sp = optimal_setpoint(models[args.model], q0)
    rows = [{"q0": float(q), "X": float(x), "D": float(d), "P": float(p)}
            for q, x, d, p in zip(sp.q0, sp.X, sp.D, sp.P)]
    if args.json:
        print(json.dumps({"model": args.model,
                          "units": {"q0": "umol m^-2 s^-1", "X": "kg m^-3", "D": "h^-1",
                                    "P": "kg m^-3 h^-1"}, "rows": rows}, indent=2))
    elif args.csv:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=["q0", "X", "D", "P"], lineterminator="\n")
        w.writeheader()
        w.writerows({k: repr(v) for k, v in r.items()} for r in rows)
        print(buf.getvalue(), end="")
    else:
        print(f"optimal setpoints, {args.model} model")
        print(f"{'q0 [umol/m2/s]':>15} {'X* [kg/m3]':>11} {'D* [1/h]':>9} {'P* [kg/m3/h]':>13}")
        for r in rows:
            print(f"{r['q0']:15.1f} {r['X']:11.4f} {r['D']:9.4f} {r['P']:13.6f}")
    if args.plot is not None:
        from .report.figures import save, setpoint_figure

        grid = np.linspace(100.0, 1000.0, 91)
        maps = {name: optimal_setpoint(m, grid) for name, m in models.items()}
        save(setpoint_figure(maps), args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``pbrlab`` command."""
    parser = _Parser(prog="pbrlab", description="Photobioreactor control: models, "
                     "controllers, closed-loop studies (Tebbani et al.).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("setpoints", help="productivity-optimal setpoints X*(q0), D*(q0) (Fig. 1)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--q0", help="comma-separated incident light values [umol m^-2 s^-1]")
    g.add_argument("--range", default="100:1000:100",
                   help="START:STOP:STEP of q0 [umol m^-2 s^-1] (default 100:1000:100)")
    p.add_argument("--model", choices=["plant", "simplified"], default="plant")
    f = p.add_mutually_exclusive_group()
    f.add_argument("--json", action="store_true", help="print JSON")
    f.add_argument("--csv", action="store_true", help="print CSV")
    p.add_argument("--plot", metavar="FILE.png", help="draw Fig. 1 (both models) to FILE")
    p.set_defaults(func=_cmd_setpoints)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pbrlab`` console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UsageError as exc:
        print(f"pbrlab: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
