"""User laws and curves at compiled speed (formation_lib.custom_law / custom_curve, issue 18).

A user law that re-implements Kanayama must give the built-in law's trajectories on both
compiled kernels, a user curve that re-implements the circle the built-in circle's (alone and
as a formation's leader); what numba cannot compile is refused by name, as are bad arguments.
Runs are short (0.5 s at 1 ms): what is compared is the arithmetic, not the behaviour.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import formation_lib as fl
from formation_lib.reference.formation import FormationReference, FormationSpec
from formation_lib.sim import _custom, engine

# the user law computes cos e_theta and sin e_theta from e_theta, the built-in one by the
# addition formulas: 1-2 ulp apart per stage, amplified by the closed loop over 500 steps to
# ~1e-15 m here; 1e-12 leaves room and still fails on any real difference (a wrong gain moves
# the pose by ~1e-4 m in 0.5 s)
TOL = 1e-12
# torques are wheel-speed errors times K_i M-bar ~ 400 (test_engine.ATOL_TORQUE's reason): the
# same relative accuracy; observed up to 1.3e-12 on the vectorised kernel
TOL_TORQUE = 400 * TOL
RUN = dict(t_final=0.5, dt=1e-3)


def kanayama_law(t, e_x, e_y, e_theta, v_r, w_r, params):
    """Kanayama's law (eq. 12) with params = (k_x, k_y, k_theta)."""
    return (v_r * math.cos(e_theta) + params[0] * e_x,
            w_r + v_r * (params[1] * e_y + params[2] * math.sin(e_theta)))


def kanayama_law4(t, e_x, e_y, e_theta, v_r, w_r, params):
    """The same with a fourth parameter scaling the time-varying part (0: none): more
    parameters than the kernel rows hold, so they travel by address; and t is read."""
    v_d, w_d = kanayama_law(t, e_x, e_y, e_theta, v_r, w_r, params)
    return v_d + params[3] * t, w_d


def circle_curve(t, params):
    """circle(): centre (cx, cy), radius, phase, polar rate, as curves.circle's closed form."""
    cx, cy, rho, phi0, rate = params[0], params[1], params[2], params[3], params[4]
    s, c = math.sin(phi0 + rate * t), math.cos(phi0 + rate * t)
    return (cx + rho * c, cy + rho * s, -rho * rate * s, rho * rate * c,
            -rho * rate**2 * c, -rho * rate**2 * s, rho * rate**3 * s, -rho * rate**3 * c)


def _close(a, b):
    for field in ("pose", "command", "wheel_speed", "torque"):
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=0,
                                   atol=TOL_TORQUE if field == "torque" else TOL,
                                   err_msg=field)


def test_user_kanayama_equals_builtin_on_the_scalar_kernel():
    gains = (2.0, 16.0, 8.0)
    kw = dict(RUN, initial_error=(0.1, -0.2, 0.3), engine="numba")
    a = fl.simulate(fl.circle(), fl.Kanayama(np.array(gains)), **kw)
    b = fl.simulate(fl.circle(), fl.custom_law(kanayama_law, gains), **kw)
    _close(a, b)
    assert np.max(np.abs(a.pose[-1] - a.pose[0])) > 0.1  # the robots moved: a real comparison


def test_user_kanayama_equals_builtin_on_the_vector_kernel(monkeypatch):
    rng = np.random.default_rng(7)
    n = 16  # one full block of the vectorised kernel
    gains = np.column_stack((rng.uniform(1, 3, n), rng.uniform(10, 20, n), rng.uniform(5, 9, n)))
    ref = fl.circle(radius=rng.uniform(1.5, 3.0, n))
    law = fl.custom_law(kanayama_law, gains)  # one row per robot
    monkeypatch.setattr(engine, "KERNEL", "vector")
    kw = dict(RUN, initial_error=rng.uniform(-0.2, 0.2, (n, 3)), engine="numba")
    a = fl.simulate(ref, fl.Kanayama(gains), **kw)
    b = fl.simulate(ref, law, **kw)
    _close(a, b)
    p = engine.plan(ref, law, fl.RobotParams(), fl.RobotParams(), fl.PidGains(), 15.0, True)
    assert engine.kernel_choice(p, 500, 1e-3) == "vector"


def test_per_robot_params_by_address_and_time_on_the_scalar_kernel():
    rng = np.random.default_rng(3)
    n = 3  # below VECTOR_MIN_ROBOTS: the scalar kernel
    gains = np.column_stack((rng.uniform(1, 3, n), rng.uniform(10, 20, n), rng.uniform(5, 9, n)))
    ref = fl.circle(radius=(1.5, 2.0, 2.5))
    kw = dict(RUN, initial_error=rng.uniform(-0.2, 0.2, (n, 3)), engine="numba")
    a = fl.simulate(ref, fl.Kanayama(gains), **kw)
    b = fl.simulate(ref, fl.custom_law(kanayama_law4, np.column_stack((gains, np.zeros(n)))),
                    **kw)
    _close(a, b)
    # with a time-varying part the compiled law agrees with the same law on the numpy loop
    # (the numpy reference integrates the same RK4 stages; round-off only)
    law = fl.custom_law(kanayama_law4, np.column_stack((gains, np.full(n, 0.2))))
    c = fl.simulate(ref, law, **kw)
    d = fl.simulate(ref, law, **dict(kw, engine="numpy"))
    np.testing.assert_allclose(c.pose, d.pose, rtol=0, atol=1e-9)  # numpy vs kernel round-off
    assert np.max(np.abs(c.pose - b.pose)) > 1e-3  # and t really reached the law


def test_user_circle_equals_circle_alone_and_as_formation_leader():
    built = fl.circle()
    user = fl.custom_curve(circle_curve, built.closed_form[1][0])
    kw = dict(RUN, initial_error=(0.1, -0.1, 0.2), engine="numba")
    _close(fl.simulate(built, fl.Kanayama(), **kw), fl.simulate(user, fl.Kanayama(), **kw))
    spec = FormationSpec(((1.0, 3 * np.pi / 4),))
    for reading in ("offset", "rigid"):
        ra = FormationReference(built, spec, reading=reading)
        rb = FormationReference(user, spec, reading=reading)
        kwf = dict(RUN, initial_error=np.tile((0.05, -0.05, 0.1), (2, 1)), engine="numba")
        a, b = fl.simulate(ra, fl.Kanayama(), **kwf), fl.simulate(rb, fl.Kanayama(), **kwf)
        _close(a, b)
        np.testing.assert_allclose(b.reference_pose, a.reference_pose, rtol=0, atol=TOL)
    # the numpy loop runs the same curve through ParametricCurve (the independent reference)
    c = fl.simulate(user, fl.Kanayama(), **dict(kw, engine="numpy"))
    np.testing.assert_allclose(c.pose, fl.simulate(built, fl.Kanayama(), **kw).pose, rtol=0,
                               atol=1e-9)  # numpy vs kernel round-off


def test_a_function_numba_cannot_compile_is_named_with_its_line():
    def uses_an_object(t, e_x, e_y, e_theta, v_r, w_r, params):
        table = {"k_x": params[0]}.get("k_x", object())  # fine in Python, not in numba
        return table * e_x, w_r

    law = fl.custom_law(uses_an_object, (1.0,))
    with pytest.raises(_custom.CustomCompileError) as info:
        fl.simulate(fl.circle(), law, t_final=0.01, dt=1e-3)
    text = str(info.value)
    assert "uses_an_object" in text and 'table = {"k_x": params[0]}' in text
    assert "numpy loop" in text
    # a plain Python callable controller still runs (on the numpy loop, as before)
    kan = fl.Kanayama()
    res = fl.simulate(fl.circle(), lambda t, e, ref: kan(t, e, ref), t_final=0.01, dt=1e-3)
    assert np.all(np.isfinite(res.pose))


def test_a_wrong_return_is_named():
    law = fl.custom_law(lambda t, a, b, c, d, e, p: (a, b, c), ())
    with pytest.raises(ValueError, match="must return 2 numbers"):
        fl.simulate(fl.circle(), law, t_final=0.01, dt=1e-3)  # the numpy loop's check
    with pytest.raises(_custom.CustomCompileError, match="tuple of 2 numbers"):
        _custom.check_law(law.func, 0)  # and the compiled path's


@pytest.mark.parametrize(("call", "match"), [
    (lambda: fl.custom_law(3.0), "func of custom_law must be a Python function"),
    (lambda: fl.custom_law(lambda t, e: e), "must take 7 positional arguments"),
    (lambda: fl.custom_law(kanayama_law, np.ones((2, 2, 2))), "params of custom_law"),
    (lambda: fl.custom_law(kanayama_law, ("a", "b")), "params of custom_law"),
    (lambda: fl.custom_law(kanayama_law, (1.0, np.nan)), "finite"),
    (lambda: fl.custom_curve(circle_curve, np.ones((1, 2, 5))), "params of custom_curve"),
    (lambda: fl.custom_curve(kanayama_law), "must take 2 positional arguments"),
])
def test_bad_arguments_are_refused_by_name(call, match):
    with pytest.raises((TypeError, ValueError), match=match):
        call()


def test_per_robot_params_must_match_the_robots():
    law = fl.custom_law(kanayama_law, np.ones((2, 3)))
    with pytest.raises(ValueError, match="params of custom_law has 2 rows for 3 robots"):
        fl.simulate(fl.circle(radius=(1.5, 2.0, 2.5)), law, t_final=0.01, dt=1e-3)
