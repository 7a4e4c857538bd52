"""Command-line interface (SPEC §4).

Library code raises; only this module turns errors into one line on stderr and an exit status:
2 for bad input (unknown names, bad values, unreadable files), 1 when a run itself fails (for
example an integration that leaves the physical domain).  Outputs are validated before any work
and written atomically, so a failed command leaves no output file behind.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .params import ParameterError, Params, load
from .result import SimulationError

__all__ = ["main"]


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise UsageError(message)


def _output_path(value: str, what: str) -> Path:
    path = Path(value)
    if path.is_dir():
        raise UsageError(f"{what}: {value!r} is a directory, expected a file path")
    if not path.parent.exists():
        raise UsageError(f"{what}: folder {str(path.parent)!r} does not exist")
    return path


def _load_params(path: str | None) -> Params:
    return Params.canonical() if path is None else load(path)


def _cmd_simulate(args) -> None:
    from .gains import load_gains, shipped
    from .plotting import OPEN_LOOP_PANELS, closed_loop_panels, plot_panels, save_figure
    from .simulate import simulate_closed_loop, simulate_open_loop

    out = _output_path(args.out, "--out")
    plot = _output_path(args.plot, "--plot") if args.plot else None
    params = _load_params(args.params)
    if args.input is not None:
        for flag in ("trajectory", "gains", "compensation", "observer"):
            if getattr(args, flag) is not None:
                raise UsageError(f"--{flag} needs --controller (open-loop runs take --input only)")
        res = simulate_open_loop(args.input, params, args.friction, args.duration, args.dt, args.substeps)
        panels = OPEN_LOOP_PANELS["motion"] + OPEN_LOOP_PANELS["pressure_friction"]
        title = f"open loop: {args.input} input, friction {args.friction}"
    else:
        if args.trajectory is None:
            raise UsageError("--controller needs --trajectory {ramp,dsine}")
        if args.substeps != 1:
            raise UsageError("--substeps applies to open-loop runs only")
        gains = load_gains(args.gains, args.controller) if args.gains else shipped(args.controller)
        res = simulate_closed_loop(args.controller, args.trajectory, gains, params, args.friction,
                                   args.compensation or "none", args.observer or "none", args.duration, args.dt)
        panels = closed_loop_panels(res)
        title = (f"{args.controller}, {args.trajectory}, friction {args.friction}, compensation "
                 f"{args.compensation or 'none'}, observer {args.observer or 'none'} ({gains.label})")
    res.to_csv(out)
    if plot is not None:
        save_figure(plot_panels(res, panels, title), plot)
    print(f"wrote {out} ({res.t.size} rows)" + (f" and {plot}" if plot else ""))


def _cmd_reproduce(args) -> None:
    from .reproduce import reproduce

    reproduce(Path(args.out), progress=lambda line: print(line, flush=True))


def _cmd_verify(args) -> None:
    import json

    from .gains import load_gains
    from .result import atomic_write
    from .verify import verify

    out = _output_path(args.json, "--json") if args.json else None
    gains = load_gains(args.gains, args.controller) if args.gains else None
    report = verify(args.controller, gains, n=args.points, starts=args.starts)
    print(f"pneucas verify {args.controller} ({report['gains']['label']}), compensation {report['compensation']}")
    for c in report["claims"]:
        print(f"  {c['id']:<18} {c['verdict']:<24} residual abs {c['max_abs_residual']:.3g} rel {c['max_rel_residual']:.2g}"
              f"  {c['detail']}")
    for law in report["laws"]:
        print(f"  law {law['id']:<14} {'matches' if law['matches'] else 'DIFFERS':<8} {law['detail']}")
    if "Q" in report:
        print(f"  Q (derived) minors {', '.join(f'{m:.6g}' for m in report['sylvester_minors'])}: "
              f"{'positive definite' if report['positive_definite'] else 'NOT positive definite'}")
    fal = report["falsification"]
    print(f"  falsification: max V' found {fal['max_Vdot']:.4g} ({fal['samples']} samples, {fal['starts']} IPOPT starts)"
          + (" > 0: the decrease condition fails in the box" if fal["found_positive"] else ": no point with V' > 0"))
    if out is not None:
        atomic_write(out, lambda f: json.dump(report, f, indent=1))
        print(f"wrote {out}")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    from .closedloop import OBSERVERS
    from .controllers import DESIGNS
    from .inputs import INPUTS
    from .plant import FRICTION_MODELS
    from .references import REFERENCES

    parser = _Parser(prog="pneucas", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="simulate one run and write it as CSV")
    sim.add_argument("--params", help="parameter TOML file (default: canonical)")
    mode = sim.add_mutually_exclusive_group(required=True)
    mode.add_argument("--input", choices=sorted(INPUTS), help="open-loop input (6.1)/(6.2)")
    mode.add_argument("--controller", choices=sorted(DESIGNS), help="closed loop with this controller")
    sim.add_argument("--trajectory", choices=REFERENCES, help="reference (6.6) or (6.3), with --controller")
    sim.add_argument("--gains", help="gain TOML file (default: the thesis set of Table 6.3)")
    sim.add_argument("--compensation", choices=("none", "model", "adaptive"), help="friction compensation (default none)")
    sim.add_argument("--observer", choices=OBSERVERS, help="pressure observer (6.9) replacing P1, P2 (default none)")
    sim.add_argument("--friction", choices=sorted(FRICTION_MODELS), default="lugre")
    sim.add_argument("--duration", type=_positive_float, default=20.0, help="s (default 20)")
    sim.add_argument("--dt", type=_positive_float, default=1e-3, help="RK4 step, s (default 1e-3)")
    sim.add_argument("--substeps", type=_positive_int, default=1, help="RK4 sub-steps per dt (default 1)")
    sim.add_argument("--out", required=True, help="CSV file to write")
    sim.add_argument("--plot", help="PNG file for a thesis-style figure")
    sim.set_defaults(run=_cmd_simulate)

    ver = sub.add_parser("verify", help="check the thesis's printed stability claims for a design")
    ver.add_argument("controller", choices=sorted(DESIGNS))
    ver.add_argument("--gains", help="gain TOML file (default: the thesis set of Table 6.3)")
    ver.add_argument("--json", help="write the report as JSON")
    ver.add_argument("--points", type=_positive_int, default=10000, help="random points per claim (default 10000)")
    ver.add_argument("--starts", type=_positive_int, default=8, help="IPOPT starts of the falsification search")
    ver.set_defaults(run=_cmd_verify)

    rep = sub.add_parser("reproduce", help="reproduce the thesis's simulations: figures and summary")
    rep.add_argument("--out", required=True, help="output folder (created if missing)")
    rep.set_defaults(run=_cmd_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pneucas`` console script; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
        args.run(args)
    except UsageError as exc:
        print(f"pneucas: error: {exc}", file=sys.stderr)
        return 2
    except (ParameterError, ValueError, TypeError) as exc:
        print(f"pneucas: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"pneucas: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"pneucas: simulation failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pneucas: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
