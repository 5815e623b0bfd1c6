"""notebooks/*.ipynb run headless, quick, without an error, and are committed without outputs.

Each notebook runs in a fresh ``python3`` kernel of this interpreter (nbclient), in its own folder,
with ``OC_DRAKE_NOTEBOOK_QUICK=1`` (`oc_drake.notebook.QUICK_ENV`) and its runs under a temporary
folder (`oc_drake.notebook.RUNS_ENV`). A cell that raises fails the test with the cell and the
traceback; a notebook that runs past its time budget fails too.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import nbclient
import nbformat
import pytest

from oc_drake.notebook import QUICK_ENV, RUNS_ENV

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"

BUDGET_S = {
    "01_quickstart": 90.0,
    "02_contact_flow": 60.0,
    "03_diagram_and_timing": 90.0,
    "04_training": 150.0,
    "05_logs": 90.0,
}
"""Wall time each notebook may take in quick mode, s (about 3 x what it takes on a loaded 2-core machine)."""


def _notebooks() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def test_every_notebook_has_a_time_budget_and_every_budget_a_notebook():
    assert sorted(p.stem for p in _notebooks()) == sorted(BUDGET_S)


@pytest.mark.parametrize("path", _notebooks(), ids=lambda p: p.stem)
def test_the_notebook_is_committed_without_outputs(path):
    book = nbformat.read(path, as_version=4)
    nbformat.validate(book)
    code = [cell for cell in book.cells if cell.cell_type == "code"]
    assert code, f"{path.name}: no code cells"
    for number, cell in enumerate(book.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{path.name}: cell {number} has outputs (clear them before committing)"
        assert cell.execution_count is None, f"{path.name}: cell {number} has execution count {cell.execution_count}"
    assert QUICK_ENV in "".join(code[0].source) or "quick_mode()" in "".join(code[0].source), (
        f"{path.name}: the first code cell must read the quick flag"
    )


@pytest.mark.parametrize("path", _notebooks(), ids=lambda p: p.stem)
def test_the_notebook_runs_headless_in_quick_mode(path, tmp_path, monkeypatch):
    monkeypatch.setenv(QUICK_ENV, "1")
    monkeypatch.setenv(RUNS_ENV, str(tmp_path / "runs"))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    book = nbformat.read(path, as_version=4)
    deadline = time.monotonic() + BUDGET_S[path.stem]

    def remaining(cell) -> int:
        return max(1, math.ceil(deadline - time.monotonic()))

    client = nbclient.NotebookClient(
        book,
        kernel_name="python3",
        timeout_func=remaining,
        startup_timeout=60,
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    client.execute()
    errors = [out for cell in book.cells if cell.cell_type == "code" for out in cell.outputs if out.output_type == "error"]
    assert errors == []
    assert time.monotonic() <= deadline, f"{path.name}: ran past its budget of {BUDGET_S[path.stem]} s"
