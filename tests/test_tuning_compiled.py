"""Compiled tuning cost, exact-plant tracking, per-term verdicts and Ctrl-C (pneucas.tuning).

The compiled cost and its reverse-mode gradient are checked against the CasADi VM evaluating
the same MX Functions and against :func:`exact_cost` (an independent VM horizon); the cache key
is checked to ignore gain values; Ctrl-C is tested by sending SIGINT to a real ``pneucas tune``.
"""

from __future__ import annotations

import dataclasses
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from pneucas.gains import load_gains, shipped
from pneucas.tuning import engine
from pneucas.tuning.compiled import run_costs
from pneucas.tuning.report import verdicts
from pneucas.tuning.smooth import argument_scales, parametric_smooth
from pneucas.tuning.spec import SpecError, load_spec

SPEC = """\
controller = "dabsmc"
compensation = "adaptive"
friction = "lugre"
base_gains = "hand"
horizon = {horizon}
[tune]
k1 = [5.0, 1000.0]
k2 = [5.0, 1000.0]
k3 = [20.0, 5000.0]
[weights]
e = 1.0
du = 1e-8
[[scenarios]]
name = "nominal"
[[scenarios]]
name = "less friction"
friction = 0.6
[solver]
max_iter = {max_iter}
{extra}
"""


def _spec(tmp_path, horizon=0.3, max_iter=5, extra="", name="spec.toml"):
    path = tmp_path / name
    path.write_text(SPEC.format(horizon=horizon, max_iter=max_iter, extra=extra), encoding="utf-8")
    return path


def test_compiled_cost_and_gradient_equal_the_vm(tmp_path):
    spec = load_spec(_spec(tmp_path))
    c, v = engine.build_problem(spec, "compiled"), engine.build_problem(spec, "vm")
    assert c.compiled and not v.compiled
    theta = c.theta0 + 0.1 * np.sin(np.arange(c.theta0.size) + 1.0)
    for d in (spec.delta, spec.delta / 10):
        assert float(c.smoothed(theta, d)) == pytest.approx(float(v.smoothed(theta, d)), rel=1e-12)
    th = ca.MX.sym("th", theta.size)
    grads = [np.asarray(ca.Function("g", [th], [ca.gradient(p.smoothed(th, spec.delta), th)])(theta)).ravel()
             for p in (c, v)]
    assert np.linalg.norm(grads[0]) > 0
    np.testing.assert_allclose(grads[0], grads[1], rtol=1e-9, atol=1e-12 * np.linalg.norm(grads[1]))
    # the exact-plant cost equals the independent VM horizon of exact_cost
    gains = spec.base.replace(**{k: float(np.exp(x)) for k, x in zip(spec.bounds, theta)})
    assert float(c.exact(theta)) == pytest.approx(engine.exact_cost(spec, gains), rel=1e-12)


def test_library_is_keyed_by_structure_not_by_gains(tmp_path):
    spec = load_spec(_spec(tmp_path))
    nominal, loops, _ = engine._runs(spec)
    cl = loops["ramp"]
    n = int(round(spec.horizon / spec.dt))
    T = cl.step_inputs(np.arange(n + 1) * spec.dt)
    libs = []
    for k1 in (80.0, 300.0):  # two start points: different argument scales, same structure
        g = spec.base.replace(k1=k1)
        x0 = cl.initial_state(nominal, nominal, g)
        X = np.hstack([x0[:, None], np.asarray(cl.horizon(n)(x0, T[:, :-1], nominal.vector(), nominal.vector(), g.vector()))])
        samples = [X[:, :-1], T[:, :-1], nominal.vector()[:, None], nominal.vector()[:, None], g.vector()[:, None]]
        scales = argument_scales(cl.step, samples)
        out_scales = argument_scales(cl.outputs, [X, T, *samples[2:]])
        rc = run_costs(cl, n, scales, out_scales, "compiled")
        libs.append(rc.library)
    assert libs[0] == libs[1] and Path(libs[0]).is_file()
    other = run_costs(cl, n + 10, scales, out_scales, "compiled")  # a longer horizon is another structure
    assert other.library != libs[0]


def test_quantizer_surrogate_is_the_identity():
    x = ca.SX.sym("x")
    q = 1e-6
    f = ca.Function("quantizer", [x], [q * ca.floor(x / q + 0.5)])
    g, ids = parametric_smooth(f, {})
    assert ids == []
    for v in (0.0, 3.3e-6, -7.71e-6):
        assert float(f(v)) == pytest.approx(round(v / q) * q, abs=1e-18)
        assert float(g(v, ca.DM(0, 1))) == pytest.approx(v, rel=1e-9, abs=1e-18)


def test_sensors_table_in_a_spec(tmp_path):
    spec = load_spec(_spec(tmp_path, extra='[sensors]\nfile = "fast_rig"\n'))
    assert spec.sensors.delay == 1 and spec.sensors.velocity == "regression"
    inline = load_spec(_spec(tmp_path, extra="[sensors]\ndelay = 2\n", name="b.toml"))
    assert inline.sensors.delay == 2
    with pytest.raises(SpecError, match="sensors"):
        load_spec(_spec(tmp_path, extra="[sensors]\nwobble = 1\n", name="c.toml"))


def test_not_lower_is_never_written_as_tuned(tmp_path):
    """A run whose best exact-plant point is the start raises (no file) unless best_so_far, which
    labels it as not tuned."""
    spec = load_spec(_spec(tmp_path))
    p = engine.build_problem(spec)
    search = engine._Search(p, lambda s: None)
    search.exact(p.theta0, "start")
    search.exact(p.theta0 + 3.0, "worse")  # k1..k3 20x larger: a worse exact cost
    assert search.best[2] == "start"
    converged = engine.Minimum(p.theta0, "Solve_Succeeded", True, 0, [], None)  # IPOPT converged, exact not lower
    with pytest.raises(engine.TuningError, match="did not go down"):
        engine._result(spec, search, converged, [], 0, time.perf_counter())
    res = engine._result(spec, search, converged, [], 0, time.perf_counter(), best_so_far=True)
    assert not res.improved and not res.success and "NOT tuned" in res.gains.label


def test_tune_lowers_the_exact_cost(tmp_path, run_cli):
    path = _spec(tmp_path, max_iter=8, extra="patience = 4\npolish = 10\n")
    out = tmp_path / "g.toml"
    rc, stdout, stderr = run_cli(["tune", path, "--out", out, "--best-so-far"], timeout=300)
    assert rc == 0, stderr
    spec = load_spec(path)
    tuned = load_gains(out, "dabsmc")
    assert engine.exact_cost(spec, tuned) < engine.exact_cost(spec, spec.base)
    assert "exact" in stdout and "compiled C" in stdout


def test_verdict_names_every_term_the_tuned_set_loses():
    keys = ("rms_e_mm", "max_e_mm", "rms_u_V", "rms_du_Vps", "mean_abs_du_V", "sat_pct")
    start = dict(zip(keys, (2.0, 5.0, 1.0, 10.0, 0.01, 0.0)))
    tuned = dict(zip(keys, (1.0, 4.0, 1.0, 80.0, 0.02, 0.0)))
    rows = [{"case": "dsine (held out)", "held_out": True, "set": "start", **start},
            {"case": "dsine (held out)", "held_out": True, "set": "tuned", **tuned},
            {"case": "ramp (tuned on)", "held_out": False, "set": "tuned", **tuned}]
    (line,) = verdicts(rows)
    assert "LOSES" in line and "RMS du/dt [V/s] 80 vs start (10)" in line and "mean |du| per step" in line
    assert "RMS e" not in line and "RMS u" not in line.replace("RMS u [V] 1", "")
    rows[1].update(start)
    assert "best set on every term" in verdicts(rows)[0]


def test_report_labels_a_friction_case_the_spec_tunes_on_as_tuned_on(tmp_path):
    """A friction-mismatch case is held out unless the spec has that plant among its scenarios
    for that reference: friction 0.6 on the ramp is tuned on, on the dsine (not a tuned
    reference) and at every other factor it is held out."""
    from pneucas.tuning.report import FRICTION_MISMATCH, held_out

    spec = load_spec(_spec(tmp_path, horizon=0.2))  # scenarios: nominal, friction x 0.6; the ramp
    rows = held_out(spec, {"start": spec.base}, draws=0, duration=0.2)
    friction = {r["case"]: r["held_out"] for r in rows if "friction" in r["case"]}
    assert len(friction) == 2 * len(FRICTION_MISMATCH)
    assert friction.pop("ramp, plant friction -40 % vs the model (tuned on)") is False
    assert all(friction.values()) and all(c.endswith("(held out)") for c in friction)


def _tune_process(args):
    from conftest import _default_sigint, _pneucas_command

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(_pneucas_command() + [str(a) for a in args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_default_sigint)


def _wait_for(proc, pattern, timeout=240):
    seen, end = "", time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stdout], [], [], 1.0)
        if ready:
            line = proc.stdout.readline()
            seen += line
            if pattern in line:
                return seen
            if not line and proc.poll() is not None:
                break
    raise AssertionError(f"{pattern!r} not seen: {seen}")


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a child process")
@pytest.mark.parametrize("keep", [False, True])
def test_ctrl_c_stops_within_a_second(tmp_path, keep):
    path = _spec(tmp_path, horizon=1.0, max_iter=200, extra="patience = 0\n")
    out = tmp_path / "g.toml"
    proc = _tune_process(["tune", path, "--out", out] + (["--best-so-far"] if keep else []))
    with proc:
        try:
            _wait_for(proc, "iter   2")
            t0 = time.monotonic()
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(timeout=30)
            took = time.monotonic() - t0
        finally:
            proc.kill()
        stderr = proc.stderr.read()
    assert rc == 130, stderr
    assert took < 1.0 + 0.5, took  # one IPOPT iteration of a 1 s horizon, plus process exit
    assert stderr.count("\n") == 1 and stderr.startswith("pneucas: interrupted"), stderr
    assert "NonIpopt" not in stderr and "IPOPT iterations" in stderr
    if keep:
        g = load_gains(out, "dabsmc")
        assert "INTERRUPTED" in g.label
    else:
        assert not out.exists()


def test_settle_leaves_the_start_up_transient_out_of_the_cost(tmp_path):
    """``settle = 0.1``: the compiled exact cost equals the spec's cost of the samples from
    t = 0.1 s on, computed independently from a VM simulation of the same run."""
    from pneucas.simulate import simulate_closed_loop

    spec = load_spec(tmp_path / _write_settle(tmp_path))
    assert spec.settle == 0.1 and spec.first_costed == 100
    p = engine.build_problem(spec)
    w = spec.weights
    by_hand = []
    for plant in spec.plant_params():
        res = simulate_closed_loop("dabsmc", "ramp", spec.base, params=plant, compensation="adaptive",
                                   controller_params=spec.nominal, duration=spec.horizon, backend="vm")
        e, u = res.e[100:], res.u[100:]
        by_hand.append(w["e"] * np.mean(e**2) + w["du"] * np.mean((np.diff(u) / spec.dt) ** 2))
    assert float(p.exact(p.theta0)) == pytest.approx(np.mean(by_hand), rel=1e-9)
    assert engine.exact_cost(spec, spec.base) == pytest.approx(np.mean(by_hand), rel=1e-9)
    with pytest.raises(SpecError, match="settle"):
        load_spec(tmp_path / _write_settle(tmp_path, 0.3, "bad.toml"))


def _write_settle(tmp_path, settle=0.1, name="settle.toml"):
    text = SPEC.format(horizon=0.3, max_iter=5, extra="").replace("horizon = 0.3\n", f"horizon = 0.3\nsettle = {settle}\n")
    (tmp_path / name).write_text(text, encoding="utf-8")
    return name


def test_patience_counts_only_new_bests_by_one_percent(tmp_path):
    """The monitor stops after ``patience`` iterations whose exact cost is not 1 % below the best
    so far; a smaller new best is kept as the best point but does not reset the count."""

    class Costs:  # stands in for the exact-plant Function: returns the scripted costs in turn
        def __init__(self, values):
            self.values = iter(values)

        def __call__(self, theta):
            return next(self.values)

    problem = engine.Problem(None, Costs([1.0, 0.995, 0.994, 0.993]), np.zeros(1), -np.ones(1), np.ones(1),
                             None, False, 0.0, 0.0, 1)
    search = engine._Search(problem, lambda s: None)
    search.exact(np.zeros(1), "start")  # 1.0
    look = search.monitor("stage", patience=3)
    notes = [look(k, np.array([float(k + 1)])) for k in range(3)]
    assert [stop for _, stop in notes] == [False, False, True]  # 0.5 %, 0.1 %, 0.1 %: no progress
    assert "by 1%" in notes[-1][0]
    assert search.best[1] == 0.993 and search.best[0][0] == 3.0  # the best is still kept
    again = engine._Search(dataclasses.replace(problem, exact=Costs([1.0, 0.98, 0.975, 0.96])), lambda s: None)
    again.exact(np.zeros(1), "start")
    look = again.monitor("stage", patience=2)
    assert [look(k, np.zeros(1))[1] for k in range(3)] == [False, False, False]  # 2 %, then 0.5 %, then 2 %


def test_every_iterate_satisfies_an_inactive_constraint(tmp_path):
    """Phase 1 of :func:`engine.minimize` (the extreme barrier): on a problem whose optimum is
    inside the feasible set, every iterate IPOPT reports satisfies the constraint and IPOPT
    converges to the unconstrained optimum without a second phase."""
    theta = ca.MX.sym("theta", 2)
    target = np.array([0.5, -0.3])
    J = ca.Function("J", [theta], [ca.sumsqr(theta - target) + 1.0])
    wall = ca.Function("wall", [theta], [1.0 - theta[0]])  # >= margin 0.01: theta0 <= 0.99
    seen = []
    m = engine.minimize(J, np.array([-1.0, 1.0]), [-2, -2], [2, 2], wall, 0.01, max_iter=50, ipopt={"tol": 1e-10},
                        monitor=lambda k, x: (seen.append(x.copy()), ("", False))[1])
    assert m.success and m.x == pytest.approx(target, abs=1e-6)  # wall 0.5 > ACTIVE_FACTOR x margin
    assert seen and all(1.0 - x[0] >= 0.01 for x in seen)
    assert len(m.history) == m.iterations + 1  # one phase: no second solve


def test_an_infeasible_start_goes_straight_to_the_constrained_phase():
    """No barrier phase from an infeasible start (the barrier would be +inf there): IPOPT's own
    constraint handling finds the constrained optimum theta = 0.9 of (theta - 2)^2 + 1."""
    theta = ca.MX.sym("theta", 1)
    J = ca.Function("J", [theta], [(theta[0] - 2.0) ** 2 + 1.0])
    wall = ca.Function("wall", [theta], [1.0 - theta[0]])
    m = engine.minimize(J, np.array([1.5]), [-2], [2], wall, 0.1, max_iter=50, ipopt={"tol": 1e-10})
    assert m.success and m.x == pytest.approx([0.9], abs=1e-6)
    assert len(m.history) == m.iterations + 1  # one solve: the constrained one


def test_settle_beyond_a_shortened_horizon_is_refused(tmp_path):
    """A spec shortened in code (``dataclasses.replace``, as the notebooks do) past its settle
    time has nothing to cost: one clear error, not a zero cost."""
    spec = dataclasses.replace(load_spec(tmp_path / _write_settle(tmp_path)), horizon=0.05)
    with pytest.raises(SpecError, match="settle"):
        engine.build_problem(spec)
    with pytest.raises(SpecError, match="settle"):
        engine.exact_cost(spec, spec.base)


def test_committed_dabsmc_result_tracks_as_its_note_says():
    """The committed tuned set (``data/gains/dabsmc_tuned.toml``), re-simulated here (20 s, exact plant, ideal
    feedback, controller on the nominal model): RMS e after 1 s <= 6 um and max |e| after 1 s
    <= 35 um on both references, <= 9 um (ramp) / <= 14 um (dsine) RMS with the plant's friction
    30 and 50 % off the model, mean |du| <= 0.1 V per step and <= 2 % of the samples at +-5 V
    (issue 12's targets; the committed set also keeps max |e| <= 35 um in the friction cases:
    28.5 um at worst).  A change to the plant or the law that moves these fails here until the
    study is re-run."""
    from pneucas.params import Params
    from pneucas.simulate import simulate_closed_loop
    from pneucas.tuning.report import metrics
    from pneucas.tuning.spec import FRICTION_FIELDS

    gains = shipped("dabsmc", "tuned")
    assert gains.options["v_smooth"] == 1e-3 and gains.options["fhat_dot"] == "exact"
    assert gains.options["deadband_inverse"] and gains.options["deadband_width"] == 0.05
    nominal = Params.canonical()
    for ref, bound in (("ramp", 9e-3), ("dsine", 14e-3)):
        for factor in (1.0, 0.5, 0.7, 1.3, 1.5):
            plant = nominal.replace(**{k: getattr(nominal, k) * factor for k in FRICTION_FIELDS})
            res = simulate_closed_loop("dabsmc", ref, gains, plant, "lugre", "adaptive", duration=20.0,
                                       controller_params=nominal, backend="compiled")
            m = metrics(res, nominal.u_max)
            assert m["rms_e_mm"] <= (6e-3 if factor == 1.0 else bound) and m["max_e_mm"] <= 35e-3, (ref, factor, m)
            assert m["mean_abs_du_V"] <= 0.1 and m["sat_pct"] <= 2.0, (ref, factor, m)


OVERFLOWING = """\
controller = "dabsmc"
compensation = "adaptive"
base_gains = "hand"
references = ["dsine"]
horizon = 14.0
[options]
v_smooth = 1e-3
deadband_inverse = true
deadband_width = 0.05
[tune]
k1 = [5.0, 1000.0]
k2 = [5.0, 1000.0]
[[scenarios]]
name = "friction 40 % below the model"
friction = 0.6
[smoothing]
delta = 0.01
homotopy = [0.003]
[solver]
polish = {polish}
polish_step = 0.3
"""


@pytest.mark.parametrize("polish", [0, pytest.param(12, marks=pytest.mark.slow)])  # 12: 17 s, -m slow
def test_a_start_whose_gradient_overflows_stops_ipopt_at_once_and_says_so(tmp_path, polish):
    """The hand set with the smoothed deadband inverse chatters on the decreasing sine with 40 %
    less friction: over 14 s the smoothed cost is finite but its reverse-mode gradient is not
    (measured: 1e75 at 3 s, 1e126 at 4 s, NaN at 14 s).  IPOPT stops before its first step at
    each width, ``tune`` says why, and the result is the polish's — tuned only when the exact cost
    went down."""
    path = tmp_path / "s.toml"
    path.write_text(OVERFLOWING.format(polish=polish), encoding="utf-8")
    spec = load_spec(path)
    lines = []
    if not polish:
        with pytest.raises(engine.TuningError, match="did not go down"):
            engine.tune(spec, lines.append, backend="vm")
    else:
        res = engine.tune(spec, lines.append, backend="vm")
        assert res.improved and res.success and res.iterations == 0 and res.polish_evaluations == polish
        assert res.exact_final < res.exact_start
        assert "IPOPT made no step" in res.gains.label and "best point: polish" in res.gains.label
        assert [st["status"] for st in res.stages] == [engine.NO_GRADIENT] * 2
    skipped = [ln for ln in lines if engine.NO_GRADIENT in ln]
    assert len(skipped) == 2 and all("IPOPT cannot run at this width" in ln and "14 s horizon" in ln for ln in skipped)
    assert not any(ln.startswith("iter ") for ln in lines)  # IPOPT never iterated
