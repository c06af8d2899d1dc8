"""The vectorised kernel (:mod:`formation_lib.sim._vkernel`) against the numpy reference.

Every case the vectorised kernel runs is compared with ``engine="numpy"`` on the same inputs,
at the tolerances of ``tests/test_engine.py`` (and for the same reason: the engines differ by
the order of floating-point operations, and here also by a polynomial sine and cosine within
1 ulp of libm's, both round-off amplified by the closed loop). ``engine.KERNEL`` forces the
vectorised path even for batches ``"auto"`` would give to the scalar kernel.
"""

import math

import numpy as np
import pytest
from test_engine import ATOL, ATOL_CHANGE, REFERENCES, TRACES, _assert_same

from formation_lib.analysis.metrics import tracking_metrics
from formation_lib.control.factory import make_controller
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.reference.curves import StackedReference, circle, lemniscate, line
from formation_lib.reference.formation import FormationChange, FormationReference, FormationSpec
from formation_lib.sim import engine  # noqa: I001
from formation_lib.sim.engine import compiled_module
from formation_lib.sim.result import SimulationDiverged
from formation_lib.sim.simulate import simulate

_vkernel = compiled_module("_vkernel")  # numba-cached in the user cache, as the engine does


@pytest.fixture
def vector(monkeypatch):
    monkeypatch.setattr(engine, "KERNEL", "vector")


def _formation(reading, spec=None):
    return FormationReference(circle(), spec, reading=reading)


def _mixed_batch(n_circles):
    """Every group the kernel sorts into: curves, each reading, a changing formation."""
    return StackedReference(
        circle(radius=np.linspace(1.5, 2.5, n_circles)), line(heading=0.3),
        lemniscate(period=20.0), _formation("offset"), _formation("rigid"),
        _formation("direct"),
        _formation("offset", FormationChange(
            FormationSpec(), FormationSpec.from_degrees([(1.5, 200.0), (1.5, 160.0)]),
            t_start=0.5, duration=1.0)))


# --- the polynomial sine and cosine --------------------------------------------------------


def _ulps(got, want):
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_sincos_within_one_ulp_of_numpy():
    # fdlibm's reduction and kernels err by < 1 ulp, and so does glibc's sin/cos (numpy's):
    # two faithful roundings of the same value are the same double or adjacent ones, so they
    # differ by at most 1 ulp. Checked on 2e6 points from 1e-300 to the reduction's limit,
    # with those nearest the multiples of pi/2 (where the reduction cancels most) included.
    rng = np.random.default_rng(3)
    lim = _vkernel.SINCOS_LIMIT
    near = np.round(rng.uniform(-lim, lim, 200_000) * 2 / np.pi) * (np.pi / 2)
    x = np.concatenate([
        rng.uniform(-lim, lim, 1_000_000), rng.uniform(-10.0, 10.0, 500_000),
        np.exp(rng.uniform(math.log(1e-300), math.log(10.0), 100_000)),
        near, np.nextafter(near, np.inf), np.nextafter(near, -np.inf), [0.0, np.pi, -np.pi]])
    s, c = np.empty_like(x), np.empty_like(x)
    _vkernel.compiled()
    _vkernel.sincos_array(x, s, c)
    assert _ulps(s, np.sin(x)).max() <= 1.0
    assert _ulps(c, np.cos(x)).max() <= 1.0
    assert s[-3] == 0.0 and c[-3] == 1.0


def test_sincos_below_one_ulp_of_the_exact_value():
    # against 40-digit values (mpmath): the bound itself, not only agreement with libm
    mpmath = pytest.importorskip("mpmath")
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(-_vkernel.SINCOS_LIMIT, _vkernel.SINCOS_LIMIT, 1500),
                        rng.uniform(-4.0, 4.0, 1500)])
    s, c = np.empty_like(x), np.empty_like(x)
    _vkernel.compiled()
    _vkernel.sincos_array(x, s, c)
    with mpmath.workdps(40):
        es = np.array([float(mpmath.sin(mpmath.mpf(v))) for v in x])
        ec = np.array([float(mpmath.cos(mpmath.mpf(v))) for v in x])
    # the correctly rounded values are within 1/2 ulp; faithful rounding within 1
    assert _ulps(s, es).max() <= 1.0
    assert _ulps(c, ec).max() <= 1.0


# --- the packed path is taken -------------------------------------------------------------


def test_the_kernel_is_compiled_to_packed_instructions():
    info = _vkernel.vector_info()
    if not info["avx2"]:
        pytest.skip(f"CPU {info['cpu']} has no AVX2: no 256-bit packed doubles to look for")
    # the step of 8 robots is ~700 double operations; a scalar build would have none packed
    # (a few packed moves can appear in any code, so ask for hundreds)
    packed = info["kernel_packed_zmm"] + info["kernel_packed_ymm"]
    assert packed > 500, info
    assert info["sincos_packed_zmm"] + info["sincos_packed_ymm"] > 20, info


# --- against the numpy reference ------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_references_match_numpy(name, vector):
    ref = REFERENCES[name]()
    kw = dict(t_final=1.5, initial_error=(0.3, -0.5, 0.4))
    a = simulate(ref, engine="numpy", **kw)
    b = simulate(ref, engine="numba", **kw)
    assert a.saturated.any()
    _assert_same(a, b, atol=ATOL_CHANGE if name == "change" else ATOL)


@pytest.mark.parametrize("dynamics", [True, False])
def test_batch_with_per_robot_circles_and_gains_matches_numpy(dynamics, rng, vector):
    # 45 robots: two full blocks of 16 and a padded one of 13
    n = 45
    ref = circle(radius=rng.uniform(1.0, 3.0, n), speed=rng.uniform(0.2, 0.6, n))
    gains = np.array([2.0, 16.0, 8.0]) * rng.uniform(0.5, 2.0, (n, 3))
    kw = dict(t_final=1.0, initial_error=rng.uniform(-0.5, 0.5, (n, 3)), dynamics=dynamics,
              record_every=3)
    a = simulate(ref, Kanayama(gains), engine="numpy", **kw)
    b = simulate(ref, Kanayama(gains), engine="numba", **kw)
    assert a.saturated.any()
    _assert_same(a, b)


def test_single_robot_and_record_subset_match_numpy(vector):
    kw = dict(t_final=1.0, initial_error=(0.2, -0.4, 0.3), record_every=7)
    ctrl = Kanayama(KanayamaGains(kx=1.0, ky=9.0, ktheta=6.0))
    a = simulate(line(), ctrl, engine="numpy", **kw)
    b = simulate(line(), ctrl, engine="numba", record=("pose", "torque"), **kw)
    assert b.wheel_speed is None and b.command is None
    np.testing.assert_allclose(b.pose, a.pose, rtol=0, atol=ATOL)
    # torques: wheel-speed errors times ~400, the tolerance of test_engine
    np.testing.assert_allclose(b.torque, a.torque, rtol=0, atol=100 * ATOL)


def test_mixed_batch_and_metrics_match(rng, monkeypatch):
    # every group of the kernel (curves, readings, a changing formation) in metrics mode:
    # against the offline definition on the vectorised kernel's own trace (the accumulators),
    # and against the scalar kernel's metrics mode (an independent implementation of them,
    # held to numpy's by test_engine.test_metrics_mode_equals_tracking_metrics; the numpy run
    # of this 18-robot batch cost ~10 s and checked nothing that chain does not)
    ref = _mixed_batch(12)
    e0 = rng.uniform(-0.5, 0.5, (ref.n_robots, 3))
    kw = dict(t_final=4.0, initial_error=e0, record_every=2)
    monkeypatch.setattr(engine, "KERNEL", "scalar")
    slow = simulate(ref, engine="numba", record="metrics", **kw)
    monkeypatch.setattr(engine, "KERNEL", "vector")
    full = simulate(ref, engine="numba", **kw)
    fast = simulate(ref, engine="numba", record="metrics", **kw)
    expected = tracking_metrics(full).table()
    got, ref_table = fast.table(), slow.table()
    assert 0.0 < got["robot0"]["settling_time_s"] < 4.0
    for name in expected:
        for key, value in expected[name].items():
            # the same samples: sqrt(x^2 + y^2) for hypot and a pseudo-angle for |atan2|
            # choose the same maxima; the values differ by the 1-ulp hypot/sqrt difference
            assert got[name][key] == pytest.approx(value, rel=1e-12, abs=1e-15), (name, key)
            # against the scalar kernel: the trajectories' round-off (libm against the
            # polynomial sincos, amplified by the loop), as test_engine's numpy comparison
            assert ref_table[name][key] == pytest.approx(value, rel=1e-6, abs=1e-8), (name, key)
    np.testing.assert_allclose(fast.final_pose, slow.final_pose, atol=ATOL_CHANGE)


def test_vector_and_scalar_kernels_agree(rng, monkeypatch):
    ref = _mixed_batch(20)
    kw = dict(t_final=2.0, initial_error=rng.uniform(-0.5, 0.5, (ref.n_robots, 3)))
    runs = {}
    for kernel in ("scalar", "vector"):
        monkeypatch.setattr(engine, "KERNEL", kernel)
        runs[kernel] = simulate(ref, engine="numba", **kw)
    _assert_same(runs["scalar"], runs["vector"], atol=ATOL_CHANGE)


# --- determinism -----------------------------------------------------------------------------


def test_threads_and_blocks_do_not_change_results(rng, monkeypatch, vector):
    ref = _mixed_batch(90)
    e0 = rng.uniform(-0.5, 0.5, (ref.n_robots, 3))
    kw = dict(t_final=1.5, initial_error=e0, record_every=5)
    assert ref.n_robots * 1500 >= engine._MIN_THREADED_WORK
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(engine, "MAX_THREADS", threads)
        runs[threads] = (simulate(ref, engine="numba", **kw),
                         simulate(ref, engine="numba", record="metrics", **kw))
    for f in (*TRACES, "saturated"):
        np.testing.assert_array_equal(getattr(runs[1][0], f), getattr(runs[2][0], f), f)
    for key in runs[1][1].values:
        np.testing.assert_array_equal(runs[1][1].values[key], runs[2][1].values[key], key)
    # a robot alone (lane 0 of a padded block) is bit-identical to the same robot in lane 5
    alone = simulate(circle(radius=ref.references[0].closed_form[1][5, 2]), **dict(
        kw, initial_error=e0[5]), engine="numba")
    np.testing.assert_array_equal(alone.pose[:, 0], runs[2][0].pose[:, 5])


# --- dispatch and failures ------------------------------------------------------------------


def test_kernel_choice_is_validated_and_explained(monkeypatch):
    p = engine.plan(circle(radius=np.ones(64)), Kanayama(), *_defaults(), 15.0, True)
    assert engine.kernel_choice(p, 1000, 1e-3) == "vector"
    monkeypatch.setenv("FORMATION_LIB_KERNEL", "scalar")
    assert engine.kernel_choice(p, 1000, 1e-3) == "scalar"
    monkeypatch.setenv("FORMATION_LIB_KERNEL", "simd")
    with pytest.raises(ValueError, match="FORMATION_LIB_KERNEL must be one of"):
        engine.kernel_choice(p, 1000, 1e-3)
    monkeypatch.setattr(engine, "KERNEL", "vector")
    # the fuzzy laws run on it (issue 18); the "clip" limiter policy does not
    pdc = engine.plan(circle(radius=np.ones(64)), make_controller("pdc"), *_defaults(), 15.0,
                      True)
    assert engine.kernel_choice(pdc, 1000, 1e-3) == "vector"
    clip = engine.plan(circle(radius=np.ones(64)), Kanayama(), *_defaults(), 15.0, True,
                       "clip")
    with pytest.raises(ValueError, match="engine.KERNEL='vector' cannot run this case: "
                                         "wheel_limit_policy='clip'"):
        engine.kernel_choice(clip, 1000, 1e-3)
    # outside the polynomial's range the references go to the scalar kernel
    far = engine.plan(circle(radius=np.ones(64), phase=2.0e6), Kanayama(), *_defaults(),
                      15.0, True)
    assert "sincos range" in _vkernel.unsupported(far, 1000, 1e-3)
    monkeypatch.setattr(engine, "KERNEL", "auto")
    assert engine.kernel_choice(clip, 1000, 1e-3) == "scalar"
    assert engine.kernel_choice(far, 1000, 1e-3) == "scalar"


def _defaults():
    from formation_lib.control.pid import PidGains
    from formation_lib.robot.params import RobotParams

    return RobotParams(), RobotParams(), PidGains()


def test_divergence_is_reported_like_the_scalar_kernel(monkeypatch):
    # test_engine's case: a 50 ms step outside RK4's stability region for the 10 ms filters,
    # with the pre-run step check bypassed. The scalar kernel stops the robot at the step its
    # wheel speed leaves the envelope; the vector path checks the envelope between chunks, so
    # it stops it at a chunk's end, or as non-finite if it overflowed within the chunk (|R| =
    # 13.7 a step): the same robot either way, never a returned result
    monkeypatch.setattr("formation_lib.sim.spec.largest_stable_step",
                        lambda **kw: (float("inf"), ""))
    ref = circle(radius=[2.0, 2.5], names=("calm", "wild"))
    e0 = np.array([[0.0, 0.0, 0.0], [0.0, -0.5, 0.0]])
    msgs = {}
    for kernel in ("scalar", "vector"):
        monkeypatch.setattr(engine, "KERNEL", kernel)
        with pytest.raises(SimulationDiverged) as err:
            simulate(ref, t_final=30.0, dt=0.05, initial_error=e0, engine="numba")
        msgs[kernel] = str(err.value)
    assert "'wild'" in msgs["vector"] and "'wild'" in msgs["scalar"]
    assert "physical envelope" in msgs["scalar"]
    t = {k: float(m.split("t = ")[1].split(" s")[0]) for k, m in msgs.items()}
    assert t["vector"] >= t["scalar"]


def test_the_vector_path_stops_a_run_past_the_wheel_envelope(monkeypatch):
    # a plant 30 times lighter than its model: its wheel loop is unstable at the default step
    # (the check of the step looks at the model the controller uses only when they agree, so
    # bypass it), and the batch of 16 runs on the vector path
    monkeypatch.setattr("formation_lib.sim.spec.largest_stable_step",
                        lambda **kw: (float("inf"), ""))
    monkeypatch.setattr(engine, "KERNEL", "vector")
    from formation_lib.robot.params import RobotParams

    light = RobotParams(m_c=1.0, m_w=0.033, I_c=0.5, I_w=1.7e-4, I_m=8e-5)
    with pytest.raises(SimulationDiverged, match="robot"):
        simulate(circle(radius=[2.0] * 16), robot=light, model=RobotParams(), t_final=5.0,
                 dt=2e-3, initial_error=(0.0, -0.5, 0.0), engine="numba", record="metrics")


def test_a_heading_outside_the_sincos_range_reruns_on_the_scalar_kernel(monkeypatch):
    # a robot whose heading starts beyond SINCOS_LIMIT: the first step flags it, and the
    # whole case reruns on the scalar kernel, so the result is the scalar kernel's, bit for bit
    n = 20
    pose0 = np.zeros((n, 3))
    pose0[:, 1] = -2.0
    pose0[3, 2] = 2.0 * _vkernel.SINCOS_LIMIT
    kw = dict(t_final=0.2, initial_pose=pose0)
    runs = {}
    for kernel in ("scalar", "vector"):
        monkeypatch.setattr(engine, "KERNEL", kernel)
        runs[kernel] = (simulate(circle(radius=np.full(n, 2.0)), engine="numba", **kw),
                        simulate(circle(radius=np.full(n, 2.0)), engine="numba",
                                 record="metrics", **kw))
    for f in (*TRACES, "saturated"):
        np.testing.assert_array_equal(getattr(runs["vector"][0], f),
                                      getattr(runs["scalar"][0], f), f)
    for key in runs["scalar"][1].values:
        np.testing.assert_array_equal(runs["vector"][1].values[key],
                                      runs["scalar"][1].values[key], key)


def test_progress_chunks_give_the_same_bits(capsys, vector):
    # progress runs the kernel in 10 chunks of steps; each chunk restarts the reference part
    # at i0 dt, the same number the uninterrupted run carries over from (i + 1) dt
    ref = _mixed_batch(10)
    kw = dict(t_final=0.5, initial_error=(0.2, -0.3, 0.1), record_every=3)
    plain = simulate(ref, engine="numba", **kw)
    chunked = simulate(ref, engine="numba", progress=True, **kw)
    assert "vectorised" in capsys.readouterr().err
    for f in (*TRACES, "saturated"):
        np.testing.assert_array_equal(getattr(chunked, f), getattr(plain, f), f)
