"""The laws' bristle states on a stiff seal (issue 20 item 3, the controller's side): the
feed-forward's ``z_hat`` (6.7) and DAB-SMC's observers (5.107)-(5.108) are advanced exactly over
the sample where the controller's RK4 would be unstable, and by RK4 as before where it is not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneucas.controllers.sampled import BRISTLE_STATES, EXACT_FROM, build_controller
from pneucas.gains import carried, shipped
from pneucas.params import Params, load

SMALL = Path(__file__).with_name("data") / "small_cylinder.toml"


def _a_b(name, v, p, k_sm, e2):
    """The state's rate ``b - a z`` by hand: (6.7) with sm(v) = (2/pi) v atan(k_sm v), or (5.107)-(5.108)."""
    g = p.F_C / p.sigma0 + (p.F_S - p.F_C) / p.sigma0 * np.exp(-(v / p.v_s) ** 2)  # g(v)/sigma0, m
    if name == "z_hat":
        return (2 / np.pi) * v * np.arctan(k_sm * v) / g, v
    w = abs(v) / g
    return w, (v - e2 / p.M) if name == "z0_hat" else (v + e2 / p.M * w)


def _one_sample(controller, compensation, p, gains, v, c0):
    ctrl = build_controller(controller, compensation, options=gains.options)
    y = np.array([0.01, v, 0.0, p.P1_0, p.P2_0])
    ref = np.array([0.0101, v * 1.01, 0.0, 0.0])
    u, c_next, sig = ctrl.step(c0, y, ref, gains.vector(), p.vector())
    return ctrl, np.asarray(c_next).ravel()


def _expected(a, b, z, h, scheme):
    if scheme == "exact":
        return b / a + (z - b / a) * np.exp(-a * h)
    x = -a * h  # RK4 on z' = b - a z: z R(x) + b h (R(x) - 1)/x, R the degree-4 Taylor polynomial of e^x
    R = 1 + x + x**2 / 2 + x**3 / 6 + x**4 / 24
    return z * R + b * h * (1 + x / 2 + x**2 / 6 + x**3 / 24)


@pytest.mark.parametrize("sigma0,scheme", [(1e7, "exact"), (4500.0, "rk4")])
@pytest.mark.parametrize("v", [0.3, -0.05])
def test_the_feed_forward_bristle_update(sigma0, scheme, v):
    p = load(SMALL).replace(sigma0=sigma0)
    gains = shipped("backstepping", "thesis")
    ctrl, c_next = _one_sample("backstepping", "model", p, gains, v, np.array([1e-7]))
    a, b = _a_b("z_hat", v, p, gains.options["k_sm"], 0.0)
    assert (a * ctrl.period >= EXACT_FROM) == (scheme == "exact")
    assert c_next[ctrl.states.index("z_hat")] == pytest.approx(_expected(a, b, 1e-7, ctrl.period, scheme), rel=1e-10)


def test_dabsmc_observers_exact_on_a_stiff_seal():
    p = load(SMALL).replace(sigma0=1e7)
    gains = shipped("dabsmc", "hand")
    ctrl, c_next = _one_sample("dabsmc", "adaptive", p, gains, 0.2, np.r_[1e-7, -1e-7, p.sigma0, p.sigma1, p.sigma2])
    i = {n: ctrl.states.index(n) for n in ("z0_hat", "z1_hat")}
    # e2 of (5.103): e1' + k1 e1 with e1 = x_p - x_d, e1' = v - x_d'
    e1, e1_d = 0.01 - 0.0101, 0.2 - 0.2 * 1.01
    e2 = e1_d + gains.values["k1"] * e1
    for name in ("z0_hat", "z1_hat"):
        a, b = _a_b(name, 0.2, p, None, e2)
        assert a * ctrl.period > EXACT_FROM
        z0 = 1e-7 if name == "z0_hat" else -1e-7
        assert c_next[i[name]] == pytest.approx(_expected(a, b, z0, ctrl.period, "exact"), rel=1e-9)
    assert set(BRISTLE_STATES) >= {"z0_hat", "z1_hat", "z_hat"}


@pytest.mark.parametrize("controller", ["smc", "backstepping"])
def test_a_stiff_seal_in_the_controllers_model_runs_without_nan(controller):
    """sigma0 = 1e7 N/m in plant and model: the feed-forward's RK4 over the 1 ms sample was
    unstable (a h up to ~300) and A_v_cmd became inf within 0.04 s."""
    from pneucas.references import sine_reference
    from pneucas.runcheck import judge
    from pneucas.simulate import simulate_closed_loop

    p = load(SMALL).replace(sigma0=1e7)
    gains = carried(shipped(controller, "thesis"), Params.canonical(), p)
    res = simulate_closed_loop(controller, sine_reference(0.04, 0.5), gains, p, "lugre", "model", duration=2.0)
    assert np.all(np.isfinite(res.data))
    check = judge(res, p)
    assert not check.diverged and check.end_stop == 0, check.summary()
