"""The control laws of chapter 5 against independent NumPy evaluations of their documented formulas.

Every law is evaluated through :attr:`pneucas.closedloop.ClosedLoop.law` (the compiled controller
of the closed loop: law, ``b`` resolution, valve command, internal-state rates) at random
states, references and gains, and compared with a plain-NumPy transcription of the equations
stated in the module docstrings (thesis (5.28)-(5.39), (5.46)-(5.54), (5.65)-(5.80),
(5.106)-(5.134), (6.7)-(6.8), and the design model (5.14), (5.17), (5.3)).  The NumPy side is
written from those equations, not from the CasADi code: the nozzle flux is the SPEC §1 formula,
``b`` is resolved by ``sign(A_v) = sign(N)``, and ``u = A_v/(w k_v)`` (5.11).

Two piston areas (SPEC §6): the transcription writes the load pressure as the force over the
rod-side area, ``P_L = (A1 P1 - A2 P2 - P_atm (A1 - A2))/A2``, and the design model as
``P_L' = (A1 P1' - A2 P2')/A2`` evaluated term by term, ``p = -r v_p (A1^2 P1/V1 + A2^2 P2/V2)/A2``
and ``b = r R T (A1 psi_1/V1 + A2 psi_2/V2)/A2``: not the ``kappa``/``lam`` form of
:mod:`pneucas.controllers.base`.  Each law test runs for the canonical (symmetric) model and
for :data:`P_ROD`, a single-rod cylinder.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from pneucas import friction as fr
from pneucas.closedloop import build_closed_loop
from pneucas.controllers import Measurement, design, valve_command
from pneucas.controllers.base import pneumatic_terms, residual_deadband
from pneucas.controllers.friction_comp import model_friction
from pneucas.gains import OPTIONS
from pneucas.params import Params, symbolic

P = Params.canonical()
# the controller's nominal model; u_max raised so that the comparison of u is not hidden by the
# +-5 V limit (the limit is checked separately with the canonical u_max)
P_WIDE = P.replace(u_max=1e9)
# a single-rod cylinder (25 mm bore, 10 mm rod) as the controller's model, same u_max
P_ROD = P_WIDE.replace(A1=4.909e-4, A2=4.123e-4)
MODELS = {"symmetric": P_WIDE, "single-rod": P_ROD}

# -- independent NumPy transcription of the design model ----------------------------------------


def psi(Pu, Pd, p=P):
    """Normalized nozzle flux of SPEC §1 (standard isentropic nozzle), kg/(m^2 s)."""
    r, R, T, C_d = p.r, p.R, p.T, p.C_d
    if Pd > Pu:
        return -psi(Pd, Pu, p)
    ratio = Pd / Pu
    P_cr = (2 / (r + 1)) ** (r / (r - 1))
    if ratio <= P_cr:
        return C_d * Pu / math.sqrt(T) * math.sqrt(r / R * (2 / (r + 1)) ** ((r + 1) / (r - 1)))
    return C_d * Pu / math.sqrt(T) * math.sqrt(2 * r / (R * (r - 1)) * (ratio ** (2 / r) - ratio ** ((r + 1) / r)))


def psi_floor(p):
    """1 % of the choked flux from P_s (base.py: keeps b > 0 for pressure estimates off range)."""
    return 0.01 * p.C_d * p.P_s / math.sqrt(p.T) * math.sqrt(p.r / p.R * (2 / (p.r + 1)) ** ((p.r + 1) / (p.r - 1)))


def volumes(x_p, p):
    return p.V01 + p.A1 * (p.L / 2 + x_p), p.V02 + p.A2 * (p.L / 2 - x_p)


def load_pressure(P1, P2, p):
    """Piston force over the rod-side area (SPEC §6), Pa."""
    return (p.A1 * P1 - p.A2 * P2 - p.P_atm * (p.A1 - p.A2)) / p.A2


def p_term(x_p, v_p, P1, P2, p):
    """(5.14) with the second denominator V2, two areas: the v_p terms of (A1 P1' - A2 P2')/A2."""
    V1, V2 = volumes(x_p, p)
    return -p.r * v_p * (p.A1**2 * P1 / V1 + p.A2**2 * P2 / V2) / p.A2


def b_branches(x_p, P1, P2, p):
    """(5.17) with the switching rule (5.3): ``b+`` for A_v >= 0 (charge 1, exhaust 2), ``b-`` else."""
    V1, V2 = volumes(x_p, p)
    f = psi_floor(p)
    rRT = p.r * p.R * p.T
    b_plus = rRT * (p.A1 * max(psi(p.P_s, P1, p), f) / V1 + p.A2 * max(psi(P2, p.P_atm, p), f) / V2) / p.A2
    b_minus = rRT * (p.A1 * max(psi(P1, p.P_atm, p), f) / V1 + p.A2 * max(psi(p.P_s, P2, p), f) / V2) / p.A2
    return b_plus, b_minus


def command(N, x_p, P1, P2, p, deadband_inverse=False, width=0.0):
    """``u`` realizing ``b A_v = N``: ``A_v = N/b`` with ``b`` of sign(A_v) = sign(N), (5.11), limit;
    the deadband inverse adds ``u_db sign(u)``, or ``u_db u/sqrt(u^2 + width^2)`` when smoothed."""
    b_plus, b_minus = b_branches(x_p, P1, P2, p)
    A_v = N / (b_plus if N >= 0 else b_minus)
    u = A_v / (p.w * p.k_v)
    if deadband_inverse:
        u += (np.sign(u) if width == 0 else u / math.hypot(u, width)) * p.u_db
    return float(np.clip(u, -p.u_max, p.u_max)), A_v


# -- independent friction estimates --------------------------------------------------------------


def g_lugre(v, p):
    return (p.F_C + (p.F_S - p.F_C) * math.exp(-((v / p.v_s) ** 2))) / p.sigma0


def g_lugre_dv(v, p):
    return (p.F_S - p.F_C) * math.exp(-((v / p.v_s) ** 2)) * (-2 * v / p.v_s**2) / p.sigma0


def model_ff(v, z, a, p, k_sm):
    """Smoothed LuGre feed-forward (§6.2): ``(F_hat, F_hat', z_hat')`` with sm of (6.7), sm' of (6.8)."""
    sm = 2 / math.pi * v * math.atan(k_sm * v)  # (6.7)
    sm_dot = (2 / math.pi * math.atan(k_sm * v) + 2 / math.pi * k_sm * v / (1 + (k_sm * v) ** 2)) * a  # (6.8)
    g = g_lugre(v, p)
    g_dot = g_lugre_dv(v, p) * a
    zdot = v - sm * z / g
    zddot = a - (sm_dot * z + sm * zdot) / g + sm * z * g_dot / g**2
    F = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v
    F_dot = p.sigma0 * zdot + p.sigma1 * zddot + p.sigma2 * a
    return F, F_dot, zdot


# -- independent laws (equations of the module docstrings) ---------------------------------------


def smc_N(m, g, p, F, F_rate):
    x_p, v, a_p, P1, P2, xd, xd1, xd2, xd3 = m
    e = x_p - xd
    a_hat = (load_pressure(P1, P2, p) * p.A2 - F) / p.M  # (5.29)
    s = (a_hat - xd2) + 2 * g["lam"] * (v - xd1) + g["lam"] ** 2 * e  # (5.28)
    eq = p.M / p.A2 * (xd3 - 2 * g["lam"] * (a_hat - xd2) - g["lam"] ** 2 * (v - xd1)) - p_term(x_p, v, P1, P2, p) \
        + F_rate(a_hat) / p.A2  # (5.32) with x_d'''
    return eq - g["eta"] * min(max(s / g["phi"], -1.0), 1.0)  # (5.39)


def cascade_N(m, g, p, F, F_rate):
    x_p, v, a_p, P1, P2, xd, xd1, xd2, xd3 = m
    e, ed, edd = x_p - xd, v - xd1, a_p - xd2
    s = ed + g["lam"] * e  # (5.49)
    sd = edd + g["lam"] * ed
    F_d = p.M * (xd2 - g["lam"] * ed) - g["K_D"] * s + F  # (5.48), x_r'' = x_d'' - lam e'
    P_tilde = load_pressure(P1, P2, p) - F_d / p.A2  # (5.46)-(5.47)
    P_d_dot = (p.M * (xd3 - g["lam"] * edd) - g["K_D"] * sd + F_rate(a_p)) / p.A2
    return P_d_dot - p.A2 * s - p_term(x_p, v, P1, P2, p) - g["k_p"] * P_tilde  # (5.54)


def backstepping_N(m, g, p, F, F_rate):
    x_p, v, a_p, P1, P2, xd, xd1, xd2, xd3 = m
    k1, k2, k3 = g["k1"], g["k2"], g["k3"]
    e1, e1d, e1dd = x_p - xd, v - xd1, a_p - xd2
    e2 = v - (xd1 - k1 * e1)  # (5.68)-(5.69)
    e2d = e1dd + k1 * e1d
    alpha2 = (F + p.M * (xd2 - k2 * e2 - k1 * e1d - e1)) / p.A2  # (5.74)
    e3 = load_pressure(P1, P2, p) - alpha2  # (5.75)
    alpha2d = (F_rate(a_p) + p.M * (xd3 - k2 * e2d - k1 * e1dd - e1d)) / p.A2
    return -k3 * e3 - p_term(x_p, v, P1, P2, p) - p.A2 / p.M * e2 + alpha2d  # (5.80)


def dabsmc_N(m, xi, g, p, adaptive, acceleration, variant, fhat_dot="exact", v_smooth=0.0):
    """(5.131)-(5.134): ``(N, xi_dot)``; derived law or the printed (5.131), adaptive laws per variant;
    ``fhat_dot="exact"`` adds ``F_hat'/A`` (chain rule by hand, ``|v|' = sign(v) a``);
    ``v_smooth > 0`` replaces ``|v|`` by ``sqrt(v^2 + v_smooth^2)``."""
    x_p, v, a_p, P1, P2, xd, xd1, xd2, xd3 = m
    k1, k2, k3, G1, G2, G3, eta = (g[n] for n in ("k1", "k2", "k3", "Gamma1", "Gamma2", "Gamma3", "eta"))
    e1, e1d = x_p - xd, v - xd1
    e2 = v - xd1 + k1 * e1
    rates = []
    if adaptive:
        z0, z1, s0, s1, s12 = xi
        w = soft_abs(v, v_smooth)[0] / g_lugre(v, p)
        F = s0 * z0 - s1 * w * z1 + s12 * v  # (5.97)
        sgn = 1.0 if variant == "derived" else -1.0  # printed (5.132): opposite signs
        rates = [v - e2 / p.M - w * z0,  # (5.107)
                 v + e2 / p.M * w - w * z1,  # (5.108)
                 -sgn * e2 * z0 / (g["gamma0"] * p.M),  # (5.109)
                 sgn * e2 * w * z1 / (g["gamma1"] * p.M),  # (5.110)
                 -sgn * e2 * v / (g["gamma12"] * p.M)]  # (5.111)
    else:
        F = 0.0
    P_L = load_pressure(P1, P2, p)
    e3 = P_L - (p.M * (xd2 - e1 - k1 * e1d - k2 * e2) + F) / p.A2  # (5.106), (5.113)
    s = G1 * e1 + G2 * e2 + e3  # (5.118)
    lead = G2 + p.M / p.A2 * (k1 + k2)
    a = (P_L * p.A2 - F) / p.M + G3 / lead * s if acceleration == "observer" else a_p  # (5.134)
    ph = p_term(x_p, v, P1, P2, p)
    if variant == "derived":  # s' = -k3 s - eta sign(s) with s' of (5.119)-(5.120)
        N = (-k3 * s - eta * np.sign(s) - ph - G1 * e1d - G2 * (a - xd2 + k1 * e1d)
             + p.M / p.A2 * (xd3 - e1d - k1 * (a - xd2) - k2 * (a - xd2 + k1 * e1d)))
    else:  # (5.131) as printed
        N = (p.M / p.A2 * (xd2 + k1 * xd1 - e1d) - lead * a - G1 * e1d - (G2 - k2) * (k1 * e1d - xd2)
             - k3 * s - eta * np.sign(s) - ph)
    if adaptive and fhat_dot == "exact":
        N += fhat_rate(v, a, xi, rates, p, v_smooth) / p.A2  # e3' of (5.115) keeps -F_hat'/A2
    return N, rates


def soft_abs(v, width):
    """``(|v|, d|v|/dv)``, or with ``width > 0`` those of ``sqrt(v^2 + width^2)``."""
    if width == 0:
        return abs(v), np.sign(v)
    r = np.sqrt(v**2 + width**2)
    return r, v / r


def fhat_rate(v, a, xi, rates, p, v_smooth=0.0):
    """``d/dt (s0 z0 - s1 |v|/g z1 + s12 v)`` by the product and quotient rules, ``v' = a``."""
    z0, z1, s0, s1, s12 = xi
    z0d, z1d, s0d, s1d, s12d = rates
    g = g_lugre(v, p)
    g_v = g_lugre_dv(v, p)
    av, av_v = soft_abs(v, v_smooth)
    w = av / g
    w_d = (av_v * a * g - av * g_v * a) / g**2
    return s0d * z0 + s0 * z0d - s1d * w * z1 - s1 * w_d * z1 - s1 * w * z1d + s12d * v + s12 * a


# -- random samples ------------------------------------------------------------------------------

RNG_SEED = 20240611


def random_measurement(rng):
    """A state near a tracking situation (so that u is mostly inside +-5 V for moderate gains)."""
    xd = rng.uniform(-0.15, 0.15)
    return np.array([
        xd + rng.uniform(-3e-3, 3e-3),  # x_p
        rng.uniform(-0.12, 0.12),  # v_p
        rng.uniform(-3.0, 3.0),  # a_p
        rng.uniform(2.0e5, 4.5e5),  # P1
        rng.uniform(1.5e5, 4.0e5),  # P2
        xd, rng.uniform(-0.1, 0.1), rng.uniform(-0.5, 0.5), rng.uniform(-2.0, 2.0),  # x_d .. x_d'''
    ])


GAIN_RANGES = {
    "smc": {"lam": (20, 200), "eta": (0, 5e7), "phi": (5, 300)},
    "cascade": {"k_p": (10, 300), "K_D": (0, 200), "lam": (5, 100)},
    "backstepping": {"k1": (5, 150), "k2": (5, 150), "k3": (20, 500)},
    "dabsmc": {"k1": (5, 150), "k2": (5, 150), "k3": (20, 500), "Gamma1": (0, 3e5), "Gamma2": (0, 5e4),
               "Gamma3": (0, 200), "eta": (0, 5e5), "gamma0": (1e-8, 1e-1), "gamma1": (1e-6, 1e-1),
               "gamma12": (1e-6, 1e-1)},
}


def random_gains(rng, controller):
    return {n: rng.uniform(lo, hi) for n, (lo, hi) in GAIN_RANGES[controller].items()}


def random_xi(rng, p):
    g_max = p.F_S / p.sigma0
    return np.array([rng.uniform(-g_max, g_max), rng.uniform(-g_max, g_max), rng.uniform(0.5, 1.5) * p.sigma0,
                     rng.uniform(0.5, 1.5) * p.sigma1, rng.uniform(0.5, 1.5) * (p.sigma1 + p.sigma2)])


def law_of(controller, compensation, options):
    """The compiled controller of the closed loop: ``(xi, m, g, p_ctrl) -> (u, xi_dot)``."""
    full = {k: v[0] for k, v in OPTIONS.items() if controller in v[2]} | options  # as a Gains set has
    return build_closed_loop(controller, "ramp", "lugre", compensation, "none", full).law


def evaluate(law, xi, m, gains, controller, p):
    g = np.array([gains[n] for n in design(controller).gains])
    u, xi_dot = law(xi, m, g, p.vector())
    return float(u), np.asarray(xi_dot).ravel()


# -- SMC, cascade, backstepping ------------------------------------------------------------------

CLASSIC = {"smc": smc_N, "cascade": cascade_N, "backstepping": backstepping_N}


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("compensation", ["none", "model"])
@pytest.mark.parametrize("controller", ["smc", "cascade", "backstepping"])
def test_classic_law_matches_independent_formula(controller, compensation, model):
    pc = MODELS[model]
    rng = np.random.default_rng(RNG_SEED)
    k_sm = 10000.0
    law = law_of(controller, compensation, {"deadband_inverse": False, "k_sm": k_sm})
    for _ in range(12):
        m = random_measurement(rng)
        gains = random_gains(rng, controller)
        if compensation == "model":
            z = rng.uniform(-1, 1) * P.F_S / P.sigma0
            xi = np.array([z])
            F, _, zdot = model_ff(m[1], z, 0.0, P, k_sm)
            F_rate = lambda a: model_ff(m[1], z, a, P, k_sm)[1]  # noqa: E731
            xi_dot_ref = np.array([zdot])
        else:
            xi, F, F_rate, xi_dot_ref = np.zeros(0), 0.0, (lambda a: 0.0), np.zeros(0)
        N = CLASSIC[controller](m, gains, pc, F, F_rate)
        u_ref, _ = command(N, m[0], m[3], m[4], pc)
        u, xi_dot = evaluate(law, xi, m, gains, controller, pc)
        assert u == pytest.approx(u_ref, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(xi_dot, xi_dot_ref, rtol=1e-12, atol=1e-15)


# -- DAB-SMC -------------------------------------------------------------------------------------


@pytest.mark.parametrize("v_smooth", [0.0, 0.05])
@pytest.mark.parametrize("fhat_dot", ["exact", "neglected"])
@pytest.mark.parametrize("acceleration", ["measured", "observer"])
@pytest.mark.parametrize("variant", ["derived", "printed"])
@pytest.mark.parametrize("compensation", ["none", "adaptive"])
@pytest.mark.parametrize("model", MODELS)
def test_dabsmc_law_matches_independent_formula(model, compensation, variant, acceleration, fhat_dot, v_smooth):
    """``v_smooth`` 0.05 m/s: comparable to the sampled |v_p| <= 0.12 m/s, so a smoothing the law
    ignored, or one that entered F_hat but not F_hat', would fail the 1e-9 comparison."""
    rng = np.random.default_rng(RNG_SEED + 1)
    law = law_of("dabsmc", compensation, {"acceleration": acceleration, "variant": variant, "fhat_dot": fhat_dot,
                                          "v_smooth": v_smooth})
    adaptive = compensation == "adaptive"
    for _ in range(12):
        m = random_measurement(rng)
        gains = random_gains(rng, "dabsmc")
        xi = random_xi(rng, P) if adaptive else np.zeros(0)
        pc = MODELS[model]
        N, rates = dabsmc_N(m, xi, gains, pc, adaptive, acceleration, variant, fhat_dot, v_smooth)
        u_ref, _ = command(N, m[0], m[3], m[4], pc)
        u, xi_dot = evaluate(law, xi, m, gains, "dabsmc", pc)
        assert u == pytest.approx(u_ref, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(xi_dot, rates, rtol=1e-10, atol=1e-15)


def test_dabsmc_variants_differ_and_stage1_has_no_adaptive_state():
    """The printed (5.131) is a different law (sign of G2 - k2, x_d'' for x_d'''); and without
    adaptive compensation the law keeps no internal state."""
    rng = np.random.default_rng(RNG_SEED + 2)
    m, gains = random_measurement(rng), random_gains(rng, "dabsmc")
    u = {v: evaluate(law_of("dabsmc", "none", {"variant": v}), np.zeros(0), m, gains, "dabsmc", P_WIDE)[0]
         for v in ("derived", "printed")}
    assert abs(u["derived"] - u["printed"]) > 1e-3
    assert design("dabsmc").states("none") == ()


def test_law_uses_the_controller_parameters():
    """A controller with a different nominal mass and area gives the law of those values."""
    rng = np.random.default_rng(RNG_SEED + 3)
    pc = P_WIDE.replace(M=2.4, A=9.0e-4)
    law = law_of("backstepping", "none", {})
    m, gains = random_measurement(rng), random_gains(rng, "backstepping")
    u_ref, _ = command(backstepping_N(m, gains, pc, 0.0, lambda a: 0.0), m[0], m[3], m[4], pc)
    assert evaluate(law, np.zeros(0), m, gains, "backstepping", pc)[0] == pytest.approx(u_ref, rel=1e-9)


# -- b resolution and the valve command ----------------------------------------------------------


@pytest.fixture(scope="module")
def command_function():
    """``(N, x_p, P1, P2, p_ctrl) -> (b+, b-, A_v, u, u with deadband inverse)`` through base.py."""
    pc, pc_ns = symbolic("c")
    N, x_p, P1, P2 = (ca.SX.sym(n) for n in ("N", "x_p", "P1", "P2"))
    meas = Measurement(x_p, 0.0, 0.0, P1, P2, (0.0, 0.0, 0.0, 0.0))
    _, b_plus, b_minus = pneumatic_terms(meas, pc_ns)
    u, A_v = valve_command(N, meas, pc_ns)
    u_inv, _ = valve_command(N, meas, pc_ns, deadband_inverse=True)
    return ca.Function("cmd", [N, x_p, P1, P2, pc], [b_plus, b_minus, A_v, u, u_inv])


@pytest.mark.parametrize("width", [0.05, 0.2])
def test_smoothed_deadband_inverse_is_continuous_and_leaves_a_narrower_deadband(width):
    """``deadband_width``: ``u + u_db u/sqrt(u^2 + w^2)``, 0 at ``u = 0`` and continuous there (no
    jump of ``2 u_db``); the command leaves the valve's deadband once ``|u| > r`` with ``r`` the
    root of ``r + u_db r/sqrt(r^2 + w^2) = u_db`` (found here by bisection; ``residual_deadband``
    by Brent's method), narrower than ``u_db``."""
    pc, pc_ns = symbolic("c")
    N = ca.SX.sym("N")
    meas = Measurement(0.0, 0.0, 0.0, 3e5, 3e5, (0.0, 0.0, 0.0, 0.0))
    f = ca.Function("cmd", [N, pc], [valve_command(N, meas, pc_ns, deadband_inverse=True, width=width)[0],
                                     valve_command(N, meas, pc_ns)[0]])
    b_plus, _ = b_branches(0.0, 3e5, 3e5, P)
    for n in (-3e8, -1e6, -1.0, 0.0, 1.0, 1e6, 3e8):
        expected = command(n, 0.0, 3e5, 3e5, P, True, width)[0]
        assert float(f(n, P.vector())[0]) == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert float(f(0.0, P.vector())[0]) == 0.0
    lo, hi = 0.0, P.u_db  # the residual deadband half-width r in the raw command u
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if mid + P.u_db * mid / math.hypot(mid, width) < P.u_db else (lo, mid)
    r = (lo + hi) / 2
    assert 0 < r < P.u_db and residual_deadband(P.u_db, width) == pytest.approx(r, rel=1e-12)
    n_at = r * P.w * P.k_v * b_plus  # the demand whose raw command is u = r
    assert float(f(n_at, P.vector())[0]) == pytest.approx(P.u_db, rel=1e-9)
    assert float(f(n_at, P.vector())[1]) == pytest.approx(r, rel=1e-9)


def test_b_positive_and_sign_of_area_follows_demand(command_function):
    rng = np.random.default_rng(RNG_SEED + 4)
    n = 400
    P1 = rng.uniform(P.P_atm * 1.0001, P.P_s * 0.9999, n)
    P2 = rng.uniform(P.P_atm * 1.0001, P.P_s * 0.9999, n)
    x_p = rng.uniform(-0.24, 0.24, n)
    N = rng.choice([-1, 1], n) * 10 ** rng.uniform(2, 9, n)
    out = [np.asarray(o).ravel() for o in command_function.map(n)(N, x_p, P1, P2, P.vector())]
    b_plus, b_minus, A_v, u, u_inv = out
    assert (b_plus > 0).all() and (b_minus > 0).all()
    assert (np.sign(A_v) == np.sign(N)).all()
    for k in range(0, n, 7):  # both branches equal the independent (5.17), (5.3)
        bp, bm = b_branches(x_p[k], P1[k], P2[k], P)
        assert b_plus[k] == pytest.approx(bp, rel=1e-12) and b_minus[k] == pytest.approx(bm, rel=1e-12)
        assert A_v[k] == pytest.approx(N[k] / (bp if N[k] >= 0 else bm), rel=1e-12)
    raw = A_v / (P.w * P.k_v)  # (5.11)
    np.testing.assert_allclose(u, np.clip(raw, -P.u_max, P.u_max), rtol=1e-12)
    np.testing.assert_allclose(u_inv, np.clip(raw + np.sign(raw) * P.u_db, -P.u_max, P.u_max), rtol=1e-12)
    assert (np.abs(u) < P.u_max).any() and (np.abs(u) == P.u_max).any()  # both regimes sampled


def test_command_limit_and_deadband_inverse_at_zero(command_function):
    b_plus, b_minus, A_v, u, u_inv = (float(o) for o in command_function(0.0, 0.0, 3e5, 3e5, P.vector()))
    assert A_v == 0.0 and u == 0.0 and u_inv == 0.0  # sign(0) = 0: no kick at zero demand
    *_, u, u_inv = (float(o) for o in command_function(1e12, 0.0, 3e5, 3e5, P.vector()))
    assert u == P.u_max and u_inv == P.u_max
    *_, u, u_inv = (float(o) for o in command_function(-1e12, 0.0, 3e5, 3e5, P.vector()))
    assert u == -P.u_max and u_inv == -P.u_max


@pytest.mark.parametrize("width", [0.0, 0.2])
def test_closed_loop_law_applies_deadband_inverse_and_limit(width):
    """Through ClosedLoop.law with the canonical +-5 V: the inverse adds sign(u) u_db (or its
    smoothed form, option ``deadband_width``), then the limit."""
    rng = np.random.default_rng(RNG_SEED + 5)
    law = law_of("backstepping", "none", {"deadband_inverse": True, "deadband_width": width})
    clipped = inside = 0
    for _ in range(30):
        m, gains = random_measurement(rng), random_gains(rng, "backstepping")
        N = backstepping_N(m, gains, P, 0.0, lambda a: 0.0)
        u_ref, _ = command(N, m[0], m[3], m[4], P, deadband_inverse=True, width=width)
        u = evaluate(law, np.zeros(0), m, gains, "backstepping", P)[0]
        assert u == pytest.approx(u_ref, rel=1e-9)
        clipped += abs(u) == P.u_max
        inside += abs(u) < P.u_max
    assert clipped and inside


# -- the model-based friction feed-forward (§6.2) ------------------------------------------------


def _ff_functions(k_sm):
    pc, pc_ns = symbolic("c")
    v, z, a = ca.SX.sym("v"), ca.SX.sym("z"), ca.SX.sym("a")
    est = model_friction(v, z, pc_ns, k_sm)
    return ca.Function("ff", [v, z, a, pc], [est.F_hat, est.rate(a), est.state_rates["z_hat"]])


def test_model_feedforward_rate_matches_6_8():
    """F_hat' (CasADi chain rule) equals the derivative written with (6.7)-(6.8) by hand."""
    rng = np.random.default_rng(RNG_SEED + 6)
    f = _ff_functions(10000.0)
    for _ in range(50):
        v = rng.choice([1, -1]) * 10 ** rng.uniform(-6, -0.5)
        z, a = rng.uniform(-1, 1) * P.F_S / P.sigma0, rng.uniform(-5, 5)
        F, F_dot, zdot = (float(o) for o in f(v, z, a, P.vector()))
        F_ref, F_dot_ref, zdot_ref = model_ff(v, z, a, P, 10000.0)
        assert F == pytest.approx(F_ref, rel=1e-12, abs=1e-9)
        assert zdot == pytest.approx(zdot_ref, rel=1e-12, abs=1e-15)
        assert F_dot == pytest.approx(F_dot_ref, rel=1e-9, abs=1e-6)
    # (6.8) itself: d/dt sm(v) of the friction library
    v, vdot = 3e-4, 0.7
    sm = lambda x: float(fr.smooth_abs(x, 10000.0))  # noqa: E731
    h = 1e-9
    assert float(fr.smooth_abs_rate(v, vdot, 10000.0)) == pytest.approx((sm(v + h) - sm(v - h)) / (2 * h) * vdot,
                                                                          rel=1e-6)


def test_model_feedforward_rate_is_the_time_derivative_along_a_trajectory():
    """Integrate z_hat along v(t) = 0.05 sin(2 pi t) for 0.6 s (zero crossings at 0 and 0.5 s, k_sm = 1e4) and compare
    F_hat' with the central difference of F_hat."""
    k_sm, dt, n = 10000.0, 1e-5, 60000
    f = _ff_functions(k_sm)
    t = ca.SX.sym("t")
    z = ca.SX.sym("z")
    v_t = 0.05 * ca.sin(2 * ca.pi * t)
    rhs = lambda zz, tt: f(ca.substitute(v_t, t, tt), zz, 0.0, P.vector())[2]  # noqa: E731
    k1 = rhs(z, t)
    k2 = rhs(z + dt / 2 * k1, t + dt / 2)
    k3 = rhs(z + dt / 2 * k2, t + dt / 2)
    k4 = rhs(z + dt * k3, t + dt)
    step = ca.Function("step", [z, t], [z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    times = np.arange(n + 1) * dt
    Z = np.concatenate([[0.0], np.asarray(step.mapaccum(n)(0.0, times[None, :-1])).ravel()])
    vv = 0.05 * np.sin(2 * np.pi * times)
    aa = 0.05 * 2 * np.pi * np.cos(2 * np.pi * times)
    F, F_dot, _ = (np.asarray(o).ravel() for o in f.map(n + 1)(vv[None, :], Z[None, :], aa[None, :], P.vector()))
    fd = (F[2:] - F[:-2]) / (2 * dt)
    err = np.abs(fd - F_dot[1:-1])
    assert np.abs(F_dot).max() > 100.0  # the smoothed switch at v = 0 is steep: a real test
    assert err.max() < 1e-3 * np.abs(F_dot).max()
