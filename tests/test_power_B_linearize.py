"""Test power for ``pneucas.linearize`` and ``pneucas.interop`` (issue 21 item 8, group B).

Written against the one-line mutants that ``tests/test_interop.py`` let live (``docs/mutation.md``,
section B): the validated limits of the operating point at their exact boundaries, the order of
the poles, the frequency response and the pneumatic stiffness by second methods, and the
options of the python-control closed loop that the default run never exercises.  Values come
from hand formulas, numpy/scipy or ``pneucas simulate`` — never from the code under test.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pneucas import Params
from pneucas.gains import shipped
from pneucas.linearize import equilibrium, frequency_response, linearize, pneumatic_stiffness
from pneucas.params import load
from pneucas.simulate import simulate_closed_loop

P = Params.canonical()
SMALL = load(Path(__file__).with_name("data") / "small_cylinder.toml")  # A1 != A2, own P_s and stroke


def test_x_p_must_be_strictly_inside_the_stroke():
    half = P.L / 2
    for x in (half, -half, math.nan, math.inf):
        with pytest.raises(ValueError, match="x_p: expected a position inside the stroke"):
            equilibrium(P, x)
    for x in (math.nextafter(half, 0.0), math.nextafter(-half, 0.0)):
        assert equilibrium(P, x)[4] == x


def test_pressure_level_limits_are_inclusive():
    """``[P_atm, P_s]`` is closed: both ends are equilibria of a symmetric cylinder; one ulp out is refused."""
    for level in (P.P_atm, P.P_s):
        assert equilibrium(P, 0.0, level).tolist() == [0.0, level, level, 0.0, 0.0, 0.0]
    for level in (math.nextafter(P.P_atm, 0.0), math.nextafter(P.P_s, math.inf), math.nan):
        with pytest.raises(ValueError, match=r"pressure: expected a cap-side pressure in \[P_atm, P_s\]"):
            equilibrium(P, 0.0, level)


def test_rod_side_balancing_pressure_must_stay_below_the_supply():
    """Single rod: the rod side balancing ``P1`` is ``P_atm + (A1/A2)(P1 - P_atm)`` > ``P1``, so the
    largest cap-side level is ``P1* = P_atm + (A2/A1)(P_s - P_atm)`` (by hand), below ``P_s``."""
    p_star = SMALL.P_atm + SMALL.A2 / SMALL.A1 * (SMALL.P_s - SMALL.P_atm)
    x = equilibrium(SMALL, 0.0, p_star * (1 - 1e-9))
    assert x[2] == pytest.approx(SMALL.P_s, rel=2e-9) and x[2] <= SMALL.P_s
    with pytest.raises(ValueError, match="on the rod side to balance"):
        equilibrium(SMALL, 0.0, p_star * (1 + 1e-9))
    assert equilibrium(SMALL, 0.0, SMALL.P_atm)[2] == SMALL.P_atm  # nothing to balance at P_atm


def test_direction_must_be_plus_or_minus_one():
    for d in (0, 2, -2):
        with pytest.raises(ValueError, match="direction: expected"):
            linearize(P, direction=d)


def test_poles_are_sorted_by_real_then_imaginary_part_and_written_so():
    for params, friction in ((P, "lugre"), (SMALL, "none"), (SMALL, "lugre")):
        lin = linearize(params, 0.02, friction=friction)
        ev = np.linalg.eigvals(lin.A)
        by_hand = sorted(ev.tolist(), key=lambda z: (z.real, z.imag))
        assert lin.poles.tolist() == by_hand
        data = json.loads(lin.to_json())
        assert [(p["re"], p["im"]) for p in data["poles"]] == [(z.real, z.imag) for z in by_hand]
        assert np.array(data["A"]).tolist() == lin.A.tolist() and np.array(data["B"]).tolist() == lin.B.tolist()
        assert data["operating_point"] == {"x_v": 0.0, "P1": params.P1_0, "P2": lin.operating_point["P2"],
                                           "v_p": 0.0, "x_p": 0.02, "z": 0.0, "u_e": 0.0}
        assert data["friction"] == friction and data["direction"] == 1
        assert data["outputs"] == ["x_p", "v_p", "P1", "P2"] and data["inputs"] == ["u_e"]
    # the mechanical pair without friction: -j omega_n before +j omega_n (same real part)
    osc = [z for z in linearize(SMALL, friction="none").poles if z.imag != 0]
    assert osc[0].imag < 0 < osc[1].imag


@pytest.mark.parametrize("output", ["x_p", "v_p", "P1", "P2"])
def test_frequency_response_equals_the_real_block_solution(output):
    """A second method in real arithmetic: ``(j w I - A)(x_r + j x_i) = B`` is
    ``[[-A, -w I], [w I, -A]] [x_r; x_i] = [B; 0]``, and ``G(j w) = C_i (x_r + j x_i) + D_i``."""
    lin = linearize(SMALL, 0.03)
    i, n = lin.outputs.index(output), lin.A.shape[0]
    omega = np.logspace(-1, 4, 25)  # rad/s
    by_blocks = []
    for w in omega:
        M = np.block([[-lin.A, -w * np.eye(n)], [w * np.eye(n), -lin.A]])
        x = np.linalg.solve(M, np.concatenate([lin.B[:, 0], np.zeros(n)]))
        by_blocks.append(lin.C[i] @ (x[:n] + 1j * x[n:]) + lin.D[i, 0])
    np.testing.assert_allclose(frequency_response(lin, omega, output), by_blocks, rtol=1e-8)


def test_velocity_response_is_j_omega_times_position_response():
    """``v_p = dx_p/dt``: ``G_v(j w) = j w G_x(j w)`` at every ``w`` in rad/s (not Hz)."""
    lin = linearize(P, -0.1)
    omega = np.array([0.3, 7.0, 120.0, 2500.0])
    np.testing.assert_allclose(frequency_response(lin, omega, "v_p"), 1j * omega * frequency_response(lin, omega),
                               rtol=1e-9)


@pytest.mark.parametrize("params,x_p,pressure", [(SMALL, 0.03, 4.0e5), (SMALL, -0.07, None), (P, 0.2, 2.5e5)])
def test_pneumatic_stiffness_is_minus_the_force_slope_of_closed_chambers(params, x_p, pressure):
    """A second method: closed chambers compress adiabatically, ``P_i(x) = P_i0 (V_i0/V_i(x))^alpha``
    ((2.21) with no flow), ``F = A1 P1 - A2 P2 - P_atm (A1 - A2)``; ``K_p = -dF/dx`` by a central
    difference of 1 um (N/m)."""
    x0 = equilibrium(params, x_p, pressure)
    V1 = lambda x: params.V01 + params.A1 * (params.L / 2 + x)  # noqa: E731  (2.18), m^3
    V2 = lambda x: params.V02 + params.A2 * (params.L / 2 - x)  # noqa: E731

    def force(x):
        P1 = x0[1] * (V1(x_p) / V1(x)) ** params.alpha
        P2 = x0[2] * (V2(x_p) / V2(x)) ** params.alpha
        return params.A1 * P1 - params.A2 * P2 - params.P_atm * (params.A1 - params.A2)

    h = 1e-6
    assert pneumatic_stiffness(params, x_p, pressure) == pytest.approx(-(force(x_p + h) - force(x_p - h)) / (2 * h),
                                                                        rel=1e-6)


# -- python-control views -------------------------------------------------------------------------------------------

control = pytest.importorskip("control")


def _replay(sys, X0, n):
    return control.input_output_response(sys, np.arange(n + 1) * sys.dt, 0, X0)


def test_closed_loop_system_with_the_pressure_observer_its_default_alpha_and_a_controller_model():
    """The options a default run leaves out: observer (alpha from the gain set, else 1.4 as in
    ``simulate``), a controller model other than the plant, and the system's name.  DAB-SMC
    stage 3: its observer moves within 0.3 s (an SMC's stays at its start in the deadband)."""
    from pneucas.interop import closed_loop_system

    heavy = P.replace(M=1.5 * P.M)
    sys, X0 = closed_loop_system("dabsmc", compensation="adaptive", observer="pressure", controller_params=heavy,
                                 name="mine")
    assert sys.name == "mine"
    res = simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", observer="pressure", controller_params=heavy,
                               duration=0.3)
    resp = _replay(sys, X0, 300)
    for name in ("x_p", "u", "P1_hat"):
        np.testing.assert_array_equal(resp.outputs[sys.output_labels.index(name)], res[name], err_msg=name)
    assert np.ptp(res["P1_hat"]) > 1e3  # Pa: the observer did move, so its alpha mattered
    # and the controller model matters: with the plant as model the run differs
    plain = simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", observer="pressure", duration=0.3)
    assert np.abs(plain["u"] - res["u"]).max() > 1e-3  # V


def test_closed_loop_system_at_its_own_sample_time():
    from pneucas.interop import closed_loop_system

    sys, X0 = closed_loop_system("backstepping", dt=2e-3)
    assert sys.dt == 2e-3 and sys.name == "backstepping_closed_loop"
    res = simulate_closed_loop("backstepping", "ramp", duration=0.2, dt=2e-3)
    resp = _replay(sys, X0, 100)
    np.testing.assert_array_equal(resp.outputs[sys.output_labels.index("x_p")], res["x_p"])


def test_closed_loop_system_refuses_noisy_sensors_and_takes_noise_free_rigs():
    from pneucas.interop import closed_loop_system
    from pneucas.sensors import shipped_sensors

    rig = shipped_sensors("fast_rig")
    assert rig.noisy
    with pytest.raises(ValueError, match="sensors: a python-control closed loop runs without noise"):
        closed_loop_system("smc", sensors=rig)
    quiet = dataclasses.replace(rig, position_noise=0.0, pressure_noise=0.0)
    assert not quiet.noisy
    sys, X0 = closed_loop_system("smc", sensors=quiet)  # accepted, and it is the rig's loop
    res = simulate_closed_loop("smc", "ramp", duration=0.1, sensors=quiet)
    np.testing.assert_array_equal(_replay(sys, X0, 100).outputs[sys.output_labels.index("u")], res["u"])


def test_closed_loop_system_takes_a_gain_set():
    from pneucas.interop import closed_loop_system

    g = shipped("smc", "hand")
    sys, X0 = closed_loop_system("smc", gains=g, compensation="model")
    res = simulate_closed_loop("smc", "ramp", g, compensation="model", duration=0.1)
    np.testing.assert_array_equal(_replay(sys, X0, 100).outputs[sys.output_labels.index("u")], res["u"])


def test_natural_frequency_defaults_to_the_centre_at_the_initial_pressure():
    """``omega_n`` in rad/s at ``x_p = 0``, ``P1 = P1_0`` by hand: ``sqrt(r (A1^2 P1/V1 + A2^2 P2/V2) / M)``."""
    from pneucas.linearize import natural_frequency

    for p in (P, SMALL):
        P1 = p.P1_0
        P2 = p.P_atm + p.A1 / p.A2 * (P1 - p.P_atm)
        V1, V2 = p.V01 + p.A1 * p.L / 2, p.V02 + p.A2 * p.L / 2
        w = math.sqrt(p.r * (p.A1 ** 2 * P1 / V1 + p.A2 ** 2 * P2 / V2) / p.M)
        assert natural_frequency(p) == pytest.approx(w, rel=1e-12)
        assert pneumatic_stiffness(p) == pytest.approx(w ** 2 * p.M, rel=1e-12)


def test_closed_loop_system_takes_simulates_step_for_a_stiff_seal_and_refuses_a_reference_off_the_stroke():
    """sigma0 = 1e7 N/m (a real seal): the python-control loop uses the plant step ``simulate``
    plans (pneucas.plant.step.plan), so it reproduces the run sample for sample (it drifted by
    3e-8 m with plain RK4); a ramp beyond a 200 mm stroke is refused as ``simulate`` refuses it."""
    from pneucas.interop import closed_loop_system
    from pneucas.references import TrajectoryError

    stiff = P.replace(sigma0=1e7)
    sys, X0 = closed_loop_system("smc", params=stiff, compensation="model")
    res = simulate_closed_loop("smc", "ramp", params=stiff, compensation="model", duration=0.5)
    np.testing.assert_array_equal(_replay(sys, X0, 500).outputs[sys.output_labels.index("x_p")], res["x_p"])
    assert np.abs(res["x_p"]).max() > 1e-7  # m: it moved (presliding), so the step mattered
    with pytest.raises(TrajectoryError, match="outside"):
        closed_loop_system("smc", params=SMALL)
