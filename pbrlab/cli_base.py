"""What every ``pbrlab`` command module shares: the one-line usage error, the parser that raises it, the
--out rule and the bounds of counts.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import NoReturn

MAX_WORKERS = 4096
"""Most local worker processes of a command (pbrlab.jobs.runner's bound)."""

MAX_STUDY_SEEDS = 10_000
"""Most noise seeds per MPC model of ``pbrlab study`` (a count; each seed is one closed loop per model)."""


class UsageError(Exception):
    """A bad command-line value: reported on one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one :class:`UsageError` line, not the usage block."""

    def error(self, message: str) -> NoReturn:  # one line, not the usage block
        raise UsageError(message)


def output_path(text: str) -> Path:
    """The --out folder, checked before any work (UsageError otherwise).

    The folder is assembled aside and renamed into place, so it cannot be the current folder or
    one above it.
    """
    from .io import check_output_dir

    if not text.strip():
        raise UsageError("--out must name a directory, got an empty string")
    here = Path.cwd().resolve()
    if Path(os.path.realpath(text)) in (here, *here.parents):  # realpath: a symlink loop is check_output_dir's
        raise UsageError(f"--out {text!r} is the current folder or one above it; name a folder to create "
                         "(or an earlier pbrlab output to replace)")
    try:
        return check_output_dir(text)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
