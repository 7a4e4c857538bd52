"""Plant vs controller model (SPEC §5): the controller starts from its own model, never the plant's.

A plant whose friction differs from the controller's model (sigma's x 1.3) and a controller on
the canonical model: every estimate a controller keeps must start at the controller's values
(or the gain file's ``[initial]``), in ``X(0)``, in the CSV's first row (library and a real
``pneucas simulate`` process), in the exported closed loop, in the tuning cost and in the
held-out draws of the tuning report.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from pneucas.closedloop import build_closed_loop
from pneucas.codegen import make_export
from pneucas.gains import Gains, shipped
from pneucas.params import Params, save
from pneucas.simulate import simulate_closed_loop
from pneucas.tuning.engine import exact_cost
from pneucas.tuning.spec import load_spec

CTRL = Params.canonical()
PLANT = CTRL.replace(sigma0=1.3 * CTRL.sigma0, sigma1=1.3 * CTRL.sigma1, sigma2=1.3 * CTRL.sigma2, M=1.1 * CTRL.M)
ESTIMATES = {"sigma0_hat": CTRL.sigma0, "sigma1_hat": CTRL.sigma1, "sigma12_hat": CTRL.sigma1 + CTRL.sigma2}


def test_initial_state_takes_the_estimates_from_the_controller_model():
    gains = shipped("dabsmc")
    cl = build_closed_loop("dabsmc", "ramp", "lugre", "adaptive", "pressure", gains.options)
    X0 = dict(zip(cl.states, cl.initial_state(PLANT, CTRL, gains)))
    for name, value in ESTIMATES.items():
        assert X0[name] == value
        assert X0[name] != pytest.approx(getattr(PLANT, name[:-4]) if name != "sigma12_hat"
                                         else PLANT.sigma1 + PLANT.sigma2, rel=0.1)
    assert X0["z0_hat"] == X0["z1_hat"] == 0.0
    assert (X0["P1_hat"], X0["P2_hat"]) == (250e3, 250e3)  # the observer's own defaults, not the plant's P
    np.testing.assert_array_equal([X0[n] for n in cl.states[:6]], PLANT.initial_state())
    # the gain file's [initial] wins over the model
    with_initial = Gains("dabsmc", gains.values, gains.options, {"sigma0_hat": 1234.0}, gains.observer, gains.label)
    assert dict(zip(cl.states, cl.initial_state(PLANT, CTRL, with_initial)))["sigma0_hat"] == 1234.0


def test_simulation_first_row_has_the_controller_estimates():
    res = simulate_closed_loop("dabsmc", "ramp", shipped("dabsmc"), PLANT, compensation="adaptive", duration=0.5,
                               controller_params=CTRL)
    for name, value in ESTIMATES.items():
        assert res[name][0] == value
    # and the plant really is PLANT (heavier, more friction): it moves differently from CTRL
    same = simulate_closed_loop("dabsmc", "ramp", shipped("dabsmc"), CTRL, compensation="adaptive", duration=0.5)
    assert np.abs(res.x_p - same.x_p).max() > 1e-6


def test_cli_controller_params_in_a_real_process(tmp_path, run_cli):
    plant, ctrl = tmp_path / "plant.toml", tmp_path / "ctrl.toml"
    save(PLANT, plant)
    save(CTRL.replace(sigma0=0.5 * CTRL.sigma0), ctrl)
    out = tmp_path / "run.csv"
    rc, stdout, stderr = run_cli(["simulate", "--controller", "dabsmc", "--trajectory", "ramp", "--compensation",
                                  "adaptive", "--params", plant, "--controller-params", ctrl, "--duration", "0.01",
                                  "--out", out])
    assert rc == 0, stderr
    with open(out, newline="") as f:
        row = next(csv.DictReader(f))
    assert float(row["sigma0_hat"]) == 0.5 * CTRL.sigma0
    assert float(row["sigma12_hat"]) == CTRL.sigma1 + CTRL.sigma2
    # without --controller-params the controller believes the plant file
    rc, _, stderr = run_cli(["simulate", "--controller", "dabsmc", "--trajectory", "ramp", "--compensation", "adaptive",
                             "--params", plant, "--duration", "0.01", "--out", out])
    assert rc == 0, stderr
    with open(out, newline="") as f:
        assert float(next(csv.DictReader(f))["sigma0_hat"]) == PLANT.sigma0
    rc, _, stderr = run_cli(["simulate", "--input", "sine", "--controller-params", ctrl, "--out", out])
    assert rc == 2 and stderr.strip() == "pneucas: error: --controller-params needs --controller (open-loop runs take --input only)"


def test_closed_loop_export_starts_from_the_controller_model():
    ex = make_export("closed-loop", "dabsmc", shipped("dabsmc"), PLANT, compensation="adaptive", controller_params=CTRL)
    X0 = dict(zip(ex.info["states"], ex.defaults["X0"]))
    for name, value in ESTIMATES.items():
        assert X0[name] == value
    np.testing.assert_array_equal(ex.defaults["p_plant"], PLANT.vector())
    np.testing.assert_array_equal(ex.defaults["p_ctrl"], CTRL.vector())
    ctl = make_export("controller", "dabsmc", shipped("dabsmc"), PLANT, compensation="adaptive", controller_params=CTRL)
    np.testing.assert_array_equal(ctl.defaults["p"], CTRL.vector())
    np.testing.assert_array_equal(ctl.defaults["x0"], PLANT.initial_state())
    assert dict(zip(ctl.info["states"], ctl.defaults["xi0"]))["sigma0_hat"] == CTRL.sigma0


SPEC = """\
controller = "dabsmc"
compensation = "adaptive"
friction = "lugre"
base_gains = "hand"
horizon = 0.2
[tune]
k1 = [5.0, 1000.0]
[[scenarios]]
name = "heavy, more friction"
M = 1.1
friction = 1.3
"""


def test_tuning_scenarios_perturb_the_plant_only(tmp_path):
    """The spec's exact cost equals a simulation of the perturbed plant with the controller on the
    nominal model (estimates from it); starting the estimates at the plant's values instead
    would give another cost."""
    path = tmp_path / "spec.toml"
    path.write_text(SPEC, encoding="utf-8")
    spec = load_spec(path)
    (plant,) = spec.plant_params()
    assert plant.sigma0 == pytest.approx(PLANT.sigma0, rel=1e-15) and plant.M == pytest.approx(PLANT.M, rel=1e-15)
    from pneucas.tuning.engine import run_cost

    def cost(controller_params, initial):
        g = Gains("dabsmc", spec.base.values, spec.base.options, initial, spec.base.observer)
        res = simulate_closed_loop("dabsmc", "ramp", g, plant, "lugre", "adaptive", duration=0.2,
                                   controller_params=controller_params)
        return float(run_cost(res.e[None, :], res.u[None, :], spec.weights, spec.dt))

    assert exact_cost(spec, spec.base) == pytest.approx(cost(CTRL, {}), rel=1e-12)
    truth = {"sigma0_hat": plant.sigma0, "sigma1_hat": plant.sigma1, "sigma12_hat": plant.sigma1 + plant.sigma2}
    assert abs(cost(CTRL, truth) / cost(CTRL, {}) - 1) > 1e-6
    # a controller model from --controller-params becomes the nominal the scenarios scale
    other = CTRL.replace(sigma0=0.8 * CTRL.sigma0)
    spec_c = load_spec(path, other)
    assert spec_c.nominal == other and spec_c.plant_params()[0].sigma0 == pytest.approx(1.3 * other.sigma0)


def test_controller_params_flag_errors_exit_2(tmp_path, run_main):
    ctrl = tmp_path / "ctrl.toml"
    save(CTRL, ctrl)
    rc, _, err = run_main(["export", "plant", "--controller-params", ctrl, "--out", tmp_path / "exp"])
    assert rc == 2 and err.strip() == "pneucas: error: --controller-params does not apply to export plant (use export closed-loop)"
    missing = tmp_path / "missing.toml"
    rc, _, err = run_main(["tune", tmp_path / "spec.toml", "--controller-params", missing, "--out", tmp_path / "g.toml"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and str(missing) in err
    assert not (tmp_path / "exp").exists() and not (tmp_path / "g.toml").exists()


def test_observer_start_follows_the_controller_model():
    """Without [observer] P1_hat0/P2_hat0 the observer starts 27.4 % of each chamber's initial
    gauge pressure below it (the thesis's 250 kPa vs 305.9 kPa), from the controller's model;
    exactly 250e3 for the canonical one; a gain file's value wins."""
    from pathlib import Path

    from pneucas.gains import initial_estimates, observer_start
    from pneucas.params import load

    assert observer_start(CTRL) == (250e3, 250e3)
    small = load(Path(__file__).with_name("data") / "small_cylinder.toml")
    fraction = 1 - (305914.8 - 250e3) / (305914.8 - 101971.6)  # 0.72583...
    P1_hat0, P2_hat0 = observer_start(small)
    assert P1_hat0 == pytest.approx(101325.0 + fraction * (401325.0 - 101325.0), rel=1e-14)
    assert P2_hat0 == pytest.approx(101325.0 + fraction * (small.P2_0 - 101325.0), rel=1e-14)
    gains = shipped("backstepping")
    set_one = Gains("backstepping", gains.values, gains.options, {}, {"P2_hat0": 3.0e5}, gains.label)
    init = initial_estimates(set_one, small)
    assert (init["P1_hat"], init["P2_hat"]) == (P1_hat0, 3.0e5)
    assert initial_estimates(gains, PLANT)["P1_hat"] == 250e3  # PLANT has the canonical pressures too
