"""`make figures` publishes the whole set or nothing (issue 10, item 7; acceptance test).

Every test works on a temporary copy of the checkout (notebooks, figures/, REPRODUCTION.md) and
runs ``scripts/figures_batch.py --root <copy>`` as a subprocess, so signals reach it as they
would from a terminal or a process manager. The invariant checked after every fault: figures/
and REPRODUCTION.md are byte-identical to before, no kernel the batch started is alive, and no
staging folder or temporary file is left.

Two kinds of runs: the real ``single_robot`` / ``formation`` notebooks with ``t_final = 2`` s
(a signal during a run, the failing notebook, a successful batch), and, where the fault lies
after every run has finished (publication, report write, the lock) or where a run only has to
be there (the single-robot run beside the failing formation run), a stub notebook with the same
parameters that writes a few files in a fraction of a second, so the file stays short. The
points after the runs are reached through the script's documented fault hook
(``FORMATION_LIB_BATCH_FAULT``); a signal during a run needs none.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")
pytest.importorskip("papermill")

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "figures_batch.py"

pytestmark = pytest.mark.notebook

# generous bounds for a shared, loaded machine; a healthy run takes a few seconds
BATCH_TIMEOUT = 240.0
REACH_TIMEOUT = 180.0

STUB_CELLS = [
    ("parameters", """run_name = "single_no_initial_error"
claims_key = "single_no_initial_error"
initial_error = [0.0, 0.0, 0.0]
t_final = 60.0
dt = 0.001
radius = 2.0
speed = 0.5
controller = "pdc"
initial_wheel_speeds = "reference"
output_dir = "../figures"
figure_names = {"trajectory": "a", "posture_error": "b", "kinematic_velocity_error": "c",
                "dynamic_velocity_error": "d"}"""),
    (None, """import json, os
os.makedirs(os.path.join(output_dir, "metrics"), exist_ok=True)
for stem in figure_names.values():
    for ext in ("png", "svg"):
        with open(os.path.join(output_dir, f"{stem}.{ext}"), "w") as fh:
            fh.write(f"stub {stem} t_final={t_final}\\n")
claims = [dict(figure="Fig. 5", robot="L", quantity="stub", paper="-", reproduced=t_final,
               holds=True)]
with open(os.path.join(output_dir, "metrics", f"{run_name}.json"), "w") as fh:
    json.dump(dict(run=run_name, parameters=dict(t_final=t_final), claims=claims,
                   robots={}), fh)
print("stub done")"""),
]


def _notebook(cells) -> dict:
    out = []
    for tag, source in cells:
        out.append({"cell_type": "code", "execution_count": None, "id": f"c{len(out)}",
                    "metadata": {"tags": [tag] if tag else []}, "outputs": [],
                    "source": source})
    return {"cells": out, "metadata": {"kernelspec": {"display_name": "Python 3",
                                                      "language": "python", "name": "python3"}},
            "nbformat": 4, "nbformat_minor": 5}


@pytest.fixture
def checkout(tmp_path) -> Path:
    """A copy of what a batch reads and writes: notebooks, figures/, REPRODUCTION.md."""
    root = tmp_path / "checkout"
    root.mkdir()
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    shutil.copytree(ROOT / "figures", root / "figures")
    shutil.copy2(ROOT / "REPRODUCTION.md", root / "REPRODUCTION.md")
    return root


def _stub(root: Path) -> None:
    """Replace the copy's single-robot notebook by a stub that writes its outputs at once."""
    (root / "notebooks" / "single_robot.ipynb").write_text(json.dumps(_notebook(STUB_CELLS)))


def _snapshot(root: Path) -> dict[str, str]:
    """sha256 of every file of figures/ and of REPRODUCTION.md (the committed set)."""
    files = sorted(p for p in (root / "figures").rglob("*") if p.is_file())
    files.append(root / "REPRODUCTION.md")
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def _start(root: Path, *args: str, fault: str | None = None) -> Watcher:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    env.pop("FORMATION_LIB_BATCH_FAULT", None)
    if fault:
        env["FORMATION_LIB_BATCH_FAULT"] = fault
    logs = root.parent / f"log-{time.monotonic_ns()}"
    out, err = open(f"{logs}.out", "w+"), open(f"{logs}.err", "w+")
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), "--root", str(root), "--t-final", "2", "--jobs", "2",
         *args], stdout=out, stderr=err, env=env, text=True,
        start_new_session=True)  # its own group: a signal we send reaches the batch only
    return Watcher(proc, Path(f"{logs}.out"), Path(f"{logs}.err"))


class Watcher:
    """A batch subprocess, the kernels seen under it, and its output (in files: no pipe limits)."""

    def __init__(self, proc: subprocess.Popen, out: Path, err: Path) -> None:
        self.proc, self.out, self.err = proc, out, err
        self.kernels: dict[int, float] = {}  # pid -> create time (pids are reused)

    def poll_children(self) -> None:
        try:
            for child in psutil.Process(self.proc.pid).children(recursive=True):
                try:
                    self.kernels.setdefault(child.pid, child.create_time())
                except psutil.NoSuchProcess:
                    pass
        except psutil.NoSuchProcess:
            pass

    def stdout(self) -> str:
        return self.out.read_text()

    def stderr(self) -> str:
        return self.err.read_text()

    def wait_for(self, condition, what: str) -> None:
        deadline = time.monotonic() + REACH_TIMEOUT
        while time.monotonic() < deadline:
            self.poll_children()
            if condition():
                return
            if self.proc.poll() is not None:
                pytest.fail(f"the batch ended (rc {self.proc.returncode}) before {what}:\n"
                            f"{self.stderr()}")
            time.sleep(0.05)
        os.killpg(self.proc.pid, signal.SIGKILL)
        pytest.fail(f"timed out waiting for {what}")

    def wait_fault(self, point: str) -> None:
        self.wait_for(lambda: f"fault point {point} reached" in self.stderr(),
                      f"fault point {point}")

    def finish(self) -> tuple[int, str, str]:
        # keep recording the kernels the batch starts until it ends: a test that calls finish()
        # at once (no wait_for) would otherwise check "no kernel left" against an empty list
        deadline = time.monotonic() + BATCH_TIMEOUT
        while self.proc.poll() is None and time.monotonic() < deadline:
            self.poll_children()
            time.sleep(0.05)
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            pytest.fail(f"the batch did not end within {BATCH_TIMEOUT} s:\n{self.stderr()}")
        return self.proc.returncode, self.stdout(), self.stderr()

    def alive_kernels(self) -> list[int]:
        alive = []
        for pid, created in self.kernels.items():
            try:
                p = psutil.Process(pid)
                if p.create_time() == created and p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(pid)
            except psutil.NoSuchProcess:
                pass
        return alive


def _assert_clean(root: Path, before: dict[str, str], w: Watcher | None = None) -> None:
    after = _snapshot(root)
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
    assert not changed, f"the committed set changed: {changed[:10]}"
    staging = root / "build" / "staging"
    assert not staging.exists() or not any(staging.iterdir()), list(staging.iterdir())
    assert not (root / "build" / "publish.journal").exists()
    leftovers = [p.name for p in root.iterdir() if ".staged-" in p.name or ".tmp-" in p.name]
    assert not leftovers, leftovers
    if w is not None:
        # every batch checked here started at least one kernel (real or stub notebook)
        assert w.kernels, "no kernel was seen under the batch: 'none left' would prove nothing"
        deadline = time.monotonic() + 10.0  # the kill is sent; the kernel may take a moment
        while w.alive_kernels() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not w.alive_kernels(), f"kernels left running: {w.alive_kernels()}"


def _assert_marked_failed(root: Path) -> str:
    executed = root / "build" / "executed"
    note = (executed / "FAILED").read_text()
    assert "did not publish" in note
    notebooks = list(executed.glob("*.ipynb"))
    assert notebooks and all(p.name.endswith(".FAILED.ipynb") for p in notebooks), notebooks
    return note


def _running_notebook(root: Path, run: str):
    """True once the run's kernel is up and papermill has started writing its notebook."""
    def condition():
        staged = list((root / "build" / "staging").glob(f"*/executed/{run}.ipynb"))
        return bool(staged)
    return condition


# --- during a run: real notebooks ----------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_during_a_run_changes_nothing_and_kills_the_kernels(checkout, sig):
    before = _snapshot(checkout)
    w = _start(checkout, "--only", "single_initial_error")
    w.wait_for(lambda: _running_notebook(checkout, "single_initial_error")() and w.kernels,
               "a kernel running a notebook")
    time.sleep(0.5)  # inside the notebook's cells, not at its first message
    w.poll_children()
    assert w.kernels, "no kernel seen under the batch"
    w.proc.send_signal(sig)
    rc, out, err = w.finish()
    assert rc == 128 + sig, err
    assert "unchanged" in err
    _assert_clean(checkout, before, w)
    assert "interrupted by " + signal.Signals(sig).name in _assert_marked_failed(checkout)


def test_failing_notebook_publishes_nothing_and_names_the_cell(checkout):
    _stub(checkout)  # the run beside the failing one: it has to finish, not to compute
    nb_path = checkout / "notebooks" / "formation.ipynb"
    nb = json.loads(nb_path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    code[-1]["source"] = "raise RuntimeError('injected failure of the last cell')"
    nb_path.write_text(json.dumps(nb))
    before = _snapshot(checkout)
    w = _start(checkout, "--only", "single_no_initial_error", "formation_no_initial_error")
    rc, out, err = w.finish()
    assert rc == 1, err
    assert "formation_no_initial_error" in err and "formation.ipynb" in err
    assert "RuntimeError" in err and "cell" in err
    _assert_clean(checkout, before, w)
    note = _assert_marked_failed(checkout)
    assert "formation_no_initial_error" in note
    assert (checkout / "build" / "executed" / "formation_no_initial_error.FAILED.ipynb").exists()


def test_successful_batch_publishes_the_new_set_with_its_report(checkout):
    before = _snapshot(checkout)
    w = _start(checkout, "--only", "single_no_initial_error")
    rc, out, err = w.finish()
    assert rc == 0, err
    after = _snapshot(checkout)
    metrics = json.loads((checkout / "figures/metrics/single_no_initial_error.json").read_text())
    assert metrics["parameters"]["t_final"] == 2.0, "the new run was published"
    # the report describes the published metrics: rendered from the staged set
    assert '"t_final": 2.0' in (checkout / "REPRODUCTION.md").read_text()
    # files the batch did not produce are kept as they were (e.g. the studies' figures)
    untouched = [k for k in before if "figs_" in k]
    assert untouched and all(before[k] == after[k] for k in untouched)
    assert set(before) <= set(after)
    executed = checkout / "build" / "executed"
    assert (executed / "single_no_initial_error.ipynb").exists()
    assert not (executed / "FAILED").exists()
    assert not list((checkout / "build" / "staging").iterdir())


# --- after the runs: stub notebook, fault hooks ---------------------------------------------

STUB_RUNS = ("--only", "single_initial_error")


@pytest.mark.parametrize("point,sig", [
    ("after-stage", signal.SIGINT),
    ("mid-publish", signal.SIGTERM),
    ("mid-publish", signal.SIGINT),
    ("report-write", signal.SIGTERM),
], ids=["after-stage-SIGINT", "mid-publish-SIGTERM", "mid-publish-SIGINT",
        "report-write-SIGTERM"])
def test_signal_after_the_runs_leaves_the_old_set(checkout, point, sig):
    _stub(checkout)
    before = _snapshot(checkout)
    w = _start(checkout, *STUB_RUNS, fault=point)
    w.wait_fault(point)
    if point == "mid-publish":
        # the hook sits after figures/ was switched: the new set is in place at this moment
        metrics = checkout / "figures/metrics/single_initial_error.json"
        assert json.loads(metrics.read_text())["parameters"]["t_final"] == 2.0
    w.proc.send_signal(sig)
    rc, out, err = w.finish()
    assert rc == 128 + sig, err
    _assert_clean(checkout, before, w)
    _assert_marked_failed(checkout)


def test_failure_during_publication_rolls_back(checkout):
    _stub(checkout)
    before = _snapshot(checkout)
    w = _start(checkout, *STUB_RUNS, fault="mid-publish:raise")
    rc, out, err = w.finish()
    assert rc != 0 and "injected fault at mid-publish" in err
    _assert_clean(checkout, before, w)
    _assert_marked_failed(checkout)


@pytest.mark.parametrize("point", ["report-write", "mid-publish"])
def test_hard_kill_is_rolled_back_and_cleaned_by_the_next_batch(checkout, point):
    _stub(checkout)
    before = _snapshot(checkout)
    w = _start(checkout, *STUB_RUNS, fault=point)
    w.wait_fault(point)
    w.proc.send_signal(signal.SIGKILL)  # no handler runs: only the journal is left
    w.finish()
    if point == "mid-publish":
        assert (checkout / "build" / "publish.journal").exists()
        assert _snapshot(checkout) != before, "killed mid-switch: figures/ new, report old"
    else:
        assert _snapshot(checkout) == before, "nothing is switched before the report is staged"
        assert list(checkout.glob(".REPRODUCTION.md.staged-*")), "the half-written report"
    rec = subprocess.run([sys.executable, str(SCRIPT), "--root", str(checkout), "--recover"],
                         capture_output=True, text=True, timeout=BATCH_TIMEOUT)
    assert rec.returncode == 0, rec.stderr
    if point == "mid-publish":
        assert "rolled back" in rec.stdout
    _assert_clean(checkout, before)


def test_a_second_batch_refuses_naming_the_holder_then_runs_once_free(checkout):
    _stub(checkout)
    before = _snapshot(checkout)
    first = _start(checkout, *STUB_RUNS, fault="after-stage")
    first.wait_fault("after-stage")
    second = subprocess.run(
        [sys.executable, str(SCRIPT), "--root", str(checkout), "--t-final", "3", *STUB_RUNS],
        capture_output=True, text=True, timeout=BATCH_TIMEOUT)
    assert second.returncode != 0
    assert f"pid {first.proc.pid}" in second.stderr and "figures_batch.lock" in second.stderr
    assert _snapshot(checkout) == before, "the refused batch wrote something"
    # a waiting batch queues behind the first and publishes its own, complete set after it
    waiting = _start(checkout, "--wait", *STUB_RUNS)
    waiting.wait_for(lambda: "waiting for the batch of" in waiting.stdout(),
                     "the waiting message")
    first.proc.send_signal(signal.SIGTERM)
    rc1, _, err1 = first.finish()
    assert rc1 == 128 + signal.SIGTERM, err1
    rc2, out2, err2 = waiting.finish()
    assert rc2 == 0, err2
    metrics = json.loads((checkout / "figures/metrics/single_initial_error.json").read_text())
    assert metrics["parameters"]["t_final"] == 2.0
    report = (checkout / "REPRODUCTION.md").read_text()
    assert "| single_initial_error | Fig. 5 | L | stub | - | 2 | yes |" in report
