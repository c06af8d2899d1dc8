"""Robot presets (formation_lib.robot.presets) and the wheel-limit policy (both engines)."""

import math

import numpy as np
import pytest

from formation_lib.control.kanayama import Kanayama
from formation_lib.reference.curves import circle
from formation_lib.reference.shapes import footprint_radius
from formation_lib.robot.kinematics import body_velocity, saturate_wheel_speeds
from formation_lib.robot.params import RobotParams
from formation_lib.robot.presets import (
    FUKAO_2000,
    KOBUKI,
    PIONEER_3DX,
    PRESETS,
    cylinder_diametral_inertia,
    preset,
    uniform_box_inertia,
    uniform_disc_inertia,
)
from formation_lib.sim.simulate import simulate

SPACING = 1.0954  # the paper's separation l [m]


def test_presets_are_valid_robot_params_with_sources():
    assert set(PRESETS) == {"fukao2000", "pioneer3dx", "kobuki"}
    for name, p in PRESETS.items():
        assert p.name == name and preset(name) is p
        assert isinstance(p.params, RobotParams)  # its __post_init__ checked M-bar
        assert "http" in p.source or "github" in p.source or "IEEE" in p.source
    assert FUKAO_2000.params == RobotParams()
    with pytest.raises(ValueError, match="robot preset must be one of"):
        preset("roomba")


def test_published_numbers_are_kept():
    # the values as the sources state them (module docstring); a typo fails here
    assert (PIONEER_3DX.params.R, PIONEER_3DX.params.L, PIONEER_3DX.params.m_c) == \
        (0.0975, 0.165, 6.73)
    assert (KOBUKI.params.R, 2 * KOBUKI.params.L, KOBUKI.params.m_c) == (0.035, 0.23, 2.4)
    # Webots' wheel cylinders at 1000 kg/m^3 weigh about a kilogram each: with the 6.73 kg
    # body the robot weighs within 5 % of the datasheet's 9 kg
    assert abs(PIONEER_3DX.params.m - 9.0) / 9.0 < 0.05


def test_derived_inertias_match_a_numerical_integral():
    # the closed forms against a midpoint-rule integral of r^2 dm over a 400 x 400 grid
    # (error O(h^2) ~ 1e-5 relative)
    n = 400
    a, b, m = 0.455, 0.381, 6.73
    x = (np.arange(n) + 0.5) / n * a - a / 2
    y = (np.arange(n) + 0.5) / n * b - b / 2
    xx, yy = np.meshgrid(x, y)
    numeric = float(np.mean(xx**2 + yy**2)) * m
    assert uniform_box_inertia(m, a, b) == pytest.approx(numeric, rel=1e-4)
    r = 0.176
    inside = xx**2 + yy**2 <= r**2
    xx, yy = np.meshgrid(np.linspace(-r, r, n), np.linspace(-r, r, n))
    inside = xx**2 + yy**2 <= r**2
    disc = float(np.mean((xx**2 + yy**2)[inside])) * 2.4
    assert uniform_disc_inertia(2.4, r) == pytest.approx(disc, rel=2e-2)  # staircase edge
    # a thin disc about a diameter is half its axial inertia
    assert cylinder_diametral_inertia(1.0, 0.1, 0.0) == pytest.approx(0.5 * 0.5 * 0.01)


def test_real_robots_fit_the_papers_spacing_and_fukaos_does_not():
    # two robots at the paper's l = 1.0954 m touch when their footprint discs overlap
    for p in (PIONEER_3DX, KOBUKI):
        assert 2 * p.footprint_radius() < SPACING, p.name
    assert 2 * FUKAO_2000.footprint_radius() > SPACING
    # Fukao's footprint is the box around the library's drawn outline, so its disc holds the
    # library's disc (shapes.footprint_radius, the drawn triangle and wheels)
    assert FUKAO_2000.footprint_radius() >= footprint_radius(RobotParams())


def test_preset_rejects_bad_footprint():
    from formation_lib.robot.presets import RobotPreset

    with pytest.raises(ValueError, match="length must be a finite length"):
        RobotPreset("x", RobotParams(), -1.0, 1.0, 0.0, False, "s")
    with pytest.raises(ValueError, match="round body"):
        RobotPreset("x", RobotParams(), 1.0, 0.5, 0.0, True, "s")


# --- wheel-limit policy ---------------------------------------------------------------------------


def test_scale_keeps_curvature_clip_caps_each_wheel():
    eta = np.array([[20.0, 10.0], [5.0, -30.0], [3.0, 4.0]])
    scaled, sat_s = saturate_wheel_speeds(eta, 15.0, "scale")
    clipped, sat_c = saturate_wheel_speeds(eta, 15.0, "clip")
    np.testing.assert_array_equal(sat_s, [True, True, False])
    np.testing.assert_array_equal(sat_c, sat_s)
    np.testing.assert_allclose(scaled[0], [15.0, 7.5])  # one factor for both wheels
    np.testing.assert_allclose(clipped[0], [15.0, 10.0])  # only the fast wheel moved
    np.testing.assert_allclose(clipped[1], [5.0, -15.0])
    np.testing.assert_array_equal(clipped[2], eta[2])
    p = RobotParams()
    v0, w0 = body_velocity(eta, p).T
    v1, w1 = body_velocity(scaled, p).T
    v2, w2 = body_velocity(clipped, p).T
    np.testing.assert_allclose(w1[:2] / v1[:2], w0[:2] / v0[:2])  # radius kept
    assert abs(w2[0] / v2[0] - w0[0] / v0[0]) > 0.1  # clipping bends the path
    with pytest.raises(ValueError, match="wheel_limit_policy must be one of"):
        saturate_wheel_speeds(eta, 15.0, "squash")


def test_policy_reaches_the_simulation_and_engines_agree():
    # hand-tuned Kanayama from (0, -0.5, 0) saturates the wheels in the first second: every
    # saturated sample is at t <= 0.32 s (measured), so 1 s holds the whole limiter phase and
    # the policies' largest difference (0.080 m, as over 3 s) at a third of the numpy loop
    ref = circle(radius=[2.0, 2.0], speed=0.5)
    ctrl = Kanayama(np.array([[2.0, 16.0, 8.0], [2.0, 24.0, 8.0]]))
    kw = dict(t_final=1.0, initial_error=(0.0, -0.5, 0.0), record=("posture_error",
              "wheel_reference", "saturated"))
    runs = {(pol, eng): simulate(ref, ctrl, wheel_limit_policy=pol, engine=eng, **kw)
            for pol in ("scale", "clip") for eng in ("numpy", "numba")}
    for pol in ("scale", "clip"):
        a, b = runs[(pol, "numpy")], runs[(pol, "numba")]
        # the tolerance of tests/test_engine.py (round-off amplified by the closed loop)
        np.testing.assert_allclose(b.posture_error, a.posture_error, rtol=0, atol=1e-8)
        np.testing.assert_allclose(b.wheel_reference, a.wheel_reference, rtol=0, atol=1e-8)
        assert a.saturated.any()
        assert np.max(np.abs(a.wheel_reference)) <= 15.0 + 1e-12
    # the two policies are different closed loops once the limiter acts
    diff = np.max(np.abs(runs[("clip", "numba")].posture_error
                         - runs[("scale", "numba")].posture_error))
    assert diff > 1e-3
    with pytest.raises(ValueError, match="wheel_limit_policy must be one of"):
        simulate(ref, ctrl, t_final=0.01, wheel_limit_policy="Clip")


def test_clip_without_saturation_is_scale():
    # below the limit neither policy acts: bit-identical runs on the compiled engine
    ref = circle()
    kw = dict(t_final=2.0, initial_error=(0.0, -0.05, 0.0), record=("posture_error",))
    a = simulate(ref, wheel_limit_policy="scale", **kw)
    b = simulate(ref, wheel_limit_policy="clip", **kw)
    np.testing.assert_array_equal(a.posture_error, b.posture_error)
    assert not math.isnan(float(a.posture_error[-1, 0, 0]))
