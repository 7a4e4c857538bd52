"""Timing and reporting helpers shared by the bench scripts.

Every time is measured twice: the CPU time of this process (``time.process_time``, user +
system of all its threads; with ``children=True`` also of waited-for child processes, from
``resource.getrusage``) and the wall time (``time.perf_counter``).  On a machine shared with
other processes the wall time grows with the load, the CPU time much less (cache and
hyper-thread contention still inflate it): compare ratios measured in the same run.

Machine-readable lines, parsed by ``tests/test_bench.py``:

``ratio NAME: cpu X.XXx, wall Y.YYx``   a ratio of two medians measured in this run;
``check NAME: ok (DETAIL)`` or ``check NAME: FAILED (DETAIL)``   a correctness check.
"""

from __future__ import annotations

import os
import re
import resource
import statistics
import time
from pathlib import Path

__all__ = ["Clock", "measure", "medians", "Report", "load_average"]


class Clock:
    """CPU and wall seconds since construction; ``children``: include waited-for subprocesses."""

    def __init__(self, children: bool = False):
        self.children = children
        self.cpu0, self.wall0 = self._cpu(), time.perf_counter()

    def _cpu(self) -> float:
        cpu = time.process_time()
        if self.children:
            r = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu += r.ru_utime + r.ru_stime
        return cpu

    def read(self) -> tuple[float, float]:
        """``(cpu, wall)`` seconds elapsed."""
        return self._cpu() - self.cpu0, time.perf_counter() - self.wall0


def measure(fn, children: bool = False):
    """``(cpu s, wall s, fn())``."""
    clock = Clock(children)
    out = fn()
    return (*clock.read(), out)


def medians(fn, repeats: int, children: bool = False):
    """``(median cpu s, median wall s, last output)`` of ``repeats`` calls of ``fn``."""
    runs = [measure(fn, children) for _ in range(max(1, repeats))]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs), runs[-1][2]


def load_average() -> str:
    """The 1, 5 and 15 min load averages and the CPU count, as text."""
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return f"load average {load} on {os.cpu_count()} CPU(s)"


class Report:
    """Collects ``ratio`` and ``check`` lines; :attr:`status` is 1 if any check failed."""

    def __init__(self):
        self.failed = []

    def ratio(self, name: str, num: tuple[float, float], den: tuple[float, float], note: str = "") -> None:
        print(f"ratio {name}: cpu {num[0] / den[0]:.3g}x, wall {num[1] / den[1]:.3g}x" + (f"  ({note})" if note else ""))

    def check(self, name: str, ok: bool, detail: str) -> None:
        print(f"check {name}: {'ok' if ok else 'FAILED'} ({detail})")
        if not ok:
            self.failed.append(name)

    @property
    def status(self) -> int:
        return 1 if self.failed else 0


def spec_with_horizon(source: Path, horizon: float | None, folder: Path):
    """The tuning spec ``source`` with horizon ``horizon`` s (None: unchanged), loaded from a
    copy in ``folder``; a ``settle`` time the new horizon does not exceed becomes half of it."""
    from pneucas.tuning.spec import load_spec

    text = source.read_text(encoding="utf-8")
    if horizon is not None:
        text, n = re.subn(r"(?m)^horizon\s*=.*$", f"horizon = {horizon!r}", text)
        assert n == 1, f"{source}: no horizon line"
        settle = re.search(r"(?m)^settle\s*=\s*([0-9.eE+-]+)", text)
        if settle and float(settle.group(1)) >= horizon / 2:
            text = text.replace(settle.group(0), f"settle = {horizon / 2!r}")
    path = folder / f"{source.stem}_bench.toml"
    path.write_text(text, encoding="utf-8")
    return load_spec(path)
