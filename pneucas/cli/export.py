"""``pneucas export``: C99 step functions, a header, a Makefile and main.c, or an FMU (SPEC §4, §5)."""

from __future__ import annotations

from pathlib import Path

from .._outputs import Outputs
from .common import UsageError, check_steps, integer, load_params, load_reference, load_sensors, positive_float

__all__ = ["add", "run"]


def add(sub) -> None:
    from ..closedloop import OBSERVERS
    from ..controllers import DESIGNS
    from ..integrate import MAX_SUBSTEPS
    from ..plant import FRICTION_MODELS
    from ..references import REFERENCES

    exp = sub.add_parser("export", help="write C99 step functions, a header, a Makefile and an example main.c")
    exp.add_argument("kind", choices=("controller", "plant", "closed-loop"))
    exp.add_argument("--controller", choices=sorted(DESIGNS), help="control law (controller, closed-loop)")
    exp.add_argument("--gains", help="gain TOML file (default: the thesis set of Table 6.3)")
    exp.add_argument("--params", help="parameter TOML file (default: canonical)")
    exp.add_argument("--controller-params", help="the controller's model, TOML (default: --params)")
    exp.add_argument("--trajectory", metavar="{" + ",".join(REFERENCES) + ",REF.toml,REF.csv}",
                     help="reference of the example / generated in C (default ramp)")
    exp.add_argument("--compensation", choices=("none", "model", "adaptive"), help="friction compensation (default none)")
    exp.add_argument("--observer", choices=OBSERVERS, help="pressure observer (6.9) replacing P1, P2 (default none)")
    exp.add_argument("--friction", choices=sorted(FRICTION_MODELS), default="lugre", help="plant friction (default lugre)")
    exp.add_argument("--dt", type=positive_float, default=1e-3, help="sample period / RK4 step, s (default 1e-3)")
    exp.add_argument("--parameters", choices=("baked", "inputs"),
                     help="gains and parameters baked into the code or passed at each call (default baked; "
                          "FMU: always FMU parameters)")
    exp.add_argument("--format", choices=("c", "fmu"), default="c",
                     help="C99 sources + Makefile, or an FMI 2.0 FMU DIR/<name>.fmu (default c)")
    exp.add_argument("--reference", choices=("input", "time"),
                     help="controller: reference samples as an input, or t with the reference in C (default input)")
    exp.add_argument("--step", choices=("baked", "input"), help="plant: RK4 step h baked in or an input (default baked)")
    exp.add_argument("--sensors", help="rig sensors TOML or shipped rig name: the controller step takes exactly "
                     "the signals it measures and contains the estimators (default: ideal feedback)")
    exp.add_argument("--substeps", type=integer(1, MAX_SUBSTEPS),
                     help="plant sub-steps per dt (plant, closed-loop, controller's example main.c; default: the "
                     "fewest stable ones for the file's seals, 1 for the thesis's)")
    exp.add_argument("--name", help="prefix of the C symbols and files (default e.g. dabsmc_controller)")
    exp.add_argument("--duration", type=positive_float, default=20.0,
                     help="default duration of main.c / stop time of the FMU's default experiment, s (default 20)")
    exp.add_argument("--out", required=True, help="output folder (created if missing)")
    exp.set_defaults(run=run)


def run(args) -> None:
    from ..codegen import generate, make_export
    from ..codegen.export import EXPORT_OWNER
    from ..codegen.names import check_name
    from ..gains import load_gains

    if args.name is not None:
        check_name(args.name, args.kind, args.format)  # before any file is read or declared
    outs = Outputs(inputs=[args.params, args.gains, args.controller_params, args.sensors, args.trajectory])
    fmu = args.format == "fmu"
    if not fmu:
        out = outs.folder("--out", args.out, owner=EXPORT_OWNER)
    check_steps(args, " (the default run of main.c)")
    own = {"controller": ("reference",), "plant": ("step",), "closed-loop": ()}
    for flag in ("reference", "step"):
        if getattr(args, flag) is not None and flag not in own[args.kind]:
            raise UsageError(f"--{flag} does not apply to export {args.kind}")
    closed = ("controller", "gains", "trajectory", "compensation", "observer", "controller_params")
    if args.kind == "plant":
        for flag in closed:
            if getattr(args, flag) is not None:
                raise UsageError(f"--{flag.replace('_', '-')} does not apply to export plant (use export closed-loop)")
    elif args.controller is None:
        raise UsageError(f"export {args.kind} needs --controller {{smc,cascade,backstepping,dabsmc}}")
    if fmu:
        from ..codegen.fmu import model_identifier

        if args.parameters == "baked" or args.step == "input":
            raise UsageError("--format fmu: parameters are FMU parameters and the FMU steps at --dt "
                             "(drop --parameters baked / --step input)")
        args.name = model_identifier(args.kind, args.controller, args.name)
        outs.file("--out", Path(args.out) / f"{args.name}.fmu", make_folder=True)  # checked before any work
    options = dict(friction=args.friction, dt=args.dt, params_input=fmu or args.parameters == "inputs",
                   substeps=args.substeps)
    if args.kind == "plant":
        options["step_input"] = args.step == "input"
    else:
        options |= dict(trajectory=load_reference(args.trajectory or "ramp"), compensation=args.compensation or "none",
                        observer=args.observer or "none")
    if args.kind == "controller":
        options["reference_input"] = args.reference != "time"
    if args.sensors is not None:
        if args.kind == "plant":
            raise UsageError("--sensors does not apply to export plant")
        options["sensors"] = load_sensors(args.sensors)
    if args.kind != "plant":
        options["controller_params"] = load_params(args.controller_params or args.params)
    gains = load_gains(args.gains, args.controller) if args.gains else None
    export = make_export(args.kind, args.controller, gains, load_params(args.params), name=args.name, **options)
    if fmu:
        from ..codegen.fmu import write_fmu

        print(f"wrote {write_fmu(export, args.out, stop_time=args.duration)} (FMI 2.0, model exchange and co-simulation)")
        return
    result = generate(export, out, duration=args.duration)  # checks the folder again and writes it atomically
    print(f"wrote {out}/ ({len(result.files)} files, C functions {export.name}_*): build with `make -C {out}`")
