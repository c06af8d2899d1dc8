"""Per-robot metrics accumulated sample by sample, for ``simulate(..., record="metrics")``.

The numpy simulator's counterpart of the compiled kernel's accumulator
(:func:`formation_lib.sim._kernel.accumulate`): the same definitions as
:func:`formation_lib.analysis.metrics.tracking_metrics` (constants in
:mod:`formation_lib.sim.result`), evaluated on the samples a full run with the same
``record_every`` would record, in memory that does not grow with the run's length.
"""

from __future__ import annotations

import numpy as np

from formation_lib.sim.result import METRIC_KEYS, SimulationMetrics

__all__ = ["MetricStream", "SampleClock"]


class MetricStream:
    """Running maxima, steady maxima and the last sample outside the settling band.

    Parameters
    ----------
    n : int
        Robots.
    j_steady : int
        First sample index of the steady window (the last ``STEADY_FRACTION`` of the run).
    band_fraction, band_floor : float
        Settling band ``max(band_fraction |p_e(0)|, band_floor)`` [m].
    """

    def __init__(self, n: int, *, j_steady: int, band_fraction: float, band_floor: float):
        self.j_steady = int(j_steady)
        self.frac, self.floor = float(band_fraction), float(band_floor)
        self.acc = np.zeros((n, len(METRIC_KEYS)))
        self.acc[:, 6] = -1.0

    def update(self, j: int, *, error: np.ndarray, reference_velocity: np.ndarray,
               command: np.ndarray, wheel_speed: np.ndarray) -> None:
        """Add sample ``j`` (errors (n, 3), velocities (n, 2), wheel speeds (n, 2))."""
        acc = self.acc
        pos = np.hypot(error[:, 0], error[:, 1])
        ori = np.abs(error[:, 2])
        kin = np.abs(reference_velocity - command)  # (v, w) columns
        eta = np.max(np.abs(wheel_speed), axis=1)
        if j == 0:
            acc[:, 0] = pos
            acc[:, 5] = np.maximum(self.frac * pos, self.floor)
        for col, value in ((1, pos), (3, ori), (7, kin[:, 1]), (9, kin[:, 0]), (11, eta)):
            np.maximum(acc[:, col], value, out=acc[:, col])
        if j >= self.j_steady:
            for col, value in ((2, pos), (4, ori), (8, kin[:, 1]), (10, kin[:, 0])):
                np.maximum(acc[:, col], value, out=acc[:, col])
        acc[pos > acc[:, 5], 6] = j

    def result(self, names, *, sample_times, final_pose: np.ndarray,
               t_final: float, record_every: int) -> SimulationMetrics:
        """The metrics of the samples seen, as the compiled engine returns them.

        ``sample_times``: the sample times (array), or a :class:`SampleClock`.
        """
        acc = self.acc
        last_out = acc[:, 6].astype(np.int64)
        if isinstance(sample_times, SampleClock):
            settle = sample_times.time(last_out + 1)
        else:
            settle = np.append(sample_times, np.inf)[last_out + 1]
        values = {k: acc[:, c].copy() for c, k in enumerate(METRIC_KEYS)}
        values["settling_time_s"] = settle
        return SimulationMetrics(names=tuple(names), values=values, final_pose=final_pose,
                                 t_final=float(t_final), record_every=int(record_every))


class SampleClock:
    """The recorded sample times ``t_j = (j record_every) dt``, j < n_rec, without an array.

    ``record="metrics"`` must not allocate anything of the run's length, yet needs
    the first sample of the steady window and the time of a sample index; both follow from the
    same float expression as ``(np.arange(n_rec) * record_every) * dt``, so they are bit-equal
    to what a recorded trace holds.
    """

    def __init__(self, n_rec: int, record_every: int, dt: float) -> None:
        self.n_rec, self.every, self.dt = int(n_rec), int(record_every), float(dt)

    def time(self, j):
        """Time [s] of sample ``j`` (int or integer array); ``inf`` for ``j = n_rec``."""
        j = np.asarray(j, dtype=np.int64)
        t = (j * self.every).astype(float) * self.dt
        return np.where(j >= self.n_rec, np.inf, t)

    def first_at_or_after(self, start: float) -> int:
        """Smallest j with ``t_j >= start`` (``np.argmax(times >= start)``: 0 if none)."""
        step = self.every * self.dt
        j = min(max(int(start // step) if step > 0 else 0, 0), self.n_rec - 1)
        while j < self.n_rec - 1 and float(j * self.every) * self.dt < start:
            j += 1
        while j > 0 and float((j - 1) * self.every) * self.dt >= start:
            j -= 1
        return j if float(j * self.every) * self.dt >= start else 0

    def steady_start(self, steady_fraction: float) -> int:
        """First sample of the last ``steady_fraction`` of the sampled span."""
        last = float((self.n_rec - 1) * self.every) * self.dt
        return self.first_at_or_after(last - steady_fraction * (last - 0.0))
