"""Reading the project's TOML files (parameters, gains, tuning specs) with one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path

__all__ = ["read_toml"]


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
