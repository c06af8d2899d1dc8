"""The live explorer's figure (:mod:`formation_lib.studies.explorer_live`): built once, its
artists' data replaced on every slider change, rendered to PNG for an ``ipywidgets.Image``.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from formation_lib.viz import plotting

__all__ = ["ExploreCanvas", "break_wraps"]


def break_wraps(angle: np.ndarray) -> np.ndarray:
    """``angle`` [rad] as float with NaN inserted where it wraps by more than pi between two
    samples, so a line plot shows a gap instead of a vertical line from +pi to -pi."""
    a = np.asarray(angle, dtype=float).copy()
    jumps = np.flatnonzero(np.abs(np.diff(a)) > math.pi)
    return np.insert(a, jumps + 1, np.nan)


def _time_with_gaps(t: np.ndarray, angle: np.ndarray) -> np.ndarray:
    jumps = np.flatnonzero(np.abs(np.diff(angle)) > math.pi)
    return np.insert(np.asarray(t, dtype=float), jumps + 1, np.nan)


class ExploreCanvas:
    """Path beside the three posture errors of one robot, for runs of ``t_final`` [s].

    Attributes ``figure``, ``ax_path`` and ``ax_err`` (three Axes) are the figure's.
    """

    def __init__(self, t_final: float, *, dpi: int = 90) -> None:
        plotting.use_paper_style()
        # a Figure outside pyplot: the inline backend does not show or keep it
        self.figure = Figure(figsize=(7.0, 3.2), dpi=dpi, layout="constrained")
        FigureCanvasAgg(self.figure)
        grid = self.figure.add_gridspec(3, 2)
        self.ax_path = self.figure.add_subplot(grid[:, 0])
        first = self.figure.add_subplot(grid[0, 1])
        self.ax_err = [first] + [self.figure.add_subplot(grid[k, 1], sharex=first)
                                 for k in (1, 2)]
        # fewer tick labels: text layout is most of a redraw's cost (profiled)
        for ax in self.ax_err:
            ax.yaxis.set_major_locator(MaxNLocator(3))
        for ax in self.ax_err[:2]:
            ax.tick_params(labelbottom=False)
        (self._ref,) = self.ax_path.plot([], [], "--", color="0.5", lw=0.8, label="reference")
        (self._path,) = self.ax_path.plot([], [], "-", color="C0", label="robot")
        (self._start,) = self.ax_path.plot([], [], "o", color="C0", ms=3)
        self.ax_path.set_aspect("equal", adjustable="datalim")
        self.ax_path.set_xlabel("x [m]")
        self.ax_path.set_ylabel("y [m]")
        self.ax_path.legend(loc="upper right", fontsize=6)
        labels = ("$e_x$ [m]", "$e_y$ [m]", r"$e_\theta$ [rad]")
        self._err = []
        for k, (ax, label) in enumerate(zip(self.ax_err, labels, strict=True)):
            (line,) = ax.plot([], [], color=f"C{k}")
            ax.set_ylabel(label)
            ax.set_xlim(0.0, t_final)
            self._err.append(line)
        self.ax_err[-1].set_xlabel("time [s]")
        self._note = self.ax_path.text(0.02, 0.02, "", color="tab:red", fontsize=6,
                                       transform=self.ax_path.transAxes, va="bottom")

    def show_run(self, result, *, title: str, note: str) -> None:
        """Put robot 0 of ``result`` in the artists, with ``title`` and the red ``note``."""
        ref, pose = result.reference_pose[:, 0], result.pose[:, 0]
        self._ref.set_data(ref[:, 0], ref[:, 1])
        self._path.set_data(pose[:, 0], pose[:, 1])
        self._start.set_data([pose[0, 0]], [pose[0, 1]])
        self.ax_path.set_title(title)
        err = result.posture_error[:, 0]
        for k, (ax, line) in enumerate(zip(self.ax_err, self._err, strict=True)):
            if k == 2:  # heading: a gap at the +-pi wrap, not a vertical line
                line.set_data(_time_with_gaps(result.time, err[:, 2]), break_wraps(err[:, 2]))
            else:
                line.set_data(result.time, err[:, k])
            ax.relim()
            ax.autoscale_view(scalex=False)
        self.ax_path.relim()
        self.ax_path.autoscale_view()
        self._note.set_text(note)

    def png(self) -> bytes:
        """The figure as PNG bytes.

        The first render lays the figure out (constrained layout); later ones keep that layout,
        which halves a redraw (the layout solver is most of a draw), and encode the canvas
        buffer directly with light compression (same bytes for the same figure).
        """
        from PIL import Image  # only the widget needs Pillow

        canvas = self.figure.canvas
        canvas.draw()
        if self.figure.get_layout_engine() is not None:
            self.figure.set_layout_engine("none")
        width, height = canvas.get_width_height()
        buf = io.BytesIO()
        Image.frombuffer("RGBA", (width, height), canvas.buffer_rgba()).save(
            buf, format="png", compress_level=1)
        return buf.getvalue()
