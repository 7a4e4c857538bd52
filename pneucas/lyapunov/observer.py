"""Claims of the pressure observer (6.9)-(6.13), on one chamber.

Field: chamber pressure ``P`` with the plant's law (6.11) and its estimate ``P_hat`` with the
observer (6.9), the same ``alpha`` in both (as the proof assumes), volume ``V = V01 + A(L/2 +
x_p)``, ``V' = A v_p``, and a free orifice area ``A_v`` (any control signal).
"""

from __future__ import annotations

import casadi as ca

from ..params import symbolic
from ..plant import chamber, flow
from .check import Claim

__all__ = ["observer_claims"]


def observer_claims():
    """``(claims, inputs, names)``: (6.13) and the monotonicity ``(P - P_hat)(m' - m_hat') <= 0``."""
    p, pn = symbolic()
    P, P_hat, x_p, v_p, A_v, alpha = (ca.SX.sym(n) for n in ("P", "P_hat", "x_p", "v_p", "A_v", "alpha"))
    gas = (pn.P_s, pn.P_atm, pn.C_d, pn.T, pn.R, pn.r)
    V, _ = chamber.volumes(x_p, pn.V01, pn.V02, pn.A, pn.L)
    m, m_hat = flow.chamber_mass_flow(A_v, P, *gas), flow.chamber_mass_flow(A_v, P_hat, *gas)
    S = ca.vertcat(P, P_hat, x_p)
    S_dot = ca.vertcat(chamber.pressure_rate(P, V, pn.A * v_p, m, alpha, pn.R, pn.T),  # (6.11)
                       chamber.pressure_rate(P_hat, V, pn.A * v_p, m_hat, alpha, pn.R, pn.T),  # (6.9)
                       v_p)
    V_l = (P * V - P_hat * V) ** 2 / 2  # (6.10)
    V_l_dot = ca.jtimes(V_l, S, S_dot)
    claims = [
        Claim("(6.13)", "V_l' = alpha R T V (P - P_hat)(m' - m_hat')", V_l_dot,
              alpha * pn.R * pn.T * V * (P - P_hat) * (m - m_hat), (1 - alpha) * V * pn.A * v_p * (P - P_hat) ** 2,
              "holds for alpha = 1 (isothermal) or a piston at rest; otherwise V_l' has the extra term "
              "(1 - alpha) V V' (P - P_hat)^2, whose sign is that of -v_p for alpha > 1",
              correction="V_l' = alpha R T V (P - P_hat)(m' - m_hat') + (1 - alpha) V V' (P - P_hat)^2"),
        Claim("(6.13)-monotone", "(P - P_hat)(m' - m_hat') <= 0 for charging and discharging",
              (P - P_hat) * (m - m_hat), ca.SX(0), kind="le",
              correction="the mass flow is not monotone in the chamber pressure somewhere in the box"),
    ]
    return claims, [P, P_hat, x_p, v_p, A_v, alpha, p], ("P", "P_hat", "x_p", "v_p", "A_v")
