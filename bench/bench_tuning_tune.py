"""``pneucas tune tuning/dabsmc.toml``: the path before issue 12 vs today's, same run, cold and
warm compile cache.

The problem is the spec as it was at commit ``ebc2076`` (ramp, 6 s, nominal and one heavy
scenario, 6 gains), the same for both paths.  "Before" is the package as of that commit (``git
archive`` into a temporary folder: VM cost and gradient through ``mapaccum``, IPOPT to
convergence, exact plant evaluated once at the end).  "Now" is this worktree on the same spec
plus today's ``patience``/``homotopy``/``polish`` settings of ``tuning/dabsmc_rig.toml`` (the
DAB-SMC study whose pipeline IPOPT runs in: patience 3, homotopy [0.003, 0.001], polish 150, as
``tuning/dabsmc.toml`` had until it pre-compensated the deadband): compiled cost and reverse
gradient, exact-plant monitor, homotopy and Nelder-Mead polish; once with an empty compile cache
(``PNEUCAS_CACHE_DIR`` a fresh folder: code generation and compilation included) and once more
with that cache warm.  One more warm run takes the settings of today's ``tuning/dabsmc.toml``
(polish 400: sized for a start where IPOPT cannot run and the polish is the whole search), for
reference; the target is judged on the first warm run.  Each run is a real ``pneucas tune``
process; wall time, CPU time of the process (``resource.getrusage(RUSAGE_CHILDREN)``), its exit
status and the exact-plant costs it reports.

Run: python bench/bench_tuning_tune.py [--quick]   (needs git; --quick: 0.3 s horizon, 3 iterations)
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from timing import Report  # noqa: E402

BEFORE = "ebc2076"
SPEC = "tuning/dabsmc.toml"
SOLVER_FROM = "tuning/dabsmc_rig.toml"


def shorten(text: str) -> str:
    """The spec reduced for --quick: 0.3 s horizon, at most 3 IPOPT iterations, small polish."""
    text = re.sub(r"(?m)^horizon\s*=.*$", "horizon = 0.3", text)
    text = re.sub(r"(?m)^max_iter\s*=.*$", "max_iter = 3", text)
    return re.sub(r"(?m)^polish\s*=.*$", "polish = 5", text)


def with_todays_solver(text: str, source: str = SOLVER_FROM) -> str:
    """The old spec with today's ``patience``/``polish``/``polish_step`` and ``homotopy`` from ``source``."""
    today = (ROOT / source).read_text(encoding="utf-8")
    for key, section in (("patience", "[solver]"), ("polish", "[solver]"), ("polish_step", "[solver]"),
                         ("homotopy", "[smoothing]")):
        line = re.search(rf"(?m)^{key}\s*=.*$", today)
        if line:
            text = text.replace(f"{section}\n", f"{section}\n{line.group(0)}\n", 1)
    return text


def run(cmd, env, cwd) -> dict:
    """Run ``cmd`` in ``cwd`` (not the worktree: ``python -m`` imports from the working folder
    first); wall and CPU seconds, exit status and the reported exact-plant costs."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    costs = re.search(r"exact-plant cost ([^\s;]+) -> ([^\s;]+)", proc.stdout)
    compile_line = re.search(r"code generation (\S+) s, compilation (\S+) s", proc.stdout)
    return {"wall": wall, "cpu": cpu, "rc": proc.returncode, "start": float(costs.group(1)) if costs else float("nan"),
            "final": float(costs.group(2)) if costs else float("nan"),
            "compile": float(compile_line.group(2)) if compile_line else float("nan"),
            "tail": (proc.stderr.strip().splitlines() or proc.stdout.strip().splitlines() or [""])[-1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="0.3 s horizon, 3 IPOPT iterations (a smoke test)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "before"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", BEFORE, "pneucas", "tuning"], capture_output=True,
                                 check=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        specs = {"before": old / SPEC, "now": tmp / "now.toml", "spec": tmp / "now_spec.toml"}
        original = specs["before"].read_text(encoding="utf-8")
        specs["now"].write_text(with_todays_solver(original), encoding="utf-8")
        specs["spec"].write_text(with_todays_solver(original, SPEC), encoding="utf-8")
        if args.quick:
            for p in specs.values():
                p.write_text(shorten(p.read_text(encoding="utf-8")), encoding="utf-8")
        cache = tmp / "cache"
        cache.mkdir()
        base_env = {k: v for k, v in os.environ.items() if k != "PNEUCAS_BACKEND"} | {"PNEUCAS_CACHE_DIR": str(cache)}
        cmd = [sys.executable, "-m", "pneucas.cli", "tune"]
        keep = ["--best-so-far"] if args.quick else []  # 3 iterations need not lower the exact cost
        now = base_env | {"PYTHONPATH": str(ROOT)}
        results = {
            "before (VM, ebc2076)": run(cmd + [str(specs["before"]), "--out", str(tmp / "b.toml"), "--best-so-far"],
                                        base_env | {"PYTHONPATH": str(old)}, tmp),
            "now, cold cache": run(cmd + [str(specs["now"]), "--out", str(tmp / "c.toml"), *keep], now, tmp),
            "now, warm cache": run(cmd + [str(specs["now"]), "--out", str(tmp / "w.toml"), *keep], now, tmp),
            "now, warm, polish 400": run(cmd + [str(specs["spec"]), "--out", str(tmp / "p.toml"), *keep], now, tmp),
        }
    print(f"pneucas tune {SPEC}{' (--quick: 0.3 s horizon, 3 iterations)' if args.quick else ''}; load average "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    head = (f"{'path':24s} {'wall [s]':>9s} {'CPU [s]':>8s} {'compile [s]':>11s} {'rc':>3s} {'exact start':>12s} "
            f"{'exact final':>12s} {'final/start':>11s} {'wall x':>7s} {'CPU x':>6s}")
    print(head)
    print("-" * len(head))
    ref = results["before (VM, ebc2076)"]
    for name, r in results.items():
        print(f"{name:24s} {r['wall']:9.1f} {r['cpu']:8.1f} {r['compile']:11.1f} {r['rc']:3d} {r['start']:12.5e} "
              f"{r['final']:12.5e} {r['final'] / r['start']:11.3f} {ref['wall'] / r['wall']:7.1f} {ref['cpu'] / r['cpu']:6.1f}")
    print("('before' evaluates the exact plant with the estimates started from the plant's parameters, 'now' from the "
          "controller's model, so their exact start costs differ; 'wall x'/'CPU x': before / this run)")
    for name, r in results.items():
        print(f"  {name}: {r['tail'][:200]}")
    warm = results["now, warm cache"]
    ok = ref["wall"] / warm["wall"] >= 8 and warm["final"] < warm["start"]
    print(f"target (warm cache >= 8x faster than before, exact-plant cost below the start's): {'MET' if ok else 'NOT met'}")
    report = Report()
    print(f"('now' solver settings from {SOLVER_FROM}; 'polish 400': from {SPEC}, for reference)")
    for name in ("now, cold cache", "now, warm cache", "now, warm, polish 400"):
        r = results[name]
        report.check(f"ran[{name}]", r["rc"] == 0 and r["final"] <= r["start"],
                     f"exit {r['rc']}, exact-plant cost {r['start']:.6e} -> {r['final']:.6e}")
        label = name.split(", ", 1)[1].replace(" cache", "").replace(", ", " ")
        report.ratio(f"before/now[{label}]", (ref["cpu"], ref["wall"]), (r["cpu"], r["wall"]))
    return report.status


if __name__ == "__main__":
    sys.exit(main())
