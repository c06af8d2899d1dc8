"""Calibration of the paper's unstated choices against the paper's own numbers (issue 12).

The paper states magnitudes ("within +-16e-5 m", "around +-6 rad/s") but not the choices that
produce them: start condition, follower reference heading at t = 0, kinematic and PID gains,
the robot, the circle, how the 15 rad/s "limitation" acts. This module searches those choices,
in batches on the compiled engine, for configurations whose runs meet every claim of
:data:`formation_lib.analysis.claims.CLAIMS` *and* reach the magnitudes the paper reports, and names
the
claims that no searched configuration meets together.

Targets (:data:`TARGETS`, one per claim)
----------------------------------------
* ``"bound"``: the claim is a bound (``value <= paper``).
* ``"reach"``: a bound that a real transient should nearly reach: ``paper / 2 <= value <=
  paper`` (Figs. 5 and 12's maxima; the paper plots these transients, so they are not
  round-off).
* ``"about"``: a reported magnitude: ``paper / 2 <= value <= 2 paper`` (Fig. 9's "around
  6 rad/s").

A scenario's *deficit* on a target is how many decades its value lies outside the accepted
band (0 inside); its *score* is the sum over the targets. A scenario meets every claim jointly
when its score is 0.

Scenarios
---------
A scenario is a plain dict (JSON-able, so that a sweep API can ship it to workers): see
:data:`SCENARIO_KEYS` for the keys, units and meaning, :data:`SOUND_DEFAULT` for the library's
default configuration written as a scenario, and :data:`SEARCH_SPACE` for the searched values.
:func:`evaluate` runs a list of scenarios and returns one row per scenario; it groups them by
what the compiled kernel cannot batch (robot, PID gains, limiter policy, a PDC design) and runs
each group as one ``simulate(..., record="metrics")`` call for the single robot (two robots per
scenario: without and with initial error) and one for the formations (six robots per
scenario), with per-robot circles, initial errors, wheel speeds and Kanayama gains.

Kanayama gains are set through the linearisation of eq. (12) on a straight path (Kanayama et al.
1990): ``e_y'' + v k_theta e_y' + v^2 k_y e_y = 0``, so a kinematic bandwidth ``omega_k``
[rad/s] and damping ``zeta`` give ``k_y = omega_k^2 / v^2``, ``k_theta = 2 zeta omega_k / v`` and
``k_x = omega_k`` at the circle's speed ``v``. The hand-tuned defaults (2, 16, 8) at 0.5 m/s
are ``omega_k = 2``, ``zeta = 1``. The PID of eq. (24) is set by its closed-loop double pole
``p`` [rad/s] (:func:`pid_gains`, the parametrisation of
:class:`~formation_lib.control.pid.PidGains`).
"""

from __future__ import annotations

import math
import sys
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from formation_lib.analysis.claims import CLAIMS, DISPLAY_FLOOR, Claim, format_value
from formation_lib.control.kanayama import Kanayama
from formation_lib.control.pid import PidGains
from formation_lib.reference.curves import StackedReference, circle
from formation_lib.reference.formation import PAPER_INITIAL_ERROR, FormationReference
from formation_lib.robot.kinematics import WHEEL_LIMIT_POLICIES, wheel_speeds
from formation_lib.robot.posture import wrap_angle
from formation_lib.robot.presets import PRESETS
from formation_lib.sim.result import SimulationDiverged
from formation_lib.sim.simulate import simulate
from formation_lib.viz import calibration_plots

__all__ = [
    "Target", "TARGETS", "SCENARIO_KEYS", "SOUND_DEFAULT", "SEARCH_SPACE", "PAPER_LIKE",
    "PAPER_LIKE_REASONS", "PAPER_LIKE_SHORTFALLS", "pid_gains", "kanayama_gains",
    "check_scenario", "sample_scenarios",
    "refine_scenarios", "evaluate", "assess", "search", "summarise", "format_search_table",
    "radius_sweep", "format_sweep", "EXPERIMENTS", "plot_radius_sweep", "plot_search",
    "side_by_side",
    "format_summary", "paper_like_runs", "paper_like_claims", "aligned_follower_error",
]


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


def _run_group(key, members: list[dict], t_final: float, dt: float) -> list[dict]:
    """One simulate call for the single robots and one for the formations of a group."""
    robot = PRESETS[key[0]].params
    pid = pid_gains(key[1], derivative_filter=key[2])
    common = dict(robot=robot, pid=pid, t_final=t_final, dt=dt, record="metrics",
                  wheel_limit_policy=key[3])
    # single robot: [without, with] initial error per scenario
    radii = [s["radius"] for s in members for _ in range(2)]
    speeds = [s["speed"] for s in members for _ in range(2)]
    single = circle(radius=radii, speed=speeds)
    e_single = np.array([e for _ in members for e in ((0.0, 0.0, 0.0), PAPER_INITIAL_ERROR)])
    forms, e_form = [], []
    for s in members:
        for base in ((0.0, 0.0, 0.0), PAPER_INITIAL_ERROR):
            ref = _formation(s)
            forms.append(ref)
            e_form.append(_formation_error(s, ref, base))
    formation = StackedReference(*forms)
    out = []
    for ref, e0, per in ((single, e_single, 2), (formation, np.concatenate(e_form), 6)):
        state0 = ref(0.0)
        eta_ref = wheel_speeds(state0.v, state0.w, robot)
        rest = np.repeat([s["start"] == "rest" for s in members], per)
        eta0 = np.where(rest[:, None], 0.0, eta_ref)
        if key[-1] == "pdc":
            # one design for the group's circle, whose formation holds every velocity
            ctrl = _pdc_controller(key[0], key[-2], forms[0])
        else:
            ctrl = Kanayama(np.repeat([kanayama_gains(s) for s in members], per, axis=0))
        m = simulate(ref, ctrl, initial_error=e0, initial_wheel_speeds=eta0, **common)
        out.append(m.values)
    rows = []
    for k, s in enumerate(members):
        values = {}
        for t in TARGETS:
            src, per, offset = {
                "single_no_initial_error": (out[0], 2, 0),
                "single_initial_error": (out[0], 2, 1),
                "formation_no_initial_error": (out[1], 6, 0),
                "formation_initial_error": (out[1], 6, 3),
            }[t.run]
            # robot order within a run: leader, F1, F2 (a single run is the "leader")
            idx = {"leader": 0, "F1": 1, "F2": 2}
            vals = [src[t.claim.metric][per * k + offset + idx[r]] for r in t.claim.robots]
            values[t.key] = float(np.max(vals))
        rows.append(dict(scenario=s, status="ok", values=values))
    return rows


def _failed(s: dict, status: str) -> dict:
    return dict(scenario=s, status=status, values={t.key: math.nan for t in TARGETS})


def evaluate(scenarios: Sequence[Mapping[str, object]], *, t_final: float = 60.0,
             dt: float = 1e-3, progress: bool = False) -> list[dict]:
    """Run every scenario (single robot and formation, with and without initial error).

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
    from formation_lib.control.lmi import LmiError

    checked = [check_scenario(s) for s in scenarios]
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(checked):
        groups.setdefault(_group_key(s), []).append(i)
    rows: list[dict | None] = [None] * len(checked)
    started = _time.perf_counter()
    for g, (key, idx) in enumerate(groups.items(), 1):
        members = [checked[i] for i in idx]
        try:
            got = _run_group(key, members, t_final, dt)
        except LmiError as exc:
            if not key[-1] == "pdc":
                raise
            got = [_failed(s, f"infeasible: {str(exc).splitlines()[0][:120]}") for s in members]
        except (SimulationDiverged, ValueError):
            # one scenario ruins its batch (it diverges, or the simulator refuses it, e.g. a
            # circle whose nominal wheel speeds exceed the limit): rerun them one at a time
            got = []
            for s in members:
                try:
                    got += _run_group(key, [s], t_final, dt)
                except SimulationDiverged as exc:
                    got.append(_failed(s, f"diverged: {exc}"))
                except (LmiError, ValueError) as exc:
                    got.append(_failed(s, f"infeasible: {str(exc).splitlines()[0][:120]}"))
        for i, row in zip(idx, got, strict=True):
            rows[i] = row
        if progress:
            print(f"calibration: group {g}/{len(groups)} ({len(idx)} scenarios), "
                  f"{_time.perf_counter() - started:.1f} s", file=sys.stderr)
    return rows  # type: ignore[return-value]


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


# --- summaries ----------------------------------------------------------------------------------

_SHORT = {
    "single_no_initial_error:max_position_error_m": "F5 pos",
    "single_no_initial_error:max_orientation_error_rad": "F5 ori",
    "single_initial_error:steady_position_error_m": "F8 st",
    "single_initial_error:max_kinematic_velocity_error": "F9 max",
    "single_initial_error:steady_kinematic_velocity_error": "F9 st",
    "formation_no_initial_error:max_orientation_error_rad": "F12 ori",
    "formation_no_initial_error:steady_orientation_error_rad": "F12 st",
    "formation_initial_error:max_position_error_m": "F13 pos",
    "formation_initial_error:max_orientation_error_rad": "F13 ori",
    "formation_initial_error:steady_position_error_m": "F13 st",
}


def summarise(rows: Sequence[Mapping[str, object]], *, max_conflict: int = 3) -> dict:
    """Which targets are met, alone and together, over the searched rows.

    Returns
    -------
    dict
        ``n`` (rows), ``n_ok`` (runs that completed), ``met`` (target -> number of rows
        meeting it), ``joint`` (rows meeting every target), ``closest_ratio`` (target -> ratio
        value/paper of the row with the smallest deficit on it), ``leave_one_out`` (target ->
        ``(rows meeting every other target, the best ratio on this target among them)``),
        ``conflicts`` (minimal sets of up to ``max_conflict`` targets that some rows meet one
        by one, or in every smaller subset, but no row meets together) and ``best`` (the
        lowest-score row).
    """
    from itertools import combinations

    ok = [r for r in rows if r["status"] == "ok"]
    keys = [t.key for t in TARGETS]
    meets = {k: frozenset(i for i, r in enumerate(ok) if r["deficits"][k] == 0.0)
             for k in keys}
    everyone = frozenset(range(len(ok)))

    def together(subset) -> frozenset:
        out = everyone
        for k in subset:
            out = out & meets[k]
        return out

    conflicts: list[tuple[str, ...]] = []
    for size in range(2, max_conflict + 1):
        for subset in combinations(keys, size):
            if any(set(c) <= set(subset) for c in conflicts):
                continue  # not minimal
            if together(subset):
                continue
            if all(together(sub) for sub in combinations(subset, size - 1)):
                conflicts.append(subset)
    loo = {}
    for k in keys:
        others = together([o for o in keys if o != k])
        if others:
            best = min(others, key=lambda i: (ok[i]["deficits"][k], ok[i]["score"],
                                              _sort_key(ok[i]["scenario"])))
            loo[k] = (len(others), ok[best]["ratios"][k])
        else:
            loo[k] = (0, math.nan)
    best = min(ok, key=lambda r: (r["score"], _sort_key(r["scenario"]))) if ok else None
    closest = {}
    for k in keys:
        if ok:
            r = min(ok, key=lambda r: (r["deficits"][k], r["score"], _sort_key(r["scenario"])))
            closest[k] = r["ratios"][k]
        else:
            closest[k] = math.nan
    return dict(n=len(rows), n_ok=len(ok), met={k: len(v) for k, v in meets.items()},
                joint=len(together(keys)), closest_ratio=closest, leave_one_out=loo,
                conflicts=conflicts, best=best)


def _fmt_ratio(x: float, paper: float | None = None) -> str:
    """A ratio to three digits; ``~0`` when the value itself is below the display floor.

    A value under :data:`~formation_lib.analysis.claims.DISPLAY_FLOOR` (1e-8) is round-off, whose
    digits differ between machines; its ratio would print them.
    """
    if x is None or not math.isfinite(x):
        return "n/a"
    if paper is not None and abs(x * paper) < DISPLAY_FLOOR:
        return "~0"
    return format_value(float(x))


def format_search_table(rows: Sequence[Mapping[str, object]], *, top: int = 10) -> str:
    """The ``top`` lowest-score rows: their choices and each target's ratio value/paper."""
    ok = sorted((r for r in rows if r["status"] == "ok"),
                key=lambda r: (r["score"], _sort_key(r["scenario"])))[:top]
    head = ["score", "robot", "start", "ref_h", "fol_h", "ctrl", "w_k", "zeta", "pole",
            "filter", "limit", "radius", "speed"] + [_SHORT[t.key] for t in TARGETS]
    lines = []
    for r in ok:
        s = r["scenario"]
        gains = (f"{s['kinematic_bandwidth']:.3g}", f"{s['damping']:.3g}") \
            if s["controller"] == "kanayama" else (f"a={s['pdc_alpha']:.3g}", "-")
        lines.append([f"{r['score']:.3g}", s["robot"], s["start"], s["reference_heading"],
                      s["follower_heading"], s["controller"], *gains, f"{s['pid_pole']:.3g}",
                      f"{s['derivative_filter']:.3g}", s["wheel_limit_policy"],
                      f"{s['radius']:.3g}", f"{s['speed']:.3g}"]
                     + [_fmt_ratio(r["ratios"][t.key], t.claim.value) for t in TARGETS])
    widths = [max(len(h), *(len(x[k]) for x in lines)) if lines else len(h)
              for k, h in enumerate(head)]
    fmt = " ".join(f"{{:>{w}s}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*x) for x in lines]
                     + ["(ratios: reproduced / paper; ~0: the value is below 1e-8, round-off)"])


def format_summary(summary: Mapping[str, object]) -> str:
    """Plain-text account of :func:`summarise`: met, jointly met, conflicts, closest ratios."""
    lines = [f"scenarios evaluated: {summary['n']} ({summary['n_ok']} ran to the end)",
             f"meeting every claim jointly: {summary['joint']}", "",
             "target               kind   band        met by  closest   meeting all others: "
             "rows, best ratio"]
    for t in TARGETS:
        lo, hi = t.band
        band = f"[{lo / t.claim.value:.2g}, {hi / t.claim.value:.2g}]"
        n_other, r_other = summary["leave_one_out"][t.key]
        lines.append(f"{t.claim.figure:11s} {_SHORT[t.key]:8s} {t.kind:5s}  {band:10s}"
                     f"{summary['met'][t.key]:>8d}  "
                     f"{_fmt_ratio(summary['closest_ratio'][t.key], t.claim.value):>8s}   "
                     f"{n_other:>5d}, {_fmt_ratio(r_other, t.claim.value)}")
    lines.append("")
    if summary["conflicts"]:
        lines.append("targets met in every smaller combination but never together "
                     "(conflicts in the searched space):")
        for c in summary["conflicts"]:
            lines.append("  " + " + ".join(_SHORT[k] for k in c))
    else:
        lines.append("no set of targets conflicts in the searched space")
    return "\n".join(lines)


def format_sweep(rows: Sequence[Mapping[str, object]]) -> str:
    """One line per :func:`radius_sweep` row: the radius and the magnitude targets' ratios."""
    lines = []
    for r in rows:
        ratios = ", ".join(f"{_SHORT[t.key]} {_fmt_ratio(r['ratios'][t.key], t.claim.value)}"
                           for t in TARGETS if t.kind != "bound")
        lines.append(f"radius {r['scenario']['radius']:5.3g} m: {ratios} "
                     f"(all bounds {'hold' if _bounds_hold(r) else 'do NOT hold'})")
    return "\n".join(lines)


def _bounds_hold(row: Mapping[str, object]) -> bool:
    values = row["values"]
    return all(math.isfinite(values[t.key]) and values[t.key] <= t.claim.value * (1 + 1e-9)
               for t in TARGETS)


def radius_sweep(config: Mapping[str, object], radii: Sequence[float], *, t_final: float = 60.0,
                 dt: float = 1e-3) -> list[dict]:
    """:func:`evaluate` of ``config`` with each circle radius of ``radii`` [m] (one batch)."""
    rows = evaluate([dict(config, radius=float(r)) for r in radii], t_final=t_final, dt=dt)
    for r in rows:
        r.update(assess(r))
    return rows


# --- the paper-like configuration ---------------------------------------------------------------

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

PAPER_LIKE_REASONS: Mapping[str, str] = MappingProxyType(dict(
    robot="Pioneer 3-DX (Adept datasheet, Webots model): 0.38 m wide, fits the 1.0954 m "
          "spacing; Fukao's 1.5 m track does not",
    start="from rest: the only start whose Fig. 5 errors are a transient, not round-off",
    reference_heading="steady: the follower references start on their circles (eq. 3 frozen "
                      "at t = 0), as in the sound default",
    follower_heading="aligned with the leader: 'no initial error' as robots placed on their "
                     "slots facing the leader's way; the offset to the steady heading is "
                     "Fig. 12's transient",
    controller="Kanayama eq. (12): the paper's law; the certified PDC designs stay far from "
               "Fig. 9's 6 rad/s (a search with seed 1, n = 800: best 0.045 of it, 92 of "
               "118 designs infeasible)",
    kinematic_bandwidth="1.34 rad/s: k_y = omega^2 / v^2 makes Fig. 9's peak "
                        "v k_y |e_y(0)| = 6 rad/s at v = 0.15 m/s",
    damping="1.2: keeps Figs. 13-14's orientation peak below 1.2 rad with a margin",
    pdc_alpha="unused (Kanayama law)",
    pid_pole="400 rad/s: with v = 0.15 m/s the lag of the wheel loop from rest puts Fig. 5's "
             "position peak at 0.82 of 1.6e-4 m (peak ~ v / pole)",
    derivative_filter="2 ms: five times faster than the 400 rad/s loop, inside RK4's "
                      "stability region at 1 ms",
    wheel_limit_policy="both wheels scaled (the library's): the wheels stay below 15 rad/s, "
                       "so the policy does not act",
    radius="15 m: the followers' aligned-heading offset (about l cos 45 deg / radius) "
           "reaches 0.94 of Fig. 12's 8e-2 rad",
    speed="0.15 m/s: with the 400 rad/s pole, Fig. 5's position peak in its band",
))
"""Why each value of :data:`PAPER_LIKE` was chosen (printed by the notebooks)."""

PAPER_LIKE_SHORTFALLS: frozenset[tuple[str, str]] = frozenset({
    ("Fig. 5", "max orientation error [rad]"),
})
"""``(figure, quantity)`` of the magnitudes :data:`PAPER_LIKE` does not reach (its bound holds):
the study's conflict between Fig. 5's orientation and Fig. 12's (module docstring)."""


EXPERIMENTS = ("single_no_initial_error", "single_initial_error", "formation_no_initial_error",
               "formation_initial_error")
"""The paper's four experiments (the keys of :data:`~formation_lib.analysis.claims.CLAIMS`)."""


def paper_like_runs(config: Mapping[str, object] = PAPER_LIKE, *, t_final: float = 60.0,
                    dt: float = 1e-3, experiments: Sequence[str] = EXPERIMENTS,
                    progress: bool = False) -> dict:
    """The paper's experiments with ``config``, through :mod:`formation_lib.studies.experiments`.

    The same entry points as the notebooks
    (:func:`~formation_lib.studies.experiments.single_robot_run`,
    :func:`~formation_lib.studies.experiments.formation_run`), with the scenario's robot, PID,
    limiter
    policy, start and follower headings.

    Returns
    -------
    dict
        Experiment (a key of :data:`~formation_lib.analysis.claims.CLAIMS`) -> ``SimulationResult``.
    """
    from formation_lib.studies import experiments as ex

    unknown = [e for e in experiments if e not in EXPERIMENTS]
    if unknown or isinstance(experiments, str):
        raise ValueError(f"experiments must be a sequence of {EXPERIMENTS}, got {experiments!r}")
    s = check_scenario(config)
    robot = PRESETS[s["robot"]].params
    common = dict(t_final=t_final, dt=dt, radius=s["radius"], speed=s["speed"],
                  initial_wheel_speeds=s["start"], robot=robot,
                  pid=pid_gains(s["pid_pole"], derivative_filter=s["derivative_filter"]),
                  wheel_limit_policy=s["wheel_limit_policy"], progress=progress)
    if s["controller"] == "kanayama":
        controller = Kanayama(kanayama_gains(s))
    else:
        controller = _pdc_controller(s["robot"], s["pdc_alpha"], _formation(s))
    ref = _formation(s)
    out = {}
    for key in experiments:
        base = (0.0, 0.0, 0.0) if "no_initial" in key else PAPER_INITIAL_ERROR
        if key.startswith("single"):
            out[key] = ex.single_robot_run(initial_error=base, controller=controller, **common)
        else:
            out[key] = ex.formation_run(initial_error=_formation_error(s, ref, base),
                                        controller=controller,
                                        initial_heading=s["reference_heading"], **common)
    return out


def paper_like_claims(results: Mapping[str, object]) -> list[dict]:
    """:func:`~formation_lib.analysis.claims.evaluate_claims` rows of :func:`paper_like_runs`'
    results,
    each with the target's ``kind`` and whether the value is inside its band (``in_band``)."""
    from formation_lib.analysis.claims import evaluate_claims
    from formation_lib.analysis.metrics import tracking_metrics

    rows = []
    for key, result in results.items():
        metrics = tracking_metrics(result)
        for row in evaluate_claims(CLAIMS[key], metrics):
            target = next(t for t in TARGETS if t.run == key and t.claim.quantity == row[
                "quantity"] and t.claim.figure == row["figure"])
            row.update(kind=target.kind, in_band=target.deficit(row["reproduced"]) == 0.0,
                       run=key)
            rows.append(row)
    return rows


# --- figures ------------------------------------------------------------------------------------

_BAND_COLOURS = {"F5 pos": "C0", "F5 ori": "C1", "F12 ori": "C2", "F9 max": "C3"}


def plot_radius_sweep(rows: Sequence[Mapping[str, object]], ax=None, *, title: str | None = None):
    """Ratios value/paper of Figs. 5, 9 and 12's magnitudes against the circle radius.

    ``rows`` from :func:`radius_sweep`. The shaded band is the accepted ``[0.5, 1]`` of a bound
    that a transient should nearly reach; a radius where every curve is inside it meets all
    three at once (drawn by :func:`formation_lib.viz.calibration_plots.plot_ratio_curves`).
    """
    radii = np.array([r["scenario"]["radius"] for r in rows])
    order = np.argsort(radii)
    curves = []
    for t in TARGETS:
        label = _SHORT[t.key]
        if label not in _BAND_COLOURS:
            continue
        ratio = np.array([r["ratios"][t.key] for r in rows])[order]
        curves.append((ratio, _BAND_COLOURS[label], f"{t.claim.figure} {t.claim.quantity}"))
    return calibration_plots.plot_ratio_curves(radii[order], curves, ax, title=title)


def plot_search(rows: Sequence[Mapping[str, object]], ax=None, *, title: str | None = None):
    """Every completed scenario in the plane of Fig. 5's and Fig. 12's orientation ratios.

    Marker colour: the circle radius; filled: every other target met. The accepted box is
    ``[0.5, 1] x [0.5, 1]``; an empty box with filled points on both sides of it is the
    conflict between the two claims (drawn by
    :func:`formation_lib.viz.calibration_plots.plot_ratio_plane`).
    """
    a = "single_no_initial_error:max_orientation_error_rad"
    b = "formation_no_initial_error:max_orientation_error_rad"
    ok = [r for r in rows if r["status"] == "ok"]
    x = np.array([max(r["ratios"][a], 1e-12) for r in ok])
    y = np.array([max(r["ratios"][b], 1e-12) for r in ok])
    rad = np.array([r["scenario"]["radius"] for r in ok])
    others = np.array([all(r["deficits"][t.key] == 0.0 for t in TARGETS if t.key not in (a, b))
                       for r in ok])
    return calibration_plots.plot_ratio_plane(
        x, y, rad, others, ax, title=title, xlabel="Fig. 5 max orientation error / 4e-5 rad",
        ylabel="Fig. 12 max orientation error / 8e-2 rad")


def side_by_side(default_rows: Sequence[Mapping[str, object]],
                 paper_like_rows: Sequence[Mapping[str, object]]) -> str:
    """The claims of the sound default and of the paper-like set in one table.

    Both arguments are :func:`paper_like_claims` rows (same claims, same order). Columns:
    figure, robot, quantity, paper, each set's value and verdict (``yes``/``NO`` for bounds,
    and ``in band``/``outside`` for the magnitude to reach).
    """
    def verdict(r):
        bound = {True: "yes", False: "NO", None: "-"}[r["holds"]]
        if r["kind"] == "bound":
            return bound
        return f"{bound}, {'in band' if r['in_band'] else 'outside'}"

    head = ("figure", "robot", "quantity", "paper", "default", "verdict", "paper-like",
            "verdict")
    lines = []
    for a, b in zip(default_rows, paper_like_rows, strict=True):
        if (a["figure"], a["robot"], a["quantity"]) != (b["figure"], b["robot"], b["quantity"]):
            raise ValueError("the two sets of rows must hold the same claims in the same order")
        lines.append((a["figure"], a["robot"], a["quantity"], a["paper"],
                      format_value(a["reproduced"]), verdict(a),
                      format_value(b["reproduced"]), verdict(b)))
    widths = [max(len(h), *(len(x[k]) for x in lines)) for k, h in enumerate(head)]
    fmt = "  ".join(f"{{:{w}s}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))]
                     + [fmt.format(*x) for x in lines])


PAPER_FIGURE_STEMS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "single_no_initial_error": MappingProxyType({
        "trajectory": "fig04_trajectory", "posture_error": "fig05_posture_error",
        "kinematic_velocity_error": "fig06a_kinematic_velocity_error",
        "dynamic_velocity_error": "fig06b_dynamic_velocity_error"}),
    "single_initial_error": MappingProxyType({
        "trajectory": "fig07_trajectory_initial_error",
        "posture_error": "fig08_posture_error_initial_error",
        "kinematic_velocity_error": "fig09_kinematic_velocity_error_initial_error",
        "dynamic_velocity_error": "fig10_dynamic_velocity_error_initial_error"}),
    "formation_no_initial_error": MappingProxyType({
        "geometry": "fig02_formation_geometry", "trajectory": "fig11a_formation_trajectory",
        "posture_error_F1": "fig12a_posture_error_F1",
        "posture_error_F2": "fig12b_posture_error_F2"}),
    "formation_initial_error": MappingProxyType({
        "trajectory": "fig11b_formation_trajectory_initial_error",
        "posture_error_F1": "fig13_posture_error_F1_initial_error",
        "posture_error_F2": "fig14_posture_error_F2_initial_error"}),
})
"""The paper's figure numbers as file stems, per experiment (the sound default's names too)."""


def paper_like_figure_names(claims_key: str, figure_names: Mapping[str, str] | None = None,
                            *, folder: str = "paper_like") -> dict[str, str]:
    """File stems of the paper-like figures of ``claims_key``, inside ``folder``.

    ``figure_names`` (figure -> plain file stem) overrides or drops (``{}``) the paper's
    stems of :data:`PAPER_FIGURE_STEMS`; an unknown figure is refused, naming the accepted ones.
    """
    if claims_key not in PAPER_FIGURE_STEMS:
        raise ValueError(f"claims_key must be one of {sorted(PAPER_FIGURE_STEMS)}, got "
                         f"{claims_key!r}")
    known = PAPER_FIGURE_STEMS[claims_key]
    names = dict(known) if figure_names is None else dict(figure_names)
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"figure_names has no figure {unknown} for {claims_key!r}; accepted: "
                         f"{sorted(known)}")
    if not isinstance(folder, str) or not folder or "/" in folder or folder in (".", ".."):
        raise ValueError(f"figure_folder must be a plain folder name, got {folder!r}")
    return {key: f"{folder}/{stem}" for key, stem in names.items()}
