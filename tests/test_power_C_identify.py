"""Test power of ``pneucas.identify`` (issue 21 item 8, group C): values the mutation run of
``docs/mutation.md`` showed unchecked — the boundaries of the data checks, the row numbers of their
messages, the quantization floor of the noise estimate, the MX path of the segment chain, the
synthetic measurement's noise, the exact sample pattern of the ``steps`` design, the IPOPT
callback's stopping rule, a fit of two experiments at once, and the data the report's figures plot.

Every expected value is computed here by hand or by a second route (the step loop, the seeded
generator, the documented formula), not read back from the code under test.
"""

from __future__ import annotations

import math
import time
import types

import casadi as ca
import matplotlib
import numpy as np
import pytest
from drawn_figures import figures_drawn

from pneucas.identify import DataError, IdentifyError, Options, design, identify, load_experiment
from pneucas.identify.data import Experiment, estimate_noise
from pneucas.identify.experiments import measure, scales
from pneucas.identify.fit import _analyse, _bounds, _Progress
from pneucas.identify.model import held_step, simulate_held, trajectory
from pneucas.identify.report import _figure, _friction_figure, steady_friction
from pneucas.params import Params

matplotlib.use("Agg")

P = Params.canonical()


def _csv(path, t, x_p):
    np.savetxt(path, np.column_stack([t, 0.5 + 0 * t, x_p]), delimiter=",", fmt="%.17g", header="t,u,x_p",
               comments="")
    return path


# -- data checks: boundaries and the rows named --------------------------------------------------

def test_t_not_increasing_names_its_row_and_both_times(tmp_path):
    t = np.arange(30) / 1000.0
    t[10] = 0.0085  # after t[9] = 0.009: header is row 1, t[0] row 2, so t[10] is row 12
    with pytest.raises(DataError, match=r"t is not increasing at row 12 \(t = 0\.0085 after 0\.009\)$"):
        load_experiment(_csv(tmp_path / "d.csv", t, 0 * t), P.L)


@pytest.mark.parametrize("jitter, refused", [(1e-5, True), (1e-7, False)])
def test_t_uniform_within_one_part_per_million_of_the_step(tmp_path, jitter, refused):
    """The tolerance is 1e-6 dt (dt the mean step): one step 1e-5 dt longer than the others is
    refused, naming it (t[20], row 22); one 1e-7 dt longer is read."""
    dt = 1e-3
    t = np.arange(40) * dt
    t[20:] += jitter * dt
    path = _csv(tmp_path / "d.csv", t, 0 * t)
    if refused:
        with pytest.raises(DataError, match=r"t is not uniform: step 0\.0010000\d* s at row 22, mean step"):
            load_experiment(path, P.L)
    else:
        e = load_experiment(path, P.L)
        assert e.dt == (t[-1] - t[0]) / 39 and e.steps == 39


def test_a_cell_that_is_not_a_number_names_its_row(tmp_path):
    path = _csv(tmp_path / "d.csv", np.arange(20) * 1e-3, np.zeros(20))
    lines = path.read_text().splitlines()
    lines[7] = lines[7].split(",")[0] + ",abc," + lines[7].split(",")[2]  # data row 7: file row 8
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"row 8, column u: expected a number, got 'abc'$"):
        load_experiment(path, P.L)


def test_the_stroke_boundary_itself_is_outside(tmp_path):
    """|x_p| must stay *below* L/2: x_p = -L/2 is refused, the next float inside is read."""
    t = np.arange(20) * 1e-3
    x = np.zeros(20)
    x[7] = -P.L / 2
    with pytest.raises(DataError, match=r"row 9: x_p = -0\.25 m lies outside the stroke"):
        load_experiment(_csv(tmp_path / "a.csv", t, x), P.L)
    x[7] = np.nextafter(-P.L / 2, 0.0)
    assert load_experiment(_csv(tmp_path / "b.csv", t, x), P.L).y["x_p"][7] == x[7]


def test_noise_of_a_noiseless_staircase_is_the_quantization_step():
    """A slow ramp read by a 1 um encoder: the third difference is 0 at most samples (median 0), so
    the estimate is exactly the quantization floor q/sqrt(12)."""
    q = 1e-6
    y = q * np.floor(np.arange(5000) / 10.0)  # one count every 10 samples
    assert estimate_noise(y) == pytest.approx(q / math.sqrt(12.0), rel=1e-12)
    # the same staircase off the grid by q/3 is not quantized data: no floor from q, only the median
    assert estimate_noise(y + q / 3) == pytest.approx(1e-9 * np.max(np.abs(y + q / 3)), rel=1e-12)


# -- the model: the MX path of the segment chain ----------------------------------------------------

def test_trajectory_of_a_symbolic_input_equals_the_numeric_one():
    """``trajectory`` works on MX (the docstring's promise): a symbolic u of 23 samples chained in
    segments of 5 (four and a remainder of 2), evaluated, is the numeric trajectory bit for bit."""
    u = 1.1 * np.sin(np.arange(23) * 0.3)
    U = ca.MX.sym("u", 1, 23)
    X_sym = trajectory("lugre", "nozzle", 1e-3, U, 5, ca.DM(P.initial_state()), ca.DM(P.vector()))
    X = np.asarray(ca.Function("f", [U], [X_sym])(u[None, :]))
    step = held_step("lugre", "nozzle", 1e-3)
    x, loop = P.initial_state(), [P.initial_state()]
    for k in range(22):
        x = np.asarray(step(x, u[k], P.vector())).ravel()
        loop.append(x)
    assert X.shape == (6, 23)
    np.testing.assert_array_equal(X, np.array(loop).T)


# -- experiments: the synthetic measurement and the steps pattern -----------------------------------

def test_measure_is_the_simulation_plus_the_seeded_noise():
    """x_p is the simulated position rounded to the encoder's 1 um, P1, P2 the simulated pressures
    plus 300 Pa times the seeded generator's normal draws (P1's first, then P2's)."""
    d = design("breakaway", duration=0.4)
    e = measure(d, P, seed=7)
    X = simulate_held(P, d.u, 1e-3)
    draws = np.random.default_rng(7).standard_normal((2, X.shape[0]))
    np.testing.assert_array_equal(e.y["P1"], X[:, 1] + 300.0 * draws[0])
    np.testing.assert_array_equal(e.y["P2"], X[:, 2] + 300.0 * draws[1])
    assert np.max(np.abs(e.y["x_p"] - X[:, 4])) <= 0.5e-6 + 1e-18
    np.testing.assert_allclose(e.y["x_p"] / 1e-6, np.round(e.y["x_p"] / 1e-6), rtol=0, atol=1e-6)
    assert e.dt == d.t[1] - d.t[0] and e.name == "breakaway"


def test_breakaway_scale_follows_the_dead_volume_and_half_stroke():
    """Only L changed: the valve's flow per opening and F_S cancel, the ratio is that of the chamber
    volumes at mid-stroke, (V01 + A1 L/2) / (V01 + A1 L0/2)."""
    long = P.replace(L=0.3)
    expected = (P.V01 + P.A1 * 0.15) / (P.V01 + P.A1 * P.L / 2)
    assert scales(long)["breakaway"] == pytest.approx(expected, rel=1e-14)


def test_steps_design_sample_by_sample():
    """The canonical ``steps`` design written out by hand: for a in 0.8, 1.2, 2.0, 3.0 V,
    +a, -a for 60 samples each, 300 at 0, -a, +a for 60 each, 300 at 0; then the closing 0."""
    u = []
    for a in (0.8, 1.2, 2.0, 3.0):
        u += [a] * 60 + [-a] * 60 + [0.0] * 300 + [-a] * 60 + [a] * 60 + [0.0] * 300
    d = design("steps")
    np.testing.assert_array_equal(d.u, np.array(u + [0.0]))
    np.testing.assert_allclose(d.t, np.arange(len(u) + 1) * 1e-3, rtol=0, atol=1e-15)


def test_breakaway_design_sample_by_sample():
    """The canonical ``breakaway`` design by hand: for d in 0.01, 0.02, 0.03 V beyond the 0.55 V
    deadband, +(0.55 + d) for 1.2 s, 0 for 0.4 s, -(0.55 + d) for 1.2 s, 0 for 0.4 s; the closing 0."""
    u = []
    for d in (0.01, 0.02, 0.03):
        u += [0.55 + d] * 1200 + [0.0] * 400 + [-(0.55 + d)] * 1200 + [0.0] * 400
    np.testing.assert_array_equal(design("breakaway").u, np.array(u + [0.0]))


def test_plateaus_start_at_their_rounded_times_for_any_sample_period():
    """Stretched to 1 s at dt = 3 ms (off the 1 ms grid of the durations), the steps design changes
    level exactly at round(t_j/dt), t_j the cumulated stretched durations, and lasts round(1/dt)."""
    short = [0.06, 0.06, 0.3, 0.06, 0.06, 0.3] * 4
    edges = np.round(np.cumsum([0.0] + short) * (1.0 / sum(short)) / 3e-3).astype(int)
    d = design("steps", dt=3e-3, duration=1.0)
    assert d.u.size - 1 == edges[-1] == 333
    changes = np.flatnonzero(np.diff(d.u[:-1])) + 1
    np.testing.assert_array_equal(changes, edges[1:-1])


def test_measure_without_an_encoder_gives_the_simulated_position():
    d = design("breakaway", duration=0.3)
    e = measure(d, P, resolution=0.0, pressure_noise=0.0)
    X = simulate_held(P, d.u, 1e-3)
    np.testing.assert_array_equal(e.y["x_p"], X[:, 4])
    np.testing.assert_array_equal(e.y["P1"], X[:, 1])


# -- the fit: the callback's stopping rule and two experiments --------------------------------------

def _arg(f, x, g, nx, ng):
    """The nlpsol outputs (f, x, g, lam_x, lam_g, lam_p) as the iteration callback receives them."""
    values = {"f": ca.DM(f), "x": ca.DM(x), "g": ca.DM(g), "lam_x": ca.DM.zeros(nx), "lam_g": ca.DM.zeros(ng)}
    return [values.get(name, ca.DM(0, 0)) for name in ca.nlpsol_out()]


def test_progress_stops_after_two_settled_iterations_boundary_included():
    """Settled: parameters moved by <= 100 rtol in log and gaps <= 100 rtol (both boundaries count);
    IPOPT is asked to stop at the second settled iteration in a row, not before."""
    lines = []
    cb = _Progress(3, 2, 2, ("F_C",), np.array([30.0]), lines.append)
    cb.rtol = 1e-6
    tol = 100 * cb.rtol
    assert cb.eval(_arg(1.0, [0.0, 0, 0], [0.0, 0], 3, 2)) == [0]  # first iterate: nothing to compare
    assert cb.eval(_arg(1.0, [0.0, 0, 0], [tol, -tol], 3, 2)) == [0] and cb.settled == 1  # gap at the limit
    assert cb.eval(_arg(1.0, [0.5 * tol, 0, 0], [0.0, 0], 3, 2)) == [1] and cb.converged
    cb2 = _Progress(3, 2, 2, ("F_C",), np.array([30.0]), lines.append)
    cb2.rtol = 1e-6
    cb2.eval(_arg(1.0, [0.0, 0, 0], [0.0, 0], 3, 2))
    cb2.eval(_arg(1.0, [0.0, 0, 0], [0.0, 0], 3, 2))
    assert cb2.eval(_arg(1.0, [0.0, 0, 0], [3 * tol, 0], 3, 2)) == [0] and cb2.settled == 0  # a gap resets
    assert cb2.eval(_arg(1.0, [2 * tol, 0, 0], [0.0, 0], 3, 2)) == [0] and cb2.settled == 0  # a move resets
    assert lines[0].startswith("iter   0  objective 1.000000e+00  max gap 0.0e+00  F_C=30  (")
    elapsed = [float(line.rsplit("(", 1)[1].removesuffix(" s)")) for line in lines]
    assert all(0 <= a <= b < 60 for a, b in zip(elapsed, elapsed[1:]))  # seconds since the callback began


def test_valid_noise_levels_are_kept_and_bad_ones_named():
    o = Options(noise={"x_p": 1e-6, "P1": 300})
    assert o.noise == {"x_p": 1e-6, "P1": 300}
    for bad in (0.0, -1.0, float("nan"), "300"):
        with pytest.raises(ValueError, match=r"^noise\['P1'\]: expected a positive standard deviation, got "):
            Options(noise={"P1": bad})


def test_log_bounds_are_a_factor_100_and_the_files_rules():
    """s = log(theta/theta0) within +-log 100, and C_d <= 1, b <= 0.999, 1 <= alpha <= r on top."""
    start = P.replace(C_d=0.5, b=0.3, alpha=1.2)
    lo, hi = _bounds(("F_C", "C_d", "b", "alpha"), start)
    L = math.log(100.0)
    np.testing.assert_array_equal(lo, [-L, -L, -L, math.log(1.0 / 1.2)])
    np.testing.assert_array_equal(hi, [L, math.log(1.0 / 0.5), math.log(0.999 / 0.3), math.log(P.r / 1.2)])
    lo, hi = _bounds(("C_d",), P.replace(C_d=0.005))  # C_d <= 1 is beyond a factor 100: the factor binds
    assert (lo[0], hi[0]) == (-L, L)


def test_residual_variance_counts_only_directions_above_1e12_of_the_largest():
    """s_r^2 = |r|^2/(N - n), n the directions of the column-normalized Jacobian whose singular value
    exceeds 1e-12 of the largest.  Here every column is close to e0 (largest 2, next 1e-4), and
    the initial-state block has one direction at 7e-14: above 1e-12 of the *second* value, below
    1e-12 of the first, so n = 3 of 4 and, with N = 8 residuals 1..8, s_r = sqrt(204/5)."""
    J = np.zeros((8, 4))
    J[0, :] = 1.0
    J[3, 0] = 1e-5  # the fitted parameter: e0 + 1e-5 e3 (identifiable: 1e-5 off the x0 block)
    J[1, 2:] = 1e-4  # x0 columns e0, e0 + 1e-4 e1 and that + 1e-13 e2
    J[2, 3] = 1e-13
    sa = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    assert sa[2] > 1e-12 * sa[0] > sa[3] > 1e-12 * sa[1]  # the premise
    r = np.arange(1.0, 9.0)
    cond, cov, s_r = _analyse(r, J, ("F_C",), 1, "here")
    assert s_r == pytest.approx(math.sqrt(204.0 / 5.0), rel=1e-12) and cond == 1.0 and cov.shape == (1, 1)


@pytest.fixture(scope="module")
def two_experiments():
    """F_C (truth 36 N) from two 0.5 s steps records of different noise, one started 40 mm out."""
    truth = P.replace(F_C=36.0)
    exps = [measure(design("steps", duration=0.5), truth, seed=11, name="a"),
            measure(design("steps", duration=0.5), truth.replace(x_p0=0.04), seed=12, pressure_noise=600.0,
                    name="b")]
    t0 = time.perf_counter()
    res = identify(exps, ["F_C"], P)
    return truth, exps, res, time.perf_counter() - t0


def test_a_fit_of_two_experiments_starts_each_at_its_own_data(two_experiments):
    """Each experiment gets its own first node: the fitted trajectories start at and follow their
    own record (within a few noise levels), and each has its own noise estimate."""
    truth, exps, res, wall = two_experiments
    assert 0 < res.wall_time <= wall and 0 < res.cpu_time
    assert res.values[0] == pytest.approx(36.0, rel=0.02)
    assert len(res.fits) == 2 and len(res.noise) == 2
    assert res.noise[1]["P1"] == pytest.approx(2 * res.noise[0]["P1"], rel=0.2)  # 600 Pa vs 300 Pa
    for e, (X_start, X_fit), sg in zip(exps, res.fits, res.noise):
        assert X_fit.shape == (e.t.size, 6)
        assert abs(X_fit[0, 4] - e.y["x_p"][0]) < 5e-6
        assert abs(X_fit[0, 1] - e.y["P1"][0]) < 5 * sg["P1"]
        assert np.sqrt(np.mean((X_fit[:, 1] - e.y["P1"]) ** 2)) < 1.5 * sg["P1"]
        np.testing.assert_array_equal(X_start[0], X_fit[0])  # both from the fitted first node
    assert exps[1].y["x_p"][0] == pytest.approx(0.04, abs=1e-6)


def test_intervals_are_symmetric_in_log_form(two_experiments):
    """``theta exp(+-1.96 sd)``: lower * upper = theta^2 and upper/theta = exp(1.96 rel_sd)."""
    _, _, res, _ = two_experiments
    np.testing.assert_allclose(res.lower * res.upper, res.values ** 2, rtol=1e-12)
    np.testing.assert_allclose(res.upper / res.values, np.exp(1.959963984540054 * res.rel_sd), rtol=1e-12)
    assert 0 < res.rel_sd[0] < 0.02


# -- the report's figures: the data they plot -------------------------------------------------------

def _inside(fig):
    for ax in fig.axes:
        box = ax.get_position()
        assert 0 <= box.x0 < box.x1 <= 1 and 0 <= box.y0 < box.y1 <= 1


def test_fit_figure_plots_mm_kpa_and_residuals_over_their_rms(tmp_path):
    rng = np.random.default_rng(3)
    n = 200
    t = np.arange(n) * 1e-3
    X_fit = np.zeros((n, 6))
    X_fit[:, 4] = 0.01 * np.sin(5 * t)
    X_fit[:, 1], X_fit[:, 2] = 3e5 + 1e4 * t, 2e5 - 1e4 * t
    y = {"x_p": X_fit[:, 4] + 2e-6 * rng.standard_normal(n), "P1": X_fit[:, 1] + 300 * rng.standard_normal(n)}
    e = Experiment("e.csv", t, 0 * t, y, 1e-3)
    (fig,) = figures_drawn(_figure, e, 0.5 * X_fit, X_fit, tmp_path / "f.png")
    _inside(fig)
    assert all(ln.get_linewidth() > 0 or ln.get_marker() == "." for ax in fig.axes for ln in ax.get_lines())
    ax_x, ax_p1, ax_p2, ax_r = fig.axes
    measured, start, fitted = ax_x.get_lines()
    np.testing.assert_array_equal(measured.get_ydata(), y["x_p"] * 1e3)  # mm
    np.testing.assert_array_equal(fitted.get_ydata(), X_fit[:, 4] * 1e3)
    np.testing.assert_array_equal(ax_p1.get_lines()[0].get_ydata(), y["P1"] * 1e-3)  # kPa
    assert len(ax_p2.get_lines()) == 2  # P2 not measured: start and identified only
    r_x, r_p = ax_r.get_lines()
    for line, c, scale, unit in ((r_x, "x_p", 1e3, "mm"), (r_p, "P1", 1e-3, "kPa")):
        r = y[c] - X_fit[:, {"x_p": 4, "P1": 1}[c]]
        np.testing.assert_allclose(line.get_ydata(), r / np.std(r), rtol=1e-12)
        assert line.get_label() == f"{c} ({np.std(r) * scale:.3g} {unit} RMS)"
    assert [t.get_text() for t in ax_r.get_legend().get_texts()] == [r_x.get_label(), r_p.get_label()]
    assert ax_x.get_legend() is not None
    assert [ax.get_xlabel() for ax in fig.axes] == ["", "", "", "t (s)"]
    # a channel the fit reproduces exactly has no RMS to divide by: its residual is drawn as is
    exact = Experiment("e.csv", t, 0 * t, {"x_p": y["x_p"], "P1": X_fit[:, 1].copy()}, 1e-3)
    (fig,) = figures_drawn(_figure, exact, X_fit, X_fit, tmp_path / "g.png")
    r_p = fig.axes[-1].get_lines()[1]
    assert r_p.get_label() == "P1 (0 kPa RMS)" and not np.any(r_p.get_ydata())


def test_friction_map_spans_ten_stribeck_velocities_each_way(tmp_path):
    fast = P.replace(v_s=0.05, F_C=20.0)
    result = types.SimpleNamespace(start=P, params=fast)
    (fig,) = figures_drawn(_friction_figure, result, tmp_path / "m.png")
    _inside(fig)
    start, identified = fig.axes[0].get_lines()
    v = start.get_xdata()
    assert v.size == 801 and v[0] == -0.5 and v[-1] == 0.5 and abs(v[400]) < 1e-15  # +-10 max(v_s)
    np.testing.assert_allclose(start.get_ydata(), steady_friction(v, P), rtol=1e-15)
    # a hand value: at v = v_s of the identified set, F_C + (F_S - F_C)/e + sigma2 v_s
    k = int(np.argmin(np.abs(v - 0.05)))
    assert identified.get_ydata()[k] == pytest.approx(20.0 + (38.5 - 20.0) / math.e + 89.86 * 0.05, rel=1e-9)


def test_residual_scale_is_the_rms_of_the_weighted_fit_residuals(two_experiments):
    """s_r^2 = |r|^2/(N - n): r the weighted residuals (y - x)/sigma of the fitted trajectories
    (x_p, P1, P2 of both records), N their number, n = 1 + 2 x 6 fitted values and first nodes."""
    _, exps, res, _ = two_experiments
    index = {"x_p": 4, "P1": 1, "P2": 2}
    r = np.concatenate([(e.y[c] - X_fit[:, index[c]]) / sg[c] for e, (_, X_fit), sg in zip(exps, res.fits, res.noise)
                        for c in ("x_p", "P1", "P2")])
    assert res.residual_scale == pytest.approx(math.sqrt(r @ r / (r.size - 13)), rel=2e-3)


def test_an_undetermined_parameter_is_named_with_the_right_reason():
    """A parameter column equal to an initial-state column (norm 0.5, far above the 1e-6 floor):
    its effect equals a change of initial state; a zero column: the residuals do not depend on it."""
    J = np.zeros((6, 3))
    J[:3, 0] = J[:3, 1] = [0.3, 0.4, 0.0]
    J[3:, 2] = [1.0, 2.0, 3.0]
    with pytest.raises(IdentifyError, match=r"cannot determine F_C \(its effect equals a change of initial state;"):
        _analyse(np.ones(6), J, ("F_C",), 1, "here")
    J[:, 0] = 0.0
    with pytest.raises(IdentifyError, match=r"cannot determine F_C \(the residuals do not depend on it;"):
        _analyse(np.ones(6), J, ("F_C",), 1, "here")
