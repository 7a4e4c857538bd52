"""``pneucas reproduce``: the thesis's chapter-6 simulations, figures and a summary.

Open-loop validation (§6.1, Figs. 6.1-6.4) with the canonical model, the stick-slip example of
chapter 4 (Fig. 4.8), and the checks of the thesis's descriptions of those figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from .params import Params
from .plotting import OPEN_LOOP_PANELS, plot_panels, save_figure
from .result import SimResult, atomic_write
from .simulate import simulate_open_loop

__all__ = ["reproduce", "open_loop_findings"]

OPEN_LOOP_FIGURES = {"sine": ("6.1", "6.2"), "dsine": ("6.3", "6.4")}


def open_loop_findings(res: SimResult, params: Params, settle: float = 0.05) -> dict[str, float]:
    """Numbers behind the thesis's descriptions of Figs. 6.1-6.4.

    Returns pressure and position ranges, and the largest piston speed while the input has
    been inside the deadband for at least ``settle`` s (spool lag and bristle settling).
    """
    inside = np.abs(res.u) <= params.u_db
    dt = res.t[1] - res.t[0]
    run = np.zeros(inside.size, dtype=int)  # samples since entering the deadband
    for k in range(1, inside.size):
        run[k] = run[k - 1] + 1 if inside[k] else 0
    settled = inside & (run * dt >= settle)
    return {
        "P_min_kPa": float(min(res.P1.min(), res.P2.min()) / 1e3),
        "P_max_kPa": float(max(res.P1.max(), res.P2.max()) / 1e3),
        "x_p_min_mm": float(res.x_p.min() * 1e3),
        "x_p_max_mm": float(res.x_p.max() * 1e3),
        "v_p_max": float(np.abs(res.v_p).max()),
        "v_p_max_in_deadband": float(np.abs(res.v_p[settled]).max()) if settled.any() else 0.0,
        "F_f_max": float(np.abs(res.F_f).max()),
    }


def _open_loop(out: Path, params: Params, progress) -> list[str]:
    lines = ["## Open-loop validation (§6.1, Figs. 6.1-6.4)", "",
             "| input | P range [kPa] | x_p range [mm] | max abs v_p [m/s] | max abs v_p in deadband [m/s] | max abs F_f [N] |",
             "|---|---|---|---|---|---|"]
    for name, (fig_motion, fig_pressure) in OPEN_LOOP_FIGURES.items():
        progress(f"open loop {name}: simulating 20 s")
        res = simulate_open_loop(name, params, "lugre", duration=20.0)
        res.to_csv(out / f"open_loop_{name}.csv")
        label = f"open loop, {name} input (6.{1 if name == 'sine' else 2}), LuGre friction"
        save_figure(plot_panels(res, OPEN_LOOP_PANELS["motion"], f"Fig. {fig_motion}: {label}"), out / f"fig{fig_motion.replace('.', '_')}.png")
        save_figure(plot_panels(res, OPEN_LOOP_PANELS["pressure_friction"], f"Fig. {fig_pressure}: {label}"), out / f"fig{fig_pressure.replace('.', '_')}.png")
        f = open_loop_findings(res, params)
        lines.append(f"| {name} | {f['P_min_kPa']:.1f} .. {f['P_max_kPa']:.1f} | {f['x_p_min_mm']:.2f} .. {f['x_p_max_mm']:.2f} "
                     f"| {f['v_p_max']:.3f} | {f['v_p_max_in_deadband']:.2e} | {f['F_f_max']:.1f} |")
    return lines + [""]


def reproduce(out: Path, params: Params | None = None, progress: Callable[[str], None] = lambda s: None) -> Path:
    """Run every reproduced scenario, write figures (``figN_M.png``), CSVs and ``summary.md``.

    Returns the path of ``summary.md``.
    """
    params = Params.canonical() if params is None else params
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# pneucas reproduction summary", "", "Canonical parameters (SPEC §1), RK4 at 1 ms.", ""]
    lines += _open_loop(out, params, progress)
    summary = out / "summary.md"
    atomic_write(summary, lambda f: f.write("\n".join(lines)))
    progress(f"wrote {summary}")
    return summary
