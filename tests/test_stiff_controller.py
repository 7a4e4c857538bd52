"""The model-based friction feed-forward (6.7) on a stiff seal: its bristle state is advanced
exactly over the sample where RK4 would be unstable (issue 20 item 3, the controller's side)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from pneucas import friction as fr
from pneucas.controllers.friction_comp import EXACT_FROM, model_z_update
from pneucas.params import Params, load

SMALL = Path(__file__).with_name("data") / "small_cylinder.toml"


def _a(v, p, k_sm):
    g = p.F_C / p.sigma0 + (p.F_S - p.F_C) / p.sigma0 * np.exp(-(v / p.v_s) ** 2)  # (3.x) g(v)/sigma0, m
    return (2 / np.pi) * v * np.arctan(k_sm * v) / g  # sm(v)/g (6.7), 1/s


@pytest.mark.parametrize("v", [0.3, -0.05, 3e-3])
def test_the_exact_update_is_the_closed_form_solution(v):
    p, k_sm, h, z0 = load(SMALL).replace(sigma0=1e7), 1e4, 1e-3, 1e-7
    a = _a(v, p, k_sm)
    assert a * h > EXACT_FROM  # the stiff branch
    z_ss = v / a
    expected = z_ss + (z0 - z_ss) * np.exp(-a * h)
    got = float(model_z_update(v, z0, p, k_sm, h, ca.DM(np.nan)))
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-18)
    assert abs(got) <= p.F_S / p.sigma0  # inside the bristle's reach


def test_below_the_threshold_rk4_is_kept_bit_for_bit():
    p, k_sm, h = Params.canonical(), 1e4, 1e-3
    for v in (0.0, 1e-4, 0.3, -0.5):
        assert _a(abs(v), p, k_sm) * h < EXACT_FROM
        assert float(model_z_update(v, 2e-3, p, k_sm, h, ca.DM(0.123456789))) == 0.123456789


@pytest.mark.parametrize("controller", ["smc", "backstepping"])
def test_a_stiff_seal_in_the_controllers_model_runs_without_nan(controller):
    """sigma0 = 1e7 N/m in plant and model: the feed-forward's RK4 over the 1 ms sample was
    unstable (a h up to ~300) and A_v_cmd became inf/NaN within 0.06 s."""
    from pneucas.gains import carried, shipped
    from pneucas.references import sine_reference
    from pneucas.runcheck import judge
    from pneucas.simulate import simulate_closed_loop

    p = load(SMALL).replace(sigma0=1e7)
    gains = carried(shipped(controller, "thesis"), Params.canonical(), p)
    res = simulate_closed_loop(controller, sine_reference(0.04, 0.5), gains, p, "lugre", "model", duration=2.0)
    assert np.all(np.isfinite(res.data))
    check = judge(res, p)
    assert not check.diverged and check.end_stop == 0, check.summary()
