"""The plant as identification sees it: the project's RK4 step with the measured ``u`` held.

A rig's DAC holds each command over the sample period, so the input enters the RK4 step as a
constant over ``[t_k, t_k + dt)`` — the same convention as the closed loop's held ``u_k``
(SPEC §2), and the one :func:`simulate_held` uses to make synthetic data.  There is one step
Function per (friction, flow model, dt, step plan), built from :func:`pneucas.plant.build_plant`
and :func:`pneucas.plant.step.plant_step` (plain RK4, or for a stiff seal the split step with
its sub-steps, :func:`pneucas.plant.step.plan`): no second model.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from ..params import Params
from ..plant import build_plant
from ..plant.step import RK4, StepPlan, plan, plant_step
from ..simulate import check_trajectory

__all__ = ["held_step", "segment", "trajectory", "simulate_held"]


@functools.cache
def held_step(friction: str, flow_model: str, dt: float, step: StepPlan = RK4) -> ca.Function:
    """``(x, u, p) -> x_next``: one step of length ``dt`` (s) by ``step`` with ``u`` (V) held."""
    plant = build_plant(friction, flow_model)
    n_p = plant.f.size1_in(2)
    x, t, w = ca.SX.sym("x", 6), ca.SX.sym("t"), ca.SX.sym("w", 1 + n_p)
    rhs = ca.Function("rhs", [x, t, w], [plant.f(x, w[0], w[1:])], ["x", "t", "w"], ["xdot"])
    advance = plant_step(rhs, step, dt, 1)
    u, p = ca.SX.sym("u"), ca.SX.sym("p", n_p)
    return ca.Function("held_step", [x, u, p], [advance(x, 0.0, ca.vertcat(u, p))], ["x", "u", "p"], ["x_next"])


@functools.cache
def segment(friction: str, flow_model: str, dt: float, k: int, step: StepPlan = RK4) -> ca.Function:
    """``(S, U (1 x k), p) -> (S_end, X (6 x k))``: ``k`` held-input steps from node ``S``."""
    step = held_step(friction, flow_model, dt, step)
    S, U, p = ca.MX.sym("S", 6), ca.MX.sym("U", 1, k), ca.MX.sym("p", step.size1_in(2))
    X = step.mapaccum(k)(S, U, ca.repmat(p, 1, k))
    return ca.Function("segment", [S, U, p], [X[:, -1], X], ["S", "U", "p"], ["S_end", "X"])


def trajectory(friction: str, flow_model: str, dt: float, u: np.ndarray | ca.MX, k: int, x0, p,
               step: StepPlan = RK4):
    """States at every sample ``0..n`` from ``x0`` (6 x (n+1)), chaining segments of ``k`` steps.

    ``u`` has ``n + 1`` samples (the last is not applied); works on numbers and on MX.
    """
    n = (u.shape[1] if isinstance(u, ca.MX) else np.size(u)) - 1
    m, rest = divmod(n, k)
    U = ca.reshape(u, 1, n + 1) if isinstance(u, ca.MX) else ca.DM(np.reshape(u, (1, -1)))
    cols = [x0]
    S = x0
    if m:
        chain = segment(friction, flow_model, dt, k, step).mapaccum("chain", m, [0], [0])
        S_end, X = chain(S, U[:, :m * k], ca.repmat(p, 1, m))
        cols.append(X)
        S = S_end[:, -1]
    if rest:
        _, X = segment(friction, flow_model, dt, rest, step)(S, U[:, m * k:n], p)
        cols.append(X)
    return ca.horzcat(*cols)


def simulate_held(params: Params, u: np.ndarray, dt: float, friction: str = "lugre", x0=None,
                  substeps: int | None = None) -> np.ndarray:
    """Simulate the plant with ``u`` (V, one sample per step, held); states (n+1, 6).  The step
    is :func:`pneucas.plant.step.plan`'s for ``params`` (``substeps``: ``None`` = the fewest).

    Raises :class:`~pneucas.result.SimulationError` if the run leaves the physical domain,
    ``ValueError`` if no step is stable for ``params``.
    """
    x0 = params.initial_state() if x0 is None else np.asarray(x0, float)
    X = np.asarray(trajectory(friction, params.flow_model, float(dt), np.asarray(u, float), 200, ca.DM(x0),
                              ca.DM(params.vector()), plan(params, float(dt), friction, substeps)))
    check_trajectory(np.arange(X.shape[1]) * dt, X)
    return X.T
