"""The continuous closed-loop vector field that the thesis's Lyapunov arguments live on.

The derivations of chapter 5 assume the *design model*: a static valve ``x_v = k_v u`` (5.9), no
deadband, no saturation, ``b_hat = b``, and continuous (unsampled) feedback.  This module builds
that closed loop symbolically, with the real LuGre plant friction and the controller's own
estimates, so that any expression's time derivative is taken by CasADi along it:

``S = [P1, P2, v_p, x_p, z, xi..., x_d, x_d', x_d'', x_d''']``, ``S' = F(S)``,

where ``xi`` are the controller's internal states and the reference is a free derivative chain
(``x_d''''`` is one more free symbol), so a claim that holds on the field holds for every
reference.  The controller's nominal parameters are the plant's (one parameter vector), as the
derivations assume; gains stay symbolic.

References
----------
Thesis (5.9)-(5.19), (5.89); SPEC §3, §6 (two piston areas: :mod:`pneucas.controllers.base`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca

from .. import friction as fr
from ..controllers import Measurement, design
from ..controllers.base import area_ratios, control_gain, pneumatic_terms
from ..params import symbolic
from ..plant import chamber, flow, piston

__all__ = ["Field", "build_field", "PLANT", "plant_rates", "plant_b", "load_rate", "design_pressure_rates"]

PLANT = ("P1", "P2", "v_p", "x_p", "z")
REF = ("x_d", "xd1", "xd2", "xd3")


@dataclass(frozen=True, eq=False)
class Field:
    """A symbolic closed loop.

    Attributes
    ----------
    S, S_dot : state vector and its time derivative on the design model (SX columns): the
        pressures enter as ``P1' = (p + N)/lam``, ``P2' = 0`` with ``p`` the plant's (5.14) term,
        ``N`` the law's demanded ``b A_v`` and ``lam = A1/A2`` — ``P_L' = p + b A_v`` with
        ``b_hat = b`` (5.18), valid for expressions that read the pressures through the load
        pressure ``P_L = (P1 - P2) + kappa (P1 - P_atm)`` only (``P_Delta = P1 - P2`` for
        ``A1 == A2``, where ``lam`` is exactly 1); with a separate design model (``pc``) the
        plant's own pressure rates.
    S_dot_plant : the physical rates (nozzle flow with ``A_v = N/b_hat``, floors and branches).
    names : names of the entries of ``S``.
    sym : every named symbol (states, ``xd4``, gains by name, the design model's parameters by
        name: the plant's unless ``pc`` is given).
    p, g : the plant's parameter and gain symbol vectors (inputs of any Function built from the field).
    signals : the law's diagnostics (``s``, ``e2``, ``F_f_hat`` ...), ``A_v``, ``N``, ``F_f``,
        ``p`` (the plant's (5.14) term), ``P_L_dot_plant`` (the plant's load-pressure rate),
        ``b_law`` (the law's ``(b_plus, b_minus)`` of (5.17), floored) and ``b_plant`` (the
        plant's, :func:`plant_b`).
    extra : symbols that are inputs but not states (``xd4``).
    pc : the design model's parameter vector (the controller's file), or None when it is ``p``.
    """

    S: ca.SX
    S_dot: ca.SX
    names: tuple
    sym: SimpleNamespace
    p: ca.SX
    g: ca.SX
    signals: dict
    extra: ca.SX
    S_dot_plant: ca.SX
    pc: ca.SX | None = None

    def inputs(self) -> list:
        """``[S, extra, g, p]`` and ``pc`` if the design model has its own parameters."""
        return [self.S, self.extra, self.g, self.p] + ([] if self.pc is None else [self.pc])

    def dt(self, expr):
        """Time derivative of ``expr`` along the design-model field (chain rule by CasADi)."""
        return ca.jtimes(expr, self.S, self.S_dot)

    def function(self, name: str, exprs: list) -> ca.Function:
        """``(S, extra, g, p[, pc]) -> exprs`` as a Function."""
        return ca.Function(name, self.inputs(), exprs, ["S", "extra", "g", "p", "pc"][:len(self.inputs())],
                           [f"o{i}" for i in range(len(exprs))])


def plant_rates(P1, P2, v_p, x_p, z, A_v, p):
    """Design-model plant: (2.21), (2.22), (3.10) with the orifice area ``A_v`` imposed; two
    areas (SPEC §6): ``V1' = A1 v_p``, ``V2' = -A2 v_p``, force ``A1 P1 - A2 P2 - P_atm (A1 - A2)``."""
    gas = (p.P_s, p.P_atm, p.C_d, p.T, p.R, p.r)
    V1, V2 = chamber.volumes(x_p, p.V01, p.V02, p.A1, p.A2, p.L)
    m1 = flow.chamber_mass_flow(A_v, P1, *gas)
    m2 = flow.chamber_mass_flow(-A_v, P2, *gas)
    g = fr.lugre_g(v_p, p.F_C, p.F_S, p.v_s, p.sigma0)
    zdot = fr.lugre_zdot(v_p, z, g)
    F_f = fr.lugre_force(v_p, z, zdot, p.sigma0, p.sigma1, p.sigma2)
    return (chamber.pressure_rate(P1, V1, p.A1 * v_p, m1, p.alpha, p.R, p.T),
            chamber.pressure_rate(P2, V2, -p.A2 * v_p, m2, p.alpha, p.R, p.T),
            piston.acceleration(piston.pneumatic_force(P1, P2, p.P_atm, p.A1, p.A2), F_f, 0.0, p.M), v_p, zdot, F_f)


def plant_b(P1, P2, v_p, x_p, z, p, direction: float):
    """The plant's ``b`` for one flow direction (``direction`` = 1: ``A_v > 0``, -1: ``A_v < 0``):
    ``(P_L'(A_v = direction) - P_L'(0))/direction``, exact since the plant's ``P_L'`` is ``p + b A_v``
    on each side (2.21) with ``m_i' = A_v psi_i`` (2.7), Pa/(m^2 s)."""
    def rate(A_v):
        return load_rate(*plant_rates(P1, P2, v_p, x_p, z, A_v, p)[:2], p)

    return (rate(direction) - rate(0.0)) / direction


def load_rate(P1_dot, P2_dot, p):
    """``P_L' = lam P1' - P2'``, ``lam = A1/A2`` (the load pressure of
    :func:`pneucas.controllers.base.load_pressure`; ``P_atm`` is constant), Pa/s."""
    return area_ratios(p).lam * P1_dot - P2_dot


def design_pressure_rates(PL_dot, p):
    """``(P1', P2') = (P_L'/lam, 0)``: pressure rates giving the load pressure the rate ``PL_dot``
    (the design model (5.18) fixes ``P_L'`` only; for ``A1 == A2`` it is ``(P_Delta', 0)``)."""
    return PL_dot / area_ratios(p).lam, 0


@functools.cache
def build_field(controller: str, compensation: str, options: tuple = (), variant: str | None = None,
                symmetric: bool = False, split: bool = False) -> Field:
    """The design-model closed loop of ``controller`` (see module docstring).

    ``options`` as sorted ``(name, value)`` pairs (``pneucas.gains.OPTIONS``); ``variant``
    overrides the DAB-SMC law variant.  ``symmetric``: for parameters with ``A1 == A2`` only —
    the expressions read one area symbol (``A2`` is ``A1``'s), so ``kappa = (A1 - A1)/A1`` and
    ``lam = A1/A1`` fold to 0 and 1 as the graph is built and every expression is the thesis's
    one-area expression, operation for operation (same tapes, degree bounds and enclosures as a
    one-area model); the parameter vector keeps its ``A2`` entry, unused.  ``symmetric`` is about
    the plant's vector ``p``.

    ``split``: the law and its design model (``b_hat``, the nominal parameters, every parameter
    the claims read through ``sym``) take a second parameter vector ``pc`` (the controller's
    file), the plant keeps ``p``.  The design model's ``b_hat = b`` then no longer holds by
    construction, so ``S_dot`` carries the plant's own pressure rates (static valve at the law's
    ``A_v = N/b_hat``), as ``S_dot_plant`` does.
    """
    d = design(controller)
    opts = dict(options)
    opts.setdefault("k_sm", 10000.0)
    opts.setdefault("acceleration", "measured")
    opts["variant"] = variant or opts.get("variant", "derived")
    states = d.states(compensation)
    p, pn = symbolic()
    if symmetric:
        pn = SimpleNamespace(**{**vars(pn), "A2": pn.A1})
    pc, cn = symbolic("c") if split else (None, pn)  # the design model's parameters
    g = ca.SX.sym("g", len(d.gains))
    gn = {n: g[i] for i, n in enumerate(d.gains)}
    plant = [ca.SX.sym(n) for n in PLANT]
    xi = [ca.SX.sym(n) for n in states]
    ref = [ca.SX.sym(n) for n in REF]
    xd4 = ca.SX.sym("xd4")
    P1, P2, v_p, x_p, z = plant
    # the true acceleration does not depend on A_v: get it once with A_v = 0
    P1d0, P2d0, a_true = plant_rates(P1, P2, v_p, x_p, z, 0.0, pn)[:3]
    m = Measurement(x_p, v_p, a_true, P1, P2, tuple(ref))
    res = d.evaluate(m, dict(zip(states, xi)), SimpleNamespace(**gn), cn, compensation, opts)
    _, b_plus, b_minus = pneumatic_terms(m, cn)
    A_v = res.N / control_gain(res.N, b_plus, b_minus)  # the law's b_hat (5.16)-(5.18)
    P1d, P2d, vd, xd_, zd, F_f = plant_rates(P1, P2, v_p, x_p, z, A_v, pn)
    S = ca.vertcat(*plant, *xi, *ref)
    rest = [vd, xd_, zd, *[res.state_rates[n] for n in states], *ref[1:], xd4]
    p_term = load_rate(P1d0, P2d0, pn)  # the plant's P_L' at A_v = 0: (5.14) with two areas
    pressures = (P1d, P2d) if split else design_pressure_rates(p_term + res.N, pn)  # (5.18) with b_hat = b
    S_dot = ca.vertcat(*pressures, *rest)
    S_dot_plant = ca.vertcat(P1d, P2d, *rest)
    names = PLANT + states + REF
    sym = SimpleNamespace(**dict(zip(names, list(plant) + xi + ref)), xd4=xd4, **gn,
                          **{n: getattr(cn, n) for n in vars(cn)})
    signals = {**res.signals, "A_v": A_v, "N": res.N, "F_f": F_f, "a_true": a_true, "p": p_term,
               "P_L_dot_plant": load_rate(P1d, P2d, pn), "b_law": (b_plus, b_minus),
               "b_plant": tuple(plant_b(P1, P2, v_p, x_p, z, pn, d) for d in (1.0, -1.0))}
    return Field(S, S_dot, names, sym, p, g, signals, ca.vertcat(xd4), S_dot_plant, pc)
