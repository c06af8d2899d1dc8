"""Figures of the robustness study (:mod:`formation_lib.studies.robustness`).

Every function takes a :class:`~formation_lib.studies.robustness.RobustnessStudy` (read
through its attributes: ``cases``, ``traces``, ``parameters``, ``groups``, ``select``), so this
layer needs nothing of the study layer above it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from formation_lib.viz import plotting
from formation_lib.viz.plotting import COLUMN_WIDTH_IN, _color

__all__ = ["plot_mismatch_sweeps", "plot_case_overview", "plot_sampled_traces",
           "robustness_figures"]


def plot_mismatch_sweeps(study, axes=None):
    """Steady position and orientation errors against each group's factor (log scale).

    One colour per group, one marker and line style per controller; the dashed line is the
    convergence box. Returns the two Axes.
    """
    if axes is None:
        _, axes = plt.subplots(2, 1, figsize=(COLUMN_WIDTH_IN, 4.2), sharex=True,
                               constrained_layout=True)
    styles = ("-o", "--s", ":^")
    keys = (("steady_position_error_m", "steady $|p_e|$ [m]", "position_tol"),
            ("steady_orientation_error_rad", r"steady $|e_\theta|$ [rad]", "heading_tol"))
    for c_i, ctrl in enumerate(study.parameters["controllers"]):
        sweep = study.select(ctrl, "sweep")
        for g_i, (group, members) in enumerate(study.groups.items()):
            rows = [c for c in sweep if c.label.split()[2] == group]
            x = [c.factors[members[0]] for c in rows]
            for ax, (key, _, _) in zip(axes, keys, strict=True):
                ax.plot(x, [c.value(key) for c in rows], styles[c_i % 3], color=_color(g_i),
                        ms=3, label=f"{ctrl}, {group}")
    for ax, (_, label, tol) in zip(axes, keys, strict=True):
        ax.axhline(study.parameters[tol], color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=6, ncol=2)
    axes[-1].set_xlabel("plant / model factor [-]")
    axes[0].set_title("one group mismatched at a time (dashed: convergence box)", fontsize=7)
    return axes


def plot_case_overview(study, ax=None):
    """Steady position error of every case, grouped by kind (log scale); failures as black x."""
    if ax is None:
        _, ax = plt.subplots(figsize=(COLUMN_WIDTH_IN * 2, 2.8), constrained_layout=True)
    controllers = study.parameters["controllers"]
    groups: list[tuple[str, list]] = []
    for kind in ("nominal", "sample", "corner", "sweep"):
        groups.append((kind, [[c for c in study.select(ctrl, kind)] for ctrl in controllers]))
    sampled = [c for c in study.cases if c.kind in ("sampled", "combined")]
    for key in dict.fromkeys(c.label.split(" ", 1)[1] for c in sampled):
        groups.append((key.replace("sampled ", "").replace("combined ", "combined\n")
                       .replace(" noise=", "\nnoise="),
                       [[c for c in sampled if c.label == f"{ctrl} {key}"]
                        for ctrl in controllers]))
    tol = study.parameters["position_tol"]
    floor = 1e-16  # exact tracking to round-off would not show on a log axis
    for g_i, (_, per_ctrl) in enumerate(groups):
        for c_i, rows in enumerate(per_ctrl):
            x = g_i + (c_i - 0.5 * (len(controllers) - 1)) * 0.25
            y = np.array([max(c.value("steady_position_error_m"), floor) for c in rows])
            failed = np.array([c.failed for c in rows], dtype=bool)
            ax.plot(np.full((~failed).sum(), x), y[~failed], "o", ms=2.5, color=_color(c_i),
                    label=controllers[c_i] if g_i == 0 else None, alpha=0.8)
            y_fail = np.where(np.isfinite(y[failed]), y[failed], 1.0)
            ax.plot(np.full(failed.sum(), x), y_fail, "x", ms=4, color="k",
                    label="failed" if g_i == 0 and c_i == 0 else None)
    ax.axhline(tol, color="k", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(groups)), [g for g, _ in groups], fontsize=5, rotation=30,
                  ha="right")
    ax.set_ylabel("steady $|p_e|$ [m]")
    ax.legend(fontsize=6, loc="upper left")
    ax.set_title(f"every case (dashed: {tol:g} m; failed cases at 1 m when diverged)",
                 fontsize=7)
    return ax


def plot_sampled_traces(study, axes=None):
    """Position and heading errors against time for the nominal continuous run and every
    sampled and combined run, one row per controller. Returns the Axes, shape (n, 2)."""
    colors = plt.get_cmap("tab10").colors  # more traces than the paper palette's seven
    controllers = study.parameters["controllers"]
    if axes is None:
        _, axes = plt.subplots(len(controllers), 2, figsize=(COLUMN_WIDTH_IN * 2,
                                                             1.9 * len(controllers) + 0.4),
                               squeeze=False, sharex=True, constrained_layout=True)
    for r, ctrl in enumerate(controllers):
        labels = [k for k in study.traces if k.split(" ", 1)[0] == ctrl]
        for i, label in enumerate(labels):
            t, pos, head, _ = study.traces[label]
            short = label.split(" ", 1)[1].replace("sampled ", "")
            color = colors[i % len(colors)]
            axes[r, 0].semilogy(t, np.maximum(pos, 1e-16), color=color, lw=0.7, label=short)
            axes[r, 1].plot(t, head, color=color, lw=0.7)
        axes[r, 0].set_ylabel(f"{ctrl}: $|p_e|$ [m]")
        axes[r, 1].set_ylabel(rf"{ctrl}: $e_\theta$ [rad]")
    axes[0, 1].legend(*axes[0, 0].get_legend_handles_labels(), fontsize=5, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    return axes


def robustness_figures(study, figure_names: Mapping[str, str],
                       *, output_dir: str | os.PathLike) -> list:
    """Save :func:`plot_mismatch_sweeps`, :func:`plot_case_overview` and
    :func:`plot_sampled_traces` under ``figure_names["mismatch"]``, ``["cases"]`` and
    ``["sampled"]`` (file stems; a missing key is not saved). Returns the figures."""
    plotting.use_paper_style()
    figs = []
    if study.select(kind="sweep"):
        figs.append(("mismatch", plot_mismatch_sweeps(study)[0].figure))
    figs.append(("cases", plot_case_overview(study).figure))
    if study.traces:
        figs.append(("sampled", plot_sampled_traces(study)[0, 0].figure))
    for key, fig in figs:
        if figure_names.get(key):
            plotting.save_figure(fig, figure_names[key], output_dir)
    plt.show()
    return [f for _, f in figs]
