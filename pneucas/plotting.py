"""Thesis-style figures of simulated runs (matplotlib, Agg backend, written to files).

One parametrized piece draws every figure: a figure is a list of panels, a panel a y-label and
the columns it shows.  The panel sets of the thesis figures are named here.
"""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .result import SimResult, atomic_write  # noqa: E402

__all__ = ["Panel", "plot_panels", "envelope", "save_figure", "OPEN_LOOP_PANELS", "CLOSED_LOOP_PANELS", "closed_loop_panels",
           "with_estimate_errors", "plot_flow_map", "plot_message"]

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


_POSITION: Panel = ("x_p [mm]", (("x_p", "x_p", 1e3), ("x_d", "x_d", 1e3)))
_ERROR: Panel = ("e [mm]", (("e", "e = x_p - x_d", 1e3),))
_CONTROL: Panel = ("u [V]", (("u", "u", 1.0),))
_PRESSURES: Panel = ("pressure [kPa]", (("P1", "P1", 1e-3), ("P2", "P2", 1e-3)))
_VELOCITY: Panel = ("v_p [m/s]", (("v_p", "v_p", 1.0), ("xd1", "x_d'", 1.0)))
_FRICTION: Panel = ("F_f [N]", (("F_f", "F_f", 1.0),))

CLOSED_LOOP_PANELS: dict[str, tuple[Panel, ...]] = {
    # Figs. 6.7, 6.9, 6.10, ...: position and reference, position error, control signal.
    "tracking": (_POSITION, _ERROR, _CONTROL),
    # Figs. 6.8, 6.13, ... ("continued"): chamber pressures, velocity, friction.
    "states": (_PRESSURES, _VELOCITY, _FRICTION),
    # Figs. 6.38, 6.40: simulated and estimated friction, estimate error.
    "friction_estimate": (
        ("friction [N]", (("F_f", "F_f (simulated)", 1.0), ("F_f_hat", "F_f_hat (estimate)", 1.0))),
        ("F_f_hat - F_f [N]", (("F_f_err", "F_f_hat - F_f", 1.0),)),
    ),
    # Figs. 6.42, 6.44: simulated and estimated acceleration, estimate error.
    "acceleration_estimate": (
        ("acceleration [m/s^2]", (("a_p", "a_p (simulated)", 1.0), ("a_hat", "a_hat (estimate)", 1.0))),
        ("a_hat - a_p [m/s^2]", (("a_err", "a_hat - a_p", 1.0),)),
    ),
    # Figs. 6.47, 6.49: simulated and estimated chamber pressures, estimate errors.
    "pressure_estimate": (
        ("pressure [kPa]", (("P1", "P1", 1e-3), ("P1_hat", "P1_hat", 1e-3), ("P2", "P2", 1e-3),
                            ("P2_hat", "P2_hat", 1e-3))),
        ("estimate error [kPa]", (("P1_err", "P1_hat - P1", 1e-3), ("P2_err", "P2_hat - P2", 1e-3))),
    ),
}
"""Panel sets of the chapter-6 closed-loop figures (columns ``*_err`` and ``xd1`` come from
:func:`with_estimate_errors`)."""

_ERRORS = {"F_f_err": ("F_f_hat", "F_f", "N"), "a_err": ("a_hat", "a_p", "m/s^2"),
           "P1_err": ("P1_hat", "P1", "Pa"), "P2_err": ("P2_hat", "P2", "Pa")}


def with_estimate_errors(res: SimResult) -> SimResult:
    """``res`` with the estimate errors ``F_f_err = F_f_hat - F_f``, ``a_err = a_hat - a_p``,
    ``P1_err``, ``P2_err`` (where the estimates exist) and the reference velocity ``xd1`` (for
    closed-loop runs) added as columns."""
    has = set(res.columns)
    names, cols, units = [], [], {}
    for name, (est, true, unit) in _ERRORS.items():
        if est in has and true in has and name not in has:
            names.append(name)
            cols.append(res[est] - res[true])
            units[name] = unit
    traj = res.info.get("trajectory")
    if "x_d" in has and "xd1" not in has and traj is not None:
        names.append("xd1")
        cols.append(np.asarray(_reference_map(traj, res.t.size)(res.t[None, :]))[1])
        units["xd1"] = "m/s"
    if not names:
        return res
    return SimResult(res.t, res.columns + tuple(names), np.column_stack([res.data] + cols),
                     {**res.units, **units}, dict(res.info))


@functools.lru_cache(maxsize=8)
def _reference_map(trajectory: str, n: int):
    from .references import reference

    return reference(trajectory).function.map(n)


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
        # the law's estimate: its model part (A2 P_L - F_hat)/M ((5.29), (5.134)) departs from a_p by the
        # friction-estimate error over M and by pressure noise, so it may swing where a_p does not
        panels.append(("acceleration [m/s^2]", (("a_p", "a_p", 1.0),
                                               ("a_hat", "a_hat (law's estimate: off by (F_f - F_f_hat)/M)", 1.0))))
    return tuple(panels)


def envelope(t: np.ndarray, y: np.ndarray, buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation: per bucket of consecutive samples keep its minimum and maximum, in
    time order, so a line drawn from ``buckets`` buckets looks the same as the full one at
    figure resolution (chattering stays visible).  Short series are returned unchanged."""
    k = int(np.ceil(t.size / max(int(buckets), 1)))
    if k <= 2:
        return t, y
    m = t.size // k * k
    tb, yb = t[:m].reshape(-1, k), y[:m].reshape(-1, k)
    i_min, i_max = yb.argmin(axis=1), yb.argmax(axis=1)
    lo, hi = np.minimum(i_min, i_max), np.maximum(i_min, i_max)
    rows = np.arange(tb.shape[0])
    ts = np.column_stack([tb[rows, lo], tb[rows, hi]]).ravel()
    ys = np.column_stack([yb[rows, lo], yb[rows, hi]]).ravel()
    return np.concatenate([ts, t[m:]]), np.concatenate([ys, y[m:]])


def plot_panels(res: SimResult, panels, title: str = "", *, max_points: int | None = None, tight: bool = True):
    """One figure with a row per panel, time on the shared x axis; returns the Figure.

    A column the run does not have is skipped (a panel left empty says so).  ``max_points``
    draws each line from at most that many points (min/max :func:`envelope`); ``tight=False``
    uses fixed margins instead of ``tight_layout`` (faster)."""
    has = set(res.columns) | {"t"}
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.3 * len(panels) + 0.6), sharex=True, squeeze=False)
    for ax, (ylabel, lines) in zip(axes[:, 0], panels):
        lines = tuple(line for line in lines if line[0] in has)
        for column, label, scale in lines:
            t, y = res.t, res[column] * scale
            if max_points is not None:
                t, y = envelope(t, y, max_points // 2)
            ax.plot(t, y, label=label, lw=1.0)
        if not lines:
            ax.text(0.5, 0.5, "not available in this run", ha="center", va="center", transform=ax.transAxes)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(lines) > 1:
            ax.legend(loc="upper right", fontsize=8)  # "best" is timed: a warning under load
    axes[-1, 0].set_xlabel("t [s]")
    if title:
        fig.suptitle(title, fontsize=10 if "\n" in title else 12)
    if tight:
        fig.tight_layout()
    else:
        height = fig.get_figheight()
        fig.subplots_adjust(left=0.11, right=0.97, bottom=0.45 / height, top=1.0 - (0.75 if title else 0.25) / height,
                            hspace=0.12)
    return fig


def plot_flow_map(params, title: str = "", n: int = 400):
    """Fig. 6.45: mass flow into a chamber against its pressure, (a) charging from ``P_s``,
    (b) discharging to ``P_atm``, for five spool openings; from :mod:`pneucas.plant.flow`.
    Returns the Figure."""
    import casadi as ca

    from .plant.flow import chamber_mass_flow

    A, P = ca.SX.sym("A"), ca.SX.sym("P")
    mdot = ca.Function("mdot", [A, P], [chamber_mass_flow(A, P, params.P_s, params.P_atm, params.C_d, params.T,
                                                          params.R, params.r)])
    P_grid = np.linspace(params.P_atm, params.P_s, n)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), squeeze=False)
    for ax, sign, name in zip(axes[0], (1.0, -1.0), ("(a) charging: P_s -> chamber", "(b) discharging: chamber -> P_atm")):
        for frac in (0.2, 0.4, 0.6, 0.8, 1.0):
            A_v = sign * frac * params.w * params.x_v_max
            m = np.array(mdot.map(n)(A_v, P_grid[None, :])).ravel()
            ax.plot(P_grid * 1e-3, m * 1e3, lw=1.2, label=f"|A_v| = {abs(A_v) * 1e6:.1f} mm^2")
        ax.set_xlabel("chamber pressure P [kPa]")
        ax.set_ylabel("mass flow into the chamber [g/s]")
        ax.set_title(name, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_message(title: str, message: str):
    """A placeholder figure saying why a figure could not be drawn (e.g. a failed run)."""
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.axis("off")
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, fontsize=10)
    fig.suptitle(title)
    return fig


def save_figure(fig, path: str | Path, dpi: float = 110) -> None:
    """Save ``fig`` as PNG atomically and close it."""
    try:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi), mode="wb")
    finally:
        plt.close(fig)
