"""The ``pbrlab`` command: parses, calls the library, prints. No science lives here.

A user's mistake prints one line, ``pbrlab: error: ...``, and exits with status 2.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .cli_base import MAX_WORKERS, Parser, UsageError, output_path
from .cli_design import add_commands as add_design_commands
from .cli_fit import add_commands as add_fit_commands
from .cli_live import CommandError, add_controller_arguments, file_record, make_controller, model_flag, number
from .cli_live import add_commands as add_live_commands
from .cli_study import add_commands as add_study_commands
from .control import Bounds, LightBounds
from .registry import NOISE_DEFAULT, NOISE_MAX, check_noise, check_seed, get_kind

MAX_POINTS = 100_000
"""Most q0 values `pbrlab setpoints` computes in one call."""

EXTRAS = {"asyncua": "live", "cryptography": "live", "casadi": "optimal", "gymnasium": "gym", "control": "lti",
          "starlette": "dashboard", "uvicorn": "dashboard", "dask": "dask", "distributed": "dask"}
"""The top-level module of each optional stack and the extra of pyproject.toml that installs it."""


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one-line advice for a module of an optional stack that is not installed; None for any other module.

    Parameters
    ----------
    exc : ModuleNotFoundError
        The failed import (its ``name`` is the module that was looked for).
    """
    top = (exc.name or "").partition(".")[0]
    if top not in EXTRAS:
        return None
    return f"this command needs {top}, which is not installed: pip install 'pbrlab[{EXTRAS[top]}]'"


def _check_mu0(value: float) -> None:
    """``--mu0`` by the rule of ``SimplifiedParams.mu0``, named by the flag the user typed (UsageError otherwise)."""
    from .models import SimplifiedParams

    try:
        SimplifiedParams(mu0=value)
    except (TypeError, ValueError) as exc:
        field, text = f"{SimplifiedParams.__name__}.mu0", str(exc)
        raise UsageError(text.replace(field, "--mu0", 1) if field in text else f"--mu0: {text}") from None


def _explain_defaults(parser: argparse.ArgumentParser) -> None:
    """Give ``--controller`` (added without a help by the shared controller arguments) a help that shows its default."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _explain_defaults(sub)
        elif "--controller" in action.option_strings and action.help is None and action.default is not None:
            action.help = f"the controller kind (default {action.default})"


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
        count = (stop - start) / step
        if count > MAX_POINTS:
            raise UsageError(f"--range {args.range!r} gives {count + 1:.3g} values; at most {MAX_POINTS}")
        q = start + step * np.arange(int(math.floor(count + 1e-9)) + 1)
    return q + 0.0  # -0 reads as 0; optimal_setpoint checks the values (0 <= q0 <= pbrlab.models.Q0_MAX)


def _cmd_setpoints(args: argparse.Namespace) -> int:
    from .io import probe_writable
    from .models import SimplifiedModel, TakacheModel
    from .setpoint import optimal_setpoint

    q0 = _q0_values(args)
    if args.plot is not None:
        plot = Path(args.plot)
        if plot.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise UsageError(f"--plot must name a .png, .svg or .pdf file, got {args.plot!r}")
        if not plot.parent.is_dir():
            raise UsageError(f"--plot: directory {str(plot.parent)!r} does not exist")
        if plot.is_dir():
            raise UsageError(f"--plot: {args.plot!r} is a directory")
        try:  # before any work: can the figure be written there at all?
            probe_writable(plot.parent)
        except OSError as exc:
            raise UsageError(f"--plot: cannot write in {str(plot.parent)!r}: {exc.strerror}") from None
    models = {"plant": TakacheModel(), "simplified": SimplifiedModel()}
    try:
        sp = optimal_setpoint(models[args.model], q0)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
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
        from .study.paper import setpoint_maps

        save(setpoint_figure(setpoint_maps()), args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


LED_FLAGS = (("--led-min", "q_min", "lowest LED light [µmol m^-2 s^-1]", "light.q0_min"),
             ("--led-max", "q_max", "highest LED light [µmol m^-2 s^-1]", "light.q0_max"),
             ("--led-rate", "rate", "LED rate limit [µmol m^-2 s^-1 h^-1]", "light.q0_rate"),
             ("--led-init", "q_init", "LED light before the first sample [µmol m^-2 s^-1]", None))
"""The LED flags of ``pbrlab simulate``: flag, LightBounds field, help, default's config key."""


def led_flags(args: argparse.Namespace):
    """The run's LED (:class:`pbrlab.control.LightBounds`) from ``--led`` and the ``--led-*`` flags; None without
    any (ValueError naming the flag for a bad value)."""
    given = {field: getattr(args, field_dest(flag)) for flag, field, _, _ in LED_FLAGS
             if getattr(args, field_dest(flag)) is not None}
    if not args.led and not given:
        return None
    try:
        return LightBounds(**given)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--led: {exc}") from None


def field_dest(flag: str) -> str:
    """The argparse destination of a flag (``--led-min`` -> ``led_min``)."""
    return flag[2:].replace("-", "_")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .io import output_dir, to_jsonable, write_run
    from .metrics import run_metrics
    from .scenarios import get_scenario
    from .simulate import simulate

    try:
        scenario = get_scenario(args.scenario)
        for flag, check, value in (("--noise", check_noise, args.noise), ("--seed", check_seed, args.seed)):
            try:
                check(value)  # the one rule of pbrlab.registry, as for sweeps
            except ValueError as exc:
                raise ValueError(f"{flag}: {exc}") from None
        bounds = Bounds(args.D_min, args.D_max)
        plant, law_model = model_flag("--plant", args.plant), model_flag("--model", args.model_file)
        controller = make_controller(args, bounds, law_model)  # checks Ts and the tunings
        out = output_path(f"{args.scenario}_{args.controller}" if args.out is None else args.out)
        tr = simulate(scenario, controller, noise=args.noise, seed=args.seed, Ts=args.Ts, bounds=bounds,
                      label=args.controller, plant=None if plant is None else plant.growth_model(),
                      sensors=None if args.sensors is None else tuple(args.sensors.split(",")), led=led_flags(args))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    files = file_record(plant=plant, model=law_model)
    if files:  # the run's settings record the files' paths and digests beside the parameters
        tr = dataclasses.replace(tr, settings=dataclasses.replace(tr.settings, extra={**tr.settings.extra, **files}))
    metrics = run_metrics(tr, scenario.phases()).to_dict()
    regulates = get_kind(args.controller).regulates
    if regulates == "mu":  # the X figures score a reference this law never sees: its own on the plant's true mu
        from .study.light import mu_figures

        metrics["mu_tracking"] = mu_figures(tr, controller.mu_ref, None if plant is None else plant.growth_model())
    if regulates != "X":
        metrics["regulates"] = regulates
    with output_dir(out) as tmp:
        write_run(tr, metrics, tmp)
    if args.json:
        print(json.dumps(to_jsonable(metrics), indent=2))
    elif regulates != "X":
        print(f"{tr.scenario}, {args.controller}: regulates {regulates}, not X: the X-tracking figures (IAE, "
              f"offset and settling on the scenario's X reference) do not apply; washout {metrics['washout']}")
        m = metrics.get("mu_tracking", {})
        for i, a in enumerate(m.get("start", [])):
            print(f"  {a:g}-{m['end'][i]:g} h, mu_ref {controller.mu_ref:g} h^-1: IAE_mu {m['IAE_mu'][i]:.4f}, "
                  f"mu offset {m['offset_mu_pct'][i]:+.3f} % (the plant's true mu), X at the end "
                  f"{m['X_end'][i]:.4f} kg m^-3")
    else:
        print(f"{tr.scenario}, {args.controller}: IAE {metrics['IAE'] * 1e3:.2f} g m^-3 h, "
              f"washout {metrics['washout']}")
        for p in metrics["phases"]:
            print(f"  phase {p['start']:g}-{p['end']:g} h, y_ref {p['y_ref']:.4f}: offset "
                  f"{p['offset_pct']:+.3f} %, settling {p['settling_time']:.1f} h")
    print(f"wrote {out}/trajectory.csv and metrics.json", file=sys.stderr)
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .io import output_dir

    out = output_path(args.out)
    from .report.reproduce import SWEEP_DIR, timing, write_reproduction
    from .study.beyond import run_beyond
    from .study.paper import run_study

    def say(msg: str) -> None:
        print(f"pbrlab reproduce: {msg}", file=sys.stderr, flush=True)

    study = run_study(say)
    with output_dir(out) as tmp:
        beyond = run_beyond(tmp / SWEEP_DIR, say)  # the sweep's store is part of the reproduction
        seconds = write_reproduction(study, tmp, say, beyond)
    say(timing(study, beyond, seconds))
    for c in study.claims:
        print(f"[{c.verdict:>13}] {c.claim}")
    print(f"report: {out / 'report.html'} (and report.md)")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    if not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f"--workers must be an integer from 1 to {MAX_WORKERS}, got {args.workers}")
    if args.dask is not None and args.workers > 1:
        raise UsageError("--dask and --workers > 1 exclude each other: the Dask cluster has its own workers")
    from .report.sweep_figures import draw_summary_figures
    from .sweep.runner import SweepRefused, run_sweep
    from .sweep.spec import SpecError, load_spec

    out = None

    def started(done: int, total: int) -> None:
        if done:
            print(f"pbrlab sweep: resuming {out}: {done} of {total} chunks done, computing {total - done}",
                  file=sys.stderr, flush=True)

    try:
        spec = load_spec(args.spec)
        out = _sweep_out(f"results/sweep-{spec.name}" if args.out is None else args.out)
        # run_sweep checks the folder, the Dask scheduler and the lock before it writes anything: those
        # refusals are the user's to mend; anything else raised while computing is a bug
        res = run_sweep(spec, out, workers=args.workers, dask_address=args.dask, resume=args.resume,
                        progress=not args.no_progress, on_start=started)
        draw_summary_figures(res.table, spec, out)  # the run wrote data and text; the figures join them
    except (SpecError, SweepRefused) as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        where = f"; the chunks finished so far stay in {out}, continue with --resume" if out is not None else ""
        print(f"pbrlab: interrupted{where}", file=sys.stderr)
        return 130
    again = "" if len(res.computed) == len(spec.chunks()) else f" ({res.runs_computed} computed now)"
    print(f"sweep {spec.name}: {res.table.num_rows} runs in {out}{again}, {res.seconds:.1f} s")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from .tune import ResumeMismatch, TuneRefused, TuneSpecError, tune_main

    if args.out is not None and not args.out.strip():
        raise UsageError("--out must name a directory, got an empty string")
    if not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f"--workers must be an integer from 1 to {MAX_WORKERS}, got {args.workers}")
    if args.dask is not None and args.workers > 1:
        raise UsageError("--dask and --workers > 1 exclude each other: the Dask cluster has its own workers")
    try:
        tune_main(args.spec, args.out, resume=args.resume, workers=args.workers, dask_address=args.dask)
    except (TuneSpecError, TuneRefused, ResumeMismatch) as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        print("pbrlab: interrupted; the finished generations stay in the store, continue with --resume",
              file=sys.stderr)
        return 130
    return 0


def _sweep_out(text: str) -> Path:
    if not text.strip():
        raise UsageError("--out must name a directory, got an empty string")
    return Path(text)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``pbrlab`` command."""
    parser = Parser(prog="pbrlab", description="Photobioreactor control: models, "
                     "controllers, closed-loop studies (Tebbani et al.).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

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

    p = sub.add_parser("simulate", help="one closed loop of a named scenario")
    p.add_argument("scenario", help="scenario name, e.g. light-step (a wrong name lists them all)")
    add_controller_arguments(p)
    p.add_argument("--noise", type=number, default=NOISE_DEFAULT,
                   help=f"noise std as a fraction of X, in [0, {NOISE_MAX:g}) (default {NOISE_DEFAULT:g})")
    p.add_argument("--seed", type=int, default=0, help="noise seed, an integer in [0, 2**63 - 1] (default 0)")
    p.add_argument("--Ts", type=number, default=0.1, help="sampling period [h] (default 0.1 = 6 min)")
    p.add_argument("--D-min", dest="D_min", type=number, default=Bounds().D_min,
                   help=f"lower bound on D [h^-1] (default {Bounds().D_min:g})")
    p.add_argument("--D-max", dest="D_max", type=number, default=Bounds().D_max,
                   help=f"upper bound on D [h^-1] (default {Bounds().D_max:g})")
    p.add_argument("--plant", metavar="MODEL.toml", help="the plant: a model file (default Table 1)")
    p.add_argument("--sensors", metavar="NAMES", help="measure these besides y, comma-separated: light_back, "
                   "oxygen_rate (columns of trajectory.csv; noise sensor.<name> of pbrlab.config)")
    p.add_argument("--led", action="store_true", help="the LED as a second actuator: the scenario's light is the "
                   "ambient, the LED adds q_led (a column of trajectory.csv); implied by any --led-* flag")
    for flag, _, text, key in LED_FLAGS:
        p.add_argument(flag, dest=field_dest(flag), type=number, default=None,
                       help=text + (f" (default config {key})" if key else " (default: the lowest)"))
    p.add_argument("--out", metavar="DIR", help="output folder (default SCENARIO_CONTROLLER)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("reproduce", help="the paper's figures, runs and claims, with a report")
    p.add_argument("--out", metavar="DIR", default="results", help="output folder (default results)")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("sweep", help="a sweep of many runs from a TOML spec, stored as Parquet chunks")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep's spec file")
    p.add_argument("--out", metavar="DIR", help="output folder (default results/sweep-NAME)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (1: this process)")
    p.add_argument("--dask", metavar="ADDRESS", help="compute on the Dask scheduler at ADDRESS (tcp://host:8786)")
    p.add_argument("--resume", action="store_true", help="finish the sweep already in --out (same spec)")
    p.add_argument("--no-progress", dest="no_progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("tune", help="robust auto-tuning of controllers by CMA-ES over many batch runs")
    p.add_argument("spec", metavar="SPEC.toml", help="the tune's spec file (see examples/tune.toml)")
    p.add_argument("--out", metavar="DIR", help="store and result folder (default results/tune-NAME)")
    p.add_argument("--resume", action="store_true", help="continue the tune already in --out (same spec)")
    p.add_argument("--workers", type=int, default=1,
                   help="local worker processes sharing each generation's candidates (1: this process)")
    p.add_argument("--dask", metavar="ADDRESS", help="evaluate the candidates on the Dask scheduler at ADDRESS "
                   "(tcp://host:8786)")
    p.set_defaults(func=_cmd_tune)

    add_study_commands(sub)
    add_live_commands(sub)
    add_fit_commands(sub)
    add_design_commands(sub)
    _explain_defaults(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pbrlab`` console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        if getattr(args, "mu0", None) is not None:  # simulate, control: the flag named, not the model's field
            _check_mu0(args.mu0)
        return args.func(args)
    except (UsageError, CommandError) as exc:
        print(f"pbrlab: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an optional stack (an extra) is not installed
        advice = missing_extra(exc)
        if advice is None:
            raise
        print(f"pbrlab: error: {advice}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the user named cannot be written
        where = f": {exc.filename}" if exc.filename else ""
        print(f"pbrlab: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pbrlab: interrupted; nothing was left half-written", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
