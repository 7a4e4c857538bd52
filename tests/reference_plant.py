"""Independent plain-Python reference of the canonical plant (SPEC §1-§2), for tests and benchmarks.

Written from the SPEC equations, *not* from ``pneucas.plant``: no CasADi, scalar ``math`` on
floats, and the nozzle written as the SPEC's two-branch piecewise formula with an explicit
upstream/downstream selection (the package folds this into one smooth expression; the point
here is a second, differently-shaped implementation of the same physics).

State ``x = [x_v, P1, P2, v_p, x_p, z]``, input ``u`` in V, parameters any object with the
attribute names of :class:`pneucas.Params` (or a mapping with those keys).

Implemented equations (thesis numbers):

* valve: ``u_lim = clip(u, +-u_max)``; deadband ``u_e = 0`` if ``|u_lim| <= u_db`` else
  ``sign(u_lim)(|u_lim| - u_db)``; (2.1) ``x_v' = (k_v u_e - x_v)/tau``;
  (2.2) ``A_v = w clip(x_v, +-x_v_max)``.
* nozzle (standard isentropic, SPEC errata of (2.5)-(2.6)): with ``P_u >= P_d``,
  ``P_cr = (2/(r+1))^(r/(r-1))``; choked if ``P_d/P_u <= P_cr``:
  ``psi = C_d P_u/sqrt(T) sqrt(r/R (2/(r+1))^((r+1)/(r-1)))``; otherwise subsonic
  ``psi = C_d P_u/sqrt(T) sqrt(2r/(R(r-1)) ((P_d/P_u)^(2/r) - (P_d/P_u)^((r+1)/r)))``;
  if ``P_d > P_u``: ``psi(P_u, P_d) = -psi(P_d, P_u)``.
* (2.3)-(2.7): chamber 1 charges from ``P_s`` when ``A_v >= 0`` and exhausts to ``P_atm`` when
  ``A_v < 0``; chamber 2 the same with ``-A_v``; ``m1' = A_v psi_1``, ``m2' = -A_v psi_2``.
* (2.21) chambers, (2.22) piston, unilateral spring-damper end stops at ``+-L/2``,
  (3.10) LuGre friction.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

__all__ = ["as_params", "critical_ratio", "psi", "chamber_flows", "rhs", "outputs", "simulate",
           "u_sine", "u_dsine", "INPUTS", "OUTPUT_NAMES"]

OUTPUT_NAMES = ("F_f", "A_v", "m1_dot", "m2_dot", "V1", "V2", "F_stop", "u_lim")

_FIELDS = ("P_s", "P_atm", "M", "L", "A1", "A2", "V01", "V02", "R", "T", "r", "alpha", "C_d", "w",
           "x_v_max", "k_v", "u_db", "tau", "u_max", "sigma0", "sigma1", "sigma2", "v_s", "F_S",
           "F_C", "k_stop", "c_stop")


def as_params(params) -> SimpleNamespace:
    """Plain-float namespace of the plant parameters from a Params-like object or a mapping."""
    if isinstance(params, SimpleNamespace) and getattr(params, "_reference", False):
        return params
    get = params.__getitem__ if isinstance(params, dict) else lambda n: getattr(params, n)
    ns = SimpleNamespace(**{n: float(get(n)) for n in _FIELDS})
    ns._reference = True
    return ns


def critical_ratio(r: float) -> float:
    """``P_cr = (2/(r+1))^(r/(r-1))``: 0.5283 for r = 1.4."""
    return (2.0 / (r + 1.0)) ** (r / (r - 1.0))


def psi(P_u: float, P_d: float, p) -> float:
    """Normalized mass flux (kg/(s m^2)) from ``P_u`` to ``P_d`` (negative if the flow reverses)."""
    p = as_params(p)
    if P_d > P_u:  # reversal: the nominal downstream side is the real upstream side
        return -psi(P_d, P_u, p)
    if P_u == P_d:
        return 0.0
    r, R, T, C_d = p.r, p.R, p.T, p.C_d
    ratio = P_d / P_u
    if ratio <= critical_ratio(r):  # choked
        return C_d * P_u / math.sqrt(T) * math.sqrt(r / R * (2.0 / (r + 1.0)) ** ((r + 1.0) / (r - 1.0)))
    # subsonic
    return C_d * P_u / math.sqrt(T) * math.sqrt(
        2.0 * r / (R * (r - 1.0)) * (ratio ** (2.0 / r) - ratio ** ((r + 1.0) / r)))


def chamber_flows(A_v: float, P1: float, P2: float, p) -> tuple[float, float]:
    """``(m1', m2')`` in kg/s for orifice area ``A_v`` (signed) and chamber pressures."""
    p = as_params(p)
    if A_v >= 0.0:  # chamber 1 charges from supply, chamber 2 exhausts
        psi1 = psi(p.P_s, P1, p)
    else:
        psi1 = psi(P1, p.P_atm, p)
    if -A_v >= 0.0:  # chamber 2 charges from supply
        psi2 = psi(p.P_s, P2, p)
    else:
        psi2 = psi(P2, p.P_atm, p)
    return A_v * psi1, -A_v * psi2


def _eval(x, u, p, friction):
    x_v, P1, P2, v_p, x_p, z = (float(v) for v in x)
    # valve
    u_lim = min(max(float(u), -p.u_max), p.u_max)
    if abs(u_lim) <= p.u_db:
        u_e = 0.0
    else:
        u_e = math.copysign(abs(u_lim) - p.u_db, u_lim)
    dx_v = (p.k_v * u_e - x_v) / p.tau
    A_v = p.w * min(max(x_v, -p.x_v_max), p.x_v_max)
    # flows
    m1, m2 = chamber_flows(A_v, P1, P2, p)
    # chambers
    half = p.L / 2.0
    V1 = p.V01 + p.A1 * (half + x_p)
    V2 = p.V02 + p.A2 * (half - x_p)
    dP1 = p.alpha * p.R * p.T / V1 * m1 - p.alpha * P1 * p.A1 * v_p / V1
    dP2 = p.alpha * p.R * p.T / V2 * m2 + p.alpha * P2 * p.A2 * v_p / V2
    # end stops
    F_stop = 0.0
    d_r = x_p - half
    d_l = -half - x_p
    if d_r > 0.0:
        F_stop = -max(p.k_stop * d_r + p.c_stop * v_p, 0.0)
    elif d_l > 0.0:
        F_stop = max(p.k_stop * d_l - p.c_stop * v_p, 0.0)
    # friction
    if friction == "lugre":
        g = (p.F_C + (p.F_S - p.F_C) * math.exp(-(v_p / p.v_s) ** 2)) / p.sigma0
        dz = v_p - abs(v_p) * z / g
        F_f = p.sigma0 * z + p.sigma1 * dz + p.sigma2 * v_p
    elif friction == "none":
        dz = 0.0
        F_f = 0.0
    else:
        raise ValueError(f"friction: expected 'lugre' or 'none', got {friction!r}")
    # the rod side sees the atmosphere on the rod's cross-section A1 - A2 (SPEC §6)
    dv_p = (P1 * p.A1 - P2 * p.A2 - p.P_atm * (p.A1 - p.A2) - F_f + F_stop) / p.M
    xdot = (dx_v, dP1, dP2, dv_p, v_p, dz)
    return xdot, (F_f, A_v, m1, m2, V1, V2, F_stop, u_lim)


def rhs(x, u, params, friction: str = "lugre") -> np.ndarray:
    """State derivative ``xdot`` (6,) at state ``x`` and input ``u``."""
    return np.array(_eval(x, u, as_params(params), friction)[0])


def outputs(x, u, params, friction: str = "lugre") -> dict[str, float]:
    """``{F_f, A_v, m1_dot, m2_dot, V1, V2, F_stop, u_lim}`` at state ``x`` and input ``u``."""
    return dict(zip(OUTPUT_NAMES, _eval(x, u, as_params(params), friction)[1]))


def u_sine(t: float) -> float:
    """Open-loop input (6.1): ``1.2 sin(2 pi t)``."""
    return 1.2 * math.sin(2.0 * math.pi * t)


def u_dsine(t: float) -> float:
    """Open-loop input (6.2): ``1.2 sin(2 pi t) exp(-0.16 t)``."""
    return 1.2 * math.sin(2.0 * math.pi * t) * math.exp(-0.16 * t)


INPUTS = {"sine": u_sine, "dsine": u_dsine}


def simulate(u_of_t, params, friction: str = "lugre", duration: float = 20.0, dt: float = 1e-3,
             substeps: int = 1, x0=None) -> tuple[np.ndarray, np.ndarray]:
    """Classical fixed-step RK4 with ``u(t)`` evaluated at the stage times ``t, t+h/2, t+h``.

    Returns ``(t, X)``: ``t`` (n+1,) from 0 to ``duration`` inclusive, ``X`` (n+1, 6) with
    ``X[0] = x0`` (default: the parameters' initial state).
    """
    p = as_params(params)
    if x0 is None:
        x0 = [getattr(params, n) for n in ("x_v0", "P1_0", "P2_0", "v_p0", "x_p0", "z0")]
    n = int(round(duration / dt))
    h = dt / substeps
    X = np.empty((n + 1, 6))
    x = [float(v) for v in x0]
    X[0] = x
    for k in range(n):
        for i in range(substeps):
            t = k * dt + i * h
            k1 = _eval(x, u_of_t(t), p, friction)[0]
            xa = [a + h / 2 * b for a, b in zip(x, k1)]
            um = u_of_t(t + h / 2)
            k2 = _eval(xa, um, p, friction)[0]
            xb = [a + h / 2 * b for a, b in zip(x, k2)]
            k3 = _eval(xb, um, p, friction)[0]
            xc = [a + h * b for a, b in zip(x, k3)]
            k4 = _eval(xc, u_of_t(t + h), p, friction)[0]
            x = [a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        X[k + 1] = x
    return np.arange(n + 1) * dt, X
