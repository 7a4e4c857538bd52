"""``pneucas verify``: which printed stability arguments hold for a design, configuration and gains.

For the chosen controller, on the design-model closed loop as the gain set configures it
(DAB-SMC ``acceleration`` measured or observer (5.134), ``fhat_dot`` exact or neglected), this
decides every printed claim (:mod:`pneucas.lyapunov.claims`) and re-derived law
(:mod:`pneucas.lyapunov.laws`) exactly (:mod:`pneucas.lyapunov.exact`), the sign conditions by
exact algebra plus branch and bound on the envelope (:mod:`pneucas.lyapunov.bnb`), Q and its
Sylvester minors in rational arithmetic, and the pressure observer's claims.  Each claim gets a
``method``: ``identity``, ``certificate``, ``counterexample`` (a point proven by its interval
enclosure) or ``undecided`` — sampling and IPOPT only propose counterexamples.
"""

from __future__ import annotations

import math
import textwrap
import time
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np

from .controllers.base import Measurement, area_ratios, load_pressure, pneumatic_terms, residual_deadband
from .gains import _DIVISORS, Gains, shipped
from .lyapunov.check import ALL_STATES, Claim, Setting, Verdict, decide
from .lyapunov.claims import (backstepping_claims, cascade_claims, dabsmc_claims, dabsmc_errors, dabsmc_residual,
                              observer_claims_5134, sign_terms, smc_claims, smc_surface)
from .lyapunov.design_model import b_verdict, floor_verdict
from .lyapunov.envelope import derivation, describe, envelope
from .lyapunov.exact import Exact, is_identity
from .lyapunov.field import build_field, design_pressure_rates
from .lyapunov.interval import evaluate
from .lyapunov.laws import compare_terms, solve_affine
from .lyapunov.observer import OBSERVER_NAMES, monotone_verdict, observer_claims
from .lyapunov.sylvester import Q_derived, Q_printed, minors, minors_derived
from .lyapunov.tape import Tape
from .params import Params

__all__ = ["verify", "summary", "VerifyError", "COMPENSATION"]

COMPENSATION = {"smc": "model", "cascade": "model", "backstepping": "model", "dabsmc": "adaptive"}
"""Friction estimate used on the field: the model feed-forward, or DAB-SMC's adaptive one."""


class VerifyError(ValueError):
    """Gains or a box that cannot be verified meaningfully (one line naming why)."""


@dataclass(frozen=True)
class _Models:
    """The plant (``plant``, its file) and the law's design model (``design``, the controller's
    file; the same object unless given apart)."""

    plant: Params
    design: Params

    @property
    def split(self) -> bool:
        return self.design != self.plant

    def field(self, controller, compensation, options: dict, variant=None):
        """The closed loop of :func:`~pneucas.lyapunov.field.build_field` for these models."""
        return build_field(controller, compensation, tuple(sorted(options.items())), variant,
                           symmetric=not self.split and self.plant.A1 == self.plant.A2, split=self.split)

    def setting(self, f, gains, env, samples, starts, seed) -> Setting:
        fixed = {2: gains.vector(), 3: self.plant.vector()} | ({4: self.design.vector()} if f.pc is not None else {})
        return Setting(f.inputs(), fixed, list(f.names) + ["xd4"], env, samples, starts, seed)


def verify(controller: str, gains: Gains | None = None, box: dict | None = None, samples: int = 4000,
           starts: int = 8, seed: int = 0, params: Params | None = None,
           controller_params: Params | None = None) -> dict:
    """The verification report of ``controller`` at ``gains`` (default: the thesis set).

    ``params``: the plant (default: the canonical file); the envelope is derived from it
    (:mod:`pneucas.lyapunov.envelope`).  ``controller_params``: the design model the law is
    built on (default: ``params``).  When they differ, the laws, their ``b_hat``, Q and every
    parameter a claim's printed side reads are the design model's, the plant's truth (pressure
    rates with the static valve, acceleration, friction) is the plant's, and the pressure-
    observer claims are decided on the plant (the observer's argument assumes its model is the
    plant); the law re-derivations (``laws``) are a property of the design and are made on the
    design model alone.  ``box``: coordinates replacing the envelope's (inside
    the file's physical limits, else :class:`~pneucas.lyapunov.envelope.BoxError`).
    Returns a JSON-ready dict (strict JSON: non-finite numbers are replaced by None and listed
    under ``non_finite``) with ``controller``, ``gains``, ``configuration``, ``envelope``,
    ``envelope_bounds`` (how the velocity and estimate bounds follow from the file), ``notes``,
    ``claims`` (``id, holds, verdict, method, domain, assumption, detail`` + evidence),
    ``laws`` and, for DAB-SMC, ``Q``, ``sylvester_minors``, ``positive_definite``.
    """
    t0 = time.perf_counter()
    gains = shipped(controller) if gains is None else gains
    if not any(v for k, v in gains.values.items() if k not in _DIVISORS.get(controller, ())):
        raise VerifyError("gains: every gain (other than the divisors) is zero: the checked terms vanish and each "
                          "claim would hold vacuously")
    params = Params.canonical() if params is None else params
    models = _Models(params, params if controller_params is None else controller_params)
    for where, p in (("params", models.plant), ("controller_params", models.design)):
        if p.flow_model != "nozzle":
            raise VerifyError(f"{where}: valve.flow_model: verify decides the claims on the nozzle valve the laws' "
                              f"(5.17) assumes; {p.flow_model!r} is not supported")
    env = envelope(params, box)
    comp = COMPENSATION[controller]
    config = dict(gains.options)
    f = models.field(controller, comp, gains.options)
    st = models.setting(f, gains, env, samples, starts, seed)
    report = {"controller": controller, "gains": {"label": gains.label, **gains.values}, "compensation": comp,
              "configuration": config, "envelope": describe(env, st.names),
              "envelope_bounds": derivation(params, env), "notes": _notes(config, models)}
    if controller == "dabsmc":
        verdicts, extra = _dabsmc(f, gains, models, env, st, config)
        report |= extra
    else:
        verdicts = _classic(controller, f, gains, models.design, st)
    verdicts += _design_model(f, st, models.design, env)
    report["claims"] = [v.as_dict() for v in verdicts]
    if models.split:  # the laws re-derived on the design model alone
        design = _Models(models.design, models.design)
        f = design.field(controller, comp, gains.options)
        st = design.setting(f, gains, env, samples, starts, seed)
    report["laws"] = _law_comparisons(controller, f, st, config)
    report["elapsed_s"] = time.perf_counter() - t0
    return _strict(report)


# -- SMC, cascade, backstepping ---------------------------------------------------------------

_FORMS = {"backstepping": ("(5.80)", ("k1", "k2", "k3"), "-k1 e1^2 - k2 e2^2 - k3 e3^2", "V3 = (e1^2 + e2^2 + e3^2)/2"),
          "cascade": ("(5.55)", ("K_D", "k_p"), "-K_D s^2 - k_p P~^2", "V = M s^2/2 + P~^2/2")}


def _classic(controller, f, gains, params, st):
    if controller == "smc":
        claims = smc_claims(f, _enclosure_bound(smc_surface(f), st), params.A2 / params.M)
        verdicts = [decide(c, st) for c in claims]
        by_id = {v.id: v for v in verdicts}
        form = by_id["(5.24)-reaching"]
        vdot = claims[1].derived
        identity = by_id["(5.24)-corrected"]
        what = "V = s^2/2: V' = -(A/M) eta s sat(s/phi)"
    else:
        claims = {"backstepping": backstepping_claims, "cascade": cascade_claims}[controller](f)
        verdicts = [decide(c, st) for c in claims]
        cid, names, text, what = _FORMS[controller]
        identity = next(v for v in verdicts if v.id == cid)
        vdot = next(c for c in claims if c.id == cid).derived
        ok = all(gains.values[n] >= 0 for n in names)
        form = Verdict(f"{cid}-form", ok, "holds" if ok else "does not hold", "certificate",
                       f"{text} <= 0: exact, every coefficient ({', '.join(names)}) is >= 0" if ok else
                       f"{text}: a negative gain makes it indefinite", ALL_STATES,
                       evidence={"certificate": {"kind": "exact sign of a diagonal quadratic form",
                                                 "coefficients": {n: gains.values[n] for n in names}}},
                       statement=f"{text} <= 0 for every state")
    verdicts += _stability(f"{controller}: V' <= 0", what, identity, [form], vdot, st)
    return verdicts


def _enclosure_bound(expr, st) -> float:
    """``2 max |expr|`` over the envelope by one interval evaluation (a bound for a lifted coordinate)."""
    free = st.free()
    lo = np.array([st.box[n][0] for n in st.names], float).reshape(-1, 1)
    hi = np.array([st.box[n][1] for n in st.names], float).reshape(-1, 1)
    fixed = [np.asarray(st.fixed[i], float).reshape(-1, 1) for i in sorted(st.fixed)]
    tape = Tape(ca.Function("bound", [ca.vertcat(*[st.inputs[i] for i in free])] + [st.inputs[i] for i in sorted(st.fixed)],
                            [expr]))
    elo, ehi = evaluate(tape, [lo] + fixed, [hi] + fixed)[0]
    return 2 * float(max(abs(elo[0]), abs(ehi[0])))


def _stability(cid, what, identity: Verdict, forms: list, vdot, st) -> list:
    """Two composite claims: V' <= 0 under the identity's assumption, and as the loop runs."""
    parts = {"identity": identity.id, **{f"form {i}": v.id for i, v in enumerate(forms)}}
    proven = identity.holds and all(v.holds and v.method in ("certificate", "identity") for v in forms)
    out = []
    if identity.assumption:
        out.append(Verdict(cid + " (under assumption)", proven, "holds under assumption" if proven else "undecided",
                           "certificate" if proven else "undecided",
                           f"{what} {'<= 0' if proven else 'not proven <= 0'}: from {', '.join(parts.values())}",
                           identity.domain if not forms else forms[-1].domain, identity.assumption, {"parts": parts},
                           f"{what} <= 0, from its parts, under the identity's assumption"))
    if proven and not identity.assumption:
        out.append(Verdict(cid, True, "holds", "certificate", f"{what} <= 0 from {', '.join(parts.values())}",
                           forms[-1].domain, evidence={"parts": parts}, statement=f"{what} <= 0, from its parts"))
        return out
    out.append(decide(Claim(cid, "V' <= 0 on the envelope, no assumption", vdot, ca.SX(0), kind="le",
                            correction="V' > 0 at the point (the friction-estimate error or the neglected term "
                                       "dominates)"), st))
    return out


# -- DAB-SMC ----------------------------------------------------------------------------------

def _dabsmc(f, gains, models, env, st, config):
    y = f.sym
    fhat = config["fhat_dot"]
    thesis = tuple(sorted({**gains.options, "fhat_dot": "neglected"}.items()))  # (5.116), as printed
    Q_pr = Q_printed(y.k1, y.k2, y.k3, y.Gamma1, y.Gamma2, y.A2, y.M)
    Q_sym = Q_derived(y.k1, y.k2, y.k3, y.Gamma1, y.Gamma2, y.A2, y.M)
    f_printed = models.field("dabsmc", "adaptive", dict(thesis), variant="printed")
    st_printed = models.setting(f_printed, gains, env, st.samples, st.starts, st.seed)
    printed = dabsmc_claims(f_printed, Q_printed(*_args(f_printed)))
    verdicts = [decide(c, st_printed) for c in printed[:3]]  # the thesis's claims with the thesis's laws
    e1, e2, e3, s, V2, V3, sig = dabsmc_errors(f)
    R = dabsmc_residual(f, fhat)
    try:
        r_zero = is_identity(R, st.inputs, st.fixed).zero
    except ZeroDivisionError:  # R divides by a term that vanishes at these gains (lead = 0 with the observer):
        r_zero = False  # the claims that read it are then undecided, saying so (check.decide)
    neglected, assumption = (None, "") if r_zero else (s * R, _assumption(config))
    ours = dabsmc_claims(f, Q_pr, neglected, assumption)
    verdicts.append(decide(ours[3], st))  # (5.128) is about Q, not the law
    star = [Claim(c.id + "*", c.statement + " [pneucas's corrected laws]", c.derived, c.printed, c.neglected,
                  c.assumption, c.correction) for c in ours[:3]]
    e = ca.vertcat(e1, e2, e3)
    star.append(Claim("(5.128)*", "V3' = -e^T Q e - eta|s| - sigma terms with the derived Q", ours[3].derived,
                      -ca.mtimes([e.T, Q_sym, e]) - y.eta * ca.fabs(s) + sig, neglected, assumption))
    verdicts += [decide(c, st) for c in star]
    q_verdicts, q_report = _q_claims(gains, models.design)
    verdicts += q_verdicts
    expr, x, names, lo, hi = sign_terms(f, env)
    signs = decide(Claim("(5.124)-signs", "-sigma0 |v|/g z~0^2 - sigma1 |v|/g z~1^2 <= 0", expr, ca.SX(0),
                         kind="le", bnb=(expr, x, names, lo, hi)), st)
    verdicts.append(signs)
    eta = gains.values["eta"]
    verdicts.append(Verdict("(5.124)-eta", eta >= 0, "holds" if eta >= 0 else "does not hold", "certificate",
                            f"-eta |s| <= 0 for every s: eta = {eta!r} >= 0 (exact)" if eta >= 0 else "eta < 0",
                            ALL_STATES, evidence={"certificate": {"kind": "exact sign of a gain", "eta": eta}},
                            statement="-eta |s| <= 0 for every s"))
    by_id = {v.id: v for v in verdicts}
    verdicts += _stability("dabsmc: V3' <= 0", "V3' = -e^T Q e - eta|s| - sigma terms", by_id["(5.128)*"],
                           [by_id["(5.130)"], by_id["(5.124)-eta"], signs], ours[3].derived, st)
    # the acceleration observer (5.134), on the loop that runs it
    f_obs = models.field("dabsmc", "adaptive", {**gains.options, "acceleration": "observer"})
    st_obs = models.setting(f_obs, gains, env, st.samples, st.starts, st.seed)
    verdicts += [decide(c, st_obs) for c in observer_claims_5134(f_obs, fhat)]
    verdicts += _pressure_observer(models.plant, env, st)
    return verdicts, q_report


def _args(f):
    y = f.sym
    return y.k1, y.k2, y.k3, y.Gamma1, y.Gamma2, y.A2, y.M


def _notes(config, models) -> list[str]:
    """What the configuration and the models change in the argument, said next to the verdicts."""
    params = models.design
    notes = []
    if models.split:
        differ = [n for n in Params.names() if getattr(models.plant, n) != getattr(params, n)]
        notes.append("controller_params differ from the plant in " + ", ".join(differ) + ": the laws, b_hat, Q and "
                     "the claims' printed sides use the design model, the field's truth the plant; identities that "
                     "need the design model to be the plant are expected not to hold")
    width, v_smooth = config.get("deadband_width", 0.0), config.get("v_smooth", 0.0)
    if width > 0:
        notes.append(f"deadband_width = {width:g} V: the verdicts are for the design model, which has no valve "
                     "deadband (pneucas.lyapunov.field); this controller's smoothed inverse leaves a residual deadband "
                     f"of +-{residual_deadband(params.u_db, width):.3g} V in the loop, where the valve does not realize "
                     "the law's demand")
    if v_smooth > 0:
        notes.append(f"v_smooth = {v_smooth:g} m/s: the controller's friction model uses sqrt(v^2 + v_smooth^2) for "
                     "|v| (pneucas.controllers.dabsmc), the plant's LuGre (3.10) |v|; the identity (5.98) behind V2' "
                     "needs the two to agree, so the claims and law re-derivations that build on it are decided for a "
                     "controller whose observers (5.107)-(5.108) differ from the plant's bristle dynamics")
    return notes


def _assumption(config):
    if config["acceleration"] == "observer":
        return ("acceleration observer (5.134): v_p' - a_hat = (F_hat - F_f)/M - G3 s/lead enters s'; "
                "neglected term s (lead (v_p' - a_hat) - (F_hat'_true - F_hat'_law)/A)")
    return "(5.116): F_hat' dropped from e3' (neglected term -s F_hat'/A)"


def _q_claims(gains, params):
    """(5.129), (5.130) and the minors' cross-check, in exact rationals from the float gains."""
    gv = gains.values
    vals = [gv["k1"], gv["k2"], gv["k3"], gv["Gamma1"], gv["Gamma2"], params.A2, params.M]  # the laws' area is A2
    sym = [ca.SX.sym(n) for n in ("k1", "k2", "k3", "Gamma1", "Gamma2", "A", "M")]
    Qd_sx, Qp_sx = Q_derived(*sym), Q_printed(*sym)
    fun = ca.Function("q", [ca.vertcat(*sym)], [ca.densify(ca.vec(Qd_sx)), ca.densify(ca.vec(Qp_sx)),
                                                 minors_derived(*sym), minors(Qp_sx)])
    tape = Tape(fun)
    Qd, Qp, md, mp = tape.run([[Fraction(float(v)) for v in vals]], Exact(0))
    Qd = [Qd[3 * j:3 * j + 3] for j in range(3)]  # vec is column-major; Q is symmetric, checked below
    Qp = [Qp[3 * j:3 * j + 3] for j in range(3)]
    lead = [Qd[0][0], Qd[0][0] * Qd[1][1] - Qd[0][1] * Qd[1][0], _det3(Qd)]  # independent of minors_derived
    sym_ok = all(Qd[i][j] == Qd[j][i] for i in range(3) for j in range(3))
    pd = all(m > 0 for m in lead)
    differ = [[i, j] for i in range(3) for j in range(3) if Qd[i][j] != Qp[i][j]]
    minors_ok = md == lead and sym_ok
    v = [
        Verdict("(5.129)", not differ, "holds identically" if not differ else "does not hold",
                "identity" if not differ else "counterexample",
                "printed Q equals Q = -(1/2) Hessian of the quadratic part of (5.124), exactly at these gains" if not differ
                else "Q from the Hessian of the quadratic part of (5.124): off-diagonals are half the printed ones "
                     "(exact rational comparison at these gains)", "the given gains",
                evidence={} if not differ else {"counterexample": {"entries": differ, "derived": [str(Qd[i][j]) for i, j in differ],
                                                                   "printed": [str(Qp[i][j]) for i, j in differ]}},
                statement="Q as printed (5.129) is -(1/2) the Hessian of the quadratic part of (5.124)"),
        Verdict("(5.130)-minors", minors_ok, "holds identically" if minors_ok else "does not hold",
                "identity" if minors_ok else "counterexample",
                "closed-form minors (sylvester.minors_derived) equal Q11, det Q[:2,:2], det Q of the derived Q "
                "(exact rationals)" if minors_ok else "the closed-form minors differ from the determinants of Q"
                + ("" if sym_ok else " (and Q is not symmetric)"), "the given gains",
                evidence={"closed_form": [str(m) for m in md], "determinants": [str(m) for m in lead]},
                statement="the closed-form leading minors equal those of the derived Q"),
        Verdict("(5.130)", pd and sym_ok, "holds" if pd and sym_ok else "does not hold",
                "certificate" if pd and sym_ok else "counterexample",
                "Sylvester: every leading principal minor of the derived Q is > 0 (exact rationals from the float gains)"
                if pd and sym_ok else "a leading principal minor of the derived Q is <= 0 (or Q is not symmetric): "
                "Q is not positive definite", "the given gains",
                evidence={"certificate" if pd else "counterexample": {"kind": "exact Sylvester minors",
                                                                      "minors": [str(m) for m in lead]}},
                statement="the derived Q is positive definite: every leading principal minor > 0 (5.130)"),
    ]
    report = {"Q": [[_float(x, "Q") for x in row] for row in Qd], "Q_printed": [[_float(x, "Q_printed") for x in row] for row in Qp],
              "sylvester_minors": [_float(m, "sylvester_minors") for m in lead],
              "sylvester_minors_printed": [_float(m, "sylvester_minors_printed") for m in mp],
              "det_Q": _float(lead[2], "det_Q"), "positive_definite": bool(pd)}
    return v, report


def _det3(Q):
    return (Q[0][0] * (Q[1][1] * Q[2][2] - Q[1][2] * Q[2][1]) - Q[0][1] * (Q[1][0] * Q[2][2] - Q[1][2] * Q[2][0])
            + Q[0][2] * (Q[1][0] * Q[2][1] - Q[1][1] * Q[2][0]))


def _float(x: Fraction, where: str) -> float:
    try:
        return float(x)
    except OverflowError:
        raise VerifyError(f"gains: {where} overflows double precision at these gains (|value| ~ 1e{len(str(abs(x.numerator) // x.denominator)) - 1})") from None


def _pressure_observer(params, env, st):
    claims, inputs = observer_claims()
    ost = Setting(inputs, {1: params.vector()}, list(OBSERVER_NAMES), env, st.samples, st.starts, st.seed)
    return [decide(c, ost) for c in claims] + [monotone_verdict(params, env)]


def _design_model(f, st, params, env):
    """(5.18): the plant's P_L' equals p + b_hat A_v on the envelope; (5.18)-b: the law's b equals
    the plant's where the floor is inactive; (5.17)-floor: where that is (for the law's floor,
    ``params``: the design model)."""
    plant = f.signals["P_L_dot_plant"]
    claim = Claim("(5.18)", "P_Delta' = p + b A_v with b_hat = b (the law's b equals the plant's)", plant,
                  f.signals["p"] + f.signals["N"],
                  correction="b_hat != b where the law's psi floor is active (see (5.17)-floor)")
    return [decide(claim, st), b_verdict(f, st, params, env), floor_verdict(params, env)]


# -- laws from their targets ------------------------------------------------------------------

def _with_control(f, expr, c):
    """``d expr/dt`` with ``P_L' = p + c`` imposed (``expr`` reads the pressures through the load
    pressure ``P_L`` only, P1 - P2 for ``A1 == A2``)."""
    S_dot = ca.vertcat(*design_pressure_rates(f.signals["p"] + c, f.sym), f.S_dot[2:])
    return ca.jtimes(expr, f.S, S_dot)


def _cap_pressure(P_L, y):
    """The ``P1`` at which the load pressure is ``P_L`` (``P2`` given): ``(P_L + P2 + kappa P_atm)/lam``
    (``P2 + P_L`` for ``A1 == A2``), so that a virtual control ``P_L = alpha`` is imposed by substitution."""
    r = area_ratios(y)
    return (P_L + y.P2 + r.kappa * y.P_atm) / r.lam


def _law_comparisons(controller, f, st, config):
    """Derived laws vs printed and vs implemented, for backstepping and DAB-SMC (exact)."""
    y = f.sym
    c = ca.SX.sym("c")
    wrt = {k: getattr(y, k) for k in ("x_d", "xd1", "xd2", "xd3", "x_p", "v_p", "P1", "P2")}
    for k in ("z_hat", "z0_hat", "z1_hat", "sigma0_hat", "sigma1_hat", "sigma12_hat"):
        if k in f.names:
            wrt[k] = getattr(y, k)
    a, F, F_hat = f.signals["a_true"], f.signals["F_f"], f.signals["F_f_hat"]
    e1, e1_d = y.x_p - y.x_d, y.v_p - y.xd1
    m = Measurement(y.x_p, y.v_p, a, y.P1, y.P2, (y.x_d, y.xd1, y.xd2, y.xd3))
    p_hat = pneumatic_terms(m, y)[0]
    out = []
    if controller == "backstepping":
        e2 = e1_d + y.k1 * e1
        alpha = ca.SX.sym("alpha")
        V2 = e1**2 / 2 + e2**2 / 2
        V2_dot = ca.substitute(f.dt(V2), y.P1, _cap_pressure(alpha, y))
        target2 = -y.k1 * e1**2 - y.k2 * e2**2 + e2 * (F_hat - F) / y.M
        alpha_star = solve_affine(V2_dot, alpha, target2)
        printed_574 = (F_hat + y.M * (y.xd2 - y.k2 * e2 - y.k1 * e1_d - e1)) / y.A2
        out.append(("(5.74)", "alpha2", alpha_star, printed_574))
        e3 = load_pressure(y, y) - printed_574
        V3 = V2 + e3**2 / 2
        target3 = -y.k1 * e1**2 - y.k2 * e2**2 - y.k3 * e3**2 + e2 * (F_hat - F) / y.M
        c_star = solve_affine(_with_control(f, V3, c), c, target3)
        e1_dd, e2_d = a - y.xd2, a - y.xd2 + y.k1 * e1_d
        printed_580 = (-y.k3 * e3 - p_hat - y.A2 / y.M * e2 + y.M / y.A2 * (-y.k2 * e2_d + y.xd2 - y.k1 * e1_dd - e1_d)
                       + f.dt(F_hat) / y.A2)  # as printed: x_d'' where the derivation has x_d'''
        out.append(("(5.80)", "b A_v", c_star, printed_580))
        out.append(("(5.80)-pneucas", "b A_v", c_star, f.signals["N"]))
    if controller == "dabsmc":
        e1, e2, e3, s, V2, V3, sig = dabsmc_errors(f)
        alpha = ca.SX.sym("alpha")
        V2_dot = ca.substitute(f.dt(V2), y.P1, _cap_pressure(alpha, y))
        alpha_star = solve_affine(V2_dot, alpha, -y.k1 * e1**2 - y.k2 * e2**2 + sig)
        printed_5106 = (y.M * (y.xd2 - e1 - y.k1 * e1_d - y.k2 * e2) + F_hat) / y.A2
        out.append(("(5.106)", "alpha2", alpha_star, printed_5106))
        quad = -y.k1 * e1**2 - y.k2 * e2**2 + y.A2 / y.M * e2 * e3
        V3c = _with_control(f, V3, c)
        thesis = quad - y.k3 * s**2 - y.eta * ca.sign(s) * s + sig - s * f.dt(F_hat) / y.A2  # (5.124) under (5.116)
        lead = y.Gamma2 + y.M / y.A2 * (y.k1 + y.k2)
        printed_5131 = (y.M / y.A2 * (y.xd2 + y.k1 * y.xd1 - e1_d) - lead * a - y.Gamma1 * e1_d
                        - (y.Gamma2 - y.k2) * (y.k1 * e1_d - y.xd2) - y.k3 * s - y.eta * ca.sign(s) - p_hat)
        out.append(("(5.127)/(5.131)", "b A_v", solve_affine(V3c, c, thesis), printed_5131))
        ours = quad - y.k3 * s**2 - y.eta * ca.sign(s) * s + sig + s * dabsmc_residual(f, config["fhat_dot"])
        out.append(("(5.127)-pneucas", "b A_v", solve_affine(V3c, c, ours), f.signals["N"]))
    results = []
    for cid, what, derived, other in out:
        label = "pneucas's implementation" if cid.endswith("pneucas") else "the print"
        try:
            diffs = compare_terms(derived, other, wrt, st)
        except ZeroDivisionError:
            results.append({"id": cid, "control": what, "matches": False, "method": "undecided", "differences": [],
                            "detail": f"undecided: the derived law or {label} divides by a term that vanishes "
                                      "identically at these gains (e.g. lead = G2 + (M/A)(k1 + k2) = 0)"})
            continue
        results.append({"id": cid, "control": what, "matches": not diffs, "method": "identity", "differences": diffs,
                        "detail": f"derived law equals {label} (exact)" if not diffs else
                        f"derived law differs from {label} in the coefficients of " + ", ".join(d["signal"] for d in diffs)})
    return results


# -- strict JSON ------------------------------------------------------------------------------

def _strict(report: dict) -> dict:
    """Replace non-finite floats by None, listing where (``non_finite``)."""
    where = []

    def clean(x, path):
        if isinstance(x, dict):
            return {k: clean(v, f"{path}.{k}") for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(x)]
        if isinstance(x, (float, np.floating)):
            if not math.isfinite(x):
                where.append(path)
                return None
            return float(x)
        if isinstance(x, np.integer):
            return int(x)
        if isinstance(x, np.bool_):
            return bool(x)
        return x

    out = clean(report, "report")
    if where:
        out["non_finite"] = where
    return out


def _domain_text(domain, env) -> str:
    if isinstance(domain, str):
        return domain.split(" (")[0]
    if all(env.get(k) == v for k, v in domain.items()) and len(domain) > 2:
        return f"envelope ({len(domain)} coordinates)"
    return ", ".join(f"{k} in [{v[0]:.6g}, {v[1]:.6g}]" for k, v in domain.items())


_COLUMNS = (("claim", 16), ("statement [domain]; assumption", 62), ("verdict", 22), ("method", 14))
"""The table's columns and their widths (120 characters with the separators)."""


def _row(cells) -> list[str]:
    """One table row: each cell (a string, or a list of paragraphs) wrapped within its column."""
    wrapped = []
    for cell, (_, width) in zip(cells, _COLUMNS):
        paragraphs = cell if isinstance(cell, list) else [cell]
        wrapped.append([line for p in paragraphs for line in textwrap.wrap(str(p), width, break_on_hyphens=False,
                                                                            subsequent_indent="  ")] or [""])
    wrapped[0] = textwrap.wrap(str(cells[0]), _COLUMNS[0][1], break_long_words=False, subsequent_indent="  ")
    lines = []
    for k in range(max(len(w) for w in wrapped)):
        parts = [(w[k] if k < len(w) else "").ljust(width) for w, (_, width) in zip(wrapped, _COLUMNS)]
        lines.append("  ".join(parts).rstrip())
    return lines


def summary(report: dict) -> str:
    """The report as a table (what ``pneucas verify`` prints, 120 columns): a header with the
    design, gains, configuration and envelope, then one row per claim and per law — its id, its
    statement with the domain it is decided on and its assumption ("assuming ..."), verdict and
    method, wrapped in their columns.  Details and evidence are in the JSON (``--json``)."""
    v = report["envelope_bounds"]["v_p"]
    head = [f"pneucas verify {report['controller']} ({report['gains']['label']}), compensation "
            f"{report['compensation']}, " + ", ".join(f"{k} {v}" for k, v in report["configuration"].items()),
            f"envelope: |v_p| <= {v['used'][1]:.6g} m/s ({v['source']}); v_valve = {v['value']:.6g} m/s from "
            f"{v['formula']}", *(f"note: {n}" for n in report["notes"])]
    lines = [line for k, text in enumerate(head) for line in textwrap.wrap(text, 120, initial_indent="  " if k else "",
                                                                          subsequent_indent="    ")]
    lines += ["", *_row([name for name, _ in _COLUMNS]), "  ".join("-" * w for _, w in _COLUMNS)]
    for c in report["claims"]:
        text = [f"{c['statement']} [{_domain_text(c['domain'], report['envelope'])}]"]
        lines += _row([c["id"], text + ([f"assuming {c['assumption']}"] if c["assumption"] else []), c["verdict"],
                       c["method"]])
    for law in report["laws"]:
        verdict = "matches" if law["matches"] else ("undecided" if law["method"] == "undecided" else "DIFFERS")
        lines += _row([law["id"], f"law for {law['control']}: {law['detail']}", verdict, law["method"]])
    if "Q" in report:
        lines.append(f"Q (derived) minors {', '.join(f'{m:.6g}' for m in report['sylvester_minors'])}: "
                     f"{'positive definite' if report['positive_definite'] else 'NOT positive definite'}")
    lines.append(f"({report['elapsed_s']:.1f} s; the details and evidence of each claim: --json)")
    return "\n".join(lines)
