"""ARCHITECTURE.md names files that exist and every registered curve, law, notebook and figure
module; the plots-only-in-viz contract catches a matplotlib import elsewhere."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from formation_lib._compiled import CURVE_KIND
from formation_lib.control.factory import CONTROLLER_NAMES

ROOT = Path(__file__).resolve().parent.parent
TEXT = (ROOT / "ARCHITECTURE.md").read_text()
LINT = Path(sys.executable).with_name("lint-imports")


def _section(title: str) -> str:
    """The text of the ``**<title>**`` list, up to the next bold title or the end."""
    start = TEXT.index(f"**{title}**")
    end = TEXT.find("\n**", start + 1)
    return TEXT[start:] if end < 0 else TEXT[start:end]


def _registered(title: str) -> set[str]:
    head = _section(title).splitlines()[0]
    return {n.strip() for n in re.search(r"\((?:registered|[a-z ]+):([^)]*)\)", head)
            .group(1).split(",")}


def test_every_listed_path_exists():
    paths = set(re.findall(r"`((?:formation_lib|tests|notebooks|scripts)/[^`*]*)`", TEXT))
    assert len(paths) > 20  # the lists were read
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"ARCHITECTURE.md names files that do not exist: {missing}"


def test_the_curve_and_law_lists_are_complete():
    assert _registered("a curve") == set(CURVE_KIND)
    assert _registered("a law") == set(CONTROLLER_NAMES)


def test_the_study_list_names_every_notebook():
    notebooks = {p.stem for p in (ROOT / "notebooks").glob("*.ipynb")}
    assert _registered("a study") == notebooks


def test_the_figure_list_names_every_viz_module():
    modules = {p.stem for p in (ROOT / "formation_lib" / "viz").glob("*.py")
               if p.stem != "__init__"}
    assert _registered("a figure") == modules


def test_a_matplotlib_import_outside_viz_breaks_the_contract(tmp_path):
    shutil.copytree(ROOT / "formation_lib", tmp_path / "formation_lib",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    module = tmp_path / "formation_lib" / "studies" / "basins.py"
    module.write_text(module.read_text() + "\nimport matplotlib.pyplot as plt\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run([str(LINT), "--no-cache", "--config", str(tmp_path / "pyproject.toml")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    assert "formation_lib.studies.basins -> matplotlib" in out.stdout
