"""The sampled wheel loop of the computed-torque PID, eq. (24) under zero-order hold.

With the controller's inertia ``M-bar_model = g M-bar_plant`` (scalar ``g``) the loop of each
wheel is a linear recursion whose spectral radius decides its stability; the robustness study
(:mod:`formation_lib.studies.robustness`) uses it to explain which plants the sampled loop
loses.
"""

from __future__ import annotations

import math

import numpy as np

from formation_lib.checks import POSITIVE, real
from formation_lib.control.pid import PidGains

__all__ = ["wheel_loop_radius", "critical_wheel_loop_gain"]


def _wheel_loop_matrix(period: float, gain: float, pid: PidGains) -> np.ndarray:
    # state (z_k, e_k, f_{k-1}) of one wheel; eta' = gain * u_k between samples
    t_f = pid.derivative_filter + period
    c = np.array([pid.ki, pid.kp + pid.kd / t_f, -pid.kd / t_f])
    a = np.array([[1.0, period, 0.0], [0.0, 1.0, 0.0],
                  [0.0, period / t_f, pid.derivative_filter / t_f]])
    a[1] -= gain * period * c
    return a


def wheel_loop_radius(period: float, *, gain: float = 1.0, pid: PidGains | None = None) -> float:
    """Spectral radius of the sampled wheel loop; below 1 means the loop is stable.

    With the controller's inertia ``M-bar_model = g M-bar_plant`` (scalar ``g``: every mass and
    inertia off by one factor, ``d`` exact) and no Coriolis term (straight driving), computed
    torque under zero-order hold gives each wheel ``eta' = g u_k`` between samples, and the
    discrete PID of :func:`~formation_lib.sim.simulate.simulate` closes the linear recursion on
    ``(int e, e, f_e)`` whose matrix this evaluates. ``tests/test_robustness.py`` checks the
    simulator against this recursion.

    Parameters
    ----------
    period : float
        Control period [s], > 0.
    gain : float
        ``g`` [-], > 0 (1: exact model; ``1 / factor`` for a plant ``factor`` times the model).
    pid : PidGains, optional
        Default :class:`~formation_lib.control.pid.PidGains`.
    """
    period = real("period", period, POSITIVE, "s")
    gain = real("gain", gain, POSITIVE)
    pid = PidGains() if pid is None else pid
    return float(np.max(np.abs(np.linalg.eigvals(_wheel_loop_matrix(period, gain, pid)))))


def critical_wheel_loop_gain(period: float, *, pid: PidGains | None = None,
                             upper: float = 1e3) -> float:
    """Smallest gain ``g`` > 1 at which :func:`wheel_loop_radius` reaches 1 (``inf`` if none
    up to ``upper``), by bisection to 1e-9 relative."""
    if wheel_loop_radius(period, gain=1.0, pid=pid) >= 1.0:
        return 1.0
    lo, hi = 1.0, 2.0
    while wheel_loop_radius(period, gain=hi, pid=pid) < 1.0:
        lo, hi = hi, 2.0 * hi
        if hi > upper:
            return math.inf
    while hi - lo > 1e-9 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if wheel_loop_radius(period, gain=mid, pid=pid) < 1.0 else (lo, mid)
    return hi
