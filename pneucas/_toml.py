"""Reading the project's TOML files (parameters, gains, tuning specs) with one-line errors."""

from __future__ import annotations

import math
import numbers
import tomllib
from pathlib import Path

__all__ = ["read_toml", "finite_real"]


def read_toml(path: str | Path, what: str, error: type[Exception]) -> dict:
    """Parse ``path`` as TOML; any failure raises ``error`` with one line naming the file.

    TOML is UTF-8 whatever the locale; a non-UTF-8 byte, or an integer beyond Python's digit
    limit (a ``ValueError``, not a ``TOMLDecodeError``), still gets a message with the file name.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise error(f"{path}: cannot read {what} (not UTF-8 text: byte {exc.start})") from exc
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer beyond the digit limit
        raise error(f"{path}: invalid TOML ({exc})") from exc


def finite_real(where: str, value, error: type[Exception]) -> float:
    """``value`` as a float if it is a finite real number (booleans excluded), else ``error``
    naming ``where``.  TOML integers are unbounded: one beyond float range is reported, not
    raised as an ``OverflowError``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{where}: must be a real number, got {type(value).__name__} {value!r}")
    try:
        finite = math.isfinite(value)
    except OverflowError:
        raise error(f"{where}: must be finite, got an integer too large for a float") from None
    if not finite:
        raise error(f"{where}: must be finite, got {value!r}")
    return float(value)
