"""`make figures`: run every notebook and parameter set of the batch, then publish ``figures/``
and REPRODUCTION.md together, or nothing.

What a run of this script guarantees (issue 10, item 7):

- **The whole set or nothing.** Every run executes its notebook (papermill) into its own folder
  under ``build/staging/<batch>/runs/``. Only when *all* runs succeeded is a complete new
  ``figures/`` assembled beside them (hard links to the unchanged files of the current
  ``figures/``, the runs' outputs over them; two runs writing the same file is an error), the
  report rendered from it into a temporary file beside REPRODUCTION.md, and both published by one
  :class:`formation_lib.publish.Publication`: the staged ``figures/`` is *exchanged* with the
  current one (``renameat2(RENAME_EXCHANGE)``, one atomic step even for non-empty directories,
  where ``rename(2)`` fails with ENOTEMPTY and rename-away-then-in leaves a moment without
  ``figures/``; per-file ``os.replace`` would let a reader see a mixture), the report likewise,
  under a journal (``build/publish.journal``) whose deletion is the commit point. A failure or
  signal before that point switches back what was switched; a hard kill (SIGKILL) leaves the
  journal, and the next batch (or ``--recover``) rolls back from it before doing anything else.
  (Two directory entries cannot switch in one step: ``figures/`` and REPRODUCTION.md switch
  microseconds apart. What holds is that neither is ever partial and that the pair always ends
  old + old or new + new.)
- **Interrupts clean up.** SIGINT (Ctrl-C) and SIGTERM stop the batch: every kernel (papermill's
  jupyter kernels run in their own sessions, so the terminal's Ctrl-C does not reach them) is
  killed by process group, the staging folder is removed, the committed set is untouched, and the
  exit status is 130 / 143. While the publication switches, the signals are deferred to the
  commit point and the switch is rolled back (:class:`formation_lib.publish.DeferredSignals`).
- **One batch at a time.** A batch holds ``build/figures_batch.lock`` (``fcntl.flock``, released
  by the kernel when the process dies, however it dies); a second batch in the same checkout
  (``make figures`` and ``make studies`` share it: both write ``figures/``) refuses, naming the
  holder's pid, command and start time, or waits with ``--wait``.
- **Failed batches are marked.** Executed notebooks go to ``build/executed/<run>.ipynb`` when the
  batch was published; those of a failed or interrupted batch go to ``<run>.FAILED.ipynb`` beside
  a ``build/executed/FAILED`` note saying what happened (papermill's timing metadata stripped
  either way). A failing run stops the batch naming the notebook, the run and the failing cell.

Speed (issue 13): the runs share the cores (``--jobs``), longest first (durations of the last
batch in ``build/figures_batch_times.json``), kernels are shut down immediately after their last
cell (every output file is closed by then), and the kernels get ``FORMATION_LIB_CACHE_DIR`` =
``build/cache``: the PDC design and the paper-literal verdict are solved once per code version
(:mod:`formation_lib.diskcache`, keyed by spec and by the package's sources) and, coming from the
cache, spare each kernel the ~2 s cvxpy import (imported lazily, :mod:`formation_lib._lazy`).
The outputs are the same bytes (pickled results are exact). ``--timings`` prints, per run, the
kernel start, each cell and the shutdown.

Fault injection, for ``tests/test_batch_faults.py`` only: ``FORMATION_LIB_BATCH_FAULT`` set to
``after-stage`` (every run staged, nothing assembled), ``mid-publish`` (``figures/`` switched,
REPRODUCTION.md not yet) or ``report-write`` (half the report written to its temporary file)
makes the batch print ``fault point <name> reached`` to stderr and wait there up to
``FORMATION_LIB_BATCH_FAULT_WAIT`` seconds (default 60) for a signal; ``mid-publish:raise``
raises an ``OSError`` there instead. These are the points a signal cannot be timed to from
outside; a signal during a run needs no hook.

Usage: ``python scripts/figures_batch.py [--batch figures|studies] [--only RUN ...]
[--t-final SECONDS] [--root DIR] [--output-dir DIR] [--jobs N] [--no-report] [--wait]
[--recover] [--timings]``
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import queue
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
FAULT_ENV = "FORMATION_LIB_BATCH_FAULT"


@dataclass(frozen=True)
class Run:
    """One execution of a notebook: its name (also the metrics file's) and its parameters."""

    name: str
    notebook: str
    parameters: dict = field(default_factory=dict)


SINGLE_FIGS_NO_ERROR = {
    "trajectory": "fig04_trajectory",
    "posture_error": "fig05_posture_error",
    "kinematic_velocity_error": "fig06a_kinematic_velocity_error",
    "dynamic_velocity_error": "fig06b_dynamic_velocity_error",
}
SINGLE_FIGS_ERROR = {
    "trajectory": "fig07_trajectory_initial_error",
    "posture_error": "fig08_posture_error_initial_error",
    "kinematic_velocity_error": "fig09_kinematic_velocity_error_initial_error",
    "dynamic_velocity_error": "fig10_dynamic_velocity_error_initial_error",
}

BATCH: list[Run] = [
    Run("single_no_initial_error", "single_robot.ipynb", dict(
        run_name="single_no_initial_error", claims_key="single_no_initial_error",
        initial_error=[0.0, 0.0, 0.0], figure_names=SINGLE_FIGS_NO_ERROR)),
    Run("single_no_initial_error_from_rest", "single_robot.ipynb", dict(
        run_name="single_no_initial_error_from_rest", claims_key="single_no_initial_error",
        initial_error=[0.0, 0.0, 0.0], initial_wheel_speeds="rest", figure_names={})),
    Run("single_initial_error", "single_robot.ipynb", dict(
        run_name="single_initial_error", claims_key="single_initial_error",
        initial_error=[0.0, -0.5, 0.0], figure_names=SINGLE_FIGS_ERROR)),
    Run("formation_no_initial_error", "formation.ipynb", dict(
        run_name="formation_no_initial_error", claims_key="formation_no_initial_error",
        initial_error=[0.0, 0.0, 0.0], figure_names={
            "geometry": "fig02_formation_geometry",
            "trajectory": "fig11a_formation_trajectory",
            "posture_error_F1": "fig12a_posture_error_F1",
            "posture_error_F2": "fig12b_posture_error_F2"})),
    Run("formation_initial_error", "formation.ipynb", dict(
        run_name="formation_initial_error", claims_key="formation_initial_error",
        initial_error=[0.0, -0.5, 0.0], compare_readings=True, figure_names={
            "trajectory": "fig11b_formation_trajectory_initial_error",
            "posture_error_F1": "fig13_posture_error_F1_initial_error",
            "posture_error_F2": "fig14_posture_error_F2_initial_error"})),
    Run("pdc_design", "pdc_design.ipynb", dict(
        run_name="pdc_design", controller="pdc",
        figure_names={"level_set": "fig15_pdc_level_set",
                      "lyapunov": "fig16_pdc_lyapunov_decay"})),
    # the paper-like configuration (formation_lib.studies.calibration.PAPER_LIKE): the same figure
    # numbers in figures/paper_like/, metrics as metrics/paper_like_<experiment>.json
    *(Run(f"paper_like_{key}", "paper_like.ipynb", dict(run_name=f"paper_like_{key}",
                                                        claims_key=key))
      for key in ("single_no_initial_error", "single_initial_error",
                  "formation_no_initial_error", "formation_initial_error")),
]
"""Every run of ``make figures``: the paper's figures and the short studies (append to extend)."""

STUDIES: list[Run] = [
    Run("basins_full", "basins.ipynb", dict(run_name="basins_full", n=100)),
    # the notebook's default chain run is 6 s (settled by 3.2 s) so that nbval stays short;
    # the study keeps 15 s (steady errors ~1e-9 m)
    Run("larger_formations", "larger_formations.ipynb", dict(run_name="larger_formations",
                                                             chain_t_final=15.0)),
    Run("robustness", "robustness.ipynb", dict(run_name="robustness")),
    Run("paper_calibration_full", "paper_calibration.ipynb", dict(
        run_name="paper_calibration_full", n=800, refine=3, n_each=10, top=12, progress=True)),
]
"""``make studies``: the beyond-the-paper runs that take minutes (the 100 x 100 basin maps)."""

BATCHES = {"figures": BATCH, "studies": STUDIES}


# --- where things go ------------------------------------------------------------------------

@dataclass(frozen=True)
class Paths:
    """The checkout a batch works on (``--root``; the repository by default)."""

    root: Path
    figures: Path
    report: Path
    executed: Path

    @property
    def notebooks(self) -> Path:
        return self.root / "notebooks"

    @property
    def build(self) -> Path:
        return self.root / "build"

    @property
    def staging(self) -> Path:
        return self.build / "staging"

    @property
    def lock(self) -> Path:
        return self.build / "figures_batch.lock"

    @property
    def journal(self) -> Path:
        return self.build / "publish.journal"

    @property
    def times(self) -> Path:
        return self.build / "figures_batch_times.json"

    @property
    def cache(self) -> Path:
        return self.build / "cache"


# --- helpers shared with execute_notebooks.py ------------------------------------------------

def _strip_timing(path: Path) -> None:
    """Remove papermill's and nbclient's per-run timestamps, so reruns give the same file."""
    nb = json.loads(path.read_text())
    nb.get("metadata", {}).pop("papermill", None)
    for cell in nb.get("cells", []):
        meta = cell.get("metadata", {})
        meta.pop("papermill", None)
        meta.pop("execution", None)
    path.write_text(json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n")


def _timings(path: Path, started: float, finished: float) -> str:
    """Where a run's time went, from papermill's per-cell timestamps (before they are stripped)."""
    nb = json.loads(path.read_text())
    cells = [c for c in nb.get("cells", []) if c.get("cell_type") == "code"
             and c.get("metadata", {}).get("papermill", {}).get("start_time")]
    if not cells:
        return "no cell ran"

    def ts(cell, key):
        return datetime.fromisoformat(cell["metadata"]["papermill"][key]).timestamp()

    durations = " ".join(f"{c['metadata']['papermill'].get('duration') or 0:.1f}" for c in cells)
    return (f"kernel start {ts(cells[0], 'start_time') - started:.1f} s, cells [{durations}] s, "
            f"shutdown and write {finished - ts(cells[-1], 'end_time'):.1f} s")


# --- one run ---------------------------------------------------------------------------------

class RunFailed(Exception):
    """A notebook of the batch failed; the message names the run, notebook, cell and error."""


def _execute_notebook(run: Run, notebooks: Path, output_dir: Path, out_nb: Path,
                      overrides: dict) -> None:
    """Execute ``run``'s notebook writing its figures into ``output_dir`` (no publication)."""
    import papermill as pm

    from formation_lib.runner import kernel_manager_class

    params = dict(run.parameters, **overrides)
    params["output_dir"] = str(output_dir)
    # the notebook parameter contract, before any kernel starts: unknown names, bad run names
    from formation_lib.notebook_contract import ParameterContractError, check_parameters

    try:
        check_parameters(notebooks / run.notebook, params)
    except ParameterContractError as exc:
        raise RunFailed(f"make figures: run {run.name!r} of notebooks/{run.notebook}: {exc}"
                        ) from None
    try:
        # "immediate": the kernel is killed once its last cell has finished (every file it
        # wrote is closed by then) instead of a graceful exit that costs ~1-3 s of teardown
        # IPC kernels, each with its own socket folder (formation_lib.runner: no TCP warning,
        # no port collisions between the batch's parallel kernels); launched through the
        # batch's gate (_GATE), which an interrupt closes before it kills the kernels
        pm.execute_notebook(str(notebooks / run.notebook), str(out_nb), parameters=params,
                            cwd=str(notebooks), progress_bar=False, kernel_name="python3",
                            shutdown_kernel="immediate",
                            kernel_manager_class=_gated(kernel_manager_class()))
    except pm.PapermillExecutionError as exc:
        raise RunFailed(
            f"make figures: run {run.name!r} of notebooks/{run.notebook} failed in cell "
            f"{exc.cell_index} (execution count {exc.exec_count}): {exc.ename}: "
            f"{exc.evalue}\n  parameters: {params}\n  executed notebook: {out_nb}"
        ) from None


def execute(run: Run, output_dir: Path, executed_dir: Path, overrides: dict) -> list[Path]:
    """Execute one run on its own; on success move what it wrote into ``output_dir``.

    A failure raises ``SystemExit`` naming the run and leaves ``output_dir`` untouched. (The
    batch does not use this: it stages every run and publishes the set, see the module doc.)
    """
    executed_dir.mkdir(parents=True, exist_ok=True)
    out_nb = executed_dir / f"{run.name}.ipynb"
    with tempfile.TemporaryDirectory(prefix=f"figures-{run.name}-") as staging:
        try:
            _execute_notebook(run, NOTEBOOKS, Path(staging), out_nb, overrides)
        except RunFailed as exc:
            raise SystemExit(str(exc)) from None
        finally:
            if out_nb.exists():
                _strip_timing(out_nb)
        moved = []
        for item in sorted(Path(staging).rglob("*")):
            if item.is_file():
                target = output_dir / item.relative_to(staging)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(item, target)
                moved.append(target)
        return moved


# --- the lock ---------------------------------------------------------------------------------

class BatchLock:
    """``fcntl.flock`` on ``build/figures_batch.lock``; the file says who holds it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd: int | None = None

    def holder(self) -> str:
        try:
            info = json.loads(self.path.read_text() or "{}")
        except (OSError, ValueError):
            info = {}
        if not info:
            return "an unknown process"
        return (f"pid {info.get('pid')} on {info.get('host')} ({info.get('command')}), "
                f"started {info.get('started')}")

    def acquire(self, wait: bool) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = self.holder()
            if not wait:
                os.close(fd)
                raise SystemExit(
                    f"make figures: another batch is running in this checkout: {who} holds "
                    f"{self.path}. Wait for it to finish (or pass --wait to queue behind it); "
                    "if that process is gone the lock is free already (flock dies with it)."
                ) from None
            print(f"waiting for the batch of {who} to finish ({self.path}) ...", flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        os.ftruncate(fd, 0)
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
                "started": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")}
        os.pwrite(fd, json.dumps(info).encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


# --- kernels ----------------------------------------------------------------------------------

def kill_kernels(grace: float = 3.0) -> int:
    """Kill every descendant process (the jupyter kernels and whatever they started).

    A kernel leads its own session (jupyter_client starts it with ``start_new_session``), so its
    process group is killed as a whole. Returns how many processes were signalled.
    """
    import psutil

    me = psutil.Process()
    procs = me.children(recursive=True)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for p in procs:
            try:
                if os.getpgid(p.pid) == p.pid:
                    os.killpg(p.pid, sig)
                else:
                    p.send_signal(sig)
            except (ProcessLookupError, psutil.NoSuchProcess, PermissionError):
                pass
        _, procs = psutil.wait_procs(procs, timeout=grace)
        if not procs:
            break
    return len(me.children(recursive=True))


class KernelGate:
    """The batch's kernel launches, one at a time, until :meth:`close`: after that none starts.

    An interrupt closes the gate before it kills the kernels, so the kill sees every kernel the
    batch will ever have: a run thread that was about to launch one is refused instead. Without
    it the cleanup had to wait for the run threads to end before a second sweep, and a thread
    whose kernel was killed mid-cell never ends: nbclient blocks in a socket poll without a
    timeout (its liveness check runs on the same event loop), so every Ctrl-C during a cell
    waited out the whole join deadline (10 s).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._closed = False

    def close(self) -> None:
        with self._lock:  # waits for a launch under way: its process exists after this
            self._closed = True

    @contextmanager
    def launching(self):
        with self._lock:
            if self._closed:
                raise RuntimeError("make figures: the batch is stopping; no new kernel")
            yield


_GATE = KernelGate()


def _gated(manager_class):
    """``manager_class`` whose kernel process is started through :data:`_GATE`."""

    class GatedKernelManager(manager_class):
        async def _async_launch_kernel(self, kernel_cmd, **kw):
            # the local provisioner's launch is a Popen (no await inside): the lock is held
            # for the process creation only, on this run thread's own event loop
            with _GATE.launching():
                await super()._async_launch_kernel(kernel_cmd, **kw)

    return GatedKernelManager


class BatchInterrupted(BaseException):
    """SIGINT or SIGTERM during a batch (a BaseException, like KeyboardInterrupt)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum


def _on_signal(signum, frame):
    raise BatchInterrupted(signum)


def _fault(point: str, deferred=None) -> None:
    """The fault-injection hook (see the module docstring); a no-op unless the env var names it."""
    spec = os.environ.get(FAULT_ENV, "")
    name, _, action = spec.partition(":")
    if name != point:
        return
    if action == "raise":
        raise OSError(f"injected fault at {point} ({FAULT_ENV})")
    print(f"fault point {point} reached (pid {os.getpid()})", file=sys.stderr, flush=True)
    end = time.monotonic() + float(os.environ.get("FORMATION_LIB_BATCH_FAULT_WAIT", "60"))
    while time.monotonic() < end and not (deferred is not None and deferred.arrived()):
        time.sleep(0.05)  # a non-deferred signal raises out of here


# --- the batch --------------------------------------------------------------------------------

def _schedule(runs: list[Run], times_file: Path) -> list[Run]:
    """Longest first by the last batch's durations (unknown runs first): shortest makespan."""
    try:
        known = json.loads(times_file.read_text())
    except (OSError, ValueError):
        known = {}
    return sorted(runs, key=lambda r: -known.get(r.name, float("inf")))


def _run_all(runs: list[Run], paths: Paths, stage: Path, jobs: int, overrides: dict,
             timings: bool) -> dict[str, float]:
    """Execute every run into ``stage/runs/<name>`` on ``jobs`` threads; durations by run.

    Daemon threads pulling from a queue (not a ThreadPoolExecutor, whose threads the interpreter
    joins at exit): after an interrupt the kernels are killed and a thread stuck in papermill
    cannot keep the process alive. The first failure raises here, in the main thread.
    """
    todo: queue.Queue = queue.Queue()
    for run in _schedule(runs, paths.times):
        todo.put(run)
    done: queue.Queue = queue.Queue()
    stop = threading.Event()
    total = len(runs)
    order = {r.name: k for k, r in enumerate(runs, 1)}

    def worker():
        while not stop.is_set():
            try:
                run = todo.get_nowait()
            except queue.Empty:
                return
            k = order[run.name]
            out = stage / "runs" / run.name
            out.mkdir(parents=True)
            nb = stage / "executed" / f"{run.name}.ipynb"
            t0 = time.time()
            try:
                _execute_notebook(run, paths.notebooks, out, nb, overrides)
            except BaseException as exc:  # noqa: BLE001 - handed to the main thread
                done.put((run, exc, 0.0))
                return
            t1 = time.time()
            n = sum(1 for p in out.rglob("*") if p.is_file())
            extra = f" ({_timings(nb, t0, t1)})" if timings else ""
            # the log: one line per run (and the errors)
            print(f"[{k}/{total}] {run.name} (notebooks/{run.notebook}): {n} files in "
                  f"{t1 - t0:.1f} s{extra}", flush=True)
            done.put((run, None, t1 - t0))

    threads = [threading.Thread(target=worker, daemon=True, name=f"batch-{i}")
               for i in range(max(1, min(jobs, total)))]
    for t in threads:
        t.start()
    durations: dict[str, float] = {}
    try:
        while len(durations) < total:
            try:
                run, exc, seconds = done.get(timeout=0.2)
            except queue.Empty:
                if not any(t.is_alive() for t in threads) and done.empty():
                    raise RuntimeError("make figures: the batch's workers ended early") from None
                continue
            if exc is not None:
                raise exc
            durations[run.name] = seconds
    except BaseException:
        stop.set()
        with DeferredSignals():  # a second Ctrl-C must not cut the cleanup short
            _GATE.close()  # no kernel starts after this: the sweep below sees them all
            kill_kernels()
            # the run threads are daemons; a moment for those that end on their dead kernel
            # (papermill then writes the executed notebook that _publish_executed marks
            # FAILED), not a wait for one blocked on it for good (KernelGate)
            deadline = time.monotonic() + 1.0
            for t in threads:
                t.join(timeout=max(0.0, deadline - time.monotonic()))
        raise
    return durations


def _assemble(current: Path, stage: Path, runs: list[Run]) -> tuple[Path, list[Path]]:
    """The complete new figures set: links to ``current``'s files, the runs' outputs over them.

    Staged in ``stage`` when it is on the figures' file system, else beside ``current`` (an
    exchange needs one file system). Returns the staged folder and the new files.
    """
    dev = os.stat(current.parent if not current.exists() else current).st_dev
    base = stage if os.stat(stage).st_dev == dev else current.parent
    staged = Path(tempfile.mkdtemp(prefix=f".{current.name}.staged-", dir=base))
    staged.rmdir()
    if current.exists():
        link_tree(current, staged)
    else:
        staged.mkdir()
    owner: dict[Path, str] = {}
    new = []
    for run in runs:  # batch order: deterministic
        out = stage / "runs" / run.name
        for item in sorted(out.rglob("*")):
            if not item.is_file():
                continue
            rel = item.relative_to(out)
            if rel in owner:
                raise RunFailed(f"make figures: runs {owner[rel]!r} and {run.name!r} both wrote "
                                f"{rel}; give them different figure_names / run_name")
            owner[rel] = run.name
            target = staged / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(item, target)
            new.append(target)
    return staged, new


def _publish_executed(stage: Path, executed: Path, failure: str | None) -> None:
    """Move the batch's executed notebooks to ``build/executed``, marked if the batch failed."""
    src = stage / "executed"
    executed.mkdir(parents=True, exist_ok=True)
    notebooks = sorted(src.glob("*.ipynb")) if src.exists() else []
    for old in executed.glob("*.FAILED.ipynb"):
        old.unlink()
    marker = executed / "FAILED"
    if failure is None:
        marker.unlink(missing_ok=True)
    for nb in notebooks:
        try:
            _strip_timing(nb)
        except (OSError, ValueError):
            pass  # half-written by a killed run: kept as it is, it is marked anyway
        suffix = ".ipynb" if failure is None else ".FAILED.ipynb"
        os.replace(nb, executed / f"{nb.stem}{suffix}")
    if failure is not None:
        when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        atomic_write_text(marker, (
            f"The batch of {when} did not publish: {failure}\n"
            f"figures/ and REPRODUCTION.md are those of the last successful batch; the "
            f"notebooks it executed are the *.FAILED.ipynb files here:\n"
            + "".join(f"  {nb.stem}.FAILED.ipynb\n" for nb in notebooks)))


def _write_staged(path: Path, data: bytes, like: Path) -> None:
    """Write the staged report beside its target (it is the temporary file: it only becomes the
    report by the publication's switch) and fsync it; ``report-write`` is the fault point."""
    with open(path, "wb") as fh:
        fh.write(data[:len(data) // 2])
        fh.flush()
        _fault("report-write")
        fh.write(data[len(data) // 2:])
        fh.flush()
        os.fsync(fh.fileno())
    if like.exists():
        shutil.copymode(like, path)  # the report keeps its mode across the switch


def _cleanup_leftovers(paths: Paths) -> None:
    """Under the lock: roll back a publication a hard kill cut short, then remove its staging."""
    restored = recover(paths.journal)
    if restored:
        print(f"make figures: rolled back an unfinished publication: {restored}", flush=True)
    shutil.rmtree(paths.staging, ignore_errors=True)
    for folder, name in ((paths.figures.parent, paths.figures.name),
                         (paths.report.parent, paths.report.name)):
        for leftover in folder.glob(f".{name}.staged-*"):
            shutil.rmtree(leftover) if leftover.is_dir() else leftover.unlink()
        for leftover in folder.glob(f".{name}.tmp-*"):
            leftover.unlink()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", choices=sorted(BATCHES), default="figures",
                        help="which batch to run (default: figures)")
    parser.add_argument("--only", nargs="*", help="run only these runs (by name)")
    parser.add_argument("--t-final", type=float, help="override every run's t_final [s]")
    parser.add_argument("--root", type=Path, default=ROOT,
                        help="the checkout to work on: its notebooks/, figures/, REPRODUCTION.md "
                             "and build/ (default: this repository)")
    parser.add_argument("--output-dir", type=Path, help="default: ROOT/figures")
    parser.add_argument("--executed-dir", type=Path, help="default: ROOT/build/executed")
    parser.add_argument("--no-report", action="store_true", help="skip REPRODUCTION.md")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="notebooks executed at once (default: the number of cores)")
    parser.add_argument("--wait", action="store_true",
                        help="wait for a batch already running in this checkout, not refuse")
    parser.add_argument("--recover", action="store_true",
                        help="only roll back an unfinished publication and clean up, then exit")
    parser.add_argument("--timings", action="store_true",
                        help="print each run's kernel start, cell and shutdown times")
    args = parser.parse_args(argv)
    skip_iri_grammar()  # papermill's nbformat import, ~2.5 s of CPU less (formation_lib.runner)

    root = args.root.resolve()
    paths = Paths(root=root, figures=(args.output_dir or root / "figures").resolve(),
                  report=root / "REPRODUCTION.md",
                  executed=(args.executed_dir or root / "build" / "executed").resolve())
    batch = BATCHES[args.batch]
    runs = [r for r in batch if not args.only or r.name in args.only]
    unknown = set(args.only or ()) - {r.name for r in batch}
    if unknown:
        parser.error(f"unknown runs {sorted(unknown)}; the batch has {[r.name for r in batch]}")
    overrides = {} if args.t_final is None else {"t_final": args.t_final}

    lock = BatchLock(paths.lock)
    lock.acquire(wait=args.wait)
    previous = {sig: signal.signal(sig, _on_signal) for sig in DeferredSignals.SIGNALS}
    stage = None
    try:
        _cleanup_leftovers(paths)
        if args.recover:
            return 0
        started = time.perf_counter()
        paths.staging.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f"{args.batch}-", dir=paths.staging))
        (stage / "executed").mkdir()
        committed = False
        os.environ.setdefault("FORMATION_LIB_CACHE_DIR", str(paths.cache))  # for the kernels
        # no progress bars or compile notices in the batch's kernels: they would clutter the
        # executed notebooks and the log
        os.environ.setdefault("FORMATION_LIB_PROGRESS", "0")
        os.environ.setdefault("FORMATION_LIB_COMPILE_NOTICE", "0")
        # what the kernels write is committed: rounded, round-off as bounds (committed.committed)
        os.environ[COMMITTED_ENV] = "1"
        try:
            durations = _run_all(runs, paths, stage, args.jobs, overrides, args.timings)
            _fault("after-stage")
            t_pub = time.perf_counter()
            staged, new = _assemble(paths.figures, stage, runs)
            fsync_tree(new)
            pub = Publication(paths.journal).add(staged, paths.figures)
            if not args.no_report:
                from write_reproduction import render_report

                text = render_report(staged, paths.report, published_figures_dir=paths.figures)
                staged_report = paths.report.with_name(f".{paths.report.name}.staged-"
                                                       f"{stage.name}")
                _write_staged(staged_report, text.encode(), like=paths.report)
                pub.add(staged_report, paths.report)
            with DeferredSignals() as deferred:
                pub.commit(interrupted=deferred.arrived,
                           between=lambda name: _fault("mid-publish", deferred)
                           if name == paths.figures.name else None)
                committed = True
                if deferred.pending:  # arrived after the commit point: the set is published
                    raise BatchInterrupted(deferred.pending[0])
        except PublicationInterrupted as exc:
            signum = deferred.pending[0] if deferred.pending else signal.SIGINT
            _publish_executed(stage, paths.executed, f"{exc} ({signal.Signals(signum).name})")
            print(f"make figures: {signal.Signals(signum).name} during the publication: rolled "
                  "back, figures/ and REPRODUCTION.md unchanged", file=sys.stderr)
            return 128 + signum
        except (BatchInterrupted, KeyboardInterrupt) as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            name = signal.Signals(signum).name
            if committed:
                _publish_executed(stage, paths.executed, None)
                print(f"make figures: {name} after the new set was published", file=sys.stderr)
            else:
                _publish_executed(stage, paths.executed, f"interrupted by {name}")
                print(f"make figures: interrupted by {name}; figures/ and REPRODUCTION.md are "
                      "unchanged", file=sys.stderr)
            return 128 + signum
        except RunFailed as exc:
            _publish_executed(stage, paths.executed, str(exc).splitlines()[0])
            print(str(exc), file=sys.stderr)
            print("make figures: nothing published; figures/ and REPRODUCTION.md are unchanged",
                  file=sys.stderr)
            return 1
        except BaseException as exc:
            if not committed:
                _publish_executed(stage, paths.executed, f"{type(exc).__name__}: {exc}")
            raise
        _publish_executed(stage, paths.executed, None)
        known = {}
        try:
            known = json.loads(paths.times.read_text())
        except (OSError, ValueError):
            pass
        atomic_write_text(paths.times, json.dumps({**known, **durations}, indent=1,
                                                  sort_keys=True) + "\n")
        shown = paths.report.relative_to(root) if not args.no_report else None
        print(f"make figures: {len(runs)} runs in {time.perf_counter() - started:.1f} s; "
              f"published {len(new)} new files into {paths.figures}"
              + (f" and {shown}" if shown else "")
              + f" ({time.perf_counter() - t_pub:.2f} s)")
        return 0
    finally:
        try:
            with DeferredSignals():  # a signal now is delivered once the cleanup is done
                kill_kernels()
                if stage is not None:
                    shutil.rmtree(stage, ignore_errors=True)
                for target in (paths.report, paths.figures):  # staged beside their targets
                    for leftover in target.parent.glob(f".{target.name}.staged-*"):
                        shutil.rmtree(leftover) if leftover.is_dir() else leftover.unlink()
                lock.release()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


sys.path.insert(0, str(Path(__file__).resolve().parent))
from formation_lib.committed import COMMITTED_ENV  # noqa: E402
from formation_lib.publish import (  # noqa: E402
    DeferredSignals,
    Publication,
    PublicationInterrupted,
    atomic_write_text,
    fsync_tree,
    link_tree,
    recover,
)
from formation_lib.runner import skip_iri_grammar  # noqa: E402

if __name__ == "__main__":
    try:
        sys.exit(main())
    except BatchInterrupted as exc:  # a second signal during the cleanup (which has finished)
        print(f"make figures: {exc}", file=sys.stderr)
        sys.exit(128 + exc.signum)
