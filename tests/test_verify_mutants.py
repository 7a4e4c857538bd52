"""Mutation tests: every plausible mistake in a law, estimator, observer or the Q/minor code is
caught by ``pneucas verify`` — some claim that holds for the real code no longer holds.

Mutants are applied by monkeypatching the functions (never by editing files).  Several act only
in thin or far regions of the envelope: near ``s = 0`` (a 1 Pa-wide saturation for
``sign(s)``), above 0.5 m/s, within 1 kPa of ``P_atm`` or ``P_s``, a bump 1 % of the stroke
wide, a dip of ``g(v)`` 1 % of the velocity range wide.  ``MUTANTS`` lists each with the claims
expected to catch it; the test asserts they do (the full list is ``@pytest.mark.slow``; the
default run takes one mutant per region kind).  The table in docs/verification.md is this list
with what caught each mutant in a full run (``python -m pytest tests/test_verify_mutants.py -m
slow -s`` prints it, one tab-separated ``MUTANT`` line each).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import pytest

import pneucas.controllers as controllers
import pneucas.friction as fr
import pneucas.lyapunov.observer as lyap_observer
import pneucas.verify as verify_mod
from pneucas.controllers import backstepping, cascade, dabsmc, smc
from pneucas.controllers.base import LawResult, pneumatic_terms
from pneucas.controllers.friction_comp import FrictionEstimate
from pneucas.lyapunov.field import build_field
from pneucas.lyapunov.sylvester import Q_derived, minors_derived
from pneucas.plant import chamber

SAMPLES, STARTS = 1000, 1


def _classic(module, delta):
    """Wrap ``module.law``: ``N + delta(m, fric, g, p, result)``."""
    orig = module.law

    def law(m, fric, g, p):
        res = orig(m, fric, g, p)
        return LawResult(res.N + delta(m, fric, g, p, res), res.state_rates, res.signals)

    return module, "law", law


def _dab(delta=None, rates=None, gains=None):
    """Wrap ``dabsmc.law``: ``N + delta(...)``, rates changed by ``rates``, or gains altered."""
    orig = dabsmc.law

    def law(m, xi, g, p, *args, **kw):
        res = orig(m, xi, gains(g) if gains else g, p, *args, **kw)
        N = res.N + (delta(m, xi, g, p, res) if delta else 0)
        r = rates(m, xi, g, p, res) if rates else res.state_rates
        return LawResult(N, r, res.signals)

    return dabsmc, "law", law


def _e1d(m):
    return m.v_p - m.xd[1]


def _sat(x, width):
    return ca.fmin(ca.fmax(x / width, -1), 1)


def _rate(name, change):
    return lambda m, xi, g, p, res: {**res.state_rates, name: change(m, xi, g, p, res)}


def _w(m, p):
    return ca.fabs(m.v_p) / fr.lugre_g(m.v_p, p.F_C, p.F_S, p.v_s, p.sigma0)


def _friction_without_bristle_rate():
    orig = controllers.model_friction

    def model_friction(v, z_hat, p, k_sm):
        est = orig(v, z_hat, p, k_sm)
        return FrictionEstimate(est.F_hat, lambda a: est.rate(a) - est.rate(0.0), est.state_rates)

    return controllers, "model_friction", model_friction


def _p_term_P2_sign(module):
    def terms(m, p):
        pt, bp, bm = pneumatic_terms(m, p)
        _, V2 = chamber.volumes(m.x_p, p.V01, p.V02, p.A1, p.A2, p.L)
        return pt + 2 * p.r * p.A2 * m.v_p * m.P2 / V2, bp, bm

    return module, "pneumatic_terms", terms


def _g_dip():
    orig = fr.lugre_g

    def lugre_g(v, F_C, F_S, v_s, sigma0):
        g = orig(v, F_C, F_S, v_s, sigma0)
        return g * (1 - 1.5 * ca.exp(-(((v - 1.3) / 0.025) ** 2)))  # g < 0 on ~1 % of |v| <= 2.5

    return fr, "lugre_g", lugre_g


def _Q(change):
    def Q(k1, k2, k3, G1, G2, A, M):
        q = ca.SX(Q_derived(k1, k2, k3, G1, G2, A, M))
        return change(q, k1, k2, k3, G1, G2, A, M)

    return verify_mod, "Q_derived", Q


def _q_double_cross(q, k1, k2, k3, G1, G2, A, M):
    q[0, 1] = q[1, 0] = 2 * k3 * G1 * G2
    return q


def _q_flip_23(q, k1, k2, k3, G1, G2, A, M):
    q[1, 2] = q[2, 1] = A / (2 * M) + k3 * G2
    return q


def _minors(change):
    def m(k1, k2, k3, G1, G2, A, M):
        return change(minors_derived(k1, k2, k3, G1, G2, A, M), k1, k2, k3, G1, G2, A, M)

    return verify_mod, "minors_derived", m


def _observer_adiabatic():
    orig = lyap_observer.pressure_observer_rates

    def rates(P1_hat, P2_hat, x_p, v_p, u, p, alpha):
        return orig(P1_hat, P2_hat, x_p, v_p, u, p, 1.4)  # alpha ignored

    return lyap_observer, "pressure_observer_rates", rates


@dataclass(frozen=True)
class Mutant:
    name: str
    controller: str
    region: str
    patch: object  # () -> (module, attribute, replacement)
    expected: tuple
    refuted: tuple = ()  # claims that must be refuted by a proven counterexample (the falsifier finds it)


MUTANTS = [
    Mutant("smc: reaching term dropped", "smc", "everywhere",
           lambda: _classic(smc, lambda m, f, g, p, r: g.eta * _sat(r.signals["s"], g.phi)), ("(5.24)-corrected",)),
    Mutant("smc: x_d'' for x_d''' (the print's typo)", "smc", "everywhere",
           lambda: _classic(smc, lambda m, f, g, p, r: p.M / p.A2 * (m.xd[2] - m.xd[3])), ("(5.24)-corrected",)),
    Mutant("smc: sign(s) for sat(s/phi)", "smc", "inside the layer |s| < phi",
           lambda: _classic(smc, lambda m, f, g, p, r: g.eta * (_sat(r.signals["s"], g.phi) - ca.sign(r.signals["s"]))),
           ("(5.24)-corrected",)),
    Mutant("smc: feed-forward rate without the bristle term", "smc", "everywhere",
           _friction_without_bristle_rate, ("(5.24)-corrected",)),
    Mutant("cascade: A s doubled", "cascade", "everywhere",
           lambda: _classic(cascade, lambda m, f, g, p, r: -p.A2 * r.signals["s"]), ("(5.55)",)),
    Mutant("cascade: k_p P~ sign flipped", "cascade", "everywhere",
           lambda: _classic(cascade, lambda m, f, g, p, r: 2 * g.k_p * r.signals["P_tilde"]), ("(5.55)",)),
    Mutant("cascade: +1e4 Pa/s within 1 kPa of P_s", "cascade", "P1 > P_s - 1 kPa",
           lambda: _classic(cascade, lambda m, f, g, p, r: ca.if_else(m.P1 > p.P_s - 1e3, 1e4, 0)), ("(5.55)",)),
    Mutant("backstepping: x_d'' for x_d''' (the print's typo)", "backstepping", "everywhere",
           lambda: _classic(backstepping, lambda m, f, g, p, r: p.M / p.A2 * (m.xd[2] - m.xd[3])), ("(5.80)", "(5.80)-pneucas")),
    Mutant("backstepping: k3 e3 halved above 0.5 m/s", "backstepping", "|v_p| > 0.5 m/s",
           lambda: _classic(backstepping, lambda m, f, g, p, r: ca.if_else(ca.fabs(m.v_p) > 0.5, 0.5 * g.k3 * r.signals["e3"], 0)),
           ("(5.80)", "(5.80)-pneucas")),
    Mutant("backstepping: (A/M) e2 coupling 0.1 % off", "backstepping", "everywhere",
           lambda: _classic(backstepping, lambda m, f, g, p, r: -1e-3 * p.A2 / p.M * r.signals["e2"]), ("(5.80)",)),
    Mutant("backstepping: P2 term of p_hat with the wrong sign", "backstepping", "v_p != 0",
           lambda: _p_term_P2_sign(backstepping), ("(5.80)", "(5.80)-pneucas")),
    Mutant("dabsmc: coefficient of (k1 e1' - x_d'') as printed (G2 - k2)", "dabsmc", "everywhere",
           lambda: _dab(lambda m, xi, g, p, r: (p.M / p.A2 * g.k2 + g.k2) * (g.k1 * _e1d(m) - m.xd[2])),
           ("(5.124)*", "(5.127)-pneucas")),
    Mutant("dabsmc: sign(s) as a saturation 1 Pa wide", "dabsmc", "|s| < 1 Pa",
           lambda: _dab(lambda m, xi, g, p, r: g.eta * (ca.sign(r.signals["s"]) - _sat(r.signals["s"], 1.0))),
           ("(5.124)*", "(5.127)-pneucas")),
    Mutant("dabsmc: +1e4 Pa/s within 1 kPa of P_atm", "dabsmc", "P1 < P_atm + 1 kPa",
           lambda: _dab(lambda m, xi, g, p, r: ca.if_else(m.P1 < p.P_atm + 1e3, 1e4, 0)), ("(5.124)*", "(5.127)-pneucas")),
    Mutant("dabsmc: -1e4 Pa/s within 1 kPa of P_s", "dabsmc", "P2 > P_s - 1 kPa",
           lambda: _dab(lambda m, xi, g, p, r: ca.if_else(m.P2 > p.P_s - 1e3, -1e4, 0)), ("(5.124)*", "(5.127)-pneucas")),
    Mutant("dabsmc: bump 1 % of the stroke wide at x_p = 0.1 m", "dabsmc", "|x_p - 0.1| < 5 mm",
           lambda: _dab(lambda m, xi, g, p, r: 1e4 * ca.exp(-(((m.x_p - 0.1) / 0.005) ** 2))), ("(5.124)*", "(5.127)-pneucas"),
           refuted=("(5.124)*",)),
    Mutant("dabsmc: law 1 % stronger above 0.5 m/s", "dabsmc", "|v_p| > 0.5 m/s",
           lambda: _dab(lambda m, xi, g, p, r: ca.if_else(ca.fabs(m.v_p) > 0.5, 0.01 * r.N, 0)), ("(5.124)*", "(5.127)-pneucas")),
    Mutant("dabsmc: k3 halved", "dabsmc", "everywhere",
           lambda: _dab(lambda m, xi, g, p, r: 0.5 * g.k3 * r.signals["s"]), ("(5.124)*", "(5.128)*")),
    Mutant("dabsmc: eta sign(s) dropped", "dabsmc", "s != 0",
           lambda: _dab(lambda m, xi, g, p, r: g.eta * ca.sign(r.signals["s"])), ("(5.124)*", "(5.128)*")),
    Mutant("dabsmc: sigma0_hat rate with the print's sign", "dabsmc", "everywhere",
           lambda: _dab(rates=_rate("sigma0_hat", lambda m, xi, g, p, r: -r.state_rates["sigma0_hat"])), ("(5.114)*",)),
    Mutant("dabsmc: sigma12_hat rate 1 % off", "dabsmc", "everywhere",
           lambda: _dab(rates=_rate("sigma12_hat", lambda m, xi, g, p, r: 1.01 * r.state_rates["sigma12_hat"])), ("(5.114)*",)),
    Mutant("dabsmc: z0_hat observer without -e2/M", "dabsmc", "everywhere",
           lambda: _dab(rates=_rate("z0_hat", lambda m, xi, g, p, r: r.state_rates["z0_hat"] + r.signals["e2"] / p.M)),
           ("(5.114)*",)),
    Mutant("dabsmc: z1_hat observer without |v|/g on e2/M", "dabsmc", "v_p != 0",
           lambda: _dab(rates=_rate("z1_hat", lambda m, xi, g, p, r: r.state_rates["z1_hat"]
                                    + r.signals["e2"] / p.M * (1 - _w(m, p)))), ("(5.114)*",)),
    Mutant("dabsmc: acceleration observer (5.134) with 2 G3", "dabsmc", "s != 0",
           lambda: _dab(gains=lambda g: SimpleNamespace(**{**vars(g), "Gamma3": 2 * g.Gamma3})), ("(5.122)",)),
    Mutant("friction: g(v) dips below 0 on 1 % of the velocity range", "dabsmc", "|v_p - 1.3| < 0.025 m/s",
           _g_dip, ("(5.124)-signs",), refuted=("(5.124)-signs",)),
    Mutant("Q: cross term Q12 doubled", "dabsmc", "gains", lambda: _Q(_q_double_cross), ("(5.128)*", "(5.130)-minors")),
    Mutant("Q: sign of A/(2M) in Q23 flipped", "dabsmc", "gains", lambda: _Q(_q_flip_23), ("(5.128)*", "(5.130)-minors")),
    Mutant("minors: (A/M)^2/2 for (A/M)^2/4 in det Q", "dabsmc", "gains",
           lambda: _minors(lambda m, k1, k2, k3, G1, G2, A, M: ca.vertcat(m[0], m[1], m[2] - k1 * (A / M) ** 2 / 4)),
           ("(5.130)-minors",)),
    Mutant("minors: second minor without k2 k3 G1^2", "dabsmc", "gains",
           lambda: _minors(lambda m, k1, k2, k3, G1, G2, A, M: ca.vertcat(m[0], m[1] - k2 * k3 * G1**2, m[2])),
           ("(5.130)-minors",)),
    Mutant("pressure observer: alpha fixed at r", "dabsmc", "alpha < r", _observer_adiabatic, ("(6.13)",)),
]

DEFAULT = {"smc: sign(s) for sat(s/phi)", "cascade: +1e4 Pa/s within 1 kPa of P_s",
           "backstepping: k3 e3 halved above 0.5 m/s", "dabsmc: sign(s) as a saturation 1 Pa wide",
           "dabsmc: bump 1 % of the stroke wide at x_p = 0.1 m", "friction: g(v) dips below 0 on 1 % of the velocity range",
           "Q: cross term Q12 doubled", "dabsmc: sigma0_hat rate with the print's sign"}


def _holding(report) -> set:
    ok = {c["id"] for c in report["claims"] if c["holds"]}
    return ok | {law["id"] for law in report["laws"] if law["matches"]}


@pytest.fixture(scope="module")
def baseline():
    build_field.cache_clear()
    return {c: _holding(verify_mod.verify(c, samples=SAMPLES, starts=STARTS)) for c in ("smc", "cascade", "backstepping", "dabsmc")}


def _caught(mutant, baseline, monkeypatch):
    module, attr, new = mutant.patch()
    build_field.cache_clear()
    monkeypatch.setattr(module, attr, new)
    try:
        report = verify_mod.verify(mutant.controller, samples=SAMPLES, starts=STARTS)
    finally:
        monkeypatch.undo()
        build_field.cache_clear()
    after = {c["id"]: c for c in report["claims"]} | {law["id"]: law for law in report["laws"]}
    return {cid: after[cid].get("method", "identity") for cid in sorted(baseline[mutant.controller] - _holding(report))}


def _check(mutant, baseline, monkeypatch):
    caught = _caught(mutant, baseline, monkeypatch)
    print("MUTANT\t" + "\t".join([mutant.name, mutant.region, ", ".join(f"{k} ({v})" for k, v in caught.items())]))
    assert caught, f"{mutant.name}: not caught"
    assert set(mutant.expected) <= set(caught), (mutant.name, caught)
    assert all(caught[cid] == "counterexample" for cid in mutant.refuted), (mutant.name, caught)


def test_there_are_enough_mutants():
    assert len(MUTANTS) >= 25 and len({m.name for m in MUTANTS}) == len(MUTANTS)
    assert DEFAULT <= {m.name for m in MUTANTS}


@pytest.mark.parametrize("mutant", [m for m in MUTANTS if m.name in DEFAULT], ids=lambda m: m.name)
def test_mutant_is_caught(mutant, baseline, monkeypatch):
    _check(mutant, baseline, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("mutant", [m for m in MUTANTS if m.name not in DEFAULT], ids=lambda m: m.name)
def test_every_mutant_is_caught(mutant, baseline, monkeypatch):
    _check(mutant, baseline, monkeypatch)
