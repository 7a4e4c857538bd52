"""Dynamical adaptive backstepping-sliding mode control (DAB-SMC), thesis §5.4.

Errors (5.131): ``e1 = x_p - x_d``, ``e2 = v_p - x_d' + k1 e1``,
``alpha2 = (M (x_d'' - e1 - k1 e1' - k2 e2) + F_hat)/A`` (5.106), ``e3 = P_Delta - alpha2``,
``s = G1 e1 + G2 e2 + e3`` (5.118).

Law, *derived* (default).  Requiring ``s' = -k3 s - eta sign(s)`` (from (5.124)) with ``s'``
of (5.119)-(5.120) and ``e3' = P_Delta' - alpha2'`` (5.115):

``b A_v = -k3 s - eta sign(s) - p_hat - G1 e1' - G2 (a - x_d'' + k1 e1')
          + M/A (x_d''' - e1' - k1 (a - x_d'') - k2 (a - x_d'' + k1 e1')) + F_hat'/A``

where ``a`` is the acceleration: measured (stages of §6.3 before the observer) or the
acceleration observer (5.134) ``a_hat = (P_Delta A - F_hat)/M + G3 s/(G2 + M/A (k1 + k2))``.
Collected, the coefficient of ``(k1 e1' - x_d'')`` is ``G2 + (M/A) k2``; the printed (5.125)-
(5.127) and (5.131) have ``G2 - k2`` (and ``x_d'', x_d'`` where ``x_d''', x_d''`` belong).
``variant="printed"`` implements (5.131) as printed, for comparison.

``F_hat'`` (gain option ``fhat_dot``).  ``alpha2`` (5.106) contains ``F_hat/A``, so ``e3'``
(5.115) contains ``-F_hat'/A`` and ``s' = -k3 s - eta sign(s)`` needs ``+F_hat'/A`` in
``b A_v``.  The printed (5.116) drops it: ``fhat_dot = "neglected"``.  ``"exact"`` (default)
keeps it.  ``F_hat`` (5.97) is a function of the estimator states and ``v`` alone, so CasADi
differentiates it along their rates: ``F_hat' = dF_hat/dxi . xi' + dF_hat/dv . a``, with
``xi'`` the rates (5.107)-(5.111) below and ``a`` the acceleration the law uses (measured or
(5.134)).  ``|v|`` is differentiated as ``sign(v) a`` (CasADi's derivative of ``fabs``, 0 at
``v = 0`` where ``F_hat`` has a kink; a measure-zero set of instants), ``g(v)`` (3.10) through
its own derivative.  The term is added to both variants when "exact"; the thesis's own
configuration is ``variant = "printed"`` with ``fhat_dot = "neglected"``.  Without adaptation
``F_hat = 0`` and the option changes nothing.

``|v|`` smoothed (gain option ``v_smooth``, m/s; default 0: ``|v|`` as printed).  With
``v_smooth > 0`` the controller's friction model (``F_hat`` (5.97) and the observers (5.107)-
(5.108), (5.110)) uses ``sqrt(v^2 + v_smooth^2)`` for ``|v|``, and ``F_hat'`` is the exact
rate of *that* ``F_hat``, so ``s' = -k3 s - eta sign(s)`` still holds.  The reason: with
``|v|``, ``F_hat'`` contains ``sign(v) a``, which jumps at every start from rest; on the ramp
each restart after a hold then costs 30-40 um RMS over a second (the 2026-12-18 tuned set,
``docs/gains.md`` section 2).  Not in the thesis.  The price: the controller's ``|v|/g`` is at least
``v_smooth/g(0)`` (0.12 1/s at 1e-3 m/s), where the plant's LuGre (3.10) has 0 at rest, so the
observers (5.107)-(5.108) relax toward 0 at rest (time constant ``g(0)/v_smooth``, 8.6 s) and
the identity (5.98) behind ``V2'`` holds only up to that difference: ``pneucas verify`` shows
it as the term that breaks the printed argument.

Friction (compensation "adaptive").  ``F_hat = s0 z0 - s1 |v|/g z1 + s12 v`` with the
observers (5.133) ``z0' = v - e2/M - |v|/g z0``, ``z1' = v + e2/M |v|/g - |v|/g z1`` and the
adaptive laws obtained from (5.98) with ``s~ = s - s_hat`` (5.92):

``s0_hat' = -e2 z0/(g0 M)``, ``s1_hat' = +e2 |v| z1/(g1 M g)``, ``s12_hat' = -e2 v/(g12 M)``.

The printed (5.109)-(5.111)/(5.132) have the opposite signs: (5.96) writes ``+gamma s~ s_hat'``
for ``d/dt (gamma s~^2/2) = -gamma s~ s_hat'``; ``variant="printed"`` keeps them.
``g(v)`` contains sigma0 (3.10): the controller uses its *nominal* sigma0 (and the identified
F_C, F_S, v_s, §6.5 prerequisite (1)); using the estimate would make ``g`` time-varying, a term
the derivation (5.98) does not have.

Two areas (SPEC §6, :mod:`.base`): ``e3 = P_L - alpha2`` with the load pressure, and every
``A`` of (5.106)-(5.134) (``alpha2``, the ``M/A`` terms of the law, ``F_hat'/A``, the lead
``G2 + M/A (k1 + k2)`` and ``P_Delta A`` in the observer (5.134), which becomes ``P_L A2``) is
``A2``; with the force ``A2 P_L`` and ``P_L' = p + b A_v`` (5.112)-(5.124) are unchanged.
"""

from __future__ import annotations

import casadi as ca

from .. import friction as fr
from .base import LawResult, load_pressure, model_acceleration, pneumatic_terms

__all__ = ["GAINS", "ADAPTIVE_STATES", "VARIANTS", "FHAT_DOT", "law"]

GAINS = ("k1", "k2", "k3", "Gamma1", "Gamma2", "Gamma3", "eta", "gamma0", "gamma1", "gamma12")
ADAPTIVE_STATES = ("z0_hat", "z1_hat", "sigma0_hat", "sigma1_hat", "sigma12_hat")
VARIANTS = ("derived", "printed")
FHAT_DOT = ("exact", "neglected")


def law(m, xi: dict, g, p, adaptive: bool, acceleration: str, variant: str, fhat_dot: str = "exact",
        v_smooth: float = 0.0) -> LawResult:
    """DAB-SMC at one sample; ``xi`` holds :data:`ADAPTIVE_STATES` (CasADi symbols) when ``adaptive``.

    ``fhat_dot``: "exact" keeps ``F_hat'/A`` in the law, "neglected" drops it (5.116); the
    signal ``F_f_hat_dot`` (N/s) is logged either way when ``adaptive``.  ``v_smooth`` (m/s):
    the width of the smoothed ``|v|`` in the friction model (0: ``|v|``).
    """
    x_d, xd1, xd2, xd3 = m.xd
    v = m.v_p
    e1, e1_d = m.x_p - x_d, v - xd1
    e2 = e1_d + g.k1 * e1  # (5.131)
    rates = {}
    if adaptive:
        gv = fr.lugre_g(v, p.F_C, p.F_S, p.v_s, p.sigma0)
        w = fr.soft_abs(v, v_smooth) / gv
        F_hat = xi["sigma0_hat"] * xi["z0_hat"] - xi["sigma1_hat"] * w * xi["z1_hat"] + xi["sigma12_hat"] * v  # (5.97)
        sign = 1.0 if variant == "derived" else -1.0
        rates = {
            "z0_hat": v - e2 / p.M - w * xi["z0_hat"],  # (5.107)
            "z1_hat": v + e2 / p.M * w - w * xi["z1_hat"],  # (5.108)
            "sigma0_hat": -sign * e2 * xi["z0_hat"] / (g.gamma0 * p.M),  # (5.109), sign corrected
            "sigma1_hat": sign * e2 * w * xi["z1_hat"] / (g.gamma1 * p.M),  # (5.110), sign corrected
            "sigma12_hat": -sign * e2 * v / (g.gamma12 * p.M),  # (5.111), sign corrected
        }
    else:
        F_hat = ca.SX(0)
    alpha2 = (p.M * (xd2 - e1 - g.k1 * e1_d - g.k2 * e2) + F_hat) / p.A2  # (5.106), A2
    e3 = load_pressure(m, p) - alpha2  # (5.113), P_L
    s = g.Gamma1 * e1 + g.Gamma2 * e2 + e3  # (5.118)
    lead = g.Gamma2 + p.M / p.A2 * (g.k1 + g.k2)
    a_obs = model_acceleration(m, F_hat, p) + g.Gamma3 / lead * s  # (5.134), P_L A2
    a = a_obs if acceleration == "observer" else m.a_p
    p_hat = pneumatic_terms(m, p)[0]
    if variant == "derived":
        N = (-g.k3 * s - g.eta * ca.sign(s) - p_hat - g.Gamma1 * e1_d - g.Gamma2 * (a - xd2 + g.k1 * e1_d)
             + p.M / p.A2 * (xd3 - e1_d - g.k1 * (a - xd2) - g.k2 * (a - xd2 + g.k1 * e1_d)))
    else:  # (5.131) as printed
        N = (p.M / p.A2 * (xd2 + g.k1 * xd1 - e1_d) - lead * a - g.Gamma1 * e1_d
             - (g.Gamma2 - g.k2) * (g.k1 * e1_d - xd2) - g.k3 * s - g.eta * ca.sign(s) - p_hat)
    signals = {"e2": e2, "e3": e3, "s": s, "F_f_hat": F_hat, "a_hat": a}
    if adaptive:
        F_hat_dot = _estimate_rate(F_hat, xi, rates, v, a)
        signals["F_f_hat_dot"] = F_hat_dot
        if fhat_dot == "exact":
            N = N + F_hat_dot / p.A2  # e3' of (5.115) contains -F_hat'/A2
    return LawResult(N, rates, signals)


def _estimate_rate(F_hat, xi: dict, rates: dict, v, a):
    """``F_hat'`` (N/s): the forward derivative of ``F_hat(xi, v)`` along ``(xi', a)``."""
    wrt = ca.vertcat(*[xi[n] for n in ADAPTIVE_STATES], v)
    direction = ca.vertcat(*[rates[n] for n in ADAPTIVE_STATES], a)
    return ca.jtimes(F_hat, wrt, direction)
