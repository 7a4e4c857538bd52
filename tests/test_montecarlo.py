"""``pneucas montecarlo``: draws from the seed up front, the same results on any executor.

* The draws are a function of the seed alone: the factors follow the distributions (uniform
  within its half-width, normal clipped to +-3 sd), the friction group scales together, and each
  run's metrics equal a direct ``simulate_closed_loop`` with the drawn parameters.
* A process pool and a dask ``LocalCluster`` (in-process workers, to keep the CPU low) write
  byte-identical ``draws.csv`` and ``summary.json``.
* The progress bar is one stderr line rewritten in place; a bad spec exits 2 with one line and
  no output.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import socket
import subprocess
import time

import numpy as np
import pytest

from conftest import _default_sigint, _pneucas_command
from pneucas.batch import FRICTION_GROUP
from pneucas.montecarlo import SpecError, load_spec, make_draws, run, write_results
from pneucas.simulate import simulate_closed_loop

SPEC = """controller = "smc"
compensation = "model"
duration = 0.3
draws = {draws}
seed = 7

[distributions]
M = {{ uniform = 0.2 }}
friction = {{ uniform = 0.3 }}
A = {{ normal = 0.02 }}
"""


@pytest.fixture
def spec_file(tmp_path):
    path = tmp_path / "mc.toml"
    path.write_text(SPEC.format(draws=24))
    return path


def test_draws_follow_the_distributions_and_the_seed(spec_file):
    spec = load_spec(spec_file)
    draws, factors = make_draws(spec)
    again, factors2 = make_draws(spec)
    assert [d.params for d in draws] == [d.params for d in again]
    assert set(factors) == {"A", "M", "friction"}
    assert np.all(np.abs(factors["M"] - 1) <= 0.2) and np.all(np.abs(factors["friction"] - 1) <= 0.3)
    assert np.all(np.abs(factors["A"] - 1) <= 3 * 0.02)
    base = spec.base
    for d, fM, fF in zip(draws, factors["M"], factors["friction"]):
        assert d.params.M == base.M * fM
        for name in FRICTION_GROUP:
            assert getattr(d.params, name) == getattr(base, name) * fF
        assert d.params.tau == base.tau  # not drawn


def test_metrics_equal_a_direct_simulation(spec_file):
    spec = load_spec(spec_file)
    with cf.ThreadPoolExecutor(2) as ex:
        result, factors = run(spec, ex)
    draws, _ = make_draws(spec)
    for i in (0, 17):
        res = simulate_closed_loop("smc", "ramp", compensation="model", params=draws[i].params,
                                   controller_params=spec.base, duration=0.3)
        assert result.metrics["rms_e"][i] == pytest.approx(np.sqrt(np.mean(res["e"] ** 2)), rel=1e-12)
        assert result.metrics["max_abs_x_p"][i] == pytest.approx(np.max(np.abs(res["x_p"])), rel=1e-12)


def test_process_pool_and_dask_local_cluster_give_identical_results(spec_file, tmp_path):
    distributed = pytest.importorskip("distributed", reason="needs the 'dask' extra")
    spec = load_spec(spec_file)
    with cf.ProcessPoolExecutor(2) as pool:
        res_pool, factors = run(spec, pool)
    write_results(res_pool, factors, spec, tmp_path / "pool")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        res_dask, factors_dask = run(spec, client.get_executor())
    write_results(res_dask, factors_dask, spec, tmp_path / "dask")
    for name in ("draws.csv", "summary.json"):
        assert (tmp_path / "pool" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes(), name
    summary = json.loads((tmp_path / "pool" / "summary.json").read_text())
    assert summary["draws"] == 24 and summary["succeeded"] + summary["failed"] == 24
    assert summary["metrics"]["rms_e"]["median"] == pytest.approx(float(np.median(res_pool.metrics["rms_e"][res_pool.ok])))
    assert (tmp_path / "pool" / "histograms.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_progress_bar_and_outputs(run_main, spec_file, tmp_path):
    rc, out, err = run_main(["montecarlo", spec_file, "--out", tmp_path / "o", "--workers", "2"])
    assert rc == 0, err
    assert err.count("\n") == 1 and err.endswith("24/24 draws [" + "=" * 30 + "] 100 % " + err.split("100 % ")[-1])
    assert err.count("\r") >= 1 and "process pool (2 workers)" in out
    rows = (tmp_path / "o" / "draws.csv").read_text().splitlines()
    assert rows[0].startswith("draw,factor_A,factor_M,factor_friction,ok,rms_e") and len(rows) == 25


@pytest.mark.parametrize("text,message", [
    (SPEC.format(draws=0), "draws: expected a positive integer"),
    (SPEC.format(draws=3).replace("M = {", "Mass = {"), "distributions.Mass: unknown parameter"),
    (SPEC.format(draws=3).replace("uniform = 0.2", "uniform = 1.5"), "uniform width must be in [0, 1)"),
    (SPEC.format(draws=3).replace('"smc"', '"pid"'), "pid"),
    ("colour = 1\n" + SPEC.format(draws=3), "unknown key(s) colour"),
], ids=["draws", "name", "width", "controller", "key"])
def test_bad_spec(run_main, tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SpecError):
        load_spec(path)
    rc, out, err = run_main(["montecarlo", path, "--out", tmp_path / "o"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and message in err, err
    assert not (tmp_path / "o").exists()


def _rk4_gain(z):
    """|R(z)| of classical RK4 for y' = lambda y, z = lambda dt."""
    return np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)


def test_a_failing_draw_is_reported_not_raised(tmp_path):
    """A valve of tau = 5.5e-6 s +-5 %: each draw runs with the fewest RK4 sub-steps that keep
    the spool mode x_v' = -x_v/tau stable (pneucas.plant.step.plan); a draw whose spool RK4
    amplifies even with MAX_SUBSTEPS sub-steps (|R(-dt/(64 tau))| > 1, tau < 5.61e-6 s) is
    reported failed with the plan's one line, not raised, and the others run (all with 64
    sub-steps: one closed loop to build)."""
    from pneucas.integrate import MAX_SUBSTEPS
    from pneucas.params import CANONICAL_PATH

    canonical = CANONICAL_PATH.read_text()
    assert canonical.count("\ntau = 2e-3 ") == 1
    (tmp_path / "fast_valve.toml").write_text(canonical.replace("\ntau = 2e-3 ", "\ntau = 5.5e-6 "))
    path = tmp_path / "stiff.toml"
    text = SPEC.format(draws=16).replace("A = { normal = 0.02 }", "tau = { uniform = 0.05 }")
    path.write_text('params = "fast_valve.toml"\n' + text)
    spec = load_spec(path)
    assert spec.base.tau == 5.5e-6
    with cf.ThreadPoolExecutor(2) as ex:
        result, factors = run(spec, ex)
    gain = _rk4_gain(-1e-3 / MAX_SUBSTEPS / (factors["tau"] * spec.base.tau))
    assert (gain > 1).any() and (gain < 1).any()
    assert result.ok.tolist() == (gain < 1).tolist()
    write_results(result, factors, spec, tmp_path / "o")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert [f["draw"] for f in summary["failures"]] == np.flatnonzero(gain > 1).tolist()
    assert all("tau" in f["error"] and "\n" not in f["error"] for f in summary["failures"])
    rows = [r.split(",") for r in (tmp_path / "o" / "draws.csv").read_text().splitlines()[1:]]
    assert all((r[4] == "0") == (r[5] == "nan") for r in rows)


def test_cli_refuses_a_foreign_output_folder_before_running(run_main, spec_file, tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "notes.txt").write_text("mine")
    rc, out, err = run_main(["montecarlo", spec_file, "--out", tmp_path / "o"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "notes.txt" in err
    assert "montecarlo:" not in err  # refused before any draw ran
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["notes.txt"]


# -- Ctrl-C and the scheduler (issue 21 item 5) ------------------------------------------------

def test_ctrl_c_stops_at_once_on_a_line_of_its_own(tmp_path):
    """Ctrl-C after the first progress update: the workers are terminated (it took 4.5 s, the
    workers finishing their chunks), the progress line is ended before the one-line message."""
    (tmp_path / "mc.toml").write_text(SPEC.format(draws=40).replace("duration = 0.3", "duration = 2.0"))
    proc = subprocess.Popen(_pneucas_command() + ["montecarlo", "mc.toml", "--out", "o", "--workers", "2"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=_default_sigint)
    try:
        err = b""
        while b"montecarlo: " not in err:
            chunk = os.read(proc.stderr.fileno(), 4096)
            assert chunk, err
            err += chunk
        t0 = time.perf_counter()
        os.killpg(proc.pid, signal.SIGINT)
        out, rest = proc.communicate(timeout=60)
        stop = time.perf_counter() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = (err + rest).decode()
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.count("\n") == 2, repr(err)
    bar, message = err.split("\n")[:2]
    assert bar.startswith("\rmontecarlo: ") and " 100 % " not in bar and message == "pneucas: interrupted"
    assert stop < 2.0, stop
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.toml"]


@pytest.mark.parametrize("address", ["foo", "tcp://127.0.0.1:99999", "inproc://x", "tcp://:8786", ""])
def test_a_malformed_scheduler_address_is_refused_before_any_work(run_main, spec_file, tmp_path, address):
    rc, out, err = run_main(["montecarlo", spec_file, "--out", tmp_path / "o", "--scheduler", address])
    assert rc == 2 and err.count("\n") == 1 and err.startswith(f"pneucas: error: scheduler: {address!r} is not"), err
    assert not (tmp_path / "o").exists()


def test_connect_timeout_needs_a_scheduler(run_main, spec_file, tmp_path):
    rc, out, err = run_main(["montecarlo", spec_file, "--out", tmp_path / "o", "--connect-timeout", "1"])
    assert (rc, err) == (2, "pneucas: error: --connect-timeout: only with --scheduler ADDRESS\n")


def test_a_scheduler_nobody_listens_on_is_one_line_within_the_timeout(spec_file, tmp_path):
    """It was a 47-line traceback, exit 1; then one line after dask's 30 s."""
    pytest.importorskip("distributed", reason="needs the 'dask' extra")
    with socket.socket() as s:  # a port that was free a moment ago: nobody listens on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    proc = subprocess.run(_pneucas_command() + ["montecarlo", str(spec_file), "--out", "o", "--scheduler",
                                                f"tcp://127.0.0.1:{port}", "--connect-timeout", "1"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    wall = time.perf_counter() - t0
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(f"pneucas: error: scheduler tcp://127.0.0.1:{port}: no answer within 1 s")
    assert wall < 15  # start-up (imports) + 1 s, not dask's 30 s
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.toml"]


def test_histograms_in_mm_or_um_with_plain_ticks(spec_file):
    """Lengths were histogrammed in metres with offset ticks ('1e-5+1e-1'): now mm (or um below
    0.1 mm), the values scaled exactly, no offset or exponent on any axis."""
    import matplotlib

    matplotlib.use("Agg")
    from pneucas.montecarlo import _histograms, _length_unit

    spec = load_spec(spec_file)
    with cf.ThreadPoolExecutor(2) as ex:
        result, _ = run(spec, ex)
    fig = _histograms(result, spec)
    fig.canvas.draw()
    axes = fig.axes[:6]
    titles = [ax.get_title() for ax in axes]
    assert titles[:3] == ["rms_e (mm)", "max_abs_e (mm)", "final_abs_e (mm)"] and titles[3:5] == ["rms_u (V)", "max_abs_u (V)"]
    assert titles[5] == ("max_abs_x_p (µm)" if result.metrics["max_abs_x_p"].max() < 1e-4 else "max_abs_x_p (mm)")
    for ax, m in zip(axes, ("rms_e", "max_abs_e", "final_abs_e", "rms_u", "max_abs_u", "max_abs_x_p")):
        assert ax.xaxis.get_major_formatter().get_offset() == ""
        scale = 1.0 if m.endswith("_u") else _length_unit(result.metrics[m])[1]
        counts, edges = np.histogram(result.metrics[m][result.ok] * scale, bins=len(ax.patches))
        assert [p.get_height() for p in ax.patches] == counts.tolist()
        assert [p.get_x() for p in ax.patches] == pytest.approx(edges[:-1].tolist(), rel=1e-12, abs=1e-15)
    assert _length_unit(np.array([0.5e-4])) == ("µm", 1e6) and _length_unit(np.array([1e-4])) == ("mm", 1e3)
