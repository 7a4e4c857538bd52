"""The plant's integration step: plain RK4, or RK4 split with an exact bristle update, and sub-steps.

Why (issue 20).  Real seals have LuGre ``sigma0`` of 1e5 to 1e7 N/m (the thesis's 4500 N/m is the
exception), and two modes of the plant then leave classical RK4's stability region at the 1 ms
step of §6.1:

(a) sliding: with ``v`` frozen, (3.10) ``z' = v - a z`` has the eigenvalue ``-a``,
    ``a = sigma0 |v| / (sigma0 g(v)) <= sigma0 v_bound / F_C`` (``sigma0 g >= F_C`` as
    ``F_S >= F_C``), against RK4's real-axis limit 2.785;
(b) pre-sliding: the bristle spring ``sigma0`` against the mass, ``omega = sqrt(sigma0/M)``
    (damped by ``sigma1 + sigma2``), against RK4's imaginary-axis limit ``2 sqrt 2 = 2.83``.

``v_bound`` (:func:`velocity_bound`) is the fastest steady piston speed the valve allows: the
fully open orifice ``A_v,max = w min(x_v_max, k_v (u_max - u_db))`` passes from a chamber at
``P_s`` to the atmosphere the mass flow ``m'`` of the plant's own flow model (choked), which at
constant chamber pressure (2.21) carries the volume rate ``R T m' / P_s``; divided by the
chamber's area.  For the choked nozzle ``m'`` is proportional to ``P_s``, so this is the speed
at which choked exhaust empties a chamber at any pressure (3.75 m/s for the thesis's cylinder).

The scheme (:func:`plan`).  The step is chosen from the numeric parameters, before anything is
built: a linear test system of the piston with friction and end stop, in ``(v_p, x_p, z)``,

    M v' = -k x - (c + sigma1 + sigma2) v - (sigma0 - sigma1 a) z,   x' = v,   z' = v - a z

(the linearisation of (2.22) with (3.10) at ``z = 0`` and ``|v| = a g``, where the coupling of
``z`` into the force is largest), for ``a`` on a grid over ``[0, a_max]`` and the stop off
(``k = c = 0``) and on (``k_stop, c_stop``), and the spool ``x_v' = -x_v/tau`` (2.1), is
advanced by each candidate scheme's own amplification matrix; the scheme is stable when no
spectral radius exceeds 1.  The pneumatic spring ``alpha P A^2 / V`` is left out (1.4e5 N/m at
the thesis's dead volume: ``omega dt = 0.27``).  Candidates, in this order: plain RK4 with the
requested (or fewest) sub-steps — so the thesis's cylinder keeps today's arithmetic bit for
bit — then :func:`pneucas.integrate.split_step` (``"split"``): per sub-step the exact bristle
update :func:`pneucas.friction.lugre_z_exact` over half the sub-step, RK4 of the other five
states with ``z`` held, and the second half-update with the new ``v``.  Its bristle part is
exact for any ``a`` (mode (a) gone); what remains is the coupling (b), a Stoermer-Verlet-like
split of the bristle spring (stable for ``omega dt/N < 2`` undamped), which sub-steps cure.
A configuration no scheme makes stable with at most :data:`~pneucas.integrate.MAX_SUBSTEPS`
sub-steps is refused with one line naming the mode and the remedy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from .. import friction as fr
from ..integrate import MAX_SUBSTEPS, SCHEMES, rk4_step, split_step
from ..params import Params, symbolic
from .model import FLOW_MODELS, FRICTION_MODELS

__all__ = ["StepPlan", "plan", "velocity_bound", "bristle_update", "plant_step", "RK4", "Z_INDEX"]

Z_INDEX = 5
"""Index of the bristle state ``z`` in the plant state."""

_A_GRID = 48  # points of the a-grid over [0, a_max] (log-spaced in a dt from 1e-3, plus 0)


@dataclass(frozen=True)
class StepPlan:
    """How the plant is integrated over one ``dt``: ``scheme`` ("rk4" or "split",
    :data:`pneucas.integrate.SCHEMES`) with ``substeps`` equal sub-steps.  Hashable: a key of
    the cached builders."""

    scheme: str = "rk4"
    substeps: int = 1

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme: unknown step scheme {self.scheme!r}; expected one of {', '.join(SCHEMES)}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= MAX_SUBSTEPS):
            raise ValueError(f"substeps: expected an integer from 1 to {MAX_SUBSTEPS}, got {self.substeps!r}")


RK4 = StepPlan()
"""Today's step: one classical RK4 step per ``dt`` (thesis §6.1)."""


def velocity_bound(params: Params) -> float:
    """Largest steady piston speed the valve allows, m/s (module docstring):
    ``R T m'(A_v,max; P_s -> P_atm) / (P_s min(A1, A2))``."""
    p = params
    A_max = p.w * min(p.x_v_max, p.k_v * (p.u_max - p.u_db))
    out = -float(FLOW_MODELS[p.flow_model](A_max, p.P_s, p.P_s, p)[1])  # chamber 2 exhausts for A_v > 0
    return p.R * p.T * out / (p.P_s * min(p.A1, p.A2))


def _rk4_matrix(J: np.ndarray, h: float) -> np.ndarray:
    """RK4's amplification ``I + Jh + (Jh)^2/2 + (Jh)^3/6 + (Jh)^4/24`` of ``y' = J y``."""
    Z = J * h
    term, R = np.eye(len(J)), np.eye(len(J))
    for k in range(1, 5):
        term = term @ Z / k
        R = R + term
    return R


def _test_systems(p: Params, friction: str, dt: float):
    """``(name, field, J, a)`` of the linear test systems of the module docstring (state
    ``(v, x, z)``, or ``(v, x)`` without friction), and the spool's."""
    yield "spool", "valve.tau", np.array([[-1.0 / p.tau]]), None
    lugre = friction == "lugre"
    a_max = p.sigma0 * velocity_bound(p) / p.F_C if lugre else 0.0
    grid = [0.0] + list(np.geomspace(1e-3 / dt, max(a_max, 1e-3 / dt), _A_GRID)) if lugre else [0.0]
    for k, c, where in ((0.0, 0.0, "free"), (p.k_stop, p.c_stop, "stop")):
        for a in grid:
            if lugre:
                J = np.array([[-(c + p.sigma1 + p.sigma2) / p.M, -k / p.M, -(p.sigma0 - p.sigma1 * a) / p.M],
                              [1.0, 0.0, 0.0], [1.0, 0.0, -a]])
            else:
                J = np.array([[-c / p.M, -k / p.M], [1.0, 0.0]])
            yield where, "end_stop.k_stop" if where == "stop" and p.k_stop >= p.sigma0 * lugre else "friction.sigma0", J, a


def _amplification(scheme: str, J: np.ndarray, a, h: float) -> np.ndarray:
    """The scheme's one-sub-step map of ``y' = J y`` (``a``: the bristle rate; ``None`` for the spool)."""
    if scheme == "rk4" or a is None or len(J) < 3:
        return _rk4_matrix(J, h)
    x = a * h / 2  # E(h/2): z <- e^{-a h/2} z + (h/2) phi1(a h/2) v, v and x frozen
    phi1 = -math.expm1(-x) / x if x > 1e-10 else 1.0 - x / 2
    E = np.eye(3)
    E[2, 0], E[2, 2] = h / 2 * phi1, math.exp(-x)
    frozen = J.copy()
    frozen[2] = 0.0
    return E @ _rk4_matrix(frozen, h) @ E


def _stable(scheme: str, systems, dt: float, substeps: int):
    """``None`` if every test system is stable, else ``(params, name, field, spectral radius)`` of the worst."""
    worst = None
    for q, name, field, J, a in systems:
        rho = max(abs(np.linalg.eigvals(_amplification(scheme, J, a, dt / substeps))))
        if rho > 1 + 1e-12 and (worst is None or rho > worst[3]):
            worst = (q, name, field, rho)
    return worst


def _fewest(scheme: str, systems, dt: float) -> int | None:
    for n in range(1, MAX_SUBSTEPS + 1):
        if _stable(scheme, systems, dt, n) is None:
            return n
    return None


def plan(params: Params | Sequence[Params], dt: float, friction: str = "lugre",
         substeps: int | None = None) -> StepPlan:
    """The step for ``params`` at ``dt`` (s): see the module docstring.  With a sequence of
    parameter sets (a batch, tuning scenarios), the one step stable for all of them.

    ``substeps``: ``None`` chooses the fewest sub-steps (plain RK4 when it is stable with as
    few as the split step needs, else the split step); an integer keeps that many and takes
    plain RK4 if it is stable with them, else the split step.  Raises ``ValueError`` (one line:
    the parameter, the mode, the remedy) when neither is stable.
    """
    if friction not in FRICTION_MODELS:
        raise ValueError(f"friction: unknown model {friction!r}; expected one of {', '.join(FRICTION_MODELS)}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a positive step in s, got {dt!r}")
    if substeps is not None:
        StepPlan("rk4", substeps)  # validates
    group = (params,) if isinstance(params, Params) else tuple(params)
    if not group or not all(isinstance(q, Params) for q in group):
        raise ValueError("params: expected a Params or a non-empty sequence of Params")
    systems = [(q, *system) for q in group for system in _test_systems(q, friction, float(dt))]
    schemes = ("rk4", "split") if friction == "lugre" else ("rk4",)
    if substeps is not None:
        for scheme in schemes:
            if _stable(scheme, systems, dt, substeps) is None:
                return StepPlan(scheme, substeps)
    fewest = {s: _fewest(s, systems, dt) for s in schemes}
    found = {s: n for s, n in fewest.items() if n is not None}
    if substeps is None and found:
        n_rk4, n_split = found.get("rk4", MAX_SUBSTEPS + 1), found.get("split", MAX_SUBSTEPS + 1)
        return StepPlan("rk4", n_rk4) if n_rk4 <= n_split else StepPlan("split", n_split)
    scheme = min(found, key=found.get) if found else schemes[-1]
    n = substeps or MAX_SUBSTEPS
    q, name, field, rho = _stable(scheme, systems, dt, n)
    value = getattr(q, field.split(".")[1])
    unit = next(f.metadata["unit"] for f in dataclasses.fields(Params) if f.name == field.split(".")[1])
    need = (f"use substeps >= {found[scheme]} (--substeps {found[scheme]}) or dt <= {dt / found[scheme]:.3g} s"
            if found else f"use dt <= {dt / (2 * MAX_SUBSTEPS):.3g} s")
    raise ValueError(f"{field} = {value:.6g} {unit} makes the {dt:.6g} s step unstable with {n} sub-step(s) ({name} "
                     f"mode: amplification {rho:.4g} > 1, v_bound = {velocity_bound(q):.3g} m/s); {need}")


def bristle_update(offset: int, n_w: int) -> ca.Function:
    """``(x, t, w, tau) -> z``: :func:`pneucas.friction.lugre_z_exact` over ``tau`` with
    ``v_p = x[3]`` held; the parameters are ``w[offset:]`` (``n_w`` rows in all)."""
    x, t, w, tau = ca.SX.sym("x", 6), ca.SX.sym("t"), ca.SX.sym("w", n_w), ca.SX.sym("tau")
    p, ns = symbolic("q")
    g = fr.lugre_g(x[3], ns.F_C, ns.F_S, ns.v_s, ns.sigma0)
    z = ca.Function("z_exact", [x, p, tau], [fr.lugre_z_exact(x[3], x[Z_INDEX], g, tau)])
    return ca.Function("bristle_update", [x, t, w, tau], [z(x, w[offset:], tau)], ["x", "t", "w", "tau"], ["z"])


def plant_step(rhs: ca.Function, step: StepPlan, dt: float, offset: int, name: str = "plant_step") -> ca.Function:
    """``(x, t, w) -> x_next`` over ``dt`` (s) by ``step``; ``rhs(x, t, w)`` is the plant's
    right-hand side, ``w[offset:]`` its parameters (the bristle update reads them there)."""
    if not isinstance(step, StepPlan):
        raise ValueError(f"step: expected a pneucas.plant.step.StepPlan, got {type(step).__name__}")
    if step.scheme == "rk4":
        return rk4_step(rhs, dt, step.substeps, name)
    return split_step(rhs, bristle_update(offset, rhs.size1_in(2)), Z_INDEX, dt, step.substeps, name)
