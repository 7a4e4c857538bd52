"""What every ``pneucas`` verb shares: the one-line usage error, argument types and loaders.

Library code raises its own errors (``ParameterError``, ``SpecError`` ...); :func:`pneucas.cli.main`
turns them into one line on stderr and an exit status.  Only the CLI package imports argparse.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..params import Params, load

__all__ = ["UsageError", "Parser", "load_params", "load_sensors", "positive_float", "integer", "check_steps"]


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
