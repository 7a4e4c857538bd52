"""Chamber volumes and pressure dynamics.

References
----------
Thesis (2.18)-(2.21); SPEC §1 "Chambers", §6 (two piston areas: ``A1`` on the cap side,
chamber 1, and ``A2`` on the rod side, chamber 2; the thesis has one ``A``).  ``alpha`` is the
polytropic coefficient: the plant is adiabatic (``alpha = r``), the pressure observer of §6.4
uses ``alpha`` in [1, r] (6.9)/(6.11).
"""

from __future__ import annotations

__all__ = ["volumes", "pressure_rate"]


def volumes(x_p, V01, V02, A1, A2, L):
    """Chamber volumes ``V1 = V01 + A1 (L/2 + x_p)``, ``V2 = V02 + A2 (L/2 - x_p)``, m^3.

    (2.18) with each chamber's own piston area (SPEC §6); ``A1 = A2 = A`` is the thesis's.
    """
    return V01 + A1 * (L / 2 + x_p), V02 + A2 * (L / 2 - x_p)


def pressure_rate(P, V, Vdot, mdot, alpha, R, T):
    """``P' = alpha R T/V m' - alpha P V'/V`` (2.17)/(6.11), Pa/s.

    With ``V1' = A1 v_p`` and ``V2' = -A2 v_p`` ((2.20) with two areas) this is (2.21) for
    either chamber.
    """
    return alpha * (R * T * mdot - P * Vdot) / V
