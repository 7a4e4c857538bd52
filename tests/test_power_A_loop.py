"""Test power for :mod:`pneucas.controllers.sampled` and :mod:`pneucas.closedloop` (issue 21
item 8, group A; ``docs/mutation.md`` section A).

Written against mutants the suite let through: the option combinations (pressure observer with
a computation delay of 0 to 3 samples and a regression window, the default polytropic exponent,
acceleration from the quadratic fit), the rig's bookkeeping in the closed loop (the sample phase
for K = 3 and 4, the logged ``u_cmd`` exactly when the command lags, the window's first reading
of a non-zero initial position, noise added to each measured channel) and the logged error.
The expected numbers come from the observer (6.9) integrated here by a hand-written RK4 with the
command the valve really has, hand least-squares weights, and the controller's step called
directly with the rig's reading formed by hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneucas.closedloop import build_closed_loop
from pneucas.controllers.sampled import build_controller
from pneucas.gains import OBSERVER_DEFAULTS, shipped
from pneucas.observers import pressure_observer_rates
from pneucas.params import Params
from pneucas.plant import STATES
from pneucas.references import reference
from pneucas.sensors import Sensors

P = Params.canonical()
SMC = shipped("smc", "hand")


def _rk4(f, x, h):
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize("delay", [0, 1, 2, 3])
def test_observer_integrates_with_the_command_at_the_valve_and_the_delay_line_shifts(delay):
    """Pressure observer (6.9) + delay ``D`` + a 3-sample regression: over one sample ``T`` the
    estimates follow RK4 of (6.9) with the measured position, the fitted velocity
    ``(x0 - x2)/(2T)`` and the command ``u[k-D]`` held (the new one when ``D = 0``); the window
    and the delay line shift by one sample."""
    T = 2e-3
    rig = Sensors(delay=delay, velocity="regression", velocity_window=3)
    ctrl = build_controller("smc", "none", "pressure", SMC.options, 1.3, rig, T)
    pend = tuple(f"u_pending{i}" for i in range(1, delay + 1))
    assert ctrl.states == ("P1_hat", "P2_hat", "x_m1", "x_m2") + pend
    assert ctrl.measured == ("x_p",)  # velocity and pressures are estimated
    x0, x1, x2 = 0.0105, 0.0101, 0.0094
    pending = [0.7, -1.9, 2.3][:delay]
    c = np.array([3.1e5, 2.4e5, x1, x2] + pending)
    ref = np.array([0.012, 0.2, 0.5, 0.0])
    u, c_next, sig = (np.asarray(o, dtype=float).ravel() for o in ctrl.step(c, [x0, 9.0, 9.0, 9e5, 9e5], ref,
                                                                             SMC.vector(), P.vector()))
    v_hat = (x0 - x2) / (2 * T)
    assert sig[ctrl.signals.index("v_hat")] == pytest.approx(v_hat, rel=1e-12)
    applied = pending[-1] if delay else u[0]
    rates = lambda Ph: np.array(pressure_observer_rates(Ph[0], Ph[1], x0, v_hat, applied, P, 1.3), dtype=float).ravel()
    np.testing.assert_allclose(c_next[:2], _rk4(rates, c[:2], T), rtol=1e-12)
    np.testing.assert_array_equal(c_next[2:4], [x0, x1])
    np.testing.assert_array_equal(c_next[4:], ([u[0]] + pending[:-1]) if delay else [])
    # the law saw the observer's pressures and the fitted velocity, not the rig's 9e5 Pa and 9 m/s
    m = np.r_[x0, v_hat, 9.0, c[0], c[1], ref]
    assert u[0] == float(ctrl.law(np.zeros(0), m, SMC.vector(), P.vector())[0])


def test_the_default_observer_exponent_is_the_shipped_default():
    rig = Sensors()
    default = build_controller("smc", "none", "pressure", SMC.options, sensors=rig)
    c, y, ref = np.array([3.1e5, 2.4e5]), [0.01, 0.1, 0.0, 0.0, 0.0], [0.012, 0.2, 0.5, 0.0]
    out = lambda ctrl: np.asarray(ctrl.step(c, y, ref, SMC.vector(), P.vector())[1], dtype=float).ravel()
    alpha = OBSERVER_DEFAULTS["alpha"]
    assert alpha == 1.4
    np.testing.assert_array_equal(out(default), out(build_controller("smc", "none", "pressure", SMC.options, alpha, rig)))
    assert not np.array_equal(out(default), out(build_controller("smc", "none", "pressure", SMC.options, 1.0, rig)))


def test_acceleration_from_the_quadratic_fit_is_the_second_difference():
    """``acceleration = "regression"`` with 3 samples, degree 2: the law's ``a_hat`` is
    ``(x0 - 2 x1 + x2)/T^2`` and ``v_hat = (3 x0 - 4 x1 + x2)/(2T)``, not the rig's signals."""
    T = 1e-3
    rig = Sensors(velocity="regression", fit_degree=2, velocity_window=3, acceleration="regression")
    g = shipped("dabsmc", "hand")
    ctrl = build_controller("dabsmc", "none", options=g.options | {"acceleration": "measured"}, sensors=rig, period=T)
    x0, x1, x2 = 0.0100, 0.0098, 0.0097
    n = len(ctrl.states)
    c = np.zeros(n)
    c[ctrl.states.index("x_m1")], c[ctrl.states.index("x_m2")] = x1, x2
    sig = np.asarray(ctrl.step(c, [x0, 5.0, 50.0, 3e5, 2e5], [0.01, 0.0, 0.0, 0.0], g.vector(), P.vector())[2]).ravel()
    assert sig[ctrl.signals.index("a_hat")] == pytest.approx((x0 - 2 * x1 + x2) / T**2, rel=1e-9)
    assert sig[ctrl.signals.index("v_hat")] == pytest.approx((3 * x0 - 4 * x1 + x2) / (2 * T), rel=1e-9)
    assert set(ctrl.measured) == {"x_p", "P1", "P2"}


def test_ideal_feedback_logs_no_velocity_estimate_and_no_lagged_command():
    cl = build_closed_loop("smc", "ramp", compensation="model", options=SMC.options)
    assert "v_hat" not in cl.controller.signals and "u_cmd" not in cl.signals
    assert cl.signals[:5] == ("F_f", "u", "x_d", "e", "a_p")
    assert cl.dt == 1e-3 and cl is build_closed_loop("smc", "ramp", compensation="model", options=SMC.options, dt=1e-3)


@pytest.mark.parametrize("rig,lagged", [(Sensors(sample_time=2e-3), True), (Sensors(delay=1), True),
                                        (Sensors(sample_time=1e-3), False), (Sensors(velocity="regression"), False)])
def test_u_cmd_is_logged_exactly_when_the_valve_lags_the_command(rig, lagged):
    cl = build_closed_loop("smc", "ramp", options=SMC.options, sensors=rig)
    assert ("u_cmd" in cl.signals) == lagged
    assert ("v_hat" in cl.signals) == (rig.velocity == "regression")


@pytest.mark.parametrize("K", [3, 4])
def test_the_sample_phase_counts_K_steps_and_the_valve_holds_in_between(K):
    dt = 1e-3
    cl = build_closed_loop("smc", "ramp", options=SMC.options, sensors=Sensors(sample_time=K * dt), dt=dt)
    assert cl.states[-2:] == ("u_valve", "phase")
    X = cl.initial_state(P, P, SMC)
    phases, valve, cmds = [], [], []
    iu = cl.signals.index("u_cmd")
    for k in range(3 * K + 1):
        t = cl.step_inputs([k * dt])
        Y = np.asarray(cl.outputs(X, t, P.vector(), P.vector(), SMC.vector())).ravel()
        phases.append(X[-1])
        valve.append(Y[cl.signals.index("u")])
        cmds.append(Y[iu])
        X = np.asarray(cl.step(X, t, P.vector(), P.vector(), SMC.vector())).ravel()
    assert phases == [k % K for k in range(3 * K + 1)]
    for k in range(3 * K + 1):  # the valve takes the command at each sample and holds it K steps
        assert valve[k] == cmds[k - k % K]
    assert len(set(valve)) > 1


def test_the_window_starts_with_the_reading_of_the_initial_position():
    plant = P.replace(x_p0=0.0123456789)
    rig = Sensors(velocity="regression", velocity_window=4, position_resolution=1e-6, delay=2, sample_time=2e-3)
    cl = build_closed_loop("smc", "ramp", options=SMC.options, sensors=rig, observer="pressure")
    X0 = dict(zip(cl.states, cl.initial_state(plant, P, SMC)))
    assert [X0[f"x_m{i}"] for i in (1, 2, 3)] == [0.012346] * 3  # round(12345.6789 um) = 12346 um
    assert [X0[n] for n in ("u_pending1", "u_pending2", "u_delay1", "u_delay2", "u_valve", "phase")] == [0.0] * 6
    assert X0["x_p"] == 0.0123456789


def test_noise_adds_to_each_measured_channel_before_the_encoder():
    """The loop's command equals the controller's step fed by hand with
    ``(quantize(x_p + n_x), v_p, a_p, P1 + n_1, P2 + n_2)``; the window stores the reading."""
    rig = Sensors(position_noise=1e-6, pressure_noise=500.0, position_resolution=1e-6, velocity="regression",
                  velocity_window=3)
    cl = build_closed_loop("smc", "dsine", compensation="model", options=SMC.options, sensors=rig)
    assert cl.sensors.noise_channels() == ("x_p", "P1", "P2")
    t, noise = 0.37, np.array([2.7e-6, 1234.0, -567.0])
    ref = np.array([float(v) for v in reference("dsine").expressions(t)])
    X = cl.initial_state(P, P, SMC)  # on the reference, moving with it (the command is not saturated)
    X[STATES.index("x_p")], X[STATES.index("P1")], X[STATES.index("P2")], X[STATES.index("v_p")] = \
        0.034675, 3.1e5, P.P2_0, ref[1]
    X[cl.states.index("x_m1")], X[cl.states.index("x_m2")] = 0.034588, 0.034501
    tk = np.r_[t, noise]
    Y = dict(zip(cl.signals, np.asarray(cl.outputs(X, tk, P.vector(), P.vector(), SMC.vector())).ravel()))
    X_next = dict(zip(cl.states, np.asarray(cl.step(X, tk, P.vector(), P.vector(), SMC.vector())).ravel()))
    reading = np.floor((0.034675 + 2.7e-6) * 1e6 + 0.5) / 1e6
    assert X_next["x_m1"] == reading == 0.034678 and X_next["x_m2"] == 0.034588
    assert Y["x_d"] == ref[0] and Y["e"] == 0.034675 - ref[0]
    c = X[len(STATES):]
    y = [reading, ref[1], Y["a_p"], 3.1e5 + 1234.0, P.P2_0 - 567.0]
    u = float(cl.controller.step(c, y, ref, SMC.vector(), P.vector())[0])
    assert Y["u"] == u and 0.5 < abs(u) < P.u_max
    for wrong in ([reading, ref[1], Y["a_p"], 3.1e5, P.P2_0], [reading, ref[1], Y["a_p"], 3.1e5 + 1234.0, P.P2_0],
                  [reading, ref[1], Y["a_p"], 3.1e5, P.P2_0 - 567.0]):  # the noise of each pressure matters
        assert abs(float(cl.controller.step(c, wrong, ref, SMC.vector(), P.vector())[0]) - u) > 1e-3


@pytest.mark.parametrize("sigma0,scheme", [(16384.0, "exact"), (16384.0 * (1 - 2**-20), "rk4")])
def test_the_bristle_switch_takes_the_exact_update_from_a_h_equal_to_exact_from(sigma0, scheme):
    """DAB-SMC's observers (5.107)-(5.108) at ``a h = EXACT_FROM = 0.5`` exactly (``a = |v|/g``,
    powers of two throughout: ``g = F_C/sigma0 = 2^-10`` m once ``exp(-(v/v_s)^2)`` underflows,
    ``|v| = 0.5`` m/s, ``h = 2^-10`` s) take the exact update; just below it, RK4's
    ``z R(-a h) + b h (R(-a h) - 1)/(-a h)``, ``R`` the degree-4 Taylor polynomial of ``e^x``."""
    from pneucas.controllers.sampled import EXACT_FROM

    p = P.replace(F_C=16.0, F_S=20.0, v_s=0.01, sigma0=sigma0)
    g = shipped("dabsmc", "hand")
    h, v = 2.0**-10, 0.5
    ctrl = build_controller("dabsmc", "adaptive", options=g.options | {"acceleration": "measured"}, period=h)
    z = {"z0_hat": 3e-4, "z1_hat": -2e-4}
    c = np.array([z["z0_hat"], z["z1_hat"], p.sigma0, p.sigma1, p.sigma1 + p.sigma2])
    assert ctrl.states[:5] == ("z0_hat", "z1_hat", "sigma0_hat", "sigma1_hat", "sigma12_hat")
    x_p, ref = 0.01, np.array([0.0101, 0.49, 0.0, 0.0])
    c_next = np.asarray(ctrl.step(c, [x_p, v, 0.0, 3e5, 2e5], ref, g.vector(), p.vector())[1]).ravel()
    a = v / (p.F_C / p.sigma0)
    assert (a * h == EXACT_FROM) == (scheme == "exact") and a * h <= EXACT_FROM
    e2 = (v - ref[1]) + g.values["k1"] * (x_p - ref[0])  # (5.131)
    for i, name in enumerate(("z0_hat", "z1_hat")):
        b = v - e2 / p.M if name == "z0_hat" else v + e2 / p.M * a  # (5.107), (5.108): z' = b - a z
        if scheme == "exact":
            expected = b / a + (z[name] - b / a) * np.exp(-a * h)
        else:
            x = -a * h
            expected = z[name] * (1 + x + x**2 / 2 + x**3 / 6 + x**4 / 24) + b * h * (1 + x / 2 + x**2 / 6 + x**3 / 24)
        assert c_next[i] == pytest.approx(expected, rel=1e-12)


def test_the_acceleration_observer_replaces_the_accelerometer_by_the_model():
    """``acceleration = "observer"`` with the ideal velocity: backstepping (no friction model,
    ``F_hat = 0``) computes the command the ideal rig computes when its accelerometer reads
    ``A2 P_L/M`` with ``P_L = (P1 - P2) + (A1 - A2)/A2 (P1 - P_atm)`` (2.22), whatever the rig's
    ``a_p`` says; the step does not read it."""
    from pneucas.params import load
    from pathlib import Path

    p = load(Path(__file__).with_name("data") / "small_cylinder.toml")
    g = shipped("backstepping", "hand")
    observed = build_controller("backstepping", "none", options=g.options, sensors=Sensors(acceleration="observer"))
    ideal = build_controller("backstepping", "none", options=g.options)
    assert observed.measured == ("x_p", "v_p", "P1", "P2") and "a_p" in ideal.measured
    x_p, v, P1, P2, ref = 0.01, 0.05, p.P1_0 + 1.5e4, p.P2_0, [0.0101, 0.05, 0.0, 0.0]  # |u| < u_max
    a_model = p.A2 * ((P1 - P2) + (p.A1 - p.A2) / p.A2 * (P1 - p.P_atm)) / p.M
    u_obs = float(observed.step([], [x_p, v, -77.0, P1, P2], ref, g.vector(), p.vector())[0])
    u_ideal = float(ideal.step([], [x_p, v, a_model, P1, P2], ref, g.vector(), p.vector())[0])
    u_zero = float(ideal.step([], [x_p, v, 0.0, P1, P2], ref, g.vector(), p.vector())[0])
    assert u_obs == pytest.approx(u_ideal, rel=1e-12) and 0.5 < abs(u_obs) < p.u_max and abs(u_zero - u_obs) > 0.1


def test_a_closed_loop_is_immutable_and_hashed_by_identity():
    """Caches key on the ClosedLoop object itself (one per configuration and rig): it must be
    hashable although its ``config`` holds a dict, equal only to itself, and frozen."""
    import dataclasses

    cl = build_closed_loop("smc", "ramp", options=SMC.options)
    other = build_closed_loop("smc", "ramp", options=SMC.options, dt=2e-3)
    assert hash(cl) == object.__hash__(cl) and {cl: 1, other: 2}[cl] == 1
    assert cl == cl and cl != other
    with pytest.raises(dataclasses.FrozenInstanceError):
        cl.dt = 2e-3
