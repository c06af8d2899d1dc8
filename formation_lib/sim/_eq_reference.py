"""The reference for the compiled kernels (private): the built-in curves, the formation's slot
(eqs. 2-4, the formation-change quintic) and each follower reading's reference, as scalar numba
functions mirroring :mod:`formation_lib.reference`.

The heading-free part (:func:`reference_part`) depends on time only; :func:`heading_part`
finishes it with an ``"offset"``/``"direct"`` follower's own heading. Part of the kernels'
equations (:mod:`formation_lib.sim._equations` lists them all).
"""

import math

from numba import njit

from formation_lib.sim._eq_trig import trig
from formation_lib.sim._layout import (
    F_NONE,
    F_RIGID,
    K_CIRCLE,
    K_LINE,
    Q_A,
    Q_B,
    Q_C,
    Q_S,
    Q_V,
    Q_W,
    Q_X,
    Q_Y,
    R_CURVE,
    R_DURATION,
    R_KIND,
    R_L0,
    R_L1,
    R_PHI0,
    R_PHI1,
    R_T_START,
)

jit = njit(cache=True, nogil=True, error_model="numpy")

# rigid reading: the numpy reference raises below this SBC-point speed [m/s]
RIGID_MIN_SPEED = 1e-9


# --- the built-in curves: p, p', p'', p''' = (x, y, dx, dy, ddx, ddy, dddx, dddy) ------------


@jit
def circle(cx, cy, rho, phi0, rate, t, poly):
    """:func:`formation_lib.reference.curves.circle` (same association as the numpy one)."""
    s, c = trig(phi0 + rate * t, poly)
    return (cx + rho * c, cy + rho * s, -rho * rate * s, rho * rate * c,
            -rho * rate**2 * c, -rho * rate**2 * s, rho * rate**3 * s, -rho * rate**3 * c)


@jit
def line(x0, y0, vx, vy, t):
    """:func:`formation_lib.reference.curves.line`."""
    return x0 + vx * t, y0 + vy * t, vx, vy, 0.0, 0.0, 0.0, 0.0


@jit
def lemniscate(a, bw, cx, cy, t, poly):
    """:func:`formation_lib.reference.curves.lemniscate` (Gerono's, x = a sin bw t)."""
    s1, c1 = trig(bw * t, poly)
    s2, c2 = trig(2.0 * bw * t, poly)
    w1, w2 = bw, 2.0 * bw
    return (cx + a * s1, cy + 0.5 * a * s2, a * w1 * c1, 0.5 * a * w2 * c2,
            -a * w1**2 * s1, -0.5 * a * w2**2 * s2, -a * w1**3 * c1, -0.5 * a * w2**3 * c2)


@jit
def curve(row, t, poly):
    """The curve of a reference row at time t (a branch on the row's curve kind; a user curve,
    :func:`formation_lib.custom_curve`, replaces this function in a copy of the kernels,
    :mod:`formation_lib.sim._custom`)."""
    kind = row[R_KIND]
    p0, p1, p2, p3, p4 = (row[R_CURVE], row[R_CURVE + 1], row[R_CURVE + 2], row[R_CURVE + 3],
                          row[R_CURVE + 4])
    if kind == K_CIRCLE:
        return circle(p0, p1, p2, p3, p4, t, poly)
    if kind == K_LINE:
        return line(p0, p1, p2, p3, t)
    return lemniscate(p0, p1, p2, p3, t, poly)


# --- formations (eqs. 2-4): the follower's slot and its reference ----------------------------


@jit
def changing_slot(row, t, poly):
    """(l, l', l'', cos phi, sin phi, phi', phi'') of a formation change at time t: the
    quintic blend s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (FormationChange) of the slots."""
    l0, duration = row[R_L0], row[R_DURATION]
    tau = min(max((t - row[R_T_START]) / duration, 0.0), 1.0)
    inside = 0.0 < tau < 1.0
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 if inside else 0.0
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) if inside else 0.0
    ds, dds = ds / duration, dds / duration**2
    dl, dp = row[R_L1] - l0, row[R_PHI1] - row[R_PHI0]
    sph, cph = trig(row[R_PHI0] + dp * s, poly)
    return l0 + dl * s, dl * ds, dl * dds, cph, sph, dp * ds, dp * dds


@jit
def slot(row, t, cph, sph, poly):
    """The follower's slot at time t: the change's, or the constant one (cos/sin of its
    bearing precomputed by the caller)."""
    if row[R_DURATION] > 0.0:
        return changing_slot(row, t, poly)
    return row[R_L0], 0.0, 0.0, cph, sph, 0.0, 0.0


@jit
def tangent_part(cv):
    """The reference part of a robot tracking the curve itself: (x, y, cos theta_r,
    sin theta_r, v_r, w_r, dx, dy, defined); theta_r = atan2(dy, dx) when it is recorded."""
    x, y, dx, dy, ddx, ddy = cv[0], cv[1], cv[2], cv[3], cv[4], cv[5]
    v2 = dx * dx + dy * dy
    v = math.sqrt(v2)
    iv = 1.0 / v
    return x, y, dx * iv, dy * iv, v, (dx * ddy - dy * ddx) / v2, dx, dy, True


@jit
def _sbc(cv, fl):
    """The leader quantities and the SBC point (FormationReference._sbc_point): cos/sin of the
    leader heading are the unit tangent, those of sigma = theta_l + phi by the addition
    formulas."""
    x, y, dx, dy, ddx, ddy = cv[0], cv[1], cv[2], cv[3], cv[4], cv[5]
    ll, l_d, cph, sph, ph_d = fl[0], fl[1], fl[3], fl[4], fl[5]
    v2 = dx * dx + dy * dy
    v = math.sqrt(v2)
    cross = dx * ddy - dy * ddx
    iv = 1.0 / v
    wl = cross / v2
    cl, sl = dx * iv, dy * iv
    cb, sb = cl * cph - sl * sph, sl * cph + cl * sph
    return (x + ll * cb, y + ll * sb, l_d + v * cph, ll * ph_d - v * sph + wl * ll, v, v2,
            cross, wl, cl, sl, cb, sb)


@jit
def sbc_part(cv, fl):
    """The reference part of an ``"offset"``/``"direct"`` follower: (SBC point x, y, a, b, v_l,
    0, cos sigma, sin sigma, defined), finished by :func:`heading_part` with its heading."""
    px, py, a, b, v, _, _, _, _, _, cb, sb = _sbc(cv, fl)
    return px, py, a, b, v, 0.0, cb, sb, True


@jit
def rigid_part(cv, fl, poly):
    """The reference part of a ``"rigid"`` follower (eq. 4): the SBC point moving with the
    formation, heading theta = sigma - gamma, gamma = atan2(-b, a), by the addition formulas;
    defined while its speed is at least :data:`RIGID_MIN_SPEED`."""
    px, py, a, b, v, v2, cross, wl, cl, sl, cb, sb = _sbc(cv, fl)
    dx, dy, ddx, ddy, dddx, dddy = cv[2], cv[3], cv[4], cv[5], cv[6], cv[7]
    ll, l_d, l_dd, ph_d, ph_dd = fl[0], fl[1], fl[2], fl[5], fl[6]
    dot = dx * ddx + dy * ddy
    vdl = dot / v
    wdl = (dx * dddy - dy * dddx) / v2 - 2.0 * cross * dot / (v2 * v2)
    sig_d = wl + ph_d
    sig_dd = wdl + ph_dd
    velx = v * cl + l_d * cb + ll * sig_d * -sb
    vely = v * sl + l_d * sb + ll * sig_d * cb
    k1 = l_dd - ll * sig_d**2
    k2 = 2.0 * l_d * sig_d + ll * sig_dd
    accx = vdl * cl + v * wl * -sl + k1 * cb + k2 * -sb
    accy = vdl * sl + v * wl * cl + k1 * sb + k2 * cb
    if poly:  # branch-free: hypot is a libm call the vectoriser cannot widen
        vf2 = a * a + b * b
        vf = math.sqrt(vf2)
    else:
        vf = math.hypot(a, b)
        vf2 = vf**2
    cg, sg = a / vf, -b / vf
    ct, st = cb * cg + sb * sg, sb * cg - cb * sg
    return px, py, ct, st, vf, (velx * accy - vely * accx) / vf2, ct, st, vf >= RIGID_MIN_SPEED


@jit
def reference_part(row, cph, sph, t, mode, poly):
    """The heading-free part of one robot's reference at time t (see :func:`tangent_part`,
    :func:`sbc_part`, :func:`rigid_part`). It depends on t only, so an RK4 step evaluates it
    at t + dt/2 and t + dt, and the t + dt value is the next step's t value."""
    cv = curve(row, t, poly)
    if mode == F_NONE:
        return tangent_part(cv)
    fl = slot(row, t, cph, sph, poly)
    if mode == F_RIGID:
        return rigid_part(cv, fl, poly)
    return sbc_part(cv, fl)


@jit
def heading_part(q, thf, moving, od, d, poly):
    """(x, y, cos theta_r, sin theta_r, v_r, w_r) from the reference part ``q``.

    ``moving``: an ``"offset"``/``"direct"`` follower, whose reference depends on its own
    integrated heading ``thf`` (gamma = sigma - thf, by the addition formulas); ``od`` is the
    offset ``d`` behind the SBC point (0 for ``"direct"``), ``d`` the follower's ``d``.
    """
    if not moving:
        return q[Q_X], q[Q_Y], q[Q_A], q[Q_B], q[Q_V], q[Q_W]
    st, ct = trig(thf, poly)
    cg, sg = q[Q_C] * ct + q[Q_S] * st, q[Q_S] * ct - q[Q_C] * st
    return (q[Q_X] - od * ct, q[Q_Y] - od * st, ct, st, q[Q_A] * cg - q[Q_B] * sg,
            (q[Q_A] * sg + q[Q_B] * cg) / d)
