"""The rig's sensors (:mod:`pneucas.sensors`) and the sampled loop around them.

* the encoder reads ``k/r`` exactly and is off by at most half a quantum; noise has the stated
  mean and standard deviation (sample bounds with explicit probabilities) and the same seed
  gives the same numbers;
* the least-squares velocity fit is exact on polynomials of its degree, lags a quadratic by
  ``(N - 1) T_s / 2`` for degree 1, and its acceleration is exact on quadratics for degree 2;
* sample-and-hold and the computation delay on a real loop: the valve's command changes only
  at samples and equals the command computed ``delay`` samples before;
* the controller's estimates start from the controller's model, not the plant's;
* the exported controller step with a rig (regression velocity, encoder, sample time > dt,
  delay) prints bit for bit the Python closed loop's numbers, and the CLI reads rig files.
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from pneucas import Params
from pneucas.closedloop import build_closed_loop
from pneucas.codegen import build, generate, make_export
from pneucas.gains import SHIPPED_DIR, shipped
from pneucas.sensors import IDEAL, SensorError, Sensors, fit_weights, load_sensors, noise_gain, shipped_sensors
from pneucas.simulate import simulate_closed_loop
from compiler import HAVE_CC

P = Params.canonical()


def test_encoder_reads_whole_counts_within_half_a_quantum():
    s = Sensors(position_resolution=1e-6)
    assert s.counts_per_metre == 1e6  # 1/1e-6 = 999999.9999999999 in floating point: rounded
    x = np.random.default_rng(0).uniform(-0.25, 0.25, 10000)
    xm = s.quantize(x)
    np.testing.assert_array_equal(xm, np.round(xm * 1e6) / 1e6)  # the double nearest to k/10^6
    assert np.max(np.abs(xm - x)) <= 0.5e-6 * (1 + 1e-9)
    assert Sensors().quantize(0.123) == 0.123  # no encoder: exact


def test_noise_statistics_and_seed():
    s = Sensors(position_noise=0.5e-6, pressure_noise=300.0, seed=7)
    n = 200_000
    w = s.noise(n)
    assert s.noise_channels() == ("x_p", "P1", "P2") and w.shape == (3, n)
    for row, sigma in zip(w, (0.5e-6, 300.0, 300.0)):
        # mean: |mean| < 5 sigma/sqrt(n) fails with probability 6e-7; std: the sample variance of
        # n normals has relative standard deviation sqrt(2/n) = 0.3 %, so 2 % is > 6 of them
        assert abs(row.mean()) < 5 * sigma / math.sqrt(n)
        assert abs(row.std() / sigma - 1) < 0.02
    assert abs(np.corrcoef(w[1], w[2])[0, 1]) < 5 / math.sqrt(n)  # independent chambers
    np.testing.assert_array_equal(w, s.noise(n))
    assert not np.array_equal(w, s.replace(seed=8).noise(n))
    assert Sensors(pressure="observer", pressure_noise=300.0).noise_channels() == ()  # nothing measured


@pytest.mark.parametrize("window", [2, 5, 10])
def test_degree_one_fit_is_exact_on_lines_and_lags_a_quadratic_by_half_the_window(window):
    Ts = 1e-3
    _, c_v, c_a = fit_weights(window, 1, Ts)
    tau = -Ts * np.arange(window)  # newest sample first
    a0, a1, a2 = 0.01, 0.3, 40.0
    np.testing.assert_allclose(c_v @ (a0 + a1 * tau), a1, rtol=1e-12)
    # on x = a2 tau^2 (velocity 2 a2 tau) the slope is the velocity at the window's centre
    lag = (window - 1) * Ts / 2
    np.testing.assert_allclose(c_v @ (a0 + a1 * tau + a2 * tau**2), a1 + 2 * a2 * (-lag), rtol=1e-11)
    assert not c_a.any()


def test_degree_two_fit_is_exact_on_quadratics_for_velocity_and_acceleration():
    Ts = 2e-3
    _, c_v, c_a = fit_weights(7, 2, Ts)
    tau = -Ts * np.arange(7)
    x = 0.02 - 0.4 * tau + 25.0 * tau**2
    np.testing.assert_allclose(c_v @ x, -0.4, rtol=1e-10)
    np.testing.assert_allclose(c_a @ x, 50.0, rtol=1e-9)
    # noise gain: the slope of a least-squares line through N samples spaced Ts has standard
    # deviation sqrt(12/(N (N^2 - 1)))/Ts per unit (independent) position error
    N = 5
    expected = math.sqrt(12 / (N * (N**2 - 1))) / 1e-3
    np.testing.assert_allclose(noise_gain(N, 1, 1e-3), expected, rtol=1e-12)


def test_validation_names_the_field():
    for kwargs, message in [({"velocity_window": 1}, "velocity_window: must lie in [2, 200], got 1"),
                            ({"fit_degree": 3}, "fit_degree: must lie in [1, 2], got 3"),
                            ({"acceleration": "regression"}, "acceleration: 'regression' needs fit_degree = 2"),
                            ({"delay": -1}, "delay: must lie in [0, 100], got -1"),
                            ({"delay": 1.5}, "delay: must be an integer, got float 1.5"),
                            ({"pressure_noise": -1.0}, "pressure_noise: must be >= 0, got -1.0"),
                            ({"velocity": "kalman"}, "velocity: must be one of true, regression, got 'kalman'"),
                            ({"sample_time": 0.0}, "sample_time: must be > 0 s, got 0.0")]:
        with pytest.raises(SensorError) as err:
            Sensors(**kwargs)
        assert str(err.value).startswith(message)
    with pytest.raises(SensorError, match="sample_time: 0.0015 s is not a whole multiple of dt = 0.001 s"):
        Sensors(sample_time=1.5e-3).ratio(1e-3)


def test_load_sensors_and_unknown_keys(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text("[sensors]\nvelocity = 'regression'\nvelocity_window = 4\n")
    assert load_sensors(path) == Sensors(velocity="regression", velocity_window=4)
    path.write_text("velocity = 'regression'\nwindow = 4\n")
    with pytest.raises(SensorError, match=r"unknown sensors key\(s\) window"):
        load_sensors(path)
    for name in ("fast_rig", "slow_rig", "position_only"):
        rig = shipped_sensors(name)
        assert rig.velocity == "regression" and rig.delay == 1 and rig.position_resolution == 1e-6


def test_sample_and_hold_and_delay_on_a_real_loop():
    rig = Sensors(sample_time=3e-3, delay=2, velocity="regression", velocity_window=4)
    g = shipped("backstepping", "hand")
    res = simulate_closed_loop("backstepping", "ramp", g, compensation="model", sensors=rig, duration=0.6)
    K, D = 3, 2
    u, u_cmd = res.u, res.u_cmd
    k = np.arange(res.t.size)
    samples = k[k % K == 0]
    # the valve's command changes only at samples, and is the command of D samples before
    for j, s in enumerate(samples):
        expected = u_cmd[samples[j - D]] if j >= D else 0.0
        np.testing.assert_array_equal(u[s:s + K], expected)
    assert np.abs(u).max() > 0.1  # the loop acts (the check above is not about zeros)


def test_estimates_start_from_the_controllers_model_not_the_plant():
    plant = P.replace(sigma0=2000.0, sigma1=50.0, sigma2=40.0)
    g = shipped("dabsmc", "hand")
    res = simulate_closed_loop("dabsmc", "ramp", g, plant, compensation="adaptive", duration=0.01,
                               controller_params=P)
    assert (res.sigma0_hat[0], res.sigma1_hat[0], res.sigma12_hat[0]) == (P.sigma0, P.sigma1, P.sigma1 + P.sigma2)
    assert res.P1[0] == plant.P1_0


def test_same_seed_same_csv_other_seed_other_csv(tmp_path):
    rig = shipped_sensors("fast_rig")
    g = shipped("smc", "hand")
    runs = [simulate_closed_loop("smc", "dsine", g, compensation="model", sensors=s, duration=0.3)
            for s in (rig, rig, rig.replace(seed=2))]
    for i, r in enumerate(runs):
        r.to_csv(tmp_path / f"{i}.csv")
    assert (tmp_path / "0.csv").read_bytes() == (tmp_path / "1.csv").read_bytes()
    assert (tmp_path / "0.csv").read_bytes() != (tmp_path / "2.csv").read_bytes()


def test_ideal_sensors_are_the_thesis_loop():
    cl = build_closed_loop("dabsmc", "ramp", "lugre", "adaptive", "none", shipped("dabsmc").options)
    assert cl.sensors == IDEAL and IDEAL.ideal
    assert cl.states[6:] == ("z0_hat", "z1_hat", "sigma0_hat", "sigma1_hat", "sigma12_hat")
    assert cl.step.size1_in(1) == 1  # t alone: no noise rows


def test_the_exported_step_takes_exactly_the_rigs_signals():
    g = shipped("dabsmc", "hand")
    fast = make_export("controller", "dabsmc", g, compensation="adaptive", sensors=shipped_sensors("fast_rig"))
    assert fast.info["measurements"] == ["x_p", "P1", "P2"]  # encoder and transducers, no velocity
    only = make_export("controller", "dabsmc", g, compensation="adaptive", sensors=shipped_sensors("position_only"))
    assert only.info["measurements"] == ["x_p"]
    assert {"P1_hat", "P2_hat", "x_m1", "u_pending1"} <= set(only.info["states"])




@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
@pytest.mark.parametrize("controller,compensation,rig", [
    ("dabsmc", "adaptive", "slow_rig"), ("backstepping", "model", "position_only")])
def test_exported_controller_with_a_rig_equals_python_bit_for_bit(controller, compensation, rig, tmp_path,
                                                                   monkeypatch):
    monkeypatch.setenv("PNEUCAS_CACHE_DIR", str(tmp_path / "cache"))
    sensors = shipped_sensors(rig).replace(position_noise=0.0, pressure_noise=0.0)  # noise is not in C
    g = shipped(controller, "hand")
    generate(make_export("controller", controller, g, compensation=compensation, sensors=sensors), tmp_path / "c")
    build(tmp_path / "c", cflags="-O2 -Werror")
    proc = subprocess.run([str(tmp_path / "c" / "main"), "2"], capture_output=True, text=True, timeout=120, check=True)
    lines = proc.stdout.splitlines()
    header, data = lines[0].split(","), np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    res = simulate_closed_loop(controller, "ramp", g, compensation=compensation, sensors=sensors, duration=2.0)
    assert data.shape[0] == res.t.size
    for i, name in enumerate(header):
        np.testing.assert_array_equal(data[:, i], res[name], err_msg=name)


def test_cli_simulate_with_a_shipped_rig_and_a_bad_rig_file(run_cli, tmp_path):
    out = tmp_path / "run.csv"
    rc, stdout, stderr = run_cli(["simulate", "--controller", "smc", "--trajectory", "ramp", "--compensation", "model",
                                  "--gains", SHIPPED_DIR / "smc_hand.toml", "--sensors", "fast_rig",
                                  "--duration", "0.05", "--out", out])
    assert rc == 0, stderr
    header = out.read_text().splitlines()[0].split(",")
    assert {"u_cmd", "v_hat", "x_m1", "u_delay1"} <= set(header)
    bad = tmp_path / "bad.toml"
    bad.write_text("delay = -3\n")
    out2 = tmp_path / "run2.csv"
    rc, stdout, stderr = run_cli(["simulate", "--controller", "smc", "--trajectory", "ramp", "--sensors", bad,
                                  "--out", out2])
    assert rc == 2 and stderr.strip() == f"pneucas: error: {bad}: delay: must lie in [0, 100], got -3"
    assert not out2.exists()


@pytest.mark.parametrize("degree,ahead", [(1, 1.0), (2, 1.5), (2, 0.0)])
def test_fit_evaluated_ahead_is_exact_on_polynomials_of_its_degree(degree, ahead):
    Ts, N = 2e-3, 8
    c_x, c_v, c_a = fit_weights(N, degree, Ts, ahead)
    tau = -Ts * np.arange(N)
    coef = [0.03, -0.25, 30.0][:degree + 1]
    q = np.polynomial.Polynomial(coef)
    tp = ahead * Ts
    np.testing.assert_allclose(c_x @ q(tau), q(tp), rtol=1e-12)
    np.testing.assert_allclose(c_v @ q(tau), q.deriv()(tp), rtol=1e-10)
    np.testing.assert_allclose(c_a @ q(tau), q.deriv(2)(tp) if degree == 2 else 0.0, rtol=1e-8, atol=1e-9)


def test_prediction_needs_the_fit_and_drives_the_laws_position():
    with pytest.raises(SensorError, match="prediction: needs velocity = 'regression'"):
        Sensors(prediction=1.0)
    rig = Sensors(velocity="regression", velocity_window=6, fit_degree=2, prediction=1.0)
    res = simulate_closed_loop("backstepping", "ramp", shipped("backstepping", "hand"), compensation="model",
                               sensors=rig, duration=0.5)
    plain = simulate_closed_loop("backstepping", "ramp", shipped("backstepping", "hand"), compensation="model",
                                 sensors=rig.replace(prediction=0.0), duration=0.5)
    assert not np.array_equal(res.u, plain.u)  # the extrapolated position and velocity change the command
