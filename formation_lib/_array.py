"""Small array helpers shared by the modules (private)."""

from __future__ import annotations

import numpy as np

from formation_lib.checks import is_real, real_array

__all__ = ["stack_last", "is_real", "publish_mode", "as_float_array", "broadcast_named"]


def stack_last(arrays) -> np.ndarray:
    """``np.stack(arrays, axis=-1)``, about four times cheaper for the small arrays of a step.

    The simulator calls this a dozen times per RK4 stage, where ``np.stack``'s generality costs
    more than the arithmetic; the result may be a transposed view.
    """
    out = np.array(arrays, dtype=float)
    return out.T if out.ndim <= 2 else np.moveaxis(out, 0, -1)


def publish_mode(path) -> None:
    """Give a file made by ``tempfile.mkstemp`` (mode 0600) the usual ``0666 & ~umask`` mode."""
    import os

    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def as_float_array(name: str, value, accepted: str) -> np.ndarray:
    """``np.asarray(value, float)``, refusing by name what is not numbers
    (:func:`formation_lib.checks.real_array` without its finiteness check)."""
    return real_array(name, value, accepted, finite=False)


def broadcast_named(**arrays) -> list[np.ndarray]:
    """``np.broadcast_arrays`` of per-robot parameters, naming them when lengths differ."""
    try:
        return np.broadcast_arrays(*arrays.values())
    except ValueError:
        sizes = ", ".join(f"{k} has {np.shape(v)[0] if np.ndim(v) else 1} values"
                          for k, v in arrays.items())
        raise ValueError(f"per-robot parameters must have one value each or the same number "
                         f"of values (one per robot): {sizes}") from None
