"""The live commands of ``pbrlab``: ``serve-plant``, ``control``, ``log export``, ``live certs``, ``dashboard``.

Thin like :mod:`pbrlab.cli`: parses, calls :mod:`pbrlab.live` (or :mod:`pbrlab.dashboard`), prints.
A user's mistake raises :class:`CommandError`, which ``pbrlab`` prints on one line with exit status 2.
"""

from __future__ import annotations

import argparse
import getpass
import inspect
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from . import config
from .control import Bounds, Controller
from .models import SimplifiedModel, SimplifiedParams
from .registry import KINDS, TUNINGS, get_kind, unit

if TYPE_CHECKING:
    from .modelfile import ModelFile

PASSWORD_ENV = "PBRLAB_OPCUA_PASSWORD"
"""Environment variable that holds an OPC UA user's password (never a command-line argument)."""


def _password(user: str | None, what: str) -> str | None:
    """The password of ``user`` from PASSWORD_ENV, else asked on the terminal; None without a user."""
    if user is None:
        return None
    pw = os.environ.get(PASSWORD_ENV)
    if pw is None:
        if not sys.stdin.isatty():
            raise CommandError(f"{what}: set {PASSWORD_ENV} to the password of user {user!r} (no terminal to ask on)")
        pw = getpass.getpass(f"password of {user!r}: ")
    if not pw:
        raise CommandError(f"{what}: the password of user {user!r} is empty")
    return pw


def _cmd_certs(args: argparse.Namespace) -> int:
    from .io import check_output_dir, output_dir
    from .live.security import check_host, make_lab

    for host in args.host:  # before a folder is made or a password asked for
        try:
            check_host("--host", host)
        except ValueError as exc:
            raise CommandError(str(exc)) from None

    if not str(args.out).strip():
        raise CommandError("--out must name a directory, got an empty string")
    if Path(args.out).exists() and not args.force:
        raise CommandError(f"--out {args.out}: the folder exists; its keys are what a deployed lab trusts. "
                           "Choose another folder, or --force to make new keys in its place")
    try:
        out = check_output_dir(args.out)
        users = {u: _password(u, "live certs") for u in args.user}
        with output_dir(out) as tmp:
            make_lab(tmp, users=users, hosts=tuple(args.host))
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    print(f"wrote {out}: server-cert.der, client-cert.der, server/ and client/ (keys, mode 0600), trusted/"
          + (", users.toml" if users else ""), file=sys.stderr)
    return 0


def _log_to_stderr() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # asyncua logs tracebacks of what we report on one line (a busy port, every lost link): keep them out
    logging.getLogger("asyncua").setLevel(logging.CRITICAL)


def _led(on: bool):
    """The virtual reactor's LED for ``--led`` (the bounds of pbrlab.config ``light.*``), or None."""
    if not on:
        return None
    from .control import LightBounds

    return LightBounds()


def _cmd_serve_plant(args: argparse.Namespace) -> int:
    import asyncio  # here, as in _cmd_control: asyncio (and ssl) cost the help of every command 0.03-0.05 s

    from .live.security import lab_server_security
    from .live.server import ServerConfig, exposure_warning, serve

    try:
        security = lab_server_security(args.security) if args.security is not None else None
        cfg = ServerConfig(endpoint=args.endpoint, scenario=args.scenario, speed=args.speed, lockstep=args.lockstep,
                           deadline=args.deadline, start_wait=args.start_wait, linger=args.linger, seed=args.seed,
                           noise=args.noise, Ts=args.Ts, faults=args.faults,
                           watchdog=None if args.watchdog == 0 else args.watchdog, safe_D=args.safe_D,
                           security=security, forecast=args.forecast, led=_led(args.led))
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    plant = model_flag("--plant", args.plant)
    _log_to_stderr()
    warning = exposure_warning(cfg)
    if warning:
        print(f"pbrlab serve-plant: warning: {warning}", file=sys.stderr)
    try:
        horizon = asyncio.run(serve(cfg, announce=lambda line: print(line, flush=True),
                                    plant=None if plant is None else plant.growth_model()))
    except OSError as exc:  # the port is taken, the host is not ours
        raise CommandError(f"cannot serve at {args.endpoint}: {exc.strerror or exc}") from None
    except KeyboardInterrupt:
        print("pbrlab serve-plant: stopped", file=sys.stderr)
        return 130
    print(f"pbrlab serve-plant: the plant reached its horizon t = {horizon:g} h; stopped", file=sys.stderr)
    return 0


class CommandError(Exception):
    """A bad value or an unusable resource named by the user: one line, exit status 2."""


def _cmd_log_export(args: argparse.Namespace) -> int:
    from .live.export import export

    if not str(args.out).strip():
        raise CommandError("--out must name a directory, got an empty string")
    try:
        out = export(args.db, args.out)
    except ValueError as exc:  # SchemaError included: another file, another schema, a bad --out
        raise CommandError(str(exc)) from None
    print(f"wrote {out}/trajectory.csv, ticks.csv, alarms.csv, audit.csv and settings.json", file=sys.stderr)
    return 0


def _without_credentials(url: str) -> str:
    from urllib.parse import urlsplit, urlunsplit

    u = urlsplit(url)
    if u.username is None and u.password is None:
        return url
    return urlunsplit(u._replace(netloc=u.netloc.rpartition("@")[2]))


def _cmd_control(args: argparse.Namespace) -> int:
    import asyncio

    from .live.config import RuntimeConfig, load_runtime_config
    from .live.historian import Historian, RunLog
    from .live.nodes import DEFAULT_NODES, load_nodes
    from .live.opcua import OpcUaTransport
    from .live.requests import forward
    from .live.runtime import OperatorAction, run
    from .live.security import lab_client_security
    from .live.transport import TransportError

    if (args.ticks is not None) + (args.hours is not None) > 1:
        raise CommandError("give --ticks or --hours, not both")
    if args.user is not None and args.security is None:
        raise CommandError("--user needs --security DIR (a password never travels unencrypted)")
    db = Path(args.db)
    if args.resume and (not db.is_file() or db.stat().st_size == 0):
        what = "does not exist" if not db.exists() else "is empty" if db.is_file() else "is not a file"
        raise CommandError(f"--resume: nothing to resume, {args.db} {what}; start a new run without --resume")
    try:
        cfg = load_runtime_config(args.runtime) if args.runtime is not None else RuntimeConfig()
        if args.Ts is None:
            args.Ts = cfg.Ts
        elif args.runtime is not None and abs(args.Ts - cfg.Ts) > 1e-12 * cfg.Ts:
            raise CommandError(f"--Ts {args.Ts:g} h differs from Ts = {cfg.Ts:g} h in {args.runtime}")
        else:
            from dataclasses import replace
            cfg = replace(cfg, Ts=args.Ts)
        law_model = model_flag("--model", args.model_file)
        controller = make_controller(args, cfg.safety.bounds, law_model)
        nodes = load_nodes(args.config) if args.config is not None else DEFAULT_NODES
        security = (lab_client_security(args.security, user=args.user, password=_password(args.user, "control"))
                    if args.security is not None else None)
        transport = OpcUaTransport(args.endpoint, nodes, security=security, insecure=args.insecure)
        meta = {"endpoint": _without_credentials(args.endpoint),
                "controller": args.controller, "Ts": repr(cfg.Ts),
                "D_min": repr(cfg.safety.bounds.D_min), "D_max": repr(cfg.safety.bounds.D_max),
                "tunings": {n: repr(getattr(controller, n, None)) for n in get_kind(args.controller).tunings},
                "nodes": str(args.config or "default (virtual reactor)"),
                "runtime": str(args.runtime or "defaults"), "security": "on" if security else "off",
                "reference": reference_mode(cfg.reference),
                **file_record(model=law_model)}
        if cfg.safety.led is not None:  # the LED's bounds (only then: an LED-less run's settings are as before)
            meta["led"] = {f: getattr(cfg.safety.led, f) for f in ("q_min", "q_max", "rate", "q_init")}
        if args.resume:  # opened once the reactor answered (run() calls open_historian): checked now, not written
            RunLog(args.db).close()
            historian = None
        else:  # a new file, made now (an existing one refused before any connect), removed if no tick ran
            historian = Historian(args.db, meta=meta)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    _log_to_stderr()
    opened = [] if historian is None else [historian]

    async def main() -> object:
        queue: asyncio.Queue = asyncio.Queue()
        tasks: list[asyncio.Task] = []

        def bridge() -> None:  # the dashboard's requests; closing a refused one writes the file: only once open
            tasks.append(asyncio.create_task(forward(args.db, queue, OperatorAction)))

        def open_historian() -> Historian:  # called by run() once the reactor answered
            opened.append(Historian(args.db, resume=True, meta=meta))  # a changed setting is audited here
            bridge()
            return opened[-1]

        if historian is not None:
            bridge()
        try:
            return await run(transport, controller, open_historian if historian is None else historian, cfg,
                             ticks=args.ticks, until=args.hours, resume=args.resume, operator=queue)
        finally:
            for task in tasks:
                task.cancel()

    try:
        summary = asyncio.run(main())
        if summary.ticks == 0 and not args.resume and args.ticks != 0:
            raise ValueError(f"no tick ran (stopped: {summary.stopped}, {summary.missed} missed)")
    except (TransportError, ValueError) as exc:
        if historian is not None and historian.last() is None:  # a new run refused before its first tick
            historian.remove()  # leave nothing behind
        raise CommandError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"pbrlab control: stopped; every tick so far is in {args.db}, go on with --resume", file=sys.stderr)
        return 130
    finally:
        for h in opened:
            h.close()
    print(f"pbrlab control: {summary}", file=sys.stderr)
    return 0


def reference_mode(reference: object) -> str:
    """The reference of a runtime config in words (the historian's ``reference`` metadata, shown by the dashboard).

    Parameters
    ----------
    reference : float, ReferenceSpec or None
        ``RuntimeConfig.reference``.
    """
    if reference is None:
        return "the plant's reference node"
    describe = getattr(reference, "describe", None)
    if callable(describe):
        return describe() if reference.kind != "constant" else f"the plant's reference node, else {describe()}"
    return f"the plant's reference node, else constant {reference:g} kg m^-3"


def _cmd_dashboard(args: argparse.Namespace) -> int:
    from .dashboard import hash_password, read_password, serve_dashboard

    if args.password_file is not None and not args.allow_writes:
        raise CommandError("--password-file needs --allow-writes")
    try:
        pw_hash = hash_password(read_password(args.password_file)) if args.allow_writes else None
        serve_dashboard(args.db, port=args.port, allow_writes=args.allow_writes, password_hash=pw_hash,
                        endpoint=args.endpoint)
    except ValueError as exc:  # SchemaError is a ValueError
        raise CommandError(str(exc)) from None
    except OSError as exc:  # the port is taken
        raise CommandError(f"cannot serve the dashboard on port {args.port}: {exc.strerror or exc}") from None
    return 0


def model_flag(flag: str, path: str | None) -> ModelFile | None:
    """The :class:`~pbrlab.modelfile.ModelFile` a ``--plant`` / ``--model`` flag names (None without one).

    Parameters
    ----------
    flag : str
        The flag, first in the message.
    path : str, optional
        The file (a takache or a simplified model: every command that takes one runs either).

    Raises
    ------
    CommandError
        One line: the file cannot be read or is not a valid model file.
    """
    from .modelfile import ModelFileError, read_model

    if path is None:
        return None
    try:
        mf = read_model(path)
    except ModelFileError as exc:
        raise CommandError(f"{flag}: {exc}") from None
    return mf


def file_record(**files: ModelFile | None) -> dict[str, dict]:
    """What a run records of the model files it read: ``{"plant_file": describe(...), ...}`` for each one given
    (:func:`pbrlab.modelfile.describe`: path, sha256, model and the fields that differ from Table 1 / 2)."""
    from .modelfile import describe

    return {f"{k}_file": describe(mf) for k, mf in files.items() if mf is not None}


def number(text: str) -> float:
    """An argparse type: a float, or a one-line refusal."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _model_kinds() -> tuple[str, ...]:
    """The controller kinds built on a growth model (those whose class takes one): --mu0 applies to them."""
    return tuple(name for name, kind in KINDS.items() if "model" in inspect.signature(kind.cls).parameters)


def add_controller_arguments(p: argparse.ArgumentParser) -> None:
    """--controller, --mu0 and every tuning of the registry (shared by ``simulate`` and ``control``)."""
    p.add_argument("--controller", choices=list(KINDS), default="model-free")
    p.add_argument("--mu0", type=number, help=f"mu0 of the {' and '.join(_model_kinds())} controller's model "
                   f"[{unit('model.mu0')}] (default {SimplifiedParams().mu0:g})")
    p.add_argument("--model", dest="model_file", metavar="MODEL.toml", help=f"a model file (takache or simplified) "
                   f"for the {' and '.join(_model_kinds())} controller's model (default Table 2)")
    for name, t in TUNINGS.items():
        owners = " and ".join(k for k, v in KINDS.items() if name in v.tunings)
        p.add_argument(t.flag, dest=name, type=number, help=f"{owners}: {t.description} [{t.unit}] "
                       f"(default {t.default:g})")


def make_controller(args: argparse.Namespace, bounds: Bounds, model_file_read: ModelFile | None = None) -> Controller:
    """The controller named by the arguments of :func:`add_controller_arguments` (CommandError if mismatched).

    ``model_file_read``: the ModelFile of ``--model`` when the caller has read it already (to record it).
    """
    kind = get_kind(args.controller)
    for name, tuning in TUNINGS.items():
        if getattr(args, name) is not None and name not in kind.tunings:
            owners = " or ".join(k for k, v in KINDS.items() if name in v.tunings)
            raise CommandError(f"{tuning.flag} applies to the {owners} controller only, not {args.controller}")
    model = None
    for flag, given in (("--mu0", args.mu0), ("--model", getattr(args, "model_file", None))):
        if given is not None and args.controller not in _model_kinds():
            raise CommandError(f"{flag} applies to the {' or '.join(_model_kinds())} controller only, "
                               f"not {args.controller}")
    if args.mu0 is not None:
        if getattr(args, "model_file", None) is not None:
            raise CommandError("give --mu0 or --model, not both (set mu0 in the model file)")
        model = SimplifiedModel(mu0=args.mu0)
    mf = model_file_read if model_file_read is not None else model_flag("--model", getattr(args, "model_file", None))
    if mf is not None:
        model = mf.growth_model()
    return kind.make(Ts=args.Ts, bounds=bounds, model=model, **{name: getattr(args, name) for name in kind.tunings})


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add the live commands to the ``pbrlab`` parser's subcommands."""
    p = sub.add_parser("serve-plant", help="the virtual reactor: the Table 1 plant as an OPC UA server")
    p.add_argument("--endpoint", default="opc.tcp://127.0.0.1:4840",
                   help="opc.tcp://HOST:PORT to listen on (default loopback, port 4840; port 0: a free one)")
    p.add_argument("--scenario", default="light-step", help="the scenario whose light and reference it plays")
    t = p.add_mutually_exclusive_group()
    t.add_argument("--speed", type=number, help="simulated time per wall time, 0.001 to 1e5 (default 1: real time)")
    t.add_argument("--lockstep", action="store_true", help="advance one sample interval per command (or deadline)")
    p.add_argument("--deadline", type=number, default=10.0, help="lockstep: wall seconds to wait for a command")
    p.add_argument("--start-wait", dest="start_wait", type=number, metavar="S",
                   help="--speed: hold the clock at t = 0 until the first command, at most S wall seconds "
                   f"(0: start at once; default {config.get('live.start_wait'):g})")
    p.add_argument("--linger", type=number, metavar="S",
                   help="after the horizon (Reactor/Finished = True), serve the last sample S wall seconds more, "
                   f"then exit (default {config.get('live.linger'):g})")
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise (default 0)")
    p.add_argument("--noise", type=number, default=0.01, help="noise std as a fraction of X (default 0.01)")
    p.add_argument("--Ts", type=number, default=0.1, help="sampling period [h] (default 0.1)")
    p.add_argument("--faults", metavar="FAULTS.toml", help="faults to play (see pbrlab.live.faults)")
    p.add_argument("--watchdog", type=number, default=1.0,
                   help="h without a command before the pump goes to --safe-D (0: off; default 1)")
    p.add_argument("--safe-D", dest="safe_D", type=number, default=0.0, help="safe dilution rate [h^-1]")
    p.add_argument("--security", metavar="DIR", help="a folder made by `pbrlab live certs`: Basic256Sha256 "
                   "SignAndEncrypt, trusted client certificates, users")
    p.add_argument("--plant", metavar="MODEL.toml", help="the plant: a model file (default Table 1)")
    p.add_argument("--forecast", type=number, metavar="H", help="publish the scenario's light over the next H hours "
                   "as the array node Reactor/Light/Forecast (times [h] then lights), for a reference with "
                   "forecast = \"node\" (default: not published)")
    p.add_argument("--led", action="store_true", help="an LED reactor: Reactor/Light/Target (writable) adds the LED "
                   "light to the scenario's (ambient) one within the LED range of pbrlab.config light.q0_min.."
                   "q0_max, rate light.q0_rate; Reactor/Light/Applied reads it back (default: no LED)")
    p.set_defaults(func=_cmd_serve_plant)

    p = sub.add_parser("control", help="run a controller against a reactor over OPC UA, with a historian")
    p.add_argument("--endpoint", default="opc.tcp://127.0.0.1:4840", help="the reactor's OPC UA endpoint")
    add_controller_arguments(p)
    p.add_argument("--Ts", type=number, help="sampling period [h] (default: the runtime config's, 0.1)")
    p.add_argument("--config", metavar="NODES.toml", help="node mapping (default: the virtual reactor's)")
    p.add_argument("--runtime", metavar="RUNTIME.toml", help="quality gate, safety layer, resume window, reconnect")
    p.add_argument("--db", metavar="RUN.sqlite", default="run.sqlite", help="the historian (default run.sqlite)")
    p.add_argument("--resume", action="store_true", help="go on from the historian's last tick")
    p.add_argument("--ticks", type=int, help="stop after this many ticks")
    p.add_argument("--hours", type=number, help="stop at this time of the reactor's clock [h]")
    p.add_argument("--security", metavar="DIR", help="a folder made by `pbrlab live certs` (client side)")
    p.add_argument("--user", help=f"user name; the password comes from ${PASSWORD_ENV} or a prompt")
    p.add_argument("--insecure", action="store_true", help="allow a non-loopback endpoint without security")
    p.set_defaults(func=_cmd_control)

    p = sub.add_parser("dashboard", help="a live web page of a run's historian, on loopback")
    p.add_argument("db", metavar="RUN.sqlite", type=Path, help="the run's historian")
    p.add_argument("--port", type=int, default=0, help="TCP port on 127.0.0.1 (default: a free one, printed)")
    p.add_argument("--endpoint", help="OPC UA endpoint of the running controller's reactor, shown on the page")
    p.add_argument("--allow-writes", action="store_true", help="accept mode and reference requests, which the "
                   "runtime applies and audits (password from $PBRLAB_DASHBOARD_PASSWORD or --password-file)")
    p.add_argument("--password-file", type=Path, help="file whose first line is the write password")
    p.set_defaults(func=_cmd_dashboard)

    p = sub.add_parser("live", help="live-operation utilities")
    lv = p.add_subparsers(dest="live_command", metavar="certs", required=True, parser_class=type(p))
    q = lv.add_parser("certs", help="a lab's self-signed certificates, trusted folder and users file")
    q.add_argument("--out", metavar="DIR", required=True, help="the folder to create (not an existing one)")
    q.add_argument("--force", action="store_true", help="replace an existing folder (new keys: redeploy them)")
    q.add_argument("--user", action="append", default=[], metavar="NAME",
                   help=f"a user who may write (repeatable); the password comes from ${PASSWORD_ENV} or a prompt")
    q.add_argument("--host", action="append", default=["localhost", "127.0.0.1"],
                   help="a DNS name or IP address of the server host, for its certificate (repeatable)")
    q.set_defaults(func=_cmd_certs)

    p = sub.add_parser("log", help="a live run's historian (RUN.sqlite)")
    logs = p.add_subparsers(dest="log_command", metavar="export", required=True, parser_class=type(p))
    q = logs.add_parser("export", help="write trajectory.csv (as simulate does), ticks, alarms and audit tables")
    q.add_argument("db", metavar="RUN.sqlite", type=Path, help="the historian of a live run")
    q.add_argument("--out", metavar="DIR", required=True, help="output folder (created, or an earlier export replaced)")
    q.set_defaults(func=_cmd_log_export)
