"""Test power for :mod:`pneucas.sensors` (issue 21 item 8, group A; ``docs/mutation.md`` section A).

Each test was written against mutants of the module that the suite let through: the validated
limits (each accepted exactly at its bound and refused one step beyond), the noise rows of each
channel combination, the symbolic encoder, the sample ratio and the fit's weights.  The expected
values are computed here by hand (closed-form least-squares weights, integer counts) or with
numpy's generator directly, never read back from the module.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from pneucas.sensors import MAX_DELAY, MAX_WINDOW, SensorError, Sensors, fit_weights, noise_gain


@pytest.mark.parametrize("field,accepted,refused", [
    ("velocity_window", [3, MAX_WINDOW], [MAX_WINDOW + 1]),
    ("fit_degree", [1, 2], [0, 3]),
    ("delay", [0, MAX_DELAY], [-1, MAX_DELAY + 1]),
    ("prediction", [0.0, 0.5, float(MAX_DELAY)], [-0.5, -1e-12, MAX_DELAY + 0.5]),
    ("position_resolution", [0.0, 1e-12], [-1e-12]),
    ("position_noise", [0.0, 1e-12], [-1e-12]),
    ("pressure_noise", [0.0, 1e-9], [-1e-9]),
    ("sample_time", [1e-9, 1.0], [0.0, -1e-3]),
    ("seed", [0, 2**63 - 1], [-1, 2**63]),
])
def test_every_validated_limit_is_accepted_at_the_bound_and_refused_beyond(field, accepted, refused):
    base = {"velocity": "regression", "fit_degree": 2} if field in ("velocity_window", "prediction", "fit_degree") else {}
    for value in accepted:
        assert getattr(Sensors(**(base | {field: value})), field) == value
    for value in refused:
        with pytest.raises(SensorError, match=f"^{field}: "):
            Sensors(**(base | {field: value}))


def test_the_default_regression_window_is_the_five_point_slope():
    """``velocity_window = 5`` by default (the fast rig's ``N = 5``): the degree-1 least-squares
    slope over ``tau = 0, -T, ..., -4T`` is ``(2 x0 + x1 - x3 - 2 x4)/(10 T)``."""
    s = Sensors(velocity="regression")
    T = 1e-3
    c_x, c_v, c_a = fit_weights(s.velocity_window, s.fit_degree, T)
    np.testing.assert_allclose(c_v, np.array([2, 1, 0, -1, -2]) / (10 * T), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(c_x, np.array([3, 2, 1, 0, -1]) / 5, rtol=1e-12, atol=1e-15)  # q(0) = mean + slope*2T
    np.testing.assert_array_equal(c_a, np.zeros(5))
    assert noise_gain(5, 1, T) == pytest.approx(np.sqrt(10) / (10 * T), rel=1e-12)


@pytest.mark.parametrize("ahead", [0.0, 1.0, 2.5])
def test_three_point_quadratic_fit_is_the_second_difference_and_its_extrapolation(ahead):
    """Three samples and degree 2 interpolate: ``a_hat = (x0 - 2 x1 + x2)/T^2`` whatever
    ``ahead``; ``v_hat = q'(tau_p) = (3 x0 - 4 x1 + x2)/(2T) + tau_p a_hat``."""
    T = 2e-3
    c_x, c_v, c_a = fit_weights(3, 2, T, ahead)
    tp = ahead * T
    np.testing.assert_allclose(c_a, np.array([1, -2, 1]) / T**2, rtol=1e-10)
    np.testing.assert_allclose(c_v, np.array([3, -4, 1]) / (2 * T) + tp * np.array([1, -2, 1]) / T**2, rtol=1e-10)
    # the value ahead: Lagrange interpolation through (0, x0), (-T, x1), (-2T, x2) at tau_p
    lagrange = np.array([(tp + T) * (tp + 2 * T) / (2 * T**2), -tp * (tp + 2 * T) / T**2, tp * (tp + T) / (2 * T**2)])
    np.testing.assert_allclose(c_x, lagrange, rtol=1e-10, atol=1e-12)


def test_noise_rows_for_each_channel_combination():
    """One row per noisy channel, drawn as ``sigma * standard_normal((3, n))[channel]`` of
    ``default_rng(seed)``; observer pressures take no pressure noise."""
    n, seed = 7, 11
    draws = np.random.default_rng(seed).standard_normal((3, n))
    cases = [
        (dict(position_noise=2e-6), ("x_p",), [2e-6 * draws[0]]),
        (dict(pressure_noise=300.0), ("P1", "P2"), [300.0 * draws[1], 300.0 * draws[2]]),
        (dict(position_noise=1e-6, pressure_noise=50.0), ("x_p", "P1", "P2"),
         [1e-6 * draws[0], 50.0 * draws[1], 50.0 * draws[2]]),
        (dict(position_noise=1e-6, pressure_noise=50.0, pressure="observer"), ("x_p",), [1e-6 * draws[0]]),
        (dict(pressure_noise=50.0, pressure="observer"), (), []),
    ]
    for fields, channels, rows in cases:
        s = Sensors(seed=seed, **fields)
        assert s.noise_channels() == channels, fields
        assert s.noisy == bool(channels)
        noise = s.noise(n)
        assert noise.shape == (len(channels), n), fields
        if rows:
            np.testing.assert_array_equal(noise, np.vstack(rows))


@pytest.mark.parametrize("x,counts", [(1.2345674e-3, 1235), (1.2344999e-3, 1234), (-2.4e-6, -2), (-2.6e-6, -3),
                                      (0.0, 0), (0.2491234, 249123)])
def test_symbolic_and_numeric_encoder_read_the_same_whole_counts(x, counts):
    """``floor(x r + 1/2)/r`` with ``r = 1e6`` counts/m for a 1 um encoder, symbolic (the closed
    loop's and the exported C's) and numeric alike."""
    s = Sensors(position_resolution=1e-6)
    assert s.counts_per_metre == 1e6
    sym = ca.SX.sym("x")
    reading = float(ca.Function("q", [sym], [s.quantize(sym)])(x))
    assert reading == counts / 1e6 == float(s.quantize(x))


def test_counts_per_metre_rounds_only_whole_counts():
    assert Sensors(position_resolution=1e-6).counts_per_metre == 1e6
    assert Sensors(position_resolution=2.5e-7).counts_per_metre == 4e6
    assert Sensors(position_resolution=3e-7).counts_per_metre == pytest.approx(1 / 3e-7, rel=1e-15)
    assert Sensors(position_resolution=3e-7).counts_per_metre != round(1 / 3e-7)
    assert Sensors().counts_per_metre == 0.0 and Sensors().quantize(0.123456789) == 0.123456789


@pytest.mark.parametrize("sample_time,dt,K", [(1e-3, 1e-3, 1), (2e-3, 1e-3, 2), (3e-3, 1e-3, 3), (1e-3, 2.5e-4, 4),
                                              (None, 7e-4, 1)])
def test_sample_ratio_in_whole_steps(sample_time, dt, K):
    assert Sensors(sample_time=sample_time).ratio(dt) == K


@pytest.mark.parametrize("sample_time,dt", [(2.5e-3, 1e-3), (1e-3, 2e-3), (1e-3, 3e-3), (1.0001e-3, 1e-3)])
def test_sample_time_not_a_whole_number_of_steps_is_refused(sample_time, dt):
    with pytest.raises(SensorError, match="^sample_time: .* not a whole multiple of dt"):
        Sensors(sample_time=sample_time).ratio(dt)


def test_ideal_means_exact_signals_every_step():
    assert Sensors().ideal and Sensors(velocity_window=7, seed=3, label="x").ideal
    assert Sensors(pressure="observer", pressure_noise=100.0).ideal is False  # the observer is not ideal feedback
    for fields in (dict(position_resolution=1e-6), dict(position_noise=1e-9), dict(pressure_noise=1.0),
                   dict(sample_time=2e-3), dict(delay=1), dict(velocity="regression"), dict(acceleration="observer")):
        assert not Sensors(**fields).ideal, fields


def test_structure_separates_exactly_the_rigs_whose_functions_differ():
    """The window length shapes the Functions only when a fit uses it; noise levels and the seed
    never do (they are data), whether a channel is noisy does."""
    def same(a, b):
        return Sensors(**a).structure(1e-3) == Sensors(**b).structure(1e-3)

    assert same(dict(velocity_window=5), dict(velocity_window=7))
    assert not same(dict(velocity="regression", velocity_window=5), dict(velocity="regression", velocity_window=7))
    assert not same(dict(velocity="regression", fit_degree=2, acceleration="regression", velocity_window=5),
                    dict(velocity="regression", fit_degree=2, acceleration="regression", velocity_window=7))
    assert same(dict(position_noise=1e-6, seed=1), dict(position_noise=3e-6, seed=2))
    assert not same(dict(position_noise=1e-6), dict())
    assert not same(dict(sample_time=2e-3), dict(sample_time=3e-3))
    assert same(dict(sample_time=1e-3), dict())  # K = 1 either way
