"""Control laws re-derived from their Lyapunov targets and compared with the print.

Each step of backstepping / DAB-SMC chooses a (virtual) control so that the derived ``V'``
equals a target.  ``V'`` is affine in that control, so CasADi solves it:
``c* = (target - V'(c = 0)) / (dV'/dc)``.  For the last step the control is ``c = b A_v``
entering as ``P_Delta' = p + c`` (5.18); for the virtual control ``alpha2`` it is ``P_Delta``
itself.  The solution is compared with the printed law and with pneucas's implementation, term
by term and exactly: the difference of the coefficients (gradients) of both with respect to
every signal the law reads (reference derivatives, position, velocity, pressures, estimates) is
tested for vanishing identically (:func:`~pneucas.lyapunov.exact.is_identity`), and so is the
difference of the laws themselves.

The coefficients are taken with every constant of the two laws lifted to a symbol (fixed at its
exact value): CasADi folds constant subexpressions in floating point as it differentiates, so
``d/dx (x/2 + x/5)`` would be the rounded ``0.5 + 0.2 = 0.7`` and ``d/dx (7 x/10)`` the rounded
``7 * 0.1``, two different doubles for two exactly equal laws.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .exact import identities
from .tape import Tape

__all__ = ["solve_affine", "compare_terms", "lift_constants"]


def solve_affine(vdot, c, target):
    """Solve ``vdot(c) = target`` for ``c`` (``vdot`` affine in ``c``)."""
    slope = ca.jacobian(vdot, c)
    return (target - ca.substitute(vdot, c, 0)) / slope


class _Lifted:
    """SX arithmetic for :meth:`Tape.run` that makes every constant a fresh symbol (so that
    nothing is folded in floating point afterwards); ``symbols``/``values`` collect them."""

    def __init__(self):
        self.symbols, self.values = [], []

    def const(self, c):
        self.symbols.append(ca.SX.sym(f"c{len(self.symbols)}"))
        self.values.append(float(c))
        return self.symbols[-1]

    def apply(self, op, *a):
        return ca.SX.unary(op, a[0]) if len(a) == 1 else ca.SX.binary(op, a[0], a[1])


def lift_constants(exprs: ca.SX, inputs: list) -> tuple[ca.SX, ca.SX, list]:
    """``(lifted, c, values)``: ``exprs`` (a column over the symbol vectors ``inputs``) with each
    constant replaced by an entry of the new symbol vector ``c`` whose exact value is ``values``."""
    tape = Tape(ca.Function("lift", inputs, [ca.densify(ca.vec(exprs))]))
    arith = _Lifted()
    out = tape.run([[sym[j] for j in range(sym.numel())] for sym in inputs], arith)[0]
    return ca.vertcat(*out), ca.vertcat(*arith.symbols), arith.values


def compare_terms(derived, other, wrt: dict, st) -> list[dict]:
    """Signals whose coefficient differs between ``derived`` and ``other`` (exactly).

    ``wrt``: label -> symbol; ``st``: a :class:`~pneucas.lyapunov.check.Setting`.  Returns
    ``[{"signal", "derived", "other"}]`` with the coefficients at a random envelope point (for
    reading), and ``{"signal": "constant term"}`` if only the laws' difference is not zero.
    """
    laws, c, c_values = lift_constants(ca.vertcat(derived, other), st.inputs)
    derived, other = laws[0], laws[1]
    grads = [ca.jacobian(x, ca.vertcat(*wrt.values())) for x in (derived, other)]
    rng = np.random.default_rng(st.seed)
    sample = iter(rng.uniform(*st.box[n]) for n in st.names)  # the free inputs' entries, in order
    point = [st.fixed[i] if i in st.fixed else np.array([next(sample) for _ in range(sym.numel())])
             for i, sym in enumerate(st.inputs)]
    f = ca.Function("coeffs", st.inputs + [c], [grads[0], grads[1]])
    gd, go = (np.asarray(x).ravel() for x in f(*point, c_values))
    out = []
    same = identities(ca.vertcat(ca.vec(grads[0] - grads[1]), derived - other), st.inputs + [c],
                      st.fixed | {len(st.inputs): c_values}, seed=st.seed)
    for i, label in enumerate(wrt):
        if not same[i].zero:
            out.append({"signal": label, "derived": float(gd[i]), "other": float(go[i])})
    if not out and not same[-1].zero:
        out.append({"signal": "constant term", "derived": None, "other": None})
    return out
