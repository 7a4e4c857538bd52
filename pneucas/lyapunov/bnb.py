"""Branch and bound over boxes: prove ``f <= c`` on a box, or find a point where ``f > c``.

The box is bisected along its relatively widest free coordinate until, on every piece, the
interval enclosure (:mod:`pneucas.lyapunov.interval`) of ``f`` has upper bound ``<= c``: the
pieces and their proven bounds are the *certificate*.  Each undecided piece's centre is
evaluated as a point interval; a lower bound ``> c`` there is a *counterexample* (proven, not
just sampled), and so is a uniform random point of the piece.  If the box budget runs out
first, the answer is *undecided*.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .interval import evaluate
from .tape import Tape

__all__ = ["Outcome", "prove_le", "point_enclosure"]


@dataclass
class Outcome:
    """``method``: "certificate", "counterexample" or "undecided"; ``boxes``: proven pieces
    ``(lo, hi, bound)`` over ``names``; ``point``/``enclosure``/``value``: the counterexample,
    its interval enclosure and its floating-point value; ``n_boxes``: boxes evaluated."""

    method: str
    names: list
    n_boxes: int
    boxes: list = field(default_factory=list)
    point: dict | None = None
    enclosure: tuple | None = None
    value: float | None = None
    worst_bound: float | None = None
    open_boxes: list = field(default_factory=list)

    def as_dict(self) -> dict:
        d = {"method": self.method, "boxes_evaluated": self.n_boxes}
        if self.method == "certificate":
            d["certificate"] = {"variables": list(self.names), "bound": "f <= c on each box",
                                "boxes": [{"lo": lo, "hi": hi, "sup_f": b} for lo, hi, b in self.boxes]}
        if self.point is not None:
            d["counterexample"] = {"point": self.point, "value": self.value, "enclosure": list(self.enclosure)}
        if self.method == "undecided":
            d["proven_boxes"] = len(self.boxes)
            d["open_boxes"] = len(self.open_boxes)
            d["open_boxes_list"] = [{"lo": lo, "hi": hi} for lo, hi in _merge(self.open_boxes)][:20]
            if self.worst_bound is not None:
                d["largest_upper_bound_left"] = self.worst_bound
        return d


def _merge(boxes):
    """Open boxes, touching ones merged along the first coordinate (1-D pieces become intervals)."""
    out = []
    for lo, hi in sorted(boxes):
        if out and out[-1][1][0] >= lo[0] and out[-1][0][1:] == lo[1:] and out[-1][1][1:] == hi[1:]:
            out[-1] = (out[-1][0], [max(out[-1][1][0], hi[0])] + hi[1:])
        else:
            out.append((lo, hi))
    return out


def _tape(expr, inputs):
    return Tape(ca.Function("bnb", inputs, [expr]))


def point_enclosure(tape: Tape, point: list) -> tuple[float, float]:
    """Interval enclosure of the (single) output at one point (``point[i]``: input values)."""
    cols = [np.asarray(v, float).reshape(-1, 1) for v in point]
    lo, hi = evaluate(tape, cols, cols)[0]
    return float(lo[0]), float(hi[0])


def prove_le(expr: ca.SX, x: ca.SX, lo, hi, names, fixed: list = (), c: float = 0.0,
             budget: int = 20000, min_width: float = 1e-12) -> Outcome:
    """Prove ``expr <= c`` for ``x`` in ``[lo, hi]``; ``fixed``: ``(symbols, values)`` pairs
    held at points (gains, parameters: exact point intervals of the given floats).  Pieces
    narrower than ``min_width`` (relative to the box) in every free coordinate are not split
    further: they stay open (the answer is then "undecided", with the open pieces listed).
    Raises ValueError for an inverted box (``lo > hi`` or NaN in a coordinate)."""
    lo0, hi0 = np.asarray(lo, float).reshape(-1, 1), np.asarray(hi, float).reshape(-1, 1)
    bad = [n for n, a, b in zip(names, lo0.ravel(), hi0.ravel()) if not a <= b]
    if bad:
        raise ValueError(f"prove_le: {bad[0]} must be an interval [lo, hi] with lo <= hi")
    tape = _tape(expr, [x] + [s for s, _ in fixed])
    fixed_vals = [np.asarray(v, float).reshape(-1, 1) for _, v in fixed]
    width0 = np.where(hi0 > lo0, hi0 - lo0, 1.0)
    f_float = ca.Function("f", [x] + [s for s, _ in fixed], [expr])
    active_lo, active_hi = lo0, hi0
    proven, stuck, n, worst = [], [], 0, None
    rng = np.random.default_rng(0)
    while active_lo.shape[1]:
        k = active_lo.shape[1]
        if n + k > budget:
            open_boxes = stuck + [(active_lo[:, j].tolist(), active_hi[:, j].tolist()) for j in range(k)]
            return Outcome("undecided", list(names), n, boxes=proven, worst_bound=worst, open_boxes=open_boxes)
        n += k
        rep = [np.repeat(v, k, axis=1) for v in fixed_vals]
        blo, bhi = evaluate(tape, [active_lo] + rep, [active_hi] + rep)[0]
        ok = bhi <= c
        for j in np.flatnonzero(ok):
            proven.append((active_lo[:, j].tolist(), active_hi[:, j].tolist(), float(bhi[j])))
        rest = ~ok
        if not rest.any():
            break
        rlo, rhi = active_lo[:, rest], active_hi[:, rest]
        mid = (rlo + rhi) / 2
        probe = np.hstack([mid, rlo + (rhi - rlo) * rng.random(rlo.shape)])  # centre and a random point
        pfix = [np.repeat(v, probe.shape[1], axis=1) for v in fixed_vals]
        mlo, _ = evaluate(tape, [probe] + pfix, [probe] + pfix)[0]
        bad = np.flatnonzero(mlo > c)
        if bad.size:
            j = bad[int(np.argmax(mlo[bad]))]
            pt = probe[:, j]
            enc = point_enclosure(tape, [pt] + [v.ravel() for v in fixed_vals])
            val = float(f_float(pt, *[v.ravel() for v in fixed_vals]))
            return Outcome("counterexample", list(names), n, point=dict(zip(names, map(float, pt))),
                           enclosure=enc, value=val)
        worst = float(np.max(bhi[rest]))
        rel = (rhi - rlo) / width0
        tiny = np.max(rel, axis=0) < min_width
        stuck += [(rlo[:, j].tolist(), rhi[:, j].tolist()) for j in np.flatnonzero(tiny)]
        rlo, rhi, mid, rel = rlo[:, ~tiny], rhi[:, ~tiny], mid[:, ~tiny], rel[:, ~tiny]
        dim = np.argmax(rel, axis=0)
        cols = np.arange(rlo.shape[1])
        left_hi, right_lo = rhi.copy(), rlo.copy()
        left_hi[dim, cols] = mid[dim, cols]
        right_lo[dim, cols] = mid[dim, cols]
        active_lo = np.hstack([rlo, right_lo])
        active_hi = np.hstack([left_hi, rhi])
    if stuck:
        return Outcome("undecided", list(names), n, boxes=proven, worst_bound=worst, open_boxes=stuck)
    return Outcome("certificate", list(names), n, boxes=proven)
