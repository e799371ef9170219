"""The report's "past the paper" part, rendered: the robustness map and the followed setpoint.

Both studies are computed by :func:`pbrlab.study.beyond.run_beyond` (the robustness sweep's
store is already in the reproduction, under ``sweeps/robustness/``); here they are only drawn
(:func:`draw_beyond`) and written into the report (:func:`beyond_section`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..study.beyond import BIAS_NOISE_LEVELS, CONTROLLERS, OFFSET_TOL_PCT, BeyondStudy
from . import figures
from .document import Document
from .sweep_figures import draw_summary_figures


def draw_beyond(b: BeyondStudy, root: Path) -> dict[str, str]:
    """Draw the figures of both studies.

    The robustness figures go beside the sweep's summary (``<sweep>/figures/``, listed in its
    ``summary.md``), the followed-setpoint figure to ``figures/fig8_followed_setpoint.png``.

    Parameters
    ----------
    b : BeyondStudy
        The studies, computed (:func:`pbrlab.study.beyond.run_beyond`).
    root : Path
        The reproduction's folder; the sweep's folder lies inside it.

    Returns
    -------
    dict of str to str
        The figures' paths relative to ``root`` by role (``success``, ``offset``, ``distribution``,
        ``followed``), and the sweep's folder relative to ``root`` (``sweep``).
    """
    rob = b.robustness
    draw_summary_figures(rob.table, rob.spec, rob.out, offset_tol_pct=OFFSET_TOL_PCT)
    figures.save(figures.followed_figure(b.followed), root / "figures" / "fig8_followed_setpoint.png")
    sweep = rob.out.relative_to(root).as_posix()
    figs = {"success": f"{sweep}/figures/success_model_mu0_noise.png",
            "offset": f"{sweep}/figures/offset_vs_model_mu0.png",
            "distribution": f"{sweep}/figures/distribution_offset_pct.png",
            "followed": "figures/fig8_followed_setpoint.png"}
    for rel in figs.values():
        if not (root / rel).is_file():
            raise RuntimeError(f"expected figure {rel} was not drawn")
    return figs | {"sweep": sweep}


def _noise_table(b: BeyondStudy) -> list[list[str]]:
    """Per noise level: success over all mu0 [%] and mean pump movement [h^-1], per controller."""
    rows = []
    for r in b.robustness.noise_rows:
        row = [f"{100 * r['noise']:.1f}"]
        for kind in CONTROLLERS:
            row += [f"{r['success_pct'][kind]:.0f}", f"{r['pump_movement'][kind]:.1f}"]
        rows.append(row)
    return rows


def _bias_table(b: BeyondStudy) -> list[list[str]]:
    """Per controller and noise level: mean and sd of the offset [%], time D sits on a bound [h]."""
    return [[r["controller"], *(f"{v['offset_mean']:+.2f} ± {v['offset_sd']:.2f} / {v['time_at_bound']:.0f} h"
                                for v in r["levels"])] for r in b.robustness.bias_rows]


def _pct(x: float) -> str:
    return "none" if np.isnan(x) else f"{100 * x:.1f}"


def _band(band: tuple[float, float] | None) -> str:
    return "none" if band is None else f"{band[0]:.2f}-{band[1]:.2f} h^-1"


def beyond_section(doc: Document, b: BeyondStudy, figs: dict[str, str]) -> None:
    """Append the two studies to the report.

    Parameters
    ----------
    doc : Document
        The report.
    b : BeyondStudy
        The studies, computed.
    figs : dict of str to str
        As returned by :func:`draw_beyond`.
    """
    rob, sw = b.robustness, figs["sweep"]
    k = rob.per_kind
    doc.heading("Past the paper: where each design keeps the culture on target")
    doc.para(f"{b.runs} closed loops of the light step (`pbrlab sweep examples/robustness.toml`): the model-based "
             "law's mu0 from 0.05 to 0.25 h^-1 (21 values), measurement noise from 0 to 5 % (11 values), "
             f"100 noise seeds each, three controllers. A run succeeds when its mean relative error over the "
             f"last 5 h is below {OFFSET_TOL_PCT:g} % and it never washes out (X >= 0.01 kg/m3). The iP and the PI "
             "do not see mu0, so their rows repeat along it: the flat bands are their model independence, "
             f"computed, not assumed. Every run's parameters and figures are in `{sw}/chunks/` (Parquet); "
             f"`{sw}/summary.md` has the tables per cell.")
    doc.image(figs["success"], "share of the 100 seeds that succeed, per (mu0, noise) cell; outlined: all "
                               "succeed")
    i1 = rob.one_pct
    rows = []
    for kind in CONTROLLERS:
        tv = k[kind]["pump_movement"]
        rows.append([kind, f"{100 * k[kind]['area_fraction']:.0f}", _band(k[kind]["mu0_band"]),
                     _pct(k[kind]["max_noise"]), f"{tv[0]:.1f}", f"{tv[i1]:.1f}", f"{tv[-1]:.1f}"])
    doc.table(["controller", "cells where all seeds succeed [%]", "mu0 band, no noise",
               "largest noise, all mu0 and seeds [%]", "TV(D), no noise [1/h]", "TV(D), 1 % [1/h]",
               "TV(D), 5 % [1/h]"], rows)
    head = ["noise [%]"] + [f"{kind} {w}" for kind in CONTROLLERS for w in ("success [%]", "TV(D) [1/h]")]
    doc.table(head, _noise_table(b))
    doc.image(figs["offset"], "offset against mu0, mean and 5-95 % band over seeds and noise levels")
    tv = {kind: k[kind]["pump_movement"][i1] for kind in CONTROLLERS}
    doc.bullets([
        f"Model-based: every seed succeeds only for mu0 in {_band(k['model-based']['mu0_band'])} without noise and "
        f"{_band(k['model-based']['mu0_band_1pct'])} at 1 % noise. The band is set by the mismatch between the "
        "simplified model and the plant (the offset is a model error that the choice of mu0 offsets only in "
        "part), and it narrows as the noise grows.",
        f"Model-free (iP): independent of mu0; every run succeeds up to {_pct(k['model-free']['max_noise'])} % "
        f"noise. Its proportional gain alone, from measurement to D, is Kp/|a| = 25 h^-1 per kg/m3 (the PI's "
        "is about 2.5 at y_ref = 0.38), and the estimate of F adds more, so at 1 % noise it moves the pump "
        f"{tv['model-free']:.1f} h^-1 against {tv['model-based']:.1f} (model-based) and {tv['pi']:.1f} (PI); at "
        "higher noise D keeps hitting its bounds and the clipping biases X (see the offset figure).",
        f"PI: independent of mu0; every run succeeds up to {_pct(k['pi']['max_noise'])} % noise.",
    ])
    doc.para("Offset [%] as mean ± sd over mu0 and seeds, and the time D spends on a bound (of 50 h, the "
             "initial batch phase included), by noise level. Offsets drift low as noise grows, and they drift "
             "further the more time D spends on a bound. One reading of this: D cannot go below 0, so noise "
             "that is clipped there raises the mean dilution.")
    doc.table(["controller", *(f"{100 * s:g} %" if s else "no noise" for s in BIAS_NOISE_LEVELS)], _bias_table(b))
    doc.image(figs["distribution"], "distribution of the offsets, all cells")

    f = b.followed
    doc.heading("Past the paper: following X*(q0(t)) on the day/night cycle")
    doc.para("The paper holds y_ref = 0.175 kg/m3 through the day. The optimal setpoint of Fig. 1 moves with the "
             "light, but the culture cannot jump: `pbrlab.reference.attainable_reference` builds the reference "
             "closest to X*(q0(t)) that the plant can follow with 0 <= D <= 0.5 (on each interval the D that "
             "brings X(t_k+1) nearest to X*(q0(t_k+1))), i.e. what a controller with perfect knowledge and no noise "
             f"does. The three controllers then track it with {f.noise:.0%} noise, {f.seeds} seeds each "
             "(scenario `daylight-followed`). Harvested = int D X dt; net production adds the biomass "
             "gained in the reactor, X(50) - X(0); both in g per m^3 of reactor over 50 h.")
    doc.image(figs["followed"], "X and D: constant reference vs followed setpoint")
    rows = []
    for row in f.rows:
        harvested = f"{1e3 * row['harvested']:.1f} ± {1e3 * row['harvested_sd']:.1f}"
        rows.append([row["scenario"], row["controller"], harvested,
                     f"{1e3 * row['net']:.1f}", f"{1e3 * row['IAE']:.1f}", f"{row['total_variation_D']:.1f}",
                     str(row["washout"])])
    ref = f.reference_row
    rows.append(["daylight-followed", "perfect knowledge, no noise", f"{1e3 * ref['harvested']:.1f}",
                 f"{1e3 * ref['net']:.1f}", "0", f"{ref['total_variation_D']:.1f}", "0"])
    doc.table(["scenario", "controller", "harvested [g/m3]", "net production [g/m3]", "IAE [g/m3 h]",
               "TV(D) [1/h]", "washouts"], rows)
    gains = ", ".join(f"{kind} {f.gain_pct(kind):+.1f} % harvested, {f.gain_pct(kind, 'net'):+.1f} % net"
                      for kind in CONTROLLERS)
    doc.para(f"Following X*(q0(t)) instead of holding 0.175: {gains}. The attainable reference is close to a "
             f"daily batch: the pump is off for {ref['pump_off_per_day']:.1f} h of each 12 h day while the culture "
             f"grows as fast as it can (X peaks at {ref['X_peak']:.3f} kg/m3, the noon optimum is "
             f"{ref['target_max']:.3f}); in the late afternoon the falling optimum meets it, and the pump follows X* "
             f"down to the night optimum {ref['target_min']:.3f} kg/m3, which the culture then holds. "
             "This is the best *following* of the static map, not the dynamic optimum of productivity (an "
             "optimal-control problem over the day, which pbrlab does not solve).")
