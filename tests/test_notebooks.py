"""The notebooks: committed executed, with their outputs (the repository page and the
documentation site show their figures), written by `notebooks/_make.py` from its cell
sources; and they run top to bottom today (executed afresh with nbclient)."""

import importlib.util
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

HERE = Path(__file__).parent.parent / "notebooks"
NOTEBOOKS = sorted(HERE.glob("*.ipynb"))


def _sources():
    spec = importlib.util.spec_from_file_location("_make", HERE / "_make.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.BOOKS


def test_the_committed_notebooks_are_the_generated_ones_executed():
    books = _sources()
    assert sorted(p.stem for p in NOTEBOOKS) == sorted(books) and len(books) >= 3
    for path in NOTEBOOKS:
        book = nbformat.read(path, as_version=4)
        cells = [c[3:] if c.startswith("md:") else c for c in books[path.stem]]
        assert [c.source for c in book.cells] == cells, f"{path.name}: rerun python notebooks/_make.py"
        code = [c for c in book.cells if c.cell_type == "code"]
        assert [c.execution_count for c in code] == list(range(1, len(code) + 1)), path.name
        assert not any(o.get("output_type") == "error" for c in code for o in c.outputs), path.name
        assert any(o.get("data", {}).get("image/png") for c in code for o in c.outputs), f"{path.name}: no figure"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, tmp_path):
    book = nbformat.read(path, as_version=4)
    for cell in book.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    NotebookClient(book, timeout=1200, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    assert any(c.get("outputs") for c in book.cells if c.cell_type == "code")
