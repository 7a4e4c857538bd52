"""CPU and wall time of `pneucas verify` per controller (target: under 10 s wall each), median of 3,
certificates included, and the number of boxes each branch-and-bound proof took.

Each run starts cold, as the CLI does: the symbolic fields and the cached controller-independent
certificates ((6.13)-monotone, (5.17)-floor) are rebuilt.  Checks that every report gives each
claim a method and that no claim holds without an identity or a certificate.  ``--quick``: SMC
only, 200 points, 1 IPOPT start, 1 repeat.  ``--params FILE``: the plant (and design model) of a
parameter file instead of the thesis's (its derived envelope), e.g. the single-rod
``tests/data/small_cylinder.toml``.

Run: python bench/bench_verify.py [--repeats 3] [--quick] [--params P.toml]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pneucas.lyapunov import design_model, observer
from pneucas.lyapunov.field import build_field
from pneucas.params import load
from pneucas.verify import verify

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import Report, load_average, medians  # noqa: E402

METHODS = ("identity", "certificate", "counterexample", "undecided")


def _cold():
    build_field.cache_clear()
    observer._monotone.cache_clear()
    design_model._verdict.cache_clear()


def _boxes(report) -> list[str]:
    """``claim boxes`` for every branch-and-bound proof in the report."""
    out = []
    for c in report["claims"]:
        if "boxes_evaluated" in c:
            out.append(f"{c['id']} {c['boxes_evaluated']}")
        for part in ("charging", "exhausting"):
            e = c.get(part)
            if isinstance(e, dict):
                n = e.get("boxes_evaluated", sum(e[k]["boxes_evaluated"] for k in ("envelope", "inner") if k in e))
                out.append(f"{c['id']}/{part} {n}")
    return out


def _sound(claims) -> bool:
    return all(c["method"] in METHODS and c["holds"] == (c["method"] in METHODS[:2] and c["verdict"] != "does not hold")
               for c in claims)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--points", type=int, default=4000, help="random envelope points proposing counterexamples")
    ap.add_argument("--starts", type=int, default=8, help="IPOPT starts proposing counterexamples")
    ap.add_argument("--quick", action="store_true", help="SMC only, 200 points, 1 start, 1 repeat (checks, not timing)")
    ap.add_argument("--params", help="parameter file of the plant (default: the thesis's)")
    args = ap.parse_args(argv)
    params = load(args.params) if args.params else None
    controllers = ("smc", "cascade", "backstepping", "dabsmc")
    if args.quick:
        controllers, args.points, args.starts, args.repeats = ("smc",), 200, 1, 1
    report = Report()
    print(f"pneucas verify{' --params ' + args.params if args.params else ''}, {args.points} points, {args.starts} "
          f"IPOPT starts, median of {args.repeats} run(s), cold start (symbolic build and certificates included); "
          f"{load_average()}")
    for controller in controllers:
        def run():
            _cold()
            return verify(controller, samples=args.points, starts=args.starts, params=params)

        cpu, wall, result = medians(run, args.repeats)
        claims = result["claims"]
        report.check(f"verify_report[{controller}]", bool(claims) and _sound(claims),
                     f"{len(claims)} claims, each with a method; holds only by identity or certificate")
        print(f"  {controller:<13} median cpu {cpu:6.2f} s, wall {wall:6.2f} s  target 10 s wall: "
              f"{'met' if wall < 10 else 'NOT met'}")
        print(f"      boxes per proof: {', '.join(_boxes(result))}")
    return report.status


if __name__ == "__main__":
    sys.exit(main())
