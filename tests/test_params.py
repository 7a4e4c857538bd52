"""Parameter object: canonical values (SPEC §1), TOML round trip, validation of bad files."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import casadi as ca
import numpy as np
import pytest

from pneucas.params import CANONICAL_PATH, ParameterError, Params, load, save, symbolic

# SPEC §1 "Canonical parameters", typed from the table (not read from canonical.toml).
SPEC_TABLE = {
    "P_s": 509851.1, "P_atm": 101971.6,
    "M": 1.91, "L": 0.5, "A1": 10.6e-4, "A2": 10.6e-4,  # the table's one A: a symmetric cylinder
    "V01": 5e-6, "V02": 5e-6,
    "R": 287.0, "T": 300.0, "r": 1.4, "alpha": 1.4,  # plant alpha = r
    "C_d": 0.7, "w": 0.0226,
    "x_v_max": 1.25e-3, "k_v": 0.25e-3, "u_max": 5.0,  # u is limited to +-5 V
    "u_db": 0.55, "tau": 2e-3,
    "sigma0": 4500.0, "sigma1": 93.13, "sigma2": 89.86,
    "v_s": 0.02, "F_S": 38.5, "F_C": 32.9,
    "x_v0": 0.0, "P1_0": 305914.8, "P2_0": 305914.8, "v_p0": 0.0, "x_p0": 0.0, "z0": 0.0,
}
# Not in the thesis or the SPEC table (end stops: SPEC §1 asks for them, values are ours; the
# ISO 6358 valve data C, b, m of the optional flow model, issue 11).
EXTRA_FIELDS = {"k_stop", "c_stop", "C", "b", "m"}
STRUCTURAL_FIELDS = {"flow_model"}  # choose equations; not in vector()


@pytest.fixture(scope="module")
def canonical() -> Params:
    return Params.canonical()


# -- canonical values -------------------------------------------------------------------------

def test_fields_are_the_spec_table_plus_end_stops():
    assert set(Params.names()) == set(SPEC_TABLE) | EXTRA_FIELDS
    assert len(Params.names()) == len(set(Params.names()))


@pytest.mark.parametrize("name", sorted(SPEC_TABLE))
def test_canonical_value_equals_spec_table(canonical, name):
    value = getattr(canonical, name)
    assert type(value) is float
    assert value == SPEC_TABLE[name]


def test_canonical_end_stops_positive(canonical):
    assert canonical.k_stop > 0 and canonical.c_stop >= 0


def test_canonical_initial_state(canonical):
    np.testing.assert_array_equal(canonical.initial_state(), [0.0, 305914.8, 305914.8, 0.0, 0.0, 0.0])


def test_canonical_file_is_complete():
    """The shipped file must state every value (defaults are taken from it)."""
    data = tomllib.loads(CANONICAL_PATH.read_text(encoding="utf-8"))
    keys = {name for body in data.values() for name in body}
    assert keys == (set(Params.names()) - {"A1", "A2"}) | {"A"} | STRUCTURAL_FIELDS  # A: both areas


def test_frozen(canonical):
    with pytest.raises(dataclasses.FrozenInstanceError):
        canonical.M = 2.0


# -- TOML round trip --------------------------------------------------------------------------

def _bits(p: Params) -> list[str]:
    return [float(v).hex() for v in p.vector()]


def test_save_load_round_trip_canonical(canonical, tmp_path):
    path = tmp_path / "p.toml"
    save(canonical, path)
    back = load(path)
    assert back == canonical
    assert _bits(back) == _bits(canonical)


def test_save_load_round_trip_awkward_values(canonical, tmp_path):
    """Values needing all 17 digits, tiny and subnormal numbers survive exactly."""
    p = canonical.replace(M=1 / 3, P_s=509851.1 * (1 + 2**-50), A1=math.pi * 1e-4, A2=math.e * 1e-4, x_v0=-1e-300,
                          z0=5e-324, v_p0=-0.1 + 0.2, sigma1=0.0, T=293.15 + 1e-12)
    path = tmp_path / "p.toml"
    save(p, path)
    back = load(path)
    assert _bits(back) == _bits(p)
    assert back == p


def test_canonical_has_the_legacy_index_layout():
    """A1 has A's old vector() index (4), A2 is appended last: older indices keep their meaning."""
    names = Params.names()
    assert names.index("A1") == 4 and names[-1] == "A2"
    assert names[:4] == ("P_s", "P_atm", "M", "L") and names[-4:-1] == ("C", "b", "m")


def test_saved_file_has_sections_of_to_dict(canonical, tmp_path):
    path = tmp_path / "p.toml"
    save(canonical, path)
    assert tomllib.loads(path.read_text(encoding="utf-8")) == canonical.to_dict()


def test_from_dict_to_dict(canonical):
    assert Params.from_dict(canonical.to_dict()) == canonical
    assert Params.from_dict({}) == canonical


# -- vector / names ---------------------------------------------------------------------------

def test_vector_order_is_names_order(canonical):
    v = canonical.vector()
    assert v.dtype == float and v.shape == (len(Params.names()),)
    for i, name in enumerate(Params.names()):
        assert v[i] == getattr(canonical, name)


def test_vector_order_with_distinct_values():
    """Every field a different number, so a permutation cannot go unnoticed."""
    p = object.__new__(Params)  # bypass validation: only the ordering is under test here
    for i, name in enumerate(Params.names()):
        object.__setattr__(p, name, float(i))
    np.testing.assert_array_equal(p.vector(), np.arange(len(Params.names()), dtype=float))


def test_names_is_field_order(canonical):
    assert Params.names() == tuple(f.name for f in dataclasses.fields(Params) if f.name not in STRUCTURAL_FIELDS)
    assert Params.structural_names() == ("flow_model",)
    assert canonical.names() == Params.names()


# -- replace ----------------------------------------------------------------------------------

def test_replace_changes_only_given_fields(canonical):
    p = canonical.replace(M=2.5, F_C=30)
    assert p.M == 2.5 and p.F_C == 30.0 and type(p.F_C) is float
    for name in Params.names():
        if name not in ("M", "F_C"):
            assert getattr(p, name) == getattr(canonical, name)
    assert canonical.M == 1.91  # the original is untouched


@pytest.mark.parametrize("changes, message", [
    ({"M": -1.0}, "cylinder.M: must be > 0, got -1.0"),
    ({"tau": 0.0}, "valve.tau: must be > 0, got 0.0"),
    ({"C_d": float("nan")}, "valve.C_d: must be finite, got nan"),
    ({"F_S": 30.0}, "friction.F_S: must be >= F_C = 32.9, got 30.0"),
    ({"alpha": 1.5}, "gas.alpha: must be <= r = 1.4 (between isothermal and adiabatic), got 1.5"),
    ({"P_s": 1e5}, "supply.P_s: must be > P_atm = 101971.6, got 100000.0"),
    ({"x_p0": 0.3}, "initial.x_p0: must lie inside the stroke, |x_p0| < L/2 = 0.25, got 0.3"),
    ({"u_db": 6.0}, "valve.u_db: must be < u_max = 5.0, got 6.0"),
    ({"M": "2"}, "cylinder.M: must be a real number, got str '2'"),
    ({"M": True}, "cylinder.M: must be a real number, got bool True"),
])
def test_replace_validates(canonical, changes, message):
    with pytest.raises(ParameterError) as info:
        canonical.replace(**changes)
    assert str(info.value) == message


@pytest.mark.parametrize("changes, message", [
    ({"mass": 2.0}, "unrecognized keyword(s): mass"),
    ({"foo": 1.0, "bar": 2.0, "M": 2.0}, "unrecognized keyword(s): bar, foo"),
])
def test_replace_rejects_unknown_keywords(canonical, changes, message):
    with pytest.raises(TypeError) as info:
        canonical.replace(**changes)
    assert str(info.value) == message
    assert not isinstance(info.value, ParameterError)


# -- partial files, integers ------------------------------------------------------------------

def test_integer_toml_values_become_floats(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[gas]\nR = 287\nT = 300\n[friction]\nsigma0 = 4500\nF_C = 30\n[initial]\nz0 = 0\n")
    p = load(path)
    for name, value in {"R": 287.0, "T": 300.0, "sigma0": 4500.0, "F_C": 30.0, "z0": 0.0}.items():
        assert type(getattr(p, name)) is float
        assert getattr(p, name) == value
    assert p.vector().dtype == float


def test_partial_file_overrides_only_given_values(canonical, tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("# partial\n[cylinder]\nM = 2.5\n\n[friction]\nF_C = 30.0\nF_S = 40.0\n")
    p = load(path)
    assert (p.M, p.F_C, p.F_S) == (2.5, 30.0, 40.0)
    assert p.c_stop == 2 * 0.7 * math.sqrt(5e6 * 2.5)  # derived from the file's M (see test_derived_*)
    for name in Params.names():
        if name not in ("M", "F_C", "F_S", "c_stop"):
            assert getattr(p, name) == getattr(canonical, name), name


def test_empty_file_is_canonical(canonical, tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("# nothing\n")
    assert load(path) == canonical


# -- symbolic ---------------------------------------------------------------------------------

def test_symbolic_one_symbol_per_field(canonical):
    p, ns = symbolic("q_")
    names = Params.names()
    assert isinstance(p, ca.SX) and p.shape == (len(names), 1)
    symbols = ca.symvar(p)
    assert len(symbols) == len(names)
    assert len({s.name() for s in symbols}) == len(names)
    assert all(s.name().startswith("q_") for s in symbols)
    for i, name in enumerate(names):
        sym = getattr(ns, name)
        assert sym.is_symbolic()
        assert ca.is_equal(sym, p[i])
    assert set(vars(ns)) == set(names)
    # the symbols line up with Params.vector(): evaluate a few expressions numerically
    f = ca.Function("f", [p], [ca.vertcat(ns.P_s - ns.P_atm, ns.A1 * ns.L / 2 + ns.V01, ns.F_S / ns.F_C)])
    np.testing.assert_allclose(np.asarray(f(canonical.vector())).ravel(),
                               [509851.1 - 101971.6, 10.6e-4 * 0.25 + 5e-6, 38.5 / 32.9], rtol=1e-15)


# -- bad files --------------------------------------------------------------------------------

def test_parameter_error_is_value_error():
    assert issubclass(ParameterError, ValueError)


def test_bad_file(bad_file, tmp_path):
    path = bad_file.make(tmp_path)
    with pytest.raises(ParameterError) as info:
        load(path)
    assert isinstance(info.value, ValueError)
    bad_file.check(str(info.value), path)


def test_bad_file_accepts_str_path(bad_file, tmp_path):
    path = bad_file.make(tmp_path)
    with pytest.raises(ParameterError) as info:
        load(str(path))
    bad_file.check(str(info.value), path)
