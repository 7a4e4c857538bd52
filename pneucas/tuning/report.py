"""Before/after evaluation of tuned gains on the exact plant, held-out validation, figure.

Cases, each simulated over the full 20 s on the exact plant with the spec's sensors, the
controller keeping its nominal model (only the plant is perturbed):

- every reference on the nominal plant (the shipped references not tuned on are held out, those
  that fit the plant's stroke: :func:`pneucas.references.check_within_stroke`; the report names
  the ones left out);
- every reference with the plant's friction (all of sigma0, sigma1, sigma2, F_S, F_C) 30, 40
  and 50 % below and above the spec's plant (:attr:`TuningSpec.plant_nominal`: its ``plant``
  file, else the controller's model; held out, unless the spec tunes on that plant and
  reference: then "tuned on");
- ``draws`` plant parameter draws around the same plant, never used in tuning (mass +-20 %,
  friction +-30 %, uniform, fixed seed) on the tuned references: the median of every metric
  over the draws.

Every gain set is run on the same cases and judged on every term of the cost — tracking (RMS
and max |e| after 1 s), effort (RMS u) and smoothness (RMS du/dt, mean |du| per step, share of
samples at the +-u_max limit): the verdict says on which terms the tuned set loses, and to
which set.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..gains import Gains
from ..params import Params
from ..references import REFERENCES, TrajectoryError, check_within_stroke, reference
from ..result import SimulationError
from ..simulate import simulate_closed_loop
from .spec import FRICTION_FIELDS, TuningSpec

__all__ = ["metrics", "held_out", "held_out_references", "parameter_draws", "write_report", "before_after_figure",
           "TERMS", "FRICTION_MISMATCH"]

TERMS = {  # metric: (column title, format)
    "rms_e_mm": ("RMS e [mm]", ".4g"), "max_e_mm": ("max \\|e\\| [mm]", ".4g"), "rms_u_V": ("RMS u [V]", ".3g"),
    "rms_du_Vps": ("RMS du/dt [V/s]", ".3g"), "mean_abs_du_V": ("mean \\|du\\| per step [V]", ".3g"),
    "sat_pct": ("at +-u_max [%]", ".3g"),
}
FRICTION_MISMATCH = (0.5, 0.6, 0.7, 1.3, 1.4, 1.5)  # plant friction / the spec's plant friction


def metrics(res, u_max: float) -> dict:
    """RMS and max |e| after the first second (mm), RMS u (V), RMS du/dt (V/s), mean |u_k -
    u_{k-1}| (V) and the percentage of samples with |u| at the limit ``u_max`` (V).  A run of
    1 s or less is judged on all its samples."""
    late = res.t >= 1.0 if res.t[-1] > 1.0 else np.ones(res.t.size, dtype=bool)
    du = np.diff(res.u)
    return {"rms_e_mm": float(np.sqrt(np.mean(res.e[late] ** 2)) * 1e3), "max_e_mm": float(np.abs(res.e[late]).max() * 1e3),
            "rms_u_V": float(np.sqrt(np.mean(res.u**2))), "rms_du_Vps": float(np.sqrt(np.mean((du / np.diff(res.t)) ** 2))),
            "mean_abs_du_V": float(np.mean(np.abs(du))),
            "sat_pct": float(np.mean(np.abs(res.u) >= u_max * (1 - 1e-9)) * 100)}


def parameter_draws(n: int, seed: int = 2026, nominal: Params | None = None) -> list[Params]:
    """``n`` plant parameter sets around ``nominal`` (default canonical): M x U(0.8, 1.2),
    friction x U(0.7, 1.3)."""
    nominal = Params.canonical() if nominal is None else nominal
    rng = np.random.default_rng(seed)
    out = []
    for m, f in zip(rng.uniform(0.8, 1.2, n), rng.uniform(0.7, 1.3, n)):
        out.append(nominal.replace(M=nominal.M * m, **{k: getattr(nominal, k) * f for k in FRICTION_FIELDS}))
    return out


def held_out_references(spec: TuningSpec) -> tuple[list, list]:
    """``(held out, left out)``: the shipped references the spec does not tune on that fit its
    plant's stroke, and those that do not."""
    held, left = [], []
    for ref in REFERENCES:
        if ref not in spec.references:
            try:
                check_within_stroke(ref, spec.plant_nominal)
                held.append(ref)
            except TrajectoryError:
                left.append(ref)
    return held, left


def _length(ref, duration: float) -> float:
    """``duration``, or less for a reference defined up to an earlier time (``REF.csv``)."""
    end = reference(ref).end
    return duration if end is None else min(duration, end)


def _run(spec: TuningSpec, gains: Gains, ref, plant: Params, duration: float) -> dict:
    """Metrics of one case (compiled simulation; a diverging run gives inf/nan metrics)."""
    nominal = spec.nominal
    try:
        res = simulate_closed_loop(spec.controller, ref, gains, plant, spec.friction, spec.compensation, spec.observer,
                                   _length(ref, duration), spec.dt, controller_params=nominal, backend="compiled",
                                   sensors=spec.sensors)
        return metrics(res, nominal.u_max)
    except SimulationError as exc:  # a diverging set is a result, not a crash
        return {**{k: float("inf") for k in TERMS}, "error": str(exc)}


def held_out(spec: TuningSpec, sets: dict[str, Gains], draws: int = 100, duration: float = 20.0) -> list[dict]:
    """Rows ``{case, held_out, set, <TERMS>}`` for every case and gain set (see the module docstring)."""
    nominal = spec.plant_nominal
    basis = "the model" if spec.plant is None else "the plant file"
    others = held_out_references(spec)[0]
    cases = []
    for ref in others + list(spec.references):
        cases.append((f"{ref}, nominal plant" + (" (held out)" if ref in others else " (tuned on)"), ref in others, ref,
                      [nominal]))
    tuned_on = [p.vector() for p in spec.plant_params()]
    for ref in others + list(spec.references):
        for f in FRICTION_MISMATCH:
            plant = nominal.replace(**{k: getattr(nominal, k) * f for k in FRICTION_FIELDS})
            held = ref in others or not any(np.array_equal(plant.vector(), t) for t in tuned_on)
            cases.append((f"{ref}, plant friction {(f - 1) * 100:+.0f} % vs {basis} "
                          f"({'held out' if held else 'tuned on'})", held, ref, [plant]))
    if draws:
        ps = parameter_draws(draws, nominal=nominal)
        for ref in spec.references:
            cases.append((f"{ref}, {draws} parameter draws (held out): medians", True, ref, ps))
    jobs = [(case, name, g, ref, p) for case, _, ref, plants in cases for name, g in sets.items() for p in plants]
    with ThreadPoolExecutor(2) as pool:  # the compiled runner releases the GIL
        results = list(pool.map(lambda j: _run(spec, j[2], j[3], j[4], duration), jobs))
    rows = []
    for case, held, ref, plants in cases:
        for name in sets:
            ms = [m for j, m in zip(jobs, results) if j[0] == case and j[1] == name]
            row = {"case": case, "held_out": held, "set": name, **{k: float(np.median([m[k] for m in ms])) for k in TERMS}}
            if len(ms) > 1:
                row["p90_rms_e_mm"] = float(np.percentile([m["rms_e_mm"] for m in ms], 90))
            rows.append(row)
    return rows


def verdicts(rows: list[dict]) -> list[str]:
    """One line per held-out case: every term on which the tuned set is worse than another set."""
    out = []
    for case in dict.fromkeys(r["case"] for r in rows if r["held_out"]):
        by = {r["set"]: r for r in rows if r["case"] == case}
        if "tuned" not in by:
            continue
        losses = []
        for key, (title, fmt) in TERMS.items():
            worse = [f"{k} ({by[k][key]:{fmt}})" for k in by if k != "tuned" and by["tuned"][key] > by[k][key] * (1 + 1e-9)
                     and not (key == "sat_pct" and by["tuned"][key] == 0)]
            if worse:
                losses.append(f"{title.replace(chr(92), '')} {by['tuned'][key]:{fmt}} vs " + ", ".join(worse))
        out.append(f"- {case}: tuned " + ("is the best set on every term" if not losses else
                                          "LOSES on " + "; ".join(losses)))
    return out


def write_report(path, spec: TuningSpec, result, rows: list[dict], figure_path=None) -> None:
    """Markdown report: IPOPT status, iterations, wall time, costs, held-out table."""
    from ..result import atomic_write

    lower = result.exact_final < result.exact_start
    lines = [f"# Tuning report: {spec.controller} ({spec.source})", "",
             f"- result: {result.gains.label}",
             f"- sensors: {spec.sensors.label or 'ideal feedback (thesis)'}; the controller keeps the nominal model, "
             "scenarios and held-out cases perturb the plant only",
             f"- cost: {'compiled C' if result.compiled else 'CasADi VM'} (code generation {result.generate_time:.1f} s, "
             f"compilation {result.compile_time:.1f} s); {result.iterations} IPOPT iterations, "
             f"{result.exact_evaluations} exact-plant evaluations ({result.polish_evaluations} in the Nelder-Mead polish), "
             f"wall time {result.wall_time:.1f} s",
             *[f"- IPOPT at smoothing width {st['delta']:g}: {st['status']}, {st['iterations']} iterations; smoothed/exact "
               f"cost ratio {st['ratio_start']:.3f} at its start, {st['ratio_end']:.3f} at its end; best exact cost "
               f"{st['best_exact']:.6e}" for st in result.stages],
             f"- smoothed cost (delta {spec.delta:g}): start {result.cost_start:.6e}, final {result.cost_final:.6e}",
             f"- exact-plant cost: start {result.exact_start:.6e}, final {result.exact_final:.6e} "
             f"({'lower' if lower else 'NOT lower'} by {abs(result.exact_final / result.exact_start - 1) * 100:.4g} %, "
             f"ratio {result.exact_final / result.exact_start:.4g})",
             *[f"- shipped references left out (they leave this plant's stroke): {', '.join(left)}"
               for left in [held_out_references(spec)[1]] if left],
             "- tuned gains: " + ", ".join(f"{k} = {result.gains.values[k]:.6g}" for k in spec.bounds),
             f"- start gains ({spec.base.label}): " + ", ".join(f"{k} = {spec.base.values[k]:.6g}" for k in spec.bounds),
             "", "## Exact plant, before/after and held-out cases (errors after 1 s)", "",
             "| case | gain set | " + " | ".join(t for t, _ in TERMS.values()) + " |",
             "|---|---|" + "---|" * len(TERMS)]
    for r in rows:
        p90 = f" (90th pct {r['p90_rms_e_mm']:.4g})" if "p90_rms_e_mm" in r else ""
        cells = [f"{r[k]:{fmt}}" + (p90 if k == "rms_e_mm" else "") for k, (_, fmt) in TERMS.items()]
        lines.append(f"| {r['case']} | {r['set']} | " + " | ".join(cells) + " |")
    lines += ["", "## Held-out verdict (every term)", ""] + verdicts(rows)
    if figure_path is not None:
        lines += ["", f"![before/after]({figure_path.name})"]
    atomic_write(path, lambda f: f.write("\n".join(lines) + "\n"))


def before_after_figure(spec: TuningSpec, sets: dict[str, Gains], path, duration: float = 20.0) -> None:
    """Position error of the given gain sets (start and tuned) on every reference (the spec's
    exact plant under the controller's model), one panel per reference."""
    from ..plotting import plt, save_figure

    refs = held_out_references(spec)[0] + list(spec.references)
    refs = [r for r in REFERENCES if r in refs] + [r for r in refs if r not in REFERENCES]  # shipped first, as before
    fig, axes = plt.subplots(len(refs), 1, figsize=(8, 3 * len(refs)), sharex=True, squeeze=False)
    for ax, ref in zip(axes[:, 0], refs):
        for name, g in sets.items():
            try:
                res = simulate_closed_loop(spec.controller, ref, g, spec.plant_nominal, spec.friction, spec.compensation,
                                           spec.observer, _length(ref, duration), spec.dt, controller_params=spec.nominal,
                                           backend="compiled", sensors=spec.sensors)
                ax.plot(res.t, res.e * 1e3, label=name, lw=1)
            except SimulationError:  # a diverging set is shown as missing
                ax.plot([], [], label=f"{name} (diverged)")
        tag = "tuned on" if ref in spec.references else "held out"
        ax.set_ylabel("e [mm]")
        ax.set_title(f"{spec.controller}, {ref} ({tag}), friction {spec.friction}, compensation {spec.compensation}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path)
