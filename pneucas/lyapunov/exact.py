"""Deciding rational identities exactly: the CasADi graph replayed in rational arithmetic.

An expression built from ``+ - * /``, integer powers and *atoms* — every non-polynomial piece
(``sign``, ``|x| = x sign(x)``, ``exp``, ``sqrt``, non-integer powers, ``atan``, comparisons,
``if_else``, ``fmin``/``fmax``, hence ``g(v)`` and the nozzle flux ``psi``) — is a rational
function of the free symbols and the atoms.  :func:`is_identity` decides whether it vanishes
identically in that sense: it replays the graph (:class:`~pneucas.lyapunov.tape.Tape`) in
:class:`fractions.Fraction` arithmetic at ``k`` random exact points, the free symbols drawn
uniformly from the integers ``[-2^62, 2^62)``, each atom value drawn by hashing its operation
and its *exact* arguments to an integer in ``[1, 2^62]``.  Equal arguments give equal atoms, so
``|s|`` in a claim and ``sign(s)`` in a law meet consistently; ``sign``, ``atan``, ``tanh`` are
odd and comparisons complementary (``[a < b] = 1 - [a >= b]``), ``if_else(c, a, b) = c a + (1 -
c) b``, ``fmax(a, b) = [a >= b] a + [a < b] b``.  Identities that need more of the functions
(``sqrt(x)^2 = x``, ``exp(a) exp(b) = exp(a + b)``) are *not* recognized: then the test says
"not an identity" and the caller looks for a counterexample (never a false "holds").

Error bound (Schwartz-Zippel).  Clearing denominators, the residual is ``N/D`` with ``N`` a
polynomial of total degree ``<= d`` in the free symbols and atoms; a nonzero ``N`` vanishes at a
uniform random point of a grid with ``S = 2^62`` values per coordinate with probability
``<= d/S``.  Two formally different atoms that receive equal arguments by chance (which would
tie their values) add ``<= n_atoms^2 d_arg / S``.  ``d``, ``n_atoms`` and ``d_arg`` are bounded
on the tape (:class:`Degree`); ``k`` independent points give ``((d + n_atoms^2 d_arg)/S)^k``.
"""

from __future__ import annotations

import hashlib
import random
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np

from .interval import Interval
from .tape import OPS, Tape, UnsupportedOp

__all__ = ["Exact", "OnBox", "Degree", "IdentityResult", "is_identity", "identities", "exact_values", "S_BITS"]

S_BITS = 62
"""Points and atoms are drawn from sets of size ``S = 2^S_BITS``."""

_ODD = {"sign", "atan", "tanh", "sin", "erf", "sinh", "asinh", "atanh", "asin"}
_EVEN = {"cos", "cosh"}
_ATOMS = _ODD | _EVEN | {"exp", "log", "sqrt", "tan", "acos", "acosh", "floor", "ceil", "fmod", "copysign",
                         "log1p", "expm1", "hypot", "atan2", "erfinv", "pow", "constpow"}


def _sgn(x):
    return (x > 0) - (x < 0)


class Exact:
    """Rational arithmetic with hashed atoms (see module docstring); ``salt`` picks the atoms."""

    def __init__(self, salt: int):
        self.salt = salt

    def _oracle(self, name, *args) -> Fraction:
        key = repr((self.salt, name, *((a.numerator, a.denominator) for a in args))).encode()
        h = int.from_bytes(hashlib.blake2b(key, digest_size=8).digest(), "big")
        return Fraction(1 + h % (1 << S_BITS))

    def _bool(self, d: Fraction) -> Fraction:
        """The atom ``[d > 0]``, complementary: ``[d > 0] + [-d > 0] = 1``."""
        if d < 0:
            return 1 - self._oracle("gt", -d)
        return self._oracle("gt", d)

    def const(self, c):
        return Fraction(c)

    def apply(self, op, *a):
        name = OPS[op]
        x = a[0]
        if name == "add":
            return x + a[1]
        if name == "sub":
            return x - a[1]
        if name == "mul":
            return x * a[1]
        if name == "div":
            return x / a[1]
        if name == "neg":
            return -x
        if name == "sq":
            return x * x
        if name == "twice":
            return 2 * x
        if name == "inv":
            return 1 / x
        if name in ("pow", "constpow") and a[1].denominator == 1 and abs(a[1]) <= 64:
            return x ** int(a[1])
        if name == "fabs":
            return x * Exact.apply(self, ca.OP_SIGN, x)  # the atom sign(x), also when OnBox falls back here
        if name == "lt":
            return self._bool(a[1] - x)
        if name == "le":
            return 1 - self._bool(x - a[1])
        if name == "eq":
            return self._oracle("eq", abs(x - a[1]))
        if name == "ne":
            return 1 - self._oracle("eq", abs(x - a[1]))
        if name == "not":
            return 1 - x
        if name == "and":
            return x * a[1]
        if name == "or":
            return x + a[1] - x * a[1]
        if name == "if_else_zero":
            return x * a[1]
        if name in ("fmin", "fmax"):
            c = 1 - self._bool(a[1] - x) if name == "fmax" else 1 - self._bool(x - a[1])  # [x >= y], [x <= y]
            return c * x + (1 - c) * a[1]
        if name in _ODD:
            return _sgn(x) * self._oracle(name, abs(x))  # odd: 0 at 0
        if name in _EVEN:
            return self._oracle(name, abs(x))
        if name in _ATOMS:
            return self._oracle(name, *a)
        raise UnsupportedOp(f"exact arithmetic: no rule for CasADi operation {name!r}")


class OnBox(Exact):
    """:class:`Exact` paired with the interval enclosures over ``n`` boxes: values ``(q, (lo, hi))``.

    An operation whose outcome the enclosures decide alike on every box takes its decided form
    instead of an atom: a comparison or logic operation with a point enclosure (0 or 1),
    ``fmax(a, b) = a`` where ``a >= b`` on the box (``fmin`` alike), ``|a| = +-a`` and
    ``sign(a) = +-1`` for a one-signed ``a``.  On the box each decided operation equals its
    decided form, so an expression that then vanishes identically (in the free symbols and the
    remaining atoms) vanishes at every point of the boxes: an identity *on their union*.  The degree
    bound of :class:`Degree` still holds (each decided form has at most the atom form's degree).
    """

    def __init__(self, salt: int, n: int = 1, enclosures: list | None = None):
        super().__init__(salt)
        self.iv = Interval(n)
        # the enclosures do not depend on the random point: a replay of the same tape reuses them
        self.enclosures = [] if enclosures is None else enclosures
        self._next = 0 if enclosures is not None else None

    def const(self, c):
        return Fraction(c), self.iv.const(c)

    def apply(self, op, *a):
        q = [v[0] for v in a]
        if self._next is None:
            enc = self.iv.apply(op, *(v[1] for v in a))
            self.enclosures.append(enc)
        else:
            enc = self.enclosures[self._next]
            self._next += 1
        return self._decided(OPS[op], q, [v[1] for v in a], enc), enc

    def _decided(self, name, q, box, enc):
        x = box[0]
        if name in ("lt", "le", "eq", "ne", "not", "and", "or") and np.all(enc[0] == enc[0][0]) and np.all(enc[1] == enc[0][0]):
            return Fraction(float(enc[0][0]))
        if name in ("fmin", "fmax"):
            y = box[1]
            x_wins = np.all(x[0] >= y[1]) if name == "fmax" else np.all(x[1] <= y[0])
            y_wins = np.all(y[0] >= x[1]) if name == "fmax" else np.all(y[1] <= x[0])
            if x_wins or y_wins:
                return q[0] if x_wins else q[1]
        positive, negative = np.all(x[0] > 0), np.all(x[1] < 0)
        if name in ("fabs", "sign") and (positive or negative):
            return (q[0] if positive else -q[0]) if name == "fabs" else Fraction(1 if positive else -1)
        return super().apply(getattr(ca, "OP_" + name.upper()), *q)


@dataclass(frozen=True)
class _Deg:
    num: int
    den: int
    value: Fraction | None = None  # known constant (gains, parameters, literals)


class Degree:
    """Degree bounds ``(deg N, deg D)`` of every node, atoms counted as fresh variables.

    After a run, ``atoms`` is the number of atom nodes and ``arg_degree`` the largest
    ``deg N + deg D`` of an atom's arguments."""

    def __init__(self):
        self.atoms = 0
        self.arg_degree = 0

    def const(self, c):
        return _Deg(0, 0, Fraction(c))

    @staticmethod
    def _add(a, b):
        return _Deg(max(a.num + b.den, b.num + a.den), a.den + b.den)

    @staticmethod
    def _mul(a, b):
        return _Deg(a.num + b.num, a.den + b.den)

    def _atom(self, *args):
        self.atoms += 1
        self.arg_degree = max([self.arg_degree] + [x.num + x.den for x in args])
        return _Deg(1, 0)

    def apply(self, op, *a):
        name = OPS[op]
        if all(x.value is not None for x in a) and name in ("add", "sub", "mul", "div", "neg", "sq", "twice", "inv"):
            try:
                return _Deg(0, 0, Exact(0).apply(op, *(x.value for x in a)))
            except ZeroDivisionError:
                return _Deg(0, 0)
        x = a[0]
        if name in ("add", "sub"):
            return self._add(x, a[1])
        if name in ("mul", "and", "if_else_zero"):
            return self._mul(x, a[1])
        if name == "div":
            return _Deg(x.num + a[1].den, x.den + a[1].num)
        if name in ("neg", "twice", "not"):
            return _Deg(x.num, x.den)
        if name == "sq":
            return _Deg(2 * x.num, 2 * x.den)
        if name == "inv":
            return _Deg(x.den, x.num)
        if name in ("pow", "constpow") and a[1].value is not None and a[1].value.denominator == 1 and abs(a[1].value) <= 64:
            k = int(a[1].value)
            return _Deg(k * x.num, k * x.den) if k >= 0 else _Deg(-k * x.den, -k * x.num)
        if name == "fabs":
            return self._mul(x, self._atom(x))
        if name == "or":
            return self._add(self._add(x, a[1]), self._mul(x, a[1]))
        if name in ("fmin", "fmax"):
            c = self._atom(x, a[1])
            return self._add(self._mul(c, x), self._mul(c, a[1]))
        return self._atom(*a)


@dataclass(frozen=True)
class IdentityResult:
    """``zero``: the expression vanished at every point; ``bound``: the Schwartz-Zippel bound on
    the probability that a non-identity passed; ``degree``, ``atoms``, ``points`` as used."""

    zero: bool
    bound: float
    degree: int
    atoms: int
    points: int
    nonzero_value: float | None = None

    def describe(self) -> str:
        return (f"exact rational arithmetic at {self.points} random points, atoms as independent unknowns; "
                f"Schwartz-Zippel: P(non-identity passes) <= ((d + n^2 d_arg)/2^{S_BITS})^{self.points} = "
                f"{self.bound:.1e} (degree d <= {self.degree}, n = {self.atoms} atoms)")


def exact_values(values) -> list:
    """A sequence of floats as exact Fractions (a float is a dyadic rational)."""
    return [Fraction(float(v)) for v in values]


def is_identity(expr: ca.SX, inputs: list, fixed: dict, k: int = 3, seed: int = 0) -> IdentityResult:
    """Whether the scalar ``expr`` vanishes identically in the free symbols of ``inputs``.

    ``inputs``: the SX symbol vectors ``expr`` depends on; ``fixed``: input index -> float
    values (gains, parameters) taken as exact rationals; the other inputs are free.
    """
    return identities(ca.SX(expr), inputs, fixed, k, seed)[0]


def identities(exprs: ca.SX, inputs: list, fixed: dict, k: int = 3, seed: int = 0,
               box: dict | None = None) -> list[IdentityResult]:
    """:func:`is_identity` for every entry of the column ``exprs``, from one replay per point.

    ``box``: free input index -> ``(lo, hi)``, one bound per entry (arrays of shape (entries,
    n_boxes) for several boxes): decide identities on the union of those boxes, with the
    operations their enclosures decide alike in their decided form (:class:`OnBox`)."""
    if box is not None:
        box = {i: tuple(np.asarray(v, float).reshape(np.shape(v)[0], -1) for v in b) for i, b in box.items()}
    f = ca.Function("identity", inputs, [ca.densify(ca.vec(exprs))])
    tape = Tape(f)
    deg = Degree()
    deg_in = [[_Deg(0, 0, Fraction(float(v))) for v in fixed[i]] if i in fixed else [_Deg(1, 0)] * n
              for i, n in enumerate(tape.n_in)]
    degs = tape.run(deg_in, deg)[0]
    fixed_exact = {i: exact_values(v) for i, v in fixed.items()}
    rng = random.Random(seed)
    first_nonzero = [None] * len(degs)
    done = tries = 0
    enclosures = None  # OnBox's, from the first replay
    while done < k:
        tries += 1
        if tries > 10 * k:
            raise ZeroDivisionError(f"{f.name()}: division by zero at every random point")
        point = [fixed_exact[i] if i in fixed else [Fraction(rng.randrange(-(1 << S_BITS), 1 << S_BITS)) for _ in range(n)]
                 for i, n in enumerate(tape.n_in)]
        salt = rng.getrandbits(64)
        try:
            if box is None:
                values = tape.run(point, Exact(salt))[0]
            else:
                n_boxes = np.shape(next(iter(box.values()))[0])[1]
                arith = OnBox(salt, n_boxes, enclosures)
                values = [v[0] for v in tape.run(_paired(point, fixed, box, n_boxes), arith)[0]]
                enclosures = arith.enclosures
        except ZeroDivisionError:
            continue
        done += 1
        for j, r in enumerate(values):
            if r != 0 and first_nonzero[j] is None:
                first_nonzero[j] = (done, float(r) if abs(r) < 1e300 else float("inf"))
        if all(x is not None for x in first_nonzero):
            break
    per_point = (max(d.num for d in degs) + deg.atoms**2 * deg.arg_degree) / 2.0**S_BITS
    out = []
    for d, nz in zip(degs, first_nonzero):
        if nz is not None:
            out.append(IdentityResult(False, 0.0, d.num, deg.atoms, nz[0], nz[1]))
        elif d.value is not None:  # a constant: decided exactly, no randomness
            out.append(IdentityResult(True, 0.0, 0, 0, done))
        else:
            out.append(IdentityResult(True, min(1.0, per_point) ** done, d.num, deg.atoms, done))
    return out


def _paired(point, fixed, box, n):
    """Exact point values paired with their intervals: fixed inputs as points, free ones as the boxes."""
    out = []
    for i, vals in enumerate(point):
        if i in fixed:
            out.append([(q, (np.full(n, float(v)), np.full(n, float(v)))) for q, v in zip(vals, fixed[i])])
        else:
            lo, hi = (np.asarray(b, float) for b in box[i])
            out.append([(q, (lo[j], hi[j])) for j, q in enumerate(vals)])
    return out
