"""Open-loop inputs: the test inputs of §6.1 as symbolic functions of time, and recorded commands (V).

``sine`` (6.1) and ``dsine`` (6.2) are expressions of ``t``, evaluated at the RK4 stage times.

A recorded command ``U.csv`` (SPEC §6, :func:`load_input`) has columns ``t, u`` (``t [s]``,
``u [V]`` allowed; other columns ignored, so the file ``pneucas experiment`` writes and any
``pneucas simulate`` CSV are valid): ``t`` from 0, strictly increasing.  It is a zero-order hold,
as a DAC's: ``u(t) = u_j`` for ``t_j <= t < t_j+1``, and each RK4 step holds the value at its
start over all its stages — the convention of the closed loop's held command (SPEC §2) and of
the identification model (:func:`pneucas.identify.model.simulate_held`), so that replaying an
experiment file gives the states ``identify`` fits to.  Rows may be spaced unevenly but must fall
on the step grid (``t_j`` a whole multiple of ``dt``), else a step would straddle a change.  The
last row's ``u`` is only logged at ``t_N`` (in an experiment file it is 0 and "closes the
record"): a run lasts up to the last ``t`` (:attr:`HeldInput.end`), not beyond.  A ``|u|`` above
the valve's ``u_max`` is refused (:meth:`HeldInput.check`): the plant would clip it to ``u_max``
without a word, so the file was made for another valve.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ._columns import read_time_table

__all__ = ["INPUTS", "open_loop_input", "HeldInput", "InputError", "load_input", "HELD"]


def _sine(t):
    return 1.2 * ca.sin(2 * ca.pi * t)  # (6.1)


def _dsine(t):
    return 1.2 * ca.sin(2 * ca.pi * t) * ca.exp(-0.16 * t)  # (6.2)


INPUTS = {"sine": _sine, "dsine": _dsine}

HELD = "held"
"""Name of the step structure of every :class:`HeldInput` (the values are data, not structure)."""


class InputError(ValueError):
    """An unusable open-loop input (unknown name, bad file, off the step grid, beyond u_max); one line."""


def open_loop_input(name: str, t):
    """The open-loop voltage ``u(t)`` called ``name`` ("sine" (6.1) or "dsine" (6.2))."""
    if name not in INPUTS:
        raise InputError(f"input: unknown open-loop input {name!r}; expected one of {', '.join(INPUTS)} "
                         f"or a U.csv file")
    return INPUTS[name](t)


@dataclass(frozen=True, eq=False)
class HeldInput:
    """A recorded command, held from each row to the next (module docstring).

    Attributes
    ----------
    name : label (the file name).
    t : (m,) row times, s, from 0, increasing.
    u : (m,) command, V.
    """

    name: str
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)

    def __str__(self) -> str:
        return self.name

    @property
    def end(self) -> float:
        """The last row's time, s: the longest run the input describes."""
        return float(self.t[-1])

    def samples(self, dt: float, n: int) -> np.ndarray:
        """``u`` at the steps ``k dt``, ``k = 0..n`` (V): the value each step holds.

        Raises
        ------
        InputError
            A row off the step grid, or ``n dt`` beyond the last row.
        """
        steps = self.t / dt
        k = np.round(steps)
        off = np.abs(steps - k) > 1e-9 * np.maximum(steps, 1.0)
        if off.any():
            j = int(np.argmax(off))
            raise InputError(f"{self.name}: row {j + 2}: t = {float(self.t[j])!r} s is not a whole multiple of dt = "
                             f"{dt!r} s (the held input may change only at a step)")
        if n > k[-1]:
            raise InputError(f"duration: {n * dt:.9g} s is longer than the input {self.name} (last row at "
                             f"t = {self.end!r} s)")
        return self.u[np.searchsorted(k, np.arange(n + 1), side="right") - 1]

    def check(self, params) -> None:
        """Raise :class:`InputError` if ``|u|`` exceeds the valve's ``u_max`` of ``params`` anywhere."""
        beyond = np.abs(self.u) > params.u_max
        if beyond.any():
            j = int(np.argmax(beyond))
            raise InputError(f"{self.name}: row {j + 2}: u = {float(self.u[j])!r} V is beyond u_max = "
                             f"{params.u_max!r} V of this valve (the plant would clip it); the file was made for "
                             f"another valve")


def load_input(path: str | Path) -> HeldInput:
    """Read ``U.csv`` (columns ``t, u``, at least 2 rows); see the module docstring.

    Raises
    ------
    InputError
        Unreadable file, a missing column or one in another unit, a duplicate column, a cell that
        is not a finite number, ``t`` not starting at 0 or not increasing (one line naming the row).
    """
    path = Path(path)
    table = read_time_table(path, "input file", {"t": "s", "u": "V"}, 2, InputError)
    return HeldInput(path.name, table["t"], table["u"])
