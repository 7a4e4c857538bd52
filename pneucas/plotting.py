"""Thesis-style figures of simulated runs (matplotlib, Agg backend, written to files)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .result import SimResult, atomic_write  # noqa: E402

__all__ = ["plot_open_loop", "save_figure"]


def save_figure(fig, path: str | Path) -> None:
    """Save ``fig`` as PNG atomically and close it."""
    try:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), mode="wb")
    finally:
        plt.close(fig)


def plot_open_loop(res: SimResult, title: str | None = None):
    """Figs. 6.1-6.4 in one figure: input, position and velocity, pressures, friction."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    t = res.t
    axes[0].plot(t, res.u, label="u (commanded)")
    axes[0].set_ylabel("u [V]")
    ax = axes[1]
    ax.plot(t, res.x_p * 1e3, label="x_p")
    ax.set_ylabel("x_p [mm]")
    ax2 = ax.twinx()
    ax2.plot(t, res.v_p, color="C1", label="v_p")
    ax2.set_ylabel("v_p [m/s]", color="C1")
    axes[2].plot(t, res.P1 / 1e3, label="P1")
    axes[2].plot(t, res.P2 / 1e3, label="P2")
    axes[2].set_ylabel("pressure [kPa]")
    axes[2].legend(loc="upper right")
    axes[3].plot(t, res.F_f, color="C3")
    axes[3].set_ylabel("F_f [N]")
    axes[3].set_xlabel("t [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.suptitle(title or f"open loop: {res.info.get('input')} input, friction {res.info.get('friction')}")
    fig.tight_layout()
    return fig
