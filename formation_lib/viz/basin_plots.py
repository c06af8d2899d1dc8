"""Figures of the basin maps (:mod:`formation_lib.studies.basins`).

The functions read a :class:`~formation_lib.studies.basins.BasinMap` through its attributes,
so this layer needs nothing of the study layer above it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from formation_lib.viz import plotting

__all__ = ["plot_basin", "basin_figures"]

_LABELS = ("$e_x$ [m]", "$e_y$ [m]", r"$e_\theta$ [rad]")


def _edges(v: np.ndarray) -> np.ndarray:
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate(([2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]))


def _overlay(ax, basin) -> None:
    """Certified set's slice through the grid plane, region box, and the basin's boundary."""
    i, j = basin.axes
    if basin.P is not None:
        gx = np.linspace(basin.x[0], basin.x[-1], 400)
        gy = np.linspace(basin.y[0], basin.y[-1], 400)
        e = np.broadcast_to(basin.initial_error[0, 0], (400, 400, 3)).copy()
        e[..., i] = gx[None, :]
        e[..., j] = gy[:, None]
        level = np.einsum("...a,ab,...b->...", e, basin.P, e)
        inside = np.all(np.abs(e) <= basin.region_half_widths, axis=-1)
        # the certificate is the level set intersected with the region (PdcDesign.certifies)
        ax.contour(gx, gy, np.where(inside, level, 2.0), levels=[1.0], colors="k",
                   linewidths=1.0)
        hw = basin.region_half_widths
        ax.plot([-hw[i], hw[i], hw[i], -hw[i], -hw[i]], [-hw[j], -hw[j], hw[j], hw[j], -hw[j]],
                ":", color="k", lw=0.8)
    if basin.converged.any() and not basin.converged.all():
        ax.contour(basin.x, basin.y, basin.converged.astype(float), levels=[0.5],
                   colors="#c23b22", linewidths=0.8)
    broken = basin.broken_by_saturation
    if broken is not None and broken.any():
        yy, xx = np.nonzero(broken)
        ax.plot(basin.x[xx], basin.y[yy], "x", color="#c23b22", ms=3, mew=0.6)


def plot_basin(basin, axes=None):
    """Settling-time map and time-at-the-wheel-limit map, with the certificate on top.

    Left: settling time [s] (grey where not converged by ``t_final``). Right: time at the
    wheel-speed limit [s]. On both: the certified set's slice through the grid plane (solid
    black, for the certified designs), the design region (dotted), the boundary of the
    converged set (red) and the points broken by saturation (red x, with
    ``compare_unlimited``). Returns the two Axes.
    """
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(7.0, 3.0), constrained_layout=True)
    xe, ye = _edges(basin.x), _edges(basin.y)
    settle = np.ma.masked_invalid(np.where(basin.converged, basin.settling_time, np.nan))
    cmap = plt.get_cmap("viridis").with_extremes(bad="#d0d0d0")
    # rasterized: a 100 x 100 mesh as vector cells makes a 4 MB SVG; as one embedded image, small
    mesh = axes[0].pcolormesh(xe, ye, settle, cmap=cmap, shading="flat", rasterized=True)
    plt.colorbar(mesh, ax=axes[0], label="settling time [s]")
    mesh = axes[1].pcolormesh(xe, ye, basin.saturated_time, cmap="magma", shading="flat",
                              rasterized=True)
    plt.colorbar(mesh, ax=axes[1], label="time at the wheel limit [s]")
    s = basin.summary()
    cert = ("" if basin.certified is None
            else f", certified {100 * s['certified_fraction_of_converged']:.1f} % of converged")
    axes[0].set_title(f"{basin.controller}: converged {100 * s['converged_fraction']:.1f} %"
                      f"{cert}", fontsize=7)
    axes[1].set_title(f"{basin.controller}: wheel limit {basin.parameters['wheel_limit']:g} "
                      f"rad/s, t_final {basin.parameters['t_final']:g} s", fontsize=7)
    for ax in axes:
        _overlay(ax, basin)
        ax.set_xlabel(_LABELS[basin.axes[0]])
        ax.set_ylabel(_LABELS[basin.axes[1]])
        ax.grid(False)
    return axes


def basin_figures(basins: Sequence, output_dir: str | os.PathLike,
                  *, prefix: str = "figs_basin") -> list:
    """:func:`plot_basin` of every map, saved as ``<prefix>_<plane>_<controller>``.

    E.g. ``figs_basin_ey_etheta_pdc.png`` (and ``.svg``). Returns the figures.
    """
    plotting.use_paper_style()
    figs = []
    for b in basins:
        axes = plot_basin(b)
        name = f"{prefix}_{b.plane}_{b.controller.replace('-', '_')}"
        plotting.save_figure(axes[0].figure, name, output_dir)
        figs.append(axes[0].figure)
    plt.show()
    return figs
