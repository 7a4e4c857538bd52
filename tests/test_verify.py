"""The verifier decides soundly: exact identities, enclosing intervals, proven counterexamples."""

import json
import re
import subprocess
import sys
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from pneucas.controllers.base import load_pressure
from pneucas.gains import shipped
from pneucas.lyapunov.bnb import prove_le
from pneucas.lyapunov.check import Claim, Setting, decide
from pneucas.lyapunov.claims import dabsmc_errors
from pneucas.lyapunov.envelope import envelope
from pneucas.lyapunov.exact import is_identity
from pneucas.lyapunov.field import build_field
from pneucas.lyapunov.interval import evaluate
from pneucas.lyapunov.laws import compare_terms, solve_affine
from pneucas.lyapunov.sylvester import Q_derived, Q_printed, sylvester
from pneucas.lyapunov.tape import Tape
from pneucas.params import Params
from pneucas.verify import VerifyError, summary, verify

P = Params.canonical()
x, y = ca.SX.sym("x"), ca.SX.sym("y")
XY = ca.vertcat(x, y)


# -- exact identities -------------------------------------------------------------------------

def test_identities_with_atoms():
    assert is_identity(ca.fabs(x) - x * ca.sign(x), [x], {}).zero
    assert is_identity(ca.fmax(x, y) - ca.if_else(x >= y, x, y), [XY], {}).zero
    assert is_identity(ca.sign(-x) + ca.sign(x), [x], {}).zero
    assert is_identity((x + y) ** 3 - x**3 - 3 * x**2 * y - 3 * x * y**2 - y**3, [XY], {}).zero
    r = is_identity((x + y) ** 2 - x**2 - 2 * x * y - y**2, [XY], {})
    assert r.zero and 0 < r.bound < 1e-50 and r.degree >= 2


def test_non_identities_are_found_however_small_or_thin():
    # a residual 1e-300 of the terms, and a saturation 1 Pa wide in place of sign(x)
    assert not is_identity((x + y) ** 2 - x**2 - 2 * x * y - y**2 + 1e-300 * x * y, [XY], {}).zero
    assert not is_identity(ca.fmin(ca.fmax(x / 1.0, -1), 1) - ca.sign(x), [x], {}).zero
    assert not is_identity(ca.exp(x) * ca.exp(y) - ca.exp(x + y), [XY], {}).zero  # atoms: not recognized


def test_fixed_inputs_are_exact_rationals():
    # 0.1 + 0.2 - 0.3 is not 0 in floating point, nor as the rationals of the three doubles
    k = ca.SX.sym("k", 3)
    assert not is_identity(k[0] + k[1] - k[2], [k], {0: [0.1, 0.2, 0.3]}).zero
    assert is_identity(k[0] + k[1] - k[2], [k], {0: [0.5, 0.25, 0.75]}).zero
    assert is_identity(k[0] * x - x * k[0] + k[2] * 0, [k, x], {0: [1e300, 1e300, 0.0]}).zero  # no overflow


# -- interval arithmetic ----------------------------------------------------------------------

def _enclosure(expr, lo, hi):
    tape = Tape(ca.Function("e", [XY], [expr]))
    return evaluate(tape, [np.array(lo, float).reshape(2, -1)], [np.array(hi, float).reshape(2, -1)])[0]


@pytest.mark.parametrize("expr", [x * y - x / (y + 3), ca.sqrt(x + 2) * ca.exp(-y**2), (x + 2) ** 0.7 - ca.atan(y),
                                  ca.fmax(x, y) * ca.sign(x - 0.3) + ca.if_else(x < y, x**3, ca.fabs(y))])
def test_interval_encloses_sampled_values(expr):
    rng = np.random.default_rng(1)
    lo = rng.uniform(-1, 0.5, (2, 40))
    hi = lo + rng.uniform(0, 1, (2, 40))
    elo, ehi = _enclosure(expr, lo, hi)
    f = ca.Function("f", [XY], [expr])
    for t in np.linspace(0, 1, 7):
        for u in np.linspace(0, 1, 7):
            pts = np.vstack([lo[0] + t * (hi[0] - lo[0]), lo[1] + u * (hi[1] - lo[1])])
            v = np.asarray(f.map(40)(pts)).ravel()
            assert np.all(elo <= v) and np.all(v <= ehi)


def test_rounding_is_outward_and_exact_results_stay_exact():
    lo, hi = _enclosure(x + y, [[0.1], [0.2]], [[0.1], [0.2]])
    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(float(lo[0])) <= exact <= Fraction(float(hi[0])) and lo[0] < hi[0]
    lo, hi = _enclosure(x * y, [[0.5], [4.0]], [[0.5], [4.0]])
    assert lo[0] == hi[0] == 2.0
    lo, hi = _enclosure(x * 0.0 + y, [[-1.0], [0.0]], [[1.0], [0.0]])
    assert lo[0] == hi[0] == 0.0


def test_branch_and_bound():
    out = prove_le(-ca.sumsqr(XY), XY, [-1, -1], [1, 1], ["x", "y"])
    assert out.method == "certificate" and out.boxes
    out = prove_le(x * y - 0.2, XY, [-1, -1], [1, 1], ["x", "y"])
    assert out.method == "counterexample" and out.enclosure[0] > 0 and out.value > 0
    out = prove_le(x * y + 1e-9, XY, [0, -1], [1, 1], ["x", "y"], budget=500)
    assert out.method in ("counterexample", "undecided")


def test_branch_and_bound_finds_a_planted_bump():
    # g(v) > 0 except for a dip 1 % of the box wide at v = 1.3: -|v|/g <= 0 must fail there
    v = ca.SX.sym("v")
    g = 1 + 0.0 * v - 1.5 * ca.exp(-(((v - 1.3) / 0.025) ** 2))
    out = prove_le(-ca.fabs(v) / g, v, [-2.5], [2.5], ["v"])
    assert out.method == "counterexample" and abs(out.point["v"] - 1.3) < 0.025


# -- claims -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bs():
    f = build_field("backstepping", "model")
    g = shipped("backstepping")
    st = Setting([f.S, f.extra, f.g, f.p], {2: g.vector(), 3: P.vector()}, list(f.names) + ["xd4"], envelope(P),
                 samples=500, starts=1)
    return f, st


def test_correct_claim_holds_wrong_claim_is_refuted(bs):
    f, st = bs
    y_ = f.sym
    e1 = y_.x_p - y_.x_d
    e2 = y_.v_p - y_.xd1 + y_.k1 * e1
    right = decide(Claim("right", "", f.dt(e1**2 / 2), -y_.k1 * e1**2 + e1 * e2), st)
    assert right.holds and right.method == "identity"
    wrong = decide(Claim("wrong", "", f.dt(e1**2 / 2), -y_.k1 * e1**2 + 2 * e1 * e2), st)
    assert not wrong.holds and wrong.method == "counterexample"
    cx = wrong.evidence["counterexample"]
    assert cx["enclosure"][0] > 0 or cx["enclosure"][1] < 0


def test_assumption_is_the_exact_neglected_term_however_large(bs):
    f, st = bs
    y_ = f.sym
    F, F_hat = f.signals["F_f"], f.signals["F_f_hat"]
    e1 = y_.x_p - y_.x_d
    e2 = y_.v_p - y_.xd1 + y_.k1 * e1
    alpha2 = (F_hat + y_.M * (y_.xd2 - y_.k2 * e2 - y_.k1 * (y_.v_p - y_.xd1) - e1)) / y_.A2
    e3 = load_pressure(y_, y_) - alpha2
    V2 = e1**2 / 2 + e2**2 / 2
    target = -y_.k1 * e1**2 - y_.k2 * e2**2 + y_.A2 / y_.M * e3 * e2
    neglected = e2 * (F_hat - F) / y_.M
    ok = decide(Claim("a", "", f.dt(V2), target, neglected, "F_hat = F"), st)
    assert ok.verdict == "holds under assumption" and ok.method == "identity"
    huge = 1e16 * e2 * (F_hat - F) / y_.M  # a large term hides nothing: the residual must *be* it
    bad = decide(Claim("b", "", f.dt(V2), target + 1e-8 * e1 * e2, neglected + 0 * huge, "F_hat = F"), st)
    assert not bad.holds


def test_doubled_Q_cross_term_is_refuted_despite_a_large_neglected_term():
    f = build_field("dabsmc", "adaptive", (("acceleration", "measured"),))
    g = shipped("dabsmc")
    st = Setting([f.S, f.extra, f.g, f.p], {2: g.vector(), 3: P.vector()}, list(f.names) + ["xd4"], envelope(P),
                 samples=300, starts=1)
    y_ = f.sym
    e1, e2, e3, s, V2, V3, sig = dabsmc_errors(f)
    e = ca.vertcat(e1, e2, e3)
    neglected = -s * f.dt(f.signals["F_f_hat"]) / y_.A2
    for Q, holds in ((Q_derived, True), (Q_printed, False)):
        Qs = Q(y_.k1, y_.k2, y_.k3, y_.Gamma1, y_.Gamma2, y_.A2, y_.M)
        v = decide(Claim("Q", "", f.dt(V3), -ca.mtimes([e.T, Qs, e]) - y_.eta * ca.fabs(s) + sig, neglected, "5.116"), st)
        assert v.holds == holds, v


def test_solve_affine_closed_form():
    c = ca.SX.sym("c")
    sol = solve_affine(3 * c + x**2, c, -x)  # 3c + x^2 = -x  ->  c = -(x + x^2)/3
    assert float(ca.Function("f", [x], [sol])(2.0)) == pytest.approx(-2.0)


def test_wrong_law_terms_are_reported_exactly():
    z = ca.SX.sym("z")
    X = ca.vertcat(x, y, z)
    st = Setting([X], {}, ["x", "y", "z"], {"x": (-1, 1), "y": (-1, 1), "z": (-1, 1)})
    law = 2 * x + 3 * y * z
    wrt = {"x": x, "y": y, "z": z}
    assert compare_terms(law, 2 * x + 3 * y * z, wrt, st) == []
    assert [d["signal"] for d in compare_terms(law, 2 * x - 3 * y * z, wrt, st)] == ["y", "z"]
    assert [d["signal"] for d in compare_terms(law, law + 1e-12, wrt, st)] == ["constant term"]


def test_exactly_equal_laws_match_whatever_casadi_folds():
    # d/dx (x/2 + x/5) folds to the double 0.5 + 0.2, d/dx (7 x/10) to 7 * 0.1: different doubles
    st = Setting([x], {}, ["x"], {"x": (-1, 1)})
    assert float(ca.jacobian(x / 2 + x / 5, x)) != float(ca.jacobian(7 * x / 10, x))
    assert compare_terms(x / 2 + x / 5, 7 * x / 10, {"x": x}, st) == []
    assert compare_terms(x / 3 + x / 7, 10 * x / 21, {"x": x}, st) == []
    # and laws that differ by the last bit of a constant still differ: 0.1 + 0.2 is not 0.3 in doubles
    assert [d["signal"] for d in compare_terms(0.1 * x + 0.2 * x, 0.3 * x, {"x": x}, st)] == ["x"]


def test_Q_against_hand_derivation():
    k1, k2, k3, G1, G2, A, M = 80.0, 20.0, 200.0, 0.001, 0.02, 10.6e-4, 1.91
    hand = np.array([[k1 + k3 * G1**2, k3 * G1 * G2, k3 * G1],
                     [k3 * G1 * G2, k2 + k3 * G2**2, k3 * G2 - A / (2 * M)],
                     [k3 * G1, k3 * G2 - A / (2 * M), k3]])
    np.testing.assert_allclose(np.array(ca.evalf(Q_derived(k1, k2, k3, G1, G2, A, M))), hand, rtol=1e-14)
    _, m = sylvester("derived")(k1, k2, k3, G1, G2, A, M)
    np.testing.assert_allclose(np.array(m).ravel(), [hand[0, 0], np.linalg.det(hand[:2, :2]), np.linalg.det(hand)], rtol=1e-12)


# -- reports ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def dabsmc_report():
    return verify("dabsmc", samples=500, starts=1)


def _table_rows(text):
    """The rows of ``summary``'s table: ``(id, statement cell, verdict, method)``, wrapped lines joined."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("claim ")) + 2
    rows = []
    for line in lines[start:]:
        if line.startswith("Q (derived)") or re.match(r"\(\d+\.\d s; ", line):  # the lines after the table
            break
        cells = [line[0:16], line[18:80], line[82:104], line[106:]]
        if not line.startswith(" "):
            rows.append([[c] for c in cells])
        else:
            for k, c in enumerate(cells):
                rows[-1][k].append(c)
    return [tuple("".join("".join(parts).split()) for parts in row) for row in rows]


def test_the_human_output_is_a_table_of_statement_verdict_method_and_assumption(dabsmc_report):
    text = summary(dabsmc_report)
    assert max(len(line) for line in text.splitlines()) <= 120
    header = next(line for line in text.splitlines() if line.startswith("claim "))
    assert header.split() == ["claim", "statement", "[domain];", "assumption", "verdict", "method"]
    rows = _table_rows(text)
    claims, laws = dabsmc_report["claims"], dabsmc_report["laws"]
    assert len(rows) == len(claims) + len(laws)
    squash = lambda s: "".join(s.split())  # noqa: E731  (the table wraps at spaces and words)
    for row, c in zip(rows, claims):
        assert row[0] == squash(c["id"]) and row[2] == squash(c["verdict"]) and row[3] == c["method"], (row, c["id"])
        assert row[1].startswith(squash(c["statement"])) and c["statement"], c["id"]
        assert row[1].endswith(squash("assuming " + c["assumption"]) if c["assumption"] else "]"), c["id"]
    for row, law in zip(rows[len(claims):], laws):
        assert row[0] == squash(law["id"]) and row[2] == ("matches" if law["matches"] else "DIFFERS")


def _methods_sound(r):
    for c in r["claims"]:
        assert c["method"] in ("identity", "certificate", "counterexample", "undecided"), c
        assert c["holds"] == (c["method"] in ("identity", "certificate") and c["verdict"] != "does not hold"), c
        assert "domain" in c and "assumption" in c
        if c["verdict"] == "holds under assumption":
            assert c["assumption"], c
        if c["method"] == "counterexample":  # a point proven by its enclosure, or exact rationals
            cx = c.get("counterexample", {})
            if "enclosure" in cx:
                lo, hi = cx["enclosure"]
                assert lo > 0 or hi < 0, c
            else:
                assert "entries" in cx or "minors" in cx or "closed_form" in c, c
    json.dumps(r, allow_nan=False)


def test_dabsmc_report(dabsmc_report):
    r = dabsmc_report
    _methods_sound(r)
    assert {"controller", "claims", "Q", "sylvester_minors", "positive_definite"} <= set(r)
    by_id = {c["id"]: c for c in r["claims"]}
    for cid in ("(5.114)", "(5.124)", "(5.128)", "(5.129)"):
        assert not by_id[cid]["holds"], cid
    assert by_id["(5.114)*"]["verdict"] == "holds identically"
    assert by_id["(5.130)"]["holds"] and by_id["(5.130)-minors"]["holds"] and by_id["(5.124)-signs"]["holds"]
    assert by_id["(5.122)"]["verdict"] == "holds under assumption"
    laws = {law["id"]: law for law in r["laws"]}
    assert laws["(5.127)-pneucas"]["matches"] and laws["(5.106)"]["matches"]
    assert {d["signal"] for d in laws["(5.127)/(5.131)"]["differences"]} >= {"xd2", "xd3"}
    Q = np.array(r["Q"])
    np.testing.assert_allclose(Q, Q.T)
    assert r["det_Q"] == pytest.approx(np.linalg.det(Q), rel=1e-9)
    assert r["positive_definite"] == bool(np.all(np.array(r["sylvester_minors"]) > 0))


@pytest.mark.parametrize("controller", ["smc", "cascade", "backstepping"])
def test_other_designs(controller):
    r = verify(controller, samples=500, starts=1)
    _methods_sound(r)
    by_id = {c["id"]: c for c in r["claims"]}
    # (5.18)/(5.17)-floor: the law's psi floor makes b_hat != b within 12 Pa of P_s and 60 Pa of P_atm
    refuted = {"smc": {"(5.24)"}, "cascade": set(), "backstepping": {"(5.73)"}}[controller] | {"(5.18)", "(5.17)-floor"}
    for cid in refuted:
        assert by_id[cid]["method"] == "counterexample"
    for cid, c in by_id.items():
        if cid not in refuted and "V' <= 0" not in cid:
            assert c["holds"], (cid, c)
    for law in r["laws"]:
        if law["id"].endswith("pneucas"):
            assert law["matches"], law


def test_gains_that_vanish_or_overflow():
    g = shipped("dabsmc")
    with pytest.raises(VerifyError, match="zero"):
        verify("dabsmc", g.replace(**{k: 0.0 for k in g.values if not k.startswith("gamma")}))
    with pytest.raises(VerifyError, match="overflows"):
        verify("dabsmc", g.replace(k3=1e300, Gamma1=1e300), samples=50, starts=1)


def test_dabsmc_with_a_vanishing_lead_is_undecided_not_a_crash():
    # k1 = k2 = Gamma2 = 0: lead = G2 + (M/A)(k1 + k2) = 0 and the acceleration observer divides by it
    g = shipped("dabsmc").replace(k1=0.0, k2=0.0, Gamma2=0.0).with_options(acceleration="observer")
    r = verify("dabsmc", g, samples=300, starts=1)
    by_id = {c["id"]: c for c in r["claims"]}
    for cid in ("(5.122)", "(5.134)-k3", "(5.124)*", "(5.128)*"):
        assert by_id[cid]["verdict"] == "undecided" and "vanishes identically" in by_id[cid]["detail"], cid
    law = {law["id"]: law for law in r["laws"]}["(5.127)-pneucas"]
    assert law["method"] == "undecided" and not law["matches"] and "lead" in law["detail"]
    assert not r["positive_definite"]  # Q22 Q11 - Q12^2 = 0 with k1 = k2 = 0: a zero minor


def test_huge_gains_give_strict_json_and_no_false_identity():
    r = verify("backstepping", shipped("backstepping").replace(k1=1e150, k2=1e150, k3=1e150), samples=200, starts=1)
    text = json.dumps(r, allow_nan=False)
    by_id = {c["id"]: c for c in json.loads(text)["claims"]}
    assert by_id["(5.70)"]["holds"] and by_id["(5.80)"]["holds"]


def test_cli_verify(tmp_path):
    out = tmp_path / "v.json"
    box = tmp_path / "box.json"
    box.write_text(json.dumps({"v_p": [-0.1, 0.1]}))
    p = subprocess.run([sys.executable, "-m", "pneucas.cli", "verify", "cascade", "--box", str(box), "--points", "200",
                        "--starts", "1", "--json", str(out)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["envelope"]["v_p"] == [-0.1, 0.1]
    bad = tmp_path / "bad.json"
    bad.write_text('{"v_p": [1, -1]}')
    for argv in (["verify", "nope"], ["verify", "dabsmc", "--gains", str(tmp_path / "missing.toml"), "--json", str(out)],
                 ["verify", "smc", "--box", str(bad), "--json", str(tmp_path / "w.json")]):
        p = subprocess.run([sys.executable, "-m", "pneucas.cli", *argv], capture_output=True, text=True)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert not (tmp_path / "w.json").exists()


@pytest.mark.parametrize("acceleration,fhat_dot", [("measured", "exact"), ("measured", "neglected"),
                                                   ("observer", "exact"), ("observer", "neglected")])
def test_dabsmc_configurations_are_verified_as_they_run(acceleration, fhat_dot):
    g = shipped("dabsmc").with_options(acceleration=acceleration, fhat_dot=fhat_dot)
    r = verify("dabsmc", g, samples=500, starts=1)
    _methods_sound(r)
    by_id = {c["id"]: c for c in r["claims"]}
    assert r["configuration"]["acceleration"] == acceleration and r["configuration"]["fhat_dot"] == fhat_dot
    exact_law = (acceleration, fhat_dot) == ("measured", "exact")
    for cid in ("(5.124)*", "(5.128)*"):
        assert by_id[cid]["verdict"] == ("holds identically" if exact_law else "holds under assumption"), cid
    if exact_law:  # V3' = -e^T Q e - eta|s| - sigma terms exactly, Q > 0: proven, no assumption
        assert by_id["dabsmc: V3' <= 0"]["method"] == "certificate"
    else:
        assert by_id["dabsmc: V3' <= 0 (under assumption)"]["holds"]
        assert by_id["dabsmc: V3' <= 0"]["method"] in ("counterexample", "undecided")
    # (5.134): Gamma3 adds to k3 only when the law's F_hat' does not read the observed acceleration
    assert by_id["(5.134)-k3"]["holds"] == (fhat_dot == "neglected")
    assert by_id["(5.134)-k3*"]["holds"] and by_id["(5.122)"]["holds"]
    assert {law["id"]: law for law in r["laws"]}["(5.127)-pneucas"]["matches"]


def test_dabsmc_smoothed_abs_v_breaks_the_observer_identity_and_says_so():
    """``v_smooth > 0``: the controller's observers (5.107)-(5.108) use sqrt(v^2 + v_smooth^2)
    where the plant's bristles use |v|, so (5.114)*, an identity with v_smooth = 0, is refuted
    by a counterexample, and the report says why next to the verdicts."""
    base = shipped("dabsmc").with_options(acceleration="measured")
    verdict = {}
    for width in (0.0, 1e-3):
        r = verify("dabsmc", base.with_options(v_smooth=width), samples=500, starts=1)
        _methods_sound(r)
        verdict[width] = {c["id"]: c for c in r["claims"]}["(5.114)*"]
        assert bool(r["notes"]) == (width > 0) and all("v_smooth" in n for n in r["notes"])
    assert verdict[0.0]["verdict"] == "holds identically"
    assert verdict[1e-3]["holds"] is False and verdict[1e-3]["method"] == "counterexample"


def test_dabsmc_deadband_width_leaves_the_verdicts_and_says_what_they_do_not_see():
    """The smoothed deadband inverse acts after the law's demand, outside the design model (no
    deadband): every verdict equals the one without it, and a note names the residual deadband
    (+-0.0814 V for u_db = 0.55 V, width 0.05 V: the root of r + u_db r/sqrt(r^2 + w^2) = u_db)."""
    base = shipped("dabsmc").with_options(acceleration="measured")
    plain = verify("dabsmc", base, samples=300, starts=1)
    smooth = verify("dabsmc", base.with_options(deadband_inverse=True, deadband_width=0.05), samples=300, starts=1)
    assert [(c["id"], c["verdict"]) for c in smooth["claims"]] == [(c["id"], c["verdict"]) for c in plain["claims"]]
    assert plain["notes"] == [] and len(smooth["notes"]) == 1
    assert "deadband_width = 0.05 V" in smooth["notes"][0] and "+-0.0814 V" in smooth["notes"][0]
