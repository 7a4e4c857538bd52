"""Batch simulation (:mod:`pneucas.batch`): Monte-Carlo draws, any executor, per-run metrics.

Each run of a batch must equal :func:`pneucas.simulate.simulate_closed_loop` with the same plant
parameters (the controller keeps its nominal model), whatever runs it: the default thread pool
over compiled C, a local process pool (standing in for a cluster's executor), or the CasADi VM.
"""

from __future__ import annotations

import concurrent.futures as cf
import pickle

import numpy as np
import pytest

from pneucas import Params
from pneucas.batch import FRICTION_GROUP, METRICS, Draw, Scenario, monte_carlo, run_batch
from pneucas.codegen import toolchain
from pneucas.gains import shipped
from pneucas.simulate import simulate_closed_loop

P = Params.canonical()
SCENARIO = Scenario("dabsmc", compensation="adaptive", duration=0.5)

try:
    toolchain.find_compiler()
    HAVE_CC = True
except toolchain.CompilerUnavailable:
    HAVE_CC = False


pytestmark = pytest.mark.usefixtures("private_cache")  # a compile cache of its own (conftest)


def _metrics(res) -> dict:
    e, u = res.e, res.u
    return {"rms_e": np.sqrt(np.mean(e * e)), "max_abs_e": np.max(np.abs(e)), "final_abs_e": abs(e[-1]),
            "rms_u": np.sqrt(np.mean(u * u)), "max_abs_u": np.max(np.abs(u)), "max_abs_x_p": np.max(np.abs(res.x_p))}


# -- draws ------------------------------------------------------------------------------------------

def test_monte_carlo_draws_are_reproducible_and_within_the_spread():
    a, b = monte_carlo(200, seed=7), monte_carlo(200, seed=7)
    assert [d.params for d in a] == [d.params for d in b]
    M = np.array([d.params.M for d in a]) / P.M
    assert 0.8 <= M.min() < 0.85 and 1.15 < M.max() <= 1.2
    for d in a:
        f = d.params.F_C / P.F_C  # one common factor for the whole friction group
        assert 0.7 <= f <= 1.3
        for name in FRICTION_GROUP:
            assert getattr(d.params, name) == pytest.approx(getattr(P, name) * f, rel=1e-14)
        assert d.params.A == P.A and d.params.P_s == P.P_s  # not in the spread
    assert monte_carlo(5, seed=8)[0].params != a[0].params


@pytest.mark.parametrize("kwargs, message", [
    (dict(n=0), "n: expected a positive integer"),
    (dict(n=3, spread={"mass": 0.2}), "unknown parameter 'mass'"),
    (dict(n=3, spread={"M": 1.5}), "half-width in \\[0, 1\\)"),
])
def test_monte_carlo_rejects_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        monte_carlo(**kwargs)


def test_bad_batch_arguments_raise():
    with pytest.raises(TypeError, match="draws\\[1\\]: expected a Draw or Params"):
        run_batch(SCENARIO, [P, "not a draw"])
    with pytest.raises(ValueError, match="draws\\[0\\].gains"):
        run_batch(SCENARIO, [Draw(P, shipped("smc"))])
    with pytest.raises(ValueError, match="workers"):
        run_batch(SCENARIO, [P], workers=0)
    with pytest.raises(ValueError, match="compensation"):
        Scenario("smc", compensation="adaptive")
    with pytest.raises(ValueError, match="duration"):
        Scenario("smc", duration=0.0105)


# -- runs -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def draws():
    return monte_carlo(6, seed=11) + [Draw(P, shipped("dabsmc").replace(k1=60.0))]


@pytest.fixture(scope="module")
def serial(draws):
    """Every draw through simulate_closed_loop (VM), one at a time."""
    return [_metrics(simulate_closed_loop("dabsmc", "ramp", d.gains, d.params, compensation="adaptive",
                                          duration=SCENARIO.duration, controller_params=P, backend="vm"))
            for d in draws]


def _assert_matches(result, serial):
    assert len(result) == len(serial) and result.ok.all(), result.errors
    for i, ref in enumerate(serial):
        for name in METRICS:
            assert result.metrics[name][i] == pytest.approx(ref[name], rel=1e-12, abs=1e-15), (i, name)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_default_thread_pool_over_compiled_c_matches_serial_runs(draws, serial):
    result = run_batch(SCENARIO, draws, workers=2, chunksize=2)
    _assert_matches(result, serial)
    assert set(result.summary()) == set(METRICS) and result.wall_time > 0


def test_local_process_pool_matches_serial_runs(draws, serial):
    # a process pool stands for any concurrent.futures executor, e.g. Dask's client.get_executor()
    pickle.loads(pickle.dumps(SCENARIO))
    with cf.ProcessPoolExecutor(max_workers=2) as pool:
        result = run_batch(SCENARIO, draws, executor=pool)
    _assert_matches(result, serial)


def test_vm_backend_matches_serial_runs(draws, serial):
    vm = Scenario("dabsmc", compensation="adaptive", duration=SCENARIO.duration, backend="vm")
    with cf.ThreadPoolExecutor(max_workers=1) as pool:
        _assert_matches(run_batch(vm, draws[:3], executor=pool), serial[:3])


def test_a_failed_run_is_reported_not_raised():
    # the spool lag far below the step: plain RK4 needs 36 sub-steps, which the plan takes for that
    # draw alone (the others keep one); at 1e-7 s no step is stable with 64: refused, marked failed
    result = run_batch(Scenario("smc", duration=1.0), [P, P.replace(tau=1e-5), P, P.replace(tau=1e-7)], workers=1)
    assert result.ok.tolist() == [True, True, True, False]
    assert result.errors[3].startswith("valve.tau = 1e-07 s makes the 0.001 s step unstable with 64 sub-step(s)")
    assert np.isnan(result.metrics["rms_e"][3]) and result.metrics["rms_e"][0] == result.metrics["rms_e"][2]
    forced = run_batch(Scenario("smc", duration=1.0, substeps=1), [P, P.replace(tau=1e-5), P], workers=1)
    assert forced.ok.tolist() == [True, False, True]
    assert forced.errors[0] == "" and "valve.tau = 1e-05 s" in forced.errors[1] and "--substeps 36" in forced.errors[1]
    assert np.isnan(forced.metrics["rms_e"][1]) and forced.metrics["rms_e"][0] == result.metrics["rms_e"][0]