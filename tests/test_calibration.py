"""The calibration study (formation_lib.studies.calibration): targets, reproducibility, the batched
evaluation against the notebooks' entry points, and the paper-like configuration's claims."""

import math

import numpy as np
import pytest

from formation_lib.analysis.claims import CLAIMS
from formation_lib.control.pid import PidGains
from formation_lib.studies import calibration as cal


def test_targets_cover_every_claim_with_the_right_kind():
    assert len(cal.TARGETS) == sum(len(c) for c in CLAIMS.values())
    kinds = {t.key: t.kind for t in cal.TARGETS}
    assert kinds["single_no_initial_error:max_position_error_m"] == "reach"
    assert kinds["single_initial_error:max_kinematic_velocity_error"] == "about"
    assert kinds["formation_initial_error:max_position_error_m"] == "bound"


@pytest.mark.parametrize("kind,value,deficit", [
    ("reach", 1.6e-4, 0.0), ("reach", 0.8e-4, 0.0), ("reach", 1.6e-3, 1.0),
    ("reach", 1.6e-5, math.log10(5.0)), ("about", 12.0, 0.0), ("about", 60.0, math.log10(5.0)),
    ("reach", 1e-13, math.log10(0.8e-4 / 1e-8)),  # round-off counts as the 1e-8 floor
    ("bound", 1e-13, 0.0), ("bound", 0.5 * (1 + 1e-12), 0.0), ("bound", math.nan, math.inf)])
def test_deficit_counts_decades_outside_the_band(kind, value, deficit):
    # bands by definition (module docstring): reach [p/2, p], about [p/2, 2p], bound [0, p];
    # the claims' 1e-9 relative slack on a bound that a run starts at
    paper = {"reach": 1.6e-4, "about": 6.0, "bound": 0.5}[kind]
    t = next(t for t in cal.TARGETS if t.kind == kind and t.claim.value == paper)
    assert t.deficit(value) == pytest.approx(deficit, abs=1e-12)


def test_pid_gains_place_the_double_pole():
    # the default PidGains is the 20 rad/s double pole with 10 ms filters
    assert cal.pid_gains(20.0, derivative_filter=0.01) == PidGains()
    g = cal.pid_gains(200.0, derivative_filter=0.002)
    roots = np.roots([1 + g.kd, g.kp, g.ki])
    np.testing.assert_allclose(roots, [-200.0, -200.0], rtol=1e-6)


def test_kanayama_gains_reproduce_the_hand_tuned_defaults():
    s = dict(cal.SOUND_DEFAULT, kinematic_bandwidth=2.0, damping=1.0, speed=0.5)
    assert cal.kanayama_gains(s) == (2.0, 16.0, 8.0)


def test_bad_scenarios_are_named():
    with pytest.raises(ValueError, match="missing"):
        cal.check_scenario({"robot": "kobuki"})
    with pytest.raises(ValueError, match=r"scenario\['start'\] must be one of"):
        cal.check_scenario(dict(cal.SOUND_DEFAULT, start="rolling"))
    with pytest.raises(ValueError, match=r"scenario\['radius'\] must be a finite number > 0"):
        cal.check_scenario(dict(cal.SOUND_DEFAULT, radius=-2.0))
    with pytest.raises(ValueError, match="seed must be an integer"):
        cal.sample_scenarios(3, seed=-1)


def test_sampling_is_reproducible_from_the_seed():
    a = cal.sample_scenarios(30, seed=7)
    assert a == cal.sample_scenarios(30, seed=7)
    assert a != cal.sample_scenarios(30, seed=8)
    assert cal.refine_scenarios(a[:3], 4, seed=1) == cal.refine_scenarios(a[:3], 4, seed=1)
    for s in a:
        assert cal.check_scenario(s) == s


def test_search_table_is_reproducible_from_the_seed():
    # a small search, twice: the same seed gives the same rows and the same printed table
    kw = dict(n=6, seed=3, refine=1, n_each=2, top=2, t_final=5.0)
    a, b = cal.search(**kw), cal.search(**kw)
    assert [r["scenario"] for r in a] == [r["scenario"] for r in b]
    assert cal.format_search_table(a) == cal.format_search_table(b)
    assert cal.format_summary(cal.summarise(a)) == cal.format_summary(cal.summarise(b))
    assert len(a) == 1 + 1 + 6 + 2 * 2  # default, paper-like, sampled, refined


def test_batched_evaluation_matches_the_notebooks_entry_points():
    # evaluate() packs many scenarios into one simulate call; the notebooks run one experiment
    # per call through formation_lib.studies.experiments. Each robot's arithmetic is the same in
    # both
    # (the kernel integrates robots independently), so they agree to round-off; 1e-9 relative
    # also covers the follower headings' integration order.
    scenarios = [dict(cal.PAPER_LIKE), dict(cal.PAPER_LIKE, radius=4.0, start="reference",
                                            follower_heading="reference")]
    rows = cal.evaluate(scenarios, t_final=20.0)
    for s, row in zip(scenarios, rows, strict=True):
        claims = cal.paper_like_claims(cal.paper_like_runs(s, t_final=20.0))
        for t in cal.TARGETS:
            per_robot = [c["reproduced"] for c in claims
                         if c["run"] == t.run and c["quantity"] == t.claim.quantity]
            assert row["values"][t.key] == pytest.approx(max(per_robot), rel=1e-9, abs=1e-15)


def test_paper_like_configuration_meets_its_documented_claims():
    # through the notebooks' entry points, full 60 s runs as in make figures
    rows = cal.paper_like_claims(cal.paper_like_runs(cal.PAPER_LIKE))
    for r in rows:
        if r["holds"] is not None:
            assert r["holds"], f"{r['figure']} {r['robot']} {r['quantity']}: {r['reproduced']}"
    reached = {(r["figure"], r["quantity"]): r["in_band"] for r in rows if r["kind"] != "bound"}
    for (figure, quantity), in_band in reached.items():
        expected = (figure, quantity) not in cal.PAPER_LIKE_SHORTFALLS
        assert in_band == expected, (figure, quantity)


def test_presets_and_sound_default_are_searchable():
    # every preset runs through the batched path; the sound default holds every bound but
    # reaches none of the magnitudes (its Figs. 5 and 12 errors are round-off)
    scenarios = [dict(cal.SOUND_DEFAULT)] + [dict(cal.PAPER_LIKE, robot=name)
                                             for name in ("fukao2000", "kobuki")]
    rows = [dict(r, **cal.assess(r)) for r in cal.evaluate(scenarios, t_final=20.0)]
    assert all(r["status"] == "ok" for r in rows)
    d = rows[0]
    assert d["values"]["single_no_initial_error:max_position_error_m"] < 1e-8
    assert d["deficits"]["single_initial_error:max_kinematic_velocity_error"] > 0


def test_a_refused_scenario_costs_only_itself_in_its_batch():
    # the sweep's retry (formation_lib.studies.sweep, retry=): one group of three Kanayama
    # scenarios on one robot, the middle one's formation needs more than the 15 rad/s limit,
    # so the group's call is refused and each scenario reruns alone. The others equal their
    # own evaluation bit for bit (the compiled kernel integrates robots independently)
    ok = dict(cal.PAPER_LIKE, radius=2.0, speed=0.5)
    bad = dict(ok, speed=1.0)  # the outer follower's wheel reaches 15.5 rad/s at t = 0
    other = dict(ok, kinematic_bandwidth=1.0, start="reference")
    rows = cal.evaluate([ok, bad, other], t_final=1.0)
    assert [r["status"][:10] for r in rows] == ["ok", "infeasible", "ok"]
    assert "above wheel_limit = 15 rad/s" in rows[1]["status"]
    assert all(math.isnan(v) for v in rows[1]["values"].values())
    for k in (0, 2):
        alone = cal.evaluate([[ok, bad, other][k]], t_final=1.0)[0]
        assert alone["values"] == rows[k]["values"]
    assert rows[0]["values"] != rows[2]["values"]
