"""What a sweep computes from each chunk's simulation: the :class:`Measure` protocol and the
default :class:`TrackingMetrics`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

__all__ = ["Measure", "TrackingMetrics"]


class Measure(Protocol):
    """What a sweep computes from each chunk's simulation.

    A measure is a picklable object (a frozen dataclass at module level, so that its ``repr``
    identifies it in the store's fingerprint) with

    * ``record``: what :func:`~formation_lib.sim.simulate.simulate` records
      (``"metrics"`` or a tuple of trace names);
    * ``columns``: the names of the values it returns;
    * ``__call__(result, params) -> {column: ndarray (n,)}``: one value per point of the chunk
      (with the default scenario builder a point is one robot); ``params`` maps every
      parameter name to its array of shape (n,) for the chunk's points; ``result`` is the
      chunk's simulation, or the list of them when the builder makes several calls.
    """

    record: ClassVar[str | tuple[str, ...]]
    columns: ClassVar[tuple[str, ...]]

    def __call__(self, result, params: Mapping[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        ...


@dataclass(frozen=True)
class TrackingMetrics:
    """The default measure: :func:`formation_lib.analysis.metrics.tracking_metrics` of every point.

    Columns: the twelve keys of :data:`formation_lib.sim.engine.METRIC_KEYS` (units in the names;
    ``settling_time_s`` is ``inf`` when the run ends outside its band) and the final pose
    ``final_x_m``, ``final_y_m``, ``final_theta_rad``; computed by the engine from
    ``record="metrics"`` on the samples every ``record_every`` steps.
    """

    record: ClassVar[str] = "metrics"
    columns: ClassVar[tuple[str, ...]] = (
        "initial_position_error_m", "max_position_error_m", "steady_position_error_m",
        "max_orientation_error_rad", "steady_orientation_error_rad", "settling_band_m",
        "settling_time_s", "max_kinematic_velocity_error", "steady_kinematic_velocity_error",
        "max_kinematic_linear_velocity_error_m_s", "steady_kinematic_linear_velocity_error_m_s",
        "max_wheel_speed_rad_s", "final_x_m", "final_y_m", "final_theta_rad")

    def __call__(self, result, params):
        out = {k: np.asarray(result.values[k], dtype=float) for k in self.columns[:12]}
        out.update(zip(self.columns[12:], result.final_pose.T.copy(), strict=True))
        return out
