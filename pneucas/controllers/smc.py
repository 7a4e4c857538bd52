"""Sliding mode control with a boundary layer, thesis §5.1.

``s = (v_p' - x_d'') + 2 lam (v_p - x_d') + lam^2 e`` (5.28) with ``v_p'`` replaced by the
model ``a_hat = (P_Delta A - F_hat)/M`` (5.29).  The equivalent control making ``s' = 0`` is
(5.32):

``b A_v = M/A (x_d''' - 2 lam (a_hat - x_d'') - lam^2 (v_p - x_d')) - p_hat + F_hat'/A``

(the print shows ``x_d''`` where the derivation (5.30)-(5.31) gives ``x_d'''``), and the
boundary-layer law (5.39) subtracts ``eta sat(s/phi)``.  The reaching term acts on ``b A_v``
(Pa/s), so it changes ``s'`` by only ``(A/M) eta``: Table 6.3's ``eta = 5e-5`` moves ``s'`` by
3e-8 m/s^3 — it does nothing in SI units.

Two areas (SPEC §6, :mod:`.base`): ``P_Delta A`` in (5.29) becomes ``P_L A2`` and every ``A``
of (5.29)-(5.32) becomes ``A2``; (5.30)-(5.31) then go through unchanged because
``P_L' = p + b A_v`` keeps the form of (5.18) (with the two-area ``p`` and ``b``).
"""

from __future__ import annotations

import casadi as ca

from .base import LawResult, model_acceleration, pneumatic_terms

__all__ = ["GAINS", "law"]

GAINS = ("lam", "eta", "phi")
"""``lam`` 1/s (surface bandwidth), ``eta`` Pa/s (reaching gain on b A_v), ``phi`` m/s^2 (layer)."""


def law(m, fric, g, p) -> LawResult:
    """SMC (5.28)-(5.39) for measurement ``m``, friction estimate ``fric``, gains ``g``."""
    x_d, xd1, xd2, xd3 = m.xd
    e = m.x_p - x_d
    a_hat = model_acceleration(m, fric.F_hat, p)  # (5.29), P_L A2
    s = (a_hat - xd2) + 2 * g.lam * (m.v_p - xd1) + g.lam**2 * e  # (5.28)
    p_hat = pneumatic_terms(m, p)[0]
    bAv_eq = p.M / p.A2 * (xd3 - 2 * g.lam * (a_hat - xd2) - g.lam**2 * (m.v_p - xd1)) - p_hat + fric.rate(a_hat) / p.A2  # (5.32)
    sat = ca.fmin(ca.fmax(s / g.phi, -1.0), 1.0)  # (5.39): s/phi inside the layer, sign(s) outside
    return LawResult(bAv_eq - g.eta * sat, signals={"s": s})
