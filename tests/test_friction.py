"""Friction library against closed forms and hand computations (thesis ch. 3, (4.7), (6.7)-(6.8))."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pneucas import friction as fr

# canonical LuGre values (Table 6.2 / SPEC §1)
SIGMA0, SIGMA1, SIGMA2 = 4500.0, 93.13, 89.86
V_S, F_S, F_C = 0.02, 38.5, 32.9
VELOCITIES = [-0.5, -0.03, -0.02, -1e-3, 1e-4, 0.01, 0.02, 0.1, 1.0]


@pytest.fixture(params=["float", "SX", "MX"])
def ev(request):
    """Evaluate ``f(*args)`` with floats, or through a CasADi SX / MX Function of all args."""

    def evaluate(f, *args):
        if request.param == "float":
            return float(f(*args))
        sym = getattr(ca, request.param)
        xs = [sym.sym(f"a{i}") for i in range(len(args))]
        return float(ca.Function("f", xs, [f(*xs)])(*args))

    return evaluate


def g_hand(v):
    return (F_C + (F_S - F_C) * math.exp(-((v / V_S) ** 2))) / SIGMA0


# --------------------------------------------------------------------------- LuGre
@pytest.mark.parametrize("v", VELOCITIES)
def test_lugre_steady_state_force(ev, v):
    z_ss = g_hand(v) * math.copysign(1.0, v)
    assert ev(fr.lugre_g, v, F_C, F_S, V_S, SIGMA0) == pytest.approx(g_hand(v), rel=1e-14)
    zdot = ev(lambda v_, z_: fr.lugre_zdot(v_, z_, fr.lugre_g(v_, F_C, F_S, V_S, SIGMA0)), v, z_ss)
    assert zdot == pytest.approx(0.0, abs=1e-15)
    force = ev(lambda v_, z_, zd_: fr.lugre_force(v_, z_, zd_, SIGMA0, SIGMA1, SIGMA2), v, z_ss, zdot)
    expected = (F_C + (F_S - F_C) * math.exp(-((v / V_S) ** 2))) * math.copysign(1.0, v) + SIGMA2 * v
    assert force == pytest.approx(expected, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("v", [-0.05, 0.002, 0.03])
def test_lugre_bristle_converges_to_steady_state(v):
    g = g_hand(v)
    vs, zs = ca.SX.sym("v"), ca.SX.sym("z")
    zdot = ca.Function("zdot", [vs, zs], [fr.lugre_zdot(vs, zs, fr.lugre_g(vs, F_C, F_S, V_S, SIGMA0))])
    tau = g / abs(v)  # time constant of z' = v - |v| z / g at constant v
    t = np.linspace(0.0, 12 * tau, 50)
    sol = solve_ivp(lambda _t, z: [float(zdot(v, z[0]))], (0.0, t[-1]), [0.0], t_eval=t,
                    method="DOP853", rtol=1e-11, atol=1e-16)
    z_ss = g * math.copysign(1.0, v)
    np.testing.assert_allclose(sol.y[0], z_ss * (1.0 - np.exp(-t / tau)), rtol=1e-8, atol=1e-14)
    assert sol.y[0, -1] == pytest.approx(z_ss, rel=1e-5)


# --------------------------------------------------------------------------- Dahl
def test_dahl_constant_velocity_matches_closed_form():
    sigma, v = SIGMA0, 0.01
    Fs, vs = ca.SX.sym("F"), ca.SX.sym("v")
    rate = ca.Function("rate", [vs, Fs], [fr.dahl_rate(vs, Fs, sigma, F_C)])
    t = np.linspace(0.0, 5.0, 101)  # x = v t up to 0.05 m, ~7 lengths F_C/sigma
    sol = solve_ivp(lambda _t, F: [float(rate(v, F[0]))], (0.0, t[-1]), [0.0], t_eval=t,
                    method="DOP853", rtol=1e-11, atol=1e-12)
    x = v * t
    np.testing.assert_allclose(sol.y[0], F_C * (1.0 - np.exp(-sigma * x / F_C)), rtol=1e-8, atol=1e-9)
    assert sol.y[0, -1] == pytest.approx(F_C, rel=1e-2)


def test_dahl_rate_hand_values(ev):
    # sigma (1 - F/F_C sign v) v: 100 (1 - 0.5) 0.2 = 10;  100 (1 + 0.5) (-0.2) = -30
    assert ev(fr.dahl_rate, 0.2, 0.5, 100.0, 1.0) == pytest.approx(10.0, rel=1e-15)
    assert ev(fr.dahl_rate, -0.2, 0.5, 100.0, 1.0) == pytest.approx(-30.0, rel=1e-15)
    assert ev(fr.dahl_rate, 0.2, 1.0, 100.0, 1.0) == 0.0  # F = F_C is a fixed point for v > 0


# --------------------------------------------------------------------------- Karnopp
KARNOPP = dict(F_C=1.0, F_S=1.5, v_star=1e-3)


@pytest.mark.parametrize(
    "v_r, F_a, expected",
    [
        (0.0, 0.7, 0.7),  # stick: F_f = F_a
        (5e-4, -1.2, -1.2),
        (-1e-3, 1.5, 1.5),  # |F_a| = F_S, |v| = v*: still stick
        (0.0, 2.0, 1.5),  # breakaway: F_S sign(F_a)
        (-9e-4, -7.0, -1.5),
        (0.01, 7.0, 1.0),  # slip: F_C sign(v_r), whatever F_a
        (-0.01, 0.3, -1.0),
        (2e-3, -0.3, 1.0),
    ],
)
def test_karnopp_branches(ev, v_r, F_a, expected):
    f = lambda v, a: fr.karnopp(v, a, KARNOPP["F_C"], KARNOPP["F_S"], KARNOPP["v_star"])  # noqa: E731
    assert ev(f, v_r, F_a) == pytest.approx(expected, rel=1e-15)


# --------------------------------------------------------------------------- static maps
BELT = dict(F_N=10.0, mu_C=0.2, b=0.1, mu_stribeck=0.2)


@pytest.mark.parametrize(
    "v_r, expected",
    [
        (0.1, 10 * (0.2 + 0.01) - 10 * 0.02 / 1.02),  # 2.1 - 0.196078... = 1.903921568627451
        (1.0, 3.0 - 2.0 / 1.2),  # = 4/3
        (-0.1, -1.903921568627451),
        (-1.0, -4.0 / 3.0),
        (0.0, 0.0),
    ],
)
def test_stribeck_map_belt_values(ev, v_r, expected):
    f = lambda v: fr.stribeck_map(v, **BELT)  # noqa: E731
    assert ev(f, v_r) == pytest.approx(expected, rel=1e-14, abs=1e-15)


def test_coulomb_viscous_classical_values(ev):
    assert ev(fr.coulomb, 0.3, 2.0) == 2.0
    assert ev(fr.coulomb, -1e-9, 2.0) == -2.0
    assert ev(fr.coulomb, 0.0, 2.0) == 0.0  # sign(0) = 0 of (4.8)
    assert ev(fr.viscous, -0.5, 3.0) == pytest.approx(-1.5, rel=1e-15)
    assert ev(fr.classical, 0.5, 2.0, 3.0) == pytest.approx(3.5, rel=1e-15)
    assert ev(fr.classical, -0.5, 2.0, 3.0) == pytest.approx(-3.5, rel=1e-15)
    assert ev(fr.stribeck_term, 1.0, 10.0, 0.2) == pytest.approx(2.0 / 1.2, rel=1e-15)


ODD_MAPS = {
    "coulomb": lambda v: fr.coulomb(v, F_C),
    "viscous": lambda v: fr.viscous(v, SIGMA2),
    "classical": lambda v: fr.classical(v, F_C, SIGMA2),
    "stribeck_term": lambda v: fr.stribeck_term(v, 10.0, 0.2),
    "stribeck_map": lambda v: fr.stribeck_map(v, **BELT),
    "lugre_steady": lambda v: fr.lugre_force(
        v, fr.lugre_g(v, F_C, F_S, V_S, SIGMA0) * ca.sign(v), 0.0, SIGMA0, SIGMA1, SIGMA2),
    "karnopp_slip": lambda v: fr.karnopp(v, 0.0, F_C, F_S, 1e-3),
}


@pytest.mark.parametrize("name", ODD_MAPS)
@pytest.mark.parametrize("v", [1e-4, 0.02, 0.3, 2.0])
def test_velocity_maps_are_odd(ev, name, v):
    f = ODD_MAPS[name]
    assert ev(f, -v) == pytest.approx(-ev(f, v), rel=1e-15, abs=1e-300)


@pytest.mark.parametrize("v", [1e-4, 0.02, 0.3])
def test_two_argument_laws_are_odd(ev, v):
    kar = lambda v_, a: fr.karnopp(v_, a, F_C, F_S, 1e-3)  # noqa: E731
    for a in (0.5 * F_S, 2.0 * F_S):
        assert ev(kar, -v, -a) == pytest.approx(-ev(kar, v, a), rel=1e-15)
    dahl = lambda v_, F: fr.dahl_rate(v_, F, SIGMA0, F_C)  # noqa: E731
    assert ev(dahl, -v, -3.0) == pytest.approx(-ev(dahl, v, 3.0), rel=1e-15)
    zd = lambda v_, z: fr.lugre_zdot(v_, z, fr.lugre_g(v_, F_C, F_S, V_S, SIGMA0))  # noqa: E731
    assert ev(zd, -v, -1e-3) == pytest.approx(-ev(zd, v, 1e-3), rel=1e-14)
    sm = lambda v_: fr.smooth_abs(v_, 1e4)  # noqa: E731
    assert ev(sm, -v) == pytest.approx(ev(sm, v), rel=1e-15)  # smooth |v| is even


# --------------------------------------------------------------------------- smoothed |v|
@pytest.mark.parametrize("v", [-0.3, -1e-3, 1e-3, 0.05])
def test_smooth_abs_tends_to_abs(ev, v):
    errors = [abs(ev(fr.smooth_abs, v, k) - abs(v)) for k in (1e2, 1e4, 1e6, 1e8)]
    assert all(e2 < e1 for e1, e2 in zip(errors, errors[1:]))
    # 0 <= |v| - sm(v) = (2/pi)|v| arctan(1/(k|v|)) <= 2/(pi k)
    assert errors[-1] <= 2.0 / (math.pi * 1e8) * (1 + 1e-12)
    assert ev(fr.smooth_abs, v, 1e8) == pytest.approx(abs(v), rel=1e-5)


def test_smooth_abs_rate_is_its_time_derivative(ev):
    k_sm, h = 1e4, 1e-6
    path = lambda t: 0.05 * math.sin(3.0 * t)  # noqa: E731  v(t), crosses zero at t = 0
    path_dot = lambda t: 0.15 * math.cos(3.0 * t)  # noqa: E731
    for t in (0.0, 1e-4, 0.2, 1.0, 2.5):
        fd = (ev(fr.smooth_abs, path(t + h), k_sm) - ev(fr.smooth_abs, path(t - h), k_sm)) / (2 * h)
        rate = ev(fr.smooth_abs_rate, path(t), path_dot(t), k_sm)
        assert rate == pytest.approx(fd, rel=1e-5, abs=1e-9)
