"""The chapter-6 notebooks run top to bottom, for real, and are stored without outputs.

Each notebook reads its simulated horizon from the environment variable ``PNEUCAS_NB_DURATION``
(default 20 s, the thesis's) in its first code cell, tagged ``parameters``.  The default run
executes every notebook with a reduced horizon (:data:`QUICK_DURATION`), which exercises every
cell and every check; the ``slow`` test runs them with the full 20 s.

The notebook tooling (nbformat, nbclient, ipykernel) is part of the ``dev`` extra, so these
tests fail, rather than skip, where it is missing; ``PNEUCAS_SKIP_NOTEBOOKS=1`` skips them on
purpose.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

if os.environ.get("PNEUCAS_SKIP_NOTEBOOKS") == "1":  # an explicit opt-out, never a silent skip
    pytest.skip("PNEUCAS_SKIP_NOTEBOOKS=1", allow_module_level=True)

import nbclient  # noqa: E402  (the dev extra: a missing one fails the run)
import nbformat  # noqa: E402

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = ("01_open_loop_validation", "02_previous_controllers", "03_dabsmc", "04_pressure_observer",
             "05_tuning_dabsmc", "06_identification", "08_own_actuator")
QUICK_DURATION = 4.0  # s: the first ramp transition and hold
FULL_DURATION = 20.0  # s, as in the thesis
CELL_TIMEOUT = 120  # s per cell


def _path(name: str) -> Path:
    return NOTEBOOK_DIR / f"{name}.ipynb"


def _execute(name: str, duration: float, workdir: Path, monkeypatch) -> nbformat.NotebookNode:
    nb = nbformat.read(_path(name), as_version=4)
    monkeypatch.setenv("PNEUCAS_NB_DURATION", repr(duration))  # the kernel inherits the environment
    monkeypatch.setenv("MPLBACKEND", "Agg")
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(workdir)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    return nb


def _check_ran(nb, duration: float) -> None:
    code = [c for c in nb.cells if c.cell_type == "code"]
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors, f"error outputs: {[(o.ename, o.evalue) for o in errors]}"
    first = "".join(o.get("text", "") for o in code[0].outputs if o.output_type == "stream")
    assert f"DURATION = {duration:g} s" in first, f"the parameter cell did not take the duration: {first!r}"
    last = "".join(o.get("text", "") for o in code[-1].outputs if o.output_type == "stream")
    assert "RMS" in last, f"the final cell printed no metrics table: {last!r}"
    assert any(o.output_type == "display_data" and "image/png" in o.get("data", {})
               for c in code for o in c.outputs), "no figure was drawn"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_stored_without_outputs(name):
    nb = nbformat.read(_path(name), as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    dirty = [i for i, c in enumerate(code) if c.outputs or c.execution_count is not None]
    assert not dirty, f"{name}: code cells {dirty} have outputs or execution counts"
    assert "parameters" in code[0].metadata.get("tags", []), f"{name}: first code cell is not tagged 'parameters'"
    assert "PNEUCAS_NB_DURATION" in code[0].source and "DURATION" in code[0].source
    assert nb.cells[0].cell_type == "markdown" and "thesis" in nb.cells[0].source.lower()


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs(name, tmp_path, monkeypatch):
    nb = _execute(name, QUICK_DURATION, tmp_path, monkeypatch)
    _check_ran(nb, QUICK_DURATION)


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_full_duration(name, tmp_path, monkeypatch):
    nb = _execute(name, FULL_DURATION, tmp_path, monkeypatch)
    _check_ran(nb, FULL_DURATION)


LINEARIZATION = "07_linearization"
"""Not a time simulation (no DURATION): runs whole in the default run, a few seconds."""


def test_linearization_notebook_is_stored_without_outputs():
    nb = nbformat.read(_path(LINEARIZATION), as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert not [i for i, c in enumerate(code) if c.outputs or c.execution_count is not None]


def test_linearization_notebook_runs(tmp_path, monkeypatch):
    nb = _execute(LINEARIZATION, QUICK_DURATION, tmp_path, monkeypatch)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    last = "".join(o.get("text", "") for o in code[-1].outputs if o.output_type == "stream")
    assert "closed form and exact linearization agree" in last, last
    figures = [o for c in code for o in c.outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert len(figures) == 3


@pytest.mark.parametrize("name", NOTEBOOKS + (LINEARIZATION,))
def test_an_executed_copy_is_rendered_into_docs(name):
    """``docs/notebooks/<name>.ipynb`` (``python notebooks/render.py``) is the notebook executed, with
    its outputs, readable without Jupyter; its cells are the stored notebook's (re-render after an
    edit)."""
    source = nbformat.read(_path(name), as_version=4)
    rendered = nbformat.read(NOTEBOOK_DIR.parent / "docs" / "notebooks" / f"{name}.ipynb", as_version=4)
    assert [c.source for c in rendered.cells] == [c.source for c in source.cells], f"{name}: re-render it"
    code = [c for c in rendered.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    assert rendered.metadata["pneucas"]["duration_s"] > 0
