"""Controller gain sets: validated objects, loadable from TOML, shipped sets in ``data/gains``.

A gain file names its controller and gives every gain; options, initial estimates and observer
settings are optional::

    controller = "dabsmc"
    label = "thesis Table 6.3"
    [gains]
    k1 = 80.0            # ... every gain of the design
    [options]            # optional, see OPTIONS
    acceleration = "observer"
    [initial]            # optional, DAB-SMC initial estimates (default: nominal values)
    sigma0_hat = 4500.0
    [observer]           # optional, pressure observer (6.9)
    alpha = 1.4

Errors are :class:`GainError` (a ``ValueError``) with one line naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._toml import finite_real, read_toml
from .controllers import design

__all__ = ["Gains", "GainError", "load_gains", "save_gains", "shipped", "initial_estimates", "observer_start",
           "carried", "carry_ratios", "CarryRatios", "CARRY_RULES",
           "SHIPPED_DIR", "OPTIONS", "OBSERVER_DEFAULTS", "OBSERVER_KEYS", "THESIS_OBSERVER_START"]

SHIPPED_DIR = Path(__file__).with_name("data") / "gains"

OPTIONS = {
    # name: (default, allowed values or type, controllers it applies to)
    "deadband_inverse": (False, bool, ("smc", "cascade", "backstepping", "dabsmc")),
    "k_sm": (10000.0, float, ("smc", "cascade", "backstepping")),
    "acceleration": ("measured", ("measured", "observer"), ("dabsmc",)),
    "variant": ("derived", ("derived", "printed"), ("dabsmc",)),
    "fhat_dot": ("exact", ("exact", "neglected"), ("dabsmc",)),
    "v_smooth": (0.0, float, ("dabsmc",)),
    "deadband_width": (0.0, float, ("smc", "cascade", "backstepping", "dabsmc")),
}
"""Options: ``deadband_inverse`` pre-compensates the valve deadband (default off, as in the
thesis) and ``deadband_width`` (V, > 0 only with it) smooths that inverse's jump at ``u = 0``
(0: ``u + sign(u) u_db``), see :func:`pneucas.controllers.base.valve_command`; ``k_sm`` is the
smoothing of (6.7) for model compensation; DAB-SMC ``acceleration``
"measured" (accelerometer) or "observer" (5.134); ``variant`` "derived" or "printed" law;
``fhat_dot`` "exact" (the law keeps ``F_hat'/A``) or "neglected" (the printed (5.116));
``v_smooth`` (m/s) the width of the smoothed ``|v|`` in DAB-SMC's friction model (0: ``|v|``
as in (5.97)), see :mod:`pneucas.controllers.dabsmc`."""
_MAY_BE_ZERO = {"v_smooth", "deadband_width"}
"""Float options that may be 0 (0 switches the smoothing off); the others must be > 0."""

INITIAL = {"sigma0_hat": "positive", "sigma1_hat": "nonnegative", "sigma12_hat": "nonnegative"}
"""DAB-SMC initial estimates and their signs: a bristle stiffness ``sigma0 <= 0`` is no LuGre
model (3.10) (the estimate ``sigma0_hat z0_hat`` would push along the deflection instead of
against it); micro-damping ``sigma1`` and ``sigma1 + sigma2`` may be 0 (no damping), not < 0."""
_DIVISORS = {"smc": ("phi",), "dabsmc": ("gamma0", "gamma1", "gamma12")}
"""Gains the laws divide by, which must be > 0 (the others only >= 0: 0 switches a term off)."""
OBSERVER_DEFAULTS = {"alpha": 1.4}
"""Pressure observer: polytropic ``alpha`` in [1, r] (-).  The initial estimates ``P1_hat0``,
``P2_hat0`` (Pa) default to :func:`observer_start` of the controller's model."""
OBSERVER_KEYS = ("alpha", "P1_hat0", "P2_hat0")
"""Keys of a gain file's ``[observer]`` table."""
THESIS_OBSERVER_START = 250e3
"""Pa: where §6.4 starts the pressure observer, with the chambers at the canonical 305.9 kPa."""


class GainError(ValueError):
    """An invalid gain file or value; one line naming the field."""


@dataclass(frozen=True)
class Gains:
    """A gain set for one controller.

    ``values``: gain name -> value, in the design's order; ``options``: see :data:`OPTIONS`;
    ``initial``: DAB-SMC initial estimates (N/m, N s/m, N s/m; missing = nominal);
    ``observer``: pressure-observer settings; ``label``: where the set comes from.
    """

    controller: str
    values: dict
    options: dict = field(default_factory=dict)
    initial: dict = field(default_factory=dict)
    observer: dict = field(default_factory=dict)
    label: str = ""

    def __post_init__(self):
        if not isinstance(self.label, str):
            raise GainError(f"label: must be a string, got {type(self.label).__name__} {self.label!r}")
        d = _design(self.controller)
        missing = [n for n in d.gains if n not in self.values]
        if missing:
            raise GainError(f"gains: missing {', '.join(missing)} for {self.controller}")
        for name, value in self.values.items():
            if name not in d.gains:
                raise GainError(f"gains.{name}: unknown gain for {self.controller} (expected {', '.join(d.gains)})")
            # divisors must be > 0: phi in sat(s/phi) (5.39), gamma_i in 1/gamma_i of (5.132);
            # 0 passed validation and gave inf/NaN in the simulation
            _number(f"gains.{name}", value, nonnegative=True, positive=name in _DIVISORS.get(self.controller, ()))
        object.__setattr__(self, "values", {n: float(self.values[n]) for n in d.gains})
        opts = {}
        for name, value in self.options.items():
            if name not in OPTIONS or self.controller not in OPTIONS[name][2]:
                valid = [k for k, v in OPTIONS.items() if self.controller in v[2]]
                raise GainError(f"options.{name}: unknown option for {self.controller} (expected {', '.join(valid)})")
            kind = OPTIONS[name][1]
            if kind is bool and not isinstance(value, bool):
                raise GainError(f"options.{name}: must be true or false, got {value!r}")
            if kind is float:
                _number(f"options.{name}", value, positive=name not in _MAY_BE_ZERO, nonnegative=True)
                value = float(value)
            if isinstance(kind, tuple) and value not in kind:
                raise GainError(f"options.{name}: must be one of {', '.join(kind)}, got {value!r}")
            opts[name] = value
        object.__setattr__(self, "options", {k: opts.get(k, v[0]) for k, v in OPTIONS.items() if self.controller in v[2]})
        if self.options["deadband_width"] > 0 and not self.options["deadband_inverse"]:
            width = self.options["deadband_width"]
            raise GainError(f"options.deadband_width: {width!r} V smooths the deadband inverse, which is off "
                            "(set deadband_inverse = true, or remove deadband_width)")
        for name, value in self.initial.items():
            if self.controller != "dabsmc" or name not in INITIAL:
                raise GainError(f"initial.{name}: unknown initial estimate for {self.controller}")
            _number(f"initial.{name}", value, positive=INITIAL[name] == "positive", nonnegative=True)
        for name, value in self.observer.items():
            if name not in OBSERVER_KEYS:
                raise GainError(f"observer.{name}: unknown observer setting (expected {', '.join(OBSERVER_KEYS)})")
            _number(f"observer.{name}", value, positive=True)
        alpha = self.observer.get("alpha", OBSERVER_DEFAULTS["alpha"])
        if not 1.0 <= alpha <= 1.4:
            raise GainError(f"observer.alpha: must lie in [1, 1.4] (isothermal to adiabatic), got {alpha!r}")

    def vector(self) -> np.ndarray:
        """Gain values in the design's order (the ``g`` input of closed-loop Functions)."""
        return np.array(list(self.values.values()))

    def replace(self, **values) -> "Gains":
        """Copy with some gain values changed."""
        return Gains(self.controller, {**self.values, **values}, self.options, self.initial, self.observer, self.label)

    def with_options(self, **options) -> "Gains":
        """Copy with some options changed."""
        return Gains(self.controller, self.values, {**self.options, **options}, self.initial, self.observer, self.label)


def _design(name):
    try:
        return design(name)
    except ValueError as exc:
        raise GainError(str(exc)) from None


def _number(where, value, positive=False, nonnegative=False):
    finite_real(where, value, GainError)
    if positive and value <= 0:
        raise GainError(f"{where}: must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise GainError(f"{where}: must be >= 0, got {value!r}")


def load_gains(path: str | Path, controller: str | None = None) -> Gains:
    """Read a gain TOML file; if ``controller`` is given the file must be for it."""
    path = Path(path)
    data = read_toml(path, "gain file", GainError)
    unknown = sorted(set(data) - {"controller", "label", "gains", "options", "initial", "observer"})
    if unknown:
        raise GainError(f"{path}: unknown key(s) {', '.join(unknown)}")
    name = data.get("controller")
    if name is None:
        raise GainError(f"{path}: missing 'controller = \"...\"'")
    if not isinstance(name, str):
        raise GainError(f"{path}: controller: must be a string, got {name!r}")
    if controller is not None and name != controller:
        raise GainError(f"{path}: gains are for {name!r}, not for {controller!r}")
    for section in ("gains", "options", "initial", "observer"):
        if not isinstance(data.get(section, {}), dict):
            raise GainError(f"{path}: [{section}] must be a table")
    try:
        return Gains(name, data.get("gains", {}), data.get("options", {}), data.get("initial", {}),
                     data.get("observer", {}), data.get("label", path.stem))
    except GainError as exc:
        raise GainError(f"{path}: {exc}") from None


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped."""
    return '"' + "".join(f"\\u{ord(c):04x}" if c in '"\\\x7f' or c < " " else c for c in text) + '"'


def save_gains(gains: Gains, path: str | Path) -> None:
    """Write ``gains`` as a gain TOML file (atomically), loadable with :func:`load_gains`."""
    from .result import atomic_write

    def value(v):
        return ("true" if v else "false") if isinstance(v, bool) else _toml_string(v) if isinstance(v, str) else repr(float(v))

    lines = [f'controller = "{gains.controller}"', f"label = {value(gains.label)}", "[gains]"]
    lines += [f"{k} = {value(v)}" for k, v in gains.values.items()]
    for section in ("options", "initial", "observer"):
        body = getattr(gains, section)
        if body:
            lines += [f"[{section}]"] + [f"{k} = {value(v)}" for k, v in body.items()]
    atomic_write(path, lambda f: f.write("\n".join(lines) + "\n"))


def initial_estimates(gains: Gains, controller_params) -> dict:
    """Initial values (by state name) of every internal state a controller may keep.

    From the *controller's* model ``controller_params`` (never the plant's): the adaptive
    estimates start at its ``sigma0, sigma1, sigma1 + sigma2`` unless the gain file's
    ``[initial]`` says otherwise; the friction observers at ``z = 0``; the pressure observer at
    ``[observer]`` ``P1_hat0, P2_hat0``, each defaulting to :func:`observer_start` of the
    controller's model (SPEC §5 "Plant vs controller model", §6 derived defaults).
    """
    p = controller_params
    init = {"z_hat": 0.0, "z0_hat": 0.0, "z1_hat": 0.0, "sigma0_hat": p.sigma0, "sigma1_hat": p.sigma1,
            "sigma12_hat": p.sigma1 + p.sigma2} | gains.initial
    P1_hat0, P2_hat0 = observer_start(p)
    obs = {"P1_hat0": P1_hat0, "P2_hat0": P2_hat0} | gains.observer
    return init | {"P1_hat": obs["P1_hat0"], "P2_hat": obs["P2_hat0"]}


def observer_start(controller_params) -> tuple[float, float]:
    """Default start ``(P1_hat0, P2_hat0)`` of the pressure observer (6.9), Pa.

    The thesis (§6.4) starts the observer at 250 kPa with both chambers at 305.9 kPa: 27.4 % of
    the initial gauge pressure ``P1_0 - P_atm`` below it.  The default keeps that relative
    offset for each chamber of the controller's model ``p``:

    ``P_i_hat0 = P_i0 - delta (P_i0 - P_atm)/(P1_0c - P_atm_c)``,  ``delta = P1_0c - 250 kPa``,

    with ``c`` the canonical values, so an observer on another cylinder starts as far from its
    own initial pressures, relatively, as the thesis's (not 250 kPa whatever the supply).  For
    a model with the canonical ``P_i0`` and ``P_atm`` the ratio is exactly 1.0 and the result
    is exactly 250e3 (``delta`` is exact: the two numbers are within a factor 2).
    """
    from .params import Params

    c, p = Params.canonical(), controller_params
    delta = c.P1_0 - THESIS_OBSERVER_START
    return tuple(float(P0 - delta * ((P0 - p.P_atm) / (c.P1_0 - c.P_atm))) for P0 in (p.P1_0, p.P2_0))


def shipped(controller: str, which: str = "thesis") -> Gains:
    """A gain set shipped with pneucas: ``which`` is "thesis" (Table 6.3), "hand" (hand-tuned) or
    "tuned" (the result of ``pneucas tune tuning/<controller>.toml``)."""
    path = SHIPPED_DIR / f"{controller}_{which}.toml"
    if not path.exists():
        raise GainError(f"no shipped gain set {which!r} for {controller!r}")
    return load_gains(path, controller)


@dataclass(frozen=True)
class CarryRatios:
    """Target-over-source ratios of the scales a gain's unit is made of (see :func:`carried`).

    ``length`` ``L_t/L_s``: every length and velocity of the motion (references scaled to the
    stroke, at the same times); ``mass`` ``M_t/M_s``; ``mass_per_area`` ``(M/A2)_t/(M/A2)_s``
    (kg/m^2, ``A2`` being the area every law uses: the force is ``A2 P_L``); ``bristle``
    ``g0_t/g0_s`` with ``g0 = g(0) = F_S/sigma0`` (m, the presliding deflection of (3.10));
    ``stribeck`` ``v_s`` ratio; ``deadband`` ``u_db`` ratio (``None`` when the source has no
    deadband).  Each is exactly 1.0 when source and target have the same values.
    """

    length: float
    mass: float
    mass_per_area: float
    bristle: float
    stribeck: float
    deadband: float | None


def carry_ratios(source, target) -> CarryRatios:
    """:class:`CarryRatios` from the ``source`` cylinder to the ``target`` (two :class:`~pneucas.params.Params`)."""
    s, t = source, target
    return CarryRatios(length=t.L / s.L, mass=t.M / s.M, mass_per_area=(t.M / t.A2) / (s.M / s.A2),
                       bristle=(t.F_S / t.sigma0) / (s.F_S / s.sigma0), stribeck=t.v_s / s.v_s,
                       deadband=t.u_db / s.u_db if s.u_db > 0 else None)


CARRY_RULES = {
    # name: (unit, factor of CarryRatios r, why).  Time is not scaled: every rate (1/s) carries unchanged.
    "smc": {
        "lam": ("1/s", lambda r: 1.0, "surface bandwidth (5.28)"),
        "eta": ("Pa/s", lambda r: r.mass_per_area * r.length,
                "k_s = (A2/M) eta/phi (1/s) kept: the layer's reaching rate"),
        "phi": ("m/s^2", lambda r: r.length, "boundary layer on s, an acceleration (5.39)"),
    },
    "cascade": {
        "k_p": ("1/s", lambda r: 1.0, "pressure-loop rate (5.54)"),
        "K_D": ("N s/m", lambda r: r.mass, "K_D/M (1/s) kept: the damping of s' in (5.48)"),
        "lam": ("1/s", lambda r: 1.0, "(5.49)"),
    },
    "backstepping": {k: ("1/s", lambda r: 1.0, "decay rate of (5.68)-(5.80)") for k in ("k1", "k2", "k3")},
    "dabsmc": {
        **{k: ("1/s", lambda r: 1.0, "decay rate of (5.131), (5.124)") for k in ("k1", "k2", "k3")},
        "Gamma1": ("Pa/m", lambda r: r.mass_per_area,
                   "(A2/M) Gamma1 (1/s^2) kept: on s = 0 it adds to the e1 coupling of e2' (5.118)"),
        "Gamma2": ("Pa s/m", lambda r: r.mass_per_area, "(A2/M) Gamma2 (1/s) kept: it adds to k2 on s = 0"),
        "Gamma3": ("1/s", lambda r: 1.0, "acceleration-observer rate (5.134)"),
        "eta": ("Pa/s", lambda r: r.mass_per_area * r.length,
                "s (Pa) scales as (M/A2) L: the reaching time s/eta of (5.124) kept"),
        "gamma0": ("m^2 s^2/kg^2", lambda r: r.bristle**2 / r.mass**2,
                   "adaptation rate z0^2/(gamma0 M^2 k2) of (5.109) kept, z0 ~ F_S/sigma0"),
        "gamma1": ("m^2/kg^2", lambda r: r.length**2 / r.mass**2,
                   "adaptation rate v^2/(gamma1 M^2 k2) of (5.110) kept, (|v|/g) z1 ~ v ~ L"),
        "gamma12": ("m^2/kg^2", lambda r: r.length**2 / r.mass**2,
                    "adaptation rate v^2/(gamma12 M^2 k2) of (5.111) kept, v ~ L"),
    },
}
"""How :func:`carried` rescales each gain: unit, factor, and the quantity it keeps."""


def carried(gains: Gains, source, target) -> Gains:
    """``gains``, designed for the ``source`` cylinder, rescaled to the ``target`` so that the
    closed-loop error dynamics keep their time constants (``docs/gains.md`` section 6).

    Time is not scaled and the motions are assumed scaled to the stroke (references in
    proportion to ``L``, at the same times), so errors in m scale with ``L``, velocity errors
    in m/s with ``L``, and the pressure-type errors (``e3``, ``s`` of backstepping and DAB-SMC)
    with ``(M/A2) L`` (``alpha2`` (5.74)/(5.106)).  Each gain keeps the rate it sets
    (:data:`CARRY_RULES`): gains in 1/s unchanged; ``Gamma1``, ``Gamma2`` by ``M/A2``;
    switching/reaching gains ``eta`` (Pa/s) and SMC's layer ``phi`` by ``(M/A2) L`` and ``L``;
    cascade's ``K_D`` by ``M``; the adaptation gains of (5.109)-(5.111) by the bristle scale
    ``g0 = F_S/sigma0``, ``L`` and ``M`` (their closed-loop rates ``z0^2/(gamma0 M^2 k2)`` and
    ``v^2/(gamma M^2 k2)`` kept).  Options: ``deadband_width`` (V) by ``u_db`` (the residual
    deadband keeps its fraction of ``u_db``), ``k_sm`` (s/m) by ``1/v_s`` (the smoothing (6.7)
    keeps its width relative to the Stribeck curve), ``v_smooth`` (m/s) by ``g0`` (it enters
    only through the rate floor ``v_smooth/g(0)`` (1/s) of ``|v|/g``).  ``[initial]`` estimates
    keep their ratio to the model's ``sigma0``, ``sigma1``, ``sigma1 + sigma2``; ``[observer]``
    ``P1_hat0``, ``P2_hat0`` keep their offset as a fraction of the chamber's initial gauge
    pressure (as :func:`observer_start`).  Options without a unit are unchanged.

    Exactly invariant: on a cylinder that is the source with pressures, lengths, volumes,
    orifice gradient, friction forces and ``v_s`` scaled by one factor (areas and mass kept),
    SMC, cascade, backstepping and DAB-SMC with the carried gains produce the same command and
    normalized error (tested).  What no gain can carry: the law's fixed couplings, e.g.
    DAB-SMC's observer injections ``e2/M`` (5.107)-(5.108), whose loop rates ``|v|/g(v)`` and
    ``sigma0/M`` are the target's own physics.  Carrying to the same cylinder returns the
    same numbers bit for bit (every factor is exactly 1.0).

    Raises :class:`GainError` (one line) when a value has no scale to carry it by (a
    ``deadband_width`` with a source without deadband, an initial ``sigma1_hat`` with a source
    ``sigma1 = 0``).
    """
    r = carry_ratios(source, target)
    values = {k: v * CARRY_RULES[gains.controller][k][1](r) for k, v in gains.values.items()}
    options = dict(gains.options)
    if options.get("deadband_width", 0.0) > 0:
        if r.deadband is None:
            raise GainError(f"options.deadband_width: {options['deadband_width']!r} V cannot be carried: the source "
                            "cylinder has no deadband (u_db = 0) to scale it by")
        options["deadband_width"] *= r.deadband
    if "k_sm" in options:
        options["k_sm"] /= r.stribeck
    if "v_smooth" in options:
        options["v_smooth"] *= r.bristle
    model = {"sigma0_hat": lambda p: p.sigma0, "sigma1_hat": lambda p: p.sigma1,
             "sigma12_hat": lambda p: p.sigma1 + p.sigma2}
    initial = {}
    for name, value in gains.initial.items():
        nominal = model[name](source)
        if nominal == 0:
            raise GainError(f"initial.{name}: {value!r} cannot be carried: the source cylinder's nominal value is 0")
        initial[name] = value * (model[name](target) / nominal)
    observer = dict(gains.observer)
    for key, P0 in (("P1_hat0", lambda p: p.P1_0), ("P2_hat0", lambda p: p.P2_0)):
        if key in observer:
            # P_hat0_t = P0_t - delta (P0_t - P_atm_t)/(P0_s - P_atm_s), delta = P0_s - P_hat0_s, written as
            # an increment on P_hat0_s so that the same cylinder gives P_hat0_s bit for bit
            delta, ratio = P0(source) - observer[key], (P0(target) - target.P_atm) / (P0(source) - source.P_atm)
            observer[key] = observer[key] + (P0(target) - P0(source)) - delta * (ratio - 1.0)
    return Gains(gains.controller, values, options, initial, observer, gains.label)
