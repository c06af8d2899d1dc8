"""Animated GIFs of any closed-loop run, written with matplotlib's Pillow writer.

:func:`write_gif` draws every robot of a :class:`~formation_lib.sim.result.SimulationResult`
with its chassis and wheels (the outline of :func:`formation_lib.viz.plotting.draw_robot`), a faint
dashed *ghost* of the same outline at its reference pose, its trail so far, and each
reference's whole path. Artists are created once and updated frame by frame (no re-plotting),
on an Agg canvas of fixed size and fixed axis limits, so the same result gives the same pixels.
What does not move (axes, ticks, grid, the reference paths) is drawn once; each frame restores
that background and draws only the moving artists and the title (and the legend when something
comes near it), which sit above everything static (their z-orders), so a frame has the pixels
of a full redraw of the figure (``tests/test_animation.py`` compares the two). A 90-frame GIF of
a 5-robot run: 5.5 s of CPU with a full redraw per frame, 2.3 s so (1 s of it Pillow's
quantisation). The frames are saved with Pillow as matplotlib's ``PillowWriter`` saves them. No
external binary (ffmpeg, ImageMagick) is needed.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from PIL import Image

from formation_lib._array import publish_mode
from formation_lib.reference.shapes import footprint_radius
from formation_lib.robot.params import RobotParams
from formation_lib.sim.result import SimulationResult

__all__ = ["robot_outline", "frame_indices", "write_gif"]

_COLORS = ("#1f4e9c", "#c23b22", "#2a8a3e", "#8e44ad", "#d68910", "#117a8b", "#555555")

# z-orders of the moving artists: above the static ones (grid and ticks 1.5, reference paths 2,
# spines 2.5), below the title (3) and the legend (5), bodies below wheels and trails; so
# drawing them last over the static background is what a full redraw draws
_Z_BODY, _Z_LINE = 2.6, 2.7


def robot_outline(pose: Sequence[float], params: RobotParams | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Chassis triangle and wheel segments of a robot, as :func:`plotting.draw_robot` draws them.

    Parameters
    ----------
    pose : (3,)
        ``(x [m], y [m], theta [rad])`` of the axle midpoint.
    params : RobotParams, optional
        Sizes (default Fukao's robot).

    Returns
    -------
    body : ndarray, shape (3, 2)
        Chassis corners [m]: the nose at ``d + R`` ahead, the rear corners at ``0.8 L`` across.
    wheels : ndarray, shape (2, 2, 2)
        ``[side, end, xy]`` [m]: left then right wheel, each from ``+R`` to ``-R`` along the
        heading at ``+-L`` across.
    """
    p = RobotParams() if params is None else params
    x, y, th = (float(v) for v in pose)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    body = np.array([[p.d + p.R, 0.0], [-0.5 * p.R, 0.8 * p.L], [-0.5 * p.R, -0.8 * p.L]])
    wheels = np.array([[[p.R, side * p.L], [-p.R, side * p.L]] for side in (1.0, -1.0)])
    return body @ rot.T + (x, y), wheels @ rot.T + (x, y)


def frame_indices(n_samples: int, n_frames: int) -> np.ndarray:
    """Recorded-sample index of each frame: ``n_frames`` evenly spaced over the run.

    The first frame shows the first sample and the last frame the last one; with more frames
    than samples some samples are shown twice (the GIF keeps real time).
    """
    if n_samples < 1:
        raise ValueError(f"the result must hold at least one sample, got {n_samples}")
    return np.rint(np.linspace(0, n_samples - 1, n_frames)).astype(int)


def _wheel_xy(wheels: np.ndarray) -> np.ndarray:
    # both wheels in one Line2D, separated by a NaN row (one artist instead of two)
    return np.concatenate((wheels[0], [[np.nan, np.nan]], wheels[1]))


def write_gif(result: SimulationResult, path: str | os.PathLike, *, fps: float = 15.0,
              duration: float = 4.0, params: RobotParams | None = None,
              robots: Sequence[str] | None = None, trail: float | None = None,
              ghosts: bool = True, title: str | None = None, size_in: float = 4.0,
              dpi: int = 80, margin: float = 1.0) -> Path:
    """Write an animated GIF of a run: robot bodies and wheels, reference ghosts, trails.

    Parameters
    ----------
    result : SimulationResult
        Any run with ``pose`` and ``reference_pose`` recorded.
    path : path-like
        Output file; its name must end in ``.gif``. Written atomically (temporary file, then
        renamed), so an interrupted call leaves no partial GIF.
    fps : float, > 0
        Frames per second of the GIF (the format stores whole centiseconds per frame).
    duration : float, > 0
        Length of the GIF [s]; ``round(fps * duration)`` frames (at least 1), evenly spread over
        the run's time (:func:`frame_indices`).
    params : RobotParams, optional
        Body sizes (default Fukao's robot).
    robots : sequence of str, optional
        Robots to draw (default all).
    trail : float or None
        Length of each trail [s]; None (default) keeps the whole path so far.
    ghosts : bool
        Draw each reference pose's outline, faint and dashed.
    title : str, optional
        Prefix of the per-frame title (the simulated time is appended).
    size_in : float, > 0
        Width and height of the square figure [in].
    dpi : int, > 0
        Pixels per inch: the GIF is ``round(size_in * dpi)`` pixels square.
    margin : float, >= 0
        Space [m] around everything drawn.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        On a bad argument (named), or a result without poses or reference poses.
    """
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {str(path)!r}")
    for name, value in (("fps", fps), ("duration", duration), ("size_in", size_in)):
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if isinstance(dpi, bool) or not isinstance(dpi, int | np.integer) or dpi < 1:
        raise ValueError(f"dpi must be an integer >= 1, got {dpi!r}")
    if trail is not None and (not isinstance(trail, int | float) or not trail > 0):
        raise ValueError(f"trail must be None or a number > 0 s, got {trail!r}")
    if not isinstance(margin, int | float) or not margin >= 0:
        raise ValueError(f"margin must be a number >= 0 m, got {margin!r}")
    if result.pose is None or result.reference_pose is None:
        raise ValueError("result must record 'pose' and 'reference_pose' (simulate(..., "
                         "record='all') or a record list holding both)")
    names = list(result.names if robots is None else robots)
    frames = frame_indices(len(result.time), max(1, int(round(fps * duration))))

    canvas, moving, update = _scene(result, names, frames, params=params, trail=trail,
                                    ghosts=ghosts, title=title, size_in=size_in, dpi=dpi,
                                    margin=margin)
    images = _frames(canvas, moving, update, len(frames))

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".gif", dir=path.parent)
    os.close(fd)
    try:
        # as matplotlib's PillowWriter.finish: whole milliseconds per frame, looping
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)
        publish_mode(tmp)  # mkstemp makes files private
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _scene(result: SimulationResult, names: Sequence[str], frames: np.ndarray, *,
           params: RobotParams | None, trail: float | None, ghosts: bool, title: str | None,
           size_in: float, dpi: int, margin: float):
    """The figure of :func:`write_gif` (its canvas), its moving artists, and ``update(j)``,
    which sets them to frame ``j`` (the recorded sample ``frames[j]``)."""
    idx = [result.index(name) for name in names]
    time = result.time
    pose = result.pose[:, idx]
    ref = result.reference_pose[:, idx]

    reach = footprint_radius(params) + margin
    xy = np.concatenate((pose[..., :2].reshape(-1, 2), ref[..., :2].reshape(-1, 2)))
    lo, hi = xy.min(axis=0) - reach, xy.max(axis=0) + reach
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))

    fig = Figure(figsize=(size_in, size_in), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.12, 0.1, 0.84, 0.82))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)
    heading = ax.set_title("", fontsize=8)

    artists = []
    for k, name in enumerate(names):
        c = _COLORS[k % len(_COLORS)]
        ax.plot(ref[:, k, 0], ref[:, k, 1], "--", color=c, lw=0.6, alpha=0.35)
        ghost = Polygon(np.zeros((3, 2)), closed=True, fill=False, ec=c, lw=0.8, ls="--",
                        alpha=0.7, visible=ghosts, zorder=_Z_BODY)
        body = Polygon(np.zeros((3, 2)), closed=True, fill=True, fc=c, ec=c, lw=0.8,
                       alpha=0.35, zorder=_Z_BODY)
        ax.add_patch(ghost)
        ax.add_patch(body)
        (wheels,) = ax.plot([], [], color=c, lw=2.0, solid_capstyle="butt", zorder=_Z_LINE)
        (path_line,) = ax.plot([], [], "-", color=c, lw=0.9, label=name, zorder=_Z_LINE)
        artists.append((ghost, body, wheels, path_line))
    moving = [a for group in artists for a in group] + [heading]
    if len(names) <= 8:  # redrawn with every frame: a trail may pass under it
        moving.append(ax.legend(loc="upper right", fontsize=6, title="dashed: reference",
                                title_fontsize=6))

    def update(j: int) -> None:
        i = frames[j]
        first = 0 if trail is None else int(np.searchsorted(time, time[i] - trail))
        for k, (ghost, body, wheels, path_line) in enumerate(artists):
            b, w = robot_outline(pose[i, k], params)
            body.set_xy(b)
            wheels.set_data(*_wheel_xy(w).T)
            if ghosts:
                ghost.set_xy(robot_outline(ref[i, k], params)[0])
            path_line.set_data(pose[first:i + 1, k, 0], pose[first:i + 1, k, 1])
        heading.set_text(f"{title + ': ' if title else ''}t = {time[i]:.2f} s")

    return canvas, moving, update


def _near(artist, box, renderer) -> bool:
    """Whether a visible ``artist`` may put a pixel into the display box ``box``: a line or
    patch by its vertices' bounding box, then a trail by its segments (its bounding box soon
    covers the plot); a text by its extent."""
    if not artist.get_visible():
        return False
    if not isinstance(artist, Line2D | Patch):
        return artist.get_window_extent(renderer).overlaps(box)
    path = artist.get_transform().transform_path(artist.get_path())
    xy = path.vertices[np.isfinite(path.vertices).all(axis=1)]
    if not len(xy):
        return False
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    if x1 < box.x0 or x0 > box.x1 or y1 < box.y0 or y0 > box.y1:
        return False
    if isinstance(artist, Line2D) and len(xy) == len(path.vertices) > 1:
        return path.intersects_bbox(box, filled=False)
    return True


def _frames(canvas: FigureCanvasAgg, moving: Sequence, update, n_frames: int, *,
            blit: bool = True) -> list[Image.Image]:
    """The ``n_frames`` images of a scene (:func:`_scene`), as ``PillowWriter.grab_frame``
    makes them (RGB when opaque).

    ``blit``: draw the static background once and, per frame, restore it and draw the moving
    artists in matplotlib's order (z-order, then insertion); else redraw the whole figure per
    frame (the reference the tests compare with). The legend (the topmost artist, and the
    costliest to draw) is part of a second background, used for the frames in which nothing
    else drawn comes near it: there, drawing it before or after the rest gives the same pixels.
    """
    order = sorted(moving, key=lambda a: a.get_zorder())  # stable, as matplotlib sorts
    fig = canvas.figure
    legend = next((a for a in moving if a is fig.axes[0].get_legend()), None)
    others = [a for a in order if a is not legend]
    if blit:
        for artist in moving:
            artist.set_animated(True)
        canvas.draw()
        renderer = canvas.get_renderer()
        bare = canvas.copy_from_bbox(fig.bbox)
        if legend is not None:
            legend.axes.draw_artist(legend)
            with_legend = canvas.copy_from_bbox(fig.bbox)
            # pixels a stroke reaches beyond its path: half the widest line (2 pt) and the
            # antialiasing, with a pixel to spare
            box = legend.get_window_extent(renderer).padded(fig.dpi / 72.0 + 2.0)
    images = []
    for j in range(n_frames):
        update(j)
        if blit:
            near = legend is not None and any(_near(a, box, renderer) for a in others)
            if legend is None or near:
                canvas.restore_region(bare)
                drawn = order
            else:
                canvas.restore_region(with_legend)
                drawn = others
            for artist in drawn:
                artist.axes.draw_artist(artist)
        else:
            canvas.draw()
        im = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw",
                              "RGBA", 0, 1)
        # copies: the canvas' buffer is redrawn for the next frame
        images.append(im.copy() if im.getextrema()[3][0] < 255 else im.convert("RGB"))
    return images
