"""Wall time of `pneucas verify` per controller (target: under 10 s each), median of 3 runs.

Run: python bench/bench_verify.py
"""

import statistics
import time

from pneucas.lyapunov.field import build_field
from pneucas.verify import verify


def main():
    print("pneucas verify, 10^4 points per claim, 8 IPOPT starts (median of 3 runs; first run includes the build)")
    for controller in ("smc", "cascade", "backstepping", "dabsmc"):
        times = []
        for _ in range(3):
            build_field.cache_clear()  # count the symbolic build every time, as the CLI does
            t0 = time.perf_counter()
            verify(controller)
            times.append(time.perf_counter() - t0)
        print(f"  {controller:<13} median {statistics.median(times):6.2f} s  (min {min(times):.2f}, max {max(times):.2f})"
              f"  target 10 s: {'met' if statistics.median(times) < 10 else 'NOT met'}")


if __name__ == "__main__":
    main()
