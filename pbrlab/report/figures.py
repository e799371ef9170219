"""The paper's figures, drawn with matplotlib's object API (no pyplot, no global state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io import replace_atomically
from ..setpoint import Setpoint
from ..simulate import Trajectory
from ..study.paper import PAPER_TEXT_SETPOINTS


def save(fig: Figure, path: str | Path) -> None:
    """Write a figure through a temporary file, so that ``path`` is never half-written."""
    path = Path(path)
    replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=100, format=path.suffix.lstrip(".") or "png"))


def setpoint_figure(maps: dict[str, Setpoint]) -> Figure:
    """Fig. 1: X*, D* and P* against q0, one line per model, and the values of the paper's text."""
    fig = Figure(figsize=(10, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    styles = ["-", "--", ":", "-."]
    for (label, sp), ls in zip(maps.items(), styles):
        axes[0].plot(sp.q0, sp.X, ls, label=label)
        axes[1].plot(sp.q0, sp.D, ls, label=label)
        axes[2].plot(sp.q0, sp.P, ls, label=label)
    axes[0].plot(list(PAPER_TEXT_SETPOINTS), list(PAPER_TEXT_SETPOINTS.values()), "ko",
                 mfc="none", label="paper's text")
    for ax, ylab in zip(axes, ("X* [kg m$^{-3}$]", "D* [h$^{-1}$]", "P* = D*X* [kg m$^{-3}$ h$^{-1}$]")):
        ax.set_xlabel("q$_0$ [µmol m$^{-2}$ s$^{-1}$]")
        ax.set_ylabel(ylab)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Fig. 1 - productivity-optimal setpoints at constant light")
    return fig


def block_diagram() -> Figure:
    """Fig. 2: the sampled-data loop (setpoint map, controller, ZOH, plant, sensor)."""
    fig = Figure(figsize=(9, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.set_xlim(0, 10)
    ax.set_ylim(0, 4)
    ax.axis("off")
    boxes = {
        "map": (0.2, 2.4, "setpoint map\nX*(q$_0$)  (Fig. 1)"),
        "ctrl": (2.7, 2.4, "controller\nmodel-based / iP / PI"),
        "zoh": (5.0, 2.4, "ZOH, clip\n0 ≤ D ≤ 0.5 h$^{-1}$"),
        "plant": (7.3, 2.4, "PBR plant\ndX/dt = r$_X$ - D X"),
        "sensor": (5.0, 0.4, "sensor, T$_s$ = 6 min\ny = X (1 + 0.01 ε)"),
    }
    w, h = 2.0, 1.0
    for x, y, text in boxes.values():
        ax.add_patch(_box(x, y, w, h))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=9)

    def arrow(x0, y0, x1, y1, label=None, dy=0.15):
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0), arrowprops={"arrowstyle": "->", "lw": 1.2})
        if label:
            ax.text((x0 + x1) / 2, (y0 + y1) / 2 + dy, label, ha="center", fontsize=9)

    arrow(2.2, 2.9, 2.7, 2.9, "y$_r$")
    arrow(4.7, 2.9, 5.0, 2.9, "D$_k$")
    arrow(7.0, 2.9, 7.3, 2.9, "D(t)")
    arrow(9.3, 2.9, 9.7, 2.9, "X")
    ax.plot([9.5, 9.5, 7.0], [2.9, 0.9, 0.9], color="k", lw=1.2)
    arrow(9.5, 0.9, 7.0, 0.9)
    ax.plot([5.0, 3.7], [0.9, 0.9], color="k", lw=1.2)
    arrow(3.7, 0.9, 3.7, 2.4, "y$_k$", dy=0)
    ax.text(8.3, 3.75, "q$_0$(t)", ha="center", fontsize=9)
    arrow(8.3, 3.65, 8.3, 3.4)
    ax.text(1.2, 3.75, "q$_0$", ha="center", fontsize=9)
    arrow(1.2, 3.65, 1.2, 3.4)
    fig.suptitle("Fig. 2 - block diagram of the sampled-data control loop")
    return fig


def _box(x: float, y: float, w: float, h: float):
    from matplotlib.patches import FancyBboxPatch

    return FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc="#eef3fa", ec="#335")


def response_figure(runs: dict[str, Trajectory], title: str, light: bool = False) -> Figure:
    """Fig. 3/5: X (with reference) and D panels, one line per run; optionally q0.

    The legend sits outside the panels, below them, so it covers no curve and no title.
    """
    n = 3 if light else 2
    fig = Figure(figsize=(10, 2.6 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True)
    first = next(iter(runs.values()))
    axes[0].plot(first.t, first.y_ref, "k--", lw=1.2, label="reference")
    for label, tr in runs.items():
        (line,) = axes[0].plot(tr.t, tr.X, lw=1.3, label=label)
        axes[1].step(tr.t, tr.D, where="post", lw=1.0, color=line.get_color())
    axes[0].set_ylabel("X [kg m$^{-3}$]")
    axes[1].set_ylabel("D [h$^{-1}$]")
    if light:
        axes[2].plot(first.t, first.q0, color="#c80")
        axes[2].set_ylabel("q$_0$ [µmol m$^{-2}$ s$^{-1}$]")
    axes[-1].set_xlabel("t [h]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    fig.suptitle(title)
    return fig


def light_figure(t: np.ndarray, q0: np.ndarray) -> Figure:
    """Fig. 4: the incident light of the day/night case."""
    fig = Figure(figsize=(7, 2.8), layout="constrained")
    ax = fig.subplots()
    ax.plot(t, q0, color="#c80")
    ax.set_xlabel("t [h]")
    ax.set_ylabel("q$_0$ [µmol m$^{-2}$ s$^{-1}$]")
    ax.grid(alpha=0.3)
    fig.suptitle("Fig. 4 - incident light, day/night case (night 100, noon 1000, sun 6-18 h)")
    return fig


def followed_figure(study) -> Figure:
    """X and D on the day/night cycle: constant y_ref = 0.175 vs the followed X*(q0(t)).

    ``study`` is a :class:`pbrlab.study.beyond.FollowedStudy`.
    """
    fig = Figure(figsize=(10, 6.2), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    ref = study.reference
    axes[0].plot(ref.t, ref.target, ":", color="k", lw=1.2, label="X*(q$_0$(t)), plant")
    axes[0].plot(ref.t, ref.X, "--", color="k", lw=1.2, label="attainable reference")
    axes[0].axhline(0.175, color="0.5", lw=1.0, ls="--", label="constant reference 0.175")
    styles = {"daylight": ":", "daylight-followed": "-"}
    for (name, kind), (t, X, D) in study.trajectories.items():
        if kind == "pi":
            continue
        lab = f"{kind}, {'followed' if name == 'daylight-followed' else 'constant'}"
        (line,) = axes[0].plot(t, X, styles[name], lw=1.2, label=lab)
        axes[1].step(t, D, where="post", ls=styles[name], lw=0.9, color=line.get_color(), label=lab)
    axes[1].step(ref.t[:-1], ref.D, where="post", color="k", lw=1.0, label="perfect-knowledge pump")
    axes[0].set_ylabel("X [kg m$^{-3}$]")
    axes[1].set_ylabel("D [h$^{-1}$]")
    axes[1].set_xlabel("t [h]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"Day/night cycle: following X*(q$_0$(t)) vs a constant reference ({study.noise:.0%} noise, "
                 "seed 0)")
    return fig
