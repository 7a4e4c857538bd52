"""Issue 14: what a careless or hostile user found (items 1-11).

The command-line cases run a real ``pneucas`` process and check the whole contract: exit status
2, exactly one stderr line naming what is wrong, no traceback, and no output file created or
changed (the folder's listing and every file's bytes are compared before and after).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from pneucas._outputs import MARKER, OutputError, Outputs

PREFIX = "pneucas: error: "
SIM = ["simulate", "--input", "sine", "--duration", "0.01"]


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every entry under ``folder`` (hidden ones too) with its bytes (None for a folder)."""
    return {str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes()) for p in sorted(folder.rglob("*"))}


def one_error_line(rc: int, out: str, err: str, status: int = 2, prefix: str = PREFIX) -> str:
    """The message of a run that must fail with ``status`` and exactly one ``prefix...`` line."""
    assert "Traceback" not in out + err
    assert rc == status, err
    assert err.endswith("\n") and err.count("\n") == 1, f"stderr is not one line: {err!r}"
    assert err.startswith(prefix), err
    return err[len(prefix):-1]


def rejected(run_cli, args, folder: Path, *needles: str) -> str:
    """Run ``pneucas args`` in ``folder``; it must be bad input that changes nothing there."""
    before = snapshot(folder)
    message = one_error_line(*run_cli(args, cwd=folder))
    for needle in needles:
        assert needle in message, message
    assert snapshot(folder) == before
    return message


# -- 1. an output equal to another output or to an input ---------------------------------------

def test_out_and_plot_the_same_file_is_rejected(run_cli, tmp_path):
    (tmp_path / "same.csv").write_text("keep me\n")
    rejected(run_cli, SIM + ["--out", "same.csv", "--plot", "./same.csv"], tmp_path, "--plot", "same.csv", "--out")


def test_output_equal_to_the_parameter_file_is_rejected(run_cli, tmp_path):
    (tmp_path / "p.toml").write_text("[cylinder]\nM = 1.91\n")
    rejected(run_cli, SIM + ["--params", "p.toml", "--out", "p.toml"], tmp_path, "--out", "input 'p.toml'")


def test_output_through_a_symlink_to_an_input_is_rejected(run_cli, tmp_path):
    (tmp_path / "p.toml").write_text("[cylinder]\nM = 1.91\n")
    (tmp_path / "link.csv").symlink_to("p.toml")
    rejected(run_cli, SIM + ["--params", "p.toml", "--out", "link.csv"], tmp_path, "--out", "link.csv")


@pytest.mark.parametrize("args, message", [
    (SIM + ["--out", ""], "--out: empty path, expected a file name"),
    (["verify", "smc", "--json", ""], "--json: empty path, expected a file name"),
    (["tune", "spec.toml", "--out", ""], "--out: empty path, expected a file name"),
    (["export", "plant", "--out", ""], "--out: empty path, expected a folder name"),
    (["reproduce", "--out", ""], "--out: empty path, expected a folder name"),
])
def test_empty_output_path_says_so(args, message, run_cli, tmp_path):
    (tmp_path / "spec.toml").write_text(SPEC)
    assert rejected(run_cli, args, tmp_path) == message


def test_out_naming_a_folder_is_rejected(run_cli, tmp_path):
    (tmp_path / "d").mkdir()
    rejected(run_cli, SIM + ["--out", "d"], tmp_path, "--out", "'d' is a folder")


def test_outputs_helper_checks_duplicates_inputs_and_nesting(tmp_path):
    outs = Outputs(inputs=[tmp_path / "in.toml", None])
    outs.file("--a", tmp_path / "a.csv")
    (tmp_path / "alias").symlink_to(tmp_path)
    with pytest.raises(OutputError, match="--b: .* is also the output of --a"):
        outs.file("--b", tmp_path / "alias" / "a.csv")
    with pytest.raises(OutputError, match="would overwrite the input"):
        outs.file("--c", tmp_path / "in.toml")
    outs.folder("--dir", tmp_path / "exp", owner="test")
    (tmp_path / "exp").mkdir()
    with pytest.raises(OutputError, match="inside the output folder of --dir"):
        outs.file("--d", tmp_path / "exp" / "x.csv")
    with pytest.raises(ValueError, match="was not declared"):
        outs.stage(tmp_path / "other.csv", lambda p: None)


# -- 2. an output that cannot be written: nothing written, the user's path named ----------------

def test_plot_in_a_folder_that_is_a_file_writes_nothing(run_cli, tmp_path):
    (tmp_path / "afile").write_text("x\n")
    message = rejected(run_cli, SIM + ["--out", "run.csv", "--plot", "afile/fig.png"], tmp_path,
                       "--plot", "'afile'", "afile/fig.png")
    assert ".tmp" not in message


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write a read-only folder")
def test_plot_in_a_read_only_folder_writes_nothing(run_cli, tmp_path):
    (tmp_path / "ro").mkdir(mode=0o555)
    rejected(run_cli, SIM + ["--out", "run.csv", "--plot", "ro/fig.png"], tmp_path, "--plot", "not writable")


def test_plot_in_a_missing_folder_writes_nothing(run_cli, tmp_path):
    rejected(run_cli, SIM + ["--out", "run.csv", "--plot", "nowhere/fig.png"], tmp_path, "--plot", "'nowhere'",
             "does not exist")


def test_a_failing_writer_leaves_no_output_and_names_the_destination(tmp_path):
    outs = Outputs()
    a, b = outs.file("--a", tmp_path / "a.csv"), outs.file("--b", tmp_path / "b.png")
    (tmp_path / "b.png").write_text("old\n")

    def broken(path):
        path.write_text("partial")
        raise OSError(28, "No space left on device", str(path))

    with pytest.raises(OSError) as info:
        with outs:
            outs.stage(a, lambda p: p.write_text("a\n"))
            outs.stage(b, broken)
    assert info.value.filename == str(b)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.png"]
    assert (tmp_path / "b.png").read_text() == "old\n"


# -- 5. outputs get the umask-derived mode, and are written atomically ------------------------

def test_outputs_get_the_umask_mode(run_cli, tmp_path):
    old = os.umask(0o022)
    try:
        rc, out, err = run_cli(SIM + ["--out", "run.csv", "--plot", "run.png"], cwd=tmp_path)
    finally:
        os.umask(old)
    assert rc == 0, err
    for name in ("run.csv", "run.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.png"]


def test_library_writers_are_atomic_with_the_umask_mode(tmp_path):
    from pneucas import chapter4
    from pneucas.params import Params, save

    old = os.umask(0o027)
    try:
        save(Params.canonical(), tmp_path / "p.toml")
        chapter4.phase_portrait(tmp_path / "belt.png", [(0.0, 0.0)], t_end=0.5)
    finally:
        os.umask(old)
    for name in ("p.toml", "belt.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o640, name
    assert (tmp_path / "belt.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["belt.png", "p.toml"]


def test_a_failed_figure_leaves_no_file(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from pneucas import chapter4

    def fail(self, target, *args, **kwargs):  # a renderer that dies half-way through the file
        if isinstance(target, (str, os.PathLike)):
            Path(target).write_bytes(b"\x89PNG partial")
        else:
            target.write(b"\x89PNG partial")
        raise RuntimeError("renderer failed")

    monkeypatch.setattr(Figure, "savefig", fail)
    with pytest.raises(RuntimeError):
        chapter4.phase_portrait(tmp_path / "belt.png", [(0.0, 0.0)], t_end=0.5)
    assert list(tmp_path.iterdir()) == []


# -- 10. export into an existing folder ---------------------------------------------------------

def test_export_refuses_a_folder_with_the_users_files(run_cli, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "README.md").write_text("my notes\n")
    (tmp_path / "mine" / "main.c").write_text("int main(void) { return 0; }\n")
    rejected(run_cli, ["export", "plant", "--out", "mine"], tmp_path, "--out", "'mine'", "not empty", "README.md")


def test_export_replaces_an_earlier_export_without_stale_files(tmp_path):
    from pneucas.codegen import generate, make_export

    out = tmp_path / "exp"
    generate(make_export("plant", name="first"), out)
    assert (out / "first.c").is_file()
    (out / "main").write_text("a program built by make\n")  # a build product of the first export
    (out / "first.o").write_text("an object file\n")
    result = generate(make_export("plant", name="second"), out)
    assert sorted(p.name for p in out.iterdir()) == sorted(result.files + (MARKER,))
    assert not any("first" in p.name for p in out.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"]  # no temporary folder left beside it


def test_export_refuses_an_earlier_export_with_a_file_added_by_the_user(tmp_path):
    from pneucas.codegen import generate, make_export

    out = tmp_path / "exp"
    generate(make_export("plant", name="first"), out)
    (out / "notes.txt").write_text("mine\n")
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="notes.txt"):
        generate(make_export("plant", name="second"), out)
    assert snapshot(tmp_path) == before


def test_export_into_an_empty_folder_and_a_failed_export_leave_it_as_it_was(tmp_path, monkeypatch):
    from pneucas.codegen import export as export_module
    from pneucas.codegen import generate, make_export

    out = tmp_path / "exp"
    out.mkdir()
    plant = make_export("plant", name="p")

    def fail(folder, texts):
        (folder / "Makefile").write_text("partial")
        raise OSError(28, "No space left on device", str(folder / "Makefile"))

    monkeypatch.setattr(export_module, "_write_texts", fail)
    with pytest.raises(OSError):
        generate(plant, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"] and list(out.iterdir()) == []
    monkeypatch.undo()
    generate(plant, out)
    assert (out / "p.c").is_file()


# -- 11. exported C equals Python bit for bit whatever the user's CFLAGS -------------------------

def _have_cc() -> bool:
    import shutil

    from pneucas.codegen import toolchain

    try:
        toolchain.find_compiler()
    except toolchain.CompilerUnavailable:
        return False
    return shutil.which("make") is not None


@pytest.mark.skipif(not _have_cc(), reason="needs a C compiler and make")
def test_export_is_bit_identical_with_a_gnu_dialect_and_march_native(tmp_path):
    """DAB-SMC's closed loop with FMA contraction differs by 18 mm in x_p at t = 14.9 s; the
    Makefile's FP_FLAGS and, without them, the pragma of every source keep it bit-identical."""
    import subprocess

    import numpy as np

    from pneucas.codegen import generate, make_export
    from pneucas.simulate import simulate_closed_loop

    folder = tmp_path / "cl"
    generate(make_export("closed-loop", "dabsmc", compensation="adaptive"), folder)
    ref = simulate_closed_loop("dabsmc", "ramp", compensation="adaptive", backend="vm")
    user_flags = "-O2 -march=native -std=gnu99 -Werror"  # -Werror: the pragmas raise no warning
    for extra in ([], ["FP_FLAGS="]):  # the Makefile's flag, then the sources' pragma alone
        subprocess.run(["make", "-C", str(folder), "clean"], check=True, capture_output=True)
        proc = subprocess.run(["make", "-C", str(folder), f"CFLAGS={user_flags}", *extra], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        lines = subprocess.run([str(folder / "main")], capture_output=True, text=True, check=True).stdout.splitlines()
        header = lines[0].split(",")
        data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
        assert header == ["t", *ref.columns]
        for i, name in enumerate(header):
            assert np.array_equal(data[:, i], ref[name]), f"{name} differs with CFLAGS={user_flags!r} {extra}"


# -- 4. the compile cache verifies what it loads ------------------------------------------------

COMPILED = SIM[:-1] + ["0.2", "--backend", "compiled"]


def _garble(path: Path) -> None:
    """Keep the ELF header, fill the rest with ``ud2`` (x86 illegal instruction) bytes."""
    data = bytearray(path.read_bytes())
    data[4096:] = b"\x0f\x0b" * ((len(data) - 4096) // 2) + b"\x0f" * ((len(data) - 4096) % 2)
    path.write_bytes(bytes(data))


@pytest.mark.skipif(not _have_cc(), reason="needs a C compiler")
def test_a_truncated_or_garbled_cached_library_is_rebuilt(run_cli, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("PNEUCAS_CACHE_DIR", str(cache))
    rc, _, err = run_cli(COMPILED + ["--out", "first.csv"], cwd=tmp_path)
    assert rc == 0, err
    first = (tmp_path / "first.csv").read_bytes()
    (lib,) = cache.rglob("*.so")
    size = lib.stat().st_size
    for damage, name in ((lambda p: os.truncate(p, size // 3), "truncated"), (_garble, "garbled"),
                         (lambda p: p.with_name("pneucas_sim.sha256").write_text("not a digest\n"), "digest")):
        damage(lib)
        rc, out, err = run_cli(COMPILED + ["--out", f"{name}.csv"], cwd=tmp_path)
        assert rc == 0 and err == "", (name, rc, err)
        assert (tmp_path / f"{name}.csv").read_bytes() == first, name
        assert list(cache.rglob("*.so")) == [lib] and lib.stat().st_size == size, name


@pytest.mark.skipif(not _have_cc(), reason="needs a C compiler")
def test_concurrent_processes_share_a_fresh_cache(tmp_path):
    import subprocess
    import sys

    env = dict(os.environ, PNEUCAS_CACHE_DIR=str(tmp_path / "cache"))
    procs = [subprocess.Popen([sys.executable, "-m", "pneucas.cli", *COMPILED, "--out", f"run{i}.csv"], cwd=tmp_path,
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(3)]
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0 and err == "", err
    runs = {(tmp_path / f"run{i}.csv").read_bytes() for i in range(3)}
    assert len(runs) == 1
    assert len(list((tmp_path / "cache").rglob("*.so"))) == 1


# -- 3. tune --draws checked when parsed -----------------------------------------------------------

SPEC = """\
controller = "backstepping"
compensation = "model"
base_gains = "hand"
horizon = 0.01
[tune]
k1 = [5.0, 1000.0]
[solver]
max_iter = 1
"""


@pytest.mark.parametrize("draws, needle", [("-5", "'-5'"), ("many", "'many'")])
def test_tune_rejects_bad_draws_before_tuning(draws, needle, run_cli, tmp_path):
    (tmp_path / "spec.toml").write_text(SPEC)
    rejected(run_cli, ["tune", "spec.toml", "--out", "g.toml", "--report", "rep", "--draws", draws], tmp_path,
             "--draws", needle)


def test_tune_draws_without_report_is_rejected(run_cli, tmp_path):
    (tmp_path / "spec.toml").write_text(SPEC)
    rejected(run_cli, ["tune", "spec.toml", "--out", "g.toml", "--draws", "5"], tmp_path, "--draws needs --report")


def test_zero_draws_mean_nominal_plant_cases_only(tmp_path):
    """``--draws 0`` is accepted on purpose: the report keeps its nominal-plant held-out cases."""
    from pneucas.tuning.report import held_out
    from pneucas.tuning.spec import load_spec

    (tmp_path / "spec.toml").write_text(SPEC)
    spec = load_spec(tmp_path / "spec.toml")
    cases = [row["case"] for row in held_out(spec, {"start": spec.base}, draws=0, duration=1.5)]
    assert cases[:2] == ["dsine, nominal plant (held out)", "ramp, nominal plant (tuned on)"]
    assert not [c for c in cases if "parameter draws" in c]
    with_draws = [row["case"] for row in held_out(spec, {"start": spec.base}, draws=2, duration=1.5)]
    assert with_draws[:len(cases)] == cases and with_draws[len(cases):] == ["ramp, 2 parameter draws (held out): medians"]


# -- 6. runs too long to hold in memory, and the sub-step cap --------------------------------------

@pytest.mark.parametrize("flags, needles", [
    (["--dt", "1e-6"], ["--dt", "1e-06", "2e+07 steps", "limit of 200000"]),
    (["--dt", "1e-300"], ["--dt", "1e-300", "limit of 200000"]),
    (["--dt", "1e-320"], ["--dt", "inf steps", "limit of 200000"]),
    (["--substeps", "100000000"], ["--substeps", "from 1 to 64", "'100000000'"]),
    (["--duration", "0.0005"], ["--duration", "shorter than one step dt = 0.001"]),
])
def test_too_many_steps_are_rejected_naming_the_flag_and_the_limit(flags, needles, run_cli, tmp_path):
    rejected(run_cli, ["simulate", "--input", "sine", *flags, "--out", "run.csv"], tmp_path, *needles)


def test_the_step_limits_hold_in_the_library():
    from pneucas.integrate import MAX_SUBSTEPS
    from pneucas.simulate import MAX_STEPS, simulate_open_loop, step_count

    assert step_count(20.0, 20.0 / MAX_STEPS) == MAX_STEPS
    with pytest.raises(ValueError, match="dt: .* more than the limit"):
        step_count(20.0, 20.0 / (MAX_STEPS + 1))
    with pytest.raises(ValueError, match=f"substeps: expected an integer from 1 to {MAX_SUBSTEPS}"):
        simulate_open_loop("sine", duration=0.001, substeps=MAX_SUBSTEPS + 1)


def test_export_duration_shorter_than_dt_is_rejected(run_cli, tmp_path):
    rejected(run_cli, ["export", "plant", "--duration", "1e-4", "--out", "exp"], tmp_path,
             "--duration", "shorter than one step dt = 0.001", "main.c")


# -- 8. messages ---------------------------------------------------------------------------------

def test_closed_loop_failure_hint_fits_closed_loops_and_prints_plain_numbers(run_cli, tmp_path):
    """A closed loop that fails while it runs: DAB-SMC whose sigma0_hat adaptation gain gamma0 is
    1e-300 (its rate overflows; the plant's step is stable: issue 20 plans it, so the old
    --dt 0.02 case now runs)."""
    hand = Path(__file__).resolve().parents[1] / "pneucas" / "data" / "gains" / "dabsmc_hand.toml"
    text = "\n".join("gamma0 = 1e-300" if line.startswith("gamma0 =") else line
                     for line in hand.read_text(encoding="utf-8").splitlines())
    (tmp_path / "g.toml").write_text(text + "\n", encoding="utf-8")
    rc, out, err = run_cli(["simulate", "--controller", "dabsmc", "--compensation", "adaptive", "--trajectory", "ramp",
                            "--duration", "1", "--gains", "g.toml", "--out", "run.csv"], cwd=tmp_path)
    message = one_error_line(rc, out, err, status=1, prefix="pneucas: simulation failed: ")
    assert "became " in message and "np.float64" not in message and "substeps" not in message, message
    assert "reduce dt" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.toml"]


def test_open_loop_failure_hint_still_offers_substeps():
    import numpy as np

    from pneucas.result import SimulationError
    from pneucas.simulate import check_trajectory

    X = np.ones((6, 3))
    X[1, 2] = np.float64(-np.inf)
    with pytest.raises(SimulationError) as info:
        check_trajectory(np.array([0.0, 0.1, 0.2]), X)
    assert str(info.value) == ("P1 became -inf at t = 0.2 s (step 2): the integration left the physical domain; "
                               "reduce dt or raise substeps")


def test_parameter_error_names_the_file(run_cli, tmp_path):
    (tmp_path / "bad.toml").write_text("[cylinder]\nM = nan\n")
    message = rejected(run_cli, SIM + ["--params", "bad.toml", "--out", "run.csv"], tmp_path)
    assert message == "bad.toml: cylinder.M: must be finite, got nan"


@pytest.mark.parametrize("options, message", [
    ("tol = 1e-6\nno_such_option = 1\nmu_strategy = 'adaptive'",
     "solver.ipopt.no_such_option: IPOPT has no such option"),
    ("tol = -1.0\nacceptable_iter = 3", "solver.ipopt.tol: IPOPT rejects -1.0 (\"-1\" is not a valid setting for Option: tol)"),
    ("acceptable_iter = 3.5", "solver.ipopt.acceptable_iter: IPOPT takes an integer, got 3.5"),  # item 9
    ("mu_strategy = 3", "solver.ipopt.mu_strategy: IPOPT takes a string, got 3"),
    ("tol = true", "solver.ipopt.tol: IPOPT takes a real number, got True"),
])
def test_ipopt_option_errors_name_only_the_offending_option(options, message, tmp_path, capfd):
    from pneucas.tuning.spec import SpecError, load_spec

    path = tmp_path / "spec.toml"
    path.write_text(SPEC + "[solver.ipopt]\n" + options + "\n")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert str(info.value) == f"{path}: {message}"
    assert capfd.readouterr().out == ""  # IPOPT's option documentation does not reach the terminal


def test_valid_ipopt_options_pass(tmp_path):
    from pneucas.tuning.spec import load_spec

    path = tmp_path / "spec.toml"
    path.write_text(SPEC + "[solver.ipopt]\ntol = 1e-6\nacceptable_iter = 3\nmu_strategy = 'adaptive'\n")
    assert load_spec(path).ipopt == {"tol": 1e-6, "acceptable_iter": 3, "mu_strategy": "adaptive"}


# -- 9. accepted but wrong -----------------------------------------------------------------------

DABSMC = (Path(__file__).resolve().parents[1] / "pneucas" / "data" / "gains" / "dabsmc_thesis.toml").read_text()


@pytest.mark.parametrize("edit, message", [
    ("[initial]\nsigma0_hat = -5.0\n", "initial.sigma0_hat: must be > 0, got -5.0"),
    ("[initial]\nsigma0_hat = 0.0\n", "initial.sigma0_hat: must be > 0, got 0.0"),
    ("[initial]\nsigma1_hat = -1.0\n", "initial.sigma1_hat: must be >= 0, got -1.0"),
    ("[initial]\nsigma12_hat = -0.5\n", "initial.sigma12_hat: must be >= 0, got -0.5"),
])
def test_negative_initial_friction_estimates_are_rejected(edit, message, tmp_path):
    from pneucas.gains import GainError, load_gains

    path = tmp_path / "g.toml"
    path.write_text(DABSMC + edit)
    with pytest.raises(GainError) as info:
        load_gains(path)
    assert str(info.value) == f"{path}: {message}"


def test_zero_damping_estimates_are_allowed(tmp_path):
    from pneucas.gains import load_gains

    path = tmp_path / "g.toml"
    path.write_text(DABSMC + "[initial]\nsigma1_hat = 0.0\nsigma12_hat = 0.0\n")
    assert load_gains(path).initial == {"sigma1_hat": 0.0, "sigma12_hat": 0.0}


def test_non_string_label_and_names_are_rejected(run_cli, tmp_path):
    from pneucas.gains import GainError, load_gains
    from pneucas.tuning.spec import SpecError, load_spec

    (tmp_path / "g.toml").write_text("\n".join("label = 3" if line.startswith("label =") else line
                                               for line in DABSMC.splitlines()) + "\n")
    rejected(run_cli, ["simulate", "--controller", "dabsmc", "--trajectory", "ramp", "--gains", "g.toml",
                       "--out", "run.csv"], tmp_path, "g.toml: label: must be a string, got int 3")
    (tmp_path / "c.toml").write_text(DABSMC.replace('controller = "dabsmc"', "controller = 7"))
    with pytest.raises(GainError, match="controller: must be a string, got 7"):
        load_gains(tmp_path / "c.toml")
    (tmp_path / "spec.toml").write_text(SPEC + "[[scenarios]]\nname = 4\n")
    with pytest.raises(SpecError, match=r"scenarios\[0\]\.name: must be a string, got 4"):
        load_spec(tmp_path / "spec.toml")


# -- 7. Ctrl-C: during the imports, and in reproduce's worker pool --------------------------------

ENTRY = "import sys; from pneucas.__main__ import main; sys.exit(main())"  # what the console script runs
READY = ("import signal, sys; from pneucas import __main__ as m; signal.signal(signal.SIGINT, m._on_sigint); "
         "print('ready', flush=True); sys.exit(m.main())")  # the handler is in place before "ready"


@pytest.mark.parametrize("delay", [0.05, 0.1, 0.2])
def test_ctrl_c_during_the_imports_exits_130_with_one_line(delay, tmp_path):
    """The console script's code, printing "ready" just before ``main()`` imports CasADi, NumPy
    and matplotlib (>= 0.3 s): the interrupt lands in those imports.  The old entry point,
    ``pneucas.cli:main``, imported them before any handler and died with a traceback (-2); an
    interrupt inside NumPy's C import came out as ``ImportError`` (about 1 run in 20 here)."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import _default_sigint

    proc = subprocess.Popen([sys.executable, "-c", READY, *SIM, "--out", "run.csv"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    assert proc.stdout.readline() == "ready\n"
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert (proc.returncode, out, err) == (130, "", "pneucas: interrupted\n")
    assert list(tmp_path.iterdir()) == []


def _sleep(seconds):
    import time

    time.sleep(seconds)
    return seconds


def test_worker_pool_stops_its_workers_when_interrupted():
    import concurrent.futures as cf
    import time

    from pneucas._pool import worker_pool

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        with worker_pool(2) as pool:
            futures = [pool.submit(_sleep, 30.0) for _ in range(6)]
            cf.wait(futures, timeout=0.5)
            workers = list(pool._processes.values())
            raise KeyboardInterrupt
    assert time.perf_counter() - t0 < 10.0
    assert workers and not any(w.is_alive() for w in workers)
    with worker_pool(2) as pool:  # a normal exit waits for the results
        assert sorted(pool.map(_sleep, [0.01, 0.02])) == [0.01, 0.02]


def test_reproduce_stops_within_seconds_of_ctrl_c(tmp_path):
    """SIGINT to the process group, as the terminal sends it: the workers stop too (was 11 s)."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import _default_sigint

    proc = subprocess.Popen([sys.executable, "-c", ENTRY, "reproduce", "--out", "rep"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_default_sigint)
    while not (line := proc.stdout.readline()).startswith("reproduce: "):  # until the pool is starting
        assert line, "reproduce ended before starting its pool"
    time.sleep(1.0)
    t0 = time.perf_counter()
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    stopped = time.perf_counter() - t0
    assert (proc.returncode, err) == (130, "pneucas: interrupted\n")
    assert stopped < 3.0, f"took {stopped:.1f} s to stop"
