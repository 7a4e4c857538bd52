"""``pneucas identify`` and ``pneucas experiment``: identification from measured data (SPEC §5)."""

from __future__ import annotations

import sys

import numpy as np

from .._outputs import Outputs
from .common import integer, load_params, positive_float

__all__ = ["add"]


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def _noise(text: str) -> dict:
    out = {}
    for item in _names(text):
        key, _, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--noise: expected channel=value (e.g. x_p=2.9e-7,P1=300), got {item!r}") from None
    return out


def run_identify(args) -> None:
    from ..identify.data import check_size, load_experiment
    from ..identify.fit import FitError, Options, _check_names, identify
    from ..identify.report import write_report
    from ..params import save

    outs = Outputs(inputs=[args.params, *args.data])
    out = outs.file("--out", args.out)
    report = outs.folder("--report", args.report, owner="identify")
    start = load_params(args.params)
    names = _check_names(_names(args.fit), start)
    options = Options(segment=args.segment, noise=_noise(args.noise) if args.noise else {}, max_iter=args.max_iter)
    check_size(args.data)
    experiments = [load_experiment(path, start.L) for path in args.data]
    print(f"identifying {', '.join(names)} from {len(experiments)} experiment(s), "
          f"{sum(e.steps for e in experiments)} samples, flow model {start.flow_model}", flush=True)
    try:
        result = identify(experiments, names, start, options, progress=lambda line: print(line, flush=True))
    except FitError as exc:
        print(f"pneucas: identification failed: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    stages = sum(k == 0 for k, *_ in result.history)
    print(f"IPOPT {result.status} after {result.iterations} iterations in {stages} stage(s) (iter 0 of a stage is "
          f"its start point), {result.wall_time:.1f} s wall, "
          f"{result.cpu_time:.1f} s CPU; weighted residual RMS {result.residual_scale:.3g}")
    print(result.table())
    with outs:  # the parameter file and the report are written together, once both are ready
        outs.stage(out, lambda path: save(result.params, path))
        outs.stage(report, lambda folder: write_report(folder, result, experiments))
    print(f"wrote {out}" + (f" and {report / 'report.md'}" if report is not None else ""))


def run_experiment(args) -> None:
    from ..identify.experiments import design

    outs = Outputs(inputs=[args.params])
    out = outs.file("--out", args.out)
    params = load_params(args.params)
    d = design(args.kind, params, args.dt, args.duration)
    table = np.column_stack([d.t, d.u]) + 0.0
    with outs:
        outs.stage(out, lambda path: np.savetxt(path, table, delimiter=",", fmt="%.17g", header="t,u", comments=""))
    print(f"wrote {out} ({d.t.size} samples, {d.t[-1]:.6g} s, u held per sample of {args.dt:g} s); expected stroke "
          f"use on {'the canonical plant' if args.params is None else args.params}: max |x_p| = {1e3 * d.x_max:.1f} mm "
          f"of L/2 = {1e3 * d.stroke / 2:.0f} mm ({d.stroke_use:.0%})")


def add(sub) -> None:
    """Register ``identify`` and ``experiment`` on the ``pneucas`` sub-parsers."""
    from ..identify.experiments import DESIGNS

    positive_int = integer(1)

    idf = sub.add_parser("identify", help="fit plant parameters to measured data (multiple shooting, IPOPT)")
    idf.add_argument("data", nargs="+", help="CSV files with t, u, x_p (and optionally P1, P2, v_p)")
    idf.add_argument("--fit", required=True, help="comma-separated parameter names, e.g. F_C,F_S,v_s,sigma2")
    idf.add_argument("--out", required=True, help="parameter TOML file to write (complete, with the fitted values)")
    idf.add_argument("--params", help="start and fixed values (default: canonical)")
    idf.add_argument("--report", help="folder for report.md and figures")
    idf.add_argument("--segment", type=positive_int, default=50, help="samples per shooting segment (default 50)")
    idf.add_argument("--noise", help="noise standard deviations, e.g. x_p=2.9e-7,P1=300 (default: estimated)")
    idf.add_argument("--max-iter", type=positive_int, default=100, help="IPOPT iteration limit (default 100)")
    idf.set_defaults(run=run_identify)

    exp = sub.add_parser("experiment", help="write an input sequence for identification experiments")
    exp.add_argument("kind", choices=DESIGNS)
    exp.add_argument("--out", required=True, help="CSV file to write (columns t, u)")
    exp.add_argument("--params", help="parameter file of the rig (deadband, stroke; default canonical)")
    exp.add_argument("--dt", type=positive_float, default=1e-3, help="sample period, s (default 1e-3)")
    exp.add_argument("--duration", type=positive_float,
                     help="length, s (default: the design's own; plateau designs are rescaled alike)")
    exp.set_defaults(run=run_experiment)
