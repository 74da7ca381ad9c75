"""The notebooks in ``notebooks/``: committed without outputs, and each runs to its end.

Every ``notebooks/*.ipynb`` is collected (a new notebook is picked up without
editing this file) and executed headless with nbclient, in quick mode
(``TELEOP_DRAKE_NOTEBOOK_QUICK=1``, see ``teleop_drake.apps.notebook_support``) so the
simulations are short. The notebook is executed in memory; nothing is written
back into the repository.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from teleop_drake.apps.notebook_support import QUICK_ENV_VAR
from teleop_drake.robot.model import REPO_ROOT

NOTEBOOK_DIR = REPO_ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: Longest a single cell may run under test, s.
CELL_TIMEOUT_S = 300


def _read(path: Path) -> nbformat.NotebookNode:
    return nbformat.read(path, as_version=nbformat.NO_CONVERT)


def test_notebooks_folder_has_notebooks():
    """notebooks/ holds at least one notebook (so the parametrized tests below are not vacuous)."""
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path: Path):
    """The committed notebook is valid nbformat and every code cell has no outputs and no
    execution count (outputs are cleared before committing)."""
    nb = _read(path)
    nbformat.validate(nb)
    dirty = [
        i
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code" and (cell.get("outputs") or cell.get("execution_count") is not None)
    ]
    assert not dirty, f"{path.name}: code cells {dirty} have outputs or an execution count; clear them"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_uses_the_package_and_defines_no_systems(path: Path):
    """The notebook imports teleop_drake and declares no Drake system of its own (no class
    deriving from LeafSystem, Diagram or a systems base): the blocks live in the package."""
    sources = [cell.source for cell in _read(path).cells if cell.cell_type == "code"]
    text = "\n".join(sources)
    assert re.search(r"^\s*(from|import) teleop_drake", text, re.MULTILINE), (
        f"{path.name} does not import teleop_drake"
    )
    classes = re.findall(r"^\s*class\s+(\w+)\s*\(([^)]*)\)", text, re.MULTILINE)
    systems = [name for name, bases in classes if re.search(r"LeafSystem|Diagram|System\b", bases)]
    assert not systems, f"{path.name} defines systems {systems}; put them in teleop_drake"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_to_the_end(path: Path, monkeypatch: pytest.MonkeyPatch):
    """The notebook executes headless (kernel python3, cwd notebooks/, quick mode, Agg backend)
    through its last cell without an error, on a copy that is never written back."""
    monkeypatch.setenv(QUICK_ENV_VAR, "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = copy.deepcopy(_read(path))
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    client.execute()  # raises CellExecutionError, naming the cell, on the first error
    code_cells = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code_cells, f"{path.name} has no code cells"
    not_run = [i for i, cell in enumerate(code_cells) if cell.execution_count is None]
    assert not not_run, f"{path.name}: code cells {not_run} did not run"
    errors = [
        i
        for i, cell in enumerate(code_cells)
        if any(output.get("output_type") == "error" for output in cell.outputs)
    ]
    assert not errors, f"{path.name}: code cells {errors} raised"
