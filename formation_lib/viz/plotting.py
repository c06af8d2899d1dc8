"""Figures of the paper from a :class:`~formation_lib.sim.result.SimulationResult`.

Every plot function takes an optional ``ax`` (or ``axes``), draws, and returns it; none saves.
:func:`save_figure` is the one place that writes files, deterministically: PNG and SVG with
fixed metadata and a fixed SVG id salt, written to a temporary name and moved into place, so an
interrupted run never leaves a partial figure behind and re-running gives the same bytes.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import matplotlib as mpl
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon

from formation_lib._array import publish_mode
from formation_lib.reference.shapes import footprint_radius
from formation_lib.robot.params import RobotParams
from formation_lib.sim.result import SimulationResult
from formation_lib.viz import figure_aids

__all__ = [
    "use_paper_style",
    "draw_robot",
    "plot_trajectory",
    "plot_posture_error",
    "plot_velocity_errors",
    "plot_formation_geometry",
    "plot_level_set",
    "plot_lyapunov_decay",
    "save_figure",
]

COLUMN_WIDTH_IN = 3.5
"""One column of a two-column journal page [in]."""

_COLORS = ("#1f4e9c", "#c23b22", "#2a8a3e", "#8e44ad", "#d68910", "#117a8b", "#555555")


def use_paper_style() -> None:
    """Matplotlib settings for figures readable at one-column print size, and byte-stable SVG."""
    mpl.rcParams.update({
        "figure.figsize": (COLUMN_WIDTH_IN, 2.6),
        "figure.dpi": 150,
        "savefig.dpi": 200,
        "font.size": 8,
        "axes.labelsize": 8,
        "axes.titlesize": 8,
        "legend.fontsize": 7,
        "xtick.labelsize": 7,
        "ytick.labelsize": 7,
        "lines.linewidth": 1.0,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "svg.hashsalt": "formation_lib",
        "svg.fonttype": "none",
    })


def _color(i: int) -> str:
    return _COLORS[i % len(_COLORS)]


def draw_robot(ax, pose: Sequence[float], params: RobotParams | None = None,
               color: str = "k", alpha: float = 0.8, footprint: bool = False):
    """Draw a robot to scale: chassis (a triangle pointing along the heading) and two wheels.

    Parameters
    ----------
    pose : (3,)
        ``(x [m], y [m], theta [rad])`` of the axle midpoint.
    params : RobotParams, optional
        Sizes: the wheels sit at ``+-L`` across, with radius ``R``; the nose reaches ``d + R``.
        The outline is ``2 L`` wide and ``d + 2 R`` long (the geometry of
        :func:`formation_lib.viz.animation.robot_outline`), the real size of the preset.
    footprint : bool
        Also draw the footprint disc (dotted) of
        :func:`formation_lib.reference.shapes.footprint_radius`, inside which no other robot's
        disc may reach without contact.
    """
    p = params or RobotParams()
    x, y, th = pose
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    body = np.array([[p.d + p.R, 0.0], [-0.5 * p.R, 0.8 * p.L], [-0.5 * p.R, -0.8 * p.L]])
    wheels = np.array([[[p.R, side * p.L], [-p.R, side * p.L]] for side in (1.0, -1.0)])
    ax.add_patch(Polygon(body @ rot.T + (x, y), closed=True, fill=False, ec=color, lw=0.7,
                         alpha=alpha, gid="robot-body"))
    if footprint:
        ax.add_patch(Circle((x, y), footprint_radius(p), fill=False, ec=color, lw=0.5,
                            ls=":", alpha=alpha, gid="robot-footprint"))
    for w in wheels:
        wheel = w @ rot.T + (x, y)
        ax.plot(wheel[:, 0], wheel[:, 1], color=color, lw=2.0, alpha=alpha,
                solid_capstyle="butt", gid="robot-wheel")
    return ax


def plot_trajectory(result: SimulationResult, ax=None, robots: Sequence[str] | None = None,
                    bodies: int = 6, params: RobotParams | None = None, title: str | None = None):
    """Paths of the robots (wide, pale) and of their references (dashed, on top) (Figs. 4, 7, 11).

    ``bodies`` robot outlines, to scale for ``params`` (:func:`draw_robot`; default
    :class:`RobotParams`, which should be the simulated robot), are drawn at equal time
    intervals over the first quarter of the run (where transients are), to show the headings.
    The references are drawn above the paths, so a robot on its reference does not hide it, and
    the legend sits below the axes, where it covers no data.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(COLUMN_WIDTH_IN, COLUMN_WIDTH_IN))
    names = list(result.names if robots is None else robots)
    picks = np.linspace(0, (len(result.time) - 1) // 4, bodies).astype(int) if bodies else []
    handles = []
    for k, name in enumerate(names):
        i, c = result.index(name), _color(k)
        ref = result.reference_pose[:, i]
        ax.plot(result.pose[:, i, 0], result.pose[:, i, 1], "-", color=c, lw=2.2, alpha=0.35,
                solid_capstyle="round", zorder=2, gid="robot-path")
        ax.plot(ref[:, 0], ref[:, 1], color=c, lw=0.8, ls=(0, (4, 2)), zorder=3,
                gid="reference-path")
        ax.plot(*result.pose[0, i, :2], "o", color=c, ms=3, zorder=4)
        for j in picks:
            draw_robot(ax, result.pose[j, i], params, color=c, alpha=0.6)
        handles.append(Line2D([], [], color=c, lw=2.2, alpha=0.6, label=name))
    handles += [Line2D([], [], color="0.3", lw=2.2, alpha=0.35, label="robot path"),
                Line2D([], [], color="0.3", lw=0.8, ls=(0, (4, 2)), label="reference")]
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    figure_aids.legend_below(ax, handles, [h.get_label() for h in handles],
                             ncol=min(len(handles), 5))
    if title:
        ax.set_title(title)
    return ax


def _stacked_axes(n: int, axes):
    if axes is None:
        fig, axes = plt.subplots(n, 1, sharex=True, figsize=(COLUMN_WIDTH_IN, 1.0 + 0.9 * n))
        fig.align_ylabels(axes)
    return np.atleast_1d(axes)


def _n_steps(result: SimulationResult) -> int:
    """Integration steps of the run (the record may be thinned)."""
    return max(1, int(round((result.time[-1] - result.time[0]) / result.dt)))


def _panel(ax, time, signal, scale: float, n_steps: int, unit: str, color: str,
           round_off: bool, inset: bool) -> None:
    """One panel: the round-off band when ``signal`` is round-off (:mod:`figure_aids`; its
    samples not drawn), else the signal, with a fast-transient inset."""
    if round_off and scale > 0 and figure_aids.annotate_round_off(
            ax, time, signal, scale=scale, n_steps=n_steps, unit=unit,
            color=color) is not None:
        return
    ax.plot(time, signal, color=color)
    window = figure_aids.fast_transient_window(time, signal) if inset else None
    if window is not None:
        figure_aids.add_transient_inset(ax, time, signal, window, color=color)


def plot_posture_error(result: SimulationResult, robot: str | None = None, axes=None,
                       title: str | None = None, round_off: bool = True, inset: bool = True):
    """``e_x``, ``e_y`` [m] and ``e_theta`` [rad] of one robot against time (Figs. 5, 8, 12-14).

    A panel whose maximum is below the round-off bound
    (:func:`formation_lib.viz.figure_aids.round_off_bound`; scale: the largest reference
    coordinate for ``e_x``, ``e_y``, the largest heading for ``e_theta``) is drawn as the zero
    line and the band below the bound, its samples not drawn (``round_off``); a fast transient
    gets an inset (``inset``).
    """
    i = result.index(robot) if robot is not None else 0
    axes = _stacked_axes(3, axes)
    labels = ("$e_x$ [m]", "$e_y$ [m]", r"$e_\theta$ [rad]")
    n = _n_steps(result)
    scales = (float(np.max(np.abs(result.reference_pose[:, i, :2]))),) * 2 + (
        max(np.pi, float(np.max(np.abs(result.pose[:, i, 2])))),)
    for k, (ax, label) in enumerate(zip(axes, labels, strict=True)):
        ax.set_ylabel(label)
        _panel(ax, result.time, result.posture_error[:, i, k], scales[k], n,
               ("m", "m", "rad")[k], _color(k), round_off, inset)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    return axes


def plot_velocity_errors(result: SimulationResult, robot: str | None = None,
                         kind: str = "kinematic", axes=None, title: str | None = None,
                         round_off: bool = True, inset: bool = True):
    """Velocity errors of one robot against time (Figs. 6, 9, 10).

    ``kind="kinematic"``: ``v_r - v_d`` [m/s] and ``w_r - w_d`` [rad/s] (the kinematic law's
    departure from the reference); ``kind="dynamic"``: the wheel-speed errors ``u_r - eta``
    [rad/s] of the right and left wheel (eq. 23). Round-off panels and fast transients as in
    :func:`plot_posture_error` (scales: the largest reference or commanded velocity of the
    component; the largest wheel-speed reference).
    """
    if kind not in ("kinematic", "dynamic"):
        raise ValueError(f"kind must be 'kinematic' or 'dynamic', got {kind!r}")
    i = result.index(robot) if robot is not None else 0
    axes = _stacked_axes(2, axes)
    if kind == "kinematic":
        data, labels = result.kinematic_velocity_error[:, i], (
            "$v_r - v_d$ [m/s]", r"$\omega_r - \omega_d$ [rad/s]")
        units = ("m/s", "rad/s")
        scales = tuple(float(max(np.max(np.abs(result.reference_velocity[:, i, k])),
                                 np.max(np.abs(result.command[:, i, k])))) for k in range(2))
    else:
        data, labels = result.dynamic_velocity_error[:, i], (
            r"$e_{d,R}$ [rad/s]", r"$e_{d,L}$ [rad/s]")
        units = ("rad/s", "rad/s")
        scales = (float(np.max(np.abs(result.wheel_reference[:, i]))),) * 2
    n = _n_steps(result)
    for k, (ax, label) in enumerate(zip(axes, labels, strict=True)):
        ax.set_ylabel(label)
        _panel(ax, result.time, data[:, k], scales[k], n, units[k], _color(k), round_off, inset)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    return axes


def plot_formation_geometry(reference, t: float = 0.0, ax=None,
                            params: RobotParams | None = None, footprint: bool = True):
    """The separation-bearing convention drawn from the library itself (the paper's Fig. 2).

    Draws the leader's and the followers' reference poses at time ``t`` [s] from a
    :class:`~formation_lib.reference.formation.FormationReference`, the segment from the leader's
    axle
    midpoint to each follower's SBC point, and each slot's ``l`` and ``phi`` (counter-clockwise
    from the leader's heading). The robots are drawn to scale for ``params``, with their
    footprint discs (dotted, ``footprint``): where the discs overlap, robots of that size
    would touch.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(COLUMN_WIDTH_IN, COLUMN_WIDTH_IN))
    state = reference(t)
    poses = state.pose
    sbc = reference.sbc_points(t)
    slots = reference.spec.slots_at(t)
    lead = poses[0]
    draw_robot(ax, lead, params, color=_color(0), footprint=footprint)
    ax.annotate("", xy=lead[:2] + 0.6 * np.array([np.cos(lead[2]), np.sin(lead[2])]),
                xytext=lead[:2], arrowprops=dict(arrowstyle="->", color=_color(0)))
    ax.text(*(lead[:2] + [0.05, 0.12]), "leader", color=_color(0), fontsize=7)
    for k, name in enumerate(reference.follower_names, start=1):
        c = _color(k)
        draw_robot(ax, poses[k], params, color=c, footprint=footprint)
        ax.plot([lead[0], sbc[k - 1, 0]], [lead[1], sbc[k - 1, 1]], ":", color=c)
        ax.plot(*sbc[k - 1], "x", color=c, ms=4)
        ax.text(*(sbc[k - 1] + [0.05, -0.2]),
                f"{name}: l = {slots.l[k - 1]:.4g} m\n"
                f"phi = {np.degrees(slots.phi[k - 1]) % 360:.0f} deg", color=c, fontsize=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    p = params or RobotParams()
    ax.set_title(f"separation-bearing slots ({reference.reading} reading), x: SBC point\n"
                 f"robots to scale: 2L = {2 * p.L:.3g} m wide", fontsize=7)
    return ax


def _ellipse_points(Q: np.ndarray, n: int = 200) -> np.ndarray:
    """Boundary of ``{y : y^T Q^-1 y <= 1}`` for a 2x2 SPD ``Q``, shape (n, 2)."""
    vals, vecs = np.linalg.eigh(Q)
    ang = np.linspace(0.0, 2.0 * np.pi, n)
    return (vecs @ (np.sqrt(vals)[:, None] * np.stack((np.cos(ang), np.sin(ang))))).T


def plot_level_set(P: np.ndarray, half_widths: Sequence[float], trajectories=None, ax=None,
                   title: str | None = None):
    """The certified set ``e^T P e <= 1`` in the ``(e_x, e_y)`` plane, with trajectories.

    Draws the projection of the ellipsoid (solid; a trajectory that stays in the ellipsoid stays
    inside it), its slice at ``e_theta = 0`` (dashed), the box where the fuzzy model is exact
    (``|e_x| <= half_widths[0]``, ``|e_y| <= half_widths[1]``, dotted) and each trajectory's
    ``(e_x, e_y)`` [m] with its start marked.

    Parameters
    ----------
    P : ndarray, shape (3, 3)
    half_widths : (3,)
        Region half-widths ``(ex [m], ey [m], etheta [rad])``.
    trajectories : sequence of ndarray (N, 3), optional
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(COLUMN_WIDTH_IN, COLUMN_WIDTH_IN))
    X = np.linalg.inv(P)
    proj = _ellipse_points(X[:2, :2])
    cut = _ellipse_points(np.linalg.inv(P[:2, :2]))
    ax.plot(proj[:, 0], proj[:, 1], "-", color=_color(0), label="certified set (projection)")
    ax.plot(cut[:, 0], cut[:, 1], "--", color=_color(0), lw=0.8, label=r"slice $e_\theta = 0$")
    ex, ey = half_widths[0], half_widths[1]
    ax.plot([-ex, ex, ex, -ex, -ex], [-ey, -ey, ey, ey, -ey], ":", color="k", lw=0.8,
            label="region of the T-S model")
    for k, traj in enumerate(trajectories or ()):
        ax.plot(traj[:, 0], traj[:, 1], "-", color=_color(k + 1), lw=0.7, alpha=0.8)
        ax.plot(traj[0, 0], traj[0, 1], "o", color=_color(k + 1), ms=2.5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("$e_x$ [m]")
    ax.set_ylabel("$e_y$ [m]")
    figure_aids.legend_below(ax, ncol=2)
    if title:
        ax.set_title(title)
    return ax


def plot_lyapunov_decay(time: np.ndarray, V: np.ndarray, alpha: float, ax=None,
                        title: str | None = None):
    """``V(e(t)) = e^T P e`` of each trajectory (columns of ``V``) beside ``V(0) exp(-2 alpha t)``.

    Parameters
    ----------
    time : ndarray, shape (N,)
        [s].
    V : ndarray, shape (N, k)
        [-].
    alpha : float
        Certified decay rate [1/s].
    """
    if ax is None:
        _, ax = plt.subplots()
    for k in range(V.shape[1]):
        ax.semilogy(time, V[:, k], color=_color(k + 1), lw=0.8)
        ax.semilogy(time, V[0, k] * np.exp(-2.0 * alpha * time), ":", color=_color(k + 1),
                    lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$V = e^T P e$ [-]")
    ax.set_title(title or rf"solid: V along trajectories, dotted: bound $V_0 e^{{-2\alpha t}}$, "
                 rf"$\alpha$ = {alpha:g} 1/s", fontsize=7)
    return ax


def save_figure(fig, name: str, output_dir: str | os.PathLike = "figures",
                formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write ``fig`` as ``output_dir/name.<fmt>`` for each format, atomically and reproducibly.

    Returns the paths written. Metadata that would change from run to run (dates, software
    strings) is left out, so the same figure gives the same bytes.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    metadata = {"png": {"Software": None}, "svg": {"Date": None, "Creator": None},
                "pdf": {"CreationDate": None, "Producer": None, "Creator": None}}
    written = []
    for fmt in formats:
        target = out / f"{name}.{fmt}"
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=f".{fmt}", dir=out)
        os.close(fd)
        try:
            with mpl.rc_context({"svg.hashsalt": "formation_lib"}):
                fig.savefig(tmp, format=fmt, metadata=metadata.get(fmt), bbox_inches="tight")
            publish_mode(tmp)  # mkstemp makes files private; figures are for everyone
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        written.append(target)
    return written
