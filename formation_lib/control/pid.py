"""The dynamic controller: computed-torque PID with feed-forward, eq. (24).

See :mod:`formation_lib.control.kanayama` for why both derivatives are dirty derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_lib._array import stack_last
from formation_lib.checks import check_fields, quantity
from formation_lib.robot.dynamics import coriolis_entry, mass_matrix_entries
from formation_lib.robot.params import RobotParams

__all__ = ["PidGains", "computed_torque"]


@dataclass(frozen=True, kw_only=True)
class PidGains:
    """Gains of the dynamic controller, eq. (24), identical for both wheels.

    With an exact model and ignoring the derivative filters, the wheel-speed error obeys
    ``(1 + K_d) z'' + K_p z' + K_i z = 0`` with ``z = int e`` (for ``K_r = 1``, where full
    feed-forward makes the transfer from ``u_r`` to ``eta`` exactly one). The defaults place a
    double pole at -20 rad/s (critical damping), ten times faster than the kinematic loop's
    2 rad/s, so the kinematic design sees a near-ideal velocity actuator. A mismatch ``e0``
    between wheel speed and reference then decays as ``e0 (1 - 20 t) exp(-20 t)``: it overshoots
    by at most ``exp(-2) e0``, about 13.5 % (``tests/test_simulate.py`` checks this response
    against the exact solution of the linear wheel loop).

    Attributes
    ----------
    kr : float
        Feed-forward gain on the reference wheel acceleration [-] (1 = full feed-forward).
    kp : float
        Proportional gain [1/s].
    ki : float
        Integral gain [1/s^2].
    kd : float
        Derivative gain [-].
    derivative_filter : float
        Time constant of the dirty derivative of the error [s].
    reference_filter : float
        Time constant of the dirty derivative of the wheel-speed reference [s].
    """

    kr: float = quantity(1.0, "-", ge=0.0)
    kp: float = quantity(42.0, "1/s", ge=0.0)
    ki: float = quantity(420.0, "1/s^2", ge=0.0)
    kd: float = quantity(0.05, "-", ge=0.0)
    derivative_filter: float = quantity(0.01, "s", gt=0.0)
    reference_filter: float = quantity(0.01, "s", gt=0.0)

    def __post_init__(self) -> None:
        check_fields(self)


def computed_torque(eta: np.ndarray, error: np.ndarray, error_rate: np.ndarray,
                    error_integral: np.ndarray, reference_rate: np.ndarray,
                    gains: PidGains, model: RobotParams) -> np.ndarray:
    """Wheel torques of eq. (24): ``tau = B-bar^-1 (M-bar u_dyn + V-bar eta)``, ``B-bar = I``.

    Parameters
    ----------
    eta : ndarray, shape (n, 2)
        Measured wheel speeds [rad/s].
    error, error_rate, error_integral : ndarray, shape (n, 2)
        Wheel-speed error ``u_r - eta`` [rad/s] (eq. 23), its rate estimate [rad/s^2] and its
        integral [rad].
    reference_rate : ndarray, shape (n, 2)
        Estimate of the reference wheel acceleration ``u_r'`` [rad/s^2].
    gains : PidGains
    model : RobotParams
        The controller's model of the robot (``M-bar``, ``V-bar``); equal to the plant's unless
        a robustness study sets them apart.

    Returns
    -------
    ndarray, shape (n, 2)
        ``[tau_R, tau_L]`` [N m].
    """
    u = (gains.kr * reference_rate + gains.kp * error + gains.kd * error_rate
         + gains.ki * error_integral)
    p = model
    m11, m12 = mass_matrix_entries(p.R, p.L, p.d, p.m_c, p.m_w, p.I_c, p.I_w, p.I_m)
    c = coriolis_entry(p.R, p.L, p.d, p.m_c, 0.5 * p.R * (eta[:, 0] - eta[:, 1]) / p.L)
    tau_r = m11 * u[:, 0] + m12 * u[:, 1] + c * eta[:, 1]
    tau_l = m12 * u[:, 0] + m11 * u[:, 1] - c * eta[:, 0]
    return stack_last((tau_r, tau_l))
