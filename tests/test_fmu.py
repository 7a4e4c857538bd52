"""FMI 2.0 FMUs (``pneucas export ... --format fmu``), loaded and run by a real importer (fmpy).

* fmpy's ``validate_fmu`` reports no problem for a plant, a controller and a closed-loop FMU.
* Co-simulation at dt equals ``pneucas simulate``: the plant FMU replaying a closed loop's held
  voltages reproduces its plant states, a closed-loop FMU its whole log, and a controller FMU
  coupled to the plant FMU by a master loop the closed loop (x_p to 1e-9 m; in practice
  identical, since the FMU runs the same RK4 on the same C).
* Model exchange: the plant's ``fmi2GetDerivatives`` is the plant's f(x, u, p) (an independent
  evaluation through the CasADi VM), and fmpy's own solver (CVode) on the held voltages stays
  within RK4's error of the simulation; a sampled closed loop (time events every dt) gives the
  simulation's samples.
* Physical parameters are FMU parameters: a changed mass M gives the simulation with that M.

The compile cache of this module is a temporary folder (``PNEUCAS_CACHE_DIR``).
"""

from __future__ import annotations

import ctypes
import dataclasses
import shutil

import numpy as np
import pytest
from scipy.integrate import solve_ivp

fmpy = pytest.importorskip("fmpy", reason="FMU tests need the 'fmu' extra: pip install 'pneucas[fmu]'")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Model, FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from pneucas import Params  # noqa: E402
from pneucas.codegen import make_export  # noqa: E402
from pneucas.codegen.fmu import write_fmu  # noqa: E402
from pneucas.plant import STATES, build_plant  # noqa: E402
from pneucas.simulate import simulate_closed_loop  # noqa: E402

needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")

DURATION = 1.0  # s: the ramp's first rise, with friction, deadband and adaptation all active


pytestmark = [needs_cc, pytest.mark.usefixtures("private_cache")]  # a compile cache of its own (conftest)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """``get(kind, controller=None, **options) -> path`` of the FMU, written once per configuration."""
    folder = tmp_path_factory.mktemp("fmu")
    made = {}

    def get(kind, controller=None, params=None, **options):
        key = (kind, controller, params, tuple(sorted(options.items())))
        if key not in made:
            export = make_export(kind, controller, None, params, params_input=True, name=f"m{len(made)}", **options)
            made[key] = write_fmu(export, folder, stop_time=DURATION)
        return made[key]

    return get


@pytest.fixture(scope="module")
def ramp():
    """The DAB-SMC closed loop with adaptive compensation on the ramp, as ``pneucas simulate`` runs it."""
    return simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", duration=DURATION)


def _held(res):
    """The voltages of a closed-loop run as an fmpy input table: held over each step (a jump at every t_k)."""
    u = res.data[:, res.columns.index("u")]
    t = np.repeat(res.t, 2)[1:]
    return np.array(list(zip(t, np.repeat(u, 2)[:-1])), dtype=[("time", float), ("u", float)])


def _after_events(out):
    """fmpy records a time event twice (before and after): keep the row after it."""
    t = out["time"]
    return out[np.r_[t[1:] != t[:-1], True]]


def _column(res, name):
    return res.data[:, res.columns.index(name)]


@pytest.mark.parametrize("kind,controller,options", [
    ("plant", None, {}),
    ("controller", "dabsmc", dict(compensation="adaptive", reference_input=False)),
    ("closed-loop", "smc", dict(compensation="model", observer="pressure")),
])
def test_fmu_validates(fmus, kind, controller, options):
    path = fmus(kind, controller, **options)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "2.0" and md.modelExchange is not None and md.coSimulation is not None
    params = {v.name for v in md.modelVariables if v.causality == "parameter"}
    assert {"M", "A1", "A2", "P_s", "C_d"} <= params  # physical parameters are FMU parameters
    assert "x_v0" not in params  # the initial state is the states' start values, not a parameter


def test_plant_cosimulation_replays_the_closed_loop(fmus, ramp):
    out = simulate_fmu(str(fmus("plant")), fmi_type="CoSimulation", stop_time=DURATION, step_size=1e-3,
                       output_interval=1e-3, input=_held(ramp), output=list(STATES))
    assert len(out) == len(ramp.t)
    np.testing.assert_allclose(out["time"], ramp.t, rtol=0, atol=1e-12)
    assert np.max(np.abs(out["x_p"] - _column(ramp, "x_p"))) <= 1e-9
    for name, tol in zip(STATES, (1e-12, 1e-3, 1e-3, 1e-9, 1e-9, 1e-12)):  # m, Pa, Pa, m/s, m, m
        assert np.max(np.abs(out[name] - _column(ramp, name))) <= tol, name


def test_plant_model_exchange_derivatives_are_f(fmus):
    path = str(fmus("plant"))
    md = read_model_description(path)
    unzipped = extract(path)
    try:
        fmu = FMU2Model(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.modelExchange.modelIdentifier,
                        instanceName="derivatives")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.newDiscreteStates()
        fmu.enterContinuousTimeMode()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        f = build_plant("lugre").f
        p = Params.canonical().vector()
        rng = np.random.default_rng(13)
        for _ in range(20):
            x = np.array([rng.uniform(-1.2e-3, 1.2e-3), rng.uniform(1.1e5, 5e5), rng.uniform(1.1e5, 5e5),
                          rng.uniform(-0.5, 0.5), rng.uniform(-0.24, 0.24), rng.uniform(-1e-5, 1e-5)])
            u = rng.uniform(-6, 6)
            fmu.setReal([vr["u"]], [u])
            fmu.setContinuousStates(x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), 6)
            dx = np.zeros(6)
            fmu.getDerivatives(dx.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), 6)
            np.testing.assert_allclose(dx, np.asarray(f(x, u, p)).ravel(), rtol=1e-13, atol=1e-300)
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzipped, ignore_errors=True)


def _exact_replay(res):
    """The plant under the held voltages of ``res`` by an independent adaptive integrator (scipy's
    LSODA, tight tolerances, restarted at every sample where u jumps)."""
    f = build_plant("lugre").f
    jac = f.factory("plant_jacobian", ["x", "u", "p"], ["jac:xdot:x"])
    p = Params.canonical().vector()
    x = Params.canonical().initial_state()
    out = [x]
    for u in _column(res, "u")[:-1]:
        sol = solve_ivp(lambda t, x: np.asarray(f(x, u, p)).ravel(), (0.0, 1e-3), x, method="LSODA", rtol=1e-10,
                        atol=[1e-12, 1e-4, 1e-4, 1e-10, 1e-12, 1e-14], jac=lambda t, x: np.asarray(jac(x, u, p)))
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def test_plant_model_exchange_with_fmpys_solver(fmus, ramp):
    out = simulate_fmu(str(fmus("plant")), fmi_type="ModelExchange", stop_time=DURATION, output_interval=1e-3,
                       input=_held(ramp), output=["x_p", "P1"], relative_tolerance=1e-10)
    x_p = np.interp(ramp.t, out["time"], out["x_p"])
    exact = _exact_replay(ramp)[:, STATES.index("x_p")]
    # fmpy's CVode on the FMU's derivatives and LSODA on the CasADi plant agree; what separates
    # both from `pneucas simulate` is RK4's own error at 1 ms (about 1e-5 m here, docs/fmu.md)
    assert np.max(np.abs(x_p - exact)) <= 1e-9
    rk4_error = np.max(np.abs(_column(ramp, "x_p") - exact))
    assert abs(np.max(np.abs(x_p - _column(ramp, "x_p"))) - rk4_error) <= 1e-9


@pytest.mark.parametrize("controller,options", [
    ("dabsmc", dict(compensation="adaptive")),
    ("smc", dict(compensation="model", observer="pressure")),
])
def test_closed_loop_fmu_both_modes_equal_simulate(fmus, controller, options):
    res = simulate_closed_loop(controller, "ramp", duration=DURATION, **options)
    path = str(fmus("closed-loop", controller, **options))
    for mode in ("CoSimulation", "ModelExchange"):
        out = simulate_fmu(path, fmi_type=mode, stop_time=DURATION, step_size=1e-3, output_interval=1e-3)
        out = _after_events(out) if mode == "ModelExchange" else out
        assert len(out) == len(res.t), mode
        assert np.max(np.abs(out["x_p"] - _column(res, "x_p"))) <= 1e-9, mode
        for name in res.columns:  # every logged column, to 1e-12 of its range
            col = _column(res, name)
            scale = max(np.ptp(col), np.max(np.abs(col)), 1e-300)
            assert np.max(np.abs(out[name] - col)) <= 1e-12 * scale, (mode, name)


def _slave(path, name, unzipped):
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def test_controller_fmu_drives_the_plant_fmu(fmus, ramp, tmp_path):
    """A master loop of two co-simulation FMUs: plant outputs -> controller inputs -> u -> plant."""
    plant_path = str(fmus("plant"))
    ctrl_path = str(fmus("controller", "dabsmc", compensation="adaptive", reference_input=False))
    plant, pv = _slave(plant_path, "plant", extract(plant_path, tmp_path / "p"))
    ctrl, cv = _slave(ctrl_path, "controller", extract(ctrl_path, tmp_path / "c"))
    meas = [n for n in ("x_p", "v_p", "a_p", "P1", "P2") if n in cv]
    x_p, u_log = [], []
    for k in range(len(ramp.t)):
        t = k * 1e-3
        y = plant.getReal([pv[n] for n in meas])
        ctrl.setReal([cv[n] for n in meas], y)
        (u,) = ctrl.getReal([cv["u"]])
        x_p.append(plant.getReal([pv["x_p"]])[0])
        u_log.append(u)
        if k + 1 < len(ramp.t):
            plant.setReal([pv["u"]], [u])
            plant.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
            ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
    for fmu in (plant, ctrl):
        fmu.terminate()
        fmu.freeInstance()
    assert np.max(np.abs(np.array(x_p) - _column(ramp, "x_p"))) <= 1e-9
    assert np.max(np.abs(np.array(u_log) - _column(ramp, "u"))) <= 1e-9


def test_parameters_are_fmu_parameters(fmus):
    heavy = dataclasses.replace(Params.canonical(), M=2.5)
    res = simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", params=heavy, controller_params=heavy,
                               duration=DURATION)
    out = simulate_fmu(str(fmus("closed-loop", "dabsmc", compensation="adaptive")), fmi_type="CoSimulation",
                       stop_time=DURATION, step_size=1e-3, start_values={"M": 2.5, "controller.M": 2.5})
    assert np.max(np.abs(out["x_p"] - _column(res, "x_p"))) <= 1e-9
    base = simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", duration=DURATION)
    assert np.max(np.abs(out["x_p"] - _column(base, "x_p"))) > 1e-6  # the mass did change the run


def test_communication_step_must_be_a_multiple_of_dt(fmus, tmp_path):
    path = str(fmus("plant"))
    plant, _ = _slave(path, "plant", extract(path, tmp_path / "p"))
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        plant.doStep(currentCommunicationPoint=0.0, communicationStepSize=1.5e-3)
    plant.freeInstance()


def test_cli_writes_an_fmu_and_rejects_baked_parameters(run_main, tmp_path):
    rc, out, err = run_main(["export", "plant", "--format", "fmu", "--out", tmp_path / "f", "--name", "cliplant"])
    assert rc == 0, err
    assert validate_fmu(str(tmp_path / "f" / "cliplant.fmu")) == []
    rc, out, err = run_main(["export", "plant", "--format", "fmu", "--parameters", "baked", "--out", tmp_path / "g"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--format fmu" in err
    assert not (tmp_path / "g").exists()
    (tmp_path / "h").mkdir()
    (tmp_path / "h" / "plant.fmu").mkdir()  # in the way of the archive
    rc, out, err = run_main(["export", "plant", "--format", "fmu", "--out", tmp_path / "h"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "plant.fmu" in err and "folder" in err


FMI2_FUNCTIONS = """GetTypesPlatform GetVersion SetDebugLogging Instantiate FreeInstance SetupExperiment
EnterInitializationMode ExitInitializationMode Terminate Reset GetReal GetInteger GetBoolean GetString SetReal
SetInteger SetBoolean SetString GetFMUstate SetFMUstate FreeFMUstate SerializedFMUstateSize SerializeFMUstate
DeSerializeFMUstate GetDirectionalDerivative EnterEventMode NewDiscreteStates EnterContinuousTimeMode
CompletedIntegratorStep SetTime SetContinuousStates GetDerivatives GetEventIndicators GetContinuousStates
GetNominalsOfContinuousStates SetRealInputDerivatives GetRealOutputDerivatives DoStep CancelStep GetStatus
GetRealStatus GetIntegerStatus GetBooleanStatus GetStringStatus""".split()


def test_sources_compile_alone_and_export_every_fmi2_function(fmus, tmp_path):
    """An importer that builds from sources/ needs only a C99 compiler (the policy of the C export:
    -Wunused-parameter is silenced for CasADi's calling convention)."""
    import subprocess
    import zipfile

    path = fmus("closed-loop", "dabsmc", compensation="adaptive")
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp_path)
    lib = tmp_path / "built.so"
    cc = shutil.which("cc") or shutil.which("gcc")
    proc = subprocess.run([cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter",
                           "-O1", "-fPIC", "-shared", f"-I{tmp_path / 'sources'}", "-o", str(lib),
                           str(tmp_path / "sources" / f"{path.stem}.c"), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    so = ctypes.CDLL(str(lib))
    missing = [n for n in FMI2_FUNCTIONS if not hasattr(so, f"fmi2{n}")]
    assert not missing


def test_bad_value_reference_and_calculated_variable_are_errors(fmus, tmp_path):
    path = str(fmus("plant"))
    plant, vr = _slave(path, "plant", extract(path, tmp_path / "p"))
    with pytest.raises(Exception, match="fmi2GetReal failed"):
        plant.getReal([10_000])
    with pytest.raises(Exception, match="fmi2SetReal failed"):
        plant.setReal([vr["F_f"]], [1.0])  # an output is calculated
    with pytest.raises(Exception, match="fmi2SetReal failed"):
        plant.setReal([vr["M"]], [2.0])  # a fixed parameter, after initialization
    plant.setReal([vr["u"]], [1.0])  # an input may always be set
    plant.freeInstance()


@pytest.mark.slow
def test_fmpy_builds_the_binary_from_sources(fmus, tmp_path):
    """fmpy's own CMake build of sources/ (what an importer without our binary does) runs the same."""
    import zipfile

    from fmpy.build import build_platform_binary

    path = fmus("plant")
    src = tmp_path / "src"
    with zipfile.ZipFile(path) as z:
        z.extractall(src)
    shutil.rmtree(src / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(src, build_dir=tmp_path / "build")
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as z:
        for f in src.rglob("*"):
            z.write(f, f.relative_to(src).as_posix())
    runs = [simulate_fmu(str(p), fmi_type="CoSimulation", stop_time=DURATION, start_values={"u": 1.2})
            for p in (path, rebuilt)]
    assert np.max(np.abs(runs[0]["x_p"] - runs[1]["x_p"])) <= 1e-9


def test_controller_fmu_both_modes_equal_its_step_function(fmus):
    """With held measurements, both interfaces give the samples of the exported CasADi step
    (VM), iterated here in Python: u_k and the internal state at every t_k = k dt."""
    options = dict(compensation="adaptive", reference_input=False)
    export = make_export("controller", "dabsmc", None, None, params_input=True, **options)
    path = str(fmus("controller", "dabsmc", **options))
    md = read_model_description(path)
    start = {v.name: v.start for v in md.modelVariables if v.causality == "input"}
    step = export.entries["step"]
    y = np.array([float(start[e.name]) for e in step.inputs[0].elements])
    xi = export.defaults["xi0"].copy()
    g, p = export.defaults["g"], export.defaults["p"]
    n = 200
    u_ref, xi_ref = [], []
    for k in range(n + 1):
        u, xi_next, _ = step.function(y, k * 1e-3, xi, g, p)
        u_ref.append(float(u))
        xi_ref.append(xi.copy())
        xi = np.asarray(xi_next).ravel()
    names = [e.name for e in step.inputs[2].elements]
    for mode in ("CoSimulation", "ModelExchange"):
        out = simulate_fmu(path, fmi_type=mode, stop_time=n * 1e-3, step_size=1e-3, output_interval=1e-3,
                           output=["u", *names])
        out = _after_events(out) if mode == "ModelExchange" else out
        assert len(out) == n + 1, mode
        np.testing.assert_array_equal(out["u"], u_ref, err_msg=mode)
        for i, name in enumerate(names):
            np.testing.assert_array_equal(out[name], [x[i] for x in xi_ref], err_msg=f"{mode} {name}")


def test_a_non_finite_value_is_an_error_naming_the_variable(fmus, tmp_path, capfd):
    path = str(fmus("plant"))
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, tmp_path / "p"),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="nan")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["M"]], [float("nan")])
    with pytest.raises(Exception, match="fmi2ExitInitializationMode failed"):
        fmu.exitInitializationMode()
    assert "became non-finite at t = 0 s" in capfd.readouterr().out
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)  # refuses to go on
    fmu.freeInstance()


def test_fmu_state_get_and_set_rolls_back(fmus, tmp_path):
    """A master's rollback: save the state, step, restore, step again -> the same values."""
    for kind, controller, options in (("plant", None, {}), ("closed-loop", "dabsmc", {"compensation": "adaptive"})):
        path = str(fmus(kind, controller, **options))
        fmu, vr = _slave(path, kind, extract(path, tmp_path / kind))
        if kind == "plant":
            fmu.setReal([vr["u"]], [2.0])
        for k in range(50):
            fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
        saved = fmu.getFMUState()
        fmu.doStep(currentCommunicationPoint=0.05, communicationStepSize=1e-2)
        first = fmu.getReal([vr["x_p"], vr["P1"], vr["F_f"]])
        fmu.setFMUState(saved)
        fmu.doStep(currentCommunicationPoint=0.05, communicationStepSize=1e-2)
        assert fmu.getReal([vr["x_p"], vr["P1"], vr["F_f"]]) == first
        assert _can_roll_back(path)
        fmu.freeFMUState(saved)
        fmu.freeInstance()


def _can_roll_back(path):
    md = read_model_description(path)
    return md.coSimulation.canGetAndSetFMUstate and md.modelExchange.canGetAndSetFMUstate
