"""Open-loop simulation (SPEC §2) against the NumPy reference RK4, the CSV contract (SPEC §4),
and physical plausibility over randomized parameters and inputs.

Physics notes for the randomized test (measured by the lead engineer, confirmed here):

(a) At an end stop with the valve wide open, the 5 cm^3 dead volume of the small chamber gives
    a pressure time constant well under 1 ms, so plain RK4 at h = 1 ms undershoots the pressure
    of the exhausting chamber (with u = 5 sin(pi t) it dips to ~10-15 kPa, far below P_atm).
    With ``substeps=4`` (h = 0.25 ms) it stays within 3 % of P_atm, hence ``substeps=4`` below.
(b) High-frequency large inputs (e.g. 5 V at 5 Hz) slam the piston into an end stop and
    compress the small chamber adiabatically *above* P_s (1.24 MPa = 2.4 P_s measured).  That is
    physical, not a bug; the randomized inputs are therefore smooth (sums of 3 sinusoids with
    frequencies in [0.05, 1] Hz, random phases, total amplitude up to 5 V with a random offset),
    for which the pressures must stay within [P_atm/2, 1.05 P_s].
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the reference lives beside the tests
import reference_plant as ref  # noqa: E402
from pneucas import Params  # noqa: E402
from pneucas.integrate import horizon, rk4_step  # noqa: E402
from pneucas.plant import build_plant  # noqa: E402
from pneucas.simulate import simulate_open_loop  # noqa: E402

P = Params.canonical()
STATES = ("x_v", "P1", "P2", "v_p", "x_p", "z")
CSV_COLUMNS = ("t",) + STATES + ("F_f", "u")


# -- against the reference RK4 ----------------------------------------------------------------------

@pytest.mark.parametrize("friction", ["lugre", "none"])
@pytest.mark.parametrize("input_name", ["sine", "dsine"])
def test_open_loop_matches_numpy_reference_rk4(input_name, friction):
    duration = 2.0
    res = simulate_open_loop(input_name, friction=friction, duration=duration, dt=1e-3)
    t, X = ref.simulate(ref.INPUTS[input_name], P, friction, duration, 1e-3)
    np.testing.assert_array_equal(res.t, t)
    for i, name in enumerate(STATES):
        scale = np.max(np.abs(X[:, i]))
        np.testing.assert_allclose(res[name], X[:, i], rtol=1e-9, atol=1e-9 * scale, err_msg=name)
    # outputs along the trajectory
    for k in range(0, t.size, 97):
        o = ref.outputs(X[k], ref.INPUTS[input_name](t[k]), P, friction)
        assert res.F_f[k] == pytest.approx(o["F_f"], rel=1e-9, abs=1e-9 * np.max(np.abs(res.F_f)) + 1e-300)
        assert res.u[k] == pytest.approx(o["u_lim"], rel=1e-12, abs=1e-15)
    if friction == "none":
        assert np.all(res.z == 0.0) and np.all(res.F_f == 0.0)


def test_substeps_match_reference_with_substeps():
    res = simulate_open_loop("sine", duration=1.0, substeps=3)
    _, X = ref.simulate(ref.u_sine, P, "lugre", 1.0, 1e-3, substeps=3)
    for i, name in enumerate(STATES):
        np.testing.assert_allclose(res[name], X[:, i], rtol=1e-9, atol=1e-9 * np.max(np.abs(X[:, i])), err_msg=name)


def test_open_loop_with_other_parameters_matches_reference():
    q = P.replace(M=2.5, A=9e-4, sigma1=50.0, P1_0=2.8e5, P2_0=3.3e5, x_p0=0.03)
    res = simulate_open_loop("dsine", params=q, duration=1.0)
    _, X = ref.simulate(ref.u_dsine, q, "lugre", 1.0, 1e-3)
    np.testing.assert_allclose(res.data[0, :6], q.initial_state(), rtol=0, atol=0)
    for i, name in enumerate(STATES):
        np.testing.assert_allclose(res[name], X[:, i], rtol=1e-9, atol=1e-9 * np.max(np.abs(X[:, i])), err_msg=name)


# -- CSV contract (SPEC §4) -------------------------------------------------------------------------

def _read_csv(path):
    lines = Path(path).read_text().splitlines()
    header = lines[0].split(",")
    body = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return header, body


def _check_csv(path, duration, dt, res=None):
    header, body = _read_csv(path)
    assert set(CSV_COLUMNS) <= set(header), header
    assert header[0] == "t"
    n = int(round(duration / dt))
    assert body.shape == (n + 1, len(header))
    t = body[:, header.index("t")]
    assert t[0] == 0.0
    assert t[-1] == pytest.approx(duration, rel=1e-12)
    np.testing.assert_allclose(np.diff(t), dt, rtol=1e-9)
    # initial state in the first row
    x0 = P.initial_state()
    for i, name in enumerate(STATES):
        assert body[0, header.index(name)] == x0[i]
    # at least 12 significant digits: the file reproduces the run to rtol 1e-12
    if res is not None:
        for name in CSV_COLUMNS[1:]:
            np.testing.assert_allclose(body[:, header.index(name)], res[name], rtol=1e-12, atol=0, err_msg=name)
    return header, body


def test_result_to_csv_follows_spec(tmp_path):
    res = simulate_open_loop("dsine", duration=0.5)
    out = tmp_path / "run.csv"
    res.to_csv(out)
    header, body = _check_csv(out, 0.5, 1e-3, res)
    # u is the commanded input after the limit, before the deadband: here the raw (6.2) signal
    u = body[:, header.index("u")]
    np.testing.assert_allclose(u, [ref.u_dsine(tk) for tk in body[:, 0]], rtol=1e-12, atol=1e-15)


def test_cli_simulate_writes_spec_csv(tmp_path):
    from pneucas.cli import main

    out = tmp_path / "run.csv"
    status = main(["simulate", "--input", "sine", "--friction", "lugre", "--duration", "0.25", "--dt", "0.001",
                   "--out", str(out)])
    assert status in (0, None)
    res = simulate_open_loop("sine", duration=0.25)
    _check_csv(out, 0.25, 1e-3, res)


# -- randomized plausibility ------------------------------------------------------------------------

N_DRAWS = 200
HORIZON_S = 3.0
DT = 1e-3
SUBSTEPS = 4
N_SIG = 10  # 3 amplitudes, 3 frequencies (Hz), 3 phases, 1 offset
_INITIAL = ("x_v0", "P1_0", "P2_0", "v_p0", "x_p0", "z0")


def _random_params(rng) -> Params:
    """Every physical field uniform in [0.7, 1.3] x nominal; initial state canonical.

    Kept valid: F_S >= F_C (the pair is sorted), 1 <= alpha <= r, and r >= 1.05 (0.7 x 1.4 = 0.98
    would not be a gas: Params requires r > 1).
    """
    values = {n: getattr(P, n) * rng.uniform(0.7, 1.3) for n in Params.names() if n not in _INITIAL}
    values["F_C"], values["F_S"] = sorted((values["F_C"], values["F_S"]))
    values["r"] = max(values["r"], 1.05)
    values["alpha"] = min(max(values["alpha"], 1.0), values["r"])
    return P.replace(**values)


def _random_signal(rng) -> np.ndarray:
    """Smooth input: offset + sum of 3 sinusoids, |u| <= 5 V everywhere."""
    total = rng.uniform(0.5, 5.0)  # peak bound of |u|
    offset = rng.uniform(-0.3, 0.3) * total
    weights = rng.dirichlet(np.ones(3)) * (total - abs(offset))
    freqs = rng.uniform(0.05, 1.0, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    return np.concatenate([weights, freqs, phases, [offset]])


def _signal(c, t):
    return c[9] + sum(c[i] * ca.sin(2 * ca.pi * c[3 + i] * t + c[6 + i]) for i in range(3))


def _random_horizon(n_steps: int) -> ca.Function:
    """One horizon Function (x0, t_grid, w) with w = [p; signal coefficients]."""
    plant = build_plant("lugre")
    n_p = len(Params.names())
    x = ca.SX.sym("x", 6)
    t = ca.SX.sym("t")
    w = ca.SX.sym("w", n_p + N_SIG)
    rhs = ca.Function("rhs", [x, t, w], [plant.f(x, _signal(w[n_p:], t), w[:n_p])], ["x", "t", "w"], ["xdot"])
    # horizon() takes w as one column broadcast to every step, so it can be mapped over draws
    return horizon(rk4_step(rhs, DT, SUBSTEPS), n_steps)


def test_random_horizon_matches_reference():
    """The randomized horizon itself is right, mapped over draws exactly as below: three draws
    against the NumPy reference RK4."""
    rng = np.random.default_rng(7)
    draws = [(_random_params(rng), _random_signal(rng)) for _ in range(3)]
    n = 500
    run = _random_horizon(n).map(len(draws))
    W = np.column_stack([np.concatenate([q.vector(), c]) for q, c in draws])
    X0 = np.column_stack([q.initial_state() for q, _ in draws])
    X = np.asarray(run(X0, np.tile(np.arange(n) * DT, len(draws))[None, :], W)).reshape(6, len(draws), n)
    for j, (q, c) in enumerate(draws):
        u = lambda tk, c=c: c[9] + sum(c[i] * math.sin(2 * math.pi * c[3 + i] * tk + c[6 + i]) for i in range(3))  # noqa: E731
        _, Xr = ref.simulate(u, q, "lugre", n * DT, DT, substeps=SUBSTEPS)
        for i, name in enumerate(STATES):
            np.testing.assert_allclose(X[i, j, :], Xr[1:, i], rtol=1e-9, atol=1e-9 * np.max(np.abs(Xr[:, i])),
                                       err_msg=f"draw {j}, {name}")


def test_randomized_runs_stay_physical():
    """200 parameter sets within +-30 % and smooth random inputs: no NaN, positive volumes,
    P_atm/2 < P < 1.05 P_s over a 3 s horizon (RK4, 1 ms, substeps=4; see module notes)."""
    rng = np.random.default_rng(2024)
    params = [_random_params(rng) for _ in range(N_DRAWS)]
    W = np.column_stack([np.concatenate([q.vector(), _random_signal(rng)]) for q in params])
    n = int(round(HORIZON_S / DT))
    run = _random_horizon(n).map(N_DRAWS, "thread", max(1, min(4, os.cpu_count() or 1)))
    X0 = np.column_stack([q.initial_state() for q in params])
    t_grid = np.tile(np.arange(n) * DT, N_DRAWS)[None, :]
    X = np.asarray(run(X0, t_grid, W)).reshape(6, N_DRAWS, n)  # state, draw, step
    assert np.all(np.isfinite(X))
    hit_stop = 0
    for j, q in enumerate(params):
        x_v, P1, P2, v_p, x_p, z = X[:, j, :]
        V1 = q.V01 + q.A1 * (q.L / 2 + x_p)
        V2 = q.V02 + q.A2 * (q.L / 2 - x_p)
        assert V1.min() > 0 and V2.min() > 0, (j, V1.min(), V2.min())
        lo, hi = min(P1.min(), P2.min()), max(P1.max(), P2.max())
        assert lo >= q.P_atm / 2, (j, lo / q.P_atm, q, W[-N_SIG:, j])
        assert hi <= 1.05 * q.P_s, (j, hi / q.P_s, q, W[-N_SIG:, j])
        hit_stop += np.abs(x_p).max() > q.L / 2
    # the draws do exercise the end stops (otherwise the test would say little about them)
    assert hit_stop >= 10
