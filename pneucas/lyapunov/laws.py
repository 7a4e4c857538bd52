"""Control laws re-derived from their Lyapunov targets and compared with the print.

Each step of backstepping / DAB-SMC chooses a (virtual) control so that the derived ``V'``
equals a target.  ``V'`` is affine in that control, so CasADi solves it:
``c* = (target - V'(c = 0)) / (dV'/dc)``.  For the last step the control is ``c = b A_v``
entering as ``P_Delta' = p + c`` (5.18); for the virtual control ``alpha2`` it is ``P_Delta``
itself.  The solution is compared with the printed law and with pneucas's implementation, term
by term: the coefficients (gradients) of both with respect to every signal the law reads
(reference derivatives, position, velocity, pressures, estimates) are evaluated at random
points, and every signal whose coefficient differs is reported.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["solve_affine", "compare_terms"]


def solve_affine(vdot, c, target):
    """Solve ``vdot(c) = target`` for ``c`` (``vdot`` affine in ``c``)."""
    slope = ca.jacobian(vdot, c)
    return (target - ca.substitute(vdot, c, 0)) / slope


def compare_terms(derived, other, wrt: dict, inputs: list, values: list, rtol: float = 1e-8) -> list[dict]:
    """Signals whose coefficient differs between ``derived`` and ``other``.

    ``wrt``: label -> symbol.  Returns ``[{"signal", "derived", "other"}]`` with the
    coefficients at the first sample point (constant coefficients are exact).
    """
    grads = [ca.jacobian(x, ca.vertcat(*wrt.values())) for x in (derived, other)]
    f = ca.Function("terms", inputs, [grads[0].T, grads[1].T, derived - other])
    n = max(np.shape(v)[1] if np.ndim(v) == 2 else 1 for v in values)
    gd, go, diff = (np.asarray(x) for x in f.map(n)(*values))
    out = []
    for i, label in enumerate(wrt):
        scale = np.abs(gd[i]) + np.abs(go[i]) + 1e-300
        if np.max(np.abs(gd[i] - go[i]) / scale) > rtol:
            out.append({"signal": label, "derived": float(gd[i, 0]), "other": float(go[i, 0])})
    f_val = ca.Function("value", inputs, [derived])
    size = float(np.max(np.abs(np.asarray(f_val.map(n)(*values))))) + 1e-300
    if not out and np.max(np.abs(diff)) > rtol * size:
        out.append({"signal": "constant term", "derived": float(np.max(np.abs(diff))), "other": 0.0})
    return out
