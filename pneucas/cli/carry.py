"""``pneucas carry``: a gain set carried to another cylinder (``pneucas.gains.carried``)."""

from __future__ import annotations

from pathlib import Path

from .._outputs import Outputs
from .common import load_params

__all__ = ["add", "run"]


def add(sub) -> None:
    from ..controllers import DESIGNS

    car = sub.add_parser("carry", help="rescale a gain set to another cylinder, keeping the error dynamics' time "
                         "constants (a start for tune)")
    car.add_argument("controller", choices=sorted(DESIGNS))
    car.add_argument("--gains", default="thesis",
                     help="a shipped set (thesis, hand, tuned) or a gain TOML file (default thesis)")
    car.add_argument("--from", dest="source", help="the cylinder the gains were designed for, TOML (default: canonical)")
    car.add_argument("--params", required=True, help="the cylinder to carry them to, TOML")
    car.add_argument("--out", required=True, help="gain TOML file to write")
    car.set_defaults(run=run)


def run(args) -> None:
    import dataclasses

    from ..gains import carried, load_gains, save_gains, shipped

    is_file = Path(args.gains).suffix.lower() == ".toml"
    outs = Outputs(inputs=[args.gains if is_file else None, args.source, args.params])
    out = outs.file("--out", args.out)
    gains = load_gains(args.gains, args.controller) if is_file else shipped(args.controller, args.gains)
    result = carried(gains, load_params(args.source), load_params(args.params))
    result = dataclasses.replace(result, label=f"{gains.label}, carried from {args.source or 'the canonical cylinder'} "
                                 f"to {args.params} (pneucas carry)")
    with outs:
        outs.stage(out, lambda path: save_gains(result, path))
    before, after = gains.values | gains.options, result.values | result.options
    moved = [f"{n} {before[n]:.4g} -> {after[n]:.4g}" for n in before if after[n] != before[n]]
    print(f"wrote {out}: {', '.join(moved) or 'nothing moved'} (the rules: docs/gains.md section 6)")
