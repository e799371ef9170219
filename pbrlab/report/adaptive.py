"""``pbrlab study adaptive``: the adaptive study rendered (figures, ``adaptive.md``, ``.html``, ``.json``, ``.csv``).

The study is computed by :func:`pbrlab.study.adaptive.run_adaptive`; here it is drawn (matplotlib's object API)
and written, all into one output folder made whole by :func:`pbrlab.io.output_dir`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io import check_output_dir, output_dir
from ..models import TakacheModel
from ..study.adaptive import (
    GOAL_ADAPTIVE,
    GOAL_OPTIMIZER,
    GOAL_WORST_SEED,
    TIE,
    AdaptiveSettings,
    AdaptiveStudy,
    run_adaptive,
)
from .document import Document
from .figures import save

CSV_COLUMNS = ("controller", "group", "case", "optimum", "runs", "share_mean", "share_sd", "share_min", "share_max",
               "TV_mean", "TV_sd", "washouts", "X_min", "vs_mpc_mean", "vs_mpc_min", "goal", "run")
"""Columns of ``adaptive.csv``, one row per controller (shares as fractions, TV [h^-1], gains [points], issue 18's
goal met where it sets one)."""
_COLORS = {"paper's model-based law": "tab:orange", "iP": "tab:green", "perfect knowledge": "tab:gray",
           "economic MPC": "tab:blue", "adaptive MPC": "tab:purple", "model-free optimizer": "tab:red"}


def share_figure(st: AdaptiveStudy) -> Figure:
    """Every controller's share of its optimum (bars, mean ± sd over seeds): the ``daylight`` case against the
    dynamic optimum above, the optimizer's days against the periodic optimum per day below.

    Parameters
    ----------
    st : AdaptiveStudy
        The study, computed (:func:`pbrlab.study.adaptive.run_adaptive`).
    """
    parts = [[r for r in st.rows if r["optimum"] == o] for o in ("dynamic", "periodic")]
    fig = Figure(figsize=(10, 0.32 * len(st.rows) + 2.2), layout="constrained")
    axes = fig.subplots(2, 1, gridspec_kw={"height_ratios": [max(1, len(p)) for p in parts]})
    for ax, rows, what in zip(axes, parts, ("the dynamic optimum", "the periodic optimum per day")):
        names = [r["controller"] for r in rows]
        ax.barh(names, [100 * r["share_mean"] for r in rows], xerr=[100 * r["share_sd"] for r in rows],
                color=[_COLORS.get(r["group"], "tab:blue") for r in rows])
        ax.invert_yaxis()
        lo = min((100 * r["share_mean"] for r in rows), default=0.0)
        ax.set_xlim(max(0.0, lo - 5), 101)
        ax.axvline(100, color="k", lw=0.8)
        ax.grid(alpha=0.3, axis="x")
        ax.set_title(f"{rows[0]['case'] if rows else ''}: share of {what} [%]", fontsize=10)
        ax.tick_params(axis="y", labelsize=8)
    fig.suptitle(f"Net production of each controller, {100 * st.settings.noise:g} % noise, "
                 f"{st.settings.seeds} seeds (mean ± sd)")
    return fig


SHOWN = ("dynamic optimum", "greedy follower", "iP, attainable reference", "model-based, mu0=0.14",
         "MPC, simplified mu0=0.14", "adaptive MPC, simplified mu0=0.14")
"""The controllers of :func:`trajectory_figure` (those the study ran)."""


def trajectory_figure(st: AdaptiveStudy) -> Figure:
    """X(t) and D(t) of seed 0 for the controllers of :data:`SHOWN` on the ``daylight`` case.

    Parameters
    ----------
    st : AdaptiveStudy
        The study, computed (:func:`pbrlab.study.adaptive.run_adaptive`).
    """
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.subplots(2, 1, sharex=True)
    for name in (n for n in SHOWN if n in st.trajectories):
        t, X, D = st.trajectories[name]
        ax[0].plot(t, X, lw=1.0, label=name)
        ax[1].step(t[:-1], D, where="post", lw=1.0, label=name)
    ax[0].set_ylabel("X [kg m$^{-3}$]")
    ax[1].set_ylabel("D [h$^{-1}$]")
    ax[1].set_xlabel("t [h]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(f"daylight, seed 0, {100 * st.settings.noise:g} % noise: biomass and pump")
    return fig


def estimates_figure(st: AdaptiveStudy) -> Figure:
    """The adaptive MPC's parameter estimates over time (seed 0), one panel per parameter, one line per model
    error; Table 1's value (the plant's) dashed where the parameter is the plant's.

    Parameters
    ----------
    st : AdaptiveStudy
        The study, computed, with its adaptive rows.
    """
    names = sorted({n[4:] for tr in st.estimates.values() for n in tr if n.startswith("est_")})
    fig = Figure(figsize=(10, 2.4 * max(1, (len(names) + 1) // 2) + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(max(1, (len(names) + 1) // 2), 2 if len(names) > 1 else 1, squeeze=False))
    truth = vars(TakacheModel().params)
    for ax, name in zip(axes.ravel(), names):
        for label, tr in st.estimates.items():
            if f"est_{name}" in tr:
                ax.plot(tr["t"], tr[f"est_{name}"], lw=1.2, label=label)
        kinds = {label.split()[0] for label, tr in st.estimates.items() if f"est_{name}" in tr}
        if "Takache" in kinds and name in truth:
            ax.axhline(truth[name], color="k", ls="--", lw=0.8, label="plant (Table 1)")
        ax.set_ylabel(name)
        ax.set_xlabel("t [h]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    fig.suptitle("Adaptive MPC: the estimated parameters (seed 0), model units")
    return fig


SMOKE = "--fast smoke run: goals not judged"
"""What the page, the .csv (column ``run``, and ``goal``) and the .json (``run``) say of a ``--fast`` run."""


def _spread(mean: float, sd: float, runs: int, fmt: str = ".2f") -> str:
    """mean ± sd, or "mean (n = 1)": the sd of one run is undefined."""
    return f"{mean:{fmt}} ± {sd:{fmt}}" if runs > 1 else f"{mean:{fmt}} (n = 1)"


def _pct(r: dict) -> str:
    return _spread(100 * r["share_mean"], 100 * r["share_sd"], r["runs"])


def _goal(g: bool | None) -> str:
    return "not judged (--fast)" if g is None else "met" if g else "not met"


def _points(x: float) -> str:
    return f"{0.0 if abs(x) < 0.005 else x:+.2f}"  # no "-0.00"


def adaptive_document(st: AdaptiveStudy, figs: dict[str, str]) -> Document:
    """The page of the study (Markdown and HTML from one source).

    Parameters
    ----------
    st : AdaptiveStudy
        The study.
    figs : dict of str to str
        Figure paths relative to the page, by role (``shares``, ``trajectories``, and ``estimates`` with the
        adaptive rows).
    """
    s, opt = st.settings, st.optimum
    doc = Document("pbrlab study adaptive: reaching the optimum without the right model")
    if s.smoke:
        doc.para(f"**This is a `--fast` smoke run: its goals are not judged.** Its {opt.t[-1] - opt.t[0]:g} h case "
                 "is degenerate (the optimum barely moves the pump, several rows reach 100 %); run without "
                 "`--fast` for figures to judge.")
    doc.para(f"Closed loops on `daylight` under {100 * s.noise:g} % measurement noise, seeds 0..{s.seeds - 1}, "
             f"Ts = {s.Ts:g} h. Net production = harvest + X(T) - X(0), the RK4 quadrature of the Table 1 plant "
             f"under the D applied. Each share is of the optimum on the same case: the **dynamic optimum** of net "
             f"production ({opt.net:.5f} kg m^-3 over {opt.t[-1] - opt.t[0]:g} h, IPOPT) for the rows on that case, "
             f"the **periodic optimum per day** ({st.periodic_per_day:.6f} kg m^-3 d^-1, the 24 h periodic regime) "
             f"for the rows on {s.es_days} days counted from day {s.es_first}. Mean ± sample standard deviation "
             "over seeds (ddof = 1); the perfect-knowledge rows are one noise-free run.")
    doc.image(figs["shares"], "Share of the optimum per controller (mean ± sd over seeds)")
    doc.heading("Shares of the optimum")
    doc.table(["controller", "case", "optimum", "runs", "share [%] mean ± sd", "min..max [%]", "washouts",
               "lowest X, t > 0 [kg m^-3]"],
              [[r["controller"], r["case"], r["optimum"], r["runs"], _pct(r),
                f"{100 * r['share_min']:.2f}..{100 * r['share_max']:.2f}", r["washouts"], f"{r['X_min']:.4f}"]
               for r in st.rows])
    doc.image(figs["trajectories"], "X(t) and D(t) of seed 0: the optimum, the greedy follower, the iP at the "
              "attainable reference, the paper's law and the MPCs with the simplified model at mu0 = 0.14")
    doc.heading("The adaptive MPC against the MPC of the same wrong model")
    ad = [r for r in st.rows if r["group"] == "adaptive MPC"]
    if st.adaptive is not None:
        doc.para(f"Adaptive MPC rows {st.adaptive}; merge the adaptive MPC (issue 18 item 1) and run again.")
    else:
        doc.para(f"`AdaptiveMPC` (its default parameters to adapt) with the MPC's settings: {s.horizon:g} h horizon, "
                 f"re-solved every {s.every} samples. Gain = its share minus the MPC's, seed by seed (same model "
                 "error, same noise) [points of %]. Final estimates: mean ± sd over seeds at the end of the run. "
                 f"Issue 18's goal: >= {100 * GOAL_ADAPTIVE:g} % of the optimum, a mean gain >= 0 (above "
                 f"-{TIE:g}: the solvers' tolerance), no seed more "
                 f"than {-GOAL_WORST_SEED:g} point below the MPC, no washout, the MPC's own move (D_raw) in the "
                 "bounds.")
        doc.table(["model error", "adaptive [%]", "MPC [%]", "gain mean [points]", "gain worst seed [points]",
                   "D_raw outside bounds", "failed solves", "estimator alarms",
                   f"solve time mean / max [s] (Ts / 4 = {900 * s.Ts:g} s)", "final estimates", "goal"],
                  [[r["model"], _pct(r), _pct(next(m for m in st.rows if m["group"] == "economic MPC"
                                                   and m["model"] == r["model"])),
                    _points(r["vs_mpc_mean"]), _points(r["vs_mpc_min"]), r["D_raw_outside"], r["failures"], r["alarms"],
                    f"{r['solve_time_mean']:.3f} / {r['solve_time_max']:.3f}",
                    ", ".join(f"{k} " + (f"{m:.4g} ± {sd:.2g}" if r["runs"] > 1 else f"{m:.4g} (n = 1)")
                              for k, (m, sd) in r["estimates"].items()),
                    _goal(r["goal"])] for r in ad])
        doc.image(figs["estimates"], "The adaptive MPC's estimated parameters over time (seed 0)")
    doc.heading("Pump movement")
    doc.para("Total variation of D, sum |D_k+1 - D_k| [h^-1] over the run (mean ± sd over seeds), as the "
             "metrics of `pbrlab simulate` count it; the optimum's and the greedy follower's D replayed noise-free.")
    doc.table(["controller", "case", "total variation of D [h^-1]"],
              [[r["controller"], r["case"], _spread(r["TV_mean"], r["TV_sd"], r["runs"], ".3f")] for r in st.rows])
    daily = st.es_daily
    if daily:
        doc.heading("The model-free optimizer, day by day")
        es = next(r for r in st.rows if "goal" in r and r["optimum"] == "periodic")
        doc.para(f"Issue 18's goal, >= {100 * GOAL_OPTIMIZER:g} % of the periodic optimum per day over days "
                 f"{s.es_first}-{s.es_days} (mean over seeds): {_goal(es['goal'])} "
                 f"({_pct(es)} %).")
        labels = list(daily)
        doc.table(["day"] + [f"{k} [% of the periodic optimum, mean]" for k in labels],
                  [[d + 1] + [f"{100 * daily[k][d]:.2f}" for k in labels] for d in range(s.es_days)])
    doc.heading("Timing")
    doc.para(", ".join(f"{k} {v:.1f} s" for k, v in st.seconds.items()) + ".")
    doc.heading("Files")
    doc.para("`adaptive.csv` (one row per controller: shares as fractions, total variation [h^-1], gains "
             "[points]); `adaptive.json` (the settings, the optima, every row, every MPC run's figures and the "
             "optimizer's daily shares); `figures/`.")
    return doc


def write_csv(rows: list[dict], path: Path, smoke: bool = False) -> None:
    """The rows' :data:`CSV_COLUMNS` as CSV (absent figures empty; ``run`` "full" or :data:`SMOKE`).

    Parameters
    ----------
    rows : list of dict
        :attr:`pbrlab.study.adaptive.AdaptiveStudy.rows`.
    path : Path
        The file (written whole; the caller writes into a temporary folder).
    smoke : bool
        A ``--fast`` smoke run (its goals, None, are written "not judged").
    """
    run = SMOKE if smoke else "full"
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, CSV_COLUMNS, restval="", extrasaction="ignore")
        w.writeheader()
        w.writerows({**r, "run": run} | ({"goal": "not judged"} if "goal" in r and r["goal"] is None else {})
                    for r in rows)


def adaptive_main(out: str | Path | None = None, say: Callable[[str], None] = print, *, seeds: int = 20,
                  workers: int = 1, fast: bool = False) -> Path:
    """The ``pbrlab study adaptive`` command: compute, draw and write the study into ``out``; return it.

    Parameters
    ----------
    out : str or Path, optional
        Output folder (default ``results/adaptive``), replaced whole or left untouched.
    say : callable
        Progress lines.
    seeds : int
        Noise seeds per controller (a count, >= 1).
    workers : int
        Processes for the MPC runs (a count, >= 1).
    fast : bool
        The small version of :meth:`pbrlab.study.adaptive.AdaptiveSettings.fast` (short horizons).

    Raises
    ------
    ValueError
        One line: a bad folder or count (the CLI prints it and exits with status 2).
    """
    for name, v in (("seeds", seeds), ("workers", workers)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    if not isinstance(fast, bool):
        raise TypeError(f"fast must be True or False, got {fast!r}")
    out = Path("results/adaptive" if out is None else out)
    check_output_dir(out)
    settings = AdaptiveSettings.fast(seeds) if fast else AdaptiveSettings(seeds=seeds)
    with output_dir(out) as tmp:
        st = run_adaptive(settings, workers=workers, say=say)
        (tmp / "figures").mkdir()
        figs = {"shares": "figures/shares.png", "trajectories": "figures/trajectories.png",
                "estimates": "figures/estimates.png"}
        save(share_figure(st), tmp / figs["shares"])
        save(trajectory_figure(st), tmp / figs["trajectories"])
        if st.adaptive is None:
            save(estimates_figure(st), tmp / figs["estimates"])
        doc = adaptive_document(st, figs)
        (tmp / "adaptive.md").write_text(doc.markdown())
        (tmp / "adaptive.html").write_text(doc.html())
        write_csv(st.rows, tmp / "adaptive.csv", smoke=st.settings.smoke)
        data = {"run": SMOKE if st.settings.smoke else "full", "settings": dataclasses.asdict(st.settings),
                "optimum_net": st.optimum.net,
                "periodic_per_day": st.periodic_per_day, "adaptive": st.adaptive or "ran", "rows": st.rows,
                "runs": st.runs, "es_daily": st.es_daily, "seconds": st.seconds}
        (tmp / "adaptive.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    for r in st.rows:
        say(f"{r['controller']} ({r['case']}): {_pct(r)} % of the {r['optimum']} optimum, TV of D "
            f"{r['TV_mean']:.3f} h^-1, {r['washouts']} washouts")
    if st.adaptive is not None:
        say(f"adaptive MPC {st.adaptive}")
    if st.settings.smoke:
        say(SMOKE)
    say(f"adaptive study in {out}")
    return out


__all__ = ["CSV_COLUMNS", "SHOWN", "SMOKE", "adaptive_document", "adaptive_main", "estimates_figure", "share_figure",
           "trajectory_figure", "write_csv"]
