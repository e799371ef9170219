"""``pbrlab design``'s figure, and ``pbrlab study calibration`` rendered (figures, ``calibration.md``, ``.html``).

The design is computed by :func:`pbrlab.fit.design.design` and the study by
:func:`pbrlab.study.calibration.run_calibration`; here they are drawn (matplotlib's object API) and written,
the study into one output folder made whole by :func:`pbrlab.io.output_dir`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from ..fit.design import Design
from ..io import check_output_dir, output_dir, to_jsonable
from ..study.economic import MPCSettings
from .document import Document
from .figures import save

if TYPE_CHECKING:  # the study needs the fit's estimator; the design's figure does not
    from ..study.calibration import CalibrationSettings, CalibrationStudy


def design_figure(d: Design) -> Figure:
    """The designed D(t) and its predicted X(t) against the constant-reference run's, with the light.

    Parameters
    ----------
    d : Design
        The design (:func:`pbrlab.fit.design.design`).
    """
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax = fig.subplots(3, 1, sharex=True)
    ax[0].plot(d.t, d.X, "-", label="designed")
    ax[0].plot(d.t, d.X_ref, "--", label="constant reference")
    ax[0].axhline(d.X_min, color="k", lw=0.8, ls=":", label=f"X_min = {d.X_min:g}")
    ax[1].step(d.t[:-1], d.D, "-", where="post", label="designed")
    ax[1].step(d.t[:-1], d.D_ref, "--", where="post", label="constant reference")
    ax[2].step(d.t[:-1], d.q0, color="#c80", where="post")
    ax[0].set_ylabel("X [kg m$^{-3}$]")
    ax[1].set_ylabel("D [h$^{-1}$]")
    ax[2].set_ylabel("q$_0$ [µmol m$^{-2}$ s$^{-1}$]")
    ax[2].set_xlabel("t [h]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[1].legend(fontsize=8)
    fig.suptitle(f"D-optimal experiment for {', '.join(d.names)} ({d.model} model)\nthe widest 95 % interval "
                 f"{d.ratio:.1f}x narrower than under the constant-reference run")
    return fig


def fit_figure(st: CalibrationStudy) -> Figure:
    """The designed experiment's data on the Table 1 plant, its true X and the fitted simplified model's X.

    Parameters
    ----------
    st : CalibrationStudy
        The study, computed.
    """
    ex, res = st.experiment, st.fit
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax = fig.subplots()
    ax.plot(ex.t, ex.y, ".", ms=2.5, color="0.5", label="data (Table 1 plant, noise)")
    if ex.X is not None:
        ax.plot(ex.t, ex.X, "k-", lw=0.8, label="true X")
    ax.plot(ex.t, np.asarray(res.predicted[0]), "-", label="fitted simplified model")
    ax.set_xlabel("t [h]")
    ax.set_ylabel("X [kg m$^{-3}$]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle("The designed experiment and the simplified model fitted to it")
    return fig


def share_figure(st: CalibrationStudy) -> Figure:
    """The MPC's share of the optimum with each model (bars: mean ± sd over seeds).

    Parameters
    ----------
    st : CalibrationStudy
        The study, computed.
    """
    from ..study.calibration import FITTED

    rows = st.mpc["rows"]
    fig = Figure(figsize=(9, 3.5), layout="constrained")
    ax = fig.subplots()
    names = [r["model"] for r in rows]
    ax.barh(names, [100 * r["share_mean"] for r in rows], xerr=[100 * r["share_sd"] for r in rows],
            color=["tab:orange" if n == FITTED else "tab:blue" for n in names])
    ax.invert_yaxis()
    ax.set_xlabel("net production [% of the dynamic optimum]")
    ax.set_xlim(max(0.0, min(100 * r["share_mean"] for r in rows) - 10), 100.5)
    ax.grid(alpha=0.3, axis="x")
    fig.suptitle("Economic MPC on daylight: the fitted simplified model beside the unfitted ones")
    return fig


def calibration_document(st: CalibrationStudy, figs: dict[str, str]) -> Document:
    """The page of the study (Markdown and HTML from one source).

    Parameters
    ----------
    st : CalibrationStudy
        The study.
    figs : dict of str to str
        Figure paths relative to the page, by role (``design``, ``fit``, ``shares``).
    """
    s, d, res, m = st.settings, st.design, st.fit, st.mpc["rows"]
    doc = Document("pbrlab study calibration: an economic MPC on a model fitted to a designed experiment")
    doc.heading("The experiment")
    doc.para(f"`pbrlab.fit.design`: D piecewise constant over {d.segments} segments of a {s.hours:g} h experiment "
             f"(Ts = {s.Ts:g} h, daylight light held per interval, X >= {d.X_min:g} kg m^-3), D-optimal for "
             f"{', '.join(d.names)} of the simplified model at Table 2's values. Baseline: {d.baseline}.")
    doc.table(["parameter", "value", "95 % half-width, designed", "constant reference", "ratio"],
              [[r["param"], f"{r['value']:.4g}", f"{r['designed']:.3g}", f"{r['reference']:.3g}",
                f"{r['ratio']:.2f}"] for r in d.rows()])
    doc.image(figs["design"], "The designed D(t) and X(t) against the constant-reference run")
    doc.heading("The fit")
    doc.para(f"The designed D replayed on the Table 1 plant with {100 * s.noise:g} % noise (seed {s.seed}); the "
             f"simplified model fitted by maximum likelihood (noise level estimated: {res.sigma:.4f})."
             + (f" Not identifiable from these data, so dropped: {', '.join(st.dropped)}." if st.dropped else "")
             + (f" Kept on its bound, so the fit is conditional on it: {res.note}." if res.note else ""))
    rows = []
    for k in res.names:
        iv = res.intervals.get(k)
        said = (f"at its {res.at_bound[k]} bound" if k in res.at_bound else  # no interval: why
                "not identifiable" if res.identifiable[k] is False else "profile failed")
        rows.append([k, f"{res.values[k]:.4g}", said if iv is None else f"[{iv[0]:.4g}, {iv[1]:.4g}]",
                     f"{res.se[k]:.3g}"])
    doc.table(["parameter", "fitted", "95 % profile interval", "standard error"], rows)
    doc.image(figs["fit"], "The data, the true X and the fitted simplified model")
    doc.heading("The economic MPC with each model")
    ms = s.mpc
    doc.para(f"`EconomicMPC` on daylight ({ms.horizon:g} h horizon, re-solved every {ms.every} samples, "
             f"{100 * ms.noise:g} % noise, {ms.seeds} seeds per model), as `pbrlab study economic` runs it. Share = "
             f"net production / the dynamic optimum's ({st.optimum_net:.5f} kg m^-3).")
    doc.table(["model", "share mean [%]", "sd [%]", "min..max [%]", "washouts", "failures"],
              [[r["model"], f"{100 * r['share_mean']:.2f}", f"{100 * r['share_sd']:.2f}",
                f"{100 * r['share_min']:.2f}..{100 * r['share_max']:.2f}", r["washouts"], r["failures"]] for r in m])
    doc.image(figs["shares"], "The MPC's share of the optimum per model")
    return doc


def calibration_main(out: str | Path | None = None, say: Callable[[str], None] = print, *, seeds: int = 5,
                     workers: int = 1, settings: CalibrationSettings | None = None) -> Path:
    """The ``pbrlab study calibration`` command: compute, draw and write the study into ``out``; return it.

    Parameters
    ----------
    out : str or Path, optional
        Output folder (default ``results/calibration``), replaced whole or left untouched.
    say : callable
        Progress lines.
    seeds : int
        Noise seeds per MPC model (a count, >= 1); ignored when ``settings`` is given.
    workers : int
        Processes for the MPC runs (a count, >= 1).
    settings : CalibrationSettings, optional
        Every setting (default :class:`~pbrlab.study.calibration.CalibrationSettings` with ``seeds``).

    Raises
    ------
    ValueError
        One line: a bad folder or count (the CLI prints it and exits with status 2).
    """
    from ..study.calibration import CalibrationSettings, run_calibration

    for name, v in (("seeds", seeds), ("workers", workers)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    s = settings if settings is not None else CalibrationSettings(mpc=MPCSettings(seeds=seeds))
    out = Path("results/calibration" if out is None else out)
    check_output_dir(out)
    st = run_calibration(s, workers=workers, say=say)
    with output_dir(out) as tmp:
        (tmp / "figures").mkdir()
        figs = {k: f"figures/{k}.png" for k in ("design", "fit", "shares")}
        save(design_figure(st.design), tmp / figs["design"])
        save(fit_figure(st), tmp / figs["fit"])
        save(share_figure(st), tmp / figs["shares"])
        doc = calibration_document(st, figs)
        (tmp / "calibration.md").write_text(doc.markdown())
        (tmp / "calibration.html").write_text(doc.html())
        data = {"design": st.design.to_dict(), "fit": st.fit.to_dict(), "dropped": list(st.dropped),
                "optimum_net": st.optimum_net, "mpc": st.mpc["rows"], "mpc_runs": st.mpc["runs"],
                "seconds": st.seconds}
        (tmp / "calibration.json").write_text(json.dumps(to_jsonable(data), indent=2, default=float) + "\n")
    for r in st.mpc["rows"]:
        say(f"MPC {r['model']}: {100 * r['share_mean']:.2f} ± {100 * r['share_sd']:.2f} % of the optimum")
    say(f"calibration study in {out}")
    return out


__all__ = ["calibration_document", "calibration_main", "design_figure", "fit_figure", "share_figure"]
