"""Every valid scenario runs, converges, and prints a certification status that is true (issue 10).

A seeded, bounded property-based sweep (hypothesis, ``@seed``) through the entry
points the notebooks call, :func:`experiments.single_robot_run` and
:func:`experiments.formation_run`, and the report they print (:func:`experiments.report`):

* circles of radius 0.5-10 m and a speed whose nominal wheel speeds fit the 15 rad/s limit for
  every robot (10, 35 or 60 % of the largest such speed: at 90 % the 10 % of wheel speed left
  for feedback certifies only 7.6e-4 1/s, measured, i.e. hours of simulated time), starts inside
  the design region's error box (components -0.5, 0, 0.5), the three controllers, one robot and
  the paper's three-robot formation; 31 runs (12 + 7 + 2 single robot for kanayama, pdc,
  kanayama-lmi; 5 + 4 + 1 formation);
* no exception; every robot inside the paper's 4e-3 m band (Fig. 8) at the end of the run;
* the status printed says "certified" exactly when a numpy re-check of the certificate at
  ``e0`` does (``e0^T P e0 <= 1``, ``e0`` in the region's box, every robot's reference
  velocities in the region), and the certified rate is at most the requested one.

Run length. For a certified start the certificate gives ``V(t) <= V(0) exp(-2 alpha t)``; the
position error is at most ``sqrt(V(t) lambda_max(X_xy))`` (the largest ``e_x^2 + e_y^2`` on the
level set ``e^T P e = V`` is ``V`` times the largest eigenvalue of the ``(e_x, e_y)`` block of
``X = P^-1``), so it is inside the band ``b`` from
``t_b = ln(sqrt(V(0) lambda_max(X_xy)) / b) / alpha`` on. The certificate is for the kinematic
loop; the run has the dynamics and the PID inner loop (time constants of tens of ms), so the band
is checked from ``t_b + 10 s`` on (the slack covers the inner loop's lag): the run lasts
``t_b + 15 s`` rounded up to whole seconds and the band is checked over its last 5 s. Starts
the LMIs cannot certify get the same formula with their ``V(0) > 1`` (not a guarantee; the
assertion still must hold). The hand-tuned Kanayama law has no
certificate: its slowest linearised mode is the lateral one, critically damped at
``omega = v_r sqrt(k_y) = 4 v_r`` rad/s, whose ``(1 + omega t) exp(-omega t)`` falls below
4e-3 / 0.75 m at ``omega t = 8``; the run lasts ``2 * 8 / omega + 20 s`` and the band is checked
over its last 5 s.

Size: the designs are cached per spec (``lru_cache``), so radii, speed fractions and starts are
drawn from small grids to let designs repeat (each new Kanayama-LMI design is a gain-grid
search of several seconds).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from formation_lib.control import factory
from formation_lib.control.kanayama_lmi import KanayamaLmiSpec
from formation_lib.reference.curves import circle
from formation_lib.robot.params import RobotParams
from formation_lib.studies import experiments

BAND = 4e-3  # [m], the paper's steady band (Fig. 8: "converge near zero around +-4e-3 m")
WHEEL_LIMIT = 15.0  # [rad/s], the paper's wheel-speed limit
DT = 2e-3  # [s]; RK4 on the PID loop's 10 ms filters is stable and accurate at 2 ms

RADII = (0.5, 1.0, 2.0, 5.0, 10.0)
SPEED_FRACTIONS = (0.1, 0.35, 0.6)
E_GRID = (-0.5, 0.0, 0.5)  # inside the default box |e_x|, |e_y| <= 0.75 m, |e_theta| <= 1 rad
CHECKED = {"certified": 0, "not certified": 0, "no certificate": 0}
RATES: list[float] = []
LOG: list[tuple] = []
VERDICTS: list[bool] = []


def _max_speed(reference_at_unit_speed) -> float:
    """Largest leader speed [m/s] whose nominal wheel speeds fit the limit for every robot.

    Every robot's ``v_r`` and ``w_r`` scale with the leader's speed at fixed radius (the
    geometry does not change), so the nominal wheel speeds ``(v_r +- L w_r) / R`` do too.
    """
    robot = RobotParams()
    s = reference_at_unit_speed(0.0)
    per_unit = float(np.max((np.abs(s.v) + robot.L * np.abs(s.w)) / robot.R))
    return WHEEL_LIMIT / per_unit


def _speed(radius: float, fraction: float, formation: bool) -> float:
    ref = (experiments.formation_reference(radius, speed=1.0) if formation
           else circle(radius=radius, speed=1.0))
    return round(fraction * _max_speed(ref), 3)


def _run_length(name: str, e0: np.ndarray, design, v_min: float) -> tuple[float, float]:
    """``(t_final, t_check)`` [s] from the certificate (module docstring)."""
    if design is None:
        omega = 4.0 * v_min  # v_r sqrt(k_y), k_y = 16 (KanayamaGains' default)
        t_final = math.ceil(2.0 * 8.0 / omega + 20.0)  # whole seconds: whole steps of DT
        return t_final, t_final - 5.0
    X = np.linalg.inv(design.P)
    lam = float(np.max(np.linalg.eigvalsh(X[:2, :2])))
    v0 = float(np.max(design.lyapunov(e0)))
    bound0 = math.sqrt(max(v0, 1e-12) * lam)
    t_band = max(math.log(bound0 / BAND), 0.0) / design.alpha
    t_final = math.ceil(t_band + 15.0)  # whole seconds: whole steps of DT
    return t_final, t_final - 5.0


def _recheck(ctrl, e0: np.ndarray, reference, t_final: float) -> bool:
    """numpy re-check of the certificate at e0: e0^T P e0 <= 1, e0 in the box, every robot's
    reference velocities (sampled over the run) in the region."""
    d = ctrl.design
    v_ok = all(bool(np.all(d.region.contains(np.zeros((reference.n_robots, 3)),
                                             reference(t).v, reference(t).w)))
               for t in np.linspace(0.0, t_final, 61))
    inside = np.einsum("ki,ij,kj->k", e0, d.P, e0) <= 1.0
    box = np.all(np.abs(e0) <= d.region.half_widths, axis=1)
    return bool(v_ok and np.all(inside & box))


def _check(name, result, e0, reference, t_final, t_check, claims_key, tmp_path):
    # every robot inside the band from t_check on
    late = result.time >= t_check - 1e-9
    worst = float(np.max(result.position_error[late]))
    assert worst <= BAND, (f"{name}: position error {worst:.3g} m after t = {t_check:.3g} s "
                           f"(band {BAND} m)")
    # the printed status, as the notebooks print it
    text = experiments.report(result, claims_key, run_name="scenario", parameters={},
                              output_dir=tmp_path)
    status = result.certification
    assert str(status) in text
    if name == "kanayama":
        assert "not certified (no LMI certificate)" in text
        CHECKED["no certificate"] += 1
        return
    ctrl = experiments.resolve_controller(name, reference, initial_error=e0, t_final=t_final)
    assert ctrl.certification == status  # the same cached design the run used
    truth = _recheck(ctrl, e0, reference, t_final)
    printed = "certified from this initial error" in text.splitlines()[0] \
        and "not certified" not in text.splitlines()[0]
    assert printed == truth == status.certified, (name, e0.tolist(), text)
    assert status.alpha == pytest.approx(ctrl.design.alpha)
    assert status.alpha <= status.alpha_requested + 1e-12
    CHECKED["certified" if truth else "not certified"] += 1
    VERDICTS.append(truth)
    if truth:
        RATES.append(float(status.alpha))


def _single(name, radius, fraction, e0, tmp_path):
    speed = _speed(radius, fraction, formation=False)
    e0 = np.array(e0, dtype=float)
    reference = circle(radius=radius, speed=speed, names=("leader",))
    ctrl = experiments.resolve_controller(name, reference, initial_error=e0[None],
                                          t_final=60.0)
    # design for the run length: with constant velocities the design does not depend on it
    t_final, t_check = _run_length(name, e0[None], getattr(ctrl, "design", None), speed)
    result = experiments.single_robot_run(tuple(e0), t_final=t_final, dt=DT, radius=radius,
                                          speed=speed, controller=name,
                                          wheel_limit=WHEEL_LIMIT)
    _check(name, result, e0[None], reference, t_final, t_check, "single_initial_error",
           tmp_path)
    LOG.append((name, "single", radius, speed, tuple(e0), t_final,
                getattr(getattr(ctrl, "design", None), "alpha", None)))


def _formation(name, radius, fraction, e0, tmp_path):
    speed = _speed(radius, fraction, formation=True)
    e0 = np.broadcast_to(np.array(e0, dtype=float), (3, 3))
    reference = experiments.formation_reference(radius, speed=speed)
    ctrl = experiments.resolve_controller(name, reference, initial_error=e0, t_final=60.0)
    v_min = float(np.min(reference(0.0).v))
    t_final, t_check = _run_length(name, e0, getattr(ctrl, "design", None), v_min)
    result = experiments.formation_run(initial_error=tuple(e0[0]), t_final=t_final, dt=DT,
                                       radius=radius, speed=speed, controller=name,
                                       wheel_limit=WHEEL_LIMIT)
    _check(name, result, e0, reference, t_final, t_check, "formation_initial_error", tmp_path)
    LOG.append((name, "formation", radius, speed, tuple(e0[0]), t_final,
                getattr(getattr(ctrl, "design", None), "alpha", None)))


starts = st.tuples(st.sampled_from(E_GRID), st.sampled_from(E_GRID), st.sampled_from(E_GRID))
SEED = 20261216  # fixed: the same examples every run (derandomize alone hashes the source)
SWEEP = dict(deadline=None, database=None,
             suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


# the Kanayama-LMI sweeps (a gain-grid search per scenario, ~40 s of the module's ~70) are
# their own xdist work unit (tests/conftest.py), so the module is not one long tail
LMI_UNIT = pytest.mark.xdist_group("scenarios[kanayama-lmi]")


@dataclasses.dataclass(frozen=True)
class _SweptKanayamaLmiSpec(KanayamaLmiSpec):
    """The default request on the default grid without its last ``k_theta`` (3.0), which sets
    no record in any search of these sweeps (their 7 searches, measured: every point that
    improved the best rate has ``k_theta <= 2``). The search evaluates the points in grid
    order and a point changes the result only when it beats the best before it, so the
    sub-grid gives the same designs bit for bit (gains, rate, ``X``; checked when it was
    made) for 27 instead of 36 problems per search."""

    ktheta_grid: tuple[float, ...] = KanayamaLmiSpec.ktheta_grid[:-1]


def _lmi_grid(name, monkeypatch):
    if name == "kanayama-lmi":
        assert KanayamaLmiSpec.ktheta_grid == (1.0, 1.5, 2.0, 3.0)  # the grid it was made for
        monkeypatch.setattr(factory, "KanayamaLmiSpec", _SweptKanayamaLmiSpec)


@pytest.mark.parametrize(("name", "examples"), [("kanayama", 12), ("pdc", 7),
                                                pytest.param("kanayama-lmi", 2, marks=LMI_UNIT)])
def test_single_robot_sweep(name, examples, tmp_path, monkeypatch):
    _lmi_grid(name, monkeypatch)

    @seed(SEED)
    @settings(max_examples=examples, **SWEEP)
    @given(radius=st.sampled_from(RADII), fraction=st.sampled_from(SPEED_FRACTIONS), e0=starts)
    def sweep(radius, fraction, e0):
        _single(name, radius, fraction, e0, tmp_path)

    sweep()


@pytest.mark.parametrize(("name", "examples"), [("kanayama", 5), ("pdc", 4),
                                                pytest.param("kanayama-lmi", 1, marks=LMI_UNIT)])
def test_formation_sweep(name, examples, tmp_path, monkeypatch):
    _lmi_grid(name, monkeypatch)

    @seed(SEED)
    @settings(max_examples=examples, **SWEEP)
    @given(radius=st.sampled_from(RADII), fraction=st.sampled_from(SPEED_FRACTIONS), e0=starts)
    def sweep(radius, fraction, e0):
        _formation(name, radius, fraction, e0, tmp_path)

    sweep()


def _summary(log, verdicts, rates, checked) -> list[str]:
    """The sweep's outcome, one line per run after three totals (printed at the module's end)."""
    lines = [f"scenario sweep: {len(log)} runs, {checked}"]
    if rates:
        lines.append(f"certified decay rate over the certified runs: min {min(rates):.3g} 1/s, "
                     f"median {float(np.median(rates)):.3g} 1/s")
    alphas = [row[-1] for row in log if row[-1] is not None] or [math.nan]
    lines.append(f"decay rate of every LMI design (certified or not): min {min(alphas):.3g} "
                 f"1/s, median {float(np.median(alphas)):.3g} 1/s")
    lmi = iter(verdicts)
    for name, mode, radius, speed, e0, t_final, alpha in log:
        verdict = "-" if alpha is None else ("certified" if next(lmi) else "not certified")
        lines.append(f"{name:12s} {mode:9s} radius {radius:4.1f} m  speed {speed:5.3f} m/s  e0 "
                     f"{tuple(float(x) for x in e0)}  t_final {t_final:4.0f} s  "
                     f"alpha {'-' if alpha is None else f'{alpha:.3g}'}  {verdict}")
    return lines


@pytest.fixture(scope="module", autouse=True)
def _print_the_sweep_summary():
    """After the module's sweeps: their outcome (``pytest -s``) for the closing note."""
    yield
    if LOG:
        print("\n" + "\n".join(_summary(LOG, VERDICTS, RATES, CHECKED)))


def test_sweep_summary():
    # a known log (runs alone, unlike the sweeps' own): every LMI run gets its verdict in order,
    # the hand-tuned law none, and the rates are those of the certified runs only
    log = [("kanayama", "single", 2.0, 0.5, (0.0, -0.5, 0.0), 36.0, None),
           ("pdc", "single", 2.0, 0.5, (0.5, 0.5, 0.5), 80.0, 0.15),
           ("pdc", "formation", 5.0, 0.3, (-0.5, 0.0, 0.0), 90.0, 0.05)]
    lines = _summary(log, [True, False], [0.15],
                     {"certified": 1, "not certified": 1, "no certificate": 1})
    assert lines[0] == ("scenario sweep: 3 runs, {'certified': 1, 'not certified': 1, "
                        "'no certificate': 1}")
    assert lines[1] == ("certified decay rate over the certified runs: min 0.15 1/s, "
                        "median 0.15 1/s")
    assert "min 0.05 1/s, median 0.1 1/s" in lines[2]
    assert [line.rsplit("  ", 1)[-1] for line in lines[3:]] == ["-", "certified",
                                                               "not certified"]
    assert "alpha 0.05" in lines[5] and "radius  5.0 m" in lines[5]
