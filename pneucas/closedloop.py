"""Closed loop: plant + sampled controller + the rig's sensors as one RK4 step Function.

Sampling (SPEC §2, §5).  The plant is integrated by RK4 at ``dt`` (or, for a stiff seal, the
step and sub-steps of :func:`pneucas.plant.step.plan`, SPEC §6: ``step``; the controller, its
sampling and the held command do not change).  Every ``K = sample_time/dt``
steps the rig samples it (:mod:`pneucas.sensors`: quantized, noisy position; measured or
observed pressures; true or regression velocity and acceleration) and the controller
(:mod:`pneucas.controllers.sampled`) computes a command from the sample, advancing its own
states over one sample period; the command reaches the valve ``delay`` samples later and is
held until the next one.  With the default ideal sensors (``K = 1``, no delay, exact signals)
this is the thesis's loop: the controller sees the plant state at every step and holds ``u``
over the step.  Everything the controller starts from comes from the controller's model or
the gain file's ``[initial]``, never from the plant (:meth:`ClosedLoop.initial_state`).

One code path serves every controller and rig: :func:`build_closed_loop` composes the
controller's step Function with the plant and the sensors.  Functions take ``(X, t, p_plant,
p_ctrl, g)``: the plant's parameters, the controller's nominal model and the gains are inputs,
so sweeps and gain tuning need no rebuild.  ``t`` is the column ``[t; noise]`` of the step's
time and the noise samples of the noisy channels (just ``t`` without noise):
:meth:`ClosedLoop.step_inputs` builds it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .controllers import design
from .controllers.base import check_design_valve, measured_acceleration
from .controllers.sampled import SampledController, build_controller
from .controllers.sampled import rows as _rows
from .gains import OBSERVER_DEFAULTS, Gains, initial_estimates
from .integrate import horizon
from .params import Params, symbolic
from .plant import STATES, build_plant, equations
from .plant.step import RK4, StepPlan, plant_step
from .references import reference
from .sensors import IDEAL, Sensors

__all__ = ["ClosedLoop", "build_closed_loop", "OBSERVERS"]

OBSERVERS = ("none", "pressure")


@dataclass(frozen=True, eq=False)  # identity hash: one object per configuration and rig
class ClosedLoop:
    """A closed loop for one configuration.

    Attributes
    ----------
    config : controller, trajectory, friction, compensation, observer, options, sensors.
    states : names of the closed-loop state ``X``: plant states, the controller's states
        (:attr:`controller`), then the rig's: the commands in the delay line ``u_delay*`` and,
        when ``K > 1``, the command at the valve ``u_valve`` and the sample phase ``phase``.
    signals : names of :attr:`outputs`'s rows (logged at every step).
    step : ``(X, t, p_plant, p_ctrl, g) -> X_next``, one step ``dt`` (the plant by :attr:`plan`).
    outputs : ``(X, t, p_plant, p_ctrl, g) -> Y``, the logged signals at the step's start.
    law : ``(xi, m, g, p_ctrl) -> (u, xi_dot)``, the control law alone (``m`` in the order
        ``x_p, v_p, a_p, P1, P2`` and the reference with its three derivatives).
    controller : the sampled controller (law and estimators) the loop runs.
    sensors : the rig.
    dt : integration step, s.
    plan : the plant's step scheme and sub-steps per ``dt``.
    """

    config: dict
    states: tuple[str, ...]
    signals: tuple[str, ...]
    step: ca.Function
    outputs: ca.Function
    law: ca.Function
    controller: SampledController
    sensors: Sensors
    dt: float
    plan: StepPlan = RK4

    def initial_state(self, plant_params: Params, controller_params: Params, gains: Gains) -> np.ndarray:
        """``X(0)``: the plant at ``plant_params``' initial state, the controller at rest.

        The controller's estimates start from *its* model ``controller_params`` and ``gains``
        (:func:`pneucas.gains.initial_estimates`), never from the plant's values; the position
        window holds the first reading of the plant's initial position (the rig at rest,
        noise-free); no command is pending.
        """
        check_design_valve(controller_params)  # the laws' (5.17) is the nozzle: an ISO 6358 model is refused
        x0 = plant_params.initial_state()
        init = initial_estimates(gains, controller_params) | {"u_valve": 0.0, "phase": 0.0}
        x_m0 = self.sensors.quantize(x0[4])
        values = [x_m0 if n.startswith("x_m") else 0.0 if n.startswith(("u_pending", "u_delay")) else init[n]
                  for n in self.states[len(STATES):]]
        return np.concatenate([x0, np.asarray(values, dtype=float)])

    def step_inputs(self, t) -> np.ndarray:
        """The ``t`` input of :attr:`step` and :attr:`outputs` at the times ``t``: a row of times,
        then one row per noisy channel (:meth:`pneucas.sensors.Sensors.noise`, reproducible)."""
        t = np.asarray(t, dtype=float).ravel()
        return np.vstack([t[None, :], self.sensors.noise(t.size)])

    def horizon(self, n: int) -> ca.Function:
        """``(X0, t_grid (n_t x n), p_plant, p_ctrl, g) -> X (nX x n)`` after each step."""
        return horizon(self.step, n)


def build_closed_loop(controller: str, trajectory: str = "ramp", friction: str = "lugre",
                      compensation: str = "none", observer: str = "none", options: dict | None = None,
                      observer_alpha: float = OBSERVER_DEFAULTS["alpha"], dt: float = 1e-3,
                      sensors: Sensors = IDEAL, flow_model: str = "nozzle", step: StepPlan = RK4) -> ClosedLoop:
    """Compose plant, sensors and controller; see the module docstring.

    ``options`` are the gain set's options (:data:`pneucas.gains.OPTIONS`); ``flow_model`` the
    plant's valve flow model (``Params.flow_model``; the controller's design model stays the
    nozzle of (5.17)); ``step`` the plant's scheme and sub-steps per ``dt``
    (:func:`pneucas.plant.step.plan` for the plant's numbers).  Cached per
    configuration; the sensors' noise levels and seed are data, not structure, so rigs that
    differ only in them share the same Functions.
    """
    d = design(controller)
    d.check(compensation)
    if observer not in OBSERVERS:
        raise ValueError(f"observer: unknown observer {observer!r}; expected one of {', '.join(OBSERVERS)}")
    if not isinstance(sensors, Sensors):
        raise ValueError(f"sensors: expected a pneucas.sensors.Sensors, got {type(sensors).__name__}")
    reference(trajectory)  # validates the name
    build_plant(friction, flow_model)  # validates the names
    if not isinstance(step, StepPlan):
        raise ValueError(f"step: expected a pneucas.plant.step.StepPlan, got {type(step).__name__}")
    opts = tuple(sorted((options or {}).items()))
    return _loop(d.name, trajectory, friction, compensation, observer, opts, float(observer_alpha), float(dt), sensors,
                 flow_model, step)


@functools.lru_cache(maxsize=256)
def _loop(controller, trajectory, friction, compensation, observer, opts, alpha, dt, sensors,
          flow_model, step) -> ClosedLoop:
    """One ClosedLoop per configuration and rig (so that caches keyed on it keep hitting)."""
    shape = sensors.replace(position_noise=float(sensors.position_noise > 0),
                            pressure_noise=float(sensors.pressure_noise > 0), seed=0, label="")
    parts = _build(controller, trajectory, friction, compensation, observer, opts, alpha, dt, shape, flow_model, step)
    config = dict(controller=controller, trajectory=trajectory, friction=friction, compensation=compensation,
                  observer=observer, options=dict(opts), observer_alpha=alpha, sensors=sensors,
                  flow_model=flow_model, step=step)
    return ClosedLoop(config, *parts, sensors, dt, step)


@functools.cache
def _build(controller, trajectory, friction, compensation, observer, opts, alpha, dt, sensors, flow_model, step):
    K = sensors.ratio(dt)
    ctrl = build_controller(controller, compensation, observer, dict(opts), alpha, sensors, K * dt)
    n_x, n_c, D = len(STATES), len(ctrl.states), sensors.delay
    rig_states = tuple(f"u_delay{i}" for i in range(1, D + 1)) + (("u_valve", "phase") if K > 1 else ())
    X = ca.SX.sym("X", n_x + n_c + len(rig_states))
    channels = sensors.noise_channels()
    tk = ca.SX.sym("t", 1 + len(channels))
    noise = {name: tk[1 + i] for i, name in enumerate(channels)}
    pp, pp_ns = symbolic("p")
    pc = ca.SX.sym("p_ctrl", pp.shape[0])
    g = ca.SX.sym("g", len(design(controller).gains))
    x, c, rig = X[:n_x], X[n_x:n_x + n_c], X[n_x + n_c:]

    # the rig's signals at the sample (pneucas.sensors): position sensor, velocity, accelerometer, pressures
    # (the quantizer divides by the counts per metre: no constant factor CasADi could fold into the
    # controller's fit weights, so the exported C step sees bit for bit the same reading)
    x_p = x[4] + noise["x_p"] if "x_p" in noise else x[4]
    y = ca.vertcat(sensors.quantize(x_p), x[3], measured_acceleration(x, pp_ns, friction),
                   x[1] + noise["P1"] if "P1" in noise else x[1], x[2] + noise["P2"] if "P2" in noise else x[2])
    xd = ca.vertcat(*reference(trajectory).expressions(tk[0]))
    u_new, c_new, sig = ctrl.step(c, y, xd, g, pc)

    # latency: the command computed at this sample reaches the valve D samples later
    u_valve, delay_next = (rig[D - 1], ca.vertcat(u_new, _rows(rig, 0, D - 1))) if D else (u_new, ca.SX(0, 1))
    if K > 1:  # a sample every K steps; in between the controller, the delay line and the valve hold
        held, phase = rig[D], rig[D + 1]
        sample = phase == 0
        u_valve = ca.if_else(sample, u_valve, held)
        c_new = ca.if_else(sample, c_new, c)
        delay_next = ca.if_else(sample, delay_next, _rows(rig, 0, D)) if D else delay_next
        rig_next = ca.vertcat(delay_next, u_valve, ca.if_else(phase + 1 >= K, 0, phase + 1))
    else:
        rig_next = delay_next

    xs, us = ca.SX.sym("x", n_x), ca.SX.sym("u")
    plant_rhs = ca.Function("plant_rhs", [xs, ca.SX.sym("t"), ca.vertcat(us, pp)],
                            [build_plant(friction, flow_model).f(xs, us, pp)], ["x", "t", "w"], ["xdot"])
    x_next = plant_step(plant_rhs, step, dt, 1)(x, tk[0], ca.vertcat(u_valve, pp))
    ins, in_names = [X, tk, pp, pc, g], ["X", "t", "p_plant", "p_ctrl", "g"]
    step = ca.Function("closed_loop_step", ins, [ca.vertcat(x_next, c_new, rig_next)], in_names, ["X_next"])

    # logged signals: the valve's command, the reference, the true error, then the controller's view
    lagged = D > 0 or K > 1
    plant_out = equations(x, u_valve, pp_ns, friction, flow_model)
    names = ("F_f", "u", "x_d", "e", "a_p") + ("u_cmd",) * lagged + ctrl.signals
    values = [plant_out["F_f"], u_valve, xd[0], x[4] - xd[0], y[2]] + [u_new] * lagged + \
        [sig[i] for i in range(sig.shape[0])]
    outputs = ca.Function("closed_loop_outputs", ins, [ca.vertcat(*values)], in_names, ["y"])
    return STATES + ctrl.states + rig_states, names, step, outputs, ctrl.law, ctrl
