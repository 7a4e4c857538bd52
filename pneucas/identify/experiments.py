"""Input sequences that excite what is to be identified, and their expected stroke use.

Open loop, so every design alternates the direction of motion to stay inside the stroke.  The
valve deadband ``u_db`` of the parameter file is added to every opening: a design is only as
good as the deadband guess (fit ``u_db`` with the ``steps`` or ``chirp`` data first if unsure).

- ``stribeck``: plateaus of small constant openings ``+-(u_db + d)``, ``d`` growing
  geometrically, each long enough to reach a steady velocity: the steady-state force balance
  ``(P1 - P2) A = F_C + (F_S - F_C) exp(-(v/v_s)^2) + sigma2 v`` at a sweep of velocities from
  below ``v_s`` to several ``v_s`` — the friction-velocity map (§3.3, (3.10)).
- ``breakaway``: the valve opened just beyond the deadband, so the chamber pressures and the
  net force ramp up slowly until the piston breaks away (``F_S``, and the presliding
  ``sigma0`` of the bristles), alternating in direction.
- ``chirp``: ``u = a sin(phi(t))`` with the frequency swept linearly from ``f0`` to ``f1``:
  the valve's lag ``tau`` and flow gain, and the pressure dynamics.
- ``steps``: short alternating steps of growing amplitude: deadband ``u_db``, flow gain at large
  openings, viscous ``sigma2`` at high speed.

The numbers were chosen for the thesis's valve and cylinder (the canonical file); they are
carried to the file's by dimensionless ratios, :func:`scales`, each exactly 1 for the canonical
file, whose designs are therefore the earlier ones bit for bit:

- ``flow``: piston speed per volt beyond the deadband, ``g = k_v w psi*(P_s) R T/(P_m A1)``
  (choked mass flow (2.7) through the opening ``k_v (u - u_db)``, as volume at the mid pressure
  ``P_m = (P_s + P_atm)/2``, over the cap area);
- ``headroom``: ``u_max - u_db``, the usable command beyond the deadband;
- ``stroke``: ``L``; ``stribeck``: ``v_s``;
- ``breakaway``: the opening that raises the force by the same fraction of ``F_S`` per second,
  ``F_S (V01 + A1 L/2)/(A1 k_v w psi*(P_s))`` (by (2.21), ``P' = alpha R T m'/V``).

``stribeck``'s openings beyond the deadband scale by ``stribeck/flow`` (the same velocities
relative to ``v_s``) and its plateaus by ``stroke/stribeck`` (the same stroke use);
``breakaway``'s openings by ``breakaway``; ``steps``' amplitudes beyond the deadband by
``headroom`` (the largest stays at 55 % of it) and their durations by ``stroke/(flow headroom)``;
``chirp``'s amplitude beyond the deadband by ``stroke/flow``.  A level beyond ``u_max`` is
refused (:class:`ExperimentError`, one line): the valve cannot give it.

:func:`stroke_use` simulates a design on a plant (default canonical) and reports the largest
``|x_p|``; :func:`design` raises if it comes within ``margin`` (default 4 % of ``L``, 20 mm on
the thesis's stroke) of the end stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..lyapunov.envelope import valve_velocity
from ..params import Params
from .data import Experiment
from .model import simulate_held

__all__ = ["DESIGNS", "design", "stroke_use", "measure", "ExperimentDesign", "ExperimentError", "scales"]

DESIGNS = ("stribeck", "breakaway", "chirp", "steps")

THESIS_U_DB = 0.55
"""V: the deadband of the valve the designs' voltages were chosen for (SPEC §1)."""


class ExperimentError(ValueError):
    """An experiment design cannot be used (unknown name, leaves the stroke)."""


@dataclass(frozen=True)
class ExperimentDesign:
    """An input sequence with its expected stroke use on the plant it was checked on.

    Attributes
    ----------
    name : design name.
    t, u : sample times (s) and valve command (V), held per sample.
    x_max : largest |x_p| (m) in the simulation on the check plant.
    stroke : L (m) of the check plant.
    """

    name: str
    t: np.ndarray
    u: np.ndarray
    x_max: float
    stroke: float

    @property
    def stroke_use(self) -> float:
        """Fraction of the half-stroke L/2 used, -."""
        return self.x_max / (self.stroke / 2)


def _check_length(steps: float, dt: float) -> None:
    """Refuse, before the sequence is built, more steps than a run may have
    (:data:`pneucas.simulate.MAX_STEPS`): the design is simulated here for its stroke use, and
    ``simulate --input`` and ``identify`` replay it (``--dt 1e-6`` ended in a MemoryError)."""
    from ..simulate import MAX_STEPS

    if not steps <= MAX_STEPS + 0.5:  # as simulate.step_count (and inf, dt = 1e-320)
        raise ExperimentError(f"dt: {dt!r} s gives {steps:.6g} steps, more than the limit of {MAX_STEPS} steps "
                              "per run; raise --dt or shorten --duration")


def _plateaus(levels, durations, dt, duration):
    if duration is not None:  # the same sequence, every plateau shortened or stretched alike
        durations = np.asarray(durations) * duration / sum(durations)
    _check_length(sum(durations) / dt, dt)
    edges = np.round(np.cumsum(np.r_[0.0, durations]) / dt).astype(int)  # exactly sum(durations)/dt samples
    return np.repeat(np.asarray(levels, float), np.diff(edges))


def _flow_per_opening(p: Params) -> float:
    """``w psi*(P_s)``, kg/(s m): the choked mass flow (2.7) per metre of spool opening."""
    return valve_velocity(p)["m_dot_max"] / p.x_v_max


def scales(p: Params) -> dict[str, float]:
    """The ratios of ``p`` to the canonical file that carry the designs over (module docstring)."""
    def speed_per_volt(q):  # g, m/s per V beyond the deadband
        return q.k_v * _flow_per_opening(q) * q.R * q.T / ((q.P_s + q.P_atm) / 2 * q.A1)

    def breakaway_opening(q):  # V s
        return q.F_S * (q.V01 + q.A1 * q.L / 2) / (q.A1 * q.k_v * _flow_per_opening(q))

    th = Params.canonical()
    return {"flow": speed_per_volt(p) / speed_per_volt(th), "headroom": (p.u_max - p.u_db) / (th.u_max - th.u_db),
            "stroke": p.L / th.L, "stribeck": p.v_s / th.v_s,
            "breakaway": breakaway_opening(p) / breakaway_opening(th)}


def _carried(p: Params, level: float, scale: float) -> float:
    """``u_db + scale (level - THESIS_U_DB)``: a thesis voltage carried to this valve, written so that
    ``scale = 1`` with the thesis's deadband gives ``level`` exactly."""
    return (p.u_db - scale * THESIS_U_DB) + scale * level


def _signal(name: str, p: Params, dt: float, duration: float | None) -> np.ndarray:
    db, k = p.u_db, scales(p)
    if name == "stribeck":
        s, stretch = k["stribeck"] / k["flow"], k["stroke"] / k["stribeck"]
        d = [0.004, 0.008, 0.016, 0.032, 0.064, 0.128]  # V beyond the deadband: ~3 mm/s to ~0.1 m/s (thesis)
        hold = [3.0, 3.0, 2.5, 1.5, 1.0, 0.6]  # s: steady velocity reached, displacement <~ 0.08 m (thesis)
        levels, durs = [], []
        for dj, hj in zip(d, hold):
            levels += [db + dj * s, 0.0, -(db + dj * s), 0.0]
            durs += [hj * stretch, 0.3, hj * stretch, 0.3]
        u = _plateaus(levels, durs, dt, duration)
    elif name == "breakaway":
        levels, durs = [], []
        for dj in (0.01, 0.02, 0.03):
            levels += [db + dj * k["breakaway"], 0.0, -(db + dj * k["breakaway"]), 0.0]
            durs += [1.2, 0.4, 1.2, 0.4]
        u = _plateaus(levels, durs, dt, duration)
    elif name == "chirp":
        T = 8.0 if duration is None else duration
        _check_length(T / dt, dt)
        t = np.arange(int(round(T / dt))) * dt
        f0, f1 = 1.0, 12.0
        u = _carried(p, 1.5, k["stroke"] / k["flow"]) * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t**2 / (2 * T)))
    elif name == "steps":
        levels, durs = [], []
        short = 0.06 * k["stroke"] / (k["flow"] * k["headroom"])
        for a in (0.8, 1.2, 2.0, 3.0):
            a = _carried(p, a, k["headroom"])
            levels += [a, -a, 0.0, -a, a, 0.0]
            durs += [short, short, 0.3, short, short, 0.3]
        u = _plateaus(levels, durs, dt, duration)
    else:
        raise ExperimentError(f"experiment: unknown design {name!r}; expected one of {', '.join(DESIGNS)}")
    peak = float(np.max(np.abs(u)))
    if peak > p.u_max:
        raise ExperimentError(f"experiment {name}: this valve would need |u| = {peak:.4g} V, beyond u_max = "
                              f"{p.u_max!r} V (u_db = {p.u_db!r} V); the design cannot be carried to it")
    return np.append(u, 0.0)  # the last sample closes the record; it is not applied


def stroke_use(u: np.ndarray, dt: float, params: Params | None = None) -> float:
    """Largest ``|x_p|`` (m) when ``u`` drives the plant ``params`` (default canonical) from rest."""
    params = Params.canonical() if params is None else params
    X = simulate_held(params, u, dt)
    return float(np.max(np.abs(X[:, 4])))


def design(name: str, params: Params | None = None, dt: float = 1e-3, duration: float | None = None,
           margin: float | None = None) -> ExperimentDesign:
    """The input sequence ``name`` (:data:`DESIGNS`) for the valve of ``params``, checked on it.

    Raises
    ------
    ExperimentError
        Unknown name, a level beyond ``u_max``, or the simulated piston comes within ``margin``
        (m, default 4 % of ``L``) of an end stop.
    """
    params = Params.canonical() if params is None else params
    margin = 0.04 * params.L if margin is None else margin
    if not (math.isfinite(dt) and dt > 0):
        raise ExperimentError(f"dt: expected a positive sample period in s, got {dt!r}")
    u = _signal(name, params, dt, duration)
    x_max = stroke_use(u, dt, params)
    if x_max > params.L / 2 - margin:
        raise ExperimentError(f"experiment {name}: the piston reaches |x_p| = {x_max:.4g} m on this plant, within "
                              f"{margin} m of the end stops (L/2 = {params.L / 2} m); shorten it (--duration)")
    return ExperimentDesign(name, np.arange(u.size) * dt, u, x_max, params.L)


def measure(d: ExperimentDesign, plant: Params, seed: int = 0, resolution: float = 1e-6,
            pressure_noise: float = 300.0, name: str | None = None) -> Experiment:
    """Synthetic measurement of ``d`` on ``plant``: the encoder quantizes ``x_p`` to ``resolution`` (m),
    the pressure sensors add white noise of standard deviation ``pressure_noise`` (Pa)."""
    rng = np.random.default_rng(seed)
    X = simulate_held(plant, d.u, d.t[1] - d.t[0])
    y = {"x_p": np.round(X[:, 4] / resolution) * resolution if resolution > 0 else X[:, 4],
         "P1": X[:, 1] + pressure_noise * rng.standard_normal(X.shape[0]),
         "P2": X[:, 2] + pressure_noise * rng.standard_normal(X.shape[0])}
    return Experiment(name or d.name, d.t, d.u, y, float(d.t[1] - d.t[0]))
