"""Orifice flow of the plant (SPEC §1 "Normalized flow", thesis (2.3)-(2.7) with the errata).

Checked against numbers computed by hand from the SPEC formulas (the arithmetic is written out
next to each literal), against the independent piecewise reference of ``reference_plant.py``,
and for the structural properties the SPEC demands: ``P_cr = 0.528`` for ``r = 1.4``, continuity
and zero slope in the pressure ratio at ``P_cr`` from both sides, zero flow at equal pressures,
antisymmetry under reversal, and no NaN anywhere (negative, zero, tiny and huge pressures).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the reference lives beside the tests
import reference_plant as ref  # noqa: E402
from pneucas import Params  # noqa: E402
from pneucas.plant import flow  # noqa: E402

P = Params.canonical()
GAS = (P.C_d, P.T, P.R, P.r)  # nozzle_flux(P_a, P_b, C_d, T, R, r)

# psi choked from P_s, canonical numbers (SPEC §1):
#   (2/(r+1))^((r+1)/(r-1)) = (2/2.4)^6 = (5/6)^6 = 15625/46656          = 0.33489797668
#   r/R * that              = 1.4/287 * 0.33489797668 = 0.0048780488 * .. = 0.00163364867
#   sqrt(that)                                                             = 0.04041841989
#   C_d P_s / sqrt(T)       = 0.7 * 509851.1 / sqrt(300) = 356895.77 / 17.3205081 = 20605.3868882
#   psi                     = 20605.3868882 * 0.04041841989                = 832.837179328  kg/(s m^2)
PSI_CHOKED_PS = 832.8371793276507

# psi subsonic from P_s into a chamber at the initial pressure P1_0 = 305914.8 Pa:
#   q = 305914.8 / 509851.1                          = 0.60000812002 (> P_cr: subsonic)
#   q^(2/r) = q^1.428571                             = 0.48203837214
#   q^((r+1)/r) = q^1.714286                         = 0.41657953742
#   2r/(R(r-1)) = 2.8/(287*0.4) = 2.8/114.8          = 0.02439024390
#   sqrt(0.02439024390 * (0.48203837214 - 0.41657953742)) = sqrt(0.0015965569) = 0.03995693863
#   psi = 20605.3868882 * 0.03995693863              = 823.328179288  kg/(s m^2)
PSI_SUBSONIC_PS_P10 = 823.3281792882171

# psi exhausting the chamber at P1_0 to P_atm:
#   q = 101971.6 / 305914.8 = 0.33333333 <= P_cr: choked
#   psi = C_d P1_0/sqrt(T) * 0.04041841989 = 0.7*305914.8/17.3205081 * 0.04041841989
#       = 12363.2321 * 0.04041841989 = 499.709070249  kg/(s m^2)
PSI_CHOKED_P10_PATM = 499.70907024929915


def _sym_flux():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    psi = flow.nozzle_flux(a, b, *GAS)
    return ca.Function("psi", [a, b], [psi, ca.jacobian(psi, b)], ["P_a", "P_b"], ["psi", "dpsi_dPb"])


PSI = _sym_flux()


def psi_num(P_a, P_b):
    return float(PSI(P_a, P_b)[0])


def mass_flow_fn():
    A_v, P_i = ca.SX.sym("A_v"), ca.SX.sym("P_i")
    m = flow.chamber_mass_flow(A_v, P_i, P.P_s, P.P_atm, *GAS)
    return ca.Function("mdot", [A_v, P_i], [m])


# -- hand-computed values ------------------------------------------------------------------------

def test_critical_ratio_is_0528_for_air():
    # (2/2.4)^(1.4/0.4) = (5/6)^3.5 = 0.52828178772
    assert float(flow.critical_ratio(1.4)) == pytest.approx(0.52828178772, rel=1e-10)
    assert round(float(flow.critical_ratio(1.4)), 3) == 0.528
    assert float(flow.critical_ratio(1.4)) == pytest.approx(ref.critical_ratio(1.4), rel=1e-15)


def test_choked_flux_supply_to_atmosphere_matches_hand_value():
    formula = P.C_d * P.P_s / math.sqrt(P.T) * math.sqrt(P.r / P.R * (2 / (P.r + 1)) ** ((P.r + 1) / (P.r - 1)))
    assert formula == pytest.approx(PSI_CHOKED_PS, rel=1e-13)
    assert psi_num(P.P_s, P.P_atm) == pytest.approx(PSI_CHOKED_PS, rel=1e-12)
    # choked: independent of the downstream pressure below P_cr P_u (including vacuum)
    for P_d in (0.0, 1.0, 0.2 * P.P_s, 0.5 * P.P_s, 0.528 * P.P_s):
        assert psi_num(P.P_s, P_d) == pytest.approx(PSI_CHOKED_PS, rel=1e-12)
    assert ref.psi(P.P_s, P.P_atm, P) == pytest.approx(PSI_CHOKED_PS, rel=1e-13)


def test_subsonic_flux_matches_hand_value():
    assert psi_num(P.P_s, P.P1_0) == pytest.approx(PSI_SUBSONIC_PS_P10, rel=1e-12)
    assert ref.psi(P.P_s, P.P1_0, P) == pytest.approx(PSI_SUBSONIC_PS_P10, rel=1e-13)


def test_exhaust_flux_matches_hand_value():
    assert psi_num(P.P1_0, P.P_atm) == pytest.approx(PSI_CHOKED_P10_PATM, rel=1e-12)


def test_chamber_mass_flow_switching_and_sign():
    mdot = mass_flow_fn()
    A = 1e-5  # m^2
    # charging from supply: m' = A_v psi(P_s, P_i) > 0
    assert float(mdot(A, P.P1_0)) == pytest.approx(A * PSI_SUBSONIC_PS_P10, rel=1e-12)
    # exhausting (A_v < 0): m' = A_v psi(P_i, P_atm) < 0
    assert float(mdot(-A, P.P1_0)) == pytest.approx(-A * PSI_CHOKED_P10_PATM, rel=1e-12)
    # chamber above supply while "charging": the flow reverses into the supply line
    assert float(mdot(A, 1.1 * P.P_s)) == pytest.approx(-A * ref.psi(1.1 * P.P_s, P.P_s, P), rel=1e-12)
    assert float(mdot(A, 1.1 * P.P_s)) < 0
    # chamber below atmosphere while exhausting: air is sucked in
    assert float(mdot(-A, 0.5 * P.P_atm)) > 0
    assert float(mdot(0.0, P.P1_0)) == 0.0


def test_nozzle_matches_piecewise_reference_on_a_grid():
    Ps = np.concatenate([np.linspace(0.3 * P.P_atm, 1.2 * P.P_s, 41), [P.P_atm, P.P_s, P.P1_0]])
    worst = 0.0
    for a in Ps:
        for b in Ps:
            want = ref.psi(a, b, P)
            got = psi_num(a, b)
            worst = max(worst, abs(got - want) / (PSI_CHOKED_PS * max(a, b) / P.P_s))
    # the package writes q^(2/r) (1 - q^((r-1)/r)), the reference q^(2/r) - q^((r+1)/r): rounding only
    assert worst < 1e-12


# -- P_cr: continuity and slope --------------------------------------------------------------------

@pytest.mark.parametrize("P_u", [P.P_atm, P.P1_0, P.P_s, 1e7])
def test_flux_continuous_with_zero_ratio_slope_at_critical_ratio(P_u):
    P_cr = float(flow.critical_ratio(P.r))
    at = psi_num(P_u, P_cr * P_u)
    choked = P.C_d * P_u / math.sqrt(P.T) * math.sqrt(P.r / P.R * (2 / (P.r + 1)) ** ((P.r + 1) / (P.r - 1)))
    assert at == pytest.approx(choked, rel=1e-13)
    scale = at / P_cr  # natural scale of d psi / d q
    for delta in (1e-3, 1e-5, 1e-7):
        below = psi_num(P_u, P_cr * (1 - delta) * P_u)  # choked side
        above = psi_num(P_u, P_cr * (1 + delta) * P_u)  # subsonic side
        # continuity: the subsonic branch has its maximum at P_cr, so the jump is O(delta^2)
        assert abs(below - at) <= 1e-13 * at
        assert abs(above - at) <= 10 * delta**2 * at + 1e-13 * at
        # slope d psi/d q = P_u d psi/d P_d: exactly 0 on the choked side, O(delta) on the subsonic side
        slope_below = float(PSI(P_u, P_cr * (1 - delta) * P_u)[1]) * P_u
        slope_above = float(PSI(P_u, P_cr * (1 + delta) * P_u)[1]) * P_u
        assert slope_below == 0.0
        assert abs(slope_above) <= 10 * delta * scale
        # one-sided finite differences at P_cr, from below and from above, tend to zero
        fd_below = (at - below) / delta / P_cr
        fd_above = (above - at) / delta / P_cr
        assert abs(fd_below) <= 10 * delta * scale + 1e-13 * at / (delta * P_cr)
        assert abs(fd_above) <= 10 * delta * scale + 1e-13 * at / (delta * P_cr)
    # the slope exactly at P_cr (casadi's derivative of the clip picks one side): zero up to rounding
    assert abs(float(PSI(P_u, P_cr * P_u)[1]) * P_u) <= 1e-6 * scale
    # the test has teeth: well inside the subsonic range the slope is large and negative
    assert float(PSI(P_u, 0.8 * P_u)[1]) * P_u < -0.5 * scale


def test_central_difference_slope_in_ratio_vanishes_at_critical_ratio():
    P_cr = float(flow.critical_ratio(P.r))
    eps = 1e-6
    d = (psi_num(P.P_s, (P_cr + eps) * P.P_s) - psi_num(P.P_s, (P_cr - eps) * P.P_s)) / (2 * eps)
    assert abs(d) < 1e-4 * PSI_CHOKED_PS / P_cr
    d_ref = (ref.psi(P.P_s, (P_cr + eps) * P.P_s, P) - ref.psi(P.P_s, (P_cr - eps) * P.P_s, P)) / (2 * eps)
    assert abs(d_ref) < 1e-4 * PSI_CHOKED_PS / P_cr


# -- equal pressures, reversal, NaN-freedom --------------------------------------------------------

PRESSURE_GRID = np.unique(np.concatenate([
    [-1e5, -1e3, -1.0, -1e-300, 0.0, 1e-300, 1e-12, 1e-6, 1.0, 1e3, P.P_atm, P.P1_0, P.P_s, 1e6, 5e6, 1e7],
    np.linspace(-1e5, 1e7, 57),
]))


def test_zero_flux_at_equal_pressures():
    for p_ in PRESSURE_GRID:
        assert psi_num(p_, p_) == 0.0
    mdot = mass_flow_fn()
    A = P.w * P.x_v_max
    assert float(mdot(A, P.P_s)) == 0.0  # charging a chamber already at supply
    assert float(mdot(-A, P.P_atm)) == 0.0  # exhausting a chamber already at atmosphere


def test_flux_is_antisymmetric_under_reversal():
    rng = np.random.default_rng(1)
    pairs = rng.uniform(-1e5, 1e7, size=(300, 2))
    pairs[:100] = rng.uniform(0.5 * P.P_atm, 1.1 * P.P_s, size=(100, 2))
    for a, b in pairs:
        fab, fba = psi_num(a, b), psi_num(b, a)
        assert fab == -fba
        if a > 0 and b > 0:
            assert np.sign(fab) == np.sign(a - b)
            assert fab == pytest.approx(ref.psi(a, b, P), rel=1e-12, abs=1e-12 * PSI_CHOKED_PS)


def test_no_nan_on_pressure_grid():
    a, b = np.meshgrid(PRESSURE_GRID, PRESSURE_GRID)
    a, b = a.ravel(), b.ravel()
    vals = np.asarray(PSI.map(a.size)(a[None, :], b[None, :])[0]).ravel()
    assert np.all(np.isfinite(vals))
    # huge pressures give huge, finite fluxes; non-positive pressure pairs give a finite value
    assert np.max(np.abs(vals)) < 2 * PSI_CHOKED_PS * 1e7 / P.P_s

    mdot = mass_flow_fn()
    A_grid = np.array([-1.3 * P.w * P.x_v_max, -P.w * P.x_v_max, -1e-12, -0.0, 0.0, 1e-12, P.w * P.x_v_max, 1.3 * P.w * P.x_v_max])
    Av, Pi = np.meshgrid(A_grid, PRESSURE_GRID)
    Av, Pi = Av.ravel(), Pi.ravel()
    m = np.asarray(mdot.map(Av.size)(Av[None, :], Pi[None, :])).ravel()
    assert np.all(np.isfinite(m))
    assert np.all(m[Av == 0.0] == 0.0)
