"""The paper's figures, drawn with matplotlib's object API (no pyplot, no global state)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from ..setpoint import Setpoint


def save(fig: Figure, path: str | Path) -> None:
    """Write a figure through a temporary file, so that ``path`` is never half-written."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    try:
        fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


PAPER_TEXT_SETPOINTS = {100.0: 0.17, 600.0: 0.38}
"""X* [kg m^-3] the paper's text reads off its Fig. 1, at q0 [µmol m^-2 s^-1]."""


def setpoint_figure(maps: dict[str, Setpoint]) -> Figure:
    """Fig. 1: X*, D* and P* against q0, one line per model, and the values of the paper's text."""
    fig = Figure(figsize=(10, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    styles = ["-", "--", ":", "-."]
    for (label, sp), ls in zip(maps.items(), styles):
        axes[0].plot(sp.q0, sp.X, ls, label=label)
        axes[1].plot(sp.q0, sp.D, ls, label=label)
        axes[2].plot(sp.q0, sp.P * 1e3, ls, label=label)
    axes[0].plot(list(PAPER_TEXT_SETPOINTS), list(PAPER_TEXT_SETPOINTS.values()), "ko",
                 mfc="none", label="paper's text")
    for ax, ylab in zip(axes, ("X* [kg m$^{-3}$]", "D* [h$^{-1}$]", "P* = D*X* [g m$^{-3}$ h$^{-1}$]")):
        ax.set_xlabel("q$_0$ [µmol m$^{-2}$ s$^{-1}$]")
        ax.set_ylabel(ylab)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Fig. 1 - productivity-optimal setpoints at constant light")
    return fig
