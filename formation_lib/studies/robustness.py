"""Robustness of the nominal design (beyond the paper): model mismatch, sampling and noise.

The controllers are designed for the nominal robot (:class:`~formation_lib.robot.params.RobotParams`
defaults) and the computed torque keeps that robot as its model, while the simulated plant is
perturbed, the controller is sampled, and its wheel-speed measurement is noisy
(``notebooks/robustness.ipynb``). Every case is the single robot from the initial error
``(0, -0.5 m, 0)`` on the default clockwise circle (radius 2 m, 0.5 m/s), with the dynamics and
the 15 rad/s wheel limit on.

Cases (one set per controller, :func:`robustness_study`)
--------------------------------------------------------
* ``nominal``: exact model, continuous control, no noise.
* ``sample``: plants whose ``m_c, m_w, I_c, I_w, I_m, d`` (:data:`MISMATCH_PARAMETERS`) are each
  scaled by an independent factor drawn uniformly from ``[1 - spread, 1 + spread]`` (seeded).
* ``corner``: the 8 corners of the box with mass ``(m_c, m_w)``, inertia ``(I_c, I_w, I_m)``
  and ``d`` (:data:`GROUPS`) each at ``1 - spread`` or ``1 + spread``, the members of a group
  together (a heavier robot is heavier in every part).
* ``sweep``: one group at a time over ``[1 - spread, 1 + spread]``, the others nominal (the
  figure of steady error against the factor).
* ``sampled``: the nominal plant under zero-order hold at each control period and with each
  wheel-speed noise level (``simulate``'s ``control_period`` and ``wheel_speed_noise``; the
  noise is drawn once per period, so its effect does not depend on the integration step, which
  per-step noise under continuous control would).
* ``custom``: plants given as factor vectors (``extra_plants``).
* ``combined``: the lightest and the heaviest corner (every factor at ``1 - spread``, resp.
  ``1 + spread``) at the longest control period and the largest noise. They are the extremes
  of the wheel loop's gain ``g = M-bar_model / M-bar_plant`` (:func:`wheel_loop_radius`),
  the one number the sampled loop is sensitive to: at 50 ms the default PID is stable only
  for ``g`` below about 1.2, i.e. a plant at most about 18 % lighter than its model.

Outcome of a case
-----------------
The steady position and orientation errors and the peak wheel speed are those of
:func:`formation_lib.analysis.metrics.tracking_metrics` (``max`` over the last 20 % of the run). A
case is ``converged`` when both steady errors are inside the box ``position_tol`` [m],
``heading_tol`` [rad] (default 1 cm and 0.01 rad, the basin maps' box), ``not converged`` when
the run stays finite but ends outside it, and ``diverged`` when the state becomes non-finite
or leaves the physical envelope of :mod:`formation_lib.sim.envelope`
(:class:`~formation_lib.sim.result.SimulationDiverged`, caught and reported).

*Noisy cases are judged over several noise realisations.* One realisation's steady error is a
random number: at 50 ms and 0.2 rad/s the heaviest plant's lies at about the 1 cm box, and a
verdict from one draw flips with the seed. A noisy case (``sampled`` with noise > 0,
``combined``) therefore runs ``noise_realisations`` robots in its batch, each with its own
stream of :mod:`formation_lib.sim.noise` (realisation 0 is the robot a one-realisation study
runs), and is ``converged`` only when every realisation is; its metrics and trace are those
of the worst realisation (the largest steady error relative to the box), except the peak wheel
speed, which is the largest over the realisations (its claim is a bound, so it is judged on the
highest peak, not on the peak of the realisation with the worst error);
:attr:`RobustnessCase.realisations` and :attr:`RobustnessCase.realisation_peaks` list every
realisation's steady position error and peak wheel speed.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation_lib.analysis.metrics import BAND_FLOOR_M, tracking_metrics
from formation_lib.checks import POSITIVE, Bounds, choice, integer, real
from formation_lib.control.wheel_loop import critical_wheel_loop_gain, wheel_loop_radius
from formation_lib.paper import PAPER, SCENARIO
from formation_lib.reference.curves import circle
from formation_lib.robot.params import RobotParams
from formation_lib.sim.engine import METRIC_KEYS
from formation_lib.sim.result import SimulationDiverged, StepTooLarge
from formation_lib.sim.simulate import simulate
from formation_lib.viz.robustness_plots import (
    plot_case_overview,
    plot_mismatch_sweeps,
    plot_sampled_traces,
    robustness_figures,
)

__all__ = [
    "MISMATCH_PARAMETERS",
    "GROUPS",
    "ROBUSTNESS_CONTROLLERS",
    "perturbed_robot",
    "mismatch_sample",
    "mismatch_corners",
    "mismatch_sweep",
    "wheel_loop_radius",
    "critical_wheel_loop_gain",
    "RobustnessCase",
    "RobustnessStudy",
    "robustness_study",
    "plot_mismatch_sweeps",
    "plot_case_overview",
    "plot_sampled_traces",
    "robustness_figures",
    "robustness_report",
]

MISMATCH_PARAMETERS = ("m_c", "m_w", "I_c", "I_w", "I_m", "d")
"""The :class:`~formation_lib.robot.params.RobotParams` fields a plant may get wrong, in factor
order."""

GROUPS = {"mass": (0, 1), "inertia": (2, 3, 4), "d": (5,)}
"""Physical groups of :data:`MISMATCH_PARAMETERS` (indices), moved together at the corners."""

ROBUSTNESS_CONTROLLERS = ("pdc", "kanayama", "kanayama-lmi")


def _factors(value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (len(MISMATCH_PARAMETERS),) or not np.all(np.isfinite(arr)) \
            or not np.all(arr > 0):
        raise ValueError(f"factors must be {len(MISMATCH_PARAMETERS)} finite numbers > 0 (one "
                         f"per {MISMATCH_PARAMETERS}), got {value!r}")
    return arr


def _spread(value) -> float:
    # factors in [1 - spread, 1 + spread] must stay > 0
    return real("spread", value, Bounds(ge=0.0, lt=1.0))


def perturbed_robot(factors: Sequence[float], *, nominal: RobotParams | None = None
                    ) -> RobotParams:
    """``nominal`` with ``m_c, m_w, I_c, I_w, I_m, d`` multiplied by ``factors``.

    Parameters
    ----------
    factors : array_like, shape (6,)
        One factor > 0 per :data:`MISMATCH_PARAMETERS`; ``R`` and ``L`` stay nominal (the
        kinematics are assumed known; the study is about the dynamic model).
    nominal : RobotParams, optional
        Default the Fukao et al. (2000) robot.
    """
    nominal = RobotParams() if nominal is None else nominal
    k = _factors(factors)
    return dataclasses.replace(nominal, **{name: getattr(nominal, name) * float(f)
                                           for name, f in zip(MISMATCH_PARAMETERS, k,
                                                              strict=True)})


def mismatch_sample(n: int, *, spread: float = 0.3, seed: int = 0) -> np.ndarray:
    """``n`` factor vectors, each entry uniform in ``[1 - spread, 1 + spread]``, shape (n, 6)."""
    n = integer("n", n, low=1)
    spread = _spread(spread)
    rng = np.random.default_rng(seed)
    return 1.0 + spread * rng.uniform(-1.0, 1.0, size=(int(n), len(MISMATCH_PARAMETERS)))


def mismatch_corners(spread: float = 0.3) -> np.ndarray:
    """The 8 corners of the (mass, inertia, d) box, shape (8, 6), in binary order
    (``-`` before ``+``, mass slowest)."""
    spread = _spread(spread)
    out = np.ones((8, len(MISMATCH_PARAMETERS)))
    for k in range(8):
        for bit, members in enumerate(GROUPS.values()):
            out[k, list(members)] = 1.0 + spread * (1 if (k >> (2 - bit)) & 1 else -1)
    return out


def mismatch_sweep(group: str, factors: Sequence[float]) -> np.ndarray:
    """Factor vectors with the group ``group`` (a key of :data:`GROUPS`) at each of ``factors``
    and the others at 1, shape (len(factors), 6)."""
    choice("group", group, GROUPS)
    f = np.asarray(factors, dtype=float)
    out = np.ones((f.size, len(MISMATCH_PARAMETERS)))
    out[:, list(GROUPS[group])] = f[:, None]
    return out


@dataclass(frozen=True)
class RobustnessCase:
    """One run of the study.

    Attributes
    ----------
    label : str
        Unique, e.g. ``"pdc corner mass+ inertia- d+"``.
    controller : str
    kind : {"nominal", "sample", "corner", "sweep", "custom", "sampled", "combined"}
        See the module docstring.
    factors : tuple of float, length 6
        Plant/model ratio of each of :data:`MISMATCH_PARAMETERS`.
    control_period : float or None
        [s]; None for continuous control.
    wheel_speed_noise : float
        [rad/s], standard deviation.
    status : {"converged", "not converged", "diverged"}
    metrics : dict of str to float
        :func:`~formation_lib.analysis.metrics.tracking_metrics` of the run (nan when diverged).
    message : str
        The divergence message, or "".
    realisations : tuple of float
        Steady position error [m] of each noise realisation (module docstring), empty for a
        noise-free or diverged case.
    realisation_peaks : tuple of float
        Peak wheel speed [rad/s] of each noise realisation, in the same order; the case's
        ``metrics["max_wheel_speed_rad_s"]`` is their largest.
    """

    label: str
    controller: str
    kind: str
    factors: tuple
    control_period: float | None
    wheel_speed_noise: float
    status: str
    metrics: dict
    message: str = ""
    realisations: tuple = ()
    realisation_peaks: tuple = ()

    @property
    def failed(self) -> bool:
        """Not converged or diverged."""
        return self.status != "converged"

    def value(self, key: str) -> float:
        """``metrics[key]``, NaN for an infinite or NaN one (a diverged run)."""
        v = self.metrics[key]
        return v if math.isfinite(v) else math.nan


@dataclass(frozen=True, eq=False)
class RobustnessStudy:
    """All cases, error traces of the nominal, sampled and combined runs, and the parameters.

    ``traces[label]`` is ``(time [s] (N,), position error [m] (N,), heading error [rad] (N,),
    wheel speed [rad/s] (N, 2))``.
    """

    cases: tuple
    traces: dict
    parameters: dict

    groups = GROUPS
    """:data:`GROUPS`, for the figures (:mod:`formation_lib.viz.robustness_plots`)."""

    def select(self, controller: str | None = None, kind: str | None = None) -> list:
        """The cases of one controller and/or kind, in study order."""
        return [c for c in self.cases if (controller is None or c.controller == controller)
                and (kind is None or c.kind == kind)]


def _period_label(period: float | None) -> str:
    return "continuous" if period is None else f"Ts={1000 * period:g}ms"


def _corner_label(f: np.ndarray) -> str:
    return " ".join(f"{g}{'+' if f[m[0]] > 1 else '-'}" for g, m in GROUPS.items())


def _status(m: Mapping[str, float], position_tol: float, heading_tol: float) -> str:
    ok = (m["steady_position_error_m"] <= position_tol
          and m["steady_orientation_error_rad"] <= heading_tol)
    return "converged" if ok else "not converged"


_NAN_METRICS = dict.fromkeys(METRIC_KEYS, math.nan)


def robustness_study(controllers: Sequence[str] = ("pdc", "kanayama"), *, spread: float = 0.3,
                     n_sample: int = 24, sweep_points: int = 7, corners: bool = True,
                     noise_levels: Sequence[float] = (0.0, 0.05, 0.2),
                     control_periods: Sequence[float] = (0.01, 0.05), combined: bool = True,
                     t_final: float = 25.0, dt: float = 1e-3,
                     initial_error: Sequence[float] = PAPER.initial_error,
                     radius: float = SCENARIO.radius, speed: float = SCENARIO.speed,
                     wheel_limit: float = PAPER.wheel_limit, seed: int = 0,
                     position_tol: float = 0.01, heading_tol: float = 0.01,
                     record_every: int = 10, model: RobotParams | None = None,
                     extra_plants: Sequence[Sequence[float]] = (),
                     engine: str = "auto", noise_realisations: int = 8) -> RobustnessStudy:
    """Run every case of the module docstring for each controller.

    Parameters
    ----------
    controllers : sequence of str
        Names from :data:`ROBUSTNESS_CONTROLLERS` (``"kanayama"`` is the hand-tuned law).
    spread : float in [0, 1)
        Factors lie in ``[1 - spread, 1 + spread]`` (0.3: +-30 %).
    n_sample : int
        Size of the random mismatch sample (>= 0).
    sweep_points : int
        Factors per group in the one-at-a-time sweeps (0: no sweeps, else >= 2).
    corners, combined : bool
        Run the 8 corners; run the lightest and heaviest corners at the longest period and
        the largest noise.
    noise_levels : sequence of float
        Wheel-speed noise std [rad/s], >= 0, each run at every control period.
    control_periods : sequence of float
        ZOH sample times [s], whole multiples of ``dt``.
    t_final, dt : float
        Duration and RK4 step [s].
    initial_error : (3,)
        ``(e_x [m], e_y [m], e_theta [rad])``.
    radius, speed : float
        The clockwise circle [m], [m/s].
    wheel_limit : float
        [rad/s].
    seed : int
        Seeds the mismatch sample (``seed``) and the noise (``seed + 1``).
    position_tol, heading_tol : float
        Convergence box of the steady errors [m], [rad].
    record_every : int
        Sampling of metrics and traces in steps.
    model : RobotParams, optional
        The controller's model and the nominal plant (default the Fukao et al. robot).
    extra_plants : sequence of (6,)
        Further factor vectors (any factors > 0), run as cases of kind ``"custom"``.
    engine : str
        As :func:`~formation_lib.sim.simulate.simulate`, for every case (the sampled and noisy
        ones run on the compiled scalar kernel with ``"auto"``; both engines draw the same
        noise stream, so they agree to round-off).
    noise_realisations : int
        Noise realisations a noisy case is judged over (>= 1; module docstring). Eight: a
        case whose realisations straddle the box is then seen to (its verdict is every
        realisation's), at the cost of eight robots per noise level in one batch.

    Returns
    -------
    RobustnessStudy
        Reproducible bit for bit from these parameters (on the same engine).
    """
    from formation_lib.studies.experiments import resolve_controller

    bad = [c for c in controllers if c not in ROBUSTNESS_CONTROLLERS]
    if bad or not controllers:
        raise ValueError(f"controllers must be a non-empty subset of {ROBUSTNESS_CONTROLLERS}, "
                         f"got {controllers!r}")
    spread = _spread(spread)
    integer("n_sample", n_sample, low=0)
    integer("sweep_points", sweep_points, low=0)
    integer("noise_realisations", noise_realisations, low=1)
    if sweep_points == 1:
        raise ValueError("sweep_points must be 0 (no sweeps) or >= 2, got 1")
    noise_levels = [float(s) for s in noise_levels]
    if not noise_levels or any(not (math.isfinite(s) and s >= 0) for s in noise_levels):
        raise ValueError(f"noise_levels must be finite stds >= 0 rad/s, got {noise_levels!r}")
    control_periods = [float(p) for p in control_periods]
    real("position_tol", position_tol, POSITIVE, "m")
    real("heading_tol", heading_tol, POSITIVE, "rad")
    model = RobotParams() if model is None else model
    ref = circle(radius=radius, speed=speed, names=("robot",))
    common = dict(t_final=t_final, dt=dt, initial_error=initial_error, wheel_limit=wheel_limit,
                  record_every=record_every, model=model)

    mismatch = []  # (kind, label suffix, factors)
    mismatch += [("sample", f"sample {i:02d}", f) for i, f in
                 enumerate(mismatch_sample(n_sample, spread=spread, seed=seed) if n_sample else [])]
    if corners:
        mismatch += [("corner", f"corner {_corner_label(f)}", f)
                     for f in mismatch_corners(spread)]
    mismatch += [("custom", f"plant {i:02d}", _factors(f)) for i, f in enumerate(extra_plants)]
    if sweep_points:
        grid = np.linspace(1.0 - spread, 1.0 + spread, sweep_points)
        mismatch += [("sweep", f"sweep {g} x{f[GROUPS[g][0]]:.2f}", f)
                     for g in GROUPS for f in mismatch_sweep(g, grid)]

    cases, traces = [], {}

    def add(kind, label, ctrl, factors, period, noise, metrics, message="", runs=()):
        status = ("diverged" if message else _status(metrics, position_tol, heading_tol))
        cases.append(RobustnessCase(label=label, controller=ctrl, kind=kind,
                                    factors=tuple(float(v) for v in factors),
                                    control_period=period, wheel_speed_noise=float(noise),
                                    status=status, metrics=dict(metrics), message=message,
                                    realisations=tuple(float(m["steady_position_error_m"])
                                                       for m in runs),
                                    realisation_peaks=tuple(float(m["max_wheel_speed_rad_s"])
                                                            for m in runs)))

    def keep(label, res, i=0):
        traces[label] = (res.time, res.position_error[:, i], res.posture_error[:, i, 2],
                         res.wheel_speed[:, i])

    box = (position_tol, heading_tol)
    plants = _mismatch_plants(controllers, mismatch, model, common, radius, speed, engine)
    for ctrl in controllers:
        law = resolve_controller(ctrl, ref)
        nominal = simulate(ref, law, robot=model, engine=engine, **common)
        add("nominal", f"{ctrl} nominal", ctrl, np.ones(6), None, 0.0,
            tracking_metrics(nominal).robot("robot"))
        keep(f"{ctrl} nominal", nominal)
        for kind, suffix, f in mismatch:
            metrics, message = plants.pop(0)
            add(kind, f"{ctrl} {suffix}", ctrl, f, None, 0.0, metrics, message)
        for period in control_periods:
            _sampled(add, keep, ctrl, law, model, np.ones(6), period, noise_levels, radius,
                     speed, seed, common, "sampled", engine, noise_realisations, box)
        if combined and control_periods:
            for f in (1.0 - spread, 1.0 + spread):
                _sampled(add, keep, ctrl, law, model, np.full(6, f), max(control_periods),
                         [max(noise_levels)], radius, speed, seed, common, "combined", engine,
                         noise_realisations, box)
    params = dict(controllers=list(controllers), spread=spread, n_sample=n_sample,
                  sweep_points=sweep_points, corners=corners, noise_levels=noise_levels,
                  control_periods=control_periods, combined=combined, t_final=t_final, dt=dt,
                  initial_error=[float(v) for v in initial_error], radius=radius, speed=speed,
                  wheel_limit=wheel_limit, seed=seed, position_tol=position_tol,
                  heading_tol=heading_tol, record_every=record_every, engine=engine,
                  noise_realisations=noise_realisations)
    return RobustnessStudy(cases=tuple(cases), traces=traces, parameters=params)


def _mismatch_plants(controllers, mismatch, model, common, radius, speed, engine) -> list:
    """``(metrics, divergence message)`` of every controller and mismatched plant, in that
    order, from one sweep (:func:`formation_lib.sweep.sweep`): one point, and one simulate
    call (``chunk_size=1``, as a direct call), per plant; a diverged run is a failed chunk."""
    from formation_lib.studies.sweep import SweepError, SweepGrid, sweep

    if not mismatch:
        return []
    plants = [perturbed_robot(f, nominal=model) for _, _, f in mismatch] * len(controllers)
    columns = {f"robot_{name}": [getattr(p, name) for p in plants]
               for name in ("R", "L", "d", "m_c", "m_w", "I_c", "I_w", "I_m")}
    e0 = np.broadcast_to(np.asarray(common["initial_error"], dtype=float), (3,))
    grid = SweepGrid.points(
        controller=[c for c in controllers for _ in mismatch], **columns,
        **{f"model_{name}": getattr(model, name) for name in
           ("R", "L", "d", "m_c", "m_w", "I_c", "I_w", "I_m")},
        radius=radius, speed=speed, e_x0=e0[0], e_y0=e0[1], e_theta0=e0[2],
        t_final=common["t_final"], dt=common["dt"], wheel_limit=common["wheel_limit"],
        record_every=common["record_every"])
    result = sweep(grid, chunk_size=1, engine=engine, on_error="report")
    # a plant whose loop diverges, or cannot be integrated at this step, is a "diverged" case
    unstable = (SimulationDiverged.__name__, StepTooLarge.__name__)
    other = [f for f in result.failures if f.error_type not in unstable]
    if other:
        raise SweepError(dataclasses.replace(result, failures=tuple(other)))
    failed = {int(f.points[0]): f.message for f in result.failures}
    rows = result.table.set_index("point")
    return [(_NAN_METRICS, failed[i]) if i in failed
            else ({k: float(rows.at[i, k]) for k in METRIC_KEYS}, "")
            for i in range(len(grid))]


def _sampled(add, keep, ctrl, law, model, factors, period, noise_levels, radius, speed, seed,
             common, kind, engine, realisations, box) -> None:
    """Every noise level at one control period, as one batch of identical robots:
    ``realisations`` robots per level (robot ``j k + i`` is realisation ``j`` of level ``i``,
    so realisation 0 is the batch a one-realisation study runs); a noisy level's case is its
    worst realisation (module docstring)."""
    k = len(noise_levels)
    names = tuple(f"n{i}" if j == 0 else f"n{i}r{j}" for j in range(realisations)
                  for i in range(k))
    batch = circle(radius=[radius] * len(names), speed=speed, names=names)
    labels = [f"{ctrl} {kind} {_period_label(period)} noise={s:g}" for s in noise_levels]
    if kind == "combined":
        labels = [f"{ctrl} combined {_period_label(period)} noise={noise_levels[0]:g} "
                  f"{'lightest' if factors[0] < 1 else 'heaviest'}"]
    try:
        res = simulate(batch, law, robot=perturbed_robot(factors, nominal=model),
                       control_period=period,
                       wheel_speed_noise=np.tile(np.asarray(noise_levels, dtype=float),
                                                 realisations), seed=seed + 1,
                       engine=engine, **common)
    except (SimulationDiverged, StepTooLarge) as exc:
        for label, s in zip(labels, noise_levels, strict=True):
            add(kind, label, ctrl, factors, period, s, _NAN_METRICS, str(exc))
        return
    table = tracking_metrics(res).table()

    def distance(m):  # to the convergence box, in units of its sides (> 1: outside)
        return max(m["steady_position_error_m"] / box[0],
                   m["steady_orientation_error_rad"] / box[1])

    for i, (label, s) in enumerate(zip(labels, noise_levels, strict=True)):
        if s == 0:  # no noise: the realisations are the same run
            add(kind, label, ctrl, factors, period, s, table[names[i]])
            keep(label, res, i)
            continue
        robots = [j * k + i for j in range(realisations)]
        runs = [table[names[r]] for r in robots]
        worst = max(range(realisations), key=lambda j: distance(runs[j]))
        # the peak-wheel claim is a bound: the highest peak of any realisation, not the peak
        # of the realisation whose steady error is the worst
        metrics = dict(runs[worst], max_wheel_speed_rad_s=max(m["max_wheel_speed_rad_s"]
                                                              for m in runs))
        add(kind, label, ctrl, factors, period, s, metrics, runs=runs)
        keep(label, res, robots[worst])


# --- claims and metrics JSON ---------------------------------------------------------------------


def _over(case: RobustnessCase) -> str:
    """How a noisy case was judged, for its claim's quantity."""
    r = case.realisations
    if len(r) < 2:
        return ""
    return f" over {len(r)} noise realisations"


def _every(case: RobustnessCase) -> str:
    return " in every realisation" if len(case.realisations) > 1 else ""


def _claims(study: RobustnessStudy) -> list[dict]:
    p = study.parameters
    spread = f"+-{100 * p['spread']:g} %"
    limit = p["wheel_limit"] * (1.0 + math.exp(-2.0))
    rows = []
    for period in p["control_periods"]:
        g_crit = critical_wheel_loop_gain(period)
        light = 1.0 / (1.0 - p["spread"])
        rows.append(dict(controller="wheel loop", quantity=f"{_period_label(period)}: critical "
                         "model/plant inertia ratio of the sampled PID (analytic)",
                         claim=f">= {light:.3f} (stable for masses and inertias {spread}, "
                               "d exact)",
                         value=g_crit, holds=bool(g_crit >= light)))
    for ctrl in p["controllers"]:
        plants = [c for c in study.select(ctrl) if c.kind in ("sample", "corner", "sweep",
                                                                "custom")]
        if plants:
            n_fail = sum(c.failed for c in plants)
            rows.append(dict(controller=ctrl, quantity=f"plants with {spread} mass/inertia/d "
                             f"mismatch that fail ({len(plants)} plants)",
                             claim="0 (converges for every plant)", value=n_fail,
                             holds=n_fail == 0))
            worst = max(c.value("steady_position_error_m") for c in plants)
            rows.append(dict(controller=ctrl, quantity="worst steady position error under "
                             "mismatch [m]", claim=f"< {BAND_FLOOR_M:g} (the paper's band)",
                             value=worst, holds=bool(worst < BAND_FLOOR_M)))
        for c in study.select(ctrl, "sampled"):
            tag = f"{_period_label(c.control_period)}, noise {c.wheel_speed_noise:g} rad/s"
            if c.wheel_speed_noise == 0:
                rows.append(dict(controller=ctrl, quantity=f"{tag}: steady position error [m]",
                                 claim=f"< {BAND_FLOOR_M:g} (the paper's band)",
                                 value=c.metrics["steady_position_error_m"],
                                 holds=bool(c.metrics["steady_position_error_m"]
                                            < BAND_FLOOR_M)))
            else:
                rows.append(dict(controller=ctrl, quantity=f"{tag}: case outcome{_over(c)}",
                                 claim=f"converged (steady errors within {p['position_tol']:g} "
                                       f"m, {p['heading_tol']:g} rad){_every(c)}",
                                 value=c.status, holds=not c.failed))
            rows.append(dict(controller=ctrl,
                             quantity=f"{tag}: peak wheel speed [rad/s]{_over(c)}",
                             claim=f"<= {limit:.2f} (limit + 13.5 % inner-loop overshoot)",
                             value=c.metrics["max_wheel_speed_rad_s"],
                             holds=bool(c.metrics["max_wheel_speed_rad_s"] <= limit)))
        for c in study.select(ctrl, "combined"):
            rows.append(dict(controller=ctrl, quantity=f"combined extreme plant "
                             f"({c.label.split(' ', 2)[2]}): outcome{_over(c)}",
                             claim=f"converged{_every(c)}", value=c.status, holds=not c.failed))
    return rows


def _round_off(study: RobustnessStudy) -> float:
    """The study's round-off bound (:func:`formation_lib.analysis.precision.study_round_off`):
    its runs' length and step, at the largest wheel speed of any case."""
    from formation_lib.analysis.precision import study_round_off

    return study_round_off(study.parameters["t_final"], study.parameters["dt"],
                           *(c.metrics.get("max_wheel_speed_rad_s", float("nan"))
                             for c in study.cases))


def robustness_report(study: RobustnessStudy, *, run_name: str, parameters: Mapping[str, object],
                      output_dir: str | os.PathLike) -> str:
    """Write ``output_dir/metrics/<run_name>.json`` and return the table of cases and claims.

    The JSON holds the parameters, every case under ``robots`` (its metrics, status, factors,
    control period and noise, keyed by label) and the claims with their verdicts.
    """
    from formation_lib.analysis.claims import format_value
    from formation_lib.studies.experiments import write_metrics

    rows = _claims(study)
    robots = {c.label: dict(c.metrics, status=c.status, kind=c.kind, controller=c.controller,
                            factors=dict(zip(MISMATCH_PARAMETERS, c.factors, strict=True)),
                            control_period_s=c.control_period,
                            wheel_speed_noise_rad_s=c.wheel_speed_noise, message=c.message,
                            realisations_steady_position_error_m=list(c.realisations),
                            realisations_max_wheel_speed_rad_s=list(c.realisation_peaks))
              for c in study.cases}
    summary = {}
    for ctrl in study.parameters["controllers"]:
        mine = study.select(ctrl)
        summary[ctrl] = dict(cases=len(mine), failed=sum(c.failed for c in mine),
                             diverged=sum(c.status == "diverged" for c in mine))
    payload = dict(run=run_name, experiment="robustness", parameters=dict(parameters),
                   study_parameters=study.parameters, summary=summary, robots=robots,
                   claims=rows)
    bound = _round_off(study)
    write_metrics(Path(output_dir) / "metrics" / f"{run_name}.json", payload, round_off=bound)

    def fmt(v) -> str:  # round-off as the study's bound (stable across machines)
        return format_value(v, bound) if isinstance(v, float) else str(v)

    width = max(len(c.label) for c in study.cases)
    lines = [f"{'case':<{width}}  {'steady |p_e| [m]':>16}  {'steady |e_th| [rad]':>19}  "
             f"{'peak wheel [rad/s]':>18}  status"]
    for c in study.cases:
        if c.kind in ("sample", "sweep"):
            continue  # summarised below; every one is in the JSON
        m = c.metrics
        lines.append(f"{c.label:<{width}}  {fmt(m['steady_position_error_m']):>16}  "
                     f"{fmt(m['steady_orientation_error_rad']):>19}  "
                     f"{fmt(m['max_wheel_speed_rad_s']):>18}  {c.status}")
    for ctrl in study.parameters["controllers"]:
        for kind in ("sample", "sweep"):
            rows_k = study.select(ctrl, kind)
            if rows_k:
                pos = [c.value("steady_position_error_m") for c in rows_k]
                peak = [c.value("max_wheel_speed_rad_s") for c in rows_k]
                lines.append(f"{ctrl} {kind} ({len(rows_k)} plants): steady |p_e| "
                             f"{fmt(float(np.nanmin(pos)))} to {fmt(float(np.nanmax(pos)))} m, "
                             f"peak wheel {fmt(float(np.nanmax(peak)))} rad/s, "
                             f"{sum(c.failed for c in rows_k)} failed")
    lines.append("")
    for r in rows:
        lines.append(f"[{'holds' if r['holds'] else 'FAILS'}] {r['controller']}: "
                     f"{r['quantity']}: claim {r['claim']}, measured {fmt(r['value'])}")
    return "\n".join(lines)
