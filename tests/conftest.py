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
# would be the tail that the other worker waits for. FIRST: the units measured longest (idle
# machine, make test of 1220fa9 with --durations, the unit tests' own units re-measured after
# issue 20 item 6: 20-120 s each; test_pdc ~9 s since its make_controller_names lost a ~12-s SCS
# fallback), longest first; then every unit with a notebook or slow test;
# then the rest in file order. test_scenarios' Kanayama-LMI sweeps and test_pdc's literal
# verdict are units of their own (xdist_group marks there), so neither module is one long tail.
FIRST = ("tests/test_portability.py", "tests/test_studies.py", "tests/test_batch_faults.py",
         "tests/test_notebooks.py", "scenarios[kanayama-lmi]",
         "run_command[pdc_design]", "tests/test_run_command.py", "tests/test_architecture.py",
         "tests/test_bad_inputs.py", "tests/test_engine.py", "tests/test_vkernel.py",
         "tests/test_scenarios.py", "tests/test_stored_designs.py", "tests/test_pdc.py",
         "run_command[single_robot]", "pdc[literal]")


def _group(item) -> str:
    mark = item.get_closest_marker("xdist_group")
    if mark is not None:
        return str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
    return item.nodeid.split("::", 1)[0]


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
        heavy = any(i.get_closest_marker("notebook") or i.get_closest_marker("slow")
                    for i in groups[name])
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
