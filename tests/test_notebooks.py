"""The notebooks end to end: every batch run with a short t_final into a temporary folder, bad
parameters failing fast, and JupyterLab finding the notebooks (marked ``notebook``)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import _warm_kernel  # noqa: E402
import check_portability  # noqa: E402
from _batch_checks import check_run_outputs  # noqa: E402
from figures_batch import BATCH, NOTEBOOKS  # noqa: E402

pm = pytest.importorskip("papermill")

pytestmark = pytest.mark.notebook


def _figures_snapshot() -> dict[str, int]:
    figures = ROOT / "figures"
    return {str(p): p.stat().st_mtime_ns for p in figures.rglob("*") if p.is_file()}


# The batch runs that tests/test_portability.py executes in full under the portable dispatch
# profile are not run again here: that test checks their files with check_run_outputs (every
# metric field, the claims, every named figure) besides comparing their bytes with figures/.
# What only this test checks for them, a t_final given by papermill reaching the notebook, is
# the same code path for every run, checked on the others.
SHORT_RUNS = [r for r in BATCH if r.name not in check_portability.SUBSET]


@pytest.mark.parametrize("run", SHORT_RUNS, ids=[r.name for r in SHORT_RUNS])
def test_batch_run_writes_figures_and_metrics(run, tmp_path):
    before = _figures_snapshot()
    params = dict(run.parameters, t_final=2.0, output_dir=str(tmp_path))
    _warm_kernel.execute_notebook(str(NOTEBOOKS / run.notebook), str(tmp_path / "executed.ipynb"),
                                  parameters=params, cwd=str(NOTEBOOKS))
    check_run_outputs(run, tmp_path, t_final=2.0)
    assert _figures_snapshot() == before, "a test run wrote into figures/"


@pytest.mark.parametrize("bad,match", [(dict(dt=-0.001), "dt"),
                                       (dict(controller="bogus"), "controller")])
def test_bad_parameter_fails_fast_with_the_library_error(bad, tmp_path, match):
    run = BATCH[0]
    params = dict(run.parameters, t_final=1.0, output_dir=str(tmp_path), **bad)
    with pytest.raises(pm.PapermillExecutionError) as info:
        _warm_kernel.execute_notebook(str(NOTEBOOKS / run.notebook), str(tmp_path / "bad.ipynb"),
                                      parameters=params, cwd=str(NOTEBOOKS))
    assert info.value.ename == "ValueError"
    assert match in info.value.evalue


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_jupyterlab_serves_the_notebooks(tmp_path):
    port, token = _free_port(), "formation-lib-smoke-test"
    jupyter = Path(sys.executable).with_name("jupyter")
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(tmp_path / "cfg"),
               JUPYTER_RUNTIME_DIR=str(tmp_path / "rt"), JUPYTER_DATA_DIR=str(tmp_path / "data"))
    proc = subprocess.Popen(
        [str(jupyter), "lab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={NOTEBOOKS}",
         "--ServerApp.open_browser=False", "--allow-root"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        url = f"http://127.0.0.1:{port}/api/contents?token={token}"
        deadline, listing = time.monotonic() + 60, None
        while time.monotonic() < deadline and listing is None:
            try:
                with urllib.request.urlopen(url, timeout=2) as response:
                    listing = json.loads(response.read())
            except OSError:
                if proc.poll() is not None:
                    pytest.fail(f"jupyter lab exited with {proc.returncode}")
                time.sleep(0.5)
        assert listing is not None, "JupyterLab did not answer within 60 s"
        served = {item["name"] for item in listing["content"]}
        assert {p.name for p in NOTEBOOKS.glob("*.ipynb")} <= served
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_failing_batch_run_names_notebook_parameters_and_cell(tmp_path, monkeypatch):
    # a failing run must stop the batch naming what failed, and leave output_dir untouched; on
    # this process's warm kernel (the message is tested here, the batch's own kernels by
    # tests/test_batch_faults.py)
    from figures_batch import Run, execute

    _warm_kernel.patch(monkeypatch)

    bad = Run("bad_dt", "single_robot.ipynb", dict(BATCH[0].parameters, dt=-1.0, t_final=1.0))
    out = tmp_path / "figures"
    with pytest.raises(SystemExit) as info:
        execute(bad, out, tmp_path / "executed", {})
    message = str(info.value)
    assert "bad_dt" in message and "single_robot.ipynb" in message and "cell" in message
    assert "dt" in message and "ValueError" in message
    assert not out.exists() or not any(out.rglob("*"))
