"""Every notebook runs headless in a fresh kernel, and is stored with its outputs stripped."""

import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

WALL_LIMIT_S = 150  # s, one notebook under test takes 10-40 s
NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_stripped(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name} cell {i} has stored outputs: strip them"
            assert cell.execution_count is None, f"{path.name} cell {i} has an execution count"
    assert "widgets" not in nb.metadata, f"{path.name} stores widget state: strip it"


RUNNER = """
import sys
import nbformat
from nbclient import NotebookClient

path = sys.argv[1]
nb = nbformat.read(path, as_version=4)
NotebookClient(nb, timeout=180, startup_timeout=120, kernel_name="python3",
               resources={"metadata": {"path": sys.argv[2]}}).execute()
errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
for e in errors:
    print(e.ename, e.evalue, file=sys.stderr)
sys.exit(1 if errors else 0)
"""


def _execute(path: Path) -> subprocess.CompletedProcess:
    """Run the notebook in a fresh kernel from a separate client process with a hard time limit."""
    return subprocess.run([sys.executable, "-c", RUNNER, str(path), str(path.parent)],
                          capture_output=True, text=True, timeout=WALL_LIMIT_S, env=dict(os.environ))


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_headless(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMNILAB_TESTING", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    try:
        done = _execute(path)
    except subprocess.TimeoutExpired:
        # Now and then the client is left waiting on a lost kernel message with the kernel idle;
        # a notebook that really hangs hangs again in a fresh kernel and fails here.
        done = _execute(path)
    assert done.returncode == 0, f"{path.name} failed:\n{done.stderr[-4000:]}"


def test_there_are_notebooks() -> None:
    assert NOTEBOOKS, "notebooks/ holds no notebook"
