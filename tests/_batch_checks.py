"""What every run of the figures batch must write: shared by tests/test_notebooks.py (the
runs with a short t_final) and tests/test_portability.py (the portability subset, in full)."""

from __future__ import annotations

import json
from pathlib import Path

METRIC_FIELDS = ("max_position_error_m", "steady_position_error_m", "max_orientation_error_rad",
                 "steady_orientation_error_rad", "settling_time_s",
                 "max_kinematic_velocity_error", "steady_kinematic_velocity_error",
                 "max_wheel_speed_rad_s")


def check_run_outputs(run, out: Path, *, t_final: float | None = None) -> None:
    """Assert that batch run ``run`` (``figures_batch.Run``) wrote its metrics (every field,
    the claims it checks; ``t_final`` if given) and every figure it names into ``out``."""
    metrics = json.loads((out / "metrics" / f"{run.name}.json").read_text())
    if t_final is not None:
        assert metrics["parameters"]["t_final"] == t_final
    if run.notebook == "pdc_design.ipynb":
        assert {"design", "literal", "trajectories"} <= set(metrics)
    else:
        for robot, values in metrics["robots"].items():
            missing = [k for k in METRIC_FIELDS if k not in values]
            assert not missing, f"{run.name}: {robot} lacks {missing}"
    if len(metrics.get("robots", ())) > 1:
        assert "min_inter_robot_distance_m" in metrics
    assert metrics["claims"], "every run states the paper's claims it checks"
    stems = list(run.parameters.get("figure_names", {}).values())
    if run.notebook == "paper_like.ipynb":  # the paper's figure numbers, in figures/paper_like/
        from formation_lib.studies.calibration import PAPER_FIGURE_STEMS

        stems = [f"paper_like/{s}" for s in PAPER_FIGURE_STEMS[run.parameters["claims_key"]]
                 .values()]
    for stem in stems:
        for ext in ("png", "svg"):
            assert (out / f"{stem}.{ext}").stat().st_size > 0, f"{run.name}: {stem}.{ext}"
