"""The notebooks run top to bottom in their reduced mode (UAV_RL_NOTEBOOK_FULL=0).

Each executes in memory from the committed file, with a temporary working directory for what it
writes (the quickstart's run directory); the committed outputs, a full run's, are never touched.
"""

import pathlib

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = pathlib.Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["quickstart.ipynb", "sensor.ipynb", "worlds.ipynb"])
def test_notebook_runs_in_reduced_mode(name, tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_RL_NOTEBOOK_FULL", "0")  # the kernel inherits this environment
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    try:
        client.execute()  # raises CellExecutionError, with the cell and traceback, on an error
    finally:
        nbformat.write(nb, tmp_path / name)  # what ran, for a look after a failure
    assert any("mode: reduced" in o.get("text", "") for o in nb.cells[1].outputs)
