"""Size limits (issue 21 item 4): what cannot fit is refused before any work, in one line naming the limit.

``identify`` on 1 000 000 rows, ``experiment --dt 1e-6`` and a Monte-Carlo spec with 1e9
draws each ended in ``std::bad_alloc`` / ``MemoryError`` and a traceback.  Each is checked here
through a real process (exit 2, one stderr line, no traceback, nothing written) without
allocating what it asks for: the memory check under an address-space limit set for the child
(``RLIMIT_AS``), the others against limits far beyond any machine's memory.  The budget itself
is checked against a second reading of the machine's memory (``/proc/meminfo``).
"""

from __future__ import annotations

import math
import resource
import subprocess
import time
from pathlib import Path

import pytest

from conftest import _pneucas_command
from pneucas import _memory
from pneucas.identify.data import BYTES_PER_SAMPLE, DataError, check_samples, check_size
from pneucas.identify.experiments import ExperimentError, _check_length, design
from pneucas.montecarlo import BYTES_PER_DRAW
from pneucas.simulate import MAX_STEPS


def _run(args, cwd, limit_bytes=None, timeout=60):
    def preexec():
        if limit_bytes is not None:
            resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, resource.RLIM_INFINITY))

    t0 = time.perf_counter()
    proc = subprocess.run(_pneucas_command() + [str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, preexec_fn=preexec)
    return proc.returncode, proc.stdout, proc.stderr, time.perf_counter() - t0


def _one_line(rc, out, err):
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in out + err, (rc, err)


# -- the budget -------------------------------------------------------------------------------

def test_budget_is_half_the_physical_memory_read_a_second_way():
    meminfo = Path("/proc/meminfo")
    if not meminfo.exists() or resource.getrlimit(resource.RLIMIT_AS)[0] != resource.RLIM_INFINITY:
        pytest.skip("needs Linux's /proc/meminfo and no address-space limit on the test process")
    if Path("/sys/fs/cgroup/memory.max").exists() and Path("/sys/fs/cgroup/memory.max").read_text().strip() != "max":
        pytest.skip("a cgroup memory limit binds instead")
    total_kb = int(next(line for line in meminfo.read_text().splitlines() if line.startswith("MemTotal:")).split()[1])
    limit, why = _memory.budget()
    assert limit == 0.5 * total_kb * 1024 and why.startswith("half the machine's")


def test_check_fits_boundary():
    limit, _ = _memory.budget()
    each = 1000.0
    n = math.floor(limit / each)
    _memory.check_fits("x", n, each, "items")  # n * each <= limit: fits
    with pytest.raises(DataError, match=r"^x: \d+ items need about .* GB \(1 kB each\), more than the memory budget"):
        _memory.check_fits("x", n + 1, each, "items", DataError)


# -- identify -------------------------------------------------------------------------------

def test_check_size_counts_rows_without_parsing(tmp_path, monkeypatch):
    """Data rows: lines after the header, with or without a final newline; across files."""
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    a.write_text("t,u,x_p\n" + "0,0,0\n" * 7)
    b.write_text("t,u,x_p\n" + "0,0,0\n" * 4 + "0,0,0")  # no final newline: 5 rows
    c.write_text("")
    limit, _ = _memory.budget()
    n_fit = math.floor(limit / BYTES_PER_SAMPLE)
    check_samples(n_fit)
    with pytest.raises(DataError, match=rf"^identify: {n_fit + 1} samples need about"):
        check_samples(n_fit + 1)
    seen = []
    monkeypatch.setattr("pneucas.identify.data.check_samples", seen.append)  # the count it checks (no mock of work)
    check_size([a, b, c, tmp_path / "missing.csv"])  # the missing file left to load_experiment
    assert seen == [12]


def test_identify_beyond_the_memory_budget_is_refused_before_reading(tmp_path):
    """150 000 rows need 2.4 GB (16 kB a sample) under a 2 GB address-space limit of the child:
    refused naming that limit, in a few seconds, no output; the same rows fit this machine."""
    rows = 150_000
    (tmp_path / "big.csv").write_text("t,u,x_p\n" + "".join(f"{k * 1e-3!r},0.0,0.0\n" for k in range(rows)))
    rc, out, err, wall = _run(["identify", "big.csv", "--fit", "F_C", "--out", "fit.toml", "--report", "rep"],
                              tmp_path, limit_bytes=2 * 10 ** 9)
    _one_line(rc, out, err)
    assert err.startswith(f"pneucas: error: identify: {rows} samples need about 2.4 GB (16 kB each), more than the "
                          "memory budget of ") and "address-space limit (ulimit -v)" in err
    assert wall < 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.csv"]
    assert rows * BYTES_PER_SAMPLE <= _memory.budget()[0] or pytest.skip("this machine would refuse it anyway")


def test_identify_with_a_million_rows_is_refused_on_a_machine_without_16_gb_to_spare(tmp_path):
    """The issue's case, counted from the file: 1 000 000 rows need 16 GB."""
    rows = 1_000_000
    if rows * BYTES_PER_SAMPLE <= _memory.budget()[0]:
        pytest.skip("this machine's budget holds 16 GB: it would run")
    with open(tmp_path / "big.csv", "w") as f:
        f.write("t,u,x_p\n")
        f.writelines(f"{k * 1e-3!r},0.0,0.0\n" for k in range(rows))
    rc, out, err, wall = _run(["identify", "big.csv", "--fit", "F_C", "--out", "fit.toml"], tmp_path)
    _one_line(rc, out, err)
    assert err.startswith(f"pneucas: error: identify: {rows} samples need about 16 GB")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.csv"]


# -- experiment ------------------------------------------------------------------------------

def test_experiment_length_limit_is_the_run_limit():
    _check_length(MAX_STEPS, 1e-3)
    _check_length(MAX_STEPS + 0.5, 1e-3)  # rounding of duration/dt, as simulate.step_count
    with pytest.raises(ExperimentError, match=rf"^dt: 0.001 s gives 200001 steps, more than the limit of {MAX_STEPS}"):
        _check_length(MAX_STEPS + 1, 1e-3)
    with pytest.raises(ExperimentError, match="gives inf steps"):
        design("chirp", dt=1e-320)
    with pytest.raises(ExperimentError, match="gives 200001 steps"):
        design("steps", dt=1e-3, duration=200.001)


@pytest.mark.parametrize("kind,steps", [("steps", "3.36e+06"), ("chirp", "8e+06"), ("stribeck", "2.68e+07")])
def test_experiment_with_a_tiny_dt_is_refused_at_once(tmp_path, kind, steps):
    rc, out, err, wall = _run(["experiment", kind, "--out", "e.csv", "--dt", "1e-6"], tmp_path)
    _one_line(rc, out, err)
    assert err == (f"pneucas: error: dt: 1e-06 s gives {steps} steps, more than the limit of {MAX_STEPS} steps per "
                   "run; raise --dt or shorten --duration\n")
    assert wall < 20 and not any(tmp_path.iterdir())


# -- montecarlo ------------------------------------------------------------------------------

def test_montecarlo_with_1e9_draws_is_refused_at_once(tmp_path):
    (tmp_path / "mc.toml").write_text('controller = "smc"\nduration = 0.3\ndraws = 1000000000\nseed = 1\n'
                                      "[distributions]\nM = { uniform = 0.2 }\n")
    rc, out, err, wall = _run(["montecarlo", "mc.toml", "--out", "o"], tmp_path, limit_bytes=2 * 10 ** 9)
    _one_line(rc, out, err)
    assert err.startswith("pneucas: error: ") and "mc.toml: draws: 1000000000 draws need about 4e+03 GB (4 kB each)" in err
    assert wall < 20 and sorted(p.name for p in tmp_path.iterdir()) == ["mc.toml"]
    assert BYTES_PER_DRAW == 4e3
