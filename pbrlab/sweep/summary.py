"""Summaries of a finished sweep: per-cell statistics, ``summary.md`` / ``summary.json``, robustness regions.

A *cell* is one combination of the grouping columns (``label`` and swept parameters); its
runs differ only by the noise seed and by the columns not grouped on. A run *succeeds* when
``|offset_pct| < offset_tol_pct`` (the mean relative error over the last 5 h of the last
reference phase) and it did not wash out; a NaN offset counts as a failure.

Everything here is vectorized over the rows (``np.unique`` codes, ``np.bincount`` sums and
one sort per percentile metric), so a table of 10^6 runs takes about a second. Nothing here
draws: :func:`write_summary` writes data and text only, and lists the figures a caller above
this layer has drawn (``pbrlab sweep`` draws them with :mod:`pbrlab.report.sweep_figures`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ..io import replace_atomically, to_jsonable
from ..jobs.fields import LED_UNITS
from ..registry import RUN_UNITS

STATS = ("n", "offset_pct_mean", "offset_pct_std", "offset_pct_min", "offset_pct_max", "offset_pct_p5",
         "offset_pct_p95", "abs_offset_pct_mean", "abs_offset_pct_median", "abs_offset_pct_max", "IAE_mean",
         "total_variation_D_mean", "total_variation_D_p95", "washout_frac", "success")
"""Statistic columns of :func:`cell_stats`, after the grouping columns."""

STAT_UNITS = {"n": "runs", "IAE_mean": "kg m^-3 h", "total_variation_D_mean": "h^-1",
              "total_variation_D_p95": "h^-1", "washout_frac": "-", "success": "-",
              **{s: "%" for s in STATS if "offset_pct" in s}}
"""Units of the statistic columns (fractions are ``-``)."""

MAX_CELL_ROWS = 400
"""Most rows of the per-cell table of ``summary.md``; beyond it, per-axis marginal tables."""
MAX_LEVELS = 25
"""A numeric axis with more distinct values than this (random draws) is binned for tables and maps."""
BINS = 10
"""Number of equal-width bins of such an axis."""

_AXIS_UNITS = {"Ts": "h", **LED_UNITS}
"""Units of the sweep-level columns that are not run columns of :data:`pbrlab.registry.RUN_UNITS` (the LED's
columns, where the registry does not list them)."""
_METRICS_USED = ("offset_pct", "IAE", "total_variation_D", "washout")


# ----------------------------------------------------------------------------------------- grouping


def _as_table(table: pa.Table | Mapping[str, Any]) -> pa.Table:
    return table if isinstance(table, pa.Table) else pa.table({k: np.asarray(v) for k, v in table.items()})


def _codes(col: pa.ChunkedArray) -> tuple[np.ndarray, np.ndarray]:
    """Integer codes of a column and its distinct values: text in order of first appearance, numbers sorted."""
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if pa.types.is_dictionary(col.type):
        col = col.cast(col.type.value_type)
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        enc = col.dictionary_encode()
        codes = enc.indices.to_numpy(zero_copy_only=False).astype(np.int64)
        return codes, np.asarray(enc.dictionary.to_pylist(), dtype=str)
    values, codes = np.unique(col.to_numpy(zero_copy_only=False), return_inverse=True)
    return codes.reshape(-1).astype(np.int64), values


def group_rows(table: pa.Table | Mapping[str, Any], by: Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Cell index of every row, and the key columns of the cells.

    Parameters
    ----------
    table : pyarrow.Table or mapping of str to array
        One row per run.
    by : sequence of str
        Grouping columns (none: one cell of all rows).

    Returns
    -------
    inverse : numpy.ndarray of int64, shape (rows,)
        Cell of each row, in 0..cells-1.
    keys : dict of str to numpy.ndarray
        One array of length ``cells`` per column of ``by``. Cells are ordered by the first
        column, then the next, ...; text values in order of first appearance, numbers ascending.
    """
    table = _as_table(table)
    missing = [c for c in by if c not in table.column_names]
    if missing:
        raise ValueError(f"no column {missing[0]!r} in the table (columns: {', '.join(table.column_names)})")
    flat = np.zeros(table.num_rows, dtype=np.int64)
    levels: list[np.ndarray] = []
    for name in by:
        codes, values = _codes(table.column(name))
        if math.prod(len(v) for v in levels) * max(len(values), 1) >= 2**62:
            raise ValueError(f"too many combinations of {list(by)} to group on")
        flat = flat * max(len(values), 1) + codes
        levels.append(values)
    cells, inverse = np.unique(flat, return_inverse=True)
    keys = {}
    for name, values in zip(reversed(list(by)), reversed(levels)):
        cells, digit = np.divmod(cells, max(len(values), 1))
        keys[name] = values[digit]
    return inverse.reshape(-1), {name: keys[name] for name in by}


def _sorted_by_cell(inverse: np.ndarray, n_cells: int, x: np.ndarray) -> np.ndarray:
    """``x`` sorted by cell, then by value (NaN last in each cell): two stable sorts, the second on small ints."""
    order = np.argsort(x, kind="stable")
    codes = inverse[order]
    for dtype in (np.uint8, np.uint16, np.uint32):
        if n_cells <= np.iinfo(dtype).max:
            codes = codes.astype(dtype)  # radix sort for 8- and 16-bit codes
            break
    return x[order[np.argsort(codes, kind="stable")]]


def _grouped(inverse: np.ndarray, n_cells: int, x: np.ndarray, quantiles: Sequence[float] = (),
             extremes: bool = False) -> dict[str, np.ndarray]:
    """Per-cell mean and std (ddof=0) of ``x``, and min / max / percentiles if asked, NaN values left out.

    Percentiles interpolate linearly between order statistics, as ``numpy.percentile``'s
    default method; a cell without a non-NaN value gets NaN everywhere.
    """
    x = np.asarray(x, dtype=float)
    ok = ~np.isnan(x)
    inv_ok, x_ok = (inverse, x) if ok.all() else (inverse[ok], x[ok])
    m = np.bincount(inv_ok, minlength=n_cells)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(inv_ok, weights=x_ok, minlength=n_cells) / m
        dev = x_ok - mean[inv_ok]
        std = np.sqrt(np.bincount(inv_ok, weights=dev * dev, minlength=n_cells) / m)
    out = {"mean": mean, "std": std}
    if not quantiles and not extremes:
        return out
    xs = _sorted_by_cell(inverse, n_cells, x)
    start = np.concatenate(([0], np.cumsum(np.bincount(inverse, minlength=n_cells))[:-1])).astype(np.int64)
    empty = m == 0
    last = np.maximum(m - 1, 0)

    def at(i: np.ndarray) -> np.ndarray:
        v = xs[np.minimum(start + i, max(xs.size - 1, 0))] if xs.size else np.full(n_cells, np.nan)
        return np.where(empty, np.nan, v)

    if extremes:
        out["min"], out["max"] = at(np.zeros(n_cells, dtype=np.int64)), at(last)
    for q in quantiles:
        h = last * (q / 100.0)
        lo = np.floor(h).astype(np.int64)
        a, b = at(lo), at(np.minimum(lo + 1, last))
        with np.errstate(invalid="ignore"):
            out[f"p{q:g}"] = np.where(a == b, a, a + (h - lo) * (b - a))
    return out


def cell_stats(table: pa.Table | Mapping[str, Any], by: Sequence[str], *,
               offset_tol_pct: float = 1.0) -> dict[str, np.ndarray]:
    """Statistics of the runs of each cell (distinct combination of the ``by`` columns).

    Parameters
    ----------
    table : pyarrow.Table or mapping of str to array
        One row per run, with the ``by`` columns and the metrics ``offset_pct`` [%], ``IAE``
        [kg m^-3 h], ``total_variation_D`` [h^-1] and ``washout`` (bool).
    by : sequence of str
        Grouping columns, e.g. ``["label", "model.mu0", "noise"]``; empty: one cell of all runs.
    offset_tol_pct : float
        Success threshold on ``|offset_pct|`` [%].

    Returns
    -------
    dict of str to numpy.ndarray
        Columns of equal length (one entry per cell, ordered as :func:`group_rows`): the ``by``
        columns, then :data:`STATS`: ``n`` (runs), ``offset_pct_mean`` / ``_std`` (ddof=0) /
        ``_min`` / ``_max`` / ``_p5`` / ``_p95`` [%], ``abs_offset_pct_mean`` / ``_median`` /
        ``_max`` [%], ``IAE_mean`` [kg m^-3 h], ``total_variation_D_mean`` / ``_p95`` [h^-1],
        ``washout_frac`` and ``success`` (fractions of the cell's runs, in [0, 1]). NaN offsets
        are left out of the offset statistics and count as failures.
    """
    table = _as_table(table)
    missing = [c for c in _METRICS_USED if c not in table.column_names]
    if missing:
        raise ValueError(f"the table lacks the metric column(s) {', '.join(missing)}")
    inverse, keys = group_rows(table, by)
    cells = len(next(iter(keys.values()))) if keys else int(table.num_rows > 0)
    col = lambda name: table.column(name).to_numpy(zero_copy_only=False)
    off = np.asarray(col("offset_pct"), dtype=float)
    washout = np.asarray(col("washout"), dtype=bool)
    n = np.bincount(inverse, minlength=cells)
    o = _grouped(inverse, cells, off, (5, 95), extremes=True)
    a = _grouped(inverse, cells, np.abs(off), (50,), extremes=True)
    iae = _grouped(inverse, cells, col("IAE"))
    tv = _grouped(inverse, cells, col("total_variation_D"), (95,))
    with np.errstate(invalid="ignore"):
        good = (np.abs(off) < offset_tol_pct) & ~washout
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = lambda flags: np.bincount(inverse, weights=flags.astype(float), minlength=cells) / n
        stats = {"n": n, "offset_pct_mean": o["mean"], "offset_pct_std": o["std"], "offset_pct_min": o["min"],
                 "offset_pct_max": o["max"], "offset_pct_p5": o["p5"], "offset_pct_p95": o["p95"],
                 "abs_offset_pct_mean": a["mean"], "abs_offset_pct_median": a["p50"], "abs_offset_pct_max": a["max"],
                 "IAE_mean": iae["mean"], "total_variation_D_mean": tv["mean"], "total_variation_D_p95": tv["p95"],
                 "washout_frac": frac(washout), "success": frac(good)}
    return keys | stats


def group_columns(stats: Mapping[str, np.ndarray]) -> list[str]:
    """The grouping columns of a :func:`cell_stats` result (those not in :data:`STATS`)."""
    return [k for k in stats if k not in STATS]


def binned(table: pa.Table, axis: str, *, max_levels: int = MAX_LEVELS, bins: int = BINS) -> pa.Table:
    """``table`` with the numeric column ``axis`` replaced by bin centres if it has more than ``max_levels`` values.

    Bins are ``bins`` equal-width intervals over the column's range (the last one closed);
    a gridded axis (few values) is returned unchanged.
    """
    col = table.column(axis)
    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        return table
    x = col.to_numpy(zero_copy_only=False).astype(float)
    if np.unique(x).size <= max_levels:
        return table
    lo, hi = float(np.nanmin(x)), float(np.nanmax(x))
    edges = np.linspace(lo, hi, bins + 1)
    i = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    return table.set_column(table.column_names.index(axis), axis, pa.array(centres[i]))


# -------------------------------------------------------------------------------------- robustness


def robustness_region(table: pa.Table | Mapping[str, Any], x: str, y: str, *,
                      offset_tol_pct: float = 1.0) -> dict[str, Any]:
    """Success over the (x, y) cells of each label, and the share of cells where every run succeeded.

    Parameters
    ----------
    table : pyarrow.Table or mapping of str to array
        One row per run, with ``label``, the numeric columns ``x`` and ``y`` (binned as
        :func:`binned` if they hold random draws) and the metrics of :func:`cell_stats`.
    x, y : str
        The two swept parameters, e.g. ``"model.mu0"`` [h^-1] and ``"noise"`` [-].
    offset_tol_pct : float
        Success threshold on ``|offset_pct|`` [%].

    Returns
    -------
    dict
        ``x``, ``y`` (names), ``x_values`` (nx,), ``y_values`` (ny,) (the distinct values, ascending),
        ``offset_tol_pct``, and ``labels``: for each label, a dict of grids of shape (ny, nx)
        (row = y value, column = x value; NaN / 0 where the label has no run): ``success``
        (fraction), ``n`` (runs), ``all_success`` (bool: every run succeeded) and
        ``pump_movement`` (mean ``total_variation_D`` [h^-1]); plus ``area_fraction``, the
        fraction of the label's cells where every run succeeded (an area fraction on a
        uniform grid).
    """
    table = binned(binned(_as_table(table), x), y)
    stats = cell_stats(table, ["label", x, y], offset_tol_pct=offset_tol_pct)
    xv, ix = np.unique(stats[x], return_inverse=True)
    yv, iy = np.unique(stats[y], return_inverse=True)
    labels: dict[str, dict[str, Any]] = {}
    for label in dict.fromkeys(stats["label"].tolist()):
        m = stats["label"] == label
        grids: dict[str, Any] = {"success": np.full((yv.size, xv.size), np.nan),
                                 "n": np.zeros((yv.size, xv.size), dtype=np.int64),
                                 "pump_movement": np.full((yv.size, xv.size), np.nan)}
        for key, src in (("success", "success"), ("n", "n"), ("pump_movement", "total_variation_D_mean")):
            grids[key][iy[m], ix[m]] = stats[src][m]
        grids["all_success"] = (grids["n"] > 0) & (grids["success"] == 1.0)
        grids["area_fraction"] = float(grids["all_success"].sum() / max(int((grids["n"] > 0).sum()), 1))
        labels[label] = grids
    return {"x": x, "y": y, "x_values": xv, "y_values": yv, "offset_tol_pct": float(offset_tol_pct),
            "labels": labels}


# ------------------------------------------------------------------------------------------- units


def axis_unit(name: str) -> str:
    """Unit of a row column (``model.mu0`` -> ``h^-1``, ``noise`` -> ``fraction of X``); ``""`` if unknown.

    Read from :data:`pbrlab.registry.RUN_UNITS` (tunings and the parameter classes' field metadata).
    """
    return RUN_UNITS.get(name) or _AXIS_UNITS.get(name, "")


def with_unit(name: str) -> str:
    """``"name [unit]"``, or just ``name`` without a known unit."""
    unit = axis_unit(name)
    return f"{name} [{unit}]" if unit else name


# ----------------------------------------------------------------------------------------- writing


def cell_axes(table: pa.Table, axes: Sequence[str]) -> list[str]:
    """The swept axes that vary within some label (tunings already spelled in the labels are left out)."""
    if table.num_rows == 0:
        return [a for a in axes if a in table.column_names]
    n_labels = group_rows(table, ["label"])[0].max() + 1
    return [a for a in axes if a in table.column_names and group_rows(table, ["label", a])[0].max() + 1 > n_labels]


def _fmt(v: Any, spec: str) -> str:
    if isinstance(v, float | np.floating) and not math.isfinite(v):
        return "-"
    numeric = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool | np.bool_)
    return format(v, spec) if spec and numeric else str(v)  # text axes (scenario, label) print as they are


def _rows(stats: Mapping[str, np.ndarray], cols: Sequence[tuple[str, str, float]]) -> list[list[str]]:
    n = len(stats["n"])
    return [[_fmt(stats[k][i] * scale if scale != 1 else stats[k][i], spec) for k, spec, scale in cols]
            for i in range(n)]


_LABEL_COLS = [("label", "", 1), ("n", "d", 1), ("success", ".1f", 100), ("abs_offset_pct_median", ".3f", 1),
               ("abs_offset_pct_max", ".3f", 1), ("washout_frac", ".1f", 100), ("IAE_mean", ".4g", 1),
               ("total_variation_D_mean", ".4g", 1)]
_LABEL_HEAD = ["label", "runs", "success [%]", "median abs. offset [%]", "worst abs. offset [%]", "washout [%]",
               "mean IAE [kg m^-3 h]", "mean pump movement TV(D) [h^-1]"]
_CELL_COLS = [("n", "d", 1), ("success", ".1f", 100), ("offset_pct_mean", "+.3f", 1), ("offset_pct_p5", "+.3f", 1),
              ("offset_pct_p95", "+.3f", 1), ("abs_offset_pct_mean", ".3f", 1), ("washout_frac", ".1f", 100),
              ("IAE_mean", ".4g", 1), ("total_variation_D_mean", ".4g", 1), ("total_variation_D_p95", ".4g", 1)]
_CELL_HEAD = ["runs", "success [%]", "mean offset [%]", "offset p5 [%]", "offset p95 [%]", "mean abs. offset [%]",
              "washout [%]", "mean IAE [kg m^-3 h]", "mean TV(D) [h^-1]", "TV(D) p95 [h^-1]"]


def write_summary(table: pa.Table, spec: Any, out: str | Path, *, offset_tol_pct: float = 1.0,
                  figures: Sequence[str | Path] = ()) -> Path:
    """Write ``out/summary.md`` and ``out/summary.json`` for a finished sweep (no drawing).

    Parameters
    ----------
    table : pyarrow.Table
        All runs of the sweep (``pbrlab.sweep.store.load_results``).
    spec : SweepSpec
        The sweep; its ``name`` and ``axes`` are used.
    out : str or Path
        The sweep's output folder.
    offset_tol_pct : float
        Success threshold on ``|offset_pct|`` [%].
    figures : sequence of str or Path
        Figures already drawn for the sweep, relative to ``out`` (or absolute paths inside it),
        listed in both files; ``pbrlab sweep`` draws them with
        ``pbrlab.report.sweep_figures.draw_summary_figures``, which calls this function again
        with their paths.

    Returns
    -------
    Path
        The path of ``summary.md``. The per-label table is always written; the per-cell table
        when at most two axes vary within labels and there are at most :data:`MAX_CELL_ROWS`
        cells, per-axis marginal tables otherwise. Every file is replaced atomically.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    axes = cell_axes(table, list(spec.axes))
    grid = table
    for a in axes:
        grid = binned(grid, a)
    per_label = cell_stats(table, ["label"], offset_tol_pct=offset_tol_pct)
    cells = cell_stats(grid, ["label", *axes], offset_tol_pct=offset_tol_pct)
    show_cells = len(axes) <= 2 and len(cells["n"]) <= MAX_CELL_ROWS
    marginals = {} if show_cells else {a: cell_stats(binned(table, a), ["label", a], offset_tol_pct=offset_tol_pct)
                                       for a in axes}
    rel = [(p.relative_to(out.absolute()) if p.is_absolute() else p).as_posix() for p in map(Path, figures)]
    units = {a: axis_unit(a) for a in axes} | {k: STAT_UNITS[k] for k in STATS}
    summary = {"name": spec.name, "n_runs": int(table.num_rows), "axes": list(spec.axes), "cell_axes": axes,
               "offset_tol_pct": float(offset_tol_pct), "units": units, "per_label": _columns(per_label),
               "cells": _columns(cells) if show_cells else None,
               "marginals": {a: _columns(s) for a, s in marginals.items()}, "figures": rel}
    text = json.dumps(to_jsonable(summary), indent=1, allow_nan=False) + "\n"
    replace_atomically(out / "summary.json", lambda p: Path(p).write_text(text))
    md = _markdown(summary, per_label, cells if show_cells else None, marginals, axes, offset_tol_pct)
    replace_atomically(out / "summary.md", lambda p: Path(p).write_text(md))
    return out / "summary.md"


def _columns(stats: Mapping[str, np.ndarray]) -> dict[str, list]:
    return {k: np.asarray(v).tolist() for k, v in stats.items()}


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table and the blank line after it (``|`` in a cell escaped)."""
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head),
            *("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows), ""]


def _markdown(summary: dict, per_label: dict, cells: dict | None, marginals: dict, axes: list[str],
              tol: float) -> str:
    swept = ", ".join(with_unit(a) for a in summary["axes"]) or "none"
    lines = [f"# Sweep summary: {summary['name']}", "",
             f"{summary['n_runs']} runs; swept axes: {swept}. A run succeeds when its mean relative error over "
             f"the last 5 h is below {tol:g} % (abs. offset_pct < {tol:g} %) and it does not wash out.", "",
             "## Per controller", "", *_table(_LABEL_HEAD, _rows(per_label, _LABEL_COLS))]
    if cells is not None and axes:
        lines += ["## Per cell (" + " x ".join(["label", *axes]) + ")", "",
                  *_table(["label", *map(with_unit, axes), *_CELL_HEAD],
                          _rows(cells, [("label", "", 1), *((a, "g", 1) for a in axes), *_CELL_COLS]))]
    for a, stats in marginals.items():
        lines += [f"## Marginal over {a} (all other axes pooled)", "",
                  *_table(["label", with_unit(a), *_CELL_HEAD], _rows(stats, [("label", "", 1), (a, "g", 1),
                                                                           *_CELL_COLS]))]
    if summary["figures"]:
        lines += ["## Figures", "", *(f"- [{Path(f).name}]({f})" for f in summary["figures"]), ""]
    return "\n".join(lines)


__all__ = ["BINS", "MAX_CELL_ROWS", "MAX_LEVELS", "STATS", "STAT_UNITS", "axis_unit", "binned", "cell_axes",
           "cell_stats", "group_columns", "group_rows", "robustness_region", "with_unit", "write_summary"]
