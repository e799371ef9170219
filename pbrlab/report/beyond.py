"""The report's "past the paper" part: the robustness map and the followed setpoint.

The robustness sweep is run with :func:`pbrlab.sweep.runner.run_sweep` into
``sweeps/robustness/`` of the reproduction (Parquet chunks, ``summary.md`` and its
figures), so the reproduction carries every run's row.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..study.beyond import KINDS, OFFSET_TOL_PCT, FollowedStudy, followed_setpoint_study, robustness_spec
from ..sweep.runner import run_sweep
from ..sweep.summary import robustness_region
from . import figures
from .document import Document

SWEEP_DIR = "sweeps/robustness"


@dataclass(frozen=True)
class Beyond:
    """Results of the two studies, and the figures drawn for them (paths relative to the root)."""

    region: dict
    noise_table: list[list[str]]
    bias_table: list[list[str]]
    followed: FollowedStudy
    figures: dict[str, str]
    runs: int
    seconds: float


def run_beyond(root: Path, say: Callable[[str], None] | None = None) -> Beyond:
    """Compute both studies, writing the sweep's store and the figures under ``root``."""
    t0 = time.perf_counter()
    spec = robustness_spec()
    if say:
        say(f"robustness map: {spec.n_runs} closed loops ...")
    res = run_sweep(spec, root / SWEEP_DIR, progress=False)
    region = robustness_region(res.table, "model.mu0", "noise", offset_tol_pct=OFFSET_TOL_PCT)
    if say:
        say("following X*(q0(t)) on the day/night cycle ...")
    followed = followed_setpoint_study()
    figures.save(figures.followed_figure(followed), root / "figures" / "fig8_followed_setpoint.png")
    sw = f"{SWEEP_DIR}/figures"
    figs = {"success": f"{sw}/success_model_mu0_noise.png", "offset": f"{sw}/offset_vs_model_mu0.png",
            "distribution": f"{sw}/distribution_offset_pct.png", "followed": "figures/fig8_followed_setpoint.png"}
    for rel in figs.values():
        if not (root / rel).is_file():
            raise RuntimeError(f"expected figure {rel} was not drawn")
    return Beyond(region=region, noise_table=_noise_table(region), bias_table=_bias_table(res.table),
                  followed=followed, figures=figs,
                  runs=spec.n_runs, seconds=time.perf_counter() - t0)


def _noise_table(region: dict) -> list[list[str]]:
    """Per noise level: success over all mu0 [%] and mean pump movement [h^-1], per controller."""
    rows = []
    for j, s in enumerate(region["y_values"]):
        row = [f"{100 * s:.1f}"]
        for kind in KINDS:
            d = region["labels"][kind]
            n = d["n"][j]
            row += [f"{100 * np.sum(d['success'][j] * n) / np.sum(n):.0f}",
                    f"{np.sum(d['pump_movement'][j] * n) / np.sum(n):.1f}"]
        rows.append(row)
    return rows


def _bias_table(table) -> list[list[str]]:
    """Per controller and noise level (0, 1, 3, 5 %): mean and sd of the offset [%], time D sits on a bound [h]."""
    label = np.asarray(table.column("label").to_pylist())
    noise = table.column("noise").to_numpy()
    offset = table.column("offset_pct").to_numpy()
    at_bound = table.column("time_at_bound").to_numpy()
    rows = []
    for kind in KINDS:
        row = [kind]
        for s in (0.0, 0.01, 0.03, 0.05):
            m = (label == kind) & np.isclose(noise, s)
            row.append(f"{np.mean(offset[m]):+.2f} ± {np.std(offset[m]):.2f} / {np.mean(at_bound[m]):.0f} h")
        rows.append(row)
    return rows


def _pct(x: float) -> str:
    return "none" if np.isnan(x) else f"{100 * x:.1f}"


def _mu0_band(region: dict, kind: str, noise_index: int = 0) -> str:
    ok = region["labels"][kind]["all_success"][noise_index]
    x = region["x_values"][ok]
    return "none" if x.size == 0 else f"{x.min():.2f}-{x.max():.2f} h^-1"


def _max_noise(region: dict, kind: str) -> float:
    """Largest noise level at which every run at every mu0 succeeds (nan if none)."""
    ok = region["labels"][kind]["all_success"].all(axis=1)
    levels = region["y_values"][ok]
    return float(levels.max()) if levels.size else float("nan")


def beyond_section(doc: Document, b: Beyond) -> None:
    """Append the two studies to the report."""
    r = b.region
    doc.heading("Past the paper: where each design keeps the culture on target")
    doc.para(f"{b.runs} closed loops of the light step (`pbrlab sweep examples/robustness.toml`): the model-based "
             "law's mu0 from 0.05 to 0.25 h^-1 (21 values), measurement noise from 0 to 5 % (11 values), "
             f"100 noise seeds each, three controllers. A run succeeds when its mean relative error over the "
             f"last 5 h is below {OFFSET_TOL_PCT:g} % and it never washes out (X >= 0.01 kg/m3). The iP and the PI "
             "do not see mu0, so their rows repeat along it: the flat bands are their model independence, "
             f"computed, not assumed. Every run's parameters and figures are in `{SWEEP_DIR}/chunks/` (Parquet); "
             f"`{SWEEP_DIR}/summary.md` has the tables per cell.")
    doc.image(b.figures["success"], "share of the 100 seeds that succeed, per (mu0, noise) cell; outlined: all "
                                    "succeed")
    rows = []
    for kind in KINDS:
        d = r["labels"][kind]
        rows.append([kind, f"{100 * d['area_fraction']:.0f}", _mu0_band(r, kind),
                     _pct(_max_noise(r, kind)), f"{np.mean(d['pump_movement'][0]):.1f}",
                     f"{np.mean(d['pump_movement'][2]):.1f}", f"{np.mean(d['pump_movement'][-1]):.1f}"])
    doc.table(["controller", "cells where all seeds succeed [%]", "mu0 band, no noise",
               "largest noise, all mu0 and seeds [%]", "TV(D), no noise [1/h]", "TV(D), 1 % [1/h]",
               "TV(D), 5 % [1/h]"], rows)
    head = ["noise [%]"] + [f"{k} {w}" for k in KINDS for w in ("success [%]", "TV(D) [1/h]")]
    doc.table(head, b.noise_table)
    doc.image(b.figures["offset"], "offset against mu0, mean and 5-95 % band over seeds and noise levels")
    i1 = int(np.argmin(np.abs(r["y_values"] - 0.01)))
    tv = {k: float(np.mean(r["labels"][k]["pump_movement"][i1])) for k in KINDS}
    doc.bullets([
        f"Model-based: every seed succeeds only for mu0 in {_mu0_band(r, 'model-based', 0)} without noise and "
        f"{_mu0_band(r, 'model-based', i1)} at 1 % noise. The band is set by the mismatch between the "
        "simplified model and the plant (the offset is a model error that the choice of mu0 offsets only in "
        "part), and it narrows as the noise grows.",
        f"Model-free (iP): independent of mu0; every run succeeds up to {_pct(_max_noise(r, 'model-free'))} % "
        f"noise. Its proportional gain alone, from measurement to D, is Kp/|a| = 25 h^-1 per kg/m3 (the PI's "
        "is about 2.5 at y_ref = 0.38), and the estimate of F adds more, so at 1 % noise it moves the pump "
        f"{tv['model-free']:.1f} h^-1 against {tv['model-based']:.1f} (model-based) and {tv['pi']:.1f} (PI); at "
        "higher noise D keeps hitting its bounds and the clipping biases X (see the offset figure).",
        f"PI: independent of mu0; every run succeeds up to {_pct(_max_noise(r, 'pi'))} % noise.",
    ])
    doc.para("Offset [%] as mean ± sd over mu0 and seeds, and the time D spends on a bound (of 50 h, the "
             "initial batch phase included), by noise level. Offsets drift low as noise grows, and they drift "
             "further the more time D spends on a bound. One reading of this: D cannot go below 0, so noise "
             "that is clipped there raises the mean dilution.")
    doc.table(["controller", "no noise", "1 %", "3 %", "5 %"], b.bias_table)
    doc.image(b.figures["distribution"], "distribution of the offsets, all cells")

    f = b.followed
    doc.heading("Past the paper: following X*(q0(t)) on the day/night cycle")
    doc.para("The paper holds y_ref = 0.175 kg/m3 through the day. The optimal setpoint of Fig. 1 moves with the "
             "light, but the culture cannot jump: `pbrlab.reference.attainable_reference` builds the reference "
             "closest to X*(q0(t)) that the plant can follow with 0 <= D <= 0.5 (on each interval the D that "
             "brings X(t_k+1) nearest to X*(q0(t_k+1))), i.e. what a controller with perfect knowledge and no noise "
             f"does. The three controllers then track it with {f.noise:.0%} noise, {f.seeds} seeds each "
             "(scenario `daylight-followed`). Harvested = int D X dt; net production adds the biomass "
             "gained in the reactor, X(50) - X(0); both in g per m^3 of reactor over 50 h.")
    doc.image(b.figures["followed"], "X and D: constant reference vs followed setpoint")
    rows = []
    for row in f.rows:
        harvested = f"{1e3 * row['harvested']:.1f} ± {1e3 * row['harvested_sd']:.1f}"
        rows.append([row["scenario"], row["controller"], harvested,
                     f"{1e3 * row['net']:.1f}", f"{1e3 * row['IAE']:.1f}", f"{row['total_variation_D']:.1f}",
                     str(row["washout"])])
    ref = f.reference
    rows.append(["daylight-followed", "perfect knowledge, no noise", f"{1e3 * ref.harvested:.1f}",
                 f"{1e3 * (ref.harvested + ref.X[-1] - ref.X[0]):.1f}", "0", f"{np.sum(np.abs(np.diff(ref.D))):.1f}",
                 "0"])
    doc.table(["scenario", "controller", "harvested [g/m3]", "net production [g/m3]", "IAE [g/m3 h]",
               "TV(D) [1/h]", "washouts"], rows)
    gains = ", ".join(f"{k} {f.gain_pct(k):+.1f} % harvested, {f.gain_pct(k, 'net'):+.1f} % net" for k in KINDS)
    day = (np.mod(ref.t[:-1], 24.0) >= 6.0) & (np.mod(ref.t[:-1], 24.0) < 18.0)
    dt = np.diff(ref.t)
    off = 12.0 * np.sum(dt[day & (ref.D <= 1e-12)]) / np.sum(dt[day])  # pump-off hours per 12 h day
    doc.para(f"Following X*(q0(t)) instead of holding 0.175: {gains}. The attainable reference is close to a "
             f"daily batch: the pump is off for {off:.1f} h of each 12 h day while the culture grows as fast as it "
             f"can (X peaks at {ref.X.max():.3f} kg/m3, the noon optimum is {ref.target.max():.3f}); in the late "
             "afternoon the falling optimum meets it, and the pump follows X* down to the night optimum "
             f"{ref.target.min():.3f} kg/m3, which the culture then holds. "
             "This is the best *following* of the static map, not the dynamic optimum of productivity (an "
             "optimal-control problem over the day, which pbrlab does not solve).")
