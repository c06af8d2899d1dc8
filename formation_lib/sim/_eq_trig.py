"""Trigonometry for the compiled kernels (private): a branch-free polynomial sine/cosine and
arctangent the loop vectoriser can widen, and the angle helpers.

``poly``: the functions that need a sine or a cosine take this flag. True selects
:func:`sincos` (fdlibm's polynomial, branch-free) and False libm's ``sin``/``cos``, the scalar
kernel's choice. The drivers pass a constant, so after inlining only one side is left in the
code. Part of the kernels' equations (:mod:`formation_lib.sim._equations` lists them all).
"""

import math

from numba import njit

jit = njit(cache=True, nogil=True, error_model="numpy")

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
