"""Test power for :mod:`pneucas.controllers.base` (issue 21 item 8, group A; ``docs/mutation.md``
section A).

Written against mutants the suite let through: the refusal of an ISO 6358 controller model and
the nozzle it proposes instead, and the 1 % floor of ``psi`` in (5.17), which no test reached
(the other tests keep the pressures strictly inside ``(P_atm, P_s)``).  The expected values use
the plant's flow functions (:mod:`pneucas.plant.flow`) and the chamber volumes written out here.
"""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca
import pytest

from pneucas.controllers.base import Measurement, check_design_valve, control_gain, pneumatic_terms
from pneucas.params import Params, load, symbolic
from pneucas.plant import flow

SMALL = load(Path(__file__).with_name("data") / "small_cylinder.toml")


def _terms():
    pc, pc_ns = symbolic("c")
    x, v, P1, P2 = (ca.SX.sym(n) for n in ("x", "v", "P1", "P2"))
    m = Measurement(x, v, 0.0, P1, P2, (0.0, 0.0, 0.0, 0.0))
    return ca.Function("terms", [x, v, P1, P2, pc], list(pneumatic_terms(m, pc_ns)))


def _psi(P_a, P_b, p):
    return float(flow.nozzle_flux(P_a, P_b, p.C_d, p.T, p.R, p.r))


@pytest.mark.parametrize("p", [Params.canonical(), SMALL], ids=["thesis", "single-rod"])
@pytest.mark.parametrize("x_p", [0.0, 0.03])
def test_the_psi_floor_is_one_percent_of_the_choked_supply_flux(p, x_p):
    """With ``P1 = P_s`` and ``P2 = P_atm`` (or estimates beyond them) neither chamber flows for
    ``A_v >= 0``: both ``psi`` of ``b+`` sit on the floor ``0.01 psi(P_s -> 0)`` (choked), while
    ``b-`` has both chambers choked from ``P_s`` to ``P_atm``; (5.17) with two areas."""
    V1 = p.V01 + p.A1 * (p.L / 2 + x_p)
    V2 = p.V02 + p.A2 * (p.L / 2 - x_p)
    lam, rRT = p.A1 / p.A2, p.r * p.R * p.T
    floor = 0.01 * _psi(p.P_s, 0.0, p)
    assert p.P_atm / p.P_s < flow.critical_ratio(p.r)  # P_s -> P_atm is choked: psi(P_s, P_atm) = psi(P_s, 0)
    f = _terms()
    for P1, P2 in ((p.P_s, p.P_atm), (1.05 * p.P_s, 0.9 * p.P_atm)):
        _, b_plus, b_minus = (float(o) for o in f(x_p, 0.0, P1, P2, p.vector()))
        assert b_plus == pytest.approx(rRT * floor * (lam / V1 + 1 / V2), rel=1e-12)
        if P1 == p.P_s:
            assert b_minus == pytest.approx(rRT * _psi(p.P_s, p.P_atm, p) * (lam / V1 + 1 / V2), rel=1e-12)
            assert b_plus / b_minus == pytest.approx(0.01, rel=1e-12)
    # the mirror case for A_v < 0: P1 = P_atm does not exhaust, P2 = P_s is not charged
    _, b_plus, b_minus = (float(o) for o in f(x_p, 0.0, p.P_atm, p.P_s, p.vector()))
    assert b_minus == pytest.approx(rRT * floor * (lam / V1 + 1 / V2), rel=1e-12)
    assert b_plus == pytest.approx(rRT * _psi(p.P_s, p.P_atm, p) * (lam / V1 + 1 / V2), rel=1e-12)


def test_p_term_by_hand_with_two_areas():
    """(5.14) with two areas: ``p = -r A2 v (lam^2 P1/V1 + P2/V2)``."""
    p, x_p, v, P1, P2 = SMALL, -0.04, 0.31, 4.2e5, 2.9e5
    V1, V2 = p.V01 + p.A1 * (p.L / 2 + x_p), p.V02 + p.A2 * (p.L / 2 - x_p)
    expected = -p.r * p.A2 * v * ((p.A1 / p.A2) ** 2 * P1 / V1 + P2 / V2)
    assert float(_terms()(x_p, v, P1, P2, p.vector())[0]) == pytest.approx(expected, rel=1e-12)


def test_control_gain_takes_the_branch_of_the_demands_sign():
    for N, expected in ((1e6, 2.0), (0.0, 2.0), (-1e-300, 3.0), (-5.0, 3.0)):
        assert float(control_gain(N, 2.0, 3.0)) == expected


def test_an_iso6358_controller_model_is_refused_with_the_equivalent_nozzle():
    """The message's ``C_d w`` is the nozzle whose choked flow at full opening equals the ISO
    valve's: ``C_d w x_v_max psi1(P_s -> 0) = C rho0 P_s sqrt(T0/T)`` with ``psi1`` the nozzle
    flux per unit ``C_d`` (computed here with the plant's flow functions at ``P_s``)."""
    check_design_valve(Params.canonical())  # the nozzle passes
    for p in (Params.canonical().replace(flow_model="iso6358"), SMALL.replace(flow_model="iso6358")):
        with pytest.raises(ValueError) as err:
            check_design_valve(p)
        message = str(err.value)
        assert "\n" not in message and message.startswith("controller model: valve.flow_model = 'iso6358'")
        iso = float(flow.iso6358_flow(p.P_s, 0.0, p.C, p.b, p.m, p.T))  # kg/s, fully open, choked
        per_cdw = p.x_v_max * float(flow.nozzle_flux(p.P_s, 0.0, 1.0, p.T, p.R, p.r))  # kg/s per m of C_d w
        quoted = float(re.search(r"C_d w = ([0-9.e+-]+) m\)", message).group(1))
        assert quoted == pytest.approx(iso / per_cdw, rel=5e-4)  # printed to 4 significant digits


def test_the_law_interface_records_are_immutable():
    """A law cannot alter the measurement its caller holds (the classic laws build a new one with
    ``dataclasses.replace`` for the model acceleration), nor a result or the area ratios."""
    import dataclasses

    from pneucas.controllers.base import AreaRatios, LawResult

    records = (Measurement(0.0, 0.0, 0.0, 3e5, 2e5, (0.0, 0.0, 0.0, 0.0)), LawResult(1.0), AreaRatios(0.0, 1.0))
    for record, field in zip(records, ("a_p", "N", "kappa")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(record, field, 5.0)
    assert dataclasses.replace(records[0], a_p=2.0).a_p == 2.0 and records[0].a_p == 0.0
