# The paper, equation by equation: every numbered equation of the paper and every erratum of
# formation_lib.analysis.errata.ERRATA, mapped to the code that implements it and the test that
# checks it. Rendered into docs/ as "The paper, equation by equation" (make docs); checked by
# tests/test_equation_map.py (an equation number of the paper without an entry, an erratum
# without an entry, or an entry naming a symbol or test that does not exist fails it).
#
# implemented: dotted names importable from formation_lib (module, then attributes).
#   Prefer the stable public names (formation_lib.<layer>.<module>.<name>); when a symbol is
#   renamed or moved, change it here (the test names the entry).
# tests: tests/<file>.py::<test function> (a parametrised test by its function name).
# The errata's tests are the ones formation_lib.analysis.errata.ERRATA names; an entry below
# only adds the implementing symbols (and, optionally, more tests).

equations:
  - number: 1
    what: the leader's virtual reference, posture P_lr and velocities u_lr = (v_lr, w_lr)
    implemented:
      - formation_lib.reference.curves.circle
      - formation_lib.reference.curves.ReferenceState
    tests:
      - tests/test_formation.py::test_exact_readings_are_unicycle_references
      - tests/test_engine.py::test_closed_forms_reproduce_the_paths
    note: any smooth curve gives the exact unicycle reference (pose, v, w and their rates).
  - number: 2
    what: separation l_lf and bearing phi_lf of a follower from the leader (SBC)
    implemented:
      - formation_lib.reference.formation.separation_bearing
    tests:
      - tests/test_formation.py::test_separation_and_bearing_hold_at_every_time
      - tests/test_formation.py::test_eq3_is_the_time_derivative_of_eq2
    note: corrected (see the erratum for Eq. (2)).
  - number: 3
    what: SBC kinematics, the rates of l_lf and phi_lf, and theta_fr' = w_fr
    implemented:
      - formation_lib.reference.formation.FormationReference.followers
    tests:
      - tests/test_formation.py::test_eq3_is_the_time_derivative_of_eq2
      - tests/test_formation.py::test_offset_reading_satisfies_eq3_with_l_and_phi_held
  - number: 4
    what: the follower's virtual reference position and heading from l_lf and phi_lf
    implemented:
      - formation_lib.reference.formation.FormationReference
      - formation_lib.reference.formation.FormationReference.sbc_points
    tests:
      - tests/test_formation.py::test_separation_and_bearing_hold_at_every_time
      - tests/test_formation.py::test_offset_heading_integral_matches_the_closed_form_on_a_circle
    note: three readings of where d enters ("offset", "rigid", "direct"); see the erratum.
  - number: 5
    what: forward kinematics, pose rate from the wheel speeds
    implemented:
      - formation_lib.robot.kinematics.body_velocity
      - formation_lib.robot.kinematics.unicycle_kinematics
    tests:
      - tests/test_models.py::test_equal_wheel_speeds_drive_straight_opposite_ones_spin_on_the_spot
      - tests/test_models.py::test_unicycle_kinematics_integrates_to_the_analytic_arc
    note: corrected third row (see the erratum for Eq. (5)).
  - number: 6
    what: the generalised coordinates q = (x, y, theta, phi_R, phi_L)
    implemented:
      - formation_lib.sim.simulate.ClosedLoop
    tests:
      - tests/test_dynamics_derivation.py::test_s_spans_the_admissible_velocities
      - tests/test_dynamics_derivation.py::test_derived_equations_do_not_depend_on_pose
    note: the simulated state holds the pose and the wheel speeds; the wheel angles are not
      integrated because nothing in eqs. (8)-(9) depends on them (the derivation shows it).
  - number: 7
    what: the wheel speeds eta = (phi_R', phi_L')
    implemented:
      - formation_lib.sim.result.SimulationResult
      - formation_lib.robot.kinematics.wheel_speeds
    tests:
      - tests/test_simulate.py::test_full_loop_matches_solve_ivp
  - number: 8
    what: the Lagrange dynamics M-bar eta' + V-bar eta = B-bar tau
    implemented:
      - formation_lib.robot.dynamics.forward_dynamics
    tests:
      - tests/test_dynamics_derivation.py::test_derived_velocity_terms_equal_library_v_bar_times_eta
      - tests/test_models.py::test_torque_free_robot_conserves_kinetic_energy
  - number: 9
    what: M-bar, V-bar and B-bar of the dynamics
    implemented:
      - formation_lib.robot.dynamics.mass_matrix
      - formation_lib.robot.dynamics.coriolis_matrix
      - formation_lib.robot.params.mass_matrix_entries
      - formation_lib.robot.params.coriolis_entry
    tests:
      - tests/test_dynamics_derivation.py::test_derived_m_bar_equals_library
      - tests/test_dynamics_derivation.py::test_paper_v_bar_disagrees_with_derivation
      - tests/test_dynamics_derivation.py::test_units_of_library_v_bar_entry_are_kg_m2_per_s
    note: V-bar corrected (see the erratum for Eq. (9)).
  - number: 10
    what: the posture error p_e = (e_x, e_y, e_theta) in the robot's frame
    implemented:
      - formation_lib.robot.posture.posture_error
      - formation_lib.robot.posture.pose_from_error
    tests:
      - tests/test_errors.py::test_posture_error_is_reference_seen_from_the_robot
      - tests/test_errors.py::test_paper_printed_rotation_is_not_a_rotation
    note: corrected rotation (see the erratum for Eq. (10)).
  - number: 11
    what: the kinematic error model, p_e' as a function of the reference and the command
    implemented:
      - formation_lib.robot.posture.error_dynamics
    tests:
      - tests/test_errors.py::test_error_dynamics_match_finite_differences
      - tests/test_pdc.py::test_eq11_matches_the_library_error_dynamics
  - number: 12
    what: Kanayama's tracking law u_d = (v_r cos e_theta + k_x e_x, w_r + k_y v_r e_y + k_theta v_r sin e_theta)
    implemented:
      - formation_lib.control.kanayama.Kanayama
      - formation_lib.control.kanayama.KanayamaGains
    tests:
      - tests/test_controllers.py::test_zero_error_gives_reference_velocities
      - tests/test_controllers.py::test_linearisation_matches_kanayama_characteristic_polynomial
      - tests/test_controllers.py::test_kanayama_lyapunov_derivative
  - number: 13
    what: eq. (12) substituted into eq. (11), p_e' = A p_e + B u_k with the gains as input
    implemented:
      - formation_lib.control.literal.literal_error_model
      - formation_lib.control.kanayama_lmi.kanayama_error_model
      - formation_lib.control.pdc.pdc_error_model
    tests:
      - tests/test_pdc.py::test_literal_substitution_of_eq12_into_eq11
      - tests/test_pdc.py::test_library_models_equal_the_nonlinear_dynamics
    note: entries of A and B corrected (see the erratum for Eqs. (13), (16)).
  - number: 14
    what: the T-S fuzzy closed loop, a membership-weighted blend of the rules' models
    implemented:
      - formation_lib.control.fuzzy.SectorRules
      - formation_lib.control.fuzzy.SectorRules.memberships
      - formation_lib.control.fuzzy.SectorRules.blend
    tests:
      - tests/test_fuzzy.py::test_memberships_are_a_partition_of_unity
      - tests/test_pdc.py::test_blended_pdc_model_equals_the_nonlinear_one_on_random_points
  - number: 15
    what: the premise variables z = (e_x, e_y, sin e_theta)
    implemented:
      - formation_lib.control.literal.literal_premises
      - formation_lib.control.pdc.pdc_premises
      - formation_lib.control.fuzzy.Premise
    tests:
      - tests/test_fuzzy.py::test_rule_count_is_two_to_the_varying_premises
      - tests/test_pdc.py::test_rule_counts
    note: 2^p rules, not 3 (see the erratum for Eqs. (14)-(15)).
  - number: 16
    what: the rule matrices A_m and B_m at the premises' bounds
    implemented:
      - formation_lib.control.literal.literal_rules
      - formation_lib.control.pdc.pdc_rules
      - formation_lib.control.kanayama_lmi.kanayama_rules
    tests:
      - tests/test_pdc.py::test_blended_kanayama_and_literal_models_are_exact
      - tests/test_fuzzy.py::test_blend_reproduces_a_multi_affine_function_exactly
  - number: 17
    what: the PDC law, u_k = -sum_m h_m(z) F_m e
    implemented:
      - formation_lib.control.pdc.PdcController
      - formation_lib.control.pdc.PdcController.feedback
      - formation_lib.control.literal.LiteralPdcController.gains
    tests:
      - tests/test_pdc.py::test_pdc_controller_is_vectorised_and_feeds_forward
      - tests/test_pdc.py::test_full_loop_converges_from_the_papers_initial_error
    note: acts on the error (see the erratum for Eq. (17)).
  - number: 18
    what: the stability LMIs of the PDC design
    implemented:
      - formation_lib.control.pdc.design_pdc
      - formation_lib.control.literal.design_literal
      - formation_lib.control.lmi.LmiProblem
    tests:
      - tests/test_pdc.py::test_pdc_certificate_blocks_have_the_right_sign
      - tests/test_pdc.py::test_literal_reading_verdict
      - tests/test_lmi.py::test_state_feedback_design_meets_the_decay_rate
    note: with the Tanaka-Wang pair terms and a decay rate (see the erratum for Eq. (18)).
  - number: 19
    what: the initial-condition LMI, e(0) inside the certified level set e^T X^-1 e <= 1
    implemented:
      - formation_lib.control.pdc.PdcSpec
      - formation_lib.control.pdc.design_pdc
    tests:
      - tests/test_pdc.py::test_pdc_certificate_blocks_have_the_right_sign
      - tests/test_pdc.py::test_uncertified_start_is_reported
  - number: 20
    what: the input-bound LMI, the feedback part of the wheel references below mu
    implemented:
      - formation_lib.control.conditions.input_bound
      - formation_lib.control.pdc.design_pdc
    tests:
      - tests/test_pdc.py::test_pdc_certificate_blocks_have_the_right_sign
      - tests/test_pdc.py::test_infeasible_input_bound_raises_and_names_the_family
  - number: 21
    what: the output (region) LMI, the level set inside the box where the T-S model is exact
    implemented:
      - formation_lib.control.conditions.Region
      - formation_lib.control.pdc.design_pdc
    tests:
      - tests/test_pdc.py::test_pdc_certificate_blocks_have_the_right_sign
      - tests/test_certification.py::test_region_covers_every_robot_over_the_run
  - number: 22
    what: the wheel-speed references u_r from (v_d, w_d)
    implemented:
      - formation_lib.robot.kinematics.wheel_speeds
      - formation_lib.robot.kinematics.saturate_wheel_speeds
    tests:
      - tests/test_models.py::test_body_velocity_and_wheel_speeds_are_inverse
      - tests/test_models.py::test_wheel_speeds_match_rigid_body_velocity_of_the_wheel_centres
      - tests/test_models.py::test_saturation_never_exceeds_limit_and_keeps_turning_radius
    note: b is the half-track L; the limiter scales both wheels (see the errata).
  - number: 23
    what: the wheel-speed error e_d = u_r - eta (the dynamic velocity error)
    implemented:
      - formation_lib.sim.result.SimulationResult
    tests:
      - tests/test_simulate.py::test_wheel_loop_is_the_exact_linear_pid_response
  - number: 24
    what: the computed-torque PID, tau = B-bar^-1 (M-bar u_dyn + V-bar eta)
    implemented:
      - formation_lib.control.pid.computed_torque
      - formation_lib.control.pid.PidGains
    tests:
      - tests/test_simulate.py::test_wheel_loop_is_the_exact_linear_pid_response
      - tests/test_controllers.py::test_default_pid_is_critically_damped_at_20_rad_s
    note: the feed-forward acts on the reference acceleration (see the erratum for Eq. (24)).

errata:
  - where: Eq. (2)
    implemented:
      - formation_lib.reference.formation.separation_bearing
  - where: Eq. (4)
    implemented:
      - formation_lib.reference.formation.FormationReference
  - where: Eq. (5)
    implemented:
      - formation_lib.robot.kinematics.body_velocity
      - formation_lib.robot.kinematics.unicycle_kinematics
  - where: Eq. (9), V-bar
    implemented:
      - formation_lib.robot.dynamics.coriolis_matrix
      - formation_lib.robot.params.coriolis_entry
  - where: Eq. (10)
    implemented:
      - formation_lib.robot.posture.posture_error
  - where: Eqs. (13), (16)
    implemented:
      - formation_lib.control.literal.literal_error_model
      - formation_lib.control.kanayama_lmi.kanayama_error_model
  - where: Eqs. (14)-(15)
    implemented:
      - formation_lib.control.fuzzy.SectorRules
  - where: Eq. (17)
    implemented:
      - formation_lib.control.pdc.PdcController.feedback
  - where: Eq. (18)
    implemented:
      - formation_lib.control.pdc.design_pdc
      - formation_lib.control.literal.design_literal
  - where: Eqs. (13)-(17), as a design
    implemented:
      - formation_lib.control.pdc.PdcController
      - formation_lib.control.literal.LiteralPdcController
  - where: Eq. (22)
    implemented:
      - formation_lib.robot.kinematics.wheel_speeds
  - where: Eq. (24)
    implemented:
      - formation_lib.control.pid.computed_torque
  - where: Sec. III
    implemented:
      - formation_lib.robot.kinematics.saturate_wheel_speeds
  - where: Sec. III, Fig. 5 text
    implemented:
      - formation_lib.analysis.claims.CLAIMS
  - where: Figs. 6 and 7 captions
    implemented:
      - formation_lib.studies.paper_scenario.figure_title
