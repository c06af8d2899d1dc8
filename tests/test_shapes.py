"""Formation shapes, leader-of-leader chains, and the collision check of the distance metric."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

from formation_lib.analysis.metrics import min_inter_robot_distance
from formation_lib.reference.curves import circle
from formation_lib.reference.formation import FormationReference, FormationSpec
from formation_lib.reference.shapes import (
    ChainReference,
    RobotOfReference,
    column,
    diamond,
    footprint_radius,
    line_abreast,
    make_shape,
    safety_distance,
    slot_offsets,
    spec_from_offsets,
    wedge,
)
from formation_lib.sim.simulate import simulate
from formation_lib.studies.larger_formations import named_formation
from formation_lib.viz.plotting import draw_robot


def _points(spec: FormationSpec) -> np.ndarray:
    return np.vstack(([0.0, 0.0], slot_offsets(spec)))  # leader's axle midpoint first


def _nearest_gap(spec: FormationSpec) -> float:
    p = _points(spec)
    gap = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return float(gap[np.triu_indices(len(p), 1)].min())


def test_offsets_round_trip_and_bearing_convention():
    offsets = np.array([[-1.0, 2.0], [0.0, -3.0], [4.0, 0.5]])
    spec = spec_from_offsets(offsets)
    np.testing.assert_allclose(slot_offsets(spec), offsets, atol=1e-12)
    # (0, -3): straight to the right of the leader, counter-clockwise bearing -90 deg
    assert spec.slots[1] == pytest.approx((3.0, -math.pi / 2))


@pytest.mark.parametrize("n", [5, 7])
@pytest.mark.parametrize("factory", [wedge, line_abreast, column, diamond])
def test_shapes_have_n_robots_and_neighbours_one_spacing_apart(factory, n):
    spec = factory(n, 2.0)
    assert spec.n_followers == n - 1
    # diamond(5)'s centre robot sits half a diagonal, spacing / sqrt 2, from its neighbours
    expected = 2.0 / math.sqrt(2.0) if (factory is diamond and n == 5) else 2.0
    assert _nearest_gap(spec) == pytest.approx(expected, rel=1e-12)


def test_wedge_arms_trail_at_the_half_angle():
    off = slot_offsets(wedge(5, 2.0, half_angle_deg=30.0))
    # F1 left and F2 right at rank 1, F3/F4 at rank 2, both behind the leader
    np.testing.assert_allclose(off[0], [-2.0 * math.cos(math.radians(30)), 1.0], atol=1e-12)
    np.testing.assert_allclose(off[3], [-4.0 * math.cos(math.radians(30)), -2.0], atol=1e-12)
    assert np.all(off[:, 0] < 0)


def test_bad_shape_arguments_raise_naming_the_parameter():
    with pytest.raises(ValueError, match="spacing"):
        wedge(5, -1.0)
    with pytest.raises(ValueError, match="n_robots"):
        diamond(6)
    with pytest.raises(ValueError, match="shape"):
        make_shape("circle")
    with pytest.raises(ValueError, match="offsets"):
        spec_from_offsets([[0.0, 0.0]])


def test_safety_distance_is_twice_the_drawn_footprint():
    fig, ax = plt.subplots()
    draw_robot(ax, (0.0, 0.0, 0.3))
    pts = np.vstack([ax.patches[0].get_xy()]
                    + [np.column_stack(line.get_data()) for line in ax.lines])
    plt.close(fig)
    assert footprint_radius() == pytest.approx(np.max(np.hypot(pts[:, 0], pts[:, 1])), rel=1e-12)
    assert safety_distance() == pytest.approx(2 * math.hypot(0.15, 0.75))  # Fukao's R and L


def test_robot_of_reference_selects_one_robot():
    ref = FormationReference(circle(), FormationSpec())
    sel = RobotOfReference(ref, "F2")
    assert sel.n_robots == 1 and sel.names == ("F2",)
    np.testing.assert_array_equal(sel(3.0).pose, ref(3.0).pose[2:3])
    with pytest.raises(ValueError, match="robot"):
        RobotOfReference(ref, "F9")


def test_single_link_chain_is_the_plain_formation():
    spec = wedge(3, 2.5)
    chain = ChainReference(circle(radius=15.0), [("leader", spec)])
    plain = FormationReference(circle(radius=15.0), spec)
    for t in (0.0, 4.3):
        np.testing.assert_allclose(chain(t).pose, plain(t).pose, atol=1e-12)


def test_follower_of_a_follower_sits_at_its_slot_from_that_follower():
    behind = FormationSpec(((2.5, math.pi),))
    chain = ChainReference(circle(radius=15.0), [("leader", wedge(3, 2.5)), ("F1", behind)])
    assert chain.names == ("leader", "F1", "F2", "F3") and chain.parents["F3"] == "F1"
    for t in (0.0, 7.0):
        state = chain(t)
        f1 = state.pose[1]
        # eq. 2's geometry, offset reading: F3's SBC point (d ahead of its axle) is l behind F1
        d = chain.links[1].d
        sbc = state.pose[3, :2] + d * np.array([math.cos(state.theta[3]),
                                                math.sin(state.theta[3])])
        expected = f1[:2] + 2.5 * np.array([math.cos(f1[2] + math.pi), math.sin(f1[2] + math.pi)])
        np.testing.assert_allclose(sbc, expected, atol=1e-9)  # heading ODE tolerance ~1e-10


def test_crossing_slots_are_flagged_and_a_wedge_is_not():
    # F1's slot swings through F2's (0.1 m away) in 4 s: the robots' distance drops far below
    # the 1.53 m safety distance; the same metric on a wedge at 2.5 m stays above it
    crossing = named_formation("collision_circle", change_start=0.0,
                                       change_duration=4.0)
    # the compiled engine (0.6 against 3.4 CPU s for numpy, measured; the same distances to
    # 1e-11 m): what is tested is the metric on a run, the engines' agreement is test_engine's
    run = simulate(crossing, t_final=4.0, dt=2e-3, record_every=10, engine="numba")
    hit = min_inter_robot_distance(run)
    # the robots lag a slot that sweeps half a circle in 4 s, so they miss by more than 0.1 m,
    # but still by less than half the safety distance
    assert hit["min_inter_robot_distance_m"] < 0.5 * safety_distance()
    assert set(hit["pair"]) == {"F1", "F2"}
    assert 2.0 <= hit["time_s"] <= 4.0  # the slots meet at 2 s; the lagging robots after
    safe = simulate(FormationReference(circle(radius=15.0), wedge(5, 2.5)), t_final=1.0,
                    dt=2e-3, record_every=10, engine="numba")
    assert min_inter_robot_distance(safe)["min_inter_robot_distance_m"] > safety_distance()
