"""Tuning specs for another cylinder (SPEC §6): ``plant`` and ``controller_model`` files, gain
bounds relative to the start (``scale = [lo, hi]``), the files a spec names (``inputs``), and the
plant's ``flow_model`` honoured by the tuning cost.

Costs are checked against a second method: the closed loop simulated by
:func:`pneucas.simulate.simulate_closed_loop` with the same plant and model, and the cost
``mean(e^2) + w_u mean(u^2)`` summed by hand in numpy.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pneucas.gains import save_gains, shipped
from pneucas.params import Params, load
from pneucas.simulate import simulate_closed_loop
from pneucas.tuning import engine
from pneucas.tuning.engine import build_problem, exact_cost
from pneucas.tuning.spec import SpecError, load_spec

SPEC = """\
{head}controller = "backstepping"
compensation = "model"
base_gains = "hand"
references = ["ramp"]
horizon = 0.3
[tune]
{tune}
[weights]
e = 1.0
u = 1e-9
"""
TUNE = "k1 = [5.0, 1000.0]\nk2 = [2.0, 1000.0]"


def _spec(folder: Path, head: str = "", tune: str = TUNE) -> Path:
    path = folder / "spec.toml"
    path.write_text(SPEC.format(head=head, tune=tune), encoding="utf-8")
    return path


def _params_file(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _hand_cost(spec, plant: Params, model: Params) -> float:
    """The spec's cost (weights e = 1, u = 1e-9, no settle) from an independent simulation."""
    res = simulate_closed_loop(spec.controller, spec.references[0], spec.base, plant, spec.friction, spec.compensation,
                               spec.observer, spec.horizon, spec.dt, controller_params=model, backend="vm")
    return float(np.mean(res.e**2) + 1e-9 * np.mean(res.u**2))


def test_scale_bounds_are_relative_to_the_start_value(tmp_path):
    spec = load_spec(_spec(tmp_path, tune="k1 = {scale = [0.1, 10.0]}\nk2 = [2.0, 1000.0]\nk3 = {scale = [1.0, 4.0]}"))
    hand = shipped("backstepping", "hand").values
    assert spec.bounds == {"k1": (0.1 * hand["k1"], 10.0 * hand["k1"]), "k2": (2.0, 1000.0),
                           "k3": (hand["k3"], 4.0 * hand["k3"])}
    p = build_problem(spec, "vm")
    assert np.allclose(p.ubx - p.lbx, np.log([100.0, 500.0, 4.0]), rtol=1e-14, atol=0)
    assert p.lbx[2] == p.theta0[2]  # scale lo = 1: the start is the lower bound


def test_scale_follows_the_base_gains_to_another_set(tmp_path):
    """The same relative [tune] on another start set gives bounds around that set's values."""
    gains = dataclasses.replace(shipped("backstepping", "hand"), values={**shipped("backstepping", "hand").values,
                                                                         "k1": 7.25})
    save_gains(gains, tmp_path / "mine_gains.toml")
    text = SPEC.format(head="", tune="k1 = {scale = [0.5, 2.0]}").replace('"hand"', '"mine_gains.toml"')
    (tmp_path / "spec.toml").write_text(text, encoding="utf-8")
    assert load_spec(tmp_path / "spec.toml").bounds == {"k1": (3.625, 14.5)}


def test_plant_file_alone_is_also_the_controller_model(tmp_path):
    _params_file(tmp_path, "heavy.toml", "[cylinder]\nM = 2.865\n")
    spec = load_spec(_spec(tmp_path, 'plant = "heavy.toml"\n'))
    heavy = load(tmp_path / "heavy.toml")  # the file's own derived defaults (c_stop from M) included
    assert heavy.M == 2.865 and spec.nominal == heavy and spec.plant_params() == [heavy]
    assert spec.inputs == (tmp_path / "heavy.toml",)


def test_plant_and_controller_model_files(tmp_path):
    """Scenarios perturb the plant file; the controller keeps the model file; the cost is the
    one of a simulation of that plant under that model."""
    _params_file(tmp_path, "heavy.toml", "[cylinder]\nM = 2.865\n")
    _params_file(tmp_path, "model.toml", "[friction]\nF_C = 30.0\nF_S = 36.0\n")
    path = _spec(tmp_path, 'plant = "heavy.toml"\ncontroller_model = "model.toml"\n')
    path.write_text(path.read_text() + "[[scenarios]]\nname = 'nominal'\n[[scenarios]]\nname = 'heavier'\nM = 1.2\n")
    spec = load_spec(path)
    heavy, model = load(tmp_path / "heavy.toml"), load(tmp_path / "model.toml")
    assert (heavy.M, model.F_C, model.F_S) == (2.865, 30.0, 36.0)
    assert spec.nominal == model and spec.plant_nominal == heavy
    assert spec.plant_params() == [heavy, heavy.replace(M=2.865 * 1.2)]
    assert spec.inputs == (tmp_path / "heavy.toml", tmp_path / "model.toml")
    single = dataclasses.replace(spec, scenarios=({"name": "nominal"},))
    assert exact_cost(single, spec.base) == pytest.approx(_hand_cost(spec, heavy, model), rel=1e-12)
    # the model matters: the same plant under the canonical model costs differently
    assert abs(_hand_cost(spec, heavy, Params.canonical()) / exact_cost(single, spec.base) - 1) > 1e-3


def test_controller_params_must_agree_with_the_spec_model(tmp_path):
    _params_file(tmp_path, "model.toml", "[friction]\nF_C = 30.0\nF_S = 36.0\n")
    path = _spec(tmp_path, 'controller_model = "model.toml"\n')
    model = load(tmp_path / "model.toml")
    assert load_spec(path, model).nominal == model  # the same model twice: accepted
    with pytest.raises(SpecError) as info:
        load_spec(path, Params.canonical())
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: controller_model: ")
    assert "friction.F_S: 36.0 vs 38.5" in message, message  # the first field that differs


def test_controller_params_without_a_spec_model_is_the_model(tmp_path):
    model = Params.canonical().replace(F_C=30.0, F_S=36.0)
    spec = load_spec(_spec(tmp_path), model)
    assert spec.nominal == model and spec.plant_params() == [model] and spec.inputs == ()


def test_cli_refuses_a_disagreeing_controller_params(tmp_path, run_main):
    _params_file(tmp_path, "model.toml", "[friction]\nF_C = 30.0\nF_S = 36.0\n")
    other = _params_file(tmp_path, "other.toml", "[friction]\nF_C = 31.0\nF_S = 36.0\n")
    path = _spec(tmp_path, 'controller_model = "model.toml"\n')
    rc, _, stderr = run_main(["tune", path, "--out", tmp_path / "g.toml", "--controller-params", other])
    assert rc == 2 and stderr.count("\n") == 1 and "controller_model" in stderr and "F_C" in stderr, stderr
    assert not (tmp_path / "g.toml").exists()


def test_inputs_name_every_file_the_spec_reads(tmp_path):
    _params_file(tmp_path, "plant.toml", "[cylinder]\nM = 2.0\n")
    _params_file(tmp_path, "model.toml", "[cylinder]\nM = 2.0\n")
    save_gains(shipped("backstepping", "hand"), tmp_path / "start.toml")
    (tmp_path / "rig.toml").write_text("position_resolution = 1e-6\n", encoding="utf-8")
    text = SPEC.format(head='plant = "plant.toml"\ncontroller_model = "model.toml"\n', tune=TUNE)
    text = text.replace('"hand"', '"start.toml"') + "[sensors]\nfile = \"rig.toml\"\n"
    (tmp_path / "spec.toml").write_text(text, encoding="utf-8")
    spec = load_spec(tmp_path / "spec.toml")
    assert set(spec.inputs) == {tmp_path / n for n in ("plant.toml", "model.toml", "start.toml", "rig.toml")}
    assert spec.sensors.position_resolution == 1e-6


def test_the_tuning_cost_follows_the_plant_flow_model(tmp_path):
    """An ISO 6358 plant file gives its own cost (today's nozzle cost differs), equal to the cost
    of a simulation of that plant; the compiled-structure Function agrees with the VM runs."""
    _params_file(tmp_path, "iso.toml", '[valve]\nflow_model = "iso6358"\n')
    _params_file(tmp_path, "model.toml", "")
    iso = load_spec(_spec(tmp_path, 'plant = "iso.toml"\ncontroller_model = "model.toml"\n'))
    nozzle = load_spec(_spec(tmp_path))
    assert iso.plant_nominal.flow_model == "iso6358" and iso.nominal == nozzle.nominal == Params.canonical()
    j_iso, j_nozzle = exact_cost(iso, iso.base), exact_cost(nozzle, nozzle.base)
    # the canonical ISO 6358 data approximate the nozzle: 2.2e-4 apart over 0.3 s, 1e8 x the agreement below
    assert abs(j_iso / j_nozzle - 1) > 1e-5, (j_iso, j_nozzle)
    assert j_iso == pytest.approx(_hand_cost(iso, iso.plant_nominal, Params.canonical()), rel=1e-12)
    p = build_problem(iso, "vm")
    assert float(p.exact(p.theta0)) == pytest.approx(j_iso, rel=1e-12)


# -- a result that diverges is never written as tuned ---------------------------------------------

SMALL = Path(__file__).parent / "data" / "small_cylinder.toml"
DIVERGING = """\
controller = "dabsmc"
compensation = "adaptive"
base_gains = "thesis"
plant = "{plant}"
references = ["ramp_half.toml"]
horizon = 1.0
[tune]
k1 = {{scale = [0.1, 10.0]}}
eta = {{scale = [0.01, 100.0]}}
[solver]
max_iter = 2
"""


def _diverging(folder: Path, sigma0: str = "") -> Path:
    """The thesis DAB-SMC set on the issue's small cylinder (its F_hat runs away within 0.2-0.7 s),
    on the thesis ramp scaled to 50 mm; ``sigma0`` replaces the file's 1e5 N/m."""
    text = SMALL.read_text(encoding="utf-8")
    if sigma0:
        text = text.replace("sigma0 = 1e5 ", f"sigma0 = {sigma0} ")
    (folder / "small.toml").write_text(text, encoding="utf-8")
    (folder / "ramp_half.toml").write_text('kind = "ramp"\namplitude = 0.05\n', encoding="utf-8")
    path = folder / "spec.toml"
    path.write_text(DIVERGING.format(plant="small.toml"), encoding="utf-8")
    return path


def test_a_result_that_diverges_is_refused_naming_the_run(tmp_path):
    """At sigma0 = 1e5 N/m with the thesis's DAB-SMC gains every point the tuner reaches diverges
    (F_hat runs away): refused, naming the reference, the scenario and what happened; with
    --best-so-far written as NOT tuned.  (Before the stiff-seal step the smoothed loop was not even
    finite at this start; it is now, so IPOPT runs: the verdict is the same.)"""
    spec = load_spec(_diverging(tmp_path))
    assert spec.inputs == (tmp_path / "small.toml", tmp_path / "ramp_half.toml")
    assert spec.bounds["k1"] == (0.1 * spec.base.values["k1"], 10.0 * spec.base.values["k1"])
    with pytest.raises(engine.TuningError) as info:
        engine.tune(spec, backend="vm")
    message = str(info.value)
    assert "\n" not in message and "on reference ramp_half, scenario 'nominal', it diverges: " in message, message
    assert "DIVERGED (|F_f_hat| exceeds the cylinder's largest force" in message and "no gains written" in message
    res = engine.tune(spec, backend="vm", best_so_far=True)
    assert not res.success and res.gains.label.startswith(f"pneucas tune {spec.source} (best so far, NOT tuned: on "
                                                          "reference ramp_half")
    ((ref, name, check),) = res.checks
    assert (ref, name) == ("ramp_half", "nominal") and check.diverged and not check.ok


def test_a_lower_cost_that_diverges_is_still_refused(tmp_path):
    """At sigma0 = 4500 N/m IPOPT runs and lowers the exact cost 4-fold in its first iteration,
    but F_hat still runs away at the best point: the lower cost does not make it a tuned set."""
    spec = load_spec(_diverging(tmp_path, sigma0="4500.0"))
    res = engine.tune(spec, backend="vm", best_so_far=True)
    assert res.improved and res.exact_final < res.exact_start / 2 and res.iterations == 2
    assert not res.success and "NOT tuned: on reference ramp_half, scenario 'nominal', it diverges" in res.gains.label
    assert res.checks[0][2].diverged.startswith("|F_f_hat| exceeds")



def test_a_reference_outside_the_plant_stroke_is_refused(tmp_path):
    """The thesis ramp's 0.1 m plateau is the end stop of the small cylinder's 200 mm stroke."""
    (tmp_path / "small.toml").write_text(SMALL.read_text(encoding="utf-8"), encoding="utf-8")
    path = _spec(tmp_path, 'plant = "small.toml"\n')
    with pytest.raises(SpecError) as info:
        load_spec(path)
    message = str(info.value)
    assert message.startswith(f"{path}: references[0]: trajectory ramp: x_d reaches 0.1 m, outside +-(L/2 - margin)")
    assert message.endswith("(scenario 'nominal')") and "\n" not in message
