"""``pneucas tune``: gains optimized with IPOPT over a simulated tracking cost (SPEC §4, §6)."""

from __future__ import annotations

from pathlib import Path

from .._outputs import Outputs
from .common import UsageError, integer, load_params

__all__ = ["add", "run"]


def add(sub) -> None:
    tun = sub.add_parser("tune", help="optimize gains with IPOPT over a simulated tracking cost")
    tun.add_argument("spec", help="tuning specification TOML (see tuning/)")
    tun.add_argument("--out", required=True, help="gain TOML file to write")
    tun.add_argument("--report", help="folder for report.md and before_after.png (held-out validation)")
    tun.add_argument("--draws", type=integer(0), default=None,
                     help="held-out parameter draws in the report; 0: nominal-plant cases only (default 100)")
    tun.add_argument("--best-so-far", action="store_true", help="on failure or Ctrl-C keep the best feasible iterate")
    tun.add_argument("--controller-params", help="the controller's (nominal) model, TOML; scenarios perturb the plant "
                     "around it (default: the spec's controller_model, else canonical; must equal the spec's if both)")
    tun.set_defaults(run=run)


def run(args) -> None:
    from ..gains import save_gains
    from ..tuning.engine import TuningInterrupted, tune
    from ..tuning.spec import load_spec

    if args.report is not None and Path(args.report).is_file():
        raise UsageError(f"--report: {args.report!r} is a file, expected a folder")
    if args.draws is not None and args.report is None:
        raise UsageError("--draws needs --report (the draws are the report's held-out validation)")
    spec = load_spec(args.spec, load_params(args.controller_params) if args.controller_params else None)
    # every file the command reads, the spec's own (plant, controller model, base gains, references ...) included
    outs = Outputs(inputs=[args.spec, args.controller_params, *spec.inputs])
    out = outs.file("--out", args.out)
    report = [outs.file("--report", Path(args.report) / name, make_folder=True)
              for name in ("report.md", "before_after.png")] if args.report is not None else None
    print(f"tuning {spec.controller} ({', '.join(spec.bounds)}) on {', '.join(map(str, spec.references))}, "
          f"{len(spec.scenarios)} scenario(s), horizon {spec.horizon} s", flush=True)
    result = tune(spec, progress=lambda line: print(line, flush=True), best_so_far=args.best_so_far)
    print(f"IPOPT {result.status} after {result.iterations} iterations, {result.wall_time:.1f} s; exact-plant cost "
          f"{result.exact_start:.6e} -> {result.exact_final:.6e}")
    print(f"gains: {result.gains.label}")
    with outs:  # the gains and the report are written together, once both are ready
        outs.stage(out, lambda path: save_gains(result.gains, path))
        if report is not None and not result.interrupted:
            _stage_report(outs, spec, result, 100 if args.draws is None else args.draws, *report)
    if result.interrupted:
        raise TuningInterrupted(f"{result.interrupted}; best-so-far gains written to {out}")
    print(f"wrote {out}" + (f" and {report[0]}" if report is not None else ""))


def _stage_report(outs: Outputs, spec, result, draws: int, report: Path, figure: Path) -> None:
    """Stage report.md and before_after.png (held-out validation) in ``outs``."""
    from ..gains import GainError, shipped
    from ..tuning.report import before_after_figure, held_out, write_report

    def same(a, b):
        return (a.values, a.options) == (b.values, b.options)

    sets = {}  # a shipped set the spec starts from is one row, "thesis (= start)": no duplicate rows
    for which in ("thesis", "hand"):
        try:
            g = shipped(spec.controller, which)
        except GainError:  # no hand-tuned set shipped for this controller
            continue
        sets[f"{which} (= start)" if same(g, spec.base) else which] = g
    if not any(same(g, spec.base) for g in sets.values()):
        sets["start"] = spec.base
    sets["tuned"] = result.gains
    rows = held_out(spec, sets, draws=draws)
    outs.stage(figure, lambda path: before_after_figure(spec, {"start": spec.base, "tuned": result.gains}, path))
    outs.stage(report, lambda path: write_report(path, spec, result, rows, figure))
