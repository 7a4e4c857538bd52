"""Gain tuning (pneucas.tuning): exact gradients, a toy problem with a known optimum, the
Sylvester constraint, spec validation through the library and the command line, and a tiny real
``pneucas tune`` run.

Everything here runs short horizons (<= 0.5 s), so the whole file takes well under a minute.
"""

from __future__ import annotations

import re
from fractions import Fraction
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize as scipy_minimize
from scipy.optimize import minimize_scalar

from pneucas.gains import load_gains, shipped
from pneucas.integrate import horizon, rk4_step
from pneucas.lyapunov.sylvester import sylvester
from pneucas.params import Params
from pneucas.tuning.engine import cost_function, exact_cost, minimize
from pneucas.tuning.spec import SpecError, load_spec

BACKSTEPPING = """\
controller = "backstepping"
compensation = "model"
friction = "lugre"
base_gains = "hand"
references = ["ramp"]
horizon = {horizon}
[tune]
k1 = [5.0, 1000.0]
k2 = [2.0, 1000.0]
k3 = [10.0, 5000.0]
[weights]
e = 1.0
u = 1e-9
{extra}
"""

DABSMC = """\
controller = "dabsmc"
compensation = "adaptive"
friction = "lugre"
base_gains = "hand"
horizon = {horizon}
[tune]
{tune}
[weights]
e = 1.0
u = 1e-9
du = 1e-12
[constraints]
sylvester_margin = 1e-3
[[scenarios]]
name = "nominal"
[[scenarios]]
name = "heavy, more friction"
M = 1.2
friction = 1.3
"""
DABSMC_TUNE = """\
k1 = [5.0, 1000.0]
k2 = [5.0, 1000.0]
k3 = [20.0, 5000.0]
Gamma1 = [1e3, 1e7]
Gamma2 = [1e2, 1e6]
Gamma3 = [1.0, 1e4]
gamma1 = [1e-8, 1e-2]
"""

NOMINAL = Params.canonical()


def _write(folder: Path, text: str, name: str = "spec.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _central_difference(J, theta, h=1e-4):
    out = np.zeros(len(theta))
    for i in range(len(theta)):
        step = np.zeros(len(theta))
        step[i] = h
        out[i] = (float(J(theta + step)) - float(J(theta - step))) / (2 * h)
    return out


# -- (1) exact gradient of the tuning cost ------------------------------------------------

@pytest.mark.parametrize("case", ["backstepping", "dabsmc"])
def test_gradient_equals_central_difference(case, tmp_path):
    if case == "backstepping":
        text = BACKSTEPPING.format(horizon=0.5, extra="[[scenarios]]\nname = \"nominal\"\n"
                                                      "[[scenarios]]\nname = \"heavy\"\nM = 1.2\nfriction = 1.3\n")
    else:
        text = DABSMC.format(horizon=0.3, tune=DABSMC_TUNE)
    spec = load_spec(_write(tmp_path, text))
    J, theta0, lbx, ubx, con = cost_function(spec)
    assert (con is not None) == (case == "dabsmc")
    np.testing.assert_allclose(theta0, np.log([spec.base.values[k] for k in spec.bounds]), rtol=1e-15)
    np.testing.assert_allclose(np.exp(lbx), [b[0] for b in spec.bounds.values()], rtol=1e-12)
    np.testing.assert_allclose(np.exp(ubx), [b[1] for b in spec.bounds.values()], rtol=1e-12)
    grad = J.factory("grad_J", ["theta"], ["grad:J:theta"])
    # at the start and at a second point inside the bounds (not a special one)
    for theta in (theta0, theta0 + 0.05 * np.cos(np.arange(len(theta0)))):
        g = np.asarray(grad(theta)).ravel()
        fd = _central_difference(J, theta)
        assert np.all(np.isfinite(g)) and np.linalg.norm(g) > 0
        np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.linalg.norm(g))
        # ca.gradient of the expression gives the same numbers
        th = ca.MX.sym("th", len(theta))
        g2 = np.asarray(ca.Function("g2", [th], [ca.gradient(J(th), th)])(theta)).ravel()
        np.testing.assert_allclose(g2, g, rtol=1e-10, atol=1e-12 * np.linalg.norm(g))


def test_smoothed_start_cost_close_to_exact_plant_for_backstepping(tmp_path):
    """With delta = 1e-2 the smoothed cost is the exact-plant cost to within 10 % (3.4 % here)."""
    spec = load_spec(_write(tmp_path, BACKSTEPPING.format(horizon=0.5, extra="")))
    J, theta0, *_ = cost_function(spec)
    assert float(J(theta0)) == pytest.approx(exact_cost(spec, spec.base), rel=0.1)


# -- (2) toy problem with a known optimum -------------------------------------------------

TOY_A, TOY_R, TOY_H, TOY_T = 1.0, 0.1, 1e-3, 5.0  # x' = a x + u, u = -k x, cost mean(x^2 + r u^2)


def _toy_cost_function():
    n = int(round(TOY_T / TOY_H))
    x, t, w = ca.SX.sym("x"), ca.SX.sym("t"), ca.SX.sym("k")
    rhs = ca.Function("rhs", [x, t, w], [TOY_A * x - w * x], ["x", "t", "w"], ["xdot"])
    run = horizon(rk4_step(rhs, TOY_H), n)
    theta = ca.MX.sym("theta")
    k = ca.exp(theta)
    X = ca.horzcat(1.0, run(1.0, ca.DM(np.arange(n) * TOY_H).T, k))  # x0 = 1 and the n steps
    return ca.Function("toy", [theta], [ca.sumsqr(X) * (1 + TOY_R * k**2) / (n + 1)], ["theta"], ["J"]), n


def _toy_cost_numpy(k, n):
    """The same discrete cost, independently: RK4 on a linear ODE multiplies by R(h (a - k))."""
    z = TOY_H * (TOY_A - k)
    R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    return np.mean(R ** (2 * np.arange(n + 1))) * (1 + TOY_R * k**2)


def test_toy_problem_optimum_is_found():
    J, n = _toy_cost_function()
    assert float(J(np.log(3.0))) == pytest.approx(_toy_cost_numpy(3.0, n), rel=1e-12)
    m = minimize(J, np.array([np.log(2.0)]), [np.log(0.5)], [np.log(100.0)], max_iter=100, ipopt={"tol": 1e-12})
    assert m.success, m.status
    k_found = float(np.exp(m.x[0]))
    ref = minimize_scalar(lambda k: _toy_cost_numpy(k, n), bounds=(1.5, 20.0), method="bounded",
                          options={"xatol": 1e-12})
    assert k_found == pytest.approx(ref.x, rel=1e-4)
    # and, for this small dt and long horizon, near the continuous-time LQR gain a + sqrt(a^2 + 1/r)
    assert k_found == pytest.approx(TOY_A + np.sqrt(TOY_A**2 + 1 / TOY_R), rel=1e-2)
    # the history records one line per iteration, costs decreasing overall
    assert len(m.history) == m.iterations + 1
    assert m.history[-1][1] < m.history[0][1]


# -- (3) the Sylvester constraint is active when the unconstrained optimum violates it -----

SYLVESTER_TUNE = """\
k1 = [1e-3, 1e6]
k2 = [1e-3, 1e6]
k3 = [1e-3, 1e6]
Gamma1 = [1e-3, 1e9]
Gamma2 = [1e-3, 1e9]
"""


def _derived_Q(gains):
    Q, _ = sylvester("derived")(*gains, NOMINAL.A, NOMINAL.M)
    return np.asarray(Q)


def _exact_minors(gains):
    """Leading principal minors of the derived Q in exact rational arithmetic."""
    k1, k2, k3, G1, G2 = map(Fraction, gains)
    a = Fraction(NOMINAL.A) / Fraction(NOMINAL.M)
    Q = [[k1 + k3 * G1**2, k3 * G1 * G2, k3 * G1], [k3 * G1 * G2, k2 + k3 * G2**2, k3 * G2 - a / 2],
         [k3 * G1, k3 * G2 - a / 2, k3]]
    m2 = Q[0][0] * Q[1][1] - Q[0][1] ** 2
    m3 = (Q[0][0] * (Q[1][1] * Q[2][2] - Q[1][2] ** 2) - Q[0][1] * (Q[0][1] * Q[2][2] - Q[1][2] * Q[0][2])
          + Q[0][2] * (Q[0][1] * Q[1][2] - Q[1][1] * Q[0][2]))
    return Q, (Q[0][0], m2, m3)


def test_sylvester_constraint_is_active(tmp_path):
    spec = load_spec(_write(tmp_path, DABSMC.format(horizon=0.01, tune=SYLVESTER_TUNE)))
    _, _, lbx, ubx, con = cost_function(spec)
    margin = spec.sylvester_margin
    target = np.log([1.0, 1.0, 1.0, 1e4, 1.0])  # (A/M) Gamma1 = 5.5: large coupling, Q indefinite
    # the constraint Function is the normalized minors m1/k1, m2/(k1 k2), m3/(k1 k2 k3)
    Qe, me = _exact_minors(np.exp(target))
    assert me[2] < 0, "the target gains should make the derived Q indefinite"
    k1e, k2e, k3e = (Fraction(v) for v in np.exp(target)[:3])
    normalized = [me[0] / k1e, me[1] / (k1e * k2e), me[2] / (k1e * k2e * k3e)]
    np.testing.assert_allclose(np.asarray(con(target)).ravel(), [float(v) for v in normalized], rtol=1e-6)
    Q = _derived_Q(np.exp(target))
    corr = Q / np.sqrt(np.outer(np.diag(Q), np.diag(Q)))
    assert np.linalg.eigvalsh(corr)[0] < 0  # indefinite, seen without determinants too

    theta = ca.MX.sym("theta", 5)
    pull = ca.Function("pull", [theta], [ca.sumsqr(theta - target) + 1.0], ["theta"], ["J"])
    start = np.log([1.0, 1.0, 1.0, 10.0, 1.0])
    assert np.all(np.asarray(con(start)).ravel() >= margin)  # feasible start
    free = minimize(pull, start, lbx, ubx, max_iter=100, ipopt={"tol": 1e-10})
    assert free.success
    np.testing.assert_allclose(free.x, target, atol=1e-6)
    assert np.min(np.asarray(con(free.x)).ravel()) < margin  # the unconstrained optimum violates it

    m = minimize(pull, start, lbx, ubx, con, margin, max_iter=200, ipopt={"tol": 1e-10})
    assert m.success, m.status
    minors = np.asarray(con(m.x)).ravel()
    active = int(np.argmin(minors))
    assert active == 2
    # IPOPT relaxes bounds by bound_relax_factor = 1e-8: the active minor sits within 1e-8 of the margin
    assert abs(minors[active] - margin) <= 1e-6
    assert np.all(minors >= margin - 1e-6)
    assert m.history[-1][2] <= 1e-6
    # positive definite at the solution (exact arithmetic), and a KKT point: an independent
    # SLSQP solve of the same problem with a closed-form minor lands on the same gains
    assert all(v > 0 for v in _exact_minors(np.exp(m.x))[1])
    a = NOMINAL.A / NOMINAL.M

    def m3_closed_form(th):  # det Q = k3 (k1 (k2 + a G2) - a^2 G1^2 / 4) - k1 a^2 / 4 (in s-coordinates)
        k1, k2, k3, G1, G2 = np.exp(th)
        det = k3 * (k1 * (k2 + a * G2) - a**2 * G1**2 / 4) - k1 * a**2 / 4
        return det / (k1 * k2 * k3)

    assert m3_closed_form(m.x) == pytest.approx(minors[2], rel=1e-8)
    ref = scipy_minimize(lambda th: np.sum((th - target) ** 2), start, jac=lambda th: 2 * (th - target),
                         method="SLSQP", options={"ftol": 1e-12, "maxiter": 500},
                         constraints=[{"type": "ineq", "fun": lambda th: (m3_closed_form(th) - margin) / margin}])
    # (SLSQP stops at its line-search precision limit there, so its own success flag is not used)
    assert m3_closed_form(ref.x) == pytest.approx(margin, rel=1e-6)
    assert np.sum((ref.x - target) ** 2) == pytest.approx(float(pull(m.x)) - 1.0, rel=1e-5)
    np.testing.assert_allclose(m.x, ref.x, atol=1e-4)


def test_best_iterate_includes_the_solution_on_an_active_constraint(tmp_path):
    spec = load_spec(_write(tmp_path, DABSMC.format(horizon=0.01, tune=SYLVESTER_TUNE)))
    _, _, lbx, ubx, con = cost_function(spec)
    target = np.log([1.0, 1.0, 1.0, 1e4, 1.0])
    theta = ca.MX.sym("theta", 5)
    pull = ca.Function("pull", [theta], [ca.sumsqr(theta - target) + 1.0], ["theta"], ["J"])
    m = minimize(pull, np.log([1.0, 1.0, 1.0, 10.0, 1.0]), lbx, ubx, con, spec.sylvester_margin, max_iter=200)
    assert m.success
    assert m.best[1] == pytest.approx(float(pull(m.x)), rel=1e-6)


def test_sylvester_minors_sign_at_si_scale_gains():
    gains = (80.0, 80.0, 400.0, 1e6, 3.6e4)  # hand k's, Gamma1 raised: (A/M) Gamma1 = 555, Q indefinite
    _, exact = _exact_minors(gains)
    assert exact[2] < 0
    _, m = sylvester("derived")(*gains, NOMINAL.A, NOMINAL.M)
    assert float(m[2]) < 0


# -- (4) bad specs: SpecError with one line naming the field; CLI exit 2 -------------------

GOOD = BACKSTEPPING.format(horizon=0.5, extra="")


def _edit(old, new):
    assert old in GOOD
    return GOOD.replace(old, new, 1)


BAD_SPECS = [
    # id, file text (None: missing file), the field the message must name
    ("unknown-top-key", "colour = 'red'\n" + GOOD, "colour"),
    ("unknown-controller", _edit('"backstepping"', '"pid"'), "controller"),
    ("missing-controller", _edit('controller = "backstepping"\n', ""), "controller"),
    ("compensation-not-available", _edit('"model"', '"adaptive"'), "compensation"),
    ("unknown-friction", _edit('friction = "lugre"', 'friction = "coulomb"'), "friction"),
    ("unknown-observer", "observer = 'kalman'\n" + GOOD, "observer"),
    ("unknown-reference", _edit('["ramp"]', '["square"]'), "references"),
    ("tune-missing", GOOD.split("[tune]")[0], "tune"),
    ("tuned-gain-unknown", _edit("k3 = [10.0, 5000.0]", "k9 = [10.0, 5000.0]"), "tune.k9"),
    ("bounds-not-a-pair", _edit("[10.0, 5000.0]", "[10.0]"), "tune.k3"),
    ("bounds-not-a-list", _edit("[10.0, 5000.0]", "10.0"), "tune.k3"),
    ("bound-not-a-number", _edit("[10.0, 5000.0]", '["ten", 5000.0]'), "tune.k3[0]"),
    ("bound-nonpositive", _edit("[10.0, 5000.0]", "[0.0, 5000.0]"), "tune.k3[0]"),
    ("bound-int-beyond-float", _edit("[10.0, 5000.0]", "[1" + "0" * 400 + ", 5000.0]"), "tune.k3[0]"),
    ("lower-above-upper", _edit("[10.0, 5000.0]", "[5000.0, 10.0]"), "tune.k3"),
    ("lower-equals-upper", _edit("[10.0, 5000.0]", "[200.0, 200.0]"), "tune.k3"),
    ("start-outside-bounds", _edit("[10.0, 5000.0]", "[300.0, 5000.0]"), "tune.k3"),
    ("unknown-weight", _edit("u = 1e-9", "v = 1e-9"), "weights.v"),
    ("weight-not-a-number", _edit("u = 1e-9", 'u = "small"'), "weights.u"),
    ("negative-weight", _edit("u = 1e-9", "u = -1e-9"), "weights.u"),
    ("zero-tracking-weight", _edit("e = 1.0", "e = 0.0"), "weights.e"),
    ("nan-weight", _edit("u = 1e-9", "u = nan"), "weights.u"),
    ("unknown-scenario-key", GOOD + "[[scenarios]]\nname = 'x'\nmass = 1.2\n", "scenarios[0].mass"),
    ("negative-scenario-factor", GOOD + "[[scenarios]]\nname = 'x'\nM = -1.2\n", "scenarios[0].M"),
    ("scenarios-empty", "scenarios = []\n" + GOOD, "scenarios"),
    ("horizon-not-multiple-of-dt", _edit("horizon = 0.5", "horizon = 0.5005"), "horizon"),
    ("negative-horizon", _edit("horizon = 0.5", "horizon = -1.0"), "horizon"),
    ("zero-dt", _edit("horizon = 0.5", "horizon = 0.5\ndt = 0.0"), "dt"),
    ("max-iter-not-int", GOOD + "[solver]\nmax_iter = 3.5\n", "solver.max_iter"),
    ("max-iter-zero", GOOD + "[solver]\nmax_iter = 0\n", "solver.max_iter"),
    ("unknown-solver-key", GOOD + "[solver]\nmaxiter = 3\n", "solver.maxiter"),
    ("zero-polish-step", GOOD + "[solver]\npolish_step = 0.0\n", "solver.polish_step"),
    ("text-polish-step", GOOD + "[solver]\npolish_step = 'wide'\n", "solver.polish_step"),
    ("deadband-width-without-inverse",
     _edit("[tune]", "[options]\ndeadband_inverse = false\ndeadband_width = 0.05\n[tune]"), "options.deadband_width"),
    ("unknown-smoothing-key", GOOD + "[smoothing]\nwidth = 0.1\n", "smoothing.width"),
    ("zero-delta", GOOD + "[smoothing]\ndelta = 0.0\n", "smoothing.delta"),
    ("unknown-constraint", GOOD + "[constraints]\nmargin = 0.1\n", "constraints.margin"),
    ("base-gains-not-a-string", _edit('base_gains = "hand"', "base_gains = 3"), "base_gains"),
    ("base-gains-file-missing", _edit('base_gains = "hand"', 'base_gains = "nosuch.toml"'), "nosuch.toml"),
    ("toml-syntax-error", GOOD + "[weights\n", "invalid TOML"),
    ("duplicate-key", GOOD.replace("u = 1e-9", "u = 1e-9\nu = 2e-9"), "invalid TOML"),
    ("missing-file", None, "cannot read tuning spec"),
    ("weights-not-a-table", "weights = 3\n" + GOOD.replace("[weights]\ne = 1.0\nu = 1e-9\n", ""), "weights"),
    ("solver-not-a-table", "solver = 3\n" + GOOD, "solver"),
    ("smoothing-not-a-table", "smoothing = 0.1\n" + GOOD, "smoothing"),
    ("unknown-base-gains-set", _edit('base_gains = "hand"', 'base_gains = "nosuch"'), "base_gains"),
    ("option-of-another-controller", GOOD + "[options]\nv_smooth = 1e-3\n", "options.v_smooth"),
    ("bad-option-value", GOOD + "[options]\nk_sm = -1.0\n", "options.k_sm"),
    ("options-not-a-table", "options = 3\n" + GOOD, "options"),
    ("plant-not-a-string", "plant = 3\n" + GOOD, "plant"),
    ("plant-file-missing", 'plant = "nosuch.toml"\n' + GOOD, "nosuch.toml"),
    ("plant-file-not-parameters", 'plant = "bad.toml"\n' + GOOD, "plant: "),  # the spec itself
    ("controller-model-missing", 'controller_model = "nosuch.toml"\n' + GOOD, "controller_model: "),
    ("scale-not-a-pair", _edit("[10.0, 5000.0]", "{scale = [0.5]}"), "tune.k3.scale"),
    ("scale-excludes-the-start", _edit("[10.0, 5000.0]", "{scale = [2.0, 10.0]}"), "tune.k3.scale"),
    ("scale-nonpositive", _edit("[10.0, 5000.0]", "{scale = [0.0, 10.0]}"), "tune.k3.scale[0]"),
    ("scale-nan", _edit("[10.0, 5000.0]", "{scale = [nan, 10.0]}"), "tune.k3.scale[0]"),
    ("scale-unknown-key", _edit("[10.0, 5000.0]", "{factor = [0.1, 10.0]}"), "tune.k3.factor"),
    ("scale-missing", _edit("[10.0, 5000.0]", "{}"), "tune.k3"),
    ("reference-file-missing", _edit('["ramp"]', '["nosuch.toml"]'), "references[0]: "),
    ("reference-file-not-a-reference", _edit('["ramp"]', '["ramp", "bad.toml"]'), "references[1]: "),  # the spec
    ("reference-neither-name-nor-file", _edit('["ramp"]', '["ramp.txt"]'), "references[0]"),
]
SUBPROCESS_CASES = ("unknown-controller", "lower-above-upper", "toml-syntax-error", "missing-file")


def _case_id(case):
    return case.values[0] if hasattr(case, "values") else case[0]


def _make(case_text, folder: Path) -> Path:
    path = folder / "bad.toml"
    if case_text is not None:
        path.write_text(case_text, encoding="utf-8")
    return path


def test_the_good_spec_loads(tmp_path):
    spec = load_spec(_write(tmp_path, GOOD))
    assert spec.controller == "backstepping" and list(spec.bounds) == ["k1", "k2", "k3"]
    assert spec.horizon == 0.5 and spec.weights == {"e": 1.0, "u": 1e-9, "du": 0.0}
    assert spec.base.options["k_sm"] == shipped("backstepping", "hand").options["k_sm"] == 10000.0


def test_spec_options_override_the_base_gains_options(tmp_path):
    """``[options]`` replaces the named options of ``base_gains`` and keeps the others."""
    spec = load_spec(_write(tmp_path, GOOD + "[options]\nk_sm = 500.0\n"))
    hand = shipped("backstepping", "hand")
    assert spec.base.options == {**hand.options, "k_sm": 500.0} and spec.base.values == hand.values


@pytest.mark.parametrize("cid, text, field", BAD_SPECS, ids=[_case_id(c) for c in BAD_SPECS])
def test_bad_spec_raises_one_line_naming_the_field(cid, text, field, tmp_path):
    path = _make(text, tmp_path)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    message = str(info.value)
    assert "\n" not in message and "\r" not in message, message
    assert message.startswith(f"{path}: "), message
    assert field in message, f"{message!r} does not name {field!r}"


@pytest.mark.parametrize("cid, text, field", BAD_SPECS, ids=[_case_id(c) for c in BAD_SPECS])
def test_bad_spec_cli_exits_2_with_one_line(cid, text, field, tmp_path, run_main):
    path = _make(text, tmp_path)
    out = tmp_path / "g.toml"
    rc, stdout, stderr = run_main(["tune", path, "--out", out])
    assert rc == 2, (rc, stderr)
    assert stderr.endswith("\n") and stderr.count("\n") == 1, repr(stderr)
    assert stderr.startswith("pneucas: error: ") and "Traceback" not in stderr
    assert field in stderr
    assert not out.exists()


@pytest.mark.parametrize("cid", SUBPROCESS_CASES)
def test_bad_spec_real_process_exits_2(cid, tmp_path, run_cli):
    (case,) = [c for c in BAD_SPECS if _case_id(c) == cid]
    _, text, field = case
    path = _make(text, tmp_path)
    out = tmp_path / "g.toml"
    rc, stdout, stderr = run_cli(["tune", path, "--out", out])
    assert rc == 2, (rc, stderr)
    assert stderr.count("\n") == 1 and stderr.startswith("pneucas: error: ") and field in stderr, repr(stderr)
    assert "Traceback" not in stderr and stdout == ""
    assert not out.exists()


def test_out_folder_missing_exits_2(tmp_path, run_main):
    path = _write(tmp_path, GOOD)
    rc, _, stderr = run_main(["tune", path, "--out", tmp_path / "nope" / "g.toml"])
    assert rc == 2 and stderr.count("\n") == 1 and "--out" in stderr


def test_unknown_ipopt_option_exits_2(tmp_path, run_cli):
    path = _write(tmp_path, BACKSTEPPING.format(horizon=0.01, extra="[solver]\nmax_iter = 1\n"
                                                                    "[solver.ipopt]\nno_such_option = 1\n"))
    out = tmp_path / "g.toml"
    rc, _, stderr = run_cli(["tune", path, "--out", out])
    assert not out.exists()
    assert rc == 2 and stderr.count("\n") == 1 and "no_such_option" in stderr, (rc, stderr[-300:])


# -- (5) a tiny real run through the command line ----------------------------------------

TINY = BACKSTEPPING.format(horizon=0.5, extra="[[scenarios]]\nname = \"nominal\"\n[[scenarios]]\nname = \"heavy\"\n"
                                              "M = 1.2\nfriction = 1.3\n[solver]\nmax_iter = 3\n")


def test_tiny_tune_run_writes_a_better_gain_file(tmp_path, run_cli):
    spec_path = _write(tmp_path, TINY)
    out = tmp_path / "gains.toml"
    rc, stdout, stderr = run_cli(["tune", spec_path, "--out", out, "--best-so-far"], timeout=120)
    assert rc == 0, stderr
    assert re.search(r"^iter +0 +cost", stdout, re.M) and re.search(r"^iter +3 +cost", stdout, re.M), stdout
    assert "Maximum_Iterations_Exceeded" in stdout
    spec = load_spec(spec_path)
    tuned = load_gains(out, "backstepping")
    assert tuned.options == spec.base.options  # untuned settings carried over
    assert tuned.values != spec.base.values
    for name, (lo, hi) in spec.bounds.items():
        assert lo <= tuned.values[name] <= hi
    start, final = exact_cost(spec, spec.base), exact_cost(spec, tuned)
    assert np.isfinite(final) and final <= start
    reported = re.search(r"exact-plant cost (\S+) -> (\S+)$", stdout, re.M)
    assert float(reported.group(1)) == pytest.approx(start, rel=1e-9)
    assert float(reported.group(2)) == pytest.approx(final, rel=1e-9)


def test_run_stopping_at_max_iter_without_best_so_far_fails_and_writes_nothing(tmp_path, run_main):
    spec_path = _write(tmp_path, TINY)
    out = tmp_path / "gains.toml"
    rc, stdout, stderr = run_main(["tune", spec_path, "--out", out])
    assert rc == 1, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("pneucas: tuning failed: ")
    assert "Maximum_Iterations_Exceeded" in stderr and "--best-so-far" in stderr
    assert "iter   3" in stdout
    assert not out.exists()
