"""Cost of one tuning gradient, in simulations: VM vs compiled, reverse vs forward mode, serial
vs threaded runs (the measurements behind the choices of :mod:`pneucas.tuning.compiled`).

Problem: ``tuning/dabsmc.toml`` (DAB-SMC, all 10 gains tuned, 3 scenarios per reference) over 6 s
at 1 ms by default (``--horizon``; the spec's own is 20 s: a simulation and a reverse gradient both
grow linearly with it, and so does the forward-mode C source, about 480 MB at 6 s).  For the
smoothed cost of one run:

- one simulation (the cost alone), VM and compiled;
- the gradient in all 10 gains by reverse mode (one adjoint sweep), VM and compiled;
- the gradient by forward mode (10 directional derivatives in one sweep) on the VM, and the
  size of the C source CasADi generates for it (not compiled: minutes at 6 s);

and for the runs of the spec's first reference (one per scenario), the mapped cost and gradient with ``map(m, "serial")`` and
``map(m, "thread", 2)``.  Every figure is the median of ``--repeat`` calls, wall and CPU time
(``time.process_time``, all threads of this process).  Compile times are reported apart.

Run: python bench/bench_tuning_gradient.py [--horizon 6.0] [--repeat 5] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from pneucas.codegen.csource import casadi_sources
from pneucas.tuning import engine
from pneucas.tuning.compiled import run_costs
from pneucas.tuning.smooth import argument_scales

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from timing import Report, spec_with_horizon  # noqa: E402

SOURCE = ROOT / "tuning" / "dabsmc.toml"


def timed(f, repeat):
    """Median wall and CPU seconds of ``repeat`` calls of ``f`` (after one warm-up call)."""
    f()
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        f()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--horizon", type=float, default=6.0, help="simulated horizon per run, s (default 6; the spec's is 20)")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per figure (median)")
    ap.add_argument("--quick", action="store_true", help="horizon 0.2 s, 1 repeat (a smoke test)")
    args = ap.parse_args(argv)
    if args.quick:
        args.horizon, args.repeat = 0.2, 1
    with tempfile.TemporaryDirectory() as tmp:
        spec = spec_with_horizon(SOURCE, args.horizon, Path(tmp))
        nominal, loops, plants = engine._runs(spec)
        cl = loops[spec.references[0]]
        n = int(round(spec.horizon / spec.dt))
        T = cl.step_inputs(np.arange(n + 1) * spec.dt)
        pc, g0 = nominal.vector(), spec.base.vector()
        x0 = cl.initial_state(nominal, nominal, spec.base)
        X = np.hstack([x0[:, None], np.asarray(cl.horizon(n)(x0, T[:, :-1], pc, pc, g0))])
        samples = [X[:, :-1], T[:, :-1], pc[:, None], pc[:, None], g0[:, None]]
        s_step, s_out = argument_scales(cl.step, samples), argument_scales(cl.outputs, [X, T, *samples[2:]])
        t0 = time.perf_counter()
        vm = run_costs(cl, n, s_step, s_out, "vm")
        t1 = time.perf_counter()
        comp = run_costs(cl, n, s_step, s_out, "compiled")
        eps = spec.delta * np.array([s_step[k] for k in comp.step_ids] + [s_out[k] for k in comp.output_ids])
        w = np.array([spec.weights[k] for k in ("e", "u", "du")])
        rest = (x0, T, pc, pc, eps, w)
        g = ca.MX.sym("g", g0.size)

        def gradient(f, mode):
            """The gradient as IPOPT gets it: the cost, then its derivative (one adjoint sweep, or
            one forward sweep with an identity seed in the gain directions)."""
            J = f(g, *rest)
            if mode == "reverse":
                return ca.Function("grad_reverse", [g], [ca.gradient(J, g)])
            F = f.forward(g0.size)
            seeds = [ca.DM.eye(g0.size)] + [ca.DM.zeros(a.shape[0] if np.ndim(a) else 1, g0.size * (a.shape[1] if np.ndim(a) == 2 else 1))
                                             for a in rest]
            return ca.Function("grad_forward", [g], [F(g, *rest, J, *seeds).T])

        # forward mode: the source CasADi generates for the horizon's forward derivative in all gain
        # directions (not compiled: at 6 s its compilation takes many minutes; the VM measures the mode)
        t2 = time.perf_counter()
        fwd_src, _ = casadi_sources([vm.smoothed, vm.smoothed.forward(g0.size)], "pneucas_tuning_fwd")
        t3 = time.perf_counter()
        rev_src, _ = casadi_sources([vm.smoothed, vm.smoothed.reverse(1), vm.exact], "pneucas_tuning")

        rows = []
        sim_vm = timed(lambda: vm.smoothed(g0, *rest), args.repeat)
        sim_c = timed(lambda: comp.smoothed(g0, *rest), args.repeat)
        grads = {}
        for name, f, mode, ref in (("VM, reverse", vm.smoothed, "reverse", sim_vm),
                                   ("VM, forward", vm.smoothed, "forward", sim_vm),
                                   ("compiled, reverse", comp.smoothed, "reverse", sim_c)):
            G = gradient(f, mode)
            grads[name] = np.asarray(G(g0)).ravel()
            rows.append((f"gradient ({name})", timed(lambda: G(g0), args.repeat), ref))
        rows.insert(0, ("simulation (VM)", sim_vm, sim_vm))
        rows.insert(1, ("simulation (compiled)", sim_c, sim_vm))

        # both runs of the spec: serial map vs thread map of the compiled cost and its gradient
        m = len(plants)
        P = np.column_stack([p.vector() for p in plants])
        X0 = np.column_stack([cl.initial_state(p, nominal, spec.base) for p in plants])
        mapped = {}
        for par in ("serial", "thread"):
            F = comp.smoothed.map(m, par, m) if par == "thread" else comp.smoothed.map(m, "serial")
            expr = ca.sum2(F(ca.repmat(g, 1, m), X0, np.tile(T, (1, m)), P, np.tile(pc[:, None], (1, m)),
                             np.tile(eps[:, None], (1, m)), np.tile(w[:, None], (1, m))))
            J2 = ca.Function("J2", [g], [expr])
            G2 = ca.Function("G2", [g], [ca.gradient(expr, g)])
            mapped[par] = (timed(lambda: J2(g0), args.repeat), timed(lambda: G2(g0), args.repeat))

    print(f"spec: {SOURCE.relative_to(ROOT)} with horizon {spec.horizon} s ({n} steps), {g0.size} gains, reference "
          f"{spec.references[0]}; {args.repeat} timed calls per figure (median); load average "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"build: VM Functions {t1 - t0:.2f} s; compiled reverse: generation {comp.generate_time:.2f} s, compilation "
          f"{comp.compile_time:.2f} s (0 = cache hit), source {len(rev_src) / 1e6:.2f} MB; forward: generation "
          f"{t3 - t2:.2f} s, source {len(fwd_src) / 1e6:.2f} MB")
    print()
    head = f"{'one run of the smoothed cost':32s} {'wall [s]':>9s} {'CPU [s]':>9s} {'in simulations':>15s} {'vs':>12s}"
    print(head)
    print("-" * len(head))
    for name, (wall, cpu), ref in rows:
        base = "VM sims" if ref is sim_vm else "compiled sims"
        print(f"{name:32s} {wall:9.4f} {cpu:9.4f} {wall / ref[0]:15.2f} {base:>12s}")
    ref = grads["VM, reverse"]
    dev = {k: float(np.max(np.abs(v - ref)) / np.max(np.abs(ref))) for k, v in grads.items()}
    print(f"max |gradient - VM reverse| / max |VM reverse|: " + ", ".join(f"{k}: {v:.1e}" for k, v in dev.items()))
    print()
    head = f"{'both runs (' + str(m) + ' scenarios)':32s} {'cost wall':>10s} {'cost CPU':>9s} {'grad wall':>10s} {'grad CPU':>9s}"
    print(head)
    print("-" * len(head))
    for par, ((jw, jc), (gw, gc)) in mapped.items():
        print(f"{'map ' + par:32s} {jw:10.4f} {jc:9.4f} {gw:10.4f} {gc:9.4f}")
    by = {name: wc[0] for name, wc, _ in rows}
    by_cw = {name: wc for name, wc, _ in rows}
    print()
    for where in ("VM", "compiled"):
        rev, fwd = by.get(f"gradient ({where}, reverse)"), by.get(f"gradient ({where}, forward)")
        if rev and fwd:
            print(f"mode ({where}): reverse {rev:.4f} s vs forward {fwd:.4f} s per gradient -> "
                  f"{'reverse' if rev <= fwd else 'forward'} is faster by {max(rev, fwd) / min(rev, fwd):.2f}x")
    report = Report()
    report.check("compiled_gradient_equals_vm", dev["compiled, reverse"] < 1e-9,
                 f"max relative deviation {dev['compiled, reverse']:.1e}")
    report.ratio("vm/compiled[simulation]", (sim_vm[1], sim_vm[0]), (sim_c[1], sim_c[0]))
    report.ratio("vm/compiled[gradient]", tuple(reversed(by_cw["gradient (VM, reverse)"])),
                 tuple(reversed(by_cw["gradient (compiled, reverse)"])))
    print(f"sources: forward {len(fwd_src) / 1e6:.1f} MB ({len(fwd_src) / len(rev_src):.0f}x the reverse one's, "
          f"generated in {t3 - t2:.1f} s; not compiled)")
    return report.status


if __name__ == "__main__":
    sys.exit(main())
