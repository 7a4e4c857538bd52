"""Benchmark: the 20 s open-loop ``dsine`` run (6.2), pneucas CasADi path vs a plain NumPy RK4.

* pneucas: :func:`pneucas.simulate.simulate_open_loop` (one CasADi ``mapaccum`` horizon Function,
  built once per (input, friction, dt, horizon) and cached).  The first call includes the build;
  the build time is reported separately as (first call - median of the cached calls).
* reference: the plain-Python/NumPy RK4 loop of ``tests/reference_plant.py`` (same equations,
  same stage-time evaluation of u(t)), imported by path.

Prints the medians, their ratio and the largest state difference between the two runs.
Run:  python bench/bench_open_loop.py [--casadi-repeats 7] [--numpy-repeats 3] [--friction lugre]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from pneucas import Params
from pneucas.simulate import simulate_open_loop

ROOT = Path(__file__).resolve().parents[1]


def _load_reference():
    spec = importlib.util.spec_from_file_location("reference_plant", ROOT / "tests" / "reference_plant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--casadi-repeats", type=int, default=7)
    ap.add_argument("--numpy-repeats", type=int, default=3)
    ap.add_argument("--friction", choices=("lugre", "none"), default="lugre")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    args = ap.parse_args(argv)

    ref = _load_reference()
    params = Params.canonical()
    run_casadi = lambda: simulate_open_loop("dsine", params=params, friction=args.friction,  # noqa: E731
                                            duration=args.duration, dt=args.dt)
    run_numpy = lambda: ref.simulate(ref.u_dsine, params, args.friction, args.duration, args.dt)  # noqa: E731

    first, res = _timed(run_casadi)
    t_casadi = [_timed(run_casadi)[0] for _ in range(args.casadi_repeats)]
    t_numpy = []
    for _ in range(args.numpy_repeats):
        dt_, (t, X) = _timed(run_numpy)
        t_numpy.append(dt_)
    med_c, med_n = statistics.median(t_casadi), statistics.median(t_numpy)

    states = ("x_v", "P1", "P2", "v_p", "x_p", "z")
    Xc = np.column_stack([res[s] for s in states])
    diff = np.abs(Xc - X).max(axis=0)
    rel = diff / np.maximum(np.abs(X).max(axis=0), 1e-300)
    n = X.shape[0] - 1

    print(f"open-loop dsine, friction={args.friction}, {args.duration:g} s at dt={args.dt:g} s ({n} RK4 steps)")
    print(f"  pneucas casadi : first call {first * 1e3:9.1f} ms (build ~ {(first - med_c) * 1e3:.1f} ms), "
          f"median {med_c * 1e3:9.2f} ms over {args.casadi_repeats} runs")
    print(f"  numpy reference: median {med_n * 1e3:9.1f} ms over {args.numpy_repeats} runs")
    print(f"  ratio numpy / casadi: {med_n / med_c:.1f}x")
    print(f"  max |casadi - numpy| per state: " + ", ".join(f"{s}={d:.3g}" for s, d in zip(states, diff)))
    print(f"  (relative to each state's max |value|: max {rel.max():.3g})")
    print(f"  max |diff| over all states: {diff.max():.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
