"""``pneucas linearize``: the plant linearized at an equilibrium (SPEC §5)."""

from __future__ import annotations

from .._outputs import Outputs
from .common import load_params

__all__ = ["add", "run"]


def add(sub) -> None:
    from ..plant import FRICTION_MODELS

    lin = sub.add_parser("linearize", help="linearize the plant at an equilibrium (CasADi's exact Jacobians)")
    lin.add_argument("--params", help="parameter TOML file (default: canonical)")
    lin.add_argument("--x-p", type=float, default=0.0, dest="x_p",
                     help="piston position of the equilibrium, m (default 0)")
    lin.add_argument("--pressure", type=float,
                     help="cap-side (P1) pressure of the equilibrium, Pa; the rod side takes the pressure that balances "
                     "the force (default P1_0 of --params)")
    lin.add_argument("--direction", choices=("extend", "retract"), default="extend",
                     help="side of the closed spool whose flow gains are taken (default extend: u_e > 0)")
    lin.add_argument("--friction", choices=sorted(FRICTION_MODELS), default="lugre")
    lin.add_argument("--out", required=True, help="LIN.json to write")
    lin.add_argument("--bode", help="PNG file for the Bode plot of x_p/u_e")
    lin.set_defaults(run=run)


def run(args) -> None:
    from ..linearize import NOTE, bode_figure, linearize, natural_frequency
    from ..plotting import save_figure

    outs = Outputs(inputs=[args.params])
    out, bode = outs.file("--out", args.out), outs.file("--bode", args.bode)
    params = load_params(args.params)
    lin = linearize(params, args.x_p, friction=args.friction, pressure=args.pressure,
                    direction=1 if args.direction == "extend" else -1)
    with outs:
        outs.stage(out, lambda path: path.write_text(lin.to_json(), encoding="utf-8"))
        outs.stage(bode, lambda path: save_figure(bode_figure(lin), path))
    poles = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in lin.poles)
    print(f"wrote {out}" + (f" and {bode}" if bode else "") + f": poles {poles} (1/s); closed-form omega_n without "
          f"friction {natural_frequency(params, args.x_p, args.pressure):.4g} rad/s")
    print(f"note: {NOTE}")
