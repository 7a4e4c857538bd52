"""DAB-SMC closed loop in plain Python/NumPy, for bench/bench_codegen.py.

The same equations as pneucas (thesis (5.131)-(5.134) as derived in
``pneucas.controllers.dabsmc``, the valve command of ``pneucas.controllers.base``, the ramp (6.6)
with the corrected polynomial), written without CasADi: the plant is ``tests/reference_plant.py``,
the reference's derivatives are written out by hand.  Sampling as in ``pneucas.closedloop``: at
each sample the law gives ``u_k``; plant and internal states are advanced together by one RK4
step with ``u_k`` and the measurements held.

``rhs(X, hold)`` is also the right-hand side that ``scipy.integrate.solve_ivp`` integrates.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import reference_plant as ref  # noqa: E402

RAMP = ((0.0, 0.1), (4.0, -0.05), (8.0, -0.025), (12.0, -0.0125), (16.0, -0.0125))


def reference(t: float) -> tuple[float, float, float, float]:
    """Ramp (6.6): ``x_d`` and its first three time derivatives."""
    out = [0.0, 0.0, 0.0, 0.0]
    for tau, height in RAMP:
        s = (t - tau) / 2.0
        k = height / 0.1
        if s >= 1.0:
            out[0] += k * 0.1
        elif s > 0.0:
            s2, s3 = s * s, s * s * s
            out[0] += k * 0.1 * (35 * s3 * s - 84 * s3 * s2 + 70 * s3 * s3 - 20 * s3 * s3 * s)
            out[1] += k * 0.1 * (140 * s3 - 420 * s3 * s + 420 * s3 * s2 - 140 * s3 * s3) / 2.0
            out[2] += k * 0.1 * (420 * s2 - 1680 * s3 + 2100 * s3 * s - 840 * s3 * s2) / 4.0
            out[3] += k * 0.1 * (840 * s - 5040 * s2 + 8400 * s3 - 4200 * s3 * s) / 8.0
    return tuple(out)


class DabsmcLoop:
    """Plant + DAB-SMC with parameters ``p`` (plant and nominal model alike) and gains ``g``."""

    def __init__(self, params, gains: dict, adaptive: bool = True, acceleration: str = "observer"):
        self.p = ref.as_params(params)
        self.g = dict(gains)
        self.adaptive, self.observer = adaptive, acceleration == "observer"
        p = self.p
        self.floor = 0.01 * p.C_d * p.P_s / math.sqrt(p.T) * math.sqrt(p.r / p.R * (2 / (p.r + 1)) ** ((p.r + 1) / (p.r - 1)))
        self.x0 = np.array([params.x_v0, params.P1_0, params.P2_0, params.v_p0, params.x_p0, params.z0]
                           + ([0.0, 0.0, params.sigma0, params.sigma1, params.sigma1 + params.sigma2] if adaptive else []))

    def law(self, xi, m):
        """``(u, xi_dot)`` for internal state ``xi`` and measurements ``m = (x_p, v, a_p, P1, P2, xd...)``."""
        p, g = self.p, self.g
        x_p, v, a_p, P1, P2, x_d, xd1, xd2, xd3 = m
        e1, e1_d = x_p - x_d, v - xd1
        e2 = e1_d + g["k1"] * e1
        rates = []
        F_hat = 0.0
        if self.adaptive:
            z0, z1, s0, s1, s12 = xi
            gv = (p.F_C + (p.F_S - p.F_C) * math.exp(-(v / p.v_s) ** 2)) / p.sigma0
            w = abs(v) / gv
            F_hat = s0 * z0 - s1 * w * z1 + s12 * v
            rates = [v - e2 / p.M - w * z0, v + e2 / p.M * w - w * z1, -e2 * z0 / (g["gamma0"] * p.M),
                     e2 * w * z1 / (g["gamma1"] * p.M), -e2 * v / (g["gamma12"] * p.M)]
        alpha2 = (p.M * (xd2 - e1 - g["k1"] * e1_d - g["k2"] * e2) + F_hat) / p.A
        s = g["Gamma1"] * e1 + g["Gamma2"] * e2 + (P1 - P2) - alpha2
        lead = g["Gamma2"] + p.M / p.A * (g["k1"] + g["k2"])
        a = ((P1 - P2) * p.A - F_hat) / p.M + g["Gamma3"] / lead * s if self.observer else a_p
        V1, V2 = p.V01 + p.A * (p.L / 2 + x_p), p.V02 + p.A * (p.L / 2 - x_p)
        p_hat = -p.r * p.A * v * (P1 / V1 + P2 / V2)
        sign = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
        N = (-g["k3"] * s - g["eta"] * sign - p_hat - g["Gamma1"] * e1_d - g["Gamma2"] * (a - xd2 + g["k1"] * e1_d)
             + p.M / p.A * (xd3 - e1_d - g["k1"] * (a - xd2) - g["k2"] * (a - xd2 + g["k1"] * e1_d)))
        psi = lambda P_u, P_d: max(ref.psi(P_u, P_d, p), self.floor)  # noqa: E731
        rRT = p.r * p.R * p.T
        if N >= 0:
            b = rRT * (psi(p.P_s, P1) / V1 + psi(P2, p.P_atm) / V2)
        else:
            b = rRT * (psi(P1, p.P_atm) / V1 + psi(p.P_s, P2) / V2)
        u = min(max(N / b / (p.w * p.k_v), -p.u_max), p.u_max)
        return u, rates

    def measure(self, X, t):
        a_p = ref.rhs(X[:6], 0.0, self.p)[3]
        return (X[4], X[3], a_p, X[1], X[2]) + reference(t)

    def rhs(self, X, hold):
        """Closed-loop ``X'`` with ``hold = (u_k, m_k)`` held over the sample."""
        u, m = hold
        dx = ref.rhs(X[:6], u, self.p)
        if not self.adaptive:
            return dx
        return np.concatenate([dx, self.law(X[6:], m)[1]])

    def simulate(self, duration: float = 20.0, dt: float = 1e-3):
        """RK4 at the sample period: ``(t, X, u)``."""
        n = int(round(duration / dt))
        X = np.empty((n + 1, self.x0.size))
        U = np.empty(n + 1)
        X[0] = self.x0
        for k in range(n + 1):
            t = k * dt
            m = self.measure(X[k], t)
            U[k] = u = self.law(X[k, 6:], m)[0]
            if k == n:
                break
            x, hold = X[k], (u, m)
            k1 = self.rhs(x, hold)
            k2 = self.rhs(x + dt / 2 * k1, hold)
            k3 = self.rhs(x + dt / 2 * k2, hold)
            k4 = self.rhs(x + dt * k3, hold)
            X[k + 1] = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.arange(n + 1) * dt, X, U

    def simulate_solve_ivp(self, duration: float = 20.0, dt: float = 1e-3, rtol: float = 1e-8, atol=None):
        """The same sampled loop, the continuous part integrated by ``solve_ivp`` (RK45) per sample."""
        from scipy.integrate import solve_ivp

        n = int(round(duration / dt))
        X = np.empty((n + 1, self.x0.size))
        X[0] = self.x0
        atol = np.array([1e-12, 1e-3, 1e-3, 1e-9, 1e-12, 1e-12] + [1e-12, 1e-12, 1e-6, 1e-6, 1e-6][:self.x0.size - 6]) \
            if atol is None else atol
        for k in range(n):
            t = k * dt
            m = self.measure(X[k], t)
            hold = (self.law(X[k, 6:], m)[0], m)
            sol = solve_ivp(lambda _t, x: self.rhs(x, hold), (t, t + dt), X[k], method="RK45", rtol=rtol, atol=atol)
            X[k + 1] = sol.y[:, -1]
        return np.arange(n + 1) * dt, X
