"""Simulation results: one frozen object with named, unit-documented columns."""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._outputs import temporary_path

__all__ = ["SimResult", "SimulationError", "atomic_write", "measured"]


class SimulationError(RuntimeError):
    """The integration left the physical domain (NaN, infinity, non-positive pressure)."""


@dataclass(frozen=True)
class SimResult:
    """A simulated run sampled at every step, ``t = 0, dt, ..., duration``.

    Columns are reached by name as attributes or items (``res.P1``, ``res["x_p"]``); a
    mistyped name raises with a suggestion.  ``t`` is in s; ``units[name]`` gives each
    column's SI unit.

    Attributes
    ----------
    t : (n+1,) sample times, s.
    columns : column names in CSV order (``t`` excluded).
    data : (n+1, len(columns)) values.
    units : name -> unit.
    info : description of the run (scenario, friction model, dt, ...).
    """

    t: np.ndarray
    columns: tuple[str, ...]
    data: np.ndarray
    units: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.data.shape != (self.t.size, len(self.columns)):
            raise ValueError(f"data: expected shape {(self.t.size, len(self.columns))}, got {self.data.shape}")

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            close = difflib.get_close_matches(name, self.columns, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise KeyError(f"no column {name!r}{hint} (columns: {', '.join(self.columns)})") from None

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("__") or name in ("t", "columns", "data", "units", "info"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(exc.args[0]) from None

    def to_csv(self, path: str | Path) -> None:
        """Write ``t`` and every column, 17 significant digits, atomically (no partial file)."""
        table = np.column_stack([self.t, self.data]) + 0.0  # + 0.0 turns -0 into 0
        atomic_write(path, lambda f: np.savetxt(f, table, delimiter=",", fmt="%.17g",
                                                       header=",".join(("t",) + self.columns), comments=""))


def atomic_write(path: str | Path, write, mode: str = "w") -> None:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it into place,
    so a failure never leaves a partial output file.  The file gets the mode ``open()`` would
    give (0666 minus the umask)."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, mode) as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def measured(res: SimResult, sensors) -> SimResult:
    """What the rig ``sensors`` (:class:`pneucas.sensors.Sensors`) measures during the run ``res``
    (open or closed loop): ``--record measured`` (SPEC §6).

    Columns ``u, x_p`` and, when the rig has pressure transducers (``pressure = "measured"``),
    ``P1, P2``: the layout :func:`pneucas.identify.data.load_experiment` reads (velocity is not
    measured on a rig, so there is no ``v_p``).  One row per controller sample ``t = 0, K dt, ...``
    (``K = sample_time/dt``): ``u`` is the command at the valve, held over the sample;
    ``x_p`` the encoder's reading ``quantize(x_p + n_x)``; ``P_i + n_P`` the transducers'.  The
    noise is the rig's, :meth:`~pneucas.sensors.Sensors.noise` for the run's ``t.size`` steps from
    the rig's seed: for a closed loop run on ``sensors`` these are the very readings its controller
    sampled.  In open loop with ``sine``/``dsine`` the input varies within a step while
    identification holds it: replay a recorded command (``U.csv``) for an exact record.

    Raises
    ------
    ValueError
        ``res`` lacks a plant column, or the rig's sample time is not a multiple of the run's step.
    """
    dt = float(res.info.get("dt", res.t[1] - res.t[0]))
    K = sensors.ratio(dt)
    noise = dict(zip(sensors.noise_channels(), sensors.noise(res.t.size)))
    rows = slice(0, None, K)
    x_p = res["x_p"] + noise["x_p"] if "x_p" in noise else res["x_p"]
    columns = {"u": res["u"], "x_p": sensors.quantize(x_p)}
    if sensors.pressure == "measured":
        columns |= {name: res[name] + noise[name] if name in noise else res[name] for name in ("P1", "P2")}
    data = np.column_stack([c[rows] for c in columns.values()])
    info = res.info | {"record": "measured", "rig": sensors.label, "dt": K * dt}
    return SimResult(res.t[rows], tuple(columns), data, {c: res.units.get(c, "") for c in columns}, info)

