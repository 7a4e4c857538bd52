"""Test power of ``pneucas.tuning`` (issue 21 item 8, group C): values the mutation run of
``docs/mutation.md`` showed unchecked — the scenario multipliers field by field, the documented
default weights, the IPOPT options checked one by one, the bounds relative to the start at their
limits, the horizon's whole number of steps, the report's metrics, verdicts, table and figure, the
per-run cost, the IPOPT callback's feasibility limit, the DAB-SMC Sylvester constraint, minimize's
default margin and the Ctrl-C flag.

Expected values are computed here by hand (from the spec's text, the parameter file, the seeded
generator) or by a second route (the closed loop simulated on the VM).
"""

from __future__ import annotations

import math
import os
import signal
import threading
import types
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from drawn_figures import figures_drawn

from pneucas.gains import shipped
from pneucas.lyapunov.sylvester import sylvester
from pneucas.params import Params
from pneucas.simulate import simulate_closed_loop
from pneucas.tuning.compiled import cost_of
from pneucas._ipopt import SigintFlag
from pneucas.tuning.engine import TuningError, TuningResult, _non_finite_gradient, _Progress, _simplex, build_problem, minimize
from pneucas.tuning.report import TERMS, before_after_figure, held_out, metrics, parameter_draws, verdicts, write_report
from pneucas.tuning.smooth import parametric_smooth
from pneucas.tuning.spec import FRICTION_FIELDS, SpecError, TuningSpec, load_spec

P = Params.canonical()

SPEC = """\
controller = "backstepping"
compensation = "model"
base_gains = "hand"
references = ["ramp"]
horizon = {horizon}
dt = {dt}
[tune]
{tune}
{extra}
"""


def _spec(folder: Path, tune: str = "k1 = [5.0, 1000.0]", extra: str = "", horizon="0.3", dt="1e-3",
          name: str = "spec.toml") -> Path:
    path = folder / name
    path.write_text(SPEC.format(tune=tune, extra=extra, horizon=horizon, dt=dt), encoding="utf-8")
    return path


# -- scenarios -------------------------------------------------------------------------------------

def test_scenario_multipliers_field_by_field(tmp_path):
    """``friction`` scales the five friction fields, any other key only its own field."""
    extra = ("[[scenarios]]\nname = 'nominal'\n[[scenarios]]\nname = 'worn'\nfriction = 1.3\nM = 1.2\n"
             "[[scenarios]]\nname = 'stiff'\nsigma0 = 2.0\n[[scenarios]]\nname = 'mass'\nM = 0.5\n")
    spec = load_spec(_spec(tmp_path, extra=extra))
    nominal, worn, stiff, mass = spec.plant_params()
    assert nominal == P
    for f in FRICTION_FIELDS:
        assert getattr(worn, f) == getattr(P, f) * 1.3
    assert worn.M == P.M * 1.2 and worn.replace(M=P.M, **{f: getattr(P, f) for f in FRICTION_FIELDS}) == P
    assert stiff.sigma0 == 2.0 * P.sigma0 and stiff.replace(sigma0=P.sigma0) == P  # F_C etc. untouched
    assert mass.M == 0.5 * P.M and mass.replace(M=P.M) == P
    assert set(FRICTION_FIELDS) == {"sigma0", "sigma1", "sigma2", "F_S", "F_C"}


def test_default_weights_are_the_documented_ones(tmp_path):
    """No ``[weights]``: e = 1, u = du = 0, both for a loaded spec and a TuningSpec built in code."""
    spec = load_spec(_spec(tmp_path))
    assert spec.weights == {"e": 1.0, "u": 0.0, "du": 0.0}
    built = TuningSpec("backstepping", shipped("backstepping", "hand"), {"k1": (5.0, 1000.0)})
    assert built.weights == spec.weights and built.dt == 1e-3 and built.horizon == 8.0 and built.settle == 0.0
    # the solver's and smoothing's documented defaults, the same in code and from a file
    for s in (spec, built):
        assert (s.max_iter, s.patience, s.polish, s.polish_step) == (30, 0, 0, 0.05)
        assert (s.delta, s.homotopy, s.sylvester_margin) == (0.01, (), 1e-3)


# -- IPOPT options: each one checked -----------------------------------------------------------------

@pytest.mark.parametrize("options, message", [
    ("tol = 1e-6\nnosuch_option = 3", r"solver\.ipopt\.nosuch_option: IPOPT has no such option$"),
    ("acceptable_iter = 3.5", r"solver\.ipopt\.acceptable_iter: IPOPT takes an integer, got 3\.5$"),
    ("tol = 'small'", r"solver\.ipopt\.tol: IPOPT takes a real number, got 'small'$"),
    ("tol = -1.0", r"solver\.ipopt\.tol: IPOPT rejects -1\.0"),
])
def test_every_ipopt_option_is_checked(tmp_path, options, message):
    with pytest.raises(SpecError, match=message):
        load_spec(_spec(tmp_path, extra=f"[solver.ipopt]\n{options}\n"))


def test_a_non_finite_real_ipopt_option_is_refused(tmp_path):
    with pytest.raises(SpecError, match=r"solver\.ipopt\.tol"):
        load_spec(_spec(tmp_path, extra="[solver.ipopt]\ntol = nan\n"))


def test_valid_ipopt_options_are_kept_and_stdout_is_given_back(tmp_path, capfd):
    """Integer, real and string options pass; checking them borrows file descriptor 1 (IPOPT prints
    there) and gives it back: a write to fd 1 afterwards reaches the real stdout."""
    extra = "[solver.ipopt]\ntol = 1e-7\nacceptable_iter = 4\nmu_strategy = 'adaptive'\n"
    spec = load_spec(_spec(tmp_path, extra=extra))
    assert spec.ipopt == {"tol": 1e-7, "acceptable_iter": 4, "mu_strategy": "adaptive"}
    os.write(1, b"after the check\n")
    assert capfd.readouterr().out == "after the check\n"


# -- bounds at their limits ----------------------------------------------------------------------------

def test_relative_bounds_may_start_at_either_end(tmp_path):
    """``scale = [1, 4]`` and ``[0.25, 1]`` hold the start value on their boundary: accepted,
    the bounds are ``lo g0 .. hi g0`` exactly; ``[1, 1]`` is empty and refused."""
    g0 = shipped("backstepping", "hand").values["k1"]
    spec = load_spec(_spec(tmp_path, tune="k1 = {scale = [1.0, 4.0]}\nk2 = {scale = [0.25, 1.0]}"))
    assert spec.bounds["k1"] == (g0, 4.0 * g0)
    assert spec.bounds["k2"] == (0.25 * shipped("backstepping", "hand").values["k2"],
                                 shipped("backstepping", "hand").values["k2"])
    with pytest.raises(SpecError, match=r"tune\.k1\.scale: must satisfy lo <= 1 <= hi, lo < hi"):
        load_spec(_spec(tmp_path, tune="k1 = {scale = [1.0, 1.0]}", name="b.toml"))


def test_absolute_bounds_may_hold_the_start_on_their_boundary(tmp_path):
    g0 = shipped("backstepping", "hand").values["k1"]
    spec = load_spec(_spec(tmp_path, tune=f"k1 = [{g0!r}, {2 * g0!r}]"))
    assert spec.bounds["k1"] == (g0, 2 * g0)
    spec = load_spec(_spec(tmp_path, tune=f"k1 = [{g0 / 2!r}, {g0!r}]", name="b.toml"))
    assert spec.bounds["k1"] == (g0 / 2, g0)


# -- the horizon -------------------------------------------------------------------------------------

@pytest.mark.parametrize("horizon, dt, ok", [("0.3", "1e-3", True), ("0.3", "2e-3", True), ("0.3", "7e-3", False),
                                             ("0.301", "2e-3", False), ("0.25", "0.5e-3", True)])
def test_horizon_must_be_a_whole_number_of_steps(tmp_path, horizon, dt, ok):
    path = _spec(tmp_path, horizon=horizon, dt=dt)
    if ok:
        spec = load_spec(path)
        assert round(spec.horizon / spec.dt) * spec.dt == pytest.approx(spec.horizon, rel=1e-12)
    else:
        with pytest.raises(SpecError, match=rf"horizon: {float(horizon)!r} s is not a whole number of steps dt = {float(dt)!r} s"):
            load_spec(path)


# -- the report: metrics, draws, the markdown table ------------------------------------------------

def _run(t, e, u):
    return types.SimpleNamespace(t=np.asarray(t, float), e=np.asarray(e, float), u=np.asarray(u, float))


def test_metrics_by_hand():
    """t = 0, 0.5, ..., 2 s: the errors from t = 1 s on (that sample included) are 3, -4, 0 mm, so
    RMS e = sqrt(25/3) mm and max |e| = 4 mm; three of five samples at |u| >= u_max (1 - 1e-9)."""
    r = _run([0.0, 0.5, 1.0, 1.5, 2.0], [9.0, 9.0, 3e-3, -4e-3, 0.0], [0.0, 5.0, -5.0, 5.0 * (1 - 5e-10), 1.0])
    m = metrics(r, 5.0)
    du = [5.0, -10.0, 10.0 - 2.5e-9, 1.0 - 5.0 * (1 - 5e-10)]
    assert m["rms_e_mm"] == pytest.approx(math.sqrt(25.0 / 3.0), rel=1e-12)
    assert m["max_e_mm"] == pytest.approx(4.0, rel=1e-12)
    assert m["rms_u_V"] == pytest.approx(math.sqrt((25 + 25 + 25 * (1 - 5e-10) ** 2 + 1) / 5), rel=1e-12)
    assert m["rms_du_Vps"] == pytest.approx(math.sqrt(sum((d / 0.5) ** 2 for d in du) / 4), rel=1e-12)
    assert m["mean_abs_du_V"] == pytest.approx(sum(abs(d) for d in du) / 4, rel=1e-12)
    assert m["sat_pct"] == pytest.approx(60.0, rel=1e-12)
    # a run of 1 s or less is judged on all its samples; one that ends after 1 s from 1 s on
    short = metrics(_run([0.0, 0.5, 1.0], [3e-3, -4e-3, 0.0], [0.0, 0.0, 0.0]), 5.0)
    assert short["rms_e_mm"] == pytest.approx(math.sqrt(25.0 / 3.0), rel=1e-12) and short["sat_pct"] == 0.0
    just = metrics(_run([0.0, 0.5, 1.0, 1.5], [9.0, 9.0, 3e-3, -4e-3], [0.0] * 4), 5.0)
    assert just["rms_e_mm"] == pytest.approx(math.sqrt(12.5), rel=1e-12) and just["max_e_mm"] == pytest.approx(4.0)


def test_parameter_draws_are_the_seeded_uniforms():
    rng = np.random.default_rng(5)
    m, f = rng.uniform(0.8, 1.2, 4), rng.uniform(0.7, 1.3, 4)
    draws = parameter_draws(4, seed=5)
    for p, mi, fi in zip(draws, m, f):
        assert p.M == P.M * mi
        for k in FRICTION_FIELDS:
            assert getattr(p, k) == getattr(P, k) * fi
        assert p.replace(M=P.M, **{k: getattr(P, k) for k in FRICTION_FIELDS}) == P


def test_verdicts_name_every_term_lost_and_to_whom():
    terms = {k: 1.0 for k in TERMS}
    rows = [{"case": "c", "held_out": True, "set": "start", **terms},
            {"case": "c", "held_out": True, "set": "tuned", **terms, "rms_e_mm": 2.0, "sat_pct": 3.0},
            {"case": "d", "held_out": True, "set": "start", **terms, "sat_pct": 0.0},
            {"case": "d", "held_out": True, "set": "tuned", **terms, "sat_pct": 0.0},
            {"case": "e", "held_out": False, "set": "tuned", **terms, "rms_e_mm": 9.0}]
    assert verdicts(rows) == ["- c: tuned LOSES on RMS e [mm] 2 vs start (1); at +-u_max [%] 3 vs start (1)",
                              "- d: tuned is the best set on every term"]


def test_report_header_and_cost_ratio(tmp_path):
    spec = load_spec(_spec(tmp_path))
    result = TuningResult(spec.base, "Solve_Succeeded", True, 3, 2.0, 1.0, 4.0, 3.0, 1.5)
    rows = [{"case": "ramp, nominal plant (tuned on)", "held_out": False, "set": "tuned", **{k: 1.25 for k in TERMS}}]
    write_report(tmp_path / "r.md", spec, result, rows)
    lines = (tmp_path / "r.md").read_text().splitlines()
    assert "- exact-plant cost: start 4.000000e+00, final 3.000000e+00 (lower by 25 %, ratio 0.75)" in lines
    assert ("| case | gain set | RMS e [mm] | max \\|e\\| [mm] | RMS u [V] | RMS du/dt [V/s] | "
            "mean \\|du\\| per step [V] | at +-u_max [%] |") in lines
    assert "|---|---|---|---|---|---|---|---|" in lines
    assert "| ramp, nominal plant (tuned on) | tuned | 1.25 | 1.25 | 1.25 | 1.25 | 1.25 | 1.25 |" in lines


def test_before_after_figure_one_panel_per_reference(tmp_path):
    """Shipped references first (ramp tuned on, dsine held out), then the spec's file; the start
    set's line is its position error in mm, the x label on the last panel only."""
    (tmp_path / "wave.toml").write_text('kind = "sine"\namplitude = 0.05\n', encoding="utf-8")
    path = _spec(tmp_path)
    path.write_text(path.read_text().replace('["ramp"]', '["ramp", "wave.toml"]'), encoding="utf-8")
    spec = load_spec(path)
    sets = {"start": spec.base, "tuned": spec.base.replace(k1=2 * spec.base.values["k1"])}
    (fig,) = figures_drawn(before_after_figure, spec, sets, tmp_path / "f.png", duration=0.3)
    assert (tmp_path / "f.png").stat().st_size > 1000
    axes = fig.axes
    assert len(axes) == 3 and tuple(fig.get_size_inches()) == (8.0, 9.0)
    for ax, (ref, tag) in zip(axes, [("ramp", "tuned on"), ("dsine", "held out"), ("wave", "tuned on")]):
        assert ax.get_title().startswith(f"backstepping, {ref} ({tag}), friction lugre")
        assert [ln.get_label() for ln in ax.get_lines()] == ["start", "tuned"]
    assert [ax.get_xlabel() for ax in axes] == ["", "", "t [s]"]
    assert all(ln.get_linewidth() > 0 for ax in axes for ln in ax.get_lines())  # every line visible
    res = simulate_closed_loop("backstepping", "ramp", spec.base, P, "lugre", "model", "none", 0.3, 1e-3,
                               controller_params=P, backend="vm")
    np.testing.assert_allclose(axes[0].get_lines()[0].get_ydata(), res.e * 1e3, rtol=1e-9, atol=1e-9)


# -- the per-run cost and the IPOPT callback -----------------------------------------------------

def test_cost_of_by_hand():
    """e = 1, 2, 3; u = 0, 1, 3; dt = 0.5 s; w = (1, 2, 3): 14/3 + 2 * 10/3 + 3 * (2^2 + 4^2)/2 = 41 1/3."""
    J = cost_of(ca.DM([[1.0, 2.0, 3.0]]), ca.DM([[0.0, 1.0, 3.0]]), [1.0, 2.0, 3.0], 0.5, 3)
    assert float(J) == pytest.approx(14 / 3 + 20 / 3 + 30.0, rel=1e-15)


def _iterate(cb, x, f_log):
    values = {"f": ca.DM(f_log), "x": ca.DM(x), "lam_x": ca.DM.zeros(len(x))}
    return cb.eval([values.get(name, ca.DM(0, 0)) for name in ca.nlpsol_out()])


def test_tuning_callback_keeps_iterates_within_1e7_of_the_margin():
    """An iterate counts as feasible while its violation max(margin - c(x), 0) is <= 1e-7 (the
    limit included); its cost is exp(f) times the start cost; the best is the least such cost."""
    x = ca.MX.sym("x", 2)
    c = ca.Function("c", [x], [x[0]])
    lines = []
    cb = _Progress(2, c, 4.0, 1e-7, lines.append, threading.Event(), None)
    assert _iterate(cb, [0.0, 1.0], math.log(0.5)) == [0]  # violation exactly 1e-7: kept
    assert _iterate(cb, [-1e-9, 2.0], math.log(0.25)) == [0]  # 1.01e-7: not kept
    assert _iterate(cb, [-0.5, 3.0], math.log(0.1)) == [0]  # 0.5: not kept
    assert _iterate(cb, [1.0, 4.0], math.log(0.75)) == [0]  # feasible, not the best
    assert [k for k, _, _ in cb.iterates] == [0, 3]
    assert cb.best[1] == pytest.approx(2.0, rel=1e-15) and cb.best[0].tolist() == [0.0, 1.0]
    assert [h[2] for h in cb.history] == [1e-7, pytest.approx(1.01e-7, rel=1e-12), 0.5 + 1e-7, 0.0]
    assert lines[0].startswith("iter   0  cost 2.000000e+00  constraint violation 1.0e-07  elapsed")


@pytest.mark.parametrize("settle, ok", [(0.298, True), (0.0, True), (0.3 - 1e-3, False), (0.3, False)])
def test_settle_must_leave_at_least_one_costed_step(tmp_path, settle, ok):
    """``settle`` lies in [0, horizon - dt): 0.298 s of a 0.3 s horizon at dt = 1 ms is accepted,
    horizon - dt itself refused, the message giving that limit."""
    path = _spec(tmp_path)
    path.write_text(f"settle = {settle!r}\n" + path.read_text(), encoding="utf-8")  # a top-level key
    if ok:
        assert load_spec(path).settle == settle
    else:
        with pytest.raises(SpecError, match=rf"settle: must lie in \[0, horizon - dt\) = \[0, {0.3 - 1e-3!r}\) s, "
                                            rf"got {settle!r}$"):
            load_spec(path)


def test_held_out_draws_give_medians_and_the_90th_percentile(tmp_path):
    """Two parameter draws on the ramp: the row holds the median and the 90th percentile of the
    two runs' RMS e (each run simulated again here on the VM); single-plant rows have no percentile."""
    spec = load_spec(_spec(tmp_path, horizon="0.2"))
    rows = held_out(spec, {"start": spec.base}, draws=2, duration=0.2)
    (draw_row,) = [r for r in rows if "parameter draws" in r["case"]]
    assert draw_row["case"] == "ramp, 2 parameter draws (held out): medians" and draw_row["held_out"]
    rms = []
    for plant in parameter_draws(2, nominal=P):
        res = simulate_closed_loop("backstepping", "ramp", spec.base, plant, "lugre", "model", "none", 0.2, 1e-3,
                                   controller_params=P, backend="vm")
        rms.append(metrics(res, P.u_max)["rms_e_mm"])
    assert draw_row["rms_e_mm"] == pytest.approx(np.median(rms), rel=1e-9)
    assert draw_row["p90_rms_e_mm"] == pytest.approx(min(rms) + 0.9 * (max(rms) - min(rms)), rel=1e-9)  # linear
    assert all("p90_rms_e_mm" not in r for r in rows if r is not draw_row)


# -- the engine: the Sylvester constraint, minimize's margin, the Ctrl-C flag -----------------------

DABSMC = """\
controller = "dabsmc"
compensation = "adaptive"
base_gains = "hand"
references = ["ramp"]
horizon = 0.05
[tune]
k1 = {scale = [0.5, 2.0]}
Gamma1 = {scale = [0.5, 2.0]}
"""


def test_only_dabsmc_gets_the_normalized_sylvester_constraint(tmp_path):
    """DAB-SMC: the constraint is the derived Q's leading minors over k1, k1 k2, k1 k2 k3 at the
    tuned gains exp(theta) (the others at their start values); backstepping has none."""
    assert build_problem(load_spec(_spec(tmp_path)), "vm").constraints is None
    (tmp_path / "d.toml").write_text(DABSMC, encoding="utf-8")
    spec = load_spec(tmp_path / "d.toml")
    problem = build_problem(spec, "vm")
    assert not problem.compiled and problem.compile_time == 0.0 and problem.generate_time > 0  # the VM: nothing compiled
    theta = problem.theta0 + np.array([0.3, -0.2])
    g = dict(spec.base.values, k1=float(np.exp(theta[0])), Gamma1=float(np.exp(theta[1])))
    _, m = sylvester("derived")(g["k1"], g["k2"], g["k3"], g["Gamma1"], g["Gamma2"], P.A2, P.M)
    m = np.asarray(m).ravel()
    expected = [m[0] / g["k1"], m[1] / (g["k1"] * g["k2"]), m[2] / (g["k1"] * g["k2"] * g["k3"])]
    np.testing.assert_allclose(np.asarray(problem.constraints(theta)).ravel(), expected, rtol=1e-12)


def test_minimize_default_margin_is_zero():
    """J = (theta + 1)^2 + 1 with theta >= margin: without a margin the optimum is the boundary 0."""
    th = ca.MX.sym("th")
    J = ca.Function("J", [th], [(th + 1) ** 2 + 1])
    c = ca.Function("c", [th], [th])
    m = minimize(J, np.array([0.5]), np.array([-3.0]), np.array([3.0]), constraints=c)
    assert abs(m.x[0]) < 1e-4  # on the boundary (IPOPT may use its 30 iterations to say so)
    m = minimize(J, np.array([0.5]), np.array([-3.0]), np.array([3.0]), constraints=c, margin=0.25)
    assert abs(m.x[0] - 0.25) < 1e-4


def test_sigint_flag_in_the_main_thread_only():
    """In the main thread Ctrl-C sets the flag instead of raising, and the old handler comes back;
    in another thread nothing is installed (signal handlers belong to the main thread)."""
    old = signal.getsignal(signal.SIGINT)
    with SigintFlag() as flag:
        assert signal.getsignal(signal.SIGINT) is not old
        os.kill(os.getpid(), signal.SIGINT)
        assert flag.wait(5.0)
    assert signal.getsignal(signal.SIGINT) is old
    seen = []

    def other():
        with SigintFlag() as f:
            seen.append((signal.getsignal(signal.SIGINT) is old, f.is_set()))

    worker = threading.Thread(target=other)
    worker.start()
    worker.join()
    assert seen == [(True, False)]


# -- smooth: the quantizer ------------------------------------------------------------------------

def test_floor_becomes_its_staircase_mean_line():
    """floor(x) -> x - 1/2 (the mean of floor over every unit interval: the integral of floor(x) -
    (x - 1/2) over [k, k + 1) is 0), so the quantizer q floor(x/q + 1/2) becomes the identity."""
    x = ca.SX.sym("x")
    g, ids = parametric_smooth(ca.Function("f", [x], [ca.floor(x)]), {})
    assert ids == []
    grid = np.linspace(-3.0, 3.0, 60001)[:-1]  # 10^4 points per unit interval
    assert np.mean(np.floor(grid) - (grid - 0.5)) == pytest.approx(0.0, abs=1e-4)  # the mean line, by hand
    for v in (-2.75, -0.5, 0.0, 0.3, 4.0):
        assert float(g(v, ca.DM(0, 1))) == v - 0.5
    q = 1e-6
    quant, _ = parametric_smooth(ca.Function("quantizer", [x], [q * ca.floor(x / q + 0.5)]), {})
    for v in (0.0, 3.3e-6, -7.71e-6):
        assert float(quant(v, ca.DM(0, 1))) == pytest.approx(v, rel=1e-9, abs=1e-18)


def test_nelder_mead_start_simplex_moves_each_gain_inwards():
    """x and x with each log-gain moved up by step, or down where up would leave the bounds."""
    pts = _simplex(np.array([0.0, 1.0]), np.array([-1.0, -1.0]), np.array([1.0, 1.02]), 0.05)
    np.testing.assert_array_equal(pts, [[0.0, 1.0], [0.05, 1.0], [0.0, 0.95]])


def test_a_start_cost_of_zero_is_refused():
    th = ca.MX.sym("th")
    J = ca.Function("J", [th], [0 * th])
    with pytest.raises(TuningError, match=r"^the start cost is 0\.0: the start gains do not give a usable run$"):
        minimize(J, np.array([0.5]), np.array([-3.0]), np.array([3.0]))


def test_references_are_checked_against_the_plant_not_the_model(tmp_path):
    """The small cylinder (200 mm stroke) as the plant, the thesis's file as the controller's model:
    the thesis ramp's 0.1 m plateau is the plant's end stop, refused although the model's stroke
    would hold it."""
    small = Path(__file__).with_name("data") / "small_cylinder.toml"
    (tmp_path / "small.toml").write_text(small.read_text(encoding="utf-8"), encoding="utf-8")
    canonical = Path(__file__).parents[1] / "pneucas" / "data" / "canonical.toml"
    (tmp_path / "thesis.toml").write_text(canonical.read_text(encoding="utf-8"), encoding="utf-8")
    path = _spec(tmp_path)
    path.write_text('plant = "small.toml"\ncontroller_model = "thesis.toml"\n' + path.read_text(), encoding="utf-8")
    with pytest.raises(SpecError, match=r"references\[0\]: .*\(scenario 'nominal'\)$"):
        load_spec(path)


def test_an_unknown_solver_key_names_the_first_in_order(tmp_path):
    with pytest.raises(SpecError, match=r"solver\.aa: unknown key"):
        load_spec(_spec(tmp_path, extra="[solver]\nzz = 1\naa = 2\n"))


def test_non_finite_gradient_entries_are_counted():
    th = ca.MX.sym("theta", 3)
    J = ca.Function("J", [th], [ca.sqrt(th[0]) + th[1] ** 2 + ca.sqrt(th[2])], ["theta"], ["J"])
    assert _non_finite_gradient(J, np.array([0.0, 1.0, 0.0])) == 2  # d sqrt/dx at 0: inf, twice
    assert _non_finite_gradient(J, np.array([1.0, 1.0, 4.0])) == 0
