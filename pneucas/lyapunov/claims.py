"""The printed Lyapunov and error-dynamics claims of chapter 5, per design, as expressions.

Each builder returns :class:`~pneucas.lyapunov.check.Claim` objects whose ``derived`` side is a
time derivative CasADi takes along the closed-loop field (:mod:`pneucas.lyapunov.field`) and
whose ``printed`` side is the thesis's expression, typed from the print.  Nothing derived is
typed by hand.  Errors are recomputed here from their definitions (not taken from the law
implementations), so a wrong law shows up as a failed claim.
"""

from __future__ import annotations

import casadi as ca

from .. import friction as fr
from ..controllers.base import load_pressure
from .check import Claim
from .field import Field

__all__ = ["backstepping_claims", "cascade_claims", "smc_claims", "smc_surface", "dabsmc_claims", "dabsmc_errors",
           "dabsmc_residual", "observer_claims_5134", "sign_terms"]


def _common(f: Field):
    y = f.sym
    e1 = y.x_p - y.x_d
    e1_d = y.v_p - y.xd1
    a = f.signals["a_true"]
    return y, e1, e1_d, a, load_pressure(y, y)


def backstepping_claims(f: Field) -> list[Claim]:
    """(5.70), (5.71), (5.73), (5.76), (5.79), (5.80)."""
    y, e1, e1_d, a, P_D = _common(f)
    F, F_hat = f.signals["F_f"], f.signals["F_f_hat"]
    e2 = y.v_p - (y.xd1 - y.k1 * e1)  # (5.68)-(5.69)
    V1 = e1**2 / 2
    V2 = V1 + e2**2 / 2
    alpha2 = (F_hat + y.M * (y.xd2 - y.k2 * e2 - y.k1 * e1_d - e1)) / y.A2  # (5.74) with the estimate
    e3 = P_D - alpha2
    V3 = V2 + e3**2 / 2
    e1_dd, e2_d = a - y.xd2, a - y.xd2 + y.k1 * e1_d
    mismatch = e2 * (F_hat - F) / y.M
    P_D_dot = f.dt(P_D)
    return [
        Claim("(5.70)", "V1' = -k1 e1^2 + e2 e1", f.dt(V1), -y.k1 * e1**2 + e2 * e1),
        Claim("(5.71)", "e2' = (P_D A - F_f)/M - x_d'' + k1 e1'", f.dt(e2), (P_D * y.A2 - F) / y.M - y.xd2 + y.k1 * e1_d),
        Claim("(5.73)", "V2' = -k1 e1^2 + e2 e1 + e2((P_D A - F_f)/M - x_d'' - k e1')", f.dt(V2),
              -y.k1 * e1**2 + e2 * e1 + e2 * ((P_D * y.A2 - F) / y.M - y.xd2 - y.k1 * e1_d),
              correction="sign of the last term: V2' = -k1 e1^2 + e2 e1 + e2((P_D A - F_f)/M - x_d'' + k1 e1')"),
        Claim("(5.76)", "V2' = -k1 e1^2 - k2 e2^2 + (A/M) e3 e2", f.dt(V2),
              -y.k1 * e1**2 - y.k2 * e2**2 + y.A2 / y.M * e3 * e2, mismatch,
              "holds when F_hat = F_f (the friction estimate in (5.74) is exact)"),
        Claim("(5.79)", "V3' = -k1 e1^2 - k2 e2^2 + (A/M) e3 e2 + e3(p + b A_v - (F_hat' + M(-k2 e2' + x_d''' - k1 e1'' - e1'))/A)",
              f.dt(V3), -y.k1 * e1**2 - y.k2 * e2**2 + y.A2 / y.M * e3 * e2
              + e3 * (P_D_dot - (f.dt(F_hat) + y.M * (-y.k2 * e2_d + y.xd3 - y.k1 * e1_dd - e1_d)) / y.A2), mismatch,
              "holds when F_hat = F_f; the print's x_d'' inside is x_d'''"),
        Claim("(5.80)", "with the law (5.80): V3' = -k1 e1^2 - k2 e2^2 - k3 e3^2", f.dt(V3),
              -y.k1 * e1**2 - y.k2 * e2**2 - y.k3 * e3**2, mismatch, "holds when F_hat = F_f"),
    ]


def cascade_claims(f: Field) -> list[Claim]:
    """(5.50), (5.55)."""
    y, e, e_d, a, P_D = _common(f)
    F, F_hat = f.signals["F_f"], f.signals["F_f_hat"]
    s = e_d + y.lam * e  # (5.49)
    F_d = y.M * (y.xd2 - y.lam * e_d) - y.K_D * s + F_hat  # (5.48)
    P_t = P_D - F_d / y.A2
    V = y.M * s**2 / 2 + P_t**2 / 2  # (5.51)
    return [
        Claim("(5.50)", "M s' + K_D s - F = A P~ (F: friction-estimate error)", y.M * f.dt(s) + y.K_D * s - (F_hat - F),
              y.A2 * P_t, correction="M s' + K_D s = A P~ + (F_hat - F_f)"),
        Claim("(5.55)", "V' = -K_D s^2 - k_p P~^2", f.dt(V), -y.K_D * s**2 - y.k_p * P_t**2, s * (F_hat - F),
              "holds when F_hat = F_f (\"error due to estimate F_hat is very small\")"),
    ]


def _sci(x: float) -> str:
    """``x`` with two significant digits, ``5.5e-4`` style."""
    mantissa, exponent = f"{x:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def smc_claims(f: Field, s_bound: float, area_over_mass: float) -> list[Claim]:
    """(5.24) with the boundary-layer law (5.39), and the sign of the corrected reaching term for
    ``|s| <= s_bound`` (a bound of ``s`` over the envelope); ``area_over_mass``: the design
    model's ``A2/M`` (m^2/kg), quoted in the correction."""
    y, e, e_d, a, P_D = _common(f)
    F, F_hat = f.signals["F_f"], f.signals["F_f_hat"]
    s = smc_surface(f)
    sat = ca.fmin(ca.fmax(s / y.phi, -1), 1)
    # the law's F_hat' uses a_hat for v_p'; along the field v_p' - a_hat = (F_hat - F_f)/M
    mismatch = s * (2 * y.lam * (F_hat - F) / y.M + ca.jacobian(F_hat, y.v_p) * (F - F_hat) / y.M**2)
    sig = ca.SX.sym("s")  # s lifted to a coordinate: the reaching term depends on the state through s only
    lifted = -y.A2 / y.M * y.eta * sig * ca.fmin(ca.fmax(sig / y.phi, -1), 1)
    return [
        Claim("(5.24)", "(1/2) d/dt s^2 <= -eta |s| with the law (5.39)", s * f.dt(s), -y.eta * ca.fabs(s), mismatch,
              "F_hat = F_f (exact friction estimate); neglected term s(2 lam (F_hat - F_f)/M + dF_hat/dv (F_f - F_hat)/M^2)",
              kind="le",
              correction=("the reaching term acts on b A_v, so (1/2) d/dt s^2 = -(A/M) eta s sat(s/phi) "
                          "+ 2 lam s (F_hat - F_f)/M: outside the layer the rate is (A/M) eta |s| = "
                          f"{_sci(area_over_mass)} eta |s|")),
        Claim("(5.24)-corrected", "(1/2) d/dt s^2 = -(A/M) eta s sat(s/phi) (+ friction-estimate error)", s * f.dt(s),
              -y.A2 / y.M * y.eta * s * sat, mismatch, "F_hat = F_f (exact friction estimate)"),
        Claim("(5.24)-reaching", "-(A/M) eta s sat(s/phi) <= 0 for every s", -y.A2 / y.M * y.eta * s * sat, ca.SX(0),
              kind="le", bnb=(lifted, sig, ["s"], [-s_bound], [s_bound])),
    ]


def smc_surface(f: Field):
    """``s`` of (5.28)-(5.29) with ``a_hat = (P_Delta A - F_hat)/M``."""
    y = f.sym
    a_hat = (load_pressure(y, y) * y.A2 - f.signals["F_f_hat"]) / y.M  # (5.29), P_L A2
    return (a_hat - y.xd2) + 2 * y.lam * (y.v_p - y.xd1) + y.lam**2 * (y.x_p - y.x_d)


def dabsmc_errors(f: Field):
    """``(e1, e2, e3, s, V2, V3, sigma_terms)`` of the DAB-SMC design (5.93)-(5.118)."""
    y, e1, e1_d, a, P_D = _common(f)
    F_hat = f.signals["F_f_hat"]
    e2 = e1_d + y.k1 * e1
    alpha2 = (y.M * (y.xd2 - e1 - y.k1 * e1_d - y.k2 * e2) + F_hat) / y.A2  # (5.106)
    e3 = P_D - alpha2  # (5.112)
    s = y.Gamma1 * e1 + y.Gamma2 * e2 + e3  # (5.118)
    w = ca.fabs(y.v_p) / fr.lugre_g(y.v_p, y.F_C, y.F_S, y.v_s, y.sigma0)
    zt0, zt1 = y.z - y.z0_hat, y.z - y.z1_hat  # z0 = z1 = z (5.91)
    st0, st1, st12 = y.sigma0 - y.sigma0_hat, y.sigma1 - y.sigma1_hat, y.sigma1 + y.sigma2 - y.sigma12_hat
    V2 = (e1**2 / 2 + e2**2 / 2 + y.sigma0 * zt0**2 / 2 + y.sigma1 * zt1**2 / 2 + y.gamma0 * st0**2 / 2
          + y.gamma1 * st1**2 / 2 + y.gamma12 * st12**2 / 2)  # (5.95)
    V3 = V2 + s**2 / 2  # (5.117)
    sigma_terms = -y.sigma0 * w * zt0**2 - y.sigma1 * w * zt1**2
    return e1, e2, e3, s, V2, V3, sigma_terms


def dabsmc_residual(f: Field, fhat_dot: str):
    """``R`` with ``s' = -k3 s - eta sign(s) + R`` along the field (design model).

    ``R = lead (v_p' - a) - (F_hat'_true - F_hat'_law)/A`` with ``lead = G2 + (M/A)(k1 + k2)``
    (5.121), ``a`` the acceleration the law uses (measured, or the observer (5.134)) and
    ``F_hat'_law`` the law's friction-estimate rate: ``dF_hat/d(estimates) rates + dF_hat/dv a``
    ("exact") or 0 ("neglected", (5.116)).  Zero for measured acceleration and exact F_hat'.
    """
    y = f.sym
    F_hat = f.signals["F_f_hat"]
    a_err = f.signals["a_true"] - f.signals["a_hat"]
    fhat_err = ca.jacobian(F_hat, y.v_p) * a_err if fhat_dot == "exact" else f.dt(F_hat)
    return _lead(y) * a_err - fhat_err / y.A2


def _lead(y):
    return y.Gamma2 + y.M / y.A2 * (y.k1 + y.k2)  # coefficient of v_p' in (5.121)


def _v3_form(f, k3):
    y = f.sym
    e1, e2, e3, s, V2, V3, sig = dabsmc_errors(f)
    return -y.k1 * e1**2 - y.k2 * e2**2 + y.A2 / y.M * e2 * e3 - k3 * s**2 - y.eta * ca.fabs(s) + sig


def dabsmc_claims(f: Field, Q_printed, residual=None, assumption: str = "") -> list[Claim]:
    """(5.99), (5.114), (5.124), (5.128) on the field ``f`` (its adaptive laws and law variant);
    ``residual``: the term ``s R`` by which V3' may differ (None when ``R`` vanishes)."""
    y = f.sym
    e1, e2, e3, s, V2, V3, sig = dabsmc_errors(f)
    quad = -y.k1 * e1**2 - y.k2 * e2**2 + y.A2 / y.M * e2 * e3
    V3_dot = f.dt(V3)
    e = ca.vertcat(e1, e2, e3)
    return [
        Claim("(5.99)", "V2' = -k1 e1^2 - k2 e2^2 - sigma0 |v|/g z~0^2 - sigma1 |v|/g z~1^2", f.dt(V2),
              -y.k1 * e1**2 - y.k2 * e2**2 + sig, y.A2 / y.M * e2 * e3,
              "P_Delta = alpha2 (e3 = 0), i.e. before the third step (neglected term (A/M) e2 e3); in general (5.114)",
              correction="with the printed adaptive laws (5.109)-(5.111) the s~ terms of V2' do not cancel "
                         "even for e3 = 0; with the corrected signs it holds for e3 = 0"),
        Claim("(5.114)", "V2' = -k1 e1^2 - k2 e2^2 + (A/M) e2 e3 - sigma0 |v|/g z~0^2 - sigma1 |v|/g z~1^2",
              f.dt(V2), quad + sig,
              correction=("with the printed adaptive laws (5.109)-(5.111) V2' keeps 2 s~ terms: the laws need "
                          "s0_hat' = -e2 z0/(g0 M), s1_hat' = +e2 |v| z1/(g1 M g), s12_hat' = -e2 v/(g12 M)")),
        Claim("(5.124)", "V3' = -k1 e1^2 - k2 e2^2 + (A/M) e2 e3 - k3 s^2 - eta|s| - sigma terms", V3_dot,
              _v3_form(f, y.k3), residual, assumption,
              correction="the printed law (5.127)/(5.131) does not produce it: (G2 - k2) must be (G2 + (M/A) k2) "
                         "and M/A (x_d'' + k1 x_d' - e1') must be M/A (x_d''' + k1 x_d'' - e1')"),
        Claim("(5.128)", "V3' = -e^T Q e - eta|s| - sigma terms, Q of (5.129)", V3_dot,
              -ca.mtimes([e.T, Q_printed, e]) - y.eta * ca.fabs(s) + sig, residual, assumption,
              correction="Q's off-diagonal entries are half the printed ones: Q12 = k3 G1 G2, Q13 = k3 G1, "
                         "Q23 = -A/(2M) + k3 G2 (the printed Q doubles the cross terms)"),
    ]


def observer_claims_5134(f: Field, fhat_dot: str) -> list[Claim]:
    """Claims of the acceleration observer (5.122)-(5.123)/(5.134) on a field that runs it."""
    y = f.sym
    F, F_hat = f.signals["F_f"], f.signals["F_f_hat"]
    s = dabsmc_errors(f)[3]
    lead = _lead(y)
    eps = (F_hat - F) / y.M  # v_p' - a_hat without the Gamma3 feedback
    F_v = ca.jacobian(F_hat, y.v_p)
    if fhat_dot == "exact":
        neglected = s * (lead - F_v / y.A2) * eps
        why = "F_hat = F_f (neglected term s (lead - dF_hat/dv/A)(F_hat - F_f)/M)"
        k3_eff = y.k3 + y.Gamma3 * (1 - F_v / (y.A2 * lead))
        corr = ("with F_hat' computed from a_hat the Gamma3 feedback also enters F_hat': "
                "the effective gain is k3 + G3 (1 - (dF_hat/dv)/(A lead)), lead = G2 + (M/A)(k1 + k2)")
    else:
        neglected = s * lead * eps - s * f.dt(F_hat) / y.A2
        why = "F_hat = F_f and (5.116) (neglected term s lead (F_hat - F_f)/M - s F_hat'/A)"
        k3_eff = y.k3 + y.Gamma3
        corr = ""
    V3_dot = f.dt(dabsmc_errors(f)[5])
    return [
        Claim("(5.122)", "lead (v_p' - a_hat) = -G3 s with the observer (5.134)",
              lead * (f.signals["a_true"] - f.signals["a_hat"]), -y.Gamma3 * s, lead * eps,
              "F_hat = F_f (neglected term lead (F_hat - F_f)/M)"),
        Claim("(5.134)-k3", "with the acceleration observer V3' = ... - (k3 + G3) s^2 - eta|s| - sigma terms",
              V3_dot, _v3_form(f, y.k3 + y.Gamma3), neglected, why, correction=corr),
        Claim("(5.134)-k3*", "with the acceleration observer V3' = ... - k3_eff s^2 - eta|s| - sigma terms, "
              "k3_eff = k3 + G3 (1 - c dF_hat/dv/(A lead)), c = 1 for exact F_hat'", V3_dot, _v3_form(f, k3_eff),
              neglected, why),
    ]


def sign_terms(f: Field, box: dict):
    """``(expr, x, names, lo, hi)``: the sigma terms ``-sigma0 |v|/g z~0^2 - sigma1 |v|/g z~1^2``
    of (5.124) over the envelope's ``v_p, z, z0_hat, z1_hat`` (``-eta |s| <= 0`` needs only
    ``eta >= 0``)."""
    y = f.sym
    names = ["v_p", "z", "z0_hat", "z1_hat"]
    x = ca.vertcat(*[getattr(y, n) for n in names])
    return dabsmc_errors(f)[6], x, names, [box[n][0] for n in names], [box[n][1] for n in names]
