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
    "exact_decay",
    "lugre_g",
    "lugre_zdot",
    "lugre_force",
    "lugre_z_exact",
    "smooth_abs",
    "soft_abs",
    "smooth_abs_rate",
    "coulomb",
    "viscous",
    "classical",
    "stribeck_term",
    "stribeck_map",
    "karnopp",
    "dahl_rate",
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


def lugre_z_exact(v, z, g, h):
    """Bristle deflection after ``h`` s of (3.10) with ``v`` (m/s) and ``g`` (m) held, in m.

    With ``v`` frozen, ``z' = v - a z`` with ``a = |v|/g = sigma0 |v| / (sigma0 g(v))`` (1/s) is
    linear, so ``z(h) = z_ss + (z - z_ss) e^{-a h}``, ``z_ss = v/a = g sign(v)``; written as
    ``z e^{-a h} + v h phi1(a h)``, ``phi1(x) = (1 - e^{-x})/x`` (``-expm1(-x)/x``, no
    cancellation), which tends to ``z + v h`` as ``a -> 0`` (pre-sliding) without 0/0: below
    ``x = 1e-10`` ``phi1 = 1 - x/2``, whose error ``x^2/6 < 2e-21`` is below one ulp.  Exact for
    frozen ``v`` and unconditionally stable (``0 < e^{-a h} <= 1``); a pneucas scheme for the
    stiff bristle state, not the thesis's (which integrates (3.10) by RK4).
    """
    return exact_decay(z, ca.fabs(v) / g, v, h)


def exact_decay(z, a, b, h):
    """``z(h)`` of ``z' = b - a z`` with ``a >= 0`` (1/s) and ``b`` held: ``z e^{-a h} + b h phi1(a h)``,
    ``phi1(x) = -expm1(-x)/x`` and ``1 - x/2`` below ``x = 1e-10`` (no 0/0; see :func:`lugre_z_exact`)."""
    x = a * h
    phi1 = ca.if_else(x > 1e-10, -ca.expm1(-x) / ca.fmax(x, 1e-10), 1 - x / 2)
    return z * ca.exp(-x) + b * h * phi1


def smooth_abs(v, k_sm):
    """Smoothed ``|v|``: ``sm(v) = (2/pi) v arctan(k_sm v)`` (6.7); tends to |v| as k_sm grows."""
    return 2.0 / ca.pi * v * ca.atan(k_sm * v)


def soft_abs(v, width: float):
    """``|v|`` for ``width = 0``, else the smooth ``sqrt(v^2 + width^2)`` (m/s): within ``width``
    of ``|v|`` everywhere, with the continuous derivative ``v/sqrt(v^2 + width^2)`` (a pneucas
    option for DAB-SMC's friction model, not in the thesis; see :mod:`pneucas.controllers.dabsmc`)."""
    return ca.fabs(v) if width == 0 else ca.sqrt(v**2 + width**2)


def smooth_abs_rate(v, vdot, k_sm):
    """Time derivative of :func:`smooth_abs` along ``v' = vdot`` (6.8)."""
    kv = k_sm * v
    return 2.0 / ca.pi * (ca.atan(kv) + kv / (1.0 + kv**2)) * vdot


def coulomb(v, F_C):
    """Coulomb friction ``F_C sign(v)`` (4.7), in N (Fig. 3.1(a)).

    Parameters
    ----------
    v : relative velocity, m/s.
    F_C : Coulomb force level, N (``F_N mu_C`` in (4.7)).

    Notes
    -----
    Single-valued: ``sign(0) = 0`` as in (4.8).  The set-valued ``Sign`` of (4.12), which is
    ``[-F_C, F_C]`` at ``v = 0``, needs an event-driven solver (see :mod:`pneucas.chapter4`).
    """
    return F_C * ca.sign(v)


def viscous(v, sigma2):
    """Viscous friction ``sigma2 v`` (Fig. 3.3(a); the ``sigma2 v_r`` term of (3.9)), in N.

    ``v`` in m/s, ``sigma2`` (``b`` in §3.1) in N s/m.
    """
    return sigma2 * v


def classical(v, F_C, sigma2):
    """Classical model ``F_C sign(v) + sigma2 v``, in N: Coulomb (4.7) plus viscous.

    This is the sliding branch of the "classical friction model" of Fig. 3.3(b) (§3.1, not
    §3.3); the figure also carries static friction at ``v = 0``, which a single-valued map
    cannot express (see :func:`karnopp`).  ``v`` in m/s, ``F_C`` in N, ``sigma2`` in N s/m.
    """
    return coulomb(v, F_C) + viscous(v, sigma2)


def stribeck_term(v_r, F_N, mu_stribeck):
    """Stribeck reduction ``F_N mu_st v_r / (1 + mu_st |v_r|)`` (3.3), in N.

    ``v_r`` in m/s, normal force ``F_N`` in N, ``mu_stribeck`` in s/m (so ``mu_st v_r`` is
    dimensionless).
    """
    return F_N * mu_stribeck * v_r / (1.0 + mu_stribeck * ca.fabs(v_r))


def stribeck_map(v_r, F_N, mu_C, b, mu_stribeck):
    """Static friction map with Stribeck effect (3.2)-(3.3) = (4.22), in N.

    ``F_f = F_N (mu_C sign(v_r) + b v_r) - F_N mu_st v_r / (1 + mu_st |v_r|)``.

    Parameters
    ----------
    v_r : relative velocity, m/s.
    F_N : normal force, N.
    mu_C : Coulomb coefficient, dimensionless.
    b : viscous coefficient per unit normal force, s/m.
    mu_stribeck : Stribeck coefficient, s/m.

    Notes
    -----
    Single-valued at ``v_r = 0`` (value 0); (4.22) reads it with the set-valued ``Sign``.
    """
    return classical(v_r, F_N * mu_C, F_N * b) - stribeck_term(v_r, F_N, mu_stribeck)


def karnopp(v_r, F_a, F_C, F_S, v_star):
    """Karnopp stick-slip friction (3.1), in N.

    ``F_f = F_a`` if ``|F_a| <= F_S`` and ``|v_r| <= v*`` (stick); ``F_S sign(F_a)`` if
    ``|F_a| > F_S`` and ``|v_r| <= v*`` (breakaway); ``F_C sign(v_r)`` if ``|v_r| > v*`` (slip;
    the printed third branch "F_c sign" lacks its argument).

    Parameters
    ----------
    v_r : relative velocity, m/s.
    F_a : applied force (for the actuator, ``P_delta A``), N.
    F_C, F_S : Coulomb and static friction levels, N.
    v_star : half-width of the zero-velocity band, m/s.

    Notes
    -----
    Built with ``ca.if_else``: float arguments give a 1x1 ``casadi.DM`` (use ``float()``).
    """
    stick = ca.fmin(ca.fmax(F_a, -F_S), F_S)  # F_a saturated at +-F_S: branches 1 and 2
    return ca.if_else(ca.fabs(v_r) <= v_star, stick, coulomb(v_r, F_C))


def dahl_rate(v, F, sigma, F_C):
    """Dahl model in time form, ``dF/dt = sigma (1 - F/F_C sign(v)) v`` (3.5) (``a = 1``), in N/s.

    Parameters
    ----------
    v : relative velocity, m/s.
    F : current friction force, N.
    sigma : rest stiffness, N/m.
    F_C : Coulomb force level, N.
    """
    return sigma * (1.0 - F / F_C * ca.sign(v)) * v
