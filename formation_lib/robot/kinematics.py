"""Kinematics of the differential drive: eq. (5) (corrected) and eq. (22), the wheel-speed limiter.

Conventions: see :mod:`formation_lib.robot.params`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formation_lib._array import stack_last

__all__ = ["wheel_speeds", "body_velocity", "unicycle_kinematics", "saturate_wheel_speeds",
           "WHEEL_LIMIT_POLICIES"]


if TYPE_CHECKING:  # annotations only: params imports dynamics for its singularity check
    from formation_lib.robot.params import RobotParams


def wheel_speeds(v: np.ndarray, w: np.ndarray, params: RobotParams) -> np.ndarray:
    """Wheel angular speeds from body velocities, eq. (22) with ``b = L``.

    Parameters
    ----------
    v, w : array_like, shape (...)
        Linear speed of the axle midpoint [m/s] and turn rate [rad/s].

    Returns
    -------
    ndarray, shape (..., 2)
        ``[phi_dot_R, phi_dot_L]`` [rad/s].
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    return stack_last(((v + params.L * w) / params.R, (v - params.L * w) / params.R))


def body_velocity(eta: np.ndarray, params: RobotParams) -> np.ndarray:
    """Linear and angular velocity from wheel speeds, eq. (5) corrected (inverse of eq. 22).

    Parameters
    ----------
    eta : array_like, shape (..., 2)
        ``[phi_dot_R, phi_dot_L]`` [rad/s].

    Returns
    -------
    ndarray, shape (..., 2)
        ``(v, w)``: ``v = R (phi_dot_R + phi_dot_L) / 2`` [m/s] and
        ``w = R (phi_dot_R - phi_dot_L) / (2 L)`` [rad/s], the layout of :func:`wheel_speeds`'s
        input and output (``v, w = body_velocity(eta, p).T`` for one robot axis, or index the last
        axis).
    """
    eta = np.asarray(eta, dtype=float)
    right, left = eta[..., 0], eta[..., 1]
    return stack_last((0.5 * params.R * (right + left), 0.5 * params.R * (right - left) / params.L))


def unicycle_kinematics(pose: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Pose rate of the axle midpoint, eq. (5): ``(v cos theta, v sin theta, w)``.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``(x [m], y [m], theta [rad])``.
    v, w : array_like, shape (...)
        [m/s], [rad/s].

    Returns
    -------
    ndarray, shape (..., 3)
    """
    pose = np.asarray(pose, dtype=float)
    theta = pose[..., 2]
    return stack_last((v * np.cos(theta), v * np.sin(theta), np.broadcast_to(w, theta.shape)))


WHEEL_LIMIT_POLICIES = ("scale", "clip")
"""How the wheel-speed limiter acts: both wheels scaled by one factor (keeps the turning radius),
or each wheel clipped on its own (see :func:`saturate_wheel_speeds`)."""


def saturate_wheel_speeds(eta: np.ndarray, limit: float, policy: str = "scale"
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Limit wheel-speed references to ``|phi_dot| <= limit``.

    ``policy="scale"`` (default): when a wheel would exceed the limit both wheels are scaled by
    the same factor ``limit / max(|phi_dot_R|, |phi_dot_L|)``. The ratio ``v / w`` (the path's
    curvature) is then unchanged and only the speed along the path drops, which is what a
    follower needs to stay on the geometry of its reference. ``policy="clip"``: each wheel is
    clipped to ``[-limit, limit]`` on its own, which bends the commanded path (one reading of
    the paper's "limitation"; see :data:`WHEEL_LIMIT_POLICIES`).

    Parameters
    ----------
    eta : array_like, shape (..., 2)
        Wheel-speed references [rad/s].
    limit : float
        Wheel-speed limit [rad/s], > 0 (the paper uses 15 rad/s).
    policy : {"scale", "clip"}
        Both wheels scaled together, or each wheel clipped.

    Returns
    -------
    eta_sat : ndarray, shape (..., 2)
    saturated : ndarray of bool, shape (...)
        True where the limiter acted (a wheel reference was above the limit).
    """
    if policy not in WHEEL_LIMIT_POLICIES:
        raise ValueError(f"wheel_limit_policy must be one of {WHEEL_LIMIT_POLICIES}, got "
                         f"{policy!r}")
    eta = np.asarray(eta, dtype=float)
    peak = np.max(np.abs(eta), axis=-1)
    saturated = peak > limit
    if policy == "clip":
        return np.clip(eta, -limit, limit), saturated
    scale = np.where(saturated, limit / np.where(saturated, peak, 1.0), 1.0)
    return eta * scale[..., None], saturated
