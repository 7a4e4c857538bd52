"""Test power for ``pneucas.codegen.fmu`` and ``fmi2/fmi2_glue.c`` (issue 21 item 8, group B;
``docs/mutation.md`` section B).

* The glue's error paths at their boundaries: a non-finite value in the *last* element of a
  block (``first_nonfinite`` compiled with a test driver appended to the FMU's own C file), a
  communication step of 0, of -dt and one just beyond the millionth-of-dt tolerance, a
  communication point off by more than that, calls in the wrong state, a wrong GUID.
* The variable table and the layout of ``r`` (value references, offsets, start values, hidden
  parameters, derivative indices of ``modelDescription.xml``) rebuilt by hand from the export.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import pytest

fmpy = pytest.importorskip("fmpy", reason="FMU tests need the 'fmu' extra: pip install 'pneucas[fmu]'")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2LastSuccessfulTime  # noqa: E402

from pneucas import Params  # noqa: E402
from pneucas.codegen import make_export  # noqa: E402
from pneucas.codegen.fmu import (_c_array, fmu_c_source, fmu_model, model_description, model_identifier,  # noqa: E402
                                 platform_folder, write_fmu)
from pneucas.plant import STATES  # noqa: E402

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = [pytest.mark.skipif(CC is None, reason="no C compiler"), pytest.mark.usefixtures("private_cache")]
DT = 1e-3


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmuB")
    return write_fmu(make_export("plant", None, None, None, params_input=True, name="pB"), folder, stop_time=1.0)


CONTROLLER = dict(compensation="model", reference_input=False)


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory):
    """``(export, path)``: the SMC controller (measurements as inputs, internal reference)."""
    export = make_export("controller", "smc", None, None, params_input=True, name="cB", **CONTROLLER)
    return export, write_fmu(export, tmp_path_factory.mktemp("fmuC"), stop_time=1.0)


def _slave(path, folder, init=True):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), folder), modelIdentifier=path.stem,
                    instanceName="b")
    fmu.instantiate()
    if init:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


DRIVER = r"""
#include <stdio.h>
int main(void) {
  double v[6] = {1, 2, 3, 4, 5, 6};
  printf("%d", first_nonfinite(v, 6));
  v[5] = NAN;
  printf(" %d", first_nonfinite(v, 6));
  printf(" %d", first_nonfinite(v, 5));
  v[0] = -INFINITY;
  printf(" %d", first_nonfinite(v, 6));
  printf(" %d\n", first_nonfinite(v, 0));
  return 0;
}
"""


def test_first_nonfinite_sees_the_last_element_of_a_block(plant_fmu, tmp_path):
    """0 when all finite, else the index + 1 of the first non-finite value: 6 for a NaN in the
    last of six, 0 when the block ends before it, 1 for -inf first, 0 for an empty block."""
    with zipfile.ZipFile(plant_fmu) as z:
        z.extractall(tmp_path)
    src = tmp_path / "sources" / "pB.c"
    src.write_text(src.read_text() + DRIVER)
    exe = tmp_path / "driver"
    proc = subprocess.run([CC, "-std=c99", "-O1", f"-I{tmp_path / 'sources'}", "-o", str(exe), str(src), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout == "0 6 0 1 0\n"


@pytest.mark.parametrize("h", [0.0, -DT, DT * (1 + 2e-6), DT * (1 - 2e-6), 0.4 * DT, 1.5 * DT])
def test_a_communication_step_that_is_not_a_positive_multiple_of_dt_is_refused(plant_fmu, tmp_path, h):
    fmu, vr = _slave(plant_fmu, tmp_path / "x")
    before = fmu.getReal([vr[s] for s in STATES])
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
    assert fmu.getReal([vr[s] for s in STATES]) == before  # nothing was integrated
    fmu.freeInstance()


def test_steps_within_a_millionth_of_dt_are_taken_and_time_is_t_plus_h(plant_fmu, tmp_path):
    fmu, vr = _slave(plant_fmu, tmp_path / "x")
    fmu.setReal([vr["u"]], [2.0])
    h = 3 * DT * (1 + 1e-7)  # three steps, a rounding off
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
    assert fmu.getRealStatus(fmi2LastSuccessfulTime) == h
    fmu.doStep(currentCommunicationPoint=h + 5e-7 * DT, communicationStepSize=DT)  # point within the tolerance
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=h + DT + 2e-6 * DT, communicationStepSize=DT)
    fmu.freeInstance()
    # the four steps are the simulation's four RK4 steps at dt: the same as four doSteps of dt
    ref, vr = _slave(plant_fmu, tmp_path / "y")
    ref.setReal([vr["u"]], [2.0])
    for k in range(4):
        ref.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
    x_ref = ref.getReal([vr[s] for s in STATES])
    again, _ = _slave(plant_fmu, tmp_path / "z")
    again.setReal([vr["u"]], [2.0])
    again.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
    again.doStep(currentCommunicationPoint=h, communicationStepSize=DT)
    assert again.getReal([vr[s] for s in STATES]) == x_ref
    ref.freeInstance()
    again.freeInstance()


def test_calls_in_the_wrong_state_are_errors(plant_fmu, tmp_path):
    fmu, vr = _slave(plant_fmu, tmp_path / "x", init=False)
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)  # not initialized
    with pytest.raises(Exception, match="fmi2ExitInitializationMode failed"):
        fmu.exitInitializationMode()
    fmu.setupExperiment(startTime=0.25)
    fmu.enterInitializationMode()
    with pytest.raises(Exception, match="fmi2EnterInitializationMode failed"):
        fmu.enterInitializationMode()
    with pytest.raises(Exception, match="fmi2SetupExperiment failed"):
        fmu.setupExperiment(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.doStep(currentCommunicationPoint=0.25, communicationStepSize=DT)  # from its own start time
    assert fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.25 + DT
    fmu.terminate()
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.25 + DT, communicationStepSize=DT)
    fmu.reset()  # back to instantiated, time 0
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
    fmu.freeInstance()


def test_a_wrong_guid_is_refused(plant_fmu, tmp_path, capfd):
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=extract(str(plant_fmu), tmp_path),
                    modelIdentifier="pB", instanceName="g")
    with pytest.raises(Exception, match="Failed to instantiate model"):
        fmu.instantiate()
    assert "GUID {00000000-0000-0000-0000-000000000000} does not match this binary" in capfd.readouterr().out


# -- the variable table, by hand ----------------------------------------------------------------------------------


def test_plant_layout_and_variable_table():
    export = make_export("plant", None, None, None, params_input=True, name="pB")
    model = fmu_model(export, stop_time=2.5)
    step = export.entries["step"]
    w_names = [e.name for a in step.inputs if a.name == "u" for e in a.elements]
    n_p = sum(a.size for a in step.inputs if a.name == "p")
    n_y = sum(a.size for a in step.outputs if a.name != "x_next") + sum(
        a.size for a in export.entries["outputs"].outputs)
    o = model.offsets
    assert o["s"] == (0, 6) and o["w"] == (6, len(w_names)) and o["p"] == (6 + len(w_names), n_p)
    assert o["y"][0] == o["p"][0] + n_p and o["der"] == (o["y"][0] + o["y"][1], 6)
    assert o["y"][1] == n_y
    assert len(model.slots) == len(model.start) == len(model.access) == o["der"][0] + 6
    assert model.slots[:6] == STATES and model.slots[-6:] == tuple(f"der({s})" for s in STATES)
    assert model.start[:6].tolist() == export.defaults["x0"].tolist()
    assert model.start[o["p"][0]:o["p"][0] + n_p].tolist() == export.defaults["p"].tolist()
    assert not model.start[o["y"][0]:].any()
    for v in model.variables:
        assert model.slots[v.vr] == v.name
    der = [v for v in model.variables if v.derivative_of is not None]
    assert [(v.name, v.derivative_of, v.unit) for v in der] == [
        ("der(x_v)", 0, "m/s"), ("der(P1)", 1, "Pa/s"), ("der(P2)", 2, "Pa/s"), ("der(v_p)", 3, "m/s^2"),
        ("der(x_p)", 4, "m/s"), ("der(z)", 5, "m/s")]
    assert [v.nominal for v in model.variables[:6]] == [1e-3, 1e5, 1e5, 0.1, 0.1, 1e-5]
    hidden = [n for n, a, i in zip(model.slots, model.access, range(len(model.slots)))
              if o["p"][0] <= i < o["p"][0] + n_p and n not in {v.name for v in model.variables}]
    assert all(model.access[model.slots.index(n)] == 0 for n in hidden)  # calculated: nobody sets them
    assert model.dt == DT and model.stop_time == 2.5 and model.continuous


def test_model_description_indices_and_structure():
    model = fmu_model(make_export("plant", None, None, None, params_input=True, name="pB"), stop_time=2.5)
    root = ET.fromstring(model_description(model, "{g}"))
    svs = root.find("ModelVariables").findall("ScalarVariable")
    assert [sv.get("name") for sv in svs] == [v.name for v in model.variables]
    index = {sv.get("name"): i for i, sv in enumerate(svs, start=1)}  # FMI indices are 1-based
    for sv in svs:
        if sv.get("name").startswith("der("):
            assert sv.find("Real").get("derivative") == str(index[sv.get("name")[4:-1]])
    de = root.find("DefaultExperiment").attrib
    assert de == {"startTime": "0.0", "stopTime": "2.5", "stepSize": "0.001"}
    ms = root.find("ModelStructure")
    outs = [int(u.get("index")) for u in ms.find("Outputs")]
    assert outs == [index[v.name] for v in model.variables if v.causality == "output"]
    ders = [int(u.get("index")) for u in ms.find("Derivatives")]
    assert ders == [index[f"der({s})"] for s in STATES]
    unknowns = [int(u.get("index")) for u in ms.find("InitialUnknowns")]
    assert unknowns == sorted(unknowns) and set(unknowns) == set(ders) | {
        index[v.name] for v in model.variables if v.causality == "output" and v.initial == "calculated"}
    assert not set(unknowns) & {index[s] for s in STATES}  # the states' initial values are exact
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    assert units == {v.unit for v in model.variables if v.unit not in ("", "-")}


def test_controller_inputs_start_at_the_files_initial_state():
    params = Params.canonical()
    export = make_export("controller", "smc", None, None, params_input=True, name="cB")
    model = fmu_model(export)
    start = {model.slots[v.vr]: v.start for v in model.variables if v.causality == "input"}
    for name, field in (("x_p", "x_p0"), ("v_p", "v_p0"), ("P1", "P1_0"), ("P2", "P2_0")):
        if name in start:
            assert start[name] == getattr(params, field), name
    assert not model.continuous and "der" not in model.functions and model.offsets["der"][1] == 0
    # the inputs are the measurements and the reference, in the step's order
    inputs = [v.name for v in model.variables if v.causality == "input"]
    assert inputs == ["x_p", "v_p", "P1", "P2", "x_d", "xd1", "xd2", "xd3"]
    # with the reference inside, its time t is the FMU's own (the sample time), not an input
    own = fmu_model(make_export("controller", "smc", None, None, params_input=True, name="cB", **CONTROLLER))
    assert [v.name for v in own.variables if v.causality == "input"] == ["x_p", "v_p", "P1", "P2"]
    assert own.offsets["w"] == (own.offsets["s"][1], 4)
    closed = fmu_model(make_export("closed-loop", "smc", None, None, params_input=True, name="kB"))
    assert closed.offsets["w"][1] == 0 and not [v for v in closed.variables if v.causality == "input"]


def test_c_source_configuration_matches_the_model():
    model = fmu_model(make_export("plant", None, None, None, params_input=True, name="pB"))
    text, guid = fmu_c_source(model)
    o = model.offsets
    defines = dict(line.split(" ", 2)[1:] for line in text.splitlines() if line.startswith("#define FMU_"))
    assert defines["FMU_NR"] == str(len(model.slots)) and defines["FMU_CONTINUOUS"] == "1"
    assert (defines["FMU_OS"], defines["FMU_NS"], defines["FMU_OW"]) == ("0", "6", str(o["w"][0]))
    assert (defines["FMU_OP"], defines["FMU_OY"], defines["FMU_NY"], defines["FMU_OD"]) == (
        str(o["p"][0]), str(o["y"][0]), str(o["y"][1]), str(o["der"][0]))
    assert defines["FMU_DT_TEXT"] == '"0.001"' and defines["FMU_GUID"] == f'"{guid}"'
    # one nominal per continuous state (GetNominalsOfContinuousStates): the states' magnitudes
    head = "static const double fmu_nominal["
    body = text[text.index(head) + len(head):].split("};")[0]
    size, values = body.split("] = {")
    assert int(size) == 6 and [float(v) for v in values.split(",")] == [1e-3, 1e5, 1e5, 0.1, 0.1, 1e-5]
    assert fmu_c_source(model)[1] == guid  # the GUID is a function of the model


def test_c_array_rows_of_six_and_never_empty():
    assert _c_array("double", "a", [], str) == "static const double a[1] = {\n  0\n};\n"
    text = _c_array("int", "b", range(8), str)
    assert text == "static const int b[8] = {\n  0, 1, 2, 3, 4, 5,\n  6, 7\n};\n"


def test_model_identifier_and_platform_folder():
    assert model_identifier("plant") == "plant" and model_identifier("plant", name="mine") == "mine"
    assert model_identifier("controller", "smc") == "smc_controller"
    assert model_identifier("closed-loop", "dabsmc") == "dabsmc_closed_loop"
    folder, suffix = platform_folder()
    import platform as pf
    if pf.system() == "Linux":
        assert (folder, suffix) == (f"linux{64 if pf.architecture()[0] == '64bit' else 32}", ".so")


def test_value_references_end_at_the_last_slot(plant_fmu, tmp_path):
    """The last slot of r is der(z) (a variable); one past it is unknown to both GetReal and SetReal."""
    fmu, vr = _slave(plant_fmu, tmp_path / "x")
    last = max(vr.values())
    assert last == vr["der(z)"]
    fmu.getReal([last])
    with pytest.raises(Exception, match="fmi2GetReal failed"):
        fmu.getReal([last + 1])
    with pytest.raises(Exception, match="fmi2SetReal failed"):
        fmu.setReal([last + 1], [0.0])
    fmu.freeInstance()


def test_model_exchange_derivatives_of_a_non_finite_state_are_an_error(plant_fmu, tmp_path, capfd):
    """A solver that hands the FMU a NaN bristle state (the last state) gets an error naming the
    first non-finite derivative, not NaN derivatives with status OK."""
    md = read_model_description(str(plant_fmu))
    fmu = FMU2Model(guid=md.guid, unzipDirectory=extract(str(plant_fmu), tmp_path), modelIdentifier="pB",
                    instanceName="me")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    x = (ctypes.c_double * 6)(*fmu.getReal(list(range(6))))
    dx = (ctypes.c_double * 6)()
    fmu.getDerivatives(dx, 6)
    assert all(map(math.isfinite, dx))
    x[5] = float("nan")
    fmu.setContinuousStates(x, 6)
    with pytest.raises(Exception, match="fmi2GetDerivatives failed"):
        fmu.getDerivatives(dx, 6)
    assert "became non-finite at t = 0 s" in capfd.readouterr().out
    fmu.freeInstance()


def test_a_controller_input_set_after_a_read_is_the_one_sampled(controller_fmu, tmp_path):
    """Co-simulation, sampled controller: reading u samples the law with the inputs then held;
    setting an input afterwards invalidates that sample, so the next read (and the step) use the
    new input.  Both values by the exported CasADi step (VM)."""
    export, path = controller_fmu
    fmu, vr = _slave(path, tmp_path / "x")
    md = read_model_description(str(path))
    step = export.entries["step"]
    names = [e.name for e in step.inputs[0].elements]
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    y = [start[n] for n in names]
    xi, g, p = export.defaults["xi0"], export.defaults["g"], export.defaults["p"]
    u_a = float(step.function(y, 0.0, xi, g, p)[0])
    assert fmu.getReal([vr["u"]]) == [u_a]
    y_b = list(y)
    y_b[names.index("P1")] += 5e4  # Pa: 50 kPa more in chamber 1
    u_b = float(step.function(y_b, 0.0, xi, g, p)[0])
    assert abs(u_b - u_a) > 1e-3  # V: the law sees it
    fmu.setReal([vr["P1"]], [y_b[names.index("P1")]])
    assert fmu.getReal([vr["u"]]) == [u_b]
    fmu.freeInstance()


def test_after_a_non_finite_step_the_fmu_refuses_to_go_on(controller_fmu, tmp_path, capfd):
    """FMI 2.0 error state: once a step became non-finite (a NaN pressure measurement makes the
    SMC's command NaN), later steps are refused even with the input repaired; a reset starts over.
    (The plant's own input cannot do it: its +-u_max limit is fmin/fmax, which map NaN to -u_max.)"""
    _, path = controller_fmu
    fmu, vr = _slave(path, tmp_path / "x")
    P1 = fmu.getReal([vr["P1"]])
    fmu.setReal([vr["P1"]], [float("nan")])
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
    assert "became non-finite at t = 0 s" in capfd.readouterr().out
    fmu.setReal([vr["P1"]], P1)
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
    fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["P1"]], P1)
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
    fmu.freeInstance()


def test_the_parameters_of_an_fmu_are_those_its_equations_depend_on():
    """A second method for the hidden parameters: a field is an FMU parameter exactly when an
    output of ``step``/``out``/``der`` depends on it structurally (``casadi.depends_on`` on the
    symbolic outputs), whether it enters linearly (``V01`` in ``V1``) or not (``M``)."""
    import casadi as ca

    model = fmu_model(make_export("plant", None, None, None, params_input=True, name="pB"))
    o = model.offsets
    p_names = model.slots[o["p"][0]:o["p"][0] + o["p"][1]]
    s, t, w, p = ca.SX.sym("s", o["s"][1]), ca.SX.sym("t"), ca.SX.sym("w", o["w"][1]), ca.SX.sym("p", o["p"][1])
    outs = ca.vertcat(*[f(s, t, w, p) for f in model.functions.values()])
    depends = [name for i, name in enumerate(p_names) if ca.depends_on(outs, p[i])]
    params = [v.name for v in model.variables if v.causality == "parameter"]
    assert params == depends
    assert "V01" in params and "M" in params and "P1_0" not in params  # linear, nonlinear, initial state only
