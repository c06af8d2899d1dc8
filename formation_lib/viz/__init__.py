"""Every figure of the package (``ax=None`` in, Axes out,
:func:`~formation_lib.viz.plotting.save_figure`) and the animations: the only layer that
imports matplotlib (an import-linter contract). The studies hand it their results; it reads
them by their attributes and imports nothing of the study layer.
"""
