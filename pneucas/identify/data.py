"""Measured experiments for identification: reading and checking ``DATA.csv``, noise levels.

``DATA.csv`` (SPEC §5): a header row, a uniform increasing time ``t`` (s), the valve command
``u`` (V) and the piston position ``x_p`` (m) are required; ``P1``, ``P2`` (Pa) and ``v_p``
(m/s) are optional; other columns are ignored, so a ``pneucas simulate`` run is valid data.
``u`` is taken as held from each sample to the next (a DAC's zero-order hold).

Noise levels.  Each measured channel is weighted by ``1/sigma``.  Unless given, ``sigma`` is
estimated from the data: the third difference of white noise of standard deviation ``s`` has
standard deviation ``sqrt(20) s``, while a signal sampled fast compared with its dynamics has
a negligible third difference, so ``s = 1.4826 median|D^3 y| / sqrt(20)`` (median: robust to
the few samples where the dynamics do show, e.g. valve steps).  A quantized channel (values on
a grid of step ``q``, the encoder) has at least the quantization noise ``q/sqrt(12)``; a
channel with no detectable noise gets the floor ``1e-9`` of its range.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Experiment", "DataError", "load_experiment", "REQUIRED", "OPTIONAL", "CHANNELS", "estimate_noise",
           "BYTES_PER_SAMPLE", "check_samples", "check_size"]

REQUIRED = ("t", "u", "x_p")
OPTIONAL = ("P1", "P2", "v_p")
CHANNELS = ("x_p", "P1", "P2", "v_p")
"""Measurable channels in the order of the residuals; state index in ``[x_v, P1, P2, v_p, x_p, z]``."""
STATE_INDEX = {"x_p": 4, "P1": 1, "P2": 2, "v_p": 3}


BYTES_PER_SAMPLE = 16e3
"""Memory per sample of an identification, bytes (the multiple-shooting NLP, its derivatives and
IPOPT's factorization grow with the samples): peak RSS of ``pneucas identify`` on records of
x_p, P1, P2 rose 11.9 kB per sample fitting two parameters and 15.4 kB fitting six (5000 and
20000 rows); rounded up.  The size check (:func:`check_samples`) compares it with the memory
budget of :func:`pneucas._memory.budget` (issue 21: 1 000 000 rows took 5.7 GB without a memory
limit and ended in ``std::bad_alloc`` under one)."""


class DataError(ValueError):
    """A data file is unusable; one line naming the file, the column and the row."""


def check_samples(n: int) -> None:
    """Refuse (:class:`DataError`, one line) an identification of ``n`` samples in all that
    would not fit in memory (:data:`BYTES_PER_SAMPLE`)."""
    from .._memory import check_fits

    check_fits("identify", n, BYTES_PER_SAMPLE, "samples", DataError)


def check_size(paths) -> None:
    """:func:`check_samples` on the data rows of the files ``paths`` (the lines after the header,
    counted without parsing, so before anything large is read); a file that cannot be read is
    left to :func:`load_experiment` to report."""
    n = 0
    for path in paths:
        lines, last = 0, b"\n"
        try:
            with open(path, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    lines, last = lines + chunk.count(b"\n"), chunk[-1:]
        except OSError:
            continue
        n += max(lines + (last != b"\n") - 1, 0)  # a last line without its newline; less the header
    check_samples(n)


@dataclass(frozen=True)
class Experiment:
    """One measured run.

    Attributes
    ----------
    name : label (the file name).
    t : (n+1,) sample times, uniform, s.
    u : (n+1,) valve command, V, held over ``[t_k, t_k+1)``.
    y : measured channel -> (n+1,) values (``x_p`` always; ``P1, P2, v_p`` if measured).
    dt : sample period, s.
    """

    name: str
    t: np.ndarray
    u: np.ndarray
    y: dict = field(repr=False)
    dt: float = 0.0

    @property
    def channels(self) -> tuple[str, ...]:
        """Measured channels, in :data:`CHANNELS` order."""
        return tuple(c for c in CHANNELS if c in self.y)

    @property
    def steps(self) -> int:
        return self.t.size - 1


def load_experiment(path: str | Path, stroke: float) -> Experiment:
    """Read and check ``path``; ``stroke`` is ``L`` (m): ``|x_p|`` must stay below ``L/2``.

    Raises
    ------
    DataError
        Unreadable file, missing column, a cell that is not a finite number, fewer than 10 rows,
        ``t`` not increasing or not uniform, a piston outside the stroke.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise DataError(f"{path}: cannot read data file ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: cannot read data file (not UTF-8 text: byte {exc.start})") from exc
    if not rows:
        raise DataError(f"{path}: empty file (expected a header row with {', '.join(REQUIRED)})")
    header = [h.strip() for h in rows[0]]
    repeated = sorted({h for h in header if h and header.count(h) > 1})
    if repeated:
        raise DataError(f"{path}: column {', '.join(map(repr, repeated))} appears more than once in the header "
                        "(which one is the data?)")
    for col in REQUIRED:
        if col not in header:
            raise DataError(f"{path}: missing column {col!r} (required: {', '.join(REQUIRED)}; optional: "
                            f"{', '.join(OPTIONAL)})")
    cols = [c for c in REQUIRED + OPTIONAL if c in header]
    idx = [header.index(c) for c in cols]
    body = rows[1:]
    if len(body) < 10:
        raise DataError(f"{path}: {len(body)} data rows, expected at least 10")
    table = np.empty((len(body), len(cols)))
    for r, row in enumerate(body):
        for j, (c, i) in enumerate(zip(cols, idx)):
            try:
                value = float(row[i])
            except (IndexError, ValueError):
                raise DataError(f"{path}: row {r + 2}, column {c}: expected a number, got "
                                f"{row[i] if i < len(row) else 'nothing'!r}") from None
            if not math.isfinite(value):
                raise DataError(f"{path}: row {r + 2}, column {c}: {value!r} is not a finite number")
            table[r, j] = value
    data = dict(zip(cols, table.T))
    t = data["t"]
    dts = np.diff(t)
    if np.any(dts <= 0):
        k = int(np.argmax(dts <= 0))
        raise DataError(f"{path}: t is not increasing at row {k + 3} (t = {float(t[k + 1])!r} after {float(t[k])!r})")
    dt = float((t[-1] - t[0]) / (t.size - 1))
    if np.max(np.abs(dts - dt)) > 1e-6 * dt:
        k = int(np.argmax(np.abs(dts - dt)))
        raise DataError(f"{path}: t is not uniform: step {float(dts[k])!r} s at row {k + 3}, mean step {dt!r} s")
    outside = np.abs(data["x_p"]) >= stroke / 2
    if outside.any():
        k = int(np.argmax(outside))
        raise DataError(f"{path}: row {k + 2}: x_p = {float(data['x_p'][k])!r} m lies outside the stroke "
                        f"+-L/2 = +-{stroke / 2!r} m")
    y = {c: data[c] for c in CHANNELS if c in data}
    return Experiment(path.name, t - t[0], data["u"], y, dt)


def estimate_noise(y: np.ndarray) -> float:
    """Standard deviation of the measurement noise of one channel (module docstring), unit of ``y``."""
    d3 = np.diff(y, 3)
    white = 1.4826 * float(np.median(np.abs(d3))) / math.sqrt(20.0)
    steps = np.abs(np.diff(y))
    steps = steps[steps > 0]
    quant = 0.0
    if steps.size:
        q = float(steps.min())
        if np.allclose(y / q, np.round(y / q), rtol=0, atol=1e-6):
            quant = q / math.sqrt(12.0)
    floor = 1e-9 * max(float(np.ptp(y)), float(np.max(np.abs(y))), 1e-300)
    return max(math.hypot(white, quant), floor)
