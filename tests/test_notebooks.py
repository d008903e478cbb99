"""The notebooks run top to bottom in their reduced mode (UAV_RL_NOTEBOOK_FULL=0).

Each executes in memory from the committed file, with a temporary working directory for what it
writes (the quickstart's run directory); the committed outputs, a full run's, are never touched.
All of them start at once, each in its own kernel process: most of their time is XLA compiling
on one core, so on a 2-core machine they overlap. Each test waits for its own notebook.
"""

import json
import os
import pathlib
import re
from concurrent.futures import ThreadPoolExecutor

import pytest

from .conftest import unoptimised

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["quickstart.ipynb", "sensor.ipynb", "worlds.ipynb"]


def execute(name: str, workdir: pathlib.Path):
    """Runs notebook `name` in reduced mode in `workdir`; the executed notebook (also written
    to `workdir`, for a look after a failure). Raises CellExecutionError, with the cell and
    traceback, on an error."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(workdir)}}
    )
    try:
        # the kernel's; a reduced run is mostly compiles, which unoptimised XLA halves
        client.execute(env=unoptimised({**os.environ, "UAV_RL_NOTEBOOK_FULL": "0"}))
    finally:
        nbformat.write(nb, workdir / name)
    return nb


@pytest.fixture(scope="module")
def executions(tmp_path_factory):
    """name -> Future of `execute(name, ...)`, every notebook started when first asked for."""
    with ThreadPoolExecutor(len(NAMES)) as pool:
        yield {
            name: pool.submit(execute, name, tmp_path_factory.mktemp(name.removesuffix(".ipynb")))
            for name in NAMES
        }


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_in_reduced_mode(name, executions):
    nb = executions[name].result()
    assert any("mode: reduced" in o.get("text", "") for o in nb.cells[1].outputs)


MACHINE = re.compile(
    r"(/root|/home/\w+|/tmp|/work|/Users/\w+|[A-Z]:\\)[/\\]|absl::|WARNING: All log"
)
"""What a committed output must not hold: a path of the machine that ran it, or a library's
start-up log line."""


@pytest.mark.parametrize("name", NAMES)
def test_committed_outputs_hold_nothing_of_the_machine(name):
    nb = json.loads((NOTEBOOKS / name).read_text())
    for i, cell in enumerate(nb["cells"]):
        for out in cell.get("outputs", []):
            texts = [out.get("text", "")] + [
                v for k, v in out.get("data", {}).items() if k.startswith("text/")
            ]
            for text in texts:
                text = "".join(text) if isinstance(text, list) else text
                found = MACHINE.search(text)
                assert found is None, (
                    f"{name} cell {i}: {text[max(0, found.start() - 60) :][:160]!r}"
                )
