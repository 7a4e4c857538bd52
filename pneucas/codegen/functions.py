"""The CasADi Functions that pneucas turns into C, each with every argument named and documented.

Three exports (SPEC §4 ``pneucas export``):

* :func:`controller_export` — one sample of a control law: the voltage ``u`` for the measured
  signals and the reference, and the controller's internal state (adaptive estimates, the
  pressure observer) advanced over one sample period by RK4 with the measurements and ``u``
  held — exactly the sampling of :mod:`pneucas.closedloop`.
* :func:`plant_export` — one RK4 step of the plant with ``u`` held over the step (for a stiff
  seal the step and sub-steps :func:`pneucas.plant.step.plan` chooses, as the simulation).
* :func:`closed_loop_export` — one sample of plant + controller (the simulation's own step
  Function) and the logged signals.

Gains and parameters are inputs, or *baked in*: their numbers substituted into the
expression graph before code generation, which folds every parameter-only subexpression
(``P_cr``, ``sqrt(T)``, ...) into a constant.  Every exported Function is built with CasADi's
common-subexpression elimination (``cse``), which merges identical nodes and so changes no
value.

References
----------
SPEC §4; thesis §6.1 (sampling, RK4 at 1 ms).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..closedloop import build_closed_loop
from ..controllers import design
from ..controllers.base import measured_acceleration
from ..controllers.sampled import MEASURED, build_controller
from ..gains import OBSERVER_DEFAULTS, Gains
from ..params import Params, symbolic
from ..sensors import IDEAL, Sensors
from ..plant import OUTPUTS, STATES, build_plant
from ..plant.model import OUTPUT_UNITS
from ..plant.step import RK4, plan, plant_step
from ..references import reference

__all__ = ["Element", "Arg", "Entry", "Export", "controller_export", "plant_export", "closed_loop_export",
           "op_counts", "MEASUREMENTS", "GAIN_UNITS"]

MEASUREMENTS = (("x_p", "m", "piston position (0 = mid-stroke)"),
                ("v_p", "m/s", "piston velocity"),
                ("a_p", "m/s^2", "piston acceleration (accelerometer)"),
                ("P1", "Pa", "chamber 1 pressure (absolute)"),
                ("P2", "Pa", "chamber 2 pressure (absolute)"))
REFERENCE = (("x_d", "m", "reference position"), ("xd1", "m/s", "x_d'"), ("xd2", "m/s^2", "x_d''"),
             ("xd3", "m/s^3", "x_d'''"))

GAIN_UNITS = {
    "smc": {"lam": "1/s", "eta": "Pa/s", "phi": "m/s^2"},
    "cascade": {"k_p": "1/s", "K_D": "N s/m", "lam": "1/s"},
    "backstepping": {"k1": "1/s", "k2": "1/s", "k3": "1/s"},
    "dabsmc": {"k1": "1/s", "k2": "1/s", "k3": "1/s", "Gamma1": "Pa/m", "Gamma2": "Pa s/m", "Gamma3": "1/s",
               "eta": "Pa/s", "gamma0": "m^2 s^2/kg^2", "gamma1": "m^2/kg^2", "gamma12": "m^2/kg^2"},
}
"""Units of each gain (from the laws in :mod:`pneucas.controllers`)."""

_STATE_DOCS = {
    "x_v": ("m", "spool position"), "P1": ("Pa", "chamber 1 pressure"), "P2": ("Pa", "chamber 2 pressure"),
    "v_p": ("m/s", "piston velocity"), "x_p": ("m", "piston position"), "z": ("m", "LuGre bristle deflection"),
    "z_hat": ("m", "bristle state of the model-based friction feed-forward (6.7)"),
    "z0_hat": ("m", "DAB-SMC friction observer z0 (5.107)"), "z1_hat": ("m", "DAB-SMC friction observer z1 (5.108)"),
    "sigma0_hat": ("N/m", "adaptive estimate of sigma0 (5.109)"),
    "sigma1_hat": ("N s/m", "adaptive estimate of sigma1 (5.110)"),
    "sigma12_hat": ("N s/m", "adaptive estimate of sigma1 + sigma2 (5.111)"),
    "P1_hat": ("Pa", "pressure observer estimate of P1 (6.9)"), "P2_hat": ("Pa", "pressure observer estimate of P2 (6.9)"),
    "u_valve": ("V", "command at the valve, held between samples"), "phase": ("", "plant steps since the last sample"),
}
_SIGNAL_DOCS = {
    "F_f": ("N", "plant friction force"), "u": ("V", "commanded voltage after the +-u_max limit"),
    "x_d": ("m", "reference position"), "e": ("m", "tracking error x_p - x_d"),
    "a_p": ("m/s^2", "measured piston acceleration"), "A_v_cmd": ("m^2", "orifice area the law demands"),
    "F_f_hat": ("N", "friction estimate of the law"), "a_hat": ("m/s^2", "acceleration the law uses"),
    "e2": ("m/s", "second backstepping error"), "e3": ("Pa", "third backstepping error"),
    "P_tilde": ("Pa", "pressure-difference error (5.47)"), "u_cmd": ("V", "newest command of the controller"),
    "v_hat": ("m/s", "velocity from the least-squares fit on the position samples"),
}
_SURFACE_UNITS = {"smc": "m/s^2", "cascade": "m/s", "dabsmc": "Pa"}


@dataclass(frozen=True)
class Element:
    """One scalar of an argument: ``name``, SI ``unit`` and a short ``doc``."""

    name: str
    unit: str
    doc: str = ""


@dataclass(frozen=True)
class Arg:
    """One argument of an exported function (a dense column vector)."""

    name: str
    doc: str
    elements: tuple[Element, ...]
    output: bool = False

    @property
    def size(self) -> int:
        return len(self.elements)


@dataclass(frozen=True)
class Entry:
    """One exported C function: the CasADi ``function`` and its documented arguments, in order."""

    function: ca.Function
    args: tuple[Arg, ...]
    doc: str

    @property
    def inputs(self) -> tuple[Arg, ...]:
        return tuple(a for a in self.args if not a.output)

    @property
    def outputs(self) -> tuple[Arg, ...]:
        return tuple(a for a in self.args if a.output)


@dataclass(frozen=True)
class Export:
    """Everything one ``pneucas export`` writes, before any C text exists.

    ``entries``: the product functions; ``example``: the functions only ``main.c`` uses (a
    simulated plant and the reference); ``defaults``: name -> numbers the example and the
    header offer (initial state, gains, parameters); ``info``: the configuration.
    """

    kind: str
    name: str
    entries: dict[str, Entry]
    example: dict[str, Entry]
    defaults: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)


# -- helpers -----------------------------------------------------------------------------------

_NUMBERED_DOCS = (("x_m", "m", "position sample {} samples ago (window of the velocity fit)"),
                  ("u_pending", "V", "command issued {} samples ago, not yet at the valve (pressure observer)"),
                  ("u_delay", "V", "command issued {} samples ago, on its way to the valve (the rig's latency)"))


def _doc(name: str, docs: dict) -> tuple[str, str]:
    for prefix, unit, doc in _NUMBERED_DOCS:
        if name.startswith(prefix) and name[len(prefix):].isdigit():
            return unit, doc.format(name[len(prefix):])
    return docs.get(name, ("", ""))


def _elements(names, docs) -> tuple[Element, ...]:
    return tuple(Element(n, *_doc(n, docs)) for n in names)


def _param_elements() -> tuple[Element, ...]:
    import dataclasses

    return tuple(Element(f.name, f.metadata["unit"], f.metadata["doc"]) for f in dataclasses.fields(Params)
                 if f.name in Params.names())  # structural fields (flow_model) are not in the vector


def _gain_elements(controller) -> tuple[Element, ...]:
    return tuple(Element(n, GAIN_UNITS[controller].get(n, "")) for n in design(controller).gains)


def _signal_docs(controller) -> dict:
    return _SIGNAL_DOCS | {"s": (_SURFACE_UNITS.get(controller, ""), "sliding surface")}


def _function(name, inputs, outputs, in_names, out_names) -> ca.Function:
    return ca.Function(name, inputs, outputs, in_names, out_names, {"cse": True})


def _bake(f: ca.Function, values: dict[str, np.ndarray], name: str) -> ca.Function:
    """``f`` with the inputs named in ``values`` replaced by numbers (folded into constants)."""
    ins = f.sx_in()
    args = [ca.DM(values[n]) if n in values else ins[i] for i, n in enumerate(f.name_in())]
    outs = f.call(args)
    keep = [i for i, n in enumerate(f.name_in()) if n not in values]
    return _function(name, [ins[i] for i in keep], outs, [f.name_in(i) for i in keep], f.name_out())


def _rk4(rhs, x, w, h, stages=None):
    """Classical RK4 of ``rhs(x, w)`` over ``h`` with ``w`` held; the operations of
    :func:`pneucas.integrate.rk4_step` in the same order, so the values agree to the last bit.
    ``stages``, if given, is a list that receives ``k1, k2, k3, k4`` (for :func:`_by_stage`)."""
    k1 = rhs(x, w)
    k2 = rhs(x + h / 2 * k1, w)
    k3 = rhs(x + h / 2 * k2, w)
    k4 = rhs(x + h * k3, w)
    if stages is not None:
        stages += [k1, k2, k3, k4]
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _by_stage(f: ca.Function, name: str) -> ca.Function:
    """``f``'s last output alone, as a Function ``name`` that evaluates ``f`` in ``f``'s order.

    ``f`` (SX) returns the RK4 stages ``k1..k4`` first and the step last.  CasADi sorts an SX
    Function depth first from its outputs in order, so with the stages first the C code computes
    the step stage by stage; from ``x_next`` alone it goes state by state, each state's chain
    through all four stages, with the stages' nozzles and friction interleaved.  Measured on the
    plant step: 1.10x -> 1.02x the hand-written step (bench/README.md), although it executes 4 %
    more instructions (the copies of this MX wrapper, the null tests of the stage outputs).
    The same operations on the same operands: the values do not change.  The stages are not
    stored (CasADi skips an output whose pointer is null)."""
    ins = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return ca.Function(name, ins, [f.call(ins)[-1]], f.name_in(), [f.name_out(f.n_out() - 1)])


def op_counts(f: ca.Function) -> Counter:
    """CasADi operations of an SX Function by kind (``"OP_MUL"`` -> count), without the
    input/output/constant loads; an MX Function (:func:`_by_stage`) is counted expanded."""
    f = f.expand() if f.is_a("MXFunction") else f
    names = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    c = Counter(names.get(f.instruction_id(k), str(f.instruction_id(k))) for k in range(f.n_instructions()))
    for k in ("OP_INPUT", "OP_OUTPUT", "OP_CONST", "OP_PARAMETER"):
        c.pop(k, None)
    return c


def _check_dt(dt):
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a positive sample period in s, got {dt!r}")
    return float(dt)


# -- plant --------------------------------------------------------------------------------------

def _plant_functions(friction: str, h, flow_model: str = "nozzle", stages=None, step=RK4):
    """``(step, outputs)`` over symbols ``x, u, p`` (and ``h`` when it is a symbol: plain RK4 only);
    ``stages``: see :func:`_rk4` (plain RK4 only: the split step gives none); ``step``: the
    :class:`~pneucas.plant.step.StepPlan`, whose split step is the simulation's own Function."""
    plant = build_plant(friction, flow_model)
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u")
    p, ns = symbolic()
    w = ca.vertcat(u, p)
    if step == RK4:
        x_next = _rk4(lambda xs, ws: plant.f(xs, ws[0], ws[1:]), x, w, h, stages)
    elif isinstance(h, ca.SX):
        raise ValueError(f"step_input: the plant needs the step {step.scheme!r} with {step.substeps} sub-step(s) "
                         f"(stiff friction or end stop), built for a fixed h; export with a fixed dt")
    else:
        xs, ts, ws = ca.SX.sym("x", 6), ca.SX.sym("t"), ca.SX.sym("w", w.shape[0])
        rhs = ca.Function("rhs", [xs, ts, ws], [plant.f(xs, ws[0], ws[1:])], ["x", "t", "w"], ["xdot"])
        x_next = plant_step(rhs, step, h, 1)(x, 0, w)
    y = ca.vertcat(*plant.h(x, u, p), measured_acceleration(x, ns, friction))
    return x, u, p, x_next, y


def plant_export(params: Params | None = None, friction: str = "lugre", dt: float = 1e-3, *,
                 params_input: bool = False, step_input: bool = False, name: str = "plant",
                 substeps: int | None = None) -> Export:
    """The plant's step ``(x, u[, p][, h]) -> x_next`` and its outputs ``(x, u[, p]) -> y``.

    Parameters
    ----------
    params : parameters baked in (default canonical) or, with ``params_input``, the example's.
    friction : "lugre" or "none".
    dt : step length h in s (baked unless ``step_input``).
    substeps : sub-steps per ``dt``; the step (plain RK4, or the split step of a stiff seal)
        is :func:`pneucas.plant.step.plan`'s for ``params`` at ``dt`` (``None``: the fewest).
        With ``params_input`` the C step is stable for ``params``' stiffness, not any other.
    """
    params = Params.canonical() if params is None else params
    dt = _check_dt(dt)
    step = plan(params, dt, friction, substeps)
    h = ca.SX.sym("h") if step_input else dt
    stages = []
    x, u, p, x_next, y = _plant_functions(friction, h, params.flow_model, stages, step)
    ins, names = [x, u, p], ["x", "u", "p"]
    if step_input:
        ins, names = ins + [h], names + ["h"]
    stage_names = [f"k{i + 1}" for i in range(len(stages))]
    step_f = _function(f"{name}_step_stages", ins, [*stages, x_next], names, [*stage_names, "x_next"])
    out = _function(f"{name}_outputs_casadi", [x, u, p], [y], ["x", "u", "p"], ["y"])
    if not params_input:
        step_f = _bake(step_f, {"p": params.vector()}, f"{name}_step_stages")
        out = _bake(out, {"p": params.vector()}, f"{name}_outputs_casadi")
    step_f = _by_stage(step_f, f"{name}_step_casadi")
    x_el = _elements(STATES, _STATE_DOCS)
    u_arg = Arg("u", "commanded voltage, held over the step (limited to +-u_max, then the deadband applies)",
                (Element("u", "V"),))
    p_arg = Arg("p", "plant parameters", _param_elements())
    step_args = [Arg("x", "plant state at the start of the step", x_el), u_arg]
    out_args = [Arg("x", "plant state", x_el), u_arg]
    if params_input:
        step_args.append(p_arg)
        out_args.append(p_arg)
    if step_input:
        step_args.append(Arg("h", "step length", (Element("h", "s"),)))
    how = "one RK4 step" if step == RK4 else f"{step.substeps} sub-step(s) of the {step.scheme!r} step"
    step_args.append(Arg("x_next", f"plant state after {how} of length h", x_el, output=True))
    y_el = _elements(OUTPUTS, dict(zip(OUTPUTS, zip(OUTPUT_UNITS, ("friction force", "signed orifice area",
                     "mass flow into chamber 1", "mass flow into chamber 2", "chamber 1 volume", "chamber 2 volume",
                     "end-stop force", "input after the +-u_max limit"))))) + (Element("a_p", "m/s^2", "piston acceleration"),)
    out_args.append(Arg("y", "plant outputs at (x, u)", y_el, output=True))
    entries = {
        "step": Entry(step_f, tuple(step_args), (f"One classical RK4 step of the plant (thesis (2.23), SPEC section 1), "
                      if step == RK4 else f"One step of the plant (thesis (2.23), SPEC section 1): {how} (pneucas.plant.step), ")
                      + f"friction {friction!r}, u held over the step" + ("" if step_input else f", h = {dt!r} s") + "."),
        "outputs": Entry(out, tuple(out_args), "Plant outputs at a state (friction force, flows, volumes, acceleration)."),
    }
    defaults = {"x0": params.initial_state(), "p": params.vector()}
    info = dict(kind="plant", friction=friction, flow_model=params.flow_model, dt=dt, params_input=params_input,
                step_input=step_input, scheme=step.scheme, substeps=step.substeps)
    return Export("plant", name, entries, {}, defaults, info)


def _example_plant(params: Params, friction: str, dt: float, trajectory: str, prefix: str,
                   substeps: int | None = None) -> dict[str, Entry]:
    """Baked plant step (:func:`pneucas.plant.step.plan`'s), plant outputs and reference, for
    ``main.c`` of a controller export."""
    x, u, p, x_next, y = _plant_functions(friction, dt, params.flow_model, step=plan(params, dt, friction, substeps))
    pv = {"p": params.vector()}
    step = _bake(_function(f"{prefix}_plant_step_casadi", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"]), pv,
                 f"{prefix}_plant_step_casadi")
    out = _bake(_function(f"{prefix}_plant_outputs_casadi", [x, u, p], [y], ["x", "u", "p"], ["y"]), pv,
                f"{prefix}_plant_outputs_casadi")
    ref = reference(trajectory).function
    t = ca.SX.sym("t")
    ref_f = _function(f"{prefix}_reference_casadi", [t], [ref(t)], ["t"], ["xd"])
    x_el = _elements(STATES, _STATE_DOCS)
    u_arg = Arg("u", "voltage", (Element("u", "V"),))
    return {
        "plant_step": Entry(step, (Arg("x", "", x_el), u_arg, Arg("x_next", "", x_el, True)), "simulated plant"),
        "plant_outputs": Entry(out, (Arg("x", "", x_el), u_arg,
                                     Arg("y", "", tuple(Element(n, "") for n in OUTPUTS + ("a_p",)), True)), ""),
        "reference": Entry(ref_f, (Arg("t", "", (Element("t", "s"),)),
                                   Arg("xd", "", tuple(Element(*e[:2]) for e in REFERENCE), True)), ""),
    }


# -- controller ---------------------------------------------------------------------------------

def controller_export(controller: str, gains: Gains, params: Params | None = None, *, trajectory: str = "ramp",
                      friction: str = "lugre", compensation: str = "none", observer: str = "none",
                      dt: float = 1e-3, reference_input: bool = True, params_input: bool = False,
                      name: str | None = None, plant_params: Params | None = None,
                      sensors: Sensors = IDEAL, substeps: int | None = None) -> Export:
    """One sample of a controller as ``(y, ref | t, xi[, g, p]) -> (u, xi_next, signals)``.

    The step is :func:`pneucas.controllers.sampled.build_controller`'s, the Function the
    simulation runs: ``y`` holds exactly the signals the rig measures and the law uses (of
    ``x_p, v_p, a_p, P1, P2``; found symbolically — with ``sensors`` a regression velocity or
    the pressure observer removes ``v_p`` or ``P1, P2``), ``ref`` the reference and its three
    derivatives at the sample, or (``reference_input=False``) the time ``t`` with the
    ``trajectory`` generated in C.  ``xi`` is everything the controller keeps (adaptive
    estimates, friction and pressure observers, the position window of the velocity fit,
    commands in flight); ``xi_next`` is it one sample period later.  Noise and quantization
    are the rig's, outside the step: ``main.c`` quantizes the position, samples every
    ``sample_time`` and delays the command by ``delay`` samples, as :mod:`pneucas.closedloop`.

    ``params`` is the controller's nominal model; ``plant_params`` (default the same) the
    plant that ``main.c`` simulates with friction ``friction``; ``dt`` the plant's step, by
    :func:`pneucas.plant.step.plan` with ``substeps`` (``None``: the fewest stable ones).
    """
    d = design(controller)
    d.check(compensation)
    if not isinstance(gains, Gains) or gains.controller != controller:
        raise ValueError(f"gains: expected a Gains set for {controller!r}, got {getattr(gains, 'controller', gains)!r}")
    if observer not in ("none", "pressure"):
        raise ValueError(f"observer: unknown observer {observer!r}; expected one of none, pressure")
    params = Params.canonical() if params is None else params
    plant_params = params if plant_params is None else plant_params
    dt = _check_dt(dt)
    K = sensors.ratio(dt)
    name = name or f"{controller}_controller"
    options = gains.options
    alpha = float((OBSERVER_DEFAULTS | gains.observer)["alpha"])
    ctrl = build_controller(controller, compensation, observer, options, alpha, sensors, K * dt)

    pc = ca.SX.sym("p", len(_param_elements()))
    g = ca.SX.sym("g", len(d.gains))
    xi = ca.SX.sym("xi", len(ctrl.states))
    if reference_input:
        r = ca.SX.sym("ref", 4)
        xd = r
    else:
        r = ca.SX.sym("t")
        xd = ca.vertcat(*reference(trajectory).expressions(r))
    used = [MEASURED.index(n) for n in ctrl.measured]
    y = ca.SX.sym("y", len(used))
    y_all = ca.vertcat(*[y[used.index(i)] if i in used else 0 for i in range(len(MEASURED))])
    outs = ctrl.step(xi, y_all, xd, g, pc)
    ref_name = "ref" if reference_input else "t"
    step = _function(f"{name}_step_casadi", [y, r, xi, g, pc], list(outs), ["y", ref_name, "xi", "g", "p"],
                     ["u", "xi_next", "signals"])
    if not params_input:
        step = _bake(step, {"g": gains.vector(), "p": params.vector()}, f"{name}_step_casadi")

    xi_el = _elements(ctrl.states, _STATE_DOCS)
    args = [Arg("y", "measured signals at the sample", tuple(Element(*MEASUREMENTS[i]) for i in used))]
    if reference_input:
        args.append(Arg("ref", "reference and its derivatives at the sample", tuple(Element(*e) for e in REFERENCE)))
    else:
        args.append(Arg("t", f"sample time; the reference {str(trajectory)!r} is evaluated in C", (Element("t", "s"),)))
    args.append(Arg("xi", "internal state at the sample" if ctrl.states else "internal state (none: pass NULL)", xi_el))
    if params_input:
        args += [Arg("g", f"gains of {controller}", _gain_elements(controller)),
                 Arg("p", "nominal model parameters of the controller", _param_elements())]
    period = K * dt
    args += [Arg("u", "voltage for the valve (after the +-u_max limit), to apply as soon as computed",
                 (Element("u", "V"),), True),
             Arg("xi_next", f"internal state at the next sample ({period!r} s later; not aliasing xi)", xi_el, True),
             Arg("signals", "diagnostics at the sample (may be NULL)", _elements(ctrl.signals, _signal_docs(controller)),
                 True)]
    entry = Entry(step, tuple(args), f"One sample of the {controller} law (compensation {compensation!r}, observer "
                  f"{observer!r}, options {dict(sorted(options.items()))}, sensors {sensors.label!r}), "
                  f"sample period {period!r} s.")
    example = _example_plant(plant_params, friction, dt, trajectory, f"{name}_example", substeps)
    cl = build_closed_loop(controller, trajectory, friction, compensation, observer, options, alpha, dt, sensors)
    x0 = cl.initial_state(plant_params, params, gains)[len(STATES):len(STATES) + len(ctrl.states)]
    defaults = {"xi0": x0, "g": gains.vector(), "p": params.vector(), "x0": plant_params.initial_state()}
    info = dict(kind="controller", controller=controller, trajectory=str(trajectory), friction=friction,
                compensation=compensation, observer=observer, options=dict(options), observer_alpha=alpha, dt=dt,
                reference_input=reference_input, params_input=params_input, gains_label=gains.label,
                measurements=list(ctrl.measured), states=list(ctrl.states), signals=list(ctrl.signals),
                sensors=dict(label=sensors.label, counts_per_metre=sensors.counts_per_metre, ratio=K,
                             delay=sensors.delay))
    return Export("controller", name, {"step": entry}, example, defaults, info)


# -- closed loop --------------------------------------------------------------------------------

def closed_loop_export(controller: str, gains: Gains, params: Params | None = None, *, trajectory: str = "ramp",
                       friction: str = "lugre", compensation: str = "none", observer: str = "none",
                       dt: float = 1e-3, params_input: bool = False, name: str | None = None,
                       controller_params: Params | None = None, sensors: Sensors = IDEAL,
                       substeps: int | None = None) -> Export:
    """Plant + controller: the simulation's own step ``(X, t[, p_plant, p_ctrl, g]) -> X_next`` and
    logged signals ``(X, t, ...) -> Y`` (:class:`pneucas.closedloop.ClosedLoop`); the plant's
    step and ``substeps`` per ``dt`` are :func:`pneucas.plant.step.plan`'s for ``params``."""
    if not isinstance(gains, Gains) or gains.controller != controller:
        raise ValueError(f"gains: expected a Gains set for {controller!r}, got {getattr(gains, 'controller', gains)!r}")
    params = Params.canonical() if params is None else params
    pc = params if controller_params is None else controller_params
    dt = _check_dt(dt)
    name = name or f"{controller}_closed_loop"
    alpha = float((OBSERVER_DEFAULTS | gains.observer)["alpha"])
    if sensors.noisy:
        raise ValueError("sensors: a closed-loop export runs without noise (noise stays outside the C step); "
                         "set position_noise and pressure_noise to 0")
    cl = build_closed_loop(controller, trajectory, friction, compensation, observer, gains.options, alpha, dt, sensors,
                           flow_model=params.flow_model, step=plan(params, dt, friction, substeps))
    vals = {"p_plant": params.vector(), "p_ctrl": pc.vector(), "g": gains.vector()}
    ins = cl.step.sx_in()
    step = _function(f"{name}_step_casadi", ins, cl.step.call(ins), cl.step.name_in(), ["X_next"])
    out = _function(f"{name}_outputs_casadi", ins, cl.outputs.call(ins), cl.step.name_in(), ["y"])
    if not params_input:
        step, out = _bake(step, vals, f"{name}_step_casadi"), _bake(out, vals, f"{name}_outputs_casadi")
    X_el = _elements(cl.states, _STATE_DOCS)
    args = [Arg("X", "closed-loop state at the sample (plant, then controller)", X_el),
            Arg("t", "sample time", (Element("t", "s"),))]
    if params_input:
        args += [Arg("p_plant", "plant parameters", _param_elements()),
                 Arg("p_ctrl", "controller's nominal parameters", _param_elements()),
                 Arg("g", f"gains of {controller}", _gain_elements(controller))]
    how = "RK4" if cl.plan == RK4 else f"{cl.plan.substeps} sub-step(s) of the {cl.plan.scheme!r} plant step"
    step_args = tuple(args) + (Arg("X_next", f"state at the next sample ({how} over {dt!r} s)", X_el, True),)
    out_args = tuple(args) + (Arg("y", "logged signals at the sample", _elements(cl.signals, _signal_docs(controller)), True),)
    entries = {"step": Entry(step, step_args, f"One sample of the closed loop {controller}, reference {str(trajectory)!r}, "
                             f"friction {friction!r}, compensation {compensation!r}, observer {observer!r}."),
               "outputs": Entry(out, out_args, "Logged signals at a sample.")}
    defaults = {"X0": cl.initial_state(params, pc, gains), "p_plant": vals["p_plant"], "p_ctrl": vals["p_ctrl"],
                "g": vals["g"]}
    info = dict(kind="closed-loop", controller=controller, trajectory=str(trajectory), friction=friction,
                flow_model=params.flow_model,
                compensation=compensation, observer=observer, options=dict(gains.options), observer_alpha=alpha,
                dt=dt, params_input=params_input, gains_label=gains.label, states=list(cl.states),
                signals=list(cl.signals))
    return Export("closed-loop", name, entries, {}, defaults, info)
