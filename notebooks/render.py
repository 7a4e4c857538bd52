"""Render the notebooks, executed, into ``docs/notebooks/`` (viewable without Jupyter).

``notebooks/*.ipynb`` are stored without outputs (``tests/test_notebooks.py`` executes them);
this script executes each one for real with nbclient at the thesis's 20 s horizon (or
``--duration S``) and writes the executed copy, outputs and figures included, to
``docs/notebooks/<name>.ipynb``, which any notebook viewer (and GitHub) displays::

    python notebooks/render.py [--duration S] [NAME ...]

Needs the dev extra (nbformat, nbclient, ipykernel).  Each copy records the duration and the
pneucas version it was rendered with in its metadata.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from importlib.metadata import version
from pathlib import Path

import nbclient
import nbformat

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "docs" / "notebooks"


def render(name: str, duration: float) -> Path:
    """Execute ``notebooks/<name>.ipynb`` at ``duration`` s and write its executed copy."""
    nb = nbformat.read(HERE / f"{name}.ipynb", as_version=4)
    os.environ["PNEUCAS_NB_DURATION"] = repr(duration)
    os.environ["MPLBACKEND"] = "Agg"
    with tempfile.TemporaryDirectory() as work:  # files a notebook writes stay out of the checkout
        nbclient.NotebookClient(nb, timeout=1800, kernel_name="python3",
                                resources={"metadata": {"path": work}}).execute()
    nb.metadata["pneucas"] = {"rendered_with": version("pneucas"), "duration_s": duration}
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.ipynb"
    nbformat.write(nb, path)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebook names without .ipynb (default: all)")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated horizon, s (default 20)")
    args = parser.parse_args(argv)
    names = args.names or sorted(p.stem for p in HERE.glob("*.ipynb"))
    for name in names:
        print(f"rendered {render(name, args.duration).relative_to(HERE.parent)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
