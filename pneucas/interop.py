"""python-control views of pneucas models (the ``control`` extra: ``pip install 'pneucas[control]'``).

* :func:`plant_system` — the nonlinear plant (2.1)-(2.23) as a continuous-time
  ``control.NonlinearIOSystem``: ``updfcn(t, x, u, params) = f(x, u, p)``, input ``u`` (the
  commanded voltage, with the +-u_max limit and the deadband inside), states and outputs named
  as in the CSV columns.
* :func:`closed_loop_system` — a sampled closed loop as a discrete-time
  ``NonlinearIOSystem`` (``dt`` = the sample period): its update is the simulation's own step
  (:mod:`pneucas.closedloop`), so ``control.input_output_response`` reproduces ``pneucas simulate``.
* :func:`linear_system` — :func:`pneucas.linearize.linearize` as a ``control.StateSpace``.

Names follow python-control (``states=``, ``inputs=``, ``outputs=``, ``updfcn``, ``outfcn``).
"""

from __future__ import annotations

import numpy as np

from ._optional import require
from .gains import Gains, shipped
from .linearize import Linearization, linearize
from .params import Params
from .plant import OUTPUTS, STATES, build_plant

__all__ = ["plant_system", "closed_loop_system", "linear_system"]


def plant_system(params: Params | None = None, friction: str = "lugre", name: str = "plant"):
    """The plant as a continuous-time ``control.NonlinearIOSystem`` (states ``x_v..z``, input
    ``u``, outputs the states then ``F_f, A_v, m1_dot, m2_dot, V1, V2, F_stop, u_lim``), with
    the valve flow model of ``params.flow_model``."""
    control = require("control", "control")
    params = Params.canonical() if params is None else params
    f, h = build_plant(friction, params.flow_model).bind(params)

    def updfcn(t, x, u, p):
        return np.asarray(f(x, np.atleast_1d(u)[0])).ravel()

    def outfcn(t, x, u, p):
        y = h(x, np.atleast_1d(u)[0])
        return np.concatenate([np.asarray(x, float).ravel(), [float(v) for v in y]])

    return control.nlsys(updfcn, outfcn, states=list(STATES), inputs=["u"], outputs=list(STATES + OUTPUTS),
                         name=name)


def closed_loop_system(controller: str, trajectory: str = "ramp", gains: Gains | None = None,
                       params: Params | None = None, *, friction: str = "lugre", compensation: str = "none",
                       observer: str = "none", dt: float = 1e-3, controller_params: Params | None = None,
                       sensors=None, name: str | None = None):
    """A sampled closed loop as ``(sys, X0)``: a discrete-time ``control.NonlinearIOSystem`` with
    no inputs, and its initial state as the simulation starts.

    States are the closed-loop state (plant, then controller); outputs the states then the
    logged signals (``F_f, u, x_d, e, ...``), at each sample ``t_k = k dt``, so
    ``control.input_output_response(sys, t, 0, X0)`` is ``pneucas simulate``'s run (the same
    plant step, :func:`pneucas.plant.step.plan`, and the same refusal of a reference that leaves
    the stroke).  ``sensors``
    (:class:`pneucas.sensors.Sensors`, default ideal) must be noise-free: a python-control update
    sees only ``t``, not the noise samples the simulation draws for the whole horizon.
    """
    control = require("control", "control")
    from .closedloop import build_closed_loop
    from .plant.step import plan
    from .references import check_within_stroke
    from .sensors import IDEAL

    sensors = IDEAL if sensors is None else sensors
    if sensors.noisy:
        raise ValueError("sensors: a python-control closed loop runs without noise; set position_noise and "
                         "pressure_noise to 0")

    gains = shipped(controller) if gains is None else gains
    params = Params.canonical() if params is None else params
    pc = params if controller_params is None else controller_params
    check_within_stroke(trajectory, params)
    alpha = gains.observer.get("alpha", 1.4)
    cl = build_closed_loop(controller, trajectory, friction, compensation, observer, gains.options, alpha, dt, sensors,
                           params.flow_model, plan(params, dt, friction))  # simulate's step (stiff seals)
    w = (params.vector(), pc.vector(), gains.vector())

    def updfcn(t, x, u, p):
        return np.asarray(cl.step(x, t, *w)).ravel()

    def outfcn(t, x, u, p):
        return np.concatenate([np.asarray(x, float).ravel(), np.asarray(cl.outputs(x, t, *w)).ravel()])

    sys = control.nlsys(updfcn, outfcn, states=list(cl.states), inputs=0, outputs=list(cl.states + cl.signals),
                        dt=dt, name=name or f"{controller}_closed_loop")
    return sys, cl.initial_state(params, pc, gains)


def linear_system(lin: Linearization | None = None, **kwargs):
    """A :class:`~pneucas.linearize.Linearization` (default ``linearize(**kwargs)``) as a
    ``control.StateSpace`` with named states, input ``u_e`` and outputs."""
    control = require("control", "control")
    lin = linearize(**kwargs) if lin is None else lin
    return control.ss(lin.A, lin.B, lin.C, lin.D, states=list(lin.states), inputs=list(lin.inputs),
                      outputs=list(lin.outputs), name="plant_linear")
