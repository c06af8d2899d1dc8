"""Parameter sweeps: a grid of closed-loop scenarios mapped to metrics, in batches, in-process or
on a Dask cluster, persisted chunk by chunk and resumable.

A sweep in three lines::

    from formation_lib.studies.sweep import SweepGrid, sweep

    grid = SweepGrid.product(e_y0=np.linspace(-1, 1, 21), kx=[1.0, 2.0, 4.0], t_final=20.0)
    table = sweep(grid).table          # pandas DataFrame: one row per point

The parameters (:data:`PARAMETERS`; "per robot": batched in one call)
---------------------------------------------------------------------
======================== ================ ========= =========================================
name                     default          unit      meaning
======================== ================ ========= =========================================
``radius``, ``speed``    2.0, 0.5         m, m/s    clockwise reference circle (per robot)
``e_x0, e_y0, e_theta0`` 0, 0, 0          m, m, rad initial posture error, eq. (10) (per robot)
``controller``           ``"kanayama"``             ``"pdc"``, ``"kanayama-lmi"``,
                                                    ``"kanayama"``, ``"paper-literal"``, or
                                                    a controller object (below)
``kx, ky, ktheta``       None (2, 16, 8)  1/s, ...  Kanayama gains, eq. (12) (per robot;
                                                    ``controller="kanayama"`` only)
``robot_<f>``            RobotParams()    SI        the plant, ``f`` in R L d m_c m_w I_c I_w I_m
``model_<f>``            None (= plant)   SI        the computed torque's model of the robot
``pid_<f>``              PidGains()       SI        ``f`` in kr kp ki kd derivative_filter
                                                    reference_filter, eq. (24)
``wheel_limit``          15.0             rad/s     None or inf: no limit
``dynamics``             True                       dynamic loop, or ideal wheels
``t_final``, ``dt``      20.0, 1e-3       s         duration and RK4 step
``record_every``         1                steps     sampling of the metrics
``control_period``       None             s         zero-order hold
``wheel_speed_noise``    0.0              rad/s     measurement noise std (per robot)
``seed``                 0                          noise seed (see Seeds below)
``initial_wheel_speeds`` ``"reference"``            or ``"rest"``
``tag_<name>``           (none)                     free label column, not simulated
======================== ================ ========= =========================================

The pieces
----------
:class:`SweepGrid`
    A frozen, validated table of *points*, one column per parameter of :data:`PARAMETERS`
    (the scenario: circle ``radius``/``speed``, initial error ``e_x0, e_y0, e_theta0``,
    ``controller`` and Kanayama gains ``kx, ky, ktheta``, the plant ``robot_*`` and the
    controller's model ``model_*`` (:class:`~formation_lib.robot.params.RobotParams` fields), the
    PID ``pid_*`` (:class:`~formation_lib.control.pid.PidGains` fields), ``wheel_limit``,
    ``dynamics``, ``t_final``, ``dt``, ``record_every``, ``control_period``,
    ``wheel_speed_noise``, ``seed``, ``initial_wheel_speeds``) plus free ``tag_*`` columns
    carried to the table untouched. A parameter not in the grid takes its default
    (:data:`PARAMETERS`: :class:`~formation_lib.sim.spec.RunSpec`'s defaults, units from its
    fields' metadata and from those of the parameter dataclasses; ``t_final`` 20 s and ``seed``
    0 are the sweep's own, :data:`~formation_lib.studies.sweep.grid.SWEEP_DEFAULTS`). Build it
    with :meth:`SweepGrid.product` (Cartesian product, first axis slowest), :meth:`SweepGrid.points`
    (columns zipped point by point), ``a * b`` (product of two grids) and ``a + b``
    (concatenation). Every entry is checked when the grid is built; a bad one is refused with
    the parameter's name, the value given, its point and what is accepted.
:func:`sweep`
    Runs the grid. Points are cut into *chunks*, each one
    :func:`~formation_lib.sim.simulate.simulate` call on a batch of robots, and each chunk's
    results are measured by a *measure* (default :class:`TrackingMetrics`: the twelve metrics
    of :func:`formation_lib.analysis.metrics.tracking_metrics` and the final pose, from
    ``record="metrics"``). Returns a :class:`SweepResult`, whose ``table`` has the grid's
    parameters beside the metrics.

Chunking (deterministic: a function of the grid and ``chunk_size`` only)
------------------------------------------------------------------------
Per-robot quantities batch into one call: the circle (``radius``, ``speed``, for the
hand-tuned ``"kanayama"``), the initial error, the Kanayama gains and the wheel-speed noise
level. Everything else (the controller, the LMI designs' circle, robot, model, PID, limit,
duration, step, sampling, seed, ...) is one value per call, so points are first grouped by
those values (groups in order of first appearance in the grid, points in grid order inside a
group) and each group is cut into consecutive chunks of at most ``chunk_size`` points
(``None``: one chunk per group). Chunk ``k`` is the same set of points however and wherever it
runs, so its results are the same in-process and on a cluster.

*Seeds.* The wheel-speed noise of :func:`~formation_lib.sim.simulate.simulate` is one Generator per
call, robot ``i`` taking column ``i``: a noisy point's draw depends on its place in its chunk,
which the grid and ``chunk_size`` fix. The first chunk of a group draws from
``numpy.random.default_rng(seed)`` (so a group that fits in one chunk is exactly
``simulate(..., seed=seed)``); chunk ``j >= 1`` of the group from
``default_rng(SeedSequence(seed, spawn_key=(j,)))``, an independent stream (the same ``seed`` for
every chunk would give the first robots of each chunk the same noise).

Results of one point do not depend on the rest of its chunk on the compiled engine (robots are
integrated independently, bit-identical to a call with the robot alone); on the numpy engine
they agree with a call of other batch size to round-off (vectorised ufuncs), which is why the
tests compare a sweep with direct calls to the engine's tolerance and a sweep with itself on a
cluster bit for bit.

Controller objects
------------------
A ``controller`` entry may be an object instead of a name: a user law
(:func:`formation_lib.custom_law`), a built controller (``Kanayama(gains)``,
``make_controller(...)``) or a plain Python callable ``(t, error, ref) -> (v_d, w_d)`` (the
numpy loop). It is used as given; its per-robot rows (a ``custom_law``'s ``(n, k)`` params, a
``Kanayama``'s ``(n, 3)`` gains) go one to each point that uses the object, in grid order, as
the robots of a batch take them, so each chunk gets the rows of its points. A grid refuses an
object whose row count is neither 1 nor its number of points, and Kanayama gain columns
(``kx``, ...) beside an object. Points with one object share calls (grouped by identity); the
table, the store and the fingerprint name an object by its ``repr`` and a digest of its code
and parameters (:func:`~formation_lib.studies.sweep.grid.controller_label`), so that a store is
resumed only by the same law.

Other scenarios
---------------
What a chunk simulates is a :class:`ScenarioBuilder` (``sweep(grid, builder=...)``): which
points share a call (``groups``) and the call's arguments. The default,
:class:`CircleScenarios`, is the table above; a study with scenarios of its own (the
calibration's single robots and formations, :mod:`formation_lib.studies.calibration`) reads its
``tag_*`` columns, and its measure reduces each point's robots to its values.

Failures, persistence, resuming
-------------------------------
A chunk whose call raises (e.g. :class:`~formation_lib.sim.result.SimulationDiverged`) is recorded
as a :class:`ChunkFailure` with its points' parameters and the message; the other chunks run on
and are kept. With ``retry=(exception classes)`` a chunk that raises one of them is rerun one
point at a time, so that one bad point costs only itself (a failure per point that fails
alone; such a chunk is not stored). ``on_error="raise"`` (default) raises :class:`SweepError`
at the end, carrying the result (``exc.result``); ``on_error="report"`` returns it. With
``store=folder`` every chunk is written as it arrives to ``folder/chunk-NNNNNN.parquet``
(parameters and metrics of its points; written under a temporary name in the same folder, then
renamed, so a reader never sees half a file), and the folder's ``_manifest.json`` holds the
sweep's fingerprint (SHA-256 of the grid's columns, ``chunk_size``, the measure, the engine and
the library version). A sweep given a store that holds chunks computes only the missing ones
(failed chunks are retried) and refuses a store written for another sweep.

Where it runs
-------------
In-process by default: chunks one after the other in this process (each call uses the
compiled engine's threads), no cluster, no extra process. With ``client=`` (a
``dask.distributed.Client``) or ``scheduler_address=`` (``"tcp://host:8786"``; a client is
opened and closed), each chunk is one task; the results come back to this process, which
writes the store, so only this machine needs the folder. Each task runs the engine on one
thread (``threads_per_task``), the cluster's workers being the parallelism; the workers need
the same environment (``formation_lib`` importable, same versions).

Why a pandas DataFrame, not an xarray Dataset
---------------------------------------------
A sweep is a list of points, not always a dense array: concatenated grids, zipped columns (a
list of plants), mixed types (controller names beside gains), and failed chunks leave holes.
A long table with one row per point holds all of these without padding, is what Parquet
stores natively (one file per chunk, read back with ``pandas.read_parquet(folder)``), and
is what grouping, filtering and plotting libraries take. When a grid is a full product the
dense view is one call away, ``table.set_index([...]).to_xarray()``.
"""

from __future__ import annotations

from formation_lib.studies.sweep.chunks import (
    ChunkFailure,
    ChunkTask,
    CircleScenarios,
    RetriedChunk,
    ScenarioBuilder,
    plan_chunks,
    run_chunk,
)
from formation_lib.studies.sweep.grid import FORMAT, PARAMETERS, Parameter, SweepGrid
from formation_lib.studies.sweep.measures import Measure, TrackingMetrics
from formation_lib.studies.sweep.results import SweepError, SweepResult
from formation_lib.studies.sweep.runners import sweep

__all__ = ["PARAMETERS", "Parameter", "SweepGrid", "Measure", "TrackingMetrics", "ChunkFailure",
           "ChunkTask", "SweepResult", "SweepError", "sweep", "plan_chunks", "run_chunk", "FORMAT",
           "ScenarioBuilder", "CircleScenarios", "RetriedChunk"]
