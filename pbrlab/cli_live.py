"""The live commands of ``pbrlab``: ``serve-plant``, ``control``, ``log export``, ``live certs``, ``dashboard``.

Thin like :mod:`pbrlab.cli`: parses, calls :mod:`pbrlab.live` (or :mod:`pbrlab.dashboard`), prints.
A user's mistake raises :class:`CommandError`, which ``pbrlab`` prints on one line with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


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


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add the live commands to the ``pbrlab`` parser's subcommands."""
    p = sub.add_parser("log", help="a live run's historian (RUN.sqlite)")
    logs = p.add_subparsers(dest="log_command", metavar="export", required=True, parser_class=type(p))
    q = logs.add_parser("export", help="write trajectory.csv (as simulate does), ticks, alarms and audit tables")
    q.add_argument("db", metavar="RUN.sqlite", type=Path, help="the historian of a live run")
    q.add_argument("--out", metavar="DIR", required=True, help="output folder (created, or an earlier export replaced)")
    q.set_defaults(func=_cmd_log_export)
