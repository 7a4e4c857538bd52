"""Deciding printed claims soundly: exact identities, proven counterexamples, never sampling.

A :class:`Claim` pairs an expression CasADi derived (a Lyapunov derivative along the field, an
error dynamics, a law solved from its target) with what the thesis prints.  :func:`decide`:

- ``kind="eq"`` (an identity): ``derived - printed`` is tested for vanishing identically in
  exact rational arithmetic (:func:`~pneucas.lyapunov.exact.is_identity`, atoms for every
  non-polynomial piece, a stated Schwartz-Zippel bound) at the configuration's gains and
  parameters — method ``identity``.  If it is not zero and the claim names a ``neglected``
  term, ``derived - printed - neglected`` is tested the same way: "holds under assumption"
  means the residual *is* the named term, exactly.  Otherwise the envelope is searched for a
  point where the interval enclosure of the residual excludes 0 — a ``counterexample``, proven
  in floating point with outward rounding; if none is found, ``undecided``;
- ``kind="le"`` (``derived <= printed``, after subtracting ``neglected`` if named): if the claim
  carries a form ``bnb`` over its own coordinates, branch and bound
  (:func:`~pneucas.lyapunov.bnb.prove_le`) gives a ``certificate``, a proven ``counterexample``
  or ``undecided``; otherwise the envelope is searched for a proven counterexample, else
  ``undecided``.

No floating-point tolerance enters any "holds".  The search (:func:`search`) samples the
envelope (each coordinate at a face with probability 0.1, so thin regions at ``P_atm``, ``P_s``
or the velocity bound are visited) and refines the best points with IPOPT; it only proposes
points, the interval enclosure decides.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .bnb import prove_le
from .exact import is_identity
from .interval import evaluate
from .tape import Tape, UnsupportedOp

__all__ = ["Claim", "Setting", "Verdict", "decide", "search"]


@dataclass(frozen=True)
class Claim:
    """A printed claim and the expression CasADi derived for it (see module docstring).

    ``bnb``: optional ``(expr, x, names, lo, hi)`` — a form of ``derived - printed`` over its
    own variables ``x`` (e.g. with ``s`` lifted to a free coordinate) for a certificate.
    """

    id: str
    statement: str
    derived: ca.SX
    printed: ca.SX
    neglected: ca.SX | None = None
    assumption: str = ""
    correction: str = ""
    kind: str = "eq"
    bnb: tuple | None = None


@dataclass(frozen=True)
class Setting:
    """Where claims are decided: the symbol vectors ``inputs``, which of them are ``fixed``
    (index -> values: gains, parameters), the coordinate names of the free ones and the
    envelope ``box`` (name -> (lo, hi))."""

    inputs: list
    fixed: dict
    names: list
    box: dict
    samples: int = 4000
    starts: int = 4
    seed: int = 0

    def free(self):
        return [i for i in range(len(self.inputs)) if i not in self.fixed]

    def domain(self) -> dict:
        return {n: [float(self.box[n][0]), float(self.box[n][1])] for n in self.names}


@dataclass
class Verdict:
    """The decision on one claim (JSON via :meth:`as_dict`)."""

    id: str
    holds: bool
    verdict: str
    method: str
    detail: str
    domain: object
    assumption: str = ""
    evidence: dict = field(default_factory=dict)
    statement: str = ""  # what is claimed, in the thesis's notation

    def as_dict(self) -> dict:
        return {"id": self.id, "statement": self.statement, "holds": self.holds, "verdict": self.verdict,
                "method": self.method, "domain": self.domain, "assumption": self.assumption, "detail": self.detail,
                **self.evidence}


ALL_STATES = "all states (rational identity in the free symbols, at the given gains and parameters)"


def _identity(expr, st: Setting, seed):
    return is_identity(expr, st.inputs, st.fixed, seed=seed)


def decide(claim: Claim, st: Setting) -> Verdict:
    """Decide ``claim`` in setting ``st`` (see module docstring); a claim whose expressions
    divide by a term that vanishes identically at these gains is ``undecided``, saying so."""
    try:
        return replace(_decide(claim, st), statement=claim.statement)
    except ZeroDivisionError:
        why = "the claim divides by a term that vanishes identically at these gains (e.g. a zero gain in a denominator)"
    except UnsupportedOp as exc:
        why = str(exc)
    return Verdict(claim.id, False, "undecided", "undecided", why, ALL_STATES, claim.assumption,
                   statement=claim.statement)


def _decide(claim: Claim, st: Setting) -> Verdict:
    if claim.kind == "le":
        return _decide_le(claim, st)
    r0 = claim.derived - claim.printed
    res = _identity(r0, st, st.seed)
    if res.zero:
        vac = _identity(claim.derived, st, st.seed + 1).zero and _identity(claim.printed, st, st.seed + 2).zero
        detail = ("both sides vanish identically at these gains (vacuous); " if vac else "") + res.describe()
        return Verdict(claim.id, True, "holds identically", "identity", detail, ALL_STATES,
                       evidence={"identity": _evidence(res), "vacuous": vac})
    if claim.neglected is not None:
        res_n = _identity(r0 - claim.neglected, st, st.seed + 3)
        if res_n.zero:
            return Verdict(claim.id, True, "holds under assumption", "identity",
                           f"the residual is exactly the neglected term; {res_n.describe()}", ALL_STATES,
                           claim.assumption, {"identity": _evidence(res_n)})
    target = r0 if claim.neglected is None else r0 - claim.neglected
    scale = ca.fabs(claim.derived) + ca.fabs(claim.printed) + (0 if claim.neglected is None else ca.fabs(claim.neglected))
    found = search(target, st, relative_to=scale, two_sided=True)
    why = (f"not an identity (exact test: residual {res.nonzero_value:.3g} at a random rational point, "
           "atoms as unknowns)")
    if claim.neglected is not None:
        why += " and the residual is not the neglected term"
    return _refuted(claim, st, found, why)


def _decide_le(claim: Claim, st: Setting) -> Verdict:
    if claim.bnb is None:
        viol = claim.derived - claim.printed - (0 if claim.neglected is None else claim.neglected)
        return _refuted(claim, st, search(viol, st), "violated")
    expr, x, names, lo, hi = claim.bnb
    fixed = [(st.inputs[i], st.fixed[i]) for i in sorted(st.fixed)]
    out = prove_le(expr, x, lo, hi, names, fixed)
    domain = {n: [float(a), float(b)] for n, a, b in zip(names, lo, hi)}
    if out.method == "certificate":
        return Verdict(claim.id, True, "holds under assumption" if claim.neglected is not None else "holds",
                       "certificate", f"branch and bound: proven on {len(out.boxes)} boxes ({out.n_boxes} evaluated)",
                       domain, claim.assumption, out.as_dict())
    if out.method == "counterexample":
        return Verdict(claim.id, False, "does not hold", "counterexample", claim.correction or "violated",
                       domain, claim.assumption, out.as_dict())
    return Verdict(claim.id, False, "undecided", "undecided", f"branch and bound: budget of {out.n_boxes} boxes "
                   "exhausted", domain, claim.assumption, out.as_dict())


def _refuted(claim, st, found, why):
    if found is None:
        return Verdict(claim.id, False, "undecided", "undecided",
                       f"{why}; no proven counterexample found in the envelope ({st.samples} samples, "
                       f"{st.starts} IPOPT starts); {claim.correction}".rstrip("; "), st.domain(), claim.assumption)
    return Verdict(claim.id, False, "does not hold", "counterexample", claim.correction or why, st.domain(),
                   claim.assumption, {"counterexample": found})


def _evidence(res):
    return {"points": res.points, "degree_bound": res.degree, "atoms": res.atoms, "error_probability_bound": res.bound}


def _sample(st: Setting, n: int, rng) -> np.ndarray:
    lo = np.array([st.box[k][0] for k in st.names], float)
    hi = np.array([st.box[k][1] for k in st.names], float)
    X = lo[:, None] + (hi - lo)[:, None] * rng.random((len(st.names), n))
    face = rng.random(X.shape) < 0.1
    X = np.where(face, np.where(rng.random(X.shape) < 0.5, lo[:, None], hi[:, None]), X)
    return X


def search(expr: ca.SX, st: Setting, relative_to=None, two_sided: bool = False, confirm: int = 32) -> dict | None:
    """A point of the envelope where ``expr > 0`` (``two_sided``: ``expr != 0``), proven by its
    interval enclosure, or None.  Candidates: random samples ranked by ``expr`` (or by
    ``|expr| / relative_to``), then IPOPT from the best ``st.starts``."""
    free = st.free()
    x = ca.vertcat(*[st.inputs[i] for i in free])
    fixed = [st.fixed[i] for i in sorted(st.fixed)]
    syms = [x] + [st.inputs[i] for i in sorted(st.fixed)]
    score = ca.fabs(expr) / (relative_to + 1e-300) if two_sided else expr
    f = ca.Function("score", syms, [score, expr])
    rng = np.random.default_rng(st.seed)
    X = _sample(st, st.samples, rng)
    with np.errstate(all="ignore"):
        sc, _ = (np.asarray(v).ravel() for v in f.map(X.shape[1])(X, *[np.asarray(v)[:, None] for v in fixed]))
    sc = np.where(np.isfinite(sc), sc, -np.inf)
    order = np.argsort(-sc)
    cands = [X[:, k] for k in order[:confirm] if np.isfinite(sc[k])]
    if not two_sided:
        cands += _ipopt(f, X, order[: st.starts], st, fixed)
    if not cands:
        return None
    C = np.column_stack(cands)
    tape = Tape(ca.Function("residual", syms, [expr]))
    cols = [C] + [np.repeat(np.asarray(v, float).reshape(-1, 1), C.shape[1], axis=1) for v in fixed]
    try:
        lo, hi = evaluate(tape, cols, cols)[0]
    except UnsupportedOp:
        return None
    good = (lo > 0) | ((hi < 0) if two_sided else False)
    if not good.any():
        return None
    k = int(np.flatnonzero(good)[np.argmax(np.abs(lo[good]))])
    pt = C[:, k]
    value = float(f(pt, *fixed)[1])
    return {"point": dict(zip(st.names, map(float, pt))), "value": value, "enclosure": [float(lo[k]), float(hi[k])]}


def _ipopt(f, X, starts, st, fixed, passes: int = 3) -> list:
    """Local maxima of the score from the given sample columns: IPOPT on the box scaled to
    [0, 1], repeated ``passes`` times with the objective rescaled by the value reached (a
    maximum near 0 is otherwise below IPOPT's tolerance)."""
    lo = np.array([st.box[k][0] for k in st.names], float)
    hi = np.array([st.box[k][1] for k in st.names], float)
    xs, scale = ca.SX.sym("xs", len(st.names)), ca.SX.sym("scale")
    val = f(lo + (hi - lo) * xs, *fixed)[0]
    solver = ca.nlpsol("falsify", "ipopt", {"x": xs, "p": scale, "f": -val / scale},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 60,
                        "ipopt.hessian_approximation": "limited-memory"})
    value = ca.Function("value", [xs], [val])
    out = []
    for k in starts:
        x = (X[:, k] - lo) / np.where(hi > lo, hi - lo, 1.0)
        for _ in range(passes):
            v = abs(float(value(x)))
            if not np.isfinite(v):
                break
            x = np.clip(np.asarray(solver(x0=x, p=max(v, 1e-300), lbx=0, ubx=1)["x"]).ravel(), 0, 1)
        out.append(lo + (hi - lo) * x)
    return out
