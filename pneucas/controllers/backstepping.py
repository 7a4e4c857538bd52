"""Backstepping control, thesis §5.3.

``e1 = x_p - x_d`` (5.65), ``alpha1 = x_d' - k1 e1`` (5.68), ``e2 = v_p - alpha1`` (5.69),
``alpha2 = (F_hat + M (x_d'' - k2 e2 - k1 e1' - e1))/A`` (5.74), ``e3 = P_Delta - alpha2``
(5.75) and the law (5.80):

``b A_v = -k3 e3 - p_hat - (A/M) e2 + alpha2'``,
``alpha2' = (F_hat' + M (x_d''' - k2 e2' - k1 e1'' - e1'))/A``

(the print's ``x_d''`` inside (5.77)/(5.80) is ``x_d'''`` by the derivation), which makes
``V3' = -k1 e1^2 - k2 e2^2 - k3 e3^2`` for ``V3 = (e1^2 + e2^2 + e3^2)/2`` when
``F_hat = F_f``.  ``e1''`` and ``e2'`` contain ``v_p'``: the measured acceleration is used.

Two areas (SPEC §6, :mod:`.base`): ``e3 = P_L - alpha2`` (5.75) with the load pressure, ``A``
of ``alpha2`` (5.74) and of ``-(A/M) e2`` in ``N`` (5.80) is ``A2``; with the force ``A2 P_L``
and ``P_L' = p + b A_v`` the steps (5.70)-(5.80) are the printed ones.
"""

from __future__ import annotations

from .base import LawResult, load_pressure, pneumatic_terms

__all__ = ["GAINS", "law"]

GAINS = ("k1", "k2", "k3")
"""Backstepping gains, 1/s."""


def law(m, fric, g, p) -> LawResult:
    """Backstepping (5.65)-(5.80)."""
    x_d, xd1, xd2, xd3 = m.xd
    e1, e1_d, e1_dd = m.x_p - x_d, m.v_p - xd1, m.a_p - xd2
    e2 = e1_d + g.k1 * e1  # (5.68)-(5.69)
    e2_d = e1_dd + g.k1 * e1_d
    alpha2 = (fric.F_hat + p.M * (xd2 - g.k2 * e2 - g.k1 * e1_d - e1)) / p.A2  # (5.74), A2
    e3 = load_pressure(m, p) - alpha2  # (5.75), P_L
    alpha2_d = (fric.rate(m.a_p) + p.M * (xd3 - g.k2 * e2_d - g.k1 * e1_dd - e1_d)) / p.A2
    N = -g.k3 * e3 - pneumatic_terms(m, p)[0] - p.A2 / p.M * e2 + alpha2_d  # (5.80), A2
    return LawResult(N, signals={"e2": e2, "e3": e3})
