"""Every index layout the compiled kernels share, by name, and the list of the modules they are
compiled from (private; plain Python, no numba).

numba reads module-level integers as compile-time constants, so naming a column here costs
nothing in the compiled code. The reference row (:data:`formation_lib._compiled.ROW` columns)
is named in :mod:`formation_lib._compiled`, where the compiled forms write it; it is re-exported
here so that a kernel imports its layouts from one place.
"""

from formation_lib._compiled import (  # noqa: F401  (re-exported)
    CURVE_KIND,
    FOLLOW,
    R_CURVE,
    R_D,
    R_DURATION,
    R_FOLLOW,
    R_KIND,
    R_L0,
    R_L1,
    R_PHI0,
    R_PHI1,
    R_T_START,
    ROW,
)

EQUATION_MODULES = ("_eq_memory", "_eq_trig", "_eq_reference", "_eq_laws", "_equations",
                    "_eq_sampled", "_eq_samples")
"""The modules of :mod:`formation_lib.sim` that hold the loop's equations, which every kernel
compiles in (:mod:`formation_lib.sim._equations` says which is which), in import order: each
imports only those before it. ``engine.shared_source_digest`` hashes them (with this module),
``_custom`` copies the functions a user law or curve replaces module by module;
``tests/test_kernel_sources.py`` checks that every module the kernels import is hashed."""

# curve kinds and follower readings as the kernels compare them (row values are floats)
K_CIRCLE, K_LINE, K_LEMNISCATE = (CURVE_KIND[k] for k in ("circle", "line", "lemniscate"))
F_NONE, F_OFFSET, F_RIGID, F_DIRECT = (FOLLOW[k] for k in (None, "offset", "rigid", "direct"))

# --- the robot state (ClosedLoop.initial_state): pose, wheel speeds, PID integrals, the PID's
# derivative-filter and reference-filter states, right and left wheel
X, Y, TH, ETA_R, ETA_L, INT_R, INT_L, DER_R, DER_L, REF_R, REF_L = range(11)
N_STATE = 11

# --- a stage's outputs (_equations.stage): posture error, cos/sin e_theta, reference speeds,
# command, limited wheel references, wheel speeds, torques, saturation flag (1.0 / 0.0)
(O_EX, O_EY, O_ETH, O_CE, O_SE, O_VR, O_WR, O_VD, O_WD, O_UR, O_UL, O_ER, O_EL, O_TR, O_TL,
 O_SAT) = range(16)
N_OUT = 16

# --- the reference part (_eq_reference.reference_part) at one time: x, y, two direction numbers,
# v, w, the cos/sin pair that gives theta_r (or sigma for a moving follower), defined flag
(Q_X, Q_Y, Q_A, Q_B, Q_V, Q_W, Q_C, Q_S, Q_OK) = range(9)
N_PART = 9

# --- the robot parameter rows (engine._robot_array): 1/R, L, m11, m12, Coriolis coefficient,
# 1/L, 1/det(M), R; and the PID row: kr, kp, ki, kd, 1/T_e, 1/T_r
P_IR, P_L, P_M11, P_M12, P_CORIOLIS, P_IL, P_IDET, P_R = range(8)
D_KR, D_KP, D_KI, D_KD, D_ITE, D_ITR = range(6)

# --- the floats of a run (engine.run's ``floats`` argument): plant row, model row, PID row,
# then the scalars
FL_PLANT, FL_MODEL, FL_PID = 0, 8, 16
FL_DT, FL_LIMIT, FL_FRAC, FL_FLOOR, FL_WHEEL_BOUND, FL_ERROR_BOUND2 = range(22, 28)
# sampled-data control: the period Ts and the backward-Euler filters' T_e + Ts, T_r + Ts [s]
FL_PERIOD, FL_TE_TS, FL_TR_TS = range(28, 31)
N_FLOATS = 31

# --- the integers of a run (engine.run's ``ints`` argument)
(I_R0, I_R1, I_STEP0, I_STEP1, I_N_STEPS, I_EVERY, I_J_STEADY, I_LAW, I_CLIP, I_DYN) = range(10)
# and the vectorised kernel's, uniform over a block: curve kind, reading (FOLLOW values as
# ints), changing formation, moving (integrated) follower heading
I_CURVE, I_MODE, I_CHANGING, I_MOVING = range(10, 14)
# and the scalar kernel's sampled/noisy entry: steps per control period (0: continuous) and
# the noise stream's 64-bit key (sim.noise.noise_key, stored as int64 bits)
I_PER_SAMPLE, I_NOISE_KEY = range(14, 16)
N_INTS = 16

# --- recorded channels, in engine.KERNEL_CHANNELS order
(CH_POSE, CH_RPOSE, CH_RVEL, CH_ERR, CH_CMD, CH_UR, CH_ETA, CH_TAU, CH_SAT) = range(9)
N_CHANNELS = 9

# --- status rows (engine.run): code, step, component. Codes 1-4 are engine.run's; 5 is the
# vectorised kernel's own (an angle left the polynomial sincos range: rerun on the scalar one)
ST_CODE, ST_STEP, ST_COMPONENT = range(3)
S_OK, S_NONFINITE, S_RIGID_STOPPED, S_WHEEL, S_ERROR, S_SINCOS = range(6)

# --- metric columns (result.METRIC_KEYS order): initial and max/steady position error, max/
# steady |e_theta|, band, index of the last sample outside it, max/steady |w_r - w_d|, max/
# steady |v_r - v_d|, max |eta|
(M_POS0, M_POS, M_POS_SS, M_ORI, M_ORI_SS, M_BAND, M_LAST_OUT, M_KW, M_KW_SS, M_KV, M_KV_SS,
 M_ETA) = range(12)
N_METRICS = 12
# the scalar kernel's working columns after those 12: bounds that spare most samples hypot
# and atan2 (squared norms for the position maxima and the band, |sin e_theta| for the angles)
W_POS2, W_POS2_SS, W_SIN, W_SIN_SS, W_BAND2 = range(12, 17)
N_WORK = 17
# the vectorised kernel's accumulators: the position maxima as squared norms and the angle
# maxima as a pseudo-angle key with the (sin, cos) that gave it (converted after the run)
(V_POS0, V_POS2, V_POS2_SS, V_KEY, V_SIN, V_COS, V_KEY_SS, V_SIN_SS, V_COS_SS, V_BAND,
 V_LAST_OUT, V_KW, V_KW_SS, V_KV, V_KV_SS, V_ETA) = range(16)
N_VACC = 16
