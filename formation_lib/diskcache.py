"""An opt-in disk cache for slow, deterministic analyses (e.g. the paper-literal LMI verdict).

Off unless ``FORMATION_LIB_CACHE_DIR`` names a folder: library calls, tests and notebooks run by
hand compute everything, as before. ``make figures`` sets it to ``build/cache`` for its kernels,
so the ~10 s literal verdict (:func:`formation_lib.studies.literal_verdict.literal_verdict`) is
solved once per code version
instead of once per batch.

A result is stored under a key that covers everything it can depend on: the function's qualified
name, the ``repr`` of its arguments (frozen dataclasses of floats and strings, whose ``repr`` is
exact), the sha256 of every ``.py`` file of the package (any code change invalidates every
entry), and the Python, platform and numerical packages' versions. The value is pickled exactly
(numpy arrays bit for bit), so a cached result prints and plots the same bytes as a computed one;
arrays that were read-only are read-only again after loading. Entries are written atomically; an
unreadable entry is recomputed and rewritten.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import os
import pickle
import platform
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from formation_lib.publish import atomic_write_bytes

ENV = "FORMATION_LIB_CACHE_DIR"
_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "scs", "numba", "llvmlite")

T = TypeVar("T")


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """sha256 over the package's sources and the versions its numbers depend on."""
    h = hashlib.sha256()
    package = Path(__file__).resolve().parent
    for path in sorted(package.rglob("*.py")):
        h.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(f"{sys.version}|{platform.machine()}|{platform.platform()}".encode())
    for name in _PACKAGES:
        try:
            version = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            version = "-"
        h.update(f"|{name}={version}".encode())
    return h.hexdigest()


def _readonly_fields(value) -> list[str]:
    if not dataclasses.is_dataclass(value):
        return []
    return [f.name for f in dataclasses.fields(value)
            if isinstance(getattr(value, f.name), np.ndarray)
            and not getattr(value, f.name).flags.writeable]


def disk_cached(func: Callable[..., T]) -> Callable[..., T]:
    """Cache ``func``'s results on disk when ``FORMATION_LIB_CACHE_DIR`` is set (see the module)."""

    signature = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        folder = os.environ.get(ENV)
        if not folder:
            return func(*args, **kwargs)
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()  # f() and f(default) are one entry
        key = hashlib.sha256(repr((func.__module__, func.__qualname__,
                                   sorted(bound.arguments.items()),
                                   code_version())).encode()).hexdigest()
        path = Path(folder) / f"{func.__qualname__}-{key[:32]}.pickle"
        try:
            with open(path, "rb") as fh:
                value, readonly = pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, ValueError, TypeError,
                AttributeError, ImportError):
            value = func(*args, **kwargs)
            Path(folder).mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, pickle.dumps((value, _readonly_fields(value)),
                                                  protocol=pickle.HIGHEST_PROTOCOL))
            return value
        for name in readonly:
            getattr(value, name).flags.writeable = False
        return value

    return wrapper
