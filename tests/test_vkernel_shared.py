"""The vectorised kernel's shortcut for a curve that every lane of a block shares (issue 18):
the curve and its reference part are evaluated once per block instead of once per lane, and
must give the bits the per-lane evaluation gives (the same expression; no FMA contraction)."""

import numpy as np

from formation_lib.reference.curves import circle
from formation_lib.sim import engine
from formation_lib.sim.engine import compiled_module
from formation_lib.sim.simulate import simulate

LANES = compiled_module("_vkernel").LANES


def test_a_shared_curve_gives_the_per_lane_bits(monkeypatch):
    monkeypatch.setattr(engine, "KERNEL", "vector")
    monkeypatch.setattr(engine, "MAX_THREADS", 1)
    e0 = np.random.default_rng(7).uniform(-0.5, 0.5, (LANES, 3))
    radius = np.full(2 * LANES, 2.0)
    radius[-1] = 2.5  # the second block's lanes differ: its curves are evaluated per lane
    ref = circle(radius=radius)
    kw = dict(t_final=0.3, initial_error=np.vstack((e0, e0)), engine="numba")
    run = simulate(ref, **kw)
    # robot r of the shared first block and robot LANES + r of the second: the same circle,
    # the same initial error, the same lane
    same = slice(0, LANES - 1), slice(LANES, 2 * LANES - 1)
    for name in ("pose", "reference_pose", "reference_velocity", "command", "wheel_speed"):
        trace = getattr(run, name)
        np.testing.assert_array_equal(trace[:, same[0]], trace[:, same[1]], name)
    # the odd robot out got its own curve, not lane 0's (1e-12: round-off of x^2 + y^2)
    np.testing.assert_allclose(np.hypot(*run.reference_pose[:, -1, :2].T), 2.5, atol=1e-12)
    metrics = simulate(ref, record="metrics", **kw)
    for key, value in metrics.values.items():
        np.testing.assert_array_equal(value[same[0]], value[same[1]], key)
