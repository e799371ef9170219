"""The light study drawn and written: the back-light rule (steady state and closed loop), the value of light, mu
tracking (``pbrlab study light``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .. import checks, config
from ..io import check_output_dir, output_dir
from ..models import TakacheModel
from ..study.light import FAST_K_MU, LightStudy, run_light
from .backlight import led_figure, led_rows, led_section
from .document import Document
from .figures import save


def backlight_figure(st: LightStudy) -> Figure:
    """X_gamma and X*(q0) [kg m^-3], and P_gamma / P* [%], against q0.

    Parameters
    ----------
    st : LightStudy
        The study.
    """
    b = st.backlight_range
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(b.q0, b.X, label="X_gamma: G(L) = G_c")
    ax1.plot(b.q0, b.X_opt, "--", label="X*(q0): productivity optimum")
    ax1.set(xlabel="q0 [µmol m^-2 s^-1]", ylabel="X [kg m^-3]", title="Steady states")
    ax1.legend()
    ax2.plot(b.q0, 100 * b.ratio, "o-")
    ax2.set(xlabel="q0 [µmol m^-2 s^-1]", ylabel="P_gamma / P* [%]", title="The back-light rule's productivity")
    return fig


def value_figure(st: LightStudy) -> Figure:
    """The net value v*(q0) of X*(q0) [cu m^-2 h^-1] at each electricity price, its optimum marked.

    Parameters
    ----------
    st : LightStudy
        The study.
    """
    fig = Figure(figsize=(6, 3.8), layout="constrained")
    ax = fig.subplots()
    q = st.value_curves["q0"]
    for r in st.value:
        line, = ax.plot(q, st.value_curves[f"{r['electricity']:g}"], label=f"{r['electricity']:g} cu/kWh")
        o = r["optimum"]
        ax.plot([o["q0"]], [o["value"]], "o", color=line.get_color())
    ax.set(xlabel="q0 [µmol m^-2 s^-1]", ylabel="net value [cu m^-2 h^-1]",
           title=f"Net value at X*(q0) (biomass {st.prices.biomass:g} cu/kg, LEDs {st.prices.efficiency:g} µmol/J)")
    ax.legend()
    return fig


def mu_figure(st: LightStudy) -> Figure:
    """Case 1: the plant's mu(t) under each design against mu_ref, and X(t).

    Parameters
    ----------
    st : LightStudy
        The study.
    """
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    first = next(iter(st.runs.values()))
    ref = np.where(first.t < 30.0, st.mu_ref[0], st.mu_ref[1])
    ax1.plot(first.t, ref, "k--", label="mu_ref")
    for name, tr in st.runs.items():
        ax1.plot(tr.t, st.mu_runs[name], label=name)
        ax2.plot(tr.t, tr.X, label=name)
    ax2.plot(first.t, first.y_ref, "k--", label="the paper's X_ref")
    ax1.set(xlabel="t [h]", ylabel="mu [h^-1]", title="Specific growth rate (light 600 -> 100 at 30 h)")
    ax2.set(xlabel="t [h]", ylabel="X [kg m^-3]", title="Biomass")
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=8)
    return fig


def loop_figure(st: LightStudy) -> Figure:
    """The back-light controller in closed loop (seed 0): X(t) and D(t) at q0 = 600 and on daylight.

    Parameters
    ----------
    st : LightStudy
        The study.
    """
    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = fig.subplots(2, 2, sharex="col")
    runs = st.loop["runs"]
    row600 = next(r for r in st.loop["constant"] if r["q0"] == 600.0)
    for name in ("backlight", "model-based"):
        t, X, D, _ = runs[f"{name}, q0 = 600"]
        axes[0, 0].plot(t, X, label=name)
        axes[1, 0].step(t, D, where="post", label=name)
    axes[0, 0].axhline(row600["X_gamma"], color="k", ls=":", label="X_gamma (G(L) = G_c)")
    axes[0, 0].axhline(row600["X_opt"], color="k", ls="--", label="X*(600)")
    for label, (t, X, D, _) in runs.items():
        if label.endswith(", daylight"):
            axes[0, 1].plot(t, X, label=label.removesuffix(", daylight"))
            axes[1, 1].step(t[:len(D)], D, where="post", label=label.removesuffix(", daylight"))
    axes[0, 0].set(ylabel="X [kg m^-3]", title="Constant light q0 = 600 µmol m^-2 s^-1")
    axes[0, 1].set(ylabel="X [kg m^-3]", title="daylight")
    for ax in axes[1]:
        ax.set(xlabel="t [h]", ylabel="D [h^-1]")
    for ax in axes.flat:
        ax.legend(fontsize=7)
    return fig


def actuator_figure(st: LightStudy) -> Figure:
    """The periodic regime with light control at each price: the LED's light and D over the day, both cases.

    Parameters
    ----------
    st : LightStudy
        The study (with its actuator rows).
    """
    plans = st.actuator["plans"]
    cases = list(dict.fromkeys(k.split(", ")[0] for k in plans))
    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = fig.subplots(2, len(cases), sharex=True, squeeze=False)
    for j, case in enumerate(cases):
        for key, pl in plans.items():
            if key.split(", ")[0] != case:
                continue
            price = key.split(", ")[1]
            axes[0, j].step(pl["t"][:-1], pl["q_led"], where="post", label=f"q_led, {price} cu/kWh")
            axes[1, j].step(pl["t"][:-1], pl["D"], where="post", label=f"{price} cu/kWh")
        first = next(pl for k, pl in plans.items() if k.startswith(case + ", "))
        if np.any(first["ambient"] > 0):
            axes[0, j].plot(first["t"], first["ambient"], "k:", label="ambient")
        axes[0, j].set(ylabel="light [µmol m^-2 s^-1]", title=f"{case}: the periodic 24 h optimum")
        axes[1, j].set(xlabel="t [h]", ylabel="D [h^-1]")
        for ax in axes[:, j]:
            ax.legend(fontsize=7)
    return fig


def _gain(v: float) -> str:
    return f"{round(v, 4) + 0.0:+.4f}"  # + 0.0: a gain within the solver's tolerance of 0 reads +0.0000


def _share(s: dict, seeds: int) -> str:
    return f"{100 * s['mean']:.2f}" + (f" ± {100 * s['sd']:.2f}" if seeds > 1 else " (n = 1)")


def _brief(b: dict | None) -> str:
    return "—" if b is None else f"{b['value_day']:.4f} ({b['q_led_mean']:.0f})"


def _actuator_section(doc: Document, st: LightStudy, fig: str | None) -> None:
    act = st.actuator
    doc.heading("Light as an actuator, dynamic: the optimum over (D, q_led)")
    doc.para("The incident light is q0 = ambient + q_led, both inputs held over each sample interval; the value per "
             "m^2 of lit face is biomass price x L x net production - the LEDs' electricity (Prices.light_cost of "
             "q_led; the ambient light is free), with the LED's range and its rate limit as constraints "
             "(pbrlab.optimal.light, IPOPT on the simulator's RK4 step). daylight + LED: the day/night light with an "
             f"LED supplement 0..{config.get('light.q0_max'):g}; led: the LED alone, "
             f"{config.get('light.q0_min'):g}..{config.get('light.q0_max'):g} µmol m^-2 s^-1. The periodic 24 h "
             "regime (X(24 h) = X(0)): value per day [cu m^-2 d^-1] and, in brackets, the mean LED light "
             "[µmol m^-2 s^-1]; with light control, with the LED held at its best constant, without an LED.")
    rows = [[r["case"], f"{r['electricity']:g}", _brief(r["control"]), _brief(r["best"]), _brief(r["none"]),
             _gain(r["gain_best"]), "—" if r["gain_none"] is None else _gain(r["gain_none"]),
             f"{r['control']['energy_day']:.3f}"] for r in act["periodic"]]
    doc.table(["case", "electricity [cu/kWh]", "light control", "LED at its best constant", "no LED",
               "gain over the constant [cu m^-2 d^-1]", "gain over no LED [cu m^-2 d^-1]",
               "LED energy [kWh m^-2 d^-1]"], rows)
    if fig is not None:
        doc.image(fig, "The periodic optimum with light control: q_led(t) and D(t) over the day")
    if "mpc" in act:
        r0 = act["mpc"][0]
        doc.para(f"The two-input economic MPC (EconomicMPC(..., led=, prices=)), horizon 24 h, re-solved every "
                 f"0.5 h, in closed loop over each scenario's horizon from its X0 ({100 * st.noise:g} % noise, "
                 f"{r0['seeds']} seed(s)), against the open-loop optimum of net value over the same horizon and "
                 "X0 (its inputs replayed through the RK4 quadrature).")
        doc.table(["case", "electricity [cu/kWh]", "optimum [cu m^-2]", "MPC's share [%]",
                   "mean q_led MPC / optimum [µmol m^-2 s^-1]", "failed solves", "mean solve [s]"],
                  [[r["case"], f"{r['electricity']:g}", f"{r['optimum']:.4f}",
                    _share(r["share"], r["seeds"]),
                    f"{r['q_led_mean']:.0f} / {r['q_led_opt']:.0f}", f"{r['failures']}",
                    f"{r['solve_time']:.2f}"] for r in act["mpc"]])


def _case2_section(doc: Document, st: LightStudy) -> None:
    doc.heading("Specific-growth-rate control on case 2")
    doc.para("daylight (the paper's case 2, 50 h): mu_ref(t) = mu(0.175, q0(t)), the plant's mu at the paper's "
             "X reference under the day/night light, so that holding mu is holding X at 0.175. The growth-rate "
             "law tracks it (K_mu as on case 1); the paper's iP regulates X on X_ref = 0.175 and is scored on the "
             "same figures; the offset is relative to the mean mu_ref over the last 5 h.")
    rows = [[r["design"], f"{r['IAE_mu'][0]:.4f} ± {r['IAE_mu_sd'][0]:.4f}",
             f"{r['offset_mu_pct'][0]:+.2f} ± {r['offset_mu_pct_sd'][0]:.2f}", f"{r['X_end'][0]:.4f}"]
            for r in st.case2["rows"]]
    doc.table(["design", "IAE_mu 0..50 h [-]", "mu offset [%]", "X at 50 h [kg m^-3]"], rows)


def _loop_section(doc: Document, st: LightStudy, fig: str) -> None:
    lp = st.loop
    doc.heading("The back-light rule in closed loop")
    doc.para("BacklightController (pbrlab.control.backlight): the PI of pbrlab.control.pi on the optical depth "
             "ln(q0 / G(L)), G(L) read by the photodiode behind the reactor, e = ln G_t - ln G(L), by the dilution "
             "rate with the light fixed; no kinetic model in its law. Its target G_t is the compensation irradiance "
             "of Table 1 at the first sample's light, computed once. "
             f"Photodiode noise {100 * lp['light_noise']:g} %, y noise {100 * lp['noise']:g} % (read by the "
             f"model-based law), {lp['seeds']} seeds (mean ± sd, ddof = 1), X(0) = {lp['X0']:g} kg m^-3.")
    doc.para(f"Constant light, {lp['hours']:g} h: P is the net production per hour over the last {lp['window']:g} h "
             "(harvest + X(T) - X(T - window), RK4 quadrature under the D applied); X the mean over that window. "
             "The model-based law holds X*(q0) (its reference). P_gamma and P* are the steady states at gamma = 1 "
             "and on the setpoint map.")
    rows = []
    for r in lp["constant"]:
        b, m = r["backlight"], r["model-based"]
        rows.append([f"{r['q0']:g}", f"{r['X_gamma']:.4f}", f"{b['X']['mean']:.4f} ± {b['X']['sd']:.4f}",
                     f"{r['P_gamma']:.6f}", f"{b['P']['mean']:.6f} ± {b['P']['sd']:.6f}",
                     f"{m['X']['mean']:.4f}", f"{m['P']['mean']:.6f}", f"{r['P_opt']:.6f}",
                     f"{100 * b['P']['mean'] / r['P_opt']:.2f}", f"{100 * b['P']['mean'] / m['P']['mean']:.2f}"])
    doc.table(["q0 [µmol m^-2 s^-1]", "X_gamma [kg m^-3]", "X back-light loop [kg m^-3]", "P_gamma [kg m^-3 h^-1]",
               "P back-light loop [kg m^-3 h^-1]", "X model-based on X* [kg m^-3]",
               "P model-based on X* [kg m^-3 h^-1]", "P* [kg m^-3 h^-1]", "loop / P* [%]",
               "loop / model-based [%]"], rows)
    if lp["daylight"]:
        doc.para(f"daylight (50 h): net production as a share of the dynamic optimum ({lp['optimum_net']:.4f} "
                 "kg m^-3, IPOPT on the plant, no noise), as in pbrlab study adaptive; TV = sum |ΔD|.")
        rows = [[r["design"] + ("" if r["G_target"] is None else f", G_t = {r['G_target']:.3f}"),
                 f"{100 * r['share']['mean']:.2f} ± {100 * r['share']['sd']:.2f}",
                 f"{r['TV']['mean']:.2f}", f"{r['X_min']:.4f}", f"{r['washouts']}"] for r in lp["daylight"]]
        doc.table(["design", "share of the optimum [%]", "TV of D [h^-1]", "lowest X [kg m^-3]", "washouts"], rows)
    doc.image(fig, "X(t) and D(t) of seed 0: at q0 = 600 and on daylight")


def _margins(st: LightStudy) -> str:
    m = st.mu_law["margins"]
    if any(v is None for v in m.values()):
        return "their gain margins need python-control (pip install 'pbrlab[lti]')"
    return ("the gain margins of the sampled loop (pbrlab.interop.lti, at q0 = "
            f"{st.mu_law['q0']:g} and the first mu_ref) are " + " and ".join(f"{v:.3f}" for v in m.values())
            + ": a pump that much stronger than commanded makes the loop oscillate")


def light_document(st: LightStudy, figs: dict[str, str]) -> Document:
    """The page of the study (Markdown and HTML from one source).

    Parameters
    ----------
    st : LightStudy
        The study.
    figs : dict of str to str
        Figure paths relative to the page, by role (``backlight``, ``value``, ``mu``, ``loop``, ``actuator``).
    """
    doc = Document("pbrlab study light: the back-light rule, the value of light, specific-growth-rate control")
    b = st.backlight
    doc.heading("The back-light rule at steady state")
    doc.para("G_c: the local irradiance where J_O2(G) of eq. (4) changes sign (Table 1's kinetics, Ea acclimated "
             "to q0). X_gamma: the biomass with G(L) = G_c (gamma = 1), D_gamma = mu(X_gamma) holds it. "
             "X*, D*, P*: the productivity-optimal steady state (the setpoint map).")
    doc.table(["q0 [µmol m^-2 s^-1]", "G_c [µmol m^-2 s^-1]", "X_gamma [kg m^-3]", "D_gamma [h^-1]",
               "P_gamma [kg m^-3 h^-1]", "X* [kg m^-3]", "P* [kg m^-3 h^-1]", "P_gamma / P* [%]"],
              [[f"{b.q0[i]:g}", f"{b.G_c[i]:.3f}", f"{b.X[i]:.4f}", f"{b.D[i]:.4f}", f"{b.P[i]:.5f}",
                f"{b.X_opt[i]:.4f}", f"{b.P_opt[i]:.5f}", f"{100 * b.ratio[i]:.2f}"] for i in range(b.q0.size)])
    doc.image(figs["backlight"], "X_gamma against X*(q0), and the productivity ratio over the range")
    p = st.prices
    doc.heading("The value of light as an actuator")
    doc.para(f"Net value = biomass price x L x r_X - electricity price x q0 / (1000 eta), per m^2 of lit face and "
             f"hour (per m^3 of culture: divided by L = {TakacheModel().params.L:g} m); biomass {p.biomass:g} cu/kg, "
             f"LEDs {p.efficiency:g} µmol/J, LED range {config.get('light.q0_min'):g}.."
             f"{config.get('light.q0_max'):g} µmol m^-2 s^-1. With light control: the optimum over (X, q0); "
             f"without: X*(q0) at q0 held at {' or '.join(st.value[0]['fixed'])}. The gain of control is the "
             "optimum's value less the held light's.")
    rows = []
    for r in st.value:
        o = r["optimum"]
        rows.append([f"{r['electricity']:g}", f"{o['q0']:.0f}", f"{o['X']:.4f}", f"{o['D']:.4f}", f"{o['power']:.0f}",
                     f"{o['value']:.4f}", f"{o['value_volume']:.3f}",
                     *[f"{h['value']:.4f} ({r['gain'][k]:+.4f})" for k, h in r["fixed"].items()]])
    doc.table(["electricity [cu/kWh]", "q0 opt [µmol m^-2 s^-1]", "X opt [kg m^-3]", "D opt [h^-1]",
               "LED power [W m^-2]", "value [cu m^-2 h^-1]", "value [cu m^-3 h^-1]",
               *[f"held at {k} [cu m^-2 h^-1] (gain of control)" for k in st.value[0]["fixed"]]], rows)
    doc.image(figs["value"], "Net value of the optimal steady state at each light, three electricity prices")
    doc.heading("Specific-growth-rate control on case 1")
    doc.para(f"Light 600 -> 100 µmol m^-2 s^-1 at 30 h. mu_ref = mu(0.38, 600) = {st.mu_ref[0]:.5f} then "
             f"mu(0.17, 100) = {st.mu_ref[1]:.5f} h^-1 (the plant's mu at the paper's X references). The "
             "growth-rate law (model-free: mu_hat the algebraic estimate of d ln y/dt + D over "
             f"{st.mu_law['tau_mu']:g} h, D = mu_ref + K_mu (mu_ref - mu_hat)) tracks mu_ref at its default "
             f"K_mu = {st.mu_law['K_mu']:g} and at a faster K_mu = {FAST_K_MU:g}; {_margins(st)}; "
             "the paper's iP regulates X on the X references "
             f"and is scored on the same figures. {100 * st.noise:g} % noise, {st.seeds} seeds (mean ± sd, ddof = 1); "
             "IAE_mu = int |mu - mu_ref| dt on the plant's true mu; offset over the last 5 h of each phase.")
    rows = []
    for r in st.mu_rows:
        for i, (a, e) in enumerate(zip(r["start"], r["end"])):
            rows.append([r["design"], f"{a:g}..{e:g}", f"{r['IAE_mu'][i]:.4f} ± {r['IAE_mu_sd'][i]:.4f}",
                         f"{r['offset_mu_pct'][i]:+.2f} ± {r['offset_mu_pct_sd'][i]:.2f}",
                         f"{r['X_end'][i]:.4f}"])
    doc.table(["design", "phase [h]", "IAE_mu [-]", "mu offset [%]", "X at the phase end [kg m^-3]"], rows)
    doc.image(figs["mu"], "mu(t) and X(t) of the first seed")
    if st.case2:
        _case2_section(doc, st)
    _loop_section(doc, st, figs["loop"])
    if st.actuator:
        _actuator_section(doc, st, figs.get("actuator"))
    if "led_loop" in st.actuator:
        led_section(doc, st.actuator["led_loop"], figs.get("led"))
    doc.para(f"Computed in {st.seconds:.1f} s.")
    return doc


def light_main(out: str | Path | None = None, say: Callable[[str], None] = print, *, seeds: int = 5,
               mpc: bool = False) -> Path:
    """The ``pbrlab study light`` command: compute, draw and write the study into ``out``; return it.

    Parameters
    ----------
    out : str or Path, optional
        Output folder (default ``results/light``), replaced whole or left untouched.
    say : callable
        Progress lines.
    seeds : int
        Noise seeds of the case-1 runs (a count, >= 1).
    mpc : bool
        Also run the two-input MPC in closed loop (one seed; minutes).

    Raises
    ------
    ValueError
        One line: a bad folder or count (the CLI prints it and exits with status 2).
    """
    seeds = checks.integer("seeds", seeds, low=1)
    out = Path("results/light" if out is None else out)
    check_output_dir(out)
    with output_dir(out) as tmp:
        st = run_light(seeds=seeds, mpc=mpc, say=say)
        (tmp / "figures").mkdir()
        figs = {"backlight": "figures/backlight.png", "value": "figures/value.png", "mu": "figures/mu.png",
                "loop": "figures/loop.png", "actuator": "figures/actuator.png", "led": "figures/led.png"}
        save(actuator_figure(st), tmp / figs["actuator"])
        save(led_figure(st.actuator["led_loop"]), tmp / figs["led"])
        save(backlight_figure(st), tmp / figs["backlight"])
        save(value_figure(st), tmp / figs["value"])
        save(mu_figure(st), tmp / figs["mu"])
        save(loop_figure(st), tmp / figs["loop"])
        doc = light_document(st, figs)
        (tmp / "light.md").write_text(doc.markdown())
        (tmp / "light.html").write_text(doc.html())
        b = st.backlight
        data = {"backlight": {k: np.asarray(getattr(b, k)).tolist() for k in vars(b)},
                "value": st.value, "mu_ref": st.mu_ref, "mu": st.mu_rows, "noise": st.noise, "seeds": st.seeds,
                "prices": vars(st.prices), "seconds": st.seconds,
                "backlight_loop": {k: v for k, v in st.loop.items() if k != "runs"}, "mu_case2": st.case2["rows"],
                "actuator": {k: v for k, v in st.actuator.items() if k not in ("plans", "led_loop")},
                "led_loop": {"constant": led_rows(st.actuator["led_loop"]),
                             "daylight": st.actuator["led_loop"].get("daylight")}}
        (tmp / "light.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    say(f"light study in {out}")
    return out


__all__ = ["actuator_figure", "backlight_figure", "light_document", "light_main", "loop_figure", "mu_figure",
           "value_figure"]
