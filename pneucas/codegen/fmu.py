"""FMI 2.0 FMUs of an export: model exchange and co-simulation in one archive (SPEC §5).

``pneucas export KIND --format fmu --out DIR`` writes ``DIR/<name>.fmu``, built from the same
CasADi Functions as the C export (:mod:`pneucas.codegen.functions`), with every parameter an
input of the generated code, so that physical parameters (and gains) are FMU parameters.

One variable table (:class:`Variable`, built by :func:`fmu_model` from the export's documented
arguments) drives the ``modelDescription.xml``, the C tables and the documentation, as in the
Modelica Association's Reference-FMUs; one shared FMI wrapper (``fmi2/fmi2_glue.c``) serves
every FMU.  The generated functions all take ``(s, t, w, p)``: state, (sample) time, inputs
and parameters, laid out in one array ``r`` indexed by value reference.

Two kinds of model (see ``fmi2_glue.c`` and ``docs/fmu.md``):

* **continuous** (the plant): states ``x_v, P1, P2, v_p, x_p, z`` are continuous states; model
  exchange gives ``f(x, u, p)`` of (2.1)-(2.23) to the importer's solver; co-simulation takes
  one classical RK4 step of ``dt`` per ``dt`` of the communication step, ``u`` held — the
  integrator of ``pneucas simulate``.
* **sampled** (controller, closed loop): the state is discrete, sampled every ``dt``; model
  exchange raises a time event every ``dt``, co-simulation samples at every ``dt`` of the step.

The FMI headers (``fmi2Functions.h``, ``fmi2FunctionTypes.h``, ``fmi2TypesPlatform.h``, FMI
2.0.1, 2-clause BSD licence in each file) ship with pneucas as package data and are copied
into every FMU's ``sources/``: exporting needs no optional package.
"""

from __future__ import annotations

import hashlib
import json
import platform
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import casadi as ca
import numpy as np

from .. import __version__
from ..plant import build_plant
from .csource import FP_CONTRACT_OFF, c_literal, casadi_sources
from .functions import Export
from .names import check_name
from .toolchain import SHARED_FLAGS, shared_library

__all__ = ["FMI_HEADERS", "Variable", "FmuModel", "fmu_model", "model_description", "fmu_c_source", "write_fmu",
           "model_identifier", "platform_folder"]

FMI_DIR = Path(__file__).with_name("fmi2")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

_STATE_ARGS = ("x", "X", "xi")
_PARAM_ARGS = {"p": "", "p_plant": "", "p_ctrl": "controller.", "g": ""}
"""Parameter arguments and the prefix of their FMU names (the controller's nominal model of a
closed loop repeats the plant's field names)."""
_NOMINAL = {"x_v": 1e-3, "P1": 1e5, "P2": 1e5, "v_p": 0.1, "x_p": 0.1, "z": 1e-5}
"""Typical magnitudes of the plant states (m, Pa, Pa, m/s, m, m): the importer's solver scales
its absolute tolerance by them."""
_INPUT_START = {"x_p": "x_p0", "v_p": "v_p0", "P1": "P1_0", "P2": "P2_0"}
"""Start values of measurement inputs: the initial state of the parameter file (others: 0)."""
_RATE_UNITS = {"m": "m/s", "Pa": "Pa/s", "m/s": "m/s^2"}
_CALCULATED, _INPUT, _BEFORE_RUN = 0, 1, 2
"""Who may set a slot of r (the C table fmu_access, see fmi2_glue.c): nobody, always, or only
before the end of initialization (states' start values and fixed parameters)."""


@dataclass(frozen=True)
class Variable:
    """One FMI ScalarVariable (all are Real): value reference ``vr`` (index into ``r``)."""

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str
    description: str
    derivative_of: int | None = None  # vr of the state this is the derivative of
    nominal: float | None = None


@dataclass(frozen=True)
class FmuModel:
    """Everything an FMU is made of, before any text: the uniform Functions ``step``, ``out``
    (and, continuous, ``der``) of ``(s, t, w, p)``, the variable table, the layout of ``r``."""

    name: str
    kind: str
    continuous: bool
    dt: float
    functions: dict[str, ca.Function]
    variables: tuple[Variable, ...]
    slots: tuple[str, ...]  # name of every entry of r (hidden parameters included)
    start: np.ndarray  # value of every entry of r before initialization
    access: tuple[int, ...]  # _CALCULATED, _INPUT or _BEFORE_RUN per slot
    offsets: dict[str, tuple[int, int]]  # block -> (offset, size): s, w, p, y, der
    description: str
    stop_time: float


def fmu_model(export: Export, stop_time: float = 20.0) -> FmuModel:
    """The FMU of ``export`` (built with ``params_input=True``); see the module docstring.

    Raises
    ------
    ValueError if the export bakes its parameters in, or two variables would share a name.
    """
    if not export.info.get("params_input"):
        raise ValueError("export: an FMU needs the parameters as inputs (make_export(..., params_input=True))")
    if export.info.get("step_input"):
        raise ValueError("export: an FMU steps at its own dt (make_export(..., step_input=False))")
    step = export.entries["step"]
    outputs_entry = export.entries.get("outputs")
    continuous = export.kind == "plant"
    state = next(a for a in step.inputs if a.name in _STATE_ARGS)
    time = next((a for a in step.inputs if a.name == "t"), None)
    params = [a for a in step.inputs if a.name in _PARAM_ARGS]
    inputs = [a for a in step.inputs if a not in (state, time) and a not in params]
    ns = state.size
    w_names = [e.name for a in inputs for e in a.elements] + ([e.name for e in time.elements[1:]] if time else [])
    p_names = [_PARAM_ARGS[a.name] + e.name for a in params for e in a.elements]
    s, t = ca.SX.sym("s", ns), ca.SX.sym("t")
    w, p = ca.SX.sym("w", len(w_names)), ca.SX.sym("p", len(p_names))

    def args_of(entry):
        vals, iw, ip = {state.name: s}, 0, 0
        for a in inputs:
            vals[a.name], iw = w[iw:iw + a.size], iw + a.size
        for a in params:
            vals[a.name], ip = p[ip:ip + a.size], ip + a.size
        if time is not None:
            vals["t"] = ca.vertcat(t, w[iw:iw + time.size - 1])
        return [vals[n] for n in entry.function.name_in()]

    res = step.function.call(args_of(step))
    names_out = step.function.name_out()
    s_next = res[names_out.index(f"{state.name}_next")]
    y_args = [a for a in step.outputs if a.name != f"{state.name}_next"]
    y_parts = [res[names_out.index(a.name)] for a in y_args]
    if outputs_entry is not None:
        y_parts += outputs_entry.function.call(args_of(outputs_entry))
        y_args += list(outputs_entry.outputs)
    y = ca.vertcat(*y_parts)
    sym = [s, t, w, p]
    in_names = ["s", "t", "w", "p"]
    mk = lambda key, e: ca.Function(f"{export.name}_fmu_{key}", sym, [e], in_names, [key], {"cse": True})  # noqa: E731
    functions = {"step": mk("step", s_next), "out": mk("out", y)}
    if continuous:
        u_index = w_names.index("u")
        plant = build_plant(export.info["friction"], export.info.get("flow_model", "nozzle"))
        functions["der"] = mk("der", plant.f(s, w[u_index], p))

    used = np.zeros(len(p_names), dtype=bool)
    for f in functions.values():
        used |= np.array(f.which_depends("p", [f.name_out(0)], 1, False), dtype=bool)

    # layout of r: state | inputs | parameters | outputs | derivatives
    y_el = [e for a in y_args for e in a.elements]
    w_el = [e for a in inputs for e in a.elements] + (list(time.elements[1:]) if time else [])
    p_el = [(_PARAM_ARGS[a.name] + e.name, e) for a in params for e in a.elements]
    offsets, pos = {}, 0
    for key, size in (("s", ns), ("w", len(w_el)), ("p", len(p_el)), ("y", len(y_el)), ("der", ns if continuous else 0)):
        offsets[key], pos = (pos, size), pos + size
    x0 = np.asarray(export.defaults[{"x": "x0", "X": "X0", "xi": "xi0"}[state.name]], float)
    p0 = np.concatenate([np.asarray(export.defaults[a.name], float) for a in params]) if params else np.zeros(0)
    by_name = dict(zip(p_names, p0))
    w0 = [float(by_name.get(_INPUT_START.get(e.name, ""), 0.0)) for e in w_el]
    start = np.concatenate([x0, w0, p0, np.zeros(len(y_el) + offsets["der"][1])])

    variables, slots, access = [], [], []

    def add(name, access_kind, *table):  # one slot of r; a Variable unless ``table`` is empty
        if table:
            variables.append(Variable(name, len(slots), *table))
        slots.append(name)
        access.append(access_kind)

    kind = "continuous" if continuous else "discrete"
    for e in state.elements:
        add(e.name, _BEFORE_RUN, "output", kind, "exact", float(start[len(slots)]), e.unit, e.doc, None,
            _NOMINAL.get(e.name) if continuous else None)
    for e in w_el:
        add(e.name, _INPUT, "input", "continuous", None, float(start[len(slots)]), e.unit, e.doc)
    for (name, e), is_used in zip(p_el, used):
        if is_used:
            add(name, _BEFORE_RUN, "parameter", "fixed", "exact", float(start[len(slots)]), e.unit, e.doc)
        else:  # the equations do not depend on it: not a variable, its slot keeps the export's value
            add(name, _CALCULATED)
    for e in y_el:
        add(e.name, _CALCULATED, "output", kind, "calculated", None, e.unit, e.doc)
    for i, e in enumerate(state.elements if continuous else ()):
        add(f"der({e.name})", _CALCULATED, "local", "continuous", "calculated", None, _RATE_UNITS.get(e.unit, ""),
            f"time derivative of {e.name}", offsets["s"][0] + i, _NOMINAL.get(e.name))
    names = [v.name for v in variables]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"export: FMU variable names would repeat: {', '.join(dup)}")
    desc = f"pneucas {export.kind} FMU: {step.doc}"
    return FmuModel(export.name, export.kind, continuous, float(export.info["dt"]), functions, tuple(variables),
                    tuple(slots), start, tuple(access), offsets, desc, float(stop_time))


def _unit(unit: str) -> str | None:
    return None if unit in ("", "-") else unit


def _guid(model: FmuModel, casadi_c: str) -> str:
    h = hashlib.sha256(casadi_c.encode())
    h.update(repr((model.variables, model.offsets, model.dt, model.continuous)).encode())
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "pneucas-fmu:" + h.hexdigest())) + "}"


def model_description(model: FmuModel, guid: str) -> str:
    """``modelDescription.xml`` (FMI 2.0) of ``model``."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model.name, "guid": guid, "description": model.description,
        "generationTool": f"pneucas {__version__} (CasADi {ca.__version__})", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0"})
    for tag, extra in (("ModelExchange", {}), ("CoSimulation", {"canHandleVariableCommunicationStepSize": "true"})):
        el = ET.SubElement(root, tag, {"modelIdentifier": model.name, "canGetAndSetFMUstate": "true", **extra})
        ET.SubElement(ET.SubElement(el, "SourceFiles"), "File", {"name": f"{model.name}.c"})
    units = ET.SubElement(root, "UnitDefinitions")
    for u in sorted({_unit(v.unit) for v in model.variables} - {None}):
        ET.SubElement(units, "Unit", {"name": u})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(model.stop_time),
                                               "stepSize": repr(model.dt)})
    mv = ET.SubElement(root, "ModelVariables")
    index = {}
    for i, v in enumerate(model.variables, start=1):
        index[v.vr] = i
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description, "causality": v.causality,
                 "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        real = {}
        if _unit(v.unit):
            real["unit"] = v.unit
        if v.start is not None:
            real["start"] = repr(float(v.start))
        if v.derivative_of is not None:
            real["derivative"] = str(index[v.derivative_of])
        if v.nominal is not None:
            real["nominal"] = repr(v.nominal)
        ET.SubElement(sv, "Real", real)
    ms = ET.SubElement(root, "ModelStructure")
    outs = [index[v.vr] for v in model.variables if v.causality == "output"]
    ders = [index[v.vr] for v in model.variables if v.derivative_of is not None]
    unknowns = sorted([index[v.vr] for v in model.variables if v.causality == "output" and v.initial == "calculated"]
                      + ders)
    for tag, items in (("Outputs", outs), ("Derivatives", ders), ("InitialUnknowns", unknowns)):
        if items:
            el = ET.SubElement(ms, tag)
            for i in items:
                ET.SubElement(el, "Unknown", {"index": str(i)})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _c_array(ctype: str, name: str, values, fmt) -> str:
    values = list(values) or [0]
    body = ",\n  ".join(", ".join(fmt(v) for v in values[i:i + 6]) for i in range(0, len(values), 6))
    return f"static const {ctype} {name}[{len(values)}] = {{\n  {body}\n}};\n"


def fmu_c_source(model: FmuModel) -> tuple[str, str]:
    """``(c_text, guid)``: the FMU's one C file (configuration, CasADi's code, the FMI glue)."""
    funcs = list(model.functions.values())
    casadi_c, _ = casadi_sources(funcs, f"{model.name}_fmu_casadi")
    guid = _guid(model, casadi_c)
    sizes = {k: max(getattr(f, f"sz_{k}")() for f in funcs) for k in ("arg", "res", "iw", "w")}
    o = model.offsets
    nominal = [_NOMINAL.get(n, 1.0) for n in model.slots[o["s"][0]:o["s"][0] + o["s"][1]]]
    config = [f"/* {model.name}.c -- FMI 2.0 FMU generated by pneucas {__version__} (CasADi {ca.__version__}); do not "
              f"edit: re-run `pneucas export ... --format fmu`. */",
              f"#define FMU_GUID {json.dumps(guid)}",
              f"#define FMU_CONTINUOUS {int(model.continuous)}",
              f"#define FMU_DT {c_literal(model.dt)}", f"#define FMU_DT_TEXT {json.dumps(repr(model.dt))}",
              f"#define FMU_NR {len(model.slots)}",
              f"#define FMU_OS {o['s'][0]}", f"#define FMU_NS {o['s'][1]}", f"#define FMU_OW {o['w'][0]}",
              f"#define FMU_OP {o['p'][0]}", f"#define FMU_OY {o['y'][0]}", f"#define FMU_NY {o['y'][1]}",
              f"#define FMU_OD {o['der'][0]}",
              *[f"#define FMU_{k.upper()} {f.name()}" for k, f in model.functions.items()],
              *[f"#define FMU_SZ_{k.upper()} {v}" for k, v in sizes.items()], ""]
    tables = [_c_array("double", "fmu_start", model.start, c_literal),
              _c_array("unsigned char", "fmu_access", model.access, str),
              _c_array("char *const", "fmu_names", model.slots, json.dumps),
              _c_array("double", "fmu_nominal", nominal, c_literal)]
    glue = (FMI_DIR / "fmi2_glue.c").read_text()
    text = FP_CONTRACT_OFF + "\n".join(config) + "\n" + casadi_c + "\n" + "\n".join(tables) + "\n" + glue
    return text, guid


def platform_folder() -> tuple[str, str]:
    """``(folder, suffix)`` of the FMI 2.0 binary for this host (``linux64``, ``.so``, ...)."""
    system, bits = platform.system(), 64 if platform.architecture()[0] == "64bit" else 32
    table = {"Linux": ("linux", ".so"), "Darwin": ("darwin", ".dylib"), "Windows": ("win", ".dll")}
    if system not in table:
        raise ValueError(f"platform: no FMI 2.0 binary folder for {system!r}")
    name, suffix = table[system]
    return f"{name}{bits}", suffix


def model_identifier(kind: str, controller: str | None = None, name: str | None = None) -> str:
    """The FMU's model identifier and file stem: ``name``, else the export's default name
    (``plant``, ``<controller>_controller``, ``<controller>_closed_loop``)."""
    if name is not None:
        return name
    return "plant" if kind == "plant" else f"{controller}_{kind.replace('-', '_')}"


def write_fmu(export: Export, out_dir: str | Path, stop_time: float = 20.0) -> Path:
    """Write ``out_dir/<name>.fmu`` (the folder is created if missing; an existing archive of
    that name is replaced whole, atomically: a failure leaves no partial file).

    The binary is compiled for this host with the project's compiler and flags
    (:data:`~pneucas.codegen.toolchain.SHARED_FLAGS`, including ``-ffp-contract=off``) through
    the compile cache.  Returns the archive's path.  Raises ``ValueError`` for a bad export, name
    (:func:`~pneucas.codegen.names.check_name`) or output path, :class:`~pneucas.codegen.toolchain.CompilerUnavailable` or ``CompileError``.
    """
    from .._outputs import Outputs

    check_name(export.name, export.kind, "fmu")
    outs = Outputs()
    target = outs.file("out_dir", Path(out_dir) / f"{export.name}.fmu", make_folder=True)
    model = fmu_model(export, stop_time)
    c_text, guid = fmu_c_source(model)
    folder, suffix = platform_folder()
    lib = shared_library(c_text, model.name, SHARED_FLAGS + (f"-I{FMI_DIR}",))

    def write(path: Path) -> None:
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description(model, guid))
            z.writestr(f"sources/{model.name}.c", c_text)
            for h in FMI_HEADERS:
                z.write(FMI_DIR / h, f"sources/{h}")
            z.write(lib, f"binaries/{folder}/{model.name}{suffix}")

    with outs:
        outs.stage(target, write)
    return target
