"""``--record measured`` (SPEC §6): what a rig measures, in the layout identify reads.

Checked against the closed loop's own record of its readings (the position window ``x_m1`` holds
the previous sample's encoder reading), the rig's sampling, the noise level estimated back by
:func:`pneucas.identify.data.estimate_noise`, and the chain experiment -> replay -> record ->
``load_experiment`` -> ``identify``.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneucas.identify import identify, load_experiment
from pneucas.identify.data import estimate_noise
from pneucas.identify.experiments import design
from pneucas.inputs import load_input
from pneucas.params import Params
from pneucas.result import measured
from pneucas.sensors import Sensors, shipped_sensors
from pneucas.simulate import simulate_closed_loop, simulate_open_loop

P = Params.canonical()


def test_closed_loop_record_is_what_the_controller_read():
    rig = shipped_sensors("fast_rig")
    res = simulate_closed_loop("dabsmc", "dsine", compensation="adaptive", duration=0.5, sensors=rig)
    m = measured(res, rig)
    assert m.columns == ("u", "x_p", "P1", "P2") and np.array_equal(m.t, res.t)
    np.testing.assert_array_equal(m.x_p[:-1], res.x_m1[1:])  # the reading the regression window stored
    np.testing.assert_allclose(m.x_p * 1e6, np.round(m.x_p * 1e6), rtol=0, atol=1e-6)  # on the 1 um grid
    np.testing.assert_array_equal(m.u, res.u)
    assert np.std(m.P1 - res.P1) == pytest.approx(300.0, rel=0.15)
    assert measured(res, rig).P2.tolist() == m.P2.tolist()  # reproducible from the rig's seed


def test_slow_rig_records_once_per_sample_with_the_held_command():
    rig = shipped_sensors("slow_rig")  # 2 ms samples at dt = 1 ms
    res = simulate_closed_loop("smc", "ramp", compensation="model", duration=0.2, sensors=rig)
    m = measured(res, rig)
    np.testing.assert_allclose(np.diff(m.t), 2e-3, rtol=1e-9)
    assert m.info["dt"] == 2e-3 and m.t.size == 101
    np.testing.assert_array_equal(res.u[0::2], res.u[1::2][:100].tolist() + [res.u[-1]])  # held over the sample
    np.testing.assert_array_equal(m.u, res.u[::2])


def test_a_rig_with_the_pressure_observer_records_no_pressures():
    rig = Sensors(position_resolution=1e-6, pressure="observer")
    m = measured(simulate_open_loop("sine", duration=0.05), rig)
    assert m.columns == ("u", "x_p")


def test_experiment_replay_record_identify(tmp_path):
    """experiment -> simulate --input U.csv --sensors R --record measured -> identify: the file reads back
    exactly, its noise is the rig's, and F_C of a plant with 38 N (not the start's 32.9 N) is recovered."""
    d = design("steps", duration=1.2)
    u_csv = tmp_path / "u.csv"
    np.savetxt(u_csv, np.column_stack([d.t, d.u]) + 0.0, delimiter=",", fmt="%.17g", header="t,u", comments="")
    truth = P.replace(F_C=38.0)
    rig = Sensors(position_resolution=1e-6, pressure_noise=300.0, seed=7)
    m = measured(simulate_open_loop(load_input(u_csv), truth), rig)
    run = tmp_path / "run.csv"
    m.to_csv(run)
    e = load_experiment(run, P.L)
    assert e.channels == ("x_p", "P1", "P2") and e.dt == pytest.approx(1e-3, rel=1e-12)
    np.testing.assert_array_equal(e.u, d.u)
    for c in e.channels:
        np.testing.assert_array_equal(e.y[c], m[c])
    assert estimate_noise(e.y["P1"]) == pytest.approx(300.0, rel=0.15)
    assert estimate_noise(e.y["x_p"]) >= 1e-6 / np.sqrt(12) * 0.999  # at least the encoder's quantization
    fit = identify([e], ["F_C"], P)
    assert fit.params.F_C == pytest.approx(38.0, rel=0.05)
