"""Sliding mode control with a boundary layer, thesis §5.1.

``s = (v_p' - x_d'') + 2 lam (v_p - x_d') + lam^2 e`` (5.28) with ``v_p'`` replaced by the
model ``a_hat = (P_Delta A - F_hat)/M`` (5.29).  The equivalent control making ``s' = 0`` is
(5.32):

``b A_v = M/A (x_d''' - 2 lam (a_hat - x_d'') - lam^2 (v_p - x_d')) - p_hat + F_hat'/A``

(the print shows ``x_d''`` where the derivation (5.30)-(5.31) gives ``x_d'''``), and the
boundary-layer law (5.39) subtracts ``eta sat(s/phi)``.  The reaching term acts on ``b A_v``
(Pa/s), so it changes ``s'`` by only ``(A/M) eta``: Table 6.3's ``eta = 5e-5`` moves ``s'`` by
3e-8 m/s^3 — it does nothing in SI units.
"""

from __future__ import annotations

import casadi as ca

from .base import LawResult, pneumatic_terms

__all__ = ["GAINS", "law"]

GAINS = ("lam", "eta", "phi")
"""``lam`` 1/s (surface bandwidth), ``eta`` Pa/s (reaching gain on b A_v), ``phi`` m/s^2 (layer)."""


def law(m, fric, g, p) -> LawResult:
    """SMC (5.28)-(5.39) for measurement ``m``, friction estimate ``fric``, gains ``g``."""
    x_d, xd1, xd2, xd3 = m.xd
    e = m.x_p - x_d
    a_hat = ((m.P1 - m.P2) * p.A - fric.F_hat) / p.M  # (5.29)
    s = (a_hat - xd2) + 2 * g.lam * (m.v_p - xd1) + g.lam**2 * e  # (5.28)
    p_hat = pneumatic_terms(m, p)[0]
    bAv_eq = p.M / p.A * (xd3 - 2 * g.lam * (a_hat - xd2) - g.lam**2 * (m.v_p - xd1)) - p_hat + fric.rate(a_hat) / p.A  # (5.32)
    sat = ca.fmin(ca.fmax(s / g.phi, -1.0), 1.0)  # (5.39): s/phi inside the layer, sign(s) outside
    return LawResult(bAv_eq - g.eta * sat, signals={"s": s})
