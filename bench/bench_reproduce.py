"""Benchmark: the whole ``pneucas reproduce`` (every figure and the summary) into a temp folder.

Each repeat runs in a fresh Python process (``pneucas reproduce --out TMP``, as a user would
run it, so CasADi builds are not cached between repeats) and reads the per-phase breakdown
from its last progress line: simulation (CasADi builds + 20 s RK4 runs) and figures, summed
over the worker processes, next to the wall time, and the CPU time of the whole process tree
(user + system; with other processes on the machine the wall time grows, the CPU time hardly:
CPU / cores is the wall time on an idle machine).  Prints every repeat and the medians.

Run:  python bench/bench_reproduce.py [--repeats 3] [--jobs N]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time

DONE = re.compile(r"done in ([\d.]+) s \(summed over workers: simulation incl\. builds ([\d.]+) s, figures ([\d.]+) s\)")

SCRIPT = """
import sys
from pathlib import Path
from pneucas.reproduce import reproduce
jobs = None if sys.argv[2] == "auto" else int(sys.argv[2])
reproduce(Path(sys.argv[1]), progress=lambda s: print(s, flush=True), jobs=jobs)
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jobs", default="auto", help="worker processes (default: reproduce's default)")
    args = ap.parse_args(argv)

    walls, inner, sims, figs, cpus = [], [], [], [], []
    for k in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="pneucas-rep-") as tmp:
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", SCRIPT, tmp, args.jobs], capture_output=True, text=True)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            if proc.returncode != 0:
                print(proc.stdout[-2000:], proc.stderr[-4000:], sep="\n", file=sys.stderr)
                return 1
            m = DONE.search(proc.stdout)
            n_png = len([p for p in os.listdir(tmp) if p.endswith(".png")])
        walls.append(wall)
        cpus.append(cpu)
        inner.append(float(m.group(1)))
        sims.append(float(m.group(2)))
        figs.append(float(m.group(3)))
        print(f"repeat {k + 1}: wall {wall:6.1f} s (process incl. imports; reproduce itself {inner[-1]:.1f} s), "
              f"CPU {cpu:.1f} s; simulation {sims[-1]:.1f} s, figures {figs[-1]:.1f} s (summed over workers), "
              f"{n_png} PNG files")
    med = statistics.median
    print(f"median over {args.repeats} run(s) on {os.cpu_count()} CPU(s): wall {med(walls):.1f} s, reproduce "
          f"{med(inner):.1f} s, CPU {med(cpus):.1f} s (CPU / {os.cpu_count()} = {med(cpus) / (os.cpu_count() or 1):.1f} s); "
          f"simulation {med(sims):.1f} s, figures {med(figs):.1f} s (worker-seconds)")
    try:
        load = os.getloadavg()
        print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (other processes inflate the times)")
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
