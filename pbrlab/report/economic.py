"""``pbrlab study economic``: the economic study rendered (figures, ``economic.md``, ``.html`` and ``.json``).

The study is computed by :func:`pbrlab.study.economic.run_economic`; here it is drawn (matplotlib's
object API) and written, all into one output folder made whole by :func:`pbrlab.io.output_dir`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
from matplotlib.figure import Figure

from ..io import check_output_dir, output_dir
from ..modelfile import read_model
from ..study.economic import EconomicStudy, MPCSettings, load_tune, run_economic
from .document import Document
from .figures import save


def optimum_figure(st: EconomicStudy) -> Figure:
    """The optimal D(t) and X(t) against the greedy follower, X*(q0(t)) and the MPC (plant model, seed 0).

    Parameters
    ----------
    st : EconomicStudy
        The study, computed (:func:`pbrlab.study.economic.run_economic`).
    """
    opt, g = st.comparison.optima["net"], st.greedy
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.subplots(2, 1, sharex=True)
    ax[0].plot(g["t"], g["X_star"], "k:", label="X*(q0(t))")
    ax[0].plot(g["t"], g["X"], "--", label="greedy follower")
    ax[0].plot(opt.t, opt.X, "-", label="dynamic optimum")
    ax[1].step(g["t"][:-1], g["D"], "--", where="post", label="greedy follower")
    ax[1].step(opt.t[:-1], opt.D, "-", where="post", label="dynamic optimum")
    tr = st.mpc["trajectories"].get("plant")
    if tr is not None:
        ax[0].plot(tr["t"], tr["X"], "-", lw=0.8, alpha=0.8, label="MPC, plant model, 1 % noise")
        ax[1].step(tr["t"], tr["D"], "-", lw=0.8, alpha=0.8, where="post", label="MPC, plant model, 1 % noise")
    ax[0].set_ylabel("X [kg m$^{-3}$]")
    ax[1].set_ylabel("D [h$^{-1}$]")
    ax[1].set_xlabel("t [h]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("Net production on daylight: the dynamic optimum, the greedy follower of X*(q0(t)), the MPC")
    return fig


def shares(st: EconomicStudy) -> dict[str, tuple[float, float]]:
    """Net production of each policy as a share of the bound int P* dt: (mean, sd over seeds) (dimensionless).

    Parameters
    ----------
    st : EconomicStudy
        The study, computed (:func:`pbrlab.study.economic.run_economic`).
    """
    bound = st.comparison.net["bound"]
    out = {k: (v / bound, 0.0) for k, v in st.comparison.net.items() if k != "bound"}
    for r in st.mpc["rows"]:
        ratio = st.optimum_net / bound
        out[f"MPC, {r['model']}"] = (r["share_mean"] * ratio, r["share_sd"] * ratio)
    return out


def share_figure(st: EconomicStudy) -> Figure:
    """Net production per policy as a share of the bound (bars; MPC: mean ± sd over seeds).

    Parameters
    ----------
    st : EconomicStudy
        The study, computed (:func:`pbrlab.study.economic.run_economic`).
    """
    sh = shares(st)
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    names = list(sh)
    ax.barh(names, [100 * sh[k][0] for k in names], xerr=[100 * sh[k][1] for k in names], color="tab:blue")
    ax.invert_yaxis()
    ax.set_xlabel("net production [% of int P*(q0(t)) dt]")
    lo = min(100 * v[0] for v in sh.values())
    ax.set_xlim(max(0.0, lo - 10), 100)
    ax.grid(alpha=0.3, axis="x")
    fig.suptitle(f"daylight, 50 h: net production per policy (bound {st.comparison.net['bound']:.4f} kg m$^{{-3}}$)")
    return fig


def pareto_figure(tune: dict) -> Figure:
    """The Pareto fronts of a tune: objective against mean pump movement, one line per design, the paper's tuning.

    Parameters
    ----------
    tune : dict
        :func:`pbrlab.study.economic.read_tune` of a finished tune.
    """
    fig = Figure(figsize=(7, 4.2), layout="constrained")
    ax = fig.subplots()
    for label, pts in tune["pareto"].items():
        p = np.array(pts)
        line, = ax.plot(p[:, 0], p[:, 1], "o-", ms=3, label=f"{label}: Pareto front")
        d = next((d for d in tune["designs"] if d["label"] == label), None)
        if d is not None:
            v = d["validation"][0]
            ax.plot([v["TV"]], [v["J"]], "*", ms=12, color=line.get_color(), label=f"{label}: paper (validation)")
    ax.set_xlabel("mean total variation of D per run [h$^{-1}$]")
    ax.set_ylabel(f"{tune['objective']} (1 = paper's tuning)" if tune["objective"] == "IAE" else tune["objective"])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle(f"tune {tune['name']}: tracking error against pump movement")
    return fig


def _f(x: float, spec: str = ".4f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def economic_document(st: EconomicStudy, figs: dict[str, str]) -> Document:
    """The page of the study (Markdown and HTML from one source).

    Parameters
    ----------
    st : EconomicStudy
        The study.
    figs : dict of str to str
        Figure paths relative to the page, by role (``optimum``, ``shares``, ``pareto``).
    """
    c, s = st.comparison, st.settings
    doc = Document("pbrlab study economic: the dynamic optimum, an economic MPC, tuned designs")
    doc.heading("The dynamic optimum of net production (daylight, 50 h, Ts = 0.1 h)")
    doc.para(f"Multiple shooting (CasADi, IPOPT, exact Hessian) on the simulator's RK4-in-ln-X step; cross-checked "
             f"by single shooting with an adjoint gradient and L-BFGS-B from D = 0.1 h^-1 (agreement "
             f"{c.agreement['net']:.1e} relative); replayed through `simulate` to {c.replay_error['net']:.1e}.")
    doc.table(["policy", "net production [kg m^-3]", "share of the bound [%]"],
              [[k, f"{v:.5f}", f"{100 * c.share_of_bound[k]:.2f}"] for k, v in c.net.items()])
    h = cast(dict[str, float], c.structure["hours"])
    arc_gap = cast(Any, c.structure["arc_gap"])
    doc.para(f"Structure of the optimum: {h['D_min']:.1f} h at D_min, {h['D_max']:.1f} h at D_max, {h['arc']:.1f} h "
             f"on a singular arc (median |X - X*| / X* there {arc_gap[0]:.1e}). Best constant X "
             f"{c.best_constant_X:.4f} kg m^-3. Periodic 24 h regime: {c.optima['periodic'].per_day:.4f} "
             f"kg m^-3 d^-1.")
    doc.image(figs["optimum"], "Optimal D(t) and X(t) against the greedy follower and X*(q0(t)), with the MPC")
    doc.heading("Economic MPC in closed loop under noise")
    doc.para(f"`EconomicMPC`: {s.horizon:g} h receding horizon, re-solved every {s.every} samples (Ts = {s.Ts:g} h, "
             f"{s.n_sub} RK4 substep(s) per interval in the prediction), EKF of ln X and an additive bias on mu; "
             f"{100 * s.noise:g} % noise, {s.seeds} seeds per model. Share = net production / the optimum's "
             f"({st.optimum_net:.5f} kg m^-3); sd = sample standard deviation over seeds (ddof = 1). The applied "
             "D is in its bounds by construction (clipped by the MPC and the simulator); the column D_raw counts "
             "the samples where the MPC's own move, before that clip, left the bounds. Min X is over t > 0. "
             "Solve time per solving step (a failed warm start retried cold counts in the same step); a failed "
             "step holds the plan's move or a safe D.")
    doc.table(["model", "share mean [%]", "sd [%]", "min..max [%]", "D_raw outside bounds", "washouts",
               "min X, t > 0 [kg m^-3]", "solves", "cold retries", "failures", "solve time mean / max [s]",
               "Ts [s]"],
              [[r["model"], f"{100 * r['share_mean']:.2f}", f"{100 * r['share_sd']:.2f}",
                f"{100 * r['share_min']:.2f}..{100 * r['share_max']:.2f}", r["D_raw_outside"],
                r["washouts"], f"{r['X_min']:.4f}", r["solves"], r["retries"], r["failures"],
                f"{r['solve_time_mean']:.3f} / {r['solve_time_max']:.3f}", f"{3600 * s.Ts:g}"]
               for r in st.mpc["rows"]])
    doc.image(figs["shares"], "Net production per policy as a share of the bound int P*(q0(t)) dt")
    doc.heading("Tuned designs against the paper's tunings")
    t = st.tune
    if t is None:
        doc.para("No tune was given or found (pass a tune's folder or spec: `pbrlab study economic --tune ...`).")
    else:
        doc.para(f"Tune `{t['name']}` ({t['objective']} over {', '.join(t['scenarios'])}), read from its result "
                 "folder; J on held-out seeds and plant draws.")
        rows = []
        for d in t["designs"]:
            for v in d["validation"]:
                params = ", ".join(f"{k}={x:.4g}" for k, x in v.get("params", d["paper"]).items())
                kept = "" if v.get("survived") is None else f"{100 * v['survived']:.0f}"
                rows.append([d["label"], v["tuning"], params, _f(v["J"]), _f(v["TV"], ".3g"), v["washouts"], kept])
        doc.table(["design", "tuning", "parameters", "J validation", "TV validation [h^-1]", "washouts",
                   "gain kept [%]"], rows)
        doc.image(figs["pareto"], "Pareto fronts: objective against pump movement")
    return doc


def economic_main(out: str | Path | None = None, say: Callable[[str], None] = print, *,
                  tune: str | Path | None = None, seeds: int = 20, workers: int = 1,
                  model: str | Path | None = None) -> Path:
    """The ``pbrlab study economic`` command: compute, draw and write the study into ``out``; return it.

    Parameters
    ----------
    out : str or Path, optional
        Output folder (default ``results/economic``), replaced whole or left untouched.
    say : callable
        Progress lines.
    tune : str or Path, optional
        A finished tune's folder or a tune spec (default ``examples/tune.toml`` if present), checked
        before anything is computed.
    seeds : int
        Noise seeds per MPC model (a count, >= 1).
    workers : int
        Processes for the MPC runs (a count, >= 1).
    model : str or Path, optional
        A model file (:mod:`pbrlab.modelfile`) the MPC also runs with, read before any work.

    Raises
    ------
    ValueError
        One line: a bad folder, tune or count (the CLI prints it and exits with status 2).
    """
    for name, v in (("seeds", seeds), ("workers", workers)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    loaded = load_tune(tune)  # a bad spec or folder is one line here, before any work
    if model is not None:
        read_model(model)  # a ModelFileError (a ValueError, one line) before any work
    out = Path("results/economic" if out is None else out)
    check_output_dir(out)
    with output_dir(out) as tmp:
        settings = MPCSettings(seeds=seeds, model_file=None if model is None else str(model))
        st = run_economic(tmp, settings=settings, tune=loaded, workers=workers, say=say)
        (tmp / "figures").mkdir()
        figs = {"optimum": "figures/optimum.png", "shares": "figures/shares.png", "pareto": "figures/pareto.png"}
        save(optimum_figure(st), tmp / figs["optimum"])
        save(share_figure(st), tmp / figs["shares"])
        if st.tune is not None:
            save(pareto_figure(st.tune), tmp / figs["pareto"])
        doc = economic_document(st, figs)
        (tmp / "economic.md").write_text(doc.markdown())
        (tmp / "economic.html").write_text(doc.html())
        data = {"net": st.comparison.net, "share_of_bound": st.comparison.share_of_bound,
                "agreement": st.comparison.agreement, "replay_error": st.comparison.replay_error,
                "mpc": st.mpc["rows"], "mpc_runs": st.mpc["runs"], "settings": vars(st.settings),
                "tune": None if st.tune is None else {k: st.tune[k] for k in ("name", "objective", "scenarios")},
                "seconds": st.seconds}
        (tmp / "economic.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    for r in st.mpc["rows"]:
        say(f"MPC {r['model']}: {100 * r['share_mean']:.2f} ± {100 * r['share_sd']:.2f} % of the optimum, "
            f"{r['washouts']} washouts, lowest X (t > 0) {r['X_min']:.4f} kg m^-3, {r['failures']} failed solves "
            f"({r['retries']} cold retries), D_raw outside bounds {r['D_raw_outside']}, solve "
            f"{r['solve_time_mean']:.3f} s mean / {r['solve_time_max']:.3f} s max (Ts {3600 * st.settings.Ts:g} s)")
    say(f"economic study in {out}")
    return out


__all__ = ["economic_document", "economic_main", "optimum_figure", "pareto_figure", "share_figure", "shares"]
