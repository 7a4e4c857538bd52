"""Reading the small time tables a user gives (``REF.csv``: ``t, x_d``; ``U.csv``: ``t, u``).

One header row; each wanted column is found by its name, optionally followed by its unit in
brackets or parentheses (``t [s]``, ``x_d (m)``).  A unit other than the expected one is an error
(a ``t [ms]`` column read as seconds would be wrong by 1000 without a word), as is a column name
given twice.  Other columns are ignored, so a ``pneucas simulate`` or ``pneucas experiment`` CSV
is a valid table.  The time column must start at 0 and increase strictly.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

__all__ = ["read_time_table", "MAX_ROWS"]

MAX_ROWS = 200_000
"""Most data rows of a table: the number of steps of the longest run (``pneucas.simulate.MAX_STEPS``)."""

_HEADER = re.compile(r"^\s*([^\[\](){}]*?)\s*(?:[\[(]\s*([^\])]*?)\s*[\])])?\s*$")


def read_time_table(path: str | Path, what: str, units: dict[str, str], min_rows: int,
                    error: type[Exception]) -> dict[str, np.ndarray]:
    """The columns ``units`` (name -> expected unit) of the CSV file ``path``, the first being time.

    ``what`` names the file's role in messages; ``error`` is raised with one line naming the file,
    the column and the row.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            body = []
            for row in reader:
                if len(body) == MAX_ROWS:
                    raise error(f"{path}: more than {MAX_ROWS} data rows in the {what}")
                body.append(row)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise error(f"{path}: cannot read the {what} (not UTF-8 text: byte {exc.start})") from exc
    except csv.Error as exc:
        raise error(f"{path}: not a CSV file ({exc})") from exc
    wanted = ", ".join(f"{n} [{u}]" for n, u in units.items())
    if header is None:
        raise error(f"{path}: empty file (expected a header row with {wanted})")
    names, found = [], {}
    for i, cell in enumerate(header):
        m = _HEADER.match(cell)
        name, unit = (m.group(1), m.group(2)) if m else (cell.strip(), None)
        if name in names:
            raise error(f"{path}: column {name!r} appears twice in the header")
        names.append(name)
        if name in units:
            if unit is not None and unit != units[name]:
                raise error(f"{path}: column {name!r} is in {unit!r}; expected {units[name]!r}")
            found[name] = i
    for name in units:
        if name not in found:
            raise error(f"{path}: missing column {name!r} (expected {wanted})")
    if len(body) < min_rows:
        raise error(f"{path}: {len(body)} data rows, expected at least {min_rows}")
    table = {}
    for name, i in found.items():
        col = np.empty(len(body))
        for r, row in enumerate(body):
            try:
                col[r] = float(row[i])
            except (IndexError, ValueError):
                raise error(f"{path}: row {r + 2}, column {name}: expected a number, got "
                            f"{row[i] if i < len(row) else 'nothing'!r}") from None
            if not math.isfinite(col[r]):
                raise error(f"{path}: row {r + 2}, column {name}: {row[i]!r} is not a finite number")
        table[name] = col
    t_name = next(iter(units))
    t = table[t_name]
    if t[0] != 0:
        raise error(f"{path}: row 2: {t_name} must start at 0, got {float(t[0])!r}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise error(f"{path}: row {k + 3}: {t_name} = {float(t[k + 1])!r} does not increase (after {float(t[k])!r})")
    return table
