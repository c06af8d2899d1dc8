"""The three implementations of the closed loop against each other on random cases (issue 18).

numpy (:class:`~formation_lib.sim.simulate.ClosedLoop`, the reference), the scalar compiled
kernel and the vectorised one share no code for the loop's equations with the numpy path (the
two kernels share :mod:`formation_lib.sim._equations`), so a seeded, bounded hypothesis sweep
runs each case on all three: circle radius and speed, Kanayama gains or the paper's PDC law,
initial errors, the follower reading (none, offset, rigid, direct), the limiter policy, the
wheel limit, dynamics on or off. Short runs (0.2 s at 1 ms: the numpy loop is the slow one).
The vectorised kernel runs the cases it supports (not "clip", not kinematic without a limit).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, seed, settings
from hypothesis import strategies as st

from formation_lib.control.factory import make_controller
from formation_lib.control.kanayama import Kanayama
from formation_lib.reference.curves import circle
from formation_lib.reference.formation import FormationReference
from formation_lib.sim import engine
from formation_lib.sim.simulate import simulate

TRACES = ("pose", "reference_pose", "reference_velocity", "posture_error", "command",
          "wheel_reference", "wheel_speed")
# as tests/test_engine.py: the paths differ by the order of floating-point operations (and the
# follower heading by RK4 against DOP853 at 1e-12); 1e-8 is round-off amplified by the loop
# over 0.2 s with four decades of margin, and a modelling difference shows at 1e-3
ATOL = 1e-8
# torques are wheel-speed errors times K_i M-bar ~ 400: the same relative accuracy
ATOL_TORQUE = 1e-6

_PDC = []


def _pdc():
    if not _PDC:
        _PDC.append(make_controller("pdc"))
    return _PDC[0]


def _compare(a, b, label):
    for f in TRACES:
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=ATOL,
                                   err_msg=f"{label}: {f}")
    np.testing.assert_allclose(b.torque, a.torque, rtol=0, atol=ATOL_TORQUE,
                               err_msg=f"{label}: torque")
    # the limiter engages on a threshold: a sample within round-off of it may flip
    assert np.sum(a.saturated != b.saturated) <= 2, label


@seed(18)
@settings(max_examples=8, deadline=None, derandomize=False, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(radius=st.sampled_from([1.0, 2.0, 4.0]), speed=st.sampled_from([0.2, 0.5]),
       law=st.sampled_from(["kanayama", "pdc"]),
       gains=st.tuples(*[st.floats(0.5, 2.0)] * 3),
       e0=st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-0.5, 0.5)),
       reading=st.sampled_from([None, "offset", "rigid", "direct"]),
       policy=st.sampled_from(["scale", "clip"]), limit=st.sampled_from([8.0, 15.0, None]),
       dynamics=st.booleans())
def test_numpy_scalar_and_vector_paths_agree(radius, speed, law, gains, e0, reading, policy,
                                             limit, dynamics):
    path = circle(radius=radius, speed=speed)
    ref = path if reading is None else FormationReference(path, reading=reading)
    ctrl = (Kanayama(np.array([2.0, 16.0, 8.0]) * np.array(gains)) if law == "kanayama"
            else _pdc())
    kw = dict(t_final=0.2, initial_error=e0, wheel_limit=limit, wheel_limit_policy=policy,
              dynamics=dynamics)
    try:
        a = simulate(ref, ctrl, engine="numpy", **kw)
    except ValueError as exc:  # a limit below the nominal wheel speeds: refused, not a case
        assume("above wheel_limit" not in str(exc))
        raise
    try:  # not monkeypatch: a function-scoped fixture is not reset between hypothesis inputs
        engine.KERNEL = "scalar"
        b = simulate(ref, ctrl, engine="numba", **kw)
        vector_runs = policy == "scale" and (dynamics or limit is not None)
        if vector_runs:
            engine.KERNEL = "vector"
            c = simulate(ref, ctrl, engine="numba", **kw)
    finally:
        engine.KERNEL = None
    _compare(a, b, "numpy vs scalar")
    if vector_runs:
        _compare(a, c, "numpy vs vector")
        _compare(b, c, "scalar vs vector")


@pytest.mark.parametrize("law", ["pdc", "paper-literal"])
def test_the_fuzzy_laws_run_on_the_vector_kernel(law, monkeypatch):
    # the vectorised kernel runs them itself (no fallback) and agrees with the scalar one
    from formation_lib.control.literal import LiteralPdcController, LiteralSpec, literal_rules

    if law == "pdc":
        ctrl = _pdc()
    else:
        rules = literal_rules(LiteralSpec())
        gains = 0.5 * np.random.default_rng(3).standard_normal((rules.n_rules, 3, 3))
        ctrl = LiteralPdcController(rules, gains)
    n = 20
    ref = circle(radius=np.linspace(1.5, 2.5, n))
    e0 = np.random.default_rng(0).uniform(-0.4, 0.4, (n, 3))
    plan = engine.plan(ref, ctrl, *_robot_and_pid(), 15.0, True)
    assert engine.kernel_choice(plan, 1000, 1e-3) == "vector"
    monkeypatch.setattr(engine, "KERNEL", "scalar")
    b = simulate(ref, ctrl, t_final=1.0, initial_error=e0, engine="numba")
    monkeypatch.setattr(engine, "KERNEL", "vector")
    c = simulate(ref, ctrl, t_final=1.0, initial_error=e0, engine="numba")
    _compare(b, c, f"{law}: scalar vs vector")


def _robot_and_pid():
    from formation_lib.control.pid import PidGains
    from formation_lib.robot.params import RobotParams

    return RobotParams(), RobotParams(), PidGains()


def test_polynomial_atan2_within_two_ulps():
    # the vectorised kernel's e_theta for the fuzzy laws (_equations.atan2_poly): fdlibm's atan
    # kernel (< 1 ulp), then pi/2 - r and pi - r, each rounding once more at the size of pi/2
    # or pi: 2 ulps of max(|result|, pi/2) bounds both (a wrong branch or constant is 1e-3 off)
    from numba import njit

    from formation_lib.sim._eq_trig import atan2_poly

    @njit
    def many(y, x, out):
        for k in range(y.shape[0]):
            out[k] = atan2_poly(y[k], x[k])

    rng = np.random.default_rng(5)
    angle = np.concatenate([rng.uniform(-np.pi, np.pi, 20000),
                            [0.0, np.pi / 4, -np.pi / 4, 3 * np.pi / 4, np.pi / 2, -np.pi / 2]])
    radius = rng.uniform(0.5, 2.0, angle.shape[0])
    y, x = radius * np.sin(angle), radius * np.cos(angle)
    out = np.empty_like(y)
    many(y, x, out)
    want = np.arctan2(y, x)
    ulp = np.spacing(np.maximum(np.abs(want), np.pi / 2))
    assert np.max(np.abs(out - want) / ulp) <= 2.0
