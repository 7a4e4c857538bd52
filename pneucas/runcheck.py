"""Say what happened in a run: tracking, saturation, end-stop contact, divergence.

:func:`judge` reads a :class:`pneucas.result.SimResult` (closed loop; an open-loop run has no
error and is judged on the rest) against the plant's parameters and returns a
:class:`RunCheck`: the numbers and one summary line, e.g.::

    RMS e 0.123 mm, max |e| 0.456 mm (after 1 s), saturated 0.0 %, end stop 0.00 s

followed by ``, DIVERGED (<reason>)`` when the run diverged.

Measures (``settle`` s, default 1 s, as the tuning report's errors "after 1 s"; a run of
``settle`` or less is judged on all its samples):

- RMS and max ``|e|`` over the samples with ``t >= settle``, m;
- saturation: the fraction of *all* samples with ``|u| >= u_max`` (the valve's limit, to a
  relative 1e-9: the limited command equals ``u_max`` up to rounding);
- end stop: the time with ``|x_p| >= L/2``, s (the contact law of
  :mod:`pneucas.plant.piston` acts beyond ``+-L/2``): the number of such samples times the
  sample step, over the whole run.

Diverged, precisely.  The error alone cannot show a run away: the end stops bound ``|x_p|`` by
about ``L/2``, so ``|e| <= L/2 + max |x_d|`` whatever the loop does (on the issue's small
cylinder the diverged DAB-SMC runs have *smaller* RMS e in the last quarter than in the third:
the reference moved, not the loop).  What grows without bound is inside the controller, and it
shows in two places, each checked:

1. an estimate beyond a physical bound: the friction estimate ``F_f_hat`` (N) of a
   compensated loop exceeds the largest force the cylinder can exert,
   ``F_max = (P_s - P_atm) max(A1, A2)`` (the force ``A1 P1 - A2 P2 - P_atm (A1 - A2)`` of
   SPEC §6 with the pressures in ``[P_atm, P_s]``).  A friction that large would hold the
   piston at every command, so no loop that moves the piston estimates it.  Canonical
   cylinder: ``F_max = 432.5 N``; the shipped sets' estimates stay below 77 N on both
   references (5.6x margin); on the issue's small cylinder both shipped DAB-SMC sets reach
   2e8-2e12 N;
2. a command run away to the limit: ``|u| >= u_max`` in at least :data:`SATURATED_FRACTION`
   of the samples of the last quarter of the judged part (``t >= settle``): the valve is held
   fully open (or switched between its limits) and the loop has no authority left to act on
   an error.  Every shipped set on the canonical cylinder has 0.0 % there.

and, trivially, 3. a value that is not finite (NaN or infinity) in any column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Params
from .result import SimResult

__all__ = ["RunCheck", "judge", "largest_force", "SATURATED_FRACTION", "LIMIT_TOLERANCE"]

SATURATED_FRACTION = 0.9
"""Share of the last quarter's samples at ``+-u_max`` from which a run is judged diverged."""

LIMIT_TOLERANCE = 1e-9
"""``|u| >= u_max (1 - LIMIT_TOLERANCE)`` counts as at the limit (as :func:`pneucas.tuning.report.metrics`)."""


@dataclass(frozen=True)
class RunCheck:
    """What happened in one run (see the module docstring).

    ``rms_e``/``max_e``: m, after ``settle`` s (None for a run without an error column);
    ``saturated``: fraction of the samples at ``+-u_max``; ``end_stop``: s with
    ``|x_p| >= L/2``; ``diverged``: the reason, "" if the run did not diverge;
    ``settle``: s, the start of the judged errors.
    """

    rms_e: float | None
    max_e: float | None
    saturated: float
    end_stop: float
    diverged: str
    settle: float

    @property
    def ok(self) -> bool:
        """Neither diverged nor on an end stop (what a tuned set must be on every run)."""
        return not self.diverged and self.end_stop == 0

    def summary(self) -> str:
        """One line: the numbers and, if so, ``DIVERGED (<reason>)``."""
        parts = [] if self.rms_e is None else [
            f"RMS e {self.rms_e * 1e3:.3f} mm, max |e| {self.max_e * 1e3:.3f} mm (after {self.settle:g} s)"]
        parts += [f"saturated {self.saturated * 100:.1f} %", f"end stop {self.end_stop:.2f} s"]
        if self.diverged:
            parts.append(f"DIVERGED ({self.diverged})")
        return ", ".join(parts)


def largest_force(params: Params) -> float:
    """``(P_s - P_atm) max(A1, A2)``, N: the largest piston force with both pressures in
    ``[P_atm, P_s]`` (the bound of divergence check 1)."""
    return (params.P_s - params.P_atm) * max(params.A1, params.A2)


def judge(result: SimResult, params: Params, settle: float = 1.0) -> RunCheck:
    """Judge ``result`` against the plant ``params`` (stroke ``L``, limit ``u_max``, the
    force bound); ``settle`` s: errors and the last quarter are taken from there on.

    Raises ``ValueError`` if ``settle`` is negative or not finite, or ``result`` has no ``u``
    or ``x_p`` column.
    """
    if not (np.isfinite(settle) and settle >= 0):
        raise ValueError(f"settle: expected a time >= 0 in s, got {settle!r}")
    for name in ("u", "x_p"):
        if name not in result.columns:
            raise ValueError(f"result: no column {name!r} to judge (columns: {', '.join(result.columns)})")
    t, u = result.t, result["u"]
    late = t >= settle if t[-1] > settle else np.ones(t.size, dtype=bool)
    at_limit = np.abs(u) >= params.u_max * (1 - LIMIT_TOLERANCE)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    end_stop = float(np.count_nonzero(np.abs(result["x_p"]) >= params.L / 2)) * dt
    rms_e = max_e = None
    if "e" in result.columns:
        e = result["e"][late]
        rms_e, max_e = float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e)))
    return RunCheck(rms_e, max_e, float(np.mean(at_limit)), end_stop, _diverged(result, params, late, at_limit),
                    float(settle))


def _diverged(result: SimResult, params: Params, late: np.ndarray, at_limit: np.ndarray) -> str:
    """The reason the run diverged (the checks of the module docstring, in order), or ""."""
    bad = ~np.isfinite(result.data)
    if bad.any():
        k, i = np.argwhere(bad)[0]
        return f"{result.columns[i]} is {float(result.data[k, i])!r} at t = {result.t[k]:.6g} s"
    if "F_f_hat" in result.columns:
        F = np.abs(result["F_f_hat"])
        bound = largest_force(params)
        over = np.flatnonzero(F > bound)
        if over.size:
            return (f"|F_f_hat| exceeds the cylinder's largest force (P_s - P_atm) max(A1, A2) = {bound:.4g} N from "
                    f"t = {result.t[over[0]]:.6g} s, up to {F.max():.3g} N")
    judged = np.flatnonzero(late)
    last = judged[judged.size - judged.size // 4:] if judged.size >= 4 else judged
    share = float(np.mean(at_limit[last]))
    if share >= SATURATED_FRACTION:
        return (f"u at +-u_max = {params.u_max:g} V in {share * 100:.1f} % of the last quarter from "
                f"t = {result.t[last[0]]:.6g} s: the command ran away to the limit")
    return ""
