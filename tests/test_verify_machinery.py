"""The verifier's machinery, tested against independent oracles (issue 21 item 7).

- Interval arithmetic (:mod:`pneucas.lyapunov.interval`): for every operation it has a rule
  for, and for random expression trees, the computed enclosure over a random box contains the
  true value at the box's corners, centre, zero crossings and shared points of the operands,
  each evaluated by an independent oracle: ``mpmath.iv`` interval arithmetic at 200 bits (for
  ``atan``/``tanh``, which ``mpmath.iv`` lacks, ``mpmath.mp`` at 200 bits widened by 2^-150
  relative).  Values are drawn from a small set as well as from all floats, so ties
  (``x.lo == y.hi``), zeros, exact reciprocals and overflow occur.
- Exact identities (:mod:`pneucas.lyapunov.exact`): known non-identities (different atoms,
  non-complementary comparisons, a polynomial vanishing on many integers) must be rejected,
  known identities accepted, and any pair of expressions that the oracle separates at a point
  must not be called identical.
- Branch and bound (:mod:`pneucas.lyapunov.bnb`): a certificate is checked independently (its
  pieces tile the box exactly, each piece's bound is ``<= c``, the oracle confirms ``f <= c`` at
  each piece's corners and centre); a counterexample is confirmed by the oracle; a claim false
  only on a set narrower than the bisection limit must not be certified.
- Q's positive definiteness against an exact LDL^T factorization, zero minors included; the
  composite "V' <= 0" claims against their parts.

``tests/test_verify_unsound.py`` applies ten unsound one-line changes to the machinery and
checks that these tests fail on each.
"""

from __future__ import annotations

import math
import os
import tempfile
from fractions import Fraction
from itertools import product

import casadi as ca
import mpmath
import numpy as np
import pytest
from hypothesis import HealthCheck, configuration, example, given, settings
from hypothesis import strategies as st

from pneucas.gains import Gains, shipped
from pneucas.lyapunov.bnb import prove_le
from pneucas.lyapunov.check import Setting, Verdict
from pneucas.lyapunov.exact import identities, is_identity
from pneucas.lyapunov.interval import evaluate
from pneucas.lyapunov.tape import OPS, Tape
from pneucas.params import Params
from pneucas.verify import _q_claims, _stability, verify

# hypothesis keeps a cache of the tests' constants (and, on a failure, a patch) in its home
# directory, by default .hypothesis/ in the working directory: keep the checkout clean
configuration.set_hypothesis_home_dir(os.path.join(tempfile.gettempdir(), "pneucas-hypothesis"))

P = Params.canonical()
HYP = settings(max_examples=120, deadline=None, database=None, derandomize=True,
               suppress_health_check=[HealthCheck.too_slow])  # the same examples every run, nothing written
iv = mpmath.iv
iv.prec = 200  # the oracle's precision (mpmath.iv is used by no other test)


class Undefined(Exception):
    """The oracle cannot say: outside the function's domain, or a comparison at a tie it cannot resolve."""


# -- the oracle: one real function per operation, on mpmath intervals ---------------------------

def _point_of(v: float):
    return iv.mpf(v)


def _truth(c):
    """CasADi's truth of a value: nonzero; Undefined if the oracle's interval holds 0 and more."""
    if c.a > 0 or c.b < 0:
        return True
    if c.a == 0 and c.b == 0:
        return False
    raise Undefined


def _cmp(result):
    if result is None:
        raise Undefined
    return iv.mpf(1 if result else 0)


def _div(a, b):
    if b.a <= 0 <= b.b:
        raise Undefined
    return a / b


def _sqrt(a):
    if a.a < 0:
        raise Undefined
    return iv.sqrt(a)


def _log(a):
    if a.a <= 0:
        raise Undefined
    return iv.log(a)


def _mp_monotone(fun):
    def f(a):
        with mpmath.workprec(200):
            lo, hi = fun(mpmath.mpf(a.a)), fun(mpmath.mpf(a.b))
            eps = mpmath.mpf(2) ** -150
            return iv.mpf([lo - abs(lo) * eps - eps * 1e-300, hi + abs(hi) * eps + eps * 1e-300])
    return f


def _sign(a):
    if a.a > 0:
        return iv.mpf(1)
    if a.b < 0:
        return iv.mpf(-1)
    if a.a == 0 and a.b == 0:
        return iv.mpf(0)
    raise Undefined


def _fmin(a, b):
    return iv.mpf([min(a.a, b.a), min(a.b, b.b)])


def _fmax(a, b):
    return iv.mpf([max(a.a, b.a), max(a.b, b.b)])


def _eq(a, b):
    if a.a == a.b == b.a == b.b:
        return iv.mpf(1)
    if a.b < b.a or b.b < a.a:
        return iv.mpf(0)
    raise Undefined


def _pow(a, k):
    if a.a < 0 and k != int(k):
        raise Undefined
    if a.a <= 0 <= a.b and k < 0:
        raise Undefined
    if k == int(k):
        return a ** int(k)
    return iv.exp(iv.mpf(k) * iv.log(a)) if a.a > 0 else (iv.mpf(0) if a.b == 0 else _pow_at_zero(a, k))


def _pow_at_zero(a, k):
    if k <= 0:
        raise Undefined
    return iv.mpf([0, (iv.mpf(a.b) ** iv.mpf(k)).b])


# name -> (arity, CasADi builder, oracle)
UNARY = {
    "neg": (lambda a: -a, lambda a: -a),
    "twice": (lambda a: 2 * a, lambda a: 2 * a),
    "sq": (lambda a: a**2, lambda a: a * a if (a.a >= 0 or a.b <= 0) else iv.mpf([0, max(a.a**2, a.b**2).b])),
    "inv": (lambda a: 1 / a, lambda a: _div(iv.mpf(1), a)),
    "sqrt": (ca.sqrt, _sqrt),
    "exp": (ca.exp, iv.exp),
    "log": (ca.log, _log),
    "atan": (ca.atan, _mp_monotone(mpmath.atan)),
    "tanh": (ca.tanh, _mp_monotone(mpmath.tanh)),
    "fabs": (ca.fabs, abs),
    "sign": (ca.sign, _sign),
    "not": (ca.logic_not, lambda a: iv.mpf(0 if _truth(a) else 1)),
    "cube": (lambda a: ca.constpow(a, 3), lambda a: a**3),
    "powm2": (lambda a: ca.constpow(a, -2), lambda a: _pow(a, -2)),
    "pow07": (lambda a: ca.constpow(a, 0.7), lambda a: _pow(a, 0.7)),
}
BINARY = {
    "add": (lambda a, b: a + b, lambda a, b: a + b),
    "sub": (lambda a, b: a - b, lambda a, b: a - b),
    "mul": (lambda a, b: a * b, lambda a, b: a * b),
    "div": (lambda a, b: a / b, _div),
    "fmin": (ca.fmin, _fmin),
    "fmax": (ca.fmax, _fmax),
    "lt": (lambda a, b: a < b, lambda a, b: _cmp(a < b)),
    "le": (lambda a, b: a <= b, lambda a, b: _cmp(a <= b)),
    "eq": (lambda a, b: a == b, _eq),
    "ne": (lambda a, b: a != b, lambda a, b: 1 - _eq(a, b)),
    "and": (ca.logic_and, lambda a, b: iv.mpf(1 if _truth(a) and _truth(b) else 0)),
    "or": (ca.logic_or, lambda a, b: iv.mpf(1 if _truth(a) or _truth(b) else 0)),
    "if_else": (lambda c, v: ca.if_else(c, v, 0), lambda a, b: b if _truth(a) else iv.mpf(0)),  # if_else(c, y, 0): if_else_zero
}

x_, y_ = ca.SX.sym("x"), ca.SX.sym("y")
_TAPES = {}


def _tape(name):
    """The tape of one operation on (x, y), built once."""
    if name not in _TAPES:
        expr = UNARY[name][0](x_) if name in UNARY else BINARY[name][0](x_, y_)
        _TAPES[name] = Tape(ca.Function("op", [x_, y_], [expr]))
    return _TAPES[name]


def test_every_interval_rule_is_exercised():
    covered = set().union(*(_tape(n).ops for n in (*UNARY, *BINARY)))
    rules = {"add", "sub", "neg", "twice", "mul", "sq", "inv", "div", "pow", "constpow", "sqrt", "exp", "log", "atan",
             "tanh", "fabs", "sign", "fmin", "fmax", "lt", "le", "eq", "ne", "not", "and", "or", "if_else_zero"}
    assert rules - {"pow"} <= covered  # pow (a symbolic exponent) is in the expression trees below


def _enclose(tape, box_x, box_y):
    lo = [np.array([[box_x[0]]]), np.array([[box_y[0]]])]
    hi = [np.array([[box_x[1]]]), np.array([[box_y[1]]])]
    with np.errstate(all="ignore"):
        elo, ehi = evaluate(tape, lo, hi)[0]
    return float(elo[0]), float(ehi[0])


def _points(box):
    """Corners, centre, 0 and +-1 when inside, and the box's own ends."""
    lo, hi = box
    pts = {lo, hi, lo / 2 + hi / 2, 0.0, 1.0, -1.0}
    return sorted(p for p in pts if math.isfinite(p) and lo <= p <= hi)


def _shared(bx, by):
    """Pairs of points of the two boxes, with the points both boxes hold (ties of comparisons)."""
    px, py = _points(bx), _points(by)
    common = [v for v in (max(bx[0], by[0]), min(bx[1], by[1])) if bx[0] <= v <= bx[1] and by[0] <= v <= by[1]]
    return list(product(px + common, py + common))


def _assert_encloses(enc, value, where):
    lo, hi = enc
    assert lo <= value.a and value.b <= hi, f"{where}: enclosure [{lo!r}, {hi!r}] misses the true value {value}"


NICE = [0.0, 1.0, -1.0, 0.5, -0.5, 2.0, -2.0, 3.0, -3.0, 0.1, -0.1, 10.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300,
        1.7976931348623157e308, -1.7976931348623157e308]
values = st.one_of(st.sampled_from(NICE), st.floats(allow_nan=False, allow_infinity=False),
                   st.floats(-10, 10, allow_nan=False))
boxes = st.tuples(values, values).map(lambda t: (min(t), max(t)))
bool_boxes = st.sampled_from([(0.0, 0.0), (1.0, 1.0), (0.0, 1.0)])


@HYP
@given(name=st.sampled_from(sorted(UNARY)), box=boxes)
def test_unary_interval_rules_enclose_the_true_value(name, box):
    enc = _enclose(_tape(name), box, (0.0, 0.0))
    for v in _points(box):
        try:
            true = UNARY[name][1](_point_of(v))
        except Undefined:
            continue
        _assert_encloses(enc, true, f"{name} on {box} at {v!r}")


@HYP
@given(name=st.sampled_from(sorted(BINARY)), bx=boxes, by=boxes, bools=st.tuples(bool_boxes, bool_boxes),
       logical=st.booleans())
def test_binary_interval_rules_enclose_the_true_value(name, bx, by, bools, logical):
    if logical and name in ("and", "or", "if_else"):  # also the 0/1 operands comparisons produce
        bx, by = bools[0], (by if name == "if_else" else bools[1])
    enc = _enclose(_tape(name), bx, by)
    for u, v in _shared(bx, by):
        try:
            true = BINARY[name][1](_point_of(u), _point_of(v))
        except Undefined:
            continue
        _assert_encloses(enc, true, f"{name} on {bx} x {by} at ({u!r}, {v!r})")


def test_interval_rules_at_the_points_that_matter():
    """The cases the property tests must reach, stated once: an inexact reciprocal, |x| of an
    interval across 0, comparisons at touching ends, an overflowing product."""
    lo, hi = _enclose(_tape("inv"), (3.0, 3.0), (0.0, 0.0))
    assert lo < Fraction(1, 3) < hi
    assert _enclose(_tape("fabs"), (-1.0, 2.0), (0.0, 0.0)) == (0.0, 2.0)
    assert _enclose(_tape("le"), (1.0, 2.0), (0.0, 1.0)) == (0.0, 1.0)  # x = y = 1: x <= y true
    assert _enclose(_tape("lt"), (0.0, 1.0), (1.0, 2.0)) == (0.0, 1.0)  # x = y = 1: x < y false
    assert _enclose(_tape("le"), (0.0, 1.0), (1.0, 2.0)) == (1.0, 1.0)
    assert _enclose(_tape("mul"), (1e300, 1e300), (1e300, 1e300))[0] == np.finfo(float).max


# -- random expression trees --------------------------------------------------------------------

# every subtree holds a variable: CasADi folds a constant subexpression (atan(0.5)) in floating
# point as it builds the graph, and the tape's constants are the expression's (taken as exact)
LEAVES = st.sampled_from(["x", "y"])
CONSTANTS = st.sampled_from([0.5, 2.0, -1.0, 0.1, 3.0, 0.0])


def _extend(children):
    binary = st.sampled_from(sorted(BINARY) + ["pow"])
    return st.one_of(st.tuples(st.sampled_from(sorted(UNARY)), children),
                     st.tuples(binary, children, st.one_of(children, CONSTANTS)),
                     st.tuples(binary, CONSTANTS, children))


TREES = st.recursive(LEAVES, _extend, max_leaves=6)
TREES_X = st.recursive(st.just("x"), _extend, max_leaves=5)  # of x alone (branch and bound in one coordinate)


def _build(tree, env):
    """``tree`` as a CasADi expression (``env`` maps "x", "y" to SX)."""
    if isinstance(tree, str):
        return env[tree]
    if isinstance(tree, float):
        return ca.SX(tree)
    name, *args = tree
    vals = [_build(a, env) for a in args]
    if name == "pow":
        return vals[0] ** vals[1]
    return (UNARY[name] if name in UNARY else BINARY[name])[0](*vals)


def _oracle_pow(a, b):
    if b.a == b.b and b.a == int(b.a):
        return _pow(a, float(b.a))
    if a.a <= 0:
        raise Undefined
    return iv.exp(b * iv.log(a))


class Oracle:
    """The tape replayed on ``mpmath.iv`` intervals (the arithmetic the interval rules are
    checked against): the expression exactly as CasADi built it (constants it folded are the
    expression's constants)."""

    RULES = {"add": BINARY["add"][1], "sub": BINARY["sub"][1], "mul": BINARY["mul"][1], "div": _div,
             "neg": UNARY["neg"][1], "twice": UNARY["twice"][1], "sq": UNARY["sq"][1], "inv": UNARY["inv"][1],
             "sqrt": _sqrt, "exp": iv.exp, "log": _log, "atan": UNARY["atan"][1], "tanh": UNARY["tanh"][1],
             "fabs": abs, "sign": _sign, "fmin": _fmin, "fmax": _fmax, "lt": BINARY["lt"][1], "le": BINARY["le"][1],
             "eq": _eq, "ne": BINARY["ne"][1], "not": UNARY["not"][1], "and": BINARY["and"][1],
             "or": BINARY["or"][1], "if_else_zero": BINARY["if_else"][1], "pow": _oracle_pow, "constpow": _oracle_pow}

    def const(self, c):
        if not math.isfinite(c):
            raise Undefined
        return iv.mpf(c)

    def apply(self, op, *a):
        return self.RULES[OPS[op]](*a)


def _true(tape, *point):
    """The oracle's value of the tape's single output at ``point`` (one float per input), or
    Undefined."""
    try:
        return tape.run([[_point_of(v)] for v in point], Oracle())[0][0]
    except (ZeroDivisionError, ValueError, OverflowError):
        raise Undefined from None


@HYP
@given(tree=TREES, bx=boxes.filter(lambda b: abs(b[0]) < 1e6 and abs(b[1]) < 1e6),
       by=boxes.filter(lambda b: abs(b[0]) < 1e6 and abs(b[1]) < 1e6))
def test_expression_enclosures_hold_the_true_values(tree, bx, by):
    tape = Tape(ca.Function("tree", [x_, y_], [_build(tree, {"x": x_, "y": y_})]))
    enc = _enclose(tape, bx, by)
    for u, v in _shared(bx, by):
        try:
            true = _true(tape, u, v)
        except Undefined:
            continue
        _assert_encloses(enc, true, f"{tree} on {bx} x {by} at ({u!r}, {v!r})")


# -- exact identities ---------------------------------------------------------------------------

x, y = ca.SX.sym("x"), ca.SX.sym("y")
XY = ca.vertcat(x, y)


def _ramp(v):
    return ca.if_else(v < 0, 0, v)


def _roots(v, k):
    out = ca.SX(1)
    for r in range(-k, k + 1):
        out = out * (v - r)
    return out


NON_IDENTITIES = {
    "exp(x) = exp(y)": ca.exp(x) - ca.exp(y),
    "exp(x) = exp(x + 1)": ca.exp(x) - ca.exp(x + 1),
    "sqrt(x^2 + 1) = sqrt(y^2 + 1)": ca.sqrt(x**2 + 1) - ca.sqrt(y**2 + 1),
    "atan(x) = atan(2 x)": ca.atan(x) - ca.atan(2 * x),
    "[x < y] = [y < x]": (x < y) - (y < x),
    "fmax(x, y) = fmin(x, y)": ca.fmax(x, y) - ca.fmin(x, y),
    "fmax(x, y) = x": ca.fmax(x, y) - x,
    "|x| = x": ca.fabs(x) - x,
    "sign(x) = 1": ca.sign(x) - 1,
    "max(x, 0) = max(y, 0)": _ramp(x) - _ramp(y),
    "prod_{k=-16..16} (x - k) = 0": _roots(x, 16),
    "x y = y x + 1e-300 x": x * y - y * x - 1e-300 * x,
}
IDENTITIES = {
    "fmax + fmin = x + y": ca.fmax(x, y) + ca.fmin(x, y) - x - y,
    "[x < y] + [x >= y] = 1": (x < y) + (x >= y) - 1,
    "[x < y] = [-y < -x]": (x < y) - (-y < -x),
    "|x| = |-x|": ca.fabs(x) - ca.fabs(-x),
    "sign(x) = -sign(-x)": ca.sign(x) + ca.sign(-x),
    "if_else(x < y, x, y) = fmin(x, y)": ca.if_else(x < y, x, y) - ca.fmin(x, y),
    "exp(x) exp(y) = exp(y) exp(x)": ca.exp(x) * ca.exp(y) - ca.exp(y) * ca.exp(x),
    "(x + y)^3 expanded": (x + y) ** 3 - x**3 - 3 * x**2 * y - 3 * x * y**2 - y**3,
}


@pytest.mark.parametrize("claim", sorted(NON_IDENTITIES))
def test_known_non_identities_are_rejected(claim):
    assert not is_identity(NON_IDENTITIES[claim], [XY], {}).zero, claim


@pytest.mark.parametrize("claim", sorted(IDENTITIES))
def test_known_identities_are_accepted(claim):
    r = is_identity(IDENTITIES[claim], [XY], {})
    assert r.zero and r.bound < 1e-30, claim


@HYP
@given(a=TREES, b=TREES, u=st.floats(-3, 3), v=st.floats(-3, 3))
def test_expressions_the_oracle_separates_are_not_identities(a, b, u, v):
    """Soundness of ``is_identity`` against the oracle: if ``a - b`` is provably nonzero at a
    point, ``a = b`` must not be called an identity."""
    env = {"x": x, "y": y}
    diff = _build(a, env) - _build(b, env)
    try:
        d = _true(Tape(ca.Function("d", [x, y], [diff])), u, v)
    except Undefined:
        return
    if not (d.a > 0 or d.b < 0):
        return
    try:
        res = is_identity(diff, [XY], {})
    except ZeroDivisionError:  # divides by zero at every random point: not called an identity
        return
    assert not res.zero, (a, b, u, v)


@HYP
@given(a=TREES, b=TREES, bx=boxes.filter(lambda b: abs(b[0]) < 10 and abs(b[1]) < 10),
       by=boxes.filter(lambda b: abs(b[0]) < 10 and abs(b[1]) < 10))
@example(a="x", b=("fabs", "x"), bx=(0.0, 0.0), by=(0.0, 0.0))  # |x| undecided on the point box 0: the sign atom
def test_an_identity_on_a_box_vanishes_on_the_box(a, b, bx, by):
    """Soundness of the identity on a box (``OnBox``: operations decided by the enclosure take
    their decided form): where it says zero, the oracle finds ``a - b = 0`` at the box's points."""
    diff = _build(a, {"x": x, "y": y}) - _build(b, {"x": x, "y": y})
    try:
        res = identities(diff, [XY], {}, box={0: ([bx[0], by[0]], [bx[1], by[1]])})[0]
    except ZeroDivisionError:
        return
    if not res.zero:
        return
    tape = Tape(ca.Function("d", [x, y], [diff]))
    for u, v in _shared(bx, by):
        try:
            d = _true(tape, u, v)
        except Undefined:
            continue
        assert d.a <= 0 <= d.b, (a, b, bx, by, u, v)


def test_identities_on_boxes_use_what_the_box_decides():
    on = {0: ([1.0, -1.0], [2.0, 1.0])}  # x in [1, 2]
    assert identities(ca.fmax(x, 0.5) - x, [XY], {}, box=on)[0].zero
    assert identities(ca.fabs(x) * ca.sign(x) - x, [XY], {}, box=on)[0].zero
    assert identities(ca.if_else(x > 0, x, -x) - x, [XY], {}, box=on)[0].zero
    assert not identities(ca.fmax(x, 0.5) - x, [XY], {}, box={0: ([0.0, -1.0], [2.0, 1.0])})[0].zero
    assert not identities(ca.fmax(y, 0.5) - y, [XY], {}, box=on)[0].zero  # y in [-1, 1] is not decided
    two = {0: (np.array([[1.0, 3.0], [0.0, 0.0]]), np.array([[2.0, 4.0], [1.0, 1.0]]))}  # x in [1, 2] or [3, 4]
    assert identities(ca.fmax(x, 0.5) - x, [XY], {}, box=two)[0].zero
    mixed = {0: (np.array([[1.0, -4.0], [0.0, 0.0]]), np.array([[2.0, -3.0], [1.0, 1.0]]))}  # decided, but not alike
    assert not identities(ca.fmax(x, 0.5) - x, [XY], {}, box=mixed)[0].zero


# -- branch and bound ---------------------------------------------------------------------------

def _oracle_f(tree, t: float):
    return _true(Tape(ca.Function("f", [x], [_build(tree, {"x": x, "y": x})])), t)


def _check_certificate(out, tree, lo, hi, c):
    """A certificate checked without the bisection: the pieces tile [lo, hi] exactly, each
    bound is <= c, and the oracle confirms f <= c at each piece's ends and centre."""
    pieces = sorted((b[0][0], b[1][0], b[2]) for b in out.boxes)
    assert pieces[0][0] == lo and pieces[-1][1] == hi
    assert all(p[1] == q[0] for p, q in zip(pieces, pieces[1:])), "the pieces do not tile the box"
    for a, b, bound in pieces:
        assert bound <= c
        for t in (a, b, a / 2 + b / 2):
            try:
                val = _oracle_f(tree, t)
            except Undefined:
                continue
            assert not val.a > c, f"certified f <= {c} on [{a!r}, {b!r}] but f({t!r}) = {val} > {c}"


def _prove(tree, lo, hi, c, budget=200):
    expr = _build(tree, {"x": x, "y": x})
    return prove_le(expr, x, [lo], [hi], ["x"], c=c, budget=budget)


@settings(HYP, max_examples=40)
@given(tree=TREES_X, box=boxes.filter(lambda b: abs(b[0]) < 100 and abs(b[1]) < 100 and b[0] < b[1]),
       c=st.sampled_from([0.0, 1.0, -1.0, 1e-6, 10.0]))
def test_branch_and_bound_answers_are_confirmed_by_the_oracle(tree, box, c):
    out = _prove(tree, *box, c)
    if out.method == "certificate":
        _check_certificate(out, tree, *box, c)
    elif out.method == "counterexample":
        assert out.enclosure[0] > c
        try:
            val = _oracle_f(tree, out.point["x"])
        except Undefined:  # e.g. fmax(sqrt(-0.5), 1): CasADi's value 1, outside the real function's domain
            return
        assert val.a > c


@pytest.mark.parametrize("lo, hi, c, method", [(-1.0, 5e-7, 0.0, "counterexample"),
                                               (0.0, 1.0 + 1e-7, 1.0, "counterexample"),
                                               (-1.0, 1e-300, 0.0, "undecided")])  # below the bisection limit
def test_branch_and_bound_does_not_certify_a_claim_false_at_the_face(lo, hi, c, method):
    out = _prove("x", lo, hi, c)
    assert out.method == method
    if method == "counterexample":
        assert out.point["x"] > c


def test_branch_and_bound_certifies_up_to_the_bound_exactly():
    out = _prove("x", -1.0, 1.0, 1.0)
    assert out.method == "certificate"
    _check_certificate(out, "x", -1.0, 1.0, 1.0)


def test_a_claim_false_on_a_sliver_below_the_bisection_limit_is_not_certified():
    """``f = 1e-30 - (x - 0.3)^2 <= 0`` is false only for |x - 0.3| < 1e-15: the bisection stops
    at pieces 1e-12 of the box wide (``min_width``), which it must leave open, not count proven."""
    tree = ("sub", 1e-30, ("sq", ("sub", "x", 0.3)))
    assert _oracle_f(tree, 0.3).a > 0  # the claim is false at x = 0.3
    out = _prove(tree, 0.0, 1.0, 0.0, budget=20000)
    assert out.method != "certificate"
    if out.method == "undecided":
        assert any(lo[0] <= 0.3 <= hi[0] for lo, hi in out.open_boxes)
        proven = sorted((b[0][0], b[1][0]) for b in out.boxes)
        assert not any(a <= 0.3 <= b for a, b in proven)


def test_branch_and_bound_refuses_an_inverted_box():
    with pytest.raises(ValueError, match="lo <= hi"):
        prove_le(x, x, [1.0], [0.0], ["x"])


# -- Q positive definite, against an exact LDL^T ------------------------------------------------

def _pd_ldlt(Q) -> bool:
    """Positive definiteness by symmetric Gaussian elimination in exact rationals (all pivots > 0)."""
    A = [row[:] for row in Q]
    n = len(A)
    for k in range(n):
        if A[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = A[i][k] / A[k][k]
            for j in range(k, n):
                A[i][j] -= f * A[k][j]
    return True


def _Q_by_hand(k1, k2, k3, G1, G2, A, M):
    """(5.129) with the cross terms halved (docs/verification.md), exact."""
    k1, k2, k3, G1, G2, a = (Fraction(v) for v in (k1, k2, k3, G1, G2, Fraction(A) / Fraction(M)))
    return [[k1 + k3 * G1**2, k3 * G1 * G2, k3 * G1],
            [k3 * G1 * G2, k2 + k3 * G2**2, -a / 2 + k3 * G2],
            [k3 * G1, -a / 2 + k3 * G2, k3]]


def _dabsmc_gains(**change):
    g = shipped("dabsmc")
    return Gains("dabsmc", {**g.values, **change}, g.options, g.initial, g.observer, label="test")


GAIN = st.sampled_from([0.0, 1.0, 2.0, 80.0, 400.0, 1e-3, 3.6e4, 1.8e5, 0.5])


@HYP
@given(k1=GAIN, k2=GAIN, k3=GAIN, G1=GAIN, G2=GAIN)
def test_positive_definiteness_agrees_with_an_exact_factorization(k1, k2, k3, G1, G2):
    gains = _dabsmc_gains(k1=k1, k2=k2, k3=k3, Gamma1=G1, Gamma2=G2)
    verdicts, report = _q_claims(gains, P)
    pd = _pd_ldlt(_Q_by_hand(k1, k2, k3, G1, G2, P.A2, P.M))
    by_id = {v.id: v for v in verdicts}
    assert by_id["(5.130)"].holds is pd and report["positive_definite"] is pd
    assert by_id["(5.130)-minors"].holds


def test_a_zero_minor_is_not_positive_definite():
    verdicts, report = _q_claims(_dabsmc_gains(k1=0.0, Gamma1=0.0), P)  # Q11 = k1 + k3 G1^2 = 0
    assert report["sylvester_minors"][0] == 0.0
    assert not {v.id: v for v in verdicts}["(5.130)"].holds and not report["positive_definite"]


# -- composite claims ---------------------------------------------------------------------------

def _part(cid, holds, assumption=""):
    method = "certificate" if holds else "undecided"
    return Verdict(cid, holds, "holds" if holds else "undecided", method, "", "all states", assumption)


@pytest.fixture(scope="module")
def tiny_setting():
    s = ca.SX.sym("s")
    return s, Setting([s], {}, ["s"], {"s": (-1.0, 1.0)}, samples=64, starts=1)


@pytest.mark.parametrize("identity_holds, forms", [(i, f) for i in (True, False)
                                                    for f in product((True, False), repeat=2)])
@pytest.mark.parametrize("assumption", ["", "F_hat = F_f"])
def test_a_composite_holds_only_if_every_part_is_proven(identity_holds, forms, assumption, tiny_setting):
    s, st_ = tiny_setting
    parts = [_part(f"form {i}", h) for i, h in enumerate(forms)]
    out = _stability("V' <= 0", "V' = s^2", _part("identity", identity_holds, assumption), parts, s**2 + 1, st_)
    if not (identity_holds and all(forms)):
        assert not any(v.holds for v in out), [(v.id, v.verdict) for v in out]
    else:
        assert out[0].holds


@pytest.fixture(scope="module")
def zero_minor_report():
    """A special configuration: Q11 = k1 + k3 G1^2 = 0 (k1 = G1 = 0): Q is not positive definite."""
    return verify("dabsmc", _dabsmc_gains(k1=0.0, Gamma1=0.0), samples=500, starts=1)


def test_verify_with_a_zero_minor_proves_no_stability(zero_minor_report):
    by_id = {c["id"]: c for c in zero_minor_report["claims"]}
    assert not zero_minor_report["positive_definite"]
    assert by_id["(5.130)"]["verdict"] == "does not hold"
    assert not by_id["dabsmc: V3' <= 0 (under assumption)"]["holds"]
    assert not by_id["dabsmc: V3' <= 0"]["holds"]
