"""Where the design model's ``b_hat = b`` (5.16)-(5.18) holds: the law's ``psi`` floor.

The laws compute ``b`` with each nozzle flux floored at 1 % of its choked value
(:func:`pneucas.controllers.base.pneumatic_terms`), the plant does not; so ``b_hat = b`` exactly
where every selected flux is above the floor.  :func:`floor_verdict` proves by branch and bound
on which pressures that holds: the charging flux ``psi(P_s, P)`` is above the floor for
``P <= P_s - m_charge`` and the exhausting flux ``psi(P, P_atm)`` for ``P >= P_atm + m_exhaust``,
and gives the counterexample at the envelope's face.  The margins come from the file
(:func:`margins`): the floor becomes active at a distance ``d`` from ``P_s`` (charging) and from
``P_atm`` (exhausting), found by Brent's method on the floor gap; the margin is the first value of
the 1-2-5 series at or above ``1.5 d``, so that the certificate's interval stays clear of the
switching point (canonical parameters: ``d`` = 11.95 and 59.76 Pa, margins 20 and 100 Pa).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from ..params import symbolic
from ..plant import flow
from .bnb import prove_le
from .check import Verdict

__all__ = ["floor_verdict", "margins"]


def _floor_gap(P, charging: bool, pn):
    gas = (pn.C_d, pn.T, pn.R, pn.r)
    floor = 0.01 * pn.C_d * pn.P_s / ca.sqrt(pn.T) * ca.sqrt(pn.r / pn.R * (2 / (pn.r + 1)) ** ((pn.r + 1) / (pn.r - 1)))
    psi = flow.nozzle_flux(pn.P_s, P, *gas) if charging else flow.nozzle_flux(P, pn.P_atm, *gas)
    return floor - psi  # <= 0: floor inactive


def _series_125(x: float) -> float:
    """The smallest ``{1, 2, 5} 10^k`` that is ``>= x`` (``x > 0``)."""
    k = math.floor(math.log10(x))
    return next(c * 10.0**j for j in (k, k + 1) for c in (1, 2, 5) if c * 10.0**j >= x)


def margins(pvec) -> dict:
    """``{"charging": (d, margin), "exhausting": (d, margin)}`` in Pa (module docstring):
    ``d`` where the floor becomes active, as a distance from ``P_s`` or ``P_atm``."""
    p, pn = symbolic()
    P = ca.SX.sym("P")
    P_s, P_atm = float(pvec[0]), float(pvec[1])
    out = {}
    for name, charging in (("charging", True), ("exhausting", False)):
        gap = ca.Function("gap", [P, p], [_floor_gap(P, charging, pn)])
        # one sign change on [P_atm, P_s]: the gap is floor > 0 at the face (psi = 0) and < 0 at the other end
        root = brentq(lambda x: float(gap(x, pvec)), P_atm, P_s, xtol=1e-9, rtol=4 * np.finfo(float).eps)
        d = P_s - root if charging else root - P_atm
        out[name] = (d, _series_125(1.5 * d))
    return out


@functools.cache
def _verdict(pvec: tuple, P_range: tuple) -> Verdict:
    p, pn = symbolic()
    P = ca.SX.sym("P")
    lo, hi = P_range
    pv = np.array(pvec)
    P_s, P_atm = pv[0], pv[1]
    m = margins(pv)
    m_charge, m_exhaust = m["charging"][1], m["exhausting"][1]
    evidence, proven = {}, True
    for name, charging, inner in (("charging", True, (lo, min(hi, P_s - m_charge))),
                                  ("exhausting", False, (max(lo, P_atm + m_exhaust), hi))):
        gap = _floor_gap(P, charging, pn)
        full = prove_le(gap, P, [lo], [hi], ["P"], [(p, pv)])
        part = prove_le(gap, P, [inner[0]], [inner[1]], ["P"], [(p, pv)])
        evidence[name] = {"envelope": full.as_dict(), "inner": {"P": list(inner), **part.as_dict()},
                          "floor_active_within_Pa": m[name][0]}
        proven &= part.method == "certificate"
    held = all(e["envelope"]["method"] == "certificate" for e in evidence.values())
    if held:
        return Verdict("(5.17)-floor", True, "holds", "certificate", "every selected psi is above the law's floor: "
                       "b_hat = b on the whole pressure range", {"P": [lo, hi]}, evidence=evidence)
    found = [e["envelope"]["counterexample"] for e in evidence.values() if "counterexample" in e["envelope"]]
    if found:
        evidence["counterexample"] = found[0]
    return Verdict("(5.17)-floor", False, "does not hold" if found else "undecided", "counterexample" if found else "undecided",
                   "the law's psi floor (1 % of choked) is active near the supply and atmospheric pressures, where "
                   "b_hat != b and the design model P_Delta' = p + b A_v is off"
                   + (f"; b_hat = b is proven for P in [P_atm + {m_exhaust:g}, P_s - {m_charge:g}] Pa"
                      if proven else ""), {"P": [lo, hi]}, evidence=evidence)


def floor_verdict(params, box: dict) -> Verdict:
    """``(5.17)-floor`` on the envelope's pressure range (computed once per process and range)."""
    return _verdict(tuple(params.vector()), tuple(box["P"]))
