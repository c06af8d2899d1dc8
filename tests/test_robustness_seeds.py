"""The robustness study judges a noisy case over several noise realisations: its verdict is
every realisation's, not one draw's (formation_lib.studies.robustness, module docstring)."""

from __future__ import annotations

import pytest

from formation_lib.studies.robustness import _claims, robustness_study

# one controller, no mismatch plants: the sampled and combined cases only, 2 s at 2 ms
TINY = dict(controllers=("kanayama",), n_sample=0, sweep_points=0, corners=False,
            noise_levels=(0.0, 0.2), control_periods=(0.05,), t_final=2.0, dt=2e-3, seed=11,
            engine="numba")


def test_a_noisy_case_is_its_worst_realisation_and_realisation_0_is_the_one_draw_study():
    one = robustness_study(**TINY, noise_realisations=1)
    four = robustness_study(**TINY, noise_realisations=4)
    assert [c.label for c in one.cases] == [c.label for c in four.cases]
    for a, b in zip(one.cases, four.cases, strict=True):
        if b.wheel_speed_noise == 0 or b.status == "diverged":
            assert b.realisations == () and a.metrics == b.metrics
            continue
        assert len(b.realisations) == 4 and len(set(b.realisations)) == 4  # 4 streams
        # realisation 0 is the robot of the one-realisation batch: the compiled kernel
        # integrates robots independently and robot r's noise depends on (key, r) only
        assert b.realisations[0] == a.metrics["steady_position_error_m"]
        assert b.metrics["steady_position_error_m"] in b.realisations
        inside = [e <= 0.01 for e in b.realisations]
        # converged only if every realisation is (the heading box is checked too)
        assert b.status != "converged" or all(inside)
        if not all(inside):
            assert b.status == "not converged"


def test_the_claims_say_over_how_many_realisations():
    study = robustness_study(**TINY, noise_realisations=3)
    rows = [r for r in _claims(study) if "noise 0.2" in r["quantity"] or "combined" in
            r["quantity"]]
    judged = [r for r in rows if "outcome" in r["quantity"] and r["value"] != "diverged"]
    assert judged and all("over 3 noise realisations" in r["quantity"] and
                          r["claim"].endswith("in every realisation") for r in judged)


def test_noise_realisations_is_checked_by_name():
    with pytest.raises(ValueError, match="noise_realisations"):
        robustness_study(**TINY, noise_realisations=0)


def test_a_noisy_case_s_peak_wheel_speed_is_the_highest_of_its_realisations():
    # the peak-wheel claim is a bound, so it is judged on the highest peak; the case's other
    # metrics are the worst-error realisation's, which need not have the highest peak
    one = robustness_study(**TINY, noise_realisations=1)
    four = robustness_study(**TINY, noise_realisations=4)
    noisy = [(a, b) for a, b in zip(one.cases, four.cases, strict=True)
             if b.wheel_speed_noise > 0 and b.status != "diverged"]
    assert noisy
    for a, b in noisy:
        assert len(b.realisation_peaks) == 4
        # realisation 0 is the one-draw study's robot (test above), its peak included
        assert b.realisation_peaks[0] == a.metrics["max_wheel_speed_rad_s"]
        assert b.metrics["max_wheel_speed_rad_s"] == max(b.realisation_peaks)
    # the case that makes the rule matter: the worst-error realisation is not the highest peak
    assert any(b.realisation_peaks[b.realisations.index(b.metrics["steady_position_error_m"])]
               < max(b.realisation_peaks) for _, b in noisy)
