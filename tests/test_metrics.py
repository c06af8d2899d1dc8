"""Metrics on synthetic signals whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_lib.analysis import metrics
from formation_lib.sim.result import SimulationResult


def _fake_result(time, posture_error, pose=None, kin=None, wheel=None, names=None):
    """A SimulationResult carrying the given signals (the others zero)."""
    n_t, n = posture_error.shape[:2]
    z2 = np.zeros((n_t, n, 2))
    z3 = np.zeros((n_t, n, 3))
    return SimulationResult(
        names=tuple(names or (f"r{i}" for i in range(n))), time=np.asarray(time, float),
        pose=z3 if pose is None else pose, reference_pose=z3, reference_velocity=z2,
        posture_error=posture_error, command=z2,
        kinematic_velocity_error=z2 if kin is None else kin, wheel_reference=z2,
        wheel_speed=z2 if wheel is None else wheel, dynamic_velocity_error=z2, torque=z2,
        saturated=np.zeros((n_t, n), bool), dynamics=True, dt=float(time[1] - time[0]),
        wheel_limit=15.0)


def test_settling_time_of_an_exponential_matches_the_logarithm():
    dt = 1e-3
    t = np.arange(0.0, 10.0 + dt / 2, dt)
    e = 0.5 * np.exp(-t)
    ts = metrics.settling_time(t, e, 0.01)
    # 0.5 exp(-t) = 0.01 at t = ln 50; the sampled answer is the first sample past it
    assert ts == pytest.approx(math.log(50.0), abs=dt)
    assert ts >= math.log(50.0)


def test_settling_time_counts_a_late_excursion_and_the_edge_cases():
    t = np.linspace(0.0, 10.0, 1001)
    e = np.where(t < 1.0, 1.0, 0.0)
    e[600] = 0.5  # a single excursion at t = 6 s
    assert metrics.settling_time(t, e, 0.1) == pytest.approx(t[601])
    assert metrics.settling_time(t, np.zeros_like(t), 0.1) == t[0]
    e_end = np.zeros_like(t)
    e_end[-1] = 1.0
    assert metrics.settling_time(t, e_end, 0.1) == math.inf
    # vectorised over robots: per-column answers equal the column-by-column ones
    both = np.stack((e, e_end), axis=1)
    np.testing.assert_array_equal(metrics.settling_time(t, both, 0.1), [t[601], math.inf])


def test_steady_value_is_the_max_abs_over_the_last_fifth():
    t = np.linspace(0.0, 10.0, 10001)
    # |sin| on [8, 10] peaks at t = 8 (sin is decreasing there past 5 pi / 2 = 7.85)
    assert metrics.steady_value(t, np.sin(t)) == pytest.approx(abs(math.sin(8.0)), abs=1e-12)
    assert metrics.steady_value(t, -t, 0.5) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="steady_fraction"):
        metrics.steady_value(t, t, 0.0)
    with pytest.raises(ValueError, match="steady_fraction"):
        metrics.steady_value(t, t, 1.5)


def test_band_is_two_percent_floored():
    np.testing.assert_allclose(metrics.settling_band([0.5, 0.0, 0.1]), [0.01, 4e-3, 4e-3])
    with pytest.raises(ValueError, match="band_fraction"):
        metrics.settling_band(0.5, band_fraction=-1.0)


def test_tracking_metrics_on_known_signals():
    t = np.linspace(0.0, 10.0, 1001)
    n_t = t.size
    pe = np.zeros((n_t, 2, 3))
    # robot a: e_x = 3 exp(-t), e_y = 4 exp(-t) -> |p_e| = 5 exp(-t), band 0.1 -> t = ln 50
    pe[:, 0, 0], pe[:, 0, 1] = 3 * np.exp(-t), 4 * np.exp(-t)
    pe[:, 0, 2] = -0.3 * np.exp(-t)
    # robot b: a constant offset of 2 mm (inside the 4 mm floor) and a heading ramp
    pe[:, 1, 1] = 2e-3
    pe[:, 1, 2] = 0.01 * t
    kin = np.zeros((n_t, 2, 2))
    kin[:, 0, 1] = -6.0 * np.exp(-t)
    kin[:, 1, 0] = 0.2
    wheel = np.zeros((n_t, 2, 2))
    wheel[:, 0, 1] = -16.5
    m = metrics.tracking_metrics(_fake_result(t, pe, kin=kin, wheel=wheel, names=("a", "b")))
    a, b = m.robot("a"), m.robot("b")
    assert m.table() == {"a": a, "b": b}  # the layout of the metrics JSON and the claims
    np.testing.assert_array_equal(m["max_wheel_speed_rad_s"], [a["max_wheel_speed_rad_s"],
                                                               b["max_wheel_speed_rad_s"]])
    assert a["initial_position_error_m"] == pytest.approx(5.0)
    assert a["max_position_error_m"] == pytest.approx(5.0)
    assert a["steady_position_error_m"] == pytest.approx(5 * math.exp(-8.0))
    assert a["max_orientation_error_rad"] == pytest.approx(0.3)
    assert a["settling_band_m"] == pytest.approx(0.1)
    assert a["settling_time_s"] == pytest.approx(math.log(50.0), abs=0.01)  # the 10 ms grid
    assert a["max_kinematic_velocity_error"] == pytest.approx(6.0)
    assert a["steady_kinematic_velocity_error"] == pytest.approx(6 * math.exp(-8.0))
    assert a["max_wheel_speed_rad_s"] == pytest.approx(16.5)
    assert b["settling_time_s"] == 0.0
    assert b["steady_orientation_error_rad"] == pytest.approx(0.1)
    assert b["max_kinematic_velocity_error"] == 0.0  # angular component only
    assert b["max_kinematic_linear_velocity_error_m_s"] == pytest.approx(0.2)


def test_min_inter_robot_distance_of_a_passing_robot():
    t = np.linspace(0.0, 10.0, 1001)
    pose = np.zeros((t.size, 3, 3))
    pose[:, 1, 0], pose[:, 1, 1] = t - 5.0, 1.0  # passes the origin 1 m away at t = 5 s
    pose[:, 2, 0] = 100.0
    res = _fake_result(t, np.zeros((t.size, 3, 3)), pose=pose, names=("L", "F1", "F2"))
    d, pairs = metrics.inter_robot_distances(res)
    assert pairs == (("L", "F1"), ("L", "F2"), ("F1", "F2"))
    np.testing.assert_allclose(d[:, 0], np.hypot(t - 5.0, 1.0))
    out = metrics.min_inter_robot_distance(res)
    assert out["min_inter_robot_distance_m"] == pytest.approx(1.0)
    assert out["pair"] == ("L", "F1")
    assert out["time_s"] == pytest.approx(5.0)
    single = _fake_result(t, np.zeros((t.size, 1, 3)))
    assert metrics.min_inter_robot_distance(single)["min_inter_robot_distance_m"] == math.inf


def test_metrics_indexed_by_a_robot_name_warn_and_give_the_robots_dict():
    # the layout tracking_metrics returned before SimulationMetrics (robot -> metric) still
    # reads, with a DeprecationWarning naming .robot(name); a metric key reads as before
    t = np.linspace(0.0, 1.0, 11)
    e = np.zeros((11, 2, 3))
    e[:, 1, 1] = 0.3 * (1.0 - t)  # robot F1 starts 0.3 m off; the leader on its reference
    m = metrics.tracking_metrics(_fake_result(t, e, names=("leader", "F1")))
    with pytest.warns(DeprecationWarning, match=r"use metrics\.robot\('F1'\)"):
        old = m["F1"]
    assert old == m.robot("F1") and old["initial_position_error_m"] == pytest.approx(0.3)
    np.testing.assert_array_equal(m["initial_position_error_m"], [0.0, 0.3])
    with pytest.raises(KeyError, match=r"key must be a metric.*one of \('leader', 'F1'\)"):
        m["F3"]
