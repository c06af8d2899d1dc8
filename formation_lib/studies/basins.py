"""Studies beyond the paper: basins of attraction and larger, changing formations.

Basins of attraction (:func:`basin_map`, ``notebooks/basins.ipynb``)
--------------------------------------------------------------------
A grid of initial posture errors in one plane of ``(e_x, e_y, e_theta)`` (the third component
fixed), every grid point a robot of **one** :func:`~formation_lib.sim.simulate.simulate` call on
identical circles, with the dynamic loop and the wheel-speed limit on. For each point:

* *converged*: the error is inside the tolerance box ``|p_e| <= position_tol`` and
  ``|e_theta| <= heading_tol`` at ``t_final`` and stays inside from the *settling time* on
  (the first recorded time after which it never leaves the box; ``inf`` if it ends outside);
* *time at the wheel limit*: recorded samples with the limiter active times the sampling
  interval [s];
* *certified*: inside the LMI certificate of the design (``e^T P e <= 1`` and inside the
  design region, :meth:`formation_lib.control.pdc.PdcDesign.certifies`), for the certified designs
  ``"pdc"`` and ``"kanayama-lmi"``; the hand-tuned ``"kanayama"`` has no LMI certificate.
  The certificate is a statement about the kinematic loop with ideal velocity tracking (and
  wheel references inside the limit by LMI 20), so a certified point that fails in the full
  loop would show that the dynamics break it; the maps count those.
* with ``compare_unlimited=True``, the same grid again without the wheel limit: a point that
  converges without the limit and not with it is *broken by saturation*.

Larger and changing formations (:func:`formation_study`, ``notebooks/larger_formations.ipynb``)
------------------------------------------------------------------------------------------------
Named runs (:data:`FORMATION_RUNS`): the shapes of :mod:`formation_lib.reference.shapes` for 5 and 7
robots on a wide circle, a leader-of-leader chain, smooth formation changes on the circle and
on a lemniscate, and a change whose slots pass 0.1 m from each other, which
:func:`formation_lib.analysis.metrics.min_inter_robot_distance` must flag below
:func:`formation_lib.reference.shapes.safety_distance`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from formation_lib.analysis.metrics import settling_time
from formation_lib.checks import POSITIVE, real, real_pair
from formation_lib.control.kanayama import Kanayama
from formation_lib.paper import PAPER, SCENARIO
from formation_lib.reference.curves import circle
from formation_lib.sim.result import SimulationResult
from formation_lib.viz.basin_plots import basin_figures, plot_basin

__all__ = ["PLANES", "BasinOutcome", "BASIN_CONTROLLERS", "BasinMap", "basin_design", "basin_map",
           "plot_basin", "basin_study", "basin_figures", "basin_report"]


PLANES = {"ey_etheta": (1, 2), "ex_ey": (0, 1)}
"""Grid planes: name -> the two components of ``(e_x, e_y, e_theta)`` varied (x axis, y axis)."""

BASIN_CONTROLLERS = ("pdc", "kanayama-lmi", "kanayama")

_NAMES = ("e_x", "e_y", "e_theta")


# --- basins of attraction -----------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BasinMap:
    """Outcome of every initial error of a grid (arrays indexed ``[iy, ix]``).

    Attributes
    ----------
    controller : str
    plane : str
        Key of :data:`PLANES`.
    axes : (int, int)
        Components of ``(e_x, e_y, e_theta)`` along the map's x and y axes.
    x, y : ndarray, shapes (nx,), (ny,)
        Grid values in the units of their component ([m] or [rad]).
    initial_error : ndarray, shape (ny, nx, 3)
        ``(e_x [m], e_y [m], e_theta [rad])`` of every point.
    converged : ndarray of bool, shape (ny, nx)
    settling_time : ndarray, shape (ny, nx)
        [s]; ``inf`` where not converged.
    final_position_error : ndarray, shape (ny, nx)
        ``|p_e(t_final)|`` [m].
    final_heading_error : ndarray, shape (ny, nx)
        ``|e_theta(t_final)|`` [rad].
    saturated_time : ndarray, shape (ny, nx)
        Time at the wheel-speed limit [s] (sampled every ``record_every`` steps).
    converged_unlimited : ndarray of bool, shape (ny, nx), or None
        The same grid without the wheel limit (``compare_unlimited=True``).
    certified : ndarray of bool, shape (ny, nx), or None
        Inside the LMI certificate (None for ``"kanayama"``).
    P : ndarray, shape (3, 3), or None
        The certificate's ``e^T P e <= 1``.
    region_half_widths : ndarray, shape (3,), or None
        Box where the design's fuzzy model is exact.
    parameters : dict
        Everything the map was computed from (reproducible from these alone).
    """

    controller: str
    plane: str
    axes: tuple[int, int]
    x: np.ndarray
    y: np.ndarray
    initial_error: np.ndarray
    converged: np.ndarray
    settling_time: np.ndarray
    final_position_error: np.ndarray
    final_heading_error: np.ndarray
    saturated_time: np.ndarray
    converged_unlimited: np.ndarray | None
    certified: np.ndarray | None
    P: np.ndarray | None
    region_half_widths: np.ndarray | None
    parameters: dict

    @property
    def broken_by_saturation(self) -> np.ndarray | None:
        """Converges without the wheel limit but not with it, shape (ny, nx) (None if unknown)."""
        if self.converged_unlimited is None:
            return None
        return self.converged_unlimited & ~self.converged

    def summary(self) -> dict[str, object]:
        """Counts and fractions of the map (the numbers its notebook prints and stores).

        ``certified_fraction_of_converged`` is how much of the observed basin (on this grid) the
        certificate covers: 1 would be a tight certificate, small values a conservative one.
        """
        n = int(self.converged.size)
        conv = int(self.converged.sum())
        out: dict[str, object] = {
            "controller": self.controller, "plane": self.plane, "grid_points": n,
            "converged": conv, "converged_fraction": conv / n,
            "max_settling_time_s": (float(np.max(self.settling_time[self.converged]))
                                    if conv else math.nan),
            "median_settling_time_s": (float(np.median(self.settling_time[self.converged]))
                                       if conv else math.nan),
            "points_at_wheel_limit": int(np.sum(self.saturated_time > 0)),
            "not_converged_at_wheel_limit": int(np.sum((self.saturated_time > 0)
                                                       & ~self.converged)),
        }
        if self.certified is not None:
            cert = int(self.certified.sum())
            out.update(certified=cert,
                       certified_and_converged=int(np.sum(self.certified & self.converged)),
                       certified_not_converged=int(np.sum(self.certified & ~self.converged)),
                       certified_fraction_of_converged=(
                           float(np.sum(self.certified & self.converged)) / conv
                           if conv else math.nan))
        if self.converged_unlimited is not None:
            out.update(converged_unlimited=int(self.converged_unlimited.sum()),
                       broken_by_saturation=int(self.broken_by_saturation.sum()))
        return out


def basin_design(controller: str, *, radius: float = SCENARIO.radius,
                 speed: float = SCENARIO.speed):
    """The kinematic law called ``controller`` and its certificate, for a circle run.

    Returns ``(law, design)``: ``design`` is the :class:`~formation_lib.control.pdc.PdcDesign` or
    :class:`~formation_lib.control.kanayama_lmi.KanayamaLmiDesign` (None for ``"kanayama"``). The
    design adapts as :func:`formation_lib.studies.experiments.resolve_controller`'s does
    (:func:`formation_lib.control.adaptive.certified_design`): a region covering the circle's
    ``(v_r, w_r)``, the largest certifiable rate up to the requested one, (19) at the paper's
    ``(0, -0.5, 0)``; ``law.certification`` says what it certifies.
    """
    if controller not in BASIN_CONTROLLERS:
        raise ValueError(f"controller must be one of {BASIN_CONTROLLERS}, got {controller!r}")
    if controller == "kanayama":
        return Kanayama(), None
    from formation_lib.control.adaptive import certified_design, reference_velocities
    from formation_lib.control.kanayama_lmi import KanayamaLmiSpec
    from formation_lib.control.pdc import PdcSpec
    # constant velocities on a circle: the state at t = 0 is the whole run's
    velocities = reference_velocities(circle(radius=float(radius), speed=float(speed)), 0.0)
    spec = PdcSpec() if controller == "pdc" else KanayamaLmiSpec()
    design, status = certified_design(spec, velocities=velocities)
    return design.controller(status), design


def _grid(plane: str, x_range, y_range, n, fixed) -> tuple[tuple[int, int], np.ndarray,
                                                            np.ndarray, np.ndarray]:
    if plane not in PLANES:
        raise ValueError(f"plane must be one of {tuple(PLANES)}, got {plane!r}")
    try:
        nx, ny = (int(k) for k in ((n, n) if isinstance(n, int | np.integer) else n))
    except (TypeError, ValueError):
        raise ValueError(f"n must be an integer or an (nx, ny) pair, got {n!r}") from None
    if isinstance(n, bool) or nx < 2 or ny < 2 or nx * ny > 1_000_000:
        raise ValueError(f"n must give 2 to 1000 points per axis (nx * ny <= 1e6), got {n!r}")
    fixed = np.asarray(fixed, dtype=float)
    if fixed.shape != (3,) or not np.all(np.isfinite(fixed)):
        raise ValueError(f"fixed must be 3 finite numbers (e_x [m], e_y [m], e_theta [rad]), "
                         f"got {fixed!r}")
    axes = PLANES[plane]
    x = np.linspace(*real_pair("x_range", x_range, strict=True), nx)
    y = np.linspace(*real_pair("y_range", y_range, strict=True), ny)
    e0 = np.broadcast_to(fixed, (ny, nx, 3)).copy()
    e0[..., axes[0]] = x[None, :]
    e0[..., axes[1]] = y[:, None]
    return axes, x, y, e0


def _outcome(result: SimulationResult, position_tol: float, heading_tol: float):
    err = result.posture_error
    pos = np.hypot(err[..., 0], err[..., 1])
    # both tolerances at once: the box is left when either normalised error exceeds 1
    scaled = np.maximum(pos / position_tol, np.abs(err[..., 2]) / heading_tol)
    settle = settling_time(result.time, scaled, 1.0)
    return settle, pos[-1], np.abs(err[-1, :, 2])


@dataclass(frozen=True)
class BasinOutcome:
    """The sweep measure of :func:`basin_map` (:class:`formation_lib.studies.sweep.Measure`).

    Columns: ``settling_time_s`` into the box ``|p_e| <= position_tol`` [m],
    ``|e_theta| <= heading_tol`` [rad] (``inf`` if it ends outside), the final
    ``|p_e|`` [m] and ``|e_theta|`` [rad], and the time at the wheel limit [s] (samples with
    the limiter active times ``record_every * dt``).
    """

    position_tol: float
    heading_tol: float
    record: ClassVar[tuple[str, ...]] = ("posture_error", "saturated")
    columns: ClassVar[tuple[str, ...]] = ("settling_time_s", "final_position_error_m",
                                          "final_heading_error_rad", "saturated_time_s")

    def __call__(self, result: SimulationResult, params) -> dict[str, np.ndarray]:
        settle, pos, head = _outcome(result, self.position_tol, self.heading_tol)
        sat = result.saturated.sum(axis=0) * (params["record_every"][0] * params["dt"][0])
        return dict(zip(self.columns, (settle, pos, head, sat), strict=True))


def basin_map(controller: str = "pdc", *, plane: str = "ey_etheta",
              x_range: Sequence[float] = (-4.0, 4.0),
              y_range: Sequence[float] = (-math.pi, math.pi), n: int | Sequence[int] = 25,
              fixed: Sequence[float] = (0.0, 0.0, 0.0), t_final: float = 20.0,
              dt: float = 2e-3, radius: float = SCENARIO.radius, speed: float = SCENARIO.speed,
              wheel_limit: float = PAPER.wheel_limit, dynamics: bool = True, record_every: int = 50,
              position_tol: float = 0.01, heading_tol: float = 0.01,
              compare_unlimited: bool = False, engine: str = "auto",
              chunk_size: int | None = None, client=None, scheduler_address: str | None = None,
              store: str | os.PathLike | None = None, progress: bool = False) -> BasinMap:
    """Convergence, settling time and saturation over a grid of initial errors, in one batch.

    Parameters
    ----------
    controller : {"pdc", "kanayama-lmi", "kanayama"}
    plane : {"ey_etheta", "ex_ey"}
        The two components varied (:data:`PLANES`).
    x_range, y_range : (low, high)
        Grid extent along the plane's first and second component, [m] or [rad]; both ends are
        grid points.
    n : int or (nx, ny)
        Points per axis, 2 to 1000 each.
    fixed : (3,)
        The initial error's other component (the one not in the plane) [m or rad].
    t_final : float
        Duration [s]; "converged" means converged by then.
    dt : float
        RK4 step [s]. The default 2 ms is stable for the wheel loop (its fastest time constant
        is the 10 ms derivative filter) and ``tests/test_studies.py`` checks that it gives the
        same verdicts as 1 ms on a coarse grid.
    radius, speed : float
        The clockwise reference circle [m], [m/s], the same for every grid point.
    wheel_limit : float
        [rad/s], > 0.
    dynamics : bool
        Simulate the dynamic loop (the issue's setting) or ideal wheel tracking.
    record_every : int
        Sampling of the outcome in steps: the settling time's resolution is
        ``record_every * dt`` (default 0.1 s).
    position_tol, heading_tol : float
        Convergence box ``|p_e| <= position_tol`` [m], ``|e_theta| <= heading_tol`` [rad].
    compare_unlimited : bool
        Also simulate the grid without the wheel limit (a second batch), to find the points the
        limit breaks.
    engine : {"auto", "numpy", "numba"}
        As :func:`~formation_lib.sim.simulate.simulate`.
    chunk_size, client, scheduler_address, store, progress
        As :func:`formation_lib.studies.sweep.sweep`, which runs the grid. The default
        ``chunk_size`` None runs every grid point in one simulate call (one more for
        ``compare_unlimited``); with ``store`` an interrupted map resumes where it stopped.

    Returns
    -------
    BasinMap
        Bit-for-bit reproducible from these parameters (no random draws; the same engine).
    """
    from formation_lib.studies.sweep import SweepGrid, sweep

    t_final = real("t_final", t_final, POSITIVE)
    wheel_limit = real("wheel_limit", wheel_limit, POSITIVE)
    position_tol = real("position_tol", position_tol, POSITIVE)
    heading_tol = real("heading_tol", heading_tol, POSITIVE)
    axes, x, y, e0 = _grid(plane, x_range, y_range, n, fixed)
    _, design = basin_design(controller, radius=real("radius", radius, POSITIVE),
                             speed=real("speed", speed, POSITIVE))
    flat = e0.reshape(-1, 3)
    # the limited map's points first, then (compare_unlimited) the same points without limit
    grid = SweepGrid.product(
        wheel_limit=[wheel_limit, None] if compare_unlimited else [wheel_limit],
        controller=controller, radius=radius, speed=speed, t_final=t_final, dt=dt,
        dynamics=dynamics, record_every=record_every,
    ) * SweepGrid.points(e_x0=flat[:, 0], e_y0=flat[:, 1], e_theta0=flat[:, 2])
    table = sweep(grid, measure=BasinOutcome(position_tol, heading_tol), chunk_size=chunk_size,
                  engine=engine, client=client, scheduler_address=scheduler_address,
                  store=store, progress=progress).table
    shape = e0.shape[:2]
    limited, free = table.iloc[:flat.shape[0]], table.iloc[flat.shape[0]:]
    settle = limited["settling_time_s"].to_numpy()
    unlimited = (np.isfinite(free["settling_time_s"].to_numpy()).reshape(shape)
                 if compare_unlimited else None)
    certified = None if design is None else np.asarray(design.certifies(e0)).reshape(shape)
    params = dict(controller=controller, plane=plane, x_range=list(map(float, x_range)),
                  y_range=list(map(float, y_range)), n=[len(x), len(y)],
                  fixed=[float(v) for v in fixed], t_final=t_final, dt=dt, radius=radius,
                  speed=speed, wheel_limit=wheel_limit, dynamics=dynamics,
                  record_every=record_every, position_tol=position_tol,
                  heading_tol=heading_tol, compare_unlimited=compare_unlimited, engine=engine)
    return BasinMap(
        controller=controller, plane=plane, axes=axes, x=x, y=y, initial_error=e0,
        converged=np.isfinite(settle).reshape(shape), settling_time=settle.reshape(shape),
        final_position_error=limited["final_position_error_m"].to_numpy().reshape(shape),
        final_heading_error=limited["final_heading_error_rad"].to_numpy().reshape(shape),
        saturated_time=limited["saturated_time_s"].to_numpy().reshape(shape),
        converged_unlimited=unlimited, certified=certified,
        P=None if design is None else np.array(design.P),
        region_half_widths=None if design is None else np.array(design.region.half_widths),
        parameters=params)


def basin_study(controllers: Sequence[str] = ("pdc", "kanayama"),
                *, planes: Mapping[str, Sequence[Sequence[float]]] | None = None,
                **kwargs) -> tuple[BasinMap, ...]:
    """:func:`basin_map` for every plane and controller (one batch each, planes first).

    ``planes`` maps a key of :data:`PLANES` to its ``(x_range, y_range)``; default
    ``e_y, e_theta`` over ``[-4, 4] m x [-pi, pi]`` and ``e_x, e_y`` over ``[-4, 4]^2 m``.
    Other keyword arguments go to :func:`basin_map`.
    """
    planes = ({"ey_etheta": ((-4.0, 4.0), (-math.pi, math.pi)),
               "ex_ey": ((-4.0, 4.0), (-4.0, 4.0))} if planes is None else planes)
    if not controllers or not planes:
        raise ValueError("controllers and planes must both be non-empty")
    return tuple(basin_map(c, plane=plane, x_range=rng[0], y_range=rng[1], **kwargs)
                 for plane, rng in planes.items() for c in controllers)


def basin_report(basins: Sequence[BasinMap], *, run_name: str, parameters: Mapping[str, object],
                 output_dir: str | os.PathLike) -> str:
    """Write ``output_dir/metrics/<run_name>.json`` and return the claims beside the numbers."""
    from formation_lib.studies.experiments import write_metrics

    summaries = [b.summary() for b in basins]
    rows = []
    for s in summaries:
        if "certified" in s:
            rows.append(dict(
                quantity=f"{s['controller']} {s['plane']}: certified points that do not "
                         "converge in the full loop",
                claim="0 (the certificate is sound)", value=s["certified_not_converged"],
                holds=s["certified_not_converged"] == 0))
    payload = dict(run=run_name, experiment="basins", parameters=dict(parameters),
                   maps=summaries, claims=rows)
    write_metrics(Path(output_dir) / "metrics" / f"{run_name}.json", payload)
    lines = []
    for s in summaries:
        line = (f"{s['controller']:>12} {s['plane']:>9}: {s['converged']}/{s['grid_points']} "
                f"converged ({100 * s['converged_fraction']:.1f} %), settling median "
                f"{s['median_settling_time_s']:.2f} s, max {s['max_settling_time_s']:.2f} s; "
                f"{s['points_at_wheel_limit']} points reach the wheel limit, "
                f"{s['not_converged_at_wheel_limit']} of them do not converge")
        if "certified" in s:
            line += (f"; certified {s['certified']} points = "
                     f"{100 * s['certified_fraction_of_converged']:.1f} % of the converged "
                     f"ones, {s['certified_not_converged']} certified but not converged")
        if "broken_by_saturation" in s:
            line += (f"; {s['broken_by_saturation']} converge only without the limit "
                     f"({s['converged_unlimited']} converge without it)")
        lines.append(line)
    lines.append("")
    for r in rows:
        lines.append(f"[{'holds' if r['holds'] else 'FAILS'}] {r['quantity']}: claim "
                     f"{r['claim']}, measured {r['value']}")
    return "\n".join(lines)


