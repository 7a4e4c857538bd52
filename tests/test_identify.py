"""Identification (issue 11): data checks, noise levels, node guesses, experiment designs, the fit and its
intervals on synthetic data from the project's own plant, identifiability errors, the CLI and the report.

Synthetic data: :func:`pneucas.identify.experiments.measure` simulates an experiment design on a
plant with perturbed friction, quantizes ``x_p`` to 1 um and adds 300 Pa white noise to ``P1, P2``.
The default run fits small problems (short records, two parameters); the full recovery table and the
interval coverage over 20 noise seeds are ``slow``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneucas.identify import DataError, FitError, IdentifyError, Options, design, identify, load_experiment
from pneucas.identify.data import estimate_noise
from pneucas.identify.experiments import DESIGNS, ExperimentError, measure, scales
from pneucas.identify.fit import _initial_nodes
from pneucas.identify.model import held_step, trajectory
from pneucas.identify.report import steady_friction, write_report
from pneucas.params import Params, load

P = Params.canonical()
TRUTH = P.replace(F_C=40.0, F_S=50.0, v_s=0.03, sigma2=60.0, sigma0=6000.0, sigma1=60.0)


def _write_csv(path, t, u, x_p, P1=None, extra_header=""):
    cols = [t, u, x_p] + ([P1] if P1 is not None else [])
    header = "t,u,x_p" + (",P1" if P1 is not None else "") + extra_header
    np.savetxt(path, np.column_stack(cols), delimiter=",", fmt="%.17g", header=header, comments="")
    return path


# -- data files -----------------------------------------------------------------------------------

def _good(n=50):
    t = np.arange(n) * 1e-3
    return t, 0.7 * np.ones(n), 1e-3 * t, 3e5 + 0 * t


@pytest.mark.parametrize("mutate, needle", [
    (lambda t, u, x, p: (t, u, x, p, "drop_x"), "missing column 'x_p'"),
    (lambda t, u, x, p: (np.r_[t[:10], t[9], t[11:]], u, x, p, ""), "t is not increasing at row 12"),
    (lambda t, u, x, p: (t * np.r_[np.ones(20), 1.5 * np.ones(30)], u, x, p, ""), "t is not uniform"),
    (lambda t, u, x, p: (t, u, x, np.r_[p[:7], np.nan, p[8:]], ""), "row 9, column P1: nan is not a finite number"),
    (lambda t, u, x, p: (t, u, np.r_[x[:4], 0.3, x[5:]], p, ""), "row 6: x_p = 0.3 m lies outside the stroke"),
    (lambda t, u, x, p: (t, u, x, p, "twice_x"), "column 'x_p' appears more than once"),  # issue 21 item 3
])
def test_bad_data_is_named(tmp_path, mutate, needle):
    t, u, x, p, how = mutate(*_good())
    path = tmp_path / "d.csv"
    if how == "drop_x":
        np.savetxt(path, np.column_stack([t, u, p]), delimiter=",", header="t,u,P1", comments="")
    elif how == "twice_x":  # a second x_p column (e.g. pasted from another record): it used to take the first
        np.savetxt(path, np.column_stack([t, u, x, 2 * x]), delimiter=",", header="t,u,x_p,x_p", comments="")
    else:
        _write_csv(path, t, u, x, p)
    with pytest.raises(DataError, match=needle.replace("(", r"\(")):
        load_experiment(path, P.L)


def test_data_reads_a_simulate_run_and_ignores_other_columns(tmp_path):
    t, u, x, p = _good()
    path = _write_csv(tmp_path / "d.csv", t, u, x, p, ",F_f")  # header names one more column than given
    text = path.read_text().splitlines()
    path.write_text("\n".join([text[0]] + [row + ",1.5" for row in text[1:]]) + "\n")
    e = load_experiment(path, P.L)
    assert e.channels == ("x_p", "P1") and e.dt == pytest.approx(1e-3) and e.steps == 49


def test_noise_estimate_white_and_quantized():
    rng = np.random.default_rng(0)
    t = np.arange(20000) * 1e-3
    smooth = 3e5 + 2e4 * np.sin(2 * np.pi * 0.5 * t)
    assert estimate_noise(smooth + 300 * rng.standard_normal(t.size)) == pytest.approx(300, rel=0.05)
    ramp = 0.05 * np.sin(2 * np.pi * 0.2 * t)  # moving: the quantization error is uniform, sd q/sqrt(12)
    q = 1e-6
    est = estimate_noise(np.round(ramp / q) * q)
    assert q / math.sqrt(12) <= est <= 1.6 * q / math.sqrt(12)


def test_initial_nodes_relaxed_bristle_and_velocity():
    """At constant velocity the relaxed z is the LuGre steady state sign(v) g(v) (3.10); v from x_p."""
    n = 3000
    t = np.arange(n + 1) * 1e-3
    v = 0.05
    x = -0.05 + v * t
    e = load_experiment.__globals__["Experiment"]("c", t, np.zeros(n + 1), {"x_p": x}, 1e-3)
    X = _initial_nodes(e, P, "lugre")
    np.testing.assert_allclose(X[50:-50, 3], v, rtol=1e-9)
    g = (P.F_C + (P.F_S - P.F_C) * math.exp(-(v / P.v_s) ** 2)) / P.sigma0
    assert X[-1, 5] == pytest.approx(g, rel=1e-8)  # relaxed: exp(-v t/g) = exp(-20) left after 3 s
    np.testing.assert_array_equal(X[:, 4], x)


def test_segments_chain_to_the_same_trajectory():
    """Chaining segments of 7 steps (plus a remainder) is the step-by-step RK4 loop, bit for bit."""
    u = 1.2 * np.sin(np.arange(101) * 0.05)
    step = held_step("lugre", "nozzle", 1e-3)
    x = P.initial_state()
    loop = [x]
    for k in range(100):
        x = np.asarray(step(x, u[k], P.vector())).ravel()
        loop.append(x)
    X = np.asarray(trajectory("lugre", "nozzle", 1e-3, u, 7, P.initial_state(), P.vector()))
    np.testing.assert_array_equal(X, np.array(loop).T)


# -- experiment designs ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", DESIGNS)
def test_designs_stay_inside_the_stroke(name):
    d = design(name)
    assert d.x_max < P.L / 2 - 0.02 and 0 < d.stroke_use < 1
    assert d.t[1] == pytest.approx(1e-3) and d.u.size == d.t.size and d.u[-1] == 0.0
    assert np.max(np.abs(d.u)) <= P.u_max


def test_stribeck_design_sweeps_openings_beyond_the_deadband():
    d = design("stribeck")
    levels = np.unique(np.round(np.abs(d.u[d.u != 0]) - P.u_db, 6))
    np.testing.assert_allclose(levels, [0.004, 0.008, 0.016, 0.032, 0.064, 0.128])
    assert design("stribeck", P.replace(u_db=0.3)).u.max() == pytest.approx(0.3 + 0.128)


def _levels(d):
    """The distinct positive plateau levels of a design, V."""
    return np.unique(np.round(d.u[d.u > 0], 12))


def test_designs_carry_to_another_valve_by_hand():
    """u_db = 1 V, u_max = 10 V: the steps' amplitudes beyond the deadband scale by the headroom ratio
    9/4.45 and their durations by its inverse; the stribeck openings beyond u_db stay (same flow, v_s)."""
    valve = P.replace(u_db=1.0, u_max=10.0)
    h = 9.0 / 4.45
    assert scales(valve) == pytest.approx({"flow": 1, "headroom": h, "stroke": 1, "stribeck": 1, "breakaway": 1},
                                          rel=1e-15)
    steps = design("steps", valve)
    np.testing.assert_allclose(_levels(steps), [1.0 + (a - 0.55) * h for a in (0.8, 1.2, 2.0, 3.0)], rtol=1e-11)
    first = int(np.argmax(steps.u < 0))  # samples of the first (short) step
    assert first == round(0.06 / h / 1e-3)
    np.testing.assert_allclose(_levels(design("stribeck", valve)) - 1.0, [0.004, 0.008, 0.016, 0.032, 0.064, 0.128],
                               rtol=1e-12)


def test_designs_follow_flow_friction_and_stroke_by_hand():
    # half the orifice width: half the speed per volt, so twice the opening for the same velocities
    narrow = P.replace(w=P.w / 2)
    assert scales(narrow)["flow"] == pytest.approx(0.5, rel=1e-15)
    np.testing.assert_allclose(_levels(design("stribeck", narrow)) - P.u_db,
                               2 * np.array([0.004, 0.008, 0.016, 0.032, 0.064, 0.128]), rtol=1e-12)
    # twice the Stribeck velocity: twice the velocities, plateaus half as long (the same stroke use)
    fast = P.replace(v_s=2 * P.v_s)
    a, b = design("stribeck", P), design("stribeck", fast)
    assert b.t[-1] == pytest.approx(0.3 * 12 + (a.t[-1] - 0.3 * 12) / 2, abs=1e-9)
    # breakaway: twice F_S needs twice the pressure rate, twice the opening beyond the deadband
    sticky = P.replace(F_S=2 * P.F_S)
    assert scales(sticky)["breakaway"] == pytest.approx(2.0, rel=1e-15)
    np.testing.assert_allclose(_levels(design("breakaway", sticky)) - P.u_db, [0.02, 0.04, 0.06], rtol=1e-12)


def test_a_design_the_valve_cannot_give_is_refused():
    with pytest.raises(ExperimentError, match=r"^experiment stribeck: this valve would need \|u\| = 5\.078 V, beyond "
                                              r"u_max = 5\.0 V \(u_db = 4\.95 V\); the design cannot be carried to it$"):
        design("stribeck", P.replace(u_db=4.95))


def test_chirp_sweeps_frequency():
    d = design("chirp", duration=4.0)
    zero = d.t[np.flatnonzero(np.diff(np.sign(d.u[:-1])) > 0)]  # upward zero crossings: one per period
    mid, freq = (zero[1:] + zero[:-1]) / 2, 1 / np.diff(zero)
    np.testing.assert_allclose(freq, 1.0 + (12.0 - 1.0) * mid / 4.0, rtol=0.03)  # linear sweep 1 -> 12 Hz
    assert np.max(np.abs(d.u)) == pytest.approx(1.5, rel=1e-3)


# -- friction map ---------------------------------------------------------------------------------

def test_steady_friction_hand_values():
    # v = v_s: F_C + (F_S - F_C) e^-1 + sigma2 v_s = 32.9 + 5.6 * 0.36787944 + 89.86 * 0.02 = 36.757165
    assert float(steady_friction(0.02, P)) == pytest.approx(32.9 + 5.6 * math.exp(-1) + 89.86 * 0.02, rel=1e-12)
    assert float(steady_friction(-0.02, P)) == -float(steady_friction(0.02, P))
    assert float(steady_friction(0.0, P)) == 0.0
    v = np.array([-0.02, 0.0, 0.02, 0.2])
    np.testing.assert_allclose(steady_friction(v, P), [float(steady_friction(x, P)) for x in v], rtol=1e-15)


# -- the fit ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_fit():
    """F_C and sigma2 (truth 36 N, 60 N s/m) from a 1.2 s steps record, everything else known."""
    truth = P.replace(F_C=36.0, sigma2=60.0)
    exps = [measure(design("steps", duration=1.2), truth, seed=1)]
    lines = []
    res = identify(exps, ["F_C", "sigma2"], P, progress=lines.append)
    return truth, exps, res, lines


def test_small_fit_recovers_and_covers(small_fit):
    truth, _, res, lines = small_fit
    assert res.success and res.names == ("F_C", "sigma2")
    for i, n in enumerate(res.names):
        assert res.values[i] == pytest.approx(getattr(truth, n), rel=0.02)
        assert res.lower[i] < res.values[i] < res.upper[i]
    assert 0.5 < res.residual_scale < 2.0  # the estimated noise levels are about right
    np.testing.assert_allclose(np.diag(res.correlation), 1.0)
    # two stages (1 um encoder): one line per iteration and one for each stage's start
    assert len(lines) == res.iterations + 2 and all(line.startswith("stage ") for line in lines)
    for name in Params.names():  # only the fitted fields changed
        if name not in res.names:
            assert getattr(res.params, name) == getattr(P, name)


def test_each_stage_stops_at_its_second_settled_iterate(small_fit):
    """The stopping rule re-applied to the recorded iterates: stage 1 (x_p weighted as if its noise
    were 20 um) ends once two iterates in a row moved every parameter by <= 100 x 1e-4 in log and
    left every continuity gap <= 100 x 1e-4; stage 2 (the true weights) the same at 100 x 1e-6."""
    _, _, res, lines = small_fit
    stage = [int(line.split()[1]) for line in lines]
    assert len(res.history) == len(lines) and stage == sorted(stage) and set(stage) == {1, 2}
    for s, tol in ((1, 1e-2), (2, 1e-4)):
        hist = [h for h, st in zip(res.history, stage) if st == s]
        settled = [bool(np.max(np.abs(np.log(b[3] / a[3]))) <= tol and b[2] <= tol) for a, b in zip(hist, hist[1:])]
        pairs = [i for i in range(len(settled) - 1) if settled[i] and settled[i + 1]]
        assert pairs == [len(settled) - 2], (s, settled)  # the first settled pair is the last two iterates
    assert res.status == "Converged (objective and parameters settled)"


def test_iteration_numbers_agree_with_the_count(small_fit):
    """Each stage numbers its lines from iter 0 (its start point, IPOPT's convention), so the last
    numbers add up to the reported iterations (it printed 0..7 and said "after 6 iterations")."""
    _, _, res, lines = small_fit
    per_stage = {}
    for line in lines:
        word = line.split()
        per_stage.setdefault(int(word[1]), []).append(int(word[3]))
    assert all(ks == list(range(len(ks))) for ks in per_stage.values())
    assert sum(ks[-1] for ks in per_stage.values()) == res.iterations
    assert [h[0] for h in res.history] == [k for ks in per_stage.values() for k in ks]


def test_report_files(small_fit, tmp_path):
    _, exps, res, _ = small_fit
    md = write_report(tmp_path, res, exps).read_text()
    assert "| F_C | 32.9 |" in md and "95 % interval" in md and "Correlation" in md
    assert (tmp_path / "fit_steps.png").stat().st_size > 1000 and (tmp_path / "friction_map.png").exists()


def test_unknown_and_unfittable_names():
    e = [measure(design("steps", duration=0.3), P)]
    with pytest.raises(IdentifyError, match="unknown parameter 'F_X'"):
        identify(e, ["F_X"])
    with pytest.raises(IdentifyError, match="'P_s' is not identifiable"):
        identify(e, ["P_s"])


def test_undetermined_parameter_is_named():
    """C (ISO conductance) does nothing with the nozzle; C_d and k_v only act through their product."""
    e = [measure(design("steps", duration=0.6), P)]
    with pytest.raises(IdentifyError, match="cannot determine C \\(the residuals do not depend on it"):
        identify(e, ["F_C", "C"])
    with pytest.raises(IdentifyError, match="cannot determine (C_d, k_v|k_v, C_d) separately"):
        identify(e, ["C_d", "k_v"])


def test_options_checked():
    with pytest.raises(ValueError, match="noise: unknown channel 'x'"):
        Options(noise={"x": 1.0})
    with pytest.raises(ValueError, match="segment"):
        Options(segment=1)
    assert issubclass(FitError, RuntimeError)


# -- CLI (real processes) ---------------------------------------------------------------------------

def _data_file(tmp_path, truth=P, duration=0.5, name="d.csv"):
    e = measure(design("steps", duration=duration), truth, seed=2)
    path = tmp_path / name
    np.savetxt(path, np.column_stack([e.t, e.u, e.y["x_p"], e.y["P1"], e.y["P2"]]), delimiter=",", fmt="%.17g",
               header="t,u,x_p,P1,P2", comments="")
    return path


@pytest.mark.parametrize("case", ["missing", "nonuniform", "nan", "outside", "unknown", "unfittable", "nozzle_C"])
def test_cli_bad_input_exit_2_no_output(run_cli, tmp_path, case):
    t, u, x, p = _good()
    data = tmp_path / "d.csv"
    fit = "F_C"
    if case == "missing":
        np.savetxt(data, np.column_stack([t, x]), delimiter=",", header="t,x_p", comments="")
    elif case == "nonuniform":
        _write_csv(data, t ** 1.01, u, x, p)
    elif case == "nan":
        _write_csv(data, t, u, np.r_[x[:3], np.nan, x[4:]], p)
    elif case == "outside":
        _write_csv(data, t, u, x + 0.26, p)
    else:
        data = _data_file(tmp_path, duration=0.2)
        fit = {"unknown": "F_C,foo", "unfittable": "L", "nozzle_C": "C"}[case]
    out = tmp_path / "P.toml"
    rc, stdout, stderr = run_cli(["identify", data, "--fit", fit, "--out", out])
    assert rc == 2, (stdout, stderr)
    assert len(stderr.strip().splitlines()) == 1 and stderr.startswith("pneucas: error: ")
    assert "Traceback" not in stderr
    assert not out.exists()
    needle = {"missing": "missing column 'u'", "nonuniform": "t is not uniform", "nan": "column x_p: nan",
              "outside": "outside the stroke", "unknown": "unknown parameter 'foo'", "unfittable": "'L' is not",
              "nozzle_C": "cannot determine C"}[case]
    assert needle in stderr


def test_cli_identify_writes_a_complete_parameter_file(run_cli, tmp_path):
    truth = P.replace(F_C=38.0)
    data = _data_file(tmp_path, truth, duration=0.8)
    out, rep = tmp_path / "P.toml", tmp_path / "rep"
    rc, stdout, stderr = run_cli(["identify", data, "--fit", "F_C", "--out", out, "--report", rep], timeout=300)
    assert rc == 0, stderr
    fitted = load(out)  # a file --params accepts
    assert fitted.F_C == pytest.approx(38.0, rel=0.02)
    assert fitted.replace(F_C=P.F_C) == P
    assert "iter   0" in stdout and "95 % interval" in stdout
    assert (rep / "report.md").exists()


def test_cli_experiment(run_cli, tmp_path):
    out = tmp_path / "u.csv"
    rc, stdout, stderr = run_cli(["experiment", "breakaway", "--out", out, "--duration", "2"])
    assert rc == 0, stderr
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text().startswith("t,u\n") and data[-1, 0] == pytest.approx(2.0)
    assert "expected stroke use" in stdout and "mm of L/2 = 250 mm" in stdout
    rc, _, stderr = run_cli(["experiment", "sweep", "--out", out])
    assert rc == 2 and "invalid choice" in stderr


# -- slow: the done criteria -------------------------------------------------------------------------

def _recovery_data(seed):
    return [measure(design("stribeck", duration=4.0), TRUTH, seed=1000 * seed),
            measure(design("breakaway", duration=3.0), TRUTH, seed=1000 * seed + 1),
            measure(design("steps"), TRUTH, seed=1000 * seed + 2)]


@pytest.mark.slow
def test_recovers_friction_within_stated_tolerances():
    """Issue 11 done criteria: F_C, F_S within 5 %, sigma2 within 10 %, v_s within 20 %."""
    names = ["F_C", "F_S", "v_s", "sigma2", "sigma0", "sigma1"]
    res = identify(_recovery_data(0), names, P)
    tol = {"F_C": 0.05, "F_S": 0.05, "sigma2": 0.10, "v_s": 0.20}
    for i, n in enumerate(names):
        if n in tol:
            assert res.values[i] == pytest.approx(getattr(TRUTH, n), rel=tol[n]), n


@pytest.mark.slow
def test_intervals_cover_the_truth_about_95_percent():
    """20 noise seeds, two parameters each: 40 intervals; 95 % coverage gives 38 +- 1.4 hits."""
    truth = P.replace(F_C=36.0, sigma2=60.0)
    hits = 0
    for seed in range(20):
        res = identify([measure(design("steps", duration=1.2), truth, seed=seed)], ["F_C", "sigma2"], P)
        hits += sum(res.lower[i] <= getattr(truth, n) <= res.upper[i] for i, n in enumerate(res.names))
    assert 34 <= hits <= 40  # binomial(40, 0.95): P(hits < 34) < 0.5 %


def test_iso6358_conductance_is_identifiable():
    """With flow_model = "iso6358" the sonic conductance C is fitted like any other field."""
    start = P.replace(flow_model="iso6358")
    truth = start.replace(C=1.2 * P.C)
    res = identify([measure(design("steps", duration=0.6), truth, seed=4)], ["C"], start)
    assert res.values[0] == pytest.approx(truth.C, rel=0.01)
    assert res.lower[0] <= truth.C <= res.upper[0]
    assert res.params.flow_model == "iso6358"


def test_the_bristle_node_scale_is_the_files_own_deflection():
    """Issue 20 item 5: the z node was scaled by the thesis's 1e-2 m whatever the seal; now by
    F_S/sigma0 of the start file (2e-4 m for a sigma0 = 1e5 N/m seal with F_S = 20 N)."""
    from pathlib import Path

    from pneucas.identify.fit import state_scale
    from pneucas.params import load

    small = load(Path(__file__).with_name("data") / "small_cylinder.toml")
    assert state_scale(small)[5] == 20.0 / 1e5
    assert state_scale(P)[5] == 38.5 / 4500.0
    np.testing.assert_array_equal(state_scale(P)[:5], [1e-3, 1e5, 1e5, 0.1, 0.1])


def test_a_stiff_seals_record_is_simulated_with_its_stable_step(tmp_path):
    """Both shootings of the fit integrate with the start file's planned step (the split step for a
    sigma0 = 1e5 seal): with plain RK4 the single-shooting residuals of the small cylinder's whole
    steps record (3.76 s) left the physical domain at sample 2858 and identify stopped with 'the
    sensitivity ... is not finite' (a revert had dropped the step; issue 20 item 3)."""
    from pathlib import Path

    from pneucas.identify.fit import _sensitivity, state_scale
    from pneucas.identify.model import simulate_held

    small = load(Path(__file__).with_name("data") / "small_cylinder.toml")
    truth = small.replace(F_C=18.0, F_S=24.0, sigma2=26.0)
    d = design("steps", small)
    X = simulate_held(truth, d.u, d.t[1] - d.t[0])
    path = _write_csv(tmp_path / "d.csv", d.t, d.u, X[:, 4], X[:, 1])
    e = load_experiment(path, small.L)
    sig = [{c: float(estimate_noise(e.y[c])) or 1.0 for c in e.channels}]
    scale = state_scale(small)
    r, J = _sensitivity([e], sig, ("F_C", "F_S", "sigma2"), small, Options().friction, Options().segment, scale)(
        np.zeros(3), _initial_nodes(e, small, Options().friction)[0] / scale)
    assert np.all(np.isfinite(np.asarray(r))) and np.all(np.isfinite(np.asarray(J)))


def test_a_fit_ending_a_hair_below_f_s_ge_f_c_is_set_onto_it():
    """IPOPT meets F_S >= F_C only to its tolerance: a finished fit a hair below it (bench_identify's
    quick run ended at F_S < F_C by ~1e-9 relative and the parameter file refused it) is put onto
    the constraint; a real violation is left for Params to refuse."""
    from pneucas.identify.fit import _respecting_f_s

    tol = 1e-6
    near = _respecting_f_s({"F_C": 40.0, "F_S": 40.0 * (1 - 3e-6)}, P, tol)
    assert near == {"F_C": 40.0, "F_S": 40.0}
    only_c = _respecting_f_s({"F_C": P.F_S * (1 + 1e-7)}, P, tol)  # F_S not fitted: F_C comes down onto it
    assert only_c == {"F_C": P.F_S}
    far = {"F_C": 40.0, "F_S": 39.0}
    assert _respecting_f_s(far, P, tol) == far
