"""Reference trajectories: the thesis's (chapter 6) and the user's, as symbolic functions of time.

Each reference is one CasADi Function ``t -> [x_d, x_d', x_d'', x_d''']`` (m, m/s, m/s^2, m/s^3):
every law needs up to the third derivative (SMC (5.32), cascade's ``P_d'``, backstepping's
``alpha2'`` and DAB-SMC's (5.131)-(5.133) all contain ``x_d'''``).  Analytic references are
differentiated symbolically by CasADi (never by finite differences), so controllers get exact
derivatives at every sample.

Ramp erratum.  The printed transition polynomial (6.4)/(6.5)
``-2 s^7 + 7 s^6 - 8.4 s^5 + 3.5 s^3`` (``s = (t - tau)/2``) reaches 0.1 at ``s = 1`` but with
slope -3.5 and curvature -21 (1/s units of s): the velocity and acceleration of (6.6) jump at
every joint.  The intended polynomial is the C^3 "smoother step"
``0.1 (35 s^4 - 84 s^5 + 70 s^6 - 20 s^7)``: the last term must be ``3.5 s^4``.  With it,
position, velocity, acceleration and jerk are continuous at every joint.  ``printed=True``
rebuilds the printed version for comparison (used by the errata checks).

The user's references (SPEC §6), from :func:`load_reference` or the builders:

- ``kind = "ramp"`` (:func:`ramp_reference`): levels ``a_k`` (m) reached by smooth transitions
  starting at ``tau_k`` (s) and lasting ``smoothing`` (s):
  ``x_d = sum_k (a_k - a_{k-1}) p((t - tau_k)/smoothing)/0.1`` with ``a_{-1} = 0`` and ``p`` the
  corrected (6.4) above, i.e. (6.5)-(6.6) with the thesis's 2 s replaced by ``smoothing``.  The
  shipped ``ramp`` is this with levels 0.1, 0.05, 0.025, 0.0125, 0 m at 0, 4, 8, 12, 16 s and
  2 s transitions (the same expression, bit for bit).  ``amplitude`` alone scales those levels
  so that the first is ``amplitude``.  Transitions may not overlap, so each is monotone and the
  extremes are exactly the extreme levels (0 included: the reference starts at 0).
- ``kind = "sine"`` / ``"dsine"`` (:func:`sine_reference`): ``x_d = offset + amplitude
  sin(2 pi frequency t) e^(-decay t)`` as (6.3); ``frequency`` defaults to (6.3)'s 0.5 rad/s
  (0.0796 Hz), ``offset`` to 0, ``decay`` (dsine only) to 0.16 1/s.  Extremes, exactly: the
  stationary points satisfy ``tan(w t) = w/decay``, ``t_k = (atan2(w, decay) + k pi)/w``, with
  values ``offset + (-1)^k amplitude w/sqrt(w^2 + decay^2) e^(-decay t_k)`` of decreasing
  magnitude, so ``k = 0, 1`` and the limit ``offset`` bound the whole trajectory.
- ``REF.csv`` (:func:`samples_reference`): columns ``t, x_d`` (``t [s]``, ``x_d [m]`` allowed),
  ``t`` from 0, strictly increasing, at least 6 rows.  Made C^4-smooth by the quintic B-spline
  interpolating every row (``scipy.interpolate.make_interp_spline``, ``k = 5``, not-a-knot end
  conditions): it passes through the given points, and ``x_d'''`` is C^1, so every law's
  derivative exists and is continuous.  The spline and its first three derivative splines become
  CasADi ``Function.bspline`` nodes (de Boor evaluation with a binary knot search, ``O(log n)``
  per sample), wrapped in one Function with ``never_inline`` so that the SX closed loop calls it
  as a node and the generated C contains it (heap-free).  A spline interpolates what it is given:
  a coarsely sampled corner (a trapezoid's vertices) rings and has large ``x_d'''``; give a
  smooth curve, densely sampled.  The reference is defined on ``[0, t_N]`` only
  (:attr:`Reference.end`); a run may not last longer (:meth:`Reference.check_horizon`).
  Extremes: the spline at both ends and at the real roots of its derivative (a quartic spline,
  ``PPoly.roots``), exact to rounding.

:func:`check_within_stroke` refuses a reference that leaves ``+-(L/2 - margin)`` of a plant's
stroke, the shipped ones included (the thesis ramp's 0.1 m plateau is the end stop of a 200 mm
cylinder).

References
----------
Thesis (6.3)-(6.6); SPEC §2 "References", §6 "References".
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ._columns import read_time_table
from ._toml import finite_real, read_toml

__all__ = ["Reference", "REFERENCES", "reference", "transition", "RAMP_STEPS", "TrajectoryError", "ramp_reference",
           "sine_reference", "samples_reference", "load_reference", "check_within_stroke", "STROKE_MARGIN"]

RAMP_STEPS = ((0.0, 0.1), (4.0, -0.05), (8.0, -0.025), (12.0, -0.0125), (16.0, -0.0125))
"""``(start time tau_k in s, height change in m)`` of each transition of (6.6)."""

STROKE_MARGIN = 0.05
"""Default margin of :func:`check_within_stroke`, a fraction of the stroke ``L``.  The end stops
(:mod:`pneucas.plant.piston`) act from ``+-L/2`` on, so a reference inside ``+-L/2`` is reachable;
the margin is room for the tracking error: 5 % of ``L`` is 25 mm on the thesis's 500 mm stroke
(both shipped references, extremes 100 and 127 mm, are accepted) and 10 mm on a 200 mm stroke.
It guards the reference, not the controller: it covers a tuned loop (the shipped DAB-SMC set on
the thesis ramp errs by 0.64 mm at most over 6 s) but not a poor one (Table 6.3's SMC with model
compensation errs by 58 mm on the same ramp)."""

THESIS_OMEGA, THESIS_DECAY, THESIS_AMPLITUDE = 0.5, 0.16, 0.2
"""(6.3): ``x_d = 0.2 sin(0.5 t) e^(-0.16 t)``: rad/s, 1/s, m."""


class TrajectoryError(ValueError):
    """An unusable reference (unknown name, bad file or value, leaves the stroke); one line."""


def transition(s, printed: bool = False):
    """Transition polynomial of (6.4) on ``s in [0, 1]`` rising from 0 to 0.1 (clipped outside)."""
    s = ca.fmin(ca.fmax(s, 0.0), 1.0)
    last = 3.5 * s**3 if printed else 3.5 * s**4  # the printed typo: s^3 for s^4
    return -2 * s**7 + 7 * s**6 - 8.4 * s**5 + last


def _ramp(t, steps=RAMP_STEPS, smoothing=2.0, printed=False):
    # (6.5)/(6.6): x_d = sum_k L_k p((t - tau_k)/T) / 0.1, each transition lasting T (2 s in (6.6)).
    # The first segment of (6.6) is the bare polynomial (height 0.1), the others scale it by
    # -0.5, -0.25, -0.125, -0.125 (heights -0.05, -0.025, -0.0125, -0.0125).
    return sum(height / 0.1 * transition((t - tau) / smoothing, printed) for tau, height in steps)


def _sine(t, amplitude, omega, decay, offset):
    # (6.3) with its numbers as parameters; the shipped dsine is (0.2, 0.5, 0.16, 0) (CasADi drops
    # the + 0 and, for decay = 0, the factor e^0 = 1: the expression is the printed one)
    return offset + amplitude * ca.sin(omega * t) * ca.exp(-decay * t)


def _sine_extremes(amplitude, omega, decay, offset):
    """(min, max) of :func:`_sine` over ``t >= 0`` (module docstring)."""
    phase = math.atan2(omega, decay)
    peak = amplitude * omega / math.hypot(omega, decay)
    y = [peak * math.exp(-decay * phase / omega), -peak * math.exp(-decay * (phase + math.pi) / omega)]
    return offset + min(0.0, *y), offset + max(0.0, *y)


def _ramp_extremes(steps):
    levels = np.cumsum([0.0] + [h for _, h in steps])
    return float(levels.min()), float(levels.max())


@dataclass(frozen=True)
class Reference:
    """A reference trajectory: ``function(t) -> [x_d, x_d', x_d'', x_d''']`` (m, m/s, m/s^2, m/s^3).

    Equal and hashed by ``name`` and ``key`` (what defines it), so two loads of the same file are
    one closed loop in the caches of :func:`pneucas.closedloop.build_closed_loop`.

    Attributes
    ----------
    name : identifier (letters, digits, ``_``): names generated Functions and C symbols.
    function : ``t -> xd`` (4 x 1).
    label : a description for people (``str(ref)`` is the name).
    key : the numbers that define it (a digest for sampled references).
    extremes : ``(min, max)`` of ``x_d`` over every time it is defined at, m.
    end : last time at which it is defined, s (``None``: all ``t >= 0``).
    """

    name: str
    function: ca.Function = field(compare=False)
    label: str = field(default="", compare=False)
    key: tuple = ()
    extremes: tuple = field(default=(0.0, 0.0), compare=False)
    end: float | None = field(default=None, compare=False)

    def __str__(self) -> str:  # the name, so that f"{config['trajectory']}" stays an identifier
        return self.name

    def expressions(self, t):
        """``[x_d, x_d', x_d'', x_d''']`` as expressions of a symbol (or numbers) ``t``."""
        return ca.vertsplit(self.function(t))

    def __call__(self, t) -> np.ndarray:
        """Evaluate at times ``t`` (scalar or 1-D array): array of shape ``(4, len(t))``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.array(self.function.map(t.size)(t.reshape(1, -1)))

    def check_horizon(self, duration: float) -> None:
        """Raise :class:`TrajectoryError` if a run of ``duration`` s outlasts the reference."""
        if self.end is not None and duration > self.end * (1 + 1e-12):
            raise TrajectoryError(f"duration: {duration!r} s is longer than the reference {self.name} "
                                  f"(defined up to t = {self.end!r} s)")


def _symbolic(name: str, x_d) -> ca.Function:
    """``t -> [x_d, x_d', x_d'', x_d''']`` with the derivatives taken by CasADi; ``x_d(t)`` an SX builder."""
    t = ca.SX.sym("t")
    derivs = [x_d(t)]
    for _ in range(3):
        derivs.append(ca.jacobian(derivs[-1], t))
    return ca.Function(f"ref_{name}", [t], [ca.vertcat(*derivs)], ["t"], ["xd"])


_SHIPPED = {
    "ramp": (_ramp, _ramp_extremes(RAMP_STEPS), "the ramp (6.6), corrected"),
    "dsine": (functools.partial(_sine, amplitude=THESIS_AMPLITUDE, omega=THESIS_OMEGA, decay=THESIS_DECAY, offset=0.0),
              _sine_extremes(THESIS_AMPLITUDE, THESIS_OMEGA, THESIS_DECAY, 0.0), "the decreasing sine (6.3)"),
    "ramp_printed": (functools.partial(_ramp, printed=True), None, "the ramp (6.6) as printed"),
}


@functools.cache
def _shipped(name: str) -> Reference:
    if name not in _SHIPPED:
        raise TrajectoryError(f"trajectory: unknown reference {name!r}; expected one of {', '.join(REFERENCES)} "
                              f"or a REF.toml / REF.csv file")
    build, extremes, label = _SHIPPED[name]
    if extremes is None:  # the printed ramp overshoots: sample it densely (it is only an errata exhibit)
        extremes = _sampled_extremes(build, 20.0)
    return Reference(name, _symbolic(name, build), label, ("shipped", name), extremes)


def _sampled_extremes(build, end):
    t = ca.SX.sym("t")
    f = ca.Function("x", [t], [build(t)])
    x = np.asarray(f.map(20001)(np.linspace(0.0, end, 20001).reshape(1, -1))).ravel()
    return float(x.min()), float(x.max())


def reference(trajectory) -> Reference:
    """The reference ``trajectory``: a :class:`Reference` (returned as is) or a shipped name
    ("ramp" (6.6) corrected, "dsine" (6.3); "ramp_printed" is the printed (6.6))."""
    if isinstance(trajectory, Reference):
        return trajectory
    if not isinstance(trajectory, str):
        raise TrajectoryError(f"trajectory: expected a reference name or a Reference, got "
                              f"{type(trajectory).__name__} {trajectory!r}")
    return _shipped(trajectory)


# -- the user's references -------------------------------------------------------------------------

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _identifier(name: str) -> str:
    """``name`` made a C identifier that CasADi takes in Function names (``ref_<name>``): other
    characters become ``_``, runs of ``_`` one, no ``_`` at either end; a leading digit gets ``r``."""
    out = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", name)).strip("_") or "ref"
    return out if _NAME.match(out) else "r" + out


def ramp_reference(amplitudes, times, smoothing: float, name: str = "ramp_user") -> Reference:
    """Levels ``amplitudes`` (m), each reached by a transition of ``smoothing`` s starting at
    ``times`` (s): (6.5)-(6.6) generalized (module docstring).

    Raises
    ------
    TrajectoryError
        Lists of different lengths or empty, a value not finite, ``times`` negative, not increasing
        or closer than ``smoothing`` (overlapping transitions), ``smoothing <= 0``.
    """
    amplitudes, times = ([finite_real(f"{key}[{i}]", a, TrajectoryError) for i, a in enumerate(_list(key, values))]
                         for key, values in (("amplitudes", amplitudes), ("times", times)))
    smoothing = finite_real("smoothing", smoothing, TrajectoryError)
    if len(times) != len(amplitudes):
        raise TrajectoryError(f"times: {len(times)} start times for {len(amplitudes)} amplitudes (one per transition)")
    if smoothing <= 0:
        raise TrajectoryError(f"smoothing: must be > 0 s (each transition's duration), got {smoothing!r}")
    if times[0] < 0:
        raise TrajectoryError(f"times[0]: must be >= 0 s, got {times[0]!r}")
    for i in range(1, len(times)):
        if times[i] < times[i - 1] + smoothing:
            raise TrajectoryError(f"times[{i}]: {times[i]!r} s starts before the transition at {times[i - 1]!r} s "
                                  f"has ended (smoothing {smoothing!r} s); transitions may not overlap")
    steps = tuple(zip(times, np.diff([0.0] + amplitudes).tolist()))
    name = _identifier(name)
    label = (f"{name}: ramp to {', '.join(f'{a:g}' for a in amplitudes)} m at {', '.join(f'{t:g}' for t in times)} s, "
             f"{smoothing:g} s transitions")
    return Reference(name, _symbolic(name, functools.partial(_ramp, steps=steps, smoothing=smoothing)), label,
                     ("ramp", steps, smoothing), _ramp_extremes(steps))


def sine_reference(amplitude: float, frequency: float = THESIS_OMEGA / (2 * math.pi), offset: float = 0.0,
                   decay: float = 0.0, name: str = "sine_user") -> Reference:
    """``x_d = offset + amplitude sin(2 pi frequency t) e^(-decay t)`` (m; Hz, 1/s), (6.3) generalized.

    Raises
    ------
    TrajectoryError
        A value not finite, ``frequency <= 0``, ``decay < 0``.
    """
    amplitude = finite_real("amplitude", amplitude, TrajectoryError)
    frequency = finite_real("frequency", frequency, TrajectoryError)
    offset = finite_real("offset", offset, TrajectoryError)
    decay = finite_real("decay", decay, TrajectoryError)
    if frequency <= 0:
        raise TrajectoryError(f"frequency: must be > 0 Hz, got {frequency!r}")
    if decay < 0:
        raise TrajectoryError(f"decay: must be >= 0 1/s (a growing sine leaves any stroke), got {decay!r}")
    omega = 2 * math.pi * frequency
    name = _identifier(name)
    label = (f"{name}: {offset:g} + {amplitude:g} sin(2 pi {frequency:g} t)" + (f" e^(-{decay:g} t)" if decay else "")
             + " m")
    return Reference(name, _symbolic(name, functools.partial(_sine, amplitude=amplitude, omega=omega, decay=decay,
                                                           offset=offset)),
                     label, ("sine", amplitude, omega, decay, offset), _sine_extremes(amplitude, omega, decay, offset))


SPLINE_DEGREE = 5
"""Degree of the spline through a ``REF.csv``: C^4, so ``x_d'''`` is continuously differentiable."""


def samples_reference(t, x_d, name: str = "samples") -> Reference:
    """The quintic interpolating spline through ``(t_i, x_d_i)`` (s, m) (module docstring).

    Raises
    ------
    TrajectoryError
        Fewer than 6 samples, shapes that differ, a value not finite, ``t`` not starting at 0 or
        not strictly increasing.
    """
    from scipy.interpolate import PPoly, make_interp_spline

    t, x_d = np.asarray(t, dtype=float), np.asarray(x_d, dtype=float)
    if t.ndim != 1 or t.shape != x_d.shape:
        raise TrajectoryError(f"x_d: expected as many samples as t ({t.shape}), got {x_d.shape}")
    if t.size < SPLINE_DEGREE + 1:
        raise TrajectoryError(f"t: {t.size} samples, a quintic spline needs at least {SPLINE_DEGREE + 1}")
    if not (np.isfinite(t).all() and np.isfinite(x_d).all()):
        raise TrajectoryError("t, x_d: every sample must be finite")
    if t[0] != 0 or np.any(np.diff(t) <= 0):
        raise TrajectoryError("t: must start at 0 and increase strictly")
    spline = make_interp_spline(t, x_d, k=SPLINE_DEGREE)
    tm = ca.MX.sym("t")
    # CasADi's B-spline is 0 outside its knots: t is clamped to [0, t_N] so no stray sample reads 0
    clamped = ca.fmin(ca.fmax(tm, 0.0), float(t[-1]))
    rows = []
    for k in range(4):
        d = spline.derivative(k) if k else spline
        degree = SPLINE_DEGREE - k
        rows.append(ca.Function.bspline(f"b{k}", [d.t.tolist()], d.c[:d.t.size - degree - 1].tolist(), [degree], 1,
                                        {"lookup_mode": ["binary"]})(clamped))
    name = _identifier(name)
    function = ca.Function(f"ref_{name}", [tm], [ca.vertcat(*rows)], ["t"], ["xd"], {"never_inline": True})
    pp = PPoly.from_spline(spline.derivative())
    stationary = pp.roots(extrapolate=False)
    candidates = np.concatenate([x_d[[0, -1]], spline(stationary[np.isfinite(stationary)])])
    digest = hashlib.sha256(np.concatenate([t, x_d]).tobytes()).hexdigest()
    label = f"{name}: quintic spline through {t.size} samples, 0 to {t[-1]:g} s"
    return Reference(name, function, label, ("samples", digest), (float(candidates.min()), float(candidates.max())),
                     float(t[-1]))


def _list(where, value):
    if not isinstance(value, (list, tuple)) or not value:
        raise TrajectoryError(f"{where}: must be a non-empty list of numbers, got {value!r}")
    return list(value)


_KINDS = {"ramp": {"amplitudes", "times", "smoothing", "amplitude"},
          "sine": {"amplitude", "frequency", "offset"},
          "dsine": {"amplitude", "frequency", "offset", "decay"}}


def load_reference(path: str | Path) -> Reference:
    """A reference from ``REF.toml`` (``kind`` and its keys) or ``REF.csv`` (``t, x_d``); see the module
    docstring.  Its name is the file's stem (made an identifier).

    Raises
    ------
    TrajectoryError
        Unreadable file, unknown kind or key, a missing or bad value (one line naming the file and
        the key or row).
    """
    path = Path(path)
    name = _identifier(path.stem)
    try:
        if path.suffix.lower() == ".csv":
            table = read_time_table(path, "reference", {"t": "s", "x_d": "m"}, SPLINE_DEGREE + 1, TrajectoryError)
            return samples_reference(table["t"], table["x_d"], name)
        if path.suffix.lower() != ".toml":
            raise TrajectoryError(f"{path}: a reference file is REF.toml or REF.csv, got "
                                  f"{path.suffix or 'no suffix'!r}")
        data = read_toml(path, "reference file", TrajectoryError)
        kind = data.get("kind")
        if kind not in _KINDS:
            raise TrajectoryError(f"kind: must be one of {', '.join(_KINDS)}, got {kind!r}")
        unknown = sorted(set(data) - _KINDS[kind] - {"kind"})
        if unknown:
            raise TrajectoryError(f"unknown key(s) {', '.join(unknown)} for kind = {kind!r} "
                                  f"(expected {', '.join(sorted(_KINDS[kind]))})")
        if kind == "ramp":
            return _ramp_from_table(data, name)
        if "amplitude" not in data:
            raise TrajectoryError(f"amplitude: missing (m, required for kind = {kind!r})")
        decay = data.get("decay", THESIS_DECAY if kind == "dsine" else 0.0)
        return sine_reference(data["amplitude"], data.get("frequency", THESIS_OMEGA / (2 * math.pi)),
                              data.get("offset", 0.0), decay, name)
    except TrajectoryError as exc:
        message = str(exc)
        raise TrajectoryError(message if message.startswith(str(path)) else f"{path}: {message}") from None


def _ramp_from_table(data: dict, name: str) -> Reference:
    if "amplitude" in data:
        other = sorted({"amplitudes", "times", "smoothing"} & set(data))
        if other:
            raise TrajectoryError(f"amplitude: scales the thesis ramp (6.6) alone; remove {', '.join(other)} "
                                  f"or give amplitudes, times and smoothing instead")
        a = finite_real("amplitude", data["amplitude"], TrajectoryError)
        levels = np.cumsum([h for _, h in RAMP_STEPS]) * (a / RAMP_STEPS[0][1])
        return ramp_reference(levels.tolist(), [tau for tau, _ in RAMP_STEPS], 2.0, name)
    missing = [k for k in ("amplitudes", "times", "smoothing") if k not in data]
    if missing:
        raise TrajectoryError(f"{', '.join(missing)}: missing (kind = 'ramp' takes amplitudes, times and smoothing, "
                              f"or amplitude alone)")
    return ramp_reference(data["amplitudes"], data["times"], data["smoothing"], name)


def check_within_stroke(trajectory, params, margin: float | None = None) -> None:
    """Raise :class:`TrajectoryError` if the reference leaves ``+-(L/2 - margin)`` of ``params``' stroke.

    ``margin`` in m (default :data:`STROKE_MARGIN` of ``L``).  The reference's exact extremes
    (:attr:`Reference.extremes`) are compared, over its whole time range.
    """
    ref = reference(trajectory)
    margin = STROKE_MARGIN * params.L if margin is None else finite_real("margin", margin, TrajectoryError)
    if not 0 <= margin < params.L / 2:
        raise TrajectoryError(f"margin: must lie in [0, L/2 = {params.L / 2!r}) m, got {margin!r}")
    limit = params.L / 2 - margin
    lo, hi = ref.extremes
    worst = hi if abs(hi) >= abs(lo) else lo
    if abs(worst) > limit:
        share = f" = {margin / params.L:.0%} of L" if margin == STROKE_MARGIN * params.L else ""
        raise TrajectoryError(f"trajectory {ref.name}: x_d reaches {worst:.6g} m, outside +-(L/2 - margin) = "
                              f"+-{limit:.6g} m of this plant's stroke (L = {params.L:g} m, margin {margin:.6g} m"
                              f"{share}); "
                              f"scaled by {limit / abs(worst):.4g} or less it fits (REF.toml amplitude)")


REFERENCES = ("ramp", "dsine")
