"""Single-rod cylinders (SPEC §6): two piston areas in the plant, the design model and the
parameter file, and the bit-identity of every two-area expression for ``A1 == A2``.

The design-model identity is the one the laws rest on: along the plant (adiabatic chambers,
``alpha = r``, orifice area ``A_v``) the load pressure ``P_L = (P1 - P2) + kappa (P1 - P_atm)``
obeys ``P_L' = p + b A_v`` (5.18) with the two-area (5.14) and (5.17) of
:mod:`pneucas.controllers.base`.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from pneucas.controllers.base import Measurement, area_ratios, load_pressure, pneumatic_terms
from pneucas.params import ParameterError, Params, initial_pressures, load, symbolic
from pneucas.plant import equations
from pneucas.plant import piston, valve

SMALL = Path(__file__).with_name("data") / "small_cylinder.toml"
P = Params.canonical()


@pytest.fixture(scope="module")
def small() -> Params:
    return load(SMALL)


def _design_model_functions():
    """``(x, u, p) -> (P_L' along the plant, p + b A_v, A2 P_L, plant force)`` over symbols."""
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u")
    pv, ns = symbolic()
    eq = equations(x, u, ns, "lugre")
    x_v, P1, P2, v_p, x_p, _ = (x[i] for i in range(6))
    m = Measurement(x_p, v_p, 0.0, P1, P2, (0.0, 0.0, 0.0, 0.0))
    P_L = load_pressure(m, ns)
    dP_L = ca.jtimes(P_L, x, ca.vertcat(*eq["xdot"]))  # CasADi's time derivative along the plant
    dP_L = ca.substitute(dP_L, ns.alpha, ns.r)  # the design model's chambers are adiabatic
    p_term, b_plus, b_minus = pneumatic_terms(m, ns)
    A_v = valve.orifice_area(x_v, ns.w, ns.x_v_max)
    model = p_term + ca.if_else(A_v >= 0, b_plus, b_minus) * A_v  # (5.18)
    force = piston.pneumatic_force(P1, P2, ns.P_atm, ns.A1, ns.A2)
    return ca.Function("dm", [x, u, pv], [dP_L, model, P_L * ns.A2, force])


def _random_states(rng, p, n):
    """States inside the stroke, pressures in [1.2 P_atm, 0.9 P_s] (the flux floor of base.py inactive)."""
    lo, hi = 1.2 * p.P_atm, 0.9 * p.P_s
    return np.column_stack([rng.uniform(-p.x_v_max, p.x_v_max, n), rng.uniform(lo, hi, n), rng.uniform(lo, hi, n),
                            rng.uniform(-1.0, 1.0, n), rng.uniform(-0.45, 0.45, n) * p.L, rng.uniform(-1e-4, 1e-4, n)])


@pytest.mark.parametrize("areas", [(4.909e-4, 4.123e-4), (10.6e-4, 6.0e-4), (3e-4, 5e-4)])
def test_load_pressure_rate_is_the_two_area_design_model(areas):
    """P_L' (CasADi's derivative along the plant) = p + b A_v, for A1 != A2, at 400 random states
    (both signs of A_v): agreement to rounding, |diff| <= 1e-12 of the largest term."""
    f = _design_model_functions()
    p = P.replace(A1=areas[0], A2=areas[1], alpha=P.r)
    X = _random_states(np.random.default_rng(7), p, 400)
    dP_L, model, force_L, force = (np.asarray(o).ravel() for o in f.map(400)(X.T, 0.0, np.tile(p.vector()[:, None], 400)))
    scale = np.abs(model) + np.abs(dP_L) + 1.0
    assert np.max(np.abs(dP_L - model) / scale) < 1e-12
    np.testing.assert_allclose(force_L, force, rtol=1e-13, atol=1e-9)  # A2 P_L is the piston force
    assert (X[:, 0] > 0).any() and (X[:, 0] < 0).any()


def test_design_model_hand_values(small):
    """The small cylinder at x_p = 20 mm, v_p = 0.1 m/s, P1 = 4 bar, P2 = 3 bar (absolute):

    kappa = (4.909 - 4.123)/4.123 = 0.1906379..., lam = 1.1906379...;
    P_L = 1e5 + 0.1906379 * (4e5 - 101325) = 156938.770 Pa;
    V1 = 2.5e-6 + 4.909e-4 * 0.12 = 6.1408e-5, V2 = 2.5e-6 + 4.123e-4 * 0.08 = 3.5484e-5 m^3;
    p = -1.4 * 0.1 * (A1^2 * 4e5/V1 + A2^2 * 3e5/V2)/A2 = -1.4 * 0.1 * (1569.7118 + 1437.1857)/4.123e-4
      = -1.0210220e6 Pa/s;
    b+ = r R T (A1 psi(P_s, P1)/V1 + A2 psi(P2, P_atm)/V2)/A2 with the SPEC §1 nozzle,
      psi(701325, 4e5) = 1141.13592 (subsonic, ratio 0.570), psi(3e5, 101325) = 490.047298 (choked)
      kg/(m^2 s): b+ = 4.3317042e12 Pa/(m^2 s).
    """
    x_p, v, P1, P2 = 0.02, 0.1, 4.0e5, 3.0e5
    pv, ns = symbolic()
    m = Measurement(x_p, v, 0.0, P1, P2, (0.0, 0.0, 0.0, 0.0))
    ratios = area_ratios(ns)
    f = ca.Function("h", [pv], [load_pressure(m, ns), *pneumatic_terms(m, ns)[:2], ratios.kappa, ratios.lam])
    P_L, p_term, b_plus, kappa, lam = (float(o) for o in f(small.vector()))
    assert kappa == pytest.approx(0.786 / 4.123, rel=1e-13)
    assert lam == pytest.approx(4.909 / 4.123, rel=1e-15)
    assert P_L == pytest.approx(156938.770313, rel=1e-11)
    assert p_term == pytest.approx(-1.0210220459e6, rel=1e-9)
    psi1, psi2 = 1141.135924035687, 490.04729772730747
    rRT = 1.4 * 287.0 * 300.0
    assert b_plus == pytest.approx(rRT * (4.909e-4 * psi1 / 6.1408e-5 + 4.123e-4 * psi2 / 3.5484e-5) / 4.123e-4, rel=1e-12)
    assert b_plus == pytest.approx(4.3317042378e12, rel=1e-9)


def test_symmetric_two_area_expressions_are_the_thesis_bit_for_bit():
    """With A1 == A2 the two-area P_L, p, b and force perform the thesis's operations (kappa = 0.0,
    lam = 1.0 exactly): equal bit for bit to the one-area formulas, at 2000 random states."""
    x_p, v, P1, P2 = (ca.SX.sym(n) for n in ("x_p", "v", "P1", "P2"))
    pv, ns = symbolic()
    m = Measurement(x_p, v, 0.0, P1, P2, (0.0, 0.0, 0.0, 0.0))
    new = [load_pressure(m, ns) * ns.A2, *pneumatic_terms(m, ns), piston.pneumatic_force(P1, P2, ns.P_atm, ns.A1, ns.A2)]
    A = ns.A1  # the thesis's one area (A2 is the same number here)
    V1, V2 = ns.V01 + A * (ns.L / 2 + x_p), ns.V02 + A * (ns.L / 2 - x_p)
    old_p = -ns.r * A * v * (P1 / V1 + P2 / V2)  # (5.14) as before the two areas
    f_new = ca.Function("new", [x_p, v, P1, P2, pv], new)
    rng = np.random.default_rng(3)
    n = 2000
    X = [rng.uniform(-0.25, 0.25, n), rng.uniform(-2, 2, n), rng.uniform(0.9e5, 5.2e5, n), rng.uniform(0.9e5, 5.2e5, n)]
    pvals = np.tile(P.vector()[:, None], n)
    force_L, p_term, b_plus, b_minus, force = (np.asarray(o).ravel() for o in f_new.map(n)(*X, pvals))
    old = ca.Function("old", [x_p, v, P1, P2, pv], [(P1 - P2) * A, old_p]).map(n)(*X, pvals)
    np.testing.assert_array_equal(force_L, np.asarray(old[0]).ravel())
    np.testing.assert_array_equal(force, np.asarray(old[0]).ravel())
    np.testing.assert_array_equal(p_term, np.asarray(old[1]).ravel())
    assert area_ratios(P).kappa == 0.0 and area_ratios(P).lam == 1.0


# -- the parameter file ---------------------------------------------------------------------------

def test_area_alias_and_errors(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[cylinder]\nA = 9e-4\n")
    p = load(path)
    assert (p.A1, p.A2, p.A) == (9e-4, 9e-4, 9e-4)
    for text, message in [
        ("A = 9e-4\nA1 = 9e-4\n", "cylinder.A: sets both areas of a symmetric cylinder; give A or A1, not both"),
        ("A1 = 9e-4\n", "cylinder.A2: missing; a file giving A1 must give A2 too (or A alone for a symmetric cylinder)"),
        ("A2 = -1\n", "cylinder.A1: missing; a file giving A2 must give A1 too (or A alone for a symmetric cylinder)"),
        ("A1 = 9e-4\nA2 = 0.0\n", "cylinder.A2: must be > 0, got 0.0"),
    ]:
        path.write_text("[cylinder]\n" + text)
        with pytest.raises(ParameterError) as info:
            load(path)
        assert str(info.value) == f"{path}: {message}"
    q = P.replace(A1=5e-4, A2=4e-4)
    with pytest.raises(ParameterError, match=r"^cylinder.A: undefined for a single-rod cylinder \(A1 = 0.0005, A2 = 0.0004\)"):
        q.A  # noqa: B018
    assert P.replace(A=7e-4).A2 == 7e-4 and P.replace(A=7e-4).A1 == 7e-4
    with pytest.raises(ParameterError, match="give A or A2, not both"):
        P.replace(A=7e-4, A2=6e-4)


def test_small_cylinder_derived_defaults(small):
    """The fixture leaves out [initial], c_stop, C, b: they follow its own values."""
    assert small.P1_0 == (101325.0 + 701325.0) / 2  # the middle of [P_atm, P_s]
    # force balance at rest: A1 P1 - A2 P2 - P_atm (A1 - A2) = 0
    assert small.A1 * small.P1_0 - small.A2 * small.P2_0 - small.P_atm * (small.A1 - small.A2) == pytest.approx(0, abs=1e-9)
    assert small.P2_0 == pytest.approx(101325.0 + 4.909 / 4.123 * 300000.0, rel=1e-14)
    assert small.c_stop == pytest.approx(2 * 0.7 * math.sqrt(5e6 * 1.2), rel=1e-15)
    # ISO 6358 C of the 1/8 valve: the nozzle's choked flow at full opening, w x_v_max C_d sqrt(r/R (2/2.4)^6)/(rho0 sqrt(T0))
    choked = 0.002825 * 1.25e-3 * 0.7 * math.sqrt(1.4 / 287.0 * (2 / 2.4) ** 6)
    assert small.C == pytest.approx(choked / (1.185 * math.sqrt(293.15)), rel=1e-14)
    assert small.b == P.b  # r is canonical: the canonical 0.528 stays


def test_canonical_inputs_keep_canonical_derived_values(tmp_path):
    """A file changing nothing a derived default depends on keeps the canonical value bit for bit."""
    path = tmp_path / "p.toml"
    path.write_text("[friction]\nF_C = 30.0\n[valve]\nu_db = 0.4\n")
    p = load(path)
    assert (p.P1_0, p.P2_0, p.c_stop, p.C, p.b) == (305914.8, 305914.8, 4300.0, 3.9394e-8, 0.528)
    path.write_text("[gas]\nr = 1.3\nalpha = 1.3\n")
    assert load(path).b == pytest.approx((2 / 2.3) ** (1.3 / 0.3), rel=1e-15)


def test_initial_pressures_cases():
    # lam = 3 > 2: the balance from the middle would exceed P_s, so the rod side sits at P_s
    P1, P2 = initial_pressures(6e5, 1e5, 3e-4, 1e-4)
    assert P2 == 6e5 and P1 == pytest.approx(1e5 + 5e5 / 3, rel=1e-15)
    assert 3e-4 * P1 - 1e-4 * P2 - 1e5 * 2e-4 == pytest.approx(0, abs=1e-9)
    # one given: the other balances it; symmetric: equal, exactly
    assert initial_pressures(6e5, 1e5, 2e-4, 2e-4, P1_0=2.345e5) == (2.345e5, 2.345e5)
    assert initial_pressures(6e5, 1e5, 2e-4, 1e-4, P2_0=3e5)[0] == pytest.approx(2e5, rel=1e-15)
    with pytest.raises(ParameterError, match=r"^initial.P2_0: the force balance needs 900000.0 Pa, outside"):
        initial_pressures(6e5, 1e5, 2e-4, 1e-4, P1_0=5e5)


def test_canonical_supply_with_two_areas_keeps_the_thesis_cap_pressure():
    """Canonical P_s, P_atm: the cap side keeps the §6.1 305914.8 Pa, the rod side balances it;
    a rod so thick that the balance would exceed P_s (lam = 2.5) puts the rod side at P_s."""
    p = Params.from_dict({"cylinder": {"A1": 4.909e-4, "A2": 4.123e-4}})
    assert p.P1_0 == 305914.8
    assert p.P2_0 == pytest.approx(101971.6 + 4.909 / 4.123 * (305914.8 - 101971.6), rel=1e-14)
    thick = Params.from_dict({"cylinder": {"A1": 5e-4, "A2": 2e-4}})
    assert thick.P2_0 == P.P_s
    assert thick.P1_0 == pytest.approx(101971.6 + (509851.1 - 101971.6) / 2.5, rel=1e-14)


def test_save_writes_plain_descriptions(small, tmp_path):
    """save: the user's values with units and what each field is, without the thesis's commentary."""
    from pneucas.params import save

    path = tmp_path / "mine.toml"
    save(small, path)
    text = path.read_text(encoding="utf-8")
    for thesis_words in ("§", "Table", "printed", "assumed", "thesis", "22.6"):
        assert thesis_words not in text, thesis_words
    assert "A1 = 0.0004909  # m^2: piston area on the cap side (chamber 1)" in text
    assert "A2 = 0.0004123  # m^2: piston area on the rod side (chamber 2)" in text
    assert "\nA = " not in text
    assert load(path) == small
