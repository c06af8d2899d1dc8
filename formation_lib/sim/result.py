"""What a run returns: the recorded trace, the on-the-fly metrics, the divergence error."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["SimulationDiverged", "SimulationResult", "SimulationMetrics"]


# --- what every reported number means (formation_lib.analysis.metrics documents them) ---------

STEADY_FRACTION = 0.2
"""Share of the run's duration, at its end, over which steady values are taken."""

BAND_FRACTION = 0.02
"""Settling band as a fraction of the initial position error (the 2 % criterion)."""

BAND_FLOOR_M = 4e-3
"""Smallest settling band [m]: the paper's steady band for the single robot (Fig. 8)."""

METRIC_KEYS = (
    "initial_position_error_m", "max_position_error_m", "steady_position_error_m",
    "max_orientation_error_rad", "steady_orientation_error_rad", "settling_band_m",
    "settling_time_s", "max_kinematic_velocity_error", "steady_kinematic_velocity_error",
    "max_kinematic_linear_velocity_error_m_s", "steady_kinematic_linear_velocity_error_m_s",
    "max_wheel_speed_rad_s",
)
"""Per-robot metrics, in the order of :class:`SimulationMetrics` and the kernel's accumulators."""


TRACE_FIELDS = ("pose", "reference_pose", "reference_velocity", "posture_error", "command",
                "kinematic_velocity_error", "wheel_reference", "wheel_speed",
                "dynamic_velocity_error", "torque", "saturated")
"""The signals of :class:`~formation_lib.sim.result.SimulationResult` that ``record`` can name."""

class StepTooLarge(ValueError):
    """``dt`` is above the largest stable RK4 step of the closed loop: the run would diverge.

    A ``ValueError`` (the argument ``dt`` is wrong for this loop); studies that scan plants or
    gains treat it like :class:`SimulationDiverged`, since the loop cannot be integrated at that
    step (see :func:`formation_lib.sim.envelope.largest_stable_step`).
    """


class SimulationDiverged(FloatingPointError):
    """The closed-loop state became non-finite or left its physical envelope
    (:mod:`formation_lib.sim.envelope`); the message names time, robot and quantity."""


@dataclass(frozen=True)
class SimulationResult:
    """Recorded closed-loop signals. Index order: ``[time, robot, component]``.

    With ``simulate(..., record=(names...))`` only the named signals are stored; the others are
    ``None``.

    Attributes
    ----------
    names : tuple of str
        Robot names, in the order of the robot axis.
    time : ndarray, shape (N,)
        [s].
    pose : ndarray, shape (N, n, 3)
        Robot poses ``(x [m], y [m], theta [rad])``; theta is continuous (not wrapped).
    reference_pose : ndarray, shape (N, n, 3)
        Reference poses (theta wrapped to (-pi, pi]).
    reference_velocity : ndarray, shape (N, n, 2)
        ``(v_r [m/s], w_r [rad/s])``.
    posture_error : ndarray, shape (N, n, 3)
        ``(e_x [m], e_y [m], e_theta [rad])``, eq. (10).
    command : ndarray, shape (N, n, 2)
        Kinematic controller output ``(v_d [m/s], w_d [rad/s])`` before the wheel-speed limiter.
    kinematic_velocity_error : ndarray, shape (N, n, 2)
        ``(v_r - v_d [m/s], w_r - w_d [rad/s])``: how far the kinematic law departs from the
        reference velocities (the paper's Figs. 6a and 9).
    wheel_reference : ndarray, shape (N, n, 2)
        Limited wheel-speed references ``u_r`` [rad/s], eq. (22).
    wheel_speed : ndarray, shape (N, n, 2)
        Actual wheel speeds ``eta`` [rad/s].
    dynamic_velocity_error : ndarray, shape (N, n, 2)
        ``e_d = u_r - eta`` [rad/s], eq. (23) (the paper's Figs. 6b and 10).
    torque : ndarray, shape (N, n, 2)
        Wheel torques [N m], eq. (24); zeros when ``dynamics=False``.
    saturated : ndarray of bool, shape (N, n)
        True where the wheel-speed limiter was active.
    dynamics : bool
        Whether the dynamic loop was simulated.
    dt : float
        Integration step [s].
    wheel_limit : float
        Wheel-speed limit [rad/s] (``inf`` when unlimited).
    """

    names: tuple[str, ...]
    time: np.ndarray
    pose: np.ndarray
    reference_pose: np.ndarray
    reference_velocity: np.ndarray
    posture_error: np.ndarray
    command: np.ndarray
    kinematic_velocity_error: np.ndarray
    wheel_reference: np.ndarray
    wheel_speed: np.ndarray
    dynamic_velocity_error: np.ndarray
    torque: np.ndarray
    saturated: np.ndarray
    dynamics: bool
    dt: float
    wheel_limit: float

    def index(self, name: str) -> int:
        """Position of robot ``name`` on the robot axis."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no robot named {name!r}; robots are {self.names}") from None

    def robot(self, name: str) -> dict[str, np.ndarray]:
        """All per-robot signals of robot ``name``, each with the robot axis removed."""
        i = self.index(name)
        return {f: getattr(self, f)[:, i] for f in TRACE_FIELDS if getattr(self, f) is not None}

    @property
    def position_error(self) -> np.ndarray:
        """Euclidean position error ``sqrt(e_x^2 + e_y^2)`` [m], shape (N, n)."""
        return np.hypot(self.posture_error[..., 0], self.posture_error[..., 1])


@dataclass(frozen=True)
class SimulationMetrics:
    """Per-robot metrics of a run: from ``simulate(..., record="metrics")`` (without storing the
    trace) or :func:`formation_lib.analysis.metrics.tracking_metrics` of a recorded run.

    The definitions are those of :func:`~formation_lib.analysis.metrics.tracking_metrics`
    (there: any fractions and band; from ``simulate``: the defaults), evaluated on the samples
    a full run with the same ``record_every`` records. ``metrics[key]`` is one metric of every
    robot (an array), ``metrics.robot(name)`` every metric of one robot, ``metrics.table()``
    robot -> metric -> float.

    Attributes
    ----------
    names : tuple of str
        Robot names, in robot order.
    values : dict of str to ndarray, shape (n,)
        One array per key of :func:`~formation_lib.analysis.metrics.tracking_metrics` (units in the
        key).
    final_pose : ndarray, shape (n, 3)
        Pose ``(x [m], y [m], theta [rad])`` at ``t_final``.
    t_final : float
        [s].
    record_every : int
        Sampling of the metrics in steps.
    """

    names: tuple[str, ...]
    values: dict
    final_pose: np.ndarray
    t_final: float
    record_every: int

    def __getitem__(self, key: str) -> np.ndarray:
        """The metric ``key`` of every robot, shape (n,), in robot order.

        A robot's name (the layout ``tracking_metrics`` returned before it returned this class,
        robot -> metric) still gives that robot's ``{metric: value}`` dict, with a
        ``DeprecationWarning`` naming :meth:`robot`.
        """
        if key not in self.values and key in self.names:
            warnings.warn(f"metrics[{key!r}] by robot name is deprecated: use "
                          f"metrics.robot({key!r}) (metrics[key] is one metric of every robot; "
                          "metrics.table() is robot -> metric -> value)",
                          DeprecationWarning, stacklevel=2)
            return self.robot(key)
        try:
            return self.values[key]
        except KeyError:
            raise KeyError(f"metrics[{key!r}]: key must be a metric, one of "
                           f"{tuple(self.values)} (or a robot name, deprecated: use "
                           f".robot(name) for one of {self.names}), got {key!r}") from None

    def index(self, name: str) -> int:
        """Position of robot ``name`` on the robot axis."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"robot must be one of {self.names}, got {name!r}") from None

    def robot(self, name: str) -> dict[str, float]:
        """Every metric of robot ``name``: ``{key: value}``."""
        i = self.index(name)
        return {k: float(v[i]) for k, v in self.values.items()}

    def table(self) -> dict[str, dict[str, float]]:
        """``{robot name: {key: value}}`` (the layout of the metrics JSON and the claims)."""
        return {name: self.robot(name) for name in self.names}


