"""The CasADi plant ``pneucas.plant`` against the independent NumPy reference (SPEC §1).

``reference_plant.py`` is a second implementation written from the SPEC equations (piecewise
nozzle with explicit upstream selection, plain ``if`` branches for switching, deadband, end
stops).  The CasADi ``f`` must agree with it to rounding at random states that cover every
branch: both flow directions, choked and subsonic, reversal (chamber above supply / below
atmosphere), the spool beyond its limit, the input beyond ``+-u_max``, and the piston inside,
at, and slightly beyond the stroke ends (end stops active).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the reference lives beside the tests
import reference_plant as ref  # noqa: E402
from pneucas import Params  # noqa: E402
from pneucas.plant import OUTPUTS, build_plant  # noqa: E402

P = Params.canonical()
PV = P.vector()
N = 600
FRICTIONS = ("lugre", "none")


def random_states(n: int, seed: int, beyond: float = 4e-3):
    """States and inputs covering the branches (ranges of the brief).

    ``x_p`` reaches ``beyond`` past each stroke end (4 mm: the 5 cm^3 dead volumes over
    A = 10.6 cm^2 are emptied at 4.7 mm, so the volumes stay positive).
    """
    rng = np.random.default_rng(seed)
    X = np.empty((n, 6))
    X[:, 0] = rng.uniform(-1.5, 1.5, n) * P.x_v_max                 # within and beyond the spool limit
    X[:, 1] = rng.uniform(0.5 * P.P_atm, 1.1 * P.P_s, n)             # P1
    X[:, 2] = rng.uniform(0.5 * P.P_atm, 1.1 * P.P_s, n)             # P2
    X[:, 3] = rng.uniform(-1.5, 1.5, n)                               # v_p
    X[:, 4] = rng.uniform(-1, 1, n) * (P.L / 2 + beyond)                # x_p, slightly beyond the stroke
    X[:, 5] = rng.uniform(-1e-2, 1e-2, n)                             # z
    U = rng.uniform(-7.0, 7.0, n)
    # make sure the rare branches are present whatever the draw
    X[:20, 4] = P.L / 2 + rng.uniform(0, beyond, 20)                  # right stop, both velocity signs
    X[20:40, 4] = -P.L / 2 - rng.uniform(0, beyond, 20)               # left stop
    X[40:50, 3] = rng.uniform(-1e-3, 1e-3, 10)                        # near-stiction (Stribeck region)
    X[50:60, 0] = 0.0                                                 # closed spool (A_v = 0)
    U[60:70] = rng.uniform(-P.u_db, P.u_db, 10)                       # inside the deadband
    return X, U


def error_scale(x, u, p=P, friction="lugre"):
    """Per-state magnitude of the terms that make up xdot (absolute tolerance = rtol * this)."""
    q = ref.as_params(p)
    x_v, P1, P2, v, x_p, z = x
    o = ref.outputs(x, u, p, friction)
    u_e = max(abs(o["u_lim"]) - q.u_db, 0.0)
    psi_max = ref.psi(max(q.P_s, P1, P2), 0.0, q)  # the largest possible flux (choked from the highest pressure)
    flux = abs(o["A_v"]) * psi_max
    s_xv = (q.k_v * u_e + abs(x_v)) / q.tau
    s_P1 = q.alpha * (q.R * q.T * flux + P1 * q.A1 * abs(v)) / abs(o["V1"])
    s_P2 = q.alpha * (q.R * q.T * flux + P2 * q.A2 * abs(v)) / abs(o["V2"])
    if friction == "lugre":
        g = (q.F_C + (q.F_S - q.F_C) * math.exp(-(v / q.v_s) ** 2)) / q.sigma0
        s_z = abs(v) + abs(v * z / g)
        s_F = q.sigma0 * abs(z) + q.sigma1 * s_z + q.sigma2 * abs(v)
    else:
        s_z = s_F = 0.0
    s_stop = q.k_stop * max(abs(x_p) - q.L / 2, 0.0) + q.c_stop * abs(v)
    s_vp = (P1 * q.A1 + P2 * q.A2 + q.P_atm * abs(q.A1 - q.A2) + s_F + s_stop) / q.M
    return np.array([s_xv, s_P1, s_P2, s_vp, abs(v), s_z])


def assert_matches_reference(got, X, U, friction, p=P, rtol=1e-12):
    for k in range(X.shape[0]):
        want = ref.rhs(X[k], U[k], p, friction)
        atol = rtol * error_scale(X[k], U[k], p, friction)
        err = np.abs(got[k] - want)
        bad = err > rtol * np.abs(want) + atol
        assert not bad.any(), (
            f"state {k}: x={X[k].tolist()}, u={U[k]!r}\n got  {got[k].tolist()}\n want {want.tolist()}\n"
            f" err  {err.tolist()}")


@pytest.mark.parametrize("friction", FRICTIONS)
def test_symbolic_p_plant_equals_reference(friction):
    X, U = random_states(N, seed=10)
    f = build_plant(friction).f.map(N)
    got = np.asarray(f(X.T, U[None, :], np.tile(PV[:, None], (1, N)))).T
    assert_matches_reference(got, X, U, friction)


@pytest.mark.parametrize("friction", FRICTIONS)
def test_bound_plant_equals_reference(friction):
    X, U = random_states(N, seed=11)
    f, _ = build_plant(friction).bind(P)
    got = np.asarray(f.map(N)(X.T, U[None, :])).T
    assert_matches_reference(got, X, U, friction)


@pytest.mark.parametrize("friction", FRICTIONS)
def test_plant_equals_reference_for_perturbed_parameters(friction):
    """Parameters really enter as inputs: a different parameter set, same agreement."""
    rng = np.random.default_rng(12)
    q = P.replace(**{n: getattr(P, n) * rng.uniform(0.8, 1.2) for n in ("A1", "A2", "M", "V01", "V02", "C_d", "w", "tau",
                                                                          "k_v", "u_db", "sigma0", "sigma1", "k_stop")},
                  alpha=1.2, x_v_max=0.9e-3)
    X, U = random_states(200, seed=13, beyond=2e-3)
    got = np.asarray(build_plant(friction).f.map(200)(X.T, U[None, :], np.tile(q.vector()[:, None], (1, 200)))).T
    assert_matches_reference(got, X, U, friction, p=q)


@pytest.mark.parametrize("friction", FRICTIONS)
def test_outputs_equal_reference(friction):
    X, U = random_states(N, seed=14)
    _, h = build_plant(friction).bind(P)
    H = h.map(N)(X.T, U[None, :])
    got = {name: np.asarray(H[i]).ravel() for i, name in enumerate(OUTPUTS)}
    for k in range(N):
        want = ref.outputs(X[k], U[k], P, friction)
        for name in OUTPUTS:
            w = want[name]
            tol = 1e-12 * abs(w)
            if name == "F_f":  # cancellation among sigma0 z, sigma1 z', sigma2 v
                tol += 1e-12 * error_scale(X[k], U[k], P, friction)[3] * P.M
            assert abs(got[name][k] - w) <= tol, (name, k, got[name][k], w)


def test_end_stops_inactive_inside_stroke():
    rng = np.random.default_rng(20)
    n = 2000
    X, U = random_states(n, seed=21)
    X[:, 4] = rng.uniform(-1, 1, n) * (P.L / 2 - 1e-3)
    X[:4, 4] = [P.L / 2 - 1e-3, -(P.L / 2 - 1e-3), 0.0, P.L / 2 - 1e-3]
    X[:4, 3] = [1.5, -1.5, 1.5, 100.0]  # fast towards the stop: still no force
    for friction in FRICTIONS:
        _, h = build_plant(friction).bind(P)
        F_stop = np.asarray(h.map(n)(X.T, U[None, :])[OUTPUTS.index("F_stop")]).ravel()
        assert np.all(F_stop == 0.0)


def test_end_stops_push_back_and_never_pull():
    _, h = build_plant("lugre").bind(P)
    i = OUTPUTS.index("F_stop")

    def F(x_p, v_p):
        return float(h([0, P.P1_0, P.P2_0, v_p, x_p, 0], 0.0)[i])

    d = 1e-4
    assert F(P.L / 2 + d, 0.0) == pytest.approx(-P.k_stop * d, rel=1e-12)
    assert F(-P.L / 2 - d, 0.0) == pytest.approx(P.k_stop * d, rel=1e-12)
    assert F(P.L / 2 + d, 0.1) == pytest.approx(-(P.k_stop * d + P.c_stop * 0.1), rel=1e-12)
    assert F(P.L / 2 + d, -10.0) == 0.0  # leaving the stop fast: the contact does not pull
    assert F(-P.L / 2 - d, 10.0) == 0.0
    assert F(P.L / 2, 1.0) == 0.0 and F(-P.L / 2, -1.0) == 0.0  # exactly at the end: no contact yet


def test_deadband_gives_no_spool_command():
    f, h = build_plant("lugre").bind(P)
    u_grid = np.concatenate([np.linspace(-P.u_db, P.u_db, 101), [P.u_db, -P.u_db, 0.0, -0.0]])
    for u in u_grid:
        x = [0.0, P.P1_0, P.P2_0, 0.0, 0.0, 0.0]
        assert float(f(x, u)[0]) == 0.0, u  # closed spool stays closed
        x[0] = 1e-4
        assert float(f(x, u)[0]) == -1e-4 / P.tau  # an open spool only relaxes, x_v' = -x_v/tau
    # just outside the deadband the command is the shifted voltage
    for u in (P.u_db + 1e-3, -(P.u_db + 1e-3), 3.0, -3.0):
        x = [0.0, P.P1_0, P.P2_0, 0.0, 0.0, 0.0]
        assert float(f(x, u)[0]) == pytest.approx(P.k_v * math.copysign(abs(u) - P.u_db, u) / P.tau, rel=1e-12)
    # the limit acts before the deadband: 7 V commands as 5 V
    assert float(f([0, P.P1_0, P.P2_0, 0, 0, 0], 7.0)[0]) == pytest.approx(P.k_v * (P.u_max - P.u_db) / P.tau, rel=1e-14)
    assert float(h([0, P.P1_0, P.P2_0, 0, 0, 0], -7.0)[OUTPUTS.index("u_lim")]) == -P.u_max


def test_no_friction_keeps_z_still_and_zero_force():
    X, U = random_states(N, seed=30)
    f, h = build_plant("none").bind(P)
    Xd = np.asarray(f.map(N)(X.T, U[None, :]))
    F_f = np.asarray(h.map(N)(X.T, U[None, :])[OUTPUTS.index("F_f")]).ravel()
    assert np.all(Xd[5] == 0.0)
    assert np.all(F_f == 0.0)


def test_parameter_jacobian_finite_and_matches_central_differences():
    plant = build_plant("lugre")
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", PV.size)
    J = ca.Function("J", [x, u, p], [ca.jacobian(plant.f(x, u, p), p)])
    # a generic state: inside the stroke, spool inside its limit, sliding, both chambers subsonic
    x0 = np.array([0.4e-3, 3.2e5, 2.6e5, 0.12, 0.05, 3e-3])
    u0 = 2.3
    Jn = np.asarray(J(x0, u0, PV))
    assert np.all(np.isfinite(Jn))
    names = Params.names()
    for name in ("A1", "A2", "M", "V01", "C_d", "w", "tau", "k_v", "u_db", "sigma0", "sigma1", "sigma2", "v_s", "F_S",
                 "F_C", "P_s", "P_atm", "alpha", "r", "T"):
        i = names.index(name)
        hstep = 1e-6 * abs(PV[i])
        dp = np.zeros_like(PV)
        dp[i] = hstep
        fd = (np.asarray(plant.f(x0, u0, PV + dp)) - np.asarray(plant.f(x0, u0, PV - dp))).ravel() / (2 * hstep)
        scale = error_scale(x0, u0) / abs(PV[i])
        np.testing.assert_allclose(Jn[:, i], fd, rtol=1e-6, atol=1e-7 * scale.max(), err_msg=name)
        # and the reference agrees with the same finite difference (an independent check of the sensitivity)
        ref_fd = (ref.rhs(x0, u0, {**_pdict(), name: PV[i] + hstep})
                  - ref.rhs(x0, u0, {**_pdict(), name: PV[i] - hstep})) / (2 * hstep)
        np.testing.assert_allclose(Jn[:, i], ref_fd, rtol=1e-5, atol=1e-7 * scale.max(), err_msg=name)
    # parameters that do not act at this state have exactly zero sensitivity
    for name in ("k_stop", "c_stop", "x_v_max", "u_max", "P1_0", "x_p0"):
        assert np.all(Jn[:, names.index(name)] == 0.0), name


def _pdict():
    return dict(zip(Params.names(), PV))
