"""The matrix Q of (5.128)-(5.129) and its Sylvester conditions (5.130).

Q is derived from the expression, not typed: the quadratic part of the DAB-SMC target
(5.124), ``-k1 e1^2 - k2 e2^2 + (A/M) e2 e3 - k3 s^2`` with ``s = G1 e1 + G2 e2 + e3`` (5.118),
is written over symbols ``e = (e1, e2, e3)`` and ``Q = -(1/2) d^2/de^2`` of it, so
``V3' = -e^T Q e - eta |s| - ...``.  The verifier separately checks that the derived ``V3'``
along the closed loop equals that expression (claim (5.124)).  The leading principal minors are
CasADi Functions of the gains and ``A, M`` for reuse as tuning constraints.

Minors of the derived Q are evaluated in closed form (:func:`minors_derived`): at SI-scale
gains Q's entries span 15 orders of magnitude (``k3 Gamma1^2`` against ``A/M``) and a generic
determinant cancels catastrophically — it can even get the sign of ``det Q`` wrong.  With
``a = A/M`` the closed forms are ``m1 = k1 + k3 G1^2``, ``m2 = k1 k2 + k1 k3 G2^2 + k2 k3 G1^2``
and ``m3 = k3 (k1 (k2 + a G2) - a^2 G1^2/4) - k1 a^2/4``; a test checks them against the
determinants of the Hessian-derived Q at moderate gains and in exact rational arithmetic.
"""

from __future__ import annotations

import functools

import casadi as ca

__all__ = ["Q_derived", "Q_printed", "minors", "minors_derived", "sylvester"]

_NAMES = ("k1", "k2", "k3", "Gamma1", "Gamma2", "A", "M")


def _symbols():
    return {n: ca.SX.sym(n) for n in _NAMES}


def Q_derived(k1, k2, k3, Gamma1, Gamma2, A, M):
    """Q from the Hessian of the quadratic part of (5.124)."""
    e = ca.SX.sym("e", 3)
    s = Gamma1 * e[0] + Gamma2 * e[1] + e[2]
    quad = -k1 * e[0] ** 2 - k2 * e[1] ** 2 + A / M * e[1] * e[2] - k3 * s**2
    H, _ = ca.hessian(quad, e)
    return ca.substitute(-H / 2, e, ca.DM.zeros(3))


def Q_printed(k1, k2, k3, Gamma1, Gamma2, A, M):
    """Q as printed in (5.129)."""
    return ca.blockcat([[k1 + k3 * Gamma1**2, 2 * k3 * Gamma1 * Gamma2, 2 * k3 * Gamma1],
                        [2 * k3 * Gamma1 * Gamma2, k2 + k3 * Gamma2**2, -A / M + 2 * k3 * Gamma2],
                        [2 * k3 * Gamma1, -A / M + 2 * k3 * Gamma2, k3]])


def minors(Q):
    """Leading principal minors ``[Q11, det Q[:2,:2], det Q]`` (5.130)."""
    return ca.vertcat(Q[0, 0], ca.det(Q[:2, :2]), ca.det(Q))


def minors_derived(k1, k2, k3, Gamma1, Gamma2, A, M):
    """Leading principal minors of the derived Q in closed form (no cancellation)."""
    a = A / M
    return ca.vertcat(k1 + k3 * Gamma1**2, k1 * k2 + k1 * k3 * Gamma2**2 + k2 * k3 * Gamma1**2,
                      k3 * (k1 * (k2 + a * Gamma2) - a**2 * Gamma1**2 / 4) - k1 * a**2 / 4)


@functools.cache
def sylvester(which: str = "derived") -> ca.Function:
    """``(k1, k2, k3, Gamma1, Gamma2, A, M) -> (Q, minors)`` for the derived or printed Q.

    The printed Q's minors are generic determinants (mind the cancellation at large gains)."""
    y = _symbols()
    if which == "derived":
        Q, m = Q_derived(*y.values()), minors_derived(*y.values())
    else:
        Q = Q_printed(*y.values())
        m = minors(Q)
    return ca.Function(f"sylvester_{which}", list(y.values()), [Q, m], list(_NAMES), ["Q", "minors"])
