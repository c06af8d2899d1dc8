"""Scenario-adaptive certified designs and their printable status (issue 10, item 1)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from formation_lib.control.adaptive import ALPHA_TOL, reference_velocities
from formation_lib.control.conditions import VELOCITY_TOL, Region, input_bound
from formation_lib.control.factory import make_controller
from formation_lib.control.kanayama import Kanayama
from formation_lib.control.kanayama_lmi import CertifiedKanayama
from formation_lib.control.pdc import PdcSpec, _pdc_problem, design_pdc, pdc_rules
from formation_lib.control.stored import stored_design
from formation_lib.reference.curves import ReferenceState, circle
from formation_lib.studies import experiments


def test_followers_of_the_default_formation_are_certified_at_t0():
    # the bug: F1/F2 turn at -0.25000000000000006 rad/s, the region holds -0.25 exactly
    design = design_pdc()
    state = experiments.formation_reference()(0.0)
    assert state.w[1] != -0.25  # the round-off is really there
    assert np.all(design.certifies(np.array([[0.0, -0.5, 0.0]] * 3), state.v, state.w))
    # and a velocity really outside (by 1e-3 rad/s) is still refused
    assert not design.certifies(np.array([0.0, -0.5, 0.0]), 0.5, -0.251)


def test_velocity_tolerance_keeps_the_certificate():
    # VELOCITY_TOL's claim: the default design's X and gains still satisfy every stability
    # block (18) when the region's velocity ranges are widened by the tolerance on each side
    design = design_pdc()
    r = design.region
    wide = dataclasses.replace(r, v_r=(r.v_r[0] - VELOCITY_TOL, r.v_r[1] + VELOCITY_TOL),
                               w_r=(r.w_r[0] - VELOCITY_TOL, r.w_r[1] + VELOCITY_TOL))
    spec = dataclasses.replace(design.spec, region=wide)
    problem = _pdc_problem(spec, pdc_rules(wide), input_bound(wide, spec.robot, 15.0, None))
    # the widened region's 16 rules differ from the design's 8; give every rule the gain of the
    # design rule at the same (v_r sinc, e_x, e_y) corner (w_r is the only new premise)
    F = [design.F[k % design.rules.n_rules] for k in range(pdc_rules(wide).n_rules)]
    margins = problem.recheck(design.X, F, design.alpha)
    stability = [m.margin for m in margins if m.block.family.startswith("stability")]
    assert min(stability) > 0.0


def test_default_controllers_unchanged_and_printable():
    pdc = make_controller("pdc")
    # the default design: the committed one (same spec, certificate re-checked on loading)
    assert pdc.design.spec == PdcSpec() and pdc.design is stored_design(PdcSpec())
    text = str(pdc.certification)
    assert text.startswith("certification (pdc): certified from this initial error")
    assert "requested 0.15 1/s, certified 0.15 1/s" in text
    assert str(pdc.design) == text  # every design object prints its status
    lmi = make_controller("kanayama-lmi")
    assert isinstance(lmi, CertifiedKanayama) and isinstance(lmi, Kanayama)
    assert lmi.design.P.shape == (3, 3) and lmi.design.alpha > 0
    assert str(lmi.certification).startswith(
        "certification (kanayama-lmi): certified from this initial error")
    # the compiled engine's path is kept: the same tables as the bare Kanayama law
    bare = Kanayama(lmi.design.gains).compiled_form(3)
    ours = lmi.compiled_form(3)
    assert ours.kind == bare.kind and np.array_equal(ours.gains, bare.gains)


def test_largest_certifiable_rate_below_the_request():
    # radius 2 m at 0.2 m/s (w_r = -0.1 rad/s): 0.15 1/s is not certifiable from (0, -0.5, 0)
    with pytest.warns(UserWarning, match=r"decay rate lowered: requested alpha = 0\.15 1/s"):
        ctrl = make_controller("pdc", reference=circle(radius=2.0, speed=0.2), t_final=10.0,
                               initial_error=(0.0, -0.5, 0.0))
    d, status = ctrl.design, ctrl.certification
    assert status.certified and 0.0 < d.alpha < 0.15
    assert "not certifiable from this initial error" in status.note
    # largest: one bisection step above it is infeasible on the same region and start
    spec = dataclasses.replace(d.spec, alpha=d.alpha + 2 * ALPHA_TOL)
    mu = input_bound(spec.region, spec.robot, spec.wheel_limit, spec.mu)
    assert not _pdc_problem(spec, pdc_rules(spec.region), mu).is_feasible(d.alpha + 2 * ALPHA_TOL)


def test_a_lowered_decay_rate_warns_and_the_status_says_so():
    # alpha = 100 1/s is far above anything the default region certifies from (0, -0.5, 0)
    with pytest.warns(UserWarning) as caught:
        ctrl = make_controller("pdc", alpha=100.0)
    (warning,) = [w for w in caught if "decay rate lowered" in str(w.message)]
    certified = ctrl.design.alpha
    assert 0.0 < certified < 100.0
    assert str(warning.message).startswith(
        f"decay rate lowered: requested alpha = 100 1/s, certified {certified:.3g} 1/s")
    assert warning.filename == __file__  # points at the caller of make_controller
    assert ctrl.certification.lowered
    assert (f"decay rate: requested 100 1/s, certified {certified:.3g} 1/s (lowered"
            in str(ctrl.certification))
    # a rate that is certifiable as requested is not lowered, and says nothing
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plain = make_controller("pdc", alpha=0.1)
    assert not plain.certification.lowered and "lowered" not in str(plain.certification)


def test_designs_and_controllers_print_a_short_summary():
    for ctrl in (make_controller("pdc"), make_controller("kanayama-lmi")):
        d = ctrl.design
        for text in (repr(d), repr(ctrl)):
            # one line: the dataclass repr wrote ~60 block margins and the matrices on one line
            assert "\n" not in text and len(text) < 160, text
            assert f"alpha = {d.alpha:.3g} 1/s" in text
        worst = min(d.margins, key=lambda bm: bm.margin)
        assert f"smallest margin {worst.margin:.3g} ({worst.block.describe()})" in repr(d)
        # the margins on request, one block per line
        lines = d.summary(margins=True).splitlines()
        assert lines[0] == repr(d) and len(lines) == 1 + len(d.margins)
        assert lines[1:] == [f"  {bm.block.describe()}: {bm.margin:.3g}" for bm in d.margins]
        assert str(d) == str(d.certification())  # print(design): the status, as before


def test_region_covers_every_robot_over_the_run():
    ref = experiments.formation_reference(radius=5.0, speed=1.0)
    vel = reference_velocities(ref, 30.0)
    ctrl = make_controller("pdc", reference=ref, t_final=30.0, initial_error=(0.0, -0.5, 0.0))
    region = ctrl.design.region
    for t in np.linspace(0.0, 30.0, 31):
        s = ref(float(t))
        assert np.all(region.contains(np.zeros((3, 3)), s.v, s.w))
    assert region.covers(vel.v_r, vel.w_r)
    # an explicit region that does not cover the run is refused by name
    with pytest.raises(ValueError, match="does not cover the reference velocities"):
        make_controller("pdc", reference=ref, t_final=30.0, region=Region())
    with pytest.raises(ValueError, match="t_final"):
        make_controller("pdc", reference=ref)


class _Stopping:
    """A reference whose second robot's speed reaches 0 at t = 1 s."""

    n_robots = 2
    names = ("leader", "slow")

    def __call__(self, t):
        v = np.array([0.5, 0.5 * (1.0 - t)])
        z = np.zeros(2)
        return ReferenceState(x=z, y=z, theta=z, v=v, w=z, v_dot=z, w_dot=z)


def test_a_request_no_design_can_meet_raises_with_the_reason():
    with pytest.raises(ValueError, match=r"robot 'slow' has reference speed v_r = 0 m/s at "
                                         r"t = 1 s.*need v_r > 0"):
        make_controller("pdc", reference=_Stopping(), t_final=1.0)


def test_uncertified_start_is_said_so_in_the_notebook_report(tmp_path):
    # (0.5, 0.5, 0.5) from a circle of radius 0.5 m at 0.8 m/s: too little wheel margin
    # (mu = 0.25 m/s) for any certified set to hold the start
    res = experiments.single_robot_run((0.5, 0.5, 0.5), t_final=2.0, dt=2e-3, radius=0.5,
                                       speed=0.8, controller="pdc")
    text = experiments.report(res, "single_initial_error", run_name="u", parameters={},
                              output_dir=tmp_path)
    assert text.splitlines()[0] == "certification (pdc): not certified from this initial error"
    assert "designed without LMI (19)" in text
    text = experiments.report(experiments.single_robot_run((0.0, -0.5, 0.0), t_final=2.0,
                                                           controller="kanayama"),
                              "single_initial_error", run_name="k", parameters={},
                              output_dir=tmp_path)
    assert text.splitlines()[0] == "certification (kanayama): not certified (no LMI certificate)"
