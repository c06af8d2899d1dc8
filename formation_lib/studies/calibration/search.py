"""Targets, scenarios, their evaluation in batches and the search (see the package docstring)."""

from __future__ import annotations

import math
import sys
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from formation_lib.analysis.claims import CLAIMS, DISPLAY_FLOOR, Claim
from formation_lib.control.kanayama import Kanayama
from formation_lib.control.pid import PidGains
from formation_lib.reference.curves import StackedReference, circle
from formation_lib.reference.formation import PAPER_INITIAL_ERROR, FormationReference
from formation_lib.robot.kinematics import WHEEL_LIMIT_POLICIES, wheel_speeds
from formation_lib.robot.posture import wrap_angle
from formation_lib.robot.presets import PRESETS
from formation_lib.sim.result import SimulationDiverged
from formation_lib.studies.sweep import SweepGrid, sweep

# --- targets ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    """One claim of :data:`~formation_lib.analysis.claims.CLAIMS` as a calibration target.

    Attributes
    ----------
    key : str
        ``"<run>:<metric>"``, e.g. ``"single_no_initial_error:max_position_error_m"``.
    run : str
        The claims key (run) of :data:`~formation_lib.analysis.claims.CLAIMS`.
    claim : Claim
    kind : str
        ``"bound"``, ``"reach"`` or ``"about"`` (module docstring).
    """

    key: str
    run: str
    claim: Claim
    kind: str

    @property
    def band(self) -> tuple[float, float]:
        """Accepted ``(low, high)`` values [the claim's unit]."""
        v = self.claim.value
        if self.kind == "bound":
            return (0.0, v)
        if self.kind == "reach":
            return (0.5 * v, v)
        return (0.5 * v, 2.0 * v)

    def deficit(self, value: float) -> float:
        """Decades by which ``value`` lies outside :attr:`band` (0 inside; inf if not finite).

        Values below :data:`~formation_lib.analysis.claims.DISPLAY_FLOOR` count as the floor.
        """
        if value is None or not math.isfinite(value):
            return math.inf
        lo, hi = self.band
        # the relative slack of claims.evaluate_claims: a 0.5 m error that starts at the bound
        if value > hi * (1.0 + 1e-9):
            return math.log10(value / hi)
        if lo > 0.0 and value < lo:
            # round-off (below the display floor) counts as the floor: its digits differ
            # between machines, and "zero" is all it says
            return math.log10(lo / max(value, DISPLAY_FLOOR))
        return 0.0


# the maxima the paper plots as transients (Figs. 5 and 12), and Fig. 9's "around 6 rad/s"
_REACH = {("single_no_initial_error", "max_position_error_m"),
          ("single_no_initial_error", "max_orientation_error_rad"),
          ("formation_no_initial_error", "max_orientation_error_rad")}


def _targets() -> tuple[Target, ...]:
    out = []
    for run, claims in CLAIMS.items():
        for c in claims:
            kind = "about" if c.relation == "~" else (
                "reach" if (run, c.metric) in _REACH else "bound")
            out.append(Target(f"{run}:{c.metric}", run, c, kind))
    return tuple(out)


TARGETS: tuple[Target, ...] = _targets()
"""Every claim of :data:`~formation_lib.analysis.claims.CLAIMS` as a target, in claims order."""


# --- scenarios ----------------------------------------------------------------------------------

SCENARIO_KEYS: Mapping[str, str] = MappingProxyType({
    "robot": "robot preset name (formation_lib.robot.presets.PRESETS)",
    "start": "initial wheel speeds: 'reference' (moving with the reference) or 'rest'",
    "reference_heading": "follower reference heading at t = 0: 'steady' or 'leader' "
                         "(FormationReference initial_heading)",
    "follower_heading": "follower robots' heading at t = 0: 'reference' (on their reference) "
                        "or 'leader' (aligned with the leader)",
    "controller": "kinematic law: 'kanayama' (eq. 12) or 'pdc' (certified T-S PDC)",
    "kinematic_bandwidth": "Kanayama omega_k [rad/s] (module docstring)",
    "damping": "Kanayama zeta [-]",
    "pdc_alpha": "PDC decay rate [1/s]",
    "pid_pole": "double pole of the wheel-speed loop, eq. (24) [rad/s]",
    "derivative_filter": "time constant of both dirty derivatives of eq. (24) [s]",
    "wheel_limit_policy": "'scale' (both wheels by one factor) or 'clip' (each wheel)",
    "radius": "circle radius [m]",
    "speed": "speed along the circle [m/s]",
})
"""The keys of a scenario dict and their meaning (units in brackets)."""

SOUND_DEFAULT: Mapping[str, object] = MappingProxyType(dict(
    robot="fukao2000", start="reference", reference_heading="steady",
    follower_heading="reference", controller="pdc", kinematic_bandwidth=2.0, damping=1.0,
    pdc_alpha=0.15, pid_pole=20.0, derivative_filter=0.01, wheel_limit_policy="scale",
    radius=2.0, speed=0.5))
"""The library's default configuration (``notebooks/single_robot.ipynb`` etc.) as a scenario."""

SEARCH_SPACE: Mapping[str, object] = MappingProxyType(dict(
    robot=tuple(PRESETS),
    start=("reference", "rest"),
    reference_heading=("steady", "leader"),
    follower_heading=("reference", "leader"),
    controller=("kanayama", "pdc"),
    controller_weights=(0.85, 0.15),  # PDC designs cost a solve each; few PDC circles
    kinematic_bandwidth=("log-uniform", 0.3, 4.0),
    damping=("uniform", 0.5, 1.5),
    pdc_alpha=(0.05, 0.1, 0.15),
    pid_pole=(20.0, 50.0, 100.0, 200.0, 400.0),
    derivative_filter=(0.01, 0.002),
    wheel_limit_policy=WHEEL_LIMIT_POLICIES,
    radius=("log-uniform", 2.0, 20.0),
    speed=("log-uniform", 0.05, 1.0),
    pdc_radius=(2.0, 5.0, 10.0, 20.0),
    pdc_speed=(0.1, 0.25, 0.5),
))
"""The searched values: tuples are choices drawn uniformly; ``("log-uniform", lo, hi)`` and
``("uniform", lo, hi)`` are continuous draws. PDC scenarios draw their circle from
``pdc_radius`` x ``pdc_speed`` (each circle needs its own LMI design; designs are cached). The
PID poles stop at 400 rad/s and the filters at 2 ms so that RK4 at the 1 ms step stays well
inside its stability region (``|lambda dt| <= 0.5`` against 2.78)."""

PAPER_LIKE: Mapping[str, object] = MappingProxyType(dict(
    robot="pioneer3dx", start="rest", reference_heading="steady", follower_heading="leader",
    controller="kanayama", kinematic_bandwidth=1.34, damping=1.2, pdc_alpha=0.15,
    pid_pole=400.0, derivative_filter=0.002, wheel_limit_policy="scale", radius=15.0,
    speed=0.15))
"""The configuration whose figures a reader of the paper recognises, chosen from the study
(``notebooks/paper_calibration.ipynb``); :data:`PAPER_LIKE_REASONS` gives each value's reason
and source. It is *not* the library's default: the sound default (:data:`SOUND_DEFAULT`) keeps
the certified PDC law and starts on the reference.

Reached (ratio reproduced / paper with 60 s runs): Fig. 5 position 0.82, Fig. 9 peak 1.0,
Fig. 12 orientation 0.94, every bound held (Figs. 8, 9 steady, 12 steady, 13-14). Not reached:
Fig. 5's orientation, 0.22 of 4e-5 rad (:data:`PAPER_LIKE_SHORTFALLS`): in the searched space
Figs. 5 (position and orientation) and 12 (orientation) are never reached together."""

_CONT = ("kinematic_bandwidth", "damping", "radius", "speed")


def check_scenario(scenario: Mapping[str, object]) -> dict:
    """A validated copy of ``scenario`` (every key of :data:`SCENARIO_KEYS`, sane values)."""
    missing = set(SCENARIO_KEYS) - set(scenario)
    extra = set(scenario) - set(SCENARIO_KEYS)
    if missing or extra:
        raise ValueError(f"scenario keys must be {sorted(SCENARIO_KEYS)}; missing "
                         f"{sorted(missing)}, unknown {sorted(extra)}")
    s = dict(scenario)
    choices = dict(robot=tuple(PRESETS), start=("reference", "rest"),
                   reference_heading=("steady", "leader"),
                   follower_heading=("reference", "leader"), controller=("kanayama", "pdc"),
                   wheel_limit_policy=WHEEL_LIMIT_POLICIES)
    for key, allowed in choices.items():
        if s[key] not in allowed:
            raise ValueError(f"scenario[{key!r}] must be one of {allowed}, got {s[key]!r}")
    for key in ("kinematic_bandwidth", "damping", "pdc_alpha", "pid_pole", "derivative_filter",
                "radius", "speed"):
        v = s[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or v <= 0:
            raise ValueError(f"scenario[{key!r}] must be a finite number > 0 "
                             f"({SCENARIO_KEYS[key]}), got {v!r}")
        s[key] = float(v)
    return s


def pid_gains(pole: float, *, derivative_filter: float, kd: float = 0.05) -> PidGains:
    """Eq. (24)'s gains with a closed-loop double pole at ``-pole`` [rad/s].

    With an exact model, ``(1 + K_d) z'' + K_p z' + K_i z = 0`` (see
    :class:`~formation_lib.control.pid.PidGains`): ``K_p = 2 pole (1 + K_d)``,
    ``K_i = pole^2 (1 + K_d)``. ``pid_gains(20, 0.01)`` is the default ``PidGains()``.
    """
    return PidGains(kr=1.0, kp=2.0 * pole * (1.0 + kd), ki=pole**2 * (1.0 + kd), kd=kd,
                    derivative_filter=derivative_filter, reference_filter=derivative_filter)


def kanayama_gains(scenario: Mapping[str, object]) -> tuple[float, float, float]:
    """``(k_x [1/s], k_y [1/m^2], k_theta [1/m])`` of a scenario (module docstring)."""
    w, z, v = (float(scenario[k]) for k in ("kinematic_bandwidth", "damping", "speed"))
    return (w, w * w / (v * v), 2.0 * z * w / v)


def _draw(rng: np.random.Generator, spec):
    if isinstance(spec, tuple) and len(spec) == 3 and spec[0] in ("uniform", "log-uniform"):
        lo, hi = spec[1], spec[2]
        if spec[0] == "uniform":
            return float(rng.uniform(lo, hi))
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return spec[int(rng.integers(len(spec)))]


def sample_scenarios(n: int, *, seed: int, space: Mapping[str, object] = SEARCH_SPACE
                     ) -> list[dict]:
    """``n`` scenarios drawn from ``space`` with ``numpy.random.default_rng(seed)``.

    The same ``(n, seed, space)`` gives the same list (every draw in a fixed key order).
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = {}
        for key in ("robot", "start", "reference_heading", "follower_heading"):
            s[key] = _draw(rng, space[key])
        ctrl = space["controller"]
        s["controller"] = ctrl[int(rng.choice(len(ctrl), p=space["controller_weights"]))]
        for key in ("kinematic_bandwidth", "damping", "pdc_alpha", "pid_pole",
                    "derivative_filter", "wheel_limit_policy"):
            s[key] = _draw(rng, space[key])
        r, v = _draw(rng, space["radius"]), _draw(rng, space["speed"])
        rp, vp = _draw(rng, space["pdc_radius"]), _draw(rng, space["pdc_speed"])
        s["radius"], s["speed"] = (rp, vp) if s["controller"] == "pdc" else (r, v)
        out.append(check_scenario(s))
    return out


def refine_scenarios(best: Sequence[Mapping[str, object]], n_each: int, *, seed: int,
                     spread: float = 0.25, resample: float = 0.2,
                     space: Mapping[str, object] = SEARCH_SPACE) -> list[dict]:
    """Neighbours of the ``best`` scenarios: a local second stage of the search.

    Each continuous value is multiplied by ``exp(N(0, spread))`` (kept inside the space's
    range); each discrete choice is redrawn with probability ``resample``. Seeded like
    :func:`sample_scenarios`.
    """
    rng = np.random.default_rng(seed)
    out = []
    for base in best:
        for _ in range(n_each):
            s = dict(base)
            for key in _CONT:
                if s["controller"] == "pdc" and key in ("radius", "speed"):
                    continue
                _, lo, hi = space[key]
                s[key] = float(min(hi, max(lo, s[key] * math.exp(rng.normal(0.0, spread)))))
            for key in ("robot", "start", "reference_heading", "follower_heading",
                        "pid_pole", "derivative_filter", "wheel_limit_policy", "pdc_alpha"):
                if rng.uniform() < resample:
                    s[key] = _draw(rng, space[key])
            out.append(check_scenario(s))
    return out


# --- evaluation ---------------------------------------------------------------------------------


def aligned_follower_error(reference: FormationReference, *, base_error=(0.0, 0.0, 0.0)
                           ) -> np.ndarray:
    """Initial errors (n, 3) placing every follower with the leader's heading at t = 0.

    The robot's heading error to its reference is then ``e_theta = theta_fr(0) - theta_l(0)``
    (eq. 10), added to ``base_error``'s for the followers; the leader keeps ``base_error``.
    """
    state = reference(0.0)
    e = np.tile(np.asarray(base_error, dtype=float), (reference.n_robots, 1))
    e[1:, 2] += wrap_angle(state.pose[1:, 2] - state.pose[0, 2])
    return e


def _formation(s: Mapping[str, object]) -> FormationReference:
    return FormationReference(circle(radius=s["radius"], speed=s["speed"]),
                              initial_heading=s["reference_heading"])


def _formation_error(s: Mapping[str, object], ref: FormationReference, base) -> np.ndarray:
    if s["follower_heading"] == "leader":
        return aligned_follower_error(ref, base_error=base)
    return np.tile(np.asarray(base, dtype=float), (ref.n_robots, 1))


def _pdc_controller(robot_name: str, alpha: float, reference):
    """A PDC design (cached per spec) whose region holds ``reference``'s velocities at t = 0.

    The region is widened from the default as :func:`formation_lib.studies.experiments.
    resolve_controller` does; on a circle every robot of a formation turns at one rate.
    """
    from formation_lib.control.conditions import Region
    from formation_lib.control.factory import make_controller

    state = reference(0.0)
    default = Region()
    v_lo, v_hi = float(np.min(state.v)), float(np.max(state.v))
    w_lo, w_hi = float(np.min(state.w)), float(np.max(state.w))
    v_r = (min(default.v_r[0], v_lo), max(default.v_r[1], v_hi))
    if default.w_r[0] - 1e-9 <= w_lo and w_hi <= default.w_r[1] + 1e-9:
        w_r = default.w_r
    else:
        w_r = (0.5 * (w_lo + w_hi),) * 2  # one rate up to round-off on a circle
    return make_controller("pdc", alpha=alpha, robot=PRESETS[robot_name].params, v_r=v_r,
                           w_r=w_r)


def _group_key(s: Mapping[str, object]) -> tuple:
    base = (s["robot"], s["pid_pole"], s["derivative_filter"], s["wheel_limit_policy"])
    if s["controller"] == "pdc":
        # one PDC design covers one circle (its region holds that circle's velocities)
        return base + (s["radius"], s["speed"], s["pdc_alpha"], "pdc")
    return base + ("kanayama",)


# --- evaluation as a sweep ----------------------------------------------------------------------
# Each scenario is one point of a sweep grid (formation_lib.studies.sweep), its values in tag_*
# columns; a chunk (one group) is two simulate calls, the builder's: the single robot (two
# robots a scenario: without and with initial error) and the formation (six robots a
# scenario); the measure reduces each point's robots to its target values.

# target run -> (call: 0 single, 1 formation; robots a scenario; offset of the run's block)
_RUN_ROBOTS = {"single_no_initial_error": (0, 2, 0), "single_initial_error": (0, 2, 1),
               "formation_no_initial_error": (1, 6, 0), "formation_initial_error": (1, 6, 3)}
# robot order within a run: leader, F1, F2 (a single run is the "leader")
_ROBOT_INDEX = {"leader": 0, "F1": 1, "F2": 2}


def _point_scenario(params: Mapping[str, np.ndarray], i: int) -> dict:
    """Scenario ``i`` of a chunk, read back from its ``tag_*`` columns."""
    def plain(v):
        return v.item() if isinstance(v, np.generic) else v
    return {k: plain(params[f"tag_{k}"][i]) for k in SCENARIO_KEYS}


@dataclass(frozen=True)
class CalibrationScenarios:
    """The sweep's scenario builder for :func:`evaluate` (the ScenarioBuilder protocol of
    :mod:`formation_lib.studies.sweep.chunks`).

    The scenarios of one group share the robot, the PID gains, the limiter policy and, for
    PDC, the circle and decay rate (one design); a chunk (a group) is two ``simulate`` calls,
    the single robots and the formations, with per-robot circles, initial errors, wheel speeds
    and Kanayama gains.

    Attributes
    ----------
    t_final, dt : float
        Duration and RK4 step of every run [s].
    """

    t_final: float
    dt: float

    def groups(self, grid) -> np.ndarray:
        """Group codes by :func:`_group_key`, numbered by first appearance."""
        codes: dict[tuple, int] = {}
        params = {k: grid.value(k) for k in grid.columns}
        return np.array([codes.setdefault(_group_key(_point_scenario(params, i)), len(codes))
                         for i in range(len(grid))], dtype=np.int64)

    def __call__(self, params: Mapping[str, np.ndarray]) -> list[dict]:
        members = [_point_scenario(params, i) for i in range(len(params["tag_robot"]))]
        key = _group_key(members[0])
        robot = PRESETS[key[0]].params
        # single robot: [without, with] initial error per scenario
        single = circle(radius=[s["radius"] for s in members for _ in range(2)],
                        speed=[s["speed"] for s in members for _ in range(2)])
        e_single = np.array([e for _ in members for e in ((0.0, 0.0, 0.0),
                                                          PAPER_INITIAL_ERROR)])
        forms, e_form = [], []
        for s in members:
            for base in ((0.0, 0.0, 0.0), PAPER_INITIAL_ERROR):
                forms.append(_formation(s))
                e_form.append(_formation_error(s, forms[-1], base))
        calls = []
        for ref, e0, per in ((single, e_single, 2),
                             (StackedReference(*forms), np.concatenate(e_form), 6)):
            state0 = ref(0.0)
            eta_ref = wheel_speeds(state0.v, state0.w, robot)
            rest = np.repeat([s["start"] == "rest" for s in members], per)
            if key[-1] == "pdc":
                # one design for the group's circle, whose formation holds every velocity
                ctrl = _pdc_controller(key[0], key[-2], forms[0])
            else:
                ctrl = Kanayama(np.repeat([kanayama_gains(s) for s in members], per, axis=0))
            calls.append(dict(reference=ref, controller=ctrl, initial_error=e0,
                              initial_wheel_speeds=np.where(rest[:, None], 0.0, eta_ref),
                              robot=robot, pid=pid_gains(key[1], derivative_filter=key[2]),
                              t_final=self.t_final, dt=self.dt, wheel_limit_policy=key[3]))
        return calls


@dataclass(frozen=True)
class TargetValues:
    """The sweep's measure for :func:`evaluate`: every target's value of each point (scenario),
    the maximum of the claim's metric over the claim's robots."""

    record: ClassVar[str] = "metrics"
    columns: ClassVar[tuple[str, ...]] = tuple(t.key for t in TARGETS)

    def __call__(self, results, params: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        n = len(params["tag_robot"])
        out = {}
        for t in TARGETS:
            call, per, offset = _RUN_ROBOTS[t.run]
            metric = results[call].values[t.claim.metric]
            out[t.key] = np.array([float(np.max([metric[per * k + offset + _ROBOT_INDEX[r]]
                                                 for r in t.claim.robots])) for k in range(n)])
        return out


def _status(failure) -> str:
    """A row's status from its scenario's :class:`~formation_lib.studies.sweep.ChunkFailure`.

    Divergence, an infeasible PDC design and a refused scenario (e.g. a circle whose nominal
    wheel speeds exceed the limit) are results of the search; any other error is a bug.
    """
    if "SimulationDiverged" in failure.kinds:
        return f"diverged: {failure.message}"
    if "LmiError" in failure.kinds or "ValueError" in failure.kinds:
        return f"infeasible: {failure.message.splitlines()[0][:120]}"
    raise RuntimeError(f"calibration: a scenario raised {failure.error_type}: "
                       f"{failure.message}\n{failure.traceback}")


def evaluate(scenarios: Sequence[Mapping[str, object]], *, t_final: float = 60.0,
             dt: float = 1e-3, progress: bool = False) -> list[dict]:
    """Run every scenario (single robot and formation, with and without initial error).

    One :func:`~formation_lib.studies.sweep.sweep` with a point per scenario
    (:class:`CalibrationScenarios`, :class:`TargetValues`) and a chunk per group; a group
    that diverges or is refused is rerun one scenario at a time, so that one bad scenario
    costs only itself.

    Parameters
    ----------
    scenarios : sequence of dict
        Keys of :data:`SCENARIO_KEYS` (validated by :func:`check_scenario`).
    t_final, dt : float
        Duration and RK4 step of every run [s] (the notebooks' 60 s and 1 ms by default).
    progress : bool
        One line per group to stderr.

    Returns
    -------
    list of dict
        One row per scenario, in order: ``scenario`` (the validated dict), ``status`` (``"ok"``,
        ``"diverged: ..."`` or ``"infeasible: ..."``) and ``values`` (target key -> the claim's
        metric, the maximum over the claim's robots; NaN when the run failed).
    """
    checked = [check_scenario(s) for s in scenarios]
    if not checked:
        return []
    started = _time.perf_counter()

    def report(done: int, total: int) -> None:
        print(f"calibration: group {done}/{total}, {_time.perf_counter() - started:.1f} s",
              file=sys.stderr)

    grid = SweepGrid.points({f"tag_{k}": [s[k] for s in checked] for k in SCENARIO_KEYS})
    result = sweep(grid, measure=TargetValues(),
                   builder=CalibrationScenarios(t_final=t_final, dt=dt), chunk_size=None,
                   on_error="report", retry=(SimulationDiverged, ValueError),
                   progress=report if progress else False)
    failed = {int(point): f for f in result.failures for point in f.points}
    table = result.table.set_index("point")
    return [dict(scenario=s, status=_status(failed[i]),
                 values={t.key: math.nan for t in TARGETS}) if i in failed
            else dict(scenario=s, status="ok",
                      values={t.key: float(table.at[i, t.key]) for t in TARGETS})
            for i, s in enumerate(checked)]


def assess(row: Mapping[str, object]) -> dict:
    """Per-target deficit and ratio (value / paper) of a row, its score and joint verdict."""
    values = row["values"]
    deficits = {t.key: t.deficit(values[t.key]) for t in TARGETS}
    ratios = {t.key: values[t.key] / t.claim.value for t in TARGETS}
    score = float(sum(deficits.values()))
    return dict(deficits=deficits, ratios=ratios, score=score, joint=score == 0.0)


def search(n: int = 64, *, seed: int = 0, refine: int = 2, n_each: int = 8, top: int = 8,
           t_final: float = 60.0, dt: float = 1e-3, include_default: bool = True,
           progress: bool = False) -> list[dict]:
    """Sampled search with ``refine`` local stages around the ``top`` best scenarios.

    Stage 0 evaluates :data:`SOUND_DEFAULT` (when ``include_default``), :data:`PAPER_LIKE` and
    ``n`` scenarios of :func:`sample_scenarios`; each refinement stage evaluates ``n_each``
    neighbours (:func:`refine_scenarios`) of each of the ``top`` lowest-score scenarios so far.
    Stage ``k`` draws with seed ``seed + k``, so the result depends on ``seed`` alone.

    Returns
    -------
    list of dict
        Every evaluated row (:func:`evaluate`) with ``stage`` and :func:`assess`'s fields.
    """
    first = ([dict(SOUND_DEFAULT)] if include_default else []) + [dict(PAPER_LIKE)]
    scenarios = first + sample_scenarios(n, seed=seed)
    rows = []
    for stage in range(refine + 1):
        if stage > 0:
            ranked = sorted((r for r in rows if r["status"] == "ok"),
                            key=lambda r: (r["score"], _sort_key(r["scenario"])))
            scenarios = refine_scenarios([r["scenario"] for r in ranked[:top]], n_each,
                                         seed=seed + stage)
        for r in evaluate(scenarios, t_final=t_final, dt=dt, progress=progress):
            r.update(stage=stage, **assess(r))
            rows.append(r)
    return rows


def _sort_key(s: Mapping[str, object]) -> tuple:
    return tuple(str(s[k]) for k in sorted(s))
