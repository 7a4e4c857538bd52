"""Benchmark: a Monte-Carlo batch (+-20 % mass, +-30 % friction) on 1 worker and on 2.

``pneucas.batch.run_batch`` over ``--runs`` draws of the 20 s DAB-SMC ramp, with the default
thread pool over compiled C (ctypes releases the GIL) and, for comparison, a process pool (what a
cluster executor such as Dask's ``client.get_executor()`` looks like to ``run_batch``).  The
compiled library is built (or loaded from the cache) before timing.  Prints wall times, the
speed-up on 2 workers (target >= 1.7x) and the spread of the per-run metrics.

Run:  python bench/bench_batch.py [--runs 1000] [--duration 20] [--executor thread|process|both]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import os
import sys
import time

from pneucas.batch import Scenario, monte_carlo, run_batch
from pneucas.gains import shipped


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--gains", choices=("hand", "thesis"), default="hand")
    ap.add_argument("--executor", choices=("thread", "process", "both"), default="both")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    scenario = Scenario("dabsmc", compensation="adaptive", duration=args.duration, gains=shipped("dabsmc", args.gains))
    draws = monte_carlo(args.runs, {"M": 0.2, "friction": 0.3}, seed=args.seed)
    t0 = time.perf_counter()
    run_batch(scenario, draws[:2], workers=1)  # compile or load the library, build the closed loop
    print(f"pneucas bench_batch: {args.runs} runs of the {args.duration:g} s DAB-SMC ramp ({scenario.gains.label}), "
          f"+-20 % mass, +-30 % friction; {os.cpu_count()} CPU(s); warm-up {time.perf_counter() - t0:.2f} s")
    kinds = ("thread", "process") if args.executor == "both" else (args.executor,)
    for kind in kinds:
        walls = {}
        for workers in (1, 2):
            if kind == "thread":
                result = run_batch(scenario, draws, workers=workers)
            else:
                with cf.ProcessPoolExecutor(max_workers=workers) as pool:
                    list(pool.map(abs, range(workers)))  # start the workers before the clock
                    result = run_batch(scenario, draws, executor=pool, chunksize=max(1, args.runs // (8 * workers)))
            walls[workers] = result.wall_time
            print(f"  {kind:>7} pool, {workers} worker(s): wall {result.wall_time:7.2f} s "
                  f"({result.wall_time / args.runs * 1e3:6.2f} ms per run), {int((~result.ok).sum())} failed run(s)")
        print(f"  {kind:>7} pool: speed-up on 2 workers = {walls[1] / walls[2]:.2f}x (target >= 1.7x)")
    s = result.summary()
    print("  per-run metrics over the draws (median / 95th percentile / max): " + "; ".join(
        f"{k} {v['median']:.3g} / {v['p95']:.3g} / {v['max']:.3g}" for k, v in s.items()))
    try:
        print(f"  load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
              f"(other processes on the machine lower the speed-up)")
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
