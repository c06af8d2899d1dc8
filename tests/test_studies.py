"""Basin maps (reproducible, right side of the boundary, step-size independent) and the
formation study's report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_lib.studies.basins import basin_map, basin_report
from formation_lib.studies.larger_formations import formation_study, formation_study_report

# The closing speed of a robot on its reference is at most its own top speed plus the
# reference's: R * 15 rad/s + 0.5 m/s = 2.75 m/s. From 40 m away it cannot be within 0.01 m
# after 10 s (40 - 27.5 = 12.5 m at best): non-convergence forced by the wheel limit, found
# without simulating. Inside +-4 m and for every heading both controllers converge within 20 s
# on the default circle (notebooks/basins.ipynb), so no nearer honest counter-example exists.
FAR_M = 40.0
T_SHORT = 10.0
# The verdict tests run on the compiled kernels ("auto"; test_engine compares them with numpy):
# 25 s of CPU on the numpy engine, 1.3 s compiled, the same verdicts and settling times. The
# bit-for-bit and report tests below keep the numpy engine, so basin_map's numpy path is run too.
ENGINE = "auto"


@pytest.mark.parametrize("controller", ["pdc", "kanayama"])
def test_small_error_converges_and_far_error_does_not(controller):
    b = basin_map(controller, plane="ex_ey", x_range=(0.05, FAR_M), y_range=(0.0, 0.05), n=2,
                  t_final=T_SHORT, engine=ENGINE)
    assert b.converged.tolist() == [[True, False], [True, False]]
    assert np.all(np.isfinite(b.settling_time[:, 0])) and np.all(np.isinf(b.settling_time[:, 1]))
    assert np.all(b.final_position_error[:, 1] > FAR_M - 2.75 * T_SHORT - 1e-9)
    assert np.all(b.saturated_time[:, 1] > 0)  # the far robots drive at the wheel limit
    if controller == "pdc":
        # 5 cm errors lie inside the LMI certificate; 40 m lies outside the design region
        assert b.certified.tolist() == [[True, False], [True, False]]
        assert b.summary()["certified_not_converged"] == 0
    else:
        assert b.certified is None


def test_map_is_reproducible_bit_for_bit():
    kw = dict(controller="kanayama", plane="ey_etheta", x_range=(-2.0, 2.0),
              y_range=(-math.pi, math.pi), n=(3, 2), t_final=2.0, engine="numpy")
    a, b = basin_map(**kw), basin_map(**kw)
    for field in ("initial_error", "settling_time", "final_position_error",
                  "final_heading_error", "saturated_time", "converged"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert a.parameters == b.parameters
    # the grid: x along e_y (columns), y along e_theta (rows), e_x fixed at 0
    assert a.initial_error[1, 2].tolist() == [0.0, 2.0, math.pi]


def test_default_step_gives_the_verdicts_of_a_finer_one():
    kw = dict(controller="kanayama", plane="ex_ey", x_range=(-3.0, 3.0), y_range=(-3.0, 3.0),
              n=3, t_final=8.0, engine=ENGINE)
    coarse, fine = basin_map(dt=2e-3, **kw), basin_map(dt=1e-3, record_every=100, **kw)
    np.testing.assert_array_equal(coarse.converged, fine.converged)
    # both sample every 0.1 s: settling times may differ by one sample at most
    np.testing.assert_allclose(coarse.settling_time, fine.settling_time, atol=0.1 + 1e-9)


def test_bad_grid_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="plane"):
        basin_map(plane="ex_etheta")
    with pytest.raises(ValueError, match="x_range"):
        basin_map(x_range=(1.0, -1.0))
    with pytest.raises(ValueError, match="n must"):
        basin_map(n=1)
    with pytest.raises(ValueError, match="controller"):
        basin_map("bogus")


def test_basin_report_writes_its_json(tmp_path):
    b = basin_map("pdc", plane="ex_ey", x_range=(-0.1, 0.1), y_range=(-0.1, 0.1), n=2, t_final=1.0,
                  engine="numpy")
    text = basin_report([b], run_name="basins_test", parameters={"n": 2}, output_dir=tmp_path)
    payload = json.loads((tmp_path / "metrics" / "basins_test.json").read_text())
    assert payload["maps"][0]["grid_points"] == 4 and payload["claims"]
    assert "certified" in text


def test_formation_report_flags_only_the_crossing_run(tmp_path):
    study = formation_study(runs=("wedge5_circle", "collision_circle"), t_final=4.0,
                            change_start=0.0, change_duration=4.0, dt=2e-3, record_every=10,
                            engine=ENGINE)
    text = formation_study_report(study, run_name="formations_test", parameters={},
                                  output_dir=tmp_path)
    payload = json.loads((tmp_path / "metrics" / "formations_test.json").read_text())
    flags = {r["run"]: (r["value"] < payload["safety_distance_m"]) for r in payload["claims"]}
    assert flags == {"wedge5_circle": False, "collision_circle": True}
    assert all(r["holds"] for r in payload["claims"]) and "FAILS" not in text


# What these runs check is the headless mechanism: papermill parameters reach the study, every
# figure and the metrics JSON go to output_dir, nothing else. So each runs the smallest study that
# still makes every file the test names (every plane and controller of the basins, the GIF, the
# robustness study's sweep, case and sampled figures with a noisy case), on the compiled engine
# (the numpy paths: test_map_is_reproducible_bit_for_bit, test_basin_report_writes_its_json,
# test_engine). What the studies compute is checked by the tests above, by
# test_run_command (a notebook's metrics equal a direct call) and by nbval (the defaults).
# The four runs (with test_batch_faults' two signal tests), back to back on a loaded machine:
# 38.6 -> 26.6 s of user CPU (the robustness defaults 14.7 -> 7.1 s, basins 12.5 -> 10.7 s with
# the first kernel's start; the larger_formations run stays ~15 s: its GIF and the chain run,
# which is numpy-only).
NOTEBOOK_RUNS = {
    "basins.ipynb": dict(n=2, t_final=2.0, compare_unlimited=False, engine="auto"),
    "larger_formations.ipynb": dict(runs=["wedge5_circle", "chain_circle", "collision_circle"],
                                    t_final=2.0, chain_t_final=1.0, gif_run="wedge5_circle",
                                    engine="auto"),
    "explore.ipynb": dict(t_final=2.0),
    "robustness.ipynb": dict(t_final=2.0, n_sample=2, sweep_points=2, noise_levels=[0.0, 0.05],
                             control_periods=[0.05]),
}


@pytest.mark.notebook
@pytest.mark.parametrize("notebook", sorted(NOTEBOOK_RUNS))
def test_study_notebook_executes_headless_into_output_dir(notebook, tmp_path):
    from pathlib import Path

    pytest.importorskip("papermill")
    import _warm_kernel

    notebooks = Path(__file__).resolve().parent.parent / "notebooks"
    params = dict(NOTEBOOK_RUNS[notebook], output_dir=str(tmp_path))
    _warm_kernel.execute_notebook(str(notebooks / notebook), str(tmp_path / "executed.ipynb"),
                                  parameters=params, cwd=str(notebooks))
    written = {p.name for p in tmp_path.iterdir()}
    if notebook == "explore.ipynb":
        assert {"study_explore.png", "study_explore.svg"} <= written
        return
    metrics = json.loads(next((tmp_path / "metrics").glob("*.json")).read_text())
    assert metrics["claims"] and metrics["parameters"]["t_final"] == 2.0
    expected = {
        "basins.ipynb": {"figs_basin_ey_etheta_pdc.png", "figs_basin_ex_ey_kanayama.svg"},
        "larger_formations.ipynb": {"figs_formation_min_distance.png",
                                    "figs_formation_wedge5_circle.gif"},
        "robustness.ipynb": {"figs_robustness_mismatch.png", "figs_robustness_cases.png",
                             "figs_robustness_sampled.svg"},
    }[notebook]
    assert expected <= written
