"""The notebooks' experiments and the studies beyond the paper (basins, larger formations,
robustness, calibration), and the sweeps they run on (:mod:`formation_lib.studies.sweep`).

The top layer: it may import every other one. It computes; its figures are drawn by
:mod:`formation_lib.viz`.
"""
