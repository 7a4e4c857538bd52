"""Gain tuning with IPOPT over a simulated tracking cost.

Formulation.  Decision variables are the logarithms of the tuned gains (bounds from the spec),
so every gain stays positive and the problem is scaled.  The cost is the mean over runs
(references x parameter scenarios) of ``mean_k(w_e e_k^2 + w_u u_k^2 + w_du ((u_k - u_{k-1})/dt)^2)``
along the sampled closed loop of :mod:`pneucas.closedloop` (samples from the spec's ``settle``
on: the start-up transient is not costed), divided by its value at the start.

*Single shooting*: the cost is one CasADi expression of the gains through the whole RK4
horizon (``mapaccum``), differentiated exactly by CasADi's reverse-mode AD.  Multiple shooting
would add the closed-loop state at every sample as variables and defect constraints — tens of
thousands of variables for a handful of gains.  Single shooting needs the loop linearized
along the start run to be stable; where it is not (a loop that chatters: the sensitivities to the
gains grow without bound over the horizon and the gradient overflows), IPOPT stops at once and
:func:`tune` says why.  IPOPT minimizes
``log(J/J_start)`` (same minimizer, tolerances relative to the cost) with the exact gradient
and a limited-memory Hessian.

Compiled.  The per-run costs (smoothed and exact) and the smoothed cost's reverse-mode
gradient are generated C (:mod:`pneucas.tuning.compiled`), compiled once per structure; the
scenarios of a reference are one CasADi thread map over the compiled Function (IPOPT itself
runs in this thread).  Without a C compiler the same Functions run on the VM.

Smoothing.  While optimizing, every non-smooth operation of the closed-loop step (sign, |.|,
deadband and saturation min/max, flow switching, the nozzle's sqrt at equal pressures, a
sensor's quantizer) is replaced by a smooth surrogate (:mod:`pneucas.tuning.smooth`) of width
``delta`` times its argument's RMS along the start run.

Tracking the exact problem (:func:`tune`).  The smoothed optimum need not lower the exact
cost (the surrogate removes most of the chattering in du/dt), so the exact-plant cost of every
IPOPT iterate is evaluated too and the best exact point is the result; IPOPT stops after
``patience`` iterations without a new exact best (by 1 %); while the exact cost is not below the
start's, IPOPT continues at the smaller widths of ``homotopy``; Nelder-Mead then polishes on
the exact plant (``polish`` evaluations, start simplex ``polish_step``), the whole search when
no width gave a finite gradient.  A set whose exact cost is not below the start's, or that
diverges or touches an end stop in any run (:func:`judge_runs`, :mod:`pneucas.runcheck`), is
never returned as tuned.

Ctrl-C.  CasADi swallows exceptions raised inside callbacks (IPOPT then ends with
"NonIpopt_Exception_Thrown"), so while IPOPT runs SIGINT only sets a flag, read by the
iteration callback, which asks IPOPT to stop; outside IPOPT it raises ``KeyboardInterrupt``
as usual.  Both end in :class:`TuningInterrupted` (or, with ``best_so_far``, a result labelled
interrupted).

For DAB-SMC the leading principal minors of the derived Q (:mod:`pneucas.lyapunov.sylvester`),
normalized by their values without the sliding surface, ``m1/k1``, ``m2/(k1 k2)``,
``m3/(k1 k2 k3)`` (scale-free; 1 for Gamma1 = Gamma2 = 0 up to the tiny ``a^2/(4 k2 k3)``), are
constrained to ``>= sylvester_margin``: the surface may shrink det Q to that fraction, no less.
The constraint is first an extreme barrier (the cost is ``+inf`` outside, IPOPT cuts such steps
back) and an IPOPT constraint only near its margin or from an infeasible start: see :func:`minimize`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from .._ipopt import IterationCallback, SigintFlag
from ..closedloop import build_closed_loop
from ..gains import Gains
from ..lyapunov.sylvester import sylvester
from ..plant.step import plan
from ..result import SimResult
from ..runcheck import RunCheck, judge
from .compiled import cost_of, run_costs
from .smooth import argument_scales
from .spec import SpecError, TuningSpec

__all__ = ["TuningResult", "TuningError", "TuningInterrupted", "Minimum", "Problem", "minimize", "tune", "build_problem",
           "cost_function", "exact_cost", "run_cost", "judge_runs"]


class TuningError(RuntimeError):
    """IPOPT failed, the exact-plant cost of the result is not below the start's, or the result
    diverges or rides an end stop in a run (:func:`judge_runs`)."""


@dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`tune`.

    ``gains``: the tuned set (start values where not tuned); ``status``: IPOPT's return status;
    ``cost_start``/``cost_final``: smoothed cost (absolute, not normalized) at the start and end;
    ``exact_start``/``exact_final``: the same cost on the exact plant; ``history``: one
    ``(iteration, cost, constraint violation, elapsed s)`` per IPOPT iteration; ``checks``: the
    result judged on every run (:func:`judge_runs`; empty when interrupted).
    """

    gains: Gains
    status: str
    success: bool
    iterations: int
    cost_start: float
    cost_final: float
    exact_start: float
    exact_final: float
    wall_time: float
    history: list = field(default_factory=list)
    stages: list = field(default_factory=list)
    polish_evaluations: int = 0
    exact_evaluations: int = 0
    compiled: bool = False
    generate_time: float = 0.0
    compile_time: float = 0.0
    improved: bool = True
    interrupted: str = ""
    checks: tuple = ()


def _runs(spec: TuningSpec):
    if spec.first_costed >= round(spec.horizon / spec.dt):
        raise SpecError(f"settle: {spec.settle!r} s leaves no sample of the {spec.horizon!r} s horizon to cost")
    nominal = spec.nominal  # the controller's model; the scenarios perturb the plant
    alpha = spec.base.observer.get("alpha", 1.4)
    plants = spec.plant_params()
    step = plan(plants, spec.dt, spec.friction)  # one plant step stable for every scenario (stiff seals)
    loops = {r: build_closed_loop(spec.controller, r, spec.friction, spec.compensation, spec.observer,
                                  spec.base.options, alpha, spec.dt, spec.sensors,
                                  flow_model=spec.plant_nominal.flow_model, step=step) for r in spec.references}
    return nominal, loops, plants


def run_cost(e, u, w: dict, dt: float):
    """Per-run cost ``mean(w_e e^2 + w_u u^2) + w_du mean((du/dt)^2)`` (works on arrays and MX)."""
    n = e.shape[1] if hasattr(e, "shape") and len(e.shape) == 2 else len(e)
    return cost_of(e, u, [w["e"], w["u"], w["du"]], dt, n)


def _exact_runs(spec: TuningSpec, gains: Gains):
    """Every run of the spec on the exact plant, run by run on the CasADi VM through
    :meth:`ClosedLoop.horizon`: yields ``(reference, scenario, plant, loop, X, Y)`` (states and
    logged signals at the samples ``0..n``)."""
    nominal, loops, plants = _runs(spec)
    n = int(round(spec.horizon / spec.dt))
    for ref, cl in loops.items():
        H = cl.horizon(n)
        T = cl.step_inputs(np.arange(n + 1) * spec.dt)
        for sc, pp in zip(spec.scenarios, plants):
            w = (pp.vector(), nominal.vector(), gains.vector())
            x0 = cl.initial_state(pp, nominal, gains)
            X = np.hstack([x0[:, None], np.asarray(H(x0, T[:, :-1], *w))])
            yield ref, sc, pp, cl, X, np.asarray(cl.outputs.map(n + 1)(X, T, *w))


def exact_cost(spec: TuningSpec, gains: Gains) -> float:
    """The spec's cost for ``gains`` on the exact (non-smoothed) plant; ``inf`` if a run fails.

    Evaluated run by run on the CasADi VM (:func:`_exact_runs`: a second method, independent of
    the generated cost Functions of :mod:`pneucas.tuning.compiled`).
    """
    total = []
    for _, _, _, cl, _, Y in _exact_runs(spec, gains):
        i_e, i_u = cl.signals.index("e"), cl.signals.index("u")
        if not np.all(np.isfinite(Y[[i_e, i_u]])):
            return float("inf")
        k0 = spec.first_costed
        total.append(float(run_cost(ca.DM(Y[None, i_e, k0:]), ca.DM(Y[None, i_u, k0:]), spec.weights, spec.dt)))
    return float(np.mean(total))


def judge_runs(spec: TuningSpec, gains: Gains) -> list[tuple[str, str, RunCheck]]:
    """``(reference, scenario name, check)`` of ``gains`` on every run of the spec: the exact
    plant over the spec's horizon, judged by :func:`pneucas.runcheck.judge` against that run's
    plant, errors and the last quarter from ``settle`` on."""
    out = []
    t = np.arange(int(round(spec.horizon / spec.dt)) + 1) * spec.dt
    for ref, sc, pp, cl, X, Y in _exact_runs(spec, gains):
        res = SimResult(t, cl.states + cl.signals, np.vstack([X, Y]).T)
        out.append((str(ref), sc.get("name", ""), judge(res, pp, settle=spec.settle)))
    return out


@dataclass(frozen=True)
class Problem:
    """The tuning problem of a spec in log-gains ``theta``.

    ``smoothed``: Function ``(theta, delta) -> J`` (mean over references x scenarios, surrogate
    widths ``delta`` x the argument scales of the start run); ``exact``: ``theta -> J`` on the
    exact plant; ``theta0``/``lbx``/``ubx``: start and log-bounds; ``constraints``: Sylvester
    Function or None; ``compiled``: whether C is used; ``generate_time``/``compile_time``: s.
    """

    smoothed: ca.Function
    exact: ca.Function
    theta0: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    constraints: ca.Function | None
    compiled: bool
    generate_time: float
    compile_time: float
    threads: int


def _threads(runs: int) -> int:
    """Threads for the ``runs`` scenarios of a reference: the idle cores, at least 1.  On a busy
    machine a thread map costs more CPU than the serial loop and gains no wall time
    (``bench/bench_tuning_gradient.py``)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(runs, int(_idle_cores(cores) + 0.5)))


def _idle_cores(cores: int, window: float = 0.1) -> float:
    """Cores that other processes leave idle now: from ``/proc/stat`` over ``window`` s, the idle
    share plus this process's own share (``/proc/self/stat``: jiffies of the work just done are
    still charged inside the window), times the CPUs counted there (Linux); elsewhere ``cores``
    minus the 1-minute load average, which lags by a minute (it still counts a process that has
    just ended, e.g. a previous tuning run)."""
    def sample():
        with open("/proc/stat", encoding="ascii") as f:
            lines = f.read().splitlines()
        with open("/proc/self/stat", encoding="ascii") as f:
            own = f.read().rsplit(")", 1)[1].split()
        values = [float(v) for v in lines[0].split()[1:]]
        cpus = sum(1 for line in lines if line.startswith("cpu") and line[3:4].isdigit())
        # idle + iowait + own utime + stime, total (jiffies), CPUs counted
        return values[3] + values[4] + float(own[11]) + float(own[12]), sum(values), cpus
    try:
        free0, total0, _ = sample()
        time.sleep(window)
        free1, total1, cpus = sample()
        return min(cores, cpus * (free1 - free0) / max(total1 - total0, 1.0))
    except (OSError, ValueError, IndexError):
        return cores - (os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0)


def build_problem(spec: TuningSpec, backend: str | None = None) -> Problem:
    """Build the tuning problem (see the module docstring); ``backend`` "compiled" (default, or
    ``$PNEUCAS_BACKEND``), or "vm"."""
    backend = os.environ.get("PNEUCAS_BACKEND", "compiled") if backend is None else backend
    nominal, loops, plants = _runs(spec)
    names = list(spec.bounds)
    base = spec.base
    theta, delta = ca.MX.sym("theta", len(names)), ca.MX.sym("delta")
    g_vec = ca.vertcat(*[ca.exp(theta[names.index(n)]) if n in names else base.values[n] for n in base.values])
    n = int(round(spec.horizon / spec.dt))
    t = np.arange(n + 1) * spec.dt
    pc = nominal.vector()
    P = np.column_stack([pp.vector() for pp in plants])
    w = np.array([spec.weights[k] for k in ("e", "u", "du")])
    threads = _threads(len(plants))
    smoothed, exact, gen, comp, compiled = [], [], 0.0, 0.0, True
    for cl in loops.values():
        T = cl.step_inputs(t)
        X0 = np.column_stack([cl.initial_state(pp, nominal, base) for pp in plants])
        # smoothing scales from the exact start run on the nominal plant
        x0 = cl.initial_state(nominal, nominal, base)
        X_start = np.hstack([x0[:, None], np.asarray(cl.horizon(n)(x0, T[:, :-1], pc, pc, base.vector()))])
        samples = [X_start, T, pc[:, None], pc[:, None], base.vector()[:, None]]
        s_step = argument_scales(cl.step, [samples[0][:, :-1], samples[1][:, :-1], *samples[2:]])
        s_out = argument_scales(cl.outputs, samples)
        rc = run_costs(cl, n, s_step, s_out, backend, spec.first_costed)
        gen, comp, compiled = gen + rc.generate_time, comp + rc.compile_time, compiled and rc.compiled
        eps = np.array([s_step[k] for k in rc.step_ids] + [s_out[k] for k in rc.output_ids])
        common = (ca.repmat(g_vec, 1, len(plants)), X0, np.tile(T, (1, len(plants))), P,
                  np.tile(pc[:, None], (1, len(plants))))
        wm = np.tile(w[:, None], (1, len(plants)))
        par = ("thread", threads) if threads > 1 else ("serial",)
        smoothed.append(ca.sum2(rc.smoothed.map(len(plants), *par)(*common, ca.repmat(delta * eps, 1, len(plants)), wm)))
        exact.append(ca.sum2(rc.exact.map(len(plants), *par)(*common, wm)))
    runs = len(loops) * len(plants)
    J = ca.Function("tuning_cost", [theta, delta], [sum(smoothed) / runs], ["theta", "delta"], ["J"])
    E = ca.Function("tuning_exact_cost", [theta], [sum(exact) / runs], ["theta"], ["J"])
    theta0 = np.log([base.values[k] for k in names])
    lbx = np.log([spec.bounds[k][0] for k in names])
    ubx = np.log([spec.bounds[k][1] for k in names])
    con = None
    if spec.controller == "dabsmc":
        gv = dict(zip(base.values, ca.vertsplit(g_vec)))
        _, m = sylvester("derived")(gv["k1"], gv["k2"], gv["k3"], gv["Gamma1"], gv["Gamma2"], nominal.A2, nominal.M)
        k1, k2, k3 = gv["k1"], gv["k2"], gv["k3"]
        normalized = ca.vertcat(m[0] / k1, m[1] / (k1 * k2), m[2] / (k1 * k2 * k3))
        con = ca.Function("sylvester_normalized", [theta], [normalized], ["theta"], ["minors"])
    return Problem(J, E, theta0, lbx, ubx, con, compiled, gen, comp, threads)


def cost_function(spec: TuningSpec, backend: str | None = None):
    """``(J, theta0, lbx, ubx, constraints)``: the smoothed cost ``J(theta)`` at the spec's
    ``delta`` (not normalized), the start ``theta0 = log(gains)``, log-bounds, and the Sylvester
    constraint Function ``theta -> normalized minors`` (None unless DAB-SMC)."""
    p = build_problem(spec, backend)
    theta = ca.MX.sym("theta", p.theta0.size)
    J = ca.Function("tuning_cost", [theta], [p.smoothed(theta, spec.delta)], ["theta"], ["J"])
    return J, p.theta0, p.lbx, p.ubx, p.constraints


class _Progress(IterationCallback):
    """IPOPT iteration callback: one line per iteration, keeps every feasible iterate and the
    best one; asks IPOPT to stop (returns 1) once Ctrl-C was pressed (``stop.is_set()``)."""

    def __init__(self, nx, constraints, scale, margin, report, stop, monitor):
        self.constraints, self.scale, self.margin, self.report, self.stop = constraints, scale, margin, report, stop
        self.monitor, self.monitor_stop = monitor, False
        self.t0, self.k, self.history, self.best, self.iterates = time.perf_counter(), 0, [], None, []
        super().__init__("tuning_progress", nx, 0)

    def eval(self, arg):
        try:
            return self._record(arg)
        except KeyboardInterrupt:  # raised by ``report`` itself (CasADi would swallow it): stop
            self.stop.set()
            return [1]

    def _record(self, arg):
        if self.stop.is_set():
            return [1]
        f = float(np.exp(float(self.value(arg, "f")))) * self.scale
        x = np.asarray(self.value(arg, "x")).ravel().copy()
        viol = _violation(self.constraints, x, self.margin)
        elapsed = time.perf_counter() - self.t0
        self.history.append((self.k, f, viol, elapsed))
        note = ""
        if viol <= 1e-7:  # IPOPT's own constraint handling (phase 2) relaxes bounds by ~1e-8
            self.iterates.append((self.k, x, f))
            if self.best is None or f < self.best[1]:
                self.best = (x, f)
            if self.monitor is not None:
                note, self.monitor_stop = self.monitor(self.k, x)
        self.report(f"iter {self.k:3d}  cost {f:.6e}  constraint violation {viol:.1e}  elapsed {elapsed:7.1f} s{note}")
        self.k += 1
        return [1 if self.stop.is_set() or self.monitor_stop else 0]


@dataclass(frozen=True)
class Minimum:
    """Outcome of :func:`minimize`: ``x`` (best point returned), IPOPT ``status``/``success``,
    ``iterations``, ``history``, ``best`` (best feasible iterate ``(x, f)`` or None) and
    ``iterates`` (every feasible iterate ``(k, x, f)``)."""

    x: np.ndarray
    status: str
    success: bool
    iterations: int
    history: list
    best: tuple | None
    iterates: list = field(default_factory=list)


IPOPT_DEFAULTS = {
    "hessian_approximation": "limited-memory",
    # A fixed, small barrier parameter: the objective is a log-cost whose useful changes are O(1);
    # the bounds' barrier at IPOPT's adaptive mu ~ 1 outweighed them and pulled the gains to the
    # middle of their box, into unstable loops.
    "mu_strategy": "monotone", "mu_init": 1e-3,
    # No watchdog: after 10 shortened line searches (the smoothed cost is rough at the scale of
    # IPOPT's steps) it accepted full steps that raised the cost up to 10^5-fold.
    "watchdog_shortened_iter_trigger": 0,
}
"""IPOPT options of :func:`minimize` (``[solver.ipopt]`` of a spec overrides them)."""


def _violation(constraints: ca.Function | None, x, margin: float) -> float:
    """``max(margin - constraints(x), 0)`` (0 when there are no constraints)."""
    if constraints is None:
        return 0.0
    return float(np.max(np.maximum(margin - np.asarray(constraints(x)).ravel(), 0.0)))


ACTIVE_FACTOR = 10.0
"""A constraint counts as (nearly) active once its value is below this multiple of the margin."""


def minimize(J: ca.Function, theta0, lbx, ubx, constraints: ca.Function | None = None, margin: float = 0.0,
             max_iter: int = 30, ipopt: dict | None = None, progress: Callable[[str], None] = lambda s: None,
             monitor: Callable | None = None) -> Minimum:
    """Minimize ``J(theta)`` with IPOPT — as ``log(J/J(theta0))``, so that IPOPT's tolerances
    are relative to the cost whatever its units — with the exact gradient by AD,
    limited-memory Hessian (:data:`IPOPT_DEFAULTS`), bounds ``lbx <= theta <= ubx`` and
    ``constraints(theta) >= margin``.

    Constraints, in two phases.  First as an *extreme barrier*: the objective is ``+inf``
    wherever a constraint is violated, so IPOPT cuts back any step that leaves the feasible set
    and every iterate satisfies them (an infeasible start skips this phase).  As IPOPT
    constraints from the start (slack formulation), the filter line search accepted steps that
    raised the cost up to 10^5-fold because they reduced the slacks' residual (issue 12 note).  A barrier alone
    stalls at an active constraint, so when the first phase ends with a constraint below
    :data:`ACTIVE_FACTOR` x ``margin``, IPOPT continues from there with the constraints as its
    own (``max_iter`` iterations more), converging to the KKT point on the boundary.

    ``monitor(k, x) -> (note, stop)``, if given, sees every feasible iterate; its note is
    appended to the progress line and ``stop`` ends the solve (status "Stopped_By_Monitor").
    Ctrl-C (SIGINT) stops IPOPT at the end of the current iteration; the status is then
    "Interrupted" (``x``: the best feasible iterate, or the start).
    """
    J0 = float(J(theta0))
    if not np.isfinite(J0) or J0 <= 0:
        raise TuningError(f"the start cost is {J0!r}: the start gains do not give a usable run")
    theta = ca.MX.sym("theta", len(theta0))
    f = ca.log(J(theta) / J0)  # log: scale-free, tolerances are relative
    with SigintFlag() as stop:
        cb = _Progress(len(theta0), constraints, J0, margin, progress, stop, monitor)
        opts = {"ipopt.max_iter": max_iter, "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                "iteration_callback": cb,
                "show_eval_warnings": False}  # a trial point past the stable region is IPOPT's to reject
        opts |= {f"ipopt.{k}": v for k, v in (IPOPT_DEFAULTS | (ipopt or {})).items()}
        x, iterations = np.asarray(theta0, dtype=float), 0
        if constraints is None or _violation(constraints, theta0, margin) == 0:
            nlp = {"x": theta, "f": f}
            if constraints is not None:  # phase 1: extreme barrier (short-circuit: no simulation outside)
                nlp["f"] = ca.if_else(ca.mmin(constraints(theta) - margin) >= 0, f, ca.inf, True)
            solver = ca.nlpsol("tune", "ipopt", nlp, opts)
            sol = solver(x0=theta0, lbx=lbx, ubx=ubx)
            x, iterations = np.asarray(sol["x"]).ravel(), int(solver.stats()["iter_count"])
        if (constraints is not None and not stop.is_set() and not cb.monitor_stop
                and np.min(np.asarray(constraints(x)).ravel()) < ACTIVE_FACTOR * margin):
            solver = ca.nlpsol("tune_active", "ipopt", {"x": theta, "f": f, "g": constraints(theta)}, opts)
            sol = solver(x0=x, lbx=lbx, ubx=ubx, lbg=margin, ubg=ca.inf)
            x, iterations = np.asarray(sol["x"]).ravel(), iterations + int(solver.stats()["iter_count"])
    stats = solver.stats()
    if stop.is_set():
        x = cb.best[0] if cb.best is not None else np.asarray(theta0, dtype=float)
        return Minimum(x, "Interrupted", False, cb.k, cb.history, cb.best, cb.iterates)
    if cb.monitor_stop:
        return Minimum(np.asarray(cb.iterates[-1][1]), "Stopped_By_Monitor", True, cb.k, cb.history, cb.best, cb.iterates)
    return Minimum(x, stats["return_status"], bool(stats["success"]), iterations, cb.history, cb.best, cb.iterates)


class TuningInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`tune` without ``best_so_far`` (the message says where it stopped)."""


PATIENCE_GAIN = 0.01
"""Relative decrease of the best exact-plant cost that counts as progress for ``patience``."""


class _Search:
    """Bookkeeping of a tuning run: the best exact-plant point so far and the counts."""

    def __init__(self, problem: Problem, progress):
        self.p, self.progress, self.evaluations, self.iterations = problem, progress, 0, 0
        self.best = None  # (theta, exact cost, where)

    def monitor(self, stage: str, patience: int):
        """IPOPT monitor: the exact-plant cost of every iterate; stop after ``patience`` iterations
        without a new best exact cost at least :data:`PATIENCE_GAIN` below the previous best
        (0: never).  Smaller new bests are kept, but do not reset the count: on a surrogate that
        has converged away from the exact optimum they came at 0.01-0.1 % per iteration."""
        since = [0]

        def look(k, x):
            before = self.best[1]
            value = self.exact(x, f"{stage}, iteration {k}")
            since[0] = 0 if value < before * (1 - PATIENCE_GAIN) else since[0] + 1
            stop = bool(patience) and since[0] >= patience
            return f"  exact {value:.6e}" + (f" (no new best by {PATIENCE_GAIN:.0%} for {patience} iterations: stop)"
                                             if stop else ""), stop

        return look

    def exact(self, theta, where: str) -> float:
        """Exact-plant cost at ``theta`` (``inf`` if not finite); keeps the best point."""
        self.evaluations += 1
        value = float(self.p.exact(theta))
        value = value if np.isfinite(value) else float("inf")
        if self.best is None or value < self.best[1]:
            self.best = (np.asarray(theta, dtype=float).copy(), value, where)
        return value


def _polish(search: _Search, spec: TuningSpec, budget: int, step: float) -> int:
    """Nelder-Mead on the exact-plant cost from the best point so far (start simplex: each
    log-gain moved by ``step``), within the log-bounds and (DAB-SMC) the Sylvester constraint
    (infeasible points cost ``inf``); returns evaluations."""
    from scipy.optimize import minimize as nelder_mead

    p, count = search.p, [0]

    def f(theta):
        count[0] += 1
        if p.constraints is not None and np.any(np.asarray(p.constraints(theta)).ravel() < spec.sylvester_margin):
            return float("inf")
        return search.exact(theta, "polish")

    start = search.best[0]
    nelder_mead(f, start, method="Nelder-Mead", bounds=list(zip(p.lbx, p.ubx)),
                options={"maxfev": budget, "initial_simplex": _simplex(start, p.lbx, p.ubx, step), "xatol": 1e-4,
                         "fatol": 0.0})
    return count[0]


def _simplex(x, lbx, ubx, step: float):
    """Nelder-Mead start simplex: ``x`` and ``x`` with each log-gain moved by ``step`` (0.05: a
    gain 5 % up) towards the inside of its bounds."""
    pts = [np.asarray(x, dtype=float)]
    for i in range(len(x)):
        y = pts[0].copy()
        y[i] = y[i] + step if y[i] + step <= ubx[i] else y[i] - step
        pts.append(np.clip(y, lbx, ubx))
    return np.array(pts)


def tune(spec: TuningSpec, progress: Callable[[str], None] = lambda s: None, best_so_far: bool = False,
         backend: str | None = None) -> TuningResult:
    """Tune ``spec``; see the module docstring.

    IPOPT minimizes the smoothed cost at ``delta``, then, while the exact-plant cost of the best
    iterate is not below the start's or IPOPT failed, from the best exact point at the smaller
    widths of ``smoothing.homotopy``; finally Nelder-Mead polishes on the exact plant
    (``solver.polish`` evaluations).  A width where IPOPT stops before its first step because
    the smoothed cost's gradient at its start point is not finite is recorded as
    :data:`NO_GRADIENT` (said in ``progress``) and does not count as an IPOPT failure, nor does a
    width whose smoothed cost at the start is not finite (:data:`NO_SMOOTHED`: IPOPT is not
    called); when every width is one of these, the polish alone is the result, labelled "IPOPT
    made no step".

    The result is judged on every run of the spec (:func:`judge_runs`: the exact plant over the
    horizon, ``result.checks``).

    Raises :class:`TuningError` when the result diverges or touches an end stop in any run (the
    message names the first such reference and scenario and says what happened), IPOPT fails or
    the exact-plant cost of the result is not below the start's, :class:`TuningInterrupted` on
    Ctrl-C; with ``best_so_far`` these return the best point instead, labelled as such in
    ``result.gains.label`` ("NOT tuned: ..."; ``result.success`` False, ``result.interrupted``,
    ``result.improved``).
    """
    t0 = time.perf_counter()
    search, stages, m, polish_evals = None, [], None, 0
    try:
        problem = build_problem(spec, backend)
        progress(f"cost: {'compiled C' if problem.compiled else 'CasADi VM (no C compiler)'}, {problem.threads} "
                 f"thread(s); code generation {problem.generate_time:.1f} s, compilation {problem.compile_time:.1f} s")
        search = _Search(problem, progress)
        exact_start = search.exact(problem.theta0, "start")
        x = problem.theta0
        for delta in (spec.delta, *spec.homotopy):
            J = _at_width(problem, delta)
            smoothed0, exact0 = float(J(x)), search.exact(x, search.best[2])
            ratio0 = smoothed0 / exact0
            progress(f"IPOPT at smoothing width delta = {delta:g}: smoothed/exact cost at its start {ratio0:.3f}")
            if not np.isfinite(smoothed0):  # the surrogate loop left the physical domain: IPOPT cannot start
                progress(f"delta = {delta:g}: {NO_SMOOTHED} ({smoothed0!r}; the exact-plant cost there is {exact0:.6e}): "
                         "the smoothed closed loop leaves the physical domain over the horizon; IPOPT cannot run at "
                         "this width")
                stages.append({"delta": delta, "status": NO_SMOOTHED, "iterations": 0, "ratio_start": ratio0,
                               "ratio_end": ratio0, "best_exact": search.best[1]})
                continue
            trial = minimize(J, x, problem.lbx, problem.ubx, problem.constraints, spec.sylvester_margin, spec.max_iter,
                             spec.ipopt, progress, search.monitor(f"delta {delta:g}", spec.patience))
            stopped_at_once = trial.status == "Invalid_Number_Detected" and not trial.iterations
            bad = _non_finite_gradient(J, x) if stopped_at_once else 0
            if bad:  # IPOPT stopped before its first step: say why, and keep the previous stage's outcome
                progress(f"delta = {delta:g}: {NO_GRADIENT} (the cost is; {bad} of {x.size} components are not): the "
                         f"sensitivities of the closed loop to the gains overflow over the {spec.horizon:g} s horizon "
                         "(the loop linearized along the run is unstable, as in a loop that chatters); IPOPT cannot "
                         "run at this width")
                stages.append({"delta": delta, "status": NO_GRADIENT, "iterations": 0, "ratio_start": ratio0,
                               "ratio_end": ratio0, "best_exact": search.best[1]})
                continue
            m = trial
            search.iterations += m.iterations
            if m.status == "Interrupted":
                raise KeyboardInterrupt
            ratio1 = float(J(m.x)) / search.exact(m.x, f"delta {delta:g}, final")
            stages.append({"delta": delta, "status": m.status, "iterations": m.iterations, "ratio_start": ratio0,
                           "ratio_end": ratio1, "best_exact": search.best[1]})
            progress(f"delta = {delta:g}: IPOPT {m.status}, smoothed/exact cost at its end {ratio1:.3f}; best exact "
                     f"cost so far {search.best[1]:.6e} ({search.best[2]}) vs {exact_start:.6e} at the start")
            if search.best[1] < exact_start and m.success:
                break
            x = search.best[0]  # not lower yet, or IPOPT failed (e.g. Invalid_Number_Detected): next width
        if spec.polish:
            before = search.best[1]
            polish_evals = _polish(search, spec, spec.polish, spec.polish_step)
            progress(f"Nelder-Mead polish on the exact plant: {polish_evals} evaluations, exact cost "
                     f"{before:.6e} -> {search.best[1]:.6e}")
    except KeyboardInterrupt:
        where = "before the first exact-plant evaluation" if search is None or search.best is None else \
            f"after {search.iterations} IPOPT iterations; best exact-plant cost so far {search.best[1]:.6e} " \
            f"({search.best[2]})"
        if not best_so_far or search is None or search.best is None:
            raise TuningInterrupted(f"{where}; no gains written" + (" (use --best-so-far to keep it)" if search else "")) from None
        return _result(spec, search, m, stages, polish_evals, t0, interrupted=where)
    return _result(spec, search, m, stages, polish_evals, t0, best_so_far=best_so_far)


NO_GRADIENT = "the smoothed cost's gradient at the start point is not finite"
"""Stage status when IPOPT stopped at once with Invalid_Number_Detected because of it."""

NO_SMOOTHED = "the smoothed cost at the start point is not finite"
"""Stage status when the smoothed (surrogate) loop fails at the start: IPOPT is not called."""


def _non_finite_gradient(J: ca.Function, x) -> int:
    """How many components of ``J``'s gradient at ``x`` are not finite."""
    return int(np.sum(~np.isfinite(np.asarray(J.factory("grad", ["theta"], ["grad:J:theta"])(x)))))


def _at_width(problem: Problem, delta: float) -> ca.Function:
    theta = ca.MX.sym("theta", problem.theta0.size)
    return ca.Function("tuning_cost", [theta], [problem.smoothed(theta, delta)], ["theta"], ["J"])


def _result(spec, search: _Search, m: Minimum | None, stages, polish_evals, t0, interrupted: str = "",
            best_so_far: bool = False) -> TuningResult:
    """The :class:`TuningResult` of the best exact-plant point; raises :class:`TuningError` when
    it is not a tuned set (and ``best_so_far`` is not given)."""
    p = search.p
    theta, exact_final, where = search.best
    exact_start = float(p.exact(p.theta0))
    status = "Interrupted" if interrupted else (m.status if m is not None else "not run")
    improved = exact_final < exact_start
    skips = {st["status"] for st in stages}
    skipped = bool(stages) and skips <= {NO_GRADIENT, NO_SMOOTHED}  # IPOPT made no step anywhere
    converged = skipped or (m is not None and m.success)
    if skipped:
        status = f"made no step ({' or '.join(sorted(skips))} at every width)"
    checks = () if interrupted else tuple(judge_runs(spec, _gains(spec, theta, "")))
    failed = next(((ref, name, c) for ref, name, c in checks if not c.ok), None)
    failure = "" if failed is None else (f"on reference {failed[0]}, scenario {failed[1]!r}, it "
                                         f"{'diverges' if failed[2].diverged else 'touches an end stop'}: "
                                         f"{failed[2].summary()}")
    if not interrupted and not best_so_far:
        if failure:
            raise TuningError(f"the best point is not a usable set: {failure}; no gains written (--best-so-far writes "
                              "it, labelled as not tuned)")
        if not converged:
            raise TuningError(f"IPOPT did not converge ({status}); rerun with --best-so-far to keep the best iterate")
        if not improved:
            raise TuningError(f"the exact-plant cost did not go down ({exact_final:.6e} at best vs {exact_start:.6e} at "
                              f"the start, smoothed/exact cost ratio at the end "
                              f"{stages[-1]['ratio_end'] if stages else float('nan'):.3f}); no gains written "
                              f"(--best-so-far writes the best point, labelled as not tuned)")
    if interrupted:
        label = f"INTERRUPTED (Ctrl-C {interrupted.split(';')[0]}), best so far, not a tuned set"
    elif failure:
        label = f"best so far, NOT tuned: {failure}"
    elif not improved:
        label = "best so far, NOT tuned: its exact-plant cost is not below the start's"
    elif not converged:
        label = f"best so far (IPOPT: {status}), exact-plant cost below the start's"
    else:
        label = f"IPOPT {status}" if skipped else f"IPOPT: {status}"
    gains = _gains(spec, theta, f"{label}; best point: {where}")
    return TuningResult(gains, status, converged and improved and not interrupted and not failure, search.iterations,
                        float(p.smoothed(p.theta0, spec.delta)), float(p.smoothed(theta, spec.delta)), exact_start,
                        exact_final, time.perf_counter() - t0, m.history if m is not None else [],
                        stages=stages, polish_evaluations=polish_evals, exact_evaluations=search.evaluations,
                        compiled=p.compiled, generate_time=p.generate_time, compile_time=p.compile_time,
                        improved=improved, interrupted=interrupted, checks=checks)


def _gains(spec: TuningSpec, x, label) -> Gains:
    tuned = {k: float(np.exp(v)) for k, v in zip(spec.bounds, x)}
    base = spec.base
    return Gains(base.controller, {**base.values, **tuned}, base.options, base.initial, base.observer,
                 f"pneucas tune {spec.source} ({label})")
