"""Calibration of the paper's unstated choices against the paper's own numbers.

The paper states magnitudes ("within +-16e-5 m", "around +-6 rad/s") but not the choices that
produce them: start condition, follower reference heading at t = 0, kinematic and PID gains,
the robot, the circle, how the 15 rad/s "limitation" acts. This module searches those choices,
in batches on the compiled engine, for configurations whose runs meet every claim of
:data:`formation_lib.analysis.claims.CLAIMS` *and* reach the magnitudes the paper reports, and
names the claims that no searched configuration meets together.

Targets (:data:`TARGETS`, one per claim)
----------------------------------------
* ``"bound"``: the claim is a bound (``value <= paper``).
* ``"reach"``: a bound that a real transient should nearly reach: ``paper / 2 <= value <=
  paper`` (Figs. 5 and 12's maxima; the paper plots these transients, so they are not
  round-off).
* ``"about"``: a reported magnitude: ``paper / 2 <= value <= 2 paper`` (Fig. 9's "around
  6 rad/s").

A scenario's *deficit* on a target is how many decades its value lies outside the accepted
band (0 inside); its *score* is the sum over the targets. A scenario meets every claim jointly
when its score is 0.

Scenarios
---------
A scenario is a plain dict (JSON-able, so that a sweep API can ship it to workers): see
:data:`SCENARIO_KEYS` for the keys, units and meaning, :data:`SOUND_DEFAULT` for the library's
default configuration written as a scenario, and :data:`SEARCH_SPACE` for the searched values.
:func:`evaluate` runs a list of scenarios and returns one row per scenario; it groups them by
what the compiled kernel cannot batch (robot, PID gains, limiter policy, a PDC design) and runs
each group as one ``simulate(..., record="metrics")`` call for the single robot (two robots per
scenario: without and with initial error) and one for the formations (six robots per
scenario), with per-robot circles, initial errors, wheel speeds and Kanayama gains.

Kanayama gains are set through the linearisation of eq. (12) on a straight path (Kanayama et al.
1990): ``e_y'' + v k_theta e_y' + v^2 k_y e_y = 0``, so a kinematic bandwidth ``omega_k``
[rad/s] and damping ``zeta`` give ``k_y = omega_k^2 / v^2``, ``k_theta = 2 zeta omega_k / v`` and
``k_x = omega_k`` at the circle's speed ``v``. The hand-tuned defaults (2, 16, 8) at 0.5 m/s
are ``omega_k = 2``, ``zeta = 1``. The PID of eq. (24) is set by its closed-loop double pole
``p`` [rad/s] (:func:`pid_gains`, the parametrisation of
:class:`~formation_lib.control.pid.PidGains`).
"""


from __future__ import annotations

from formation_lib.studies.calibration.paper_like import (
    EXPERIMENTS,
    PAPER_FIGURE_STEMS,
    PAPER_LIKE_REASONS,
    PAPER_LIKE_SHORTFALLS,
    format_search_table,
    format_summary,
    format_sweep,
    paper_like_claims,
    paper_like_figure_names,
    paper_like_runs,
    plot_radius_sweep,
    plot_search,
    radius_sweep,
    side_by_side,
    summarise,
)
from formation_lib.studies.calibration.search import (
    PAPER_LIKE,
    SCENARIO_KEYS,
    SEARCH_SPACE,
    SOUND_DEFAULT,
    TARGETS,
    Target,
    aligned_follower_error,
    assess,
    check_scenario,
    evaluate,
    kanayama_gains,
    pid_gains,
    refine_scenarios,
    sample_scenarios,
    search,
)

__all__ = [
    "Target", "TARGETS", "SCENARIO_KEYS", "SOUND_DEFAULT", "SEARCH_SPACE", "PAPER_LIKE",
    "PAPER_LIKE_REASONS", "PAPER_LIKE_SHORTFALLS", "pid_gains", "kanayama_gains",
    "check_scenario", "sample_scenarios",
    "refine_scenarios", "evaluate", "assess", "search", "summarise", "format_search_table",
    "radius_sweep", "format_sweep", "EXPERIMENTS", "plot_radius_sweep", "plot_search",
    "side_by_side",
    "format_summary", "paper_like_runs", "paper_like_claims", "aligned_follower_error",
    "PAPER_FIGURE_STEMS", "paper_like_figure_names",
]
