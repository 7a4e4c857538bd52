"""Cascade control, thesis §5.2 (Guenther et al. [11]).

Mechanical loop: ``x_r' = x_d' - lam e``, ``s = e' + lam e`` (5.49) and the desired force
``F_d = M x_r'' - K_D s + F_hat`` (5.48), i.e. ``P_Delta_d = F_d/A`` (5.46).  Pneumatic loop
(5.54): ``b A_v = P_Delta_d' - A s - p_hat - k_p P~`` with ``P~ = P_Delta - P_Delta_d`` (5.47),
which gives ``V' = -K_D s^2 - k_p P~^2`` (5.55) for ``V = M s^2/2 + P~^2/2`` (5.51) when
``F_hat = F_f``.  ``P_Delta_d' = (M x_r''' - K_D s' + F_hat')/A`` needs ``v_p'`` (in ``e''``);
the measured acceleration is used.  Table 6.3 names ``K_D`` "k_v".

Two areas (SPEC §6, :mod:`.base`): the pressure loop tracks the load pressure, ``P~ = P_L -
F_d/A2`` in (5.46)-(5.47), and ``A`` of (5.48)-(5.54) is ``A2``; since the force is ``A2 P_L``
and ``P_L' = p + b A_v``, (5.51)-(5.55) hold as printed with these two substitutions.
"""

from __future__ import annotations

from .base import LawResult, load_pressure, pneumatic_terms

__all__ = ["GAINS", "law"]

GAINS = ("k_p", "K_D", "lam")
"""``k_p`` 1/s (pressure loop), ``K_D`` N s/m (Table 6.3's k_v), ``lam`` 1/s."""


def law(m, fric, g, p) -> LawResult:
    """Cascade (5.47)-(5.54)."""
    x_d, xd1, xd2, xd3 = m.xd
    e, e_d, e_dd = m.x_p - x_d, m.v_p - xd1, m.a_p - xd2
    s = e_d + g.lam * e  # (5.49)
    s_d = e_dd + g.lam * e_d
    F_d = p.M * (xd2 - g.lam * e_d) - g.K_D * s + fric.F_hat  # (5.48), x_r'' = x_d'' - lam e'
    P_tilde = load_pressure(m, p) - F_d / p.A2  # (5.46)-(5.47), P_L
    P_d_dot = (p.M * (xd3 - g.lam * e_dd) - g.K_D * s_d + fric.rate(m.a_p)) / p.A2
    N = P_d_dot - p.A2 * s - pneumatic_terms(m, p)[0] - g.k_p * P_tilde  # (5.54)
    return LawResult(N, signals={"s": s, "P_tilde": P_tilde})
