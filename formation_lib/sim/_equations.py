"""The closed loop's equations, written once, as scalar numba functions (private).

Both compiled kernels are drivers of a memory layout around these functions: the scalar
kernel (:mod:`formation_lib.sim._kernel`) keeps one robot in registers and calls them once per
RK4 stage; the vectorised kernel (:mod:`formation_lib.sim._vkernel`) calls them inside loops
over the lanes of a structure-of-arrays block, where LLVM inlines them and widens the loop body.
The numpy :class:`~formation_lib.sim.simulate.ClosedLoop` stays the independent reference
implementation; this module mirrors it equation by equation (eqs. 1-4 and 10-12 of the paper,
the computed-torque loop of Fig. 1).

Every layout (states, reference row, stage outputs) is named in :mod:`formation_lib.sim._layout`.

``poly``: the functions that need a sine or a cosine take this flag. True selects
:func:`sincos` (fdlibm's polynomial, branch-free: what the loop vectoriser can widen) and
``sqrt(a^2 + b^2)`` for ``hypot``; False libm's ``sin``/``cos``/``hypot``, the scalar kernel's
choice. The drivers pass a constant, so after inlining only one side is left in the code.
Kept at module level so that numba caches every function on disk (``cache=True``).
"""

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic, overload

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
    F_NONE,
    F_RIGID,
    INT_L,
    INT_R,
    K_CIRCLE,
    K_LINE,
    O_EL,
    O_ER,
    O_EX,
    O_EY,
    O_TL,
    O_TR,
    O_UL,
    O_UR,
    O_VD,
    O_VR,
    O_WD,
    O_WR,
    P_CORIOLIS,
    P_IDET,
    P_IL,
    P_IR,
    P_L,
    P_M11,
    P_M12,
    P_R,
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
    REF_L,
    REF_R,
    TH,
    X,
    Y,
)
from formation_lib.sim.noise import GOLDEN, MIX1, MIX2, TWO_M53, TWO_PI

jit = njit(cache=True, nogil=True, error_model="numpy")

# rigid reading: the numpy reference raises below this SBC-point speed [m/s]
RIGID_MIN_SPEED = 1e-9

# --- raw loads and stores -------------------------------------------------------------------
# Arrays reach the per-step functions as raw addresses, not as arrays: numba gives every array
# argument of a called or inlined function an atomic reference-count increment and decrement,
# and in this loop's branchy code its pruning pass does not remove them; profiled (perf), those
# atomics were ~60 % of the scalar kernel's time. The kernels take the arrays (so they stay
# alive for the whole call) and hand their data addresses down; engine.run checks the layouts.


def _pointer(builder, addr, elem):
    return builder.inttoptr(addr, ir.PointerType(elem))


@intrinsic
def load(typingctx, addr, index):
    """The float64 at ``index`` of the buffer at address ``addr``."""
    def codegen(context, builder, sig, args):
        return builder.load(builder.gep(_pointer(builder, args[0], ir.DoubleType()),
                                        [args[1]]))
    return types.float64(types.uintp, types.intp), codegen


@intrinsic
def store(typingctx, addr, index, value):
    """Write the float64 ``value`` at ``index`` of the buffer at address ``addr``."""
    def codegen(context, builder, sig, args):
        builder.store(args[2], builder.gep(_pointer(builder, args[0], ir.DoubleType()),
                                           [args[1]]))
        return context.get_dummy_value()
    return types.void(types.uintp, types.intp, types.float64), codegen


@intrinsic
def store_flag(typingctx, addr, index, value):
    """Write the bool ``value`` (one byte, as numpy stores bool) at ``index``."""
    def codegen(context, builder, sig, args):
        byte = builder.zext(args[2], ir.IntType(8))
        builder.store(byte, builder.gep(_pointer(builder, args[0], ir.IntType(8)), [args[1]]))
        return context.get_dummy_value()
    return types.void(types.uintp, types.intp, types.boolean), codegen


@intrinsic
def load_float(typingctx, addr, index):
    """The float64 at ``index`` of the buffer whose address is the float ``addr`` (exact:
    user-space addresses are below 2^53). A user function's parameters, when more of them than
    a kernel row has room for, travel as such an address (:mod:`formation_lib.sim._custom`)."""
    def codegen(context, builder, sig, args):
        at = builder.fptoui(args[0], ir.IntType(64))
        index = context.cast(builder, args[1], sig.args[1], types.intp)
        return builder.load(builder.gep(_pointer(builder, at, ir.DoubleType()), [index]))
    return types.float64(types.float64, index), codegen


# --- the polynomial sine and cosine ----------------------------------------------------------
# Argument reduction and kernels are those of fdlibm / FreeBSD msun (e_rem_pio2.c, k_sin.c,
# k_cos.c, Sun Microsystems 1993): x = n pi/2 + (y0 + y1) with pi/2 split in 33-bit parts, so
# that n * part is exact for |n| < 2^20, and the remainder in double-double; then degree-13
# sine and degree-14 cosine minimax polynomials on [-pi/4, pi/4] (error < 1 ulp each). fdlibm
# runs the second and third reduction steps only when the first one cancelled many bits; here
# all three always run (branch-free, and never less accurate).
_INVPIO2 = 6.36619772367581382433e-01    # 0x3FE45F306DC9C883
_PIO2_1 = 1.57079632673412561417e+00     # 0x3FF921FB54400000, first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11     # 0x3DD0B4611A600000, next 33 bits
_PIO2_2T = 2.02226624879595063154e-21    # 0x3BA3198A2E037073, pi/2 - PIO2_1 - PIO2_2
_PIO2_3 = 2.02226624871116645580e-21     # 0x3BA3198A2E000000, next 33 bits
_PIO2_3T = 8.47842766036889956997e-32    # 0x397B839A252049C1, the rest
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, \
    -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, \
    1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, \
    2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, \
    -1.13596475577881948265e-11
# adding and subtracting 1.5 * 2^52 rounds a double below 2^51 to the nearest integer (ties to
# even) with two exact-by-construction additions: no int conversion, which AVX2 cannot widen
_ROUND = 6755399441055744.0

SINCOS_LIMIT = 1.0e6
"""|x| [rad] up to which :func:`sincos` is accurate (the reduction needs |x| 2/pi < 2^20)."""


@jit
def sincos(x):
    """(sin x, cos x), branch-free, within 1 ulp of the correctly rounded values for
    |x| <= :data:`SINCOS_LIMIT` (``tests/test_vkernel.py`` measures it against numpy)."""
    fn = (x * _INVPIO2 + _ROUND) - _ROUND
    r = x - fn * _PIO2_1
    t = r
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    t = r
    w = fn * _PIO2_3
    r = t - w
    w = fn * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    z = y0 * y0
    v = z * y0
    p = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    sn = y0 - ((z * (0.5 * y1 - v * p) - y1) - v * _S1)
    zz = z * z
    q = z * (_C1 + z * (_C2 + z * _C3)) + zz * zz * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    cs = w + (((1.0 - w) - hz) + (z * q - y0 * y1))
    # quadrant n mod 4 from m = n - 4 round(n / 4) in {-2, -1, 0, 1, 2}
    m = fn - 4.0 * ((fn * 0.25 + _ROUND) - _ROUND)
    odd = m == 1.0 or m == -1.0
    s_out = cs if odd else sn
    c_out = sn if odd else cs
    s_out = -s_out if (m < 0.0 or m > 1.5) else s_out
    c_out = -c_out if (m > 0.5 or m < -1.5) else c_out
    return s_out, c_out


# --- the polynomial arctangent ---------------------------------------------------------------
# fdlibm / FreeBSD msun s_atan.c (Sun Microsystems 1993): atan on [0, 1] by its reduction to
# |x| < 7/16 with atan(1/2) and atan(1) as hi + lo pairs, and the degree-22 odd polynomial
# (error < 1 ulp); here all branches as selects, for the vectoriser. atan2 from it by the
# octant: atan(min/max), then pi/2 - r, pi - r and the sign of y (within 2 ulps).
_ATANHI0, _ATANLO0 = 4.63647609000806093515e-01, 2.26987774529616870924e-17
_ATANHI1, _ATANLO1 = 7.85398163397448278999e-01, 3.06161699786838301793e-17
_AT = (3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
       -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
       6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
       -3.65315727442169155270e-02, 1.62858201153657823623e-02)
_PIO2_HI, _PI_HI = 1.57079632679489655800e+00, 3.14159265358979311600e+00


@jit
def atan2_poly(y, x):
    """atan2(y, x) [rad], branch-free (fdlibm's atan kernel; within 2 ulps of libm's)."""
    ay, ax = abs(y), abs(x)
    big, small = max(ay, ax), min(ay, ax)
    t = small / big if big > 0.0 else 0.0  # in [0, 1]
    mid = t >= 0.4375
    hi_range = t >= 0.6875
    # (t - 1) / (t + 1) above 11/16, (2t - 1) / (2 + t) below: one division of the selected
    u = ((t - 1.0 if hi_range else 2.0 * t - 1.0) / (t + 1.0 if hi_range else 2.0 + t)
         if mid else t)
    z = u * u
    w = z * z
    s1 = z * (_AT[0] + w * (_AT[2] + w * (_AT[4] + w * (_AT[6] + w * (_AT[8] + w * _AT[10])))))
    s2 = w * (_AT[1] + w * (_AT[3] + w * (_AT[5] + w * (_AT[7] + w * _AT[9]))))
    hi = _ATANHI1 if hi_range else _ATANHI0
    lo = _ATANLO1 if hi_range else _ATANLO0
    reduced = hi - ((u * (s1 + s2) - lo) - u)
    r = reduced if mid else u - u * (s1 + s2)
    r = _PIO2_HI - r if ay > ax else r
    r = _PI_HI - r if x < 0.0 else r
    return -r if y < 0.0 else r


@jit
def trig(x, poly):
    """(sin x, cos x): the polynomial (``poly``) or libm's."""
    if poly:
        return sincos(x)
    return math.sin(x), math.cos(x)


@jit
def wrap(a):
    """``a`` wrapped to (-pi, pi], as :func:`formation_lib.robot.posture.wrap_angle`."""
    out = math.pi - (math.pi - a) % (2.0 * math.pi)
    if out <= -math.pi:
        out += 2.0 * math.pi
    return out


@jit
def sinc(x):
    return 1.0 if x == 0.0 else math.sin(x) / x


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


# --- one stage of the loop: error, law, limiter, computed torque, plant ----------------------


@jit
def posture_error(s, rf, need_angle, poly):
    """Posture error (eq. 10) and cos/sin of e_theta and of the robot heading.

    cos and sin of e_theta = theta_r - theta come by the addition formulas (no extra trig);
    e_theta itself, in (-pi, pi] like ``posture.wrap_angle``, only when ``need_angle``.
    """
    sn, c = trig(s[TH], poly)
    dxr, dyr = rf[0] - s[X], rf[1] - s[Y]
    ex = c * dxr + sn * dyr
    ey = -sn * dxr + c * dyr
    ce, se = rf[2] * c + rf[3] * sn, rf[3] * c - rf[2] * sn
    eth = (atan2_poly(se, ce) if poly else math.atan2(se, ce)) if need_angle else 0.0
    return ex, ey, eth, ce, se, c, sn


@jit
def kanayama(ex, ey, ce, se, vr, wr, g):
    """Kanayama's law (eq. 11): (v_d, w_d) with the gains ``g`` = (k_x, k_y, k_theta)."""
    return vr * ce + g[0] * ex, wr + vr * (g[1] * ey + g[2] * se)


def fuzzy(kind, ex, ey, eth, ce, se, vr, wr, z):
    """(v_d, w_d) of a fuzzy law (PDC, ``kind`` 1, eq. 12; paper-literal, 2): the scalar
    kernel's :func:`fuzzy_rules` for its 9 tables, the vectorised kernel's
    :func:`fuzzy_tree` for its 7 (decided by type at compile time)."""


@overload(fuzzy, jit_options={"cache": True})
def _fuzzy(kind, ex, ey, eth, ce, se, vr, wr, z):
    if isinstance(z, types.BaseTuple) and len(z) == 7:
        return lambda kind, ex, ey, eth, ce, se, vr, wr, z: fuzzy_tree(kind, ex, ey, eth, ce,
                                                                       se, vr, wr, z)
    return lambda kind, ex, ey, eth, ce, se, vr, wr, z: fuzzy_rules(kind, ex, ey, eth, ce, se,
                                                                    vr, wr, z)


@jit
def fuzzy_rules(kind, ex, ey, eth, ce, se, vr, wr, z):
    """(v_d, w_d) of a fuzzy law: PDC (``kind`` 1, eq. 12) or paper-literal (2), the scalar
    kernel's form (loops over the premises and the rules).

    ``z``: its tables as addresses and sizes, (lo, hi, varying, bits, F, scratch for the
    premise weights, n_premises, n_rules, F rows). Memberships are the clipped products of
    :class:`~formation_lib.control.fuzzy.SectorRules`; the blend sums the rules' gains times
    their weights.
    """
    lo, hi, var, bits, F, up, p, n_rules, nf = z
    if kind == 1:
        zs = (wr, vr * sinc(eth), ex, ey, 0.0)
    else:
        zs = (ex, ey, math.sin(eth), ey * ey, vr * sinc(eth))
    for k in range(p):
        store(up, k, membership(zs[k], load(lo, k), load(hi, k), load(var, k)))
    u0 = u1 = u2 = 0.0
    for m in range(n_rules):
        h = 1.0
        for k in range(p):
            if load(var, k) != 0.0:
                u = load(up, k)
                h *= u if load(bits, m * p + k) == 1.0 else 1.0 - u
        q = m * nf * 3
        u0 += h * (load(F, q) * ex + load(F, q + 1) * ey + load(F, q + 2) * eth)
        u1 += h * (load(F, q + 3) * ex + load(F, q + 4) * ey + load(F, q + 5) * eth)
        if kind == 2:
            u2 += h * (load(F, q + 6) * ex + load(F, q + 7) * ey + load(F, q + 8) * eth)
    if kind == 1:
        return vr * ce - u0, wr - u1
    return vr * ce + -u0 * ex, wr + vr * (-u1 * ey + -u2 * se)


# The vectorised kernel's blend: no loop, so that the lane loop around it stays one straight
# body. The rules are in itertools.product order over the varying premises (SectorRules: the
# first the most significant bit, "1 - u" before "u"), so a depth-first walk of their two
# factors visits them in table order, and rule m's weight is the product of the factors on its
# path, left to right: the scalar loop's products, each prefix computed once, and its sum order.
# The walk's depth is a constant of each inlined copy (``z``'s last member): the number of
# varying premises, or more, the premises past them not varying (u = 1: "1 - u" weighs their
# zero rows 0, "u" leaves the products unchanged).


@jit
def _rule(acc, h, m, e, F, kind):
    """The sums with rule m's share added: h (F_m e) for each output (F_m's rows of 3)."""
    F, w = F[0], F[1] + 9 * m  # the table's address and rule m's offset in it
    ex, ey, eth = e
    return (acc[0] + h * (load(F, w) * ex + load(F, w + 1) * ey + load(F, w + 2) * eth),
            acc[1] + h * (load(F, w + 3) * ex + load(F, w + 4) * ey + load(F, w + 5) * eth),
            acc[2] + h * (load(F, w + 6) * ex + load(F, w + 7) * ey + load(F, w + 8) * eth)
            if kind == 2 else 0.0)


@jit
def _rules(acc, lo, hi, m, e, F, kind):
    """The two rules 2m (weight ``lo``) and 2m + 1 (``hi``) of the last premise."""
    return _rule(_rule(acc, lo, 2 * m, e, F, kind), hi, 2 * m + 1, e, F, kind)


@jit
def _rules4(acc, h, u, m, e, F, kind, depth):
    return _rules(acc, h * (1.0 - u[4]), h * u[4], m, e, F, kind)


@jit
def _rules3(acc, h, u, m, e, F, kind, depth):
    lo, hi = h * (1.0 - u[3]), h * u[3]
    if depth > 4:
        return _rules4(_rules4(acc, lo, u, 2 * m, e, F, kind, depth), hi, u, 2 * m + 1, e, F,
                       kind, depth)
    return _rules(acc, lo, hi, m, e, F, kind)


@jit
def _rules2(acc, h, u, m, e, F, kind, depth):
    lo, hi = h * (1.0 - u[2]), h * u[2]
    if depth > 3:
        return _rules3(_rules3(acc, lo, u, 2 * m, e, F, kind, depth), hi, u, 2 * m + 1, e, F,
                       kind, depth)
    return _rules(acc, lo, hi, m, e, F, kind)


@jit
def _rules1(acc, h, u, m, e, F, kind, depth):
    lo, hi = h * (1.0 - u[1]), h * u[1]
    if depth > 2:
        return _rules2(_rules2(acc, lo, u, 2 * m, e, F, kind, depth), hi, u, 2 * m + 1, e, F,
                       kind, depth)
    return _rules(acc, lo, hi, m, e, F, kind)


@jit
def membership(zk, lo, hi, varies):
    """A premise's membership at zk, its box [lo, hi] (SectorRules: clipped to [0, 1]; 1 if
    it does not vary)."""
    u = min(max((zk - lo) / (hi - lo), 0.0), 1.0)
    return u if varies != 0.0 else 1.0


@jit
def _pick(zs, c):
    """zs[c] for a float c in 0..4 (the same for every lane: selects, no indexing)."""
    return (zs[0] if c == 0.0 else zs[1] if c == 1.0 else zs[2] if c == 2.0 else
            zs[3] if c == 3.0 else zs[4])


@jit
def _level_u(zs, tab, lo, hi, var, col, k):
    """The membership of the walk's premise k (the tables at offsets of ``tab``)."""
    return membership(_pick(zs, load(tab, col + k)), load(tab, lo + k), load(tab, hi + k),
                      load(tab, var + k))


@jit
def fuzzy_tree(kind, ex, ey, eth, ce, se, vr, wr, z):
    """:func:`fuzzy_rules` branch-free, ``sin e_theta`` for sin(e_theta): ``z`` = (address, and the
    offsets there of lo, hi, varying, premise, F; the walk's depth): the premise boxes in walk
    order (the varying premises first; column k is the law's premise ``premise[k]``), F with 9
    columns and a row per path of the walk (zeros where a premise past the varying ones is
    "1 - u"). One address, so that the vectoriser sees the tables and the lanes' rows at known
    distances.
    The rule loop's products and sums; its inputs differ by sin(e_theta) only (round-off)."""
    tab, lo, hi, var, col, F, depth = z
    # sin e_theta as the addition formulas give it: sin(atan2(se, ce)) = se / |(ce, se)|, and
    # |(ce, se)| = 1 to a few ulps (tests/test_fuzzy_walk.py); a polynomial sine less per
    # stage: PDC 1.8x Kanayama's time per robot-step, against 2.2x with sincos(e_theta)
    sn = se
    vs = vr * (sn / eth if eth != 0.0 else 1.0)  # v_r sinc(e_theta)
    pdc = kind == 1
    zs = (wr, vs, ex, ey, 0.0) if pdc else (ex, ey, sn, ey * ey, vs)
    u = (_level_u(zs, tab, lo, hi, var, col, 0), _level_u(zs, tab, lo, hi, var, col, 1),
         _level_u(zs, tab, lo, hi, var, col, 2), _level_u(zs, tab, lo, hi, var, col, 3),
         _level_u(zs, tab, lo, hi, var, col, 4))
    e, zero, F = (ex, ey, eth), (0.0, 0.0, 0.0), (tab, F)
    if depth == 1:
        u0, u1, u2 = _rules(zero, 1.0 - u[0], u[0], 0, e, F, kind)
    else:
        u0, u1, u2 = _rules1(_rules1(zero, 1.0 - u[0], u, 0, e, F, kind, depth), u[0], u, 1,
                             e, F, kind, depth)
    if pdc:
        return vr * ce - u0, wr - u1
    return vr * ce + -u0 * ex, wr + vr * (-u1 * ey + -u2 * se)


@jit
def law(kind, ex, ey, eth, ce, se, vr, wr, g, z, t=0.0):
    """(v_d, w_d) of the kinematic law ``kind`` (CONTROLLER_KIND) at stage time ``t`` [s].

    The built-in laws do not depend on ``t``; a user law
    (:func:`formation_lib.custom_law`) does, and :mod:`formation_lib.sim._custom` compiles a copy
    of the kernels in which this function is replaced by one that calls it."""
    if kind == 0:
        return kanayama(ex, ey, ce, se, vr, wr, g)
    return fuzzy(kind, ex, ey, eth, ce, se, vr, wr, z)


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


# --- the metrics' per-sample terms (metrics.tracking_metrics's definitions) ------------------


@jit
def sample_terms(o):
    """(|e_xy|^2, |v_r - v_d|, |w_r - w_d|, max |eta|) of the stage outputs ``o``."""
    ex, ey = o[O_EX], o[O_EY]
    return (ex * ex + ey * ey, abs(o[O_VR] - o[O_VD]), abs(o[O_WR] - o[O_WD]),
            max(abs(o[O_ER]), abs(o[O_EL])))


# --- the sampled-data loop (simulate's control_period; ClosedLoop.sample / held_derivative) --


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
