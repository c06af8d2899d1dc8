"""How a notebook run is labelled against the paper's scenario (studies/paper_scenario.py):
which parameters differ, the scenario line, the figure titles and the claims report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formation_lib.studies import experiments
from formation_lib.studies.paper_scenario import (
    FIGURE_NUMBERS,
    PAPER_SCENARIO,
    claims_report,
    differences,
    figure_title,
    scenario_line,
)

PAPER = PAPER_SCENARIO["single_initial_error"]


def test_differences_name_only_what_differs():
    assert differences("single_initial_error", dict(PAPER)) == {}
    # equal values of other types (int for float, tuple or array for list) are the same
    same = dict(PAPER, t_final=60, initial_error=np.array([0.0, -0.5, 0.0]))
    assert differences("single_initial_error", same) == {}
    other = dict(PAPER, radius=3.0, initial_error=(0.0, -0.3, 0.0), dt=5e-4)
    diffs = differences("single_initial_error", other)
    # dt is a numerical setting, not part of the scenario
    assert set(diffs) == {"radius", "initial_error"}
    assert diffs["radius"] == (3.0, 2.0)
    with pytest.raises(ValueError, match=r"claims_key must be one of .*got 'single'"):
        differences("single", PAPER)


def test_scenario_line_says_whether_the_claims_are_judged():
    assert scenario_line("single_initial_error", PAPER) == (
        "scenario: the paper's (Fig. 7, Fig. 8, Fig. 9, Fig. 10); its claims are judged below")
    line = scenario_line("formation_initial_error", dict(PAPER, radius=3.0, speed=0.4))
    assert line == ("scenario: NOT the paper's (radius = 3 m (paper's: 2 m), speed = 0.4 m/s "
                    "(paper's: 0.5 m/s)); the paper's claims (Fig. 11b, Fig. 13, Fig. 14) are "
                    "shown beside this run's numbers but not judged")


@pytest.mark.parametrize("claims_key", sorted(FIGURE_NUMBERS))
def test_figure_titles_carry_the_paper_number_and_what_differs(claims_key):
    params = dict(PAPER_SCENARIO[claims_key])
    for key, number in FIGURE_NUMBERS[claims_key].items():
        title = figure_title(claims_key, key=key, caption="caption", parameters=params)
        assert title == f"{number}: caption"
        other = figure_title(claims_key, key=key, caption="caption",
                             parameters=dict(params, t_final=20.0))
        # not the paper's figure: "as Fig. N", the difference on its own line
        assert other == f"as {number}: caption\n[t_final = 20 s]"
    unknown = figure_title(claims_key, key="unknown", caption="caption", parameters=params)
    assert unknown == "caption"


def _report(tmp_path, parameters):
    result = experiments.single_robot_run((0.0, -0.5, 0.0), t_final=2.0, controller="kanayama")
    text = claims_report(result, "single_initial_error", run_name="r", parameters=parameters,
                         output_dir=tmp_path)
    return text, json.loads((tmp_path / "metrics" / "r.json").read_text())


def test_claims_report_judges_only_the_papers_scenario(tmp_path):
    paper_text, paper = _report(tmp_path, dict(PAPER))
    assert "ANOTHER SCENARIO" not in paper_text and "not judged" not in paper_text
    assert "(magnitude)" in paper_text  # the column the other scenario replaces
    assert paper["scenario"] == {"paper": True, "differs": {}}
    # judged: a verdict wherever the claim has one (a "~ 6" reading has none)
    assert paper["claims"] and all(row["judged"] for row in paper["claims"])
    assert any(row["holds"] is not None for row in paper["claims"])
    other_text, other = _report(tmp_path, dict(PAPER, controller="kanayama", t_final=2.0))
    head = other_text.split("\n\n", 1)[1].splitlines()[0]  # after the certification status
    assert head == ("ANOTHER SCENARIO (t_final = 2 s (paper's: 60 s), controller = kanayama "
                    "(paper's: pdc)): the paper's claims are not judged for it; its numbers "
                    "are shown beside them.")
    assert "not judged" in other_text and "(magnitude)" not in other_text  # the column head
    assert other["scenario"] == {"paper": False, "differs": {
        "t_final": {"given": 2.0, "paper": 60.0},
        "controller": {"given": "kanayama", "paper": "pdc"}}}
    assert all(row["judged"] is False and row["holds"] is None for row in other["claims"])
    with pytest.raises(ValueError, match=r"claims_key must be one of .*got 'nope'"):
        claims_report(None, "nope", run_name="r", parameters=PAPER, output_dir=tmp_path)
