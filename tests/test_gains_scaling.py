"""Gains carried to another cylinder (pneucas.gains.carried): each rule by hand, the identity
bit for bit, and the invariance the rules are built for: on a cylinder that is the thesis's
scaled in a known way, the carried law gives the same command at corresponding states and
the closed loop the same command and normalized error."""

from pathlib import Path

import numpy as np
import pytest

from pneucas.controllers.base import residual_deadband
from pneucas.controllers.sampled import build_controller
from pneucas.gains import CARRY_RULES, OPTIONS, GainError, Gains, carried, load_gains, shipped
from pneucas.params import Params, load
from pneucas.references import ramp_reference
from pneucas.simulate import simulate_closed_loop

ROOT = Path(__file__).resolve().parents[1]
CANON = Params.canonical()
OWN = load(ROOT / "tuning" / "own" / "cylinder.toml")
SHIPPED = sorted((ROOT / "pneucas" / "data" / "gains").glob("*.toml"))
TUNED = sorted((ROOT / "tuning" / "results").glob("*/gains.toml"))


def similar(p: Params, pi: float, a: float = 1.0, m: float = 1.0) -> Params:
    """``p`` scaled in pressure by ``pi``, area by ``a``, mass by ``m``, time kept: lengths then
    scale by ``l = pi a/m`` ((2.22): ``M v' = A P - F``), volumes and the orifice gradient by
    ``a l`` ((2.21): ``P' = r R T m'/V - r P A v/V`` with ``m' ~ w P``), forces by ``pi a``,
    bristle stiffness and damping by ``pi a/l`` (3.10), ``v_s`` by ``l``.  Every plant state
    then scales by (1, pi, pi, l, l, l) for the same input ``u(t)``."""
    l = pi * a / m
    force, stiff = pi * a, pi * a / l
    return p.replace(P_s=p.P_s * pi, P_atm=p.P_atm * pi, P1_0=p.P1_0 * pi, P2_0=p.P2_0 * pi,
                     A1=p.A1 * a, A2=p.A2 * a, M=p.M * m, L=p.L * l, V01=p.V01 * a * l, V02=p.V02 * a * l,
                     w=p.w * a * l, F_C=p.F_C * force, F_S=p.F_S * force, sigma0=p.sigma0 * stiff,
                     sigma1=p.sigma1 * stiff, sigma2=p.sigma2 * stiff, v_s=p.v_s * l,
                     k_stop=p.k_stop * stiff, c_stop=p.c_stop * stiff)


@pytest.mark.parametrize("path", SHIPPED + TUNED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_same_cylinder_is_the_identity_bit_for_bit(path):
    g = load_gains(path)
    extra = {"initial": {"sigma0_hat": 2250.0}} if g.controller == "dabsmc" else {}
    g = Gains(g.controller, g.values, g.options, observer={"P1_hat0": 250e3, "P2_hat0": 120e3}, label=g.label,
              **extra)
    for p in (CANON, OWN):
        c = carried(g, p, p)
        assert c == g
        assert c.vector().tobytes() == g.vector().tobytes()


def test_rules_cover_every_gain_with_its_unit():
    from pneucas.controllers import DESIGNS

    for name, d in DESIGNS.items():
        assert tuple(CARRY_RULES[name]) == d.gains
    assert {k for k, v in OPTIONS.items() if v[1] is float} == {"k_sm", "v_smooth", "deadband_width"}


def test_dabsmc_rules_by_hand_on_the_own_cylinder():
    g = shipped("dabsmc", "hand").with_options(v_smooth=1e-3, deadband_inverse=True, deadband_width=0.05)
    c = carried(g, CANON, OWN)
    MA = (2.0 / 6.9115e-4) / (1.91 / 10.6e-4)  # (M/A2)_own / (M/A)_thesis = 1.60594
    L = 0.16 / 0.5
    g0 = (28.0 / 3e5) / (38.5 / 4500.0)  # bristle scale F_S/sigma0: 9.333e-5 m / 8.556e-3 m
    Mr = 2.0 / 1.91
    expect = {"k1": 80.0, "k2": 80.0, "k3": 400.0, "Gamma3": 100.0,  # 1/s: unchanged
              "Gamma1": 1.8e5 * MA, "Gamma2": 3.6e4 * MA,  # (A2/M) Gamma kept
              "eta": 2e5 * MA * L,  # s ~ (M/A2) L
              "gamma0": 1e-7 * g0**2 / Mr**2, "gamma1": 1e-5 * L**2 / Mr**2, "gamma12": 1e-5 * L**2 / Mr**2}
    for k, v in expect.items():
        assert c.values[k] == pytest.approx(v, rel=1e-14), k
    assert c.values["Gamma1"] == pytest.approx(289069.776, rel=1e-8)
    # what the rules keep: (A2/M) Gamma1 = 100 1/s^2 and (A2/M) Gamma2 = 20 1/s of the hand set's comment
    assert c.values["Gamma1"] * OWN.A2 / OWN.M == pytest.approx(1.8e5 * CANON.A2 / CANON.M, rel=1e-14)
    assert c.values["Gamma2"] * OWN.A2 / OWN.M == pytest.approx(3.6e4 * CANON.A2 / CANON.M, rel=1e-14)
    # v_smooth keeps the rate floor v_smooth/g(0) of |v|/g (1/s): 0.1169 1/s on both cylinders
    assert c.options["v_smooth"] / (OWN.F_S / OWN.sigma0) == pytest.approx(1e-3 / (38.5 / 4500.0), rel=1e-14)
    # deadband_width keeps the residual deadband's share of u_db
    assert (residual_deadband(OWN.u_db, c.options["deadband_width"]) / OWN.u_db
            == pytest.approx(residual_deadband(CANON.u_db, 0.05) / CANON.u_db, rel=1e-12))
    assert c.options["deadband_width"] == pytest.approx(0.05 * 0.3 / 0.55, rel=1e-15)
    # options without a unit unchanged
    assert {k: c.options[k] for k in ("acceleration", "variant", "fhat_dot", "deadband_inverse")} == \
        {k: g.options[k] for k in ("acceleration", "variant", "fhat_dot", "deadband_inverse")}


def test_smc_cascade_rules_by_hand():
    c = carried(shipped("smc", "hand"), CANON, OWN)
    MA, L = (2.0 / 6.9115e-4) / (1.91 / 10.6e-4), 0.16 / 0.5
    assert c.values == pytest.approx({"lam": 150.0, "eta": 3.6e7 * MA * L, "phi": 200.0 * L}, rel=1e-14)
    # the layer's reaching rate k_s = (A2/M) eta/phi (1/s) kept: 100 1/s (docs/gains.md section 3)
    assert OWN.A2 / OWN.M * c.values["eta"] / c.values["phi"] == pytest.approx(
        CANON.A2 / CANON.M * 3.6e7 / 200.0, rel=1e-14)
    assert c.options["k_sm"] == pytest.approx(1e4 * 0.02 / 0.01, rel=1e-15)  # 1/k_sm kept relative to v_s
    k = carried(shipped("cascade", "hand"), CANON, OWN)
    assert k.values == pytest.approx({"k_p": 150.0, "K_D": 40.0 * 2.0 / 1.91, "lam": 50.0}, rel=1e-14)


def test_pressure_rate_gain_scales_by_the_pressure_range_on_a_pressure_scaled_cylinder():
    # pressures x2 (and, time kept, lengths x2): eta in Pa/s doubles with P_s - P_atm, the 1/s gains stay
    t = similar(CANON, 2.0)
    ratio = (t.P_s - t.P_atm) / (CANON.P_s - CANON.P_atm)
    assert ratio == pytest.approx(2.0, rel=1e-15)
    for ctrl in ("smc", "dabsmc"):
        g = shipped(ctrl, "hand")
        assert carried(g, CANON, t).values["eta"] == pytest.approx(g.values["eta"] * ratio, rel=1e-14)
    assert carried(shipped("dabsmc", "hand"), CANON, t).values["Gamma1"] == pytest.approx(1.8e5, rel=1e-14)


def test_initial_estimates_and_observer_start_keep_their_relative_offsets():
    g = Gains("dabsmc", shipped("dabsmc", "hand").values, {},
              {"sigma0_hat": 2250.0, "sigma1_hat": 150.0, "sigma12_hat": 91.5}, {"P1_hat0": 250e3, "P2_hat0": 280e3})
    c = carried(g, CANON, OWN)
    assert c.initial["sigma0_hat"] == pytest.approx(0.5 * 3e5, rel=1e-15)  # 50 % below the model, as the source
    assert c.initial["sigma1_hat"] == pytest.approx(150.0 / 93.13 * 150.0, rel=1e-15)
    assert c.initial["sigma12_hat"] == pytest.approx(91.5 / (93.13 + 89.86) * 190.0, rel=1e-15)
    for key, P0 in (("P1_hat0", "P1_0"), ("P2_hat0", "P2_0")):
        src = (getattr(CANON, P0) - g.observer[key]) / (getattr(CANON, P0) - CANON.P_atm)
        dst = (getattr(OWN, P0) - c.observer[key]) / (getattr(OWN, P0) - OWN.P_atm)
        assert dst == pytest.approx(src, rel=1e-12), key
    # the own cylinder's chamber 1 starts at 351325 Pa (middle of [P_atm, P_s]): 250 kPa there is 27.4 %
    # of 250 kPa gauge below, 68.5 kPa
    assert c.observer["P1_hat0"] == pytest.approx(351325.0 - 55914.8 / 203943.2 * 250e3, rel=1e-12)


def test_values_without_a_scale_are_refused_in_one_line():
    g = shipped("backstepping", "hand").with_options(deadband_width=0.05)
    with pytest.raises(GainError, match=r"^options\.deadband_width: .* no deadband \(u_db = 0\)"):
        carried(g, CANON.replace(u_db=0.0), OWN)
    assert carried(g, CANON, OWN.replace(u_db=0.0)).options["deadband_width"] == 0.0  # no deadband: no smoothing
    d = Gains("dabsmc", shipped("dabsmc", "hand").values, initial={"sigma1_hat": 10.0})
    with pytest.raises(GainError, match=r"^initial\.sigma1_hat: .* nominal value is 0$"):
        carried(d, CANON.replace(sigma1=0.0), OWN)


# -- invariance: the law at corresponding states, and the closed loop ---------------------------------

CASES = [  # controller, compensation, gain set, options, similarity (pi, a, m) under which the law is invariant
    ("smc", "model", "hand", {"deadband_inverse": True, "deadband_width": 0.05}, (2.0, 1.5, 0.8)),
    ("cascade", "model", "hand", {}, (2.0, 1.0, 1.0)),
    ("backstepping", "model", "hand", {}, (2.0, 1.0, 1.0)),
    ("dabsmc", "adaptive", "hand", {"v_smooth": 1e-3}, (2.0, 1.5, 1.0)),
    ("dabsmc", "adaptive", "hand", {"variant": "derived", "acceleration": "measured"}, (0.7, 2.0, 1.0)),
]


@pytest.mark.parametrize("ctrl,comp,which,options,factors", CASES)
def test_carried_law_gives_the_same_command_at_corresponding_states(ctrl, comp, which, options, factors):
    """``u`` equal and state rates scaled at 200 random states: lengths x l, pressures x pi, bristle
    states x l, the sigma estimates x pi a/l (N/m and N s/m).

    The families: SMC and DAB-SMC have no term mixing units; DAB-SMC's observer injections
    ``e2/M`` (5.107)-(5.108) need the mass kept (m = 1); backstepping's ``-(A/M) e2`` (5.80) and
    cascade's ``-A s`` (5.54), the Lyapunov cancellations of sums of unlike squares, need areas
    and mass kept (a = m = 1)."""
    pi, a, m = factors
    l = pi * a / m
    t = similar(CANON, *factors)
    g = shipped(ctrl, which).with_options(**options)
    c = carried(g, CANON, t)
    law = build_controller(ctrl, comp, options=g.options).law
    law_t = build_controller(ctrl, comp, options=c.options).law
    rng = np.random.default_rng(7)
    states = {"model": ("z_hat",), "adaptive": ("z0_hat", "z1_hat", "sigma0_hat", "sigma1_hat", "sigma12_hat")}[comp]
    xi_scale = np.array([l if n.startswith("z") else pi * a / l for n in states])
    m_scale = np.array([l, l, l, pi, pi, l, l, l, l])
    for _ in range(200):
        x_p, v, acc = rng.uniform(-0.2, 0.2), rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)
        P1, P2 = rng.uniform(1.1e5, 5e5, 2)
        ref = [x_p + rng.uniform(-5e-3, 5e-3), v + rng.uniform(-0.02, 0.02), rng.uniform(-2, 2), rng.uniform(-20, 20)]
        meas = np.array([x_p, v, acc, P1, P2, *ref])
        z = rng.uniform(-1, 1) * CANON.F_S / CANON.sigma0
        xi = {"z_hat": z, "z0_hat": z, "z1_hat": 0.8 * z, "sigma0_hat": 4500.0 * rng.uniform(0.5, 1.5),
              "sigma1_hat": 93.13 * rng.uniform(0.5, 1.5), "sigma12_hat": 183.0 * rng.uniform(0.5, 1.5)}
        xi = np.array([xi[n] for n in states])
        u_s, r_s = (np.asarray(v).ravel() for v in law(xi, meas, g.vector(), CANON.vector()))
        u_t, r_t = (np.asarray(v).ravel() for v in law_t(xi * xi_scale, meas * m_scale, c.vector(), t.vector()))
        assert u_t == pytest.approx(u_s, rel=1e-9, abs=1e-12)
        assert r_t == pytest.approx(r_s * xi_scale, rel=1e-8, abs=1e-12 * np.abs(r_s * xi_scale).max())


@pytest.mark.parametrize("ctrl,comp,which,options", [
    ("smc", "model", "hand", {}),
    ("cascade", "model", "hand", {}),
    ("backstepping", "model", "hand", {"deadband_inverse": True, "deadband_width": 0.05}),
    ("dabsmc", "adaptive", "hand_stage2", {}),
    ("dabsmc", "adaptive", "hand", {}),
])
def test_carried_closed_loop_has_the_same_normalized_error_on_a_scaled_cylinder(ctrl, comp, which, options):
    """Thesis cylinder vs the thesis's with pressures and lengths x1.6 (areas, mass, time kept),
    reference scaled by 1.6: e/1.6 and u agree over 1.5 s of the ramp, through the start from
    rest, stick-slip, the deadband and DAB-SMC's eta sign(s), to 1e-9 of the largest value
    (measured: 2e-13 to 2e-11, rounding amplified by the loop)."""
    k = 1.6
    t = similar(CANON, k)
    g = shipped(ctrl, which).with_options(**options)
    steps = [(0.0, 0.1), (4.0, -0.05)]
    levels = np.cumsum([h for _, h in steps])
    ref_s = ramp_reference(levels.tolist(), [tau for tau, _ in steps], 2.0, "ramp_s")
    ref_t = ramp_reference((levels * k).tolist(), [tau for tau, _ in steps], 2.0, "ramp_t")
    r_s = simulate_closed_loop(ctrl, ref_s, g, params=CANON, compensation=comp, duration=1.5)
    r_t = simulate_closed_loop(ctrl, ref_t, carried(g, CANON, t), params=t, compensation=comp, duration=1.5)
    assert np.abs(r_s.e).max() > 1e-6  # the loop does something to compare
    assert np.abs(r_t.e / k - r_s.e).max() <= 1e-9 * np.abs(r_s.e).max()
    assert np.abs(r_t.u - r_s.u).max() <= 1e-9 * np.abs(r_s.u).max()
    assert np.abs(r_t.P1 / k - r_s.P1).max() <= 1e-12 * CANON.P_s
    assert np.abs(r_t.z / k - r_s.z).max() <= 1e-9 * np.abs(r_s.z).max()
