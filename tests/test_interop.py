"""``pneucas linearize`` and the python-control views of the plant and the closed loop.

* The exact CasADi linearization equals a finite-difference linearization of the plant's f
  (central differences where f is smooth, one-sided in x_v on the side of ``direction``, where
  the orifice flow switches between supply and exhaust), including the input as the command
  beyond the deadband: a step of u from u_db to u_db + h moves the spool rate by B h.
* Without friction the mechanical poles are +-j omega_n with the closed form of a
  double-acting cylinder, omega_n^2 = (r/M)(A1^2 P1/V1 + A2^2 P2/V2) (single-rod cylinders
  too, with the rod side balancing the force); with LuGre the presliding stiffness sigma0 adds
  to the pneumatic one.
* The equilibrium is one: f(x_eq, 0) = 0; the file's flow_model is the one linearized.
* ``LIN.json`` holds what SPEC §5 lists; bad input exits 2 with one line and no file.
* python-control: the closed loop as a discrete-time NonlinearIOSystem reproduces
  ``pneucas simulate``; the plant's updfcn is f; the StateSpace carries the linearization.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pathlib import Path

from pneucas import Params
from pneucas.params import load
from pneucas.linearize import equilibrium, linearize, natural_frequency, pneumatic_stiffness
from pneucas.plant import STATES, build_plant
from pneucas.simulate import simulate_closed_loop


SMALL = load(Path(__file__).with_name("data") / "small_cylinder.toml")  # A1 != A2, own P_s
MODELS = {"canonical": Params.canonical(), "small": SMALL}

_SCALE = np.array([1e-3, 1e5, 1e5, 0.1, 0.1, 1e-5])  # typical x_v, P1, P2, v_p, x_p, z (m, Pa, Pa, m/s, m, m)


def _finite_difference(params, x_p, friction, direction):
    f = build_plant(friction, params.flow_model).f
    p = params.vector()
    x0 = equilibrium(params, x_p)
    scale = 1e-4 * _SCALE  # step per state
    A = np.zeros((6, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = scale[j]
        if j == 0:  # one-sided, on the side of the opening spool
            A[:, j] = (np.asarray(f(x0 + direction * e, 0.0, p)).ravel() - np.asarray(f(x0, 0.0, p)).ravel()) / (
                direction * scale[j])
        else:
            A[:, j] = (np.asarray(f(x0 + e, 0.0, p)).ravel() - np.asarray(f(x0 - e, 0.0, p)).ravel()) / (2 * scale[j])
    h = 1e-3  # V beyond the deadband edge
    u_edge = direction * params.u_db
    B = (np.asarray(f(x0, u_edge + direction * h, p)).ravel() - np.asarray(f(x0, u_edge, p)).ravel()) / (direction * h)
    return A, B


@pytest.mark.parametrize("friction", ["lugre", "none"])
@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("x_p", [-0.2, 0.0, 0.15])
@pytest.mark.parametrize("model", ["canonical", "iso6358", "small"])
def test_linearization_matches_finite_differences(friction, direction, x_p, model):
    params = Params.canonical().replace(flow_model="iso6358") if model == "iso6358" else MODELS[model]
    x_p = x_p * params.L / 0.5  # the same place in the stroke
    lin = linearize(params, x_p, friction=friction, direction=direction)
    A_fd, B_fd = _finite_difference(params, x_p, friction, direction)
    # in state units scaled to typical sizes (m, Pa, m/s), relative to the largest entry
    D = np.diag(_SCALE)
    scaled, scaled_fd = np.linalg.solve(D, lin.A @ D), np.linalg.solve(D, A_fd @ D)
    np.testing.assert_allclose(scaled, scaled_fd, rtol=0, atol=1e-7 * np.abs(scaled).max())
    np.testing.assert_allclose(lin.B[:, 0], B_fd, rtol=1e-9, atol=0)


def test_equilibrium_is_an_equilibrium():
    params = Params.canonical()
    x = equilibrium(params, 0.1)
    np.testing.assert_array_equal(np.asarray(build_plant("lugre").f(x, 0.3, params.vector())).ravel(), 0.0)
    assert x[1] == x[2] == params.P1_0  # the §6.1 level, balanced (zero net force)
    # single-rod: the rod side balances the cap side's level, A1 P1 - A2 P2 = P_atm (A1 - A2)
    x = equilibrium(SMALL, 0.05)
    assert x[1] == SMALL.P1_0 and x[2] == pytest.approx(101325.0 + 4.909 / 4.123 * (x[1] - 101325.0), rel=1e-14)
    xdot = np.asarray(build_plant("lugre").f(x, 0.3, SMALL.vector())).ravel()
    assert xdot[[0, 1, 2, 4, 5]].tolist() == [0.0] * 5 and abs(xdot[3]) < 1e-9  # m/s^2: rounding of the force


def test_linearize_follows_flow_model():
    """An ISO 6358 file is linearized with its own valve: the spool column of chamber 1's rate is
    alpha R T/V1 dm1'/dx_v with the ISO flow from P_s, C rho0 P_s sqrt(T0/T) [1 - ((P1/P_s - b)/(1 - b))^2]^m
    per x_v_max of opening (subsonic here: P1/P_s = 0.6 > b)."""
    q = Params.canonical().replace(flow_model="iso6358", C=2e-8)
    V1 = q.V01 + q.A1 * q.L / 2
    ratio = (q.P1_0 / q.P_s - q.b) / (1 - q.b)
    dm1 = 2e-8 * 1.185 * q.P_s * np.sqrt(293.15 / q.T) * (1 - ratio**2) ** q.m / q.x_v_max
    assert linearize(q).A[1, 0] == pytest.approx(q.alpha * q.R * q.T / V1 * dm1, rel=1e-12)
    assert linearize(q).A[1, 0] != linearize(Params.canonical()).A[1, 0]


@pytest.mark.parametrize("model", ["canonical", "small"])
@pytest.mark.parametrize("x_p", [-0.2, 0.0, 0.1, 0.24])
def test_poles_without_friction_are_the_closed_form_natural_frequency(x_p, model):
    params = MODELS[model]
    x_p = x_p * params.L / 0.5
    poles = linearize(params, x_p, friction="none").poles
    osc = poles[np.abs(poles.imag) > 0]
    # omega_n^2 = (r/M)(A1^2 P1/V1 + A2^2 P2/V2), by hand from (2.21)-(2.22) linearized at v = 0,
    # P2 = P_atm + (A1/A2)(P1 - P_atm) balancing the force
    V1 = params.V01 + params.A1 * (params.L / 2 + x_p)
    V2 = params.V02 + params.A2 * (params.L / 2 - x_p)
    P1 = params.P1_0
    P2 = params.P_atm + params.A1 / params.A2 * (P1 - params.P_atm)
    w2 = params.r / params.M * (params.A1 ** 2 * P1 / V1 + params.A2 ** 2 * P2 / V2)
    assert osc.size == 2
    np.testing.assert_allclose(np.abs(osc.imag), np.sqrt(w2), rtol=1e-9)
    np.testing.assert_allclose(osc.real, 0.0, atol=1e-9 * np.sqrt(w2))
    assert natural_frequency(params, x_p) == pytest.approx(np.sqrt(w2), rel=1e-12)


def test_lugre_presliding_adds_the_bristle_stiffness():
    params = Params.canonical()
    poles = linearize(params, 0.0).poles
    osc = poles[np.abs(poles.imag) > 0]
    k = pneumatic_stiffness(params, 0.0) + params.sigma0  # N/m
    c = params.sigma1 + params.sigma2  # N s/m: F_f = sigma0 z + (sigma1 + sigma2) v at z = 0
    np.testing.assert_allclose(np.sort_complex(osc), np.sort_complex(np.roots([params.M, c, k])), rtol=1e-9)


def test_cli_writes_lin_json_and_bode(run_main, tmp_path):
    rc, out, err = run_main(["linearize", "--x-p", "0.05", "--out", tmp_path / "lin.json", "--bode", tmp_path / "b.png"])
    assert rc == 0, err
    data = json.loads((tmp_path / "lin.json").read_text())
    assert {"A", "B", "C", "D", "states", "inputs", "outputs", "operating_point", "poles"} <= set(data)
    assert data["inputs"] == ["u_e"] and data["states"] == list(STATES)
    assert data["operating_point"]["x_p"] == 0.05
    assert "no deadband" in data["note"] and "no deadband" in out
    lin = linearize(x_p=0.05)
    np.testing.assert_array_equal(np.array(data["A"]), lin.A)
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args,message", [
    (["--x-p", "0.25"], "x_p: expected a position inside the stroke"),
    (["--x-p", "nan"], "x_p: expected a position inside the stroke"),
    (["--pressure", "-1"], "pressure: expected a cap-side pressure in [P_atm, P_s] = [101972, 509851] Pa"),
    (["--pressure", "2e6"], "pressure: expected a cap-side pressure in [P_atm, P_s]"),  # issue 21: was 4x P_s
    (["--pressure", "101971.5"], "pressure: expected a cap-side pressure in [P_atm, P_s]"),  # just below P_atm
    (["--pressure", "6.1e5", "--params", "tests/data/small_cylinder.toml"],  # P1 fits, its balancing P2 does not
     "on the cap side needs 7"),
])
def test_cli_bad_input(run_main, tmp_path, args, message, monkeypatch):
    monkeypatch.chdir(Path(__file__).parents[1])
    rc, out, err = run_main(["linearize", *args, "--out", tmp_path / "lin.json"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "lin.json").exists()


# -- python-control ---------------------------------------------------------------------------

control = pytest.importorskip("control", reason="python-control views need the 'control' extra")


def test_closed_loop_system_reproduces_simulate():
    from pneucas.interop import closed_loop_system

    sys, X0 = closed_loop_system("dabsmc", compensation="adaptive")
    assert sys.isdtime() and sys.dt == 1e-3
    t = np.arange(301) * 1e-3
    resp = control.input_output_response(sys, t, 0, X0)
    res = simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", duration=0.3)
    for name in ("x_p", "P1", "u", "e"):
        np.testing.assert_array_equal(resp.outputs[sys.output_labels.index(name)], res[name])


def test_plant_system_dynamics_are_f():
    from pneucas.interop import plant_system

    sys = plant_system()
    x = np.array([2e-4, 3.2e5, 2.9e5, 0.05, 0.01, 1e-6])
    p = Params.canonical().vector()
    np.testing.assert_array_equal(sys.dynamics(0.0, x, [1.3]), np.asarray(build_plant("lugre").f(x, 1.3, p)).ravel())
    assert sys.input_labels == ["u"] and sys.state_labels == list(STATES)
    assert sys.output(0.0, x, [9.0])[sys.output_labels.index("u_lim")] == Params.canonical().u_max


def test_linear_system_is_the_linearization():
    from pneucas.interop import linear_system

    lin = linearize(x_p=-0.1)
    ss = linear_system(lin)
    np.testing.assert_array_equal(ss.A, lin.A)
    np.testing.assert_array_equal(ss.B, lin.B)
    assert ss.input_labels == ["u_e"] and ss.output_labels == list(lin.outputs)
    np.testing.assert_allclose(np.sort_complex(ss.poles()), np.sort_complex(lin.poles), rtol=1e-9, atol=1e-9)


def test_a_missing_optional_package_names_its_extra():
    from pneucas._optional import require

    with pytest.raises(ImportError, match=r"pneucas_no_such_package is not installed: pip install 'pneucas\[control\]'"):
        require("pneucas_no_such_package", "control")


def test_cli_output_checked_before_work(run_main, tmp_path):
    rc, out, err = run_main(["linearize", "--out", tmp_path / "missing" / "lin.json"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "does not exist" in err
    (tmp_path / "lin.json").mkdir()
    rc, out, err = run_main(["linearize", "--out", tmp_path / "lin.json"])
    assert rc == 2 and "is a folder" in err
