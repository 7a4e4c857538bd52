"""Command-line interface (SPEC §4, §6): one module per verb, the shared helpers in :mod:`.common`.

Library code raises; only :func:`main` turns errors into one line on stderr and an exit status:
2 for bad input (unknown names, bad values, unreadable files), 1 when a run itself fails (for
example an integration that leaves the physical domain).  Outputs are validated before any work
and written atomically, so a failed command leaves no output file behind.
"""

from __future__ import annotations

import argparse
import os
import sys

from ..params import ParameterError
from ..result import SimulationError
from ..tuning.engine import TuningError
from . import carry, export, identify, linearize, montecarlo, reproduce, simulate, tune, verify
from .common import Parser, UsageError

__all__ = ["main"]

VERBS = (simulate, reproduce, verify, tune, carry, export, linearize, montecarlo, identify)
"""The verb modules, in the order of ``pneucas --help``; each has ``add(subparsers)``."""


def _parser() -> argparse.ArgumentParser:
    from importlib.metadata import version

    parser = Parser(prog="pneucas", description="Model, verify, tune and export nonlinear controllers of "
                    "servo-pneumatic actuators (CasADi).")
    parser.add_argument("--version", action="version", version=f"pneucas {version('pneucas')}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for verb in VERBS:
        verb.add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pneucas`` console script; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
        args.run(args)
    except UsageError as exc:
        print(f"pneucas: error: {exc}", file=sys.stderr)
        return 2
    except (ParameterError, ValueError, TypeError) as exc:
        print(f"pneucas: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (pneucas verify smc | head): stop quietly, as a shell tool does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"pneucas: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"pneucas: simulation failed: {exc}", file=sys.stderr)
        return 1
    except TuningError as exc:
        print(f"pneucas: tuning failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print("pneucas: interrupted" + (f" {exc}" if str(exc) else ""), file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
