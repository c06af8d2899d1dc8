"""The posture error and the kinematic laws for the compiled kernels (private): eq. 10,
Kanayama's law (eq. 11), the fuzzy laws (PDC, eq. 12; paper-literal) in the scalar kernel's
rule loop and the vectorised kernel's branch-free walk, and the law dispatch a user law
(:func:`formation_lib.custom_law`) replaces. Part of the kernels' equations
(:mod:`formation_lib.sim._equations` lists them all).
"""

import math

from numba import njit, types
from numba.extending import overload

from formation_lib.sim._eq_memory import load, store
from formation_lib.sim._eq_trig import atan2_poly, sinc, trig
from formation_lib.sim._layout import (
    TH,
    X,
    Y,
)

jit = njit(cache=True, nogil=True, error_model="numpy")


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
