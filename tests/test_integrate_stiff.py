"""The plant step for stiff seals (issue 20 item 3): :mod:`pneucas.plant.step`, :func:`pneucas.integrate.split_step`.

Every value is checked against something computed another way: the exact bristle update against
the closed form of (3.10) with v held; the split step's order on a linear system against its
matrix exponential; the plant step on the small cylinder (``tests/data/small_cylinder.toml``,
sigma0 = 1e5 and 1e7 N/m) against plain RK4 at 1/100 or 1/1000 of the step (converged: halving
that step again moves x_p by < 1e-11 m, measured); stability over a long stick-slip run by the
physical invariant |z| <= F_S/sigma0 and bounded pressures.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from pneucas import friction as fr
from pneucas.integrate import horizon, rk4_step, split_step
from pneucas.params import Params, load
from pneucas.plant import build_plant
from pneucas.plant.step import RK4, StepPlan, plan, plant_step, velocity_bound
from pneucas.references import sine_reference
from pneucas.simulate import simulate_closed_loop, simulate_open_loop

SMALL = load(Path(__file__).parent / "data" / "small_cylinder.toml")
DT = 1e-3


def _open_loop(p: Params, duration: float, dt: float, step: StepPlan) -> np.ndarray:
    """States (6 x n+1) under u = 1.2 sin(2 pi t) (6.1) by ``step`` at ``dt``."""
    plant = build_plant("lugre", p.flow_model)
    x, t, w = ca.SX.sym("x", 6), ca.SX.sym("t"), ca.SX.sym("p", plant.f.size1_in(2))
    rhs = ca.Function("rhs", [x, t, w], [plant.f(x, 1.2 * ca.sin(2 * ca.pi * t), w)], ["x", "t", "p"], ["xdot"])
    n = int(round(duration / dt))
    X = horizon(plant_step(rhs, step, dt, 0), n)(p.initial_state(), np.arange(n)[None, :] * dt, p.vector())
    return np.hstack([p.initial_state()[:, None], np.asarray(X)])


# -- the exact bristle update ----------------------------------------------------------------------

@pytest.mark.parametrize("v, z, g, h", [(0.3, 1e-6, 3e-4, 1e-3), (-1.0, 0.0, 1.5e-6, 1e-3), (0.02, -2e-4, 2e-4, 5e-4),
                                        (1e-9, 1e-7, 1e-4, 1e-3)])
def test_exact_z_update_is_the_closed_form_of_the_bristle_equation(v, z, g, h):
    a = abs(v) / g
    z_ss = v / a
    expected = z_ss + (z - z_ss) * math.exp(-a * h)  # (3.10) with v and g(v) held
    assert float(fr.lugre_z_exact(v, z, g, h)) == pytest.approx(expected, rel=1e-13, abs=1e-20)


def test_exact_z_update_at_rest_is_the_pre_sliding_limit_without_nan():
    assert float(fr.lugre_z_exact(0.0, 2e-6, 1e-5, 1e-3)) == 2e-6  # a = 0: z + v h with v = 0
    v = 1e-14  # a h = 1e-12: z + v h to the last digit
    assert float(fr.lugre_z_exact(v, 1e-7, 1e-5, 1e-3)) == pytest.approx(1e-7 + v * 1e-3, rel=1e-15)
    vs = ca.SX.sym("v")
    d = ca.Function("d", [vs], [ca.jacobian(fr.lugre_z_exact(vs, 0.0, 1e-5, 1e-3), vs)])
    assert float(d(0.0)) == pytest.approx(1e-3)  # dz/dv = h at rest: finite, no 0/0 in the derivative


def test_exact_z_update_keeps_the_bristle_within_the_stribeck_bound():
    """z(h) lies between z and z_ss = g sign(v): |z| <= F_S/sigma0 is invariant for any a h."""
    p = SMALL.replace(sigma0=1e7)
    for v in np.linspace(-2.0, 2.0, 41):
        g = float(fr.lugre_g(v, p.F_C, p.F_S, p.v_s, p.sigma0))
        for z in (-p.F_S / p.sigma0, 0.0, p.F_S / p.sigma0):
            zn = float(fr.lugre_z_exact(v, z, g, DT))
            assert min(z, math.copysign(g, v) if v else z) - 1e-18 <= zn <= max(z, math.copysign(g, v) if v else z) + 1e-18


# -- the split step's order ------------------------------------------------------------------------

def test_split_step_is_second_order_and_stable_on_a_stiff_linear_system():
    """y' = -y + 40 z, z' = y - a z against expm at t = 0.1 s.  a = 50 (a h <= 0.05): the error
    divides by 4.000 per halving of h (order 2; measured 3.9998).  a = 2e4 (a h = 20 to 2.5):
    bounded, below 2e-7 with the full state near 1 (measured 1.7e-7; the ratios 1.4, 1.8, 2.8 rise
    towards 4 as a h falls, the order reduction of splitting in the stiff regime), where plain RK4
    (a h = 20 > 2.785) diverges."""
    x, t, w, tau = ca.SX.sym("x", 2), ca.SX.sym("t"), ca.SX.sym("w", 1), ca.SX.sym("tau")
    rhs = ca.Function("rhs", [x, t, w], [ca.vertcat(-x[0] + 40 * x[1], x[0] - w[0] * x[1])])
    # z(tau) with y held: z_ss + (z - z_ss) e^{-a tau}, z_ss = y/a
    exact = ca.Function("E", [x, t, w, tau], [x[0] / w[0] + (x[1] - x[0] / w[0]) * ca.exp(-w[0] * tau)])
    x0 = np.array([1.0, 0.0])

    def error(a, h, step):
        n = int(round(0.1 / h))
        X = horizon(step(h), n)(x0, np.zeros((1, n)), a)
        return np.abs(np.asarray(X)[:, -1] - expm(np.array([[-1.0, 40.0], [1.0, -a]]) * 0.1) @ x0).max()

    split = lambda h: split_step(rhs, exact, 1, h)  # noqa: E731
    e = [error(50.0, h, split) for h in (1e-3, 5e-4, 2.5e-4)]
    assert 3.99 < e[0] / e[1] < 4.01 and 3.99 < e[1] / e[2] < 4.01, e
    assert error(2e4, 1e-3, split) < 2e-7
    assert not error(2e4, 1e-3, lambda h: rk4_step(rhs, h)) < 1e3


# -- the plan --------------------------------------------------------------------------------------

def test_thesis_cylinder_keeps_plain_rk4():
    c = Params.canonical()
    assert plan(c, DT) == RK4 and plan(c, DT, "none") == RK4
    assert plan(c, DT, substeps=4) == StepPlan("rk4", 4)
    assert velocity_bound(c) == pytest.approx(3.336, abs=1e-3)  # R T m'(P_s -> P_atm)/(P_s A), m' choked


def test_velocity_bound_is_the_choked_exhaust_speed_by_hand():
    p = SMALL
    A_v = p.w * min(p.x_v_max, p.k_v * (p.u_max - p.u_db))
    choked = p.C_d * A_v * p.P_s / math.sqrt(p.T) * math.sqrt(p.r / p.R * (2 / (p.r + 1)) ** ((p.r + 1) / (p.r - 1)))
    assert velocity_bound(p) == pytest.approx(p.R * p.T * choked / (p.P_s * min(p.A1, p.A2)), rel=1e-12)


@pytest.mark.parametrize("sigma0, expected", [(4500.0, RK4), (1e5, StepPlan("split", 1)), (1e6, StepPlan("split", 1)),
                                              (1e7, StepPlan("split", 2))])
def test_stiff_seals_take_the_split_step(sigma0, expected):
    assert plan(SMALL.replace(sigma0=sigma0), DT) == expected


def test_an_unstable_configuration_is_refused_naming_the_remedy():
    p = SMALL.replace(sigma0=1e8)
    with pytest.raises(ValueError) as info:
        plan(p, DT, substeps=1)
    assert str(info.value) == ("friction.sigma0 = 1e+08 N/m makes the 0.001 s step unstable with 1 sub-step(s) (free mode: "
                               "amplification 74.3 > 1, v_bound = 1.07 m/s); use substeps >= 5 (--substeps 5) or "
                               "dt <= 0.0002 s")
    assert plan(p, DT) == StepPlan("split", 5)  # the remedy works
    with pytest.raises(ValueError, match=r"^valve\.tau = 1e-07 s makes .* with 64 sub-step\(s\)"):
        plan(Params.canonical().replace(tau=1e-7), DT)
    with pytest.raises(ValueError, match="substeps: expected an integer from 1 to 64"):
        plan(p, DT, substeps=0)


# -- the plant step against a fine reference ---------------------------------------------------------

@pytest.mark.parametrize("sigma0, fine, n_plan, tol", [(1e5, 100, 1, 1.5e-6), (1e7, 1000, 2, 1e-4)])
def test_split_step_matches_a_fine_rk4_reference(sigma0, fine, n_plan, tol):
    """0.5 s of (6.1) on the small cylinder: sliding at up to 0.24 m/s and two reversals (stick).
    Measured max |x_p - ref|: 1e5: 7.2e-7 m (1 sub-step), 1.8e-7 (2), 4.5e-8 (4): ratio 4, order 2;
    1e7: 3.9e-5 m (2 sub-steps, omega h = 1.44: not yet asymptotic), 1.6e-6 (4).  Tolerances: about
    2x the measured error at the plan's sub-steps; doubling them must gain at least the order's 4x
    less a margin (3x)."""
    p = SMALL.replace(sigma0=sigma0)
    assert plan(p, DT) == StepPlan("split", n_plan)
    ref = _open_loop(p, 0.5, DT / fine, RK4)[:, ::fine]
    assert np.abs(ref[3]).max() > 0.2  # sliding
    assert p.F_C / p.sigma0 < np.abs(ref[5]).max() <= p.F_S / p.sigma0  # the bristle saturates (sliding)
    errors = [np.abs(_open_loop(p, 0.5, DT, StepPlan("split", n))[4] - ref[4]).max() for n in (n_plan, 2 * n_plan)]
    assert errors[0] < tol and errors[1] < errors[0] / 3, errors


def test_long_stick_slip_run_at_sigma0_1e7_stays_bounded():
    """20 s of the backstepping loop on the decreasing sine (6.3) scaled to 0.05 m (the stroke is
    0.2 m) at sigma0 = 1e7 N/m, dt = 1 ms: the plan's
    split step (2 sub-steps); |z| <= F_S/sigma0 (the exact update's invariant), pressures in
    (P_atm/2, 1.05 P_s), no NaN (the run raises on any)."""
    p = SMALL.replace(sigma0=1e7)
    ref = sine_reference(0.05, decay=0.16)
    res = simulate_closed_loop("backstepping", ref, params=p, duration=20.0, backend="vm")
    assert (res.info["scheme"], res.info["substeps"]) == ("split", 2)
    assert np.abs(res["z"]).max() <= p.F_S / p.sigma0 * (1 + 1e-12)
    for c in ("P1", "P2"):
        assert p.P_atm / 2 < res[c].min() and res[c].max() < 1.05 * p.P_s
    stuck = np.abs(res["v_p"]) < 1e-4
    assert 0.01 < stuck.mean() < 0.99  # both stick and slip happen


def test_open_loop_refusal_and_explicit_substeps():
    p = SMALL.replace(sigma0=1e8)
    with pytest.raises(ValueError, match=r"use substeps >= 5 \(--substeps 5\)"):
        simulate_open_loop("sine", p, duration=0.01, substeps=1)
    res = simulate_open_loop("sine", p, duration=0.5, substeps=5)
    assert (res.info["scheme"], res.info["substeps"]) == ("split", 5)
    assert np.abs(res["z"]).max() <= p.F_S / p.sigma0 * (1 + 1e-12)


def test_generated_c_of_the_split_step_is_bit_identical_to_the_python_step():
    """The exported plant step at sigma0 = 1e7 (split, 2 sub-steps) compiled through the cache:
    3000 steps of u = 4 sin(2 pi t) chained, every state equal to the last bit."""
    from pneucas.codegen import CompilerUnavailable
    from pneucas.codegen.csource import casadi_sources
    from pneucas.codegen.functions import plant_export
    from pneucas.codegen.toolchain import SHARED_FLAGS, shared_library

    p = SMALL.replace(sigma0=1e7)
    export = plant_export(p)
    assert (export.info["scheme"], export.info["substeps"]) == ("split", 2)
    f = export.entries["step"].function
    try:
        lib = shared_library(casadi_sources([f], "stiff_step")[0], "stiff_step", SHARED_FLAGS)
    except CompilerUnavailable:
        pytest.skip("no C compiler")
    c = ca.external(f.name(), str(lib))
    x = p.initial_state()
    for k in range(3000):
        u = 4 * math.sin(2 * math.pi * k * DT)
        nxt = np.asarray(f(x, u)).ravel()
        assert np.array_equal(nxt, np.asarray(c(x, u)).ravel()), k
        x = nxt
    assert np.isfinite(x).all()
