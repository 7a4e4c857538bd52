"""Command-line paths that had no test: each through a real ``pneucas`` process, values checked.

``tune --report --draws`` (so ``tuning/report.py`` runs), a successful ``verify --json``,
``simulate --observer``, ``export --parameters inputs --step input`` and ``export --observer``
(built with make and run), a run that fails (exit 1), and Ctrl-C (exit 130; during tuning,
exit 1 with "no gains written").  Expected values come from the library's documented
formulas, numpy, or the independent ``tests/reference_plant.py``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import reference_plant as ref
from conftest import _default_sigint, _pneucas_command
from pneucas import Params
from pneucas.gains import load_gains, shipped
from pneucas.simulate import simulate_closed_loop
from pneucas.tuning import engine
from pneucas.tuning.spec import load_spec



def _no_traceback(out, err):
    assert "Traceback" not in out + err


def _table(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


# -- tune --report --draws ------------------------------------------------------------------

@pytest.fixture(scope="module")
def tuned(tmp_path_factory, run_cli, smc_tuning_spec):
    folder = tmp_path_factory.mktemp("tune")
    (folder / "spec.toml").write_text(smc_tuning_spec(0.05, 30))
    result = run_cli(["tune", "spec.toml", "--out", "g.toml", "--report", "rep", "--draws", "2"], cwd=folder, timeout=300)
    return folder, *result


def test_tune_report_runs_and_writes_its_files(tuned):
    folder, rc, out, err = tuned
    _no_traceback(out, err)
    assert (rc, err) == (0, "")
    assert sorted(p.name for p in folder.iterdir()) == ["g.toml", "rep", "spec.toml"]
    assert sorted(p.name for p in (folder / "rep").iterdir()) == ["before_after.png", "report.md"]
    assert (folder / "rep" / "before_after.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert re.search(r"^iter +0 +cost ", out, re.M) and "wrote g.toml and rep/report.md" in out


def test_tune_report_values(tuned):
    """The report's numbers, recomputed: the exact-plant costs, and the tuned ramp row (RMS e
    after 1 s over the 20 s run, in mm, from a fresh simulation with the written gains)."""
    folder = tuned[0]
    spec = load_spec(folder / "spec.toml")
    gains = load_gains(folder / "g.toml", "smc")
    report = (folder / "rep" / "report.md").read_text()
    start, final = engine.exact_cost(spec, spec.base), engine.exact_cost(spec, gains)
    assert f"exact-plant cost: start {start:.6e}, final {final:.6e}" in report
    assert final < start
    res = simulate_closed_loop("smc", "ramp", gains)
    late = res.t >= 1.0
    rms = math.sqrt(np.mean(res.e[late] ** 2)) * 1e3
    assert f"| ramp, nominal plant (tuned on) | tuned | {rms:.4g} | {np.abs(res.e[late]).max() * 1e3:.4g} |" in report
    assert "| dsine, nominal plant (held out) | tuned |" in report
    # the spec starts from the thesis set: one "thesis (= start)" row per case, no duplicate "start" row
    assert "| dsine, nominal plant (held out) | thesis (= start) |" in report
    assert "| start |" not in report and "| thesis |" not in report
    # the held-out draws (documented: seed 2026, M x U(0.8, 1.2), friction x U(0.7, 1.3)), simulated
    # one by one here, the controller keeping the nominal model
    nominal = Params.canonical()
    rng = np.random.default_rng(2026)
    friction = ("sigma0", "sigma1", "sigma2", "F_S", "F_C")
    rms_draws = []
    for m, f in zip(rng.uniform(0.8, 1.2, 2), rng.uniform(0.7, 1.3, 2)):
        plant = nominal.replace(M=nominal.M * m, **{k: getattr(nominal, k) * f for k in friction})
        r = simulate_closed_loop("smc", "ramp", gains, plant, controller_params=nominal)
        rms_draws.append(math.sqrt(np.mean(r.e[r.t >= 1.0] ** 2)) * 1e3)
    row = (f"| ramp, 2 parameter draws (held out): medians | tuned | {np.median(rms_draws):.4g} "
           f"(90th pct {np.percentile(rms_draws, 90):.4g}) |")
    assert row in report


# -- verify --json --------------------------------------------------------------------------

def test_verify_json_through_the_cli(run_cli, tmp_path):
    rc, out, err = run_cli(["verify", "dabsmc", "--json", "v.json", "--points", "200", "--starts", "1"], cwd=tmp_path)
    _no_traceback(out, err)
    assert (rc, err) == (0, "")
    assert out.rstrip().endswith("wrote v.json")
    report = json.loads((tmp_path / "v.json").read_text())
    assert report["controller"] == "dabsmc"
    assert report["claims"] and all({"id", "holds", "detail"} <= set(c) and isinstance(c["holds"], bool)
                                    for c in report["claims"])
    for c in report["claims"]:  # the printed summary says what the file says
        # the table's first column (a long id wraps: its first word starts a line; the table itself is
        # parsed back against the JSON in test_verify.py)
        assert re.search(rf"^{re.escape(c['id'].split()[0])}", out, re.M)
    Q = np.array(report["Q"])
    assert Q.shape == (3, 3) and np.array_equal(Q, Q.T)
    minors = [Q[0, 0], np.linalg.det(Q[:2, :2]), np.linalg.det(Q)]
    np.testing.assert_allclose(report["sylvester_minors"], minors, rtol=1e-9)
    assert report["positive_definite"] == all(m > 0 for m in minors)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.json"]


# -- simulate --observer --------------------------------------------------------------------

def test_simulate_observer_through_the_cli(run_cli, tmp_path):
    rc, out, err = run_cli(["simulate", "--controller", "dabsmc", "--trajectory", "ramp", "--compensation", "adaptive",
                            "--observer", "pressure", "--duration", "0.05", "--out", "run.csv"], cwd=tmp_path)
    _no_traceback(out, err)
    assert (rc, err) == (0, "")
    header, table = _table(tmp_path / "run.csv")
    lib = simulate_closed_loop("dabsmc", "ramp", shipped("dabsmc"), compensation="adaptive", observer="pressure",
                               duration=0.05)
    assert {"P1_hat", "P2_hat"} <= set(header) and table.shape == (51, len(header))
    assert table[0, header.index("P1_hat")] == table[0, header.index("P2_hat")] == 250e3  # observer's start
    for j, name in enumerate(header[1:], 1):
        np.testing.assert_allclose(table[:, j], lib[name], rtol=1e-12, atol=1e-300, err_msg=name)
    assert not np.array_equal(table[:, header.index("P1_hat")], table[:, header.index("P1")])


# -- export: parameters and step as inputs; the observer ------------------------------------

needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


def _export_and_run(run_cli, folder, args, duration):
    rc, out, err = run_cli(["export", *args, "--out", "exp"], cwd=folder)
    _no_traceback(out, err)
    assert (rc, err) == (0, ""), err
    subprocess.run(["make", "-s", "-C", str(folder / "exp")], check=True, capture_output=True)
    main = subprocess.run([str(folder / "exp" / "main"), repr(duration)], check=True, capture_output=True, text=True)
    (folder / "run.csv").write_text(main.stdout)
    return _table(folder / "run.csv")


@needs_make
def test_export_plant_with_parameters_and_step_as_inputs(run_cli, tmp_path):
    header, table = _export_and_run(run_cli, tmp_path, ["plant", "--parameters", "inputs", "--step", "input"], 0.3)
    h_text = (tmp_path / "exp" / "plant.h").read_text()
    step = re.search(r"^int plant_step\((.*)\);$", h_text, re.M).group(1)
    assert "const casadi_real *p" in step and "const casadi_real *h" in step  # both are inputs now
    # independent: classical RK4 of the SPEC plant with the example's u_k held over each step
    p, h = Params.canonical(), 1e-3
    x = np.array(p.initial_state(), dtype=float)
    states = ("x_v", "P1", "P2", "v_p", "x_p", "z")
    cols = [header.index(s) for s in states]
    u = table[:, header.index("u")]
    assert np.ptp(u) > 1.0  # the example drives the valve beyond its deadband
    X = [x]
    for k in range(table.shape[0] - 1):
        f = lambda y: ref.rhs(y, u[k], p)  # noqa: E731
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        X.append(x)
    X = np.array(X)
    scale = np.maximum(np.abs(X).max(axis=0), 1e-300)
    assert np.max(np.abs(table[:, cols] - X) / scale) < 1e-9


@needs_make
def test_export_closed_loop_with_the_observer(run_cli, tmp_path):
    header, table = _export_and_run(run_cli, tmp_path, ["closed-loop", "--controller", "dabsmc", "--compensation",
                                                        "adaptive", "--observer", "pressure"], 0.05)
    lib = simulate_closed_loop("dabsmc", "ramp", shipped("dabsmc"), compensation="adaptive", observer="pressure",
                               duration=0.05)
    assert {"P1_hat", "P2_hat"} <= set(header) and table.shape[0] == 51
    for j, name in enumerate(header[1:], 1):
        np.testing.assert_allclose(table[:, j], lib[name], rtol=1e-9, atol=1e-12 * max(1.0, np.abs(lib[name]).max()),
                                   err_msg=name)


# -- a failed run: exit 1 --------------------------------------------------------------------

def test_failed_run_exits_1_without_outputs(run_cli, tmp_path):
    """A run that leaves the physical domain while it runs: DAB-SMC with its sigma0_hat adaptation
    gain 1e-300 (the rate overflows).  (The old case, tau = 0.1 ms at dt = 1 ms, now runs: the
    plant step is planned with the sub-steps the spool needs.)"""
    hand = Path(__file__).resolve().parents[1] / "pneucas" / "data" / "gains" / "dabsmc_hand.toml"
    (tmp_path / "g.toml").write_text("\n".join("gamma0 = 1e-300" if line.startswith("gamma0 =") else line
                                               for line in hand.read_text(encoding="utf-8").splitlines()) + "\n")
    rc, out, err = run_cli(["simulate", "--controller", "dabsmc", "--compensation", "adaptive", "--trajectory", "ramp",
                            "--gains", "g.toml", "--duration", "1", "--out", "run.csv", "--plot", "run.png"],
                           cwd=tmp_path)
    _no_traceback(out, err)
    assert (rc, out) == (1, "")
    assert err.count("\n") == 1 and err.startswith("pneucas: simulation failed: A_v_cmd became ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.toml"]


def test_an_unstable_step_asked_for_is_refused_naming_the_remedy(run_cli, tmp_path):
    """tau = 0.1 ms at dt = 1 ms with --substeps 1: the spool's RK4 would grow 291x per step; refused
    before any work, naming the sub-steps or dt that are stable (which then run)."""
    (tmp_path / "fast.toml").write_text("[valve]\ntau = 1e-4\n")
    argv = ["simulate", "--input", "sine", "--params", "fast.toml", "--duration", "1", "--out", "run.csv"]
    rc, out, err = run_cli(argv + ["--substeps", "1"], cwd=tmp_path)
    _no_traceback(out, err)
    assert rc == 2 and err.count("\n") == 1 and "valve.tau" in err and "use substeps >= " in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fast.toml"]
    remedy = int(re.search(r"use substeps >= (\d+)", err).group(1))
    rc, out, err = run_cli(argv + ["--substeps", str(remedy)], cwd=tmp_path)
    assert rc == 0 and "sub-step" in out, err


# -- Ctrl-C -----------------------------------------------------------------------------------

def _interrupt_after_first_line(args, cwd, marker, delay=0.0):
    """Start ``pneucas ARGS``, wait for a stdout line starting with ``marker`` (it is working) and
    ``delay`` s more, then Ctrl-C (SIGINT to its process group, as a terminal does);
    ``(rc, stdout, stderr)``."""
    proc = subprocess.Popen(_pneucas_command() + args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=_default_sigint)
    try:
        seen = ""
        while True:
            line = proc.stdout.readline()
            assert line, f"ended before {marker!r}: {seen}{proc.stderr.read()}"
            seen += line
            if line.startswith(marker):
                break
        time.sleep(delay)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        return proc.returncode, seen + out, err
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.parametrize("delay", [0.0, 0.05, 0.3])
def test_ctrl_c_exits_130(tmp_path, delay):
    """Ctrl-C right after the start line: the worker pool forks at about that moment."""
    rc, out, err = _interrupt_after_first_line(["reproduce", "--out", "rep"], tmp_path, "reproduce: ", delay)
    _no_traceback(out, err)
    assert (rc, err) == (130, "pneucas: interrupted\n")


# Ctrl-C at a known point of the pool's fork (issue 21 item 6): os.register_at_fork runs the hook
# exactly where the lost SIGINT was raised, in the at-fork handlers (logging's lock release)
_AT_FORK = """import os, signal, sys
def hook():
    if not os.environ.get("HOOK_DONE"):
        os.environ["HOOK_DONE"] = "1"
        os.{call}
os.register_at_fork({where}=hook)
from pneucas.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_ctrl_c_as_the_pool_forks_is_not_lost(tmp_path):
    """SIGINT to the process group from the parent's after-fork handler of the first worker
    (parent and that child hit inside fork): it used to print "Exception ignored" and let
    reproduce run on (3 of 3 runs still running after 60 s); now exit 130 at once, one line."""
    script = _AT_FORK.format(call="killpg(0, signal.SIGINT)", where="after_in_parent")
    for _ in range(3):  # deterministic: the same point every time
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", script, "reproduce", "--out", "rep"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=60, start_new_session=True,
                              preexec_fn=_default_sigint)
        _no_traceback(proc.stdout, proc.stderr)
        assert (proc.returncode, proc.stderr) == (130, "pneucas: interrupted\n")
        assert time.perf_counter() - t0 < 20  # no run finished: it stopped at once (20 s runs)


def _blocks_sigint(tid: int) -> bool:
    with open(f"/proc/self/task/{tid}/status") as f:
        status = f.read()
    mask = int(next(line for line in status.splitlines() if line.startswith("SigBlk:")).split()[1], 16)
    return bool(mask >> (signal.SIGINT - 1) & 1)


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="reads the threads' signal masks in /proc (Linux)")
def test_the_pools_helper_threads_never_receive_sigint():
    """The second way a Ctrl-C was lost (5 of 67 runs interrupted 60..100 ms after reproduce's
    first line hung, the main thread waiting in as_completed): a SIGINT taken by the pool's
    manager or feeder thread.  Both block SIGINT; the main thread and the workers do not."""
    from pneucas._pool import fork_context, worker_pool

    with worker_pool(2, fork_context()) as pool:
        helpers = [pool._executor_manager_thread, pool._call_queue._thread]
        assert all(t is not None and t.is_alive() for t in helpers)
        assert all(_blocks_sigint(t.native_id) for t in helpers)
        assert not _blocks_sigint(threading.main_thread().native_id)
        workers = [pool.submit(_worker_state).result() for _ in range(4)]
    assert all(w == (False, signal.SIG_IGN) for w in workers)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


_OTHER_THREAD = """import signal, sys, threading, time
import concurrent.futures as cf
from pneucas._pool import completed, fork_context, worker_pool

def poke():  # a SIGINT that another thread takes: CPython only sets its flag for the main thread
    time.sleep(0.5)
    signal.pthread_kill(threading.get_ident(), signal.SIGINT)

wait = completed if sys.argv[1] == "completed" else cf.as_completed
t0 = time.perf_counter()
try:
    with worker_pool(1, fork_context()) as pool:
        futures = [pool.submit(time.sleep, 30)]
        threading.Thread(target=poke).start()
        t0 = time.perf_counter()
        for f in wait(futures):
            pass
except KeyboardInterrupt:
    print(f"{time.perf_counter() - t0:.3f}")
"""


def test_a_sigint_another_thread_takes_is_handled_within_poll():
    """The third way (1 of 100 runs with the helpers blocking SIGINT still hung in as_completed):
    a thread the pool did not start takes the SIGINT.  completed() handles it within POLL s of
    its arrival; as_completed waits for the 30 s task."""
    from pneucas._pool import POLL

    proc = subprocess.run([sys.executable, "-c", _OTHER_THREAD, "completed"], capture_output=True, text=True,
                          timeout=25)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert 0.5 <= float(proc.stdout) < 0.5 + POLL + 0.3
    old = subprocess.Popen([sys.executable, "-c", _OTHER_THREAD, "as_completed"], stdout=subprocess.PIPE,
                           start_new_session=True)
    try:
        with pytest.raises(subprocess.TimeoutExpired):  # the same with as_completed: no handler runs
            old.communicate(timeout=3)
    finally:
        os.killpg(old.pid, signal.SIGKILL)  # and its worker
        old.communicate()


def _worker_state():
    return _blocks_sigint(threading.get_native_id()), signal.getsignal(signal.SIGINT)


def test_a_worker_hit_by_ctrl_c_as_it_forks_survives(tmp_path):
    """SIGINT to each new worker from its own after-fork handler (before its initializer ignores
    SIGINT): the workers live on and report their runs; a later Ctrl-C still stops in one line."""
    script = _AT_FORK.format(call="kill(os.getpid(), signal.SIGINT)", where="after_in_child")
    (tmp_path / "hook.py").write_text(script)
    command = [sys.executable, str(tmp_path / "hook.py"), "reproduce", "--out", "rep"]
    proc = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)
    try:
        seen = ""
        while not seen.splitlines()[-1:] or not seen.splitlines()[-1].startswith("[1/"):
            line = proc.stdout.readline()
            assert line, f"ended before a worker's first result: {seen}{proc.stderr.read()}"
            seen += line
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    _no_traceback(out, err)
    assert (proc.returncode, err) == (130, "pneucas: interrupted\n")


def test_ctrl_c_while_tuning_writes_no_gains(tmp_path, smc_tuning_spec):
    """Ctrl-C right after an iteration line lands in CasADi's C++ code between two callbacks (it
    used to end IPOPT with NonIpopt_Exception_Thrown, a CasADi warning on stderr and "IPOPT did
    not converge"): IPOPT stops at the end of the iteration, one line on stderr, no gains."""
    (tmp_path / "spec.toml").write_text(smc_tuning_spec(2.0, 30))
    rc, out, err = _interrupt_after_first_line(["tune", "spec.toml", "--out", "g.toml"], tmp_path, "iter ")
    _no_traceback(out, err)
    assert rc == 130  # issue 12: Ctrl-C anywhere in tune is an interruption, not a failed run
    assert re.fullmatch(r"pneucas: interrupted after \d+ IPOPT iterations; .*no gains written.*\n", err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.toml"]


def test_ctrl_c_while_identifying_is_one_line(tmp_path):
    """Ctrl-C during the fit (issue 21 item 5): it printed three lines (CasADi's warning,
    'identification failed', 'interrupted'); IPOPT now stops at the end of the iteration and the
    command says only that it was interrupted, writing nothing."""
    from pneucas.identify import design
    from pneucas.identify.model import simulate_held
    from pneucas.params import Params

    truth = Params.canonical().replace(F_C=36.0, sigma2=60.0)
    d = design("steps", Params.canonical(), duration=1.2)
    X = simulate_held(truth, d.u, d.t[1] - d.t[0])
    np.savetxt(tmp_path / "d.csv", np.column_stack([d.t, d.u, X[:, 4], X[:, 1]]), delimiter=",", fmt="%.17g",
               header="t,u,x_p,P1", comments="")
    rc, out, err = _interrupt_after_first_line(["identify", "d.csv", "--fit", "F_C,sigma2", "--out", "f.toml"],
                                               tmp_path, "stage ")
    _no_traceback(out, err)
    assert (rc, err) == (130, "pneucas: interrupted\n"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv"]
