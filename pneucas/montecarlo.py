"""Monte-Carlo studies at scale: ``pneucas montecarlo SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS]``.

A spec names the closed loop, the plant-parameter distributions, the number of draws and the
seed.  Every draw is generated from the seed *before* anything runs (:func:`make_draws`), and
each run is a pure function of its draw, so the results — per-draw metrics CSV, summary,
histogram — are the same whichever executor ran them: a local process pool, or a
``dask.distributed`` cluster through ``Client.get_executor()`` (the one seam, as
:func:`pneucas.batch.run_batch` takes any ``concurrent.futures.Executor``).

Spec (TOML, paths relative to the spec's folder)::

    controller = "dabsmc"        # smc, cascade, backstepping, dabsmc
    trajectory = "ramp"          # optional: ramp (default), dsine
    friction = "lugre"           # optional, default lugre
    compensation = "adaptive"    # optional, default none
    observer = "none"            # optional
    duration = 4.0               # s
    dt = 1e-3                    # s, optional
    gains = "G.toml"             # optional, default the thesis set
    params = "P.toml"            # optional nominal parameters (plant centre and controller model)
    draws = 1000
    seed = 1

    [distributions]              # parameter -> distribution of its relative factor
    M = { uniform = 0.2 }        # factor uniform in [0.8, 1.2]
    friction = { uniform = 0.3 } # F_C, F_S, sigma0..2 scaled by one common factor
    A = { normal = 0.02 }        # both areas A1, A2: factor 1 + 0.02 N(0, 1), clipped to +-3 sd
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._memory import check_fits
from ._optional import require
from ._pool import fork_context, worker_pool
from ._toml import finite_real, read_toml
from .batch import GROUPS, METRICS, BatchResult, Draw, Scenario, run_batch
from .gains import load_gains
from .params import ParameterError, Params, load

__all__ = ["MonteCarloSpec", "SpecError", "load_spec", "make_draws", "run", "write_results", "executor_for",
           "check_scheduler", "CONNECT_TIMEOUT", "BYTES_PER_DRAW"]

_KEYS = {"controller", "trajectory", "friction", "compensation", "observer", "duration", "dt", "gains", "params",
         "draws", "seed", "distributions"}
_KINDS = ("uniform", "normal")


BYTES_PER_DRAW = 4e3
"""Memory per draw, bytes, for the size check of :func:`load_spec` (:func:`pneucas._memory.check_fits`):
measured 2.0 kB for the draws themselves (a ``Params`` each, tracemalloc over 20 000 draws) and
2.6 kB peak for a whole run on a thread pool (5000 draws); the rest is the pickled copy of a
chunk on its way to a process pool's worker.  1e9 draws need 4 TB and are refused at once (they
ended in a MemoryError)."""


class SpecError(ValueError):
    """A Monte-Carlo spec is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class MonteCarloSpec:
    """A parsed spec: the :class:`~pneucas.batch.Scenario`, the nominal parameters, the
    distributions ``name -> (kind, relative width)``, the number of draws and the seed."""

    scenario: Scenario
    base: Params
    distributions: dict
    draws: int
    seed: int


def load_spec(path: str | Path) -> MonteCarloSpec:
    """Read and validate a spec (see the module docstring); raises :class:`SpecError`."""
    path = Path(path)
    data = read_toml(path, "Monte-Carlo spec", SpecError)
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise SpecError(f"{path}: unknown key(s) {', '.join(unknown)}")
    where = lambda key: f"{path}: {key}"  # noqa: E731
    for key in ("controller", "draws", "seed", "duration"):
        if key not in data:
            raise SpecError(f"{where(key)}: missing")
    draws, seed = data["draws"], data["seed"]
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise SpecError(f"{where('draws')}: expected a positive integer, got {draws!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"{where('seed')}: expected a non-negative integer, got {seed!r}")
    check_fits(where("draws"), draws, BYTES_PER_DRAW, "draws", SpecError)
    folder = path.parent
    try:
        base = load(folder / data["params"]) if "params" in data else Params.canonical()
        gains = load_gains(folder / data["gains"], data["controller"]) if "gains" in data else None
    except (ParameterError, ValueError) as exc:
        raise SpecError(str(exc)) from exc
    dists = {}
    table = data.get("distributions", {})
    if not isinstance(table, dict):
        raise SpecError(f"{where('distributions')}: expected a table")
    for name, d in table.items():
        if name not in GROUPS and name not in Params.names():
            raise SpecError(f"{where('distributions.' + name)}: unknown parameter (a Params field, 'friction' or 'A')")
        if not (isinstance(d, dict) and len(d) == 1 and next(iter(d)) in _KINDS):
            raise SpecError(f"{where('distributions.' + name)}: expected {{ uniform = W }} or {{ normal = S }}")
        kind, width = next(iter(d.items()))
        width = finite_real(where(f"distributions.{name}.{kind}"), width, SpecError)
        limit = 1.0 if kind == "uniform" else 1.0 / 3.0  # factors stay positive
        if not 0 <= width < limit:
            raise SpecError(f"{where('distributions.' + name)}: {kind} width must be in [0, {limit:.3g}), got {width!r}")
        dists[name] = (kind, width)
    try:
        scenario = Scenario(data["controller"], trajectory=data.get("trajectory", "ramp"),
                            friction=data.get("friction", "lugre"), compensation=data.get("compensation", "none"),
                            observer=data.get("observer", "none"),
                            duration=finite_real(where("duration"), data["duration"], SpecError),
                            dt=finite_real(where("dt"), data.get("dt", 1e-3), SpecError), gains=gains,
                            controller_params=base)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"{path}: {exc}") from exc
    return MonteCarloSpec(scenario, base, dists, draws, seed)


def make_draws(spec: MonteCarloSpec) -> tuple[list[Draw], dict[str, np.ndarray]]:
    """All draws from the seed, up front: ``(draws, factors)`` with ``factors[name]`` the (n,)
    relative factors of each distribution (in sorted name order from one generator)."""
    rng = np.random.default_rng(spec.seed)
    n = spec.draws
    factors = {}
    for name in sorted(spec.distributions):
        kind, width = spec.distributions[name]
        if kind == "uniform":
            factors[name] = rng.uniform(1 - width, 1 + width, n)
        else:
            factors[name] = 1 + width * np.clip(rng.standard_normal(n), -3, 3)
    draws = []
    for i in range(n):
        changes = {p: getattr(spec.base, p) * f[i] for name, f in factors.items()
                   for p in GROUPS.get(name, (name,))}
        try:
            draws.append(Draw(spec.base.replace(**changes)))
        except ParameterError as exc:
            raise SpecError(f"draw {i}: {exc}") from exc
    return draws, factors


CONNECT_TIMEOUT = 10.0
"""s: how long :func:`executor_for` tries to reach a scheduler address (dask's own default is 30 s)."""

_SCHEMES = ("tcp", "tls")


def check_scheduler(address: str) -> None:
    """Check the form of a scheduler address, ``"local"`` or ``[tcp|tls://]host:port`` with a port
    in 1..65535, before any connection is tried; raises :class:`SpecError` naming ``scheduler``."""
    if address == "local":
        return
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host, colon, port = rest.rpartition(":")
    if scheme not in _SCHEMES or not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise SpecError(f"scheduler: {address!r} is not a scheduler address (expected 'local' or "
                        f"{'|'.join(_SCHEMES)}://host:port with a port in 1..65535)")


@contextlib.contextmanager
def executor_for(workers: int | None = None, scheduler: str | None = None, timeout: float = CONNECT_TIMEOUT):
    """The executor to run on: a process pool of ``workers`` (default: all cores; it stops at once
    on Ctrl-C, :func:`pneucas._pool.worker_pool`), or, with ``scheduler``, a dask.distributed
    cluster: ``"local"`` starts a ``LocalCluster`` of ``workers`` single-threaded worker
    processes, anything else is a scheduler address (``tcp://host:8786``, :func:`check_scheduler`)
    tried for ``timeout`` s.  Yields ``(executor, description)``.

    Raises
    ------
    SpecError
        A malformed address; a scheduler not reached within ``timeout`` (one line, naming it).
    """
    if scheduler is None:
        with worker_pool(workers, fork_context()) as pool:
            yield pool, f"process pool ({pool._max_workers} workers)"
        return
    check_scheduler(scheduler)
    distributed = require("dask.distributed", "dask")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster
    if scheduler == "local":
        with LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
                Client(c) as client:
            yield client.get_executor(), f"dask LocalCluster ({workers or 2} workers)"
        return
    try:
        client = Client(scheduler, timeout=timeout)
    except OSError as exc:  # dask raises OSError (TimeoutError) when nobody answers
        raise SpecError(f"scheduler {scheduler}: no answer within {timeout:g} s ({type(exc).__name__}; "
                        "--connect-timeout waits longer)") from None
    with client:
        yield client.get_executor(), f"dask scheduler {scheduler}"


def run(spec: MonteCarloSpec, executor: cf.Executor, progress=None) -> tuple[BatchResult, dict]:
    """Run every draw of ``spec`` on ``executor``; returns ``(result, factors)``."""
    draws, factors = make_draws(spec)
    return run_batch(spec.scenario, draws, executor, progress=progress), factors


def summary(result: BatchResult, spec: MonteCarloSpec) -> dict:
    """The summary object of ``summary.json``: counts, each failed draw with its message (its
    metrics are NaN in ``draws.csv``, ``ok`` = 0), and median/p95/max of every metric over the
    successful draws."""
    return {"controller": spec.scenario.controller, "draws": len(result), "seed": spec.seed,
            "succeeded": int(result.ok.sum()), "failed": int((~result.ok).sum()),
            "failures": [{"draw": i, "error": result.errors[i]} for i in np.flatnonzero(~result.ok).tolist()],
            "distributions": {k: {kind: w} for k, (kind, w) in sorted(spec.distributions.items())},
            "metrics": result.summary()}


def write_results(result: BatchResult, factors: dict, spec: MonteCarloSpec, out: str | Path) -> list[Path]:
    """Write ``draws.csv`` (one row per draw), ``summary.json`` and ``histograms.png`` into ``out``."""
    from .plotting import save_figure
    from .result import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = sorted(factors)
    header = ["draw", *[f"factor_{n}" for n in names], "ok", *METRICS]

    def write_csv(f):
        f.write(",".join(header) + "\n")
        for i in range(len(result)):
            row = [str(i), *[repr(float(factors[n][i])) for n in names], str(int(result.ok[i])),
                   *[repr(float(result.metrics[m][i])) for m in METRICS]]
            f.write(",".join(row) + "\n")

    paths = [out / "draws.csv", out / "summary.json", out / "histograms.png"]
    atomic_write(paths[0], write_csv)
    atomic_write(paths[1], lambda f: f.write(json.dumps(summary(result, spec), indent=2) + "\n"))
    save_figure(_histograms(result, spec), paths[2])
    return paths


def _histograms(result: BatchResult, spec: MonteCarloSpec):
    import matplotlib.pyplot as plt

    cols = 3
    rows = math.ceil(len(METRICS) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 3 * rows))
    for ax, m in zip(axes.ravel(), METRICS):
        v = result.metrics[m][result.ok]
        unit, scale = ("V", 1.0) if m.endswith("_u") else _length_unit(v)
        ax.hist(v * scale, bins=min(40, max(5, v.size // 10)))
        ax.set_title(f"{m} ({unit})", fontsize=9)
        ax.ticklabel_format(axis="x", style="plain", useOffset=False)  # no '1e-5+1e-1' offset ticks
        ax.set_ylabel("draws", fontsize=8)
    for ax in axes.ravel()[len(METRICS):]:
        ax.axis("off")
    s = spec.scenario
    fig.suptitle(f"Monte-Carlo: {s.controller}, {s.trajectory}, {len(result)} draws, seed {spec.seed} "
                 f"({int(result.ok.sum())} succeeded)", fontsize=10)
    fig.tight_layout()
    return fig


def _length_unit(v: np.ndarray) -> tuple[str, float]:
    """``(unit, factor from m)`` for a histogram of lengths ``v`` (m): mm, or µm when the largest
    is below 0.1 mm, so the ticks read as plain numbers."""
    return ("µm", 1e6) if v.size and float(np.max(np.abs(v))) < 1e-4 else ("mm", 1e3)
