"""Reference trajectories of chapter 6 as symbolic functions of time.

Each reference is one CasADi expression in ``t``; its derivatives up to the third are taken
symbolically by CasADi (never by finite differences), so controllers get exact ``x_d', x_d'',
x_d'''`` at every sample.

Ramp erratum.  The printed transition polynomial (6.4)/(6.5)
``-2 s^7 + 7 s^6 - 8.4 s^5 + 3.5 s^3`` (``s = (t - tau)/2``) reaches 0.1 at ``s = 1`` but with
slope -3.5 and curvature -21 (1/s units of s): the velocity and acceleration of (6.6) jump at
every joint.  The intended polynomial is the C^3 "smoother step"
``0.1 (35 s^4 - 84 s^5 + 70 s^6 - 20 s^7)``: the last term must be ``3.5 s^4``.  With it,
position, velocity, acceleration and jerk are continuous at every joint.  ``printed=True``
rebuilds the printed version for comparison (used by the errata checks).

References
----------
Thesis (6.3)-(6.6); SPEC §2 "References".
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Reference", "REFERENCES", "reference", "transition", "RAMP_STEPS"]

RAMP_STEPS = ((0.0, 0.1), (4.0, -0.05), (8.0, -0.025), (12.0, -0.0125), (16.0, -0.0125))
"""``(start time tau_k in s, height change in m)`` of each transition of (6.6)."""


def transition(s, printed: bool = False):
    """Transition polynomial of (6.4) on ``s in [0, 1]`` rising from 0 to 0.1 (clipped outside)."""
    s = ca.fmin(ca.fmax(s, 0.0), 1.0)
    last = 3.5 * s**3 if printed else 3.5 * s**4  # the printed typo: s^3 for s^4
    return -2 * s**7 + 7 * s**6 - 8.4 * s**5 + last


def _ramp(t, printed=False):
    # (6.5)/(6.6): x_d = sum_k L_k p((t - tau_k)/2) / 0.1, each transition lasting 2 s.
    # The first segment of (6.6) is the bare polynomial (height 0.1), the others scale it by
    # -0.5, -0.25, -0.125, -0.125 (heights -0.05, -0.025, -0.0125, -0.0125).
    return sum(height / 0.1 * transition((t - tau) / 2.0, printed) for tau, height in RAMP_STEPS)


def _dsine(t):
    return 0.2 * ca.sin(0.5 * t) * ca.exp(-0.16 * t)  # (6.3)


_BUILDERS = {"ramp": _ramp, "dsine": _dsine, "ramp_printed": functools.partial(_ramp, printed=True)}


@dataclass(frozen=True)
class Reference:
    """A reference trajectory: ``function(t) -> [x_d, x_d', x_d'', x_d''']`` (m, m/s, m/s^2, m/s^3)."""

    name: str
    function: ca.Function

    def expressions(self, t):
        """``[x_d, x_d', x_d'', x_d''']`` as expressions of a symbol (or numbers) ``t``."""
        return ca.vertsplit(self.function(t))

    def __call__(self, t) -> np.ndarray:
        """Evaluate at times ``t`` (scalar or 1-D array): array of shape ``(4, len(t))``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.array(self.function.map(t.size)(t.reshape(1, -1)))


@functools.cache
def reference(name: str) -> Reference:
    """The reference called ``name`` ("ramp", "dsine"; "ramp_printed" is the printed (6.6))."""
    if name not in _BUILDERS:
        raise ValueError(f"trajectory: unknown reference {name!r}; expected one of {', '.join(REFERENCES)}")
    t = ca.SX.sym("t")
    derivs = [_BUILDERS[name](t)]
    for _ in range(3):
        derivs.append(ca.jacobian(derivs[-1], t))
    return Reference(name, ca.Function(f"ref_{name}", [t], [ca.vertcat(*derivs)], ["t"], ["xd"]))


REFERENCES = ("ramp", "dsine")
