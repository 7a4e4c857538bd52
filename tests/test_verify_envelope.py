"""The verifier's envelope follows the parameter file: hand-computed bounds, refused boxes, the
valve-limited velocity against an independent maximisation, and the (5.17)-floor margins."""

import math

import numpy as np
import pytest
from scipy.optimize import bisect, minimize_scalar

import pneucas.lyapunov.field as field_mod
from pneucas.controllers.base import pneumatic_terms
from pneucas.gains import shipped
from pneucas.lyapunov.design_model import b_verdict, floor_verdict, margins
from pneucas.lyapunov.envelope import LIMITED, THESIS_BOX, BoxError, envelope, load_box, valve_velocity
from pneucas.lyapunov.field import build_field
from pneucas.params import Params
from pneucas.plant import chamber, flow
from pneucas.verify import VerifyError, _Models, verify

P = Params.canonical()
# bore 25 mm, stroke 200 mm, 1.2 kg, 6 bar gauge supply, a valve 1/8 the thesis's, NBR seals (issue 20)
SMALL = P.replace(P_s=701325.0, M=1.2, L=0.2, A=4.909e-4, V01=2e-6, V02=2e-6, w=0.0226 / 8, sigma0=1e5)


def _hand_v(p, P_atm=101971.6):
    # choked nozzle flux at P_s (SPEC §1), fully open orifice, volume at P_atm, smaller area
    psi = 0.7 * p.P_s / math.sqrt(300) * math.sqrt(1.4 / 287 * (2 / 2.4) ** 6)
    return p.w * 1.25e-3 * psi * 287 * 300 / P_atm / min(p.A1, p.A2)


def test_valve_velocity_by_hand_and_by_an_independent_maximisation():
    assert valve_velocity(P)["value"] == pytest.approx(18.741166077, rel=1e-9)  # worked by hand, see docs
    for p in (P, SMALL):
        v = valve_velocity(p)
        assert v["value"] == pytest.approx(_hand_v(p), rel=1e-12)
        # independently: the largest mass flow the plant's nozzle passes from P_s, over every downstream pressure
        best = minimize_scalar(lambda Pd: -float(flow.chamber_mass_flow(p.w * p.x_v_max, Pd, p.P_s, p.P_atm, p.C_d,
                                                                         p.T, p.R, p.r)),
                               bounds=(0.0, p.P_s), method="bounded", options={"xatol": 1.0})
        assert -best.fun == pytest.approx(v["m_dot_max"], rel=1e-12)
        # (2.21): at the bound the expanding chamber at P_atm with the largest inflow keeps its pressure ...
        V = p.V01 + p.A1 * p.L / 2
        rate = chamber.pressure_rate(p.P_atm, V, p.A1 * v["value"], v["m_dot_max"], p.alpha, p.R, p.T)
        assert abs(float(rate)) <= 1e-9 * p.alpha * p.P_atm * p.A * v["value"] / V
        # ... and 0.1 % faster its pressure falls at every pressure of the envelope
        Ps = np.linspace(p.P_atm, p.P_s, 101)
        fast = np.array([float(chamber.pressure_rate(x, V, p.A1 * 1.001 * v["value"], v["m_dot_max"], p.alpha, p.R, p.T))
                         for x in Ps])
        assert (fast < 0).all()


def test_envelope_of_a_file_by_hand():
    env = envelope(SMALL)
    v = _hand_v(SMALL)
    zmax = SMALL.F_S / 1e5
    c = math.sqrt(1e5 * 1.2)
    w_ref = 2 * v / 0.2
    expect = {"P1": (101971.6, 701325.0), "P_hat": (101971.6, 701325.0), "x_p": (-0.1, 0.1), "x_d": (-0.1, 0.1),
              "v_p": (-v, v), "z": (-zmax, zmax), "z0_hat": (-4 * zmax, 4 * zmax), "z1_hat": (-1.6, 1.6),
              "sigma0_hat": (0, 2e5), "sigma1_hat": (0, 2000 * c), "sigma12_hat": (-20 * c, 20 * c),
              "xd1": (-v, v), "xd2": (-v * w_ref, v * w_ref), "xd4": (-v * w_ref**3, v * w_ref**3),
              "A_v": (-0.0226 / 8 * 1.25e-3, 0.0226 / 8 * 1.25e-3), "u": (-5, 5), "alpha": (1, 1.4)}
    for name, (lo, hi) in expect.items():
        assert env[name] == pytest.approx((lo, hi), rel=1e-12), name


def test_the_thesis_box_is_a_sub_box_of_the_derived_envelope():
    derived = envelope(P.replace(M=P.M * (1 + 1e-15)))  # not the canonical file: every entry derived
    env = envelope(P)
    for name, (lo, hi) in THESIS_BOX.items():
        assert env[name] == (lo, hi)
        assert derived[name][0] <= lo <= hi <= derived[name][1], name
    assert {k: v for k, v in env.items() if k not in THESIS_BOX} == {k: v for k, v in derived.items() if k not in THESIS_BOX}


@pytest.mark.parametrize("box,message", [
    ({"x_p": (-0.1, 0.11)}, "box: x_p = [-0.1, 0.11] leaves the parameter file's limit [-0.1, 0.1]"),
    ({"P1": (2e5, 7.1e5)}, "box: P1 = [200000, 710000] leaves the parameter file's limit [101971.6, 701325]"),
    ({"P_hat": (1e5, 2e5)}, "box: P_hat = [100000, 200000] leaves the parameter file's limit [101971.6, 701325]"),
    ({"v_p": (-7.0, 1.0)}, "box: v_p = [-7, 1] leaves the parameter file's limit [-6.958176089, 6.958176089]"),
    ({"u": (0.0, 6.0)}, "box: u = [0, 6] leaves the parameter file's limit [-5, 5]"),
    ({"v_p": (1.0, -1.0)}, "box: v_p must be [lo, hi] with finite lo <= hi, got [1.0, -1.0]"),
    ({"x_p": (0.0, math.inf)}, "box: x_p must be [lo, hi] with finite lo <= hi, got [0.0, inf]"),
    ({"speed": (0.0, 1.0)}, "box: unknown coordinate 'speed'"),
])
def test_a_box_outside_the_file_is_refused_with_one_line(box, message):
    with pytest.raises(BoxError) as err:
        envelope(SMALL, box)
    text = str(err.value)
    assert text.startswith(message) and "\n" not in text
    assert isinstance(err.value, ValueError)


def test_a_box_may_narrow_limited_entries_and_widen_the_others():
    env = envelope(SMALL, {"v_p": (-0.5, 0.5), "sigma1_hat": (0.0, 1e9), "xd2": (-1e6, 1e6)})
    assert env["v_p"] == (-0.5, 0.5) and env["sigma1_hat"] == (0.0, 1e9) and env["xd2"] == (-1e6, 1e6)
    assert set(LIMITED) <= set(env)


def _charging_ratio(r, share=0.01):
    # psi(P_s, q P_s) = share * choked  <=>  q^(2/r) - q^((r+1)/r) = share^2 (r-1)/2 (2/(r+1))^((r+1)/(r-1))
    rhs = share**2 * (r - 1) / 2 * (2 / (r + 1)) ** ((r + 1) / (r - 1))
    return bisect(lambda q: q ** (2 / r) - q ** ((r + 1) / r) - rhs, (2 / (r + 1)) ** (r / (r - 1)), 1.0, xtol=1e-15)


def test_floor_margins_from_the_file():
    for p in (P, SMALL):
        m = margins(p.vector())
        assert m["charging"][0] == pytest.approx(p.P_s * (1 - _charging_ratio(p.r)), rel=1e-6)
        # exhausting: psi(P, P_atm) = 0.01 psi*(P_s), i.e. P sqrt(f(P_atm/P)) = 0.01 P_s sqrt(f(P_cr)), f the bracket
        f = lambda q: q ** (2 / 1.4) - q ** (2.4 / 1.4)  # noqa: E731
        P_cr = (2 / 2.4) ** 3.5
        Pe = bisect(lambda x: x * math.sqrt(f(max(p.P_atm / x, P_cr))) - 0.01 * p.P_s * math.sqrt(f(P_cr)),
                    p.P_atm * (1 + 1e-12), p.P_s, xtol=1e-9)
        assert m["exhausting"][0] == pytest.approx(Pe - p.P_atm, rel=1e-6)
    m = margins(P.vector())
    assert (m["charging"][1], m["exhausting"][1]) == (20.0, 100.0)  # 1.5 x 11.95 -> 20, 1.5 x 59.76 -> 100


def test_verify_decides_on_the_file():
    r = verify("cascade", params=SMALL, samples=300, starts=1)
    assert r["envelope"]["x_p"] == [-0.1, 0.1] and r["envelope"]["P1"] == [101971.6, 701325.0]
    assert r["envelope"]["v_p"][1] == pytest.approx(_hand_v(SMALL), rel=1e-12)
    assert r["envelope_bounds"]["v_p"]["source"] == "v_valve"
    by_id = {c["id"]: c for c in r["claims"]}
    assert by_id["(5.50)"]["verdict"] == "holds identically" and by_id["(5.55)"]["verdict"] == "holds under assumption"
    floor = by_id["(5.17)-floor"]
    m = margins(SMALL.vector())
    lo, hi = SMALL.P_atm + m["exhausting"][1], SMALL.P_s - m["charging"][1]  # computed from the file, not typed
    assert f"proven above the floor for P in [{lo:.10g}, {hi:.10g}] Pa" in floor["detail"]
    assert f"P_atm + {m['exhausting'][1]:g} to P_s - {m['charging'][1]:g}" in floor["detail"]
    assert floor["charging"]["inner"]["P"][1] == 701325.0 - m["charging"][1]
    assert by_id["(5.18)-b"]["verdict"] == "holds" and by_id["(5.18)-b"]["domain"]["P1"] == [lo, hi]


def test_the_floor_detail_follows_the_box_and_never_bisects_an_inverted_interval():
    m = margins(P.vector())
    v = floor_verdict(P, envelope(P, {"P": (2e5, 3e5)}))  # inside both margins: the floor is never active
    assert v.verdict == "holds" and v.evidence["charging"]["inner"]["P"] == [2e5, 3e5]
    top = floor_verdict(P, envelope(P, {"P": (P.P_s - 10.0, P.P_s)}))  # within P_s's margin (20 Pa) only
    assert top.verdict == "does not hold" and top.evidence["charging"]["inner"] == {"P": None, "method": "empty"}
    assert "proven above the floor" not in top.detail
    assert m["charging"][1] == 20.0
    with pytest.raises(BoxError, match="^box: P = "):  # above P_s: refused, not decided
        envelope(P, {"P": (P.P_s, P.P_s + 1e3)})


def _wrong_b(m, p):
    """pneumatic_terms with psi_2/V1 for psi_2/V2 in b (the mistake (5.18) cannot see past the floor)."""
    pt, bp, bm = pneumatic_terms(m, p)
    V1, V2 = chamber.volumes(m.x_p, p.V01, p.V02, p.A1, p.A2, p.L)
    rRT = p.r * p.R * p.T
    gas = (p.C_d, p.T, p.R, p.r)
    psi2_plus, psi2_minus = flow.nozzle_flux(m.P2, p.P_atm, *gas), flow.nozzle_flux(p.P_s, m.P2, *gas)
    return pt, bp + rRT * psi2_plus * (1 / V1 - 1 / V2), bm + rRT * psi2_minus * (1 / V1 - 1 / V2)


def test_a_wrong_b_in_the_law_is_refuted_where_the_floor_is_inactive(monkeypatch):
    env = envelope(P)
    verdicts = {}
    for case in ("law", "wrong"):
        build_field.cache_clear()
        if case == "wrong":
            monkeypatch.setattr(field_mod, "pneumatic_terms", _wrong_b)
        models = _Models(P, P)
        g = shipped("backstepping")
        f = models.field("backstepping", "model", g.options)
        st = models.setting(f, g, env, 500, 1, 0)
        verdicts[case] = b_verdict(f, st, P, env)
    monkeypatch.undo()
    build_field.cache_clear()
    assert verdicts["law"].verdict == "holds" and verdicts["law"].method == "identity"
    wrong = verdicts["wrong"]
    assert wrong.verdict == "does not hold" and wrong.method == "counterexample"
    point = wrong.evidence["counterexample"]["point"]
    lo, hi = wrong.domain["P1"]
    assert lo <= point["P1"] <= hi and lo <= point["P2"] <= hi  # where the floor is inactive
    assert wrong.evidence["counterexample"]["enclosure"][0] > 0 or wrong.evidence["counterexample"]["enclosure"][1] < 0


@pytest.mark.parametrize("text, suffix", [('{"v_p": [-1, 1], "v_p": [-2, 2]}', ".json"),
                                          ("v_p = [-1, 1]\nv_p = [-2, 2]\n", ".toml")])
def test_a_box_file_with_a_repeated_key_is_refused(tmp_path, text, suffix):
    path = tmp_path / ("box" + suffix)
    path.write_text(text)
    with pytest.raises(BoxError) as err:
        load_box(path)
    assert "\n" not in str(err.value) and ("'v_p' is given twice" in str(err.value) or "invalid TOML" in str(err.value))


def test_verify_refuses_what_it_cannot_decide():
    iso = P.replace(flow_model="iso6358")
    with pytest.raises(VerifyError, match=r"^params: valve.flow_model: .*'iso6358' is not supported$"):
        verify("smc", params=iso)
    with pytest.raises(VerifyError, match=r"^controller_params: valve.flow_model: .*'iso6358' is not supported$"):
        verify("smc", controller_params=iso)
    with pytest.raises(BoxError, match="^box: x_p"):
        verify("smc", params=SMALL, box={"x_p": (-0.2, 0.2)})


# -- two piston areas (SPEC §6) ----------------------------------------------------------------

SINGLE_ROD = SMALL.replace(A1=4.909e-4, A2=4.123e-4)  # bore 25 mm, rod 10 mm


def test_single_rod_envelope_q_and_minors_follow_the_file():
    r = verify("dabsmc", params=SINGLE_ROD, samples=300, starts=1)
    v = r["envelope_bounds"]["v_p"]
    assert v["A_min"] == 4.123e-4 and r["envelope"]["v_p"][1] == pytest.approx(_hand_v(SINGLE_ROD), rel=1e-12)
    # Q of (5.128) with the laws' area A2: -1/2 Hessian of -k1 e1^2 - k2 e2^2 + (A2/M) e2 e3 - k3 s^2 by hand
    g = r["gains"]
    k1, k2, k3, G1, G2, a = g["k1"], g["k2"], g["k3"], g["Gamma1"], g["Gamma2"], 4.123e-4 / 1.2
    Q = np.array([[k1 + k3 * G1**2, k3 * G1 * G2, k3 * G1], [k3 * G1 * G2, k2 + k3 * G2**2, -a / 2 + k3 * G2],
                  [k3 * G1, -a / 2 + k3 * G2, k3]])
    np.testing.assert_allclose(r["Q"], Q, rtol=1e-12)
    minors = [Q[0, 0], np.linalg.det(Q[:2, :2]), np.linalg.det(Q)]
    np.testing.assert_allclose(r["sylvester_minors"], minors, rtol=1e-6)
    by_id = {c["id"]: c for c in r["claims"]}
    # what holds for the thesis's cylinder holds with A1 != A2: the laws re-derived on P_L and A2
    assert by_id["(5.114)*"]["verdict"] == "holds identically"
    for cid in ("(5.99)*", "(5.124)*", "(5.128)*", "(5.122)", "(5.134)-k3*", "(6.13)"):
        assert by_id[cid]["verdict"] == "holds under assumption", cid
    assert {law["id"]: law["matches"] for law in r["laws"]} == {"(5.106)": True, "(5.127)/(5.131)": False,
                                                                "(5.127)-pneucas": True}


def test_single_rod_backstepping_identities_and_the_force_on_two_areas():
    r = verify("backstepping", params=SINGLE_ROD, samples=300, starts=1)
    by_id = {c["id"]: c for c in r["claims"]}
    # (5.71) e2' = (A2 P_L - F_f)/M - x_d'' + k1 e1' holds identically only if the field's force is
    # A1 P1 - A2 P2 - P_atm (A1 - A2) = A2 P_L
    assert by_id["(5.70)"]["verdict"] == by_id["(5.71)"]["verdict"] == "holds identically"
    assert by_id["(5.80)"]["verdict"] == "holds under assumption"
    assert {law["id"]: law["matches"] for law in r["laws"]} == {"(5.74)": True, "(5.80)": False, "(5.80)-pneucas": True}


def test_the_symmetric_field_is_the_two_area_field_at_equal_areas():
    from pneucas.gains import shipped
    from pneucas.lyapunov.field import build_field

    rng = np.random.default_rng(1)
    env = envelope(P)
    g = shipped("dabsmc")
    fields = [build_field("dabsmc", "adaptive", tuple(sorted(g.options.items())), symmetric=s) for s in (False, True)]
    X = np.array([[rng.uniform(*env[n]) for n in fields[0].names] for _ in range(20)]).T
    xd4 = rng.uniform(*env["xd4"], (1, 20))
    general, symmetric = ([np.asarray(o) for o in f.function("rates", [f.S_dot, f.S_dot_plant, f.signals["N"]]).map(20)(
        X, xd4, g.vector(), P.vector())] for f in fields)
    assert fields[0].names == fields[1].names
    for a, b in zip(general, symmetric):
        np.testing.assert_array_equal(a, b)  # x + 0.0 kappa, 1.0 x and x/1.0: the same doubles


# -- the design model of another file (controller_params) ---------------------------------------

def test_controller_params_equal_to_the_plant_change_nothing():
    a = verify("cascade", samples=300, starts=1)
    b = verify("cascade", samples=300, starts=1, controller_params=Params.canonical())
    assert a["claims"] == b["claims"] and a["laws"] == b["laws"] and a["notes"] == b["notes"] == []


def test_a_design_model_off_the_plant_is_decided_as_such():
    design = P.replace(M=2.1)  # the controller believes 2.1 kg, the plant has 1.91 kg
    r = verify("dabsmc", samples=300, starts=1, controller_params=design)
    assert r["notes"][0].startswith("controller_params differ from the plant in M:")
    by_id = {c["id"]: c for c in r["claims"]}
    # kinematic and design-only statements are unaffected; the ones through the plant's M are refuted
    assert by_id["(5.130)-minors"]["verdict"] == "holds identically" and by_id["(6.13)"]["holds"]
    for cid in ("(5.114)*", "(5.124)*", "(5.128)*"):
        c = by_id[cid]
        assert c["method"] == "counterexample", cid
        lo, hi = c["counterexample"]["enclosure"]
        assert lo > 0 or hi < 0
    # Q is the design's: Q23 = -A2/(2 M_design) + k3 G2
    g = r["gains"]
    assert r["Q"][1][2] == pytest.approx(-P.A2 / (2 * 2.1) + g["k3"] * g["Gamma2"], rel=1e-12)
    # the laws are re-derived on the design model alone, where they match the implementation
    assert {law["id"]: law["matches"] for law in r["laws"]}["(5.127)-pneucas"]
    # the envelope is the plant's
    assert r["envelope"] == verify("dabsmc", samples=300, starts=1)["envelope"]


def test_the_shipped_small_cylinder_file():
    from pathlib import Path

    from pneucas.params import load

    p = load(Path(__file__).parent / "data" / "small_cylinder.toml")
    r = verify("backstepping", params=p, samples=300, starts=1)
    env = r["envelope"]
    assert env["P1"] == [101325.0, 701325.0] and env["x_p"] == [-0.1, 0.1]
    assert env["v_p"][1] == pytest.approx(_hand_v(p, P_atm=101325.0), rel=1e-12)
    assert env["v_p"][1] == pytest.approx(8.3377, rel=1e-4)  # 0.0040454 kg/s at 101325 Pa over 4.123e-4 m^2
    assert env["z"][1] == pytest.approx(20.0 / 1e5, rel=1e-15)
    by_id = {c["id"]: c for c in r["claims"]}
    assert by_id["(5.71)"]["verdict"] == "holds identically" and by_id["(5.80)"]["verdict"] == "holds under assumption"
