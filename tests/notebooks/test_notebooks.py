"""The notebooks run top to bottom against a smoke run of their study and are committed with
outputs cleared.

Each notebook runs in a fresh kernel of this interpreter (a kernelspec written for the test, so a
``python3`` kernelspec installed elsewhere cannot swap in another Python), with the run directory
injected by replacing the source of its ``parameters`` cell, as papermill would.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
KERNEL = "unsure-test-python"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    """One smoke run of the uncertainty_reward study, shared by this module's tests."""
    out = tmp_path_factory.mktemp("runs") / "uncertainty_reward-smoke"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "studies", "run", "uncertainty_reward", "--profile", "smoke"]
    completed = subprocess.run(
        [*command, "--workers", "2", "--out", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stdout[-2000:] + completed.stderr[-4000:]
    return out


@pytest.fixture(scope="module")
def query_efficiency_run(tmp_path_factory) -> Path:
    """One smoke run of the query_efficiency study (the paper protocol only: half the trials,
    every table)."""
    out = tmp_path_factory.mktemp("runs") / "query_efficiency-smoke"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "studies", "run", "query_efficiency", "--profile", "smoke"]
    command += ["--set", 'protocols=["paper"]', "--no-report"]
    completed = subprocess.run(
        [*command, "--workers", "2", "--out", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stdout[-2000:] + completed.stderr[-4000:]
    return out


@pytest.fixture(scope="module")
def kernel_path(tmp_path_factory) -> Path:
    """A Jupyter data directory holding a kernelspec that starts this interpreter."""
    data = tmp_path_factory.mktemp("jupyter")
    spec = data / "kernels" / KERNEL
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": "unsure tests", "language": "python"})
    )
    return data


def parameters_cell(notebook: nbformat.NotebookNode) -> nbformat.NotebookNode:
    tagged = [c for c in notebook.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, "a notebook needs exactly one cell tagged 'parameters'"
    return tagged[0]


def execute(path: Path, parameters: str, kernel_path: Path, monkeypatch) -> nbformat.NotebookNode:
    notebook = nbformat.read(path, as_version=4)
    parameters_cell(notebook).source = parameters
    # Reports which interpreter ran the notebook (appended here, never committed).
    notebook.cells.append(nbformat.v4.new_code_cell("import sys; print(sys.executable)"))
    monkeypatch.setenv("JUPYTER_PATH", str(kernel_path))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    client = NotebookClient(
        notebook,
        kernel_name=KERNEL,
        timeout=300,
        resources={"metadata": {"path": str(ROOT)}},
    )
    client.execute()
    return notebook


def checked_outputs(notebook: nbformat.NotebookNode) -> tuple[list, str]:
    """The executed notebook's outputs and printed text, after the checks every notebook must
    pass: no error, this interpreter ran it, no warning on stderr."""
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    printed = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert Path(printed.strip().splitlines()[-1]) == Path(sys.executable)
    stderr = "".join(o.get("text", "") for o in outputs if o.get("name") == "stderr")
    assert "Warning" not in stderr, stderr
    return outputs, printed


@pytest.mark.slow
def test_calibration_notebook_runs_on_a_smoke_run(smoke_run, kernel_path, monkeypatch):
    notebook = execute(
        ROOT / "notebooks" / "calibration.ipynb",
        f"run_dir = {str(smoke_run)!r}",
        kernel_path,
        monkeypatch,
    )
    outputs, printed = checked_outputs(notebook)
    assert "complete;" in printed
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    # Reliability, PIT, sharpness, a sigma_d-r_d figure per domain, ArviZ's PIT and PPC checks.
    assert len(images) >= 6
    html = "".join(o.get("data", {}).get("text/html", "") for o in outputs)
    assert "posterior_predictive" in html and "observed_data" in html  # the InferenceData


@pytest.mark.slow
def test_query_efficiency_notebook_runs_on_a_smoke_run(
    query_efficiency_run, kernel_path, monkeypatch
):
    notebook = execute(
        ROOT / "notebooks" / "query_efficiency.ipynb",
        f"run_dir = {str(query_efficiency_run)!r}",
        kernel_path,
        monkeypatch,
    )
    outputs, printed = checked_outputs(notebook)
    assert "query_efficiency / profile smoke: complete;" in printed
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    # Fig. 5 per domain, the learning curves, a replay heatmap per domain and protocol.
    assert len(images) >= 3
    text = "".join(o.get("data", {}).get("text/plain", "") for o in outputs)
    assert "fires when needed" in text and "share needed" in text  # the replay and the ledger


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_notebooks_have_their_outputs_cleared(path):
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name} cell {index} has outputs"
            assert cell.execution_count is None, f"{path.name} cell {index} has a count"
    parameters_cell(notebook)


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks under notebooks/"
