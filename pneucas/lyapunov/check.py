"""Deciding printed claims: symbolic reduction, then dense random evaluation in a physical box.

A :class:`Claim` pairs an expression CasADi derived (a Lyapunov derivative along the field, an
error dynamics, a law solved from its target) with what the thesis prints.  :func:`decide`
tries ``simplify(derived - printed) == 0`` first; otherwise it evaluates both at ``n`` random
points of :data:`BOX` (and of the given gains and canonical parameters) and reports the largest
absolute and relative residual.  Verdicts:

- ``holds identically`` — residual zero symbolically, or below ``rtol`` relative at every point;
- ``holds under assumption`` — the residual equals the claim's ``neglected`` term (what the
  named assumption drops) to ``rtol``;
- ``does not hold`` — with the corrected expression in ``detail``.

Inequality claims (``kind="le"``) hold when ``derived <= printed`` at every point.

The box (SI units) covers the canonical operating range: pressures 150-450 kPa (inside
``(P_atm, P_s)``), ``|x_p| <= 0.2`` m, ``|v_p| <= 0.5`` m/s, bristle states and their estimates
within ``|z| <= F_S/sigma0``, friction-parameter estimates within +-50 % of nominal, reference
``|x_d| <= 0.2`` m, ``|x_d'| <= 0.2`` m/s, ``|x_d''| <= 1`` m/s^2, ``|x_d'''| <= 5`` m/s^3,
``|x_d''''| <= 20`` m/s^4.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import Params

__all__ = ["Claim", "Verdict", "decide", "BOX", "sample"]

_P = Params.canonical()
_ZMAX = _P.F_S / _P.sigma0
BOX = {
    "P1": (1.5e5, 4.5e5), "P2": (1.5e5, 4.5e5), "v_p": (-0.5, 0.5), "x_p": (-0.2, 0.2),
    "z": (-_ZMAX, _ZMAX), "z_hat": (-_ZMAX, _ZMAX), "z0_hat": (-_ZMAX, _ZMAX), "z1_hat": (-_ZMAX, _ZMAX),
    "sigma0_hat": (0.5 * _P.sigma0, 1.5 * _P.sigma0), "sigma1_hat": (0.5 * _P.sigma1, 1.5 * _P.sigma1),
    "sigma12_hat": (0.5 * (_P.sigma1 + _P.sigma2), 1.5 * (_P.sigma1 + _P.sigma2)),
    "x_d": (-0.2, 0.2), "xd1": (-0.2, 0.2), "xd2": (-1.0, 1.0), "xd3": (-5.0, 5.0), "xd4": (-20.0, 20.0),
    "P_hat": (1.5e5, 4.5e5), "P": (1.5e5, 4.5e5), "A_v": (-2.5e-5, 2.5e-5),
}


@dataclass(frozen=True)
class Claim:
    """A printed claim and the expression CasADi derived for it (see module docstring)."""

    id: str
    statement: str
    derived: ca.SX
    printed: ca.SX
    neglected: ca.SX | None = None
    assumption: str = ""
    correction: str = ""
    kind: str = "eq"


@dataclass(frozen=True)
class Verdict:
    """The decision on one claim; ``holds`` is True for both "holds" verdicts."""

    id: str
    verdict: str
    holds: bool
    detail: str
    max_abs: float
    max_rel: float
    points: int

    def as_dict(self) -> dict:
        return {"id": self.id, "holds": self.holds, "verdict": self.verdict, "detail": self.detail,
                "max_abs_residual": self.max_abs, "max_rel_residual": self.max_rel, "points": self.points}


def sample(names, n: int, seed: int = 0) -> np.ndarray:
    """``n`` uniform random points of :data:`BOX` for the named coordinates, shape (len, n)."""
    rng = np.random.default_rng(seed)
    lo = np.array([BOX[k][0] for k in names])
    hi = np.array([BOX[k][1] for k in names])
    return lo[:, None] + (hi - lo)[:, None] * rng.random((len(names), n))


def decide(claim: Claim, inputs: list, values: list, rtol: float = 1e-8) -> Verdict:
    """Decide ``claim`` given its free symbols ``inputs`` and numeric ``values`` (one array per
    input: columns are points, a single column is broadcast)."""
    residual = claim.derived - claim.printed
    if claim.kind == "eq" and ca.simplify(residual).is_zero():
        return Verdict(claim.id, "holds identically", True, "residual simplifies to 0 symbolically", 0.0, 0.0, 0)
    neglected = claim.neglected if claim.neglected is not None else ca.SX(0)
    f = ca.Function("claim", inputs, [claim.derived, claim.printed, neglected])
    n = max(np.shape(v)[1] if np.ndim(v) == 2 else 1 for v in values)
    d, pr, ng = (np.asarray(x).ravel() for x in f.map(n)(*values))
    scale = np.abs(d) + np.abs(pr) + 1e-300
    if claim.kind == "le":
        viol = d - pr
        bad = viol > rtol * scale
        worst = float(np.max(viol))
        if not bad.any():
            return Verdict(claim.id, "holds identically", True, f"derived <= printed at all {n} points", max(worst, 0.0), 0.0, n)
        bad_ng = (d - ng - pr) > rtol * scale
        if claim.neglected is not None and not bad_ng.any():
            return Verdict(claim.id, "holds under assumption", True, claim.assumption, worst, float(np.max(viol / scale)), n)
        return Verdict(claim.id, "does not hold", False,
                       f"violated at {int(bad.sum())}/{n} points; {claim.correction}", worst, float(np.max(viol / scale)), n)
    r = np.abs(d - pr)
    max_abs, max_rel = float(r.max()), float((r / scale).max())
    if max_rel <= rtol:
        return Verdict(claim.id, "holds identically", True, f"max relative residual {max_rel:.1e} at {n} points", max_abs, max_rel, n)
    if claim.neglected is not None:
        r2 = np.abs(d - pr - ng) / (scale + np.abs(ng))
        if r2.max() <= rtol:
            return Verdict(claim.id, "holds under assumption", True,
                           f"{claim.assumption}; the residual equals the neglected term to {r2.max():.1e} "
                           f"(neglected term up to {np.abs(ng).max():.3g} in the box)", max_abs, max_rel, n)
    return Verdict(claim.id, "does not hold", False, claim.correction or "residual is not zero", max_abs, max_rel, n)
