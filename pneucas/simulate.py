"""Open- and closed-loop simulation of the plant with a fixed step (thesis §6.1: RK4 at 1 ms).

The whole horizon is one CasADi Function (``mapaccum`` over the step), built once per
(input, friction model, step, horizon) and cached; parameters enter it as an input, so a new
parameter set costs no rebuild.  The step is plain RK4 unless the parameters make it unstable
(a stiff seal): :func:`pneucas.plant.step.plan` chooses the scheme and the sub-steps from them.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from .inputs import HELD, HeldInput, open_loop_input
from .integrate import horizon
from .params import Params
from .plant import OUTPUTS, STATE_UNITS, STATES, build_plant
from .plant.model import OUTPUT_UNITS
from .plant.step import StepPlan, plan, plant_step
from .references import check_within_stroke, reference
from .result import SimResult, SimulationError

__all__ = ["simulate_open_loop", "check_trajectory", "step_count", "MAX_STEPS"]

MAX_STEPS = 200_000
"""Most steps of one run: 10 times the thesis's 20 s at 1 ms (e.g. 20 s at 0.1 ms).  Measured with
the VM: the DAB-SMC closed loop needs about 5.3 kB of memory per step (1e5 steps: 570 MB peak,
18 s), the open loop about 2.8 kB (1e6 steps: 2.9 GB, 82 s), so the limit keeps a run near 1 GB;
``--dt 1e-6`` over 20 s (2e7 steps) ended in ``std::bad_alloc``."""


def step_count(duration: float, dt: float) -> int:
    """Number of steps ``n`` with ``n dt = duration``; raises ``ValueError`` if not a whole number
    or more than :data:`MAX_STEPS`."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a positive step in s, got {dt!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: expected a positive time in s, got {duration!r}")
    ratio = duration / dt
    if not ratio <= MAX_STEPS + 0.5:  # also inf (dt = 1e-320)
        raise ValueError(f"dt: {dt!r} s over {duration!r} s is {ratio:.3g} steps, more than the limit of "
                         f"{MAX_STEPS} steps per run; raise dt or shorten the duration")
    n = int(round(ratio))
    if n < 1:
        raise ValueError(f"duration: {duration!r} s is shorter than one step dt = {dt!r} s")
    if abs(n * dt - duration) > 1e-9 * max(duration, 1.0):
        raise ValueError(f"duration: {duration!r} s is not a whole number of steps dt = {dt!r} s")
    return n


@functools.cache
def _open_loop_step(input_name: str, friction: str, dt: float, step: StepPlan, flow_model: str = "nozzle"):
    plant = build_plant(friction, flow_model)
    x = ca.SX.sym("x", 6)
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", plant.f.size1_in(2))
    if input_name == HELD:  # a recorded command: the time input is the column [t; u_k], u_k held over the step
        tk, w = ca.SX.sym("t", 2), ca.SX.sym("w", 1 + p.shape[0])
        rhs = ca.Function("rhs", [x, t, w], [plant.f(x, w[0], w[1:])], ["x", "t", "w"], ["xdot"])
        x_next = plant_step(rhs, step, dt, 1)(x, tk[0], ca.vertcat(tk[1], p))
        return (ca.Function("held_step", [x, tk, p], [x_next], ["x", "t", "p"], ["x_next"]),
                ca.Function("out", [x, tk, p], [ca.vertcat(*plant.h(x, tk[1], p))], ["x", "t", "p"], ["y"]))
    u = open_loop_input(input_name, t)
    rhs = ca.Function("rhs", [x, t, p], [plant.f(x, u, p)], ["x", "t", "p"], ["xdot"])
    out = ca.Function("out", [x, t, p], [ca.vertcat(*plant.h(x, u, p))], ["x", "t", "p"], ["y"])
    return plant_step(rhs, step, dt, 0, "rk4_step"), out


@functools.cache
def _open_loop_functions(input_name: str, friction: str, dt: float, n: int, step: StepPlan, flow_model: str):
    step, out = _open_loop_step(input_name, friction, dt, step, flow_model)
    return horizon(step, n), out.map(n + 1)


def check_trajectory(t: np.ndarray, X: np.ndarray, names=STATES, closed_loop: bool = False) -> None:
    """Raise :class:`SimulationError` at the first sample where a state is not finite or a
    pressure is not positive, naming the state, the time and the step; the hint says what to try
    (``closed_loop``: a smaller dt or the gains)."""
    pressures = [names.index(n) for n in ("P1", "P2") if n in names]
    if np.isfinite(X).all() and (X[pressures] > 0).all():
        return
    bad = ~np.isfinite(X)
    for i in pressures:
        bad[i] |= X[i] <= 0
    if bad.any():
        k = int(np.argmax(bad.any(axis=0)))
        i = int(np.argmax(bad[:, k]))
        hint = "reduce dt, or check the gains" if closed_loop else "reduce dt or raise substeps"
        raise SimulationError(
            f"{names[i]} became {float(X[i, k])!r} at t = {float(t[k]):.6g} s (step {k}): the integration left the "
            f"physical domain; {hint}"
        )


def simulate_open_loop(input: str = "sine", params: Params | None = None, friction: str = "lugre",
                       duration: float | None = None, dt: float = 1e-3, substeps: int | None = None,
                       backend: str | None = None) -> SimResult:
    """Simulate the open-loop plant driven by ``u(t)`` of (6.1) or (6.2), or by a recorded command.

    Parameters
    ----------
    input : "sine" (6.1), "dsine" (6.2) or a :class:`pneucas.inputs.HeldInput`
        (:func:`pneucas.inputs.load_input`: held per step; its rows must fall on the step grid and
        stay within ``params``' ``u_max``).
    params : physical parameters (default: canonical).
    friction : "lugre" or "none".
    duration, dt : horizon and RK4 step, s (1 ms as in §6.1); ``duration`` ``None``: 20 s, or a
        recorded command's last ``t``.
    substeps : sub-steps per ``dt`` (the input is still evaluated at the stage times); ``None``:
        the fewest that make the step stable (:func:`pneucas.plant.step.plan`, which also
        chooses plain RK4 or the split step for a stiff seal, and refuses an unstable step).
    backend : "vm" (CasADi VM) or "compiled" (generated C, built once and cached; VM with a
        notice when no C compiler exists); ``None``: ``$PNEUCAS_BACKEND``, else "vm".
        Both give the same numbers (:mod:`pneucas.codegen.compiled`).

    Returns
    -------
    SimResult with columns ``x_v, P1, P2, v_p, x_p, z, F_f, u`` plus ``A_v, m1_dot, m2_dot,
    V1, V2, F_stop``; ``u`` is the input after the +-u_max limit, before the deadband.

    Raises
    ------
    ValueError for bad arguments or a step no scheme makes stable; SimulationError if the run
    leaves the physical domain.

    Examples
    --------
    >>> res = simulate_open_loop("sine", duration=0.1)
    >>> res.t[-1], res.columns[:3]
    (0.1, ('x_v', 'P1', 'P2'))
    """
    params = Params.canonical() if params is None else params
    held = isinstance(input, HeldInput)
    if duration is None:
        duration = input.end if held else 20.0
    n = step_count(duration, dt)
    step = plan(params, dt, friction, substeps)
    t = np.arange(n + 1) * dt
    grid = t[None, :]
    if held:
        input.check(params)
        grid = np.vstack([t, input.samples(dt, n)])
    structure = HELD if held else input
    pv = params.vector()
    x0 = params.initial_state()
    from .codegen.compiled import compiled_trajectory, use_compiled

    if use_compiled(backend):
        X, Y = compiled_trajectory(*_open_loop_step(structure, friction, float(dt), step, params.flow_model))(
            x0, grid, [pv])
        check_trajectory(t, X)
    else:
        run, out = _open_loop_functions(structure, friction, float(dt), n, step, params.flow_model)
        X = np.hstack([x0[:, None], np.asarray(run(x0, grid[:, :-1], pv))])
        check_trajectory(t, X)
        Y = np.asarray(out(X, grid, pv))
    names = list(OUTPUTS)
    u = Y[names.index("u_lim")]
    extra = [k for k in OUTPUTS if k not in ("F_f", "u_lim")]
    columns = STATES + ("F_f", "u") + tuple(extra)
    data = np.column_stack([X.T, Y[names.index("F_f")], u] + [Y[names.index(k)] for k in extra])
    units = dict(zip(STATES, STATE_UNITS)) | dict(zip(OUTPUTS, OUTPUT_UNITS)) | {"u": "V"}
    info = dict(kind="open-loop", input=input, friction=friction, dt=dt, duration=duration, substeps=step.substeps,
                scheme=step.scheme)
    return SimResult(t, columns, data, {c: units[c] for c in columns}, info)


def simulate_closed_loop(controller: str, trajectory: str = "ramp", gains=None, params: Params | None = None,
                         friction: str = "lugre", compensation: str = "none", observer: str = "none",
                         duration: float = 20.0, dt: float = 1e-3, controller_params: Params | None = None,
                         backend: str | None = None, sensors=None, substeps: int | None = None) -> SimResult:
    """Simulate a closed loop of chapter 6 (see :mod:`pneucas.closedloop` for the sampling).

    Parameters
    ----------
    controller : "smc", "cascade", "backstepping" or "dabsmc".
    trajectory : "ramp" (6.6, corrected), "dsine" (6.3) or a :class:`pneucas.references.Reference`
        (:func:`pneucas.references.load_reference`); refused if it leaves ``+-(L/2 - margin)`` of
        ``params``' stroke (:func:`pneucas.references.check_within_stroke`) or ends before ``duration``.
    gains : :class:`pneucas.gains.Gains` (default: the thesis set of Table 6.3).
    params : plant parameters (default canonical); ``controller_params`` the controller's
        nominal model (default: the same as the plant's).  The controller's estimates start
        from its model (or the gain file's ``[initial]``), never from the plant's values.
    friction : plant friction, "lugre" or "none".
    compensation : "none", "model" (SMC/cascade/backstepping) or "adaptive" (DAB-SMC).
    observer : "none" or "pressure" (6.9).
    backend : "vm", "compiled" or ``None``, as for :func:`simulate_open_loop`.
    sensors : :class:`pneucas.sensors.Sensors` (default: the thesis's ideal feedback).
    substeps : plant sub-steps per ``dt`` (the controller, its sampling and the held ``u``
        unchanged), as for :func:`simulate_open_loop` (``None``: the fewest stable ones).

    Returns
    -------
    SimResult with the plant states, ``F_f, u, x_d, e, a_p``, the controller's internal states
    and diagnostics (``F_f_hat``, ``s``, ...) and, with the observer, ``P1_hat, P2_hat``.  With
    a delay or a sample time above ``dt``, ``u`` is the command at the valve and ``u_cmd`` the
    controller's newest command; the rig's states (delay line, phase) follow.
    """
    from .closedloop import build_closed_loop
    from .gains import Gains, shipped
    from .sensors import IDEAL

    gains = shipped(controller) if gains is None else gains
    if not isinstance(gains, Gains) or gains.controller != controller:
        raise ValueError(f"gains: expected a Gains set for {controller!r}, got {getattr(gains, 'controller', gains)!r}")
    params = Params.canonical() if params is None else params
    pc = params if controller_params is None else controller_params
    n = step_count(duration, dt)
    reference(trajectory).check_horizon(duration)
    check_within_stroke(trajectory, params)
    step = plan(params, dt, friction, substeps)
    alpha = gains.observer.get("alpha", 1.4)
    cl = build_closed_loop(controller, trajectory, friction, compensation, observer, gains.options, alpha, dt,
                           IDEAL if sensors is None else sensors, flow_model=params.flow_model, step=step)
    t = np.arange(n + 1) * dt
    tk = cl.step_inputs(t)
    args = (params.vector(), pc.vector(), gains.vector())
    X0 = cl.initial_state(params, pc, gains)
    from .codegen.compiled import compiled_trajectory, use_compiled

    nX, nY = len(cl.states), len(cl.signals)
    # CSV order: plant states, F_f, u, x_d, e, the controller's and rig's states, the other signals
    columns = cl.states[:6] + cl.signals[:4] + cl.states[6:] + cl.signals[4:]
    order = list(range(6)) + [nX + i for i in range(4)] + list(range(6, nX)) + [nX + i for i in range(4, nY)]
    if use_compiled(backend):  # the runner writes the table in CSV order itself
        data = compiled_trajectory(cl.step, cl.outputs)(X0, tk, args, columns=np.argsort(order))
    else:
        run, outputs = _horizon(cl.step, cl.outputs, n)
        X = np.hstack([X0[:, None], np.asarray(run(X0, tk[:, :-1], *args))])
        data = np.hstack([X.T, np.asarray(outputs(X, tk, *args)).T])[:, order]
    check_trajectory(t, data.T, columns, closed_loop=True)
    info = dict(kind="closed-loop", controller=controller, trajectory=trajectory, friction=friction,
                compensation=compensation, observer=observer, gains=gains.label, dt=dt, duration=duration,
                sensors=cl.sensors.label, substeps=step.substeps, scheme=step.scheme)
    return SimResult(t, columns, data, {c: _unit(c) for c in columns}, info)


@functools.lru_cache(maxsize=64)
def _horizon(step, outputs, n):
    return horizon(step, n), outputs.map(n + 1)


_UNITS = dict(zip(STATES, STATE_UNITS)) | dict(zip(OUTPUTS, OUTPUT_UNITS)) | {
    "u": "V", "x_d": "m", "e": "m", "a_p": "m/s^2", "a_hat": "m/s^2", "A_v_cmd": "m^2", "F_f_hat": "N",
    "z_hat": "m", "z0_hat": "m", "z1_hat": "m", "sigma0_hat": "N/m", "sigma1_hat": "N s/m", "sigma12_hat": "N s/m",
    "P1_hat": "Pa", "P2_hat": "Pa", "P_tilde": "Pa", "e3": "Pa", "u_cmd": "V", "u_valve": "V", "v_hat": "m/s",
    "F_f_hat_dot": "N/s"}
_NUMBERED_UNITS = (("x_m", "m"), ("u_delay", "V"), ("u_pending", "V"))  # position window, commands in flight


def _unit(name: str) -> str:
    for prefix, unit in _NUMBERED_UNITS:
        if name.startswith(prefix) and name[len(prefix):].isdigit():
            return unit
    return _UNITS.get(name, "")
