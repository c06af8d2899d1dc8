"""The one rule for numbers (formation_lib.checks) and the defaults declared once."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from formation_lib.checks import POSITIVE, Bounds, choice, integer, per_robot, real
from formation_lib.control.conditions import Region
from formation_lib.reference.shapes import wedge
from formation_lib.robot.params import RobotParams
from formation_lib.sim.simulate import simulate
from formation_lib.sim.spec import RunSpec
from formation_lib.studies.sweep import PARAMETERS
from formation_lib.studies.sweep.grid import SWEEP_DEFAULTS


@pytest.mark.parametrize("value", [2, 2.0, np.float32(2.0), np.float64(2.0), np.int64(2)])
def test_every_real_number_type_is_accepted_as_a_float(value):
    out = real("x", value, POSITIVE)
    assert out == 2.0 and type(out) is float


@pytest.mark.parametrize("value", [True, np.bool_(True), "2", None, [2.0], np.array(2.0),
                                   float("nan"), float("inf")])
def test_what_is_not_a_finite_real_is_refused_by_name(value):
    with pytest.raises(ValueError, match=r"x must be a finite number > 0 \[m\], got"):
        real("x", value, POSITIVE, "m")


def test_bounds_are_said_in_the_message():
    with pytest.raises(ValueError, match=r"spread must be a finite number >= 0 and < 1, got 1.0"):
        real("spread", 1.0, Bounds(ge=0.0, lt=1.0))
    with pytest.raises(ValueError, match=r"n must be an integer >= 1, got True"):
        integer("n", True, low=1)
    with pytest.raises(ValueError, match=r"group must be one of \('a', 'b'\), got 'c'"):
        choice("group", "c", ("a", "b"))
    with pytest.raises(ValueError, match=r"radius must be finite and > 0"):
        per_robot("radius", [1.0, -1.0])


def test_the_checkers_that_disagreed_now_agree_on_float32():
    # the issue's two refusers of np.float32(2.0): Region (conditions) and the shapes' spacing
    assert Region(ex=np.float32(0.5)).ex == pytest.approx(0.5)
    assert wedge(3, np.float32(2.0)).n_followers == 2
    assert RobotParams(R=np.float32(0.15)).R == pytest.approx(0.15)


def test_simulate_and_runspec_share_one_declaration():
    fields = {f.name: f for f in dataclasses.fields(RunSpec) if f.init}
    params = inspect.signature(simulate).parameters
    assert list(params) == list(fields)
    for name, p in params.items():
        if fields[name].default is not dataclasses.MISSING:
            assert p.default == fields[name].default, name


def test_the_sweep_table_reads_runspec_and_the_dataclasses():
    run = {f.name: f for f in dataclasses.fields(RunSpec) if f.init}
    for name in ("dt", "wheel_limit", "record_every", "control_period", "wheel_speed_noise",
                 "dynamics", "initial_wheel_speeds"):
        assert PARAMETERS[name].default == run[name].default, name
    for name, value in SWEEP_DEFAULTS.items():  # the sweep's own, said where they are declared
        assert PARAMETERS[name].default == value
    units = {f.name: f.metadata["unit"] for f in dataclasses.fields(RobotParams)}
    assert {n: PARAMETERS[f"robot_{n}"].unit for n in units} == units
