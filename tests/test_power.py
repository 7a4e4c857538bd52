"""Tests with the power to catch plausible one-line bugs that the rest of the suite let through.

Each section names the mutation it was written against (issue 14, item 15); its tests failed
with that mutation applied and pass without it.  The tuning engine's failure paths and the
``save_gains`` round trip had no test at all.  Values are computed independently here (hand
formulas, numpy, ``tests/reference_plant.py``), never read back from the code under test.
The command-line paths are in ``tests/test_cli_paths.py``.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import subprocess

import casadi as ca
import numpy as np
import pytest

import reference_plant as ref
from pneucas import Params
from pneucas.codegen.csource import casadi_sources
from pneucas.codegen.toolchain import find_compiler
from pneucas.gains import load_gains, save_gains, shipped
from pneucas.observers import pressure_observer_rates
from pneucas.params import ParameterError
from pneucas.plant.flow import nozzle_flux
from pneucas.references import reference
from pneucas.simulate import simulate_closed_loop
from pneucas.tuning import engine
from pneucas.tuning.spec import load_spec

P = Params.canonical()
GAS = (P.C_d, P.T, P.R, P.r)


def _choked(P_u):
    """SPEC §1 choked flux ``C_d P_u/sqrt(T) sqrt(r/R (2/(r+1))^((r+1)/(r-1)))``."""
    r = P.r
    return P.C_d * P_u / math.sqrt(P.T) * math.sqrt(r / P.R * (2 / (r + 1)) ** ((r + 1) / (r - 1)))


# -- nozzle: the upstream pressure floored at 0 (mutant: P_u = fmax(P_a, P_b)) ------------------

@pytest.mark.parametrize("P_a, P_b", [(-1e5, -2e5), (-2e5, -1e5), (0.0, -3e5), (-3e5, 0.0), (0.0, 0.0), (-1.0, -1.0)])
def test_no_flow_when_no_pressure_is_positive(P_a, P_b):
    """No gas upstream (both pressures <= 0): no flow, exactly."""
    assert float(nozzle_flux(P_a, P_b, *GAS)) == 0.0


@pytest.mark.parametrize("P_a, P_b", [(3e5, -1e5), (3e5, 0.0), (1e3, -5e5)])
def test_flow_into_a_non_positive_pressure_is_choked(P_a, P_b):
    """A downstream pressure <= 0 counts as 0: choked at the upstream pressure; reversal is odd."""
    assert float(nozzle_flux(P_a, P_b, *GAS)) == pytest.approx(_choked(P_a), rel=1e-14)
    assert float(nozzle_flux(P_b, P_a, *GAS)) == pytest.approx(-_choked(P_a), rel=1e-14)


# -- pressure observer (6.9) at alpha != r (mutant: r in place of alpha) ------------------------

def _observer_rates(P1h, P2h, x_p, v_p, u, alpha, p=P):
    """(6.9) by hand: design-model valve A_v = w sat(k_v u_e), flows of (2.3)-(2.7) at P_hat,
    each chamber with its own piston area (V1' = A1 v_p, V2' = -A2 v_p)."""
    q = ref.as_params(p)
    u_lim = min(max(u, -q.u_max), q.u_max)
    u_e = 0.0 if abs(u_lim) <= q.u_db else math.copysign(abs(u_lim) - q.u_db, u_lim)
    A_v = q.w * min(max(q.k_v * u_e, -q.x_v_max), q.x_v_max)
    m1, m2 = ref.chamber_flows(A_v, P1h, P2h, q)
    V1, V2 = q.V01 + q.A1 * (q.L / 2 + x_p), q.V02 + q.A2 * (q.L / 2 - x_p)
    return (alpha * q.R * q.T / V1 * m1 - alpha * P1h * q.A1 * v_p / V1,
            alpha * q.R * q.T / V2 * m2 + alpha * P2h * q.A2 * v_p / V2)


@pytest.mark.parametrize("areas", [None, (4.909e-4, 4.123e-4)])  # canonical, single-rod
@pytest.mark.parametrize("alpha", [1.0, 1.2])
@pytest.mark.parametrize("u", [3.0, -2.0, 0.3])  # charging 1, charging 2, inside the deadband
def test_pressure_observer_rates_use_alpha(alpha, u, areas):
    p = P if areas is None else P.replace(A1=areas[0], A2=areas[1])
    P1h, P2h, x_p, v_p = 2.7e5, 3.4e5, 0.03, -0.12
    got = [float(v) for v in pressure_observer_rates(P1h, P2h, x_p, v_p, u, p, alpha)]
    np.testing.assert_allclose(got, _observer_rates(P1h, P2h, x_p, v_p, u, alpha, p), rtol=1e-12)


def test_closed_loop_observer_integrates_6_9_with_its_alpha():
    """Over a whole (short) run, every observer step is one RK4 step of (6.9) with the sample's
    x_p, v_p and u held and the gain file's alpha = 1.0."""
    gains = dataclasses.replace(shipped("dabsmc", "hand"), observer={"alpha": 1.0})
    res = simulate_closed_loop("dabsmc", "ramp", gains, compensation="adaptive", observer="pressure", duration=0.3)
    h = 1e-3
    worst = 0.0
    for k in range(res.t.size - 1):
        x = np.array([res.P1_hat[k], res.P2_hat[k]])
        f = lambda y: np.array(_observer_rates(y[0], y[1], res.x_p[k], res.v_p[k], res.u[k], 1.0))  # noqa: E731
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = max(worst, np.max(np.abs(x_next - [res.P1_hat[k + 1], res.P2_hat[k + 1]])) / 5e5)
    assert worst < 1e-12
    assert res.P1_hat[0] == res.P2_hat[0] == 250e3 and np.ptp(res.u) > 0.1  # the valve does move


# -- initial spool position beyond the limit, negative side (mutant: x_v0 > x_v_max) ----------

def test_negative_initial_spool_beyond_the_limit_is_rejected():
    with pytest.raises(ParameterError, match=r"^initial\.x_v0: must satisfy \|x_v0\| <= x_v_max = 0\.00125, got -0\.002$"):
        P.replace(x_v0=-2e-3)
    assert P.replace(x_v0=-P.x_v_max).x_v0 == -P.x_v_max  # the limit itself is allowed


def test_negative_initial_spool_beyond_the_limit_cli(run_cli, tmp_path):
    (tmp_path / "p.toml").write_text("[initial]\nx_v0 = -2e-3\n")
    rc, out, err = run_cli(["simulate", "--input", "sine", "--duration", "0.01", "--params", "p.toml",
                            "--out", "run.csv"], cwd=tmp_path)
    assert (rc, out) == (2, "")
    assert err == "pneucas: error: p.toml: initial.x_v0: must satisfy |x_v0| <= x_v_max = 0.00125, got -0.002\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]


# -- tuning cost with a du/dt weight (mutant: the du term's normalization) -------------------



@pytest.fixture
def smc_spec(tmp_path, smc_tuning_spec):
    """``(horizon, max_iter) -> TuningSpec``: the conftest's small SMC spec, written and loaded."""
    def make(horizon=0.02, max_iter=30):
        path = tmp_path / "spec.toml"
        path.write_text(smc_tuning_spec(horizon, max_iter))
        return load_spec(path)
    return make


def test_tuning_cost_by_hand_with_a_du_weight(smc_spec):
    spec = smc_spec()
    res = simulate_closed_loop("smc", "ramp", spec.base, duration=spec.horizon)
    e, u = res.e, res.u
    assert e.size == 21 and np.ptp(u) > 0  # 21 samples, u changes
    by_hand = 1.0 * np.mean(e**2) + 1e-3 * np.mean(u**2) + 1e-6 * np.mean((np.diff(u) / 1e-3) ** 2)
    assert engine.exact_cost(spec, spec.base) == pytest.approx(by_hand, rel=1e-12)
    w = {"e": 1.0, "u": 1e-3, "du": 1e-6}
    assert float(engine.run_cost(ca.DM(e[None, :]), ca.DM(u[None, :]), w, 1e-3)) == pytest.approx(by_hand, rel=1e-12)


def test_run_cost_on_a_hand_series():
    """e = (1, 2), u = (0, 3, 5) at dt = 0.5: by hand 5/3 + 2 (34/3) + 4 (52/2)."""
    e, u = ca.DM([[1.0, 2.0, 0.0]]), ca.DM([[0.0, 3.0, 5.0]])
    got = float(engine.run_cost(e, u, {"e": 1.0, "u": 2.0, "du": 4.0}, 0.5))
    assert got == pytest.approx(5 / 3 + 2 * 34 / 3 + 4 * (6.0**2 + 4.0**2) / 2, rel=1e-15)


# -- tuning engine: the best-so-far iterate must satisfy the constraint ------------------------

def _toy():
    """J = (theta - 5)^2 + 1 with theta <= 1 (constraint 1 - theta >= 0); start 4 (infeasible, J = 2)."""
    th = ca.MX.sym("theta")
    J = ca.Function("J", [th], [(th - 5) ** 2 + 1])
    g = ca.Function("g", [th], [1 - th])
    return J, g


def test_best_so_far_iterate_is_feasible():
    J, g = _toy()
    m = engine.minimize(J, np.array([4.0]), np.array([-10.0]), np.array([10.0]), g, 0.0, max_iter=50)
    assert m.success and m.x[0] == pytest.approx(1.0, abs=1e-6)
    assert any(viol > 1e-3 for _, _, viol, _ in m.history)  # IPOPT did pass through infeasible points
    assert m.best is not None
    x_best, f_best = m.best
    assert float(g(x_best)) >= -1e-7  # feasible
    assert f_best == pytest.approx(float(J(x_best)), rel=1e-9)
    assert f_best == pytest.approx(17.0, rel=1e-5)  # (1 - 5)^2 + 1, not the infeasible start's 2
    feasible = [f for _, f, viol, _ in m.history if viol <= 1e-7]
    assert f_best == min(feasible)


def test_minimize_refuses_an_unusable_start():
    th = ca.MX.sym("theta")
    for expr, what in ((0 * th, "0.0"), (th / 0, "inf"), (ca.sqrt(th - 10), "nan")):
        with pytest.raises(engine.TuningError, match=f"^the start cost is {what}"):
            engine.minimize(ca.Function("J", [th], [expr]), np.array([1.0]), np.array([0.0]), np.array([2.0]))


def test_minimize_interrupted_keeps_the_best_feasible_iterate():
    """Ctrl-C inside an iteration (here: raised by the progress callback, where IPOPT calls back)."""
    J, g = _toy()
    seen = []

    def progress(line):
        seen.append(line)
        if len(seen) == 6:
            raise KeyboardInterrupt

    m = engine.minimize(J, np.array([4.0]), np.array([-10.0]), np.array([10.0]), g, 0.0, max_iter=50, progress=progress)
    assert (m.status, m.success, m.iterations) == ("Interrupted", False, 5)
    assert m.best is None or float(g(m.best[0])) >= -1e-7
    assert np.array_equal(m.x, m.best[0] if m.best is not None else [4.0])


def test_tune_failure_paths(smc_spec):
    spec = smc_spec(horizon=0.02, max_iter=1)
    with pytest.raises(engine.TuningError, match=r"^IPOPT did not converge \(Maximum_Iterations_Exceeded\); rerun"):
        engine.tune(spec)
    kept = engine.tune(spec, best_so_far=True)  # the best iterate instead of an error
    assert (kept.status, kept.success, kept.iterations) == ("Maximum_Iterations_Exceeded", False, 1)
    assert 1.0 <= kept.gains.values["lam"] <= 1000.0
    assert kept.exact_final == pytest.approx(engine.exact_cost(spec, kept.gains), rel=1e-12)

    def interrupt(line):
        if line.startswith("iter"):
            raise KeyboardInterrupt

    with pytest.raises(engine.TuningInterrupted, match=r"^after 0 IPOPT iterations; best exact-plant cost so far \S+ "
                                                       r"\(start\); no gains written \(use --best-so-far to keep it\)$"):
        engine.tune(spec, progress=interrupt)
    start = engine.tune(spec, progress=interrupt, best_so_far=True)  # the start is the only iterate seen
    assert (start.status, start.success) == ("Interrupted", False)
    assert start.gains.values["lam"] == pytest.approx(spec.base.values["lam"], rel=1e-15)


# -- references over the whole run (mutant: the sign of the ramp's last step) -----------------

def _smootherstep(s):
    """The corrected transition 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7 and its s-derivatives, s clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    inside = (s > 0) & (s < 1)
    p = np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
    return [p(s)] + [np.where(inside, p.deriv(k)(s), 0.0) for k in (1, 2, 3)]


def _ramp_by_hand(t):
    """(6.6): 0 -> 0.1 -> 0.05 -> 0.025 -> 0.0125 -> 0 m, a 2 s transition every 4 s."""
    levels = [0.0, 0.1, 0.05, 0.025, 0.0125, 0.0]
    out = np.zeros((4, t.size))
    for k in range(5):
        parts = _smootherstep((t - 4.0 * k) / 2.0)
        for d in range(4):
            out[d] += (levels[k + 1] - levels[k]) * parts[d] / 2.0**d
    return out


def _dsine_by_hand(t):
    """(6.3) 0.2 sin(0.5 t) exp(-0.16 t) = Im 0.2 exp(c t), c = -0.16 + 0.5i: d^n = Im 0.2 c^n exp(c t)."""
    c = complex(-0.16, 0.5)
    return np.array([np.imag(0.2 * c**n * np.exp(c * t)) for n in range(4)])


T_RUN = np.arange(20001) * 1e-3


@pytest.mark.parametrize("name, by_hand", [("ramp", _ramp_by_hand), ("dsine", _dsine_by_hand)])
def test_reference_and_derivatives_over_the_whole_run(name, by_hand):
    got = reference(name)(T_RUN)
    want = by_hand(T_RUN)
    for d, scale in enumerate((0.1, 0.1, 0.1, 0.1)):
        np.testing.assert_allclose(got[d], want[d], rtol=0, atol=1e-12 * scale * 10**d, err_msg=f"derivative {d}")
    if name == "ramp":
        assert np.all(got[0][T_RUN >= 18.0] == pytest.approx(0.0, abs=1e-15))  # back to 0 m


def test_closed_loop_logs_the_ramp_of_the_formula():
    res = simulate_closed_loop("smc", "ramp", duration=20.0)
    np.testing.assert_allclose(res.x_d, _ramp_by_hand(res.t)[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(res.e, res.x_p - res.x_d, rtol=0, atol=0)


# -- the inlined fmax/fmin of the generated C (mutants: '>' for '>=', NaN test dropped) -------

VALUES = (0.0, -0.0, 1.0, -1.0, 2.5, math.inf, -math.inf, math.nan, 5e-324, -5e-324, 1.7976931348623157e308)

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "mm.h"
static unsigned long long bits(double x) { unsigned long long b; memcpy(&b, &x, sizeof b); return b; }
int main(void) {
  static const double v[] = {@VALUES@};
  double (*volatile libm_max)(double, double) = fmax, (*volatile libm_min)(double, double) = fmin;
  casadi_real w[64], r[2];
  casadi_int iw[64];
  size_t n = sizeof v / sizeof *v, i, j;
  for (i = 0; i < n; ++i)
    for (j = 0; j < n; ++j) {
      const casadi_real *arg[2] = {v + i, v + j};
      casadi_real *res[2] = {r, r + 1};
      if (mm(arg, res, iw, w, 0)) return 1;
      printf("%zu %zu %016llx %016llx %016llx %016llx\n", i, j, bits(r[0]), bits(r[1]),
             bits(libm_max(v[i], v[j])), bits(libm_min(v[i], v[j])));
    }
  return 0;
}
"""


def _same(a: int, b: int) -> bool:
    """Bit patterns equal, or both NaN (a NaN's sign and payload carry no meaning)."""
    nan = lambda x: (x >> 52) & 0x7FF == 0x7FF and x & ((1 << 52) - 1)  # noqa: E731
    return a == b or bool(nan(a) and nan(b))


def _bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


@pytest.fixture(scope="module")
def minmax_table(tmp_path_factory):
    """``{(i, j): (gen_max, gen_min, libm_max, libm_min)}`` bit patterns from the generated C."""
    folder = tmp_path_factory.mktemp("minmax")
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    c_text, h_text = casadi_sources([ca.Function("mm", [x, y], [ca.fmax(x, y), ca.fmin(x, y)])], "mm")
    assert "fmax(x, y)" not in c_text  # the inlined form, not the libm call
    (folder / "mm.c").write_text(c_text)
    (folder / "mm.h").write_text(h_text)
    literals = ", ".join("NAN" if math.isnan(v) else ("-" if v < 0 or math.copysign(1, v) < 0 else "") +
                         ("INFINITY" if math.isinf(v) else repr(abs(v))) for v in VALUES)
    (folder / "driver.c").write_text(DRIVER.replace("@VALUES@", literals))
    exe = folder / "driver"
    subprocess.run([*find_compiler().command, "-O2", "-std=c99", "-ffp-contract=off", "-o", str(exe),
                    str(folder / "driver.c"), str(folder / "mm.c"), "-lm"], check=True, capture_output=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    table = {}
    for line in out.splitlines():
        i, j, *hexes = line.split()
        table[int(i), int(j)] = tuple(int(h, 16) for h in hexes)
    assert len(table) == len(VALUES) ** 2
    return table


def test_inlined_fmax_fmin_equal_libm(minmax_table):
    """Ties (fmax(a, a)), NaN arguments (ignored) and infinities as libm's fmax/fmin, bit for bit,
    except the sign of a zero from a (0., -0.) pair, which C99 leaves unspecified: glibc's x86-64
    fmax/fmin return the second argument there, the inlined ones (and CasADi's VM) the first."""
    bad, zero_ties = [], []
    for (i, j), (gmax, gmin, lmax, lmin) in minmax_table.items():
        if not (_same(gmax, lmax) and _same(gmin, lmin)):
            both_zero = VALUES[i] == VALUES[j] == 0.0
            (zero_ties if both_zero and {gmax, lmax, gmin, lmin} <= {_bits(0.0), _bits(-0.0)} else bad).append(
                (VALUES[i], VALUES[j]))
    assert not bad, f"generated fmax/fmin differ from libm at {bad}"
    assert set(zero_ties) <= {(0.0, -0.0), (-0.0, 0.0)}


def test_inlined_fmax_fmin_semantics(minmax_table):
    """The C99 rules, independently of libm: a NaN argument is ignored; for equal arguments (also
    -0. and 0.) the first one is returned, as glibc does."""
    idx = {(_bits(v) if not math.isnan(v) else "nan"): k for k, v in enumerate(VALUES)}
    nan, zero, mzero, one = idx["nan"], idx[_bits(0.0)], idx[_bits(-0.0)], idx[_bits(1.0)]
    gmax = lambda i, j: minmax_table[i, j][0]  # noqa: E731
    gmin = lambda i, j: minmax_table[i, j][1]  # noqa: E731
    assert gmax(one, nan) == gmax(nan, one) == _bits(1.0)
    assert gmin(one, nan) == gmin(nan, one) == _bits(1.0)
    assert _same(gmax(nan, nan), _bits(math.nan))
    assert gmax(mzero, zero) == _bits(-0.0) and gmax(zero, mzero) == _bits(0.0)
    assert gmin(mzero, zero) == _bits(-0.0) and gmin(zero, mzero) == _bits(0.0)
    for k, v in enumerate(VALUES):
        if not math.isnan(v):
            assert gmax(k, k) == gmin(k, k) == _bits(v)


def test_vm_fmax_fmin_agree_with_the_generated_c(minmax_table):
    """CasADi's VM (what simulate runs) and the generated C: the same bits, NaN aside."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("mm", [x, y], [ca.fmax(x, y), ca.fmin(x, y)])
    for (i, j), (gmax, gmin, _, _) in minmax_table.items():
        vmax, vmin = (float(v) for v in f(VALUES[i], VALUES[j]))
        assert _same(_bits(vmax), gmax) and _same(_bits(vmin), gmin), (VALUES[i], VALUES[j])


# -- save_gains round trip ------------------------------------------------------------------

def test_save_gains_round_trip(tmp_path):
    base = shipped("dabsmc", "hand")
    odd = {k: v * (1 + 2**-52) / 3 for k, v in base.values.items()}  # values that need all 17 digits
    label = 'tuned by pneucas tune C:\\specs\\dabsmc.toml "quoted" \t end'  # backslashes, quotes, a tab
    g = dataclasses.replace(base, values=odd, options={**base.options, "acceleration": "measured"},
                            initial={"sigma0_hat": 4000.0 / 3}, observer={"alpha": 1.2, "P1_hat0": 2.6e5}, label=label)
    save_gains(g, tmp_path / "g.toml")
    back = load_gains(tmp_path / "g.toml", "dabsmc")
    assert back.values == odd and list(back.values) == list(odd)  # bit for bit, same order
    assert (back.options, back.initial, back.observer, back.label) == (g.options, g.initial, g.observer, label)
    assert [p.name for p in tmp_path.iterdir()] == ["g.toml"]
