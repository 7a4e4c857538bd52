"""IPOPT with exact derivatives vs derivative-free and finite-difference baselines, same cost.

One spec (by default ``tuning/dabsmc.toml``, the DAB-SMC problem: 10 tuned gains, 2 references x 3 scenarios,
its 20 s horizon, bounds, weights, options and smoothing; ``--spec``/``--horizon`` change it), one smoothed
cost ``J(theta)`` from :func:`pneucas.tuning.engine.cost_function` (log gains) through the
compiled C of :mod:`pneucas.tuning.compiled` — the same compiled simulation for all three
methods — one start (the spec's base gains), bounds only (no Sylvester constraint, which the
scipy methods cannot take), minimized by

(a) IPOPT through :func:`pneucas.tuning.engine.minimize` (exact reverse-mode gradient,
    L-BFGS Hessian, the spec's ``max_iter`` and ``[solver.ipopt]`` options),
(b) scipy Nelder-Mead on ``J`` with the same log-bounds (capped at ``--maxfev`` evaluations),
(c) scipy L-BFGS-B on ``J`` with a finite-difference gradient (scipy's 2-point default) and the
    same log-bounds (capped at ``--maxfev`` evaluations),

and, for reference (not a target: a different cost), (d) Nelder-Mead on the *exact-plant* cost,
which a derivative-free method can search without smoothing — what ``pneucas tune``'s polish does.

Simulations counted: every evaluation of ``J`` is one simulation of all runs (references x
scenarios) over the horizon; for IPOPT a gradient evaluation (one forward + one adjoint sweep)
is counted separately, and IPOPT's counts are read from the solver's own statistics (the
``casadi.nlpsol`` that ``minimize`` creates is recorded, nothing else is changed).

Reported: wall and CPU time, simulations (a gradient also as its cost in simulations, measured
here), final smoothed cost (and the exact-plant cost of the final gains), the ratios vs IPOPT,
and the time each method needed to first reach the other's final cost.  Targets: IPOPT reaches
an equal or lower cost, below the start's, in at most a tenth of the baseline's wall time, and
reaches Nelder-Mead's final cost at least 5x sooner than Nelder-Mead does.  A start whose
gradient is not finite is said in one line (the default problem's, since the spec pre-compensates
the valve deadband: its hand start chatters and the sensitivities overflow; a copy of the spec
without ``deadband_inverse``/``deadband_width``, passed as ``--spec``, is the problem where IPOPT
runs).  Timing depends on the machine and its load: compare ratios.

Times are CPU (``time.process_time``) and wall; ratios of both are printed as ``ratio`` lines.
Checks: every final cost is finite and no method ends above the start cost.  ``--quick``: a
0.1 s horizon, 2 IPOPT iterations, 6 evaluations per scipy method (checks, not timing).

Run: python bench/bench_tuning_baselines.py [--spec tuning/dabsmc.toml] [--horizon 6.0] [--maxfev 300] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import minimize as scipy_minimize

from pneucas.tuning import engine

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from timing import Clock, Report, load_average, spec_with_horizon  # noqa: E402

SOURCE = ROOT / "tuning" / "dabsmc.toml"


class Counted:
    """``J`` as a Python function of a NumPy vector, counting calls and keeping a trace."""

    def __init__(self, J):
        self.J, self.calls, self.trace, self.t0 = J, 0, [], None

    def __call__(self, x):
        f = float(self.J(np.asarray(x, dtype=float)))
        self.calls += 1
        self.trace.append((time.perf_counter() - self.t0, f if np.isfinite(f) else np.inf))
        return f if np.isfinite(f) else 1e300


def first_time_to_reach(trace, level):
    """Earliest elapsed time at which the trace's running minimum is <= level (None if never)."""
    best = np.inf
    for t, f in trace:
        best = min(best, f)
        if best <= level:
            return t
    return None


def central_difference(J, x, h):
    out = np.zeros(len(x))
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h
        out[i] = (float(J(x + e)) - float(J(x - e))) / (2 * h)
    return out


def run_ipopt(spec, J, theta0, lbx, ubx):
    solvers = []
    original = ca.nlpsol

    def recording_nlpsol(*args, **kwargs):
        s = original(*args, **kwargs)
        solvers.append(s)
        return s

    stamps = []
    engine.ca.nlpsol = recording_nlpsol  # engine uses `casadi.nlpsol`; record the solver object
    try:
        clock = Clock()
        m = engine.minimize(J, theta0, lbx, ubx, None, spec.sylvester_margin, spec.max_iter, spec.ipopt,
                            progress=lambda line: stamps.append(clock.read()[1]))
        cpu, wall = clock.read()
    finally:
        engine.ca.nlpsol = original
    stats = solvers[-1].stats()
    n_f = int(stats.get("n_call_nlp_f", 0)) + 1  # + the J(theta0) that minimize evaluates itself
    n_g = int(stats.get("n_call_nlp_grad_f", 0))
    trace = [(t, h[1]) for t, h in zip(stamps, m.history)]
    split = {k: float(stats.get(f"t_wall_{k}", 0.0)) for k in ("nlp_f", "nlp_grad_f", "total")}
    return {"name": "IPOPT (exact gradient)", "x": m.x, "cpu": cpu, "wall": wall, "f_evals": n_f, "g_evals": n_g,
            "status": m.status, "iterations": m.iterations, "trace": trace, "split": split}


def run_scipy(name, method, J, theta0, lbx, ubx, maxfev):
    counted = Counted(J)
    bounds = list(zip(lbx, ubx))
    opts = {"maxfev": maxfev, "xatol": 1e-6, "fatol": 0.0} if method == "Nelder-Mead" else \
        {"maxfun": maxfev, "maxiter": maxfev, "ftol": 1e-12, "gtol": 1e-12}
    clock = Clock()
    counted.t0 = time.perf_counter()
    res = scipy_minimize(counted, np.asarray(theta0, dtype=float), method=method, bounds=bounds, options=opts)
    cpu, wall = clock.read()
    return {"name": name, "x": np.asarray(res.x), "cpu": cpu, "wall": wall, "f_evals": counted.calls, "g_evals": 0,
            "status": str(res.message), "iterations": int(getattr(res, "nit", -1)), "trace": counted.trace}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, default=SOURCE, help="tuning spec (default tuning/dabsmc.toml)")
    ap.add_argument("--horizon", type=float, help="simulated horizon per run, s (default: the spec's)")
    ap.add_argument("--maxfev", type=int, default=300, help="cost evaluations allowed to each scipy method")
    ap.add_argument("--quick", action="store_true", help="0.1 s horizon, 2 IPOPT iterations, 6 evaluations")
    args = ap.parse_args(argv)
    if args.quick:
        args.horizon, args.maxfev = 0.1, 6
    report = Report()

    with tempfile.TemporaryDirectory() as tmp:
        spec = spec_with_horizon(args.spec, args.horizon, Path(tmp))
        if args.quick:
            spec = dataclasses.replace(spec, max_iter=2)
        t0 = time.perf_counter()
        J, theta0, lbx, ubx, _ = engine.cost_function(spec, "compiled")
        build = time.perf_counter() - t0
        t0 = time.perf_counter()
        J0 = float(J(theta0))
        one = time.perf_counter() - t0
        grad = J.factory("grad", ["theta"], ["grad:J:theta"])
        grad(theta0)  # build the derivative once for the timing below
        t0 = time.perf_counter()
        g0 = np.asarray(grad(theta0)).ravel()
        one_grad = time.perf_counter() - t0

        print(f"spec: {args.spec} with horizon {spec.horizon} s: {spec.controller}, "
              f"tuned {', '.join(spec.bounds)}, {len(spec.references) * len(spec.scenarios)} runs per simulation, "
              f"start {spec.base.label!r}, weights {spec.weights}, delta {spec.delta}, IPOPT {spec.ipopt}, "
              f"max_iter {spec.max_iter}")
        print(f"cost build {build:.2f} s (code generation and compilation, no compilation on a cache hit); one simulation (J) {one:.3f} s; one exact gradient {one_grad:.3f} s "
              f"({one_grad / one:.1f} simulations); start cost {J0:.6e}; {load_average()}")
        if not np.all(np.isfinite(g0)):
            print(f"the exact gradient of the smoothed cost at the start is not finite ({np.sum(~np.isfinite(g0))} of "
                  f"{g0.size} components; the cost is {J0:.6e}): the closed loop's sensitivities to the gains overflow "
                  f"over the {spec.horizon:g} s horizon, so IPOPT stops at once (Invalid_Number_Detected), as "
                  "`pneucas tune` says")

        results = [run_ipopt(spec, J, theta0, lbx, ubx)]
        results.append(run_scipy("scipy Nelder-Mead", "Nelder-Mead", J, theta0, lbx, ubx, args.maxfev))
        results.append(run_scipy("scipy L-BFGS-B (FD gradient)", "L-BFGS-B", J, theta0, lbx, ubx, args.maxfev))
        # for reference, not a target: Nelder-Mead needs no smoothing, so it can search the exact plant
        exact = engine.build_problem(spec, "compiled").exact
        E0 = float(exact(theta0))
        results.append(run_scipy("Nelder-Mead, exact plant", "Nelder-Mead", exact, theta0, lbx, ubx, args.maxfev))
        for r in results:
            r["final"] = float(J(r["x"]))
            g = np.asarray(grad(r["x"])).ravel()
            r["grad_check"] = [np.linalg.norm(central_difference(J, r["x"], h) - g) / np.linalg.norm(g)
                               for h in (1e-3, 1e-4, 1e-6)]
            tuned = {k: float(np.exp(v)) for k, v in zip(spec.bounds, r["x"])}
            r["exact"] = engine.exact_cost(spec, spec.base.replace(**tuned))

    ip = results[0]
    print()
    head = (f"{'method':30s} {'cpu [s]':>8s} {'wall [s]':>9s} {'sims (J)':>9s} {'grads':>6s} {'sim-eq':>7s} {'final cost':>13s} "
            f"{'exact-plant':>13s} {'wall/IPOPT':>10s} {'sims/IPOPT':>10s} {'cost/IPOPT':>10s}  status")
    print(head)
    print("-" * len(head))
    per_grad = one_grad / one
    ip_sims = ip["f_evals"] + ip["g_evals"] * per_grad
    for r in results:
        sims = r["f_evals"] + r["g_evals"] * per_grad
        print(f"{r['name']:30s} {r['cpu']:8.2f} {r['wall']:9.2f} {r['f_evals']:9d} {r['g_evals']:6d} {sims:7.0f} "
              f"{r['final']:13.6e} {r['exact']:13.6e} {r['wall'] / ip['wall']:10.2f} {sims / ip_sims:10.2f} "
              f"{r['final'] / ip['final']:10.6f}  {r['status']}")
    sp = ip["split"]
    print(f"(IPOPT: {ip['iterations']} iterations; 'sim-eq' counts a gradient as {per_grad:.1f} simulations (measured above); of its "
          f"{ip['wall']:.1f} s, {sp['nlp_f']:.1f} s in cost evaluations, {sp['nlp_grad_f']:.1f} s in gradients "
          f"({sp['nlp_grad_f'] / max(ip['g_evals'], 1):.2f} s each, including building the derivative once), "
          f"{ip['wall'] - sp['nlp_f'] - sp['nlp_grad_f']:.1f} s elsewhere)")
    print("gains: " + "; ".join(f"{r['name'].split(' (')[0]}: " + ", ".join(f"{k} = {np.exp(v):.5g}" for k, v in
                                                                         zip(spec.bounds, r["x"])) for r in results))
    print("local smoothness at the final points: |central FD - exact gradient| / |exact gradient| for log-gain "
          "steps h = 1e-3, 1e-4, 1e-6 (small: the cost is smooth at that scale)")
    for r in results:
        print(f"  {r['name']:30s} " + "  ".join(f"h={h:g}: {v:.2g}" for h, v in zip((1e-3, 1e-4, 1e-6), r["grad_check"])))
    print()
    met_all = True
    for r in results[1:3]:
        t_ip = first_time_to_reach(ip["trace"], r["final"])
        t_base = first_time_to_reach(r["trace"], ip["final"])
        lower = ip["final"] <= r["final"] * (1 + 1e-9)
        reach = "never" if t_ip is None else f"{t_ip:.2f} s"
        base_reach = "never" if t_base is None else f"{t_base:.2f} s"
        met = lower and ip["final"] < J0 and ip["wall"] <= r["wall"] / 10  # no progress at all meets nothing
        met_all &= met
        print(f"vs {r['name']}: IPOPT final cost {'<=' if lower else '>'} baseline's "
              f"({ip['final']:.6e} vs {r['final']:.6e}); IPOPT wall {ip['wall']:.2f} s vs {r['wall']:.2f} s "
              f"(1/{r['wall'] / ip['wall']:.1f}); IPOPT first reached the baseline's final cost at {reach}, the baseline "
              f"reached IPOPT's at {base_reach} -> target {'MET' if met else 'NOT met'}")
    print(f"target (IPOPT equal or lower cost in <= 1/10 of the wall time of each baseline): "
          f"{'MET' if met_all else 'NOT met'}")
    nm = results[1]
    t_ip, t_nm = first_time_to_reach(ip["trace"], nm["final"]), first_time_to_reach(nm["trace"], nm["final"])
    ratio = t_nm / t_ip if t_ip else float("nan")
    print(f"time to Nelder-Mead's final cost {nm['final']:.6e}: IPOPT {'never' if t_ip is None else f'{t_ip:.2f} s'}, "
          f"Nelder-Mead {t_nm:.2f} s -> " + (f"IPOPT {ratio:.1f}x sooner" if t_ip else "IPOPT did not reach it")
          + f"; target (>= 5x) {'MET' if t_ip is not None and ratio >= 5 else 'NOT met'}")
    ne = results[3]
    t_ne = first_time_to_reach(ne["trace"], ip["exact"])
    print(f"for reference (exact-plant cost, not the smoothed one IPOPT minimizes): Nelder-Mead on the exact plant "
          f"ends at {ne['exact']:.6e} in {ne['wall']:.2f} s ({ne['f_evals']} simulations), and reached the exact cost of "
          f"IPOPT's final gains ({ip['exact']:.6e}) at {'never' if t_ne is None else f'{t_ne:.2f} s'}; IPOPT took "
          f"{ip['wall']:.2f} s")
    for r in results[1:]:
        report.ratio(f"{r['name'].split(' (')[0].replace(' ', '_')}/ipopt", (r["cpu"], r["wall"]), (ip["cpu"], ip["wall"]))
    for r in results[:3]:
        report.check(f"final_cost[{r['name']}]", bool(np.isfinite(r["final"]) and r["final"] <= J0 * (1 + 1e-12)),
                     f"final smoothed cost {r['final']:.6e} vs start {J0:.6e}")
    report.check(f"final_cost[{ne['name']}]", bool(np.isfinite(ne["exact"]) and ne["exact"] <= E0 * (1 + 1e-12)),
                 f"final exact-plant cost {ne['exact']:.6e} vs start {E0:.6e}")
    return report.status


if __name__ == "__main__":
    sys.exit(main())
