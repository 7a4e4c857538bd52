"""The controller as it runs on a rig: one sample of law + estimators as a single Function.

:func:`build_controller` wraps a law of :mod:`pneucas.controllers` with everything the
controller itself keeps between samples (see :mod:`pneucas.sensors` for the signal model):

- the law's internal states (model-based friction ``z_hat``, DAB-SMC's observers and adaptive
  estimates) and the pressure observer (6.9), advanced over one sample period by classical
  RK4 with the sample's signals and the applied command held — what a discrete controller
  implementing the continuous-time laws does;
- the window of past position samples for the least-squares velocity (and acceleration) fit;
- with the pressure observer and a computation delay, the commands still on their way to the
  valve (the observer must integrate with the command the valve really has).

``step(c, y, ref, g, p_ctrl) -> (u, c_next, signals)``: ``c`` the controller state
(:attr:`SampledController.states`), ``y = (x_p, v_p, a_p, P1, P2)`` the rig's signals at the
sample (only those the configuration uses enter the expressions: see
:attr:`SampledController.measured`), ``ref = (x_d, x_d', x_d'', x_d''')``, ``g`` the gains and
``p_ctrl`` the controller's model.  ``u`` is the new command, after the ``+-u_max`` limit.
The same Function is simulated by :mod:`pneucas.closedloop` and exported as C by
:mod:`pneucas.codegen`, so the two compute the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca

from ..friction import exact_decay
from ..integrate import rk4_step
from ..observers import pressure_observer_rates
from ..params import symbolic
from ..sensors import IDEAL, Sensors, fit_weights
from . import Measurement, design, valve_command

__all__ = ["SampledController", "build_controller", "MEASURED", "REFERENCE"]

MEASURED = ("x_p", "v_p", "a_p", "P1", "P2")
"""The rig's signals, in the order of ``y``: position (m), velocity (m/s), acceleration (m/s^2),
chamber pressures (Pa)."""
REFERENCE = ("x_d", "xd1", "xd2", "xd3")


@dataclass(frozen=True)
class SampledController:
    """One sample of a controller (see the module docstring).

    Attributes
    ----------
    states : names of ``c`` (law states, observer estimates, position window, pending commands).
    signals : names of the ``signals`` output (``A_v_cmd``, the law's diagnostics, estimates).
    measured : which of :data:`MEASURED` the outputs depend on.
    step : ``(c, y, ref, g, p_ctrl) -> (u, c_next, signals)``.
    law : ``(xi, m, g, p_ctrl) -> (u, xi_dot)`` with ``m = (x_p, v_p, a_p, P1, P2, x_d, ..., x_d''')``,
        the law alone (continuous-time rates of its own states).
    period : sample period, s.
    """

    states: tuple[str, ...]
    signals: tuple[str, ...]
    measured: tuple[str, ...]
    step: ca.Function
    law: ca.Function
    period: float


def build_controller(controller: str, compensation: str = "none", observer: str = "none",
                     options: dict | None = None, observer_alpha: float = 1.4, sensors: Sensors = IDEAL,
                     period: float = 1e-3) -> SampledController:
    """Compose the law, its estimators and the sensors' estimators (module docstring).

    ``observer = "pressure"`` or ``sensors.pressure = "observer"`` replaces the pressures by the
    observer (6.9); ``sensors.acceleration = "observer"`` gives the laws the model-based
    ``(A2 P_L - F_hat)/M`` (:func:`.base.model_acceleration`) and DAB-SMC its observer (5.134).
    """
    d = design(controller)
    d.check(compensation)
    options = dict(options or {})
    if controller == "dabsmc" and sensors.acceleration == "observer":
        options["acceleration"] = "observer"
    use_observer = observer == "pressure" or sensors.pressure == "observer"
    needs_fit = sensors.velocity == "regression" or sensors.acceleration == "regression"
    window = sensors.velocity_window if needs_fit else 0
    pending = sensors.delay if use_observer else 0

    law_states = d.states(compensation)
    obs_states = ("P1_hat", "P2_hat") if use_observer else ()
    win_states = tuple(f"x_m{i}" for i in range(1, window))  # x_m[k-1], ..., x_m[k-window+1]
    pend_states = tuple(f"u_pending{i}" for i in range(1, pending + 1))  # u[k-1], ..., u[k-pending]
    names = law_states + obs_states + win_states + pend_states
    n_l, n_o, n_w = len(law_states), len(obs_states), len(win_states)

    pc, pc_ns = symbolic("c")
    g = ca.SX.sym("g", len(d.gains))
    g_ns = SimpleNamespace(**{n: g[i] for i, n in enumerate(d.gains)})
    acc_observer = sensors.acceleration == "observer"
    law = _law_function(d, compensation, options, acc_observer, g, g_ns, pc, pc_ns)

    c = ca.SX.sym("c", len(names))
    y = ca.SX.sym("y", len(MEASURED))
    ref = ca.SX.sym("ref", len(REFERENCE))
    x_m = y[0]
    signals = {}
    if window:
        samples = ca.vertcat(x_m, rows(c, n_l + n_o, n_l + n_o + n_w))
        c_x, c_v, c_a = fit_weights(window, sensors.fit_degree, period, sensors.prediction)
        x_fit, v_fit, a_fit = (ca.dot(ca.DM(w), samples) for w in (c_x, c_v, c_a))
        if sensors.prediction:
            x_m = x_fit
    v = v_fit if sensors.velocity == "regression" else y[1]
    a = a_fit if sensors.acceleration == "regression" else y[2]
    if sensors.velocity == "regression":
        signals["v_hat"] = v
    P = (c[n_l], c[n_l + 1]) if use_observer else (y[3], y[4])
    m = ca.vertcat(x_m, v, a, *P, ref)
    u, xi_dot, sig = law(c[:n_l], m, g, pc)
    applied = c[len(names) - 1] if pending else u  # the command at the valve during this sample

    # advance the controller's continuous states over the sample, signals and command held
    cont = ca.SX.sym("cont", n_l + n_o)
    hold = ca.SX.sym("hold", 1 + m.shape[0])
    parts = [law(cont[:n_l], hold[1:], g, pc)[1]]
    if use_observer:
        alpha = float(observer_alpha)
        parts += list(pressure_observer_rates(cont[n_l], cont[n_l + 1], hold[1], hold[2], hold[0], pc_ns, alpha))
    rhs = ca.Function("controller_rhs", [cont, ca.SX.sym("t"), ca.vertcat(hold, g, pc)], [ca.vertcat(*parts)])
    cont_next = rk4_step(rhs, period)(c[:n_l + n_o], 0, ca.vertcat(applied, m, g, pc)) if n_l + n_o else ca.SX(0, 1)
    for name in (n for n in BRISTLE_STATES if n in law_states):  # exact over the sample for stiff seals
        i = law_states.index(name)
        z_next = _bristle_update(rhs, cont, hold, g, pc, i, c[:n_l + n_o], ca.vertcat(applied, m), period)
        cont_next = ca.vertcat(rows(cont_next, 0, i), ca.if_else(z_next[0] < EXACT_FROM, cont_next[i], z_next[1]),
                               rows(cont_next, i + 1, n_l + n_o))
    c_next = ca.vertcat(cont_next, samples[:-1] if window else ca.SX(0, 1),
                        ca.vertcat(u, rows(c, n_l + n_o + n_w, len(names) - 1)) if pending else ca.SX(0, 1))

    sig_names = ("A_v_cmd",) + law.sig_names + tuple(signals)
    sig_out = ca.vertcat(sig, *signals.values())
    step = ca.Function("controller_step", [c, y, ref, g, pc], [u, c_next, sig_out],
                       ["c", "y", "ref", "g", "p_ctrl"], ["u", "c_next", "signals"])
    outs = [u, c_next, sig_out]
    measured = tuple(n for i, n in enumerate(MEASURED) if any(ca.depends_on(o, y[i]) for o in outs if o.numel()))
    return SampledController(names, sig_names, measured, step, law.pure, float(period))


@dataclass(frozen=True)
class _Law:
    function: ca.Function  # (xi, m, g, p_ctrl) -> (u, xi_dot, signals)
    pure: ca.Function  # (xi, m, g, p_ctrl) -> (u, xi_dot)
    sig_names: tuple[str, ...]

    def __call__(self, xi, m, g, pc):
        return self.function(xi, m, g, pc)


BRISTLE_STATES = ("z_hat", "z0_hat", "z1_hat")
"""The laws' bristle states: the feed-forward's ``z_hat`` (6.7) and DAB-SMC's observers
(5.107)-(5.108).  With the sample's signals held each rate is ``b - a z`` with ``a = |v|/g``
(``sm(v)/g`` for (6.7)) and ``b`` held, so the update over the sample is exact
(:func:`pneucas.friction.exact_decay`)."""

EXACT_FROM = 0.5
"""``a h`` from which a bristle state takes its exact update instead of the controller's RK4
(RK4's update of ``z' = b - a z`` is the degree-4 Taylor polynomial of ``e^{-a h}``: 4e-4
relative off at ``a h = 0.5``, unstable beyond 2.785).  The thesis's seals stay below 0.07 at
1 ms, so their runs keep RK4's arithmetic bit for bit; stiff seals (sigma0 of 1e5-1e7 N/m) reach
``a h`` of 1e2-1e4 at speed.  A pneucas scheme, not the thesis's."""


def _bristle_update(rhs, cont, hold, g, pc, i, c0, held, h):
    """``(a h, z_exact)`` of state ``i`` of ``rhs`` over one sample ``h`` from ``c0`` with ``held``
    signals: ``a = -d rate_i/d z_i``, ``b = rate_i`` at ``z_i = 0``; both must not depend on any
    controller state (checked, so that the update is exact)."""
    rate = rhs(cont, 0, ca.vertcat(hold, g, pc))[i]
    a = -ca.jacobian(rate, cont[i])
    b = ca.substitute(rate, cont[i], ca.SX(0))
    if ca.depends_on(ca.vertcat(a, b), cont):
        raise RuntimeError(f"bristle state {i}: its rate is not b - a z with a, b independent of the states")
    a0, b0 = ca.substitute([a, b], [hold], [held])
    return a0 * h, exact_decay(c0[i], a0, b0, h)


def _law_function(d, compensation, options, acc_observer, g, g_ns, pc, pc_ns) -> _Law:
    """``(xi, m, g, p_ctrl) -> (u, xi_dot, signals)`` of the law alone; ``signals[0] = A_v``."""
    states = d.states(compensation)
    xi = ca.SX.sym("xi", len(states))
    m = ca.SX.sym("m", len(MEASURED) + len(REFERENCE))
    meas = Measurement(m[0], m[1], m[2], m[3], m[4], tuple(m[5 + i] for i in range(4)))
    res = d.evaluate(meas, {n: xi[i] for i, n in enumerate(states)}, g_ns, pc_ns, compensation, options,
                     acceleration_observer=acc_observer)
    u, A_v = valve_command(res.N, meas, pc_ns, options.get("deadband_inverse", False),
                             options.get("deadband_width", 0.0))
    sig_names = tuple(sorted(res.signals))
    xi_dot = ca.vertcat(*[res.state_rates[n] for n in states]) if states else ca.SX(0, 1)
    names = ["xi", "m", "g", "p_ctrl"]
    f = ca.Function("law", [xi, m, g, pc], [u, xi_dot, ca.vertcat(A_v, *[res.signals[k] for k in sig_names])],
                    names, ["u", "xi_dot", "signals"])
    return _Law(f, ca.Function("controller", [xi, m, g, pc], [u, xi_dot], names, ["u", "xi_dot"]), sig_names)


def rows(v, start: int, stop: int):
    """``v[start:stop]`` as a column, empty when ``stop <= start`` (CasADi slices a 1x1 into 1x0)."""
    return v[start:stop] if stop > start else ca.SX(0, 1)
