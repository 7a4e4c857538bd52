"""What runs: the scenarios (:data:`RUNS`), the figures they feed (:data:`FIGURES`), the gain
sets (:func:`gain_set`) and the sensor sets (:func:`sensor_set`) of the reproduction.

Scenarios.  Open-loop validation (§6.1); SMC, cascade and backstepping x {no friction,
friction uncompensated, friction with model compensation} x {ramp, dsine}; DAB-SMC in the
stages of §6.3 (stage 1: k1..k3 only; stage 2: + adaptive friction; stage 3: + sliding term
and acceleration observer = the thesis set) and with the pressure observer (6.9) of §6.4; for
the matrix also DAB-SMC stage 3 without friction and without compensation, the observer with
alpha = 1 (isothermal observer on the adiabatic plant) and stage 1 with the observer; the flow
map (Fig. 6.45) and the chapter-4 stick-slip phase portrait (Fig. 4.8).

DAB-SMC with adaptation runs with the law's exact ``F_hat'`` (gain option ``fhat_dot =
"exact"``, whatever the gain file says) and again, as its own rows ``dabsmc*-neglected``, with
the printed (5.116) simplification (``fhat_dot = "neglected"``).

Gain sets.  "thesis" (Table 6.3; the figures show these runs), "hand" (``data/gains/*_hand``)
and "tuned" (``data/gains/<controller>_tuned.toml``, shipped with the package: written by
``pneucas tune tuning/<controller>.toml``, whose report stays in ``tuning/results/<controller>/``;
for the compensated runs it was tuned for).  Sensor sets: "ideal" (the thesis's feedback) and any
shipped rig of ``pneucas/data/sensors`` (default "fast_rig" and "slow_rig").
"""

from __future__ import annotations

from dataclasses import dataclass

from ..gains import SHIPPED_DIR, Gains, shipped

__all__ = ["Run", "Figure", "RUNS", "FIGURES", "GAIN_SETS", "gain_set", "sensor_set",
           "CONDITION_TEXT"]

GAIN_SETS = ("thesis", "hand", "tuned")


@dataclass(frozen=True)
class Run:
    """One simulated scenario.

    ``kind`` "closed" (controller/stage/trajectory/friction/compensation/observer), "open"
    (open-loop input = ``trajectory``), or "static" (a figure without a simulation).
    ``stage``: DAB-SMC stage 1, 2 or 3 (0 for the other controllers); ``alpha``: observer
    alpha overriding the gain set's; ``options``: gain options overriding the gain set's,
    sorted ``(name, value)`` pairs.
    """

    id: str
    kind: str
    controller: str = ""
    trajectory: str = ""
    friction: str = "lugre"
    compensation: str = "none"
    observer: str = "none"
    stage: int = 0
    alpha: float | None = None
    note: str = ""
    options: tuple = ()


_CONDITIONS = {"nofric": ("none", "none"), "uncomp": ("lugre", "none")}
_EXACT, _NEGLECTED = (("fhat_dot", "exact"),), (("fhat_dot", "neglected"),)


def _dabsmc_runs(traj: str) -> list[Run]:
    runs = [Run(f"dabsmc-s1/{traj}/{cond}", "closed", "dabsmc", traj, fric, comp, stage=1, note="stage 1: k1..k3 only")
            for cond, (fric, comp) in _CONDITIONS.items()]
    adaptive = (("dabsmc-s2", "none", 2, None, "stage 2: + adaptive friction"),
                ("dabsmc", "none", 3, None, "stage 3: + sliding term, acceleration observer"),
                ("dabsmc-obs", "pressure", 3, None, "stage 3 + pressure observer (6.9)"))
    for name, obs, stage, alpha, note in adaptive:
        runs.append(Run(f"{name}/{traj}/comp", "closed", "dabsmc", traj, "lugre", "adaptive", obs, stage, alpha, note,
                        _EXACT))
        runs.append(Run(f"{name}-neglected/{traj}/comp", "closed", "dabsmc", traj, "lugre", "adaptive", obs, stage,
                        alpha, note + ", F_hat' neglected (5.116)", _NEGLECTED))
    runs += [Run(f"dabsmc/{traj}/{cond}", "closed", "dabsmc", traj, fric, comp, stage=3, note="stage 3 gains, matrix only")
             for cond, (fric, comp) in _CONDITIONS.items()]
    runs.append(Run(f"dabsmc-obs-a1/{traj}/comp", "closed", "dabsmc", traj, "lugre", "adaptive", "pressure", 3, 1.0,
                    "observer alpha = 1 (isothermal) on the adiabatic plant", _EXACT))
    runs.append(Run(f"dabsmc-s1-obs/{traj}/uncomp", "closed", "dabsmc", traj, "lugre", "none", "pressure", 1,
                    note="stage 1 + pressure observer (observer effect on a non-adaptive loop)"))
    return runs


def _runs() -> tuple[Run, ...]:
    runs = [Run("open/sine", "open", trajectory="sine"), Run("open/dsine", "open", trajectory="dsine")]
    for c in ("smc", "cascade", "backstepping"):
        for traj in ("ramp", "dsine"):
            for cond, (fric, comp) in {**_CONDITIONS, "comp": ("lugre", "model")}.items():
                runs.append(Run(f"{c}/{traj}/{cond}", "closed", c, traj, fric, comp))
    for traj in ("ramp", "dsine"):
        runs += _dabsmc_runs(traj)
    runs += [Run("flowmap", "static"), Run("chapter4/belt", "static")]
    return tuple(runs)


RUNS: dict[str, Run] = {r.id: r for r in _runs()}
"""Every scenario, by id ``controller[-stage][-neglected]/trajectory/condition``."""


@dataclass(frozen=True)
class Figure:
    """A thesis figure: its number, the run it shows, the panel set and its caption."""

    number: str
    run: str
    panels: str
    caption: str

    @property
    def filename(self) -> str:
        return f"fig{self.number.replace('.', '_')}.png"


_NAMES = {"smc": "sliding mode control", "cascade": "cascade control", "backstepping": "backstepping control",
          "dabsmc": "DAB-SMC"}
CONDITION_TEXT = {"nofric": "no friction", "uncomp": "friction, no compensation",
                  "comp": "friction, friction compensation"}
_TRAJ_TEXT = {"ramp": "ramp", "dsine": "decreasing sine"}


def _figures() -> tuple[Figure, ...]:
    F = [Figure("6.1", "open/sine", "open_motion", "open loop, u = 1.2 sin(2 pi t) (6.1), LuGre friction"),
         Figure("6.2", "open/sine", "open_pressure_friction", "open loop, (6.1), continued"),
         Figure("6.3", "open/dsine", "open_motion", "open loop, u = 1.2 sin(2 pi t) e^(-0.16 t) (6.2), LuGre friction"),
         Figure("6.4", "open/dsine", "open_pressure_friction", "open loop, (6.2), continued"),
         Figure("4.8", "chapter4/belt", "phase_portrait", "mass on a belt: stick-slip limit cycle")]
    # §6.2: per controller 8 figures: ramp (+ continued), dsine; ramp, dsine; ramp (+ continued), dsine
    layout = (("ramp", "nofric", "tracking"), ("ramp", "nofric", "states"), ("dsine", "nofric", "tracking"),
              ("ramp", "uncomp", "tracking"), ("dsine", "uncomp", "tracking"),
              ("ramp", "comp", "tracking"), ("ramp", "comp", "states"), ("dsine", "comp", "tracking"))
    n = 7
    for c in ("smc", "cascade", "backstepping"):
        for traj, cond, panels in layout:
            cont = " (continued)" if panels == "states" else ""
            F.append(Figure(f"6.{n}", f"{c}/{traj}/{cond}", panels,
                            f"{_TRAJ_TEXT[traj]}, {_NAMES[c]}, {CONDITION_TEXT[cond]}{cont}"))
            n += 1
    # §6.3: DAB-SMC stages, §6.4: pressure observer
    dab = (("dabsmc-s1/ramp/nofric", "tracking", "stage 1 (k1..k3), no friction"),
           ("dabsmc-s1/ramp/nofric", "states", "stage 1 (k1..k3), no friction (continued)"),
           ("dabsmc-s1/dsine/nofric", "tracking", "stage 1 (k1..k3), no friction"),
           ("dabsmc-s1/ramp/uncomp", "tracking", "stage 1 (k1..k3), friction, no compensation"),
           ("dabsmc-s1/ramp/uncomp", "states", "stage 1 (k1..k3), friction, no compensation (continued)"),
           ("dabsmc-s1/dsine/uncomp", "tracking", "stage 1 (k1..k3), friction, no compensation"),
           ("dabsmc-s2/ramp/comp", "tracking", "stage 2, adaptive friction compensation"),
           ("dabsmc-s2/ramp/comp", "friction_estimate", "stage 2, friction estimation"),
           ("dabsmc-s2/dsine/comp", "tracking", "stage 2, adaptive friction compensation"),
           ("dabsmc-s2/dsine/comp", "friction_estimate", "stage 2, friction estimation"),
           ("dabsmc/ramp/comp", "tracking", "stage 3, adaptive friction, acceleration observer, sliding mode"),
           ("dabsmc/ramp/comp", "acceleration_estimate", "stage 3, acceleration estimation"),
           ("dabsmc/dsine/comp", "tracking", "stage 3, adaptive friction, acceleration observer, sliding mode"),
           ("dabsmc/dsine/comp", "acceleration_estimate", "stage 3, acceleration estimation"),
           ("flowmap", "flow_map", "mass flow for (a) charging and (b) discharging"),
           ("dabsmc-obs/ramp/comp", "tracking", "stage 3 with the pressure observer"),
           ("dabsmc-obs/ramp/comp", "pressure_estimate", "pressure estimation with the pressure observer"),
           ("dabsmc-obs/dsine/comp", "tracking", "stage 3 with the pressure observer"),
           ("dabsmc-obs/dsine/comp", "pressure_estimate", "pressure estimation with the pressure observer"))
    for run, panels, text in dab:
        traj = RUNS[run].trajectory
        caption = f"{_TRAJ_TEXT[traj]}, DAB-SMC {text}" if traj else text
        F.append(Figure(f"6.{n}", run, panels, caption))
        n += 1
    return tuple(F)


FIGURES: tuple[Figure, ...] = _figures()
"""Every reproduced figure: Figs. 6.1-6.4, 4.8 and 6.7-6.49 (6.5/6.6 are the references)."""

_ZERO_STAGE = {"Gamma1": 0.0, "Gamma2": 0.0, "Gamma3": 0.0, "eta": 0.0}


def gain_set(run: Run, which: str) -> tuple[Gains | None, str]:
    """The gain set ``which`` (see :data:`GAIN_SETS`) for ``run``, with the run's option and
    alpha overrides, and a note on where it comes from; ``(None, reason)`` if there is none.

    Thesis DAB-SMC stages 1/2 missing from ``data/gains`` are derived from the thesis set
    (Gamma1..3 = eta = 0, measured acceleration); a tuned set applies to the compensated runs of
    its controller (DAB-SMC: stage 3), the configuration it was tuned for.
    """
    if which not in GAIN_SETS:
        raise ValueError(f"gain_sets: unknown gain set {which!r}; expected one of {', '.join(GAIN_SETS)}")
    if which == "tuned":
        path = SHIPPED_DIR / f"{run.controller}_tuned.toml"
        if run.compensation == "none" or run.stage not in (0, 3):
            return None, "tuned sets: compensated runs (DAB-SMC stage 3) only"
        if not path.exists():
            return None, f"{path.name} not shipped"
        g, note = shipped(run.controller, "tuned"), f"{path.name} (tuning/results/{run.controller}/report.md)"
    else:
        name = f"{which}_stage{run.stage}" if run.controller == "dabsmc" and run.stage in (1, 2) else which
        path = SHIPPED_DIR / f"{run.controller}_{name}.toml"
        if path.exists():
            g, note = shipped(run.controller, name), path.name
        elif which == "thesis" and name != which:
            base = shipped(run.controller, "thesis")
            g = Gains(base.controller, {**base.values, **_ZERO_STAGE}, {**base.options, "acceleration": "measured"},
                      base.initial, base.observer,
                      f"thesis Table 6.3, stage {run.stage} (Gamma1..3 = eta = 0, measured acceleration; derived in code)")
            note = f"derived from {run.controller}_thesis.toml (no {path.name})"
        else:
            return None, f"{path.name} not shipped"
    if run.options:
        g = g.with_options(**dict(run.options))
    if run.alpha is not None:
        g = Gains(g.controller, g.values, g.options, g.initial, {**g.observer, "alpha": run.alpha},
                  f"{g.label}; observer alpha = {run.alpha:g}")
    return g, note


def sensor_set(name: str):
    """``None`` (ideal feedback) for "ideal", else the shipped rig ``name`` (:mod:`pneucas.sensors`)."""
    from ..sensors import shipped_sensors

    return None if name == "ideal" else shipped_sensors(name)
