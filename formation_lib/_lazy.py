"""Modules imported on first use.

``cvxpy`` costs ~2 s of import (half of a notebook kernel's start-up); a run whose LMI designs come
from the stored designs (:mod:`formation_lib.control.stored`, every default run) or the opt-in
disk cache (:mod:`formation_lib.diskcache`) never solves an LMI, so it need not pay it.
``from formation_lib._lazy import cvxpy as cp`` gives an object whose attributes are cvxpy's,
imported at the first attribute access.
"""

from __future__ import annotations

import importlib
from types import ModuleType


class LazyModule:
    """Stands for the module ``name``; imports it at the first attribute access."""

    def __init__(self, name: str) -> None:
        self._name = name

    def _module(self) -> ModuleType:
        return importlib.import_module(self._name)  # sys.modules caches it after the first

    def __getattr__(self, attr: str):
        return getattr(self._module(), attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"


cvxpy = LazyModule("cvxpy")
