"""Chunks: the points of a grid cut into simulate calls (deterministic), and one chunk's run
(:func:`run_chunk`, the function a Dask task runs)."""

from __future__ import annotations

import math
import traceback
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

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
    _robot_params,
)

__all__ = ["ChunkTask", "ChunkFailure", "plan_chunks", "run_chunk"]


@dataclass(frozen=True, eq=False)
class ChunkTask:
    """Everything one chunk needs, picklable (what a Dask task carries).

    ``params`` maps every parameter to its array for the chunk's points (shape (n,)).
    """

    index: int
    points: np.ndarray
    params: dict
    seed: object
    engine: str
    measure: object
    threads: int | None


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
    """

    chunk: int
    points: np.ndarray
    parameters: object
    error_type: str
    message: str
    traceback: str = ""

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
    lmi = np.asarray(ctrl != "kanayama")
    codes = []
    for name in grid.columns:
        if name.startswith("tag_"):
            continue
        p = PARAMETERS[name]
        c = pd.factorize(pd.Series(list(grid.columns[name]) if grid.columns[name].dtype == object
                                   else grid.columns[name]), sort=False)[0].astype(np.int64)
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


def plan_chunks(grid: SweepGrid, chunk_size: int | None = 1000) -> list[tuple[np.ndarray, int]]:
    """The chunks of ``grid``: ``(point indices, position in its group)`` in run order.

    See the module docstring (Chunking). ``chunk_size`` None gives one chunk per group.
    """
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(
            chunk_size, int | np.integer) or chunk_size < 1):
        raise ValueError(f"chunk_size must be an integer >= 1 or None (one chunk per batch "
                         f"group), got {chunk_size!r}")
    codes = _group_codes(grid)
    order = np.argsort(codes, kind="stable")
    bounds = np.flatnonzero(np.diff(codes[order])) + 1
    out = []
    for members in np.split(order, bounds):
        size = len(members) if chunk_size is None else int(chunk_size)
        for j, start in enumerate(range(0, len(members), size)):
            out.append((members[start:start + size], j))
    return out


def _task_params(grid: SweepGrid, points: np.ndarray) -> dict[str, np.ndarray]:
    return {name: grid.value(name, points) for name in PARAMETERS}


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
    if name == "kanayama":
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


def run_chunk(task: ChunkTask):
    """Simulate and measure one chunk: a pandas DataFrame (``point`` then the measure's
    columns), or a ``(error type, message, traceback)`` tuple if it raised.

    The function a Dask task runs; in-process sweeps call it directly.
    """
    import pandas as pd

    if task.threads is not None:
        engine.MAX_THREADS = task.threads  # this worker process runs one engine thread a task
    try:
        kw = _scenario(task.params)
        noise = kw["wheel_speed_noise"]
        seed = np.random.default_rng(task.seed) if np.any(noise > 0) else None
        result = simulate(kw.pop("reference"), kw.pop("controller"), record=task.measure.record,
                          engine=task.engine, seed=seed, **kw)
        values = task.measure(result, task.params)
        n = len(task.points)
        frame = {"point": np.asarray(task.points, dtype=np.int64)}
        for col in task.measure.columns:
            v = np.asarray(values[col])
            if v.shape != (n,):
                raise ValueError(f"measure {task.measure!r} returned shape {v.shape} for "
                                 f"{col!r}; expected ({n},), one value per point")
            frame[col] = v
        return pd.DataFrame(frame)
    except Exception as exc:  # reported with the chunk's parameters; the sweep goes on
        return (type(exc).__name__, str(exc), traceback.format_exc())
