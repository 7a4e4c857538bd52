"""Tuning specifications: what to tune, against what cost, on which scenarios (TOML).

Example (``tuning/dabsmc.toml``)::

    controller = "dabsmc"
    compensation = "adaptive"        # friction compensation of the tuned loop
    friction = "lugre"               # plant friction
    observer = "none"
    base_gains = "hand"              # shipped set ("thesis", "hand", ...) or a gain file path:
                                     # start values of tuned gains, values of the others, options
    plant = "mine.toml"              # optional: the plant's parameter file (see below)
    controller_model = "model.toml"  # optional: the controller's model (see below)
    references = ["ramp"]            # shipped names (the thesis's, in metres) or REF.toml / REF.csv
                                     # files (pneucas.references.load_reference); each must stay
                                     # inside +-(L/2 - margin) of every scenario's plant
    horizon = 8.0                    # s, simulated per reference and scenario
    settle = 1.0                     # s: samples before this are not costed (the start-up
                                     # transient; the report judges errors after 1 s); default 0
    dt = 1e-3
    [options]                        # optional: override base_gains' options (pneucas.gains.OPTIONS)
    v_smooth = 1e-3
    [tune]                           # tuned gains, log-parametrized: [lower, upper] in the gain's
    k2 = [10.0, 1000.0]              # unit, or bounds relative to the start value g0:
    eta = {scale = [0.01, 100.0]}    # g0/100 .. 100 g0 (a spec that carries to another cylinder)
    [weights]                        # cost = mean over runs of mean_k(e e_k^2 + u u_k^2 + du du_k^2)
    e = 1.0                          # 1/m^2
    u = 1e-8                         # 1/V^2
    du = 0.0                         # 1/(V/s)^2
    [smoothing]
    delta = 0.01                     # surrogate width, relative to each argument's RMS
    homotopy = [0.003, 0.001]        # smaller widths, tried in turn while the exact-plant cost
                                     # of the best iterate is not below the start's
    [constraints]
    sylvester_margin = 1e-3          # DAB-SMC: normalized Sylvester minors of Q >= margin
    [[scenarios]]                    # plant parameter multipliers; "friction" scales all of
    name = "nominal"                 # sigma0, sigma1, sigma2, F_S, F_C
    [[scenarios]]
    name = "heavy"
    M = 1.2
    [sensors]                        # optional: the rig (pneucas.sensors), inline keys or
    file = "fast_rig"                # file = a shipped rig name or a sensors file path
    [solver]
    max_iter = 30
    patience = 10                    # stop IPOPT after 10 iterations without a new best exact-plant
                                     # cost (0: never)
    polish = 60                      # Nelder-Mead evaluations on the exact plant at the end (0: none)
    polish_step = 0.05               # its start simplex: each log-gain moved by this (0.05: 5 %)
    [solver.ipopt]                   # passed to IPOPT as ipopt.<name>
    tol = 1e-6

Plant vs controller model (SPEC §5, §6).  The spec's *nominal* parameters are the controller's
model: the law, its observers and its initial estimates use them in every run.  The scenarios
(and the report's held-out cases) are multipliers of the *plant*'s parameters.  Parameter files
named by the spec are read relative to the spec's folder:

- ``plant = "P.toml"``: the plant the scenarios perturb (its ``flow_model`` included); absent:
  the plant is the controller's model (the thesis studies);
- ``controller_model = "C.toml"``: the controller's model; absent: ``controller_params`` of
  :func:`load_spec` (``pneucas tune --controller-params``), else the plant file, else canonical
  (as ``pneucas simulate``, whose controller model defaults to ``--params``).  A spec that names
  ``controller_model`` and a ``controller_params`` that differs from it is refused (the field
  and both values named): the model is given once, or twice the same.

``TuningSpec.inputs`` lists every file the spec names (plant, controller model, base gains,
reference files, sensors; not the spec itself): the files a command must not overwrite.

Errors are :class:`SpecError` (a ``ValueError``), one line naming the field.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .._toml import finite_real, read_toml
from ..closedloop import OBSERVERS
from ..controllers import design
from ..gains import GainError, Gains, load_gains, shipped
from ..params import ParameterError, Params, load
from ..plant import FRICTION_MODELS
from ..references import REFERENCES, TrajectoryError, check_within_stroke, load_reference, reference
from ..sensors import IDEAL, SensorError, Sensors, from_table, load_sensors, shipped_sensors

__all__ = ["TuningSpec", "SpecError", "load_spec", "FRICTION_FIELDS"]

FRICTION_FIELDS = ("sigma0", "sigma1", "sigma2", "F_S", "F_C")
_TOP = {"controller", "compensation", "friction", "observer", "base_gains", "references", "horizon", "settle", "dt",
        "tune", "weights", "smoothing", "constraints", "scenarios", "solver", "sensors", "options", "plant",
        "controller_model"}


class SpecError(ValueError):
    """An invalid tuning specification; one line naming the field."""


@dataclass(frozen=True)
class TuningSpec:
    """A validated tuning specification (see the module docstring for the fields)."""

    controller: str
    base: Gains
    bounds: dict
    compensation: str = "none"
    friction: str = "lugre"
    observer: str = "none"
    references: tuple = ("ramp",)
    horizon: float = 8.0
    dt: float = 1e-3
    weights: dict = field(default_factory=lambda: {"e": 1.0, "u": 0.0, "du": 0.0})
    delta: float = 0.01
    homotopy: tuple = ()
    sylvester_margin: float = 1e-3
    scenarios: tuple = ({"name": "nominal"},)
    max_iter: int = 30
    patience: int = 0
    polish: int = 0
    ipopt: dict = field(default_factory=dict)
    source: str = ""
    sensors: Sensors = IDEAL
    nominal: Params = field(default_factory=Params.canonical)
    settle: float = 0.0
    polish_step: float = 0.05
    plant: Params | None = None
    inputs: tuple = ()

    @property
    def first_costed(self) -> int:
        """Index of the first costed sample (``settle / dt``)."""
        return int(round(self.settle / self.dt))

    @property
    def plant_nominal(self) -> Params:
        """The plant the scenarios perturb: the spec's ``plant`` file, else the controller's model."""
        return self.nominal if self.plant is None else self.plant

    def plant_params(self, nominal: Params | None = None) -> list[Params]:
        """The plant parameters of every scenario: multipliers of ``nominal`` (default
        :attr:`plant_nominal`)."""
        nominal = self.plant_nominal if nominal is None else nominal
        out = []
        for sc in self.scenarios:
            changes = {}
            for key, factor in sc.items():
                if key == "name":
                    continue
                for name in (FRICTION_FIELDS if key == "friction" else (key,)):
                    changes[name] = getattr(nominal, name) * factor
            out.append(nominal.replace(**changes))
        return out


def _num(where, value, positive=True):
    value = finite_real(where, value, SpecError)
    if positive and value <= 0:
        raise SpecError(f"{where}: must be > 0, got {value!r}")
    return value


_IPOPT_TYPES = {"is_int()": (int, "an integer"), "is_double()": ((int, float), "a real number"),
                "is_string()": (str, "a string")}
"""CasADi's type assertion for an IPOPT option -> accepted Python types and their description."""


def _ipopt_solver(options: dict):
    import casadi as ca

    x = ca.SX.sym("x")
    return ca.nlpsol("check", "ipopt", {"x": x, "f": x**2},
                     {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                      **{f"ipopt.{k}": v for k, v in options.items()}})


def _ipopt_type(name: str):
    """``(types, description)`` of IPOPT option ``name``, or None if IPOPT has no such option.

    Asked by passing a list, which no option accepts: CasADi's type assertion names the type
    before IPOPT sees a value.
    """
    try:
        _ipopt_solver({name: [0]})
    except RuntimeError as exc:
        return next((kind for key, kind in _IPOPT_TYPES.items() if key in str(exc)), None)
    raise AssertionError(f"IPOPT accepted a list for option {name!r}")  # pragma: no cover


def _check_ipopt(options: dict) -> None:
    """Reject unknown, ill-typed (``acceptable_iter = 3.5``) or invalid IPOPT options now, one at a
    time so that the message names the offending one, not after the cost is built."""
    for name, value in options.items():
        where = f"solver.ipopt.{name}"
        kind = _ipopt_type(name)
        if kind is None:
            raise SpecError(f"{where}: IPOPT has no such option")
        types, what = kind
        if isinstance(value, bool) or not isinstance(value, types):
            raise SpecError(f"{where}: IPOPT takes {what}, got {value!r}")
        if isinstance(value, float):
            finite_real(where, value, SpecError)
        with _captured_stdout() as printed:  # IPOPT prints an invalid setting and its documentation
            try:
                solver = _ipopt_solver({name: value})
                solver(x0=1.0)
                status = None if solver.stats()["success"] else solver.stats()["return_status"]
            except RuntimeError:
                status = "invalid setting"
        if status is not None:
            detail = next((ln.strip().removeprefix("Setting: ").removesuffix(" Check the option documentation.")
                           for ln in printed if ln.startswith("Setting:")), status)
            raise SpecError(f"{where}: IPOPT rejects {value!r} ({detail.rstrip('.')[:160]})")


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: C's buffered stdout is written before fd 1 changes back."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library handle (Windows): nothing buffered to lose
        pass


@contextlib.contextmanager
def _captured_stdout():
    """Keep what is printed meanwhile off the terminal; yields a list that holds its lines on exit.

    IPOPT prints an invalid setting with its documentation through CasADi, which writes to
    Python's ``sys.stdout``; C code may also write to file descriptor 1 directly: both are caught.
    """
    sys.stdout.flush()
    lines: list[str] = []
    text = io.StringIO()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            with contextlib.redirect_stdout(text):
                yield lines
        finally:
            _flush_c_stdio()
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            lines += text.getvalue().splitlines() + tmp.read().decode(errors="replace").splitlines()


def load_spec(path: str | Path, controller_params: Params | None = None) -> TuningSpec:
    """Read and validate a tuning specification file; ``controller_params`` is the controller's
    model when the spec names no ``controller_model`` (see the module docstring), and must equal
    it when it does."""
    path = Path(path)
    data = read_toml(path, "tuning spec", SpecError)
    try:
        return _from_dict(data, path, controller_params)
    except (SpecError, GainError) as exc:
        raise SpecError(f"{path}: {exc}") from None


def _params_file(data: dict, key: str, path: Path) -> tuple[Params | None, Path | None]:
    """The parameter file the spec names under ``key`` (relative to the spec's folder) and its path."""
    if key not in data:
        return None, None
    name = data[key]
    if not isinstance(name, str) or not name:
        raise SpecError(f"{key}: must be a parameter file path, got {name!r}")
    candidate = Path(name) if Path(name).is_absolute() else path.parent / name
    try:
        return load(candidate), candidate
    except ParameterError as exc:
        raise SpecError(f"{key}: {exc}") from None


def _first_difference(a: Params, b: Params) -> str:
    """``"<section>.<name>: <a> vs <b>"`` for the first field where ``a`` and ``b`` differ."""
    for f in dataclasses.fields(a):
        if getattr(a, f.name) != getattr(b, f.name):
            return f"{f.metadata['section']}.{f.name}: {getattr(a, f.name)!r} vs {getattr(b, f.name)!r}"
    return ""  # pragma: no cover - only called for a != b


def _models(data: dict, path: Path, controller_params: Params | None) -> tuple[Params, Params | None, list[Path]]:
    """The controller's model, the plant file's parameters (None: the model is the plant) and
    the parameter files named (module docstring)."""
    model, model_path = _params_file(data, "controller_model", path)
    plant, plant_path = _params_file(data, "plant", path)
    if model is not None and controller_params is not None and model != controller_params:
        raise SpecError(f"controller_model: {model_path} differs from the controller_params given "
                        f"(--controller-params) in {_first_difference(model, controller_params)}; give the model once")
    nominal = next((p for p in (model, controller_params, plant) if p is not None), None)
    return (Params.canonical() if nominal is None else nominal), plant, [p for p in (plant_path, model_path) if p]


def _bounds(name: str, b, start: float) -> tuple[float, float]:
    """``[tune]`` entry of gain ``name``: ``[lower, upper]`` or ``{scale = [lo, hi]}`` (bounds
    ``lo * start .. hi * start``), checked to hold ``start``."""
    if isinstance(b, dict):
        extra = sorted(set(b) - {"scale"})
        if extra or "scale" not in b:
            raise SpecError(f"tune.{name}.{extra[0]}: unknown key (expected scale = [lo, hi])" if extra else
                            f"tune.{name}: a table must give scale = [lo, hi] (bounds relative to the start value)")
        s = b["scale"]
        if not (isinstance(s, list) and len(s) == 2):
            raise SpecError(f"tune.{name}.scale: must be [lo, hi], got {s!r}")
        lo, hi = _num(f"tune.{name}.scale[0]", s[0]), _num(f"tune.{name}.scale[1]", s[1])
        if not lo <= 1 <= hi or not lo < hi:
            raise SpecError(f"tune.{name}.scale: must satisfy lo <= 1 <= hi, lo < hi (the start value {start!r} "
                            f"inside), got {s!r}")
        return lo * start, hi * start
    if not (isinstance(b, list) and len(b) == 2):
        raise SpecError(f"tune.{name}: must be [lower, upper] or {{scale = [lo, hi]}}, got {b!r}")
    lo, hi = _num(f"tune.{name}[0]", b[0]), _num(f"tune.{name}[1]", b[1])
    if not lo < hi:
        raise SpecError(f"tune.{name}: lower bound {lo!r} must be below upper bound {hi!r}")
    if not lo <= start <= hi:
        raise SpecError(f"tune.{name}: start value {start!r} (from base_gains) lies outside [{lo!r}, {hi!r}]")
    return lo, hi


def _from_dict(data: dict, path: Path, controller_params: Params | None) -> TuningSpec:
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise SpecError(f"unknown key(s) {', '.join(unknown)}")
    nominal, plant, inputs = _models(data, path, controller_params)
    for section in ("tune", "weights", "smoothing", "constraints", "solver", "sensors", "options"):
        if section in data and not isinstance(data[section], dict):
            raise SpecError(f"{section}: must be a table ([{section}]), got {data[section]!r}")
    controller = data.get("controller")
    if not isinstance(controller, str):
        raise SpecError("controller: missing (e.g. controller = \"dabsmc\")")
    try:
        d = design(controller)
        d.check(data.get("compensation", "none"))
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    for key, choices in (("friction", FRICTION_MODELS), ("observer", OBSERVERS)):
        if data.get(key, "lugre" if key == "friction" else "none") not in choices:
            raise SpecError(f"{key}: must be one of {', '.join(choices)}, got {data[key]!r}")
    base = data.get("base_gains", "thesis")
    if not isinstance(base, str):
        raise SpecError(f"base_gains: must be a shipped set name or a file path, got {base!r}")
    candidate = (path.parent / base) if not Path(base).is_absolute() else Path(base)
    try:
        gains = load_gains(candidate, controller) if candidate.suffix == ".toml" else shipped(controller, base)
    except GainError as exc:
        raise SpecError(f"base_gains: {exc}") from None
    inputs += [candidate] if candidate.suffix == ".toml" else []
    if "options" in data:
        try:
            gains = gains.with_options(**data["options"])
        except GainError as exc:  # "options.<name>: ..." already names the field
            raise SpecError(str(exc)) from None
    refs = data.get("references", ["ramp"])
    if not isinstance(refs, list) or not refs:
        raise SpecError(f"references: must be a non-empty list of {', '.join(REFERENCES)} or REF.toml/REF.csv files, "
                        f"got {refs!r}")
    refs = [_reference(i, r, path, inputs) for i, r in enumerate(refs)]
    tune = data.get("tune")
    if not isinstance(tune, dict) or not tune:
        raise SpecError("tune: missing table of tuned gains, e.g. [tune] k1 = [1.0, 1000.0]")
    bounds = {}
    for name, b in tune.items():
        if name not in d.gains:
            raise SpecError(f"tune.{name}: unknown gain for {controller} (expected {', '.join(d.gains)})")
        bounds[name] = _bounds(name, b, gains.values[name])
    weights = {"e": 1.0, "u": 0.0, "du": 0.0}
    for k, v in data.get("weights", {}).items():
        if k not in weights:
            raise SpecError(f"weights.{k}: unknown weight (expected e, u, du)")
        weights[k] = _num(f"weights.{k}", v, positive=False)
        if weights[k] < 0:
            raise SpecError(f"weights.{k}: must be >= 0, got {v!r}")
    if weights["e"] <= 0:
        raise SpecError("weights.e: the tracking weight must be > 0")
    scenarios = data.get("scenarios", [{"name": "nominal"}])
    if not isinstance(scenarios, list) or not scenarios:
        raise SpecError("scenarios: must be a non-empty array of tables ([[scenarios]])")
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, dict):
            raise SpecError(f"scenarios[{i}]: must be a table")
        if not isinstance(sc.get("name", ""), str):
            raise SpecError(f"scenarios[{i}].name: must be a string, got {sc['name']!r}")
        for k, v in sc.items():
            if k == "name":
                continue
            if k != "friction" and k not in Params.names():
                raise SpecError(f"scenarios[{i}].{k}: unknown parameter")
            _num(f"scenarios[{i}].{k}", v)
    spec_tmp = TuningSpec(controller, gains, bounds, scenarios=tuple(scenarios))
    try:
        plants = spec_tmp.plant_params(nominal if plant is None else plant)
    except ValueError as exc:
        raise SpecError(f"scenarios: {exc}") from None
    for i, ref in enumerate(refs):
        for sc, pp in zip(scenarios, plants):
            try:
                check_within_stroke(ref, pp)
            except TrajectoryError as exc:
                raise SpecError(f"references[{i}]: {exc} (scenario {sc.get('name', '')!r})") from None
    for section, allowed in (("smoothing", {"delta", "homotopy"}), ("constraints", {"sylvester_margin"})):
        extra = set(data.get(section, {})) - allowed
        if extra:
            raise SpecError(f"{section}.{sorted(extra)[0]}: unknown key")
    solver = dict(data.get("solver", {}))
    ipopt = solver.pop("ipopt", {})
    max_iter = solver.pop("max_iter", 30)
    polish, patience = solver.pop("polish", 0), solver.pop("patience", 0)
    polish_step = _num("solver.polish_step", solver.pop("polish_step", 0.05))
    if solver:
        raise SpecError(f"solver.{sorted(solver)[0]}: unknown key (expected max_iter, patience, polish, polish_step, "
                        "[solver.ipopt])")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise SpecError(f"solver.max_iter: must be a positive integer, got {max_iter!r}")
    for key, value in (("polish", polish), ("patience", patience)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise SpecError(f"solver.{key}: must be an integer >= 0, got {value!r}")
    delta = _num("smoothing.delta", data.get("smoothing", {}).get("delta", 0.01))
    homotopy = data.get("smoothing", {}).get("homotopy", [])
    if not isinstance(homotopy, list):
        raise SpecError(f"smoothing.homotopy: must be a list of widths, got {homotopy!r}")
    homotopy = [_num(f"smoothing.homotopy[{i}]", v) for i, v in enumerate(homotopy)]
    if any(b >= a for a, b in zip([delta, *homotopy], homotopy)):
        raise SpecError(f"smoothing.homotopy: widths must decrease from delta = {delta!r}, got {homotopy!r}")
    if not isinstance(ipopt, dict):
        raise SpecError(f"solver.ipopt: must be a table ([solver.ipopt]), got {ipopt!r}")
    _check_ipopt(ipopt)
    horizon, dt = _num("horizon", data.get("horizon", 8.0)), _num("dt", data.get("dt", 1e-3))
    if abs(round(horizon / dt) * dt - horizon) > 1e-9 * horizon:
        raise SpecError(f"horizon: {horizon!r} s is not a whole number of steps dt = {dt!r} s")
    for ref in refs:
        try:
            reference(ref).check_horizon(horizon)
        except TrajectoryError as exc:
            raise SpecError(f"horizon: {exc}") from None
    settle = _num("settle", data.get("settle", 0.0), positive=False)
    if not 0 <= settle < horizon - dt:
        raise SpecError(f"settle: must lie in [0, horizon - dt) = [0, {horizon - dt!r}) s, got {settle!r}")
    return TuningSpec(
        controller, gains, bounds, data.get("compensation", "none"), data.get("friction", "lugre"),
        data.get("observer", "none"), tuple(refs), horizon, dt, weights, delta, tuple(homotopy),
        _num("constraints.sylvester_margin", data.get("constraints", {}).get("sylvester_margin", 1e-3)),
        tuple(scenarios), max_iter, patience, polish, dict(ipopt), str(path), _sensors(data.get("sensors"), path, inputs),
        nominal, settle, polish_step, plant, tuple(inputs))


def _reference(i: int, name, path: Path, inputs: list):
    """``references[i]``: a shipped name (kept as the string, as before) or a ``REF.toml`` /
    ``REF.csv`` file relative to the spec (its :class:`~pneucas.references.Reference`; the path
    is appended to ``inputs``)."""
    if name in REFERENCES:
        return name
    if not isinstance(name, str) or Path(name).suffix.lower() not in (".toml", ".csv"):
        raise SpecError(f"references[{i}]: must be one of {', '.join(REFERENCES)} or a REF.toml/REF.csv file, "
                        f"got {name!r}")
    candidate = Path(name) if Path(name).is_absolute() else path.parent / name
    try:
        ref = load_reference(candidate)
    except TrajectoryError as exc:
        raise SpecError(f"references[{i}]: {exc}") from None
    inputs.append(candidate)
    return ref


def _sensors(table, path: Path, inputs: list) -> Sensors:
    """The spec's ``[sensors]``: ``file = <shipped rig name or path>`` or the keys of
    :class:`pneucas.sensors.Sensors` inline; ideal feedback when absent.  A sensors file's path
    is appended to ``inputs``."""
    if table is None:
        return IDEAL
    try:
        if "file" in table:
            if set(table) != {"file"} or not isinstance(table["file"], str):
                raise SpecError("sensors: give either file = \"<rig name or path>\" alone or the sensor keys inline")
            name = table["file"]
            candidate = Path(name) if Path(name).is_absolute() else path.parent / name
            if not name.endswith(".toml"):
                return shipped_sensors(name)
            inputs.append(candidate)
            return load_sensors(candidate)
        return from_table(table, "sensors")
    except SensorError as exc:
        raise SpecError(f"sensors: {exc}") from None
