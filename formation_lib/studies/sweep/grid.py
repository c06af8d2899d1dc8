"""The parameters a sweep may vary (:data:`PARAMETERS`) and the grid of points (:class:`SweepGrid`).

See :mod:`formation_lib.studies.sweep` for the whole picture.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from formation_lib._array import is_real
from formation_lib.checks import Bounds
from formation_lib.control.custom import CustomLaw
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.control.pid import PidGains
from formation_lib.paper import SCENARIO
from formation_lib.robot.params import RobotParams
from formation_lib.sim.spec import RunSpec

__all__ = ["FORMAT", "PARAMETERS", "SWEEP_DEFAULTS", "Parameter", "SweepGrid", "controller_label",
           "controller_rows"]

FORMAT = "formation_lib.studies.sweep/1"
"""Version of the store layout and fingerprint (part of every fingerprint)."""

# the fields of the parameter dataclasses, in declaration order; units and bounds come from
# their field metadata (formation_lib.checks.quantity), defaults from the classes
_ROBOT_FIELDS = tuple(f.name for f in dataclasses.fields(RobotParams))
_PID_FIELDS = tuple(f.name for f in dataclasses.fields(PidGains))
_GAINS = tuple(f.name for f in dataclasses.fields(KanayamaGains))

SWEEP_DEFAULTS = {"t_final": 20.0, "seed": 0}
"""Where a sweep's default differs from :class:`~formation_lib.sim.spec.RunSpec`'s: points are
20 s runs (the transients of the default scenario are over by then; a grid of thousands of
60 s runs would triple its cost), and the noise seed is 0, so that a noisy point is
reproducible without a seed column."""


# --- the parameters -------------------------------------------------------------------------


@dataclass(frozen=True)
class Parameter:
    """One column a :class:`SweepGrid` may hold.

    Attributes
    ----------
    name : str
    default
        Value of every point when the grid does not give the column (None: "not given", see
        ``doc``).
    kind : {"float", "int", "bool", "str"}
        Storage: float64 (None as NaN; ``wheel_limit`` None as inf), int64, bool or str.
    unit : str
    per_robot : bool
        Varies inside one simulate call (one value per robot of the batch).
    accepted : str
        What the column accepts, as the error messages say it.
    doc : str
    """

    name: str
    default: object
    kind: str
    unit: str
    per_robot: bool
    accepted: str
    doc: str
    check: Callable = field(repr=False, compare=False, default=None)


def _finite(v):
    return np.isfinite(v)


def _within(bounds: Bounds, or_nan: bool = False) -> Callable:
    """The column check of a field with these bounds (NaN standing for None when ``or_nan``)."""
    def check(v):
        ok = np.isfinite(v) & bounds.holds(v)
        return (np.isnan(v) | ok) if or_nan else ok
    return check


def _accepted(bounds: Bounds) -> str:
    return f"a finite number {bounds.text()}"


def _metadata(cls, name: str) -> tuple[str, Bounds]:
    meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
    return meta["unit"], meta["bounds"]


def _parameters() -> dict[str, Parameter]:
    # imported here, not at the top: experiments imports the figure layer (matplotlib)
    from formation_lib.studies.experiments import CONTROLLERS

    run = {f.name: f for f in dataclasses.fields(RunSpec) if f.init}

    def default(name):
        return SWEEP_DEFAULTS[name] if name in SWEEP_DEFAULTS else run[name].default

    def unit(name):
        return run[name].metadata["unit"]

    robot, pid = RobotParams(), PidGains()
    positive = Bounds(gt=0.0)
    out = []

    def add(name, default, kind, unit, per_robot, accepted, doc, check=None):
        out.append(Parameter(name, default, kind, unit, per_robot, accepted, doc, check))

    add("radius", SCENARIO.radius, "float", "m", True, "a finite number > 0", "radius of the "
        "clockwise reference circle", _within(positive))
    add("speed", SCENARIO.speed, "float", "m/s", True, "a finite number > 0",
        "speed along the circle", _within(positive))
    for comp, u in (("e_x0", "m"), ("e_y0", "m"), ("e_theta0", "rad")):
        add(comp, 0.0, "float", u, True, "a finite number", f"initial posture error "
            f"{comp[:-1]} (eq. 10)", _finite)
    add("controller", "kanayama", "str", "", False, f"one of {CONTROLLERS}, or a controller "
        "object (formation_lib.custom_law(...), a Kanayama(...), make_controller(...))",
        "kinematic law (formation_lib.studies.experiments.resolve_controller; the LMI designs are "
        "made for the point's circle; an object is used as given, a custom_law's or Kanayama's "
        "per-robot rows one per point that uses it, in grid order)", None)
    defaults = KanayamaGains()
    for g in _GAINS:
        u, bounds = _metadata(KanayamaGains, g)
        add(g, None, "float", u, True, f"{_accepted(bounds)}, or None (the default "
            f"{getattr(defaults, g):g})", f"Kanayama gain {g} of eq. (12), for controller "
            "'kanayama' only", _within(bounds, or_nan=True))
    for f in _ROBOT_FIELDS:
        u, bounds = _metadata(RobotParams, f)
        add(f"robot_{f}", getattr(robot, f), "float", u, False, _accepted(bounds),
            f"plant's RobotParams.{f}", _within(bounds))
    for f in _ROBOT_FIELDS:
        u, bounds = _metadata(RobotParams, f)
        add(f"model_{f}", None, "float", u, False, _accepted(bounds) + ", or None (the plant's)",
            f"controller model's RobotParams.{f} (None: the plant's value)",
            _within(bounds, or_nan=True))
    for f in _PID_FIELDS:
        u, bounds = _metadata(PidGains, f)
        add(f"pid_{f}", getattr(pid, f), "float", u, False, _accepted(bounds),
            f"PidGains.{f} (eq. 24)", _within(bounds))
    add("wheel_limit", default("wheel_limit"), "float", unit("wheel_limit"), False,
        "a number > 0, or None/inf (no limit)", "wheel-speed reference limit",
        lambda v: (v > 0) & ~np.isnan(v))
    add("dynamics", default("dynamics"), "bool", "", False, "True or False",
        "simulate the dynamic loop")
    add("t_final", default("t_final"), "float", unit("t_final"), False,
        "a finite number > 0, a whole number of dt", "duration", _within(positive))
    add("dt", default("dt"), "float", unit("dt"), False, "a finite number > 0", "RK4 step",
        _within(positive))
    add("record_every", default("record_every"), "int", unit("record_every"), False,
        "an integer >= 1", "sampling of the metrics", lambda v: v >= 1)
    add("control_period", default("control_period"), "float", unit("control_period"), False,
        "None (continuous) or a whole multiple of dt", "zero-order-hold period",
        _within(positive, or_nan=True))
    add("wheel_speed_noise", default("wheel_speed_noise"), "float", unit("wheel_speed_noise"),
        True, "a finite number >= 0", "std of the measured wheel-speed noise",
        _within(Bounds(ge=0.0)))
    add("seed", default("seed"), "int", "", False, "an integer >= 0", "seed of the noise "
        "(module docstring: Seeds)", lambda v: v >= 0)
    add("initial_wheel_speeds", default("initial_wheel_speeds"), "str", "", False,
        "'reference' or 'rest'", "wheel speeds at t = 0", None)
    return {p.name: p for p in out}


class _LazyParameters(Mapping):
    """:data:`PARAMETERS`, built on first use (it imports the controller names)."""

    _table: dict | None = None

    def _get(self) -> dict[str, Parameter]:
        if _LazyParameters._table is None:
            _LazyParameters._table = _parameters()
        return _LazyParameters._table

    def __getitem__(self, key):
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self):
        return len(self._get())

    def __repr__(self) -> str:
        return f"PARAMETERS({', '.join(self._get())})"


PARAMETERS: Mapping[str, Parameter] = _LazyParameters()
"""Every parameter a grid column may name, with default, unit and what it accepts."""

_CHOICES = {"controller": None, "initial_wheel_speeds": ("reference", "rest")}


def _choices(name: str) -> tuple[str, ...]:
    if name == "controller":
        from formation_lib.studies.experiments import CONTROLLERS

        return CONTROLLERS
    return _CHOICES[name]


def _refuse(name: str, index: int, value, accepted: str) -> ValueError:
    value = value.item() if isinstance(value, np.generic) else value
    return ValueError(f"SweepGrid: {name} = {value!r} (point {index}) is not accepted; {name} "
                      f"accepts {accepted}")


def _column(name: str, values) -> np.ndarray:
    """Validated, normalised, read-only column for parameter (or tag) ``name``."""
    if name.startswith("tag_") and len(name) > 4:
        return _tag_column(name, values)
    if name not in PARAMETERS:
        close = difflib.get_close_matches(name, list(PARAMETERS), n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ValueError(f"SweepGrid: unknown parameter {name!r}{hint}; accepted: "
                         f"{', '.join(PARAMETERS)}, or a free column named tag_<anything>")
    p = PARAMETERS[name]
    seq = list(values)
    if p.kind == "float":
        arr = np.asarray(seq) if seq else np.zeros(0)
        if arr.ndim != 1:
            raise ValueError(f"SweepGrid: {name} must be a 1-D sequence of values, got shape "
                             f"{arr.shape}")
        if arr.dtype.kind in "fiu":
            out = arr.astype(float)
        else:
            out = np.empty(len(seq))
            for i, v in enumerate(seq):
                if v is None and (p.default is None or name == "wheel_limit"):
                    out[i] = math.inf if name == "wheel_limit" else math.nan
                elif is_real(v):
                    out[i] = float(v)
                else:
                    raise _refuse(name, i, v, p.accepted)
        if p.default is not None and name != "wheel_limit":
            bad = np.isnan(out)
        else:
            bad = np.zeros(out.shape, dtype=bool)
        bad |= ~p.check(out)
    elif p.kind == "int":
        out = np.empty(len(seq), dtype=np.int64)
        bad = np.zeros(len(seq), dtype=bool)
        for i, v in enumerate(seq):
            ok = isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)
            if not ok:
                raise _refuse(name, i, v, p.accepted)
            out[i] = int(v)
        bad |= ~p.check(out)
    elif p.kind == "bool":
        out = np.empty(len(seq), dtype=bool)
        for i, v in enumerate(seq):
            if not isinstance(v, bool | np.bool_):
                raise _refuse(name, i, v, p.accepted)
            out[i] = bool(v)
        bad = np.zeros(len(seq), dtype=bool)
    else:
        choices = _choices(name)
        for i, v in enumerate(seq):
            if name == "controller" and _is_controller_object(v):
                continue
            if not isinstance(v, str) or v not in choices:
                raise _refuse(name, i, v, p.accepted)
        out = np.empty(len(seq), dtype=object)
        out[:] = seq if seq else []
        bad = np.zeros(len(seq), dtype=bool)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _refuse(name, i, seq[i], p.accepted)
    out.flags.writeable = False
    return out


def _is_controller_object(value) -> bool:
    """A controller a sweep takes as given: callable ``(t, error, ref)``, not a name."""
    return callable(value) and not isinstance(value, str | type)


def _per_robot_rows(controller) -> int | None:
    """Rows of a controller object's per-robot parameters (None: one set for every robot)."""
    if isinstance(controller, CustomLaw):
        return controller.params.shape[0] if controller.per_robot else None
    if isinstance(controller, Kanayama) and controller.gain_array.shape[0] > 1:
        return controller.gain_array.shape[0]
    return None


def controller_label(value) -> str:
    """What the table, the store and the fingerprint say for a ``controller`` entry: the name,
    or for an object its ``repr`` with a digest of what it computes with (a custom law's or a
    function's code and parameters, a Kanayama's gain rows), so that a store is resumed only by
    the same law, not by another of the same name or an object at another address."""
    if isinstance(value, str):
        return value
    func, data = value, b""
    if isinstance(value, CustomLaw):
        func, data = value.func, np.ascontiguousarray(value.params).tobytes()
    elif isinstance(value, Kanayama):
        func, data = None, np.ascontiguousarray(value.gain_array).tobytes()
    code = getattr(func, "__code__", None)
    if code is None and not data:
        return repr(value)
    h = hashlib.sha256(data)
    if code is not None:
        h.update(code.co_code + repr(code.co_consts).encode())
    shown = (f"{func.__module__}.{func.__qualname__}" if func is value and code is not None
             else repr(value))
    return f"{shown} [{h.hexdigest()[:12]}]"


def controller_rows(grid: SweepGrid, points: np.ndarray | None = None) -> np.ndarray:
    """For each point, its row in its controller object's per-robot parameters (the rank of the
    point among the grid's points with that object), -1 for a named controller."""
    ctrl = grid.value("controller")
    rows = np.full(len(ctrl), -1, dtype=np.int64)
    seen: dict[int, int] = {}
    for i, v in enumerate(ctrl):
        if not isinstance(v, str):
            rows[i] = seen.get(id(v), 0)
            seen[id(v)] = rows[i] + 1
    return rows if points is None else rows[points]


def _tag_column(name: str, values) -> np.ndarray:
    seq = list(values)
    kinds = {type(v) for v in seq}
    if not seq or not all(issubclass(k, str | bool | int | float | np.generic) for k in kinds):
        bad = next((v for v in seq if not isinstance(v, str | bool | int | float | np.generic)),
                   None)
        raise ValueError(f"SweepGrid: tag column {name} must hold str, int, float or bool "
                         f"values, got {bad!r}")
    if any(issubclass(k, str) for k in kinds):
        if not all(issubclass(k, str) for k in kinds):
            raise ValueError(f"SweepGrid: tag column {name} mixes strings and numbers")
        out = np.array(seq, dtype=object)
    else:
        out = np.asarray(seq)
    out.flags.writeable = False
    return out


def _stored(name: str, value):
    """A default in the column's storage form (None as NaN or inf)."""
    if name.startswith("tag_"):
        return value
    p = PARAMETERS[name]
    if value is None and p.kind == "float":
        return math.inf if name == "wheel_limit" else math.nan
    return value


def _is_axis(value) -> bool:
    """A sequence of values (a list, tuple, range, 1-D array or pandas Series), not a scalar."""
    if isinstance(value, str | bytes):
        return False
    return isinstance(value, Sequence | np.ndarray) or (hasattr(value, "__array__")
                                                         and np.ndim(value) == 1)


# --- the grid -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SweepGrid:
    """Points of a sweep: validated columns of equal length (one entry per point).

    ``SweepGrid(columns)`` zips the columns point by point (as :meth:`points`); the other
    constructors are :meth:`product`, ``a * b`` and ``a + b``. Columns are read-only arrays in
    their storage form (:class:`Parameter`); :meth:`to_frame` shows them as a table.

    Parameters
    ----------
    columns : mapping of str to sequence
        Parameter name (:data:`PARAMETERS`) or ``tag_<name>`` to one value per point.

    Raises
    ------
    ValueError
        An unknown name, an entry a parameter does not accept (name, value, point and what is
        accepted in the message), columns of different lengths, an empty grid, or a point
        whose parameters do not fit together (e.g. ``t_final`` not a whole number of ``dt``).
    """

    columns: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        if not isinstance(self.columns, Mapping) or not self.columns:
            raise ValueError(f"SweepGrid: columns must be a non-empty mapping of parameter "
                             f"name to values, got {self.columns!r}")
        cols = {}
        for name, values in self.columns.items():
            if not isinstance(name, str):
                raise ValueError(f"SweepGrid: column names must be strings, got {name!r}")
            if not _is_axis(values):
                raise ValueError(f"SweepGrid: {name} must be a sequence of values (one per "
                                 f"point), got {values!r}")
            cols[name] = _column(name, values)
        lengths = {name: len(v) for name, v in cols.items()}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"SweepGrid: columns must have one value per point (equal "
                             f"lengths), got lengths {lengths}")
        if not next(iter(lengths.values())):
            raise ValueError("SweepGrid: a grid needs at least one point")
        object.__setattr__(self, "columns", cols)
        _check_points(self)

    # construction ---------------------------------------------------------------------------

    @classmethod
    def points(cls, columns: Mapping[str, Sequence] | None = None, /, **kw) -> SweepGrid:
        """Columns zipped point by point: point ``i`` takes entry ``i`` of every column.

        A scalar is one value for every point.
        """
        cols = {**(columns or {}), **kw}
        lengths = {len(v) for v in cols.values() if _is_axis(v)}
        n = lengths.pop() if len(lengths) == 1 else (1 if not lengths else None)
        if n is None:
            return cls(cols)  # columns of different lengths: the constructor names them
        return cls({k: (v if _is_axis(v) else [v] * n) for k, v in cols.items()})

    @classmethod
    def product(cls, axes: Mapping[str, Sequence] | None = None, /, **kw) -> SweepGrid:
        """Cartesian product of the axes, the first slowest (``itertools.product`` order).

        A scalar is a one-value axis. ``SweepGrid.product(e_y0=[...], e_theta0=[...])`` has
        ``len(e_y0) * len(e_theta0)`` points, ``e_theta0`` varying fastest.
        """
        axes = {**(axes or {}), **kw}
        if not axes:
            raise ValueError("SweepGrid.product needs at least one axis")
        lists = {k: (list(v) if _is_axis(v) else [v]) for k, v in axes.items()}
        empty = [k for k, v in lists.items() if not v]
        if empty:
            raise ValueError(f"SweepGrid: axis {empty[0]} is empty; every axis needs >= 1 value")
        sizes = [len(v) for v in lists.values()]
        idx = np.unravel_index(np.arange(math.prod(sizes)), sizes)
        cols = {}
        for (k, v), ix in zip(lists.items(), idx, strict=True):
            col = _column(k, v)  # validated once per axis value, then repeated
            cols[k] = col[ix]
        return cls(cols)

    def __mul__(self, other: SweepGrid) -> SweepGrid:
        """Every point of ``self`` with every point of ``other`` (``self`` slowest)."""
        if not isinstance(other, SweepGrid):
            return NotImplemented
        both = set(self.columns) & set(other.columns)
        if both:
            raise ValueError(f"SweepGrid: a product of grids cannot set a column twice: "
                             f"{sorted(both)}")
        a, b = len(self), len(other)
        cols = {k: np.repeat(v, b) for k, v in self.columns.items()}
        cols.update({k: np.tile(v, a) for k, v in other.columns.items()})
        return SweepGrid(cols)

    def __add__(self, other: SweepGrid) -> SweepGrid:
        """The points of ``self``, then those of ``other``; a parameter given on one side only
        takes its default on the other (tag columns must be on both sides)."""
        if not isinstance(other, SweepGrid):
            return NotImplemented
        tags = {k for k in (*self.columns, *other.columns) if k.startswith("tag_")}
        missing = [k for k in tags if k not in self.columns or k not in other.columns]
        if missing:
            raise ValueError(f"SweepGrid: tag columns must be on both sides of +, {missing} "
                             f"is not")
        names = list(dict.fromkeys((*self.columns, *other.columns)))
        cols = {}
        for k in names:
            parts = []
            for g in (self, other):
                if k in g.columns:
                    parts.append(np.asarray(g.columns[k], dtype=object))
                else:
                    parts.append(np.full(len(g), _stored(k, PARAMETERS[k].default),
                                         dtype=object))
            cols[k] = list(np.concatenate(parts))
        return SweepGrid(cols)

    def with_values(self, **constants) -> SweepGrid:
        """The grid with one more column per keyword, the same value at every point."""
        return self * SweepGrid.product(**{k: [v] for k, v in constants.items()})

    # views ----------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(next(iter(self.columns.values())))

    @property
    def names(self) -> tuple[str, ...]:
        """The grid's columns, in order."""
        return tuple(self.columns)

    def value(self, name: str, points: np.ndarray | slice | None = None) -> np.ndarray:
        """Column ``name`` at ``points`` (default all), its default where the grid has none."""
        sel = slice(None) if points is None else points
        if name in self.columns:
            return self.columns[name][sel]
        n = len(range(len(self))[sel]) if isinstance(sel, slice) else len(sel)
        d = _stored(name, PARAMETERS[name].default)
        return np.full(n, d, dtype=object if isinstance(d, str) else None)

    def point(self, index: int) -> dict[str, object]:
        """The grid's values of point ``index`` as plain Python values."""
        return {k: v[index].item() if isinstance(v[index], np.generic) else v[index]
                for k, v in self.columns.items()}

    def to_frame(self):
        """The grid as a pandas DataFrame (one row per point, index ``point``)."""
        import pandas as pd

        frame = pd.DataFrame({k: _frame_column(np.array([controller_label(c) for c in v],
                                                        dtype=object) if k == "controller"
                                               else v) for k, v in self.columns.items()})
        frame.index.name = "point"
        return frame

    def fingerprint(self, **settings) -> str:
        """SHA-256 of the columns (names, types, values) and ``settings`` (JSON-able)."""
        h = hashlib.sha256()
        h.update(json.dumps({"format": FORMAT, "settings": settings}, sort_keys=True,
                            default=repr).encode())
        for name in sorted(self.columns):
            col = self.columns[name]
            h.update(name.encode() + b"\0" + str(col.dtype).encode() + b"\0")
            if col.dtype == object:
                h.update(json.dumps([controller_label(v) if name == "controller" else str(v)
                                     for v in col]).encode())
            else:
                h.update(np.ascontiguousarray(col).tobytes())
        return h.hexdigest()

    def __repr__(self) -> str:
        return f"SweepGrid({len(self)} points, columns {list(self.columns)})"


def _frame_column(col: np.ndarray):
    import pandas as pd

    if col.dtype == object:
        return pd.array(list(col), dtype="str")
    return col.copy()


def _check_points(grid: SweepGrid) -> None:
    """Checks across parameters of one point, with the point named."""
    t_final, dt = grid.value("t_final").astype(float), grid.value("dt").astype(float)
    steps = np.round(t_final / dt)
    bad = (steps < 1) | (np.abs(steps * dt - t_final) > 1e-9 * np.maximum(1.0, t_final))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"SweepGrid: point {i} has t_final = {float(t_final[i])!r} s and dt = "
                         f"{float(dt[i])!r} s; t_final must be a whole number >= 1 of steps dt")
    period = grid.value("control_period").astype(float)
    per = np.round(np.where(np.isnan(period), dt, period) / dt)
    bad = ~np.isnan(period) & ((per < 1) | (np.abs(per * dt - period)
                                            > 1e-9 * np.maximum(1.0, period)))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"SweepGrid: point {i} has control_period = {float(period[i])!r} s "
                         f"and dt = {float(dt[i])!r} s; control_period accepts None or a whole "
                         "multiple >= 1 of dt")
    noise = grid.value("wheel_speed_noise").astype(float)
    dyn = grid.value("dynamics").astype(bool)
    bad = (noise > 0) & ~dyn
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"SweepGrid: point {i} has wheel_speed_noise = {float(noise[i])!r} rad/s "
                         "with dynamics = False; the noise is on the wheel speeds the dynamic "
                         "controller measures (wheel_speed_noise accepts 0 without dynamics)")
    ctrl = grid.value("controller")
    named_kanayama = np.array([isinstance(c, str) and c == "kanayama" for c in ctrl])
    for g in _GAINS:
        if g in grid.columns:
            bad = ~np.isnan(grid.columns[g]) & ~named_kanayama
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"SweepGrid: point {i} gives {g} = {float(grid.columns[g][i])!r} "
                                 f"with controller = {ctrl[i]!r}; {g} accepts a value only "
                                 "with controller 'kanayama' (None otherwise; build such grids "
                                 "as a sum of a kanayama grid and another)")
    objects = {id(c): c for c in ctrl if not isinstance(c, str)}
    for key, c in objects.items():
        rows = _per_robot_rows(c)
        uses = np.flatnonzero([id(v) == key for v in ctrl])
        if rows is not None and rows not in (1, len(uses)):
            raise ValueError(f"SweepGrid: controller {controller_label(c)} has {rows} per-robot "
                             f"parameter rows for the {len(uses)} points that use it (first "
                             f"point {int(uses[0])}); controller accepts one row per point "
                             "that uses it (in grid order), one row, or one set for every robot")
    for prefix in ("robot_", "model_"):
        names = [f"{prefix}{f}" for f in _ROBOT_FIELDS]
        if not any(n in grid.columns for n in names):
            continue
        table = np.stack([_robot_column(grid, prefix, f) for f in _ROBOT_FIELDS], axis=1)
        combos, first = np.unique(table, axis=0, return_index=True)
        for row, i in zip(combos, first, strict=True):
            try:
                _robot_params(row)
            except ValueError as exc:
                raise ValueError(f"SweepGrid: point {int(i)}'s {prefix[:-1]} parameters "
                                 f"{dict(zip(names, row.tolist(), strict=True))} are not a "
                                 f"robot: {exc}") from None


def _robot_column(grid: SweepGrid, prefix: str, f: str, points=None) -> np.ndarray:
    v = grid.value(f"{prefix}{f}", points).astype(float)
    if prefix == "model_":  # None: the plant's value
        v = np.where(np.isnan(v), grid.value(f"robot_{f}", points).astype(float), v)
    return v


def _robot_params(row):
    return RobotParams(**{f: float(v) for f, v in zip(_ROBOT_FIELDS, row, strict=True)})
