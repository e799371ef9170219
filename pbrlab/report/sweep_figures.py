"""Figures of a sweep: offset against a swept parameter, success maps, metric distributions.

:func:`draw_summary_figures` draws those that suit a finished sweep beside its summary and lists
them there; ``pbrlab sweep`` calls it after :func:`pbrlab.sweep.runner.run_sweep`, which writes
only data and text.

Drawn with matplotlib's object API (no pyplot, no global state), as :mod:`pbrlab.report.figures`;
matplotlib is imported only when a figure is drawn. The statistics come from
:func:`pbrlab.sweep.summary.cell_stats`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from ..sweep.summary import (
    MAX_LEVELS,
    axis_unit,
    binned,
    cell_axes,
    cell_stats,
    group_columns,
    group_rows,
    write_summary,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MAX_PANELS = 12
"""Most labels drawn as panels of one figure (the first ones, in table order)."""

HEATMAP_VALUES = {
    "success": ("success", "success fraction [-]", "viridis"),
    "abs_offset": ("abs_offset_pct_mean", "mean |offset| [%]", "magma_r"),
    "IAE": ("IAE_mean", "mean IAE [kg m$^{-3}$ h]", "cividis"),
}
"""Values :func:`heatmap` draws: key -> (column of cell_stats, colour-bar label, colour map)."""


def _figure(figsize: tuple[float, float]) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _tex(unit: str) -> str:
    """``h^-1`` -> ``h$^{-1}$`` for matplotlib's mathtext."""
    return re.sub(r"\^(-?\d+)", r"$^{\1}$", unit)


def label_of(name: str) -> str:
    """Axis label of a column with its unit, e.g. ``model.mu0 [h$^{-1}$]``."""
    unit = axis_unit(name)
    return f"{name} [{_tex(unit)}]" if unit else name


def _labels(values: np.ndarray) -> list[str]:
    return list(dict.fromkeys(np.asarray(values).tolist()))


def _panels(n: int, width: float, height: float, **kw):
    """A figure of ``n`` panels, at most 3 a row, and its axes (n of them, row-major)."""
    ncols = max(1, min(n, 3))
    nrows = max(1, math.ceil(n / ncols))
    fig = _figure((width * ncols + 1.0, height * nrows + 0.8))
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, list(axes[:n])


def _check_groups(stats: Mapping[str, np.ndarray], wanted: Sequence[str]) -> None:
    have = group_columns(stats)
    if set(have) != set(wanted):
        raise ValueError(f"need cell_stats grouped by {list(wanted)}, got {have}; "
                         f"regroup with cell_stats(table, {list(wanted)})")


def offset_vs_param(stats: Mapping[str, np.ndarray], param: str, *, split: str | None = None) -> Figure:
    """Offset [%] against a swept parameter: one mean line per label with its 5-95 % band.

    Parameters
    ----------
    stats : dict of str to numpy.ndarray
        :func:`~pbrlab.sweep.summary.cell_stats` grouped by ``["label", param]`` (the band then
        spans seeds and every other axis, noise included), or by ``["label", param, split]``.
    param : str
        The swept parameter on the x axis, e.g. ``"model.mu0"`` [h^-1].
    split : str, optional
        A further grouping column drawn as separate lines (line style per value), e.g. ``"noise"``.
    """
    _check_groups(stats, ["label", param] + ([split] if split else []))
    fig = _figure((7.5, 4.2))
    ax = fig.subplots()
    styles = ["-", "--", ":", "-."]
    levels = np.unique(stats[split]) if split else [None]
    for i, label in enumerate(_labels(stats["label"])):
        for j, level in enumerate(levels):
            m = stats["label"] == label
            if split:
                m &= stats[split] == level
            if not m.any():
                continue
            order = np.argsort(stats[param][m])
            x = stats[param][m][order]
            text = label if not split else f"{label}, {split} = {level:g}"
            ax.plot(x, stats["offset_pct_mean"][m][order], styles[j % 4], marker="o", ms=3, color=f"C{i % 10}",
                    label=text)
            ax.fill_between(x, stats["offset_pct_p5"][m][order], stats["offset_pct_p95"][m][order],
                            color=f"C{i % 10}", alpha=0.15 if split else 0.25, lw=0)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(label_of(param))
    ax.set_ylabel("offset over the last 5 h [%]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2 if len(levels) * len(_labels(stats["label"])) > 6 else 1)
    pooled = "seeds" if split else "seeds and the other axes"
    fig.suptitle(f"Offset against {param}: mean and 5-95 % band over {pooled}")
    return fig


def _edges(v: np.ndarray) -> tuple[np.ndarray, bool]:
    """Cell edges around sorted centres ``v`` (geometric for log-spaced positive values), and whether log."""
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        half = 0.5 * abs(v[0]) if v[0] else 0.5
        return np.array([v[0] - half, v[0] + half]), False
    log = bool(v.size >= 3 and v[0] > 0 and np.allclose(np.diff(np.log(v)), np.log(v[1] / v[0]))
               and not np.allclose(np.diff(v), v[1] - v[0]))
    w = np.log(v) if log else v
    mid = 0.5 * (w[1:] + w[:-1])
    edges = np.concatenate(([2 * w[0] - mid[0]], mid, [2 * w[-1] - mid[-1]]))
    return (np.exp(edges) if log else edges), log


def _outline(ax, mask: np.ndarray, xe: np.ndarray, ye: np.ndarray) -> None:
    """Draw the cell edges between cells in ``mask`` (shape (ny, nx)) and cells out of it, in white."""
    from matplotlib.collections import LineCollection

    j, i = np.nonzero(mask[:, 1:] != mask[:, :-1])  # vertical edges at xe[i + 1]
    segs = [((xe[a + 1], ye[b]), (xe[a + 1], ye[b + 1])) for b, a in zip(j, i)]
    j, i = np.nonzero(mask[1:, :] != mask[:-1, :])  # horizontal edges at ye[j + 1]
    segs += [((xe[a], ye[b + 1]), (xe[a + 1], ye[b + 1])) for b, a in zip(j, i)]
    if segs:
        ax.add_collection(LineCollection(segs, colors="white", linewidths=2.0))


def heatmap(stats: Mapping[str, np.ndarray], x: str, y: str, value: str = "success", *,
            offset_tol_pct: float = 1.0) -> Figure:
    """One map per label of a cell statistic over two swept parameters.

    Parameters
    ----------
    stats : dict of str to numpy.ndarray
        :func:`~pbrlab.sweep.summary.cell_stats` grouped by ``["label", x, y]``.
    x, y : str
        The swept parameters of the horizontal and vertical axes, e.g. ``"model.mu0"``, ``"noise"``.
    value : str
        ``"success"`` (fraction of runs with |offset| < tol and no washout), ``"abs_offset"``
        (mean |offset| [%]), ``"IAE"`` (mean IAE [kg m^-3 h]) or any column of :data:`STATS`.
    offset_tol_pct : float
        The tolerance [%] the success fraction was computed with (for the title). With
        ``value="success"`` a white line bounds the cells where every run succeeded.
    """
    _check_groups(stats, ["label", x, y])
    column, bar, cmap = HEATMAP_VALUES.get(value, (value, value, "viridis"))
    if column not in stats:
        raise ValueError(f"unknown value {value!r}; use one of {', '.join(HEATMAP_VALUES)} or a cell_stats column")
    xv, ix = np.unique(stats[x], return_inverse=True)
    yv, iy = np.unique(stats[y], return_inverse=True)
    (xe, xlog), (ye, ylog) = _edges(xv), _edges(yv)
    labels = _labels(stats["label"])
    fig, axes = _panels(min(len(labels), MAX_PANELS), 4.0, 3.3, sharex=True, sharey=True)
    data = np.asarray(stats[column], dtype=float)
    finite = data[np.isfinite(data)]
    vmin, vmax = (0.0, 1.0) if column == "success" else (
        (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
    mesh = None
    for k, (ax, label) in enumerate(zip(axes, labels)):
        m = stats["label"] == label
        grid = np.full((yv.size, xv.size), np.nan)
        grid[iy[m], ix[m]] = data[m]
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(grid), cmap=cmap, vmin=vmin, vmax=vmax, shading="flat")
        if column == "success":
            _outline(ax, grid == 1.0, xe, ye)
        ax.set_xscale("log" if xlog else "linear")
        ax.set_yscale("log" if ylog else "linear")
        ax.set_title(label, fontsize=10)
        if k % 3 == 0:
            ax.set_ylabel(label_of(y))
        if k >= len(axes) - 3:
            ax.set_xlabel(label_of(x))
    fig.colorbar(mesh, ax=axes, label=bar)
    title = f"{bar.split(' [')[0].capitalize()} over {x} and {y}"
    if column == "success":
        title += (f"\n(|offset| < {offset_tol_pct:g} % over the last 5 h, no washout; "
                  "white line: edge of the cells where every run succeeds)")
    if len(labels) > MAX_PANELS:
        title += f" - first {MAX_PANELS} of {len(labels)} labels"
    fig.suptitle(title, fontsize=10)
    return fig


def distributions(table: pa.Table, metric: str = "offset_pct", *, bins: int = 40) -> Figure:
    """Histogram of one metric per label (shared bins; far outliers are drawn in the end bins).

    Parameters
    ----------
    table : pyarrow.Table
        One row per run, with ``label`` and ``metric``.
    metric : str
        A metric of :data:`pbrlab.batch.METRICS`, e.g. ``"offset_pct"`` [%] or ``"IAE"`` [kg m^-3 h].
    bins : int
        Number of bins.
    """
    from ..batch import METRICS

    code, keys = group_rows(table, ["label"])
    labels = keys["label"].tolist()
    x = np.asarray(table.column(metric).to_numpy(zero_copy_only=False), dtype=float)
    ok = np.isfinite(x)
    unit = METRICS.get(metric, "")
    lo, hi = (float(x[ok].min()), float(x[ok].max())) if ok.any() else (0.0, 1.0)
    p_lo, p_hi = np.percentile(x[ok], [0.5, 99.5]) if ok.any() else (lo, hi)
    if hi - lo > 3.0 * (p_hi - p_lo) > 0:  # far outliers (washouts): clip them into the end bins
        lo, hi = float(p_lo), float(p_hi)
    if hi <= lo:
        lo, hi = lo - 0.5 * (abs(lo) or 1.0), hi + 0.5 * (abs(hi) or 1.0)
    edges = np.linspace(lo, hi, bins + 1)
    clipped = int(((x[ok] < lo) | (x[ok] > hi)).sum())
    fig, axes = _panels(min(len(labels), MAX_PANELS), 3.6, 2.6, sharex=True)
    for k, (ax, name) in enumerate(zip(axes, labels)):
        v = x[(code == k) & ok]
        ax.hist(np.clip(v, lo, hi), bins=edges, color=f"C{k % 10}")
        if lo < 0 < hi:
            ax.axvline(0.0, color="k", lw=0.8)
        ax.set_title(f"{name} ({v.size} runs)", fontsize=10)
        ax.set_xlabel(f"{metric} [{_tex(unit)}]" if unit else metric)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    title = f"Distribution of {metric} per controller"
    if clipped:
        title += f" ({clipped} far outliers drawn in the end bins)"
    if (~ok).any():
        title += f"; {int((~ok).sum())} non-finite left out"
    fig.suptitle(title, fontsize=10)
    return fig


def _numeric(table: pa.Table, name: str) -> bool:
    t = table.schema.field(name).type
    return pa.types.is_floating(t) or pa.types.is_integer(t)


def _slug(text: str) -> str:
    return re.sub(r"[^\w-]+", "_", text).strip("_")


def draw_sweep_figures(table: pa.Table, stats: Mapping[str, np.ndarray] | None, axes: Sequence[str],
                       out_dir: str | Path, *, offset_tol_pct: float = 1.0) -> list[Path]:
    """Draw the figures that suit the swept axes into ``out_dir`` (PNG); return their paths.

    Offset against ``model.mu0`` (else the first numeric axis), maps of the success share, the
    mean |offset| and the mean IAE over the first two numeric axes if there are two, and the
    distribution of the offset always.

    Parameters
    ----------
    table : pyarrow.Table
        All runs of the sweep.
    stats : dict of str to numpy.ndarray, optional
        A :func:`~pbrlab.sweep.summary.cell_stats` result; used where its grouping is the one a
        figure needs, otherwise the figure's statistics are computed from ``table``.
    axes : sequence of str
        The swept columns to consider, in order.
    out_dir : str or Path
        Folder of the figures, created if needed; files are replaced atomically.
    offset_tol_pct : float
        Success threshold on |offset_pct| [%].
    """
    from .figures import save

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    numeric = [a for a in axes if a in table.column_names and _numeric(table, a)]

    def grouped(keys: list[str]) -> Mapping[str, np.ndarray]:
        if stats is not None and group_columns(stats) == keys:
            return stats
        t = table
        for k in keys[1:]:
            t = binned(t, k, max_levels=MAX_LEVELS)
        return cell_stats(t, keys, offset_tol_pct=offset_tol_pct)

    figs: list[tuple[str, Figure]] = []
    param = "model.mu0" if "model.mu0" in numeric else (numeric[0] if numeric else None)
    if param is not None:
        figs.append((f"offset_vs_{_slug(param)}.png", offset_vs_param(grouped(["label", param]), param)))
    if len(numeric) >= 2:
        x, y = numeric[:2]
        cells = grouped(["label", x, y])
        for value in ("success", "abs_offset", "IAE"):
            figs.append((f"{value}_{_slug(x)}_{_slug(y)}.png",
                         heatmap(cells, x, y, value, offset_tol_pct=offset_tol_pct)))
    figs.append(("distribution_offset_pct.png", distributions(table, "offset_pct")))
    paths = []
    for name, fig in figs:
        save(fig, out_dir / name)
        paths.append(out_dir / name)
    return paths


def draw_summary_figures(table: pa.Table, spec: Any, out: str | Path, *, offset_tol_pct: float = 1.0) -> list[Path]:
    """Draw the figures of a finished sweep into ``out/figures`` and list them in its summary.

    The figures are those of :func:`draw_sweep_figures` over the axes that vary within a label
    (:func:`pbrlab.sweep.summary.cell_axes`); ``summary.md`` and ``summary.json`` are then
    rewritten by :func:`pbrlab.sweep.summary.write_summary` with their paths. A sweep without
    runs gets no figures.

    Parameters
    ----------
    table : pyarrow.Table
        All runs of the sweep (``SweepResult.table``).
    spec : SweepSpec
        The sweep; its ``name`` and ``axes`` are used.
    out : str or Path
        The sweep's output folder.
    offset_tol_pct : float
        Success threshold on |offset_pct| [%].

    Returns
    -------
    list of Path
        The figures drawn, in the order listed.
    """
    out = Path(out)
    if not table.num_rows:
        return []
    axes = cell_axes(table, list(spec.axes))
    paths = draw_sweep_figures(table, None, axes, out / "figures", offset_tol_pct=offset_tol_pct)
    write_summary(table, spec, out, offset_tol_pct=offset_tol_pct, figures=[p.relative_to(out) for p in paths])
    return paths


__all__ = ["HEATMAP_VALUES", "MAX_PANELS", "distributions", "draw_summary_figures", "draw_sweep_figures", "heatmap",
           "label_of", "offset_vs_param"]
