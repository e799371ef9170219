"""The back-light rule by the LED, written and drawn: a section of the light study's document.

:func:`led_section` writes the rows of :func:`pbrlab.study.backlight.led_loop` into a
:class:`~pbrlab.report.document.Document`; :func:`led_figure` draws seed 0's runs (X and the LED's light).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .. import checks
from .document import Document


def _pm(f: dict[str, float], digits: int, scale: float = 1.0) -> str:
    return f"{scale * f['mean']:.{digits}f} ± {scale * f['sd']:.{digits}f}"


def led_figure(led: dict[str, Any]) -> Figure:
    """X(t) [kg m^-3] and the LED's light q_led(t) [µmol m^-2 s^-1] of seed 0 of each case of ``led``.

    Parameters
    ----------
    led : dict
        What :func:`pbrlab.study.backlight.led_loop` returned.
    """
    led = checks.instance("led", led, dict, "the dict of pbrlab.study.backlight.led_loop")
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for name, (t, X, q) in led["runs"].items():
        ax1.plot(t, X, label=name)
        ax2.plot(t, q, label=name)
    ax1.set(xlabel="t [h]", ylabel="X [kg m^-3]", title="Biomass, D fixed")
    ax2.set(xlabel="t [h]", ylabel="q_led [µmol m^-2 s^-1]", title="The LED's light")
    ax1.legend(fontsize="small")
    return fig


def led_section(doc: Document, led: dict[str, Any], figure: str | None = None) -> None:
    """The section "The back-light rule by the LED" of the light study's document.

    Parameters
    ----------
    doc : Document
        The document to append to.
    led : dict
        What :func:`pbrlab.study.backlight.led_loop` returned.
    figure : str, optional
        Path of :func:`led_figure`'s image, relative to the document (None: no image).
    """
    doc = checks.instance("doc", doc, Document, "a pbrlab.report.document.Document")
    led = checks.instance("led", led, dict, "the dict of pbrlab.study.backlight.led_loop")
    doc.heading("The back-light rule by the LED")
    lb, o = led["led"], led["optimum"]
    doc.para("BacklightLEDController (pbrlab.control.backlight_led): D held fixed, the LED moved by SIMC's PI for "
             "an inverse response on ln G(L) - ln G_t (G_t = G_c of Table 1 at the light q_e where a culture at "
             "gamma = 1 grows at D). At D fixed more "
             "LED light first raises G(L), then grows a culture so much denser that less light reaches the back: "
             "the steady-state gain is negative and a zero in the right half-plane makes the loop slow (days). "
             f"The led reactor (ambient 0), LED {lb['q_min']:g} .. {lb['q_max']:g} µmol m^-2 s^-1, "
             f"{led['hours']:g} h, {led['seeds']} seeds, photodiode noise {100 * led['light_noise']:g} %. P is the "
             f"net production per hour over the last {led['window']:g} h; the reference is the model's steady "
             "state at D fixed with G(L) = G_t (brentq); P*(q) the setpoint map's at the light the loop settles "
             f"at. The optimum of net value over (D, q0) ({o['value']:.4f} cu m^-2 h^-1 at q0 = {o['q0']:.0f}, "
             f"D = {o['D']:.4f} h^-1) is the long-run optimum with light as an actuator.")
    rows = []
    for r in led["constant"]:
        rows.append([f"{r['D']:g}", f"{r['q_ref']:.1f}", _pm(r["q"], 1), f"{r['X_ref']:.4f}", _pm(r["X"], 4),
                     f"{r['P_ref']:.6f}", _pm(r["P"], 6), f"{100 * r['P']['mean'] / r['P_star']:.2f}",
                     _pm(r["value"], 4), f"{100 * r['value']['mean'] / o['value']:.1f}"])
    doc.table(["D [h^-1]", "q ref [µmol m^-2 s^-1]", "q settled", "X ref [kg m^-3]", "X loop", "P ref "
               "[kg m^-3 h^-1]", "P loop", "P loop / P*(q) [%]", "net value [cu m^-2 h^-1]", "of the optimum [%]"],
              rows)
    if led["daylight"]:
        doc.para(f"daylight, {led['day_hours']:g} h, counted from day 3: the LED a supplement (0 .. "
                 f"{lb['q_max']:g} µmol m^-2 s^-1) beside the back-light rule by D without LED. The dynamic optimum "
                 "over (D, q_led) is not computed here.")
        doc.table(["design", "production [kg m^-3 d^-1]", "LED energy [kWh m^-2 d^-1]", "net value [cu m^-2 d^-1]"],
                  [[r["design"], _pm(r["per_day"], 4), _pm(r["energy"], 3), _pm(r["value"], 3)]
                   for r in led["daylight"]])
    if figure is not None:
        doc.image(checks.instance("figure", figure, str, "a path"), "X(t) and q_led(t) of seed 0")


def led_rows(led: dict[str, Any]) -> list[dict[str, float]]:
    """The constant-D rows of ``led`` as flat records (for a CSV or JSON).

    Parameters
    ----------
    led : dict
        What :func:`pbrlab.study.backlight.led_loop` returned.
    """
    led = checks.instance("led", led, dict, "the dict of pbrlab.study.backlight.led_loop")
    return [{"D": r["D"], "q_ref": r["q_ref"], "q": r["q"]["mean"], "X_ref": r["X_ref"], "X": r["X"]["mean"],
             "P_ref": r["P_ref"], "P": r["P"]["mean"], "P_star": r["P_star"], "value": r["value"]["mean"],
             "optimum_value": float(np.asarray(led["optimum"]["value"]))} for r in led["constant"]]


__all__ = ["led_figure", "led_rows", "led_section"]
