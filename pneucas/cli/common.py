"""What every ``pneucas`` verb shares: the one-line usage error, argument types and loaders.

Library code raises its own errors (``ParameterError``, ``SpecError`` ...); :func:`pneucas.cli.main`
turns them into one line on stderr and an exit status.  Only the CLI package imports argparse.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..params import Params, load

__all__ = ["UsageError", "Parser", "load_params", "load_sensors", "load_reference", "load_input", "positive_float",
           "integer", "check_steps"]


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise UsageError(message)


def load_params(path: str | None) -> Params:
    """A parameter file, or the canonical parameters when ``path`` is None."""
    return Params.canonical() if path is None else load(path)


def load_sensors(value: str | None):
    """A sensors file, or the name of a shipped rig (``fast_rig``, ``slow_rig``, ``position_only``)."""
    from ..sensors import IDEAL, SHIPPED_DIR, load_sensors as load_file, shipped_sensors

    if value is None:
        return IDEAL
    if not Path(value).exists() and (SHIPPED_DIR / f"{value}.toml").exists():
        return shipped_sensors(value)
    if not Path(value).exists() and Path(value).suffix.lower() != ".toml":
        rigs = sorted(p.stem for p in SHIPPED_DIR.glob("*.toml"))
        raise UsageError(f"--sensors: {value!r} is neither a shipped rig ({', '.join(rigs)}) nor a sensors TOML "
                         f"file{_nearest(value, rigs)}")
    return load_file(value)


def positive_float(text: str) -> float:
    """An argparse type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def integer(minimum: int = 1, maximum: int | None = None):
    """An argparse type: an integer from ``minimum`` to ``maximum`` (None: no upper limit)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            limits = f"from {minimum} to {maximum}" if maximum is not None else f">= {minimum}"
            raise argparse.ArgumentTypeError(f"expected an integer {limits}, got {text!r}")
        return value

    return parse


def check_steps(args, what: str = "") -> None:
    """Check before any work that ``--duration``/``--dt`` give a whole number of steps within the
    limit (the library's message, naming the flag)."""
    from ..simulate import step_count

    try:
        step_count(args.duration, args.dt)
    except ValueError as exc:
        raise UsageError(f"--{exc}{what}") from None


def load_reference(value: str):
    """A shipped reference name, or the user's REF.toml / REF.csv (:func:`pneucas.references.load_reference`)."""
    from ..references import REFERENCES, load_reference as load_file

    if value in REFERENCES:
        return value
    if Path(value).suffix.lower() in (".toml", ".csv"):
        return load_file(value)  # names the file and what is wrong with it
    raise UsageError(f"--trajectory: {value!r} is neither a shipped reference ({', '.join(REFERENCES)}) nor a "
                     f"REF.toml / REF.csv file{_nearest(value, REFERENCES)}")


def load_input(value: str):
    """A shipped open-loop input name, or a recorded command U.csv (:func:`pneucas.inputs.load_input`)."""
    from ..inputs import INPUTS, load_input as load_file

    if value in INPUTS:
        return value
    if Path(value).suffix.lower() == ".csv":
        return load_file(value)  # names the file and what is wrong with it
    raise UsageError(f"--input: {value!r} is neither a shipped input ({', '.join(sorted(INPUTS))}) nor a U.csv "
                     f"file{_nearest(value, INPUTS)}")


def _nearest(value: str, names) -> str:
    import difflib

    close = difflib.get_close_matches(value, list(names), n=2)
    return f" (did you mean {' or '.join(close)}?)" if close else ""
