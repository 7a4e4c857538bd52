"""``pneucas simulate``: one open- or closed-loop run, written as CSV (SPEC §4, §6)."""

from __future__ import annotations

import textwrap


from .._outputs import Outputs
from .common import (UsageError, check_steps, integer, load_input, load_params, load_reference, load_sensors,
                     positive_float)

__all__ = ["add", "run"]


def add(sub) -> None:
    from ..closedloop import OBSERVERS
    from ..controllers import DESIGNS
    from ..inputs import INPUTS
    from ..integrate import MAX_SUBSTEPS
    from ..plant import FRICTION_MODELS
    from ..references import REFERENCES

    sim = sub.add_parser("simulate", help="simulate one run and write it as CSV")
    sim.add_argument("--params", help="parameter TOML file (default: canonical)")
    sim.add_argument("--controller-params", help="the controller's model, TOML (default: --params)")
    mode = sim.add_mutually_exclusive_group(required=True)
    mode.add_argument("--input", metavar="{" + ",".join(sorted(INPUTS)) + ",U.csv}",
                      help="open-loop input (6.1)/(6.2), or a recorded command U.csv (columns t, u; held between rows)")
    mode.add_argument("--controller", choices=sorted(DESIGNS), help="closed loop with this controller")
    sim.add_argument("--trajectory", metavar="{" + ",".join(REFERENCES) + ",REF.toml,REF.csv}",
                     help="reference (6.6) or (6.3) in the thesis's metres, or the user's REF.toml / REF.csv "
                     "(docs/own-actuator.md), with --controller")
    sim.add_argument("--gains", help="gain TOML file (default: the thesis set of Table 6.3)")
    sim.add_argument("--compensation", choices=("none", "model", "adaptive"), help="friction compensation (default none)")
    sim.add_argument("--observer", choices=OBSERVERS, help="pressure observer (6.9) replacing P1, P2 (default none)")
    sim.add_argument("--friction", choices=sorted(FRICTION_MODELS), default="lugre")
    sim.add_argument("--duration", type=positive_float,
                     help="s (default 20; with --input U.csv or --trajectory REF.csv the file's last t)")
    sim.add_argument("--dt", type=positive_float, default=1e-3, help="RK4 step, s (default 1e-3)")
    sim.add_argument("--substeps", type=integer(1, MAX_SUBSTEPS),
                     help=f"plant sub-steps per dt, at most {MAX_SUBSTEPS}; the controller still samples at dt "
                     "(default: the fewest stable ones for the file's seals, 1 for the thesis's; docs/model.md)")
    sim.add_argument("--out", required=True, help="CSV file to write")
    sim.add_argument("--plot", help="PNG file for a thesis-style figure")
    sim.add_argument("--sensors", help="rig sensors TOML, or a shipped rig: fast_rig, slow_rig, position_only "
                     "(default: ideal feedback)")
    sim.add_argument("--record", choices=("true", "measured"), default="true",
                     help="write the plant's true states (default), or what the --sensors rig measures (encoder "
                     "reading, measured pressures, one row per sample: the layout `pneucas identify` reads)")
    sim.add_argument("--backend", choices=("vm", "compiled"),
                     help="CasADi VM or generated C compiled once and cached (default: $PNEUCAS_BACKEND, else vm)")
    sim.set_defaults(run=run)


def run(args) -> None:
    from ..gains import load_gains, shipped
    from ..plotting import OPEN_LOOP_PANELS, closed_loop_panels, plot_panels, save_figure
    from ..result import measured
    from ..runcheck import judge
    from ..simulate import simulate_closed_loop, simulate_open_loop

    outs = Outputs(inputs=[args.params, args.gains, args.controller_params, args.sensors, args.trajectory, args.input])
    out, plot = outs.file("--out", args.out), outs.file("--plot", args.plot)
    params = load_params(args.params)
    if args.record == "measured" and args.sensors is None:
        raise UsageError("--record measured needs --sensors (the rig whose readings are recorded)")
    sensors = load_sensors(args.sensors)
    trajectory = None
    if args.input is not None:
        args.input = load_input(args.input)
        if args.duration is None:
            args.duration = args.input.end if not isinstance(args.input, str) else 20.0
    else:
        if args.trajectory is None:
            raise UsageError("--controller needs --trajectory {ramp,dsine,REF.toml,REF.csv}")
        trajectory = load_reference(args.trajectory)
        if args.duration is None:
            args.duration = 20.0 if isinstance(trajectory, str) or trajectory.end is None else trajectory.end
    check_steps(args)
    if args.input is not None:
        for flag in ("trajectory", "gains", "compensation", "observer", "controller_params"):
            if getattr(args, flag) is not None:
                raise UsageError(f"--{flag.replace('_', '-')} needs --controller (open-loop runs take --input only)")
        if args.sensors is not None and args.record != "measured":
            raise UsageError("--sensors with --input only records what the rig measures: add --record measured")
        res = simulate_open_loop(args.input, params, args.friction, args.duration, args.dt, args.substeps,
                                 backend=args.backend)
        panels = OPEN_LOOP_PANELS["motion"] + OPEN_LOOP_PANELS["pressure_friction"]
        title = f"open loop: {args.input} input, friction {args.friction}"
    else:
        gains = load_gains(args.gains, args.controller) if args.gains else shipped(args.controller)
        res = simulate_closed_loop(args.controller, trajectory, gains, params, args.friction,
                                   args.compensation or "none", args.observer or "none", args.duration, args.dt,
                                   controller_params=load_params(args.controller_params or args.params),
                                   backend=args.backend, sensors=sensors, substeps=args.substeps)
        panels = closed_loop_panels(res)
        title = (f"{args.controller}, {trajectory}, friction {args.friction}, compensation "
                 f"{args.compensation or 'none'}, observer {args.observer or 'none'}, sensors "
                 f"{sensors.label or args.sensors or 'ideal'} ({gains.label})")
    record = measured(res, sensors) if args.record == "measured" else res
    title = textwrap.fill(title, 90)  # a long title on lines that fit the 8-inch figure
    with outs:
        outs.stage(out, record.to_csv)
        outs.stage(plot, lambda path: save_figure(plot_panels(res, panels, title), path))
    scheme, substeps = res.info.get("scheme", "rk4"), res.info.get("substeps", 1)
    step = "" if (scheme, substeps) == ("rk4", 1) else (
        f"; plant step {'RK4' if scheme == 'rk4' else 'split (exact bristle update, RK4 for the rest)'} with "
        f"{substeps} sub-step(s) per dt")
    measures = f", what {sensors.label or args.sensors} measures" if record is not res else ""
    print(f"wrote {out} ({record.t.size} rows{measures}{step})" + (f" and {plot}" if plot else ""))
    print(judge(res, params).summary())
