"""Physical parameters of the servo-pneumatic actuator, loadable from and savable to TOML.

One frozen dataclass holds every value of the canonical model (SPEC §1, thesis Tables 6.1 and
6.2 with their errata resolved).  Fields are grouped into TOML sections by physical part; the
grouping, units and validity rule of each field live in its metadata, so the TOML reader, the
writer, the validator and the docs all read the same table.

The plant equations take any object with these attribute names, so the same builders work on a
:class:`Params` (numbers) and on :func:`symbolic` (CasADi symbols, one per field).

Any double-acting cylinder (SPEC §6): ``[cylinder] A1`` (cap side) and ``A2`` (rod side); a
file with ``A`` alone describes a symmetric cylinder, ``A1 = A2 = A`` (the thesis's, and every
file of earlier versions).  ``A1`` has ``A``'s old index in :meth:`Params.names`, ``A2`` is the
last one.  A file's missing fields take the canonical values where these do not depend on the
cylinder and follow the file where they do (:data:`DERIVED`, :func:`initial_pressures`).

References
----------
Thesis Tables 6.1, 6.2 and the text of §6.1; SPEC §1 "Canonical parameters", §6.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ._toml import finite_real, read_toml

__all__ = ["Params", "ParameterError", "load", "save", "symbolic", "initial_pressures", "balancing_pressure",
           "CANONICAL_PATH", "FLOW_MODELS", "DERIVED", "STOP_DAMPING_RATIO"]

CANONICAL_PATH = Path(__file__).with_name("data") / "canonical.toml"

FLOW_MODELS = ("nozzle", "iso6358")
"""Valve flow models (:mod:`pneucas.plant.flow`): the isentropic nozzle of SPEC §1, or ISO 6358."""


class ParameterError(ValueError):
    """A parameter file or value is invalid; the message names the field and the reason."""


def _f(unit, doc, section, rule="positive"):
    return field(metadata={"unit": unit, "doc": doc, "section": section, "rule": rule})


def _choice(doc, section, choices):
    # a structural option: chooses which equations are built, so it is not in vector()
    return field(metadata={"unit": "-", "doc": doc, "section": section, "rule": "choice", "choices": choices})


@dataclass(frozen=True)
class Params:
    """Every physical value of the canonical plant, SI units.

    Validation runs in ``__post_init__``: each value must be a finite real number, positive
    where physics requires it, and the cross-field rules of :meth:`_check_relations` hold.

    Examples
    --------
    >>> p = Params.canonical()
    >>> p.P_s
    509851.1
    >>> p.replace(M=-1.0)
    Traceback (most recent call last):
    ...
    pneucas.params.ParameterError: cylinder.M: must be > 0, got -1.0
    """

    # supply (text of §6.1; Table 6.1 prints both 10x too small)
    P_s: float = _f("Pa", "supply pressure (absolute)", "supply")
    P_atm: float = _f("Pa", "atmospheric pressure (absolute)", "supply")
    # cylinder (Table 6.1; V01 printed "5 mm^3", 5 cm^3 assumed)
    M: float = _f("kg", "mass of piston and rods", "cylinder")
    L: float = _f("m", "stroke length", "cylinder")
    A1: float = _f("m^2", "piston area on the cap side (chamber 1)", "cylinder")
    V01: float = _f("m^3", "dead volume of chamber 1 (at x_p = -L/2)", "cylinder")
    V02: float = _f("m^3", "dead volume of chamber 2 (at x_p = +L/2)", "cylinder")
    # gas
    R: float = _f("J/(kg K)", "gas constant of air", "gas")
    T: float = _f("K", "supply air temperature", "gas")
    r: float = _f("-", "ratio of specific heats c_p/c_v", "gas", "gt1")
    alpha: float = _f("-", "polytropic coefficient of the chambers (2.21); adiabatic = r", "gas", "ge1")
    # valve (u_db from the text of §6.1, Table 6.1 prints 0.05; tau not in the thesis, assumed)
    C_d: float = _f("-", "discharge coefficient", "valve", "unit_interval")
    w: float = _f("m", "orifice area gradient (area per spool displacement)", "valve")
    x_v_max: float = _f("m", "spool displacement limit", "valve")
    k_v: float = _f("m/V", "spool position gain", "valve")
    u_db: float = _f("V", "deadband half-width", "valve", "nonnegative")
    tau: float = _f("s", "spool time constant (2.1)", "valve")
    u_max: float = _f("V", "input voltage limit", "valve")
    # LuGre friction (Table 6.2)
    sigma0: float = _f("N/m", "bristle stiffness", "friction")
    sigma1: float = _f("N s/m", "bristle damping", "friction", "nonnegative")
    sigma2: float = _f("N s/m", "viscous coefficient", "friction", "nonnegative")
    v_s: float = _f("m/s", "Stribeck velocity", "friction")
    F_S: float = _f("N", "static friction force", "friction")
    F_C: float = _f("N", "Coulomb friction force", "friction")
    # end stops (not in the thesis; see pneucas.plant.piston)
    k_stop: float = _f("N/m", "end-stop contact stiffness beyond +-L/2", "end_stop")
    c_stop: float = _f("N s/m", "end-stop contact damping", "end_stop", "nonnegative")
    # initial state (§6.1)
    x_v0: float = _f("m", "initial spool position", "initial", "any")
    P1_0: float = _f("Pa", "initial pressure of chamber 1", "initial")
    P2_0: float = _f("Pa", "initial pressure of chamber 2", "initial")
    v_p0: float = _f("m/s", "initial piston velocity", "initial", "any")
    x_p0: float = _f("m", "initial piston position (0 = mid-stroke)", "initial", "any")
    z0: float = _f("m", "initial LuGre bristle deflection", "initial", "any")
    # valve flow model (appended last so that the older fields keep their vector() index)
    flow_model: str = _choice("valve flow model: \"nozzle\" (isentropic, C_d) or \"iso6358\" (C, b, m)", "valve",
                              FLOW_MODELS)
    C: float = _f("m^3/(s Pa)", "ISO 6358 sonic conductance of the fully open valve (flow_model = \"iso6358\")", "valve")
    b: float = _f("-", "ISO 6358 critical pressure ratio (flow_model = \"iso6358\")", "valve", "ratio")
    m: float = _f("-", "ISO 6358 subsonic exponent (flow_model = \"iso6358\")", "valve")
    # rod-side area (appended last so that the older fields keep their vector() index; A1 took A's)
    A2: float = _f("m^2", "piston area on the rod side (chamber 2)", "cylinder")

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            _check_value(f, value)
            if f.metadata["rule"] != "choice":
                object.__setattr__(self, f.name, float(value))  # TOML integers become floats
        self._check_relations()

    def _check_relations(self):
        if self.F_S < self.F_C:
            raise ParameterError(f"friction.F_S: must be >= F_C = {self.F_C!r}, got {self.F_S!r}")
        if self.alpha > self.r:
            raise ParameterError(f"gas.alpha: must be <= r = {self.r!r} (between isothermal and adiabatic), got {self.alpha!r}")
        if self.P_s <= self.P_atm:
            raise ParameterError(f"supply.P_s: must be > P_atm = {self.P_atm!r}, got {self.P_s!r}")
        if abs(self.x_p0) >= self.L / 2:
            raise ParameterError(f"initial.x_p0: must lie inside the stroke, |x_p0| < L/2 = {self.L / 2!r}, got {self.x_p0!r}")
        if abs(self.x_v0) > self.x_v_max:
            raise ParameterError(f"initial.x_v0: must satisfy |x_v0| <= x_v_max = {self.x_v_max!r}, got {self.x_v0!r}")
        if self.u_db >= self.u_max:
            raise ParameterError(f"valve.u_db: must be < u_max = {self.u_max!r}, got {self.u_db!r}")

    @property
    def A(self) -> float:
        """The piston area of a symmetric (through-rod) cylinder, ``A1 == A2``, m^2.

        Raises :class:`ParameterError` for a single-rod cylinder (``A1 != A2``), where "the"
        area is undefined: code written for one area has to choose ``A1`` or ``A2`` there.
        """
        if self.A1 != self.A2:
            raise ParameterError(f"cylinder.A: undefined for a single-rod cylinder (A1 = {self.A1!r}, "
                                 f"A2 = {self.A2!r}); use A1 (cap side) or A2 (rod side)")
        return self.A1

    # -- conversions -------------------------------------------------------------------------
    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Numeric field names in the fixed order of :meth:`vector` and :func:`symbolic`."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.metadata["rule"] != "choice")

    @classmethod
    def structural_names(cls) -> tuple[str, ...]:
        """Fields that choose equations (``flow_model``): not in :meth:`vector`, passed to the builders."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.metadata["rule"] == "choice")

    def vector(self) -> np.ndarray:
        """All values as a float array in :meth:`names` order (the ``p`` input of the plant)."""
        return np.array([getattr(self, n) for n in self.names()], dtype=float)

    def initial_state(self) -> np.ndarray:
        """Initial plant state ``[x_v, P1, P2, v_p, x_p, z]`` (§6.1)."""
        return np.array([self.x_v0, self.P1_0, self.P2_0, self.v_p0, self.x_p0, self.z0])

    @classmethod
    def canonical(cls) -> "Params":
        """The canonical parameter set shipped in ``data/canonical.toml`` (read once; frozen)."""
        return _canonical()

    def replace(self, **changes) -> "Params":
        """Copy with some fields changed (validated); unknown names raise ``TypeError``.

        ``A=x`` is a convenience for a symmetric cylinder: it sets both ``A1`` and ``A2`` to
        ``x`` (with ``A1`` or ``A2`` in the same call it is a :class:`ParameterError`).  Nothing
        is re-derived: the copy keeps every other value, derived defaults included (they are a
        property of reading a file, :meth:`from_dict`).
        """
        unknown = sorted(set(changes) - set(self.names()) - set(self.structural_names()) - {"A"})
        if unknown:
            raise TypeError(f"unrecognized keyword(s): {', '.join(unknown)}")
        if "A" in changes:
            changes = _expand_area(dict(changes))
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, dict[str, float | str]]:
        """Nested ``{section: {name: value}}`` as written to TOML."""
        out: dict[str, dict[str, float]] = {}
        for f in dataclasses.fields(self):
            out.setdefault(f.metadata["section"], {})[f.name] = getattr(self, f.name)
        return out

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "parameters") -> "Params":
        """Build from a nested ``{section: {name: value}}`` mapping; sections may be partial.

        ``[cylinder] A`` alone means ``A1 = A2 = A`` (a symmetric cylinder, the files of earlier
        versions); ``A`` together with ``A1`` or ``A2``, or one of ``A1``/``A2`` without the
        other, is a :class:`ParameterError`.  Missing fields take their canonical values
        (``data/canonical.toml``) where these do not depend on the cylinder, and the derived
        values of :data:`DERIVED` where they do.  Unknown sections or keys, a key in the wrong
        section and non-numeric values raise :class:`ParameterError`.
        """
        fields = {f.name: f for f in dataclasses.fields(cls)}
        sections = {f.metadata["section"] for f in fields.values()}
        given: dict = {}
        for section, body in data.items():
            if section not in sections:
                raise ParameterError(f"{source}: unknown section [{section}] (expected one of {', '.join(sorted(sections))})")
            if not isinstance(body, dict):
                raise ParameterError(f"{source}: [{section}] must be a table of name = number")
            for name, value in body.items():
                f = fields.get("A1" if name == "A" else name)
                if f is None or f.metadata["section"] != section:
                    hint = f" (it belongs in [{f.metadata['section']}])" if f is not None else ""
                    raise ParameterError(f"{section}.{name}: unknown parameter{hint}")
                given[name] = value
        if "A" in given:
            _check_value(fields["A1"], given["A"], name="A")  # the message names the key of the file
            given = _expand_area(given)
        elif ("A1" in given) != ("A2" in given):
            have, lack = ("A1", "A2") if "A1" in given else ("A2", "A1")
            raise ParameterError(f"cylinder.{lack}: missing; a file giving {have} must give {lack} too "
                                 "(or A alone for a symmetric cylinder)")
        if source == str(CANONICAL_PATH):
            values = given
        else:
            values = dict(_canonical_values()) | given
            _derive_defaults(values, set(given))
        missing = sorted(set(fields) - set(values))
        if missing:
            raise ParameterError(f"{source}: missing parameter(s) {', '.join(missing)}")
        return cls(**values)


def _expand_area(values: dict) -> dict:
    """``A`` -> ``A1 = A2 = A`` in a mapping of field values (``A`` with ``A1``/``A2``: an error)."""
    both = sorted({"A1", "A2"} & set(values))
    if both:
        raise ParameterError(f"cylinder.A: sets both areas of a symmetric cylinder; give A or {' and '.join(both)}, "
                             "not both")
    area = values.pop("A")
    return values | {"A1": area, "A2": area}


def balancing_pressure(P1, P_atm, A1, A2):
    """The rod-side pressure ``P2 = P1 + kappa (P1 - P_atm)``, ``kappa = (A1 - A2)/A2``, at which
    the piston force ``A1 P1 - A2 P2 - P_atm (A1 - A2)`` vanishes, Pa (exactly ``P1`` when
    ``A1 == A2``)."""
    return P1 + (A1 - A2) / A2 * (P1 - P_atm)


def initial_pressures(P_s, P_atm, A1, A2, P1_0=None, P2_0=None, middle=None) -> tuple[float, float]:
    """Initial chamber pressures ``(P1_0, P2_0)`` (Pa) with the piston at rest in force balance.

    The piston force ``A1 P1 - A2 P2 - P_atm (A1 - A2)`` (SPEC §6, (2.22) with two areas)
    vanishes for ``P2 = P1 + kappa (P1 - P_atm)``, ``kappa = (A1 - A2)/A2`` (exactly ``P2 = P1``
    for ``A1 == A2``: ``kappa`` is 0.0), i.e. ``P1 = P_atm + (P2 - P_atm)/lam``, ``lam = A1/A2``.

    - Neither given: the cap side at the middle of the range, ``P1 = middle``, by default
      ``(P_atm + P_s)/2`` (§6.1), the rod side balancing it.  If that balance exceeds ``P_s``
      (``lam > 2`` for the midpoint), the rod side is at ``P_s`` and the cap side balances it.
    - One given: the other balances it.  A balance outside ``[P_atm, P_s]`` is a
      :class:`ParameterError` naming the missing field.
    - Both given: returned unchanged.
    """
    def rod(P1):
        return balancing_pressure(P1, P_atm, A1, A2)

    def cap(P2):
        return P_atm + (P2 - P_atm) * (A2 / A1)

    if P1_0 is None and P2_0 is None:
        P1_0 = (P_atm + P_s) / 2 if middle is None else middle
        return (P1_0, rod(P1_0)) if rod(P1_0) <= P_s else (cap(P_s), P_s)
    if P2_0 is None:
        P2_0, missing = rod(P1_0), "P2_0"
    elif P1_0 is None:
        P1_0, missing = cap(P2_0), "P1_0"
    else:
        return P1_0, P2_0
    value = P2_0 if missing == "P2_0" else P1_0
    if not P_atm <= value <= P_s:
        raise ParameterError(f"initial.{missing}: the force balance needs {value!r} Pa, outside [P_atm, P_s] = "
                             f"[{P_atm!r}, {P_s!r}]; give {missing}")
    return P1_0, P2_0


def _stop_damping(M, k_stop):
    return 2 * STOP_DAMPING_RATIO * np.sqrt(k_stop * M)


def _iso6358_conductance(w, x_v_max, C_d, r, R):
    from .plant.flow import RHO0_ISO, T0_ISO  # the plant imports this module

    return w * x_v_max * C_d * np.sqrt(r / R * (2 / (r + 1)) ** ((r + 1) / (r - 1))) / (RHO0_ISO * np.sqrt(T0_ISO))


def _critical_ratio(r):
    from .plant.flow import critical_ratio

    return critical_ratio(r)


STOP_DAMPING_RATIO = 0.7
"""Damping ratio of the end-stop contact against the piston mass, ``c_stop/(2 sqrt(k_stop M))``."""

DERIVED = {
    "c_stop": (("M", "k_stop"), _stop_damping),
    "C": (("w", "x_v_max", "C_d", "r", "R"), _iso6358_conductance),
    "b": (("r",), _critical_ratio),
}
"""Defaults that depend on the cylinder: field -> (inputs, formula of the inputs).  Pressures
(``P1_0``, ``P2_0``) are derived together, by :func:`initial_pressures`.

- ``c_stop = 2 zeta sqrt(k_stop M)``, ``zeta`` = :data:`STOP_DAMPING_RATIO` (N s/m);
- ``C = w x_v_max C_d sqrt(r/R (2/(r+1))^((r+1)/(r-1))) / (rho0 sqrt(T0))``: the ISO 6358
  conductance whose choked flow equals the fully open nozzle's (m^3/(s Pa));
- ``b = (2/(r+1))^(r/(r-1))``: the nozzle's critical ratio (2.5).

A file leaving such a field out gets the formula of *its* values, except when every input has
its canonical value: then the canonical file's value is kept, so that a file differing from the
thesis's elsewhere gives today's results bit for bit.  Those values are rounded or the thesis's
own (``c_stop = 4300`` is ``zeta = 0.696``; ``C = 3.9394e-8`` rounds 3.93942e-8; ``b = 0.528``
rounds 0.52828; ``P1_0 = P2_0 = 305914.8`` Pa is the §6.1 value, 3.45 Pa above the middle
``(P_atm + P_s)/2`` of the canonical range).
"""


def _derive_defaults(values: dict, given: set) -> None:
    """Replace the canonical value of each derived field the file left out by its formula (in place)."""
    canonical = dict(_canonical_values())
    for k, v in values.items():  # each value valid before any enters a formula (relations: Params)
        _check_value(_FIELDS[k], v)

    def at_canonical(inputs):
        return all(values[k] == canonical[k] for k in inputs)

    for name, (inputs, formula) in DERIVED.items():
        if name not in given and not at_canonical(inputs):
            values[name] = float(formula(*(values[k] for k in inputs)))
    pressures = {k: values[k] for k in ("P1_0", "P2_0") if k in given}
    middle = canonical["P1_0"] if at_canonical(("P_s", "P_atm")) else None  # the §6.1 value (see DERIVED)
    values["P1_0"], values["P2_0"] = initial_pressures(values["P_s"], values["P_atm"], values["A1"], values["A2"],
                                                       middle=middle, **pressures)


_FIELDS = {f.name: f for f in dataclasses.fields(Params)}


@functools.cache
def _canonical_values() -> tuple[tuple[str, float | str], ...]:
    p = load(CANONICAL_PATH)
    return tuple((f.name, getattr(p, f.name)) for f in dataclasses.fields(Params))


def _check_value(f: dataclasses.Field, value, name: str | None = None) -> None:
    where = f"{f.metadata['section']}.{name or f.name}"
    rule = f.metadata["rule"]
    if rule == "choice":
        if value not in f.metadata["choices"]:
            raise ParameterError(f"{where}: must be one of {', '.join(map(repr, f.metadata['choices']))}, got {value!r}")
        return
    finite_real(where, value, ParameterError)
    bad = {
        "positive": (value <= 0, "must be > 0"),
        "nonnegative": (value < 0, "must be >= 0"),
        "gt1": (value <= 1, "must be > 1"),
        "ge1": (value < 1, "must be >= 1"),
        "unit_interval": (not 0 < value <= 1, "must lie in (0, 1]"),
        "ratio": (not 0 <= value < 1, "must lie in [0, 1)"),
        "any": (False, ""),
    }[rule]
    if bad[0]:
        raise ParameterError(f"{where}: {bad[1]}, got {value!r}")


def load(path: str | Path) -> Params:
    """Read a TOML parameter file (sections as in ``canonical.toml``; omitted values default).

    Raises
    ------
    ParameterError
        Unreadable file, TOML syntax error, unknown key, wrong type, or a failed validity rule;
        the message is one line naming the file (and the field, e.g. ``bad.toml: cylinder.M:
        must be finite, got nan``).
    """
    data = read_toml(path, "parameter file", ParameterError)
    try:
        return Params.from_dict(data, source=str(path))
    except ParameterError as exc:  # a field's message: say which file it is in
        message = str(exc)
        raise ParameterError(message if message.startswith(f"{path}: ") else f"{path}: {message}") from None


def save(params: Params, path: str | Path) -> None:
    """Write ``params`` as TOML (atomically), one line per value with its unit and what it is.

    Every field is written (both areas ``A1``, ``A2``, never ``A``), so the file reads back to
    the same values whatever the defaults; the comments describe the fields, not where the
    canonical values come from (that is ``data/canonical.toml``'s business).
    """
    from .result import atomic_write

    lines = ["# pneucas parameter file (SI units)"]
    by_section: dict[str, list[dataclasses.Field]] = {}
    order = [f for f in dataclasses.fields(params) if f.name != "A2"]
    order.insert(order.index(_FIELDS["A1"]) + 1, _FIELDS["A2"])  # the two areas side by side
    for f in order:
        by_section.setdefault(f.metadata["section"], []).append(f)
    for section, fields in by_section.items():
        lines += ["", f"[{section}]"]
        for f in fields:
            value = getattr(params, f.name)
            text = f'"{value}"' if f.metadata["rule"] == "choice" else repr(float(value))
            lines.append(f"{f.name} = {text}  # {f.metadata['unit']}: {f.metadata['doc']}")
    atomic_write(path, lambda f: f.write("\n".join(lines) + "\n"))


@functools.cache
def _canonical() -> Params:
    return load(CANONICAL_PATH)


def symbolic(prefix: str = "") -> tuple[ca.SX, SimpleNamespace]:
    """One CasADi SX symbol per parameter.

    Returns
    -------
    p : casadi.SX
        Column vector of all symbols in :meth:`Params.names` order.
    ns : types.SimpleNamespace
        The same symbols by name (``ns.P_s`` ...), for the equation builders.
    """
    names = Params.names()
    p = ca.SX.sym(prefix + "p", len(names))
    return p, SimpleNamespace(**{n: p[i] for i, n in enumerate(names)})
