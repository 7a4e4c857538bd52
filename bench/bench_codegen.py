"""Benchmark: generated C against the CasADi VM, a lean Python loop, solve_ivp and hand-written C.

1. The 20 s DAB-SMC ramp (20,000 samples, RK4 at 1 ms, adaptive friction compensation) through
   ``simulate_closed_loop(backend="compiled")`` (generated C), the C runner alone, the CasADi
   VM, the lean scalar-Python loop of the same equations (``bench/numpy_closed_loop.py``) and
   ``scipy.integrate.solve_ivp`` (RK45 over each sample, u held).  CPU and wall medians and
   their ratios, measured in this run; CasADi's operation count of the step.  Checks: compiled
   equals VM, and one step of the Python loop from every state of the VM run reproduces the
   VM's next state (so the baseline computes the same closed loop).
2. The open-loop plant RK4 step: pneucas's exported C against the hand-written C99 of
   ``bench/handwritten_plant.c`` (the practical limit), interleaved in one harness
   (``bench/plant_harness.c``, which checks the two trajectories agree to 1e-12), in two
   floating-point modes: IEEE (x86-64 default, subnormals computed in full) and FTZ/DAZ
   (MXCSR flush-to-zero and denormals-are-zero set at run time: same binary, same
   instructions).  The target comparison ("shipped") is against the hand-written step that
   evaluates every nozzle (``-DHW_EXACT_FLOWS``), as the SPEC formula does.  Variants show
   where time goes: the hand-written step skipping a resting spool's nozzles (a shortcut that
   is not bit-identical) or evaluating the SPEC's two powers per nozzle; the generated code as
   before issue 20 (evaluated state by state, in CasADi's order from x_next alone, and/or with
   the signaling fmax/fmin comparisons) or with libm's fmax/fmin calls; both codes without the
   spool-at-rest fix (subnormal spool).  ``--callgrind`` adds each code's instructions per step (callgrind,
   libm included): repeatable where the clocks are not.
3. ns per call of each exported controller step (``bench/controller_harness.c``).

All C timings come from inside the C programs: CLOCK_PROCESS_CPUTIME_ID and CLOCK_MONOTONIC,
medians over repeats.  Python timings: time.process_time and time.perf_counter, medians.
Targets (the issues): compiled closed loop >= 100x the Python loop; generated plant step within
1.15x of the hand-written one that computes the same flows (issue 20); exported controller step
under 1 us.  ``--quick`` runs a reduced version of every section (for the tests: correctness,
not timing).

Run:  python bench/bench_codegen.py [--repeats 7] [--numpy-repeats 3] [--ivp-duration 20] [--callgrind] [--quick]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from pneucas import Params
from pneucas.closedloop import build_closed_loop
from pneucas.codegen import compiled_trajectory, generate, make_export, op_counts
from pneucas.codegen import build as make_build
from pneucas.codegen.toolchain import find_compiler
from pneucas.gains import shipped
from pneucas.simulate import simulate_closed_loop

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from numpy_closed_loop import DabsmcLoop  # noqa: E402
from timing import Report, load_average, measure, medians  # noqa: E402

CONTROLLERS = (("smc", "none", "none"), ("cascade", "model", "none"), ("backstepping", "model", "none"),
               ("dabsmc", "adaptive", "none"), ("dabsmc", "adaptive", "pressure"))
HARNESS_FLAGS = ["-O2", "-std=c99", "-pedantic", "-Wall", "-Wextra"]
LOOP_STATES = ("x_v", "P1", "P2", "v_p", "x_p", "z", "z0_hat", "z1_hat", "sigma0_hat", "sigma1_hat", "sigma12_hat")
ONE_STEP_TOL = 1e-10  # one step of the Python loop vs the VM, relative to each state's range (u: to u_max)


def section(title):
    print(f"\n== {title}")


def _fmt(t, n):
    """``cpu / wall`` ms and us per step."""
    return f"cpu {t[0] * 1e3:9.2f} ms, wall {t[1] * 1e3:9.2f} ms  ({t[0] / n * 1e6:7.2f} us/step cpu)"


def closed_loop(args, report):
    gains = shipped("dabsmc", args.gains)
    P = Params.canonical()
    kw = dict(controller="dabsmc", trajectory="ramp", gains=gains, compensation="adaptive", duration=args.duration)
    n = int(round(args.duration / 1e-3))
    section(f"closed loop: DAB-SMC ({gains.label}), adaptive compensation, ramp {args.duration:g} s = {n} RK4 steps")

    first_c = measure(lambda: simulate_closed_loop(**kw, backend="compiled"))
    res_c = first_c[2]
    t_c = medians(lambda: simulate_closed_loop(**kw, backend="compiled"), args.repeats)
    cl = build_closed_loop("dabsmc", "ramp", "lugre", "adaptive", "none", gains.options, 1.4, 1e-3)
    runner = compiled_trajectory(cl.step, cl.outputs)
    t = np.arange(n + 1) * 1e-3
    X0, w = cl.initial_state(P, P, gains), (P.vector(), P.vector(), gains.vector())
    tk = cl.step_inputs(t)
    t_raw = medians(lambda: runner(X0, tk, w), args.repeats)
    first_v = measure(lambda: simulate_closed_loop(**kw, backend="vm"))
    res_v = first_v[2]
    t_v = medians(lambda: simulate_closed_loop(**kw, backend="vm"), max(1, args.repeats // 2))
    loop = DabsmcLoop(P, gains.values, gains.options)
    t_n = medians(lambda: loop.simulate(args.duration), args.numpy_repeats)
    _, X_n, U_n = t_n[2]

    print(f"  compiled C (simulate, backend='compiled'): {_fmt(t_c, n)}  (first call incl. generate+compile or "
          f"cache load: cpu {first_c[0]:.2f} s, wall {first_c[1]:.2f} s)")
    print(f"    of which the C runner itself:             {_fmt(t_raw, n)}")
    print(f"  CasADi VM  (simulate, backend='vm'):       {_fmt(t_v, n)}  (first call incl. build: wall {first_v[1]:.2f} s)")
    print(f"  lean Python loop (numpy_closed_loop.py):   {_fmt(t_n, n)}  ({args.numpy_repeats} run(s))")
    ivp_n = int(round(args.ivp_duration / 1e-3))
    if ivp_n:
        c_i, w_i, (_, X_i) = measure(lambda: loop.simulate_solve_ivp(args.ivp_duration))
        t_i = (c_i * n / ivp_n, w_i * n / ivp_n)  # scaled to the full horizon
        print(f"  scipy solve_ivp (RK45 per sample):         {_fmt(t_i, n)}  (1 run of {args.ivp_duration:g} s, scaled)")
    report.ratio("python_loop/compiled", t_n, t_c, "target >= 100x")
    report.ratio("python_loop/c_runner", t_n, t_raw)
    report.ratio("compiled/c_runner", t_c, t_raw, "time outside the C runner")
    report.ratio("vm/compiled", t_v, t_c)
    if ivp_n:
        report.ratio("solve_ivp/compiled", t_i, t_c)
        print(f"  solve_ivp vs RK4 loop: max |x_p| difference {np.max(np.abs(X_i[:, 4] - X_n[:ivp_n + 1, 4])):.3g} m")

    same = float(np.max(np.abs(res_c.data - res_v.data)))
    report.check("compiled_equals_vm", same == 0.0, f"max |compiled - VM| over all columns = {same:.3g}")
    X_v = np.column_stack([res_v[s] for s in LOOP_STATES])
    scale = np.max(np.abs(X_v), axis=0)
    worst, worst_u = np.zeros(len(LOOP_STATES)), 0.0
    for k in range(n):
        u, x_next = loop.step(list(X_v[k]), k * 1e-3, 1e-3)
        worst = np.maximum(worst, np.abs(np.asarray(x_next) - X_v[k + 1]) / scale)
        worst_u = max(worst_u, abs(u - res_v.u[k]) / P.u_max)
    i = int(np.argmax(worst))
    report.check("python_loop_one_step", bool(worst.max() <= ONE_STEP_TOL and worst_u <= ONE_STEP_TOL),
                 f"one Python step from each of the VM's {n} states: largest difference {worst[i]:.2g} of the range "
                 f"of {LOOP_STATES[i]}, u {worst_u:.2g} of u_max; tolerance {ONE_STEP_TOL:g}")
    print(f"  whole-run agreement: max |x_p Python - x_p VM| = {np.max(np.abs(X_n[:, 4] - res_v.x_p)):.3g} m, "
          f"max |u Python - u VM| = {np.max(np.abs(U_n - res_v.u)):.3g} V (DAB-SMC's eta sign(s) may amplify rounding)")
    cse = ca.Function("s", cl.step.sx_in(), cl.step.call(cl.step.sx_in()), {"cse": True})
    ops = op_counts(cse)
    top = ", ".join(f"{k[3:].lower()} {v}" for k, v in ops.most_common(8))
    print(f"  CasADi operations of the closed-loop step: {cl.step.n_instructions()} instructions as built, "
          f"{cse.n_instructions()} after common-subexpression elimination ({sum(ops.values())} arithmetic: {top}, ...)")


def _compile(cc, out, sources, include, defines=()):
    subprocess.run([*cc, *HARNESS_FLAGS, *defines, "-I", str(include), "-I", str(HERE), "-o", str(out),
                    *map(str, sources), "-lm"], check=True)


def _run_harness(exe, *args):
    """Run a C harness: its key=value lines (a failed check is reported by the caller)."""
    proc = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
    kv = dict(line.split("=", 1) for line in proc.stdout.strip().splitlines())
    kv["status"] = proc.returncode
    return kv


def _export_variant(folder, snippet):
    """Export the baked plant as ``plant`` in a fresh process, after ``snippet`` (a monkeypatch)."""
    code = (f"{snippet}\nfrom pneucas.codegen import generate, make_export\n"
            f"generate(make_export('plant', name='plant'), {str(folder)!r})\n")
    subprocess.run([sys.executable, "-c", code], check=True)


# The inlined fmax/fmin before issue 20: C's signaling comparisons (see pneucas.codegen.csource._INLINE).
SIGNALING_MINMAX = ("import pneucas.codegen.csource as c; c._INLINE.update({k: v.replace('isgreaterequal(x, y)', "
                    "'x >= y').replace('islessequal(x, y)', 'x <= y').replace('isnan(y)', 'y != y') "
                    "for k, v in c._INLINE.items()})")
# The step as CasADi sorts it from x_next alone (state by state), as before issue 20.
STATE_BY_STATE = ("import casadi as ca, pneucas.codegen.functions as f; f._by_stage = lambda g, name: ca.Function("
                  "name, g.sx_in(), [g.call(g.sx_in())[-1]], g.name_in(), [g.name_out(g.n_out() - 1)], {'cse': True})")
EXACT = "-DHW_EXACT_FLOWS"  # the hand-written step evaluates every nozzle, as the SPEC formula (and pneucas) do

# label -> (generated-code snippet, hand-written defines).  The first is the target comparison:
# both codes compute the same flows (the hand-written one with its own algebra, to 1e-12).
PLANT_VARIANTS = {
    "shipped": ("", (EXACT,)),
    "hand-written skipping a resting spool's nozzles": ("", ()),
    "hand-written with the SPEC's two powers per nozzle": ("", (EXACT, "-DHW_SPEC_POWERS")),
    "generated state by state (before issue 20)": (STATE_BY_STATE, (EXACT,)),
    "generated with signaling fmax/fmin (before issue 20)": (SIGNALING_MINMAX, (EXACT,)),
    "both of before issue 20": (STATE_BY_STATE + "\n" + SIGNALING_MINMAX, (EXACT,)),
    "no spool-at-rest fix in either (subnormal spool)": ("import pneucas.plant.valve as v; v.SPOOL_AT_REST = 0.0",
                                                         (EXACT, "-DHW_NO_SPOOL_REST")),
    "generated with CasADi's libm fmax/fmin calls": ("import pneucas.codegen.csource as c; c._INLINE.clear()", (EXACT,)),
}
RATIO_NOTES = {"shipped": "vs the hand-written step with every nozzle; target <= 1.15x",
               "hand-written skipping a resting spool's nozzles": "not bit-identical shortcut, no target"}
RATIO_NAMES = {"shipped": "generated/handwritten_plant",
               "hand-written skipping a resting spool's nozzles": "generated/handwritten_plant_spool_shortcut"}


def _instructions(exe, function):
    """Instructions per step executed inside ``function`` and its callees (libm's pow, exp), one run of
    the harness (1 repeat, FTZ/DAZ) under callgrind: repeatable, unlike the clocks."""
    proc = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                           f"--toggle-collect={function}", str(exe), "1", "ftz"], capture_output=True, text=True)
    collected = [line for line in proc.stderr.splitlines() if "Collected :" in line]
    return int(collected[-1].split(":")[-1]) / 20000  # N steps of plant_harness.c


def plant_step(args, tmp, report):
    section("open-loop plant RK4 step: generated C vs hand-written C99 (20 s dsine input, u held per step)")
    cc = list(find_compiler().command)
    variants = dict(list(PLANT_VARIANTS.items())[:1]) if args.quick else PLANT_VARIANTS
    callgrind = args.callgrind and shutil.which("valgrind") is not None
    if args.callgrind and not callgrind:
        print("  (--callgrind: valgrind not found, instruction counts skipped)")
    exported, counts = {}, []
    print(f"  {'variant':<52} {'mode':<5} {'generated ns/step':>18} {'hand-written ns/step':>21} {'gen/hand':>9}")
    print(f"  {'':<52} {'':<5} {'cpu':>8} {'wall':>9} {'cpu':>10} {'wall':>10} {'cpu':>9}")
    for i, (label, (snippet, defines)) in enumerate(variants.items()):
        if snippet not in exported:
            exported[snippet] = tmp / f"plant{len(exported)}"
            _export_variant(exported[snippet], snippet)
        folder = exported[snippet]
        exe = tmp / f"plant_harness{i}"
        _compile(cc, exe, [HERE / "plant_harness.c", HERE / "handwritten_plant.c", folder / "plant.c",
                           folder / "plant_casadi.c"], folder, ["-Wno-unused-parameter", *defines])
        for mode in ("ieee", "ftz"):
            kv = _run_harness(exe, args.plant_repeats, mode)
            if kv.get("mode") == "unsupported":
                print(f"  {label:<52} {mode:<5} (FTZ/DAZ not available on this machine)")
                continue
            report.check(f"plant_agreement[{label}, {mode}]", kv["status"] == 0,
                         f"generated vs hand-written trajectories differ by {kv['max_rel_diff']} of each state's range "
                         f"(tolerance 1e-12)")
            g = (float(kv["generated_cpu_ns"]), float(kv["generated_wall_ns"]))
            h = (float(kv["handwritten_cpu_ns"]), float(kv["handwritten_wall_ns"]))
            print(f"  {label:<52} {mode:<5} {g[0]:8.1f} {g[1]:9.1f} {h[0]:10.1f} {h[1]:10.1f} {g[0] / h[0]:8.2f}x")
            if label in RATIO_NAMES:
                report.ratio(f"{RATIO_NAMES[label]}[{mode}]", g, h, RATIO_NOTES[label])
        if callgrind:
            counts.append((label, _instructions(exe, "plant_step"), _instructions(exe, "hw_plant_step")))
    for label, g, h in counts:
        print(f"  instructions per step (callgrind, FTZ/DAZ) {label:<52} generated {g:7.0f}, hand-written {h:7.0f}: "
              f"{g / h:.2f}x")
    ops = op_counts(make_export("plant").entries["step"].function)
    pows = ops.get("OP_POW", 0) + ops.get("OP_CONSTPOW", 0)
    print(f"  CasADi operations of the baked plant step: {sum(ops.values())} arithmetic ({pows} powers, "
          f"{ops['OP_SQRT']} square roots, {ops.get('OP_EXP', 0)} exp, {ops.get('OP_FMAX', 0)} fmax, "
          f"{ops.get('OP_DIV', 0)} divisions, {ops.get('OP_IF_ELSE_ZERO', 0)} if_else_zero); the hand-written step: "
          f"per RK4 stage at most one nozzle per chamber, one power each (none when choked), reciprocals hoisted")


def controller_steps(args, tmp, report):
    section("exported controller step (baked gains and parameters, reference samples as input)")
    cc = list(find_compiler().command)
    for i, (controller, comp, obs) in enumerate(CONTROLLERS[3:4] if args.quick else CONTROLLERS):
        gains = shipped(controller, args.gains)
        folder = tmp / f"ctl{i}"
        export = make_export("controller", controller, gains, name="ctl", compensation=comp, observer=obs)
        generate(export, folder)
        make_build(folder, cflags="-O2")
        exe = tmp / f"controller_harness{i}"
        objs = [folder / f for f in ("ctl.o", "ctl_casadi.o", "ctl_example.o", "ctl_example_casadi.o")]
        _compile(cc, exe, [HERE / "controller_harness.c", *objs], folder)
        kv = _run_harness(exe, args.plant_repeats)
        name = f"{controller}/{comp}/{obs}"
        report.check(f"controller_same_u[{name}]", kv["status"] == 0 and kv.get("same_u") == "1",
                     "the timed calls give the voltages of the recorded closed loop")
        ops = op_counts(export.entries["step"].function)
        print(f"  {controller:<12} compensation {comp:<8} observer {obs:<8} cpu {float(kv['cpu_ns_per_call']):7.1f} "
              f"ns/call, wall {float(kv['wall_ns_per_call']):7.1f} ns/call ({sum(ops.values())} CasADi operations; "
              f"gains {gains.label!r})")
    print("  target: under 1 us per call")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="repeats of the compiled and VM closed loop")
    ap.add_argument("--numpy-repeats", type=int, default=3)
    ap.add_argument("--ivp-duration", type=float, default=20.0, help="s of the solve_ivp run (0 skips it)")
    ap.add_argument("--plant-repeats", type=int, default=31, help="repeats inside the C harnesses")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--gains", choices=("hand", "thesis"), default="hand",
                    help="DAB-SMC gain set (thesis: saturates at +-5 V most of the run)")
    ap.add_argument("--only", choices=("closed-loop", "plant", "controller"), help="run one section")
    ap.add_argument("--callgrind", action="store_true",
                    help="also count the instructions of each plant step under valgrind's callgrind (repeatable)")
    ap.add_argument("--quick", action="store_true",
                    help="reduced run (0.3 s loop, 1 repeat, one plant variant, one controller): checks, not timing")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats = args.numpy_repeats = args.plant_repeats = 1
        args.duration, args.ivp_duration = 0.3, 0.01
    cc = find_compiler()
    print(f"pneucas bench_codegen: compiler {cc.identity}; {load_average()}; compare ratios, not absolute times")
    report = Report()
    with tempfile.TemporaryDirectory(prefix="pneucas-bench-") as tmp:
        tmp = Path(tmp)
        if args.only in (None, "closed-loop"):
            closed_loop(args, report)
        if args.only in (None, "plant"):
            plant_step(args, tmp, report)
        if args.only in (None, "controller"):
            controller_steps(args, tmp, report)
    print(f"\n{load_average()} at the end")
    return report.status


if __name__ == "__main__":
    sys.exit(main())
