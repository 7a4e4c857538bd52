"""``pneucas verify``: the printed stability claims of a design, decided (SPEC §4, §6)."""

from __future__ import annotations

from .._outputs import Outputs
from .common import integer, load_params

__all__ = ["add", "run"]


def add(sub) -> None:
    from ..controllers import DESIGNS

    ver = sub.add_parser("verify", help="check the thesis's printed stability claims for a design")
    ver.add_argument("controller", choices=sorted(DESIGNS))
    ver.add_argument("--gains", help="gain TOML file (default: the thesis set of Table 6.3)")
    ver.add_argument("--params", help="the plant, TOML: its envelope and truth (default: canonical)")
    ver.add_argument("--controller-params", help="the design model the law is built on, TOML (default: --params)")
    ver.add_argument("--json", help="write the report as JSON")
    ver.add_argument("--box", help="JSON or TOML {name: [lo, hi]} replacing entries of the envelope (docs/verification.md)")
    ver.add_argument("--points", type=integer(1), default=4000,
                     help="random envelope points proposing counterexamples (default 4000; never a proof)")
    ver.add_argument("--starts", type=integer(1), default=8, help="IPOPT starts proposing counterexamples (default 8)")
    ver.set_defaults(run=run)


def run(args) -> None:
    import json

    from ..gains import load_gains
    from ..lyapunov.envelope import load_box
    from ..result import atomic_write
    from ..verify import summary, verify

    outs = Outputs(inputs=[args.gains, args.box, args.params, args.controller_params])
    out = outs.file("--json", args.json)
    gains = load_gains(args.gains, args.controller) if args.gains else None
    box = load_box(args.box) if args.box else None
    params = load_params(args.params)
    design_model = load_params(args.controller_params) if args.controller_params else params
    report = verify(args.controller, gains, box, samples=args.points, starts=args.starts, params=params,
                    controller_params=design_model)
    print(summary(report))
    if out is not None:
        with outs:
            outs.stage(out, lambda path: atomic_write(path, lambda f: json.dump(report, f, indent=1, allow_nan=False)))
        print(f"wrote {out}")
