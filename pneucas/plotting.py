"""Thesis-style figures of simulated runs (matplotlib, Agg backend, written to files).

One parametrized piece draws every figure: a figure is a list of panels, a panel a y-label and
the columns it shows.  The panel sets of the thesis figures are named here.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .result import SimResult, atomic_write  # noqa: E402

__all__ = ["Panel", "plot_panels", "save_figure", "OPEN_LOOP_PANELS", "closed_loop_panels"]

Panel = tuple[str, tuple[tuple[str, str, float], ...]]
"""``(y-label, ((column, legend label, scale), ...))``: columns drawn times ``scale``."""

OPEN_LOOP_PANELS: dict[str, tuple[Panel, ...]] = {
    # Figs. 6.1 / 6.3: control signal, position and velocity.
    "motion": (
        ("u [V]", (("u", "u", 1.0),)),
        ("x_p [mm]", (("x_p", "x_p", 1e3),)),
        ("v_p [m/s]", (("v_p", "v_p", 1.0),)),
    ),
    # Figs. 6.2 / 6.4: pressures and friction.
    "pressure_friction": (
        ("pressure [kPa]", (("P1", "P1", 1e-3), ("P2", "P2", 1e-3))),
        ("F_f [N]", (("F_f", "F_f", 1.0),)),
    ),
}


def closed_loop_panels(res: SimResult) -> tuple[Panel, ...]:
    """Panels of the chapter-6 figures for a closed-loop run: position and reference, error,
    control signal, pressures (and estimates), velocity, friction (and estimate), acceleration
    (and estimate) — the estimate panels only when the run has them."""
    has = set(res.columns)
    panels = [
        ("x_p [mm]", (("x_p", "x_p", 1e3), ("x_d", "x_d", 1e3))),
        ("e [mm]", (("e", "e", 1e3),)),
        ("u [V]", (("u", "u", 1.0),)),
        ("pressure [kPa]", tuple((c, c, 1e-3) for c in ("P1", "P2", "P1_hat", "P2_hat") if c in has)),
        ("v_p [m/s]", (("v_p", "v_p", 1.0),)),
        ("friction [N]", (("F_f", "F_f", 1.0),) + ((("F_f_hat", "F_f_hat", 1.0),) if "F_f_hat" in has else ())),
    ]
    if "a_hat" in has:
        panels.append(("acceleration [m/s^2]", (("a_p", "a_p", 1.0), ("a_hat", "a_hat", 1.0))))
    return tuple(panels)


def plot_panels(res: SimResult, panels, title: str = ""):
    """One figure with a row per panel, time on the shared x axis; returns the Figure."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.3 * len(panels) + 0.6), sharex=True, squeeze=False)
    for ax, (ylabel, lines) in zip(axes[:, 0], panels):
        for column, label, scale in lines:
            ax.plot(res.t, res[column] * scale, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(lines) > 1:
            ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def save_figure(fig, path: str | Path) -> None:
    """Save ``fig`` as PNG atomically and close it."""
    try:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), mode="wb")
    finally:
        plt.close(fig)
