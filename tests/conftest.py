"""Shared test setup: a non-interactive matplotlib backend, seeded generators, and a snapshot of
the repository for tests that must leave it unchanged."""

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

# Every test process that imports nbformat (papermill, the notebook tests) would otherwise build
# jsonschema's IRI grammar (~2.5 s of CPU each); the notebook schemas use no IRI format, so
# nothing a test checks changes. Here once, so no test file's import order decides it.
from formation_lib.runner import skip_iri_grammar  # noqa: E402

skip_iri_grammar()


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with a fixed seed, so every test draws the same numbers every run."""
    return np.random.default_rng(20261213)


ROOT = Path(__file__).resolve().parent.parent


def _repository_state() -> dict[str, str]:
    """sha256 of every tracked file and of every file under figures/, plus git's status."""
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                             check=True).stdout.decode().split("\0")
    paths = {p for p in tracked if p} | {str(p.relative_to(ROOT))
                                          for p in (ROOT / "figures").rglob("*") if p.is_file()}
    state = {p: hashlib.sha256((ROOT / p).read_bytes()).hexdigest()
             for p in sorted(paths) if (ROOT / p).is_file()}
    state["<git status>"] = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT,
        capture_output=True, text=True, check=True).stdout
    return state


@pytest.fixture
def repository_state():
    """``repository_state()`` -> a snapshot to compare before and after a run."""
    return _repository_state


# --- scheduling over the xdist workers (``make test``: ``-n 2 --dist loadgroup``) --------------
# Each test file is one work unit, as with ``--dist loadfile`` (module fixtures are computed once),
# unless its tests carry their own ``xdist_group`` mark: test_run_command's ten notebook runs are
# split that way, or one worker would run all of them. xdist hands the units out in collection
# order to whichever worker asks next, so the longest units go first: a long unit started last
# would be the tail that the other worker waits for. FIRST: every unit measured at 3 s or more
# (idle machine, `make test` of 4a644f1 with --durations=0; the nbval cells split by notebook
# from a run with per-worker time stamps; re-measured at e9e9f91 for the units the last
# change moved: test_batch_faults 44 s, test_notebooks 30 s, test_architecture 3 s, test_animation
# under 3 s), longest first
# (longest-processing-time order); then every other unit with a notebook or slow test; then the
# rest, each under ~3 s, in file order. The small units at the end are what evens out the two
# workers: replayed through xdist's rule (a worker is sent its next unit when at most 2 of its
# tests are pending), the measured durations end the two workers within 0.3 s of each other
# (median over +-30 % random changes of every unit; 90 % within 0.7 s), where the order before
# (18 units, test_sweep's 12 s among the file-order rest) left 5-7 s of one worker idle.
# test_scenarios' Kanayama-LMI sweeps and test_pdc's literal verdict carry xdist_group marks, so
# neither module is one long tail. xdist reads a group name
# ending in "]" (``scenarios[kanayama-lmi]``, ``run_command[...]``, ``pdc[literal]``) as part of
# a parametrised id, not as a group (``LoadGroupScheduling._split_scope`` compares the positions
# of "@" and "]"), so each of those tests is a unit by itself, which is what they need here: the
# name still places them in FIRST. Re-rank after a change that moves a unit by ~5 s or more.
FIRST = ("tests/test_batch_faults.py", "tests/test_notebooks.py", "nbval:larger_formations",
         "scenarios[kanayama-lmi]", "tests/test_studies.py", "tests/test_portability.py",
         "nbval:paper_calibration", "tests/test_scenarios.py",
         "tests/test_engine.py", "tests/test_bad_inputs.py", "tests/test_stored_designs.py",
         "tests/test_vkernel.py", "nbval:single_robot", "nbval:basins", "tests/test_sweep.py",
         "tests/test_pdc.py", "run_command[pdc_design]", "nbval:explore",
         "tests/test_env_stamp.py", "tests/test_literal_certificate.py",
         "tests/test_run_command.py", "tests/test_certification.py", "nbval:paper_like",
         "tests/test_formation.py", "tests/test_dynamics_derivation.py", "nbval:robustness",
         "tests/test_simulate.py", "run_command[robustness]", "tests/test_architecture.py",
         "nbval:pdc_design", "tests/test_fuzzy_walk.py")


def _group(item) -> str:
    mark = item.get_closest_marker("xdist_group")
    if mark is not None:
        return str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
    return _nbval_group(item) or item.nodeid.split("::", 1)[0]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    if not getattr(config.option, "loadgroup", False):  # in ``--dist loadgroup``'s workers only
        return
    groups: dict[str, list] = {}
    for item in items:
        name = _group(item)
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(name))
        groups.setdefault(name, []).append(item)

    def rank(name: str) -> tuple[int, int]:
        if name in FIRST:
            return (0, FIRST.index(name))
        heavy = name.startswith("nbval:") or any(
            i.get_closest_marker("notebook") or i.get_closest_marker("slow") for i in groups[name])
        return (1 if heavy else 2, 0)

    items[:] = [i for name in sorted(groups, key=rank) for i in groups[name]]


# --- one disk cache for the whole run ------------------------------------------------------------
# The slow deterministic solves (formation_lib.diskcache: the paper-literal verdict, ~10-20 s, and
# each PDC design) are otherwise repeated by every worker and every notebook kernel the suite
# starts (test_pdc, test_notebooks, test_run_command, test_portability's batch...). A fresh
# folder per run, made by the controller before the workers start (they and their kernels
# inherit it): every solve still runs once per run, on today's code (the key covers every source
# file), and is read back bit for bit after that. A folder given by the caller is kept.
_OWN_CACHE = []


def pytest_configure(config):
    if os.environ.get("PYTEST_XDIST_WORKER") or os.environ.get("FORMATION_LIB_CACHE_DIR"):
        return
    folder = tempfile.mkdtemp(prefix="formation_lib-test-cache-")
    os.environ["FORMATION_LIB_CACHE_DIR"] = folder
    _OWN_CACHE.append(folder)


def pytest_unconfigure(config):
    while _OWN_CACHE:
        shutil.rmtree(_OWN_CACHE.pop(), ignore_errors=True)
        os.environ.pop("FORMATION_LIB_CACHE_DIR", None)


# --- nbval in the same session (fastproc, issue 20 item 6; `make test`) --------------------------
# `make test` runs the unit tests and nbval (over copies of the committed notebooks) as one pytest
# session on the same workers: one start-up instead of two, and the notebooks pack with the unit
# tests instead of running after them with one worker idle at the end. What that needs:
# - a notebook's cells stay on one worker, in order: one xdist group per notebook
#   (``nbval:<stem>``, ranked by FIRST above like any unit; not ``[...]``: xdist takes a name
#   that ends in "]" for a parametrize id and makes every test of it a unit of its own);
# - nbval's kernels must not inherit MPLBACKEND=Agg (set above and by the Makefile for the
#   tests): the committed outputs hold the inline backend's images, so an Agg kernel would print
#   figure reprs instead and fail every plotting cell; and they get FORMATION_LIB_COMPILE_NOTICE=0
#   (what the separate nbval session had), the unit tests keep the notice;
# - "no notebook cell collected" must still fail (pytest's exit 5 cannot say it when the unit
#   tests were collected): with --nbval, a collection without a notebook cell is an error.


def _nbval_group(item) -> str | None:
    path = getattr(item, "path", None)
    return f"nbval:{path.stem}" if path is not None and path.suffix == ".ipynb" else None


def _kernels_without_agg() -> None:
    try:
        from nbval import kernel as nbval_kernel
    except ImportError:  # nbval not installed: nothing to start
        return
    start = nbval_kernel.start_new_kernel
    if getattr(start, "_formation_lib", False):
        return

    def start_new_kernel(*args, **kwargs):
        env = dict(kwargs.pop("env", None) or os.environ)
        env.pop("MPLBACKEND", None)  # the kernel's own default: ipykernel's inline backend
        # a cold numba cache's one-line compile notice would be a cell output nbval compares
        env["FORMATION_LIB_COMPILE_NOTICE"] = "0"
        return start(*args, env=env, **kwargs)

    start_new_kernel._formation_lib = True
    nbval_kernel.start_new_kernel = start_new_kernel  # RunningKernel looks it up here


# - one kernel per worker for all its notebooks (fast4): a new kernel costs ~5 s of CPU before
#   a notebook's first cell does its own work (interpreter, ipykernel, then the library,
#   matplotlib and numba's cached kernels, imported by nearly every notebook; nbval over the 9
#   notebooks on 2 workers, measured: 148.8 -> 108.6 CPU s). Between notebooks the kernel gets
#   what a new one would have: a new session (user namespace, history and execution count cleared),
#   every figure closed, the rcParams and warning filters of the fresh kernel restored (which
#   also forgets the warnings already shown, so a warning a notebook prints is printed again),
#   and the notebook's folder as working folder. Imported modules stay (the library keeps no
#   state between calls but caches of deterministic results). A kernel that died or does not
#   answer the reset is replaced by a new one.
_NBVAL_WARM = """\
import sys, types, warnings
import matplotlib, matplotlib.pyplot
sys.modules["_formation_lib_nbval"] = types.SimpleNamespace(
    rc=matplotlib.rcParams.copy(), filters=list(warnings.filters))
"""
_NBVAL_RESET = """\
import os as _os, sys as _sys, warnings as _warnings
import matplotlib as _mpl, matplotlib.pyplot as _plt
_plt.close("all")
_fresh = _sys.modules["_formation_lib_nbval"]
_mpl.rcParams.update(_fresh.rc)
_warnings.resetwarnings()  # a new filter version: every module's record of shown warnings
_warnings.filters[:] = _fresh.filters  # is dropped at its next warning
_os.chdir({cwd!r})
get_ipython().reset(new_session=True)
"""
_NBVAL_POOL: list = []


def _shared_nbval_kernels() -> None:
    try:
        from nbval import plugin as nbval_plugin
    except ImportError:
        return
    base = nbval_plugin.RunningKernel
    if getattr(base, "_formation_lib", False):
        return

    class SharedKernel(base):
        """nbval's kernel, kept for the next notebook of this worker (``stop`` pools it)."""

        _formation_lib = True

        def __new__(cls, kernel_name, cwd=None, startup_timeout=60):
            while _NBVAL_POOL:
                kernel = _NBVAL_POOL.pop()
                if kernel.is_alive() and kernel.kernel_name == kernel_name:
                    try:
                        kernel.run_silently(_NBVAL_RESET.format(cwd=cwd or os.getcwd()))
                        return kernel  # __init__ below sees it started
                    except Exception:  # noqa: BLE001 - a kernel that cannot reset: a new one
                        pass
                kernel.shut_down()
            return super().__new__(cls)

        def __init__(self, kernel_name, cwd=None, startup_timeout=60):
            if getattr(self, "kernel_name", None) is not None:
                return
            super().__init__(kernel_name, cwd=cwd, startup_timeout=startup_timeout)
            self.kernel_name = kernel_name
            self.run_silently(_NBVAL_WARM)

        def run_silently(self, code: str, timeout: float = 120.0) -> None:
            msg_id = self.kc.execute(code, silent=True, store_history=False)
            while True:
                reply = self.get_message(stream="shell", timeout=timeout)
                if reply["parent_header"].get("msg_id") == msg_id:
                    break
            self.await_idle(msg_id, timeout)  # its iopub messages consumed
            if reply["content"]["status"] != "ok":
                raise RuntimeError(f"kernel reset failed: {reply['content'].get('evalue')}")

        def stop(self):
            _NBVAL_POOL.append(self)

        def shut_down(self):
            if self.is_alive():
                base.stop(self)

    nbval_plugin.RunningKernel = SharedKernel  # IPyNbFile.setup looks it up here


def pytest_sessionstart(session):
    if getattr(session.config.option, "nbval", False):
        _kernels_without_agg()
        _shared_nbval_kernels()


def pytest_sessionfinish(session):
    while _NBVAL_POOL:
        _NBVAL_POOL.pop().shut_down()


def pytest_collection_finish(session):
    config = session.config
    if not getattr(config.option, "nbval", False):
        return
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        return  # the xdist controller collects nothing; its workers check
    if not any(_nbval_group(item) for item in session.items):
        raise pytest.UsageError("--nbval: no notebook cell was collected (no notebook given, or "
                                "none found): the notebooks' committed outputs went unchecked")
