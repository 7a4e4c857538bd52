"""``pneucas.runcheck``: the numbers against hand counts and closed forms, each divergence rule
on either side of its threshold, and real runs: the issue's small cylinder, on which both
shipped DAB-SMC sets diverge, and the canonical cylinder, on which no shipped set does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneucas.gains import shipped
from pneucas.params import Params, load
from pneucas.references import THESIS_DECAY, ramp_reference, sine_reference
from pneucas.result import SimResult
from pneucas.runcheck import SATURATED_FRACTION, judge, largest_force
from pneucas.simulate import simulate_closed_loop, simulate_open_loop
from pneucas.tuning.report import metrics

SMALL = Path(__file__).parent / "data" / "small_cylinder.toml"
CANONICAL = Params.canonical()
DT = 1e-3
T = np.arange(3001) * DT  # 0 .. 3 s


def _result(**columns) -> SimResult:
    """A run with columns ``e, u, x_p`` (zeros unless given) and any others."""
    cols = {"e": np.zeros(T.size), "u": np.zeros(T.size), "x_p": np.zeros(T.size), **columns}
    return SimResult(T, tuple(cols), np.column_stack(list(cols.values())))


def test_numbers_against_hand_counts_and_closed_forms():
    a = 2e-3  # m
    e = a * np.sin(2 * np.pi * T)  # 1 Hz: from t = 1 s, 2000 samples cover two whole periods, + the end sample (0)
    u = np.zeros(T.size)
    u[100:250] = CANONICAL.u_max  # 150 samples at the limit
    u[250:260] = -CANONICAL.u_max  # 10 at the other
    u[260:300] = CANONICAL.u_max * (1 - 1e-6)  # just inside: not at the limit
    x_p = np.zeros(T.size)
    x_p[500:530] = CANONICAL.L / 2  # on the stop (|x_p| >= L/2): 30 + 10 samples
    x_p[530:540] = -CANONICAL.L / 2 - 1e-4
    x_p[540:600] = CANONICAL.L / 2 - 1e-9  # just inside
    check = judge(_result(e=e, u=u, x_p=x_p), CANONICAL)
    # sum of sin^2 over two whole periods of 1000 samples is exactly 1000 (discrete orthogonality)
    assert check.rms_e == pytest.approx(a * np.sqrt(1000 / 2001), rel=1e-12)
    assert check.max_e == pytest.approx(a, rel=1e-12)  # sin = 1 at t = 1.25 s, a sample
    assert check.saturated == 160 / 3001
    assert check.end_stop == pytest.approx(40 * DT, rel=1e-12)
    assert check.diverged == "" and not check.ok  # on a stop: not what a tuned set may do
    assert check.summary() == "RMS e 1.414 mm, max |e| 2.000 mm (after 1 s), saturated 5.3 %, end stop 0.04 s"


def test_settle_moves_the_judged_errors():
    e = np.where(T < 2.0, 1.0, 1e-3)
    assert judge(_result(e=e), CANONICAL, settle=2.0).max_e == 1e-3
    assert judge(_result(e=e), CANONICAL, settle=0.0).max_e == 1.0
    short = judge(_result(e=e), CANONICAL, settle=5.0)  # a run shorter than settle: all its samples
    assert short.max_e == 1.0 and short.summary().startswith("RMS e ") and "(after 5 s)" in short.summary()


def test_largest_force_by_hand():
    small = load(SMALL)
    assert largest_force(small) == pytest.approx((701325.0 - 101325.0) * 4.909e-4, rel=1e-15)  # 294.5 N, cap side
    assert largest_force(CANONICAL) == pytest.approx((509851.1 - 101971.6) * 10.6e-4, rel=1e-15)  # 432.4 N


def test_friction_estimate_beyond_the_largest_force_diverges():
    bound = largest_force(CANONICAL)
    F = np.full(T.size, 40.0)
    assert judge(_result(F_f_hat=F), CANONICAL).diverged == ""
    F[2000:] = -bound  # at the bound: still possible
    assert judge(_result(F_f_hat=F), CANONICAL).diverged == ""
    F[2500:] = -bound * (1 + 1e-12)
    check = judge(_result(F_f_hat=F), CANONICAL)
    assert check.diverged.startswith("|F_f_hat| exceeds the cylinder's largest force") and "from t = 2.5 s" in check.diverged
    assert check.summary().endswith(f", DIVERGED ({check.diverged})") and not check.ok


@pytest.mark.parametrize("count, diverged", [(450, True), (449, False)])
def test_saturated_last_quarter_diverges(count, diverged):
    late = np.flatnonzero(T >= 1.0)  # 2001 samples: the last quarter is the last 2001 // 4 = 500
    last = late[late.size - late.size // 4:]
    assert last.size == 500 and T[last[0]] == pytest.approx(2.501) and SATURATED_FRACTION * 500 == 450
    u = np.zeros(T.size)
    u[:1500] = CANONICAL.u_max  # before the last quarter: does not count
    u[last[:count]] = -CANONICAL.u_max
    check = judge(_result(u=u), CANONICAL)
    assert bool(check.diverged) is diverged, check.diverged
    if diverged:
        assert check.diverged.startswith("u at +-u_max = 5 V in 90.0 % of the last quarter from t = 2.501 s")


def test_a_value_that_is_not_finite_diverges():
    e = np.zeros(T.size)
    e[1234] = np.nan
    assert judge(_result(e=e), CANONICAL).diverged == "e is nan at t = 1.234 s"


def test_bad_arguments():
    with pytest.raises(ValueError, match="^settle: "):
        judge(_result(), CANONICAL, settle=-1.0)
    with pytest.raises(ValueError, match="^result: no column 'u'"):
        judge(SimResult(T, ("x_p",), np.zeros((T.size, 1))), CANONICAL)


def test_agrees_with_the_tuning_report_metrics():
    """A second implementation of the same numbers (pneucas.tuning.report.metrics)."""
    res = simulate_closed_loop("backstepping", "ramp", shipped("backstepping", "hand"), CANONICAL, compensation="model",
                               duration=3.0, backend="vm")
    check, m = judge(res, CANONICAL), metrics(res, CANONICAL.u_max)
    assert check.rms_e * 1e3 == pytest.approx(m["rms_e_mm"], rel=1e-12)
    assert check.max_e * 1e3 == pytest.approx(m["max_e_mm"], rel=1e-12)
    assert check.saturated * 100 == pytest.approx(m["sat_pct"], abs=1e-12)


SMALL_REFS = {  # the thesis's references scaled into the 200 mm stroke (+-90 mm with the 5 % margin)
    "ramp": ramp_reference([0.05, 0.025, 0.0125, 0.00625, 0.0], [0.0, 4.0, 8.0, 12.0, 16.0], 2.0, "ramp_half"),
    "dsine": sine_reference(0.08, decay=THESIS_DECAY, name="dsine_small"),
}


@pytest.mark.parametrize("which", ["thesis", "hand"])
@pytest.mark.parametrize("ref", ["ramp", "dsine"])
def test_both_shipped_dabsmc_sets_diverge_on_the_small_cylinder(which, ref):
    """The issue's report: on its small cylinder F_hat runs away to 1e8 N and more."""
    small = load(SMALL)
    res = simulate_closed_loop("dabsmc", SMALL_REFS[ref], shipped("dabsmc", which), small, compensation="adaptive",
                               duration=2.0, backend="vm")
    check = judge(res, small)
    assert check.diverged.startswith("|F_f_hat| exceeds the cylinder's largest force"), check.summary()
    assert np.abs(res.F_f_hat).max() > 1e3 * largest_force(small)


@pytest.mark.parametrize("controller, compensation", [("smc", "model"), ("cascade", "model"),
                                                      ("backstepping", "model"), ("dabsmc", "adaptive")])
@pytest.mark.parametrize("ref", ["ramp", "dsine"])
def test_no_shipped_set_diverges_on_the_canonical_cylinder(controller, compensation, ref):
    res = simulate_closed_loop(controller, ref, shipped(controller, "hand"), CANONICAL, compensation=compensation,
                               duration=20.0, backend="vm")
    check = judge(res, CANONICAL)
    assert check.ok and check.saturated == 0, check.summary()
    assert np.abs(res.F_f_hat).max() < largest_force(CANONICAL) / 5  # the margin the module docstring states


def test_an_open_loop_run_is_judged_without_an_error():
    res = simulate_open_loop("sine", CANONICAL, duration=2.0)
    check = judge(res, CANONICAL)
    assert check.rms_e is None and check.max_e is None and check.ok
    assert check.summary() == f"saturated 0.0 %, end stop {check.end_stop:.2f} s"
