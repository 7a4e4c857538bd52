"""Friction estimates the laws use: none, or the model-based feed-forward of §6.2.

Model-based feed-forward: the controller runs its own LuGre model (3.10), driven by the measured
velocity, with ``|v|`` replaced by the smooth ``sm(v)`` of (6.7) so that the feed-forward's time
derivative exists everywhere (the laws need ``F_f'``):

``z_hat' = v - sm(v) z_hat / g(v)``, ``F_hat = sigma0 z_hat + sigma1 z_hat' + sigma2 v``.

``F_hat'`` is the chain rule ``dF_hat/dv v' + dF_hat/dz_hat z_hat'`` taken by CasADi (the
``d sm/dt`` inside it is exactly (6.8)); ``v'`` is whatever acceleration the law uses.  The
model's parameters are the controller's nominal ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca

from .. import friction as fr

__all__ = ["FrictionEstimate", "no_friction", "model_friction"]


@dataclass(frozen=True)
class FrictionEstimate:
    """``F_hat`` (N), ``rate(a)`` -> ``F_hat'`` (N/s) given the acceleration ``a`` the law uses,
    and the estimator's internal state rates (name -> expression)."""

    F_hat: ca.SX
    rate: Callable
    state_rates: dict


def no_friction() -> FrictionEstimate:
    """No compensation: ``F_hat = 0``."""
    return FrictionEstimate(ca.SX(0), lambda a: ca.SX(0), {})


def model_friction(v, z_hat, p, k_sm) -> FrictionEstimate:
    """Smoothed LuGre feed-forward with internal state ``z_hat`` (m)."""
    vs, zs = ca.SX.sym("v"), ca.SX.sym("z")
    g = fr.lugre_g(vs, p.F_C, p.F_S, p.v_s, p.sigma0)
    zdot = vs - fr.smooth_abs(vs, k_sm) * zs / g  # (3.10) with |v| -> sm(v) (6.7)
    F = fr.lugre_force(vs, zs, zdot, p.sigma0, p.sigma1, p.sigma2)
    dF = ca.jacobian(F, ca.vertcat(vs, zs))
    F_v, dF_v, zdot_v = ca.substitute([F, dF, zdot], [vs, zs], [v, z_hat])
    return FrictionEstimate(F_v, lambda a: dF_v[0] * a + dF_v[1] * zdot_v, {"z_hat": zdot_v})
