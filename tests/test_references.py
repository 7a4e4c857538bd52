"""References in the user's terms (SPEC §6): REF.toml ramps and sines, REF.csv splines, the stroke check.

Values are checked against hand computations of the smooth step (6.4) and of the sine (6.3),
spline derivatives against finite differences and against a polynomial the quintic spline must
reproduce exactly, extremes against dense sampling.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from pneucas.closedloop import build_closed_loop
from pneucas.gains import shipped
from pneucas.params import Params
from pneucas.references import (TrajectoryError, check_within_stroke, load_reference, ramp_reference, reference,
                                samples_reference, sine_reference)

P = Params.canonical()

# the corrected smooth step (6.4) normalized to 1, and its derivatives, by hand
S = (lambda s: 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7,
     lambda s: 140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6,
     lambda s: 420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5,
     lambda s: 840 * s - 5040 * s**2 + 8400 * s**3 - 4200 * s**4)


def test_user_ramp_levels_derivatives_and_timing_by_hand():
    r = ramp_reference([0.03, -0.02], [1.0, 5.0], 0.5)
    T = 0.5
    # before, half-way through, after the first transition; half-way through and after the second
    for t, level_before, height, t0 in ((0.9, 0.0, 0.03, 1.0), (1.25, 0.0, 0.03, 1.0), (3.0, 0.0, 0.03, 1.0),
                                        (5.1, 0.03, -0.05, 5.0), (5.25, 0.03, -0.05, 5.0), (7.0, 0.03, -0.05, 5.0)):
        s = min(max((t - t0) / T, 0.0), 1.0)
        want = [level_before + height * S[0](s)] + [height * S[k](s) / T**k for k in (1, 2, 3)]
        np.testing.assert_allclose(r(t)[:, 0], want, rtol=1e-12, atol=1e-15)
    assert r(1.25)[0, 0] == pytest.approx(0.015, abs=1e-16)  # the midpoint of the smooth step is half the rise
    assert r(1.25)[3, 0] == pytest.approx(0.03 * -52.5 / T**3, rel=1e-13)  # S'''(1/2) = -52.5
    assert r.extremes == pytest.approx((-0.02, 0.03), abs=1e-17)  # the levels the sum of heights reaches


def test_shipped_ramp_is_the_general_ramp_with_the_thesis_numbers():
    t = np.linspace(0, 20, 4001)
    general = ramp_reference([0.1, 0.05, 0.025, 0.0125, 0.0], [0, 4, 8, 12, 16], 2.0)
    assert np.array_equal(general(t), reference("ramp")(t))  # the same expression, bit for bit
    # (6.6) by hand at t = 1 s (half-way through the first 2 s transition)
    np.testing.assert_allclose(reference("ramp")(1.0)[:, 0], [0.05, 0.1 * S[1](0.5) / 2, 0.0, 0.1 * S[3](0.5) / 8],
                               rtol=1e-13, atol=1e-17)


def test_amplitude_alone_scales_the_thesis_ramp(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text('kind = "ramp"\namplitude = 0.04\n')
    r = load_reference(path)
    t = np.linspace(0, 20, 2001)
    np.testing.assert_allclose(r(t), 0.4 * reference("ramp")(t), rtol=0, atol=1e-16)
    assert r.extremes == (0.0, 0.04) and r.name == "small"


def test_sine_and_dsine_by_hand(tmp_path):
    s = sine_reference(0.02, 0.5, offset=0.01)
    w = math.pi  # 2 pi 0.5 Hz
    np.testing.assert_allclose(s(0.0)[:, 0], [0.01, 0.02 * w, 0.0, -0.02 * w**3], rtol=1e-14, atol=1e-17)
    assert s(0.5)[0, 0] == pytest.approx(0.03, abs=1e-16)
    assert s.extremes == pytest.approx((-0.01, 0.03), abs=1e-16)
    # (6.3) with its own numbers is the shipped dsine
    d = sine_reference(0.2, 0.5 / (2 * math.pi), decay=0.16)
    t = np.linspace(0, 20, 2001)
    np.testing.assert_allclose(d(t), reference("dsine")(t), rtol=0, atol=1e-15)
    path = tmp_path / "ds.toml"
    path.write_text('kind = "dsine"\namplitude = 0.05\nfrequency = 0.25\ndecay = 0.3\noffset = -0.01\n')
    r = load_reference(path)
    t = 1.7
    x = -0.01 + 0.05 * math.sin(0.5 * math.pi * t) * math.exp(-0.3 * t)
    assert r(t)[0, 0] == pytest.approx(x, rel=1e-14)


@pytest.mark.parametrize("ref", ["dsine", sine_reference(0.03, 0.7, 0.004, 0.9), sine_reference(-0.03, 0.2, 0.0, 0.1)])
def test_sine_extremes_are_the_sampled_extremes(ref):
    r = reference(ref)
    x = r(np.linspace(0, 60, 600001))[0]
    lo, hi = r.extremes
    assert lo <= x.min() + 1e-15 and hi >= x.max() - 1e-15
    assert x.min() == pytest.approx(lo, abs=1e-9) and x.max() == pytest.approx(hi, abs=1e-9)


def _quintic(t, k=0):
    c = np.array([0.01, 0.002, -0.003, 0.0004, 1e-4, -2e-5])
    return np.polyval(np.polyder(c[::-1], k), t) if k else np.polyval(c[::-1], t)


def test_csv_spline_reproduces_a_quintic_with_all_derivatives():
    t = np.cumsum(np.r_[0.0, np.random.default_rng(3).uniform(0.05, 0.3, 40)])  # non-uniform rows
    r = samples_reference(t, _quintic(t))
    tq = np.linspace(0, t[-1], 777)
    for k in range(4):
        np.testing.assert_allclose(r(tq)[k], _quintic(tq, k), rtol=1e-9, atol=1e-12 * 10**k)


def test_csv_spline_derivatives_match_finite_differences_and_are_c4_at_knots():
    t = np.linspace(0, 4, 81)
    r = samples_reference(t, 0.05 * np.sin(1.3 * t) * np.exp(-0.2 * t))
    x = r.function
    h = 1e-4
    for tk in (0.31, 1.777, 3.2):
        for k in range(3):
            fd = (x(tk + h)[k] - x(tk - h)[k]) / (2 * h)
            assert float(fd) == pytest.approx(float(x(tk)[k + 1]), rel=1e-6, abs=1e-9)
    # C^4 at the interior knots: x_d''' and its derivative (CasADi's derivative spline) agree on both sides
    T = ca.MX.sym("t")
    d4 = ca.Function("d4", [T], [ca.jacobian(x(T)[3], T)])
    eps = 1e-9
    for tk in t[3:-3:7]:
        for f in (lambda s: x(s)[3], d4):
            assert float(f(tk + eps)) == pytest.approx(float(f(tk - eps)), abs=1e-6 * (1 + abs(float(f(tk)))))
    # it interpolates every row
    np.testing.assert_allclose(r(t)[0], 0.05 * np.sin(1.3 * t) * np.exp(-0.2 * t), rtol=0, atol=1e-15)


def test_csv_extremes_and_horizon(tmp_path):
    path = tmp_path / "my ref.csv"
    t = np.linspace(0, 3, 61)
    x = 0.04 * np.sin(2.1 * t + 0.3)
    path.write_text("t [s],x_d [m],other\n" + "".join(f"{a:.17g},{b:.17g},1\n" for a, b in zip(t, x)))
    r = load_reference(path)
    assert r.name == "my_ref" and r.end == 3.0
    dense = r(np.linspace(0, 3, 300001))[0]
    assert r.extremes == pytest.approx((dense.min(), dense.max()), abs=1e-12)
    assert r == load_reference(path) and hash(r) == hash(load_reference(path))
    r.check_horizon(3.0)
    with pytest.raises(TrajectoryError, match=r"^duration: 3\.5 s is longer than the reference my_ref "
                                              r"\(defined up to t = 3\.0 s\)$"):
        r.check_horizon(3.5)
    assert r(5.0)[0, 0] == r(3.0)[0, 0]  # clamped at the end, never CasADi's 0 outside the knots


@pytest.mark.parametrize("text, message", [
    ("t,x_d\n" + "".join(f"{k + 1},0\n" for k in range(8)), r"row 2: t must start at 0, got 1\.0$"),
    ("t,x_d\n" + "".join(f"{k * (-1) ** k},0\n" for k in range(8)), r"row 3: t = -1\.0 does not increase"),
    ("t,x_d,x_d\n" + "".join(f"{k},0,0\n" for k in range(8)), r"column 'x_d' appears twice in the header$"),
    ("t [ms],x_d\n" + "".join(f"{k},0\n" for k in range(8)), r"column 't' is in 'ms'; expected 's'$"),
    ("t,x_d\n0,0\n1,0\n2,0\n", r"3 data rows, expected at least 6$"),
    ("t,x_d\n" + "".join(f"{k},{'nan' if k == 4 else 0}\n" for k in range(8)), r"row 6, column x_d: 'nan' is not a"),
    ("t,xd\n" + "".join(f"{k},0\n" for k in range(8)), r"missing column 'x_d' \(expected t \[s\], x_d \[m\]\)$"),
    ("t,x_d\n" + "".join(f"{k},{'a' if k == 2 else 0}\n" for k in range(8)), r"row 4, column x_d: expected a number"),
])
def test_bad_csv_references_are_refused_in_one_line(tmp_path, text, message):
    path = tmp_path / "r.csv"
    path.write_text(text)
    with pytest.raises(TrajectoryError, match=message) as exc:
        load_reference(path)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(str(path))


@pytest.mark.parametrize("text, message", [
    ('kind = "step"', r"kind: must be one of ramp, sine, dsine, got 'step'$"),
    ('kind = "sine"\namplitude = 0.1\ndecay = 1.0', r"unknown key\(s\) decay for kind = 'sine'"),
    ('kind = "sine"\nfrequency = 1.0', r"amplitude: missing"),
    ('kind = "ramp"\namplitude = 0.1\nsmoothing = 1.0', r"amplitude: scales the thesis ramp \(6\.6\) alone; remove "
                                                         r"smoothing"),
    ('kind = "ramp"\namplitudes = [0.1, 0.0]\ntimes = [0.0, 1.0]\nsmoothing = 2.0',
     r"times\[1\]: 1\.0 s starts before the transition at 0\.0 s has ended"),
    ('kind = "ramp"\namplitudes = [0.1]\ntimes = [0.0, 4.0]\nsmoothing = 2.0', r"times: 2 start times for 1 amplitudes"),
    ('kind = "ramp"\namplitudes = [0.1]\ntimes = [0.0]', r"smoothing: missing"),
    ('kind = "ramp"\namplitudes = [0.1]\ntimes = [0.0]\nsmoothing = 0', r"smoothing: must be > 0 s"),
    ('kind = "dsine"\namplitude = 0.1\ndecay = -0.1', r"decay: must be >= 0 1/s"),
    ('kind = "sine"\namplitude = "big"', r"amplitude: must be a real number, got str 'big'$"),
])
def test_bad_toml_references_are_refused_in_one_line(tmp_path, text, message):
    path = tmp_path / "r.toml"
    path.write_text(text + "\n")
    with pytest.raises(TrajectoryError, match=message) as exc:
        load_reference(path)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(f"{path}: ")


def test_stroke_check_refuses_the_thesis_references_on_a_200_mm_stroke():
    small = P.replace(L=0.2)
    for name in ("ramp", "dsine"):
        check_within_stroke(name, P)  # the thesis's 500 mm stroke: accepted
    with pytest.raises(TrajectoryError, match=r"^trajectory ramp: x_d reaches 0\.1 m, outside \+-\(L/2 - margin\) = "
                                              r"\+-0\.09 m of this plant's stroke \(L = 0\.2 m, margin 0\.01 m = 5% of L\)"):
        check_within_stroke("ramp", small)
    with pytest.raises(TrajectoryError, match=r"x_d reaches 0\.127233 m"):  # the decreasing sine's first peak
        check_within_stroke("dsine", small)
    check_within_stroke("ramp", small, margin=0.0)  # 0.1 m is exactly L/2: the stop acts beyond it only
    scaled = ramp_reference([0.09, 0.0], [0.0, 4.0], 2.0)
    check_within_stroke(scaled, small, margin=0.01)
    with pytest.raises(TrajectoryError, match=r"margin 0\.0101 m\)"):
        check_within_stroke(scaled, small, margin=0.0101)
    with pytest.raises(TrajectoryError, match=r"^margin: must lie in \[0, L/2 = 0\.1\) m, got -0\.01$"):
        check_within_stroke(scaled, small, margin=-0.01)


def test_user_references_pass_through_the_closed_loop_cache():
    a = ramp_reference([0.02, 0.0], [0.0, 3.0], 1.0, name="mine")
    b = ramp_reference([0.02, 0.0], [0.0, 3.0], 1.0, name="mine")
    assert a is not b and a == b
    opts = shipped("smc").options
    la, lb = (build_closed_loop("smc", r, compensation="model", options=opts) for r in (a, b))
    assert la is lb and str(la.config["trajectory"]) == "mine"
    assert reference(a) is a
    with pytest.raises(TrajectoryError, match=r"^trajectory: unknown reference 'rampp'; expected one of ramp, dsine"):
        reference("rampp")


def test_simulate_closed_loop_refuses_a_reference_off_the_stroke_or_too_short():
    from pneucas.simulate import simulate_closed_loop

    with pytest.raises(TrajectoryError, match=r"^trajectory ramp: x_d reaches 0\.1 m"):
        simulate_closed_loop("smc", "ramp", params=P.replace(L=0.2), compensation="model", duration=1.0)
    short = samples_reference(np.linspace(0, 0.5, 11), np.zeros(11), "still")
    with pytest.raises(TrajectoryError, match=r"^duration: 1\.0 s is longer than the reference still"):
        simulate_closed_loop("smc", short, compensation="model", duration=1.0)
    res = simulate_closed_loop("smc", short, compensation="model", duration=0.5)
    assert res.info["trajectory"] is short and np.all(res.x_d == 0)


def test_a_csv_reference_runs_the_same_compiled_and_in_the_vm():
    """The spline nodes code-generate: the compiled closed loop (generated C) equals the VM's."""
    from pneucas.simulate import simulate_closed_loop

    t = np.linspace(0, 2, 201)
    ref = samples_reference(t, 0.03 * np.sin(2 * t) ** 2, "wave")
    runs = [simulate_closed_loop("backstepping", ref, compensation="model", duration=2.0, backend=b)
            for b in ("vm", "compiled")]
    np.testing.assert_array_equal(runs[0].data, runs[1].data)
    np.testing.assert_allclose(runs[0].x_d, 0.03 * np.sin(2 * runs[0].t) ** 2, rtol=0, atol=2e-8)
