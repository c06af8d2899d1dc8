"""Where the paper's print cannot be right, and what ``formation_lib`` implements instead.

Each :class:`Erratum` names the equation, what is printed, what is implemented, why, and the
test that shows it. ``REPRODUCTION.md`` lists them; so can a notebook (``ERRATA``).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Erratum", "ERRATA", "OPEN_CHOICES"]


@dataclass(frozen=True)
class Erratum:
    """One correction to the paper.

    Attributes
    ----------
    where : str
        Equation or section.
    printed : str
        What the paper prints.
    implemented : str
        What the library implements.
    why : str
        The evidence.
    test : str
        The tests that check the implemented form (``file::test``, comma-separated; ``"-"``
        for a wording fix, which has nothing to test).
    """

    where: str
    printed: str
    implemented: str
    why: str
    test: str


ERRATA: tuple[Erratum, ...] = (
    Erratum("Eq. (2)", "l = sqrt(psi^2 + (y_lr + y_fr - d sin theta_fr)^2)",
            "y_lr - y_fr - d sin theta_fr", "a sum of two coordinates is not a distance; with the "
            "difference, eq. (3) is exactly the time derivative of eq. (2) (Desai et al. 2001)",
            "tests/test_formation.py::test_eq3_is_the_time_derivative_of_eq2"),
    Erratum("Eq. (4)", "y_fr = y_lr - l sin(theta_l + phi), and no offset d",
            "y_fr = y_lr + l sin(theta_l + phi); three readings of where d enters ('offset' "
            "default, 'rigid', 'direct')", "the minus sign mirrors the bearing of eq. (2); eq. (4) "
            "drops the d of eqs. (2)-(3); only 'offset' and 'rigid' are unicycle references",
            "tests/test_formation.py::test_separation_and_bearing_hold_at_every_time, "
            "tests/test_formation.py::test_direct_reading_is_not_a_unicycle_reference"),
    Erratum("Eq. (5)", "third row [R/(2L), R/(2L)]", "[R/(2L), -R/(2L)]",
            "a differential drive turns with the difference of its wheel speeds; the print "
            "turns while driving straight and not when spinning on the spot",
            "tests/test_models.py::test_equal_wheel_speeds_drive_straight_opposite_ones_spin_"
            "on_the_spot"),
    Erratum("Eq. (9), V-bar", "[[0, +R^2/(2L^2) m_c d w], [+R^2/(2L^2) m_c d w, 0]]",
            "[[0, c], [-c, 0]] with c = R^2/(2L) m_c d w",
            "derived from the Lagrangian with the rolling and no-slip constraints (sympy); the "
            "print's entry has units kg m/s instead of kg m^2/s, and a symmetric V-bar makes a "
            "torque-free robot gain energy (x7e27 in 5 s)",
            "tests/test_dynamics_derivation.py::test_derived_velocity_terms_equal_library_v_bar_"
            "times_eta, tests/test_dynamics_derivation.py::test_paper_v_bar_disagrees_with_"
            "derivation, tests/test_dynamics_derivation.py::test_units_of_paper_v_bar_entry_are_"
            "wrong"),
    Erratum("Eq. (10)", "rotation row 2 = [sin, cos, 0]", "[-sin, cos, 0] (Kanayama 1990)",
            "the printed matrix has determinant cos(2 theta) and is singular at 45 deg; eq. (11) "
            "follows only from the rotation",
            "tests/test_errors.py::test_paper_printed_rotation_is_not_a_rotation, "
            "tests/test_errors.py::test_posture_error_is_reference_seen_from_the_robot"),
    Erratum("Eqs. (13), (16)", "A[1,2] = v_r sin e_theta; B[0,1] = v_r",
            "A[1,2] = v_r sinc(e_theta) (so that A e contains v_r sin e_theta); B[0,1] = "
            "v_r e_y^2", "substituting eq. (12) into eq. (11) (sympy)",
            "tests/test_pdc.py::test_pdc_model_is_eq11_under_feedforward_plus_feedback, "
            "tests/test_pdc.py::test_literal_substitution_of_eq12_into_eq11"),
    Erratum("Eqs. (14)-(15)", "r = 3 rules for three premises",
            "2^p rules by sector nonlinearity: 8 for the PDC design's three varying premises "
            "(32 for the literal reading's exact model)", "each varying premise splits every rule "
            "in two (Tanaka & Wang 2001, Sec. 2.2); with 3 rules the blend is not exact",
            "tests/test_fuzzy.py::test_rule_count_is_two_to_the_varying_premises, "
            "tests/test_pdc.py::test_rule_counts, "
            "tests/test_pdc.py::test_blended_pdc_model_equals_the_nonlinear_one_on_random_points"),
    Erratum("Eq. (17)", "u_k = -h F_m (no error term)", "u = -sum_m h_m(z) F_m e",
            "F = M X^-1 is a matrix and must act on the error (PDC, Tanaka & Wang 2001)",
            "tests/test_pdc.py::test_pdc_controller_is_vectorised_and_feeds_forward"),
    Erratum("Eq. (18)", "one condition per rule, no cross terms",
            "Tanaka-Wang conditions for every rule and every pair i < j, decay rate alpha, "
            "explicit margins", "without the pair terms the LMIs do not imply stability of the "
            "blended loop; in the paper-literal reading they are feasible without and infeasible "
            "with the pair terms, by a margin clearly away from zero for every bound on cond(X) "
            "and by a dual certificate re-checked with numpy (the structural one: v = (0, 0, 1) "
            "has v^T A(0) = 0 and v^T B(0) = 0 at the exact memberships of e = 0)",
            "tests/test_pdc.py::test_pdc_certificate_blocks_have_the_right_sign, "
            "tests/test_lmi.py::test_recheck_uses_numpy_and_names_the_block, "
            "tests/test_literal_certificate.py::test_solver_certificate_rechecked_with_numpy, "
            "tests/test_literal_certificate.py::test_structural_certificate_has_its_analytic_"
            "value"),
    Erratum("Eqs. (13)-(17), as a design", "the gains (k_x, k_y, k_theta) as the fuzzy input",
            "kept as 'paper-literal' for the record; the figures use the T-S PDC tracking law "
            "v = v_r cos e_theta + v_b, w = w_r + w_b", "B(e) vanishes at e = 0, so the gains act "
            "only at second order: the closed loop's Jacobian at e = 0 has eigenvalues 0, +-j w_r "
            "whatever the gains, and from (0, -0.5, 0) it keeps about 0.1 m of error",
            "tests/test_pdc.py::test_literal_blend_at_zero_has_no_input_matrix, "
            "tests/test_pdc.py::test_literal_reading_verdict"),
    Erratum("Eq. (22)", "half-track written b", "b = L (the L of eqs. 5 and 9)",
            "the same robot; eq. (22) is the inverse of the corrected eq. (5)",
            "tests/test_models.py::test_body_velocity_and_wheel_speeds_are_inverse"),
    Erratum("Eq. (24)", "u_dyn = K_r eta_dot + ...", "K_r times the *reference* wheel "
            "acceleration u_r_dot", "a feed-forward term acts on the reference; the measured "
            "eta_dot on the right would make the law implicit; u_r_dot is estimated by a "
            "10 ms filtered difference (formation_lib.control.pid)",
            "tests/test_simulate.py::test_wheel_loop_is_the_exact_linear_pid_response"),
    Erratum("Sec. III", "linear velocity limitation is 15 rad/s, angular +-15 rad/s",
            "each wheel-speed reference limited to |phi_dot| <= 15 rad/s, both wheels scaled "
            "together so the turning radius is kept", "rad/s is a wheel speed; the abstract "
            "says the velocity reference of the dynamic robot is limited",
            "tests/test_models.py::test_saturation_never_exceeds_limit_and_keeps_turning_radius, "
            "tests/test_simulate.py::test_fig8_claim_initial_lateral_"
            "error_converges"),
    Erratum("Sec. III, Fig. 5 text", "orientation within +-4e-5 rad/s", "rad",
            "an orientation error is an angle", "-"),
    Erratum("Figs. 6 and 7 captions", "Fig. 6 'with initial error', Fig. 7 'without initial "
            "error'", "Fig. 6 is the run without, Fig. 7 the run with initial error",
            "the surrounding text describes them the other way round", "-"),
)
"""Corrections, in the order of the paper."""


OPEN_CHOICES: tuple[tuple[str, str, str], ...] = (
    ("robot parameters", "Fukao, Nakagawa, Adachi (2000): R = 0.15 m, L = 0.75 m, d = 0.3 m, "
     "m_c = 30 kg, m_w = 1 kg, I_c = 15.625, I_w = 0.005, I_m = 0.0025 kg m^2",
     "formation_lib.robot.params.RobotParams"),
    ("circle", "radius 2 m, 0.5 m/s, clockwise, centred at the origin, starting at the top "
     "heading +x", "formation_lib.reference.curves.circle"),
    ("kinematic gains (Kanayama)", "k_x = 2 1/s, k_y = 16 1/m^2, k_theta = 8 1/m: lateral "
     "natural frequency 2 rad/s, damping 1 at 0.5 m/s",
     "formation_lib.control.kanayama.KanayamaGains"),
    ("dynamic gains", "K_r = 1, K_p = 42 1/s, K_i = 420 1/s^2, K_d = 0.05: double pole at "
     "-20 rad/s; derivative filters 10 ms", "formation_lib.control.pid.PidGains"),
    ("reference acceleration for the feed-forward", "filtered difference (10 ms) of the "
     "limited wheel reference", "formation_lib.control.pid"),
    ("wheel-speed limiter", "both wheels scaled by one factor (turning radius kept)",
     "formation_lib.robot.kinematics.saturate_wheel_speeds"),
    ("integration", "fixed-step RK4, dt = 1 ms", "formation_lib.sim.simulate"),
    ("initial wheel speeds", "the reference's nominal wheel speeds (a robot already moving); "
     "from rest is reported too", "formation_lib.sim.simulate.simulate"),
    ("initial error", "each robot placed at the given error in its own error frame (eq. 10)",
     "formation_lib.robot.posture.pose_from_error"),
    ("kinematic controller for the figures", "T-S PDC (reading 3): 8 rules over |e_x|, |e_y| "
     "<= 0.75 m, |e_theta| <= 1 rad, v_r in [0.2, 0.8] m/s, w_r = -0.25 rad/s; decay rate "
     "0.15 1/s; input bound from the 15 rad/s limit", "formation_lib.control.pdc.design_pdc"),
    ("separation-bearing reading", "'offset': the SBC point is the follower's point d = 0.3 m "
     "ahead of its axle (Desai et al. 2001); heading integrated from its steady value",
     "formation_lib.reference.formation.FormationReference"),
    ("steady value, settling time", "max over the last 20 % of the run; first time after which "
     "the position error stays within max(2 % of its initial value, 4e-3 m)",
     "formation_lib.analysis.metrics"),
)
"""(choice, value, where) for every quantity the paper does not give."""
