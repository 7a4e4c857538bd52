"""Proportional valve: input limit, deadband, first-order spool lag and orifice area.

References
----------
Thesis (2.1), (2.2), the deadband "shift function" of §6.1; SPEC §1.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["limit_input", "deadband", "spool_rate", "orifice_area"]


def limit_input(u, u_max):
    """Commanded voltage clipped to ``[-u_max, u_max]`` (SPEC §2: the limit acts before the deadband), V."""
    return ca.fmin(ca.fmax(u, -u_max), u_max)


def deadband(u, u_db):
    """Effective voltage ``u_e``: 0 if ``|u| <= u_db`` else ``sign(u)(|u| - u_db)`` (§6.1), V."""
    return ca.sign(u) * ca.fmax(ca.fabs(u) - u_db, 0.0)


def spool_rate(x_v, u_e, k_v, tau):
    """Spool velocity ``x_v' = (-x_v + k_v u_e)/tau`` (2.1), m/s."""
    return (k_v * u_e - x_v) / tau


def orifice_area(x_v, w, x_v_max):
    """Signed orifice area ``A_v = w sat(x_v, +-x_v_max)`` (2.2), m^2."""
    return w * ca.fmin(ca.fmax(x_v, -x_v_max), x_v_max)
