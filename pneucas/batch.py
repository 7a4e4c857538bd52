"""Batch simulation: many closed-loop runs over parameter and gain draws, with per-run metrics.

A :class:`Scenario` fixes the closed loop (controller, reference, friction, compensation,
observer, horizon) and the controller's *nominal* model; each :class:`Draw` gives the plant's
true parameters (and optionally other gains).  :func:`monte_carlo` makes draws such as
+-20 % mass and +-30 % friction; :func:`run_batch` runs them on any
:class:`concurrent.futures.Executor` and returns a :class:`BatchResult`.

Parallelism.  With the ``"compiled"`` backend each run is one call into generated C through
:mod:`ctypes`, which releases the GIL, so the default executor is a thread pool using every
core (no process start-up, no pickling).  The CasADi VM holds the GIL, so without a C compiler
the default is a process pool.  Any executor works, because the work unit is a plain function
of picklable arguments: a process pool, or a cluster's executor, e.g. Dask's::

    from dask.distributed import Client
    client = Client("tcp://scheduler:8786")           # or Client() for a local cluster
    result = run_batch(scenario, draws, executor=client.get_executor())

Each worker process builds the closed loop once and loads the compiled library from the
on-disk cache (:mod:`pneucas.codegen.toolchain`), compiling it only if that machine has not.

Results are identical, run by run, to :func:`pneucas.simulate.simulate_closed_loop` with the
same plant parameters, controller parameters and gains.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import math
import os
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ._pool import completed
from .gains import OBSERVER_DEFAULTS, Gains, shipped
from .params import ParameterError, Params
from .result import SimulationError

__all__ = ["Scenario", "Draw", "BatchResult", "METRICS", "FRICTION_GROUP", "GROUPS", "monte_carlo", "run_batch"]

METRICS = ("rms_e", "max_abs_e", "final_abs_e", "rms_u", "max_abs_u", "max_abs_x_p")
"""Per-run metrics: RMS, largest and final tracking error ``|x_p - x_d|`` (m); RMS and largest
commanded voltage (V, after the +-u_max limit); largest ``|x_p|`` (m, stroke usage)."""

FRICTION_GROUP = ("F_C", "F_S", "sigma0", "sigma1", "sigma2")
"""Parameters scaled together by the ``"friction"`` entry of a spread (one factor per draw, so
``F_S >= F_C`` keeps holding)."""

GROUPS = {"friction": FRICTION_GROUP, "A": ("A1", "A2")}
"""Names of a spread or distribution that scale several parameters by one factor: the friction
group, and ``A`` for both piston areas (so a single-rod cylinder keeps its area ratio)."""


@dataclass(frozen=True)
class Scenario:
    """The closed loop every run of a batch shares.

    ``gains`` default to the shipped thesis set of ``controller``; ``controller_params`` (the
    controller's nominal model) to the canonical parameters; ``backend`` as in
    :func:`pneucas.simulate.simulate_closed_loop` (default "compiled", VM if no compiler);
    ``substeps`` the plant's sub-steps per ``dt`` (``None``: the fewest stable ones; each draw
    runs with the step :func:`pneucas.plant.step.plan` chooses for its parameters).
    """

    controller: str
    trajectory: str = "ramp"
    friction: str = "lugre"
    compensation: str = "none"
    observer: str = "none"
    duration: float = 20.0
    dt: float = 1e-3
    gains: Gains | None = None
    controller_params: Params | None = None
    backend: str | None = "compiled"
    substeps: int | None = None

    def __post_init__(self):
        from .simulate import step_count

        gains = shipped(self.controller) if self.gains is None else self.gains
        if not isinstance(gains, Gains) or gains.controller != self.controller:
            raise ValueError(f"gains: expected a Gains set for {self.controller!r}, got {getattr(gains, 'controller', gains)!r}")
        object.__setattr__(self, "gains", gains)
        if self.controller_params is None:
            object.__setattr__(self, "controller_params", Params.canonical())
        step_count(self.duration, self.dt)
        self.closed_loop()  # validates the configuration names now, not in a worker

    def closed_loop(self, step=None):
        """The :class:`~pneucas.closedloop.ClosedLoop` of this scenario (cached) with the plant
        step ``step`` (:class:`~pneucas.plant.step.StepPlan`; default plain RK4)."""
        from .closedloop import build_closed_loop
        from .plant.step import RK4

        return build_closed_loop(*self._config()[:-1], step=RK4 if step is None else step)

    def _config(self) -> tuple:
        alpha = (OBSERVER_DEFAULTS | self.gains.observer)["alpha"]
        return (self.controller, self.trajectory, self.friction, self.compensation, self.observer,
                dict(self.gains.options), float(alpha), float(self.dt), float(self.duration))


@dataclass(frozen=True)
class Draw:
    """One run: the plant's parameters, and gains replacing the scenario's (``None``: keep them)."""

    params: Params
    gains: Gains | None = None


@dataclass(frozen=True)
class BatchResult:
    """Per-run metrics of a batch, in the order of the draws.

    Attributes
    ----------
    scenario : the :class:`Scenario`.
    metrics : name (:data:`METRICS`) -> array (n,); NaN where a run failed.
    ok : array (n,) of bool, False where the integration left the physical domain.
    errors : per run, ``""`` or the failure message.
    wall_time : s, for the whole batch.
    """

    scenario: Scenario
    metrics: dict = field(repr=False)
    ok: np.ndarray = field(repr=False)
    errors: tuple[str, ...] = field(repr=False)
    wall_time: float = 0.0

    def __len__(self) -> int:
        return self.ok.size

    def summary(self) -> dict[str, dict[str, float]]:
        """Median, 95th percentile and maximum of every metric over the successful runs."""
        out = {}
        for name, v in self.metrics.items():
            good = v[self.ok]
            out[name] = ({"median": float(np.median(good)), "p95": float(np.percentile(good, 95)),
                          "max": float(good.max())} if good.size else {"median": math.nan, "p95": math.nan,
                                                                         "max": math.nan})
        return out


def monte_carlo(n: int, spread: dict[str, float] | None = None, base: Params | None = None,
                seed: int = 0) -> list[Draw]:
    """``n`` draws of the plant parameters, each uniform in ``[1 - s, 1 + s]`` times ``base``.

    Parameters
    ----------
    n : number of draws.
    spread : parameter name (or ``"friction"`` for :data:`FRICTION_GROUP`, one common factor)
        -> relative half-width; default ``{"M": 0.2, "friction": 0.3}`` (+-20 % mass,
        +-30 % friction).
    base : nominal parameters (default canonical).
    seed : seed of :func:`numpy.random.default_rng` (the draws are reproducible).

    Raises
    ------
    ValueError for a bad ``n``, an unknown name or a half-width outside [0, 1).

    Examples
    --------
    >>> draws = monte_carlo(3, seed=1)
    >>> [round(d.params.M, 3) for d in draws]
    [1.919, 2.254, 1.638]
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    spread = {"M": 0.2, "friction": 0.3} if spread is None else dict(spread)
    base = Params.canonical() if base is None else base
    names = set(Params.names())
    for key, s in spread.items():
        if key not in GROUPS and key not in names:
            raise ValueError(f"spread: unknown parameter {key!r} (a Params field, 'friction' or 'A')")
        if not (isinstance(s, (int, float)) and 0 <= s < 1):
            raise ValueError(f"spread[{key!r}]: expected a relative half-width in [0, 1), got {s!r}")
    rng = np.random.default_rng(seed)
    factors = {k: rng.uniform(1 - s, 1 + s, n) for k, s in spread.items()}
    draws = []
    for i in range(n):
        changes = {}
        for key, f in factors.items():
            for name in GROUPS.get(key, (key,)):
                changes[name] = getattr(base, name) * f[i]
        try:
            draws.append(Draw(base.replace(**changes)))
        except ParameterError as exc:
            raise ValueError(f"draw {i}: {exc}") from exc
    return draws


def run_batch(scenario: Scenario, draws: Sequence[Draw | Params], executor: cf.Executor | None = None, *,
              workers: int | None = None, chunksize: int | None = None, progress=None) -> BatchResult:
    """Run every draw of ``scenario`` and return the per-run metrics.

    Parameters
    ----------
    scenario : the shared closed loop.
    draws : :class:`Draw` objects (a bare :class:`~pneucas.params.Params` means ``Draw(params)``).
    executor : any :class:`concurrent.futures.Executor` (``submit`` is all that is used); default
        a thread pool (compiled backend) or a process pool (VM) of ``workers`` workers.
    workers : size of the default pool (default ``os.cpu_count()``); ignored with ``executor``.
    chunksize : runs per task (default: about four tasks per worker).
    progress : ``progress(done, total)`` (runs), called in this thread as each task completes.

    Returns
    -------
    BatchResult; a run that leaves the physical domain, or whose parameters no plant step
    makes stable (:func:`pneucas.plant.step.plan`), is marked failed, not raised.

    Examples
    --------
    >>> res = run_batch(Scenario("smc", duration=0.1), monte_carlo(4), workers=2)
    >>> len(res), bool(res.ok.all())
    (4, True)
    """
    from .codegen.compiled import use_compiled

    draws = [d if isinstance(d, Draw) else Draw(d) for d in draws]
    for i, d in enumerate(draws):
        if not isinstance(d.params, Params):
            raise TypeError(f"draws[{i}]: expected a Draw or Params, got {type(d.params).__name__}")
        if d.params.flow_model != "nozzle":  # the scenario's one closed loop is built with the nozzle
            raise ValueError(f"draws[{i}]: flow_model {d.params.flow_model!r} is not supported by run_batch (nozzle only)")
        if d.gains is not None and (not isinstance(d.gains, Gains) or d.gains.controller != scenario.controller):
            raise ValueError(f"draws[{i}].gains: expected a Gains set for {scenario.controller!r}")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    if chunksize is not None and not (isinstance(chunksize, int) and chunksize >= 1):
        raise ValueError(f"chunksize: expected a positive integer, got {chunksize!r}")
    from .plant.step import plan

    n_workers = workers or os.cpu_count() or 1
    compiled = use_compiled(scenario.backend)
    size = chunksize or max(1, math.ceil(len(draws) / (4 * n_workers)))
    rows: list = [None] * len(draws)
    groups: dict = {}  # each draw runs with its own plant step, as simulate_closed_loop would run it
    for i, d in enumerate(draws):
        try:
            groups.setdefault(plan(d.params, scenario.dt, scenario.friction, scenario.substeps), []).append(i)
        except ValueError as exc:  # no stable step for this draw: a failed run, named
            rows[i] = (None, str(exc))
    chunks = [(step, idx[k:k + size]) for step, idx in groups.items() for k in range(0, len(idx), size)]
    t0 = time.perf_counter()
    own = executor is None
    if own:
        executor = (cf.ThreadPoolExecutor if compiled else cf.ProcessPoolExecutor)(max_workers=n_workers)
    try:
        futures = {executor.submit(_run_chunk, scenario, [draws[i] for i in idx], compiled, step): idx
                   for step, idx in chunks}
        done = sum(r is not None for r in rows)
        for f in completed(futures):  # not f.result() in turn: a Ctrl-C is handled within _pool.POLL s
            done += len(futures[f])
            if progress is not None:
                progress(done, len(draws))
        for f, idx in futures.items():
            for i, row in zip(idx, f.result()):
                rows[i] = row
    finally:
        if own:
            executor.shutdown()
    wall = time.perf_counter() - t0
    metrics = {m: np.array([r[0][m] if r[0] else math.nan for r in rows]) for m in METRICS}
    ok = np.array([r[0] is not None for r in rows], dtype=bool)
    return BatchResult(scenario, metrics, ok, tuple(r[1] for r in rows), wall)


# -- the work unit (module level, so that process pools and clusters can pickle it) ---------------

def _prepared(scenario: Scenario, compiled: bool, step):
    config = scenario._config()
    return _prepared_config(config[:5] + (tuple(sorted(config[5].items())),) + config[6:], compiled, step)


@functools.lru_cache(maxsize=8)
def _prepared_config(config: tuple, compiled: bool, step):
    from .closedloop import build_closed_loop
    from .simulate import step_count

    *names, options, alpha, dt, duration = config
    cl = build_closed_loop(*names, dict(options), alpha, dt, step=step)
    n = step_count(duration, dt)
    t = np.arange(n + 1) * dt
    if compiled:
        from .codegen.compiled import compiled_trajectory

        runner = compiled_trajectory(cl.step, cl.outputs)
    else:
        horizon, outputs = cl.horizon(n), cl.outputs.map(n + 1)

        def runner(X0, t, args):
            X = np.hstack([X0[:, None], np.asarray(horizon(X0, t[None, :-1], *args))])
            return X, np.asarray(outputs(X, t[None, :], *args))
    return cl, t, runner


def _run_chunk(scenario: Scenario, chunk: list[Draw], compiled: bool, step) -> list[tuple[dict | None, str]]:
    from .simulate import check_trajectory

    cl, t, runner = _prepared(scenario, compiled, step)
    pc = scenario.controller_params.vector()
    sig = {name: i for i, name in enumerate(cl.signals)}
    out = []
    for d in chunk:
        gains = scenario.gains if d.gains is None else d.gains
        X0 = cl.initial_state(d.params, scenario.controller_params, gains)
        X, Y = runner(X0, t, (d.params.vector(), pc, gains.vector()))
        try:
            check_trajectory(t, X, cl.states, closed_loop=True)
            check_trajectory(t, Y, cl.signals, closed_loop=True)
        except SimulationError as exc:
            out.append((None, str(exc)))
            continue
        e, u = Y[sig["e"]], Y[sig["u"]]
        out.append(({"rms_e": float(np.sqrt(np.mean(e * e))), "max_abs_e": float(np.max(np.abs(e))),
                     "final_abs_e": float(abs(e[-1])), "rms_u": float(np.sqrt(np.mean(u * u))),
                     "max_abs_u": float(np.max(np.abs(u))), "max_abs_x_p": float(np.max(np.abs(X[4])))}, ""))
    return out
