"""The sweep takes controller objects as well as names: a user's ``custom_law`` and a built
``Kanayama``, with per-robot parameter rows one per point that uses the object (as in a batch),
and named errors for what it cannot take."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from test_custom import TOL, kanayama_law  # the same function: its compiled copies are cached

import formation_lib as fl
from formation_lib.studies.sweep import SweepGrid, sweep

# 4 points of 0.5 s at 2 ms on the scalar kernel (fewer than 8 robots a chunk)
E_Y0 = [-0.4, -0.1, 0.2, 0.5]
RUN = dict(t_final=0.5, dt=2e-3)
GAINS = np.array([[1.0, 10.0, 5.0], [2.0, 16.0, 8.0], [3.0, 12.0, 6.0], [1.5, 20.0, 9.0]])


def _named() -> pd.DataFrame:
    grid = SweepGrid.points(e_y0=E_Y0, kx=GAINS[:, 0], ky=GAINS[:, 1], ktheta=GAINS[:, 2], **RUN)
    return sweep(grid, engine="numba").table


def _metrics(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=[c for c in table if c in ("controller", "kx", "ky", "ktheta")])


def test_a_kanayama_object_with_per_robot_gains_equals_the_gain_columns():
    named = _named()
    grid = SweepGrid.points(e_y0=E_Y0, controller=fl.Kanayama(GAINS), **RUN)
    table = sweep(grid, engine="numba").table
    # the same kernel with the same gains rows: bit-identical
    pd.testing.assert_frame_equal(_metrics(table), _metrics(named), check_exact=True)
    assert table["controller"].str.startswith("Kanayama(").all()
    assert named["steady_position_error_m"].nunique() == 4  # the rows really differ


def test_a_custom_law_with_per_robot_params_equals_the_builtin():
    named = _metrics(_named())
    law = fl.custom_law(kanayama_law, GAINS)  # one row per point, in grid order
    # split over two chunks: each takes its own rows of the law's params
    table = _metrics(sweep(SweepGrid.points(e_y0=E_Y0, controller=law, **RUN), engine="numba",
                           chunk_size=3).table)
    cols = [c for c in named if c.endswith(("_m", "_rad", "_s", "_error"))]
    # test_custom.TOL's reason: cos/sin of e_theta vs the built-in's addition formulas
    np.testing.assert_allclose(table[cols].to_numpy(float), named[cols].to_numpy(float),
                               rtol=0, atol=TOL)


def test_objects_and_names_share_a_grid_and_the_fingerprint_names_the_law():
    law_a = fl.custom_law(kanayama_law, (2.0, 16.0, 8.0))
    law_b = fl.custom_law(kanayama_law, (2.0, 16.0, 9.0))
    grid_a = SweepGrid.product(controller=[law_a, "kanayama"], e_y0=[0.1, 0.2], **RUN)
    grid_b = SweepGrid.product(controller=[law_b, "kanayama"], e_y0=[0.1, 0.2], **RUN)
    assert grid_a.fingerprint() != grid_b.fingerprint()  # same name, other params
    assert grid_a.fingerprint() == SweepGrid.product(
        controller=[fl.custom_law(kanayama_law, (2.0, 16.0, 8.0)), "kanayama"],
        e_y0=[0.1, 0.2], **RUN).fingerprint()  # an equal law: the same sweep (resumable)
    frame = grid_a.to_frame()
    assert frame["controller"].iloc[0].startswith("custom_law(kanayama_law")
    assert frame["controller"].iloc[2] == "kanayama"


def _plain(t, error, ref):
    """A plain Python controller (t, error, ref) -> (v_d, w_d): Kanayama's default gains."""
    return fl.Kanayama()(t, error, ref)


def test_a_plain_callable_runs_on_numpy_and_is_labelled_by_its_code():
    grid = SweepGrid.points(controller=[_plain] * 2, e_y0=[-0.4, 0.2], t_final=0.1, dt=2e-3)
    table = sweep(grid).table  # engine "auto": the numpy loop for a plain callable
    named = sweep(SweepGrid.points(e_y0=[-0.4, 0.2], t_final=0.1, dt=2e-3),
                  engine="numpy").table
    pd.testing.assert_frame_equal(_metrics(table), _metrics(named), check_exact=True)
    # the label (and so a store's fingerprint) does not carry the function's address
    assert table["controller"].iloc[0].startswith("test_sweep_objects._plain [")


@pytest.mark.parametrize("build,match", [
    (lambda: SweepGrid.points(e_y0=E_Y0, controller=fl.custom_law(kanayama_law, GAINS[:3])),
     r"controller custom_law\(kanayama_law, params 3x3\).* has 3 per-robot parameter rows for "
     r"the 4 points that use it"),
    (lambda: SweepGrid.points(e_y0=E_Y0, controller=fl.Kanayama(GAINS[:2])),
     r"has 2 per-robot parameter rows for the 4 points"),
    (lambda: SweepGrid.points(e_y0=[0.0], controller=3.0),
     r"controller = 3.0 \(point 0\) is not accepted; controller accepts one of .* or a "
     r"controller object"),
    (lambda: SweepGrid.points(e_y0=[0.0], kx=[2.0], controller=fl.Kanayama()),
     r"gives kx = 2.0 with controller = Kanayama"),
])
def test_what_the_sweep_cannot_take_is_named(build, match):
    with pytest.raises(ValueError, match=match):
        build()
