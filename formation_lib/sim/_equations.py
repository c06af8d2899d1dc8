"""One stage of the closed loop and its RK4 step, as scalar numba functions (private); with the
modules below, the loop's equations written once.

Both compiled kernels are drivers of a memory layout around these functions: the scalar
kernel (:mod:`formation_lib.sim._kernel`) keeps one robot in registers and calls them once per
RK4 stage; the vectorised kernel (:mod:`formation_lib.sim._vkernel`) calls them inside loops
over the lanes of a structure-of-arrays block, where LLVM inlines them and widens the loop body.
The numpy :class:`~formation_lib.sim.simulate.ClosedLoop` stays the independent reference
implementation; these modules mirror it equation by equation (eqs. 1-4 and 10-12 of the paper,
the computed-torque loop of Fig. 1). Every layout (states, reference row, stage outputs) is
named in :mod:`formation_lib.sim._layout`.

The equations, by concept (``_layout.EQUATION_MODULES``, in import order; the kernels' shared
cache digest, ``engine.shared_source_digest``, hashes every one of them):

* :mod:`~formation_lib.sim._eq_memory`: raw loads and stores (no reference counting);
* :mod:`~formation_lib.sim._eq_trig`: the polynomial sine/cosine and arctangent, angle helpers;
* :mod:`~formation_lib.sim._eq_reference`: curves, formation slots, the followers' references;
* :mod:`~formation_lib.sim._eq_laws`: posture error, Kanayama, the fuzzy laws, the dispatch;
* this module: wheel references, limiter, computed torque, plant, the stage, RK4, the noise;
* :mod:`~formation_lib.sim._eq_sampled`: the sampled-data loop (zero-order hold);
* :mod:`~formation_lib.sim._eq_samples`: a sample's metric terms and recording, the envelope.

``poly``: the functions that need a sine or a cosine take this flag (:mod:`._eq_trig`); True
also selects ``sqrt(a^2 + b^2)`` for ``hypot`` and the branch-free forms. Kept at module level
so that numba caches every function on disk (``cache=True``).
"""

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from formation_lib.sim._eq_laws import law, posture_error
from formation_lib.sim._eq_reference import heading_part
from formation_lib.sim._layout import (
    D_ITE,
    D_ITR,
    D_KD,
    D_KI,
    D_KP,
    D_KR,
    DER_L,
    DER_R,
    ETA_L,
    ETA_R,
    INT_L,
    INT_R,
    P_CORIOLIS,
    P_IDET,
    P_IL,
    P_IR,
    P_L,
    P_M11,
    P_M12,
    P_R,
    REF_L,
    REF_R,
)
from formation_lib.sim.noise import GOLDEN, MIX1, MIX2, TWO_M53, TWO_PI

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def wheel_references(v_d, w_d, md):
    """Inverse kinematics of the model: the wheel-speed references (u_R, u_L) [rad/s]."""
    return (v_d + md[P_L] * w_d) * md[P_IR], (v_d - md[P_L] * w_d) * md[P_IR]


@jit
def limit_wheels(ur, ul, limit, clip, poly):
    """The wheel limiter: (u_R, u_L, saturated). ``clip``: each wheel on its own
    (wheel_limit_policy "clip"); else both by one factor, the turning radius kept ("scale").
    ``poly`` (the vectorised kernel): as selects, branch-free; else the division only when
    saturated (the same numbers)."""
    peak = max(abs(ur), abs(ul))
    sat = peak > limit
    if not poly and not sat:
        return ur, ul, False
    scale = limit / peak
    cr = min(max(ur, -limit), limit) if clip else ur * scale
    cl = min(max(ul, -limit), limit) if clip else ul * scale
    return (cr if sat else ur), (cl if sat else ul), sat


def measured(er, el, noise):
    """The wheel speeds the controller measures: (er, el), plus ``noise`` unless it is None
    (decided by type at compile time: the noiseless kernels carry no noise code)."""


@overload(measured, jit_options={"cache": True})
def _measured(er, el, noise):
    if isinstance(noise, types.NoneType | types.Omitted):
        return lambda er, el, noise: (er, el)
    return lambda er, el, noise: (er + noise[0], el + noise[1])


def draw(noise, r, i):
    """None for ``noise`` None, else :func:`wheel_noise` of ``noise`` = (key, std) at robot
    ``r``, draw ``i`` (decided by type at compile time)."""


@overload(draw, jit_options={"cache": True})
def _draw(noise, r, i):
    if isinstance(noise, types.NoneType | types.Omitted):
        return lambda noise, r, i: None
    return lambda noise, r, i: wheel_noise(noise[0], r, i, noise[1])


@jit
def torque(mr, ml, edr, edl, rate_r, rate_l, int_r, int_l, uraw_r, uraw_l, md, pd):
    """Computed torque (eq. 24, ``control.pid.computed_torque``) on the model ``md`` with the
    PID ``pd``, from the measured wheel speeds (mr, ml), the wheel errors, their rate
    estimates, their integrals and the reference-rate estimates: (tau_R, tau_L) [N m]."""
    ar = pd[D_KR] * uraw_r + pd[D_KP] * edr + pd[D_KD] * rate_r + pd[D_KI] * int_r
    al = pd[D_KR] * uraw_l + pd[D_KP] * edl + pd[D_KD] * rate_l + pd[D_KI] * int_l
    cm = md[P_CORIOLIS] * (0.5 * md[P_R] * (mr - ml) * md[P_IL])
    return md[P_M11] * ar + md[P_M12] * al + cm * ml, md[P_M12] * ar + md[P_M11] * al - cm * mr


@jit
def plant(er, el, tr, tl, pl):
    """The Lagrange plant (eqs. 8-9, ``robot.dynamics.forward_dynamics``): wheel accelerations
    (rad/s^2) and body speeds (v [m/s], w [rad/s]) at wheel speeds (er, el) under (tr, tl)."""
    cp = pl[P_CORIOLIS] * (0.5 * pl[P_R] * (er - el) * pl[P_IL])
    rr, rl = tr - cp * el, tl + cp * er
    acc_r = (pl[P_M11] * rr - pl[P_M12] * rl) * pl[P_IDET]
    acc_l = (pl[P_M11] * rl - pl[P_M12] * rr) * pl[P_IDET]
    return acc_r, acc_l, 0.5 * pl[P_R] * (er + el), 0.5 * pl[P_R] * (er - el) * pl[P_IL]


@jit
def robot_rates(s, c, sn, ur, ul, pl, md, pd, dyn, poly, noise=None):
    """Computed torque on the model ``md`` with the PID ``pd``, the Lagrange plant ``pl`` and
    the unicycle (ClosedLoop.derivative): the 11 state rates, and (eta_R, eta_L, tau_R, tau_L).

    Without dynamics (``dyn`` False) the wheels follow u exactly and the other 8 states stay
    zero. Reciprocals replace divisions (1 ulp apart from the numpy reference's divisions).
    ``poly``: the vectorised kernel, which computes the wheel loop and selects (branch-free);
    the scalar kernel skips it without dynamics (the same numbers). ``noise``: None, or the
    (right, left) wheel-speed measurement noise [rad/s] the controller sees (the plant and the
    returned eta keep the true speeds); a None argument is removed at compile time.
    """
    if not dyn and not poly:
        v = 0.5 * pl[P_R] * (ur + ul)
        w = 0.5 * pl[P_R] * (ur - ul) * pl[P_IL]
        return (v * c, v * sn, w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), ur, ul, 0.0, 0.0
    er = s[ETA_R] if dyn else ur
    el = s[ETA_L] if dyn else ul
    mr, ml = measured(er, el, noise)
    edr, edl = ur - mr, ul - ml
    rate_r, rate_l = (edr - s[DER_R]) * pd[D_ITE], (edl - s[DER_L]) * pd[D_ITE]
    uraw_r, uraw_l = (ur - s[REF_R]) * pd[D_ITR], (ul - s[REF_L]) * pd[D_ITR]
    tr, tl = torque(mr, ml, edr, edl, rate_r, rate_l, s[INT_R], s[INT_L], uraw_r, uraw_l, md,
                    pd)
    acc_r, acc_l, v, w = plant(er, el, tr, tl, pl)
    if not dyn:
        tr = tl = acc_r = acc_l = edr = edl = rate_r = rate_l = uraw_r = uraw_l = 0.0
    k = (v * c, v * sn, w, acc_r, acc_l, edr, edl, rate_r, rate_l, uraw_r, uraw_l)
    return k, er, el, tr, tl


@jit
def stage(s, rf, need_angle, kind, g, z, pl, md, pd, limit, clip, dyn, poly, noise=None,
          t=0.0):
    """One evaluation of the closed loop at state ``s`` and reference ``rf``
    (:func:`heading_part`) at time ``t`` (read by a user law only): the state rates and the
    stage outputs (layout ``O_*``); ``noise`` as :func:`robot_rates`."""
    ex, ey, eth, ce, se, c, sn = posture_error(s, rf, need_angle, poly)
    vr, wr = rf[4], rf[5]
    vd, wd = law(kind, ex, ey, eth, ce, se, vr, wr, g, z, t)
    ur, ul = wheel_references(vd, wd, md)
    ur, ul, sat = limit_wheels(ur, ul, limit, clip, poly)
    k, er, el, tr, tl = robot_rates(s, c, sn, ur, ul, pl, md, pd, dyn, poly, noise)
    return k, (ex, ey, eth, ce, se, vr, wr, vd, wd, ur, ul, er, el, tr, tl,
               1.0 if sat else 0.0)


# --- the RK4 step -----------------------------------------------------------------------------


@jit
def axpy(s, h, k):
    """s + h k for the 11 states."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3],
            s[4] + h * k[4], s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7],
            s[8] + h * k[8], s[9] + h * k[9], s[10] + h * k[10])


@jit
def _combine(s, h6, k1, k2, k3, k4, q):
    return s[q] + h6 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])


@jit
def rk4_step(s, hf, cur, mid, nxt, dt, moving, od, d, need_angle1, kind, g, z, pl, md, pd,
             limit, clip, dyn, poly, noise=None, t=0.0):
    """One classical RK4 step of one robot: (state, follower heading, stage-1 reference and
    outputs). ``cur``/``mid``/``nxt``: the reference parts at t, t + dt/2 and t + dt (``t``
    [s] itself is read by a user law only). The
    follower heading (a twelfth state for the ``"offset"``/``"direct"`` readings) is stepped
    with the same stages; a curve's reference does not depend on it. ``noise``: the
    measurement noise held over the step (:func:`robot_rates`), or None."""
    half = 0.5 * dt
    na = kind != 0  # the fuzzy laws need e_theta itself at every stage
    ra = heading_part(cur, hf, moving, od, d, poly)
    k1, o1 = stage(s, ra, need_angle1, kind, g, z, pl, md, pd, limit, clip, dyn, poly,
                   noise, t)
    h1 = ra[5]
    rm = heading_part(mid, hf + half * h1, moving, od, d, poly)
    k2, _ = stage(axpy(s, half, k1), rm, na, kind, g, z, pl, md, pd, limit, clip, dyn, poly,
                  noise, t + half)
    h2 = rm[5]
    # the follower heading differs between stages 2 and 3; a curve's reference does not
    rm2 = heading_part(mid, hf + half * h2, moving, od, d, poly) if moving else rm
    k3, _ = stage(axpy(s, half, k2), rm2, na, kind, g, z, pl, md, pd, limit, clip, dyn, poly,
                  noise, t + half)
    h3 = rm2[5]
    rb = heading_part(nxt, hf + dt * h3, moving, od, d, poly)
    k4, _ = stage(axpy(s, dt, k3), rb, na, kind, g, z, pl, md, pd, limit, clip, dyn, poly,
                  noise, t + dt)
    h6 = dt / 6.0
    if moving:
        hf = hf + h6 * (h1 + 2.0 * h2 + 2.0 * h3 + rb[5])
    s = (_combine(s, h6, k1, k2, k3, k4, 0), _combine(s, h6, k1, k2, k3, k4, 1),
         _combine(s, h6, k1, k2, k3, k4, 2), _combine(s, h6, k1, k2, k3, k4, 3),
         _combine(s, h6, k1, k2, k3, k4, 4), _combine(s, h6, k1, k2, k3, k4, 5),
         _combine(s, h6, k1, k2, k3, k4, 6), _combine(s, h6, k1, k2, k3, k4, 7),
         _combine(s, h6, k1, k2, k3, k4, 8), _combine(s, h6, k1, k2, k3, k4, 9),
         _combine(s, h6, k1, k2, k3, k4, 10))
    return s, hf, ra, o1


# --- wheel-speed noise: the counter-based stream of formation_lib.sim.noise --------------------
_G, _M1, _M2 = np.uint64(GOLDEN), np.uint64(MIX1), np.uint64(MIX2)
_SH30, _SH27, _SH31, _SH11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@jit
def _mix(z):
    z = (z ^ (z >> _SH30)) * _M1
    z = (z ^ (z >> _SH27)) * _M2
    return z ^ (z >> _SH31)


@jit
def _uniform(bits):
    return (float(bits >> _SH11) + 0.5) * TWO_M53


@jit
def wheel_noise(key, r, k, std):
    """Draw ``k`` of robot ``r`` (``sim.noise.wheel_noise``, the same integer operations):
    (right, left) = ``std`` times two standard normals (Box-Muller) [rad/s]."""
    state = _mix(np.uint64(key) + np.uint64(r + 1) * _G)
    u1 = _uniform(_mix(state + np.uint64(2 * k + 1) * _G))
    u2 = _uniform(_mix(state + np.uint64(2 * k + 2) * _G))
    radius = math.sqrt(-2.0 * math.log(u1))
    angle = TWO_PI * u2
    return std * (radius * math.cos(angle)), std * (radius * math.sin(angle))
