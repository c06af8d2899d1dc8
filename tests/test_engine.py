"""The compiled engine against the numpy reference implementation, on the same inputs.

Every supported case of :mod:`formation_lib.sim.engine` is run twice, ``engine="numpy"`` and
``engine="numba"``, and the recorded traces must agree. The two differ only by the order of
floating-point operations (plus, for the ``"offset"``/``"direct"`` follower heading, RK4 at the
robot's step instead of DOP853 at 1e-12), so the tolerances below are round-off amplified by the
closed loop, far below any physical effect.
"""

import math

import numpy as np
import pytest

from formation_lib.analysis.metrics import tracking_metrics
from formation_lib.control.factory import make_controller
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.control.literal import LiteralPdcController, LiteralSpec, literal_rules
from formation_lib.control.pid import PidGains
from formation_lib.reference.curves import StackedReference, circle, lemniscate, line
from formation_lib.reference.formation import FormationChange, FormationReference, FormationSpec
from formation_lib.robot.params import RobotParams
from formation_lib.sim.result import SimulationDiverged, SimulationMetrics
from formation_lib.sim.simulate import simulate

TRACES = ("pose", "reference_pose", "reference_velocity", "posture_error", "command",
          "wheel_reference", "wheel_speed", "torque", "kinematic_velocity_error",
          "dynamic_velocity_error")

# Observed differences are 1e-16..1e-12 (torques, which scale the wheel error by M-bar ~ 1 and
# the gains ~ 400); 1e-8 leaves four decades for other platforms' libm and still catches any
# modelling difference (a wrong sign or term shows at 1e-3 or more within a second).
ATOL = 1e-8
# Torques are wheel-speed errors times K_i M-bar ~ 400 kg m^2/s^2: the same relative accuracy
ATOL_TORQUE = 1e-6


def _both(reference, controller=None, **kw):
    a = simulate(reference, controller, engine="numpy", **kw)
    b = simulate(reference, controller, engine="numba", **kw)
    return a, b


def _assert_same(a, b, atol=ATOL):
    np.testing.assert_array_equal(a.time, b.time)
    assert a.names == b.names
    for f in TRACES:
        tol = ATOL_TORQUE * atol / ATOL if f == "torque" else atol
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=tol, err_msg=f)
    # the limiter engages on a threshold: a sample within round-off of it may flip, so count
    assert np.sum(a.saturated != b.saturated) <= 2


def _formation(reading, spec=None):
    return FormationReference(circle(), spec, reading=reading)


REFERENCES = {
    "circle": lambda: circle(),
    "line": lambda: line(heading=0.3),
    "lemniscate": lambda: lemniscate(period=20.0),
    "stacked": lambda: StackedReference(circle(radius=1.5), line(), lemniscate()),
    "offset": lambda: _formation("offset"),
    "rigid": lambda: _formation("rigid"),
    "direct": lambda: _formation("direct"),
    "change": lambda: _formation("offset", FormationChange(
        FormationSpec(), FormationSpec.from_degrees([(1.5, 200.0), (1.5, 160.0)]), t_start=0.5,
        duration=1.0)),
}


# A changing formation turns the follower's SBC point fast (bearing rate up to 0.8 rad/s in
# 1 s), so the RK4 heading's O(dt^4) error, ~1e-9 rad against DOP853 at 1e-12, reaches the
# wheel speeds as ~1e-8 rad/s; 1e-7 is that with a decade of margin.
ATOL_CHANGE = 1e-7


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_references_match_numpy(name):
    ref = REFERENCES[name]()
    # a 0.5 m, 0.4 rad error drives the wheels into the 15 rad/s limit in the first 0.2 s; 0.6 s
    # covers that and 0.4 s after it (a wrong term shows at 1e-3 within 0.1 s, far above ATOL),
    # the formation change its whole 1 s from t = 0.5 s
    a, b = _both(ref, t_final=1.5 if name == "change" else 0.6, initial_error=(0.3, -0.5, 0.4))
    assert a.saturated.any()
    _assert_same(a, b, atol=ATOL_CHANGE if name == "change" else ATOL)


@pytest.mark.parametrize("dynamics", [True, False])
@pytest.mark.parametrize("wheel_limit", [15.0, None])
def test_dynamics_and_limit_match_numpy(dynamics, wheel_limit):
    ref = StackedReference(circle(), _formation("rigid"))
    # 0.5 s: the 0.6 m, 0.5 rad error saturates the wheels within the first 0.2 s
    a, b = _both(ref, t_final=0.5, initial_error=(0.2, -0.6, 0.5), dynamics=dynamics,
                 wheel_limit=wheel_limit)
    assert a.saturated.any() == (wheel_limit is not None)
    _assert_same(a, b)


def test_model_mismatch_and_gains_match_numpy():
    heavy = RobotParams(m_c=40.0, I_c=20.0)
    pid = PidGains(kp=30.0, ki=200.0, kd=0.1, derivative_filter=0.02)
    a, b = _both(circle(), Kanayama(KanayamaGains(kx=1.0, ky=9.0, ktheta=6.0)), robot=heavy,
                 pid=pid,
                 t_final=1.0, initial_error=(0.1, -0.3, 0.2), initial_wheel_speeds="rest")
    _assert_same(a, b)


@pytest.mark.parametrize("every", [5, 7])
def test_record_every_matches_numpy(every):
    # 5 divides the 1000 steps (the final time is recorded), 7 does not
    a, b = _both(_formation("offset"), t_final=1.0, initial_error=(0.0, -0.5, 0.0),
                 record_every=every)
    assert a.time[-1] == (1.0 if every == 5 else 994 * 1e-3)
    _assert_same(a, b)


def test_pdc_controllers_match_numpy(rng):
    pdc = make_controller("pdc")
    a, b = _both(_formation("offset"), pdc, t_final=0.6, initial_error=(0.1, -0.5, 0.3))
    _assert_same(a, b)
    # the literal law's rule gains need no LMI solve to be exercised: any F of the right shape
    rules = literal_rules(LiteralSpec())
    literal = LiteralPdcController(rules, 0.5 * rng.standard_normal((rules.n_rules, 3, 3)))
    a, b = _both(circle(), literal, t_final=0.6, initial_error=(0.1, -0.5, 0.3))
    _assert_same(a, b)


def test_make_controller_kanayama_is_compiled():
    ctrl = make_controller("kanayama", kx=1.5)
    a, b = _both(line(), ctrl, t_final=0.5, initial_error=(0.2, 0.1, -0.1))
    _assert_same(a, b)


def test_per_robot_gains_equal_separate_runs():
    gains = np.array([[2.0, 16.0, 8.0], [1.0, 4.0, 4.0], [3.0, 25.0, 10.0]])
    ref = circle(radius=[2.0, 1.5, 2.5])
    e0 = np.array([[0.0, -0.5, 0.0], [0.2, 0.3, -0.2], [-0.1, 0.4, 0.3]])
    a, b = _both(ref, Kanayama(gains), t_final=1.0, initial_error=e0)
    _assert_same(a, b)
    for i in range(3):
        one = simulate(circle(radius=ref.closed_form[1][i, 2]),
                       Kanayama(KanayamaGains(kx=gains[i, 0], ky=gains[i, 1], ktheta=gains[i, 2])),
                       t_final=1.0, initial_error=e0[i],
                       engine="numba")
        # the same robot alone, with its gains as a KanayamaGains (not a row of an array), on
        # the compiled engine whose batch it is compared with (the numpy batch equals that
        # batch above); the numpy loop's three 1-s runs cost ~1.5 CPU s
        np.testing.assert_allclose(b.pose[:, i], one.pose[:, 0], rtol=0, atol=ATOL)


def test_kanayama_gain_arrays_are_checked():
    with pytest.raises(ValueError, match="shape"):
        Kanayama(np.ones((2, 2)))
    with pytest.raises(ValueError, match="row 1 has k_y"):
        Kanayama([[1.0, 1.0, 1.0], [1.0, -1.0, 1.0]])
    with pytest.raises(ValueError, match="rows of gains for 3 robots"):
        simulate(circle(radius=[1.0, 2.0, 3.0]), Kanayama(np.ones((2, 3))), t_final=0.01)


def test_metrics_mode_equals_tracking_metrics():
    ref = StackedReference(circle(), _formation("offset"))
    e0 = np.array([[0.0, -0.5, 0.0], [0.3, 0.2, 0.1], [0.0, 0.0, 0.0], [-0.2, 0.4, -0.3]])
    # 3.5 s: robot0 settles at 2.76 s (measured), inside the run, so its settling time is finite
    kw = dict(t_final=3.5, initial_error=e0, record_every=3)
    full = simulate(ref, engine="numba", **kw)
    fast = simulate(ref, engine="numba", record="metrics", **kw)
    ref_metrics = simulate(ref, engine="numpy", record="metrics", **kw)
    assert isinstance(fast, SimulationMetrics)
    expected = tracking_metrics(full).table()
    got = fast.table()
    # the settling time must be finite for some robots and t_0 for the one on its reference,
    # so both branches of the definition are exercised
    assert fast.names == ("robot0", "leader", "F1", "F2")
    assert 0.0 < got["robot0"]["settling_time_s"] < 3.5
    assert got["F1"]["settling_time_s"] == 0.0
    for name in expected:
        for key, value in expected[name].items():
            # same samples, same arithmetic: equal up to the max/hypot order (1 ulp)
            assert got[name][key] == pytest.approx(value, rel=1e-12, abs=1e-15), (name, key)
            assert ref_metrics.table()[name][key] == pytest.approx(value, rel=1e-6, abs=1e-8)
    np.testing.assert_allclose(fast.final_pose, ref_metrics.final_pose, atol=ATOL)


def test_record_subset_stores_only_what_is_asked():
    full = simulate(circle(), t_final=0.5, initial_error=(0, -0.5, 0), engine="numba")
    part = simulate(circle(), t_final=0.5, initial_error=(0, -0.5, 0), engine="numba",
                    record=("pose", "dynamic_velocity_error"))
    np.testing.assert_array_equal(part.pose, full.pose)
    np.testing.assert_array_equal(part.dynamic_velocity_error, full.dynamic_velocity_error)
    assert part.torque is None and part.wheel_speed is None and part.command is None
    assert set(part.robot("robot0")) == {"pose", "dynamic_velocity_error"}
    nump = simulate(circle(), t_final=0.5, initial_error=(0, -0.5, 0), engine="numpy",
                    record=["pose"])
    assert nump.posture_error is None
    np.testing.assert_allclose(nump.pose, part.pose, atol=ATOL)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_divergence_names_time_robot_and_quantity(engine, monkeypatch):
    # the 10 ms derivative filters (eigenvalue -100 1/s) at a 50 ms step sit outside RK4's
    # stability region (|R(-5)| = 13.7 per step): a wheel error grows geometrically; the robot
    # started on its reference has only round-off to amplify, 1e16 times less
    ref = circle(radius=[2.0, 2.5], names=("calm", "wild"))
    e0 = np.array([[0.0, 0.0, 0.0], [0.0, -0.5, 0.0]])
    with pytest.raises(ValueError, match=r"dt = 0\.05 s is above the largest stable RK4 step"):
        simulate(ref, t_final=30.0, dt=0.05, initial_error=e0, engine=engine)
    # with that check bypassed, the envelope stops the run long before anything overflows
    monkeypatch.setattr("formation_lib.sim.spec.largest_stable_step",
                        lambda **kw: (float("inf"), ""))
    with pytest.raises(SimulationDiverged) as err:
        simulate(ref, t_final=30.0, dt=0.05, initial_error=e0, engine=engine)
    msg = str(err.value)
    assert "'wild'" in msg and "quantity" in msg and "t = " in msg
    assert "physical envelope" in msg
    if engine == "numba":
        with pytest.raises(SimulationDiverged) as ref_err:
            simulate(ref, t_final=30.0, dt=0.05, initial_error=e0, engine="numpy")
        assert msg == str(ref_err.value)


def test_auto_falls_back_for_unsupported_cases():
    hold = lambda t, e, ref: (ref.v, ref.w)  # noqa: E731 - a custom law the kernel cannot call
    a = simulate(circle(), hold, t_final=0.2, initial_error=(0, -0.1, 0), engine="numpy")
    b = simulate(circle(), hold, t_final=0.2, initial_error=(0, -0.1, 0), engine="auto")
    np.testing.assert_array_equal(a.pose, b.pose)  # the same numpy code ran: bit for bit
    with pytest.raises(ValueError, match="engine='numba' cannot run this case"):
        simulate(circle(), hold, t_final=0.2, engine="numba")


def test_auto_uses_the_kernel_when_supported():
    # auto and numba are the same computation; auto and numpy only agree to round-off
    a = simulate(circle(), t_final=0.5, initial_error=(0, -0.5, 0), engine="auto")
    b = simulate(circle(), t_final=0.5, initial_error=(0, -0.5, 0), engine="numba")
    np.testing.assert_array_equal(a.pose, b.pose)


@pytest.mark.parametrize("kw, match", [
    (dict(engine="fast"), "engine must be one of"),
    (dict(record="everything"), "record must be"),
    (dict(record=("pose", "nope")), "record must be"),
    (dict(record=()), "record must be"),
])
def test_bad_engine_and_record_are_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        simulate(circle(), t_final=0.01, **kw)


def test_closed_forms_reproduce_the_paths():
    # the kernel evaluates the curves from closed_form; the rows must describe the same path
    from formation_lib.sim import engine

    for ref in (circle(radius=[1.0, 2.0], speed=0.3, clockwise=False), line(heading=1.0),
                lemniscate(size=1.5, period=30.0)):
        rows = ref.compiled_form().rows
        assert rows.shape == (ref.n_robots, 14)
        t = 3.7
        state = ref(t)
        # dynamics off: a 0.1 s step is beyond the wheel loop's stable step (issue 10), and
        # only the reference is compared here
        fast = simulate(ref, t_final=t, dt=t / 37, engine="numba", record=("reference_pose",),
                        record_every=37, dynamics=False)
        np.testing.assert_allclose(fast.reference_pose[-1], state.pose, atol=1e-12)
    assert math.isfinite(engine.warm_up()["compile_s"])


def _mixed_batch(n_circles):
    """Curves, every formation reading and a changing formation: all kernel code paths."""
    return StackedReference(
        circle(radius=np.linspace(1.5, 2.5, n_circles)), lemniscate(period=20.0),
        _formation("offset"), _formation("rigid"), _formation("direct"),
        _formation("offset", FormationChange(
            FormationSpec(), FormationSpec.from_degrees([(1.5, 200.0), (1.5, 160.0)]),
            t_start=0.5, duration=1.0)))


def test_threads_and_batch_position_do_not_change_results(rng, monkeypatch):
    from formation_lib.sim import engine

    # the scalar kernel's blocks (tests/test_vkernel.py checks the vectorised one's)
    monkeypatch.setattr(engine, "KERNEL", "scalar")
    ref = _mixed_batch(24)
    e0 = rng.uniform(-0.5, 0.5, (ref.n_robots, 3))
    # 37 robots x 3000 steps: above the threading threshold, so two threads share the blocks
    kw = dict(t_final=3.0, initial_error=e0, record_every=7)
    assert ref.n_robots * 3000 >= engine._MIN_THREADED_WORK
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(engine, "MAX_THREADS", threads)
        runs[threads] = (simulate(ref, engine="numba", **kw),
                         simulate(ref, engine="numba", record="metrics", **kw))
    assert len(engine._robot_blocks(ref.n_robots, 3000)) > 1
    # bit for bit: the same arithmetic per robot whatever thread or block runs it
    for f in (*TRACES, "saturated"):
        np.testing.assert_array_equal(getattr(runs[1][0], f), getattr(runs[2][0], f), f)
    for key in runs[1][1].values:
        np.testing.assert_array_equal(runs[1][1].values[key], runs[2][1].values[key], key)
    # and a robot alone gives exactly its trajectory within the batch
    alone = simulate(circle(radius=ref.references[0].closed_form[1][5, 2]), t_final=3.0,
                     initial_error=e0[5], record_every=7, engine="numba")
    np.testing.assert_array_equal(alone.pose[:, 0], runs[2][0].pose[:, 5])


def test_metrics_shortcuts_give_the_exact_maxima():
    # the metrics skip hypot/atan2 for samples below a bound of the running maximum; the
    # maxima must still be those of the recorded traces exactly: a large heading error
    # (|e_theta| > 1.2 rad, the other branch of the bound), a robot started on its
    # reference (maxima ~0 from the first sample) and an error that grows before it decays
    ref = circle(radius=[2.0, 2.0, 1.5, 2.5])
    e0 = np.array([[0.1, -0.2, 2.5], [0.0, 0.0, 0.0], [0.0, 0.3, -0.2], [-0.4, 0.0, 1.0]])
    kw = dict(t_final=6.0, initial_error=e0, record_every=2)
    full = simulate(ref, engine="numba", **kw)
    fast = simulate(ref, engine="numba", record="metrics", **kw)
    expected = tracking_metrics(full).table()
    assert np.abs(full.posture_error[:, 0, 2]).max() > 1.2
    for name in expected:
        for key, value in expected[name].items():
            # same samples, same hypot/atan2/subtractions, same order of comparisons
            assert fast.table()[name][key] == value, (name, key)
