"""Write everything ``pbrlab reproduce`` shows: figures, run data, report.md and report.html.

Only rendering: the paper's study (:func:`pbrlab.study.paper.run_study`) and the studies past the
paper (:func:`pbrlab.study.beyond.run_beyond`, whose robustness sweep writes its store to
:data:`SWEEP_DIR` of the reproduction) are computed before and passed in.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import __version__
from ..io import write_json, write_run
from ..metrics import RunMetrics
from ..models import SimplifiedModel, TakacheModel
from ..study.beyond import BeyondStudy
from ..study.paper import MU0_VALUES, NOISE, SEED, PaperStudy
from . import figures
from .beyond import beyond_section, draw_beyond
from .document import Document

SWEEP_DIR = "sweeps/robustness"
"""Where the robustness sweep's store sits in a reproduction (relative to its root)."""

FIG3_KEYS = ("model-based-mu0-0.14", "model-based-mu0-0.21", "model-based-mu0-0.07", "model-free", "pi")


def _f(x: float, fmt: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _phase_table(doc: Document, metrics: dict[str, RunMetrics], keys) -> None:
    rows = []
    for k in keys:
        rm = metrics[k]
        for p in rm.phases:
            rows.append([rm.label, f"{p.start:g}-{p.end:g} h", _f(p.y_ref), _f(p.offset_pct, "+.2f"),
                         _f(p.IAE * 1e3, ".1f"), _f(p.reach_time, ".1f"), _f(p.settling_time, ".1f"),
                         _f(p.overshoot_pct, ".1f"), _f(p.total_variation_D, ".2f"),
                         _f(p.time_at_bound, ".1f"), _f(p.harvested * 1e3, ".1f"), "yes" if p.washout else "no"])
    doc.table(["controller", "phase", "y_ref [kg/m3]", "offset [%]", "IAE [g/m3 h]", "reach 2 % [h]",
               "settle 2 % [h]", "overshoot [%]", "TV(D) [1/h]", "D at bound [h]", "harvested [g/m3]",
               "washout"], rows)


def write_runs(study: PaperStudy, root: Path) -> None:
    """runs/<scenario>/<run>/trajectory.csv and metrics.json for every run."""
    for sc, runs in study.runs.items():
        for key, tr in runs.items():
            d = root / "runs" / sc / key
            d.mkdir(parents=True)
            write_run(tr, study.metrics[sc][key].to_dict(), d)
    with open(root / "setpoints.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["model", "q0", "X", "D", "P"])
        for name, sp in study.setpoints.items():
            for row in zip(sp.q0, sp.X, sp.D, sp.P):
                w.writerow([name, *(repr(float(v)) for v in row)])
    write_json({"version": __version__, "seconds": study.seconds,
                "claims": [vars(c) for c in study.claims], "setpoints_stated_vs_computed": study.setpoint_table,
                "metrics": {sc: {k: v.to_dict() for k, v in m.items()} for sc, m in study.metrics.items()}},
               root / "study.json")


def draw_figures(study: PaperStudy, root: Path) -> list[str]:
    """The figures, as files under root/figures; returns their relative paths."""
    fig_dir = root / "figures"
    fig_dir.mkdir()
    runs = study.runs
    sel = lambda sc, keys: {runs[sc][k].label: runs[sc][k] for k in keys}  # noqa: E731
    t = np.linspace(0, 50, 1001)
    todo = {
        "fig1_setpoints.png": figures.setpoint_figure(study.setpoints),
        "fig2_block_diagram.png": figures.block_diagram(),
        "fig3_light_step.png": figures.response_figure(
            sel("light-step", FIG3_KEYS), "Fig. 3 - light step 600 -> 100 at 30 h, y_ref 0.38 -> 0.17 "
            "(1 % noise)"),
        "fig4_light.png": figures.light_figure(t, study.scenarios["daylight"].light(t)),
        "fig5_daylight.png": figures.response_figure(
            sel("daylight", FIG3_KEYS), "Fig. 5 - day/night light, y_ref = 0.175 (1 % noise)", light=True),
        "fig6_light_step_model_refs.png": figures.response_figure(
            sel("light-step-model", FIG3_KEYS), "Light step with the plant's own setpoints as references"),
        "fig7_errata.png": figures.response_figure(
            sel("light-step", ("model-free", "model-free-a+0.2", "model-free-closed-loop")),
            "Sign of a and the closed-loop estimator form (light step, 1 % noise)"),
    }
    for name, fig in todo.items():
        figures.save(fig, fig_dir / name)
    return [f"figures/{n}" for n in todo]


def build_report(study: PaperStudy, figs: list[str], plot_seconds: float, beyond: BeyondStudy | None = None,
                 beyond_figs: dict[str, str] | None = None) -> Document:
    """The report: figures, metrics tables, the claims checked, what the paper does not say.

    With ``beyond`` and the figures :func:`pbrlab.report.beyond.draw_beyond` drew for it, the
    studies past the paper too.
    """
    m = study.metrics
    doc = Document("pbrlab reproduce: model-based vs model-free control of a microalgae PBR")
    doc.para(f"Regenerated by `pbrlab reproduce` (pbrlab {__version__}). Plant: Takache kinetics with "
             "the two-flux light model and Table 1 (natural log in the Ea/Es fits); model-based law on "
             f"the simplified model of Table 2; sampling Ts = 6 min, ZOH, 0 <= D <= 0.5 h^-1, "
             f"measurement noise {NOISE:.0%} of X (seed {SEED}, the same noise stream for every run), "
             "X(0) = 0.17 kg/m3, 50 h. Metrics are computed on the true X.")

    doc.heading("Claims of the paper, checked")
    doc.table(["claim", "section", "criterion", "numbers", "verdict"],
              [[c.claim, c.where, c.criterion, c.evidence, f"**{c.verdict}**"] for c in study.claims])

    doc.heading("Setpoints (Fig. 1)")
    doc.image(figs[0], "Fig. 1 - productivity-optimal X*, D*, P* against q0, plant and simplified model")
    doc.table(["model", "q0", "X* stated", "X* computed", "D* computed [1/h]"],
              [[r["model"], _f(r["q0"], "g"), _f(r["X_paper"], ".2f"), _f(r["X"], ".4f"), _f(r["D"], ".4f")]
               for r in study.setpoint_table])
    doc.para("The parameters are not tuned to match the text. With the natural log (our reading) the plant "
             "gives X* within 5 % of the stated 0.38 at q0 = 600 but 0.20 instead of 0.17 at q0 = 100; "
             "base-10 logs would give 0.17 at 100 but 0.29 at 600. Neither reading reproduces both numbers. "
             "The simplified model's own optimum is far from both: it is a control-design model, not a map.")

    doc.heading("The loop (Fig. 2)")
    doc.image(figs[1], "Fig. 2 - block diagram of the loop")

    doc.heading("Case 1: light step (Fig. 3)")
    doc.image(figs[2], "Fig. 3 - X and D, light step")
    _phase_table(doc, m["light-step"], FIG3_KEYS)
    doc.para("Variant `light-step-model`: the same light with the references taken from the plant's own "
             "setpoint map, " + study.scenarios["light-step-model"].description + ".")
    doc.image(figs[5], "light step with model-derived references")
    _phase_table(doc, m["light-step-model"], FIG3_KEYS)

    doc.heading("Case 2: day/night cycle (Fig. 4, Fig. 5)")
    doc.para("The paper gives only the night level (100). We use a clear-sky half-sine day from 6 h to 18 h "
             "peaking at 1000 µmol m^-2 s^-1 at noon, starting at midnight (`DaylightProfile`).")
    doc.image(figs[3], "Fig. 4 - incident light")
    doc.image(figs[4], "Fig. 5 - X, D and q0, day/night case")
    _phase_table(doc, m["daylight"], FIG3_KEYS)

    doc.heading("What the paper does not say")
    items = []
    for sc in ("light-step", "daylight"):
        tv = {k: (m[sc][k].total_variation_D, m[sc][f"{k}-noise-free"].total_variation_D)
              for k in ("model-based-mu0-0.14", "model-free", "pi")}
        items.append(f"Pump movement ({sc}): total variation of D over 50 h with 1 % noise vs none: "
                     + "; ".join(f"{k}: {a:.2f} vs {b:.2f} h^-1" for k, (a, b) in tv.items())
                     + f". Under noise the {max(tv, key=lambda k: tv[k][0])} design moves the pump most, "
                     f"the {min(tv, key=lambda k: tv[k][0])} design least.")
        hv = {k: m[sc][k].harvested * 1e3 for k in FIG3_KEYS}
        items.append(f"Harvested biomass ({sc}, g per m^3 of reactor over 50 h): "
                     + ", ".join(f"{k}: {v:.1f}" for k, v in hv.items()) + ".")
    pi, mf = m["light-step"]["pi"], m["light-step"]["model-free"]
    items.append(f"A PI tuned by the SIMC rule on the mass balance alone (no kinetic model either) is "
                 f"offset-free too (light step: {', '.join(f'{p.offset_pct:+.2f} %' for p in pi.phases)}; "
                 f"iP: {', '.join(f'{p.offset_pct:+.2f} %' for p in mf.phases)}); on the day/night cycle "
                 f"its IAE is {m['daylight']['pi'].IAE * 1e3:.1f} vs the iP's "
                 f"{m['daylight']['model-free'].IAE * 1e3:.1f} g m^-3 h.")
    mu_s = float(SimplifiedModel().specific_growth_rate(0.0, 600.0))
    mu_p = float(TakacheModel().specific_growth_rate(0.0, 600.0))
    items.append("Even at the nominal mu0 = 0.14 h^-1 the model-based law has an offset: the simplified "
                 f"model's growth rate is not the plant's (mu at X -> 0, q0 = 600: {mu_s:.3f} vs "
                 f"{mu_p:.3f} h^-1).")
    doc.bullets(items)

    doc.heading("Errata and choices")
    aplus = m["light-step"]["model-free-a+0.2"]
    wash_t = float(study.runs["light-step"]["model-free-a+0.2"].t[
        np.argmax(study.runs["light-step"]["model-free-a+0.2"].X < 0.01)]) if aplus.washout else math.nan
    cl = m["light-step"]["model-free-closed-loop"]
    doc.image(figs[6], "the sign of a and the closed-loop estimator form")
    doc.bullets([
        "**Sign of a.** With u = D the true input gain is dy'/dD = -X < 0. The paper prints "
        "(a, Kp, tau) = (0.2, 5, 15 Ts); with a = +0.2 the iP feeds the error back with the wrong sign: "
        f"the culture washes out (X < 0.01 kg/m3 from t = {wash_t:.1f} h, washout = {aplus.washout}). "
        "The printed 0.2 is a magnitude; pbrlab uses a = -0.2.",
        "**Closed-loop form of the estimator** (III.D.3, step 2): F_est = (1/tau) int (y_r' - a u - Kp e) "
        "replaces the measured y' by the target error dynamics, so inside the loop the iP only reacts to "
        "changes of e and any constant error is an equilibrium. Offsets on the light step: "
        + ", ".join(f"{p.offset_pct:+.1f} %" for p in cl.phases) + ". pbrlab offers it as an option; "
        "the default is the algebraic estimator with Simpson's rule (exact for y' = F + a u under a ZOH).",
        "**Stated vs computed setpoints**: see the Fig. 1 table; the light-step case tracks the stated "
        "0.38 / 0.17, the `light-step-model` variant the computed ones.",
        "**Units**: Phi' Ea G is in mol kg^-1 s^-1 and J_NADH2/nu_NADH2-O2 = 3.19e-4 is read in the same "
        "unit; r_X is converted once to kg m^-3 h^-1.",
        "**Model-based law at y <= 0**: D = D_min (its limit); non-finite samples hold the previous D.",
        f"**Robustness values**: mu0 in {MU0_VALUES} h^-1 for the model-based law; the iP does not see mu0.",
    ])

    if beyond is not None:
        if beyond_figs is None:
            raise ValueError("the studies past the paper need their figures (pbrlab.report.beyond.draw_beyond)")
        beyond_section(doc, beyond, beyond_figs)

    doc.heading("Past the paper: the dynamic optimum, an economic MPC, tuned designs")
    doc.para("How far the greedy follower of X*(q0(t)) is from the true optimum of net production, whether an "
             "economic MPC gets there under 1 % noise with the plant's model and with the simplified model, and "
             "the controllers' tunings chosen by CMA-ES against the paper's, with their Pareto fronts: these take "
             "some 15 minutes, so they are a study of their own, `pbrlab study economic --out results/economic` "
             "(its page: `results/economic/economic.html`).")
    doc.para("That simplified model is Table 2's, unfitted; the loop closed on data, a designed experiment's on the "
             "Table 1 plant (`pbrlab design`), the simplified model fitted to it (`pbrlab fit`) and the economic "
             "MPC run on the fitted model beside the unfitted one, is `pbrlab study calibration --out "
             "results/calibration` (its page: `results/calibration/calibration.html`).")
    doc.para("How close each controller gets to the optimum when its model is wrong: the paper's laws, the iP at "
             "the paper's and at the attainable reference, the greedy follower, the economic MPC and the adaptive "
             "MPC at each model error, and the model-free optimizer over ten days, with error bars over seeds, the "
             "adaptive MPC's parameter estimates and each controller's pump movement. This too is a study of its "
             "own, `pbrlab study adaptive --out results/adaptive` (its page: `results/adaptive/adaptive.html`).")

    doc.heading("Timing")
    doc.para(timing(study, beyond, plot_seconds, detail=True) + ".")
    doc.heading("Files")
    doc.para("`runs/<scenario>/<run>/trajectory.csv` (t [h], q0 [µmol m^-2 s^-1], X, y, y_ref [kg m^-3], "
             "D [h^-1], F_est [kg m^-3 h^-1]) and `metrics.json` for every run; `setpoints.csv`; "
             f"`study.json` (all metrics and claims); `{SWEEP_DIR}/` (the robustness sweep: manifest, "
             "Parquet chunks with one row per run, summary.md/json and figures).")
    return doc


def timing(study: PaperStudy, beyond: BeyondStudy | None, files_seconds: float, *, detail: bool = False) -> str:
    """One line of where a reproduction's time went: compute (the paper's study and the studies past it), then
    figures and files [s].

    Parameters
    ----------
    study : PaperStudy
        The paper's study, with its ``seconds``.
    beyond : BeyondStudy, optional
        The studies past the paper (the robustness map and the followed setpoint), with their ``seconds``.
    files_seconds : float
        Time spent writing figures, data and the report [s].
    detail : bool
        Also name the setpoints' time and the closed loops of the studies past the paper.
    """
    paper = float(study.seconds["total"])
    past = 0.0 if beyond is None else float(beyond.seconds)
    parts = [f"the paper's runs {paper:.1f} s"]
    if detail:
        parts[0] += f" (setpoints {study.seconds['setpoints']:.2f} s)"
    if beyond is not None:
        loops = f" ({beyond.runs} + {6 * beyond.followed.seeds} closed loops)" if detail else ""
        parts.append(f"the studies past the paper{loops} {past:.1f} s")
    return f"compute {paper + past:.1f} s ({', '.join(parts)}), figures and files {files_seconds:.1f} s"


def write_reproduction(study: PaperStudy, root: Path, say: Callable[[str], None] | None = None,
                       beyond: BeyondStudy | None = None) -> float:
    """Write figures, data and the report into ``root``; returns seconds spent.

    Parameters
    ----------
    study : PaperStudy
        The paper's study, computed.
    root : Path
        The reproduction's folder, empty but for the robustness sweep's store (under :data:`SWEEP_DIR`).
    say : callable, optional
        Progress messages.
    beyond : BeyondStudy, optional
        The studies past the paper, computed (its sweep's folder under ``root``); without it the
        report covers the paper only.
    """
    t0 = time.perf_counter()
    write_runs(study, root)
    if say:
        say("run data written; drawing figures ...")
    figs = draw_figures(study, root)
    beyond_figs = draw_beyond(beyond, root) if beyond is not None else None
    plot_seconds = time.perf_counter() - t0
    doc = build_report(study, figs, plot_seconds, beyond, beyond_figs)
    (root / "report.md").write_text(doc.markdown())
    (root / "report.html").write_text(doc.html())
    return time.perf_counter() - t0
