"""Interval arithmetic over the CasADi graph, vectorized over many boxes, rounded outward.

A value is a pair ``(lo, hi)`` of float arrays (one entry per box).  :class:`Interval` replays a
:class:`~pneucas.lyapunov.tape.Tape` so that every true value of the expression over a box lies
in the computed ``[lo, hi]`` (the inclusion property), including rounding:

- ``+ - *`` round each bound in the direction of its exact error, found by the error-free
  transformations TwoSum and TwoProduct (Dekker splitting): an exact result is not widened,
  an inexact one moves one ulp outward (``numpy.nextafter``);
- ``/``, ``sqrt`` move one ulp outward; ``exp``, ``log``, ``atan``, ``tanh``, ``erf`` and
  non-integer powers (libm, not correctly rounded) widen by a relative ``2^-48`` (16 ulp) plus
  the smallest subnormal;
- ``fabs``, ``sign``, ``fmin``, ``fmax``, comparisons, logic operations, ``if_else`` are exact
  (an undecided comparison is ``[0, 1]``, ``if_else`` takes the hull of both branches; a logic
  operand or condition is true where nonzero, as in CasADi);
- a bound that overflows to infinity on the wrong side (``lo = +inf``: the exact value is a
  finite number above the largest double) becomes the largest double.

A NaN bound (``inf - inf``, ``sqrt`` of a negative interval ...) becomes the whole line, so the
enclosure stays valid; a division by an interval containing 0 is the whole line.
"""

from __future__ import annotations

import numpy as np

from .tape import OPS, Tape, UnsupportedOp

__all__ = ["Interval", "evaluate"]

_INF = np.inf
_SPLIT = 134217729.0  # 2^27 + 1
_REL = 2.0**-48
_TINY = 5e-324
_TINY_PRODUCT = 2.0**-968  # below it TwoProduct's error term may underflow


def _down(r, err):
    """A lower bound of the exact value ``r + err`` (``err``: the rounding error of ``r``, NaN
    where it is unknown: then one ulp down); an overflow to ``+inf`` (the exact value is finite,
    above the largest double) becomes the largest double."""
    return np.where(~(err >= 0) | (r == _INF), np.nextafter(r, -_INF), r)


def _up(r, err):
    """An upper bound (mirror of :func:`_down`: an overflow to ``-inf`` becomes ``-DBL_MAX``)."""
    return np.where(~(err <= 0) | (r == -_INF), np.nextafter(r, _INF), r)


def _two_sum_err(a, b, s):
    bb = s - a
    return (a - (s - bb)) + (b - bb)


def _two_prod_err(a, b, p):
    with np.errstate(over="ignore", invalid="ignore"):
        ca_, cb = _SPLIT * a, _SPLIT * b
        ah = ca_ - (ca_ - a)
        bh = cb - (cb - b)
        al, bl = a - ah, b - bh
        err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    # Dekker's error is exact only without overflow (splitting overflows for |x| > ~1e300) and
    # underflow (|p| < 2^-968, including a nonzero product rounded to 0): there it is unknown
    # (NaN: round outward both ways); an exact zero (a zero operand) stays exact
    unknown = ~np.isfinite(err) | ((np.abs(p) < _TINY_PRODUCT) & (a != 0) & (b != 0))
    return np.where(unknown, np.nan, err)


def _fix(lo, hi):
    """NaN bounds -> the whole line (keeps the enclosure valid)."""
    bad = np.isnan(lo) | np.isnan(hi)
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def _widen(lo, hi):
    with np.errstate(invalid="ignore"):  # inf - inf: NaN, the whole line after _fix
        return lo - np.abs(lo) * _REL - _TINY, hi + np.abs(hi) * _REL + _TINY


def _prod(a, b):
    with np.errstate(invalid="ignore", over="ignore"):
        cands = []
        for x in (a[0], a[1]):
            for y in (b[0], b[1]):
                p = x * y
                p = np.where(np.isnan(p), 0.0, p)  # 0 * inf = 0 in interval arithmetic
                cands.append((p, _two_prod_err(x, y, p)))
    lo = np.min([_down(p, e) for p, e in cands], axis=0)
    hi = np.max([_up(p, e) for p, e in cands], axis=0)
    return lo, hi


def _add(a, b):
    with np.errstate(invalid="ignore", over="ignore"):
        lo, hi = a[0] + b[0], a[1] + b[1]
        lo = _down(lo, _two_sum_err(a[0], b[0], lo))
        hi = _up(hi, _two_sum_err(a[1], b[1], hi))
    return _fix(lo, hi)


def _recip(b):
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lo, hi = np.nextafter(1.0 / b[1], -_INF), np.nextafter(1.0 / b[0], _INF)
    zero = (b[0] <= 0) & (b[1] >= 0)
    return np.where(zero, -_INF, lo), np.where(zero, _INF, hi)


def _monotone(fun, a, increasing=True, domain_lo=-_INF):
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        lo, hi = fun(np.maximum(a[0], domain_lo)), fun(np.maximum(a[1], domain_lo))
    if not increasing:
        lo, hi = hi, lo
    lo, hi = _widen(lo, hi)
    bad = a[1] < domain_lo
    return _fix(np.where(bad, np.nan, lo), np.where(bad, np.nan, hi))


def _bool(true, false):
    return np.where(true, 1.0, 0.0), np.where(false, 0.0, 1.0)


def _nonzero(x):
    """``(certainly, possibly)``: whether ``x != 0`` (CasADi's truth of a logic operand) on the box."""
    return (x[0] > 0) | (x[1] < 0), (x[0] != 0) | (x[1] != 0)


class Interval:
    """Interval arithmetic for :meth:`Tape.run` (values ``(lo, hi)`` arrays of one shape)."""

    def __init__(self, n: int):
        self.n = n

    def const(self, c):
        v = np.full(self.n, float(c))
        return v, v

    def apply(self, op, *a):
        name = OPS[op]
        x = a[0]
        if name == "add":
            return _add(x, a[1])
        if name == "sub":
            return _add(x, (-a[1][1], -a[1][0]))
        if name == "neg":
            return -x[1], -x[0]
        if name == "twice":
            with np.errstate(over="ignore"):
                return _fix(_down(2 * x[0], 0.0), _up(2 * x[1], 0.0))  # exact but for an overflow
        if name == "mul":
            return _fix(*_prod(x, a[1]))
        if name == "sq":
            lo, hi = _prod(x, x)
            straddle = (x[0] < 0) & (x[1] > 0)
            return _fix(np.where(straddle, 0.0, np.maximum(lo, 0.0)), hi)
        if name == "inv":
            return _recip(x)
        if name == "div":
            return _fix(*_prod(x, _recip(a[1])))
        if name in ("pow", "constpow"):
            return self._pow(x, a[1])
        if name == "sqrt":
            with np.errstate(invalid="ignore"):
                lo, hi = np.sqrt(np.maximum(x[0], 0.0)), np.sqrt(x[1])
            return _fix(np.maximum(np.nextafter(lo, -_INF), 0.0), np.nextafter(hi, _INF))
        if name == "exp":
            lo, hi = _monotone(np.exp, x)
            return np.maximum(lo, 0.0), hi
        if name == "log":
            return _monotone(np.log, x, domain_lo=0.0)
        if name in ("atan", "tanh"):
            return _monotone(getattr(np, name), x)
        if name == "fabs":
            straddle = (x[0] < 0) & (x[1] > 0)
            lo = np.where(straddle, 0.0, np.minimum(np.abs(x[0]), np.abs(x[1])))
            return lo, np.maximum(np.abs(x[0]), np.abs(x[1]))
        if name == "sign":
            return np.sign(x[0]), np.sign(x[1])
        if name == "fmin":
            return np.minimum(x[0], a[1][0]), np.minimum(x[1], a[1][1])
        if name == "fmax":
            return np.maximum(x[0], a[1][0]), np.maximum(x[1], a[1][1])
        if name == "lt":
            return _bool(x[1] < a[1][0], x[0] >= a[1][1])
        if name == "le":
            return _bool(x[1] <= a[1][0], x[0] > a[1][1])
        if name in ("eq", "ne"):
            point = (x[0] == x[1]) & (a[1][0] == a[1][1]) & (x[0] == a[1][0])
            apart = (x[1] < a[1][0]) | (a[1][1] < x[0])
            return _bool(point, apart) if name == "eq" else _bool(apart, point)
        if name in ("not", "and", "or"):  # operands are true where nonzero (for 0/1 ones: 1 - x, min, max)
            xs, xp = _nonzero(x)
            if name == "not":
                return _bool(~xp, xs)
            ys, yp = _nonzero(a[1])
            return _bool(xs & ys, ~(xp & yp)) if name == "and" else _bool(xs | ys, ~(xp | yp))
        if name == "if_else_zero":
            y = a[1]
            on, possible = _nonzero(x)
            off = ~possible
            lo = np.where(on, y[0], np.where(off, 0.0, np.minimum(y[0], 0.0)))
            hi = np.where(on, y[1], np.where(off, 0.0, np.maximum(y[1], 0.0)))
            return lo, hi
        raise UnsupportedOp(f"interval arithmetic: no rule for CasADi operation {name!r}")

    def _pow(self, x, c):
        point = np.all(c[0] == c[1]) and np.all(c[0] == c[0][0])
        k = float(c[0][0]) if point else None
        if k is not None and k == int(k) and abs(k) <= 64:
            n = int(abs(k))
            r = self.const(1.0)
            for _ in range(n):
                r = _prod(r, x)
            if n % 2 == 0 and n > 0:
                straddle = (x[0] < 0) & (x[1] > 0)
                r = (np.where(straddle, 0.0, np.maximum(r[0], 0.0)), r[1])
            return _fix(*(_recip(r) if k < 0 else r))
        # x^y = exp(y ln x) for x >= 0: bilinear in (y, ln x), so extreme at the corners
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            xl, xh = np.maximum(x[0], 0.0), np.maximum(x[1], 0.0)
            corners = [np.power(a, b) for a in (xl, xh) for b in (c[0], c[1])]
        lo, hi = _widen(np.min(corners, axis=0), np.max(corners, axis=0))
        return _fix(np.where(x[1] < 0, np.nan, np.maximum(lo, 0.0)), np.where(x[1] < 0, np.nan, hi))


def evaluate(tape: Tape, lo: list, hi: list) -> list:
    """Enclosures of every output nonzero over boxes ``[lo[i], hi[i]]`` per input nonzero.

    ``lo[i]``, ``hi[i]``: arrays of shape (nnz_in(i), n_boxes).  Returns ``[(lo, hi)]`` per
    output nonzero (outputs concatenated)."""
    n = lo[0].shape[1]
    ins = [[(lo[i][j], hi[i][j]) for j in range(tape.n_in[i])] for i in range(len(tape.n_in))]
    return [v for out in tape.run(ins, Interval(n)) for v in out]
