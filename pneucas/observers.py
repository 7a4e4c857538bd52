"""Lyapunov-based pressure observer of Gulati et al. [12], thesis §6.4.

``P_hat' = alpha R T/V m_hat' - alpha V'/V P_hat`` (6.9) for each chamber, with the estimated
mass flow ``m_hat'`` of (2.7) evaluated at the *estimated* pressure and the orifice area of the
design model's static valve, ``A_v = w sat(k_v u_e)`` (5.10) with the known deadband (§6.1).
It uses only the measured ``x_p`` (volumes), ``v_p`` (``V1' = A1 v_p``, ``V2' = -A2 v_p``: each
chamber with its own piston area, SPEC §6) and the control signal.
``alpha`` is the observer's polytropic coefficient, in [1, r] (6.11); the plant stays adiabatic.
"""

from __future__ import annotations

from .plant import chamber, flow, valve

__all__ = ["pressure_observer_rates"]


def pressure_observer_rates(P1_hat, P2_hat, x_p, v_p, u, p, alpha):
    """``(P1_hat', P2_hat')`` in Pa/s (6.9)."""
    u_e = valve.deadband(valve.limit_input(u, p.u_max), p.u_db)
    A_v = valve.orifice_area(p.k_v * u_e, p.w, p.x_v_max)  # (5.10) with saturation
    gas = (p.P_s, p.P_atm, p.C_d, p.T, p.R, p.r)
    V1, V2 = chamber.volumes(x_p, p.V01, p.V02, p.A1, p.A2, p.L)
    m1_hat = flow.chamber_mass_flow(A_v, P1_hat, *gas)
    m2_hat = flow.chamber_mass_flow(-A_v, P2_hat, *gas)
    return (chamber.pressure_rate(P1_hat, V1, p.A1 * v_p, m1_hat, alpha, p.R, p.T),
            chamber.pressure_rate(P2_hat, V2, -p.A2 * v_p, m2_hat, alpha, p.R, p.T))
