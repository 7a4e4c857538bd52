"""Proportional valve: input limit, deadband, first-order spool lag and orifice area.

References
----------
Thesis (2.1), (2.2), the deadband "shift function" of §6.1; SPEC §1.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["limit_input", "deadband", "spool_rate", "orifice_area", "SPOOL_AT_REST"]


def limit_input(u, u_max):
    """Commanded voltage clipped to ``[-u_max, u_max]`` (SPEC §2: the limit acts before the deadband), V."""
    return ca.fmin(ca.fmax(u, -u_max), u_max)


def deadband(u, u_db):
    """Effective voltage ``u_e``: 0 if ``|u| <= u_db`` else ``sign(u)(|u| - u_db)`` (§6.1), V."""
    return ca.sign(u) * ca.fmax(ca.fabs(u) - u_db, 0.0)


SPOOL_AT_REST = 1e-200
"""|x_v| (m) below which the spool counts as at rest in (2.1); see :func:`spool_rate`."""


def spool_rate(x_v, u_e, k_v, tau):
    """Spool velocity ``x_v' = (-x_v + k_v u_e)/tau`` (2.1), m/s.

    With the valve inside its deadband the spool decays geometrically towards 0 and would
    become a subnormal number after ~1.5 s (stuck at 5e-324 under RK4 rounding), which costs
    hundreds of ns per step on x86 in the VM and in C alike.  Below :data:`SPOOL_AT_REST`
    (1e-200 m, 197 decades under the spool stroke) the spool is therefore taken as at rest in
    the relaxation term, so it stays at a tiny *normal* value: the state changes by less
    than 1e-200 m and every other quantity not at all.
    """
    x_relax = ca.if_else(ca.fabs(x_v) < SPOOL_AT_REST, 0.0, x_v)
    return (k_v * u_e - x_relax) / tau


def orifice_area(x_v, w, x_v_max):
    """Signed orifice area ``A_v = w sat(x_v, +-x_v_max)`` (2.2), m^2."""
    return w * ca.fmin(ca.fmax(x_v, -x_v_max), x_v_max)
