"""Every erratum and open choice points at something that exists (no dangling references)."""

import ast
import importlib
from pathlib import Path

import pytest

from formation_lib.analysis.errata import ERRATA, OPEN_CHOICES

ROOT = Path(__file__).resolve().parent.parent


def _test_functions(path: Path) -> set[str]:
    """Names of the module-level test functions of a test file (parsed, not imported)."""
    tree = ast.parse(path.read_text())
    return {node.name for node in tree.body
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}


@pytest.mark.parametrize("erratum", ERRATA, ids=[e.where for e in ERRATA])
def test_erratum_names_an_existing_test(erratum):
    if erratum.test == "-":
        pytest.skip("a wording fix (units, captions) has nothing to test")
    for ref in erratum.test.split(", "):
        path, sep, name = ref.partition("::")
        # a file alone says nothing about which of its tests checks the erratum
        assert sep and name, f"{ref} names a file, not a test (file::test_name)"
        assert (ROOT / path).is_file(), f"{path} does not exist"
        assert name in _test_functions(ROOT / path), f"{ref} is not a test function"


@pytest.mark.parametrize("choice", OPEN_CHOICES, ids=[c[0] for c in OPEN_CHOICES])
def test_open_choice_names_an_existing_object(choice):
    # the longest importable prefix is the module, the rest an attribute of it
    parts = choice[2].split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        break
    else:
        raise AssertionError(f"{choice[2]} names no module")
    for attr in parts[k:]:
        assert hasattr(obj, attr), f"{choice[2]} does not exist"
        obj = getattr(obj, attr)
