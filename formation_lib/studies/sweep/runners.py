"""Running a sweep: :func:`sweep`, in-process or on a Dask cluster."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from formation_lib import __version__
from formation_lib._array import is_real
from formation_lib.sim.spec import ENGINES
from formation_lib.studies.sweep.chunks import (
    ChunkFailure,
    ChunkTask,
    CircleScenarios,
    RetriedChunk,
    ScenarioBuilder,
    _chunk_seed,
    _task_params,
    plan_chunks,
    run_chunk,
)
from formation_lib.studies.sweep.grid import FORMAT, PARAMETERS, SweepGrid
from formation_lib.studies.sweep.measures import Measure, TrackingMetrics
from formation_lib.studies.sweep.results import SweepResult
from formation_lib.studies.sweep.store import _open_store, _read_chunk, _write_chunk

__all__ = ["sweep"]


def _engine_name(engine: str) -> str:
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    return engine


def sweep(grid: SweepGrid, *, measure: Measure | None = None, chunk_size: int | None = 1000,
          engine: str = "auto", client=None, scheduler_address: str | None = None,
          store: str | os.PathLike | None = None, on_error: str = "raise",
          progress: bool | Callable[[int, int], object] = False,
          threads_per_task: int | None = 1, timeout: float | None = None,
          builder: ScenarioBuilder | None = None,
          retry: tuple[type[BaseException], ...] = ()) -> SweepResult:
    """Run every point of ``grid``, chunk by chunk; return the table of parameters and metrics.

    Parameters
    ----------
    grid : SweepGrid
    measure : Measure, optional
        What each chunk's simulation is reduced to (default :class:`TrackingMetrics`).
    chunk_size : int or None
        Points per simulate call at most (module docstring: Chunking); ``None``: one call per
        group of batchable points. About 1,000 robots keep the compiled engine's threads busy
        and a chunk of 20 s at 1 kHz near a second.
    engine : {"auto", "numpy", "numba"}
        As :func:`~formation_lib.sim.simulate.simulate` (points with ``control_period`` or noise run
        on numpy; ``"numba"`` refuses them).
    client : dask.distributed.Client, optional
        Run the chunks as tasks of this client's cluster (the client stays open).
    scheduler_address : str, optional
        ``"tcp://host:port"`` of a running ``dask scheduler``: a client is opened for the
        sweep and closed after it. Give ``client`` or this, not both.
    store : path, optional
        Folder for one Parquet file per chunk and ``_manifest.json``; a folder holding chunks of
        the same sweep is resumed (only missing chunks run), one of another sweep is refused.
    on_error : {"raise", "report"}
        After every chunk has run: raise :class:`SweepError` if any failed (the result rides
        on it), or return the result with its ``failures``.
    progress : bool or callable
        True: a tqdm progress bar over the chunks to compute; a callable: called as
        ``progress(done, total)`` after each chunk computed.
    threads_per_task : int or None
        Engine threads per chunk on a cluster (default 1: the workers are the parallelism;
        None leaves the engine's default, all the worker's cores). In-process runs use the
        engine's default.
    timeout : float, optional
        On a cluster: seconds to connect and, then, for all chunks to finish; on expiry the
        remaining tasks are cancelled and :class:`TimeoutError` is raised (the chunks stored
        so far stay stored).
    builder : ScenarioBuilder, optional
        What a chunk simulates and which points share a chunk (default
        :class:`~formation_lib.studies.sweep.chunks.CircleScenarios`: one robot per point, the
        parameters of :data:`PARAMETERS`).
    retry : tuple of exception classes
        A chunk of several points that raises one of these is rerun one point at a time; the
        points that fail alone are the failures (one :class:`ChunkFailure` each) and the others
        are in the table. Such a chunk is not stored (a resumed sweep computes it again).

    Returns
    -------
    SweepResult

    Raises
    ------
    ValueError
        A bad argument (named), an engine the grid's points cannot run on, or a store of
        another sweep.
    SweepError
        With ``on_error="raise"``, when chunks failed.
    """
    import pandas as pd

    if not isinstance(grid, SweepGrid):
        raise ValueError(f"grid must be a SweepGrid, got {type(grid).__name__}")
    measure = TrackingMetrics() if measure is None else measure
    if not (callable(measure) and hasattr(measure, "record") and hasattr(measure, "columns")):
        raise ValueError(f"measure must be callable with 'record' and 'columns' attributes "
                             f"(the Measure protocol), got {measure!r}")
    engine = _engine_name(engine)
    builder = CircleScenarios() if builder is None else builder
    if not (callable(builder) and callable(getattr(builder, "groups", None))):
        raise ValueError(f"builder must be callable with a 'groups' method (the ScenarioBuilder "
                         f"protocol), got {builder!r}")
    if not (isinstance(retry, tuple) and all(isinstance(c, type) and issubclass(
            c, BaseException) for c in retry)):
        raise ValueError(f"retry must be a tuple of exception classes, got {retry!r}")
    if on_error not in ("raise", "report"):
        raise ValueError(f"on_error must be 'raise' or 'report', got {on_error!r}")
    if client is not None and scheduler_address is not None:
        raise ValueError("give client or scheduler_address, not both")
    if scheduler_address is not None and not isinstance(scheduler_address, str):
        raise ValueError(f"scheduler_address must be a string such as 'tcp://host:8786', got "
                         f"{scheduler_address!r}")
    if threads_per_task is not None and (isinstance(threads_per_task, bool) or not isinstance(
            threads_per_task, int) or threads_per_task < 1):
        raise ValueError(f"threads_per_task must be an integer >= 1 or None, got "
                         f"{threads_per_task!r}")
    if timeout is not None and not (is_real(timeout) and timeout > 0):
        raise ValueError(f"timeout must be a number > 0 s or None, got {timeout!r}")
    chunks = plan_chunks(grid, chunk_size, builder=builder)
    settings = dict(chunk_size=chunk_size, engine=engine, measure=repr(measure),
                    record=measure.record, version=__version__)
    if not isinstance(builder, CircleScenarios):  # the default's fingerprint as before
        settings.update(builder=repr(builder), retry=[c.__qualname__ for c in retry])
    fingerprint = grid.fingerprint(**settings)
    grid_frame = grid.to_frame()

    store_path = None if store is None else Path(store)
    done: set[int] = set()
    if store_path is not None:
        manifest = dict(format=FORMAT, fingerprint=fingerprint, n_points=len(grid),
                        n_chunks=len(chunks), chunk_size=chunk_size, engine=engine,
                        measure=repr(measure), columns=list(grid.names),
                        measure_columns=list(measure.columns), version=__version__,
                        defaults={k: p.default for k, p in PARAMETERS.items()
                                  if k not in grid.columns})
        done = _open_store(store_path, manifest)

    frames: dict[int, object] = {}
    failures: list[ChunkFailure] = []
    for index in sorted(done):
        frames[index] = _read_chunk(store_path, index, fingerprint)
    todo = [i for i in range(len(chunks)) if i not in done]
    cluster = client is not None or scheduler_address is not None
    threads = threads_per_task if cluster else None

    def task(index: int) -> ChunkTask:
        points, position = chunks[index]
        params = _task_params(grid, points)
        return ChunkTask(index=index, points=points, params=params,
                         seed=_chunk_seed(int(params["seed"][0]), position), engine=engine,
                         measure=measure, threads=threads, builder=builder, retry=retry)

    def failed(index: int, points: np.ndarray, outcome: tuple) -> None:
        failures.append(ChunkFailure(chunk=index, points=points,
                                     parameters=grid_frame.iloc[points], error_type=outcome[0],
                                     message=outcome[1], traceback=outcome[2],
                                     kinds=tuple(outcome[3]) if len(outcome) > 3 else ()))

    def arrived(index: int, outcome) -> None:
        if isinstance(outcome, tuple):
            failed(index, chunks[index][0], outcome)
            return
        partial = isinstance(outcome, RetriedChunk)
        if partial:
            for f in outcome.failures:
                failed(index, np.array([f[0]], dtype=np.int64), f[1:])
            outcome = outcome.frame
        params = grid_frame.iloc[outcome["point"].to_numpy()].reset_index(drop=True)
        frame = pd.concat([outcome[["point"]].assign(chunk=np.int64(index)), params,
                           outcome.drop(columns="point")], axis=1)
        if store_path is not None and not partial:
            _write_chunk(store_path, index, frame, fingerprint)
        frames[index] = frame

    bar = None
    if callable(progress):
        bar = _Report(progress, len(todo))
    elif progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="sweep", unit="chunk")
    try:
        if not cluster:
            for index in todo:
                arrived(index, run_chunk(task(index)))
                if bar is not None:
                    bar.update()
        elif todo:
            _run_on_cluster(todo, task, arrived, client, scheduler_address, timeout, bar)
    finally:
        if bar is not None:
            bar.close()

    if frames:
        table = pd.concat([frames[i] for i in sorted(frames)], ignore_index=True)
        table = table.sort_values("point", kind="stable").reset_index(drop=True)
    else:
        table = pd.DataFrame({"point": np.zeros(0, dtype=np.int64),
                              "chunk": np.zeros(0, dtype=np.int64),
                              **{k: grid_frame[k].iloc[:0] for k in grid_frame},
                              **{c: np.zeros(0) for c in measure.columns}})
    result = SweepResult(table=table, failures=tuple(sorted(failures, key=lambda f: f.chunk)),
                         grid=grid, n_chunks=len(chunks), computed=tuple(sorted(
                             i for i in todo if i in frames)), loaded=tuple(sorted(done)),
                         fingerprint=fingerprint)
    if on_error == "raise":
        result.raise_for_failures()
    return result


class _Report:
    """A progress callable behind the tqdm bar's ``update``/``close``."""

    def __init__(self, func, total: int) -> None:
        self.func, self.total, self.done = func, total, 0

    def update(self) -> None:
        self.done += 1
        self.func(self.done, self.total)

    def close(self) -> None:
        pass


def _run_on_cluster(todo, task, arrived, client, scheduler_address, timeout, bar) -> None:
    import uuid

    from distributed import Client, as_completed

    own = None
    if client is None:
        own = client = Client(scheduler_address, timeout=timeout if timeout else "30s",
                              set_as_default=False)
    futures = {}
    try:
        tag = uuid.uuid4().hex[:8]
        for index in todo:
            fut = client.submit(run_chunk, task(index), key=f"formation_lib-sweep-{tag}-{index}",
                                pure=False, priority=-index)
            futures[fut] = index
        try:
            # the client's own loop: a client opened here is not the default one
            for fut in as_completed(list(futures), loop=client.loop, timeout=timeout):
                index = futures.pop(fut)
                if fut.status == "finished":
                    outcome = fut.result()
                else:  # lost worker, cancelled task: reported like a failed simulation
                    exc = fut.exception() if fut.status == "error" else None
                    outcome = (type(exc).__name__ if exc else fut.status,
                               str(exc) if exc else f"task {fut.status}", "")
                fut.release()
                arrived(index, outcome)
                if bar is not None:
                    bar.update()
        except Exception as exc:
            if type(exc).__name__ == "TimeoutError":
                raise TimeoutError(f"sweep: {len(futures)} chunks unfinished after timeout = "
                                   f"{timeout} s; the chunks that arrived are kept (and "
                                   "stored)") from exc
            raise
    finally:
        for fut in futures:
            fut.cancel()
        if own is not None:
            own.close()
