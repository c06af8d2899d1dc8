"""A user law (``custom_law``) under sampled-data control and wheel-speed noise on the compiled
scalar kernel: the law is called at the sampling instants with their time, as on the numpy loop.

Runs are 0.5 s at 1 ms on one robot (the scalar kernel's sampled entry)."""

from __future__ import annotations

import numpy as np
import pytest
from test_compiled_sampled import ATOL, ATOL_TORQUE  # compiled vs numpy: the same bounds
from test_custom import TOL, TOL_TORQUE, kanayama_law, kanayama_law4  # shared compiled copies

import formation_lib as fl

pytest.importorskip("numba")

GAINS = (2.0, 16.0, 8.0)
KW = dict(t_final=0.5, dt=1e-3, initial_error=(0.1, -0.2, 0.3), control_period=5e-3,
          wheel_speed_noise=0.1, seed=3)
TRACES = ("pose", "command", "wheel_speed", "torque")


def _close(a, b, tol, tol_torque):
    for field in TRACES:
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=0,
                                   atol=tol_torque if field == "torque" else tol, err_msg=field)


def test_a_user_kanayama_sampled_and_noisy_equals_the_builtin_and_the_numpy_loop():
    builtin = fl.simulate(fl.circle(), fl.Kanayama(np.array(GAINS)), engine="numba", **KW)
    law = fl.custom_law(kanayama_law, GAINS)
    user = fl.simulate(fl.circle(), law, engine="numba", **KW)
    # test_custom.TOL's reason: the user law's cos/sin of e_theta against the built-in's
    # addition formulas, 1-2 ulp a sample
    _close(builtin, user, TOL, TOL_TORQUE)
    # test_compiled_sampled.ATOL's reason: re-association and the noise's libm, amplified
    _close(fl.simulate(fl.circle(), law, engine="numpy", **KW), user, ATOL, ATOL_TORQUE)
    assert np.max(np.abs(user.pose[-1] - user.pose[0])) > 0.1  # the robot moved


def test_the_sampled_law_reads_the_sampling_instant():
    # a law with a time-varying part (kanayama_law4's params[3] * t): held between samples, so
    # the compiled loop must pass t_k as the numpy loop does (a zero time moves the pose 1e-3)
    law = fl.custom_law(kanayama_law4, GAINS + (0.2,))
    compiled = fl.simulate(fl.circle(), law, engine="numba", **KW)
    numpy_loop = fl.simulate(fl.circle(), law, engine="numpy", **KW)
    _close(numpy_loop, compiled, ATOL, ATOL_TORQUE)
    still = fl.simulate(fl.circle(), fl.custom_law(kanayama_law4, GAINS + (0.0,)),
                        engine="numba", **KW)
    assert np.max(np.abs(compiled.pose - still.pose)) > 1e-3
