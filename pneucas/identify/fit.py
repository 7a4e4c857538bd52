"""Parameter identification from measured experiments: multiple shooting, IPOPT, Gauss-Newton intervals.

Problem.  Each experiment ``e`` is cut into segments of ``k`` samples.  The decision variables
are the fitted parameters in log form, ``theta_i = theta0_i exp(s_i)`` (relative changes, every
parameter of order one whatever its unit), and the plant state at every segment start (a
shooting node, scaled by a typical magnitude per state).  Each segment is integrated by the
project's RK4 step with the measured ``u`` held (:mod:`.model`); continuity of the state at
every node is an equality constraint.  The objective is ``0.5 sum_c sum_k ((y_c,k - x_c,k)/sigma_c)^2``
over the measured channels ``c`` (``x_p``, and ``P1, P2, v_p`` if measured), divided by the number
of residuals; ``sigma_c`` is the channel's noise level (given, or estimated by
:func:`.data.estimate_noise`).  IPOPT solves it with exact first and second derivatives from
CasADi (``nlpsol``).  ``F_S >= F_C`` is an inequality constraint when either is fitted; rules of
the parameter file (``C_d <= 1``, ``b < 1``, ``alpha <= r``) are bounds, and every parameter stays
within a factor 100 of its start.

Nodes start from the data: measured channels at the node samples; ``v_p`` (if not measured)
from a Savitzky-Golay derivative of ``x_p``; ``x_v`` from the valve model (2.1) driven by the
measured ``u``; ``z`` from the LuGre bristle equation (3.10) integrated along that velocity
(the relaxed deflection); unmeasured pressures from a simulation with the start parameters.

Intervals.  At the solution the single-shooting residual ``r(s, x0_e)`` (one trajectory per
experiment from its first node) is linearized: with the weighted Jacobian ``J``, the covariance
of ``(s, x0)`` is ``s_r^2 (J^T J)^-1``, ``s_r^2 = |r|^2/(N - n)`` the residual variance (so a
mis-stated noise level rescales the intervals instead of breaking them).  95 % intervals are
``theta exp(+-1.96 sd(s))`` (symmetric in log form).  The same Jacobian, taken at the start and
at the solution, decides identifiability: a parameter whose sensitivity is nil (after removing
what the initial states explain) or that is collinear with others (condition number of the
column-normalized sensitivity above ``1e7``) is reported by name and nothing is fitted.

References
----------
Thesis §6.5 (1) (F_S, F_C, v_s must be identified), (3.10), (2.1)-(2.23); CasADi's system
identification example (multiple shooting, Gauss-Newton via the residual Jacobian).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import friction as fr
from .._ipopt import IterationCallback, SigintFlag
from ..params import Params
from ..plant.step import plan
from .data import STATE_INDEX, Experiment, check_samples, estimate_noise
from .model import segment, simulate_held, trajectory

__all__ = ["identify", "IdentifyError", "FitError", "IdentResult", "FITTABLE", "Options"]

FITTABLE = ("sigma0", "sigma1", "sigma2", "v_s", "F_S", "F_C", "C_d", "C", "b", "m", "tau", "u_db", "k_v",
            "V01", "V02", "alpha", "M")
"""Parameter fields :func:`identify` can fit (friction, valve, dead volumes, polytropic alpha, mass)."""



def state_scale(start: Params) -> np.ndarray:
    """Typical magnitudes of ``x_v, P1, P2, v_p, x_p, z`` that the shooting nodes are divided by:
    1 mm, 100 kPa, 100 kPa, 0.1 m/s, 0.1 m, and the seal's own presliding deflection ``F_S/sigma0``
    (m) for the bristle state (8.6e-3 m for the thesis's seal, 2e-4 m for sigma0 = 1e5 N/m; a fixed
    1e-2 m left a stiff seal's z nodes 50x under-scaled)."""
    return np.array([1e-3, 1e5, 1e5, 0.1, 0.1, start.F_S / start.sigma0])
_COND_MAX = 1e7
POSITION_FLOOR = 2e-5
"""m: stage-1 noise floor of the position channel (see :func:`identify`)."""
_Z95 = 1.959963984540054


class IdentifyError(ValueError):
    """Identification cannot proceed (unknown, unfittable or undetermined parameter); one line."""


class FitError(RuntimeError):
    """The fit itself failed (IPOPT did not converge, the simulation left the physical domain)."""


@dataclass(frozen=True)
class Options:
    """Settings of :func:`identify`.

    Attributes
    ----------
    segment : samples per shooting segment (default 50: 50 ms at 1 kHz).
    noise : channel -> noise standard deviation (m, Pa, m/s); missing channels are estimated.
    max_iter : IPOPT iteration limit.
    tol : IPOPT tolerance.
    friction : plant friction model ("lugre").
    ipopt : further IPOPT options (name -> value).
    """

    segment: int = 50
    noise: dict = field(default_factory=dict)
    max_iter: int = 100
    tol: float = 1e-6
    friction: str = "lugre"
    ipopt: dict = field(default_factory=dict)

    def __post_init__(self):
        if not (isinstance(self.segment, int) and self.segment >= 2):
            raise ValueError(f"segment: expected an integer >= 2 samples, got {self.segment!r}")
        for c, v in self.noise.items():
            if c not in STATE_INDEX:
                raise ValueError(f"noise: unknown channel {c!r} (expected one of {', '.join(STATE_INDEX)})")
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"noise[{c!r}]: expected a positive standard deviation, got {v!r}")


@dataclass(frozen=True)
class IdentResult:
    """Outcome of :func:`identify`.

    Attributes
    ----------
    params : the complete parameter set with the fitted values.
    start : the start parameter set.
    names : fitted parameter names.
    values, lower, upper : fitted values and their 95 % intervals, in the fields' units.
    rel_sd : standard deviation of ``log(theta)`` (= relative standard deviation for small values).
    correlation : (n, n) correlation matrix of the fitted parameters.
    condition : condition number of the column-normalized sensitivity at the solution.
    noise : per experiment, channel -> sigma used for the weights.
    residual_scale : ``s_r``, RMS of the weighted residuals (about 1 if the noise levels are right).
    status, success, iterations, wall_time, cpu_time : IPOPT outcome and time, s.
    fits : per experiment ``(X_start, X_fit)``: simulated states (n+1, 6) with the start and the
        fitted parameters (single shooting from the fitted first node).
    history : per iteration ``(k, objective, max gap, values)``, ``k`` IPOPT's iteration number in
        its stage (0: the stage's start point).
    """

    params: Params
    start: Params
    names: tuple
    values: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    rel_sd: np.ndarray
    correlation: np.ndarray
    condition: float
    noise: tuple
    residual_scale: float
    status: str
    success: bool
    iterations: int
    wall_time: float
    cpu_time: float
    fits: tuple = field(repr=False)
    history: list = field(repr=False, default_factory=list)

    def table(self) -> str:
        """Fitted values with 95 % intervals, one line per parameter, and the correlation matrix."""
        lines = [f"{'name':<8} {'start':>13} {'fitted':>13} {'95 % interval':>29} {'rel. sd':>8}"]
        for i, n in enumerate(self.names):
            lines.append(f"{n:<8} {getattr(self.start, n):13.6g} {self.values[i]:13.6g} "
                         f"[{self.lower[i]:13.6g}, {self.upper[i]:13.6g}] {self.rel_sd[i]:8.2%}")
        lines.append("correlation:")
        lines.append(" " * 9 + "".join(f"{n:>8}" for n in self.names))
        for i, n in enumerate(self.names):
            lines.append(f"{n:<9}" + "".join(f"{c:8.3f}" for c in self.correlation[i]))
        return "\n".join(lines)


def _check_names(names, start: Params) -> tuple[str, ...]:
    names = tuple(names)
    if not names:
        raise IdentifyError("--fit: no parameter named")
    for n in names:
        if n not in Params.names():
            raise IdentifyError(f"--fit: unknown parameter {n!r} (fittable: {', '.join(FITTABLE)})")
        if n not in FITTABLE:
            raise IdentifyError(f"--fit: {n!r} is not identifiable from actuator data (fittable: {', '.join(FITTABLE)})")
        if not getattr(start, n) > 0:
            raise IdentifyError(f"--fit: start value of {n} is {getattr(start, n)!r}; fitting in log form needs > 0")
    if len(set(names)) != len(names):
        raise IdentifyError(f"--fit: a parameter is named twice ({', '.join(names)})")
    return names


def _bounds(names, start: Params):
    """Bounds on ``s = log(theta/theta0)``: a factor 100 either way, and the file's rules."""
    lo, hi = np.full(len(names), -math.log(100.0)), np.full(len(names), math.log(100.0))
    upper = {"C_d": 1.0, "b": 0.999, "alpha": start.r}
    lower = {"alpha": 1.0}
    for i, n in enumerate(names):
        v = getattr(start, n)
        if n in upper:
            hi[i] = min(hi[i], math.log(upper[n] / v))
        if n in lower:
            lo[i] = max(lo[i], math.log(lower[n] / v))
    return lo, hi


def _param_vector(s, names, start: Params):
    idx = {n: i for i, n in enumerate(Params.names())}
    base = start.vector()
    entries = [base[i] for i in range(base.size)]
    for j, n in enumerate(names):
        entries[idx[n]] = base[idx[n]] * ca.exp(s[j])
    return ca.vertcat(*entries)


def _initial_nodes(exp: Experiment, start: Params, friction: str) -> np.ndarray:
    """Guess of the state at every sample (n+1, 6) from the data (module docstring)."""
    sim = simulate_held(start.replace(x_p0=float(exp.y["x_p"][0]), **_start_pressures(exp)),
                        exp.u, exp.dt, friction)
    X = sim.copy()
    for c, i in STATE_INDEX.items():
        if c in exp.y:
            X[:, i] = exp.y[c]
    if "v_p" not in exp.y:
        win = min(31, exp.t.size - (1 - exp.t.size % 2))
        from scipy.signal import savgol_filter  # here, not at import: scipy.signal costs ~0.9 s per CLI start

        X[:, 3] = savgol_filter(exp.y["x_p"], win, 3, deriv=1, delta=exp.dt)
    # relaxed bristle deflection: z' = v - |v| z/g(v) (3.10) solved exactly for v held per sample
    v = X[:, 3]
    g = np.asarray(fr.lugre_g(v, start.F_C, start.F_S, start.v_s, start.sigma0), float).ravel()
    z = np.zeros_like(v)
    for k in range(v.size - 1):
        z_ss = math.copysign(g[k], v[k]) if v[k] else z[k]
        z[k + 1] = z_ss + (z[k] - z_ss) * math.exp(-abs(v[k]) * exp.dt / g[k])
    X[:, 5] = z
    return X


def _start_pressures(exp: Experiment) -> dict:
    return {k: float(exp.y[c][0]) for k, c in (("P1_0", "P1"), ("P2_0", "P2")) if c in exp.y}


class _Progress(IterationCallback):
    """IPOPT iteration callback: one progress line per iteration."""

    def __init__(self, nx, ng, n_gap, names, start_values, report):
        self.n_gap, self.names, self.start, self.report = n_gap, names, start_values, report
        self.k, self.history, self.t0 = 0, [], time.perf_counter()
        self.stage, self.rtol, self.settled, self.converged, self.last = "", 1e-8, 0, False, None
        self.stop = None  # a SigintFlag's event while the stages run: Ctrl-C stops IPOPT at the next iteration
        super().__init__("identify_progress", nx, ng)

    def eval(self, arg):
        f = float(self.value(arg, "f"))
        g = np.asarray(self.value(arg, "g")).ravel()
        values = self.start * np.exp(np.asarray(arg[0]).ravel()[:len(self.names)])
        gap = float(np.max(np.abs(g[:self.n_gap]))) if self.n_gap else 0.0
        if self.last is not None:
            _, v_prev = self.last
            # parameters and gaps only: near the solution IPOPT may alternate between two node sets
            # whose objectives differ in the 4th digit while the parameters agree to 1e-6
            still = np.max(np.abs(np.log(values / v_prev))) <= 100 * self.rtol
            self.settled = self.settled + 1 if still and gap <= 100 * self.rtol else 0
        self.last = (f, values)
        self.history.append((self.k, f, gap, values))
        shown = "  ".join(f"{n}={v:.5g}" for n, v in zip(self.names, values))
        self.report(f"{self.stage}iter {self.k:3d}  objective {f:.6e}  max gap {gap:.1e}  {shown}  "
                    f"({time.perf_counter() - self.t0:.1f} s)")
        self.k += 1
        self.converged = self.settled >= 2
        interrupted = self.stop is not None and self.stop.is_set()
        return [1 if self.converged or interrupted else 0]  # 1 asks IPOPT to stop


def _residuals(X, exp: Experiment, sigma: dict, relax=1.0):
    """Weighted residuals ``(x_c - y_c)/sigma_c`` of every measured channel (MX or DM); the position
    residual is multiplied by ``relax`` (1: the statistical weight; < 1 in the first stage)."""
    return ca.vertcat(*[((X[STATE_INDEX[c], :] - ca.DM(exp.y[c][None, :])) / sigma[c] * (relax if c == "x_p" else 1.0)).T
                        for c in exp.channels])


def _sensitivity(exps, sigmas, names, start, friction, k, scale):
    """Function ``(s, x0_1, ..., x0_E) -> (r, J)`` of the single-shooting weighted residuals."""
    s = ca.MX.sym("s", len(names))
    x0s = [ca.MX.sym(f"x0_{i}", 6) for i in range(len(exps))]
    p = _param_vector(s, names, start)
    r = ca.vertcat(*[_residuals(trajectory(friction, start.flow_model, e.dt, e.u, k, ca.diag(scale) @ x0, p,
                                           plan(start, e.dt, friction)), e, sg)
                     for e, sg, x0 in zip(exps, sigmas, x0s)])
    v = ca.vertcat(s, *x0s)
    return ca.Function("sensitivity", [s, *x0s], [r, ca.jacobian(r, v)])


def _analyse(r, J, names, n_fit, where: str):
    """Identifiability check and Gauss-Newton covariance of ``(s, x0)``; see the module docstring."""
    r, J = np.asarray(r).ravel(), np.asarray(J.full() if hasattr(J, "full") else J)
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
        raise FitError(f"the sensitivity of the residuals {where} is not finite (the simulation left the "
                            f"physical domain); start from better parameters")
    Jp, Jx = J[:, :n_fit], J[:, n_fit:]
    norms = np.linalg.norm(Jp, axis=0)
    U, sx, _ = np.linalg.svd(Jx, full_matrices=False)
    Q = U[:, sx > 1e-10 * sx.max()] if sx.size and sx.max() > 0 else U[:, :0]
    Jperp = Jp - Q @ (Q.T @ Jp)
    perp = np.linalg.norm(Jperp, axis=0)
    for i, n in enumerate(names):
        if norms[i] < 1e-6 or perp[i] < 1e-6 * norms[i]:
            why = "the residuals do not depend on it" if norms[i] < 1e-6 else "its effect equals a change of initial state"
            raise IdentifyError(f"the data cannot determine {n} ({why}; sensitivity {where} {perp[i]:.2g} in units "
                                f"of the noise); fix it or add an experiment that excites it")
    Jn = Jperp / perp
    _, sv, Vt = np.linalg.svd(Jn, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if cond > _COND_MAX:
        v = Vt[-1]
        involved = [names[i] for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.25]
        raise IdentifyError(f"the data cannot determine {', '.join(involved)} separately (their sensitivities are "
                            f"collinear {where}: condition number {cond:.2g}); fit fewer of them or add experiments")
    # covariance of (s, x0): pseudo-inverse over the well-determined directions of the x0 block
    d = np.linalg.norm(J, axis=0)
    d[d == 0] = 1.0
    _, sa, Va = np.linalg.svd(J / d, full_matrices=False)
    keep = sa > 1e-12 * sa[0]
    cov = (Va[keep].T / sa[keep] ** 2) @ Va[keep] / np.outer(d, d)
    dof = max(r.size - int(keep.sum()), 1)
    s2 = float(r @ r) / dof
    return cond, s2 * cov[:n_fit, :n_fit], math.sqrt(s2)


def _respecting_f_s(values: dict, start: Params, tol: float) -> dict:
    """``values`` with ``F_S >= F_C`` exact: IPOPT meets the constraint ``(F_S - F_C)/F_C >= 0`` only
    to its tolerance, so an active constraint may end a hair below it (and the parameter file would
    refuse the finished fit); a violation within ``10 tol`` relative is set onto the constraint
    (``F_S = F_C``), a larger one is left for :class:`~pneucas.params.Params` to refuse."""
    f_s, f_c = values.get("F_S", start.F_S), values.get("F_C", start.F_C)
    if f_s < f_c and (f_c - f_s) <= 10 * tol * start.F_C:
        values = values | ({"F_S": f_c} if "F_S" in values else {"F_C": f_s})
    return values


def identify(experiments: list[Experiment], fit, start: Params | None = None, options: Options | None = None,
             progress=None) -> IdentResult:
    """Fit the parameters ``fit`` to ``experiments`` (see the module docstring).

    Parameters
    ----------
    experiments : measured runs (:func:`.data.load_experiment`).
    fit : names of the fitted fields (:data:`FITTABLE`); the others stay at ``start``.
    start : start and fixed values (default canonical); its ``flow_model`` is the plant's.
    options : :class:`Options`.
    progress : callable taking one line per IPOPT iteration (default: silent).

    Returns
    -------
    IdentResult

    Raises
    ------
    IdentifyError
        Unknown, unfittable or undetermined parameter (a ``ValueError``: bad input).
    DataError
        More samples than fit in memory (:func:`.data.check_samples`).
    FitError
        IPOPT did not converge, or a sensitivity is not finite (a ``RuntimeError``).
    """
    start = Params.canonical() if start is None else start
    options = Options() if options is None else options
    names = _check_names(fit, start)
    if not experiments:
        raise IdentifyError("no experiment given")
    check_samples(sum(e.t.size for e in experiments))
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    k = options.segment
    sigmas = [{c: float(options.noise.get(c, estimate_noise(e.y[c]))) for c in e.channels} for e in experiments]
    guesses = [_initial_nodes(e, start, options.friction) for e in experiments]
    theta0 = np.array([getattr(start, n) for n in names])
    n_fit = len(names)

    scale = state_scale(start)
    sens = _sensitivity(experiments, sigmas, names, start, options.friction, k, scale)
    r0, J0 = sens(np.zeros(n_fit), *[g[0] / scale for g in guesses])
    _analyse(r0, J0, names, n_fit, "at the start")

    # -- the multiple-shooting NLP ------------------------------------------------------------
    s = ca.MX.sym("s", n_fit)
    p = _param_vector(s, names, start)
    lo_s, hi_s = _bounds(names, start)
    w, w0, lbw, ubw, gaps, res = [s], [np.zeros(n_fit)], [lo_s], [hi_s], [], []
    n_res = 0
    relax = ca.MX.sym("relax", len(experiments))
    for i_e, (e, sg, guess) in enumerate(zip(experiments, sigmas, guesses)):
        step = plan(start, e.dt, options.friction)  # the start's step: the split one for a stiff seal
        n = e.steps
        m, rest = divmod(n, k)
        node_idx = [j * k for j in range(m + 1)] + ([n] if rest else [])
        Sh = ca.MX.sym(f"S_{e.name}", 6, len(node_idx))
        S = ca.diag(scale) @ Sh
        U = ca.DM(e.u[None, :])
        parts = [S[:, 0]]
        if m:
            seg = segment(options.friction, start.flow_model, e.dt, k, step).map(m)
            S_end, X = seg(S[:, :m], U[:, :m * k], ca.repmat(p, 1, m))
            gaps.append(ca.vec((S_end - S[:, 1:m + 1]) / scale))
            parts.append(X)
        if rest:
            S_end, X = segment(options.friction, start.flow_model, e.dt, rest, step)(S[:, m], U[:, m * k:n], p)
            gaps.append((S_end - S[:, m + 1]) / scale)
            parts.append(X)
        res.append(_residuals(ca.horzcat(*parts), e, sg, relax[i_e]))
        n_res += len(e.channels) * (n + 1)
        w.append(ca.vec(Sh))
        w0.append((guess[node_idx] / scale).ravel())
        lo = np.tile([-np.inf, 1e-2, 1e-2, -np.inf, -np.inf, -np.inf], len(node_idx))  # pressures >= 1 kPa
        lbw.append(lo)
        ubw.append(np.full(lo.size, np.inf))
    r = ca.vertcat(*res)
    g = ca.vertcat(*gaps)
    n_gap = g.shape[0]
    lbg, ubg = [np.zeros(n_gap)], [np.zeros(n_gap)]
    if {"F_S", "F_C"} & set(names):
        i = Params.names().index
        g = ca.vertcat(g, (p[i("F_S")] - p[i("F_C")]) / start.F_C)
        lbg.append([0.0])
        ubg.append([np.inf])
    x = ca.vertcat(*w)
    f = 0.5 * ca.sumsqr(r) / n_res
    cb = _Progress(x.shape[0], g.shape[0], n_gap, names, theta0, progress or (lambda line: None))
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": options.max_iter,
            "ipopt.tol": options.tol, "ipopt.acceptable_tol": 1e3 * options.tol, "ipopt.acceptable_iter": 5,
            "iteration_callback": cb}
    opts |= {f"ipopt.{key}": val for key, val in options.ipopt.items()}
    solver = ca.nlpsol("identify", "ipopt", {"x": x, "f": f, "g": g, "p": relax}, opts)
    # Two stages: the encoder's sub-micrometre noise makes the statistically weighted position
    # residual dominate and the landscape rugged in (F_S, v_s); stage 1 weights x_p as if its noise
    # were >= POSITION_FLOOR, stage 2 restarts from there with the true weights (the intervals'
    # weights).  Stage 1 is skipped when no record is that precise.
    floor = np.array([min(1.0, sg["x_p"] / POSITION_FLOOR) for sg in sigmas])
    xs, bounds = np.concatenate(w0), dict(lbx=np.concatenate(lbw), ubx=np.concatenate(ubw),
                                          lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    iterations = 0
    stages = [(floor, 1e-4), (np.ones(len(experiments)), 1e-6)] if floor.min() < 1 else [(floor, 1e-6)]
    for stage, (weights, rtol) in enumerate(stages):
        cb.stage, cb.rtol, cb.settled, cb.last, cb.k = f"stage {stage + 1} ", rtol, 0, None, 0  # iter 0: the start
        with SigintFlag() as cb.stop:  # Ctrl-C: IPOPT stops, then one KeyboardInterrupt (no CasADi warning)
            sol = solver(x0=xs, p=weights, **bounds)
        if cb.stop.is_set():
            raise KeyboardInterrupt
        stats = solver.stats()
        status = "Converged (objective and parameters settled)" if cb.converged else stats["return_status"]
        iterations += int(stats["iter_count"])
        if not cb.converged and status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            raise FitError(f"IPOPT did not converge in stage {stage + 1} ({status}, {stats['iter_count']} "
                           f"iterations); try a better start (--params) or more iterations")
        xs = np.asarray(sol["x"]).ravel()
    s_hat = xs[:n_fit]
    offset = n_fit
    x0_hat = []
    for e in experiments:
        n_nodes = e.steps // k + 1 + (1 if e.steps % k else 0)
        x0_hat.append(xs[offset:offset + 6])
        offset += 6 * n_nodes

    # -- intervals at the solution --------------------------------------------------------------
    r1, J1 = sens(s_hat, *x0_hat)
    cond, cov, s_r = _analyse(r1, J1, names, n_fit, "at the solution")
    sd = np.sqrt(np.diag(cov))
    values = theta0 * np.exp(s_hat)
    corr = cov / np.outer(sd, sd)
    fitted = start.replace(**_respecting_f_s(dict(zip(names, map(float, values))), start, options.tol))
    fits = tuple((simulate_held(start, e.u, e.dt, options.friction, x0 * scale),
                  simulate_held(fitted, e.u, e.dt, options.friction, x0 * scale))
                 for e, x0 in zip(experiments, x0_hat))
    return IdentResult(fitted, start, names, values, values * np.exp(-_Z95 * sd), values * np.exp(_Z95 * sd), sd,
                       corr, cond, tuple(sigmas), s_r, status, True, iterations,
                       time.perf_counter() - t_wall, time.process_time() - t_cpu, fits, cb.history)
