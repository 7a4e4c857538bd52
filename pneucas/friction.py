"""Friction models as CasADi expressions (thesis chapter 3 and §6.2).

Every function takes plain arguments (floats, NumPy scalars or CasADi SX/MX expressions) and
returns an expression of the same kind, so one definition serves simulation, symbolic
verification and code generation.  Sign convention: the friction force *opposes* the relative
velocity ``v`` (it is subtracted in the equation of motion, e.g. (2.22)).

References
----------
Thesis (3.1)-(3.10), (4.7), (4.22), (6.7)-(6.8); Canudas de Wit et al. (1995) for LuGre.
"""

from __future__ import annotations

import casadi as ca

__all__ = [
    "lugre_g",
    "lugre_zdot",
    "lugre_force",
    "smooth_abs",
    "smooth_abs_rate",
]


def lugre_g(v, F_C, F_S, v_s, sigma0):
    """Stribeck curve of the LuGre model divided by sigma0, ``g(v)`` of (3.10), in m.

    ``sigma0 g(v) = F_C + (F_S - F_C) exp(-(v/v_s)^2)``; SPEC §1 writes the same as
    ``g(v) = (F_C + (F_S - F_C) exp(-(v/v_s)^2)) / sigma0``.
    """
    return (F_C + (F_S - F_C) * ca.exp(-((v / v_s) ** 2))) / sigma0


def lugre_zdot(v, z, g):
    """Bristle deflection rate ``z' = v - |v| z / g`` of (3.10), in m/s (``g`` from :func:`lugre_g`)."""
    return v - ca.fabs(v) * z / g


def lugre_force(v, z, zdot, sigma0, sigma1, sigma2):
    """LuGre friction force ``F_f = sigma0 z + sigma1 z' + sigma2 v`` (3.9)/(3.10), in N."""
    return sigma0 * z + sigma1 * zdot + sigma2 * v


def smooth_abs(v, k_sm):
    """Smoothed ``|v|``: ``sm(v) = (2/pi) v arctan(k_sm v)`` (6.7); tends to |v| as k_sm grows."""
    return 2.0 / ca.pi * v * ca.atan(k_sm * v)


def smooth_abs_rate(v, vdot, k_sm):
    """Time derivative of :func:`smooth_abs` along ``v' = vdot`` (6.8)."""
    kv = k_sm * v
    return 2.0 / ca.pi * (ca.atan(kv) + kv / (1.0 + kv**2)) * vdot
