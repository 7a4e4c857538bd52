"""Piston dynamics and end stops.

The thesis has no end stops, but the chamber volumes (2.18) vanish just beyond the stroke, so a
usable simulator needs them.  Each end of the stroke (``x_p = +-L/2``) is a unilateral
spring-damper contact: with penetration ``d = |x_p| - L/2 > 0`` it pushes back with
``k_stop d + c_stop v_n`` (``v_n`` the velocity into the stop), clipped at zero so the stop never
pulls.  The stops act only beyond ``+-L/2``, hence never inside ``+-(L/2 - 1 mm)``.

The canonical ``k_stop = 5e6 N/m`` keeps the static penetration under the largest pneumatic
force (~0.45 kN) below 0.1 mm and an impact at 1 m/s below 0.7 mm, well short of the 4.7 mm that
would empty a 5 cm^3 dead volume; ``c_stop`` gives a damping ratio of about 0.7 with ``M``, and
``sqrt(k_stop/M) h = 1.6`` keeps RK4 at ``h = 1 ms`` inside its stability region.

References
----------
Thesis (2.22); SPEC §1 "end stops".
"""

from __future__ import annotations

import casadi as ca

__all__ = ["stop_force", "pneumatic_force", "acceleration"]


def stop_force(x_p, v_p, L, k_stop, c_stop):
    """End-stop contact force on the piston, N (positive pushes towards +x)."""
    d_right = x_p - L / 2
    d_left = -L / 2 - x_p
    push_left = ca.if_else(d_right > 0, ca.fmax(k_stop * d_right + c_stop * v_p, 0.0), 0.0)
    push_right = ca.if_else(d_left > 0, ca.fmax(k_stop * d_left - c_stop * v_p, 0.0), 0.0)
    return push_right - push_left


def pneumatic_force(P1, P2, P_atm, A1, A2):
    """Net pressure force on the piston, ``F_p = A1 P1 - A2 P2 - P_atm (A1 - A2)``, N.

    (2.22) generalized to a single-rod cylinder (SPEC §6): the cap side ``A1`` sees ``P1``, the
    annulus ``A2`` sees ``P2``, and the rod's cross-section ``A1 - A2`` the atmosphere.  Written
    as ``(P1 - P2) A2 + (A1 - A2)(P1 - P_atm)`` so that with ``A1 == A2`` the second term is
    exactly 0.0 and the result is bit for bit the thesis's ``(P1 - P2) A``.
    """
    return (P1 - P2) * A2 + (A1 - A2) * (P1 - P_atm)


def acceleration(F_p, F_f, F_stop, M):
    """Piston acceleration ``v_p' = (F_p - F_f + F_stop)/M`` (2.22), m/s^2; ``F_p`` of
    :func:`pneumatic_force`."""
    return (F_p - F_f + F_stop) / M
