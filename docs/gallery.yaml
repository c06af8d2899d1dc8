# The figure gallery of the docs' landing page (make docs).
#
# Which figures exist, the run that draws each and its notebook come from the batch of
# `make figures` (scripts/figures_batch.py: BATCH, each run's figure_names); the paper-like twin
# of a figure is figures/paper_like/<same stem>.png when it exists (notebooks/paper_like.ipynb).
# This file adds only what the batch does not say: for each figure key (the keys of a
# notebook's figure_names), the library function that draws it and a caption. A key the batch
# uses that is missing here stops the docs build, naming it.

figures:
  geometry:
    function: formation_lib.viz.plotting.plot_formation_geometry
    caption: the separation-bearing slots at t = 0
  trajectory:
    function: formation_lib.viz.plotting.plot_trajectory
    caption: trajectory, robots drawn to scale
  posture_error:
    function: formation_lib.viz.plotting.plot_posture_error
    caption: posture error (eq. 10)
  posture_error_F1:
    function: formation_lib.viz.plotting.plot_posture_error
    caption: F1's posture error (eq. 10)
  posture_error_F2:
    function: formation_lib.viz.plotting.plot_posture_error
    caption: F2's posture error (eq. 10)
  kinematic_velocity_error:
    function: formation_lib.viz.plotting.plot_velocity_errors
    caption: kinematic velocity error (reference minus eq. 12's output)
  dynamic_velocity_error:
    function: formation_lib.viz.plotting.plot_velocity_errors
    caption: dynamic velocity error (eq. 23)
  level_set:
    function: formation_lib.viz.plotting.plot_level_set
    caption: the certified level set and trajectories inside it (this project's)
  lyapunov:
    function: formation_lib.viz.plotting.plot_lyapunov_decay
    caption: V(e(t)) beside the certified decay bound (this project's)
