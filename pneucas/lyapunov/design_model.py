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
from .exact import identities
from .interval import evaluate
from .tape import Tape

__all__ = ["floor_verdict", "margins", "floor_free_range", "b_verdict"]

FLOOR = "every nozzle flux the law selects is above its floor (1 % of choked): b_hat = b"
B_LAW = "the law's b (5.17) equals the plant's, each flow direction, where the floor is inactive"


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
        evidence[name] = {"envelope": full.as_dict(), "floor_active_within_Pa": m[name][0]}
        if inner[0] <= inner[1]:
            part = prove_le(gap, P, [inner[0]], [inner[1]], ["P"], [(p, pv)])
            evidence[name]["inner"] = {"P": list(inner), **part.as_dict()}
            proven &= part.method == "certificate"
        else:  # the box lies within the margin of this face: no inner interval to prove
            evidence[name]["inner"] = {"P": None, "method": "empty"}
            proven = False
    held = all(e["envelope"]["method"] == "certificate" for e in evidence.values())
    if held:
        return Verdict("(5.17)-floor", True, "holds", "certificate", "every selected psi is above the law's floor: "
                       "b_hat = b on the whole pressure range", {"P": [lo, hi]}, evidence=evidence, statement=FLOOR)
    found = [e["envelope"]["counterexample"] for e in evidence.values() if "counterexample" in e["envelope"]]
    if found:
        evidence["counterexample"] = found[0]
    inner_lo, inner_hi = max(lo, P_atm + m_exhaust), min(hi, P_s - m_charge)
    return Verdict("(5.17)-floor", False, "does not hold" if found else "undecided", "counterexample" if found else "undecided",
                   "the law's psi floor (1 % of choked) is active near the supply and atmospheric pressures, where "
                   "b_hat != b and the design model P_Delta' = p + b A_v is off"
                   + (f"; every selected psi is proven above the floor for P in [{inner_lo:.10g}, {inner_hi:.10g}] Pa "
                      f"(P_atm + {m_exhaust:g} to P_s - {m_charge:g}: the floor is active within "
                      f"{m['exhausting'][0]:.4g} Pa of P_atm and {m['charging'][0]:.4g} Pa of P_s)" if proven else ""),
                   {"P": [lo, hi]}, evidence=evidence, statement=FLOOR)


def floor_verdict(params, box: dict) -> Verdict:
    """``(5.17)-floor`` on the envelope's pressure range (computed once per process and range)."""
    return _verdict(tuple(params.vector()), tuple(box["P"]))


def floor_free_range(params, box: dict) -> tuple[float, float]:
    """``[P_atm + m_exhaust, P_s - m_charge]`` within the box's pressure range: where every
    selected flux is above the law's floor by the margins of :func:`margins` (Pa); ``lo > hi`` if
    the box leaves no such pressure."""
    m = margins(np.array(params.vector()))
    return max(box["P"][0], params.P_atm + m["exhausting"][1]), min(box["P"][1], params.P_s - m["charging"][1])


@functools.cache
def _floor_partition(pvec: tuple, lo: float, hi: float, max_pieces: int = 4096) -> np.ndarray | None:
    """Break points ``lo = t0 < t1 < ... = hi`` (Pa) such that on each piece the interval
    enclosure of both nozzle fluxes of one chamber pressure ``P`` — charging ``psi(P_s, P)`` and
    exhausting ``psi(P, P_atm)`` — lies above the law's floor (bisection; None past
    ``max_pieces``; computed once per process and range)."""
    p, pn = symbolic()
    P = ca.SX.sym("P")
    gaps = ca.vertcat(_floor_gap(P, True, pn), _floor_gap(P, False, pn))
    tape = Tape(ca.Function("gaps", [P, p], [gaps]))
    done, todo = [], [(lo, hi)]
    while todo:
        if len(done) + len(todo) > max_pieces:
            return None
        a = np.array([[t[0] for t in todo]])
        b = np.array([[t[1] for t in todo]])
        pv = np.repeat(np.asarray(pvec, float).reshape(-1, 1), a.shape[1], axis=1)
        enc = evaluate(tape, [a, pv], [b, pv])
        ok = (enc[0][1] < 0) & (enc[1][1] < 0)  # floor - psi < 0: the fmax keeps psi
        nxt = []
        for j, (u, v) in enumerate(todo):
            if ok[j]:
                done.append((u, v))
            else:
                m = u / 2 + v / 2
                if not u < m < v:
                    return None
                nxt += [(u, m), (m, v)]
        todo = nxt
    return np.array(sorted({t for piece in done for t in piece}))


def b_verdict(f, st, params, box: dict) -> Verdict:
    """``(5.18)-b``: the law's ``b`` (5.17) equals the plant's, for each flow direction, where the
    law's floor is inactive: ``P1, P2`` in :func:`floor_free_range`, the other coordinates on the
    envelope.  Decided as an identity on the union of boxes (:class:`~pneucas.lyapunov.exact.OnBox`)
    whose pressure pieces keep every flux above the floor (:func:`_floor_partition`), so the
    floor's ``fmax`` is decided; else a proven counterexample (interval enclosure of the
    residual excluding 0) refutes it.  ``params``: the design model (the law's floor); the check
    is its own claim because (5.18) as a whole is refuted by the floor near ``P_atm``, ``P_s``."""
    from .check import search

    lo, hi = floor_free_range(params, box)
    domain = {"P1": [lo, hi], "P2": [lo, hi]}
    if not lo < hi:
        return Verdict("(5.18)-b", False, "undecided", "undecided", "the box leaves no pressure where the law's "
                       "floor is inactive", domain, statement=B_LAW)
    residual = ca.vertcat(*(a - b for a, b in zip(f.signals["b_law"], f.signals["b_plant"])))
    cuts = _floor_partition(tuple(params.vector()), lo, hi)
    if cuts is not None:
        pieces = list(zip(cuts[:-1], cuts[1:]))
        grid = [(u1, v1, u2, v2) for u1, v1 in pieces for u2, v2 in pieces]
        env = {n: (np.full(len(grid), st.box[n][0]), np.full(len(grid), st.box[n][1])) for n in st.names}
        env["P1"] = (np.array([g[0] for g in grid]), np.array([g[1] for g in grid]))
        env["P2"] = (np.array([g[2] for g in grid]), np.array([g[3] for g in grid]))
        bounds = {i: (np.array([env[k][0] for k in _names_of(st, i)]), np.array([env[k][1] for k in _names_of(st, i)]))
                  for i in st.free()}
        res = identities(residual, st.inputs, st.fixed, seed=st.seed, box=bounds)
        if all(r.zero for r in res):
            return Verdict("(5.18)-b", True, "holds", "identity",
                           f"the law's b equals the plant's for both flow directions on P1, P2 in [{lo:.10g}, {hi:.10g}] Pa"
                           f": exact identity with the floor decided inactive on {len(grid)} boxes "
                           f"({len(pieces)} pressure pieces each); {res[0].describe()}", domain,
                           evidence={"pressure_pieces": len(pieces), "identity": {"points": res[0].points,
                                                                               "error_probability_bound": max(r.bound for r in res)}},
                           statement=B_LAW)
    sub = type(st)(st.inputs, st.fixed, st.names, {**st.box, "P1": (lo, hi), "P2": (lo, hi)}, st.samples, st.starts,
                   st.seed)
    for j, part in enumerate(("A_v > 0", "A_v < 0")):
        found = search(residual[j], sub, relative_to=ca.fabs(f.signals["b_plant"][j]), two_sided=True)
        if found is not None:
            return Verdict("(5.18)-b", False, "does not hold", "counterexample",
                           f"the law's b differs from the plant's for {part} where the floor is inactive", domain,
                           evidence={"counterexample": found}, statement=B_LAW)
    return Verdict("(5.18)-b", False, "undecided", "undecided", "not an identity where the floor is decided "
                   "inactive, and no proven counterexample", domain, statement=B_LAW)


def _names_of(st, i):
    """The coordinate names of free input ``i`` of the setting (its entries, in order)."""
    start = sum(st.inputs[j].numel() for j in st.free() if j < i)
    return st.names[start:start + st.inputs[i].numel()]
