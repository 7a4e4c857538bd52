"""Claims of the pressure observer (6.9)-(6.13), on one chamber.

Field: chamber-1 pressure ``P`` with the plant's law (6.11) and its estimate ``P_hat`` from
pneucas's observer (:func:`pneucas.observers.pressure_observer_rates`, (6.9)), the same
``alpha`` in both (as the proof assumes), volume ``V = V01 + A1 (L/2 + x_p)``, ``V' = A1 v_p`` (the
cap side's area, SPEC §6; chamber 2 is the same argument with ``A2``), and a
free control voltage ``u`` (any control signal) giving the observer's orifice area
``A_v = w sat(k_v u_e)`` (5.10), which the plant sees too.

The monotonicity ``(P - P_hat)(m' - m_hat') <= 0`` of Fig. 6.45 is equivalent to the mass flow
``m'(P)`` being non-increasing in the chamber pressure (mean-value theorem; ``m'`` is
continuous), which branch and bound proves as ``dm'/dP <= 0`` on ``P`` in ``[P_atm, P_s]``,
separately for charging (``A_v >= 0``) and exhausting (``A_v < 0``; ``m' = 0`` at ``A_v = 0``);
``m' = A_v psi(P)`` is linear in ``A_v`` on each side, so the largest area of each side decides
it, by branch and bound in ``P`` alone.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from ..observers import pressure_observer_rates
from ..params import symbolic
from ..plant import chamber, flow, valve
from .bnb import prove_le
from .check import Claim, Verdict

__all__ = ["observer_claims", "OBSERVER_NAMES", "monotone_verdict", "monotone_verdict_uncached"]

OBSERVER_NAMES = ("P", "P_hat", "x_p", "v_p", "u", "alpha")
MONOTONE = "(P - P_hat)(m' - m_hat') <= 0 (Fig. 6.45): the mass flow m'(P) is non-increasing in P"


def _flow(P, A_v, pn):
    return flow.chamber_mass_flow(A_v, P, pn.P_s, pn.P_atm, pn.C_d, pn.T, pn.R, pn.r)


def observer_claims():
    """``(claims, inputs)``: (6.13); inputs ``[X, p]`` with ``X`` of :data:`OBSERVER_NAMES`."""
    p, pn = symbolic()
    X = ca.SX.sym("X", len(OBSERVER_NAMES))
    P, P_hat, x_p, v_p, u, alpha = (X[i] for i in range(len(OBSERVER_NAMES)))
    V, _ = chamber.volumes(x_p, pn.V01, pn.V02, pn.A1, pn.A2, pn.L)
    A_v = valve.orifice_area(pn.k_v * valve.deadband(valve.limit_input(u, pn.u_max), pn.u_db), pn.w, pn.x_v_max)
    m, m_hat = _flow(P, A_v, pn), _flow(P_hat, A_v, pn)
    S = ca.vertcat(P, P_hat, x_p)
    S_dot = ca.vertcat(chamber.pressure_rate(P, V, pn.A1 * v_p, m, alpha, pn.R, pn.T),  # (6.11), V' = A1 v_p
                       pressure_observer_rates(P_hat, P_hat, x_p, v_p, u, pn, alpha)[0],  # (6.9), chamber 1
                       v_p)
    V_l = (P * V - P_hat * V) ** 2 / 2  # (6.10)
    V_l_dot = ca.jtimes(V_l, S, S_dot)
    claims = [
        Claim("(6.13)", "V_l' = alpha R T V (P - P_hat)(m' - m_hat')", V_l_dot,
              alpha * pn.R * pn.T * V * (P - P_hat) * (m - m_hat), (1 - alpha) * V * pn.A1 * v_p * (P - P_hat) ** 2,
              "alpha = 1 (isothermal) or a piston at rest: neglected term (1 - alpha) V V' (P - P_hat)^2, "
              "whose sign is that of -v_p for alpha > 1",
              correction="V_l' = alpha R T V (P - P_hat)(m' - m_hat') + (1 - alpha) V V' (P - P_hat)^2"),
    ]
    return claims, [X, p]


@functools.cache
def _monotone(pvec: tuple, P_range: tuple, A_range: tuple, budget: int):
    return monotone_verdict_uncached(np.array(pvec), P_range, A_range, budget)


def monotone_verdict(params, box: dict, budget: int = 20000) -> Verdict:
    """``(6.13)-monotone``: ``dm'/dP <= 0`` on ``[P_atm, P_s]`` for both flow directions
    (independent of the controller and gains: computed once per process and box)."""
    return _monotone(tuple(params.vector()), tuple(box["P"]), tuple(box["A_v"]), budget)


def monotone_verdict_uncached(pvec, P_range, A_range, budget) -> Verdict:
    """:func:`monotone_verdict` without the cache (``pvec``: parameter vector)."""
    p, pn = symbolic()
    P = ca.SX.sym("P")
    lo_P, hi_P = P_range
    evidence, methods = {}, []
    # m' = A_v psi(P) is linear in A_v on each side: the extreme areas decide each side, in P alone
    for name, A_v in (("charging", A_range[1]), ("exhausting", A_range[0])):
        dm = ca.jacobian(_flow(P, A_v, pn), P)
        out = prove_le(dm, P, [lo_P], [hi_P], ["P"], [(p, pvec)], budget=budget)
        evidence[name] = out.as_dict()
        methods.append(out.method)
    domain = {"P": [lo_P, hi_P], "A_v": list(A_range)}
    if all(m == "certificate" for m in methods):
        return Verdict("(6.13)-monotone", True, "holds", "certificate",
                       "dm'/dP <= 0 proven by branch and bound for charging and exhausting", domain, evidence=evidence,
                       statement=MONOTONE)
    if "counterexample" in methods:
        return Verdict("(6.13)-monotone", False, "does not hold", "counterexample",
                       "the mass flow increases with the chamber pressure somewhere", domain, evidence=evidence,
                       statement=MONOTONE)
    gaps = [f"{(b['lo'][0] + b['hi'][0]) / 2:.10g} (width {b['hi'][0] - b['lo'][0]:.1e})"
            for e in evidence.values() for b in e.get("open_boxes_list", [])]
    return Verdict("(6.13)-monotone", False, "undecided", "undecided",
                   "dm'/dP <= 0 proven on all of [P_atm, P_s] except tiny intervals around the pressures (Pa) " + ", ".join(gaps)
                   + ": around the switching points of the nozzle (the clip of the pressure ratio at P_cr, where "
                   "dpsi/dq = 0, and q = 1, where dpsi/dq is unbounded) the enclosure of CasADi's fmin/fmax "
                   "derivative divides by an undecided [0, 2]", domain, evidence=evidence, statement=MONOTONE)
