"""The vectorised (structure-of-arrays) batch kernel of :mod:`formation_lib.sim.engine` (private).

It integrates the same closed loop as :mod:`formation_lib.sim._kernel`, from the same
:class:`~formation_lib.sim.engine.CompiledPlan`, with the same equations
(:mod:`formation_lib.sim._equations`, ``poly=True``) and the same RK4 step, but several robots
per instruction: robots are the innermost loop, so LLVM's loop vectoriser turns each line of
the step into packed AVX2/AVX-512 arithmetic on 4 or 8 robots. :func:`run` has the signature
and results of :func:`formation_lib.sim.engine.run`, which dispatches to it (see
:func:`formation_lib.sim.engine.kernel_choice`).

Why this design
---------------
* **Structure of arrays, blocks of robots.** A block of :data:`LANES` robots lives in one
  scratch buffer, one row of :data:`LANES` doubles per quantity (11 states, follower heading,
  reference parts at the three stage times, stage-1 outputs, metric accumulators; then the
  fuzzy law's tables: ~110 rows, 14 KB, inside a 32 KB L1). Every access is
  ``buffer[row * LANES + lane]`` with ``row`` and ``LANES`` compile-time constants, so LLVM
  sees one base pointer and constant distances between rows: it proves the rows do not overlap
  and needs no runtime alias check. (The throw-away probe of issue 13 used one array per
  quantity; there the vectoriser gives up with "too many memory checks needed" unless its
  thresholds are raised.) The block is copied in from, and out to,
  the plan's robot-major arrays once per call, which costs nothing next to the steps.
* **Branch-free lanes.** The loop vectoriser only handles a loop body it can if-convert and
  that calls nothing it cannot widen: no ``libm`` ``sin``/``cos`` (numba has no vector math
  library here), no ``atan2``/``hypot``, no early exit. Hence the equations' ``poly`` side (a
  polynomial sincos, fdlibm's, <= 1 ulp; ``sqrt`` for ``hypot``), the wheel limiter as a
  select, the metric maxima as selects on monotone surrogates (squared norms; a pseudo-angle
  for ``|e_theta|``, converted by ``atan2`` once at the end), and the finiteness test as one
  value per lane, scanned by a short scalar loop after each step.
* **Uniform branches outside the lane loops.** A block holds robots of one kind only (curve
  kind, formation reading, constant or changing formation): :func:`run` sorts the batch into
  such groups, so the kind branches are taken once per block-step, not per lane, and no lane
  computes a path it does not use. References are evaluated once per distinct stage time
  (``t + dt/2`` and ``t + dt``, the latter kept for the next step), as in the scalar kernel,
  and a curve all lanes share once per block (5 % of Kanayama's time on a shared circle).
* **Bit-identical in any thread count.** Every robot's arithmetic is the same in every lane and
  block (no reductions across lanes, no fast-math, no FMA contraction: numba leaves
  ``fp-contract`` off), and a partial block is padded with copies of a real robot, so results
  do not depend on the blocks the threads take nor on the lane a robot sits in.
* **Recording.** ``record="metrics"`` updates the accumulators in a vectorised loop on every
  recorded step, one loop per case (first sample or not, steady or not; branches inside the
  loop cost 20 % of Kanayama's time); recorded channels (``record="all"`` or a subset) are
  stored from the stage-1 outputs by a scalar loop on recorded steps only (``atan2`` for the
  angles, the stores are strided), so traces cost what their memory traffic costs.
* **LLVM options, set once and scoped.** :func:`compiled` compiles the kernel (or loads it
  from numba's disk cache) once per process, with two options set through
  ``llvmlite.binding.set_option`` for the duration of that compile only and restored
  afterwards, so no other numba function in the process, the scalar kernel among them, is
  compiled with them (``_vbuild._options`` gives the values and why). :func:`vector_info`
  reports the packed instructions the compiled code holds; ``tests/test_vkernel.py`` fails if
  there are none. Timings against the scalar kernel: ``benchmarks/bench_vector.py`` and
  ``benchmarks/results.md``. Below ``engine.VECTOR_MIN_ROBOTS`` robots the padding costs more
  than the vectors save.

The fuzzy laws (:class:`~formation_lib.control.pdc.PdcController`,
:class:`~formation_lib.control.literal.LiteralPdcController`) run in the same lane loop as
Kanayama's, through the same ``_equations.rk4_step``: their rule loop is written out as a walk
of the premises (``_eq_laws.fuzzy_tree``, the same numbers as the scalar rule loop), whose
depth :func:`fuzzy_step_block` makes a constant of each inlined copy; ``e_theta`` by a
polynomial ``atan2`` (``_eq_trig.atan2_poly``). Not vectorised (falls back to the scalar
kernel, see :func:`unsupported`): the ``"clip"`` limiter policy, kinematic runs without a wheel
limit, and angles outside the polynomial's reduction range (:data:`SINCOS_LIMIT`, checked
before the run for the references and during it for the robots' headings, which then rerun on
the scalar kernel).
"""

import math
import sys

import numpy as np
from numba import njit

from formation_lib.sim import _layout as L
from formation_lib.sim import _vbuild
from formation_lib.sim._eq_memory import load, store
from formation_lib.sim._eq_reference import (
    changing_slot,
    circle,
    lemniscate,
    line,
    rigid_part,
    sbc_part,
    tangent_part,
)
from formation_lib.sim._eq_samples import channel_views, fail_code, params, record, sample_terms
from formation_lib.sim._eq_trig import SINCOS_LIMIT, sincos, wrap
from formation_lib.sim._equations import rk4_step

__all__ = ["LANES", "SINCOS_LIMIT", "sincos", "run", "unsupported", "vector_info"]

jit = njit(cache=True, nogil=True, error_model="numpy")

LANES = 16
"""Robots per block (a multiple of every vector width: 4 doubles with AVX2, 8 with AVX-512)."""


@jit
def sincos_array(x, s, c):
    """sin and cos of every element of x into s and c (for the accuracy test and the
    instruction check; the same loop shape as the kernel's)."""
    for k in range(x.shape[0]):
        s[k], c[k] = sincos(x[k])


# --- the scratch buffer: one row of LANES doubles per quantity --------------------------------

_NEXT_ROW = [0]


def _rows(count: int) -> int:
    """The first of ``count`` consecutive buffer rows (allocated at import)."""
    first = _NEXT_ROW[0]
    _NEXT_ROW[0] += count
    return first


S = _rows(L.N_STATE)  # the 11 states
HF = _rows(1)  # follower heading
CUR, MID, NXT = _rows(L.N_PART), _rows(L.N_PART), _rows(L.N_PART)  # at t, t + dt/2, t + dt
CV = _rows(8)  # curve: x, y, dx, dy, ddx, ddy, dddx, dddy
FL = _rows(8)  # formation slot: l, l', l'', cos phi, sin phi, phi', phi'' (and a pad row)
P = _rows(L.ROW)  # the plan row
OD = _rows(1)  # d for "offset" (point behind the SBC point), 0 for "direct"
G = _rows(3)  # 3 Kanayama gains
# stage-1 values of the last step: pose, follower heading, the cos/sin pair of the reference
# part (theta_r), reference x, y (8 consecutive rows), then the stage outputs (L.O_* layout)
OUT_POSE, OUT_HF, OUT_QC, OUT_QS, OUT_RX, OUT_RY = (_rows(3), _rows(1), _rows(1), _rows(1),
                                                    _rows(1), _rows(1))
OUT = _rows(L.N_OUT)
OK = _rows(1)  # 1 if the reference parts of the step were defined (rigid reading), else 0
CHK = _rows(1)  # 0 for a healthy lane, else NaN (non-finite, stopped, or out of range)
A = _rows(L.N_VACC)  # metric accumulators, L.V_* layout
KEEP = _rows(L.N_STATE + 1)  # the state and heading kept over the final sample's step
N_PREMISES = 5  # the paper-literal law's; PDC's 4 are padded with one that does not vary
# the fuzzy law's tables (fuzzy_tables): 4 rows of N_PREMISES, then up to 2^5 rules of 9
TAB = _rows(-(-(4 * N_PREMISES + 9 * 2**N_PREMISES) // LANES))
N_ROWS = _NEXT_ROW[0]


@jit
def _copy_rows(a, dst, src, count):
    for q in range(count * LANES):
        store(a, dst * LANES + q, load(a, src * LANES + q))


@jit
def ld(a, row, r):
    return load(a, row * LANES + r)


@jit
def st(a, row, r, value):
    store(a, row * LANES + r, value)


@jit
def ld7(a, row, r):
    return (ld(a, row, r), ld(a, row + 1, r), ld(a, row + 2, r), ld(a, row + 3, r),
            ld(a, row + 4, r), ld(a, row + 5, r), ld(a, row + 6, r))


@jit
def ld8(a, row, r):
    return ld7(a, row, r) + (ld(a, row + 7, r),)


@jit
def ld9(a, row, r):
    return ld8(a, row, r) + (ld(a, row + 8, r),)


@jit
def ld11(a, row, r):
    return ld9(a, row, r) + (ld(a, row + 9, r), ld(a, row + 10, r))


@jit
def ld_row(a, r):
    return ld11(a, P, r) + (ld(a, P + 11, r), ld(a, P + 12, r), ld(a, P + 13, r))


@jit
def st11(a, row, r, v):
    """Store the 11-tuple v in rows row..row+10 (explicit: a loop indexing a tuple would keep
    an inner loop in the lane loop, which the vectoriser refuses)."""
    st_first8(a, row, r, v)
    st(a, row + 8, r, v[8])
    st(a, row + 9, r, v[9])
    st(a, row + 10, r, v[10])


@jit
def st_first8(a, row, r, v):
    st(a, row, r, v[0])
    st(a, row + 1, r, v[1])
    st(a, row + 2, r, v[2])
    st(a, row + 3, r, v[3])
    st(a, row + 4, r, v[4])
    st(a, row + 5, r, v[5])
    st(a, row + 6, r, v[6])
    st(a, row + 7, r, v[7])


@jit
def st_part(a, row, r, q):
    """A reference part (its defined flag as 1.0 / 0.0)."""
    st_first8(a, row, r, q)
    st(a, row + L.Q_OK, r, 1.0 if q[L.Q_OK] else 0.0)


# --- reference parts (per block; kind, reading and change are uniform) -----------------------


@jit
def _curve(a, r, t, kind):
    """The curve of lane r at time t (``kind`` a constant where the lanes are vectorised)."""
    if kind == L.K_CIRCLE:
        return circle(ld(a, P + 1, r), ld(a, P + 2, r), ld(a, P + 3, r), ld(a, P + 4, r),
                      ld(a, P + 5, r), t, True)
    if kind == L.K_LINE:
        return line(ld(a, P + 1, r), ld(a, P + 2, r), ld(a, P + 3, r), ld(a, P + 4, r), t)
    return lemniscate(ld(a, P + 1, r), ld(a, P + 2, r), ld(a, P + 3, r), ld(a, P + 4, r), t,
                      True)


@jit
def part_block(a, slot, t, kind, mode, changing, shared):
    """The reference parts of the block at time t into rows slot..slot+8. ``shared``: every
    lane has the same curve (_load_block), computed once (the same expression, so the same
    floats) and, on the curve itself, its part too."""
    if shared:
        cv = _curve(a, 0, t, kind)
        if mode == L.F_NONE:
            q = tangent_part(cv)
            for r in range(LANES):
                st_part(a, slot, r, q)
            return
        for r in range(LANES):
            st_first8(a, CV, r, cv)
    elif kind == L.K_CIRCLE:
        for r in range(LANES):
            st_first8(a, CV, r, _curve(a, r, t, L.K_CIRCLE))
    elif kind == L.K_LINE:
        for r in range(LANES):
            st_first8(a, CV, r, _curve(a, r, t, L.K_LINE))
    else:
        for r in range(LANES):
            st_first8(a, CV, r, _curve(a, r, t, L.K_LEMNISCATE))
    if mode == L.F_NONE:
        for r in range(LANES):
            st_part(a, slot, r, tangent_part(ld8(a, CV, r)))
        return
    if changing:
        for r in range(LANES):
            st_first8(a, FL, r, changing_slot(ld_row(a, r), t, True) + (0.0,))
    if mode == L.F_RIGID:
        for r in range(LANES):
            st_part(a, slot, r, rigid_part(ld8(a, CV, r), ld7(a, FL, r), True))
    else:
        for r in range(LANES):
            st_part(a, slot, r, sbc_part(ld8(a, CV, r), ld7(a, FL, r)))


# --- one RK4 step per lane ---------------------------------------------------------------------


@jit
def _store_stage1(a, r, s, hf, cur, ra, o):
    """The stage-1 values, read by the metrics and the recorder on recorded steps."""
    st_first8(a, OUT_POSE, r, (s[0], s[1], s[2], hf, cur[L.Q_C], cur[L.Q_S], ra[0], ra[1]))
    st_first8(a, OUT, r, o)
    st_first8(a, OUT + 8, r, o[8:])


@jit
def lane_step(a, r, dt, moving, kind, pl, md, pd, limit, dyn, z, t=0.0):
    """One RK4 step of lane r with the law ``kind`` from time ``t`` (read by a user law only)."""
    s = ld11(a, S, r)
    hf = ld(a, HF, r)
    od, d = ld(a, OD, r), ld(a, P + L.R_D, r)
    g = (ld(a, G, r), ld(a, G + 1, r), ld(a, G + 2, r))
    cur, mid, nxt = ld9(a, CUR, r), ld9(a, MID, r), ld9(a, NXT, r)
    s1, hf1, ra, o = rk4_step(s, hf, cur, mid, nxt, dt, moving, od, d, kind != 0, kind, g, z,
                              pl, md, pd, limit, False, dyn, True, None, t)
    _store_stage1(a, r, s, hf, cur, ra, o)
    _finish_lane(a, r, s1, hf1)


@jit
def _finish_lane(a, r, s1, hf1):
    """Store the new state and heading of lane r, and its health (CHK) for the scalar check."""
    st11(a, S, r, s1)
    st(a, HF, r, hf1)
    ok = min(ld(a, CUR + L.Q_OK, r), ld(a, MID + L.Q_OK, r), ld(a, NXT + L.Q_OK, r))
    st(a, OK, r, ok)
    # the t + dt reference part is the next step's t part
    for q in range(L.N_PART):
        st(a, CUR + q, r, ld(a, NXT + q, r))
    total = (s1[0] + s1[1] + s1[2] + s1[3] + s1[4] + s1[5] + s1[6] + s1[7] + s1[8] + s1[9]
             + s1[10])
    # 0 for a healthy lane; NaN when the state is non-finite, the rigid reference point
    # stopped, or an angle left the range of sincos (told apart by the scalar check)
    bad = ok == 0.0 or max(abs(s1[L.TH]), abs(hf1)) > SINCOS_LIMIT
    st(a, CHK, r, math.nan if bad else total * 0.0)


@jit
def step_block(a, dt, moving, kind, pl, md, pd, limit, dyn, z, t=0.0):
    """One RK4 step of every lane from time ``t`` (the loop LLVM vectorises; ``kind`` and
    ``moving`` are constants at each call site once inlined, so no lane branches on them)."""
    if moving:
        for r in range(LANES):
            lane_step(a, r, dt, True, kind, pl, md, pd, limit, dyn, z, t)
    else:
        for r in range(LANES):
            lane_step(a, r, dt, False, kind, pl, md, pd, limit, dyn, z, t)


@jit
def fuzzy_step_block(a, dt, moving, law, pl, md, pd, limit, dyn, z, t):
    """:func:`step_block` with a fuzzy law: its kind and the depth of its rule walk constants
    in each call (:func:`fuzzy_tables`; a copy for a user law replaces this function by a
    stub, ``_custom``). PDC's default design has 3 varying premises of 4."""
    tab, lo, hi, var, col, f, depth = z
    if law == 2:
        step_block(a, dt, moving, 2, pl, md, pd, limit, dyn, (tab, lo, hi, var, col, f, 5), t)
    elif depth == 3:
        step_block(a, dt, moving, 1, pl, md, pd, limit, dyn, (tab, lo, hi, var, col, f, 3), t)
    else:
        step_block(a, dt, moving, 1, pl, md, pd, limit, dyn, (tab, lo, hi, var, col, f, 4), t)


# --- metrics (metrics.tracking_metrics's definitions, as selects) ---------------------------


@jit
def _key(ce, se):
    """A pseudo-angle increasing with |e_theta| on [0, pi] (for the running maxima)."""
    return abs(se) if ce >= 0.0 else 2.0 - abs(se)


@jit
def _angle_max(a, r, key, se, ce, col):
    """Keep (key, sin, cos) in columns col.. when key beats the stored one."""
    up = key > ld(a, A + col, r)
    st(a, A + col + 2, r, ce if up else ld(a, A + col + 2, r))
    st(a, A + col + 1, r, se if up else ld(a, A + col + 1, r))
    st(a, A + col, r, key if up else ld(a, A + col, r))


@jit
def _max(a, r, col, value):
    st(a, A + col, r, max(value, ld(a, A + col, r)))


@jit
def metrics_block(a, j, steady, frac, floor):
    """Update the accumulators with sample j (the stage-1 outputs of the last step): one lane
    loop per case, so that no lane loop branches (the cases are constants in _sample)."""
    fj = float(j)
    if j == 0 and steady:
        for r in range(LANES):
            _sample(a, r, fj, frac, floor, True, True)
    elif j == 0:
        for r in range(LANES):
            _sample(a, r, fj, frac, floor, True, False)
    elif steady:
        for r in range(LANES):
            _sample(a, r, fj, frac, floor, False, True)
    else:
        for r in range(LANES):
            _sample(a, r, fj, frac, floor, False, False)


@jit
def _sample(a, r, fj, frac, floor, first, steady):
    o = ld8(a, OUT, r) + ld8(a, OUT + 8, r)
    pos2, kv, kw, eta = sample_terms(o)
    ce, se = o[L.O_CE], o[L.O_SE]
    pos = math.sqrt(pos2)
    key = _key(ce, se)
    if first:
        # the steady maxima start at 0 (key -1: any sample replaces it), as _kernel
        v = (pos, pos2, 0.0, key, se, ce, -1.0, 0.0, 1.0, max(frac * pos, floor), -1.0, kw,
             0.0, kv, 0.0, eta)
        st_first8(a, A, r, v)
        st_first8(a, A + 8, r, v[8:])
    else:
        _max(a, r, L.V_POS2, pos2)
        _angle_max(a, r, key, se, ce, L.V_KEY)
        _max(a, r, L.V_KW, kw)
        _max(a, r, L.V_KV, kv)
        _max(a, r, L.V_ETA, eta)
    if steady:
        _max(a, r, L.V_POS2_SS, pos2)
        _angle_max(a, r, key, se, ce, L.V_KEY_SS)
        _max(a, r, L.V_KW_SS, kw)
        _max(a, r, L.V_KV_SS, kv)
    st(a, A + L.V_LAST_OUT, r,
       fj if pos > ld(a, A + L.V_BAND, r) else ld(a, A + L.V_LAST_OUT, r))


# --- recorded channels (a scalar loop on recorded steps only) --------------------------------


@jit
def record_block(a, j, r0, nb, n, gid, moving, ch, want):
    """Store sample j of the block's nb real lanes in the requested channels (the scalar
    kernel's ``record``; the angles by ``atan2``, on recorded steps only)."""
    for r in range(nb):
        o = ld8(a, OUT, r) + ld8(a, OUT + 8, r)
        eth = math.atan2(o[L.O_SE], o[L.O_CE]) if want[L.CH_ERR] else 0.0
        th_r = (wrap(ld(a, OUT_HF, r)) if moving
                else math.atan2(ld(a, OUT_QS, r), ld(a, OUT_QC, r)))
        record(j, gid[r0 + r], n, (ld(a, OUT_POSE, r), ld(a, OUT_POSE + 1, r),
                                   ld(a, OUT_POSE + 2, r)),
               th_r, (ld(a, OUT_RX, r), ld(a, OUT_RY, r)), o[:L.O_ETH] + (eth,) + o[L.O_CE:],
               ch, want)


# --- the kernel ------------------------------------------------------------------------------


@jit
def _check(a, r0, nb, i, status):
    """After step i: status of the lanes that failed in it; True if any lane is healthy."""
    alive = False
    for r in range(nb):
        if status[r0 + r, L.ST_CODE] != L.S_OK:
            continue
        if ld(a, CHK, r) == 0.0:
            alive = True
            continue
        code, step, comp = L.S_NONFINITE, i + 1, 0
        if ld(a, OK, r) == 0.0:
            code, step = L.S_RIGID_STOPPED, i
        elif max(abs(ld(a, S + L.TH, r)), abs(ld(a, HF, r))) > SINCOS_LIMIT:
            code = L.S_SINCOS
        else:
            comp = fail_code(ld11(a, S, r))
        status[r0 + r, L.ST_CODE], status[r0 + r, L.ST_STEP] = code, step
        status[r0 + r, L.ST_COMPONENT] = comp
    return alive


@jit
def _load_block(a, b0, nb, state, heading, rows, gains, acc, metrics):
    for r in range(LANES):
        # a partial block is padded with copies of its first robot (never written back)
        src = b0 + r if r < nb else b0
        for q in range(L.N_STATE):
            st(a, S + q, r, state[src, q])
        st(a, HF, r, heading[src])
        for q in range(L.ROW):
            st(a, P + q, r, rows[src, q])
        st(a, OD, r, rows[src, L.R_D] if rows[src, L.R_FOLLOW] == L.F_OFFSET else 0.0)
        for q in range(3):
            st(a, G + q, r, gains[src, q])
        # a constant formation: its slot once (part_block computes a changing one)
        const = (rows[src, L.R_L0], 0.0, 0.0, math.cos(rows[src, L.R_PHI0]),
                 math.sin(rows[src, L.R_PHI0]), 0.0, 0.0)
        for q in range(7):
            st(a, FL + q, r, const[q])
        if metrics:
            for q in range(L.N_VACC):
                st(a, A + q, r, acc[src, q])
    shared = True  # the same curve in every lane (part_block)
    for r in range(1, nb):
        for q in range(L.R_CURVE + 5):
            shared = shared and rows[b0 + r, q] == rows[b0, q]
    return shared


@jit
def kernel(ints, floats, state, heading, rows, gains, rules, premises, acc, gid, channels,
           status, fuzzy=None):
    """Advance robots ``ints[I_R0]..ints[I_R1]-1`` (one group: same curve kind, reading and
    change, ``ints[I_CURVE..I_MOVING]``) from step ``ints[I_STEP0]`` to ``ints[I_STEP1]``,
    LANES at a time; see run(). ``state``/``heading``/``rows``/``gains``/``acc``/``status``
    are in group order, the recorded channels in the caller's (``gid``). ``fuzzy``: None for
    Kanayama (or a user law), True for a fuzzy law; numba removes the other law's path at
    compile time, so each is its own specialisation, compiled with its own LLVM options
    (``_vbuild._options``)."""
    buf = np.zeros(N_ROWS * LANES)
    a = buf.ctypes.data
    # the fuzzy law's tables (fuzzy_tables; _eq_laws.fuzzy_tree) in the block's buffer: lo,
    # hi, varies, the premise of each column, F; and the walk's depth, which fuzzy_tables
    # chose: F has a row per path, 2^depth
    depth = 0
    while (1 << depth) < rules.shape[0]:
        depth += 1
    w = TAB * LANES
    for q in range(4 * N_PREMISES):
        store(a, w + q, premises[q // N_PREMISES, q % N_PREMISES])
    for q in range(rules.size):
        store(a, w + 4 * N_PREMISES + q, rules[q // 9, q % 9])
    z = (a, w, w + N_PREMISES, w + 2 * N_PREMISES, w + 3 * N_PREMISES, w + 4 * N_PREMISES,
         depth)
    pl, md, pd = params(floats)
    dt, limit = floats[L.FL_DT], floats[L.FL_LIMIT]
    frac, floor = floats[L.FL_FRAC], floats[L.FL_FLOOR]
    i0, i1, n_steps, every = ints[L.I_STEP0], ints[L.I_STEP1], ints[L.I_N_STEPS], \
        ints[L.I_EVERY]
    j_steady, dyn = ints[L.I_J_STEADY], ints[L.I_DYN] != 0
    kind, mode = float(ints[L.I_CURVE]), float(ints[L.I_MODE])
    changing, moving = ints[L.I_CHANGING] != 0, ints[L.I_MOVING] != 0
    law = ints[L.I_LAW]
    final = ints[L.I_STEP1] == n_steps and n_steps % every == 0  # the final sample is ours
    ch, want = channel_views(channels, acc)
    metrics, n = want[L.N_CHANNELS], state.shape[0]
    recording = False
    for q in range(L.N_CHANNELS):
        recording = recording or want[q]
    for b0 in range(ints[L.I_R0], ints[L.I_R1], LANES):
        nb = min(LANES, ints[L.I_R1] - b0)
        shared = _load_block(a, b0, nb, state, heading, rows, gains, acc, metrics)
        skip = True
        for r in range(nb):
            if status[b0 + r, L.ST_CODE] == L.S_OK:
                skip = False
        if skip:
            continue
        part_block(a, CUR, i0 * dt, kind, mode, changing, shared)
        countdown = (every - i0 % every) % every
        j = (i0 + every - 1) // every
        i = i0
        while i < i1 or (final and i == i1):
            # the final sample (i == i1 == n_steps) is the stage-1 outputs of one more step,
            # whose new state is not kept: one call site of the step per law, so one copy
            last = i == i1
            rec = countdown == 0 or last
            countdown = every - 1 if rec else countdown - 1
            if last:
                j = n_steps // every
                _copy_rows(a, KEEP, S, L.N_STATE + 1)
            part_block(a, MID, i * dt + 0.5 * dt, kind, mode, changing, shared)
            part_block(a, NXT, (i + 1) * dt, kind, mode, changing, shared)
            if fuzzy is None:
                step_block(a, dt, moving, 0, pl, md, pd, limit, dyn, z, i * dt)
            else:
                fuzzy_step_block(a, dt, moving, law, pl, md, pd, limit, dyn, z, i * dt)
            if last:
                _copy_rows(a, S, KEEP, L.N_STATE + 1)
            if rec:
                if metrics:
                    metrics_block(a, j, j >= j_steady, frac, floor)
                if recording:
                    record_block(a, j, b0, nb, n, gid, moving, ch, want)
                j += 1
            # every lane stopped: on to the final sample, as the scalar kernel
            i = i + 1 if last or _check(a, b0, nb, i, status) else i1
        for r in range(nb):
            for q in range(L.N_STATE):
                state[b0 + r, q] = ld(a, S + q, r)
            heading[b0 + r] = ld(a, HF, r)
            if metrics:
                for q in range(L.N_VACC):
                    acc[b0 + r, q] = ld(a, A + q, r)


# --- compiling (with the vectoriser's LLVM options, formation_lib.sim._vbuild) -----------------


def signature(fuzzy: bool = False):
    """The kernel's argument types: Kanayama's specialisation, or the fuzzy laws'."""
    from numba import types as t

    f2, f1, i1 = t.float64[:, ::1], t.float64[::1], t.int64[::1]
    f3 = t.float64[:, :, ::1]
    channels = t.Tuple((f3,) * 8 + (t.boolean[:, ::1],))
    return (i1, f1, f2, f1, f2, f2, f2, f2, f2, i1, channels, t.int64[:, ::1],
            t.boolean if fuzzy else t.none)


def compiled(fuzzy: bool = False):
    """The kernel, its specialisation for Kanayama or the fuzzy laws compiled (or loaded from
    numba's disk cache) once per process (:func:`formation_lib.sim._vbuild.compiled`)."""
    return _vbuild.compiled(sys.modules[__name__], fuzzy)


def vector_info() -> dict:
    """Packed instructions of the compiled kernel
    (:func:`formation_lib.sim._vbuild.vector_info`)."""
    return _vbuild.vector_info(sys.modules[__name__])


# --- the Python side: groups, blocks, threads ------------------------------------------------


def angle_bound(p, t_final: float) -> float:
    """The largest |angle| the references pass to :func:`sincos` over [0, t_final] [rad]."""
    rows, c = p.rows, L.R_CURVE
    kind, mode = rows[:, L.R_KIND], rows[:, L.R_FOLLOW]
    # circle: phi0 + rate t (parameters 3, 4); lemniscate: 2 bw t (parameter 1)
    bound = np.where(kind == L.K_CIRCLE, np.abs(rows[:, c + 3]) + np.abs(rows[:, c + 4])
                     * t_final, 0.0)
    bound = np.maximum(bound, np.where(kind == L.K_LEMNISCATE,
                                       2.0 * np.abs(rows[:, c + 1]) * t_final, 0.0))
    bearings = np.maximum(np.abs(rows[:, L.R_PHI0]), np.abs(rows[:, L.R_PHI1]))
    return float(np.max(np.maximum(bound, np.where(mode != L.F_NONE, bearings, 0.0))))


def unsupported(p, n_steps: int, dt: float) -> str | None:
    """Why the vectorised kernel cannot run this plan, or None if it can."""
    if getattr(p, "sampled_or_noisy", False):
        return "control_period and wheel_speed_noise are run by the scalar kernel only"
    if getattr(p, "clip", False):
        return "wheel_limit_policy='clip' is run by the scalar kernel only"
    if not p.dynamics and math.isinf(p.limit):
        # without wheel states and without a limit only the position-error bound of the
        # envelope can stop a runaway, and the vector path checks wheel speeds only
        return "dynamics=False with no wheel limit is run by the scalar kernel only"
    if not angle_bound(p, n_steps * dt) <= SINCOS_LIMIT:
        return f"a reference angle exceeds the polynomial sincos range ({SINCOS_LIMIT:g} rad)"
    return None


def fuzzy_tables(p) -> tuple[np.ndarray, np.ndarray]:
    """A fuzzy law's tables as :func:`formation_lib.sim._eq_laws.fuzzy_tree` walks them:
    the premise boxes (rows lo, hi, varies, and the law's premise index), the varying
    premises first in their order, padded to :data:`N_PREMISES`; and F with a row of 9 (its
    outputs' gains, zero-padded) per path of the walk, rule m's at the path of its bits
    (SectorRules: 1 for a premise that does not vary), zeros elsewhere. Zeros for Kanayama.
    The walk's depth is chosen here, once: 5 for paper-literal, 3 for a PDC design with 3
    varying premises (the default: w_r is constant on a circle), else PDC's 4; F's 2^depth
    rows carry it to the kernel (:func:`fuzzy_step_block`'s copies)."""
    premises = np.zeros((4, N_PREMISES))
    premises[1], premises[3] = 1.0, np.arange(N_PREMISES)  # padding: box [0, 1], not varying
    if p.kind == 0:
        return np.zeros((1, 9)), premises
    n_p, n_rules = p.lo.shape[0], p.bits.shape[0]
    order = np.argsort(p.var == 0.0, kind="stable")  # the varying premises first
    premises[:, :n_p] = p.lo[order], p.hi[order], p.var[order], order
    n_var = int(np.count_nonzero(p.var))
    depth = 5 if p.kind == 2 else (3 if n_var == 3 else 4)
    path = (p.bits[:, order[:depth]] == 1.0).astype(np.int64) @ (2 ** np.arange(depth)[::-1])
    rules = np.zeros((2**depth, 9))
    flat = p.F.reshape(n_rules, -1)
    rules[path, :flat.shape[1]] = flat
    return rules, premises


def _metrics_columns(vacc: np.ndarray) -> np.ndarray:
    """The kernel's accumulators (``L.V_*``) as engine.METRIC_KEYS's columns (``L.M_*``)."""
    out = np.empty((vacc.shape[0], L.N_METRICS))
    out[:, L.M_POS0], out[:, L.M_BAND] = vacc[:, L.V_POS0], vacc[:, L.V_BAND]
    out[:, L.M_POS], out[:, L.M_POS_SS] = np.sqrt(vacc[:, L.V_POS2]), np.sqrt(vacc[:, L.V_POS2_SS])
    out[:, L.M_ORI] = np.abs(np.arctan2(vacc[:, L.V_SIN], vacc[:, L.V_COS]))
    out[:, L.M_ORI_SS] = np.abs(np.arctan2(vacc[:, L.V_SIN_SS], vacc[:, L.V_COS_SS]))
    out[:, L.M_LAST_OUT], out[:, L.M_ETA] = vacc[:, L.V_LAST_OUT], vacc[:, L.V_ETA]
    out[:, L.M_KW], out[:, L.M_KW_SS] = vacc[:, L.V_KW], vacc[:, L.V_KW_SS]
    out[:, L.M_KV], out[:, L.M_KV_SS] = vacc[:, L.V_KV], vacc[:, L.V_KV_SS]
    return out


class _OutOfRange(Exception):
    pass


def run(p, state0: np.ndarray, n_steps: int, dt: float, record_every: int,
        channels: dict[str, np.ndarray], metrics: dict | None, *, progress: bool = False,
        t_final: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`formation_lib.sim.engine.run` on the vectorised kernel (same arguments, results).

    Robots are sorted into groups of one curve kind, formation reading and change (a stable
    sort; results are put back in the caller's order), each group is cut into blocks of whole
    :data:`LANES`, and the blocks are handed to the threads as :func:`engine.run` does.
    A robot whose heading leaves :data:`SINCOS_LIMIT` makes the whole case rerun on the scalar
    kernel.
    """
    from formation_lib.sim import engine

    try:
        return _run(p, state0, n_steps, dt, record_every, channels, metrics, progress,
                    t_final)
    except _OutOfRange:
        return engine.run(p, state0, n_steps, dt, record_every, channels, metrics,
                          progress=progress, t_final=t_final, kernel="scalar")


def _run(p, state0, n_steps, dt, record_every, channels, metrics, progress, t_final):

    from formation_lib.sim import engine

    k = compiled(p.kind != 0)
    fuzzy = None if p.kind == 0 else True
    # the kernel is compiled for exactly these types (compiled() disables others)
    n_steps, dt, record_every = int(n_steps), float(dt), int(record_every)
    n = p.rows.shape[0]
    kind, mode = p.rows[:, L.R_KIND], p.rows[:, L.R_FOLLOW]
    changing = (p.rows[:, L.R_DURATION] > 0.0) & (mode != L.F_NONE)
    perm = np.lexsort((changing, mode, kind))
    state = np.zeros((n, L.N_STATE))
    state[:, :state0.shape[1]] = state0
    state = np.ascontiguousarray(state[perm])
    heading = np.ascontiguousarray(p.heading0[perm])
    rows = np.ascontiguousarray(p.rows[perm])
    gains = np.ascontiguousarray(p.gains[perm])
    status = np.zeros((n, 3), dtype=np.int64)
    gid = np.ascontiguousarray(perm, dtype=np.int64)
    ch = tuple(engine.kernel_channels(channels, n))
    if metrics is None:
        acc, j_steady, frac, floor = np.zeros((0, L.N_VACC)), 0, 0.0, 0.0
    else:
        acc, j_steady = np.zeros((n, L.N_VACC)), int(metrics["j_steady"])
        frac, floor = float(metrics["band_fraction"]), float(metrics["band_floor"])
    # groups: runs of equal (kind, reading, change) in the sorted order
    key = np.stack((kind[perm], mode[perm], changing[perm].astype(float)), axis=1)
    cuts = np.flatnonzero(np.any(np.diff(key, axis=0) != 0.0, axis=1)) + 1
    starts, ends = np.r_[0, cuts], np.r_[cuts, n]
    workers = engine._threads()
    threaded = workers > 1 and n > LANES and n * n_steps >= engine._MIN_THREADED_WORK
    size = LANES * max(1, -(-n // (8 * workers * LANES))) if threaded else n
    blocks = []
    for g0, g1 in zip(starts, ends, strict=True):
        for b in range(int(g0), int(g1), size):
            blocks.append((b, min(b + size, int(g1))))
    # chunks as the scalar path (engine._chunk_size): back in Python every few ms, where a
    # pending SIGINT raises KeyboardInterrupt, the progress bar moves and the envelope's
    # wheel-speed bound (formation_lib.sim.envelope) is checked on the chunk's final state.
    # The scalar kernel checks it at every step; here a runaway is stopped at the end of the
    # chunk it crossed the bound in (reported at that step), or, if it overflowed within the
    # chunk, as non-finite: either way the run raises SimulationDiverged and never returns it
    from formation_lib.sim.progress import Progress

    size_steps = engine._chunk_size(max(b1 - b0 for b0, b1 in blocks))
    wheel_bound = float(getattr(p, "wheel_bound", np.inf))
    floats = engine.kernel_floats(p, dt, frac, floor)
    rules, premises = fuzzy_tables(p)
    pool = None
    if threaded and len(blocks) > 1:
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=min(workers, len(blocks)))
    bar = Progress(progress, n_steps, dt, "numba, vectorised")
    try:
        for i0 in range(0, n_steps, size_steps):
            i1 = min(i0 + size_steps, n_steps)

            def advance(block, i0=i0, i1=i1):
                r0 = block[0]
                ints = engine.kernel_ints(p, block, i0, i1, n_steps, record_every, j_steady)
                mode_r0 = rows[r0, L.R_FOLLOW]
                ints[L.I_CURVE], ints[L.I_MODE] = int(rows[r0, L.R_KIND]), int(mode_r0)
                ints[L.I_CHANGING] = rows[r0, L.R_DURATION] > 0.0 and mode_r0 != L.F_NONE
                ints[L.I_MOVING] = mode_r0 == L.F_OFFSET or mode_r0 == L.F_DIRECT
                k(ints, floats, state, heading, rows, gains, rules, premises, acc, gid, ch,
                  status, fuzzy)

            if pool is None:
                for block in blocks:
                    advance(block)
            else:
                list(pool.map(advance, blocks))
            if (status[:, L.ST_CODE] == L.S_SINCOS).any():
                raise _OutOfRange
            if status[:, 0].any():
                break
            if p.dynamics and np.isfinite(wheel_bound):
                over = np.abs(state[:, 3:5]) > wheel_bound
                if over.any():
                    for r in np.flatnonzero(over.any(axis=1)):
                        # engine.run's code 3: a wheel speed past the envelope at step i1
                        status[r] = (L.S_WHEEL, i1, L.ETA_R + int(np.argmax(over[r])))
                    break
            bar.update(i1)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    out_state = np.empty_like(state)
    out_state[perm] = state
    out_status = np.empty_like(status)
    out_status[perm] = status
    if metrics is not None:
        cols = np.empty((n, L.N_METRICS))
        cols[perm] = _metrics_columns(acc)
        metrics["acc"][:, :L.N_METRICS] = cols
    return out_state, out_status
