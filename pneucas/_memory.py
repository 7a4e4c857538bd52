"""Size checks before work: refuse a computation whose memory cannot fit, naming the limit.

A computation that needs ``count x each`` bytes (rows of an identification, draws of a
Monte-Carlo study: ``each`` is measured, stated where the constant is defined) is checked
against the memory budget (:func:`budget`), the smallest of

- half the machine's physical memory (``os.sysconf``: ``SC_PHYS_PAGES x SC_PAGE_SIZE``): the
  other half for the operating system, the other users and the estimate's error;
- half a cgroup v2 memory limit (``/sys/fs/cgroup/memory.max``), where one is set (containers);
- the address-space limit (``ulimit -v``, ``RLIMIT_AS``) less what this process already maps
  (``/proc/self/statm``): beyond it an allocation fails (``std::bad_alloc``, ``MemoryError``).

:func:`check_fits` raises the caller's error type with one line naming the count, the estimate
and the binding limit, so the CLI exits 2 before anything is read in full or written.
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

__all__ = ["budget", "check_fits", "BUDGET_FRACTION"]

BUDGET_FRACTION = 0.5
"""Fraction of the physical (or cgroup) memory a single computation may plan to use."""

_CGROUP_MAX = Path("/sys/fs/cgroup/memory.max")


def _mapped() -> int | None:
    """Bytes of address space this process maps now (Linux), or None where unknown."""
    try:
        return int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def budget() -> tuple[float, str]:
    """``(bytes, why)``: the memory a computation may plan to use now (module docstring) and a
    phrase naming the limit that binds."""
    phys = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    limits = [(BUDGET_FRACTION * phys, f"half the machine's {phys / 1e9:.3g} GB of memory")]
    try:
        text = _CGROUP_MAX.read_text().strip()
    except OSError:
        text = "max"
    if text.isdigit():
        limits.append((BUDGET_FRACTION * int(text), f"half the {int(text) / 1e9:.3g} GB cgroup memory limit"))
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        used = _mapped()
        limits.append((soft - (used or 0), f"the {soft / 1e9:.3g} GB address-space limit (ulimit -v)"
                       + (f" less the {used / 1e9:.3g} GB this process maps" if used else "")))
    return min(limits)


def check_fits(what: str, count: int, each: float, unit: str, error: type[Exception] = ValueError) -> None:
    """Raise ``error`` (one line starting with ``what``) if ``count`` items of about ``each``
    bytes exceed :func:`budget`."""
    need = count * each
    limit, why = budget()
    if need > limit:
        raise error(f"{what}: {count} {unit} need about {need / 1e9:.3g} GB ({each / 1e3:.3g} kB each), more than "
                    f"the memory budget of {max(limit, 0) / 1e9:.3g} GB ({why}); use fewer {unit}")
