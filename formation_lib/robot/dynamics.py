"""Lagrange dynamics with centre-of-mass offset ``d``: eqs. (8)-(9), corrected.

``V-bar`` is skew-symmetric, ``[[0, c], [-c, 0]]`` with ``c = R^2/(2L) m_c d theta_dot`` (the print
gives ``+c`` twice and ``R^2/(2L^2)``, see :mod:`formation_lib.robot.params`); derived from the
Lagrangian in ``tests/test_dynamics_derivation.py``.
"""

from __future__ import annotations

import numpy as np

from formation_lib._array import stack_last

__all__ = ["mass_matrix_entries", "coriolis_entry", "mass_matrix", "coriolis_matrix",
           "forward_dynamics", "kinetic_energy"]


from formation_lib.robot.params import RobotParams, coriolis_entry, mass_matrix_entries


def mass_matrix(params: RobotParams) -> np.ndarray:
    """``M-bar`` of eq. (9) [kg m^2], shape (2, 2), constant and symmetric positive definite."""
    p = params
    m11, m12 = mass_matrix_entries(p.R, p.L, p.d, p.m_c, p.m_w, p.I_c, p.I_w, p.I_m)
    return np.array([[m11, m12], [m12, m11]])


def coriolis_matrix(params: RobotParams, theta_dot: np.ndarray) -> np.ndarray:
    """``V-bar`` of eq. (9) corrected [kg m^2/s], shape (..., 2, 2) for ``theta_dot`` (...)."""
    c = coriolis_entry(params.R, params.L, params.d, params.m_c, np.asarray(theta_dot, float))
    zero = np.zeros_like(c)
    return np.stack((np.stack((zero, c), -1), np.stack((-c, zero), -1)), -2)


def forward_dynamics(eta: np.ndarray, tau: np.ndarray, params: RobotParams) -> np.ndarray:
    """Wheel accelerations from eq. (8): ``eta_dot = M-bar^-1 (tau - V-bar(theta_dot) eta)``.

    Parameters
    ----------
    eta : array_like, shape (..., 2)
        Wheel speeds [rad/s].
    tau : array_like, shape (..., 2)
        Wheel torques [N m] (``B-bar`` is the identity).

    Returns
    -------
    ndarray, shape (..., 2)
        Wheel accelerations [rad/s^2].
    """
    eta = np.asarray(eta, dtype=float)
    tau = np.asarray(tau, dtype=float)
    p = params
    m11, m12 = mass_matrix_entries(p.R, p.L, p.d, p.m_c, p.m_w, p.I_c, p.I_w, p.I_m)
    theta_dot = 0.5 * p.R * (eta[..., 0] - eta[..., 1]) / p.L
    c = coriolis_entry(p.R, p.L, p.d, p.m_c, theta_dot)
    rhs_r = tau[..., 0] - c * eta[..., 1]
    rhs_l = tau[..., 1] + c * eta[..., 0]
    det = m11 * m11 - m12 * m12
    return stack_last(((m11 * rhs_r - m12 * rhs_l) / det, (m11 * rhs_l - m12 * rhs_r) / det))


def kinetic_energy(eta: np.ndarray, params: RobotParams) -> np.ndarray:
    """Kinetic energy ``eta^T M-bar eta / 2`` [J], shape (...) for ``eta`` of shape (..., 2)."""
    eta = np.asarray(eta, dtype=float)
    return 0.5 * np.einsum("...i,ij,...j->...", eta, mass_matrix(params), eta)
