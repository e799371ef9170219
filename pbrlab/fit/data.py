"""A reactor's data as a fit reads it: a historian of ``pbrlab control`` or a CSV, as an :class:`Experiment`.

Two kinds of file are read, told apart by their first bytes (an SQLite file starts ``SQLite format 3``):

Historian (``RUN.sqlite`` of ``pbrlab control``)
    Read through :class:`pbrlab.live.historian.RunLog` in one read transaction (a runtime may still write it).
    The grid is the tick index: t_k = t_first + (k - k_first) Ts, Ts the run's setting (its ``meta``); a good
    tick whose recorded time is off that grid by more than Ts/2 is refused. The sample y_k is the tick's
    ``y`` where the tick is good: verdict ``"good"`` and OPC UA status 0 (Good). A Bad or Uncertain status, any
    other verdict of the quality gate (stale, stuck, outlier, range, ...; the ticks the runtime answered with a
    hold), a missed tick (an outage) or a tick index with no row give NaN. The dilution rate over
    [t_k, t_k+1) is ``D_applied``: what the pump reports it applied over that interval (the runtime corrects
    row k with it at tick k+1), which is what the reactor received; ``D_written`` is the command after the
    safety layer, which the pump may have refused (the D before then held), so it is not what the culture saw.
    Where a tick has no ``D_applied`` (a missed tick, an unsettled write) the pump kept its last command: the
    D before holds, as the actuator holds it (a pump whose own watchdog drops to a safe D during a long outage
    is not seen in the historian: cut such a run). The light q0 is the tick's as recorded, held likewise. The
    experiment runs from the first good sample to the last.

CSV with the header ``t, y, D, q0`` (and ``X`` if known; other columns are ignored, so the ``trajectory.csv``
of ``pbrlab log export`` or ``pbrlab simulate --out`` is read as it is)
    t [h] increasing on a uniform grid: Ts is the smallest step, every step a whole multiple of it (the
    samples between are missing: NaN); y [kg m^-3], empty where no sample; D [h^-1] and q0
    [µmol m^-2 s^-1] of a row apply until the next row (an empty cell: the row before's value holds, as the
    actuator held it); X [kg m^-3] filled on every row or on none (and dropped where samples are missing: an
    experiment's X is complete or absent).

Every refusal is one line, a :class:`FitDataError` naming the file, the row (1-based, as a spreadsheet shows
it: the header is row 1) or tick, the column and what is allowed.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import sqlite3
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .. import checks
from ..modelfile import file_sha256
from ..models import Q0_MAX, X_MAX
from ..sampling import H_MAX_STEP
from .experiment import MAX_SAMPLES, Experiment

COLUMNS = ("t", "y", "D", "q0")
"""The columns a CSV must have (``X`` is optional)."""

SQLITE_MAGIC = b"SQLite format 3\x00"
"""The first 16 bytes of every SQLite file."""

GRID_TOLERANCE = 1e-6
"""How far a CSV step may be from a whole multiple of Ts, as a fraction of Ts [-]."""

MAX_FILES = 1000
"""Most experiments one call reads (a count)."""

_ALLOWED = {"t": "finite, increasing [h]", "y": f"empty or finite in [0, {X_MAX:g}] kg m^-3",
            "D": "finite and >= 0 h^-1", "q0": f"finite in [0, {Q0_MAX:g}] µmol m^-2 s^-1",
            "X": f"finite in [0, {X_MAX:g}] kg m^-3"}


class FitDataError(ValueError):
    """A data file a fit cannot read: one line naming the file, the row or tick, the column and what is allowed."""


def read_experiment(path: str | Path) -> Experiment:
    """Read one experiment from a historian (``RUN.sqlite``) or a CSV of ``t, y, D, q0`` (see the module doc).

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    Experiment
        Its samples y [kg m^-3] on the uniform grid t0 + k Ts [h] (NaN where no good sample), the D [h^-1] and
        q0 [µmol m^-2 s^-1] held over each interval, shape (n,); named by the file's name.

    Raises
    ------
    FitDataError
        The file is missing, neither a pbrlab historian nor such a CSV, or a value is not allowed (one line).
    """
    if not isinstance(path, str | Path) or not str(path):
        raise TypeError(f"path must be a file name (str or Path), got {path!r}")
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(len(SQLITE_MAGIC))
    except OSError as exc:
        raise FitDataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return _historian(p) if head == SQLITE_MAGIC else _csv(p)


def read_experiments(paths: Sequence[str | Path]) -> list[Experiment]:
    """Read several experiments (:func:`read_experiment` of each), in the order given.

    Parameters
    ----------
    paths : sequence of str or Path
        The files, 1 to :data:`MAX_FILES`.

    Returns
    -------
    list of Experiment
        One per file.
    """
    return [read_experiment(p) for p in _check_paths(paths)]


@dataclasses.dataclass(frozen=True)
class DataFile:
    """One data file as a fit read it: the path as given, its sha256 when read, and its experiment.

    Attributes
    ----------
    path : str
        The file's path as the caller gave it.
    sha256 : str
        Hex digest of the file's bytes, taken when it was read (before any fit: a historian that a runtime
        still writes is hashed as it was then).
    experiment : Experiment
        What was read from it (named by the file's base name).
    """

    path: str
    sha256: str
    experiment: Experiment


def read_data(paths: Sequence[str | Path]) -> list[DataFile]:
    """Read several data files (:func:`read_experiment` of each), each hashed as it is read, in the order given.

    Parameters
    ----------
    paths : sequence of str or Path
        The files, 1 to :data:`MAX_FILES`.

    Returns
    -------
    list of DataFile
        One per file: the path as given, its sha256 and its experiment.
    """
    paths = _check_paths(paths)
    out = []
    for p in paths:
        e = read_experiment(p)
        try:
            digest = file_sha256(p)
        except OSError as exc:  # vanished between the two reads
            raise FitDataError(f"{p}: cannot be read ({exc.strerror or exc})") from None
        out.append(DataFile(str(p), digest, e))
    return out


def _check_paths(paths: object) -> Sequence[str | Path]:
    if isinstance(paths, str | Path) or not isinstance(paths, Sequence):
        raise TypeError(f"paths must be a sequence of file names, got {paths!r}")
    if not 1 <= len(paths) <= MAX_FILES:
        raise ValueError(f"paths must name 1 to {MAX_FILES} files, got {len(paths)}")
    return paths


def _check_Ts(path: Path, Ts: float, where: str) -> None:
    """Refuse a sampling period longer than the fit's predictor integrates (its substeps are bounded)."""
    from ..optimal.shooting import MAX_NLP_SUBSTEPS
    from .predict import substeps

    try:
        substeps(Ts)
    except ValueError:
        raise FitDataError(f"{path}: {where}: Ts = {Ts:g} h is too long for the fit's predictor (at most "
                           f"{MAX_NLP_SUBSTEPS * H_MAX_STEP:g} h: {MAX_NLP_SUBSTEPS} RK4 substeps of at most "
                           f"{H_MAX_STEP:g} h per interval); "
                           "allowed: a sampling period of at most that") from None


def _fail(path: Path, where: str, column: str, value: object, rule: str | None = None) -> FitDataError:
    got = "an empty cell" if value == "" else f"{value!r}" if isinstance(value, str) else f"{value:g}"
    return FitDataError(f"{path}: {where}, column {column}: got {got}; allowed: {_ALLOWED[rule or column]}")


def _experiment(path: Path, t0: float, Ts: float, y: np.ndarray, D: np.ndarray, q0: np.ndarray,
                X: np.ndarray | None) -> Experiment:
    good = np.flatnonzero(np.isfinite(y))
    if good.size < 2:
        raise FitDataError(f"{path}: {good.size} good sample(s) of y; a fit needs at least 2")
    a, b = good[0], good[-1]  # from the first good sample to the last
    return Experiment(t0=t0 + a * Ts, Ts=Ts, y=y[a:b + 1], D=D[a:b], q0=q0[a:b], name=path.name,
                      X=None if X is None else X[a:b + 1])


# --- historian --------------------------------------------------------------------------------------------------

def _historian(path: Path) -> Experiment:
    from ..live.historian import RunLog, SchemaError

    try:
        with RunLog(path) as log, log.snapshot():
            ticks, meta = log.ticks(), log.meta
    except (SchemaError, ValueError, sqlite3.DatabaseError) as exc:
        raise FitDataError(f"{path}: an SQLite file but not a pbrlab historian ({exc}); allowed: the RUN.sqlite "
                           "of `pbrlab control`, or a CSV of t, y, D, q0") from None
    if "Ts" not in meta:
        raise FitDataError(f"{path}: the run's settings hold no sampling period (no meta Ts); "
                           "allowed: Ts > 0 h, as `pbrlab control` records it")
    raw = meta["Ts"]
    try:  # the runtime records its numbers as repr strings; a bool, a list or other text is no period
        Ts = checks.positive("Ts", float(raw) if isinstance(raw, str) else raw, "h")
    except (TypeError, ValueError):
        raise FitDataError(f"{path}: meta Ts: got {checks.show(raw)}; allowed: a finite number > 0 h (or its "
                           "repr string), as `pbrlab control` records it") from None
    _check_Ts(path, Ts, "meta Ts")
    if not ticks:
        raise FitDataError(f"{path}: the historian holds no tick; a fit needs at least 2 good samples")
    k0 = ticks[0].k
    n1 = ticks[-1].k - k0 + 1
    if n1 > MAX_SAMPLES + 1:
        raise FitDataError(f"{path}: ticks {k0} to {ticks[-1].k} span {n1} samples; at most {MAX_SAMPLES + 1}")
    y, D, q0 = np.full(n1, np.nan), np.full(n1, np.nan), np.full(n1, np.nan)
    t0 = None
    for tk in ticks:
        i = tk.k - k0
        if tk.verdict == "missed":
            continue
        for column, v in (("D", tk.D_applied), ("q0", tk.q0)):
            if math.isfinite(v) and not (0.0 <= v <= (Q0_MAX if column == "q0" else math.inf)):
                raise _fail(path, f"tick k={tk.k}", "D_applied" if column == "D" else column, v, column)
        D[i], q0[i] = tk.D_applied, tk.q0
        if tk.verdict == "good" and tk.y_status == 0 and math.isfinite(tk.y):
            if not 0.0 <= tk.y <= X_MAX:
                raise _fail(path, f"tick k={tk.k}", "y", tk.y)
            t0 = tk.t - i * Ts if t0 is None else t0
            if abs(tk.t - (t0 + i * Ts)) > 0.5 * Ts:
                raise FitDataError(f"{path}: tick k={tk.k}, column t: t = {tk.t:g} h is off the grid of its tick "
                                   f"index (expected {t0 + i * Ts:g} h at Ts = {Ts:g} h); allowed: t = t0 + k Ts")
            y[i] = tk.y
    if t0 is None:
        raise FitDataError(f"{path}: 0 good sample(s) of y; a fit needs at least 2")
    first = np.flatnonzero(np.isfinite(y))[0]
    for name, held in (("D_applied", D), ("q0", q0)):
        if not np.isfinite(held[first]):
            raise FitDataError(f"{path}: tick k={k0 + first}, column {name}: not recorded at the first good sample; "
                               "allowed: a finite value there (the inputs before it are unknown)")
        _hold(held)
    return _experiment(path, t0, Ts, y, D[:-1], q0[:-1], None)


def _hold(v: np.ndarray) -> None:
    """Fill each NaN of ``v`` in place with the last finite value before it (zero-order hold of an actuator)."""
    idx = np.where(np.isfinite(v), np.arange(v.size), 0)
    np.maximum.accumulate(idx, out=idx)
    v[:] = v[idx]


# --- CSV --------------------------------------------------------------------------------------------------------

def _csv(path: Path) -> Experiment:
    not_csv = (f"{path}: neither a pbrlab historian nor a CSV of {', '.join(COLUMNS)}; allowed: the RUN.sqlite of "
               "`pbrlab control`, or a text CSV whose header (row 1) holds t, y, D, q0 (and X)")
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = [c.strip() for c in next(reader, [])]
            rows: list[list[str]] = []
            for row in reader:
                if len(rows) > MAX_SAMPLES:
                    raise FitDataError(f"{path}: more than {MAX_SAMPLES + 1} rows of data; at most {MAX_SAMPLES + 1}")
                rows.append(row)
    except (UnicodeDecodeError, csv.Error):
        raise FitDataError(not_csv) from None
    if not header or "\x00" in "".join(header):
        raise FitDataError(not_csv)
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise FitDataError(f"{path}: row 1 (the header), column(s) {', '.join(missing)} missing (found "
                           f"{', '.join(repr(c) for c in header[:8])}); allowed: a CSV whose header holds t, y, D, q0 "
                           "(and X), or a pbrlab historian")
    dup = sorted({c for c in header if header.count(c) > 1 and c in (*COLUMNS, "X")})
    if dup:
        raise FitDataError(f"{path}: row 1 (the header), column {dup[0]} appears twice; allowed: each column once")
    # each data row with its number as a spreadsheet shows it (the header is row 1); blank lines are no rows
    numbered = [(i + 2, r) for i, r in enumerate(rows) if any(c.strip() for c in r)]
    if len(numbered) < 2:
        raise FitDataError(f"{path}: {len(numbered)} row(s) of data; a fit needs at least 2 good samples")
    names = list(COLUMNS)
    if "X" in header and any(header.index("X") < len(r) and r[header.index("X")].strip() for _, r in numbered):
        names.append("X")  # an X column left empty on every row (an export's) is no X
    cols = {c: np.full(len(numbered), np.nan) for c in names}
    for i, (number, row) in enumerate(numbered):
        for c in names:
            j = header.index(c)
            cell = row[j].strip() if j < len(row) else ""
            if cell == "":
                if c == "t" or c == "X" or (c in ("D", "q0") and i == 0):
                    raise _fail(path, f"row {number}", c, "")
                continue
            try:
                v = float(cell)
            except ValueError:
                raise _fail(path, f"row {number}", c, cell) from None
            high = {"y": X_MAX, "X": X_MAX, "q0": Q0_MAX}.get(c, math.inf)
            if not math.isfinite(v) or (c != "t" and not 0.0 <= v <= high):
                raise _fail(path, f"row {number}", c, cell)
            cols[c][i] = v
    line = [n for n, _ in numbered]
    t = cols["t"]
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        r = bad[0] + 1
        raise FitDataError(f"{path}: row {line[r]}, column t: t = {t[r]:g} h after {t[r - 1]:g} h; allowed: t "
                           "increasing")
    Ts = float(steps.min())
    if (t[-1] - t[0]) / Ts > MAX_SAMPLES:
        raise FitDataError(f"{path}: t spans {(t[-1] - t[0]) / Ts + 1:.3g} samples of Ts = {Ts:g} h (its smallest "
                           f"step); at most {MAX_SAMPLES + 1}")
    m = steps / Ts
    whole = np.rint(m)
    bad = np.flatnonzero(np.abs(m - whole) > GRID_TOLERANCE * np.maximum(1.0, whole))
    if bad.size:
        r = bad[0] + 1
        raise FitDataError(f"{path}: row {line[r]}, column t: the step {steps[r - 1]:g} h to t = {t[r]:g} h is not a "
                           f"whole multiple of Ts = {Ts:g} h (the smallest step); allowed: a uniform grid, missing "
                           "samples as whole multiples of Ts")
    k = np.concatenate([[0], np.cumsum(whole.astype(np.int64))])
    # Ts over the whole span (the smallest step carries a decimal's rounding), to 12 digits: t is written in decimals
    Ts = float(f"{(t[-1] - t[0]) / k[-1]:.12g}")
    _check_Ts(path, Ts, "column t")
    grid = {c: np.full(k[-1] + 1, np.nan) for c in names}
    for c in names:
        grid[c][k] = cols[c]
    for c in ("D", "q0"):
        _hold(grid[c])  # a row's input applies until the next row: over the gap and over an empty cell
    # X is known only where a row gives it: with missing samples it is dropped (an Experiment's X is complete)
    X = grid["X"] if "X" in names and k[-1] == len(numbered) - 1 else None
    return _experiment(path, float(t[0]), Ts, grid["y"], grid["D"][:-1], grid["q0"][:-1], X)


__all__ = ["COLUMNS", "DataFile", "FitDataError", "read_data", "read_experiment", "read_experiments"]
