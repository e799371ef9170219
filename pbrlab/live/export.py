"""Export a live run's historian to the files that pbrlab's offline tools read (``pbrlab log export``).

``trajectory.csv`` has the columns ``simulate --out`` writes (``t, q0, X, y, y_ref, D[, F_est]``),
written by the same :func:`pbrlab.io.write_trajectory_csv` from a :class:`pbrlab.Trajectory`:

* ``X`` (the true biomass) is not measured on a live reactor: its column is empty (nan). The
  figures of :mod:`pbrlab.metrics` computed on X are then nan; give ``y`` as X
  (``dataclasses.replace(tr, X=tr.y)``) to compute them on the measurement.
* ``D`` is ``D_applied``: the dilution rate in force over [t_k, t_k+1) once tick k wrote its
  command (the written one, or the one before if the write was refused), as ``simulate``'s D is
  the actuator's; ``D_asked`` and ``D_written`` are in ``ticks.csv``.
* ``F_est`` is there when the controller reported it (the model-free iP).
* ``light_back`` [µmol m^-2 s^-1] and ``oxygen_rate`` [mol m^-3 s^-1] are there when the run measured them
  (a sensor that was never mapped, or never read good, is not a column; a rejected sample is an empty cell).
* ``q_led`` [µmol m^-2 s^-1] is there for a run with an LED: ``q_led_applied``, the LED light in force over
  [t_k, t_k+1) (as ``D``); ``q_led_asked`` is in ``ticks.csv``. ``q0`` is the light sensor's reading, the incident
  light (ambient + the LED of the interval before).
* A missed tick (an outage) is a row with t and nothing else, so the outage shows.

Beside it: ``ticks.csv`` (every column of the historian's tick table, as stored; ``diag`` as
JSON), ``alarms.csv``, ``audit.csv`` and ``settings.json`` (the run's settings, the ``meta`` table,
plus the file's schema version). The folder is written atomically by :func:`pbrlab.io.output_dir`.
"""

from __future__ import annotations

import csv
import json
import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from ..control import LightBounds
from ..io import check_output_dir, output_dir, write_json, write_trajectory_csv
from ..trajectory import UNITS, RunSettings, Trajectory
from .historian import RunLog, SchemaError
from .nodes import SENSORS

TRAJECTORY_BASE = ("t", "q0", "X", "y", "y_ref", "D")


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, bytes):
        return v.hex()
    return str(v)


def _write_table(log: RunLog, name: str, path: Path) -> None:
    cols, rows = log.table(name)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        w.writerows([_cell(v) for v in row] for row in rows)


def trajectory(log: RunLog) -> Trajectory:
    """The run of a historian as a :class:`pbrlab.Trajectory` (X nan; see the module doc).

    Parameters
    ----------
    log : RunLog
        The historian, opened read-only.

    Returns
    -------
    Trajectory
        One entry per tick row (missed ones included); ``settings`` are the run's settings.
    """
    ticks = log.ticks()
    meta = log.meta
    settings = run_settings(meta)

    def col(name: str) -> np.ndarray:
        return np.array([getattr(tk, name) for tk in ticks], dtype=float)

    extra_names = [n for n in UNITS if n not in TRAJECTORY_BASE and any(n in tk.diag for tk in ticks)]
    extras = {n: np.array([tk.diag.get(n, math.nan) for tk in ticks], dtype=float) for n in extra_names}
    for name in SENSORS:
        v = col(name)
        if np.any(np.isfinite(v)):
            extras[name] = v
    q_led = col("q_led_applied")
    return Trajectory(t=col("t"), q0=col("q0"), X=np.full(len(ticks), math.nan), y=col("y"), y_ref=col("y_ref"),
                      D=col("D_applied"), extras=extras, scenario=str(meta.get("scenario", "")),
                      label=str(meta.get("controller", "live")), settings=settings,
                      q_led=q_led if settings.led is not None or np.any(np.isfinite(q_led)) else None)


def _number(v: Any) -> Any:
    try:
        return float(v) if isinstance(v, str) else v  # the runtime records its numbers as repr strings
    except ValueError:
        return v


def _kind(controller: object) -> object:
    return controller.get("kind", "") if isinstance(controller, dict) else controller


def run_settings(meta: dict) -> RunSettings:
    """The :class:`~pbrlab.trajectory.RunSettings` of a live run from its historian's ``meta`` (the rest in ``extra``).

    Parameters
    ----------
    meta : dict
        The run's meta table (controller kind, Ts [h], tunings, endpoint, the LED's bounds ``led``, ...).
    """
    known = ("controller", "tunings", "Ts", "noise", "seed", "D_min", "D_max", "led")
    rest = {k: v for k, v in meta.items() if k not in known}
    tunings = meta.get("tunings") or {}
    led = meta.get("led")
    return RunSettings(controller=str(meta.get("controller", "live")),
                       tunings={k: _number(v) for k, v in dict(tunings).items()},
                       Ts=float(_number(meta.get("Ts", math.nan))), D_min=float(_number(meta.get("D_min", math.nan))),
                       D_max=float(_number(meta.get("D_max", math.nan))), extra=rest,
                       led=LightBounds(**led) if isinstance(led, dict) else None)


def export(db: str | Path, out_dir: str | Path) -> Path:
    """Write a historian's run into the folder ``out_dir``, atomically; return ``out_dir``.

    Parameters
    ----------
    db : str or Path
        The historian (a pbrlab SQLite file; it may still be written by a runtime).
    out_dir : str or Path
        The output folder: absent, empty or an earlier pbrlab output (replaced whole).

    Returns
    -------
    Path
        ``out_dir``, holding ``trajectory.csv``, ``ticks.csv``, ``alarms.csv``, ``audit.csv`` and
        ``settings.json``.

    Raises
    ------
    ValueError
        One line: ``db`` does not exist, or ``out_dir`` cannot receive the output. Nothing is written.
    SchemaError
        ``db`` is not a pbrlab historian of a schema version this pbrlab reads. Nothing is written.
    """
    out = check_output_dir(out_dir)
    try:
        with RunLog(db) as log, log.snapshot(), output_dir(out) as tmp:
            write_trajectory_csv(trajectory(log), tmp / "trajectory.csv")
            for name in ("ticks", "alarms", "audit"):
                _write_table(log, name, tmp / f"{name}.csv")
            write_json({"schema_version": log.schema_version, "settings": run_settings(log.meta).to_dict()},
                       tmp / "settings.json")
    except sqlite3.DatabaseError as exc:  # a page found damaged past the check at open (output_dir wrote nothing)
        raise SchemaError(f"{str(db)!r} is a damaged pbrlab historian: {exc}; nothing was written") from None
    return Path(out)


def read_trajectory(folder: str | Path) -> Trajectory:
    """Read back a ``trajectory.csv`` (of ``simulate --out`` or of :func:`export`) as a :class:`pbrlab.Trajectory`.

    Parameters
    ----------
    folder : str or Path
        The folder holding ``trajectory.csv`` (and, from :func:`export`, ``settings.json``).

    Returns
    -------
    Trajectory
        Empty cells read as nan; ``settings`` from ``settings.json`` where there is one.
    """
    folder = Path(folder)
    with open(folder / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    missing = [c for c in TRAJECTORY_BASE if c not in header]
    if missing:
        raise ValueError(f"{str(folder / 'trajectory.csv')!r} is not a pbrlab trajectory: column(s) "
                         f"{', '.join(missing)} missing")
    data = {c: np.array([float(r[i]) if r[i] else math.nan for r in body], dtype=float) for i, c in enumerate(header)}
    settings_file = folder / "settings.json"
    settings = json.loads(settings_file.read_text())["settings"] if settings_file.exists() else {}
    base: dict[str, Any] = {c: data[c] for c in TRAJECTORY_BASE}  # the arrays named by Trajectory's fields
    return Trajectory(**base, q_led=data.get("q_led"),  # the LED's light (a run with an LED), a field of its own
                      extras={c: v for c, v in data.items() if c not in (*TRAJECTORY_BASE, "q_led")},
                      scenario=str(settings.get("scenario", "")), label=str(_kind(settings.get("controller", ""))),
                      settings=settings)
