"""What both compiled kernels do around the equations (private): unpack a run's grouped
arguments, record a sample, compute its metric terms, test the state's health and the
envelope (issue 10).

Part of the kernels' equations (:mod:`formation_lib.sim._equations` lists them all).
"""

import math

from numba import njit

from formation_lib.sim import _layout as L
from formation_lib.sim._eq_memory import store, store_flag

jit = njit(cache=True, nogil=True, error_model="numpy")
# for the per-sample functions: inlined at numba's IR level, so that a recorded step does not
# spill some forty tuple members to the stack for a call (measured: metrics mode 8 % faster)
ijit = njit(cache=True, nogil=True, error_model="numpy", inline="always")


@jit
def _tuple8(a, o):
    return (a[o], a[o + 1], a[o + 2], a[o + 3], a[o + 4], a[o + 5], a[o + 6], a[o + 7])


@jit
def params(floats):
    """(plant row, model row, PID row) of the run's floats (``L.FL_*``)."""
    o = L.FL_PID
    return (_tuple8(floats, L.FL_PLANT), _tuple8(floats, L.FL_MODEL),
            (floats[o], floats[o + 1], floats[o + 2], floats[o + 3], floats[o + 4],
             floats[o + 5]))


@jit
def channel_views(channels, acc):
    """The addresses of the 9 recorded channels (engine.KERNEL_CHANNELS order) and of the
    metrics accumulator, and which of them are recorded."""
    c = channels
    ch = (c[0].ctypes.data, c[1].ctypes.data, c[2].ctypes.data, c[3].ctypes.data,
          c[4].ctypes.data, c[5].ctypes.data, c[6].ctypes.data, c[7].ctypes.data,
          c[8].ctypes.data, acc.ctypes.data)
    want = (c[0].shape[0] > 0, c[1].shape[0] > 0, c[2].shape[0] > 0, c[3].shape[0] > 0,
            c[4].shape[0] > 0, c[5].shape[0] > 0, c[6].shape[0] > 0, c[7].shape[0] > 0,
            c[8].shape[0] > 0, acc.shape[0] > 0)
    return ch, want


@ijit
def record(j, r, n, s, th_r, ra, o, ch, want):
    """Store sample j of robot r in the requested channels (C-contiguous (n_rec, n, width)):
    pose ``s[X..TH]``, reference pose (``ra[0]``, ``ra[1]``, ``th_r``), outputs ``o``
    (``L.O_*``)."""
    q = j * n + r
    if want[L.CH_POSE]:
        store(ch[L.CH_POSE], 3 * q, s[L.X])
        store(ch[L.CH_POSE], 3 * q + 1, s[L.Y])
        store(ch[L.CH_POSE], 3 * q + 2, s[L.TH])
    if want[L.CH_RPOSE]:
        store(ch[L.CH_RPOSE], 3 * q, ra[0])
        store(ch[L.CH_RPOSE], 3 * q + 1, ra[1])
        store(ch[L.CH_RPOSE], 3 * q + 2, th_r)
    if want[L.CH_RVEL]:
        store(ch[L.CH_RVEL], 2 * q, o[L.O_VR])
        store(ch[L.CH_RVEL], 2 * q + 1, o[L.O_WR])
    if want[L.CH_ERR]:
        store(ch[L.CH_ERR], 3 * q, o[L.O_EX])
        store(ch[L.CH_ERR], 3 * q + 1, o[L.O_EY])
        store(ch[L.CH_ERR], 3 * q + 2, o[L.O_ETH])
    # the two-wide channels (explicit: a loop indexing the tuples would spill them to memory)
    if want[L.CH_CMD]:
        store(ch[L.CH_CMD], 2 * q, o[L.O_VD])
        store(ch[L.CH_CMD], 2 * q + 1, o[L.O_WD])
    if want[L.CH_UR]:
        store(ch[L.CH_UR], 2 * q, o[L.O_UR])
        store(ch[L.CH_UR], 2 * q + 1, o[L.O_UL])
    if want[L.CH_ETA]:
        store(ch[L.CH_ETA], 2 * q, o[L.O_ER])
        store(ch[L.CH_ETA], 2 * q + 1, o[L.O_EL])
    if want[L.CH_TAU]:
        store(ch[L.CH_TAU], 2 * q, o[L.O_TR])
        store(ch[L.CH_TAU], 2 * q + 1, o[L.O_TL])
    if want[L.CH_SAT]:
        store_flag(ch[L.CH_SAT], q, o[L.O_SAT] != 0.0)


@jit
def sample_terms(o):
    """(|e_xy|^2, |v_r - v_d|, |w_r - w_d|, max |eta|) of the stage outputs ``o``
    (``metrics.tracking_metrics``'s definitions)."""
    ex, ey = o[L.O_EX], o[L.O_EY]
    return (ex * ex + ey * ey, abs(o[L.O_VR] - o[L.O_VD]), abs(o[L.O_WR] - o[L.O_WD]),
            max(abs(o[L.O_ER]), abs(o[L.O_EL])))


@jit
def fail_code(s):
    """-1 if the 11 states are finite, else the index of the first non-finite one."""
    # a NaN or inf anywhere makes the sum non-finite (without dynamics the other 8 states stay
    # exactly zero), so the per-component search runs only on failure
    total = s[0] + s[1] + s[2] + s[3] + s[4] + s[5] + s[6] + s[7] + s[8] + s[9] + s[10]
    if math.isfinite(total):
        return -1
    for q in range(L.N_STATE):
        if not math.isfinite(s[q]):
            return q
    return 0


@jit
def out_of_envelope(s, ex, ey, dyn, wheel_bound, error_bound2):
    """Issue 10 (envelope): (status code, component): S_OK inside the physical envelope,
    S_WHEEL with the wheel's state index for a wheel speed past ``wheel_bound`` (with
    dynamics), S_ERROR for ``e_x^2 + e_y^2`` past ``error_bound2`` (sim.envelope)."""
    if dyn:
        if abs(s[L.ETA_R]) > wheel_bound:
            return L.S_WHEEL, L.ETA_R
        if abs(s[L.ETA_L]) > wheel_bound:
            return L.S_WHEEL, L.ETA_L
    if ex * ex + ey * ey > error_bound2:
        return L.S_ERROR, 0
    return L.S_OK, 0
