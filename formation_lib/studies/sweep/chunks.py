"""Chunks: the points of a grid cut into simulate calls (deterministic), and one chunk's run
(:func:`run_chunk`, the function a Dask task runs, with its one-point-at-a-time retry).

What a chunk simulates is a *scenario builder* (:class:`ScenarioBuilder`): which points can
share one call, and the call's arguments. The default, :class:`CircleScenarios`, reads the
parameters of :data:`~formation_lib.studies.sweep.grid.PARAMETERS` (one robot per point on a
circle); a study with scenarios of its own (e.g. the calibration's formations) gives a builder
that reads its ``tag_*`` columns."""

from __future__ import annotations

import math
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from formation_lib.control.custom import CustomLaw
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.control.pid import PidGains
from formation_lib.reference.curves import circle
from formation_lib.sim import engine
from formation_lib.sim.simulate import simulate
from formation_lib.studies.sweep.grid import (
    _GAINS,
    _PID_FIELDS,
    _ROBOT_FIELDS,
    PARAMETERS,
    SweepGrid,
    _per_robot_rows,
    _robot_params,
    controller_rows,
)

__all__ = ["ScenarioBuilder", "CircleScenarios", "ChunkTask", "ChunkFailure", "RetriedChunk",
           "plan_chunks", "run_chunk"]


class ScenarioBuilder(Protocol):
    """How a sweep's points become simulate calls (a picklable, frozen dataclass at module
    level, so that its ``repr`` identifies it in the store's fingerprint).

    * ``groups(grid) -> ndarray of int (n_points,)``: equal codes for points that can share one
      call, groups numbered by first appearance;
    * ``__call__(params) -> dict or list of dict``: the arguments of
      :func:`~formation_lib.sim.simulate.simulate` for a chunk's points (``reference`` and
      ``controller`` included; ``record``, ``engine`` and ``seed`` are the sweep's), or a list
      of such calls run one after the other, whose results the measure gets as a list;
      ``params`` maps every parameter and tag column to its array for the chunk's points. A
      point may be several robots, in several calls (the measure knows which).
    """

    def groups(self, grid: SweepGrid) -> np.ndarray:
        ...

    def __call__(self, params: Mapping[str, np.ndarray]) -> dict | list[dict]:
        ...


@dataclass(frozen=True, eq=False)
class ChunkTask:
    """Everything one chunk needs, picklable (what a Dask task carries).

    ``params`` maps every parameter (and tag column) to its array for the chunk's points
    (shape (n,)). ``retry``: exception classes after which the chunk is rerun one point at a
    time (:func:`run_chunk`).
    """

    index: int
    points: np.ndarray
    params: dict
    seed: object
    engine: str
    measure: object
    threads: int | None
    builder: ScenarioBuilder | None = None
    retry: tuple = ()


@dataclass(frozen=True, eq=False)
class ChunkFailure:
    """A chunk whose simulation or measure raised.

    Attributes
    ----------
    chunk : int
    points : ndarray of int
        Grid indices of its points.
    parameters
        pandas DataFrame of those points' grid columns (index ``point``).
    error_type : str
        Name of the exception class, e.g. ``"SimulationDiverged"``.
    message : str
        ``str(exception)``.
    traceback : str
    kinds : tuple of str
        Names of the exception class and its bases (``type(exc).__mro__``), so that a caller
        can tell a ``ValueError`` subclass from another error without the class itself.
    """

    chunk: int
    points: np.ndarray
    parameters: object
    error_type: str
    message: str
    traceback: str = ""
    kinds: tuple = ()

    def __str__(self) -> str:
        p = self.parameters
        varying = [c for c in p.columns if p[c].nunique(dropna=False) > 1]
        shown = p.iloc[0].to_dict()
        return (f"chunk {self.chunk} ({len(self.points)} points, first point {self.points[0]}: "
                f"{shown}{'; varying ' + ', '.join(varying) if varying else ''}): "
                f"{self.error_type}: {self.message}")


def _group_codes(grid: SweepGrid) -> np.ndarray:
    """One integer per point, equal for points that can share one simulate call."""
    import pandas as pd

    ctrl = grid.value("controller")
    # the designs made for the point's circle; a controller object is used as given
    lmi = np.array([isinstance(c, str) and c != "kanayama" for c in ctrl], dtype=bool)
    codes = []
    for name in grid.columns:
        if name.startswith("tag_"):
            continue
        p = PARAMETERS[name]
        col = grid.columns[name]
        if name == "controller":  # objects by identity (a law need not be hashable)
            col = [c if isinstance(c, str) else f"object {id(c)}" for c in col]
        c = pd.factorize(pd.Series(list(col) if isinstance(col, list) or col.dtype == object
                                   else col), sort=False)[0].astype(np.int64)
        if p.per_robot and name in ("radius", "speed"):
            codes.append(np.where(lmi, c + 1, 0))  # the LMI designs are made for the circle
        elif not p.per_robot:
            codes.append(c)
    if not codes:
        return np.zeros(len(grid), dtype=np.int64)
    table = np.stack(codes, axis=1)
    _, first, inverse = np.unique(table, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # groups numbered by first appearance
    return order[inverse.ravel()]


def plan_chunks(grid: SweepGrid, chunk_size: int | None = 1000, *,
                builder: ScenarioBuilder | None = None) -> list[tuple[np.ndarray, int]]:
    """The chunks of ``grid``: ``(point indices, position in its group)`` in run order.

    See the module docstring (Chunking). ``chunk_size`` None gives one chunk per group; the
    groups are ``builder.groups(grid)`` (default :class:`CircleScenarios`).
    """
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(
            chunk_size, int | np.integer) or chunk_size < 1):
        raise ValueError(f"chunk_size must be an integer >= 1 or None (one chunk per batch "
                         f"group), got {chunk_size!r}")
    codes = (builder or CircleScenarios()).groups(grid)
    order = np.argsort(codes, kind="stable")
    bounds = np.flatnonzero(np.diff(codes[order])) + 1
    out = []
    for members in np.split(order, bounds):
        size = len(members) if chunk_size is None else int(chunk_size)
        for j, start in enumerate(range(0, len(members), size)):
            out.append((members[start:start + size], j))
    return out


def _task_params(grid: SweepGrid, points: np.ndarray) -> dict[str, np.ndarray]:
    """Every parameter and tag column at ``points``, and ``controller_row`` (each point's row
    of its controller object's per-robot parameters, :func:`~.grid.controller_rows`)."""
    tags = [name for name in grid.columns if name.startswith("tag_")]
    out = {name: grid.value(name, points) for name in (*PARAMETERS, *tags)}
    out["controller_row"] = controller_rows(grid, points)
    return out


def _controller_object(controller, rows: np.ndarray):
    """A controller object for a chunk: its per-robot rows at the chunk's points (as given
    when it has one set for every robot)."""
    if _per_robot_rows(controller) in (None, 1):
        return controller
    if isinstance(controller, CustomLaw):
        return CustomLaw(controller.func, controller.params[rows])
    return Kanayama(controller.gain_array[rows])  # _per_robot_rows knows these two


def _chunk_seed(seed: int, position: int):
    if position == 0:
        return int(seed)
    return np.random.SeedSequence(int(seed), spawn_key=(int(position),))


def _scenario(params: Mapping[str, np.ndarray]) -> dict:
    """Arguments of one simulate call for a chunk's points (non-batched values are equal)."""
    def one(name):
        v = params[name][0]
        return v.item() if isinstance(v, np.generic) else v

    radius = params["radius"].astype(float)
    speed = params["speed"].astype(float)
    reference = circle(radius=radius, speed=speed)
    name = one("controller")
    if not isinstance(name, str):
        law = _controller_object(name, params["controller_row"])
    elif name == "kanayama":
        given = np.stack([params[g].astype(float) for g in _GAINS], axis=1)
        if np.isnan(given).all():
            law = Kanayama()
        else:
            d = KanayamaGains()
            law = Kanayama(np.where(np.isnan(given), [d.kx, d.ky, d.ktheta], given))
    else:
        # imported here: experiments imports the figure layer (matplotlib)
        from formation_lib.studies.experiments import resolve_controller

        law = resolve_controller(name, circle(radius=radius[:1], speed=speed[:1]))
    robot = _robot_params([float(params[f"robot_{f}"][0]) for f in _ROBOT_FIELDS])
    model_given = np.array([float(params[f"model_{f}"][0]) for f in _ROBOT_FIELDS])
    model = None
    if not np.isnan(model_given).all():
        model = _robot_params(np.where(np.isnan(model_given),
                                       [getattr(robot, f) for f in _ROBOT_FIELDS], model_given))
    pid_values = {f: float(params[f"pid_{f}"][0]) for f in _PID_FIELDS}
    pid = PidGains(**pid_values)
    period = float(one("control_period"))
    return dict(reference=reference, controller=law, robot=robot, model=model, pid=pid,
                t_final=float(one("t_final")), dt=float(one("dt")),
                initial_error=np.stack([params[c].astype(float)
                                        for c in ("e_x0", "e_y0", "e_theta0")], axis=1),
                wheel_limit=float(one("wheel_limit")), dynamics=bool(one("dynamics")),
                record_every=int(one("record_every")),
                control_period=None if math.isnan(period) else period,
                wheel_speed_noise=params["wheel_speed_noise"].astype(float),
                initial_wheel_speeds=str(one("initial_wheel_speeds")))


@dataclass(frozen=True)
class CircleScenarios:
    """The default scenario builder: one robot per point on its circle, the parameters of
    :data:`~formation_lib.studies.sweep.grid.PARAMETERS` (module docstring of
    :mod:`formation_lib.studies.sweep`: Chunking)."""

    def groups(self, grid: SweepGrid) -> np.ndarray:
        """:func:`_group_codes`: what one simulate call cannot batch."""
        return _group_codes(grid)

    def __call__(self, params: Mapping[str, np.ndarray]) -> dict:
        return _scenario(params)


@dataclass(frozen=True, eq=False)
class RetriedChunk:
    """What :func:`run_chunk` returns for a chunk rerun one point at a time: the frame of the
    points that ran (``point`` then the measure's columns) and a ``(point, error type,
    message, traceback, kinds)`` tuple per point that failed alone."""

    frame: object
    failures: tuple


def _failure(exc: BaseException) -> tuple:
    return (type(exc).__name__, str(exc), traceback.format_exc(),
            tuple(c.__name__ for c in type(exc).__mro__))


def _measured(task: ChunkTask, points: np.ndarray, params: Mapping[str, np.ndarray]):
    import pandas as pd

    calls = (task.builder or CircleScenarios())(params)
    results = []
    for kw in calls if isinstance(calls, list) else [calls]:
        kw = dict(kw)
        noise = np.asarray(kw.get("wheel_speed_noise", 0.0))
        seed = np.random.default_rng(task.seed) if np.any(noise > 0) else None
        results.append(simulate(kw.pop("reference"), kw.pop("controller"),
                                record=task.measure.record, engine=task.engine, seed=seed,
                                **kw))
    values = task.measure(results if isinstance(calls, list) else results[0], params)
    n = len(points)
    frame = {"point": np.asarray(points, dtype=np.int64)}
    for col in task.measure.columns:
        v = np.asarray(values[col])
        if v.shape != (n,):
            raise ValueError(f"measure {task.measure!r} returned shape {v.shape} for "
                             f"{col!r}; expected ({n},), one value per point")
        frame[col] = v
    return pd.DataFrame(frame)


def run_chunk(task: ChunkTask):
    """Simulate and measure one chunk: a pandas DataFrame (``point`` then the measure's
    columns), or a ``(error type, message, traceback, kinds)`` tuple if it raised.

    When it raised one of ``task.retry`` and holds more than one point, every point is rerun
    alone (one point that diverges or is refused then costs only itself) and a
    :class:`RetriedChunk` is returned. A retried point draws its noise as the first robot of
    a call (``wheel_speed_noise``; the stream of robot 0).

    The function a Dask task runs; in-process sweeps call it directly.
    """
    import pandas as pd

    if task.threads is not None:
        engine.MAX_THREADS = task.threads  # this worker process runs one engine thread a task
    try:
        return _measured(task, task.points, task.params)
    except Exception as exc:  # reported with the chunk's parameters; the sweep goes on
        if not (len(task.points) > 1 and task.retry and isinstance(exc, task.retry)):
            return _failure(exc)
    frames, failures = [], []
    for i, point in enumerate(task.points):
        try:
            frames.append(_measured(task, task.points[i:i + 1],
                                    {k: v[i:i + 1] for k, v in task.params.items()}))
        except Exception as exc:
            failures.append((int(point), *_failure(exc)))
    frame = (pd.concat(frames, ignore_index=True) if frames
             else pd.DataFrame({"point": np.zeros(0, dtype=np.int64),
                                **{c: np.zeros(0) for c in task.measure.columns}}))
    return RetriedChunk(frame=frame, failures=tuple(failures))
