"""Argument checks shared by every layer: one rule per kind of value, one message format.

Every check takes the argument's ``name`` (as the caller spells it, e.g. ``"RobotParams.R"``)
and raises naming it, the value given and what is accepted: ``TypeError`` for an object of the
wrong kind where the kind is the point (a controller, a flag), ``ValueError`` for a number that
is not a finite real or lies out of its bounds (the message forms the tests match).

The rule for numbers (one for the whole package): a *real* is any ``numbers.Real`` -- Python
``int`` and ``float`` and every numpy integer and floating scalar, ``np.float32(2.0)``
included -- except ``bool`` and ``np.bool_`` (a flag passed where a number belongs is a
mistake, not a 0 or 1); it is returned as a Python ``float``, so that equality, hashing and
``repr`` do not depend on the type the caller happened to hold. Strings are refused (numpy
would parse ``"2"`` as 2.0).

Parameter dataclasses declare their units and bounds once, as field metadata
(:func:`quantity`), and validate with :func:`check_fields` in ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["Bounds", "POSITIVE", "NONNEGATIVE", "quantity", "units", "check_fields", "given",
           "is_real", "real", "real_array",
           "real_pair", "per_robot", "choice", "integer", "flag"]


def is_real(value) -> bool:
    """True for real numbers (Python or numpy), False for bools, strings, None and arrays."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def given(value) -> str:
    """``type repr`` of a value for a message, its repr cut to 80 characters."""
    text = repr(value)
    text = text if len(text) <= 80 else text[:77] + "..."
    return f"{type(value).__name__} {text}"


@dataclass(frozen=True)
class Bounds:
    """An interval of accepted values: ``gt``/``ge`` below, ``lt``/``le`` above (None: open)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def holds(self, x) -> bool | np.ndarray:
        ok = np.ones(np.shape(x), dtype=bool) if np.ndim(x) else True
        if self.gt is not None:
            ok = ok & (x > self.gt)
        if self.ge is not None:
            ok = ok & (x >= self.ge)
        if self.lt is not None:
            ok = ok & (x < self.lt)
        if self.le is not None:
            ok = ok & (x <= self.le)
        return ok

    def text(self, unit: str = "") -> str:
        """``"> 0 [m]"``, ``">= 0 and <= 1"``, or ``""`` for no bound."""
        parts = [f"{op} {v:g}" for op, v in ((">", self.gt), (">=", self.ge), ("<", self.lt),
                                             ("<=", self.le)) if v is not None]
        return " and ".join(parts) + (f" [{unit}]" if unit and parts else "")


POSITIVE = Bounds(gt=0.0)
"""``> 0``."""

NONNEGATIVE = Bounds(ge=0.0)
"""``>= 0``."""


def real(name: str, value, bounds: Bounds | None = None, unit: str = "") -> float:
    """``value`` as a float after checking it is a finite real within ``bounds``.

    Raises ``ValueError`` ``"<name> must be a finite number <bounds> [<unit>], got <repr>"``
    (one message for both faults) for anything not a finite real (the module docstring's rule)
    and for a real out of ``bounds``.
    """
    if not is_real(value) or not math.isfinite(value) or (
            bounds is not None and not bounds.holds(value)):
        text = bounds.text(unit) if bounds is not None else ""
        raise ValueError(f"{name} must be a finite number{' ' + text if text else ''}, got "
                         f"{value!r}")
    return float(value)


def real_array(name: str, value, accepted: str, *, shape_tail: tuple[int, ...] | None = None,
               bounds: Bounds | None = None, finite: bool = True) -> np.ndarray:
    """``np.asarray(value, float)``, refusing by name what is not numbers, not finite (when
    ``finite``), out of ``bounds``, or whose trailing shape is not ``shape_tail``.

    Strings, bytes and dicts raise ``TypeError`` (numpy would parse ``"2"`` as 2.0); ragged
    lists and other objects ``ValueError``; both name ``name``, what was given and
    ``accepted``.
    """
    if isinstance(value, str | bytes | dict):
        raise TypeError(f"{name} must be {accepted}; got {given(value)}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {accepted} (numbers, not ragged); got {given(value)}"
                         ) from None
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {accepted} (finite), got {value!r}")
    if shape_tail is not None and arr.shape[arr.ndim - len(shape_tail):] != shape_tail:
        raise ValueError(f"{name} must end in shape {shape_tail}, got shape {arr.shape}")
    if bounds is not None and not np.all(bounds.holds(arr)):
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    return arr


def per_robot(name: str, value, bounds: Bounds | None = POSITIVE) -> np.ndarray:
    """A scalar or one value per robot, as a 1-D float array, finite and within ``bounds``."""
    accepted = "finite" + (f" and {bounds.text()}" if bounds is not None and bounds.text()
                           else "") + " (a scalar or one value per robot)"
    arr = np.atleast_1d(real_array(name, value, accepted))
    if arr.ndim != 1 or (bounds is not None and not np.all(bounds.holds(arr))):
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    return arr


def real_pair(name: str, value, *, strict: bool = False, bounds: Bounds | None = None
              ) -> tuple[float, float]:
    """A finite ``(lo, hi)`` pair with ``lo <= hi`` (``lo < hi`` when ``strict``), as floats."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (lo, hi), got {value!r}") from None
    order = "<" if strict else "<="
    if not (math.isfinite(lo) and math.isfinite(hi)) or (lo >= hi if strict else lo > hi):
        raise ValueError(f"{name} must be finite with lo {order} hi, got {value!r}")
    if bounds is not None and not (bounds.holds(lo) and bounds.holds(hi)):
        raise ValueError(f"{name} must lie in {bounds.text()}, got {value!r}")
    return lo, hi


def choice(name: str, value, options: Iterable):
    """``value`` if it is one of ``options``, else ``ValueError`` listing them."""
    options = tuple(options)
    try:
        ok = value in options
    except TypeError:  # an unhashable value where options is a mapping's keys
        ok = False
    if not ok:
        raise ValueError(f"{name} must be one of {options}, got {value!r}")
    return value


def integer(name: str, value, low: int | None = None) -> int:
    """A Python or numpy integer (not a bool) ``>= low``, as ``int``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) \
            or (low is not None and value < low):
        bound = f" >= {low}" if low is not None else ""
        raise ValueError(f"{name} must be an integer{bound}, got {value!r}")
    return int(value)


def flag(name: str, value) -> bool:
    """``True`` or ``False`` (numpy's included); anything else is a ``TypeError``."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False; got {given(value)}")
    return bool(value)


# --- parameter dataclasses: units and bounds declared once, on the field ---------------------


def quantity(default: float, unit: str, *, gt: float | None = None, ge: float | None = None,
             lt: float | None = None, le: float | None = None) -> dataclasses.Field:
    """A dataclass field holding a real with a unit and bounds (read by :func:`check_fields`).

    ``unit`` is ``"-"`` for a dimensionless number; the metadata is ``{"unit", "bounds"}``.
    """
    return dataclasses.field(default=default, metadata={
        "unit": unit, "bounds": Bounds(gt=gt, ge=ge, lt=lt, le=le)})


def check_fields(obj) -> None:
    """Check every :func:`quantity` field of the frozen dataclass ``obj``; store plain floats.

    Messages name ``<ClassName>.<field>`` (e.g. ``"RobotParams.R must be > 0 m, got 0.0"``).
    """
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):
        if "bounds" not in f.metadata:
            continue
        unit = "" if f.metadata["unit"] == "-" else f.metadata["unit"]
        value = real(f"{owner}.{f.name}", getattr(obj, f.name), f.metadata["bounds"], unit)
        object.__setattr__(obj, f.name, value)


def units(cls) -> dict[str, str]:
    """``field name -> unit`` of a parameter dataclass's :func:`quantity` fields."""
    return {f.name: f.metadata["unit"] for f in dataclasses.fields(cls) if "unit" in f.metadata}
