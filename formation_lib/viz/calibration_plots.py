"""Figures of the calibration study (:mod:`formation_lib.studies.calibration`).

The study reduces its rows to arrays (ratios to the paper, radii, which targets hold); these
functions only draw them.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LogNorm

__all__ = ["plot_ratio_curves", "plot_ratio_plane"]


def plot_ratio_curves(radius: np.ndarray, curves: Sequence[tuple[np.ndarray, str, str]],
                      ax=None, *, title: str | None = None):
    """Ratios reproduced/paper against the circle radius [m], log-log, with the accepted band.

    ``curves`` holds ``(ratio, colour, label)`` per quantity, ``ratio`` one value per radius
    (sorted). The shaded band is the accepted ``[0.5, 1]`` of a bound a transient should nearly
    reach. Returns the Axes.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(6.0, 3.6))
    for ratio, colour, label in curves:
        ax.plot(radius, ratio, "o-", color=colour, ms=3, label=label)
    ax.axhspan(0.5, 1.0, color="0.85", zorder=0, label="accepted band [0.5, 1] of a bound")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("circle radius [m]")
    ax.set_ylabel("reproduced / paper")
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title)
    return ax


def plot_ratio_plane(x: np.ndarray, y: np.ndarray, radius: np.ndarray, others: np.ndarray,
                     ax=None, *, title: str | None = None, xlabel: str = "", ylabel: str = ""):
    """Scenarios as points in the plane of two ratios (log-log), coloured by ``radius`` [m].

    ``others`` (bool per point): filled when every other target holds, hollow otherwise. The
    accepted box ``[0.5, 1] x [0.5, 1]`` is drawn. Returns the Axes.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(5.4, 4.0))
    norm = LogNorm(vmin=float(np.min(radius)), vmax=float(np.max(radius)))
    cmap = plt.get_cmap("viridis")
    sc = None
    if (~others).any():  # hollow: some other target missed
        ax.scatter(x[~others], y[~others], s=14, facecolors="none",
                   edgecolors=cmap(norm(radius[~others])), linewidths=0.6)
    if others.any():
        sc = ax.scatter(x[others], y[others], c=radius[others], cmap=cmap, norm=norm, s=16)
    ax.add_patch(plt.Rectangle((0.5, 0.5), 0.5, 0.5, fill=False, ec="k", lw=1.0))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.figure.colorbar(sc if sc is not None else ScalarMappable(norm, cmap), ax=ax,
                       label="circle radius [m]")
    if title:
        ax.set_title(title)
    return ax
