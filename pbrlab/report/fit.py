"""``pbrlab fit`` rendered: the summary table, the figures of data against fit, of each profile and of the
residuals, and the page (``fit.md`` and ``fit.html`` from one source), all written into one output folder made
whole by :func:`pbrlab.io.output_dir` (``summary.json``, ``model.toml``, ``fit.png``, ``profiles.png``,
``residuals.png``, ``fit.md``, ``fit.html``).

The fit is computed by :func:`pbrlab.fit.estimate.fit`; here it is only drawn and written. A parameter whose
profile does not close within its bounds is "not identifiable": it gets no interval, in the table, the page,
the summary and the model file alike.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..fit.data import DataFile
from ..fit.experiment import Experiment
from ..fit.result import FitResult
from ..io import check_output_dir, output_dir, write_json
from ..modelfile import ModelFile, write_model
from .document import Document
from .figures import save

NOT_IDENTIFIABLE = "not identifiable"
"""What the table says where a profile does not close within the bounds (no interval is given)."""

PROFILE_FAILED = "profile failed"
"""What the table says where a side of the profile could not be computed (the re-optimization failed): no
interval, and no claim on identifiability."""

AT_BOUND = "at its {} bound"
"""What the table says of a parameter whose estimate sits on a bound (``{}``: lower or upper): no interval, no
claim on identifiability, and every other interval conditional on that bound (:attr:`FitResult.note`)."""

NOT_PROFILED = "no profile computed"
"""What the table says of a parameter whose profile was not computed (``profiles=False``)."""

RIDGE = 0.9
"""|correlation| from which the page names a pair of parameters as a ridge (known only through a combination)."""

FILES = ("summary.json", "model.toml", "fit.png", "profiles.png", "residuals.png", "fit.md", "fit.html")
"""What :func:`write_fit` writes (``profiles.png`` only where profiles were computed)."""


def unit(result: FitResult, name: str) -> str:
    """The unit of a fitted parameter: its field's metadata (``-`` where dimensionless)."""
    return next(f.metadata["unit"] for f in dataclasses.fields(result.params) if f.name == name)


def summary_rows(result: FitResult) -> list[dict[str, Any]]:
    """One row per fitted parameter: name, value, unit, se and the 95 % profile interval (None: not identifiable).

    Parameters
    ----------
    result : FitResult
        :func:`pbrlab.fit.estimate.fit`'s result.

    Returns
    -------
    list of dict
        Keys ``parameter``, ``value``, ``unit``, ``se`` (natural units, from the Fisher information),
        ``interval`` ([low, high] or None), ``profiled`` (whether its profile was computed) and ``identifiable``;
        what the table prints and ``summary.json`` holds.
    """
    rows = []
    for name in result.names:
        iv = result.intervals.get(name)
        rows.append({"parameter": name, "value": float(result.values[name]), "unit": unit(result, name),
                     "se": float(result.se[name]), "interval": None if iv is None else [float(iv[0]), float(iv[1])],
                     "profiled": name in result.profiles, "identifiable": result.identifiable[name],
                     "sides": list(result.sides.get(name, ())), "at_bound": result.at_bound.get(name)})
    return rows


def fmt(x: float | None) -> str:
    """A number as the table prints it (6 significant digits; ``inf`` an unbounded se, ``n/a`` a nan or None)."""
    return "n/a" if x is None or math.isnan(x) else f"{x:.6g}"


def table(result: FitResult) -> tuple[list[str], list[list[str]]]:
    """The summary table's header and rows as text: the parameters, then sigma and the objective.

    Parameters
    ----------
    result : FitResult
        :func:`pbrlab.fit.estimate.fit`'s result.
    """
    header = ["parameter", "value", "unit", "se", "95 % profile interval"]
    def interval(r: dict[str, Any]) -> str:
        if r["at_bound"] is not None and r["interval"] is None:  # and the other side open: both are said
            return AT_BOUND.format(r["at_bound"]) + (f", {NOT_IDENTIFIABLE}" if r["identifiable"] is False else "")
        if r["interval"] is not None:
            return f"[{fmt(r['interval'][0])}, {fmt(r['interval'][1])}]"
        if not r["profiled"]:
            return NOT_PROFILED
        return PROFILE_FAILED if r["identifiable"] is None else NOT_IDENTIFIABLE

    rows = [[r["parameter"], fmt(r["value"]), r["unit"], fmt(r["se"]), interval(r)] for r in summary_rows(result)]
    rows.append(["sigma", fmt(result.sigma), "-", "", "noise: y = X (1 + sigma eps)"])
    rows.append(["objective", fmt(result.objective), "-", "", "negative log-likelihood at the best fit"])
    return header, rows


def text_table(result: FitResult) -> str:
    """The summary table as aligned text (what ``pbrlab fit`` prints on stdout).

    Parameters
    ----------
    result : FitResult
        :func:`pbrlab.fit.estimate.fit`'s result.
    """
    header, rows = table(result)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines + ([f"note: {result.note}"] if result.note else []))


def ridges(result: FitResult) -> list[tuple[str, str, float]]:
    """The pairs of fitted parameters whose correlation reaches :data:`RIDGE` in magnitude: (a, b, corr).

    Parameters
    ----------
    result : FitResult
        :func:`pbrlab.fit.estimate.fit`'s result.
    """
    c, n = np.asarray(result.corr, dtype=float), result.names
    return [(n[i], n[j], float(c[i, j])) for i in range(len(n)) for j in range(i + 1, len(n))
            if np.isfinite(c[i, j]) and abs(c[i, j]) >= RIDGE]


def fit_figure(result: FitResult, experiments: Sequence[Experiment]) -> Figure:
    """Data against fit: per experiment the samples y and the fit's X (top), D and q0 held (bottom).

    Parameters
    ----------
    result : FitResult
        The fit.
    experiments : sequence of Experiment
        The experiments it was fitted to, in its order.
    """
    n = len(experiments)
    fig = Figure(figsize=(10, 3.6 * n + 0.4), layout="constrained")
    axes = np.asarray(fig.subplots(2 * n, 1, sharex=False, height_ratios=[2, 1] * n)).reshape(n, 2)
    for (top, bottom), e, X in zip(axes, experiments, result.predicted):
        top.plot(e.t[e.good], e.y[e.good], ".", ms=3, color="0.35", label="data y")
        top.plot(e.t, X, "-", lw=1.3, color="tab:red", label="fit X")
        if e.X is not None:
            top.plot(e.t, e.X, ":", lw=1.0, color="k", label="true X")
        top.set_ylabel("X [kg m$^{-3}$]")
        top.set_title(e.name, fontsize=9)
        top.legend(fontsize=8)
        bottom.step(e.t, np.append(e.D, e.D[-1]), where="post", color="tab:blue")
        bottom.set_ylabel("D [h$^{-1}$]", color="tab:blue")
        light = bottom.twinx()
        light.step(e.t, np.append(e.q0, e.q0[-1]), where="post", color="tab:orange", lw=0.8)
        light.set_ylabel("q$_0$ [µmol m$^{-2}$ s$^{-1}$]", color="tab:orange")
        bottom.set_xlabel("t [h]")
        for a in (top, bottom):
            a.grid(alpha=0.3)
    fig.suptitle(f"{result.model} model fitted to {n} experiment(s): data and fit")
    return fig


def profile_figure(result: FitResult) -> Figure:
    """The profile of each fitted parameter: profile negative log-likelihood above the best, the 95 % level,
    the interval (or "not identifiable" where the profile does not close within the bounds).

    Parameters
    ----------
    result : FitResult
        The fit (its ``profiles``; a parameter without one is drawn as an empty panel saying so).
    """
    p = len(result.names)
    cols = min(p, 3)
    rows = -(-p // cols)
    fig = Figure(figsize=(3.6 * cols, 3.0 * rows + 0.4), layout="constrained")
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False)).ravel()
    level = result.threshold  # the rise above the best that bounds a 95 % interval
    for ax, name in zip(axes, result.names):
        grid, nll = result.profiles.get(name, (np.array([]), np.array([])))
        if len(grid):
            ax.plot(grid, np.asarray(nll) - result.objective, "o-", ms=3)
            g = np.asarray(grid, dtype=float)
            if np.all(g > 0) and g.max() > 10.0 * g.min():  # log where the profile spans over a decade
                ax.set_xscale("log")
            else:
                ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.axhline(level, color="k", ls="--", lw=0.8, label="95 % (chi2(1) / 2)")
        ax.axvline(result.values[name], color="tab:red", lw=0.8, label="best fit")
        iv = result.intervals.get(name)
        if iv is not None:
            ax.axvspan(iv[0], iv[1], color="tab:green", alpha=0.15, label="95 % interval")
        else:
            said = (AT_BOUND.format(result.at_bound[name]) if name in result.at_bound else
                    NOT_IDENTIFIABLE if result.identifiable[name] is False else PROFILE_FAILED)
            ax.text(0.5, 0.9, said if len(grid) else "no profile", transform=ax.transAxes,
                    ha="center", color="tab:red")
        ax.set_xlabel(f"{name} [{unit(result, name)}]")
        ax.set_ylabel("profile NLL - best")
        ax.grid(alpha=0.3)
    for ax in axes[p:]:
        ax.axis("off")
    axes[0].legend(fontsize=7)
    fig.suptitle("profile likelihood of each fitted parameter")
    return fig


def residual_figure(result: FitResult, experiments: Sequence[Experiment]) -> Figure:
    """Normalized residuals against t per experiment (left) and their autocorrelation, lags 0..20, with the
    ±1.96 / sqrt(N) band of white noise (right).

    Parameters
    ----------
    result : FitResult
        The fit (``residuals``, ``autocorrelation``).
    experiments : sequence of Experiment
        The experiments, in its order.
    """
    n = len(experiments)
    fig = Figure(figsize=(10, 2.6 * n + 0.4), layout="constrained")
    axes = np.asarray(fig.subplots(n, 2, squeeze=False, width_ratios=[2, 1]))
    for (left, right), e, r, ac in zip(axes, experiments, result.residuals, result.autocorrelation):
        left.plot(e.t, r, ".", ms=3)
        left.axhline(0.0, color="k", lw=0.8)
        for s in (-2.0, 2.0):
            left.axhline(s, color="k", ls=":", lw=0.8)
        left.set_ylabel("normalized residual")
        left.set_xlabel("t [h]")
        left.set_title(e.name, fontsize=9)
        lags = np.arange(len(ac))
        right.bar(lags, ac, width=0.6)
        band = 1.96 / math.sqrt(max(int(np.count_nonzero(np.isfinite(r))), 1))
        right.axhspan(-band, band, color="0.85", zorder=0)
        right.set_xlabel("lag [samples]")
        right.set_ylabel("autocorrelation")
        for a in (left, right):
            a.grid(alpha=0.3)
    fig.suptitle("residual diagnostics: normalized residuals and their autocorrelation")
    return fig


def fit_document(result: FitResult, experiments: Sequence[Experiment], data: Sequence[dict[str, Any]]) -> Document:
    """The page of a fit (Markdown and HTML from one source).

    Parameters
    ----------
    result : FitResult
        The fit.
    experiments : sequence of Experiment
        The experiments, in its order.
    data : sequence of dict
        Per data file: ``file``, ``sha256``, ``samples`` (good ones), ``Ts`` [h], ``hours`` [h].
    """
    doc = Document(f"pbrlab fit: the {result.model} model's {', '.join(result.names)} from {len(data)} experiment(s)")
    doc.para("Maximum likelihood under multiplicative noise, y = X (1 + sigma eps), eps ~ N(0, 1), sigma estimated "
             "with the parameters and the initial state of each experiment; positive parameters in log coordinates; "
             f"{len(result.starts)} starting point(s), the best kept. Standard errors from the Fisher information; "
             "95 % intervals from the profile likelihood (chi2(1) level). A parameter whose profile does not close "
             f"within its bounds is **{NOT_IDENTIFIABLE}** from this data and gets no interval.")
    doc.heading("Parameters")
    doc.table(*table(result))
    if result.note:
        doc.para(f"**Note**: {result.note}.")
    doc.heading("Data")
    doc.table(["file", "good samples", "Ts [h]", "length [h]", "X0 fitted [kg m^-3]", "sha256"],
              [[d["file"], d["samples"], fmt(d["Ts"]), fmt(d["hours"]), fmt(x0), f"`{d['sha256'][:16]}`"]
               for d, x0 in zip(data, result.X0)])
    doc.image("fit.png", "Data against the fit, with the inputs D and q0 held over each interval")
    doc.heading("Uncertainty and identifiability")
    names = list(result.names)
    corr = np.asarray(result.corr, dtype=float)
    doc.table(["correlation", *names], [[a, *("n/a" if np.isnan(corr[i, j]) else f"{corr[i, j]:+.3f}"
                                              for j in range(len(names)))] for i, a in enumerate(names)])
    pairs = ridges(result)
    if pairs:
        doc.para("Strong correlations: " + "; ".join(f"{a} and {b} ({c:+.3f})" for a, b, c in pairs)
                 + ". Their joint confidence region is a thin ridge: this data determines a combination of them "
                 "far better than each alone, and the single intervals do not show that ridge.")
    lost = [n for n in names if n in result.profiles and result.identifiable[n] is False]
    failed = [n for n in names if n in result.profiles and result.identifiable[n] is None
              and n not in result.at_bound]
    if failed:
        doc.para(f"{', '.join(failed)}: {PROFILE_FAILED} (the re-optimization at a profile point did not converge "
                 "on a side, so the profile is unknown beyond its last point): no interval, and no claim that the "
                 "parameter is not identifiable.")
    if lost:
        doc.para(f"{', '.join(lost)}: {NOT_IDENTIFIABLE} (the profile stays below the 95 % level up to a bound "
                 f"{', '.join(f'{n} in [{fmt(result.bounds[n][0])}, {fmt(result.bounds[n][1])}]' for n in lost)}).")
    if result.profiles:
        doc.image("profiles.png", "Profile likelihood of each parameter against the 95 % level")
    else:
        doc.para(f"Profiles not computed: {NOT_PROFILED}, no intervals; identifiability read from the standard "
                 "errors alone (an infinite one: an unidentified direction of the Fisher information).")
    doc.heading("Residuals")
    doc.para("Normalized residuals (y / X_fit - 1) / sigma should look like white noise of unit variance: no trend, "
             "autocorrelation inside the band beyond lag 0.")
    doc.image("residuals.png", "Normalized residuals and their autocorrelation")
    doc.heading("Starts")
    doc.table(["start", "objective", *names],
              [[i + 1, fmt(obj), *(fmt(v[n]) for n in names)] for i, (obj, v) in enumerate(result.starts)])
    return doc


def data_rows(files: Sequence[DataFile]) -> list[dict[str, Any]]:
    """Per data file: its base name, the path as given, the sha256 taken when it was read, the good samples, Ts [h]
    and length [h] of its experiment.

    Parameters
    ----------
    files : sequence of DataFile
        The data as :func:`pbrlab.fit.data.read_data` read it.
    """
    return [{"file": f.experiment.name, "path": f.path, "sha256": f.sha256,
             "samples": int(np.count_nonzero(f.experiment.good)), "Ts": f.experiment.Ts,
             "hours": f.experiment.n * f.experiment.Ts} for f in files]


def model_file(result: FitResult, data: Sequence[dict[str, Any]]) -> ModelFile:
    """The model file of a fit (:meth:`FitResult.model_file`'s mapping), with the data files' sha256 added.

    Parameters
    ----------
    result : FitResult
        :func:`pbrlab.fit.estimate.fit`'s result.
    data : sequence of dict
        Per data file (:func:`data_rows`): ``file`` (the base name), ``path`` (as given) and ``sha256`` are recorded.
    """
    m = result.model_file()
    fit = {**m["fit"], "data": [d["file"] for d in data], "paths": [d["path"] for d in data],
           "sha256": [d["sha256"] for d in data]}
    return ModelFile(m["model"], result.params, intervals=m["intervals"], fit=fit)


def write_fit(out: str | Path, result: FitResult, files: Sequence[DataFile]) -> Path:
    """Write a fit's files (:data:`FILES`) into the folder ``out``, whole or not at all; return ``out``.

    Parameters
    ----------
    out : str or Path
        The output folder: absent, empty or an earlier pbrlab output (replaced whole).
    result : FitResult
        The fit.
    files : sequence of DataFile
        Its data, in its order (:func:`pbrlab.fit.data.read_data`: the experiments, and for the provenance the
        paths and the sha256 taken when they were read).
    """
    out = check_output_dir(out)
    experiments = [f.experiment for f in files]
    data = data_rows(files)
    mf = model_file(result, data)
    with output_dir(out) as tmp:
        summary = {"summary": summary_rows(result), "sigma": float(result.sigma),
                   "objective": float(result.objective), "data": data, "fit": result.to_dict()}
        write_json(summary, tmp / "summary.json")
        write_model(tmp / "model.toml", mf)
        save(fit_figure(result, experiments), tmp / "fit.png")
        if result.profiles:
            save(profile_figure(result), tmp / "profiles.png")
        save(residual_figure(result, experiments), tmp / "residuals.png")
        doc = fit_document(result, experiments, data)
        (tmp / "fit.md").write_text(doc.markdown())
        (tmp / "fit.html").write_text(doc.html())
    return Path(out)


__all__ = ["AT_BOUND", "FILES", "NOT_IDENTIFIABLE", "NOT_PROFILED", "PROFILE_FAILED",
           "fit_document", "fit_figure", "model_file", "profile_figure",
           "residual_figure", "ridges", "summary_rows", "table", "text_table", "write_fit"]
