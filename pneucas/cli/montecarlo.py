"""``pneucas montecarlo``: a Monte-Carlo study on a process pool or a dask cluster (SPEC §5)."""

from __future__ import annotations

import sys
import time

from .._outputs import Outputs
from .common import UsageError, integer, positive_float

__all__ = ["add", "run"]


def add(sub) -> None:
    mc = sub.add_parser("montecarlo", help="Monte-Carlo study over parameter draws (process pool or dask cluster)")
    mc.add_argument("spec", help="Monte-Carlo spec TOML")
    mc.add_argument("--out", required=True, help="output folder (draws.csv, summary.json, histograms.png)")
    mc.add_argument("--workers", type=integer(1), help="worker processes (default: all cores; LocalCluster: 2)")
    mc.add_argument("--scheduler", help="dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster")
    mc.add_argument("--connect-timeout", type=positive_float, default=None, metavar="S",
                    help="s to try to reach the --scheduler address (default 10)")
    mc.set_defaults(run=run)


def run(args) -> None:
    from .. import montecarlo as mc

    outs = Outputs(inputs=[args.spec])
    out = outs.folder("--out", args.out, owner="montecarlo")
    if args.scheduler is not None:
        mc.check_scheduler(args.scheduler)
    elif args.connect_timeout is not None:
        raise UsageError("--connect-timeout: only with --scheduler ADDRESS")
    spec = mc.load_spec(args.spec)
    mc.make_draws(spec)  # a bad draw is reported before any worker starts
    t0, c0 = time.perf_counter(), _cpu()
    progress = _Progress()
    timeout = mc.CONNECT_TIMEOUT if args.connect_timeout is None else args.connect_timeout
    try:
        with mc.executor_for(args.workers, args.scheduler, timeout) as (executor, what):
            result, factors = mc.run(spec, executor, progress)
    except ImportError as exc:
        raise mc.SpecError(f"--scheduler: {exc}") from exc
    finally:  # an interruption or error message starts on a line of its own
        progress.end_line()
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    with outs:
        outs.stage(out, lambda tmp: mc.write_results(result, factors, spec, tmp))
    rms = result.summary()["rms_e"]
    print(f"wrote {out}/ (draws.csv, summary.json, histograms.png): {int(result.ok.sum())}/{len(result)} runs "
          f"succeeded on {what}; rms_e median {rms['median']:.4g} m, p95 {rms['p95']:.4g} m, max {rms['max']:.4g} m; "
          f"wall {wall:.2f} s, CPU {cpu:.2f} s (this process and its children)")


class _Progress:
    """One stderr line, rewritten in place: ``montecarlo: 412/1000 draws [=====     ] 41 % 12.3 s``."""

    def __init__(self, stream=None, width: int = 30):
        self.stream, self.width, self.t0 = stream or sys.stderr, width, time.perf_counter()
        self.open = False  # a line is written without its newline

    def __call__(self, done: int, total: int) -> None:
        filled = int(self.width * done / total)
        bar = "=" * filled + " " * (self.width - filled)
        self.open = True  # first: a Ctrl-C during the write still ends the line
        self.stream.write(f"\rmontecarlo: {done}/{total} draws [{bar}] {100 * done / total:3.0f} % "
                          f"{time.perf_counter() - self.t0:.1f} s")
        if done == total:
            self.end_line()
        self.stream.flush()

    def end_line(self) -> None:
        """End the progress line if it is open (before an interruption or error message)."""
        if self.open:
            self.stream.write("\n")
            self.stream.flush()
            self.open = False


def _cpu() -> float:
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
