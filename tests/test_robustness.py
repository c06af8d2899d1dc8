"""Sampled control and measurement noise in the simulator (against a hand-built discrete
recursion and the continuous loop), and the robustness study (plants, reproducibility, report)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_lib.control.pid import PidGains
from formation_lib.reference.curves import circle, line
from formation_lib.robot.kinematics import wheel_speeds
from formation_lib.robot.params import RobotParams
from formation_lib.sim.simulate import simulate
from formation_lib.studies.robustness import (
    MISMATCH_PARAMETERS,
    critical_wheel_loop_gain,
    mismatch_corners,
    mismatch_sample,
    perturbed_robot,
    robustness_report,
    robustness_study,
    wheel_loop_radius,
)

E0 = (0.0, -0.2, 0.1)


def _hold(t, e, ref):
    return ref.v, ref.w


# --- sampled control ----------------------------------------------------------------------------


@pytest.mark.parametrize("period,factor", [(0.01, 1.0), (0.05, 1.0), (0.05, 0.9), (0.05, 0.75)])
def test_zoh_wheel_loop_is_the_discrete_pid_recursion(period, factor):
    # Both wheels start 1.2 rad/s below a constant reference on a straight line: theta' = 0, so
    # the Coriolis terms vanish, and with every mass and inertia of the plant `factor` times
    # the model's (d exact, so M-bar scales by `factor`), computed torque makes
    # eta' = u_k / factor between samples. The wheel error then follows the discrete PID of
    # simulate's docstring, written out here by hand; eta (linear in t) and x (quadratic) are
    # integrated exactly by RK4, so the simulator must agree with the recursion to round-off.
    pid, model, dt = PidGains(), RobotParams(), 1e-3
    u_r = wheel_speeds(np.array([0.5]), np.array([0.0]), model)[0]
    offset, gain = 1.2, 1.0 / factor
    res = simulate(line(speed=0.5), _hold, t_final=1.0, dt=dt, control_period=period,
                   robot=perturbed_robot([factor] * 5 + [1.0]), model=model,
                   initial_wheel_speeds=(u_r - offset)[None], wheel_limit=None,
                   record_every=int(round(period / dt)), engine="numpy")
    z, e, f, x = 0.0, offset, offset, 0.0  # filters at rest: f_{-1} = e_0
    expected_e, expected_x = [], []
    for _ in res.time:
        expected_e.append(e)
        expected_x.append(x)
        rate = (e - f) / (pid.derivative_filter + period)
        u = gain * (pid.ki * z + pid.kp * e + pid.kd * rate)
        x += model.R * ((u_r[0] - e) * period + 0.5 * u * period**2)
        z, f, e = z + period * e, f + period * rate, e - period * u
    scale = max(1.0, np.abs(expected_e).max())
    # round-off of ~1e3 RK4 steps on O(scale) quantities
    for wheel in range(2):
        np.testing.assert_allclose(res.dynamic_velocity_error[:, 0, wheel], expected_e,
                                   atol=1e-10 * scale)
    np.testing.assert_allclose(res.pose[:, 0, 0], expected_x, atol=1e-10 * scale)
    # decay or growth of the simulated error follows wheel_loop_radius (0.81, 0.49, 0.76 and
    # 1.27 here): the second half of the run is below half the initial error or above it all
    radius = wheel_loop_radius(period, gain=gain)
    late = np.abs(res.dynamic_velocity_error[len(res.time) // 2:, 0, 0])
    if radius < 1.0:
        assert late.max() < 0.5 * offset
    else:
        assert late.max() > offset
    assert (radius < 1.0) == (gain < critical_wheel_loop_gain(period))


def test_critical_gain_of_the_sampled_wheel_loop():
    # the bisection lands on the unit circle, and a faster controller tolerates more
    g50, g10 = critical_wheel_loop_gain(0.05), critical_wheel_loop_gain(0.01)
    assert wheel_loop_radius(0.05, gain=g50) == pytest.approx(1.0, abs=1e-6)
    assert 1.0 < g50 < g10
    assert g50 == pytest.approx(1.215, abs=0.01)  # hand iteration on the 3x3 matrix
    with pytest.raises(ValueError, match="period"):
        wheel_loop_radius(0.0)
    with pytest.raises(ValueError, match="gain"):
        wheel_loop_radius(0.01, gain=-1.0)


def test_zoh_converges_to_continuous_control_at_first_order():
    # ZOH holds the torque over Ts where continuous control re-evaluates it at every RK4
    # stage: the trajectories differ by O(Ts), and control_period = dt is no exception (a
    # difference of order 1e-4 m, far above round-off). Halving Ts must halve the difference.
    dt = 5e-4
    base = simulate(circle(), t_final=2.0, dt=dt, initial_error=E0)
    gaps = []
    for k in (1, 2, 4):
        res = simulate(circle(), t_final=2.0, dt=dt, initial_error=E0, control_period=k * dt)
        gaps.append(np.abs(res.pose - base.pose).max())
    assert gaps[0] > 1e-5  # measured 3.0e-4 m: Ts = dt is not the continuous loop
    orders = np.log2(np.array(gaps[1:]) / np.array(gaps[:-1]))
    # measured 1.00 and 1.01; 0.2 leaves room for the O(Ts^2) remainder
    np.testing.assert_allclose(orders, 1.0, atol=0.2)


def test_zoh_without_dynamics_drives_exact_arcs_between_samples():
    # Ideal wheels: between samples the robot drives the held (v_k, w_k), so from the pose at
    # t_k it must follow the exact circular arc of that command until t_{k+1}; the command
    # itself may change only at the sampling instants
    period = 0.05
    res = simulate(circle(), t_final=1.0, dt=1e-3, initial_error=(0.1, 0.3, -0.2),
                   dynamics=False, wheel_limit=None, control_period=period,
                   record_every=50)
    v, w = res.command[:-1, 0, 0], res.command[:-1, 0, 1]
    x, y, th = res.pose[:-1, 0].T
    arc = np.stack((x + v / w * (np.sin(th + w * period) - np.sin(th)),
                    y - v / w * (np.cos(th + w * period) - np.cos(th)), th + w * period), -1)
    # RK4's local error on a 50 ms arc at 1 ms steps, summed over 50 steps: ~1e-14 m
    np.testing.assert_allclose(res.pose[1:, 0], arc, atol=1e-12)
    assert np.ptp(w) > 0.1  # the command does change from sample to sample
    fine = simulate(circle(), t_final=1.0, dt=1e-3, initial_error=(0.1, 0.3, -0.2),
                    dynamics=False, wheel_limit=None, control_period=period)
    changes = np.flatnonzero(np.any(np.diff(fine.command[:, 0], axis=0) != 0, axis=-1)) + 1
    np.testing.assert_array_equal(changes, np.arange(50, 1001, 50))


# --- measurement noise --------------------------------------------------------------------------


@pytest.mark.parametrize("period", [None, 0.01])
def test_noise_is_reproducible_from_its_seed_and_differs_between_seeds(period):
    kwargs = dict(t_final=0.5, initial_error=E0, wheel_speed_noise=0.2, control_period=period)
    a = simulate(circle(), seed=7, **kwargs)
    b = simulate(circle(), seed=7, **kwargs)
    c = simulate(circle(), seed=8, **kwargs)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.torque, b.torque)
    assert np.abs(a.torque - c.torque).max() > 1.0  # 0.2 rad/s times kp M-bar ~ 10 N m
    gen = simulate(circle(), seed=np.random.default_rng(7), **kwargs)
    np.testing.assert_array_equal(gen.pose, a.pose)


@pytest.mark.parametrize("period", [None, 0.01])
def test_zero_noise_is_the_noiseless_run_exactly(period):
    kwargs = dict(t_final=0.5, initial_error=E0, control_period=period, engine="numpy")
    clean = simulate(circle(), **kwargs)
    zero = simulate(circle(), wheel_speed_noise=0.0, seed=3, **kwargs)
    np.testing.assert_array_equal(zero.pose, clean.pose)
    # a robot with zero noise in a noisy batch adds exactly 0.0 to its measurement
    batch = simulate(circle(radius=[2.0, 2.0]), wheel_speed_noise=[0.0, 0.2], seed=3, **kwargs)
    np.testing.assert_array_equal(batch.pose[:, 0], clean.pose[:, 0])
    assert np.abs(batch.pose[:, 1] - clean.pose[:, 0]).max() > 1e-6


def test_noise_enters_the_measurement_not_the_plant():
    # the recorded wheel speed is the true one, an integrated state: it moves by at most
    # ~0.03 rad/s per 1 ms step here, where a measured one would jump by the noise (0.2 rad/s
    # std, so ~0.28 between two draws) at every sample; the torque carries the noise times
    # kp M-bar
    res = simulate(circle(), t_final=0.5, wheel_speed_noise=0.2, seed=1, control_period=0.01)
    assert np.abs(np.diff(res.wheel_speed, axis=0)).max() < 0.1
    assert np.std(np.diff(res.torque[::10, 0, 0])) > 1.0


@pytest.mark.parametrize("kwargs,match", [
    (dict(control_period=0.0), "control_period"), (dict(control_period=-0.01), "control_period"),
    (dict(control_period=0.0015), "whole multiple"), (dict(control_period=math.nan),
                                                      "control_period"),
    (dict(control_period=0.0005), "whole multiple"),
    (dict(wheel_speed_noise=-0.1, seed=0), "wheel_speed_noise"),
    (dict(wheel_speed_noise=math.inf, seed=0), "wheel_speed_noise"),
    (dict(wheel_speed_noise=[0.1, 0.2], seed=0), "wheel_speed_noise"),
    (dict(wheel_speed_noise=0.1), "seed"), (dict(wheel_speed_noise=0.1, seed=-1), "seed"),
    (dict(wheel_speed_noise=0.1, seed=1.5), "seed"),
    (dict(wheel_speed_noise=0.1, seed=0, dynamics=False), "dynamics"),
])
def test_bad_sampling_and_noise_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate(circle(), t_final=0.01, dt=1e-3, **kwargs)


def test_auto_engine_compiles_sampled_control():
    # issue 18 item 4: "auto" runs the sampled loop on the compiled engine (the agreement with
    # numpy is tests/test_compiled_sampled.py's)
    kw = dict(t_final=0.2, initial_error=E0, control_period=0.01)
    np.testing.assert_array_equal(simulate(circle(), **kw).pose,
                                  simulate(circle(), engine="numba", **kw).pose)


# --- the study ----------------------------------------------------------------------------------


def test_perturbed_robot_scales_only_the_named_parameters():
    nominal = RobotParams()
    factors = np.linspace(0.7, 1.3, len(MISMATCH_PARAMETERS))
    plant = perturbed_robot(factors)
    for name, k in zip(MISMATCH_PARAMETERS, factors, strict=True):
        assert getattr(plant, name) == pytest.approx(k * getattr(nominal, name), rel=1e-15)
    assert (plant.R, plant.L) == (nominal.R, nominal.L)
    with pytest.raises(ValueError, match="factors"):
        perturbed_robot([1.0] * 5)
    with pytest.raises(ValueError, match="factors"):
        perturbed_robot([1.0, 1.0, 1.0, 1.0, 1.0, -0.1])


def test_mismatch_sample_and_corners():
    a, b = mismatch_sample(12, spread=0.3, seed=5), mismatch_sample(12, spread=0.3, seed=5)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (12, 6) and a.min() >= 0.7 and a.max() <= 1.3
    assert not np.array_equal(a, mismatch_sample(12, spread=0.3, seed=6))
    corners = mismatch_corners(0.3)
    assert corners.shape == (8, 6)
    assert set(np.unique(corners)) == {0.7, 1.3}
    # mass (m_c, m_w) and inertia (I_c, I_w, I_m) move together at a corner
    np.testing.assert_array_equal(corners[:, 0], corners[:, 1])
    np.testing.assert_array_equal(corners[:, 2], corners[:, 4])
    with pytest.raises(ValueError, match="spread"):
        mismatch_sample(4, spread=1.0)
    with pytest.raises(ValueError, match="n"):
        mismatch_sample(0, spread=0.3)


SMALL = dict(controllers=("kanayama",), n_sample=2, sweep_points=2, noise_levels=(0.0, 0.2),
             control_periods=(0.05,), t_final=2.0, dt=2e-3, seed=11, engine="auto")


def test_study_is_reproducible_from_its_seed():
    # the two random parts: the mismatch sample and the noise of the sampled runs
    tiny = dict(SMALL, sweep_points=0, corners=False, noise_levels=(0.2,), combined=False)
    a, b = robustness_study(**tiny), robustness_study(**tiny)
    assert [c.label for c in a.cases] == [c.label for c in b.cases]
    for x, y in zip(a.cases, b.cases, strict=True):
        assert x.metrics == y.metrics and x.factors == y.factors
    other = robustness_study(**dict(tiny, seed=12))
    assert a.select(kind="sample")[0].factors != other.select(kind="sample")[0].factors
    assert (a.select(kind="sampled")[0].metrics["steady_position_error_m"]
            != other.select(kind="sampled")[0].metrics["steady_position_error_m"])


def test_report_writes_every_case_and_the_claims(tmp_path):
    study = robustness_study(**SMALL)
    kinds = {c.kind for c in study.cases}
    assert kinds == {"nominal", "sample", "corner", "sweep", "sampled", "combined"}
    text = robustness_report(study, run_name="robustness_test", parameters=dict(SMALL),
                             output_dir=tmp_path)
    payload = json.loads((tmp_path / "metrics" / "robustness_test.json").read_text())
    assert set(payload["robots"]) == {c.label for c in study.cases}
    assert len(payload["robots"]) == 1 + 2 + 8 + 6 + 2 + 2
    assert payload["claims"] and all("holds" in r for r in payload["claims"])
    assert payload["parameters"]["t_final"] == 2.0
    # every claim is printed with its verdict
    assert text.count("[holds]") + text.count("[FAILS]") == len(payload["claims"])
    with pytest.raises(ValueError, match="controllers"):
        robustness_study(controllers=("bogus",))
    with pytest.raises(ValueError, match="spread"):
        robustness_study(spread=1.2)


def test_the_lightest_plant_diverges_at_50_ms_and_is_reported_not_raised():
    # the +-30 % lightest corner makes the model/plant inertia ratio 1.43-1.54, above the
    # critical 1.215 of the 50 ms wheel loop: the run must end "diverged", with its message,
    # while the heaviest corner (ratio 0.70-0.77, spectral radius ~0.5) stays finite
    study = robustness_study(controllers=("kanayama",), n_sample=0, sweep_points=0,
                             corners=False, noise_levels=(0.0,), control_periods=(0.05,),
                             extra_plants=[[1.1] * 6], t_final=4.0, dt=2e-3)
    light, heavy = study.select("kanayama", "combined")
    assert "lightest" in light.label and light.status == "diverged"
    # stopped by the physical envelope (issue 10) long before the state overflows
    assert "physical envelope" in light.message
    assert math.isnan(light.metrics["steady_position_error_m"])
    assert "heaviest" in heavy.label and heavy.status != "diverged"
    assert heavy.metrics["steady_position_error_m"] < 0.05  # still closing in at 4 s
    assert study.select("kanayama", "custom")[0].factors == (1.1,) * 6
