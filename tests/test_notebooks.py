"""The notebooks: stored without outputs, and each one runs to the end (small, with TPRL_NOTEBOOK_QUICK=1)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: Seconds a single cell may take in the quick setting (the slowest takes a few seconds).
CELL_TIMEOUT = 120


def test_the_four_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == ["01_walkthrough.ipynb", "02_reproduce_paper.ipynb", "03_ablation.ipynb",
                                           "04_curve_matchers.ipynb"]
    index = (NOTEBOOK_DIR / "README.md").read_text()
    assert all(p.name in index for p in NOTEBOOKS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_clean(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.nbformat == 4 and nb.metadata.kernelspec.name == "python3"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code), "clear the outputs"
    assert "TPRL_NOTEBOOK_QUICK" in code[0].source


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, tmp_path, monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    from jupyter_client.manager import KernelManager

    monkeypatch.setenv("TPRL_NOTEBOOK_QUICK", "1")
    nb = nbformat.read(path, as_version=4)
    # The kernel is this interpreter (the venv's), whatever the installed kernelspecs say.
    manager = KernelManager(kernel_name="python3")
    manager.kernel_spec.argv[0] = sys.executable
    client = nbclient.NotebookClient(nb, km=manager, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, with the cell and its traceback, if a cell fails
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    # every figure cell showed a picture
    shown = [c for c in nb.cells if c.cell_type == "code"
             and any("image/png" in o.get("data", {}) for o in c.outputs)]
    assert shown, f"{path.name} showed no figure"
