"""The servo-pneumatic plant ``x' = f(x, u, p)`` composed from its parts.

State ``x = [x_v, P1, P2, v_p, x_p, z]`` (m, Pa, Pa, m/s, m, m), input ``u`` (V), parameters
``p`` in :meth:`pneucas.params.Params.names` order.  The equations are written once over
symbols (:func:`equations`); :func:`build_plant` wraps them in CasADi Functions whose ``p`` is
an input (differentiable), and :meth:`Plant.bind` folds numbers in for fast evaluation.

References
----------
Thesis (2.23) with LuGre (3.10) = (5.89); SPEC §1, and §6 for the two piston areas ``A1``
(cap side) and ``A2`` (rod side) of :mod:`.chamber` and :func:`.piston.pneumatic_force`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca

from .. import friction as fr
from ..params import Params, symbolic
from . import chamber, flow, piston, valve

__all__ = ["STATES", "STATE_UNITS", "OUTPUTS", "FRICTION_MODELS", "FLOW_MODELS", "Plant", "build_plant", "equations"]

STATES = ("x_v", "P1", "P2", "v_p", "x_p", "z")
STATE_UNITS = ("m", "Pa", "Pa", "m/s", "m", "m")
OUTPUTS = ("F_f", "A_v", "m1_dot", "m2_dot", "V1", "V2", "F_stop", "u_lim")
OUTPUT_UNITS = ("N", "m^2", "kg/s", "kg/s", "m^3", "m^3", "N", "V")


def _no_friction(v, z, p):
    return 0.0 * z, 0.0 * v  # "none": F_f = 0 and z stays at its initial value (SPEC §2)


def _lugre(v, z, p):
    zdot = fr.lugre_zdot(v, z, fr.lugre_g(v, p.F_C, p.F_S, p.v_s, p.sigma0))
    return zdot, fr.lugre_force(v, z, zdot, p.sigma0, p.sigma1, p.sigma2)


FRICTION_MODELS = {"none": _no_friction, "lugre": _lugre}
"""Friction models of the plant: name -> ``(v, z, p) -> (z', F_f)``."""


def _nozzle_flows(A_v, P1, P2, p):
    gas = (p.P_s, p.P_atm, p.C_d, p.T, p.R, p.r)
    return flow.chamber_mass_flow(A_v, P1, *gas), flow.chamber_mass_flow(-A_v, P2, *gas)


def _iso6358_flows(A_v, P1, P2, p):
    valve_data = (p.C, p.b, p.m, p.T, p.w, p.x_v_max)
    return (flow.chamber_mass_flow_iso6358(A_v, P1, p.P_s, p.P_atm, *valve_data),
            flow.chamber_mass_flow_iso6358(-A_v, P2, p.P_s, p.P_atm, *valve_data))


FLOW_MODELS = {"nozzle": _nozzle_flows, "iso6358": _iso6358_flows}
"""Valve flow models: name -> ``(A_v, P1, P2, p) -> (m1', m2')``; names as :data:`pneucas.params.FLOW_MODELS`."""


def equations(x, u, p, friction: str = "lugre", flow_model: str = "nozzle") -> dict:
    """Plant expressions over symbols or numbers.

    Parameters
    ----------
    x : 6-vector (SX/MX/array) ``[x_v, P1, P2, v_p, x_p, z]``.
    u : commanded voltage, V (limited to ``+-u_max`` here, then the deadband applies).
    p : object with the :class:`~pneucas.params.Params` attribute names (numbers or symbols).
    friction : key of :data:`FRICTION_MODELS`.
    flow_model : key of :data:`FLOW_MODELS` (a structural option, ``Params.flow_model``).

    Returns
    -------
    dict with ``"xdot"`` (list of 6 expressions) and every name of :data:`OUTPUTS`.
    """
    if friction not in FRICTION_MODELS:
        raise ValueError(f"friction: unknown model {friction!r}; expected one of {', '.join(FRICTION_MODELS)}")
    if flow_model not in FLOW_MODELS:
        raise ValueError(f"flow_model: unknown model {flow_model!r}; expected one of {', '.join(FLOW_MODELS)}")
    x_v, P1, P2, v_p, x_p, z = (x[i] for i in range(6))
    u_lim = valve.limit_input(u, p.u_max)
    u_e = valve.deadband(u_lim, p.u_db)
    A_v = valve.orifice_area(x_v, p.w, p.x_v_max)
    m1_dot, m2_dot = FLOW_MODELS[flow_model](A_v, P1, P2, p)  # (2.7): chamber 1 switches on A_v, 2 on -A_v
    V1, V2 = chamber.volumes(x_p, p.V01, p.V02, p.A1, p.A2, p.L)
    zdot, F_f = FRICTION_MODELS[friction](v_p, z, p)
    F_stop = piston.stop_force(x_p, v_p, p.L, p.k_stop, p.c_stop)
    xdot = [
        valve.spool_rate(x_v, u_e, p.k_v, p.tau),
        chamber.pressure_rate(P1, V1, p.A1 * v_p, m1_dot, p.alpha, p.R, p.T),
        chamber.pressure_rate(P2, V2, -p.A2 * v_p, m2_dot, p.alpha, p.R, p.T),
        piston.acceleration(piston.pneumatic_force(P1, P2, p.P_atm, p.A1, p.A2), F_f, F_stop, p.M),
        v_p,
        zdot,
    ]
    return dict(xdot=xdot, F_f=F_f, A_v=A_v, m1_dot=m1_dot, m2_dot=m2_dot, V1=V1, V2=V2, F_stop=F_stop, u_lim=u_lim)


@dataclass(frozen=True)
class Plant:
    """CasADi Functions of the plant for one friction model.

    Attributes
    ----------
    friction : friction model name.
    flow_model : valve flow model name.
    f : ``xdot = f(x, u, p)``, named inputs ``x, u, p`` and output ``xdot``.
    h : ``(x, u, p) -> OUTPUTS`` (friction force, orifice area, mass flows, volumes, ...).
    """

    friction: str
    flow_model: str
    f: ca.Function
    h: ca.Function

    def bind(self, params: Params) -> tuple[ca.Function, ca.Function]:
        """``(f, h)`` with the numbers of ``params`` folded in: inputs ``x, u`` only."""
        x = ca.SX.sym("x", 6)
        u = ca.SX.sym("u")
        pv = ca.DM(params.vector())
        f = ca.Function("f", [x, u], [self.f(x, u, pv)], ["x", "u"], ["xdot"])
        h = ca.Function("h", [x, u], self.h.call([x, u, pv]), ["x", "u"], list(OUTPUTS))
        return f, h


@functools.cache
def build_plant(friction: str = "lugre", flow_model: str = "nozzle") -> Plant:
    """Build (and cache) the plant Functions for ``friction`` ("none" or "lugre") and
    ``flow_model`` ("nozzle" or "iso6358", :attr:`pneucas.params.Params.flow_model`)."""
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u")
    p, ns = symbolic()
    eq = equations(x, u, ns, friction, flow_model)
    f = ca.Function("plant_f", [x, u, p], [ca.vertcat(*eq["xdot"])], ["x", "u", "p"], ["xdot"])
    h = ca.Function("plant_h", [x, u, p], [eq[k] for k in OUTPUTS], ["x", "u", "p"], list(OUTPUTS))
    return Plant(friction, flow_model, f, h)
