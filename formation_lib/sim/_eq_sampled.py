"""The sampled-data loop for the compiled kernels (private): simulate's ``control_period``,
``ClosedLoop.sample`` and ``held_derivative``: the digital controller at the sampling
instants, the plant under the held outputs between them, the follower heading's own RK4
step, the outputs recorded between samples (``simulate._held_outputs``). Part of the
kernels' equations (:mod:`formation_lib.sim._equations` lists them all).
"""

import math

from numba import njit

from formation_lib.sim._eq_laws import law, posture_error
from formation_lib.sim._eq_reference import heading_part
from formation_lib.sim._equations import (
    _combine,
    axpy,
    limit_wheels,
    plant,
    torque,
    wheel_references,
)
from formation_lib.sim._layout import (
    DER_L,
    DER_R,
    ETA_L,
    ETA_R,
    INT_L,
    INT_R,
    O_SAT,
    O_TL,
    O_TR,
    O_UL,
    O_UR,
    O_VD,
    O_WD,
    P_IL,
    P_R,
    REF_L,
    REF_R,
    TH,
    X,
    Y,
)

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def sample_control(s, rf, need_angle, kind, g, z, md, pd, limit, clip, dyn, noise, period,
                   te_ts, tr_ts, t=0.0):
    """The digital controller at a sampling instant ``t`` [s] (``ClosedLoop.sample``): the held
    outputs (layout ``O_*``, eta and the errors true, the torque held until the next sample)
    and the state with the discrete PID's states advanced by one period.

    ``noise``: (right, left) measurement noise [rad/s]; ``period`` Ts [s]; ``te_ts``, ``tr_ts``:
    T_e + Ts and T_r + Ts [s], the backward-Euler filters' denominators; ``t`` is read by a
    user law only (:func:`law`).
    """
    ex, ey, eth, ce, se, _, _ = posture_error(s, rf, need_angle, False)
    vr, wr = rf[4], rf[5]
    vd, wd = law(kind, ex, ey, eth, ce, se, vr, wr, g, z, t)
    ur, ul = wheel_references(vd, wd, md)
    ur, ul, sat = limit_wheels(ur, ul, limit, clip, False)
    flag = 1.0 if sat else 0.0
    if not dyn:
        return s, (ex, ey, eth, ce, se, vr, wr, vd, wd, ur, ul, ur, ul, 0.0, 0.0, flag)
    mr, ml = s[ETA_R] + noise[0], s[ETA_L] + noise[1]
    edr, edl = ur - mr, ul - ml
    rate_r, rate_l = (edr - s[DER_R]) / te_ts, (edl - s[DER_L]) / te_ts
    uraw_r, uraw_l = (ur - s[REF_R]) / tr_ts, (ul - s[REF_L]) / tr_ts
    tr, tl = torque(mr, ml, edr, edl, rate_r, rate_l, s[INT_R], s[INT_L], uraw_r, uraw_l, md,
                    pd)
    # forward Euler of the integral (the torque above used it up to t_k), the filters' states
    s = (s[X], s[Y], s[TH], s[ETA_R], s[ETA_L], s[INT_R] + period * edr,
         s[INT_L] + period * edl, s[DER_R] + period * rate_r, s[DER_L] + period * rate_l,
         s[REF_R] + period * uraw_r, s[REF_L] + period * uraw_l)
    return s, (ex, ey, eth, ce, se, vr, wr, vd, wd, ur, ul, s[ETA_R], s[ETA_L], tr, tl, flag)


@jit
def held_rates(s, held, pl, dyn):
    """State rates between two samples (``ClosedLoop.held_derivative``): the plant under the
    held torque (or, without dynamics, the unicycle at the held wheel references); the
    controller's states do not move."""
    sn, c = math.sin(s[TH]), math.cos(s[TH])
    if not dyn:
        ur, ul = held[O_UR], held[O_UL]
        v = 0.5 * pl[P_R] * (ur + ul)
        w = 0.5 * pl[P_R] * (ur - ul) * pl[P_IL]
        return (v * c, v * sn, w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    acc_r, acc_l, v, w = plant(s[ETA_R], s[ETA_L], held[O_TR], held[O_TL], pl)
    return (v * c, v * sn, w, acc_r, acc_l, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@jit
def held_step(s, held, dt, pl, dyn):
    """One classical RK4 step of the plant under the held outputs."""
    half = 0.5 * dt
    k1 = held_rates(s, held, pl, dyn)
    k2 = held_rates(axpy(s, half, k1), held, pl, dyn)
    k3 = held_rates(axpy(s, half, k2), held, pl, dyn)
    k4 = held_rates(axpy(s, dt, k3), held, pl, dyn)
    h6 = dt / 6.0
    return (_combine(s, h6, k1, k2, k3, k4, 0), _combine(s, h6, k1, k2, k3, k4, 1),
            _combine(s, h6, k1, k2, k3, k4, 2), _combine(s, h6, k1, k2, k3, k4, 3),
            _combine(s, h6, k1, k2, k3, k4, 4), s[5], s[6], s[7], s[8], s[9], s[10])


@jit
def heading_step(hf, cur, mid, nxt, dt, moving, od, d):
    """One RK4 step of an ``"offset"``/``"direct"`` follower's heading (as :func:`rk4_step`
    steps it), and the reference at the step's start (:func:`heading_part`)."""
    ra = heading_part(cur, hf, moving, od, d, False)
    if not moving:
        return hf, ra
    half = 0.5 * dt
    h1 = ra[5]
    h2 = heading_part(mid, hf + half * h1, moving, od, d, False)[5]
    h3 = heading_part(mid, hf + half * h2, moving, od, d, False)[5]
    h4 = heading_part(nxt, hf + dt * h3, moving, od, d, False)[5]
    return hf + dt / 6.0 * (h1 + 2.0 * h2 + 2.0 * h3 + h4), ra


@jit
def observed(s, ra, need_angle, held, dyn):
    """The recorded outputs between samples (``simulate._held_outputs``): the true posture
    error, reference speeds and wheel speeds, the held command, references and torque."""
    ex, ey, eth, ce, se, _, _ = posture_error(s, ra, need_angle, False)
    er, el = (s[ETA_R], s[ETA_L]) if dyn else (held[O_UR], held[O_UL])
    return (ex, ey, eth, ce, se, ra[4], ra[5], held[O_VD], held[O_WD], held[O_UR],
            held[O_UL], er, el, held[O_TR], held[O_TL], held[O_SAT])
