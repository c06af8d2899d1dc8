"""The package's layering is enforced, its import is light, and it installs like a library."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([str(LINT), "--config", str(cwd / "pyproject.toml")], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_layers_contract_holds():
    out = _lint(ROOT, ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def test_an_upward_import_breaks_the_contract(tmp_path):
    # the same contract on a copy of the package in which the robot layer imports the studies
    shutil.copytree(ROOT / "formation_lib", tmp_path / "formation_lib",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    params = tmp_path / "formation_lib" / "robot" / "params.py"
    params.write_text(params.read_text() + "\nfrom formation_lib.studies import experiments\n")
    out = _lint(tmp_path, tmp_path)
    assert out.returncode != 0
    assert "formation_lib.robot.params -> formation_lib.studies.experiments" in out.stdout


def test_import_is_light():
    # the public names are lazy: importing the package loads neither cvxpy, numba nor matplotlib
    code = ("import sys, formation_lib; heavy = {'cvxpy', 'numba', 'matplotlib', 'scipy'} & "
            "set(sys.modules); print(sorted(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_public_api_names_resolve():
    import formation_lib

    for name in formation_lib.__all__:
        assert getattr(formation_lib, name) is not None, name


QUICK_EXAMPLE = textwrap.dedent("""
    from formation_lib import circle, simulate, tracking_metrics
    result = simulate(circle(radius=2.0, speed=0.5), t_final=5.0, initial_error=(0.0, -0.5, 0.0))
    import formation_lib, os
    print(formation_lib.__file__)
    print(round(tracking_metrics(result).robot("robot0")["max_position_error_m"], 3))
    from formation_lib.sim import engine
    stats = engine._builtin_kernel().stats  # the scalar kernel's disk-cache loads and misses
    print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
    try:  # the package folder itself must refuse a write (else the test proves nothing)
        open(os.path.join(os.path.dirname(formation_lib.__file__), "probe"), "w").close()
        print("written")
    except PermissionError:
        print("refused")
""")

NOBODY = 65534  # uid and gid of nobody/nogroup (Debian, Ubuntu, Fedora, Alpine)


def _unprivileged(argv: list[str]) -> list[str]:
    """``argv`` as user nobody when the suite runs as root (root writes through any chmod).

    ``setpriv`` drops to nobody keeping only CAP_DAC_READ_SEARCH (reading and searching any
    folder: the interpreter may live under /root, mode 0700), never CAP_DAC_OVERRIDE: file
    modes bind every write, as for any user. As a user already, ``argv`` unchanged.
    """
    if os.getuid() != 0:
        return argv
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv (util-linux): cannot drop privileges")
    return [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups",
            "--inh-caps=-all,+dac_read_search", "--ambient-caps=+dac_read_search", *argv]


def _seed_kernel_cache(target: Path, cache: Path) -> bool:
    """Copy this checkout's warm kernel cache to where numba looks for the installed copy's.

    numba keeps a source file's entries in ``<NUMBA cache dir>/<folder>_<sha1 of the source
    folder's absolute path>`` and stamps them with a hash of the source's content
    (``numba/core/caching.py``: ``get_suitable_cache_subpath``, ``_hash_source_file``); the
    entries' keys are the signature, the CPU and the function's bytecode. The installed sources
    are byte copies of the checkout's, so the checkout's entries (written by ``make test``'s
    warm-up) load for the installed copy once they are in the folder its path gives. False
    when the checkout's cache holds no scalar kernel (the test then compiles it cold).
    """
    from numba.core.caching import _CacheLocator

    from formation_lib import circle, simulate
    from formation_lib.sim import engine

    # the checkout's entries made fresh first: a no-op in a worker that ran the kernel already,
    # a load when the cache is warm, a compile after an edit of the kernel's sources (a stale
    # entry copied would be a miss in the installed copy, which the test counts as a failure)
    simulate(circle(), t_final=0.01)

    def folder(root: Path) -> str:
        return _CacheLocator.get_suitable_cache_subpath(str(root / "formation_lib" / "sim"
                                                            / "_kernel.py"))

    ours = Path(engine._user_root()) / folder(ROOT)
    if not any(ours.glob("_kernel.kernel-*.nbi")):
        return False
    theirs = cache / "formation_lib" / "numba" / Path(engine._user_root()).name / folder(target)
    shutil.copytree(ours, theirs)
    return True


def test_installed_read_only_outside_the_repository():
    # a regular (non-editable) install of the package into a folder made read-only, used from a
    # folder outside the checkout by a user who cannot write it (nobody, when the suite runs as
    # root): the numba cache must be looked up in (and written to) the user's cache, never the
    # package. The user's cache is seeded with this checkout's warm kernels (_seed_kernel_cache):
    # the run then loads the scalar kernel from the user's cache (~1 s) instead of compiling it
    # (~18 s of CPU). What this no longer runs when seeded: a cold compile and its save by that
    # user; the save goes through the same locator (numba's UserProvidedCacheLocator, folder
    # set by engine.compiled_module), and a cold compile into a fresh cache is what make test's
    # warm-up does on a clean clone (CI).
    base = Path(tempfile.mkdtemp(prefix="formation_lib-ro-"))  # not tmp_path: 0700 for root
    try:
        base.chmod(0o755)
        target = base / "site"
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                        "--no-build-isolation", "--target", str(target), str(ROOT)], check=True,
                       capture_output=True, timeout=300)
        for path in target.rglob("*"):
            path.chmod(path.stat().st_mode & ~0o222)
        work, cache = base / "work", base / "cache"
        for folder in (work, cache):  # the user's own folders: writable by that user
            folder.mkdir()
            if os.getuid() == 0:
                os.chown(folder, NOBODY, NOBODY)
        seeded = _seed_kernel_cache(target, cache)
        if os.getuid() == 0:
            for path in cache.rglob("*"):
                os.chown(path, NOBODY, NOBODY)
        env = {**os.environ, "PYTHONPATH": str(target), "XDG_CACHE_HOME": str(cache),
               "HOME": str(work)}
        env.pop("NUMBA_CACHE_DIR", None)
        out = subprocess.run(_unprivileged([sys.executable, "-c", QUICK_EXAMPLE]), cwd=work,
                             env=env, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        where, peak, hits, misses, probe = out.stdout.split()
        assert Path(where).is_relative_to(target)
        assert probe == "refused", "the package folder was writable: nothing was tested"
        assert float(peak) == pytest.approx(0.5)  # the initial lateral error is the peak
        if seeded:  # found in the user's cache, at the folder the installed path gives
            assert int(hits) >= 1 and int(misses) == 0, (
                f"the seeded kernel was not loaded (hits, misses = {hits}, {misses}): numba's "
                "cache layout is not the one _seed_kernel_cache copies into")
        else:  # compiled cold and saved into the user's cache
            assert int(misses) == 1
            assert any((cache / "formation_lib" / "numba").rglob("_kernel.kernel-*.nbi"))
        assert not list(target.rglob("*.nbi")), "numba wrote its cache into the package"
    finally:
        for path in (base / "site").rglob("*"):
            path.chmod(path.stat().st_mode | 0o200)
        shutil.rmtree(base, ignore_errors=True)
