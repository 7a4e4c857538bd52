"""Generated C (``pneucas export``) and the compiled simulation backend, tested in C as well as Python.

* Every exported folder builds with ``make`` under ``-std=c99 -pedantic -Wall -Wextra -Werror``
  (the Makefile silences only ``-Wunused-parameter``, only for CasADi's files: CasADi's calling
  convention passes work arrays a function may not use).
* The example ``main.c`` of a controller export (controller + simulated plant), of a closed-loop
  export and of a plant export (replaying the closed loop's voltages) print the same numbers as
  the Python simulation (CasADi VM) over the full 20 s ramp, to 1e-12 of each column's range —
  in practice to the last bit — for every controller.
* No heap and no mutable static data in the generated code (object files have no writable data
  symbols); valgrind memcheck (when installed) and an ASan/UBSan build report nothing; two
  instances interleaved in one process (``tests/c/two_instances.c``) do not interfere.
* The compiled backend of ``simulate`` equals the VM; the compile cache is keyed by source,
  compiler and flags and lives outside the source tree; without a compiler the VM is used with
  one notice.
* The plant's performance fixes change nothing: the spool never becomes subnormal, and the
  nozzle is evaluated once per chamber and stage.

The compile cache of this module is a temporary folder (``PNEUCAS_CACHE_DIR``).
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from pneucas import Params
from pneucas.codegen import build, generate, make_export, op_counts
from pneucas.codegen import toolchain
from pneucas.simulate import simulate_closed_loop, simulate_open_loop
from compiler import needs_cc

HERE = Path(__file__).parent
STRICT = "-O2 -Werror"  # the Makefile adds -std=c99 -pedantic -Wall -Wextra
CONTROLLERS = {"smc": "none", "cascade": "model", "backstepping": "model", "dabsmc": "adaptive"}
TOL = 1e-12



pytestmark = pytest.mark.usefixtures("private_cache")  # a compile cache of its own (conftest)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``get(key, kind, controller, **options) -> folder``: each export generated and built once."""
    done = {}

    def get(key, kind, controller=None, name=None, **options):
        if key not in done:
            folder = tmp_path_factory.mktemp(key)
            generate(make_export(kind, controller, name=name, **options), folder)
            build(folder, cflags=STRICT)
            done[key] = folder
        return done[key]

    return get


@pytest.fixture(scope="module")
def python_run():
    """``get(controller, compensation, observer, duration)``: the VM simulation, computed once."""
    done = {}

    def get(controller, compensation, observer="none", duration=20.0):
        key = (controller, compensation, observer, duration)
        if key not in done:
            done[key] = simulate_closed_loop(controller, "ramp", compensation=compensation, observer=observer,
                                             duration=duration, backend="vm")
        return done[key]

    return get


def run_main(folder, *args):
    proc = subprocess.run([str(folder / "main"), *map(str, args)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    return lines[0].split(","), np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def assert_columns_match(header, data, res, skip=()):
    """Every column of a C run equals the Python result to TOL of the column's largest value."""
    assert data.shape[0] == res.t.size
    for i, name in enumerate(header):
        if name in skip:
            continue
        ref = res[name]
        scale = max(np.max(np.abs(ref)), 1e-300)
        err = np.max(np.abs(data[:, i] - ref)) / scale
        assert err <= TOL, f"{name}: largest difference {err:.3g} of the column's range"


# -- the examples against Python -----------------------------------------------------------------

@needs_cc
@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_controller_example_matches_python_over_the_full_ramp(controller, exported, python_run):
    comp = CONTROLLERS[controller]
    folder = exported(f"ctl_{controller}", "controller", controller, compensation=comp)
    header, data = run_main(folder)
    assert header[:9] == ["t", "x_v", "P1", "P2", "v_p", "x_p", "z", "F_f", "u"]  # SPEC §4
    assert data[-1, 0] == 20.0
    assert_columns_match(header, data, python_run(controller, comp))


@needs_cc
def test_closed_loop_example_matches_python_with_observer_and_parameter_inputs(exported, python_run):
    folder = exported("cl_dabsmc", "closed-loop", "dabsmc", compensation="adaptive", observer="pressure",
                      params_input=True)
    header, data = run_main(folder)
    res = python_run("dabsmc", "adaptive", "pressure")
    assert header == ["t", *res.columns]
    assert_columns_match(header, data, res)


@needs_cc
def test_controller_with_reference_in_c_and_gains_as_inputs(exported, python_run):
    folder = exported("ctl_bs_time", "controller", "backstepping", compensation="model", observer="pressure",
                      reference_input=False, params_input=True)
    header, data = run_main(folder, 5)
    assert_columns_match(header, data, python_run("backstepping", "model", "pressure", duration=5.0))


@needs_cc
def test_plant_example_replays_the_closed_loop_ramp(exported, python_run, tmp_path):
    res = python_run("dabsmc", "adaptive")
    res.to_csv(tmp_path / "ramp.csv")
    folder = exported("plant", "plant")
    header, data = run_main(folder, "--replay", tmp_path / "ramp.csv")
    assert header == ["t", "x_v", "P1", "P2", "v_p", "x_p", "z", "F_f", "u"]
    assert_columns_match(header, data, res)


@needs_cc
def test_plant_example_open_loop_with_step_input_matches_the_vm(exported):
    folder = exported("plant_h", "plant", params_input=True, step_input=True)
    header, data = run_main(folder, 0.5)
    step = make_export("plant", params_input=True, step_input=True).entries["step"].function
    p = Params.canonical().vector()
    x = Params.canonical().initial_state()
    for k in range(data.shape[0]):
        np.testing.assert_array_equal(data[k, 1:7], x, err_msg=f"row {k}")
        u = 1.2 * math.sin(2.0 * math.pi * (k * 1e-3))
        x = np.asarray(step(x, u, p, 1e-3)).ravel()


# -- C-level properties ------------------------------------------------------------------------------

@needs_cc
def test_two_interleaved_instances_do_not_interfere(exported):
    folder = exported("ctl_two", "controller", "dabsmc", name="ctl", compensation="adaptive", params_input=True)
    exe = folder / "two_instances"
    objs = [str(folder / f) for f in ("ctl.o", "ctl_casadi.o", "ctl_example.o", "ctl_example_casadi.o")]
    cc = list(toolchain.find_compiler().command)
    subprocess.run([*cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-I", str(folder), "-o",
                    str(exe), str(HERE / "c" / "two_instances.c"), *objs, "-lm"], check=True)
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@needs_cc
def test_generated_code_has_no_heap_and_no_mutable_static_data(exported):
    folders = [exported("ctl_dabsmc", "controller", "dabsmc", compensation="adaptive"),
               exported("cl_dabsmc", "closed-loop", "dabsmc", compensation="adaptive", observer="pressure",
                        params_input=True),
               exported("plant", "plant")]
    nm = shutil.which("nm")
    for folder in folders:
        for src in folder.glob("*.c"):
            if src.name == "main.c":
                continue
            text = src.read_text()
            for word in ("malloc", "calloc", "realloc", "free("):
                assert word not in text, f"{src.name} uses {word}"
            for line in text.splitlines():
                if line.startswith("static ") and "(" not in line:
                    assert line.startswith("static const "), f"{src.name}: mutable static data: {line}"
            if nm:
                obj = src.with_suffix(".o")
                symbols = subprocess.run([nm, "--defined-only", str(obj)], capture_output=True, text=True,
                                         check=True).stdout.splitlines()
                writable = [s for s in symbols if s.split()[1] in "bBdDcCgGsS"]
                assert writable == [], f"{obj.name} has writable data: {writable}"


@needs_cc
def test_memcheck_and_sanitizers_report_nothing(exported, tmp_path):
    folder = exported("ctl_dabsmc", "controller", "dabsmc", compensation="adaptive")
    if shutil.which("valgrind"):
        for exe_args in ([folder / "main", "0.2"], [exported("plant", "plant") / "main", "0.2"]):
            proc = subprocess.run(["valgrind", "--error-exitcode=99", "--leak-check=full", "-q", *map(str, exe_args)],
                                  capture_output=True, text=True, timeout=300)
            assert proc.returncode == 0, proc.stderr[-2000:]
    # ASan + UBSan build of a copy of the closed-loop export (any finding aborts with status != 0)
    copy = tmp_path / "asan"
    shutil.copytree(exported("cl_dabsmc", "closed-loop", "dabsmc", compensation="adaptive", observer="pressure",
                             params_input=True), copy)
    san = "-fsanitize=address,undefined -fno-sanitize-recover=all"
    proc = subprocess.run(["make", "-C", str(copy), "clean", "all", f"CFLAGS=-O1 -g {san}", f"LDFLAGS={san}"],
                          capture_output=True, text=True)
    if proc.returncode != 0 and "sanitize" in proc.stderr:
        pytest.skip(f"the compiler cannot build with sanitizers: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(copy / "main"), "0.5"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "runtime error" not in run.stderr, run.stderr[-2000:]


@needs_cc
def test_header_documents_every_argument_with_size_and_units(exported):
    export = make_export("controller", "dabsmc", compensation="adaptive")
    header = (exported("ctl_dabsmc", "controller", "dabsmc", compensation="adaptive") / "dabsmc_controller.h").read_text()
    entry = export.entries["step"]
    assert "int dabsmc_controller_step(const casadi_real *y, const casadi_real *ref, const casadi_real *xi," in header
    for arg in entry.args:
        assert f" * {arg.name} [{'out' if arg.output else 'in'}, {arg.size}]:" in header, arg.name
        for i, e in enumerate(arg.elements):
            line = next((ln for ln in header.splitlines() if ln.startswith(f" *   {arg.name}[{i}]  ")), "")
            assert e.name in line and (e.unit or "-") in line, (arg.name, e)
    assert [e.name for e in entry.args[0].elements] == ["x_p", "v_p", "P1", "P2"]  # only what the law uses
    manifest = json.loads((exported("ctl_dabsmc", "controller", "dabsmc", compensation="adaptive") / "manifest.json").read_text())
    assert manifest["configuration"]["compensation"] == "adaptive" and "dabsmc_controller.c" in manifest["files"]


@needs_cc
def test_export_command_then_make_as_a_user_would(run_cli, tmp_path):
    rc, out, err = run_cli(["export", "controller", "--controller", "dabsmc", "--out", tmp_path / "ctl"])
    assert rc == 0, err
    proc = subprocess.run(["make", "-C", str(tmp_path / "ctl")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    header, data = run_main(tmp_path / "ctl", 0.01)
    assert data.shape == (11, len(header))


@pytest.mark.parametrize("args, message", [
    (["export", "controller", "--out", "{d}/x"], "needs --controller"),
    (["export", "plant", "--controller", "smc", "--out", "{d}/x"], "--controller does not apply to export plant"),
    (["export", "plant", "--reference", "time", "--out", "{d}/x"], "--reference does not apply"),
    (["export", "closed-loop", "--controller", "dabsmc", "--compensation", "model", "--out", "{d}/x"],
     "'model' is not available for dabsmc"),
    (["export", "controller", "--controller", "pid", "--out", "{d}/x"], "--controller"),
    (["export", "controller", "--controller", "smc", "--name", "my-ctl", "--out", "{d}/x"], "not a C identifier"),
    (["export", "controller", "--controller", "smc", "--gains", "{d}/missing.toml", "--out", "{d}/x"],
     "cannot read gain file"),
    (["export", "controller", "--controller", "smc", "--gains", "{d}/dabsmc.toml", "--out", "{d}/x"],
     "not for 'smc'"),
    (["export", "plant", "--out", "{d}/file.txt"], "is a file"),
    (["export", "plant", "--out", "{d}/no/such/dir"], "does not exist"),
    (["export", "plant", "--dt", "0", "--out", "{d}/x"], "--dt"),
])
def test_export_bad_input_is_one_line_and_exit_2(args, message, run_main, tmp_path):
    (tmp_path / "file.txt").write_text("")
    (tmp_path / "dabsmc.toml").write_text('controller = "dabsmc"\n[gains]\nk1 = 1\nk2 = 1\nk3 = 1\nGamma1 = 1\n'
                                          'Gamma2 = 1\nGamma3 = 1\neta = 1\ngamma0 = 1\ngamma1 = 1\ngamma12 = 1\n')
    rc, out, err = run_main([a.replace("{d}", str(tmp_path)) for a in args])
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pneucas: error: ") and message in err, err
    assert not (tmp_path / "x").exists()


# -- the compiled simulation backend ----------------------------------------------------------------

def _assert_same(a, b):
    assert a.columns == b.columns
    np.testing.assert_array_equal(a.t, b.t)
    scale = np.maximum(np.max(np.abs(a.data), axis=0), 1e-300)
    assert np.all(np.max(np.abs(a.data - b.data), axis=0) <= TOL * scale)


@needs_cc
def test_compiled_backend_equals_the_vm():
    _assert_same(simulate_open_loop("dsine", backend="vm"), simulate_open_loop("dsine", backend="compiled"))
    kw = dict(controller="dabsmc", compensation="adaptive", duration=2.0, params=Params.canonical().replace(M=2.2))
    _assert_same(simulate_closed_loop(**kw, backend="vm"), simulate_closed_loop(**kw, backend="compiled"))


@needs_cc
def test_backend_from_environment_and_cli(monkeypatch, run_main, tmp_path):
    from pneucas.codegen import resolve_backend

    monkeypatch.setenv("PNEUCAS_BACKEND", "compiled")
    assert resolve_backend(None) == "compiled"
    monkeypatch.setenv("PNEUCAS_BACKEND", "gpu")
    with pytest.raises(ValueError, match="PNEUCAS_BACKEND"):
        resolve_backend(None)
    monkeypatch.delenv("PNEUCAS_BACKEND")
    rc, out, err = run_main(["simulate", "--input", "sine", "--duration", "0.05", "--backend", "compiled",
                             "--out", tmp_path / "run.csv"])
    assert rc == 0, err
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1)[:, 1:7],
                                  simulate_open_loop("sine", duration=0.05).data[:, :6])


@needs_cc
def test_compile_cache_is_keyed_by_source_and_flags_and_outside_the_tree(tmp_path, monkeypatch):
    monkeypatch.setenv("PNEUCAS_CACHE_DIR", str(tmp_path / "c"))
    src = "double pneucas_cache_probe(double x) { return 2 * x; }\n"
    lib = toolchain.shared_library(src, "probe")
    assert lib.is_file() and (tmp_path / "c") in lib.parents
    stamp = lib.stat().st_mtime_ns
    assert toolchain.shared_library(src, "probe") == lib and lib.stat().st_mtime_ns == stamp  # reused, not rebuilt
    assert toolchain.shared_library(src.replace("2 *", "3 *"), "probe") != lib  # new source: rebuilt
    assert toolchain.shared_library(src, "probe", toolchain.SHARED_FLAGS + ("-O1",)) != lib  # new flags: rebuilt
    repo = Path(__file__).resolve().parents[1]
    monkeypatch.delenv("PNEUCAS_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert toolchain.cache_dir() == tmp_path / "xdg" / "pneucas"
    assert repo not in toolchain.cache_dir().parents and Path.cwd() not in toolchain.cache_dir().parents


def test_without_a_compiler_the_vm_runs_with_one_notice(monkeypatch, caplog):
    monkeypatch.setenv("CC", str(Path("/nonexistent") / "cc"))
    monkeypatch.setattr(toolchain, "_notified", False)
    toolchain.find_compiler.cache_clear()
    try:
        with caplog.at_level(logging.WARNING, logger="pneucas.codegen"):
            a = simulate_open_loop("sine", duration=0.05, backend="compiled")
            simulate_open_loop("sine", duration=0.05, backend="compiled")
    finally:
        toolchain.find_compiler.cache_clear()
    notices = [r for r in caplog.records if r.name == "pneucas.codegen"]
    assert len(notices) == 1 and "\n" not in notices[0].getMessage()
    assert "using the CasADi VM" in notices[0].getMessage()
    _assert_same(a, simulate_open_loop("sine", duration=0.05, backend="vm"))


# -- the plant's performance fixes change nothing ---------------------------------------------------

def _open_loop_states(plant_f, duration=20.0):
    from pneucas.inputs import open_loop_input
    from pneucas.integrate import horizon, rk4_step

    x, t, p = ca.SX.sym("x", 6), ca.SX.sym("t"), ca.SX.sym("p", len(Params.names()))
    rhs = ca.Function("rhs", [x, t, p], [plant_f(x, open_loop_input("dsine", t), p)], ["x", "t", "p"], ["xdot"])
    n = int(round(duration / 1e-3))
    P = Params.canonical()
    X = np.asarray(horizon(rk4_step(rhs, 1e-3), n)(P.initial_state(), np.arange(n)[None, :] * 1e-3, P.vector()))
    return X


def test_spool_never_becomes_subnormal_and_results_do_not_change(monkeypatch):
    from pneucas.params import symbolic
    from pneucas.plant import model, valve

    tiny = np.finfo(float).tiny
    res = simulate_open_loop("dsine")  # the spool decays inside the deadband from ~5 s on
    X = res.data[:, :6]
    assert not np.any((X != 0) & (np.abs(X) < tiny))
    monkeypatch.setattr(valve, "SPOOL_AT_REST", 0.0)  # the plant without the fix
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u")
    p, ns = symbolic()
    f_old = ca.Function("f", [x, u, p], [ca.vertcat(*model.equations(x, u, ns, "lugre")["xdot"])])
    X_old = _open_loop_states(f_old).T
    assert np.sum((X_old != 0) & (np.abs(X_old) < tiny)) > 1000  # it did go subnormal
    scale = np.max(np.abs(X_old), axis=0)
    assert np.all(np.max(np.abs(X[1:] - X_old), axis=0) <= TOL * scale)


def test_nozzle_is_evaluated_once_per_chamber_and_stage():
    ops = op_counts(make_export("plant").entries["step"].function)
    # 4 RK4 stages x 2 chambers x one nozzle (two powers and one square root each)
    assert ops.get("OP_POW", 0) + ops.get("OP_CONSTPOW", 0) == 16
    assert ops["OP_SQRT"] == 8




def test_plant_step_is_evaluated_stage_by_stage_with_the_same_values():
    """The exported step evaluates its RK4 stages one after the other (the speed-up of issue 20:
    the powers of stage j + 1 come after all of stage j, not interleaved state by state) and
    returns, bit for bit, what the step sorted from x_next alone returns: over 3000 random states
    with either spool direction, choked and subsonic nozzles, both end stops and the deadband."""
    f = make_export("plant").entries["step"].function
    inner = [g for g in f.find_functions() if g.name() == "plant_step_stages"][0]
    ids = [inner.instruction_id(k) for k in range(inner.n_instructions())]
    outputs = [(k, inner.instruction_output(k)[0]) for k, op in enumerate(ids) if op == ca.OP_OUTPUT]
    powers = [k for k, op in enumerate(ids) if op in (ca.OP_POW, ca.OP_CONSTPOW)]
    stage_done = [max(k for k, j in outputs if j == stage) for stage in range(4)]
    # two chambers x two powers per stage, and none of a later stage before a stage is complete
    assert [sum(k < done for k in powers) for done in stage_done] == [4, 8, 12, 16]
    plain = ca.Function("plain", inner.sx_in(), [inner.call(inner.sx_in())[-1]], {"cse": True})
    assert op_counts(plain) == op_counts(f)
    rng = np.random.default_rng(20)
    n = 3000
    X = np.column_stack([rng.uniform(-1.5e-3, 1.5e-3, n), rng.uniform(0.9e5, 5.2e5, n), rng.uniform(0.9e5, 5.2e5, n),
                         rng.uniform(-2, 2, n), rng.uniform(-0.27, 0.27, n), rng.uniform(-2e-3, 2e-3, n)])
    U = rng.uniform(-6, 6, n)
    a = np.asarray(f.map(n)(X.T, U)).T
    b = np.asarray(plain.map(n)(X.T, U)).T
    assert np.all(np.isfinite(a)) and np.array_equal(a, b)



def test_by_stage_returns_the_last_output_whole_with_or_without_stages():
    """functions._by_stage keeps the last output as a whole vector, also for a step built without
    stages (one output): f(x) = (x + 1, 2 x) gives 2 x; g(x) = 3 x gives 3 x."""
    from pneucas.codegen.functions import _by_stage

    x = ca.SX.sym("x", 3)
    v = np.array([1.0, -2.0, 0.5])
    two = _by_stage(ca.Function("f", [x], [x + 1, 2 * x], ["x"], ["k1", "x_next"]), "two")
    three = _by_stage(ca.Function("g", [x], [3 * x], ["x"], ["x_next"]), "three")
    assert two.name_out() == three.name_out() == ["x_next"]
    assert np.array_equal(np.asarray(two(v)).ravel(), [2.0, -4.0, 1.0])
    assert np.array_equal(np.asarray(three(v)).ravel(), [3.0, -6.0, 1.5])


QUIET_DRIVER = r"""
#include <fenv.h>
#include <math.h>
#include <stdio.h>
#include "mm.h"
int main(void) {
  static const double v[][2] = {{1.0, NAN}, {NAN, 1.0}, {NAN, NAN}, {2.0, 1.0}, {-0.0, 0.0}};
  casadi_real w[8], r[2];
  casadi_int iw[8];
  int i, invalid = 0;
  for (i = 0; i < 5; ++i) {
    const casadi_real *arg[2] = {v[i], v[i] + 1};
    casadi_real *res[2] = {r, r + 1};
    feclearexcept(FE_ALL_EXCEPT);
    if (mm(arg, res, iw, w, 0)) return 1;
    invalid += fetestexcept(FE_INVALID) != 0;
    printf("%.17g %.17g\n", r[0], r[1]);
  }
  printf("invalid=%d\n", invalid);
  return 0;
}
"""


@needs_cc
def test_inlined_fmax_fmin_compare_quietly(tmp_path):
    """The inlined fmax/fmin use C99's quiet comparisons (isgreaterequal, islessequal, isnan):
    a NaN argument raises no FE_INVALID, which is what lets gcc merge the two tests of each call
    under its default -ftrapping-math (the values, NaN rules and ties are tests/test_power.py's).
    Built with -O0 so that the flag test sees every comparison as written."""
    from pneucas.codegen.csource import casadi_sources

    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    c_text, h_text = casadi_sources([ca.Function("mm", [x, y], [ca.fmax(x, y), ca.fmin(x, y)])], "mm")
    (tmp_path / "mm.c").write_text(c_text)
    (tmp_path / "mm.h").write_text(h_text)
    (tmp_path / "driver.c").write_text(QUIET_DRIVER)
    exe = tmp_path / "driver"
    subprocess.run([*toolchain.find_compiler().command, "-O0", "-std=c99", "-o", str(exe), str(tmp_path / "driver.c"),
                    str(tmp_path / "mm.c"), "-lm"], check=True, capture_output=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split("\n")
    # fmax, fmin of (1, NaN), (NaN, 1), (NaN, NaN), (2, 1), (-0., 0.): NaN ignored, ties give the first
    assert lines[:5] == ["1 1", "1 1", "nan nan", "2 1", "-0 -0"]
    assert lines[5] == "invalid=0"


def test_reproduce_takes_a_backend_through_the_environment(monkeypatch, tmp_path):
    from pneucas.cli import _parser

    monkeypatch.chdir(tmp_path)  # --out x is created where the command runs: never in the checkout

    args = _parser().parse_args(["reproduce", "--out", "x", "--backend", "compiled"])
    assert args.backend == "compiled"
    calls = []
    monkeypatch.setattr("pneucas.reproduce.reproduce", lambda out, progress: calls.append(out))
    monkeypatch.setenv("PNEUCAS_BACKEND", "vm")  # restored (to unset) after the test
    args.run(args)  # reproduce's worker processes inherit the environment
    import os

    assert calls and os.environ["PNEUCAS_BACKEND"] == "compiled"
