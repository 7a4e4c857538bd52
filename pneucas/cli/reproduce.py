"""``pneucas reproduce``: the thesis's chapter-6 simulations, figures and summary (SPEC §4)."""

from __future__ import annotations

import os

from .._outputs import Outputs

__all__ = ["add", "run"]


def add(sub) -> None:
    rep = sub.add_parser("reproduce", help="reproduce the thesis's simulations: figures and summary")
    rep.add_argument("--out", required=True, help="output folder (created if missing)")
    rep.add_argument("--backend", choices=("vm", "compiled"), help="simulation backend (as for simulate)")
    rep.set_defaults(run=run)


def run(args) -> None:
    from ..reproduce import reproduce

    if args.backend is not None:  # read by simulate in this process and in reproduce's workers
        os.environ["PNEUCAS_BACKEND"] = args.backend

    out = Outputs().into("--out", args.out)  # its files are written atomically, one by one, as runs finish
    reproduce(out, progress=lambda line: print(line, flush=True))
