"""The scalar compiled kernel of :mod:`formation_lib.sim.engine` (private; imported on first use).

A driver of layout: one robot at a time, its 11 states and the follower heading in registers,
every equation from :mod:`formation_lib.sim._equations` (libm trigonometry, ``poly=False``),
every index from :mod:`formation_lib.sim._layout` (``L``). Kept apart so that ``import
formation_lib`` does not import numba, and at module level so that numba caches every function
on disk (``cache=True``; closures are not cacheable). See :mod:`formation_lib.sim.engine`.
``engine.run`` compiles the kernels with LLVM's inlining threshold raised
(``_vbuild.SCALAR_OPTIONS``), so that the equations are inlined into the robot loop.
"""

import math

import numpy as np
from numba import njit

from formation_lib.sim import _layout as L
from formation_lib.sim._eq_laws import posture_error
from formation_lib.sim._eq_memory import load, store
from formation_lib.sim._eq_reference import heading_part, reference_part
from formation_lib.sim._eq_sampled import heading_step, held_step, observed, sample_control
from formation_lib.sim._eq_samples import (
    channel_views,
    fail_code,
    out_of_envelope,
    params,
    record,
    sample_terms,
)
from formation_lib.sim._eq_trig import wrap
from formation_lib.sim._equations import draw, rk4_step, stage, wheel_noise

jit = njit(cache=True, nogil=True, error_model="numpy")
# for the per-sample functions: inlined at numba's IR level, so that a recorded step does not
# spill some forty tuple members to the stack for a call (measured: metrics mode 8 % faster)
ijit = njit(cache=True, nogil=True, error_model="numpy", inline="always")


# the cheap tests below admit every sample whose exact value could beat the running maximum:
# 1e-12 of slack covers the few ulps by which hypot differs from sqrt(x^2 + y^2) and by which
# (cos, sin) of e_theta are off the unit circle; an admitted sample is then compared exactly
_SLACK = 1.0 - 1e-12


@jit
def _ori_bound(ori, se):
    """Threshold on |sin e_theta| below which no sample beats the maximum |e_theta| = ori.

    Valid while ori < 1.2 rad (the sine is increasing there); above, only samples with
    cos e_theta < 0.5 (|e_theta| > pi/3) can beat it, and those are always examined.
    """
    return abs(se) * _SLACK if ori < 1.2 else math.inf


@jit
def _raise(acc, q, value, bound_at, bound):
    store(acc, q, value)
    store(acc, bound_at, bound)


@ijit
def _maxima(acc, b, o, pos2, kin_v, kin_w, pos_col, pos_bound, ori_col, ori_bound, kw_col,
            kv_col):
    """One set of running maxima (all samples, or the steady ones) with their bounds."""
    ex, ey, ce, se = o[L.O_EX], o[L.O_EY], o[L.O_CE], o[L.O_SE]
    if pos2 > load(acc, b + pos_bound):
        pos = math.hypot(ex, ey)
        if pos > load(acc, b + pos_col):
            _raise(acc, b + pos_col, pos, b + pos_bound, pos2 * _SLACK)
    if ce < 0.5 or abs(se) > load(acc, b + ori_bound):
        ori = abs(math.atan2(se, ce))
        if ori > load(acc, b + ori_col):
            _raise(acc, b + ori_col, ori, b + ori_bound, _ori_bound(ori, se))
    if kin_w > load(acc, b + kw_col):
        store(acc, b + kw_col, kin_w)
    if kin_v > load(acc, b + kv_col):
        store(acc, b + kv_col, kin_v)


@ijit
def accumulate(acc, r, j, j_steady, frac, floor, o):
    """Update the metrics of robot r with sample j (metrics.tracking_metrics's definitions):
    the columns ``L.M_*`` (the settling time as the index of the last sample outside the
    band), and ``L.W_*``, bounds that let most samples skip hypot and atan2."""
    pos2, kin_v, kin_w, eta = sample_terms(o)
    ex, ey, ce, se = o[L.O_EX], o[L.O_EY], o[L.O_CE], o[L.O_SE]
    b = r * L.N_WORK
    if j == 0:
        pos = math.hypot(ex, ey)
        ori = abs(math.atan2(se, ce))
        band = max(frac * pos, floor)
        first = (pos, pos, 0.0, ori, 0.0, band, -1.0, kin_w, 0.0, kin_v, 0.0, eta,
                 pos2 * _SLACK, 0.0, _ori_bound(ori, se), 0.0, band * band * _SLACK)
        for c in range(L.N_WORK):
            store(acc, b + c, first[c])
    else:
        _maxima(acc, b, o, pos2, kin_v, kin_w, L.M_POS, L.W_POS2, L.M_ORI, L.W_SIN, L.M_KW,
                L.M_KV)
        if eta > load(acc, b + L.M_ETA):
            store(acc, b + L.M_ETA, eta)
    if j >= j_steady:
        _maxima(acc, b, o, pos2, kin_v, kin_w, L.M_POS_SS, L.W_POS2_SS, L.M_ORI_SS,
                L.W_SIN_SS, L.M_KW_SS, L.M_KV_SS)
    if pos2 > load(acc, b + L.W_BAND2) and math.hypot(ex, ey) > load(acc, b + L.M_BAND):
        store(acc, b + L.M_LAST_OUT, float(j))


@ijit
def sample(j, r, n, s, hf, tp, ra, o, moving, recording):
    """Store sample j of robot r: the requested channels and/or the metrics (``rec``: the
    run's recording constants, :func:`_config`)."""
    ch, want, j_steady, frac, floor = recording
    th_r = 0.0
    if want[L.CH_RPOSE]:
        th_r = wrap(hf) if moving else math.atan2(tp[L.Q_S], tp[L.Q_C])
    record(j, r, n, s, th_r, ra, o, ch, want)
    if want[L.N_CHANNELS]:
        accumulate(ch[L.N_CHANNELS], r, j, j_steady, frac, floor, o)


@jit
def _stop(status, r, code, step, component):
    status[r, L.ST_CODE], status[r, L.ST_STEP], status[r, L.ST_COMPONENT] = code, step, component


@jit
def _config(ints, floats, tables, channels, acc, up):
    """The run's constants, one tuple for every robot's driver: steps (i0, i1, n_steps), dt,
    every, law, fuzzy tables (raw views, with the scratch ``up``), plant/model/PID rows, limit,
    clip, dynamics, the recording's (channels and which are recorded, :func:`channel_views`;
    the metrics' j_steady, band fraction and floor), the envelope's wheel bound and squared
    error bound."""
    lo, hi, var, bits, F = tables
    z = (lo.ctypes.data, hi.ctypes.data, var.ctypes.data, bits.ctypes.data, F.ctypes.data,
         up.ctypes.data, lo.shape[0], bits.shape[0], F.shape[1])
    ch, want = channel_views(channels, acc)
    pl, md, pd = params(floats)
    return (ints[L.I_STEP0], ints[L.I_STEP1], ints[L.I_N_STEPS], floats[L.FL_DT],
            ints[L.I_EVERY], ints[L.I_LAW], z, pl, md, pd, floats[L.FL_LIMIT],
            ints[L.I_CLIP] != 0, ints[L.I_DYN] != 0,
            (ch, want, ints[L.I_J_STEADY], floats[L.FL_FRAC], floats[L.FL_FLOOR]),
            floats[L.FL_WHEEL_BOUND], floats[L.FL_ERROR_BOUND2])


@jit
def _setup(r, rows, gains, state, heading, i0, every):
    """Robot r's reference row, constant bearing's cos/sin, reading, gains, state, heading,
    steps until its next recorded step and that sample's index."""
    rw = rows[r]
    row = (rw[0], rw[1], rw[2], rw[3], rw[4], rw[5], rw[6], rw[7], rw[8], rw[9],
           rw[10], rw[11], rw[12], rw[13])
    mode = row[L.R_FOLLOW]
    s = (state[r, 0], state[r, 1], state[r, 2], state[r, 3], state[r, 4],
         state[r, 5], state[r, 6], state[r, 7], state[r, 8], state[r, 9],
         state[r, 10])
    cph, sph = math.cos(row[L.R_PHI0]), math.sin(row[L.R_PHI0])
    return (row, cph, sph, mode, mode == L.F_OFFSET or mode == L.F_DIRECT,
            row[L.R_D] if mode == L.F_OFFSET else 0.0, row[L.R_D],
            (gains[r, 0], gains[r, 1], gains[r, 2]), s, heading[r], (every - i0 % every) % every,
            (i0 + every - 1) // every)


@jit
def _keep(state, heading, r, s, hf):
    for q in range(L.N_STATE):
        state[r, q] = s[q]
    heading[r] = hf


@jit
def robot(r, state, heading, rows, gains, status, c, noise=None):
    """Integrate robot r from step i0 to i1 (``c``: the run's constants, :func:`_config`; one
    call per robot: its own loop).

    ``noise``: None, or (stream key, std [rad/s]) of the wheel-speed noise drawn at every step
    (``sim.noise``; draw index = step index) and held over it; None is removed at compile
    time, so the noiseless kernel carries no noise code."""
    if status[r, L.ST_CODE] != L.S_OK:
        return
    i0, i1, n_steps, dt, every, kind, z, pl, md, pd, limit, clip, dyn, recording, wheel_bound, \
        error_bound2 = c
    n = state.shape[0]
    na = kind != 0  # the fuzzy laws need e_theta at every stage
    want_eth = recording[1][L.CH_ERR]  # recorded: needed at the recorded steps only
    (row, cph, sph, mode, moving, od, d, g, s, hf, countdown,
     j) = _setup(r, rows, gains, state, heading, i0, every)
    tp = reference_part(row, cph, sph, i0 * dt, mode, False)
    half = 0.5 * dt
    for i in range(i0, i1):
        rec = countdown == 0
        countdown = every - 1 if rec else countdown - 1
        tm = reference_part(row, cph, sph, i * dt + half, mode, False)
        tb = reference_part(row, cph, sph, (i + 1) * dt, mode, False)
        s1, hf1, ra, o1 = rk4_step(s, hf, tp, tm, tb, dt, moving, od, d,
                                   na or (rec and want_eth), kind, g, z, pl, md, pd, limit,
                                   clip, dyn, False, draw(noise, r, i), i * dt)
        # envelope (issue 10): the state at the start of step i, i.e. at t = i dt
        code, comp = out_of_envelope(s, o1[L.O_EX], o1[L.O_EY], dyn, wheel_bound, error_bound2)
        if code != L.S_OK:
            _stop(status, r, code, i, comp)
            break
        if rec:
            sample(j, r, n, s, hf, tp, ra, o1, moving, recording)
            j += 1
        ok = tp[L.Q_OK] and tm[L.Q_OK] and tb[L.Q_OK]
        s, hf, tp = s1, hf1, tb
        if not ok:
            _stop(status, r, L.S_RIGID_STOPPED, i, 0)
            break
        comp = fail_code(s)
        if comp >= 0:
            _stop(status, r, L.S_NONFINITE, i + 1, comp)
            break
    if status[r, L.ST_CODE] == L.S_OK and i1 == n_steps:
        # envelope (issue 10): the final state, as the numpy loop checks it; then its sample
        ra = heading_part(tp, hf, moving, od, d, False)
        e = posture_error(s, ra, False, False)
        code, comp = out_of_envelope(s, e[0], e[1], dyn, wheel_bound, error_bound2)
        if code != L.S_OK:
            _stop(status, r, code, n_steps, comp)
        elif n_steps % every == 0:
            _, o1 = stage(s, ra, True, kind, g, z, pl, md, pd, limit, clip, dyn, False, None,
                          n_steps * dt)
            sample(n_steps // every, r, n, s, hf, tp, ra, o1, moving, recording)
    _keep(state, heading, r, s, hf)


@jit
def kernel(ints, floats, state, heading, rows, gains, tables, channels, acc, status):
    """Advance robots ``ints[I_R0]`` to ``ints[I_R1] - 1`` from step ``ints[I_STEP0]`` to
    ``ints[I_STEP1]`` (recording on the way); the layouts of ``ints`` and ``floats`` are
    ``L.I_*`` and ``L.FL_*``, ``tables`` the fuzzy law's (lo, hi, varies, bits, F), ``channels``
    the 9 recorded arrays (engine.KERNEL_CHANNELS order); see engine.run().

    Robots are independent and each one's arithmetic is the same whatever the range, so calls
    on disjoint ranges may run in parallel threads (nogil) with bit-identical results.
    """
    up = np.empty(8)
    c = _config(ints, floats, tables, channels, acc, up)
    for r in range(ints[L.I_R0], ints[L.I_R1]):
        robot(r, state, heading, rows, gains, status, c)
    up[0] = 0.0  # the fuzzy laws' scratch, used through its address: alive until here


@jit
def robot_sampled(r, state, heading, rows, gains, status, c, per, sampling, key, std):
    """Robot r from step i0 to i1 under sampled-data control (simulate's ``control_period``):
    the controller every ``per`` steps (``i0`` is a multiple of ``per``), its outputs held
    (zero-order hold) while RK4 integrates the plant. ``sampling`` = (Ts, T_e + Ts, T_r + Ts)
    [s]; ``key``, ``std``: the noise stream and its std [rad/s] (draw index = sample index).
    Mirrors ``simulate._integrate_sampled`` step for step, envelope checks included."""
    if status[r, L.ST_CODE] != L.S_OK:
        return
    i0, i1, n_steps, dt, every, kind, z, pl, md, pd, limit, clip, dyn, recording, wheel_bound, \
        error_bound2 = c
    n = state.shape[0]
    want_eth = recording[1][L.CH_ERR]
    (row, cph, sph, mode, moving, od, d, g, s, hf, countdown,
     j) = _setup(r, rows, gains, state, heading, i0, every)
    tp = reference_part(row, cph, sph, i0 * dt, mode, False)
    period, te_ts, tr_ts = sampling
    held = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for i in range(i0, i1):
        rec = countdown == 0
        countdown = every - 1 if rec else countdown - 1
        at_sample = (i - i0) % per == 0
        tb = reference_part(row, cph, sph, (i + 1) * dt, mode, False)
        tm = reference_part(row, cph, sph, i * dt + 0.5 * dt, mode, False) if moving else tp
        hf1, ra = heading_step(hf, tp, tm, tb, dt, moving, od, d)
        if (at_sample or rec) and not tp[L.Q_OK]:
            _stop(status, r, L.S_RIGID_STOPPED, i, 0)
            break
        if dyn and i > 0 and (abs(s[L.ETA_R]) > wheel_bound or abs(s[L.ETA_L]) > wheel_bound):
            # the numpy loop checks the wheels after every step, the position at the samples
            _stop(status, r, L.S_WHEEL, i, L.ETA_R if abs(s[L.ETA_R]) > wheel_bound
                  else L.ETA_L)
            break
        if at_sample:
            nz = wheel_noise(key, r, i // per, std) if std > 0.0 else (0.0, 0.0)
            s_next, held = sample_control(s, ra, kind != 0, kind, g, z, md, pd, limit, clip,
                                          dyn, nz, period, te_ts, tr_ts, i * dt)
            if held[L.O_EX] ** 2 + held[L.O_EY] ** 2 > error_bound2:
                _stop(status, r, L.S_ERROR, i, 0)
                break
            s = s_next
        if rec:
            sample(j, r, n, s, hf, tp, ra, observed(s, ra, want_eth, held, dyn), moving, recording)
            j += 1
        s = held_step(s, held, dt, pl, dyn)
        hf, tp = hf1, tb
        comp = fail_code(s)
        if comp >= 0:
            _stop(status, r, L.S_NONFINITE, i + 1, comp)
            break
    if status[r, L.ST_CODE] == L.S_OK and i1 == n_steps:
        code, comp = out_of_envelope(s, 0.0, 0.0, dyn, wheel_bound, error_bound2)
        if code != L.S_OK:
            _stop(status, r, code, n_steps, comp)
        else:
            ra = heading_part(tp, hf, moving, od, d, False)
            if n_steps % per == 0:
                nz = wheel_noise(key, r, n_steps // per, std) if std > 0.0 else (0.0, 0.0)
                _, held = sample_control(s, ra, kind != 0, kind, g, z, md, pd, limit, clip,
                                         dyn, nz, period, te_ts, tr_ts, n_steps * dt)
            if n_steps % every == 0:
                sample(n_steps // every, r, n, s, hf, tp, ra, observed(s, ra, True, held, dyn),
                       moving, recording)
    _keep(state, heading, r, s, hf)


@jit
def kernel_sampled(ints, floats, state, heading, rows, gains, tables, channels, acc, status,
                   noise_std):
    """:func:`kernel` with wheel-speed noise (``noise_std`` (n,) [rad/s], stream key
    ``ints[I_NOISE_KEY]``) and/or sampled-data control (``ints[I_PER_SAMPLE]`` steps per
    control period; 0: continuous control, the noise drawn at every step). Compiled on first
    use only. Each robot's draws depend on (key, robot, draw index) alone, so results are
    bit-identical whatever the threads and robot blocks."""
    up = np.empty(8)
    c = _config(ints, floats, tables, channels, acc, up)
    per, key = ints[L.I_PER_SAMPLE], ints[L.I_NOISE_KEY]
    sampling = (floats[L.FL_PERIOD], floats[L.FL_TE_TS], floats[L.FL_TR_TS])
    for r in range(ints[L.I_R0], ints[L.I_R1]):
        if per == 0:
            robot(r, state, heading, rows, gains, status, c, (key, noise_std[r]))
        else:
            robot_sampled(r, state, heading, rows, gains, status, c, per, sampling, key,
                          noise_std[r])
    up[0] = 0.0
